"""Running a Monte Carlo campaign: chunks of runs on a local process pool over the cores, or on
a dask.distributed cluster (`Client(address)`), gathered as they finish (as_completed) with a
progress line on stderr. Each finished chunk is written to OUTPUT/parts/ as one Parquet file
(written under a temporary name, then renamed), so a restarted campaign reads what is there
and runs only the missing indices; the merged OUTPUT/runs.parquet has one row per run, in
index order. A run that fails (a parameter a node refuses, an exception) is a row with its
`error` and success False, never dropped. ROS-free (numpy, pyarrow; distributed only with a
scheduler)."""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from auv_model.profiles import HYDRODYNAMIC_COEFFICIENTS
import auv_tools.batch_loop as batch_loop
from auv_tools.montecarlo.draws import RunDraw, run_draw
from auv_tools.montecarlo.metrics import COLUMNS, core_trace, run_metrics
from auv_tools.montecarlo.spec import MonteCarloSpec

PARTS = 'parts'
RUNS_FILE = 'runs.parquet'
STATE_FILE = 'montecarlo.json'
LOOPS = ('auto', 'core', 'batch')       # the fast loop: batch where supported, else core
STATES = ('z', 'theta', 'w', 'q')
# The draw's columns of a row, before the metric columns (metrics.COLUMNS).
DRAW_COLUMNS = ('index', 'condition', 'level', 'law', 'observer', 'draw', 'seed',
                'noise_seed', 'step', *(f'factor_{n}' for n in HYDRODYNAMIC_COEFFICIENTS),
                *(f'initial_{s}' for s in STATES), 'loop', 'error')


class EngineError(RuntimeError):
    """The output directory holds another campaign, or the scheduler cannot be used."""


def draw_columns(run: RunDraw) -> dict[str, Any]:
    row: dict[str, Any] = {'index': run.index, 'condition': run.condition,
                           'level': run.level, 'law': run.law, 'observer': run.observer,
                           'draw': run.draw, 'seed': run.seed, 'noise_seed': run.noise_seed,
                           'step': run.step}
    row.update({f'factor_{name}': run.factors[name] for name in HYDRODYNAMIC_COEFFICIENTS})
    row.update({f'initial_{s}': float(v) for s, v in zip(STATES, run.initial_state)})
    return row


def failed_row(run: RunDraw, error: str) -> dict[str, Any]:
    """The row of a run that produced no trace: counted as a failure."""
    row = {**draw_columns(run), 'loop': 'none', 'error': error}
    row.update({name: math.nan for name in COLUMNS})
    row.update(success=False, lost=False, diverged=False, lost_reason='', samples=0)
    return row


def core_run(run: RunDraw) -> Any:
    """Run `run` through auv_tools.core_loop.run_core_loop (the nodes bit for bit)."""
    from auv_tools.core_loop import run_core_loop

    return run_core_loop(run.duration, run.sim, run.observer_params, run.controller_params)


def period_ns(run: RunDraw) -> int:
    """The run's sample period (ns): the sim's sensor_rate (its default if not given)."""
    from auv_sim_node.parameters import SIM_PARAMETERS

    default = next(p.default for p in SIM_PARAMETERS if p.name == 'sensor_rate')
    return round(1e9 / float(run.sim.get('sensor_rate', default)))


# Below this many runs of one law and observer in a chunk, `auto` runs them one at a time on
# the core loop: the batch loop's per-step array overhead makes a batch of 1 run about 13x
# slower than the core loop and one of 10 about as fast (measured 2026-12-16, lqr +
# luenberger, 40 s runs, loaded machine: 27 s against 2 s; 34.5 s against 35.1 s).
MIN_AUTO_BATCH = 16
# dask.distributed settings that keep the cluster's own monitoring out of the cores the runs
# need: idle, 2 LocalCluster workers with the defaults took 1.04-1.11 s of CPU each per 20 s
# (5 % of a core: the 10 ms statistical profiler, the 100 ms memory and 500 ms system monitors)
# and the scheduler's process 1.75 s (its 20 ms event-loop tick); with these 0.10 s and 0.24 s
# (measured 2026-12-16, loaded machine). dask.config.set(LEAN_DASK_CONFIG) where the cluster
# starts, or dask_environment()'s variables for `dask scheduler` and `dask worker`.
LEAN_DASK_CONFIG = {'distributed.admin.tick.interval': '1s',
                    'distributed.admin.system-monitor.interval': '5s',
                    'distributed.worker.memory.monitor-interval': '1s',
                    'distributed.worker.profile.enabled': False}
WARM_UP_DURATION = 0.1       # s of vehicle time of warm_up's run of each law and observer


def batchable(run: RunDraw) -> bool:
    """Whether auv_tools.batch_loop takes this run (its law, observer and fin_input)."""
    fin_input = run.observer_params.get('fin_input', 'applied')
    return batch_loop.batch_supported(run.law, run.observer, 'constant', fin_input)


def run_chunk(spec: MonteCarloSpec, indices: Sequence[int],
              loop: str = 'auto') -> list[dict[str, Any]]:
    """The rows of runs `indices` (one worker task): through the batch loop where `loop`
    allows and auv_tools.batch_loop supports the law and observer, else one at a time through
    the core loop."""
    draws = [run_draw(spec, i) for i in indices]
    rows: dict[int, dict[str, Any]] = {}
    pending = list(draws)
    if loop in ('auto', 'batch'):
        pending = []
        groups: dict[tuple[str, str], list[RunDraw]] = {}
        for run in draws:
            if batchable(run):
                groups.setdefault((run.law, run.observer), []).append(run)
            else:
                pending.append(run)
        for group in groups.values():
            if loop == 'auto' and len(group) < MIN_AUTO_BATCH:
                pending.extend(group)
                continue
            try:
                trace = batch_loop.run_batch(spec.duration, [
                    (r.sim, r.observer_params, r.controller_params) for r in group])
            except Exception:                  # the batch refused: one at a time instead
                pending.extend(group)
                continue
            for k, run in enumerate(group):
                rows[run.index] = {**draw_columns(run), 'loop': 'batch', 'error': '',
                                   **run_metrics(trace, k, run.step, spec.success_hold,
                                                 period_ns(run))}
    for run in pending:
        try:
            trace = core_trace(core_run(run))
        except Exception as exc:               # reported, never dropped
            rows[run.index] = failed_row(run, f'{type(exc).__name__}: {exc}')
            continue
        rows[run.index] = {**draw_columns(run), 'loop': 'core', 'error': '',
                           **run_metrics(trace, 0, run.step, spec.success_hold, period_ns(run))}
    return [rows[i] for i in indices]


# --- Parquet ----------------------------------------------------------------------------------

def _schema() -> Any:
    import pyarrow as pa

    kinds = {'index': pa.int64(), 'draw': pa.int64(), 'seed': pa.int64(),
             'noise_seed': pa.int64(), 'samples': pa.int64(), 'condition': pa.string(),
             'law': pa.string(), 'observer': pa.string(), 'loop': pa.string(),
             'error': pa.string(), 'lost_reason': pa.string(), 'success': pa.bool_(),
             'lost': pa.bool_(), 'diverged': pa.bool_()}
    return pa.schema([(name, kinds.get(name, pa.float64()))
                      for name in (*DRAW_COLUMNS, *COLUMNS)])


def write_rows(path: Path, rows: Sequence[dict[str, Any]], extra: Sequence[str] = ()) -> None:
    """`rows` as a Parquet file, written to a temporary name and renamed (never half there);
    `extra` float columns after the schema's."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _schema()
    for name in extra:
        schema = schema.append(pa.field(name, pa.float64()))
    table = pa.Table.from_pylist([dict(r) for r in rows], schema=schema)
    tmp = path.with_name(f'.{path.name}.tmp')
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def read_rows(path: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def spec_digest(spec: MonteCarloSpec) -> str:
    """What identifies the campaign's runs: a hash of its spec (names and title aside)."""
    fields = asdict(spec)
    for name in ('title', 'chunk_size', 'runs'):      # more runs extend the same campaign
        fields.pop(name, None)
    return hashlib.sha256(json.dumps(fields, sort_keys=True, default=str).encode()).hexdigest()


def finished_rows(output: Path, total: int) -> dict[int, dict[str, Any]]:
    """The rows of the parts already in `output` with an index below `total` (a resumed
    campaign's finished runs; a campaign of fewer runs than an earlier one is its prefix)."""
    rows: dict[int, dict[str, Any]] = {}
    for part in sorted((output / PARTS).glob('part-*.parquet')):
        for row in read_rows(part):
            if int(row['index']) < total:
                rows[int(row['index'])] = row
    return rows


def campaign_chunks(spec: MonteCarloSpec, indices: Iterable[int],
                    loop: str = 'auto') -> list[list[int]]:
    """The tasks of runs `indices`: the runs of one cell (condition, law, observer) together,
    in draw order, spec.chunk_size to a task; where the batch loop takes the cell (loop auto or
    batch), at least MIN_AUTO_BATCH to a task (a short last one joins the one before), so that
    the batch loop runs on the workers too (consecutive indices are of different cells: chunks
    of them never reach MIN_AUTO_BATCH). Ordered by first draw, then index: an interrupted
    campaign has every cell's low draws, as in index order."""
    cells: dict[tuple[int, int, int], list[int]] = {}
    for index in sorted(indices):
        condition, law, observer, _ = spec.cell(index)
        cells.setdefault((condition, law, observer), []).append(index)
    tasks = []
    for runs in cells.values():
        size = spec.chunk_size
        batch = loop != 'core' and batchable(run_draw(spec, runs[0]))
        if batch:
            size = max(size, MIN_AUTO_BATCH)
        parts = [runs[k:k + size] for k in range(0, len(runs), size)]
        if batch and len(parts) > 1 and len(parts[-1]) < MIN_AUTO_BATCH:
            parts[-2:] = [parts[-2] + parts[-1]]
        tasks.extend(parts)
    return sorted(tasks, key=lambda task: (spec.cell(task[0])[3], task[0]))


def dask_environment(config: dict[str, Any] | None = None) -> dict[str, str]:
    """LEAN_DASK_CONFIG (or `config`) as the DASK_* environment variables dask reads at start
    (a process started with them, such as a LocalCluster's workers, gets the settings)."""
    return {'DASK_' + key.upper().replace('.', '__').replace('-', '_'): str(value)
            for key, value in (LEAN_DASK_CONFIG if config is None else config).items()}


def warm_up(spec: MonteCarloSpec) -> dict[str, Any]:
    """This process ready for `spec`'s tasks (a Dask worker before its first one): the imports
    and first-use work of every law and observer of the campaign (one core-loop run of
    WARM_UP_DURATION s of each, its first draw in the first condition), so that no worker's
    first task pays them. Never raises (a law a node refuses fails in its own runs); returns
    {pid, seconds of wall time, the BLAS thread variables, error}."""
    start = time.monotonic()
    error = ''
    short = replace(spec, duration=min(WARM_UP_DURATION, spec.duration))
    for index in range(min(spec.total, len(spec.laws) * len(spec.observers))):
        try:
            core_run(run_draw(short, index))
        except Exception as exc:               # the campaign's own runs report it
            error = error or f'{type(exc).__name__}: {exc}'
    blas = {name: os.environ.get(name, '') for name in
            ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')}
    return {'pid': os.getpid(), 'seconds': time.monotonic() - start, 'blas': blas,
            'error': error}


class Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, total: int, done: int = 0, stream: Any = None, width: int = 30,
                 failed: int = 0) -> None:
        self.total, self.done, self.failed, self.width = total, done, failed, width
        self.resumed = done                      # finished before this invocation
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.monotonic()
        self._draw()

    def advance(self, rows: Sequence[dict[str, Any]]) -> None:
        self.done += len(rows)
        self.failed += sum(1 for r in rows if not r['success'])
        self._draw()

    def _draw(self) -> None:
        filled = self.width * self.done // max(self.total, 1)
        rate = (self.done - self.resumed) / max(time.monotonic() - self.start, 1e-9)
        self.stream.write(f'\r[{"#" * filled}{"." * (self.width - filled)}] {self.done}/'
                          f'{self.total} runs, {self.failed} not successful, {rate:.2f} runs/s')
        if self.done >= self.total:
            self.stream.write('\n')
        self.stream.flush()


def _prepare(spec: MonteCarloSpec, output: Path) -> None:
    """The output directory for `spec`: new, or one of the same campaign (resume)."""
    output.mkdir(parents=True, exist_ok=True)
    (output / PARTS).mkdir(exist_ok=True)
    state = output / STATE_FILE
    digest = spec_digest(spec)
    if state.is_file():
        stored = json.loads(state.read_text())
        if stored.get('digest') != digest:
            raise EngineError(f'{output} holds another campaign (its spec differs); give a '
                              'new --output-dir or the same campaign file to resume')
    state.write_text(json.dumps({'digest': digest, 'name': spec.name, 'runs': spec.runs,
                                 'total': spec.total}, indent=1))


def run_campaign(spec: MonteCarloSpec, output: Path, jobs: int = 1,
                 scheduler: str | Any | None = None, loop: str = 'auto',
                 max_chunks: int | None = None, progress: bool = True,
                 on_chunk: Callable[[list[dict]], None] | None = None) -> list[dict[str, Any]]:
    """Every run of `spec` not yet in `output`, in tasks of spec.chunk_size runs of one cell
    (campaign_chunks: more where the batch loop takes them): on `jobs` local
    processes (1: in this process), or on the dask.distributed cluster at `scheduler` (an
    address, or a distributed.Client); each chunk's rows written to OUTPUT/parts/ as it
    finishes. `max_chunks` stops after that many chunks (an interrupted campaign). Returns
    the rows of every finished run, in index order (OUTPUT/runs.parquet once all are done)."""
    if loop not in LOOPS:
        raise ValueError(f'loop must be one of {LOOPS}, not {loop!r}')
    _prepare(spec, output)
    done = finished_rows(output, spec.total)
    todo = campaign_chunks(spec, set(range(spec.total)) - set(done), loop)
    if max_chunks is not None:
        todo = todo[:max_chunks]
    bar = Progress(spec.total, len(done), failed=sum(
        1 for r in done.values() if not r['success'])) if progress else None

    def finish(chunk: list[int], rows: list[dict[str, Any]]) -> None:
        write_rows(output / PARTS / f'part-{chunk[0]:08d}-{len(chunk)}.parquet', rows)
        done.update((int(r['index']), r) for r in rows)
        if bar is not None:
            bar.advance(rows)
        if on_chunk is not None:
            on_chunk(rows)

    if scheduler is not None:
        _run_dask(spec, todo, scheduler, loop, finish)
    elif jobs <= 1 or len(todo) <= 1:
        for chunk in todo:
            finish(chunk, run_chunk(spec, chunk, loop))
    else:
        with ProcessPoolExecutor(max_workers=min(jobs, len(todo))) as pool:
            futures = {pool.submit(run_chunk, spec, chunk, loop): chunk for chunk in todo}
            for future in as_completed(futures):
                chunk = futures[future]
                finish(chunk, _result_or_failed(spec, chunk, future.result))
    rows = [done[i] for i in sorted(done)]
    if len(rows) == spec.total:
        write_rows(output / RUNS_FILE, rows)
    return rows


def _result_or_failed(spec: MonteCarloSpec, chunk: list[int],
                      result: Callable[[], list[dict]]) -> list[dict[str, Any]]:
    """A chunk's rows; a worker that died gives each of its runs a failed row."""
    try:
        return result()
    except Exception as exc:                   # reported, never dropped
        return [failed_row(run_draw(spec, i), f'worker: {type(exc).__name__}: {exc}')
                for i in chunk]


def client_for(scheduler: str | Any) -> tuple[Any, bool]:
    """(a distributed.Client, whether this module opened it)."""
    from distributed import Client

    if isinstance(scheduler, str):
        return Client(scheduler), True
    return scheduler, False


def _run_dask(spec: MonteCarloSpec, todo: list[list[int]], scheduler: str | Any, loop: str,
              finish: Callable[[list[int], list[dict]], None]) -> None:
    from distributed import as_completed as dask_completed

    client, owned = client_for(scheduler)
    try:
        if todo:
            client.run(warm_up, spec)          # no worker's first task pays the imports
        futures = {client.submit(run_chunk, spec, chunk, loop, pure=False): tuple(chunk)
                   for chunk in todo}
        for future in dask_completed(list(futures)):
            chunk = list(futures[future])
            finish(chunk, _result_or_failed(spec, chunk, future.result))
    finally:
        if owned:
            client.close()


def as_arrays(rows: Sequence[dict[str, Any]], column: str) -> np.ndarray:
    return np.array([r[column] for r in rows])
