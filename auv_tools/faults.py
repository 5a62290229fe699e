"""Faults of single nodes of the running loop (issue 9), shared by tests/test_faults.py (which
asserts bounds) and benchmarks/recovery_times.py (which measures without asserting): each node
killed with SIGKILL and started again with the same command line, or stopped with SIGSTOP for
STOP_SECONDS and continued, in real time and in lockstep.

Recovery is timed from the moment the fault ends (SIGCONT sent, or the replacement process
spawned) on the wall clock, from what a monitor of this process receives:
- resumed: when the command answering the RESUME_SAMPLES-th of consecutive ground_truth
  samples that arrived after the fault, each answered by a stern_plane_cmd with its stamp,
  arrived (the loop runs again on new data; one answer could be in flight from before);
- settled: when the command answering the first sample of a SETTLE_WINDOW s (vehicle time)
  run of such samples arrived, where each has |z| < DEPTH_TOLERANCE and an estimate within
  ESTIMATE_TOLERANCE of it (never before resumed).
A lockstep sim that is restarted starts its run again at t = 0 (x0 = [1, 0, 0, 0]). A loop
that does not recover (a real-time vehicle lost while a node restarts: the sim then
integrates no more) is reset: every node started again, the sim last.

Layer 4 (auv_tools): rclpy, auv_ros and auv_tools.launching / monitor / run; no pytest."""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv_ros.messages import odometry_to_state, stamp_to_ns
from auv_tools.launching import NodeProcess, spawn
from auv_tools.monitor import LoopMonitor, Series
from auv_tools.run import ENTRY_POINTS, LoopRun, LoopSpec

STOP_SECONDS = 2.0
DEPTH_TOLERANCE = 0.05        # m, |z - 0|
ESTIMATE_TOLERANCE = 0.05     # m, |z - z_hat|
SETTLE_WINDOW = 1.0           # s of vehicle time
RESUME_SAMPLES = 10
LOOP_START_TIMEOUT = 60.0     # s of wall time for the loop to settle after its start
FAULT_TIMEOUT = 70.0          # s of wall time to wait for a recovery before giving up
GRAPH_TIMEOUT = 30.0          # s for restarted nodes' subscriptions to appear in the graph
ASSESS_PERIOD = 0.25          # s of wall time between looks at what arrived
FAULTS = [(kind, role) for kind in ('stop', 'kill')
          for role in ('controller', 'observer', 'sim')]


@dataclass
class Arrival:
    time: float          # monotonic, s
    stamp_ns: int
    value: tuple


class ArrivalMonitor(LoopMonitor):
    """A LoopMonitor that also logs every ground_truth, state_estimate and stern_plane_cmd in
    arrival order with its wall arrival time (a restarted lockstep sim repeats stamps, which
    the Series keep only once)."""

    def __init__(self, **kwargs) -> None:
        self.arrivals: dict[int, list[Arrival]] = {}
        super().__init__('auv_fault_monitor', **kwargs)

    def log_of(self, series: Series) -> list[Arrival]:
        return self.arrivals.setdefault(id(series), [])

    def _odometry(self, series: Series):
        inner, log = LoopMonitor._odometry(series), self.log_of(series)

        def callback(msg) -> None:
            inner(msg)
            log.append(Arrival(time.monotonic(), stamp_to_ns(msg.header.stamp),
                               odometry_to_state(msg)))
        return callback

    def _joint(self, series: Series):
        inner, log = LoopMonitor._joint(series), self.log_of(series)

        def callback(msg) -> None:
            inner(msg)
            log.append(Arrival(time.monotonic(), stamp_to_ns(msg.header.stamp),
                               tuple(msg.position)))
        return callback

    def since(self, series: Series, start: float) -> list[Arrival]:
        log = self.log_of(series)
        first = next((i for i in range(len(log) - 1, -1, -1) if log[i].time < start), -1)
        return log[first + 1:]


@dataclass
class Recovery:
    fault: str
    cleared: float                          # monotonic time the fault ended
    resumed: float | None = None            # s after `cleared`
    settled: float | None = None            # s after `cleared`
    notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        def show(value: float | None) -> str:
            return 'never' if value is None else f'{value:.2f} s'
        notes = f' ({"; ".join(self.notes)})' if self.notes else ''
        return f'{self.fault}: resumed {show(self.resumed)}, settled {show(self.settled)}{notes}'


def assess(monitor: ArrivalMonitor, recovery: Recovery) -> bool:
    """Fill in `recovery` from what arrived after the fault ended; True once settled."""
    truth = monitor.since(monitor.truth, recovery.cleared)
    answered: dict[int, float] = {}            # stamp -> arrival of its first command
    for command in monitor.since(monitor.command, recovery.cleared):
        answered.setdefault(command.stamp_ns, command.time)
    if recovery.resumed is None:
        run = 0
        for sample in truth:
            run = run + 1 if sample.stamp_ns in answered else 0
            if run == RESUME_SAMPLES:
                recovery.resumed = answered[sample.stamp_ns] - recovery.cleared
                break
        else:
            return False
    estimated = {a.stamp_ns: a.value[0] for a in monitor.since(monitor.estimate,
                                                               recovery.cleared)}
    window_ns = round(SETTLE_WINDOW * 1e9)
    start = 0                  # the first sample of the current run of good samples
    for index, sample in enumerate(truth):
        depth = sample.value[0]
        good = abs(depth) < DEPTH_TOLERANCE and sample.stamp_ns in answered \
            and abs(estimated.get(sample.stamp_ns, np.inf) - depth) < ESTIMATE_TOLERANCE
        if not good or sample.stamp_ns < truth[start].stamp_ns:    # a time jump: restart
            start = index + 1
            continue
        if sample.stamp_ns - truth[start].stamp_ns >= window_ns:
            first_answer = answered[truth[start].stamp_ns] - recovery.cleared
            recovery.settled = max(recovery.resumed, first_answer)
            return True
    return False


class FaultyLoop:
    """A running loop, its monitor, and the faults."""

    def __init__(self, lockstep: bool, log_dir: Path) -> None:
        self.run = LoopRun(LoopSpec(duration=None, lockstep=lockstep), log_dir)
        self.monitor: ArrivalMonitor = self.run.add(ArrivalMonitor)
        self.lockstep = lockstep
        self.log_dir = log_dir
        self.restarts = 0
        self.exited: list[str] = []           # logs of processes that ended, for the checks
        self.settled = False                  # the last wait ended settled
        self.resets: list[Recovery] = []

    def start(self) -> Recovery:
        """As auv_tools.run starts a loop; reset once if it starts but does not settle."""
        recovery = Recovery('start', time.monotonic())
        self.resets.append(recovery)
        if not self.run.start():
            recovery.notes.append(str(self.run.outcome.failed))
            self.run.outcome.failed = None
        elif not self.wait(recovery, LOOP_START_TIMEOUT):
            self.reset()
        return recovery

    @property
    def complete(self) -> bool:
        """Every role has a process (a failed start may not have started the sim)."""
        names = {p.name for p in self.run.processes}
        return all(ENTRY_POINTS[role] in names for role in ('sim', 'observer', 'controller'))

    def reset(self) -> Recovery:
        """Every node killed and started again with its command line: observer and
        controller first, the sim once their subscriptions are in the graph (a real-time sim
        integrates the open-loop unstable vehicle from its first tick)."""
        processes = list(self.run.processes)
        for process in processes:
            if process.process.poll() is None:
                process.process.kill()
            process.process.wait()
        sim = self.process('sim')
        for process in processes:
            if process is not sim:
                self._respawn(process)
        graph = self.run.session.wait(self._answerers_subscribed, GRAPH_TIMEOUT)
        self._respawn(sim)
        recovery = Recovery('reset', time.monotonic())
        if graph:
            recovery.notes.append(f'observer and controller not in the graph: {graph}')
        self.wait(recovery, LOOP_START_TIMEOUT)
        self.resets.append(recovery)
        return recovery

    def _answerers_subscribed(self) -> bool:
        needs = {'/depth': 'auv_observer', '/state_estimate': 'auv_controller'}
        return all(any(info.node_name == node for info in
                       self.monitor.get_subscriptions_info_by_topic(topic))
                   for topic, node in needs.items())

    def _respawn(self, old: NodeProcess) -> NodeProcess:
        """`old` (ended) replaced by the same command line, logging to a file of its own."""
        self.exited.append(old.output())
        self.restarts += 1
        new = spawn(old.name, list(old.process.args),
                    self.log_dir / f'{old.name}.restart{self.restarts}.log', self.run.env)
        self.run.processes[self.run.processes.index(old)] = new
        return new

    def process(self, role: str) -> NodeProcess:
        return next(p for p in self.run.processes if p.name == ENTRY_POINTS[role])

    def wait(self, recovery: Recovery, timeout: float = FAULT_TIMEOUT) -> bool:
        """Until `recovery` is settled (looked at every ASSESS_PERIOD s: the times come from
        the arrivals, not from when this looks) or `timeout`."""
        next_look = time.monotonic()

        def settled_now() -> bool:
            nonlocal next_look
            if time.monotonic() < next_look:
                return False
            next_look = time.monotonic() + ASSESS_PERIOD
            return assess(self.monitor, recovery)
        self.settled = self.run.wait(settled_now, timeout, f'recovery from {recovery.fault}')
        if not self.settled:
            recovery.notes.append(str(self.run.outcome.failed))
            self.run.outcome.failed = None          # measure the next fault all the same
        return self.settled

    def pause(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        self.run.session.wait(lambda: time.monotonic() >= end)

    def stop_and_continue(self, role: str) -> Recovery:
        """SIGSTOP for STOP_SECONDS, then SIGCONT."""
        pid = self.process(role).process.pid
        os.kill(pid, signal.SIGSTOP)
        self.pause(STOP_SECONDS)
        os.kill(pid, signal.SIGCONT)
        return Recovery(f'stop {role}', time.monotonic())

    def kill_and_restart(self, role: str) -> Recovery:
        """SIGKILL, then the same command line again (a log of its own)."""
        old = self.process(role)
        old.process.kill()
        old.process.wait()
        self._respawn(old)
        return Recovery(f'kill {role}', time.monotonic())

    def inject(self, kind: str, role: str) -> Recovery:
        recovery = (self.stop_and_continue if kind == 'stop' else self.kill_and_restart)(role)
        self.wait(recovery)
        return recovery

    def logs(self) -> list[str]:
        return self.exited + [p.output() for p in self.run.processes]
