"""auv_controller: the stern-plane command from a control law chosen at run time."""

import os as _os

# One BLAS thread per node: the nodes do small matrix work at 100 Hz, and OpenBLAS worker
# threads cost more CPU than they save (measured: the observer's depth callback p99 117 ms
# with them, 4.7 ms without; benchmarks/README.md). Set before numpy is first imported by
# the node module; a value the user exported wins.
_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
