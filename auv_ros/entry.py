"""The console scripts' first step: import the heavy module (rclpy, numpy, scipy, casadi: 1-4 s
on this machine) and call its `main`, so that a Ctrl-C or SIGTERM while it imports ends the
process quietly instead of with a KeyboardInterrupt traceback; and the one setting every process
of the suite makes before numpy is first imported (`limit_blas_threads`). Imports nothing heavy
itself (standard library only: tests/test_layers.py holds it to the core's rules)."""

from __future__ import annotations

import importlib
import os
import signal
import sys

INTERRUPTED_WHILE_STARTING = 0      # the exit code: a stop asked for, as a node's Ctrl-C is
INTERRUPTED = 130                   # a Ctrl-C the program did not handle itself (128 + SIGINT)
# The BLAS thread pools limit_blas_threads sets to one thread (numpy's wheels bundle OpenBLAS).
BLAS_THREADS: dict[str, str] = {'OPENBLAS_NUM_THREADS': '1'}


def limit_blas_threads() -> None:
    """One BLAS thread per process (BLAS_THREADS; a value the user exported wins). The suite's
    matrices are at most 10 x 10, done at 100 Hz, and OpenBLAS worker threads cost more CPU
    than they save, most of all on a loaded machine (measured: the observer's depth callback
    p99 117 ms with them, 4.7 ms without; the kalman observer's Van Loan expm 4.3 ms a call
    with them beside other work, 0.2 ms without; benchmarks/README.md). OpenBLAS reads the
    variable once, when numpy is first imported: the packages auv_sim_node,
    auv_observer_node, auv_controller_node, auv_tools and auv_bag call this first thing in
    their __init__, before any of their modules imports numpy."""
    for name, value in BLAS_THREADS.items():
        os.environ.setdefault(name, value)


# The signals _stop_while_importing was called for: a C extension that imports a module of
# its own (numpy's PyCapsule_Import of datetime) can turn the KeyboardInterrupt into an
# ImportError of its own that keeps nothing of it (seen on a loaded machine).
_STOPS: list[int] = []


def _stop_while_importing(signum: int, frame: object) -> None:
    _STOPS.append(signum)
    raise KeyboardInterrupt


def _interrupted(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is in the chain of causes or contexts of `exc`."""
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        if isinstance(current, KeyboardInterrupt):
            return True
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return False


def run_lazily(module: str, function: str = 'main') -> int:
    """Import `module` and return `module.function()`. Interrupted (SIGINT or SIGTERM, both
    handled by _stop_while_importing while importing) before the function takes over: one
    line naming the module, INTERRUPTED_WHILE_STARTING. A KeyboardInterrupt the function lets
    out (a Ctrl-C during its own lazy imports): one line, INTERRUPTED. Never a traceback."""
    previous = {signum: signal.signal(signum, _stop_while_importing)
                for signum in (signal.SIGINT, signal.SIGTERM)}
    _STOPS.clear()
    try:
        target = getattr(importlib.import_module(module), function)
    except KeyboardInterrupt:
        print(f'{module}: interrupted while starting', file=sys.stderr)
        return INTERRUPTED_WHILE_STARTING
    except ImportError as exc:
        if not (_interrupted(exc) or _STOPS):
            raise
        # The stop came while a C extension initialised: Python reports that as an
        # ImportError caused by the KeyboardInterrupt (seen: rclpy's _rclpy_pybind11), or the
        # extension as an ImportError of its own (_STOPS).
        print(f'{module}: interrupted while starting', file=sys.stderr)
        return INTERRUPTED_WHILE_STARTING
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    try:
        return target()
    except KeyboardInterrupt:
        print(f'{module}: interrupted', file=sys.stderr)
        return INTERRUPTED
