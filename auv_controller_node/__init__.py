"""auv_controller: the stern-plane command from a control law chosen at run time.

ROS-free core (layer 1): `laws/` (one module per law and the registry), `supervisor` (the
minimum-phase guard, the envelope, staleness and fallback), `parameters` (every parameter,
declared once). ROS shell (layer 3): `node`. May import `auv_model` and, in `node` only,
rclpy and `auv_ros`; never another node package, `auv_tools`, `auv_bag` or benchmarks."""

import os as _os

# One BLAS thread per node: the nodes do small matrix work at 100 Hz, and OpenBLAS worker
# threads cost more CPU than they save (measured: the observer's depth callback p99 117 ms
# with them, 4.7 ms without; benchmarks/README.md). Set before numpy is first imported by
# the node module; a value the user exported wins.
_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


def main() -> int:
    """The console script `auv_controller_node`: auv_controller_node.node.main, imported by
    auv_ros.entry.run_lazily (a Ctrl-C while it imports ends quietly)."""
    from auv_ros.entry import run_lazily
    return run_lazily('auv_controller_node.node')
