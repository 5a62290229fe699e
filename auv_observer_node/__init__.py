"""auv_observer: state estimation from depth (and imu) measurements and the commands.

ROS-free core (layer 1): `observers/` (one module per observer and the registry), `runner`
(sample scheduling and input handling, shared with `auv_bag reestimate`), `parameters` (every
parameter, declared once), `setup` (the observer and its runner from parameter values, for the
node and for loops without it). ROS shell (layer 3): `node`. May import `auv_model` and, in
`node` only, rclpy and `auv_ros`; never another node package, `auv_tools`, `auv_bag` or
benchmarks."""

from auv_ros.entry import limit_blas_threads as _limit_blas_threads

_limit_blas_threads()          # before numpy is first imported (auv_ros.entry says why)


def main() -> int:
    """The console script `auv_observer_node`: auv_observer_node.node.main, imported by
    auv_ros.entry.run_lazily (a Ctrl-C while it imports ends quietly)."""
    from auv_ros.entry import run_lazily
    return run_lazily('auv_observer_node.node')
