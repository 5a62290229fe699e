"""auv_controller: the stern-plane command from a control law chosen at run time.

ROS-free core (layer 1): `laws/` (one module per law and the registry), `supervisor` (the
minimum-phase guard, the envelope, staleness and fallback), `parameters` (every parameter,
declared once), `setup` (the laws and the supervisor from parameter values, for the node and for
loops without it). ROS shell (layer 3): `node`. May import `auv_model` and, in `node` only,
rclpy and `auv_ros`; never another node package, `auv_tools`, `auv_bag` or benchmarks."""

from auv_ros.entry import limit_blas_threads as _limit_blas_threads

_limit_blas_threads()          # before numpy is first imported (auv_ros.entry says why)


def main() -> int:
    """The console script `auv_controller_node`: auv_controller_node.node.main, imported by
    auv_ros.entry.run_lazily (a Ctrl-C while it imports ends quietly)."""
    from auv_ros.entry import run_lazily
    return run_lazily('auv_controller_node.node')
