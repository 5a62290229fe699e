"""`auv_bag montecarlo FILE.yaml` and `auv_bag montecarlo rerun FILE.yaml --index I`: a Monte
Carlo campaign (auv_tools.montecarlo; docs/robustness.md) on the local cores (-j N) or a
dask.distributed cluster (--scheduler ADDRESS), resumable in its --output-dir, with per-run
metrics in OUTPUT/runs.parquet and a Markdown report; `--check-nodes K` runs K drawn runs
again through the lockstep nodes (each on a ROS domain of its own, on the Dask workers with
--scheduler) and compares them with the fast loop; `rerun` re-creates one run through the
lockstep nodes and records its bag.

The nodes path is the campaign's (auv_bag.campaign.attempt_run on an auv_bag.campaign_spec
RunSpec whose sim, observer and controller parameters are the draw's: the same values the
fast loop ran with, auv_bag.core_engine.node_parameters shows them as the nodes get them)."""

from __future__ import annotations

import datetime
import json
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from auv_tools.montecarlo import engine, report
from auv_tools.montecarlo.draws import RunDraw, run_draw
from auv_tools.montecarlo.metrics import (COLUMNS, RunTrace, core_trace, frozen_since,
                                          run_metrics)
from auv_tools.montecarlo.spec import MonteCarloSpec, SpecError, load_spec

CHECK_DIR = 'check-nodes'
# A nodes run that failed for a reason other than a node's refusal of its parameters (a
# recorder or node that did not come up in time on a loaded machine) is run this many times
# more; its failure is reported if it fails again.
NODES_RETRIES = 1
LOCKSTEP_TIMEOUT = 60.0      # s: the nodes path's sim lockstep_timeout (vehicle.yaml's)
# Where the fast loop is the batch loop, the nodes are compared within this relative tolerance
# on every float metric: 0, bit for bit, as auv_tools.batch_loop states (batch == core_loop ==
# nodes), unless that module gives a BATCH_TOLERANCE of its own.
BATCH_TOLERANCE = 0.0


def run_spec(run: RunDraw) -> Any:
    """The campaign RunSpec of a drawn run (auv_bag.campaign_spec), for the nodes path; the
    sim waits up to LOCKSTEP_TIMEOUT s of wall time for each command unless the campaign says
    otherwise (a wall-time matter the core loop does not have: on a loaded machine the 1 s
    default would let the nodes miss a sample)."""
    from auv_bag.campaign_spec import RunSpec

    sim = {'lockstep_timeout': LOCKSTEP_TIMEOUT, **run.sim}
    return RunSpec(index=run.index, group=run.condition, scenario=f'draw{run.draw}',
                   controller_label=run.law, law=run.law, observer_label=run.observer,
                   observer=run.observer, profile=run.profile, duration=run.duration,
                   sim=sim, controller_params=dict(run.controller_params),
                   observer_params=dict(run.observer_params), step=run.step)


def nodes_parameters(run: RunDraw) -> dict[str, dict[str, object]]:
    """{role: parameters} exactly as the lockstep nodes of the recorded run get them."""
    from auv_bag.core_engine import node_parameters

    return node_parameters(run_spec(run))


def bag_trace(data: Any) -> RunTrace:
    """The trace (N = 1) of a decoded bag (auv_bag.analyze.BagData), as metrics.core_trace
    builds it from a core run: truth and applied fin at the truth stamps, the sim's
    vehicle_lost status, the first sample of the frozen state."""
    t, truth = data.truth.t, data.truth.values
    fin = np.interp(t, data.fin.t, data.fin.values[:, 0]) if len(data.fin) else np.full(
        len(t), np.nan)
    reason = data.diagnostics.get('auv_sim', {}).get('vehicle_lost') or ''
    lost_time = frozen_since(t, truth) if reason else math.nan
    return RunTrace(t, truth[None], fin[None], np.array([bool(reason)]),
                    np.array([lost_time]), (reason,))


def nodes_row(spec: MonteCarloSpec, index: int, output: Path,
              domain: int | None = None) -> dict[str, Any]:
    """Run `index` through the lockstep nodes (recorded to OUTPUT/bags/NAME, on `domain` or
    one allocated here): its row, computed from the bag as the fast loop's from its arrays."""
    from auv_bag.campaign import attempt_run
    from auv_tools.launching import allocate_domain_id

    run = run_draw(spec, index)
    runspec = run_spec(run)
    domain = allocate_domain_id() if domain is None else domain
    for attempt in range(1 + NODES_RETRIES):
        for old in (output / 'bags' / runspec.name, output / 'logs' / runspec.name):
            shutil.rmtree(old, ignore_errors=True)      # a run recorded again
        result = attempt_run(runspec, output, domain)
        if not result.failed or 'cannot start:' in result.failed:
            break
    if result.failed or result.analysis is None or result.analysis.data is None:
        row = engine.failed_row(run, f'nodes: {result.failed or "no analysis"}')
    else:
        row = {**engine.draw_columns(run), 'loop': 'nodes', 'error': '',
               **run_metrics(bag_trace(result.analysis.data), 0, run.step,
                             spec.success_hold, engine.period_ns(run))}
    row['bag'] = str(result.bag)
    return row


def _same(a: Any, b: Any, tolerance: float) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return True
        return a == b if tolerance == 0.0 else abs(a - b) <= tolerance * max(1.0, abs(b))
    return a == b


def _differences(a: dict[str, Any], b: dict[str, Any], what: tuple[str, str],
                 tolerance: float = 0.0) -> list[str]:
    return [f'{name}: {what[0]} {a[name]!r}, {what[1]} {b[name]!r}' for name in COLUMNS
            if not _same(a[name], b[name], tolerance)]


def core_rows(spec: MonteCarloSpec, index: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run `index` through the core loop: its row from the plant's state (the fast loop's
    way) and from the state as ground_truth's subscribers read it (a bag's way)."""
    run = run_draw(spec, index)
    core = engine.core_run(run)
    rows = []
    for wire in (False, True):
        rows.append({**engine.draw_columns(run), 'loop': 'core', 'error': '',
                     **run_metrics(core_trace(core, wire), 0, run.step, spec.success_hold,
                                   engine.period_ns(run))})
    return rows[0], rows[1]


def check_run(spec: MonteCarloSpec, index: int, output: Path,
              fast: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run `index` through the lockstep nodes and the core loop (one worker task): the
    nodes' metric columns from their bag against the core loop's from the wire state, bit for
    bit, and `fast` (the campaign's row; None: the core loop's) against the core loop's from
    the plant's state, bit for bit where the fast loop was the core loop, within the batch
    loop's tolerance where it was batch."""
    plant, wire = core_rows(spec, index)
    fast = plant if fast is None else fast
    nodes = nodes_row(spec, index, output)
    tolerance = 0.0
    if fast.get('loop') == 'batch':
        tolerance = float(getattr(engine.batch_loop, 'BATCH_TOLERANCE', BATCH_TOLERANCE))
    differences = [*([nodes['error']] if nodes.get('error') else []),
                   *_differences(wire, nodes, ('core', 'nodes')),
                   *_differences(fast, plant, (str(fast.get('loop')), 'core'), tolerance)]
    return {'index': index, 'loop': fast.get('loop'), 'tolerance': tolerance,
            'identical': not differences, 'differences': differences,
            'bag': nodes.get('bag', ''), 'nodes': nodes}


def check_indices(spec: MonteCarloSpec, count: int, seed: int) -> list[int]:
    """`count` run indices drawn without replacement with numpy's default_rng(seed)."""
    count = min(count, spec.total)
    chosen = np.random.default_rng(seed).choice(spec.total, size=count, replace=False)
    return sorted(int(i) for i in chosen)


def check_nodes(spec: MonteCarloSpec, rows: dict[int, dict], indices: list[int],
                output: Path, scheduler: Any = None) -> list[dict[str, Any]]:
    """The listed runs through the nodes (locally one after the other, or as tasks on the
    Dask workers, each allocating its own ROS domain), compared with their fast rows."""
    target = output / CHECK_DIR
    if scheduler is None:
        return [check_run(spec, i, target, rows[i]) for i in indices]
    client, owned = engine.client_for(scheduler)
    try:
        return client.gather([client.submit(check_run, spec, i, target, rows[i], pure=False)
                              for i in indices])
    finally:
        if owned:
            client.close()


def check_summary(checks: list[dict[str, Any]], seed: int) -> str:
    identical = sum(1 for c in checks if c['identical'])
    loops = sorted({str(c['loop']) for c in checks})
    exact = all(c['tolerance'] == 0.0 for c in checks)
    line = (f'Check against the nodes: {len(checks)} runs drawn with seed {seed} run again '
            f'through the lockstep nodes (fast loop: {", ".join(loops) or "none"}); '
            f'{identical} of {len(checks)} give the same metric columns '
            f'({"bit for bit" if exact else "within the batch tolerance"}).')
    bad = [c for c in checks if not c['identical']]
    if bad:
        line += ' MISMATCH: ' + '; '.join(f'#{c["index"]}: {", ".join(c["differences"][:3])}'
                                          for c in bad)
    return line


# --- the command ----------------------------------------------------------------------------

def add_parser(verbs) -> None:
    """The `montecarlo` subcommand of auv_bag."""
    parser = verbs.add_parser(
        'montecarlo', help='a Monte Carlo campaign (a monte_carlo: block) on the local cores '
        'or a Dask cluster, resumable; `montecarlo rerun FILE --index I` re-creates one run '
        'through the nodes', description=__doc__)
    parser.add_argument('args', nargs='+', metavar='[rerun] FILE.yaml',
                        help='the campaign file (config/campaigns/robustness.yaml); '
                        '`rerun FILE.yaml --index I` re-creates run I through the nodes')
    parser.add_argument('-j', '--jobs', type=int, default=1,
                        help='local worker processes (default 1)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run on the dask.distributed scheduler at ADDRESS instead')
    parser.add_argument('--output-dir', required=True,
                        help='parts/, runs.parquet, montecarlo.json (an existing one of the '
                        'same campaign is resumed: finished runs are not run again)')
    parser.add_argument('--report', metavar='REPORT.md',
                        help='the report (default OUTPUT/report.md), figures beside it in '
                        'REPORT_figures/')
    parser.add_argument('--check-nodes', type=int, default=0, metavar='K',
                        help='run K drawn runs again through the lockstep nodes and compare '
                        '(K >= the number of runs: every run)')
    parser.add_argument('--check-seed', type=int, default=1,
                        help='seed of the --check-nodes draw (default 1)')
    parser.add_argument('--loop', choices=engine.LOOPS, default='auto',
                        help='the fast loop: auto (batch where auv_tools.batch_loop supports '
                        'the law and observer, else core), core, batch')
    parser.add_argument('--index', type=int, help='rerun: the run index (the report lists '
                        'it with the worst runs)')
    parser.set_defaults(run=run)


def _error(text: str) -> int:
    print(f'auv_bag montecarlo: error: {text}', file=sys.stderr)
    return 2


def run(options) -> int:
    args = list(options.args)
    rerun = args[0] == 'rerun'
    if rerun:
        args = args[1:]
    if len(args) != 1:
        return _error('give one campaign file (or `rerun FILE.yaml --index I`)')
    try:
        spec = load_spec(args[0])
    except SpecError as exc:
        return _error(str(exc))
    output = Path(options.output_dir)
    if rerun:
        if options.index is None:
            return _error('rerun needs --index I')
        return _rerun(spec, options.index, output)
    if options.jobs < 1 or options.check_nodes < 0:
        return _error('--jobs must be at least 1 and --check-nodes at least 0')
    if options.scheduler and options.jobs != 1:
        return _error('give either -j N or --scheduler ADDRESS')
    path = Path(options.report) if options.report else output / 'report.md'
    if not path.parent.is_dir() and path.parent.resolve() != output.resolve():
        return _error(f'{path.parent} is not a directory')
    try:
        output.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _error(f'--output-dir {output}: {exc.strerror or exc}')
    start = time.monotonic()
    try:
        rows = engine.run_campaign(spec, output, options.jobs, options.scheduler,
                                   options.loop)
    except engine.EngineError as exc:
        return _error(str(exc))
    wall = time.monotonic() - start
    cache_file = output / 'tstar.json'
    cache = {float(k): v for k, v in json.loads(cache_file.read_text()).items()} \
        if cache_file.is_file() else {}
    rows = report.add_t_star(spec, rows, cache)
    cache_file.write_text(json.dumps(cache))
    engine.write_rows(output / engine.RUNS_FILE, rows, extra=('t_star', 'settling_ratio'))
    command = ' '.join(['auv_bag montecarlo', args[0]]
                       + ([f'--scheduler {options.scheduler}'] if options.scheduler
                          else [f'-j {options.jobs}'])
                       + ([f'--check-nodes {options.check_nodes}'] if options.check_nodes
                          else []) + ([f'--report {options.report}'] if options.report
                                      else []))
    extra, mismatched = '', False
    if options.check_nodes:
        indices = check_indices(spec, options.check_nodes, options.check_seed)
        checks = check_nodes(spec, {r['index']: r for r in rows}, indices, output,
                             options.scheduler)
        (output / 'check_nodes.json').write_text(json.dumps(checks, indent=1, default=str))
        extra = check_summary(checks, options.check_seed)
        mismatched = any(not c['identical'] for c in checks)
        print(extra, file=sys.stderr if mismatched else sys.stdout)
    figures = report.figures(rows, path.parent / f'{path.stem}_figures', spec.name)
    when = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')
    text = report.report(spec, rows, command, figures, path.parent, extra)
    text += (f'\n{len(rows)} runs; this invocation {wall:.0f} s of wall time '
             f'({"scheduler " + options.scheduler if options.scheduler else f"-j {options.jobs}"}'
             f'), finished {when}.\n')
    path.write_text(text)
    print(report.table(rows))
    print(f'wrote {path}, {output / engine.RUNS_FILE} ({len(rows)} runs, '
          f'{sum(1 for r in rows if not r["success"])} not successful, {wall:.0f} s)')
    return 1 if mismatched else 0


def _rerun(spec: MonteCarloSpec, index: int, output: Path) -> int:
    try:
        run = run_draw(spec, index)
    except SpecError as exc:
        return _error(str(exc))
    given = nodes_parameters(run)
    for role in ('sim', 'observer', 'controller'):
        print(f'{role}: {json.dumps(given[role], sort_keys=True)}')
    comparison = check_run(spec, index, output)
    nodes = comparison['nodes']
    print(f'run #{index} ({run.condition}, {run.law} + {run.observer}, draw {run.draw}, '
          f'seed {run.seed}, sim seed {run.noise_seed}, step {run.step:g} m): '
          f'{report.outcome(nodes)}; bag {nodes["bag"]}')
    print('the nodes match the core loop bit for bit' if comparison['identical'] else
          'MISMATCH with the core loop: ' + '; '.join(comparison['differences']))
    return 0 if comparison['identical'] else 1
