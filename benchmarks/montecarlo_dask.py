"""Monte Carlo throughput on a Dask LocalCluster with 1 and 2 workers (issue 12): runs/s of the
fast loop (auv_tools.montecarlo.engine.run_campaign with a distributed.Client) and the ratio of
the two (the goal: near-linear, 2.0 on 2 free cores).

    python benchmarks/montecarlo_dask.py [--config config/campaigns/robustness.yaml]
                                         [--runs 4] [--duration 10] [--loop auto]

The campaign is CONFIG's monte_carlo block with `runs` draws per cell and `duration` s per run
(smaller than the campaign's, so a pass takes minutes); each pass writes to a fresh temporary
directory, one worker process per worker, one thread each. The load average before and after
is printed: on a shared machine the ratio says more about the other load than about Dask."""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from bench_common import load_average, print_machine_info, print_table

from auv_tools.montecarlo import engine
from auv_tools.montecarlo.spec import load_spec


def one_pass(spec, workers: int, loop: str) -> tuple[float, int]:
    """(wall s, runs) of the whole campaign on a LocalCluster of `workers` processes."""
    from distributed import Client, LocalCluster

    with tempfile.TemporaryDirectory(prefix='mc-dask-') as tmp, \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                         dashboard_address=None) as cluster, Client(cluster) as client:
        client.run(lambda: __import__('auv_tools.core_loop'))      # imports outside the clock
        start = time.monotonic()
        rows = engine.run_campaign(spec, Path(tmp), scheduler=client, loop=loop,
                                   progress=False)
        return time.monotonic() - start, len(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--config', default='config/campaigns/robustness.yaml')
    parser.add_argument('--runs', type=int, default=2, help='draws per cell (default 2)')
    parser.add_argument('--duration', type=float, default=10.0, help='s per run (default 10)')
    parser.add_argument('--loop', choices=engine.LOOPS, default='auto')
    options = parser.parse_args()
    spec = dataclasses.replace(load_spec(options.config), runs=options.runs,
                               duration=options.duration, min_time=False, chunk_size=1)
    print_machine_info()
    print(f'load average before: {load_average()}')
    results = {}
    for workers in (1, 2):
        wall, runs = one_pass(spec, workers, options.loop)
        results[workers] = runs / wall
        print(f'{workers} worker(s): {runs} runs in {wall:.1f} s, {runs / wall:.3f} runs/s')
    print(f'load average after: {load_average()}')
    print_table(['workers', 'runs/s', 'ratio to 1 worker'],
                [[str(w), f'{r:.3f}', f'{r / results[1]:.2f}'] for w, r in results.items()])


if __name__ == '__main__':
    main()
