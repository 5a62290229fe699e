"""`auv_bag campaign CONFIG.yaml`: a matrix of controllers x observers x scenarios, each run
through the real nodes (entry points, lockstep) on a ROS domain of its own with a gated
`auv_bag record` beside it, up to N at a time; then `analyze` on every bag and a Markdown
report with one section per group: the thesis's claim beside each run's measured figures,
overlay figures, findings. A failed, diverged or incomplete run is reported, never dropped.

Config (YAML): `name`, `title`, `intro`, `duration` (s), `profile`, and `groups`, each with
`name`, optional `note`, `findings`, `claims` ({controller, observer, scenario, text}, missing
keys match any run), `tracking_after` (s), `columns: vehicle` (the vehicle columns and the
minimum-time figure, auv_bag.vehicle_report; `figure_fastest`), `profile`, `duration`,
`controllers` (a law name or {law, label, params}), `observers` (an observer name or {name,
label, params}; `none` is state feedback) and `scenarios` (each {name, initial_state, step,
sim: {...}, controller: {...}, observer: {...}, duration, profile}: noise, uncertainty, rates
and limits are sim parameters, references controller parameters; `sim`, `controller` and
`observer` may also be given for the whole campaign or a group). docs/bags.md describes the
whole.

`--engine core` runs the same runs through the ROS-free core loop instead (auv_bag.core_engine:
the nodes' numbers bit for bit, bags of the recorder's layout, a process pool of -j workers);
`--check-nodes N` reruns a seeded draw of N of them through the nodes and compares."""

from __future__ import annotations

import datetime
import json
import os
import queue
import random
import re
import shutil
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from pathlib import Path

from auv_bag.campaign_report import commit_id, report
# loop_spec, analyse_bag and the completeness check live in campaign_spec, which the core
# engine imports too (no import cycle); they are re-exported here.
from auv_bag.campaign_spec import (INCOMPLETE, LATE_START, CampaignError, RunResult,  # noqa: F401
                                   RunSpec, analyse_bag, check_complete, load_campaign,
                                   loop_spec, published_topics)
from auv_tools.launching import allocate_domain_id
from auv_tools.run import run_loop

RETRIES = 1                           # an incomplete bag is recorded again this many times
# A node that refused its parameters: `NAME exited 2: <log tail> cannot start: <reason>`
# (auv_ros.ros_main's one FATAL line, with a wall-clock stamp) is reported as
# `NAME cannot start: <reason>`, the words the core engine uses (auv_bag.core_engine).
_REFUSED = re.compile(r'^(\S+) exited 2: .*?cannot start: (.*)$', re.DOTALL)


def startup_refusal(failed: str | None) -> str | None:
    """A nodes-path failure with a node's start-up refusal in the core engine's words."""
    match = _REFUSED.match(failed or '')
    return f'{match.group(1)} cannot start: {match.group(2)}' if match else failed


def execute(spec: RunSpec, output: Path, domain: int, realtime: bool = False) -> RunResult:
    """Run one loop until end_time with auv_tools.run (the gated recorder first, then sim,
    observer unless `none`, controller, each from its entry point on `domain`): in lockstep, or
    with `realtime` at the sim's rates on the wall clock (for comparing wall times: the
    recorder then starts with whatever it matches first). A failure is in the result."""
    bag = output / 'bags' / spec.name
    logs = output / 'logs' / spec.name
    logs.mkdir(parents=True, exist_ok=True)
    bag.parent.mkdir(parents=True, exist_ok=True)
    outcome, _ = run_loop(loop_spec(spec, bag, realtime), logs, domain)
    return RunResult(spec, bag, startup_refusal(outcome.failed), wall=outcome.wall)


class Progress:
    """A one-line text progress bar on stderr."""

    def __init__(self, total: int, width: int = 30) -> None:
        self.total, self.width, self.done, self.failed = total, width, 0, 0
        self.lock = threading.Lock()
        self._draw()

    def _draw(self) -> None:
        filled = self.width * self.done // max(self.total, 1)
        sys.stderr.write(f'\r[{"#" * filled}{"." * (self.width - filled)}] {self.done}/'
                         f'{self.total} runs, {self.failed} failed')
        sys.stderr.flush()

    def advance(self, failed: bool) -> None:
        with self.lock:
            self.done += 1
            self.failed += int(failed)
            self._draw()
            if self.done == self.total:
                sys.stderr.write('\n')


def run_campaign(path: str | Path, output: Path, jobs: int, realtime: bool = False,
                 engine: str = 'nodes', bags: str = 'failed') -> list[RunResult]:
    """Every run of the campaign, `jobs` at a time, analysed: through the nodes (each on a
    domain of its own; a run whose bag misses its start is recorded once more, RETRIES) or,
    with engine `core`, through the core loop in a pool of `jobs` processes, analysed from
    its arrays, with a bag for the runs `bags` says (core_engine.execute_core)."""
    _, specs = load_campaign(path)
    output.mkdir(parents=True, exist_ok=True)
    if engine == 'core':
        return run_core_campaign(specs, output, jobs, bags)
    return run_nodes(specs, output, jobs, realtime)


def run_core_campaign(specs: list[RunSpec], output: Path, jobs: int,
                      bags: str = 'failed') -> list[RunResult]:
    """Every run through auv_bag.core_engine.execute_core in `jobs` worker processes, gathered
    as they finish (the Progress bar), returned in the campaign's order."""
    from auv_bag.core_engine import execute_core

    jobs = max(1, min(jobs, len(specs)))
    progress = Progress(len(specs))
    results: dict[int, RunResult] = {}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(execute_core, spec, output, bags): spec for spec in specs}
        for future in as_completed(futures):
            spec = futures[future]
            try:
                result = future.result()
            except Exception as exc:             # a worker that died: reported, never dropped
                result = RunResult(spec, output / 'bags' / spec.name,
                                   failed=f'{type(exc).__name__}: {exc}')
            results[spec.index] = result
            progress.advance(result.failed is not None)
    return [results[spec.index] for spec in specs]


def run_nodes(specs: list[RunSpec], output: Path, jobs: int,
              realtime: bool = False) -> list[RunResult]:
    """Every run through the nodes, `jobs` at a time, each on a domain of its own."""
    jobs = max(1, min(jobs, len(specs)))
    domains: queue.Queue = queue.Queue()
    for _ in range(jobs):
        domains.put(allocate_domain_id())
    progress = Progress(len(specs))

    def task(spec: RunSpec) -> RunResult:
        domain = domains.get()
        try:
            for attempt in range(1 + RETRIES):
                result = attempt_run(spec, output, domain, realtime)
                incomplete = result.failed and result.failed.startswith(INCOMPLETE)
                if not incomplete or attempt == RETRIES:
                    break
                retried = result.failed
                shutil.rmtree(result.bag, ignore_errors=True)
            if attempt:
                result.retried = retried
        finally:
            domains.put(domain)
        progress.advance(result.failed is not None)
        return result
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(task, specs))


def attempt_run(spec: RunSpec, output: Path, domain: int, realtime: bool = False) -> RunResult:
    """One run, analysed; any failure is in the result, never raised."""
    try:
        result = execute(spec, output, domain, realtime)
    except Exception as exc:                 # reported, never dropped
        return RunResult(spec, output / 'bags' / spec.name,
                         failed=f'{type(exc).__name__}: {exc}')
    analyse_bag(result, realtime)
    return result


def add_parser(verbs) -> None:
    """The `campaign` subcommand of auv_bag."""
    parser = verbs.add_parser('campaign', help='run a controllers x observers x scenarios '
                              'matrix through the nodes, record, analyze and report')
    parser.add_argument('config', help='campaign YAML (config/campaigns/)')
    parser.add_argument('-j', '--jobs', type=int, default=os.cpu_count() or 1,
                        help='runs in parallel (default: the CPU count)')
    parser.add_argument('--output-dir', help='bags, logs, analysis.csv (default '
                        'runs/campaign-<time>)')
    parser.add_argument('--report', metavar='REPORT.md', help='write the report here (default '
                        '<output-dir>/report.md), its figures into REPORT_figures/ beside it; '
                        'the thesis report is docs/results.md (make results)')
    parser.add_argument('--realtime', action='store_true', help='run at the sim\'s rates on '
                        'the wall clock instead of lockstep (to compare wall times; the bags '
                        'start when the recorder first matches each node)')
    parser.add_argument('--report-only', action='store_true', help='do not run: re-analyse '
                        'the bags of an earlier campaign in --output-dir and rewrite the report')
    parser.add_argument('--engine', choices=('nodes', 'core'), default='nodes',
                        help='nodes (default): every run through the nodes, recorded; core: '
                        'through the ROS-free core loop (auv_tools.core_loop, the nodes bit '
                        'for bit, ~10-20x faster) in -j processes, analysed from its arrays '
                        '(bags of the same layout: --bags)')
    parser.add_argument('--bags', choices=('all', 'failed', 'none'), default=None,
                        help='with --engine core, which runs get a bag: failed (default: the '
                        'failed and diverged ones, to replay them), all, none; the analysis '
                        'is from the runs\' arrays either way, the report the same')
    parser.add_argument('--check-nodes', type=int, default=0, metavar='N',
                        help='with --engine core: run N runs drawn with --check-seed again '
                        'through the nodes and compare (campaign.json, the report); a '
                        'mismatch makes the command exit 1')
    parser.add_argument('--check-seed', type=int, default=1,
                        help='seed of the --check-nodes draw (default 1)')
    parser.set_defaults(run=run)


def _reload(specs: list[RunSpec], output: Path, record: dict) -> list[RunResult]:
    """The results of an earlier `campaign` run in `output`, re-analysed from its bags (a core
    run without a bag, --bags failed or none: run through the core loop again, which gives
    the same arrays)."""
    from auv_bag.core_engine import execute_core

    results = []
    for spec in specs:
        stored = record.get('runs', {}).get(spec.name, {})
        result = RunResult(spec, output / 'bags' / spec.name, stored.get('failed'),
                           stored.get('retried'), stored.get('wall', 0.0))
        if not stored:
            result.failed = 'not in this output directory (the config has changed since)'
        elif record.get('engine') == 'core' and not result.bag.exists():
            result.analysis = execute_core(spec, output, 'none').analysis
        else:
            analyse_bag(result, record.get('realtime', False))
        results.append(result)
    return results


def run(options) -> int:
    """`auv_bag campaign`: 0 when every run reached its end (diverged ones included)."""
    from auv_bag.analyze import text_table, write_csv
    from auv_bag.core_engine import check_summary
    from auv_bag.vehicle_report import annotate, vehicle_groups
    from auv_bag.vehicle_report import write_csv as write_vehicle_csv

    try:
        config, specs = load_campaign(options.config)
    except CampaignError as exc:
        print(f'auv_bag campaign: error: {exc}', file=sys.stderr)
        return 2
    if options.jobs < 1:
        print('auv_bag campaign: error: --jobs must be at least 1', file=sys.stderr)
        return 2
    engine = getattr(options, 'engine', 'nodes')
    check_nodes = getattr(options, 'check_nodes', 0)
    if check_nodes < 0 or (check_nodes and engine != 'core'):
        print('auv_bag campaign: error: --check-nodes N needs --engine core and N >= 0',
              file=sys.stderr)
        return 2
    bags = getattr(options, 'bags', None)
    if bags is not None and engine != 'core':
        print('auv_bag campaign: error: --bags needs --engine core (the nodes path always '
              'records)', file=sys.stderr)
        return 2
    if engine == 'core' and options.realtime:
        print('auv_bag campaign: error: --engine core is lockstep only (no --realtime)',
              file=sys.stderr)
        return 2
    if options.report_only and not options.output_dir:
        print('auv_bag campaign: error: --report-only needs --output-dir', file=sys.stderr)
        return 2
    output = Path(options.output_dir or datetime.datetime.now().strftime(
        'runs/campaign-%Y%m%d-%H%M%S'))
    record_path = output / 'campaign.json'
    if options.report_only:
        if not record_path.is_file():
            print(f'auv_bag campaign: error: {record_path} not found (run the campaign '
                  'first)', file=sys.stderr)
            return 2
    elif output.exists() and any(output.iterdir()):
        print(f'auv_bag campaign: error: {output} exists and is not empty', file=sys.stderr)
        return 2
    output.mkdir(parents=True, exist_ok=True)
    path = Path(options.report) if options.report else output / 'report.md'
    if not path.parent.is_dir():
        print(f'auv_bag campaign: error: {path.parent} is not a directory', file=sys.stderr)
        return 2
    if options.report_only:
        record = json.loads(record_path.read_text())
        results = _reload(specs, output, record)
    else:
        start = time.monotonic()
        when = datetime.datetime.now().isoformat(timespec='seconds')
        results = run_campaign(options.config, output, options.jobs, options.realtime,
                               engine, bags or 'failed')
        record = {'config': str(options.config), 'wall': time.monotonic() - start,
                  'jobs': min(options.jobs, len(results)), 'realtime': options.realtime,
                  'engine': engine, 'started': when, 'commit': commit_id(),
                  'command': ' '.join(['auv_bag campaign', str(options.config)]
                                      + (['--realtime'] if options.realtime else [])
                                      + ([f'--engine {engine}'] if engine != 'nodes' else [])
                                      + ([f'--check-nodes {check_nodes} --check-seed '
                                          f'{options.check_seed}'] if check_nodes else [])
                                      + (['--report', str(options.report)]
                                         if options.report else [])),
                  'runs': {r.spec.name: {'failed': r.failed, 'retried': r.retried,
                                         'wall': r.wall} for r in results}}
        if check_nodes:
            record['check_nodes'] = check_against_nodes(results, output, options.jobs,
                                                        check_nodes, options.check_seed)
        record_path.write_text(json.dumps(record, indent=1))
    wall, jobs = record.get('wall'), record.get('jobs', 1)
    analysed = [r.analysis for r in results if r.analysis is not None]
    if analysed:
        print(text_table(analysed))
        write_csv(analysed, output / 'analysis.csv')
    if vehicle_groups(config):                     # the vehicle columns: vehicle.csv
        annotate(config, results)
        write_vehicle_csv(results, output / 'vehicle.csv')
    figures = path.parent / f'{path.stem}_figures'
    if figures.is_dir():
        for old in figures.glob('*.png'):          # figures of an earlier report
            old.unlink()
    text = report(config, options.config, results, figures, path.parent, wall, jobs,
                  record.get('command', ''), record.get('started', ''),
                  record.get('commit', ''), record.get('engine', 'nodes'))
    check = record.get('check_nodes')
    if check is not None:
        text = text.rstrip('\n') + '\n\n' + check_summary(check) + '\n'
    path.write_text(text)
    failed = [r for r in results if r.failed]
    for result in failed:
        print(f'FAILED {result.spec.name}: {result.failed}', file=sys.stderr)
    mismatched = [] if check is None else [
        name for name, r in check['runs'].items() if not r['identical']]
    if check is not None:
        print(check_summary(check), file=sys.stderr if mismatched else sys.stdout)
    print(f'wrote {path} and {figures}/ ({len(results)} runs, {len(failed)} failed'
          + (f', {wall:.0f} s of wall time)' if wall is not None else ')'))
    return 1 if failed or mismatched else 0


def check_against_nodes(results: list[RunResult], output: Path, jobs: int, count: int,
                        seed: int) -> dict:
    """`count` of the core engine's runs, drawn with random.Random(seed), run again through
    the nodes (bags in output/check-nodes/) and compared (core_engine.compare_runs)."""
    from auv_bag.core_engine import compare_runs

    chosen = sorted(random.Random(seed).sample(range(len(results)), min(count, len(results))))
    again = run_nodes([results[i].spec for i in chosen], output / 'check-nodes', jobs)
    runs = {}
    for index, nodes in zip(chosen, again):
        comparison = compare_runs(results[index], nodes)
        runs[results[index].spec.name] = comparison
    return {'seed': seed, 'count': len(chosen), 'identical': sum(
        1 for r in runs.values() if r['identical']), 'worst': max(
        (r['worst'] for r in runs.values()), default=0.0), 'runs': runs}
