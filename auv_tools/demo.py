"""`make demo`: the three nodes in closed loop from their entry points (lockstep, LQR with the
Luenberger observer, 30 s of vehicle time from a 1 m depth error), then a table of metrics."""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

from auv_model.metrics import step_metrics
from auv_tools.launching import isolate_this_process
from auv_tools.monitor import LoopMonitor
from auv_tools.run import LoopOutcome, LoopRun, LoopSpec

ROOT = Path(__file__).resolve().parent.parent


def run_closed_loop(controller: str, observer: str, duration: float, log_dir: Path,
                    wall_timeout: float = 300.0, sim_parameters: dict | None = None,
                    bag: Path | None = None) -> tuple[LoopMonitor, LoopOutcome]:
    """Run the loop in lockstep until the sim reaches `duration` (auv_tools.run), recording
    it to `bag` if given; returns the monitor (still holding its data) and the outcome (the
    stopped processes, the wall time of the run, why it failed if it did)."""
    spec = LoopSpec(controller=controller, observer=observer, duration=duration,
                    sim=sim_parameters or {}, bag=bag, wall_timeout=wall_timeout)
    with LoopRun(spec, log_dir) as run:
        monitor = run.add(LoopMonitor)
        if run.start():
            run.wait_for_end()
    return monitor, run.outcome


def metrics_row(monitor: LoopMonitor, controller: str, observer: str) -> list[str]:
    stamps, truth = monitor.truth.arrays()
    _, fin = monitor.fin.arrays()
    _, error = monitor.estimate_error()
    t = stamps * 1e-9
    m = step_metrics(t, truth[:, 0], 0.0, fin[:, 0], error if observer != 'none' else None)

    def fmt(value: float, unit: str, digits: int = 3) -> str:
        return 'n/a' if math.isnan(value) else f'{value:.{digits}f}{unit}'
    return [controller, observer, fmt(m.settling_time, ' s', 2),
            fmt(m.overshoot_percent, ' %', 1), fmt(m.peak_stern_plane, ' rad'),
            f'{m.final_depth_error:.2e} m', 'n/a' if math.isnan(m.final_estimate_error)
            else f'{m.final_estimate_error:.2e}']


def print_table(rows: list[list[str]]) -> None:
    header = ['controller', 'observer', '2 % settling', 'overshoot', 'peak stern plane',
              'final depth error', 'final |x - x_hat|']
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, ['-' * w for w in widths], *rows]:
        print('| ' + ' | '.join(c.ljust(w) for c, w in zip(row, widths)) + ' |')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--controller', default='lqr')
    parser.add_argument('--observer', default='luenberger')
    parser.add_argument('--duration', type=float, default=30.0, help='vehicle time (s)')
    parser.add_argument('--bag', help='record the run into this bag directory (default: '
                        'runs/demo-<date>-<time>; "none" to not record)')
    args = parser.parse_args(argv)
    if args.bag is None:
        args.bag = str(ROOT / 'runs' / time.strftime('demo-%Y%m%d-%H%M%S'))
    bag = None if args.bag == 'none' else Path(args.bag)
    if bag is not None:
        bag.parent.mkdir(parents=True, exist_ok=True)
    domain = isolate_this_process()
    log_dir = Path(tempfile.mkdtemp(prefix='auv_demo_'))
    print(f'lockstep run on ROS_DOMAIN_ID {domain}: {args.controller} + {args.observer}, '
          f'{args.duration:g} s of vehicle time from x0 = [1, 0, 0, 0] (remus_thesis, no '
          f'noise, no fin limit); node logs in {log_dir}', flush=True)
    monitor, outcome = run_closed_loop(args.controller, args.observer, args.duration,
                                       log_dir, bag=bag)
    if outcome.failed:
        print(f'demo failed: {outcome.failed}', file=sys.stderr)
        return 1
    wall = outcome.wall
    steps = len(monitor.truth.values) - 1
    expected = round(args.duration * 100)          # the default sensor_rate, 100 Hz
    if steps != expected:
        print(f'warning: the monitor received {steps + 1} of {expected + 1} samples',
              file=sys.stderr)
    print(f'{steps} control steps in {wall:.2f} s wall ({wall / max(steps, 1) * 1e3:.2f} ms '
          'per step)\n')
    print_table([metrics_row(monitor, args.controller, args.observer)])
    if bag is not None:
        print(f'\nrecorded to {bag} (inspect with `.venv/bin/auv_bag info {bag}`)')
    bad = [p for p in outcome.processes if p.returncode != 0]
    for process in bad:
        print(f'{process.name} exited with {process.returncode}; see {process.log_path}',
              file=sys.stderr)
    return 1 if bad else 0


if __name__ == '__main__':
    raise SystemExit(main())
