"""Wall time of auv_tools.batch_loop.run_batch (issue 12): many lockstep runs of the vehicle's
defaults (the profile's fin, sensor noise, each run its own seed), +-20 % on every
hydrodynamic coefficient (parameter_uncertainty_percent 20), a step from rest to a random depth
(auv_bag.campaign_spec's `step`: reference.type constant), split over `--processes` worker
processes, each running its share in chunks of `--chunk` runs. Reported: the wall time, runs
per second per core (runs / (wall time x processes)) and per CPU second, how many runs were
lost or re-run by run_core_loop, the peak resident memory of a worker process, and the
speed-up over run_core_loop one run at a time (its CPU time per run, measured on `--single`
runs of the same kind). `--laws` repeats a smaller
batch for each supported law (the observer is luenberger, the only one vectorised).

    .venv/bin/python benchmarks/batch_loop_speed.py                     # 10^4 x 30 s, lqr
    .venv/bin/python benchmarks/batch_loop_speed.py --runs 1000 --laws lqr pole_placement
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import resource
import time

import numpy as np

from auv_tools.batch_loop import RunParameters, run_batch
from auv_tools.core_loop import run_core_loop
from bench_common import print_machine_info, print_table

DEPTHS = (1.0, 2.0, 5.0, 10.0, 20.0)        # m, the steps drawn from


def make_runs(first: int, count: int, law: str) -> list[RunParameters]:
    """Runs first .. first + count - 1: seed = index, the step drawn with that seed."""
    runs = []
    for index in range(first, first + count):
        depth = float(np.random.default_rng(index).choice(DEPTHS))
        runs.append(RunParameters(
            {'seed': index, 'parameter_uncertainty_percent': 20.0,
             'initial_state': [0.0, 0.0, 0.0, 0.0]},
            {'observer': 'luenberger'},
            {'controller': law, 'reference.type': 'constant', 'reference.depth': depth}))
    return runs


def worker(task: tuple[int, int, int, float, str]) -> dict[str, float]:
    """One process's share, in chunks: summary numbers only (the traces stay here)."""
    first, count, chunk, duration, law = task
    start_cpu = time.process_time()
    lost = rerun = 0
    errors = []
    for offset in range(0, count, chunk):
        trace = run_batch(duration, make_runs(first + offset, min(chunk, count - offset), law))
        lost += int(trace.lost.sum())
        rerun += int(trace.rerun.sum())
        errors.append(np.abs(trace.truth[:, -1, 0] - trace.reference[:, -1]))
    final = np.concatenate(errors)
    return {'cpu': time.process_time() - start_cpu, 'lost': lost, 'rerun': rerun,
            'median_final_error': float(np.median(final)), 'runs': count,
            'peak_rss_gb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20}


def batch_timing(runs: int, processes: int, chunk: int, duration: float,
                 law: str) -> dict[str, float]:
    shares = [runs // processes + (1 if k < runs % processes else 0) for k in range(processes)]
    firsts = np.cumsum([0, *shares[:-1]])
    tasks = [(int(f), s, chunk, duration, law) for f, s in zip(firsts, shares)]
    start = time.perf_counter()
    with multiprocessing.get_context('fork').Pool(processes) as pool:
        parts = pool.map(worker, tasks)
    wall = time.perf_counter() - start
    return {'wall': wall, 'cpu': sum(p['cpu'] for p in parts),
            'lost': sum(p['lost'] for p in parts), 'rerun': sum(p['rerun'] for p in parts),
            'median_final_error': float(np.median([p['median_final_error'] for p in parts])),
            'peak_rss_gb': max(p['peak_rss_gb'] for p in parts)}


def single_cpu_per_run(count: int, duration: float, law: str) -> float:
    """CPU s per run of run_core_loop, one run at a time, on runs of the same kind."""
    start = time.process_time()
    for run in make_runs(0, count, law):
        run_core_loop(duration, dict(run.sim), dict(run.observer), dict(run.controller))
    return (time.process_time() - start) / count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=10_000)
    parser.add_argument('--duration', type=float, default=30.0, help='s of vehicle time')
    parser.add_argument('--processes', type=int, default=2)
    parser.add_argument('--chunk', type=int, default=2500, help='runs per run_batch call')
    parser.add_argument('--single', type=int, default=3,
                        help='run_core_loop runs timed for the speed-up')
    parser.add_argument('--laws', nargs='+', default=['lqr'])
    args = parser.parse_args()
    print_machine_info()
    print(f'load average before: {os.getloadavg()}')
    rows = []
    for law in args.laws:
        result = batch_timing(args.runs, args.processes, args.chunk, args.duration, law)
        single = single_cpu_per_run(args.single, args.duration, law)
        per_core = args.runs / (result['wall'] * args.processes)
        per_cpu = args.runs / result['cpu']
        rows.append([law, 'luenberger', f'{args.runs}', f'{args.duration:g} s',
                     f'{result["wall"]:.1f} s', f'{per_core:.1f}', f'{per_cpu:.1f}',
                     f'{single:.2f} s', f'{single * per_cpu:.0f}x',
                     f'{result["lost"]}', f'{result["rerun"]}',
                     f'{result["median_final_error"]:.3g} m', f'{result["peak_rss_gb"]:.2f} GB'])
    print_table(['law', 'observer', 'runs', 'vehicle time', 'wall', 'runs/s/core',
                 'runs/CPU-s', 'core_loop CPU/run', 'speed-up', 'lost', 're-run',
                 'median final |z - r|', 'peak RSS/process'], rows)
    print(f'load average after: {os.getloadavg()}')


if __name__ == '__main__':
    main()
