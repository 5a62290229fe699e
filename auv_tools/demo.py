"""`make demo`: the three nodes in closed loop from their entry points (lockstep, LQR with the
Luenberger observer, 30 s of vehicle time from a 1 m depth error), then a table of metrics."""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor

from auv_bag.recorder import GATED_START_DELAY, loop_topics
from auv_model.metrics import step_metrics
from auv_tools.launching import (NodeProcess, entry_point, isolate_this_process,
                                 spawn, start_node)
from auv_tools.monitor import LoopMonitor

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config'


def run_closed_loop(controller: str, observer: str, duration: float, log_dir: Path,
                    wall_timeout: float = 300.0, sim_parameters: dict | None = None,
                    bag: Path | None = None) -> tuple[LoopMonitor, list[NodeProcess], float]:
    """Run the loop in lockstep until the sim reaches `duration`, recording it to `bag` if
    given; returns the monitor (still holding its data), the stopped processes and the wall
    time of the run."""
    sim = {'lockstep': True, 'end_time': duration,
           'lockstep_min_subscribers': 1 if bag is None else 2,
           'lockstep_start_delay': 0.0 if bag is None else GATED_START_DELAY,
           **(sim_parameters or {})}
    params_file = str(CONFIG / 'lockstep.yaml')
    remaps = {} if observer != 'none' else {'state_estimate': 'ground_truth'}
    context = rclpy.Context()
    rclpy.init(context=context)
    monitor = LoopMonitor(context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(monitor)
    processes = [] if bag is None else [start_recorder(bag, log_dir, observer != 'none')]
    processes += [
        start_node('auv_sim_node', sim, log_dir=log_dir, params_file=params_file),
        start_node('auv_observer_node', {'observer': observer}, log_dir=log_dir,
                   params_file=params_file),
        start_node('auv_controller_node', {'controller': controller}, log_dir=log_dir,
                   params_file=params_file, remaps=remaps),
    ]
    start = time.monotonic()
    try:
        while monitor.latest_truth_time() < duration - 1e-9:
            executor.spin_once(timeout_sec=0.1)
            if time.monotonic() - start > wall_timeout:
                raise TimeoutError(f'the loop did not reach t = {duration} s within '
                                   f'{wall_timeout} s of wall time')
            dead = [p for p in processes if p.process.poll() is not None]
            if dead:
                raise RuntimeError(f'{dead[0].name} exited with {dead[0].process.returncode}:'
                                   f'\n{dead[0].output()[-2000:]}')
        wall = time.monotonic() - start
        for _ in range(5):                           # drain what is still in flight
            executor.spin_once(timeout_sec=0.05)
    finally:
        for process in reversed(processes):          # the recorder last: it sees everything
            process.stop()
        executor.shutdown()
        monitor.destroy_node()
        rclpy.try_shutdown(context=context)
    return monitor, processes, wall


def start_recorder(bag: Path, log_dir: Path, observer: bool = True) -> NodeProcess:
    """`auv_bag record -o BAG --use-sim-time` as a subprocess (its log in log_dir), gated on
    the loop's topics so that the bag starts at t = 0 on every topic (docs/bags.md)."""
    return spawn('auv_bag record', [entry_point('auv_bag'), 'record', '-o', str(bag),
                                    '--use-sim-time', '--lockstep-gate', *loop_topics(observer)],
                 log_dir / 'auv_bag_record.log')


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
    try:
        monitor, processes, wall = run_closed_loop(args.controller, args.observer,
                                                   args.duration, log_dir, bag=bag)
    except (TimeoutError, RuntimeError) as exc:
        print(f'demo failed: {exc}', file=sys.stderr)
        return 1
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
    bad = [p for p in processes if p.returncode != 0]
    for process in bad:
        print(f'{process.name} exited with {process.returncode}; see {process.log_path}',
              file=sys.stderr)
    return 1 if bad else 0


if __name__ == '__main__':
    raise SystemExit(main())
