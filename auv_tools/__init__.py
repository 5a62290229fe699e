"""Orchestration: start the nodes and run loops (`launching`, `run`, `inprocess`, `monitor`,
`demo`), generate the parameter reference (`reference_tables`), and `core_loop`: the lockstep
loop of the three nodes' ROS-free cores in one function, bit-identical to a lockstep run
through the nodes (tests/test_core_loop_equivalence.py); it is held to the core layer's import
rules (no rclpy; tests/test_layers.py).

Layer 4 of the suite. May import: `auv_model`, `auv_ros`, the three node packages, rclpy.
Never `auv_bag` (it starts `auv_bag record` as a process by its entry point) or benchmarks."""

from auv_ros.entry import limit_blas_threads as _limit_blas_threads

_limit_blas_threads()          # before numpy is first imported (auv_ros.entry says why)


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
