"""Monte Carlo throughput on a Dask LocalCluster with 1 and 2 workers (issue 12): the steady-state
runs/s of the fast loop (auv_tools.montecarlo.engine.run_campaign with a distributed.Client)
and the ratio of the two (the goal: near-linear, 2.0 on 2 free cores).

    python benchmarks/montecarlo_dask.py [--config config/campaigns/robustness.yaml]
        [--runs 6] [--duration 10] [--chunk 2] [--loop auto] [--repeat 1]

The campaign is CONFIG's monte_carlo block with `runs` draws per cell, `duration` s per run and
`chunk` runs of one cell per task (engine.campaign_chunks; smaller than the campaign's, so a
pass takes a minute or two idle and the last task is a small part of it). Each pass: a fresh
LocalCluster of 1 or 2 worker processes (one thread each, the nanny's single-thread BLAS
environment), every worker warmed outside the clock (engine.warm_up: the imports and first-use
work of every law and observer, one short run of each), then the whole campaign into a fresh
temporary directory, timed from run_campaign's call to its return (with the engine's own
warm_up, on warm workers now, and the Parquet parts). Reported per pass: runs/s, the load
average before and after, and per worker its CPU time during the pass and its share of the
wall time on a CPU (1.0 on a free core); runs per worker CPU second (what a free core gives,
readable on a loaded machine); the ratio of 2 workers to 1 in wall terms and in CPU terms (runs
per worker CPU s: below 1.0 by what a second worker costs in overhead). `--repeat N`
alternates N passes of each. The cluster runs with engine.LEAN_DASK_CONFIG (dask's own
profiler and monitors slowed down; `--dask-defaults` for dask's defaults)."""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

from bench_common import load_average, print_machine_info, print_table

from auv_tools.montecarlo import engine
from auv_tools.montecarlo.spec import load_spec


def worker_cpu() -> float:
    """This process's CPU time (a task for client.run)."""
    return time.process_time()


def one_pass(spec, workers: int, loop: str) -> dict[str, object]:
    """The whole campaign on a fresh LocalCluster of `workers` processes, warmed first."""
    from distributed import Client, LocalCluster

    with tempfile.TemporaryDirectory(prefix='mc-dask-') as tmp, \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                         dashboard_address=None) as cluster, Client(cluster) as client:
        warm = client.run(engine.warm_up, spec)               # outside the clock
        load_before = load_average()
        cpu_before = client.run(worker_cpu)
        client_cpu = time.process_time()
        start = time.monotonic()
        rows = engine.run_campaign(spec, Path(tmp), scheduler=client, loop=loop,
                                   progress=False)
        wall = time.monotonic() - start
        client_cpu = time.process_time() - client_cpu
        cpu_after = client.run(worker_cpu)
        cpu = {address: cpu_after[address] - cpu_before[address] for address in cpu_before}
        return {'workers': workers, 'runs': len(rows), 'wall': wall, 'cpu': cpu,
                'client_cpu': client_cpu, 'warm': warm, 'load_before': load_before,
                'load_after': load_average(),
                'loops': sorted({str(r['loop']) for r in rows}),
                'failed': sum(1 for r in rows if r['error'])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--config', default='config/campaigns/robustness.yaml')
    parser.add_argument('--runs', type=int, default=6, help='draws per cell (default 6)')
    parser.add_argument('--duration', type=float, default=10.0, help='s per run (default 10)')
    parser.add_argument('--chunk', type=int, default=2, help='runs per task (default 2)')
    parser.add_argument('--loop', choices=engine.LOOPS, default='auto')
    parser.add_argument('--repeat', type=int, default=1, help='passes of each (alternated)')
    parser.add_argument('--dask-defaults', action='store_true',
                        help="dask's default monitoring instead of engine.LEAN_DASK_CONFIG")
    options = parser.parse_args()
    if not options.dask_defaults:
        import dask

        dask.config.set(engine.LEAN_DASK_CONFIG)              # the scheduler, this process
        os.environ.update(engine.dask_environment())          # the workers it spawns
    spec = dataclasses.replace(load_spec(options.config), runs=options.runs,
                               duration=options.duration, min_time=False,
                               chunk_size=options.chunk)
    tasks = len(engine.campaign_chunks(spec, range(spec.total), options.loop))
    print_machine_info()
    print(f'{spec.total} runs of {spec.duration:g} s ({spec.cells} cells x {spec.runs}) in '
          f'{tasks} tasks, loop {options.loop}, dask config '
          f'{"defaults" if options.dask_defaults else engine.LEAN_DASK_CONFIG}')
    passes = []
    for _ in range(options.repeat):
        for workers in (1, 2):
            result = one_pass(spec, workers, options.loop)
            passes.append(result)
            warm = '; '.join(f'{w["seconds"]:.1f} s, BLAS {w["blas"]["OPENBLAS_NUM_THREADS"]}'
                             f'{", " + w["error"] if w["error"] else ""}'
                             for w in result['warm'].values())
            print(f'{workers} worker(s): {result["runs"]} runs in {result["wall"]:.1f} s '
                  f'({result["runs"] / result["wall"]:.3f} runs/s; loops {result["loops"]}, '
                  f'{result["failed"]} failed); warm-up {warm}; load average '
                  f'{result["load_before"]} -> {result["load_after"]}', flush=True)
    rows = []
    best = {}
    for r in passes:
        cpu = sum(r['cpu'].values())
        rate, per_cpu = r['runs'] / r['wall'], r['runs'] / cpu
        reference = passes[passes.index(r) // 2 * 2]          # this repeat's 1-worker pass
        ratio = rate / (reference['runs'] / reference['wall'])
        cpu_ratio = per_cpu / (reference['runs'] / sum(reference['cpu'].values()))
        best[r['workers']] = max(best.get(r['workers'], 0.0), rate)
        rows.append([str(r['workers']), f'{r["wall"]:.1f} s', f'{rate:.3f}', f'{ratio:.2f}',
                     ', '.join(f'{c:.1f} s' for c in r['cpu'].values()),
                     ', '.join(f'{c / r["wall"]:.2f}' for c in r['cpu'].values()),
                     f'{per_cpu:.3f}', f'{cpu_ratio:.2f}', f'{r["client_cpu"]:.1f} s',
                     f'{r["load_before"]} -> {r["load_after"]}'])
    print_table(['workers', 'wall', 'runs/s', 'ratio to 1 worker', 'worker CPU',
                 'worker CPU / wall', 'runs per worker CPU-s', 'CPU-s ratio to 1 worker',
                 'client+scheduler CPU', 'load average'], rows)
    if 1 in best and 2 in best:
        print(f'best runs/s: 1 worker {best[1]:.3f}, 2 workers {best[2]:.3f}, ratio '
              f'{best[2] / best[1]:.2f}')


if __name__ == '__main__':
    main()
