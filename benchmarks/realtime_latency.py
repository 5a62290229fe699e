"""Real-time measurement-to-command latency of the closed loop at 100 Hz.

auv_sim runs in this process (auv_sim_node.node.SimNode, the entry point's code, on a private
rclpy Context with a SingleThreadedExecutor spun in the main thread); auv_observer_node
(luenberger) and auv_controller_node (lqr) run as subprocesses from their entry points (the
loop started and stopped by auv_tools.run, the sim `in_process`), with
the default trigger (input) and, for comparison, trigger:=timer. The sim records, per command,
receipt time - header stamp (= the stamp of the measurement it answers) and counts the periods
that ended without a new command; the first second after the first command (discovery) is
left out. For reference, the same is measured on a three-hop relay without computation
(benchmarks/relay_nodes.py --realtime: a in this process in place of the sim, b and c as
subprocesses with the observer's and the controller's subscriptions), which shows the latency
the machine and DDS alone give under the current load.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from auv_tools.launching import NodeProcess, isolate_this_process
from auv_tools.run import LoopRun, LoopSpec, Session, first_exit
from bench_common import cpu_seconds, load_average, print_machine_info, print_table, start_relay
from relay_nodes import RealtimeHopA


@dataclass
class LatencyResult:
    trigger: str
    latencies_ms: np.ndarray
    periods: int
    missed: int
    cpu_ms_per_period: dict[str, float]
    exit_codes: dict[str, int]

    def row(self) -> list[str]:
        p50, p90, p99 = np.percentile(self.latencies_ms, [50, 90, 99])
        cpu = ' / '.join(f'{v:.2f}' for v in self.cpu_ms_per_period.values())
        return [self.trigger, str(len(self.latencies_ms)), f'{p50:.2f}', f'{p90:.2f}',
                f'{p99:.2f}', f'{self.latencies_ms.max():.2f}',
                f'{self.missed} / {self.periods}', cpu]


def run_realtime(trigger: str, steps: int, skip: float, log_dir: Path,
                 profile_path: Path | None = None) -> LatencyResult:
    """One run: `steps` sim periods after the first command, measured after the skip.
    trigger: input or timer (the suite), or relay (the baseline without computation)."""
    loop: LoopRun | None = None
    if trigger == 'relay':
        session = Session()
        sim = session.add(RealtimeHopA, namespace='/relay')
        processes = [start_relay(role, log_dir, realtime=True) for role in 'bc']
    else:
        extra = {} if trigger == 'input' else {'trigger': trigger}
        # real time (lockstep false), the sim's defaults
        loop = LoopRun(LoopSpec(controller='lqr', observer='luenberger', duration=None,
                                lockstep=False, in_process=frozenset({'sim'}),
                                observer_params=extra, controller_params=extra), log_dir)
        loop.start()
        session, sim, processes = loop.session, loop.nodes['sim'], loop.processes
    wall_timeout = 60.0 + 3.0 * steps * sim.period
    profiler = cProfile.Profile() if profile_path else None
    first: list[int] = []                       # the step of the first command
    window: dict[str, int] = {}                 # the state at the end of the skip
    cpu_start: dict[str, float] = {}
    first_at = [0.0]

    def measured() -> bool:
        now = time.monotonic()
        if not first:
            if sim.command_timing.latencies_ns:
                first.append(sim.schedule.step)
                first_at[0] = now
        elif not cpu_start and now - first_at[0] >= skip:
            window.update(index=len(sim.command_timing.latencies_ns),
                          missed=sim.command_timing.periods_without_command,
                          step=sim.schedule.step)
            cpu_start.update({p.name: cpu_seconds(p.process.pid) for p in processes})
            cpu_start['sim'] = cpu_seconds()
            if profiler:
                profiler.enable()
        elif cpu_start and sim.schedule.step - first[0] >= steps:
            return True
        return False
    try:
        problem = session.wait(measured, wall_timeout, lambda: first_exit(processes))
        if problem:
            raise RuntimeError(f'{steps} steps not done: {problem}')
        if profiler:
            profiler.disable()
        cpu_end = {p.name: cpu_seconds(p.process.pid) for p in processes}
        cpu_end['sim'] = cpu_seconds()
        latencies = np.array(list(sim.command_timing.latencies_ns)[window['index']:],
                             dtype=float) * 1e-6
        periods = sim.schedule.step - window['step']
        missed = sim.command_timing.periods_without_command - window['missed']
    finally:
        sim.report()
        if loop is not None:
            codes = loop.stop().exit_codes
        else:
            codes = stop_all(processes, session)
            session.close()
    if profiler and profile_path:
        profiler.dump_stats(str(profile_path))
        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats('tottime').print_stats(25)
        print(text.getvalue())
    cpu = {n: (cpu_end[n] - cpu_start[n]) * 1e3 / periods
           for n in ['sim', *(p.name for p in processes)]}
    return LatencyResult(trigger, latencies, periods, missed, cpu, codes)


def stop_all(processes: list[NodeProcess], session: Session) -> dict[str, int]:
    """SIGINT to the relay's subprocesses while hop a keeps publishing, then NodeProcess.stop
    (reaps, or escalates to SIGKILL after its timeout)."""
    for process in processes:
        process.interrupt()
    session.wait(lambda: all(p.process.poll() is not None for p in processes), 10.0)
    return {p.name: p.stop() for p in processes}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=10500,
                        help='sim periods after the first command (default 10500, ~105 s)')
    parser.add_argument('--skip', type=float, default=1.0,
                        help='s after the first command left out (default 1)')
    parser.add_argument('--trigger', choices=['both', 'input', 'timer'], default='both')
    parser.add_argument('--no-relay', action='store_true',
                        help='skip the relay baseline (no computation)')
    parser.add_argument('--profile', type=Path, default=None,
                        help='cProfile the in-process sim over the window into this file '
                             '(adds overhead; not for the reported numbers)')
    parser.add_argument('--log-dir', type=Path, default=None)
    args = parser.parse_args(argv)
    domain = isolate_this_process()
    log_root = args.log_dir or Path(tempfile.mkdtemp(prefix='auv_bench_realtime_'))
    triggers = ['input', 'timer'] if args.trigger == 'both' else [args.trigger]
    runs = triggers + ([] if args.no_relay else ['relay'])
    print(f'real-time latency on ROS_DOMAIN_ID {domain}: 100 Hz, sim in process, observer '
          f'(luenberger) and controller (lqr) from their entry points; {args.steps} periods '
          f'after the first command, the first {args.skip:g} s of them left out; trigger '
          f'{", ".join(triggers)}{"" if args.no_relay else ", then the relay baseline"}; '
          f'logs in {log_root}')
    print('machine:')
    print_machine_info()
    results = []
    for trigger in runs:
        log_dir = log_root / trigger
        profile = None
        if args.profile:
            profile = args.profile.with_name(f'{args.profile.stem}_{trigger}'
                                             f'{args.profile.suffix}')
        result = run_realtime(trigger, args.steps, args.skip, log_dir, profile)
        results.append(result)
        print(f'  trigger {trigger}: exit codes {result.exit_codes}; load {load_average()}',
              flush=True)
    print()
    print_table(['trigger', 'commands', 'p50 ms', 'p90 ms', 'p99 ms', 'max ms',
                 'missed / periods', 'CPU ms/period sim / obs / ctrl (a / b / c)'],
                [r.row() for r in results])
    for result in results:
        if result.trigger == 'relay':
            continue
        p99 = float(np.percentile(result.latencies_ms, 99))
        verdict = 'met' if p99 < 5.0 and result.missed == 0 else 'NOT met'
        print(f'goal p99 < 5 ms and no missed periods, trigger {result.trigger}: {verdict}')
    unclean = [r.exit_codes for r in results if any(c != 0 for c in r.exit_codes.values())]
    if unclean:
        print(f'unclean exits: {unclean}', file=sys.stderr)
    return 1 if unclean else 0


if __name__ == '__main__':
    raise SystemExit(main())
