"""Orchestration: start the nodes and run loops (`launching`, `run`, `inprocess`, `monitor`,
`demo`), generate the parameter reference (`reference_tables`), and `core_loop`: the lockstep
loop of the three nodes' ROS-free cores in one function, bit-identical to a lockstep run
through the nodes (tests/test_core_loop_equivalence.py); it is held to the core layer's import
rules (no rclpy; tests/test_layers.py).

Layer 4 of the suite. May import: `auv_model`, `auv_ros`, the three node packages, rclpy.
Never `auv_bag` (it starts `auv_bag record` as a process by its entry point) or benchmarks."""

import os as _os

# One BLAS thread: the suite's matrices are at most 10 x 10, and OpenBLAS worker threads cost
# more CPU than they save, most of all on a loaded machine (measured: the kalman observer's
# Van Loan expm 4.3 ms a call with them beside other work, 0.2 ms without; as in the node
# packages). Set before numpy is first imported; a value the user exported wins.
_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


def demo_main() -> int:
    """The console script `auv_demo`: auv_tools.demo.main, imported by
    auv_ros.entry.run_lazily (a Ctrl-C while it imports ends quietly)."""
    from auv_ros.entry import run_lazily
    return run_lazily('auv_tools.demo')


def loop_main() -> int:
    """The console script `auv_loop`: auv_tools.loop.main, imported by
    auv_ros.entry.run_lazily (a Ctrl-C while it imports ends quietly)."""
    from auv_ros.entry import run_lazily
    return run_lazily('auv_tools.loop')
