"""`auv_bag campaign CONFIG.yaml`: a matrix of controllers x observers x scenarios, each run
through the real nodes (entry points, lockstep) on a ROS domain of its own with an
`auv_bag record` beside it, up to N at a time; then `analyze` on every bag and a Markdown
report with one section per scenario group. A failed or diverged run is reported, never
dropped.

Config (YAML): `name`, `duration` (s), `profile`, and `groups`, each with `name`, optional
`note`, `profile`, `duration`, `controllers` (a law name or {law, label, params}),
`observers` (an observer name or {name, label, params}) and `scenarios` (each {name,
initial_state, sim: {...}, controller: {...}, observer: {...}, duration, profile}: noise,
uncertainty, rates and limits are sim parameters, references controller parameters)."""

from __future__ import annotations

import datetime
import os
import queue
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from auv_tools.launching import NodeProcess, allocate_domain_id, entry_point, format_parameter

CONFIG = Path(__file__).resolve().parent.parent / 'config'
DEFAULT_INITIAL_STATE = [1.0, 0.0, 0.0, 0.0]
RECORDER_READY_TIMEOUT = 30.0         # s of wall time for `auv_bag record` to subscribe
END_MARK = 'end_time reached'          # the sim's log line at end_time


class CampaignError(ValueError):
    """The campaign file cannot be used."""


@dataclass(frozen=True)
class RunSpec:
    index: int
    group: str
    scenario: str
    controller_label: str
    law: str
    observer_label: str
    observer: str
    profile: str
    duration: float
    sim: dict = field(default_factory=dict)
    controller_params: dict = field(default_factory=dict)
    observer_params: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        slug = f'{self.scenario}_{self.controller_label}_{self.observer_label}'
        slug = ''.join(c if c.isalnum() or c in '-.' else '_' for c in slug)
        return f'{self.index:03d}_{slug}'

    @property
    def label(self) -> str:
        return f'{self.controller_label} + {self.observer_label}'


@dataclass
class RunResult:
    spec: RunSpec
    bag: Path
    failed: str | None = None       # why, None when the run reached end_time
    wall: float = 0.0
    analysis: object = None          # auv_bag.analyze.Analysis when the bag could be read


def _entry(item, key: str) -> tuple[str, str, dict]:
    """(label, name, params) of a controllers/observers entry."""
    if isinstance(item, str):
        return item, item, {}
    if not isinstance(item, dict) or key not in item:
        raise CampaignError(f'{item!r}: expected a name or a mapping with {key!r}')
    return str(item.get('label', item[key])), str(item[key]), dict(item.get('params') or {})


def load_campaign(path: str | Path) -> tuple[dict, list[RunSpec]]:
    """The campaign's settings and its runs, in order (groups, scenarios, laws, observers)."""
    try:
        config = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise CampaignError(f'{path}: not YAML ({exc})') from exc
    if not isinstance(config, dict) or not config.get('groups'):
        raise CampaignError(f'{path}: needs a `groups` list')
    runs: list[RunSpec] = []
    for group in config['groups']:
        if not group.get('controllers') or not group.get('scenarios'):
            raise CampaignError(f'group {group.get("name")!r}: needs controllers and scenarios')
        for scenario in group['scenarios']:
            for controller in group['controllers']:
                c_label, law, c_params = _entry(controller, 'law')
                for observer in group.get('observers') or ['none']:
                    o_label, name, o_params = _entry(observer, 'name')
                    sim = {'initial_state': scenario.get('initial_state',
                                                         DEFAULT_INITIAL_STATE),
                           **(scenario.get('sim') or {})}
                    runs.append(RunSpec(
                        len(runs), str(group.get('name', f'group {len(runs)}')),
                        str(scenario.get('name', 'scenario')), c_label, law, o_label, name,
                        str(scenario.get('profile', group.get(
                            'profile', config.get('profile', 'remus_thesis')))),
                        float(scenario.get('duration', group.get(
                            'duration', config.get('duration', 30.0)))), sim,
                        {**(scenario.get('controller') or {}), **c_params},
                        {**(scenario.get('observer') or {}), **o_params}))
    return config, runs


def _start(executable: str, args: list[str], env: dict, log_path: Path) -> NodeProcess:
    """start_node with an explicit child environment (the run's ROS_DOMAIN_ID)."""
    with open(log_path, 'w') as log:
        process = subprocess.Popen([entry_point(executable), *args], stdout=log,
                                   stderr=subprocess.STDOUT, env=env, stdin=subprocess.DEVNULL)
    return NodeProcess(executable, process, log_path)


def _ros_args(parameters: dict, remaps: dict | None = None) -> list[str]:
    args = ['--ros-args', '--params-file', str(CONFIG / 'lockstep.yaml')]
    for name, value in parameters.items():
        args += ['-p', f'{name}:={format_parameter(value)}']
    for source, target in (remaps or {}).items():
        args += ['-r', f'{source}:={target}']
    return args


def _tail(process: NodeProcess, lines: int = 3) -> str:
    text = [line for line in process.output().splitlines() if line.strip()]
    return ' / '.join(text[-lines:]) or 'no output'


def execute(spec: RunSpec, output: Path, domain: int) -> RunResult:
    """Run one loop (recorder first, then sim, observer, controller) until end_time."""
    bag = output / 'bags' / spec.name
    logs = output / 'logs' / spec.name
    logs.mkdir(parents=True, exist_ok=True)
    bag.parent.mkdir(parents=True, exist_ok=True)
    result = RunResult(spec, bag)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    start = time.monotonic()
    processes: list[NodeProcess] = []
    try:
        recorder = _start('auv_bag', ['record', '-o', str(bag), '--use-sim-time'], env,
                          logs / 'auv_bag_record.log')
        processes.append(recorder)
        while 'recording' not in recorder.output():
            if recorder.process.poll() is not None:
                result.failed = f'auv_bag record exited {recorder.process.returncode}: ' \
                                f'{_tail(recorder)}'
                return result
            if time.monotonic() - start > RECORDER_READY_TIMEOUT:
                result.failed = 'auv_bag record did not start'
                return result
            time.sleep(0.05)
        profile = {'vehicle_profile': spec.profile}
        sim = {'lockstep': True, 'end_time': spec.duration, 'lockstep_min_subscribers': 1,
               **profile, **spec.sim}
        remaps = {'state_estimate': 'ground_truth'} if spec.observer == 'none' else {}
        processes += [
            _start('auv_sim_node', _ros_args(sim), env, logs / 'auv_sim_node.log'),
            _start('auv_observer_node', _ros_args(
                {'observer': spec.observer, **profile, **spec.observer_params}), env,
                logs / 'auv_observer_node.log'),
            _start('auv_controller_node', _ros_args(
                {'controller': spec.law, **profile, **spec.controller_params}, remaps), env,
                logs / 'auv_controller_node.log')]
        timeout = max(60.0, spec.duration * 10.0)
        while END_MARK not in processes[1].output():
            dead = [p for p in processes if p.process.poll() is not None]
            if dead:
                result.failed = (f'{dead[0].name} exited {dead[0].process.returncode}: '
                                 f'{_tail(dead[0])}')
                return result
            if time.monotonic() - start > timeout:
                result.failed = (f'timed out after {timeout:.0f} s of wall time; sim: '
                                 f'{_tail(processes[1], 1)}')
                return result
            time.sleep(0.05)
        time.sleep(1.2)         # the sim's last /diagnostics (once a second of wall time)
    finally:
        result.wall = time.monotonic() - start
        for process in processes:
            process.stop()
    return result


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


def run_campaign(path: str | Path, output: Path, jobs: int) -> list[RunResult]:
    """Every run of the campaign, `jobs` at a time, each on a domain of its own; analysed."""
    from auv_bag.analyze import analyze

    _, specs = load_campaign(path)
    output.mkdir(parents=True, exist_ok=True)
    jobs = max(1, min(jobs, len(specs)))
    domains: queue.Queue = queue.Queue()
    for _ in range(jobs):
        domains.put(allocate_domain_id())
    progress = Progress(len(specs))

    def task(spec: RunSpec) -> RunResult:
        domain = domains.get()
        try:
            result = execute(spec, output, domain)
        except Exception as exc:                 # reported, never dropped
            result = RunResult(spec, output / 'bags' / spec.name,
                               failed=f'{type(exc).__name__}: {exc}')
        finally:
            domains.put(domain)
        progress.advance(result.failed is not None)
        return result
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        results = list(pool.map(task, specs))
    for result in results:
        if result.bag.exists():
            try:
                result.analysis = analyze(result.bag)
            except Exception as exc:
                result.failed = (result.failed or '') + f' (bag unreadable: {exc})'
        elif result.failed is None:
            result.failed = 'no bag was written'
    return results


REPORT_COLUMNS = ('settling 2 % (s)', 'overshoot (%)', 'rise 10-90 (s)', 'ss error (m)',
                  'IAE (m s)', 'ISE (m^2 s)', 'effort (rad^2 s)', 'peak |d| (rad)',
                  'at limit (s)', 'J (3.28)', 'est RMS z/theta/w/q', 'misses', 'rejected')


def report(config: dict, source: str, results: list[RunResult]) -> str:
    """The Markdown report: one section per scenario group, every run a row."""
    from auv_bag.analyze import COLUMNS, row, status

    lines = [f'# Campaign {config.get("name", Path(source).stem)}', '',
             f'Generated by `auv_bag campaign {source}` on '
             f'{datetime.datetime.now().isoformat(timespec="seconds")}. Every run goes through '
             'the three nodes from their entry points in lockstep, on a ROS domain of its own, '
             'recorded by `auv_bag record --use-sim-time`; metrics by `auv_bag analyze` '
             '(docs/bags.md). Settling and overshoot are relative to the initial error.', '']
    index = [COLUMNS.index(c) for c in REPORT_COLUMNS]
    head = ('run', 'scenario', 'status', *REPORT_COLUMNS)
    groups: dict[str, list[RunResult]] = {}
    for result in results:
        groups.setdefault(result.spec.group, []).append(result)
    notes = {str(g.get('name')): g.get('note', '') for g in config.get('groups', [])}
    for group, members in groups.items():
        spec = members[0].spec
        lines += [f'## {group}', '', f'Vehicle `{spec.profile}`, {spec.duration:g} s of '
                  f'vehicle time. {notes.get(group, "")}'.rstrip(), '',
                  '| ' + ' | '.join(h.replace('|', '\\|') for h in head) + ' |',
                  '|' + ' --- |' * len(head)]
        details = []
        for result in members:
            analysis = result.analysis
            if analysis is not None:
                cells = row(analysis)
                state = status(analysis)
                if state == 'DIVERGED':
                    state = f'DIVERGED (final depth {analysis.data.truth.values[-1, 0]:.3g} m)'
                metrics = [cells[i] for i in index]
                details += [f'- {result.spec.name}: {item}'
                            for item in analysis.switches + analysis.notes]
            else:
                state, metrics = 'FAILED', [''] * len(index)
            if result.failed:
                state, metrics = f'FAILED: {result.failed}', [''] * len(index)
            cells = [result.spec.label, result.spec.scenario, state, *metrics]
            lines.append('| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
        lines += [''] + details + ([''] if details else [])
    return '\n'.join(lines) + '\n'


def add_parser(verbs) -> None:
    """The `campaign` subcommand of auv_bag."""
    parser = verbs.add_parser('campaign', help='run a controllers x observers x scenarios '
                              'matrix through the nodes, record, analyze and report')
    parser.add_argument('config', help='campaign YAML (config/campaigns/)')
    parser.add_argument('-j', '--jobs', type=int, default=os.cpu_count() or 1,
                        help='runs in parallel (default: the CPU count)')
    parser.add_argument('--output-dir', help='default runs/campaign-<time>')
    parser.set_defaults(run=run)


def run(options) -> int:
    """`auv_bag campaign`: 0 when every run reached its end (diverged ones included)."""
    from auv_bag.analyze import text_table, write_csv

    try:
        config, _ = load_campaign(options.config)
    except CampaignError as exc:
        print(f'auv_bag campaign: error: {exc}', file=sys.stderr)
        return 2
    output = Path(options.output_dir or datetime.datetime.now().strftime(
        'runs/campaign-%Y%m%d-%H%M%S'))
    if output.exists() and any(output.iterdir()):
        print(f'auv_bag campaign: error: {output} exists and is not empty', file=sys.stderr)
        return 2
    results = run_campaign(options.config, output, options.jobs)
    analysed = [r.analysis for r in results if r.analysis is not None]
    if analysed:
        print(text_table(analysed))
        write_csv(analysed, output / 'analysis.csv')
    path = output / 'report.md'
    path.write_text(report(config, options.config, results))
    failed = [r for r in results if r.failed]
    for result in failed:
        print(f'FAILED {result.spec.name}: {result.failed}', file=sys.stderr)
    print(f'wrote {path} ({len(results)} runs, {len(failed)} failed)')
    return 1 if failed else 0
