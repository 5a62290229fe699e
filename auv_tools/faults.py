"""Faults of single nodes of the running loop (issue 9), shared by tests/test_faults.py (which
asserts bounds) and benchmarks/recovery_times.py (which measures without asserting): each node
killed with SIGKILL and started again with the same command line, or stopped with SIGSTOP for
STOP_SECONDS and continued, in real time and in lockstep.

Recovery is timed from the moment the fault ends (SIGCONT sent, or the replacement process
spawned), from the samples a monitor of this process receives, judged by their stamps:
- resumed: RESUME_SAMPLES ground_truth samples taken after the fault have each been answered by
  a stern_plane_cmd with its stamp (the loop runs again on new data);
- settled: SETTLE_WINDOW s of ground_truth samples taken after the fault, every one with
  |z| < DEPTH_TOLERANCE, every state_estimate of the window within ESTIMATE_TOLERANCE of the
  depth of its sample, and at least SETTLE_ANSWERS of them answered (never before resumed).
Real time: "taken after the fault" is a stamp after the wall clock (CLOCK_REALTIME, the nodes'
clock) at the end of the fault, and the times are stamps minus that clock: the monitor's
arrivals lag the loop on a loaded machine (its reliable keep-last-1000 queues deliver a
backlog: 34 s behind measured at a load of 12 on 2 cores), so arrival times would count
samples from before the fault as recovered and add the monitor's lag to every time. Not every
sample is answered there either: the observer's and the controller's best-effort keep-last-1
inputs skip samples whenever they are late (20-40 % answered at that load), so a rule that
needs an unbroken run of answered samples never holds although the vehicle is at rest.
Lockstep: every sample is answered, the stamps restart with a restarted sim, so "after the
fault" is an arrival after it and the times are arrival times of the answers.
A lockstep sim that is restarted starts its run again at t = 0 (x0 = [1, 0, 0, 0]). A loop
that does not recover (a real-time vehicle lost while a node restarts: the sim then
integrates no more) is reset: every node started again, the sim last.

Layer 4 (auv_tools): rclpy, auv_ros and auv_tools.launching / monitor / run; no pytest."""

from __future__ import annotations

import os
import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from auv_model.params import declared_parameters
from auv_model.process import ProcessPolicy, apply_process_policy, thread_ids
from auv_observer_node.parameters import PARAMETER_GROUPS as OBSERVER_GROUPS
from auv_ros.messages import odometry_to_state, stamp_to_ns
from auv_tools.launching import NodeProcess, spawn, start_node
from auv_tools.monitor import LoopMonitor, Series
from auv_tools.run import ENTRY_POINTS, LoopRun, LoopSpec, ros_arguments

STOP_SECONDS = 2.0
DEPTH_TOLERANCE = 0.05        # m, |z - 0|
ESTIMATE_TOLERANCE = 0.05     # m, |z - z_hat|
SETTLE_WINDOW = 1.0           # s of vehicle time
RESUME_SAMPLES = 10           # answered samples
SETTLE_ANSWERS = 3            # answered samples within a settled window at least
LOOP_START_TIMEOUT = 60.0     # s of wall time for the loop to settle after its start
FAULT_TIMEOUT = 70.0          # s of wall time to wait for a recovery before giving up
GRAPH_TIMEOUT = 30.0          # s for restarted nodes' subscriptions to appear in the graph
ASSESS_PERIOD = 0.25          # s of wall time between looks at what arrived
FAULTS = [(kind, role) for kind in ('stop', 'kill')
          for role in ('controller', 'observer', 'sim')]


@contextmanager
def realtime_scheduling(priority: int) -> Iterator[str]:
    """Every thread of this process (and the threads it starts meanwhile) under SCHED_FIFO at
    `priority` (0: unchanged) inside the block, normal scheduling again after it; yields what
    was done (auv_model.process). For a monitor that must keep up with a real-time loop on a
    loaded machine: with normal scheduling at a load of 12-25 on 2 cores a monitor of this
    process fell 27-76 s behind the loop it watched (its reliable queues deliver the backlog),
    and took in 10 samples a second of the sim's 100."""
    if priority <= 0:
        yield 'process scheduling unchanged'
        return
    outcome = apply_process_policy(ProcessPolicy(realtime_priority=priority))
    try:
        yield outcome
    finally:
        if hasattr(os, 'sched_setscheduler'):
            for tid in thread_ids():
                try:
                    os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                except OSError:          # a thread that ended meanwhile
                    pass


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
    cleared_stamp_ns: int = 0               # the nodes' real-time clock then (time.time_ns)
    resumed: float | None = None            # s after `cleared`
    settled: float | None = None            # s after `cleared`
    notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        def show(value: float | None) -> str:
            return 'never' if value is None else f'{value:.2f} s'
        notes = f' ({"; ".join(self.notes)})' if self.notes else ''
        return f'{self.fault}: resumed {show(self.resumed)}, settled {show(self.settled)}{notes}'


def assess(monitor: ArrivalMonitor, recovery: Recovery, realtime: bool) -> bool:
    """Fill in `recovery` from the samples taken after the fault (module docstring); True
    once settled."""
    if realtime:
        def after(series: Series) -> list[Arrival]:
            return sorted((a for a in monitor.since(series, recovery.cleared)
                           if a.stamp_ns > recovery.cleared_stamp_ns),
                          key=lambda a: a.stamp_ns)
    else:
        def after(series: Series) -> list[Arrival]:
            return monitor.since(series, recovery.cleared)
    truth = after(monitor.truth)
    answered: dict[int, float] = {}            # stamp -> arrival of its first command
    for command in after(monitor.command):
        answered.setdefault(command.stamp_ns, command.time)

    def elapsed(stamp_ns: int) -> float:
        """s from the end of the fault: real time, to the sample stamped `stamp_ns` (the
        nodes' clock; its answer follows within the loop's latency); lockstep, to the arrival
        of its answer."""
        if realtime:
            return (stamp_ns - recovery.cleared_stamp_ns) * 1e-9
        return answered[stamp_ns] - recovery.cleared

    if recovery.resumed is None:
        answers = [s.stamp_ns for s in truth if s.stamp_ns in answered]
        if len(answers) < RESUME_SAMPLES:
            return False
        recovery.resumed = elapsed(answers[RESUME_SAMPLES - 1])
    estimated = {a.stamp_ns: a.value[0] for a in after(monitor.estimate)}
    window_ns = round(SETTLE_WINDOW * 1e9)
    start = 0                  # the first sample of the current run of good samples
    answers: list[int] = []    # the answered samples of the run
    for index, sample in enumerate(truth):
        depth = sample.value[0]
        good = abs(depth) < DEPTH_TOLERANCE and abs(
            estimated.get(sample.stamp_ns, depth) - depth) < ESTIMATE_TOLERANCE
        if not good or sample.stamp_ns < truth[start].stamp_ns:    # a time jump: restart
            start, answers = index + 1, []
            continue
        if sample.stamp_ns in answered:
            answers.append(sample.stamp_ns)
        if sample.stamp_ns - truth[start].stamp_ns >= window_ns \
                and len(answers) >= SETTLE_ANSWERS \
                and any(truth[i].stamp_ns in estimated for i in range(start, index + 1)):
            recovery.settled = max(recovery.resumed, elapsed(answers[0]))
            return True
    return False


class FaultyLoop:
    """A running loop, its monitor, and the faults."""

    def __init__(self, lockstep: bool, log_dir: Path, realtime_priority: int = 0,
                 observer: str | None = None) -> None:
        """`realtime_priority` > 0: the three nodes (and their replacements, started with the
        same command line) under SCHED_FIFO at that priority, where the OS allows it;
        `observer`: the observer node's observer (None: the node's own default, the loop a
        user starts; LoopSpec would pass its own)."""
        if observer is None:
            observer = str(declared_parameters(OBSERVER_GROUPS)['observer'].default)
        priority = {'realtime_priority': realtime_priority} if realtime_priority else {}
        self.run = LoopRun(LoopSpec(duration=None, lockstep=lockstep, sim=priority,
                                    observer=observer,
                                    observer_params=priority, controller_params=priority),
                           log_dir)
        self.realtime_priority = realtime_priority
        self.monitor: ArrivalMonitor = self.run.add(ArrivalMonitor)
        self.lockstep = lockstep
        self.log_dir = log_dir
        self.restarts = 0
        self.exited: list[str] = []           # logs of processes that ended, for the checks
        self.settled = False                  # the last wait ended settled
        self.resets: list[Recovery] = []

    def start(self) -> Recovery:
        """As auv_tools.run starts a loop; reset once if it starts but does not settle."""
        recovery = Recovery('start', time.monotonic(), time.time_ns())
        self.resets.append(recovery)
        if not self.run.start():
            recovery.notes.append(str(self.run.outcome.failed))
            self.run.outcome.failed = None
            if not self._start_missing_sim():
                return recovery
        if not self.wait(recovery, LOOP_START_TIMEOUT):
            self.reset()
        return recovery

    def _start_missing_sim(self) -> bool:
        """A lockstep start whose gate (the observer's and controller's answers matched by the
        monitor) timed out before the sim was started: wait GRAPH_TIMEOUT s more, then start
        the sim as the run would have (the nodes took 13-20 s to start at a load of 20-24);
        True if the loop has every role now."""
        if self.complete or ENTRY_POINTS['sim'] in {p.name for p in self.run.processes}:
            return self.complete
        spec, run = self.run.spec, self.run
        problem = run.session.wait(run._answers_matched, GRAPH_TIMEOUT)
        if problem:
            return False
        run.processes.append(start_node(
            ENTRY_POINTS['sim'], spec.node_parameters('sim', run._audience(), True), {},
            run.log_dir, spec.params_file('sim'), ros_arguments(namespace=spec.namespace)[1:],
            run.env))
        return self.complete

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
        sim = next((p for p in processes if p.name == ENTRY_POINTS['sim']), None)
        for process in processes:
            if process is not sim:
                self._respawn(process)
        graph = self.run.session.wait(self._answerers_subscribed, GRAPH_TIMEOUT)
        if sim is None:                      # a start that never got to the sim
            self._start_missing_sim()
        else:
            self._respawn(sim)
        recovery = Recovery('reset', time.monotonic(), time.time_ns())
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
            return assess(self.monitor, recovery, not self.lockstep)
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
        return Recovery(f'stop {role}', time.monotonic(), time.time_ns())

    def kill_and_restart(self, role: str) -> Recovery:
        """SIGKILL, then the same command line again (a log of its own)."""
        old = self.process(role)
        old.process.kill()
        old.process.wait()
        self._respawn(old)
        return Recovery(f'kill {role}', time.monotonic(), time.time_ns())

    def inject(self, kind: str, role: str) -> Recovery:
        recovery = (self.stop_and_continue if kind == 'stop' else self.kill_and_restart)(role)
        self.wait(recovery)
        return recovery

    def logs(self) -> list[str]:
        return self.exited + [p.output() for p in self.run.processes]

    def fifo_applied(self) -> bool:
        """Every running node logged that it runs under SCHED_FIFO at realtime_priority."""
        line = f'SCHED_FIFO priority {self.realtime_priority} on'
        return self.realtime_priority > 0 and all(line in p.output()
                                                  for p in self.run.processes)
