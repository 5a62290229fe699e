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
from dataclasses import asdict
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
            fin_input = run.observer_params.get('fin_input', 'applied')
            if batch_loop.batch_supported(run.law, run.observer, 'constant', fin_input):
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


def chunks(indices: Iterable[int], size: int) -> list[list[int]]:
    """Consecutive runs in chunks of `size`."""
    ordered = sorted(indices)
    return [ordered[k:k + size] for k in range(0, len(ordered), size)]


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
    """Every run of `spec` not yet in `output`, in chunks of spec.chunk_size: on `jobs` local
    processes (1: in this process), or on the dask.distributed cluster at `scheduler` (an
    address, or a distributed.Client); each chunk's rows written to OUTPUT/parts/ as it
    finishes. `max_chunks` stops after that many chunks (an interrupted campaign). Returns
    the rows of every finished run, in index order (OUTPUT/runs.parquet once all are done)."""
    if loop not in LOOPS:
        raise ValueError(f'loop must be one of {LOOPS}, not {loop!r}')
    _prepare(spec, output)
    done = finished_rows(output, spec.total)
    todo = chunks(set(range(spec.total)) - set(done), spec.chunk_size)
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
