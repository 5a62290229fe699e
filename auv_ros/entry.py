"""The console scripts' first step: import the heavy module (rclpy, numpy, scipy, casadi: 1-4 s
on this machine) and call its `main`, so that a Ctrl-C or SIGTERM while it imports ends the
process quietly instead of with a KeyboardInterrupt traceback. Imports nothing heavy itself."""

from __future__ import annotations

import importlib
import signal
import sys

INTERRUPTED_WHILE_STARTING = 0      # the exit code: a stop asked for, as a node's Ctrl-C is
INTERRUPTED = 130                   # a Ctrl-C the program did not handle itself (128 + SIGINT)


def _stop_while_importing(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def run_lazily(module: str, function: str = 'main') -> int:
    """Import `module` and return `module.function()`. Interrupted (SIGINT, or SIGTERM, which
    is made to interrupt the same way while importing) before the function takes over: one
    line naming the module, INTERRUPTED_WHILE_STARTING. A KeyboardInterrupt the function lets
    out (a Ctrl-C during its own lazy imports): one line, INTERRUPTED. Never a traceback."""
    previous = signal.signal(signal.SIGTERM, _stop_while_importing)
    try:
        target = getattr(importlib.import_module(module), function)
    except KeyboardInterrupt:
        print(f'{module}: interrupted while starting', file=sys.stderr)
        return INTERRUPTED_WHILE_STARTING
    finally:
        signal.signal(signal.SIGTERM, previous)
    try:
        return target()
    except KeyboardInterrupt:
        print(f'{module}: interrupted', file=sys.stderr)
        return INTERRUPTED
