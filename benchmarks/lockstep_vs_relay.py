"""Lockstep step time of the suite against a bare three-hop DDS relay, in the same run.

Suite: auv_sim_node, auv_observer_node (luenberger) and auv_controller_node (lqr) from their
entry points with config/lockstep.yaml, started and stopped by auv_tools.run as the demo and
the campaign run them, for 60 s of vehicle time at 100 Hz. Relay: benchmarks/relay_nodes.py
a, b, c (same message types, QoS SUITE_QOS, SingleThreadedExecutor, three processes, no
computation). Both are watched by the same in-process monitor (auv_tools.monitor.LoopMonitor:
ground_truth, state_estimate, stern_plane, stern_plane_cmd), whose receipt times of the
samples at t = 1 s and t = 60 s give the wall time per step. The CPU time each process uses
over that window is reported too.
"""

from __future__ import annotations

import argparse
import signal
import statistics
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from auv_tools.launching import NodeProcess, isolate_this_process
from auv_tools.run import LoopRun, LoopSpec, Session, first_exit
from bench_common import (TimedMonitor, cpu_seconds, load_average, print_machine_info,
                          print_table, start_relay)

HERE = Path(__file__).resolve().parent
PERIOD_NS = 10_000_000                       # 100 Hz


@dataclass
class RunResult:
    ms_per_step: float
    median_interval_ms: float
    cpu_ms_per_step: dict[str, float]
    exit_codes: dict[str, int]
    notes: list[str] = field(default_factory=list)


def drive(session: Session, processes: list[NodeProcess], monitor: TimedMonitor,
          start_ns: int, end_ns: int, wall_timeout: float) -> tuple[float, dict[str, float]]:
    """Spin the monitor until the sample stamped end_ns has arrived; returns ms per step and
    each process's CPU ms per step between the receipts of start_ns and end_ns."""
    cpu_start: dict[str, float] = {}

    def reached_end() -> bool:
        if not cpu_start and monitor.latest_truth_ns >= start_ns:
            cpu_start.update({p.name: cpu_seconds(p.process.pid) for p in processes})
            cpu_start['monitor'] = cpu_seconds()
        return monitor.latest_truth_ns >= end_ns
    problem = session.wait(reached_end, wall_timeout, lambda: first_exit(processes))
    if problem:
        raise RuntimeError(f'no sample at t = {end_ns * 1e-9:g} s: {problem}')
    cpu_end = {p.name: cpu_seconds(p.process.pid) for p in processes}
    cpu_end['monitor'] = cpu_seconds()
    first, last = monitor.window(start_ns, end_ns)
    steps = (last - first) // PERIOD_NS
    cpu = {name: (cpu_end[name] - cpu_start[name]) * 1e3 / steps for name in cpu_end}
    return monitor.ms_per_step(start_ns, end_ns, PERIOD_NS), cpu


def suite_spec(executor: str) -> LoopSpec:
    """sim, observer, controller with config/lockstep.yaml: from their entry points, or with
    --executor events through events_executor_trial.py (same parameters). No end_time: the
    run ends when the monitor has the window's last sample."""
    commands = {} if executor == 'single' else {
        role: [sys.executable, str(HERE / 'events_executor_trial.py'), role]
        for role in ('sim', 'observer', 'controller')}
    return LoopSpec(controller='lqr', observer='luenberger', duration=None, commands=commands)


def run(kind: str, duration: float, skip: float, log_dir: Path, wall_timeout: float,
        executor_kind: str = 'single') -> RunResult:
    """One run: kind is suite, relay or bare (the relay without the suite-like extras)."""
    start_ns, end_ns = round(skip * 1e9), round(duration * 1e9)
    steps = end_ns // PERIOD_NS + 100         # the relay runs 1 s past the window
    notes: list[str] = []
    if kind == 'suite':
        with LoopRun(suite_spec(executor_kind), log_dir, watch=True) as loop:
            monitor = loop.add(TimedMonitor)
            loop.start()
            ms, cpu = drive(loop.session, loop.processes, monitor, start_ns, end_ns,
                            wall_timeout)
            median = monitor.median_interval_ms(start_ns, end_ns, PERIOD_NS)
        outcome = loop.outcome
        codes = outcome.exit_codes
        notes.append(f'monitor received '
                     f'{monitor.fraction_received(start_ns, end_ns, PERIOD_NS):.1%} of samples')
        notes.append(f'sim lockstep misses {outcome.sim_status.get("misses", "?")} (its last '
                     '/diagnostics)')
        return RunResult(ms, median, cpu, codes, notes)
    session = Session()
    monitor = session.add(TimedMonitor, namespace='/relay')
    processes: list[NodeProcess] = []
    try:
        processes = [start_relay(role, log_dir, steps=steps, bare=kind == 'bare',
                                 executor=executor_kind) for role in 'abc']
        ms, cpu = drive(session, processes, monitor, start_ns, end_ns, wall_timeout)
        median = monitor.median_interval_ms(start_ns, end_ns, PERIOD_NS)
        notes.append(f'monitor received '
                     f'{monitor.fraction_received(start_ns, end_ns, PERIOD_NS):.1%} of samples')
    finally:
        codes = stop_relay(processes, session)
        session.close()
    return RunResult(ms, median, cpu, codes, notes)


def stop_relay(processes: list[NodeProcess], session: Session) -> dict[str, int]:
    """The relay nodes exit by themselves after the last step; SIGINT only if they do not."""
    session.wait(lambda: all(p.process.poll() is not None for p in processes), 5.0)
    return {process.name: process.stop() for process in processes}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeat', type=int, default=3, help='runs of each kind (default 3)')
    parser.add_argument('--duration', type=float, default=60.0,
                        help='vehicle time (s) of a run, end of the window (default 60)')
    parser.add_argument('--skip', type=float, default=1.0,
                        help='start of the window (s vehicle time; default 1)')
    parser.add_argument('--warmup', type=float, default=10.0,
                        help='vehicle time (s) of a suite run made first and not counted '
                             '(start-up effects: page cache, DDS segments); 0: none')
    parser.add_argument('--no-bare', action='store_true',
                        help='skip the bare relay (no suite-like extra subscriptions)')
    parser.add_argument('--executor', choices=['single', 'events'], default='single',
                        help='single: SingleThreadedExecutor, the suite from its entry points '
                             '(the benchmark); events: an experiment, every node (suite and '
                             'relay) on rclpy.experimental.EventsExecutor')
    parser.add_argument('--wall-timeout', type=float, default=600.0)
    parser.add_argument('--log-dir', type=Path, default=None)
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    domain = isolate_this_process()
    log_root = args.log_dir or Path(tempfile.mkdtemp(prefix='auv_bench_lockstep_'))
    kinds = ['suite', 'relay'] + ([] if args.no_bare else ['bare'])
    print(f'lockstep vs relay on ROS_DOMAIN_ID {domain}; window t = {args.skip:g} .. '
          f'{args.duration:g} s at 100 Hz ({round((args.duration - args.skip) * 100)} steps); '
          f'{args.repeat} repeats of {", ".join(kinds)}; logs in {log_root}')
    if args.executor == 'events':
        print('EXPERIMENT --executor events: every node on rclpy.experimental.EventsExecutor '
              '(suite through benchmarks/events_executor_trial.py, not its entry points)')
    print('monitor: auv_tools.monitor.LoopMonitor in this process (SingleThreadedExecutor, '
          'spin_once 0.1 s) subscribes ground_truth, state_estimate, stern_plane and '
          'stern_plane_cmd in every run (suite and relay); ms/step = (receipt of t_end - '
          'receipt of t_start) / steps')
    print('relay: a publishes Clock, PointStamped, Imu, Odometry, JointState per step; '
          'b: PointStamped -> Odometry; c: Odometry -> JointState -> a. "relay" has the '
          "suite's extra subscriptions (b: imu, stern_plane_cmd, /clock; c: depth_setpoint, "
          '/clock) with empty callbacks; "bare" has only the relayed ones')
    print('machine:')
    print_machine_info()
    results: dict[str, list[RunResult]] = {kind: [] for kind in kinds}
    if args.warmup > 0:
        warm = run('suite', args.warmup, min(args.skip, args.warmup / 2), log_root / 'warmup',
                   args.wall_timeout, args.executor)
        print(f'  warm-up suite run ({args.warmup:g} s, not counted): '
              f'{warm.ms_per_step:.3f} ms/step (median step {warm.median_interval_ms:.3f})',
              flush=True)
    for index in range(args.repeat):
        for kind in kinds:
            log_dir = log_root / f'{index + 1}_{kind}'
            result = run(kind, args.duration, args.skip, log_dir, args.wall_timeout,
                         args.executor)
            results[kind].append(result)
            cpu = ', '.join(f'{n} {v:.3f}' for n, v in result.cpu_ms_per_step.items())
            print(f'  run {index + 1} {kind:<5}: {result.ms_per_step:.3f} ms/step (median step '
                  f'{result.median_interval_ms:.3f}); CPU ms/step '
                  f'{cpu}; exit codes {result.exit_codes}'
                  + ''.join(f'; {n}' for n in result.notes) + f'; load {load_average()}',
                  flush=True)
    print_results(results, kinds, args.repeat)
    unclean = [(k, r.exit_codes) for k in kinds for r in results[k]
               if any(c != 0 for c in r.exit_codes.values())]
    if unclean:
        print(f'unclean exits: {unclean}', file=sys.stderr)
    return 1 if unclean else 0


def print_results(results: dict[str, list[RunResult]], kinds: list[str], repeat: int) -> None:
    header = ['run', 'suite ms/step', 'relay ms/step', 'suite/relay']
    if 'bare' in kinds:
        header += ['bare relay ms/step', 'suite/bare']
    rows = []

    def row(label: str, suite: float, relay: float, bare: float | None) -> list[str]:
        cells = [label, f'{suite:.3f}', f'{relay:.3f}', f'{suite / relay:.2f}']
        if bare is not None:
            cells += [f'{bare:.3f}', f'{suite / bare:.2f}']
        return cells
    series = {k: [r.ms_per_step for r in results[k]] for k in kinds}
    bare = series.get('bare')
    for i in range(repeat):
        rows.append(row(str(i + 1), series['suite'][i], series['relay'][i],
                        bare[i] if bare else None))
    ratios = [s / r for s, r in zip(series['suite'], series['relay'])]
    median = {k: statistics.median(v) for k, v in series.items()}
    rows.append(row('median', median['suite'], median['relay'], median.get('bare')))
    rows[-1][3] = f'{statistics.median(ratios):.2f}'
    spread = ['min-max'] + [f'{min(series[k]):.3f}-{max(series[k]):.3f}' for k in
                            ['suite', 'relay']] + [f'{min(ratios):.2f}-{max(ratios):.2f}']
    if bare:
        bare_ratios = [s / b for s, b in zip(series['suite'], bare)]
        rows[-1][5] = f'{statistics.median(bare_ratios):.2f}'
        spread += [f'{min(bare):.3f}-{max(bare):.3f}',
                   f'{min(bare_ratios):.2f}-{max(bare_ratios):.2f}']
    rows.append(spread)
    print()
    print_table(header, rows)
    print()
    roles = ['sim / a', 'observer / b', 'controller / c', 'monitor']
    cpu_rows = []
    for kind in kinds:
        names = list(results[kind][0].cpu_ms_per_step)
        medians = [statistics.median(r.cpu_ms_per_step[n] for r in results[kind])
                   for n in names]
        totals = [sum(r.cpu_ms_per_step.values()) for r in results[kind]]
        cpu_rows.append([kind] + [f'{v:.3f}' for v in medians]
                        + [f'{statistics.median(totals):.3f}'])
    print('CPU time (user + system, all threads) per step over the window, median of runs:')
    print_table(['CPU ms/step', *roles, 'total'], cpu_rows)
    robust = {k: [r.median_interval_ms for r in results[k]] for k in kinds}
    robust_ratios = [s / r for s, r in zip(robust['suite'], robust['relay'])]
    print(f'\nmedian per-step interval (less sensitive to load bursts): suite '
          f'{statistics.median(robust["suite"]):.3f} ms, relay '
          f'{statistics.median(robust["relay"]):.3f} ms'
          + (f', bare {statistics.median(robust["bare"]):.3f} ms' if 'bare' in robust else '')
          + f'; suite/relay {statistics.median(robust_ratios):.2f} '
          f'({min(robust_ratios):.2f}-{max(robust_ratios):.2f})')
    verdict = 'met' if statistics.median(ratios) <= 1.5 else 'NOT met'
    print(f'\ngoal suite/relay <= 1.5: {verdict} (median {statistics.median(ratios):.2f})')


if __name__ == '__main__':
    raise SystemExit(main())
