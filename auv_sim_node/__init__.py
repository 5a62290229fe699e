"""auv_sim: the nonlinear diving-plane plant as a ROS 2 node.

ROS-free core (layer 1): `plant` (the plant of thesis eq. 3.2 with fin limit, lag, noise),
`lockstep` (the lockstep and real-time scheduling, the command stamp checks), `watchdog` (the
command watchdog and the command-source rule), `parameters` (every parameter, declared once),
`setup` (those objects from parameter values, for the node and for loops without it). ROS shell
(layer 3): `node`. May import `auv_model` and, in `node` only, rclpy and `auv_ros`; never
another node package, `auv_tools`, `auv_bag` or benchmarks."""

from auv_ros.entry import limit_blas_threads as _limit_blas_threads

_limit_blas_threads()          # before numpy is first imported (auv_ros.entry says why)


def main() -> int:
    """The console script `auv_sim_node`: auv_sim_node.node.main, imported by
    auv_ros.entry.run_lazily (a Ctrl-C while it imports ends quietly)."""
    from auv_ros.entry import run_lazily
    return run_lazily('auv_sim_node.node')
