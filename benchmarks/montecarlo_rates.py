"""Monte Carlo throughput per law and observer (issue 12): runs per second per core and per CPU
second of the fast loop the engine picks (auv_tools.montecarlo.engine.run_chunk, loop auto:
auv_tools.batch_loop where it supports the law and observer, in a chunk of at least
engine.MIN_AUTO_BATCH runs of the cell, else run_core_loop one run after the other), and its
speed-up over run_core_loop one run at a time.

    python benchmarks/montecarlo_rates.py [--config config/campaigns/robustness.yaml]
        [--condition "+-20 %"] [--runs 3] [--batch-runs 32] [--duration 30] [--jobs 2]
        [--laws lqr ...] [--observers none kalman ...]

Every law of the controller registry (auv_controller_node.laws.LAWS) that the profile's
minimum-phase guard (auv_controller_node.supervisor.guard_refusal) lets engage, x every observer
(`none` = the true state, and auv_observer_node.observers.OBSERVERS). The runs are CONFIG's
(the campaign's own draws, auv_tools.montecarlo.draws: its profile, the profile's fin, the
sensor noise, CONDITION's +-X % factors, steps and initial states; the same draws 0..n-1 for
every cell), `duration` s each. A cell runs `--runs` draws (`--batch-runs` where the batch loop
takes the cell), after an untimed 1 s run of the cell in the same process (imports and
first-use caches out of the clock). runs/s/core = runs / the cell's wall time in its one
process; runs/CPU-s = runs / that process's CPU time (what a free core gives); the speed-up of
a batch cell = run_core_loop's CPU time per run on `--runs` of the same draws x runs/CPU-s, and
1.0 by definition where the engine's fast loop is the core loop. `--jobs` processes share the
cells (each cell stays in one process); on a loaded machine compare runs/CPU-s."""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import time

from bench_common import load_average, print_machine_info, print_table

from auv_controller_node.laws import LAWS
from auv_controller_node.supervisor import guard_refusal
from auv_model.model import DivingPlaneModel
from auv_model.profiles import load_profile
from auv_observer_node.observers import NO_OBSERVER, OBSERVERS
from auv_tools.montecarlo import engine
from auv_tools.montecarlo.draws import run_draw
from auv_tools.montecarlo.spec import MonteCarloSpec, load_spec

WARM_UP = 1.0          # s of vehicle time of the untimed run before each cell


def valid_laws(profile: str) -> tuple[list[str], dict[str, str]]:
    """(the registry's laws the profile's minimum-phase guard lets engage, {refused: why})."""
    model = DivingPlaneModel.from_profile(load_profile(profile))
    valid, refused = [], {}
    for name, law in LAWS.items():
        reason = guard_refusal(law, model, LAWS.values(), profile)
        if reason:
            refused[name] = reason
        else:
            valid.append(name)
    return valid, refused


def cell_indices(spec: MonteCarloSpec, law: int, observer: int, count: int) -> list[int]:
    """Run indices of draws 0..count-1 of (condition 0, law, observer), by spec.cell."""
    return [index for index in range(spec.total)
            if spec.cell(index)[:3] == (0, law, observer)][:count]


def measure(task: tuple[MonteCarloSpec, int, int, int, int]) -> dict[str, object]:
    """One cell in this process: warm-up, the fast loop on its runs, and for a batch cell
    run_core_loop one run at a time on `single` of them."""
    spec, law, observer, runs, single = task
    indices = cell_indices(spec, law, observer, runs)
    short = dataclasses.replace(spec, duration=WARM_UP)
    engine.run_chunk(short, indices[:1], 'core')                  # out of the clock
    wall, cpu = time.perf_counter(), time.process_time()
    rows = engine.run_chunk(spec, indices, 'auto')
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    loops = sorted({str(r['loop']) for r in rows})
    core_cpu = None
    if 'batch' in loops:
        start = time.process_time()
        for index in indices[:single]:
            engine.core_run(run_draw(spec, index))
        core_cpu = (time.process_time() - start) / single
    return {'law': spec.laws[law], 'observer': spec.observers[observer], 'runs': len(rows),
            'loop': '+'.join(loops), 'wall': wall, 'cpu': cpu, 'core_cpu': core_cpu,
            'success': sum(1 for r in rows if r['success']),
            'lost': sum(1 for r in rows if r['lost']),
            'errors': sum(1 for r in rows if r['error'])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--config', default='config/campaigns/robustness.yaml')
    parser.add_argument('--condition', default=None,
                        help="the campaign condition whose draws are used (default the last, "
                        "'+-20 %%' in robustness.yaml)")
    parser.add_argument('--runs', type=int, default=3,
                        help='draws per core-loop cell, and core_loop runs timed for the '
                        'speed-up of a batch cell (default 3)')
    parser.add_argument('--batch-runs', type=int, default=32,
                        help=f'draws per batch cell (at least engine.MIN_AUTO_BATCH = '
                        f'{engine.MIN_AUTO_BATCH}; default 32)')
    parser.add_argument('--duration', type=float, default=30.0, help='s per run (default 30)')
    parser.add_argument('--jobs', type=int, default=2, help='processes sharing the cells')
    parser.add_argument('--laws', nargs='+', help='only these (of the valid ones)')
    parser.add_argument('--observers', nargs='+', help='only these')
    options = parser.parse_args()
    if options.batch_runs < engine.MIN_AUTO_BATCH or options.runs < 1:
        parser.error(f'--batch-runs must be at least {engine.MIN_AUTO_BATCH}, --runs at least 1')
    base = load_spec(options.config)
    names = [c.name for c in base.conditions]
    condition = base.conditions[-1] if options.condition is None else next(
        (c for c in base.conditions if c.name == options.condition), None)
    if condition is None:
        parser.error(f'--condition: not in {options.config}; valid: {names}')
    laws, refused = valid_laws(base.profile)
    if options.laws:
        laws = [name for name in laws if name in options.laws]
    observers = options.observers or [NO_OBSERVER, *OBSERVERS]
    spec = dataclasses.replace(base, laws=tuple(laws), observers=tuple(observers),
                               conditions=(condition,), duration=options.duration,
                               runs=max(options.runs, options.batch_runs), min_time=False)
    tasks = []
    for law in range(len(laws)):
        for observer in range(len(observers)):
            batch = engine.batchable(run_draw(spec, cell_indices(spec, law, observer, 1)[0]))
            tasks.append((spec, law, observer,
                          options.batch_runs if batch else options.runs, options.runs))
    print_machine_info()
    print(f'profile {spec.profile}: laws refused by the minimum-phase guard: '
          f'{sorted(refused) or "none"}')
    print(f'condition {condition.name!r} of {options.config}, {options.duration:g} s per run, '
          f'{options.runs} runs per core-loop cell, {options.batch_runs} per batch cell, '
          f'{options.jobs} process(es)')
    print(f'load average before: {load_average()}')
    start = time.perf_counter()
    if options.jobs > 1:
        with multiprocessing.get_context('fork').Pool(options.jobs, maxtasksperchild=None) as pool:
            results = pool.map(measure, tasks, chunksize=1)
    else:
        results = [measure(task) for task in tasks]
    total = time.perf_counter() - start
    rows = []
    for r in results:
        per_cpu = r['runs'] / r['cpu']
        speed_up = '1.0 (core loop)' if r['core_cpu'] is None else \
            f'{r["core_cpu"] * per_cpu:.1f}x'
        core = '' if r['core_cpu'] is None else f'{r["core_cpu"]:.2f} s'
        rows.append([r['law'], r['observer'], r['loop'], str(r['runs']), f'{r["wall"]:.1f} s',
                     f'{r["runs"] / r["wall"]:.2f}', f'{per_cpu:.2f}', core, speed_up,
                     f'{r["success"]}/{r["lost"]}/{r["errors"]}'])
    print_table(['law', 'observer', 'loop', 'runs', 'wall', 'runs/s/core', 'runs/CPU-s',
                 'core_loop CPU/run', 'speed-up', 'success/lost/error'], rows)
    print(f'load average after: {load_average()}; whole table {total:.0f} s of wall time')


if __name__ == '__main__':
    main()
