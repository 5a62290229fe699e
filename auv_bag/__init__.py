"""Recording, replaying, re-estimating and analysing rosbag2-compatible MCAP bags of the suite's
topics, and the campaigns that run a matrix of loops and report on them (the `auv_bag` CLI).

Layer 5 of the suite. May import: `auv_model`, `auv_ros`, the ROS-free cores of the node
packages (the observer runner for `reestimate`), `auv_tools` (launching and running loops for
`campaign`), rclpy, mcap. Never benchmarks."""

__version__ = '0.1.0'

from auv_ros.entry import limit_blas_threads as _limit_blas_threads

_limit_blas_threads()          # before numpy is first imported (auv_ros.entry says why)


def main() -> int:
    """The console script `auv_bag`: auv_bag.cli.main, imported by
    auv_ros.entry.run_lazily (a Ctrl-C while it imports ends quietly)."""
    from auv_ros.entry import run_lazily
    return run_lazily('auv_bag.cli')
