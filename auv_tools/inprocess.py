"""In-process lockstep runs (integration tests, results): the three nodes (or any subset plus
stand-ins) on one private context and one executor, driven until the sim reaches a vehicle
time. The same node classes as the entry points, without process start-up."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Callable, Iterator

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from auv_controller_node.node import ControllerNode
from auv_observer_node.node import ObserverNode
from auv_sim_node.node import SimNode
from auv_tools.monitor import LoopMonitor


def overrides(values: dict) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


class Loop:
    """Nodes on one private context; `spin_until` drives them."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list[Node] = []

    def add(self, factory: Callable[..., Node], **kwargs) -> Node:
        node = factory(context=self.context, **kwargs)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node: Node) -> None:
        self.executor.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()

    def spin_until(self, condition: Callable[[], bool], wall_timeout: float = 60.0) -> None:
        start = time.monotonic()
        while not condition():
            if time.monotonic() - start > wall_timeout:
                raise TimeoutError(f'condition not met within {wall_timeout} s of wall time')
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@contextmanager
def loop() -> Iterator[Loop]:
    harness = Loop()
    try:
        yield harness
    finally:
        harness.close()


def lockstep_sim(harness: Loop, duration: float, **params) -> SimNode:
    values = {'lockstep': True, 'end_time': duration, 'lockstep_min_subscribers': 1, **params}
    return harness.add(SimNode, parameter_overrides=overrides(values))


def observer_node(harness: Loop, **params) -> ObserverNode:
    return harness.add(ObserverNode,
                       parameter_overrides=overrides({'use_sim_time': True, **params}))


def controller_node(harness: Loop, remap_state_to: str | None = None,
                    **params) -> ControllerNode:
    cli = ['--ros-args', '-r', f'state_estimate:={remap_state_to}'] if remap_state_to else None
    return harness.add(ControllerNode, cli_args=cli,
                       parameter_overrides=overrides({'use_sim_time': True, **params}))


def run_full_loop(duration: float, sim: dict | None = None, observer: dict | None = None,
                  controller: dict | None = None) -> LoopMonitor:
    """The three nodes plus a monitor in lockstep until t = duration; returns the monitor."""
    with loop() as harness:
        monitor = harness.add(LoopMonitor)
        sim_node = lockstep_sim(harness, duration, **(sim or {}))
        remap = None
        if (observer or {}).get('observer') == 'none':
            remap = 'ground_truth'
        else:
            observer_node(harness, **(observer or {}))
        controller_node(harness, remap, **(controller or {}))
        harness.spin_until(lambda: monitor.latest_truth_time() >= duration - 1e-9,
                           wall_timeout=max(60.0, duration * 5.0))
        harness.spin_until(lambda: True)
        monitor.sim_misses = sim_node.misses
        monitor.sim_rejected = dict(sim_node.rejected)
        return monitor
