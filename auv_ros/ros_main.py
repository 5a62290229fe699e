"""Entry-point wrapper: spin one node, exit cleanly on Ctrl-C or external shutdown."""

from __future__ import annotations

import signal
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from auv_ros.ros_params import ConfigurationError


def init_with_stop_flag(args: list[str]) -> list[int]:
    """rclpy.init(args) without rclpy's signal handler: SIGINT and SIGTERM only append to the
    returned list, which the caller's spin loop checks between callbacks, so a signal never
    interrupts a callback, a write or a call into rclpy's C++."""
    stop: list[int] = []

    def interrupt(signum, frame) -> None:
        stop.append(signum)
    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return stop


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """rclpy.init with the command line (--ros-args ...), spin the node, shut down cleanly.
    Returns the exit code: 0, or 2 when the node refused its configuration.

    SIGINT and SIGTERM end the spin through init_with_stop_flag's flag (a KeyboardInterrupt
    raised inside rclpy's C++ once made a node exit with 1), and the node can still log its
    counters before the context goes down."""
    stop = init_with_stop_flag(sys.argv if args is None else args)
    node = None
    code = 0
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # A bounded wait returns to the interpreter at least every 0.1 s, so the flag is seen
        # even when nothing arrives (a stopped lockstep sim freezes the sim clock).
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigurationError as exc:
        rclpy.logging.get_logger('auv').fatal(f'cannot start: {exc}')
        code = 2
    finally:
        if node is not None:
            shutdown_hook = getattr(node, 'report', None)
            if callable(shutdown_hook):
                shutdown_hook()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
