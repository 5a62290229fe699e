"""In-process lockstep runs (integration tests): the three nodes (or any subset plus stand-ins)
on one private context and one executor, driven until a condition holds. The same node classes
as the entry points, without process start-up. The context, the executor and the waiting are
auv_tools.run's Session; a whole loop (`run_full_loop`) is auv_tools.run's LoopRun with every
node in this process."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

from auv_controller_node.node import ControllerNode
from auv_observer_node.node import ObserverNode
from auv_sim_node.node import SimNode
from auv_tools.monitor import LoopMonitor
from auv_tools.run import (ROLES, LoopRun, LoopSpec, Session, lockstep_sim_parameters,
                           parameter_overrides, ros_arguments)

overrides = parameter_overrides


class Loop(Session):
    """Nodes on one private context; `spin_until` drives them."""


@contextmanager
def loop() -> Iterator[Loop]:
    harness = Loop()
    try:
        yield harness
    finally:
        harness.close()


# The sim's lockstep_timeout in these in-process runs (s of wall time), unless a test gives
# one: a miss is a wall-clock event (the machine stalled the loop for a second, e.g. beside a
# SCHED_FIFO test on the other pytest worker), so a test of closed-loop behaviour must not
# depend on it; the run's wall_timeout still bounds the whole run.
TEST_LOCKSTEP_TIMEOUT = 30.0


def lockstep_sim(harness: Loop, duration: float, **params) -> SimNode:
    values = {**lockstep_sim_parameters(duration, audience=1),
              'lockstep_timeout': TEST_LOCKSTEP_TIMEOUT, **params}
    return harness.add(SimNode, parameter_overrides=overrides(values))


def observer_node(harness: Loop, **params) -> ObserverNode:
    return harness.add(ObserverNode,
                       parameter_overrides=overrides({'use_sim_time': True, **params}))


def controller_node(harness: Loop, remap_state_to: str | None = None,
                    **params) -> ControllerNode:
    cli = ros_arguments(remaps={'state_estimate': remap_state_to}) if remap_state_to else None
    return harness.add(ControllerNode, cli_args=cli,
                       parameter_overrides=overrides({'use_sim_time': True, **params}))


def run_full_loop(duration: float, sim: dict | None = None, observer: dict | None = None,
                  controller: dict | None = None,
                  monitor_type: type[LoopMonitor] = LoopMonitor,
                  wall_timeout: float | None = None) -> LoopMonitor:
    """The three nodes plus a monitor (a `monitor_type`) in lockstep until t = duration
    (observer `none`: the controller on ground_truth); returns the monitor, with the sim's
    misses and rejections (TimeoutError after `wall_timeout` s of wall time, default
    max(60, 5 x duration)). Every parameter not given is the node's default: the vehicle's real
    fin and noisy sensors (auv_sim_node.parameters.THESIS_SIM and auv_controller_node
    .parameters.THESIS_CONTROLLER give the thesis's conditions)."""
    observer, controller = dict(observer or {}), dict(controller or {})
    spec = LoopSpec(controller=controller.pop('controller', 'lqr'),
                    observer=observer.pop('observer', 'luenberger'), duration=duration,
                    sim={'lockstep_timeout': TEST_LOCKSTEP_TIMEOUT, **(sim or {})},
                    observer_params=observer, controller_params=controller,
                    in_process=frozenset(ROLES),
                    wall_timeout=wall_timeout if wall_timeout is not None
                    else max(60.0, duration * 5.0))
    with LoopRun(spec) as run:
        monitor = run.add(monitor_type)
        if not (run.start() and run.wait_for_end()):
            raise TimeoutError(run.outcome.failed)
    sim_node = run.outcome.nodes['sim']
    monitor.sim_misses = sim_node.schedule.misses
    monitor.sim_rejected = dict(sim_node.rejected)
    return monitor
