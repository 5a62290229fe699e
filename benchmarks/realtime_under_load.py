"""The real-time loop under load, beside the bare relay under the same load.

Needs stress-ng (Debian package: `apt-get install -y stress-ng`); without it the script says so
and exits 0 without measuring.

For each load factor f (default 1, 2 and 4) the machine is loaded with f x nproc stress-ng CPU
workers plus f other real-time loops (the suite's three nodes with their default parameters, each
loop on a ROS domain of its own), as in issue 9's reproduction. Under that load, one after the
other, each in a fresh process on a private domain:
- relay: benchmarks/relay_nodes.py --realtime, hop a in that process in place of the sim, b and
  c as processes, with the suite's real-time input QoS (best effort, keep-last 1);
- loop: auv_sim in that process (the entry point's SimNode), auv_observer_node (--observer)
  and auv_controller_node (--controller) from their entry points (by default the observer and
  the law the nodes declare as their defaults), default parameters otherwise, real time, from
  the sim's default initial state (1 m depth error), as auv_tools.run starts it.
With --realtime-priority N both runs are repeated with every thread of the measuring process and
of its node processes under SCHED_FIFO N (auv_model.process.apply_process_policy, applied to
the measuring process before it starts the nodes, which inherit it, and to each node process
again once started, as the nodes' `realtime_priority` parameter would), --cpu-affinity
likewise.

Per run, from the first command (answer) on, after --skip s, for --seconds s of wall time: the
latency of the commands (receipt at the sim, or hop a, minus their stamp, which is the stamp
of the sample they answer), missed periods (periods that ended without a newer command),
overruns (ticks more than 1.5 periods after the previous one), the vehicle time the sim
integrated per second of wall time and, for the loop, whether it converged: |z| < 0.02 m (the
2 % band of the initial 1 m error) over the last CONVERGED_WINDOW s, sampled at every spin of
the sim's executor. The load is the mean number of runnable tasks (/proc/loadavg, sampled
every 0.5 s during the runs) and the 1-minute load average at the end of the level. The
results are also written to results.json in the log directory.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from auv_controller_node.parameters import CONTROLLER_NODE_PARAMETERS
from auv_model.params import ParamSpec
from auv_model.process import ProcessPolicy, apply_process_policy, format_cpu_list
from auv_observer_node.parameters import OBSERVER_NODE_PARAMETERS
from auv_tools.launching import NodeProcess, isolate_this_process
from auv_tools.run import LoopRun, LoopSpec, Session, first_exit
from bench_common import (cpu_seconds, print_machine_info, print_table, start_background_loop,
                          start_cpu_stress, start_relay, stop_processes, stress_ng_path)
from realtime_latency import stop_all
from relay_nodes import RealtimeHopA

HERE = Path(__file__).resolve()
CONVERGED_BAND = 0.02          # m: 2 % of the initial 1 m depth error (the README's band)
CONVERGED_WINDOW = 5.0         # s of wall time at the end of a run that must stay in the band
START_TIMEOUT = 30.0           # s of wall time for the first command under load
RESULT_PREFIX = 'RESULT '
NAN = float('nan')
# s measured per run by default. In lockstep (auv_tools.core_loop.run_core_loop, 40 s, the
# nodes' defaults: kalman and lqr, the real fin, sensor noise) |z| stays below the band from
# 9.1 s of vehicle time on (0.0101 m at most over 10-15 s, 0.0030 over 15-20 s); the window
# ends 1 s (skip) + 20 s after the first command, so its last 5 s begin about 16 s in: 7 s of
# margin for a loop slowed by its latency.
DEFAULT_SECONDS = 20.0


def declared_default(specs: tuple[ParamSpec, ...], name: str) -> str:
    """The default a node declares for its parameter `name`."""
    return str(next(spec.default for spec in specs if spec.name == name))


DEFAULT_OBSERVER = declared_default(OBSERVER_NODE_PARAMETERS, 'observer')
DEFAULT_CONTROLLER = declared_default(CONTROLLER_NODE_PARAMETERS, 'controller')


@dataclass
class RunResult:
    """One run under one load (what an episode process reports, as JSON)."""

    kind: str                                   # relay or loop
    policy: str = 'normal'                      # the scheduling it ran under
    commands: int = 0
    latency_ms: list[float] = field(default_factory=lambda: [NAN] * 3)   # p50, p99, max
    missed: int = 0
    periods: int = 0
    overruns: int | None = None                 # None: the sim does not count them
    vehicle_per_wall: float | None = None       # vehicle s integrated per wall s (loop only)
    max_abs_depth: float | None = None          # m, over the window (loop only)
    final_abs_depth: float | None = None        # m, max over the last CONVERGED_WINDOW s
    lost: str | None = None                     # the sim's plant left its plausible range
    cpu_ms_per_period: dict[str, float] = field(default_factory=dict)
    policy_reports: list[str] = field(default_factory=list)
    failed: str | None = None

    @property
    def converged(self) -> bool | None:
        if self.kind != 'loop' or self.final_abs_depth is None:
            return None
        return self.lost is None and self.final_abs_depth < CONVERGED_BAND


# --- one run (in its own process) -------------------------------------------------------------
def measure(spin: Callable[[Callable[[], bool], float], str | None], sim, processes:
            list[NodeProcess], seconds: float, skip: float, result: RunResult,
            depth: Callable[[], float] | None = None) -> None:
    """Spin until the first command, then `skip` s, then `seconds` s, sampling `depth` (the
    plant's z) at every spin; fill `result` from the sim's (or hop a's) counters."""
    timing, schedule = sim.command_timing, sim.schedule
    problem = spin(lambda: bool(timing.latencies_ns), START_TIMEOUT)
    if problem:
        result.failed = f'no command within {START_TIMEOUT:g} s: {problem}'
        return
    spin(lambda: False, skip)
    start = dict(index=len(timing.latencies_ns), missed=timing.periods_without_command,
                 step=schedule.step, overruns=getattr(schedule, 'overruns', None),
                 vehicle_ns=sim.sample_time_ns() if hasattr(sim, 'sample_time_ns') else None,
                 wall=time.monotonic())
    cpu_start = {p.name: cpu_seconds(p.process.pid) for p in processes}
    cpu_start['this process'] = cpu_seconds()
    trace: list[tuple[float, float]] = []

    def sample() -> bool:
        if depth is not None:
            trace.append((time.monotonic(), abs(depth())))
        return False
    problem = spin(sample, seconds)
    wall = time.monotonic() - start['wall']
    periods = schedule.step - start['step']
    result.cpu_ms_per_period = {
        name: (cpu_seconds(pid) - cpu_start[name]) * 1e3 / max(periods, 1)
        for name, pid in [*((p.name, p.process.pid) for p in processes),
                          ('this process', 'self')]}
    latencies = np.array(list(timing.latencies_ns)[start['index']:], dtype=float) * 1e-6
    result.commands = len(latencies)
    if len(latencies):
        result.latency_ms = [float(v) for v in (*np.percentile(latencies, [50, 99]),
                                                latencies.max())]
    result.missed = timing.periods_without_command - start['missed']
    result.periods = periods
    if start['overruns'] is not None:
        result.overruns = schedule.overruns - start['overruns']
    if start['vehicle_ns'] is not None and depth is not None:
        result.vehicle_per_wall = (sim.sample_time_ns() - start['vehicle_ns']) * 1e-9 / wall
    if trace:
        result.max_abs_depth = max(z for _, z in trace)
        end = trace[-1][0] - CONVERGED_WINDOW
        result.final_abs_depth = max(z for t, z in trace if t >= end)
    if problem and not problem.startswith('not met'):
        result.failed = problem


def apply_policy(policy: ProcessPolicy, processes: list[NodeProcess],
                 this_process: bool = False) -> list[str]:
    """The policy on each node process (every thread of each) and, with `this_process`, on
    this one (before it starts the nodes: they inherit it, and start up under it)."""
    if policy == ProcessPolicy():
        return []
    targets = [('this process', 0)] if this_process else []
    return [f'{name}: {apply_process_policy(policy, pid)}' for name, pid in
            [*targets, *((p.name, p.process.pid) for p in processes)]]


def run_episode(kind: str, seconds: float, skip: float, policy: ProcessPolicy,
                log_dir: Path, observer: str = DEFAULT_OBSERVER,
                controller: str = DEFAULT_CONTROLLER) -> RunResult:
    """One run of `kind` (relay or loop; the loop with `observer` and `controller`) on a
    private domain of this process."""
    isolate_this_process()
    result = RunResult(kind, policy='normal' if policy == ProcessPolicy() else describe(policy))
    reports = apply_policy(policy, [], this_process=True)

    def spin_with(session: Session, processes: list[NodeProcess]):
        return lambda condition, timeout: session.wait(condition, timeout,
                                                       lambda: first_exit(processes))
    if kind == 'relay':
        session = Session()
        hop = session.add(RealtimeHopA, realtime_input_qos=True, namespace='/relay')
        processes = [start_relay(role, log_dir, realtime=True,
                                 extra_args=['--realtime-input-qos']) for role in 'bc']
        result.policy_reports = reports + apply_policy(policy, processes)
        try:
            measure(spin_with(session, processes), hop, processes, seconds, skip, result)
        finally:
            hop.report()
            stop_all(processes, session)
            session.close()
        return result
    spec = LoopSpec(controller=controller, observer=observer, duration=None, lockstep=False,
                    in_process=frozenset({'sim'}))
    with LoopRun(spec, log_dir) as loop:
        if not loop.start():
            result.failed = loop.outcome.failed
            return result
        sim = loop.nodes['sim']
        result.policy_reports = reports + apply_policy(policy, loop.processes)
        measure(spin_with(loop.session, loop.processes), sim, loop.processes, seconds, skip,
                result, depth=lambda: sim.plant.state[0])
        result.lost = getattr(sim.plant, 'lost', None)
    return result


def describe(policy: ProcessPolicy) -> str:
    parts = [f'SCHED_FIFO {policy.realtime_priority}'] if policy.realtime_priority else []
    if policy.cpus is not None:
        parts.append(f'CPUs {format_cpu_list(policy.cpus)}')
    return ', '.join(parts)


# --- the levels (this process) ---------------------------------------------------------------
@dataclass
class LevelResult:
    factor: int
    workers: int
    loops: int
    runnable: float = NAN                     # mean runnable tasks during the runs
    load_average: float = NAN                 # 1-minute load average at the end of the level
    runs: list[RunResult] = field(default_factory=list)


def runnable_tasks() -> int:
    """Runnable tasks on the machine now (the 4th field of /proc/loadavg, before the '/')."""
    with open('/proc/loadavg') as handle:
        return int(handle.read().split()[3].split('/')[0])


def episode_process(kind: str, args: argparse.Namespace, policy: ProcessPolicy,
                    log_dir: Path, samples: list[int]) -> RunResult:
    """Run one episode in a fresh process (a clean rclpy, and a policy that ends with it),
    sampling the runnable tasks every 0.5 s meanwhile."""
    log_dir.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, str(HERE), '--episode', kind, '--seconds', str(args.seconds),
               '--skip', str(args.skip), '--log-dir', str(log_dir),
               '--observer', args.observer, '--controller', args.controller,
               '--realtime-priority', str(policy.realtime_priority),
               '--cpu-affinity', format_cpu_list(policy.cpus or frozenset())]
    with open(log_dir / 'episode.log', 'w') as log:
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=log, text=True,
                                   cwd=HERE.parent)
        while process.poll() is None:
            samples.append(runnable_tasks())
            time.sleep(0.5)
        output = process.stdout.read()
    lines = [line for line in output.splitlines() if line.startswith(RESULT_PREFIX)]
    if not lines:
        return RunResult(kind, failed=f'episode exited {process.returncode} without a result '
                                      f'(see {log_dir / "episode.log"})')
    values = json.loads(lines[-1][len(RESULT_PREFIX):])
    return RunResult(**values)


def run_level(factor: int, args: argparse.Namespace, policies: list[ProcessPolicy],
              log_root: Path) -> LevelResult:
    cores = len(os.sched_getaffinity(0))
    level = LevelResult(factor, workers=factor * cores, loops=factor)
    log_dir = log_root / f'load{factor}x'
    background: list[NodeProcess] = []
    samples: list[int] = []
    try:
        stress = start_cpu_stress(level.workers, log_dir / 'load')
        background += [stress] if stress else []
        # the nodes' own defaults (no observer or controller named)
        spec = LoopSpec(controller=None, observer=None, lockstep=False, duration=None)
        parameters = {'auv_sim_node': spec.node_parameters('sim', 0),
                      'auv_observer_node': spec.node_parameters('observer', 0),
                      'auv_controller_node': spec.node_parameters('controller', 0)}
        for _ in range(level.loops):
            background += start_background_loop(log_dir / 'load', parameters)[1]
        time.sleep(args.settle)              # the loops start up and the load builds
        for policy in policies:
            for kind in ('relay', 'loop'):
                name = f'{kind}_{policy.realtime_priority}'
                run = episode_process(kind, args, policy, log_dir / name, samples)
                level.runs.append(run)
                print(f'  load {factor}x: {kind} ({run.policy}) done; '
                      f'{run.failed or "ok"}', flush=True)
        level.load_average = os.getloadavg()[0]
        level.runnable = float(np.mean(samples)) if samples else NAN
    finally:
        stop_processes(background)
    return level


def row(level: LevelResult, run: RunResult) -> list[str]:
    def number(value: float | None, digits: int = 2) -> str:
        return 'n/a' if value is None or value != value else f'{value:.{digits}f}'

    p50, p99, worst = run.latency_ms
    converged = {None: '', True: 'yes', False: 'NO'}[run.converged]
    if run.lost:
        converged = f'NO (lost: {run.lost})'
    if run.failed:
        converged = f'failed: {run.failed}'
    depth = '' if run.max_abs_depth is None else \
        f'{run.max_abs_depth:.3g} / {run.final_abs_depth:.3g}'
    return [f'{level.factor}x ({level.workers} cpu + {level.loops} loops)',
            f'{number(level.runnable, 1)} / {number(level.load_average, 1)}',
            run.kind, run.policy, str(run.commands), number(p50), number(p99), number(worst),
            f'{run.missed} / {run.periods}',
            'n/a' if run.overruns is None else str(run.overruns),
            number(run.vehicle_per_wall, 3) if run.kind == 'loop' else '', depth, converged,
            ' / '.join(f'{v:.2f}' for v in run.cpu_ms_per_period.values())]


def ratios(level: LevelResult) -> list[str]:
    """'loop p99 / relay p99' per scheduling policy of the level."""
    lines = []
    by_policy: dict[str, dict[str, RunResult]] = {}
    for run in level.runs:
        by_policy.setdefault(run.policy, {})[run.kind] = run
    for policy, runs in by_policy.items():
        if {'loop', 'relay'} <= runs.keys():
            ratio = runs['loop'].latency_ms[1] / runs['relay'].latency_ms[1]
            verdict = 'no worse than the relay' if ratio <= 1.0 else \
                'WORSE than the relay' if ratio > 1.0 else 'n/a: a run has no latency'
            lines.append(f'load {level.factor}x, {policy}: loop p99 / relay p99 = '
                         f'{ratio:.2f} ({verdict})')
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--loads', type=int, nargs='+', default=[1, 2, 4],
                        help='load factors: f x nproc CPU workers plus f other loops '
                             '(default 1 2 4)')
    parser.add_argument('--seconds', type=float, default=DEFAULT_SECONDS,
                        help=f's of wall time measured per run (default {DEFAULT_SECONDS:g}: '
                             'the default loop stays in the band from 9.1 s on in lockstep)')
    parser.add_argument('--skip', type=float, default=1.0,
                        help='s after the first command left out (default 1)')
    parser.add_argument('--settle', type=float, default=3.0,
                        help='s between starting a level\'s load and its first run (default 3)')
    parser.add_argument('--realtime-priority', type=int, default=0,
                        help='also run relay and loop under SCHED_FIFO at this priority '
                             '(1-99; default 0: normal scheduling only)')
    parser.add_argument('--cpu-affinity', default='',
                        help="with --realtime-priority: also pin them to these CPUs ('0-1')")
    parser.add_argument('--observer', default=DEFAULT_OBSERVER,
                        help=f'the measured loop\'s observer (default {DEFAULT_OBSERVER}, the '
                             'observer node\'s)')
    parser.add_argument('--controller', default=DEFAULT_CONTROLLER,
                        help=f'the measured loop\'s law (default {DEFAULT_CONTROLLER}, the '
                             'controller node\'s)')
    parser.add_argument('--episode', choices=['relay', 'loop'], help=argparse.SUPPRESS)
    parser.add_argument('--log-dir', type=Path, default=None)
    args = parser.parse_args(argv)
    try:
        policy = ProcessPolicy.from_parameters(args.cpu_affinity, args.realtime_priority)
    except ValueError as exc:
        parser.error(str(exc))
    if args.episode:
        result = run_episode(args.episode, args.seconds, args.skip, policy, args.log_dir,
                             args.observer, args.controller)
        print(RESULT_PREFIX + json.dumps(asdict(result)), flush=True)
        return 0
    if stress_ng_path() is None:
        print('realtime_under_load.py needs stress-ng (apt-get install -y stress-ng); '
              'not measured')
        return 0
    log_root = args.log_dir or Path(tempfile.mkdtemp(prefix='auv_bench_load_'))
    policies = [ProcessPolicy()] + ([policy] if policy != ProcessPolicy() else [])
    print(f'real time under load: loads {args.loads} x nproc; loop: observer {args.observer}, '
          f'controller {args.controller}; per run {args.seconds:g} s after the first command '
          f'(+{args.skip:g} s skipped); logs in {log_root}')
    print('machine:')
    print_machine_info()
    levels = [run_level(factor, args, policies, log_root) for factor in args.loads]
    (log_root / 'results.json').write_text(json.dumps([asdict(level) for level in levels],
                                                      indent=1))
    print()
    print_table(['load (stress)', 'runnable / load avg', 'run', 'scheduling', 'commands',
                 'p50 ms', 'p99 ms', 'max ms', 'missed / periods', 'overruns',
                 'vehicle s / wall s', 'max / final |z| m', 'converged',
                 'CPU ms/period (obs or b / ctrl or c / sim or a)'],
                [row(level, run) for level in levels for run in level.runs])
    print()
    for level in levels:
        for line in ratios(level):
            print(line)
    for level in levels:
        for run in level.runs:
            for report in run.policy_reports:
                print(f'load {level.factor}x {run.kind}: {report}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
