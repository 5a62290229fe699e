"""One of the suite's nodes run as its entry point runs it (auv_ros.ros_main.run_node), but
spun by rclpy.experimental.EventsExecutor instead of the SingleThreadedExecutor: an
experiment for the benchmarks (`--executor events`), not a replacement for the entry points.

    python benchmarks/events_executor_trial.py sim|observer|controller [--ros-args ...]
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor

from auv_controller_node.node import ControllerNode
from auv_observer_node.node import ObserverNode
from auv_sim_node.node import SimNode

NODES = {'sim': SimNode, 'observer': ObserverNode, 'controller': ControllerNode}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    own = rclpy.utilities.remove_ros_args(argv)[1:]
    if len(own) != 1 or own[0] not in NODES:
        print(__doc__, file=sys.stderr)
        return 2
    rclpy.init(args=argv)        # default signal handlers: SIGINT wakes the executor
    node = None
    try:
        node = NODES[own[0]]()
        executor = EventsExecutor()
        executor.add_node(node)
        # EventsExecutor.spin() of rclpy 7.1 ran no timer and ignored SIGINT here; spin_once
        # with a timeout works.
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.report()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
