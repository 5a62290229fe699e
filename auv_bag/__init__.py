"""Recording, replaying, re-estimating and analysing rosbag2-compatible MCAP bags of the suite's
topics, and the campaigns that run a matrix of loops and report on them (the `auv_bag` CLI).

Layer 5 of the suite. May import: `auv_model`, `auv_ros`, the ROS-free cores of the node
packages (the observer runner for `reestimate`), `auv_tools` (launching and running loops for
`campaign`), rclpy, mcap. Never benchmarks."""

__version__ = '0.1.0'

import os as _os

# One BLAS thread: the suite's matrices are at most 10 x 10, and OpenBLAS worker threads cost
# more CPU than they save, most of all on a loaded machine (measured: the kalman observer's
# Van Loan expm 4.3 ms a call with them beside other work, 0.2 ms without; as in the node
# packages). Set before numpy is first imported; a value the user exported wins.
_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


def main() -> int:
    """The console script `auv_bag`: auv_bag.cli.main, imported by
    auv_ros.entry.run_lazily (a Ctrl-C while it imports ends quietly)."""
    from auv_ros.entry import run_lazily
    return run_lazily('auv_bag.cli')
