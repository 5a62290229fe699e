"""The campaign file (`auv_bag campaign CONFIG.yaml`): its runs as RunSpecs and their outcomes
as RunResults (the file format is described in `auv_bag.campaign` and docs/bags.md); the run
as auv_tools.run runs it (loop_spec) and the analysis of its bag or, for the core engine, its
arrays (analyse_bag), shared by auv_bag.campaign and auv_bag.core_engine."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from auv_model.profiles import read_yaml_file

if TYPE_CHECKING:
    from auv_tools.run import LoopSpec

DEFAULT_INITIAL_STATE = [1.0, 0.0, 0.0, 0.0]
STEP_INITIAL_STATE = [0.0, 0.0, 0.0, 0.0]      # a `step` scenario starts at rest at 0 m
COLUMN_SETS = ('thesis', 'vehicle')            # a group's `columns` (default thesis)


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
    step: float | None = None       # m: a `step` scenario, from rest at 0 m to this depth

    @property
    def name(self) -> str:
        slug = f'{self.scenario}_{self.controller_label}_{self.observer_label}'
        slug = ''.join(c if c.isalnum() or c in '-.' else '_' for c in slug)
        return f'{self.index:03d}_{slug}'

    @property
    def label(self) -> str:
        if self.observer == 'none':
            return f'{self.controller_label}, true state'
        return f'{self.controller_label} + {self.observer_label}'


@dataclass
class RunResult:
    spec: RunSpec
    bag: Path
    failed: str | None = None       # why, None when the run reached end_time
    retried: str | None = None      # why the first attempt was recorded again
    wall: float = 0.0
    analysis: object = None          # auv_bag.analyze.Analysis when the bag could be read
    vehicle: object = None           # auv_bag.vehicle_metrics.VehicleMetrics (vehicle groups)


def _entry(item, key: str) -> tuple[str, str, dict]:
    """(label, name, params) of a controllers/observers entry."""
    if isinstance(item, str):
        return item, item, {}
    if not isinstance(item, dict) or key not in item:
        raise CampaignError(f'{item!r}: expected a name or a mapping with {key!r}')
    return str(item.get('label', item[key])), str(item[key]), dict(item.get('params') or {})


CAMPAIGN_MAX_BYTES = 1 << 20      # a campaign spec is a short YAML file
CAMPAIGN_MAX_DEPTH = 32


def _parameters(where: dict, key: str, what: str) -> dict:
    """The `sim`/`controller`/`observer` mapping of a campaign, group or scenario ({} if
    absent)."""
    value = where.get(key) or {}
    if not isinstance(value, dict):
        raise CampaignError(f'{what}: `{key}` must be a mapping of parameters, not '
                            f'{value!r:.60}')
    return dict(value)


def _step(scenario: dict) -> float | None:
    """The scenario's `step` (m), checked: a finite non-zero number, or None."""
    if 'step' not in scenario:
        return None
    step = scenario['step']
    if isinstance(step, bool) or not isinstance(step, (int, float)) \
            or not math.isfinite(step) or step == 0.0:
        raise CampaignError(f'scenario {scenario.get("name")!r}: step must be a finite '
                            f'non-zero depth change (m), not {step!r:.60}')
    return float(step)


def load_campaign(path: str | Path) -> tuple[dict, list[RunSpec]]:
    """The campaign's settings and its runs, in order (groups, scenarios, laws, observers).
    Node parameters merge from the campaign's `sim`/`controller`/`observer` over the group's
    over the scenario's over the law's or observer's own `params`, the later winning. A
    scenario with `step: Z` starts at rest at 0 m (unless it gives `initial_state`) and has
    the controller generate the constant reference Z (reference.type constant,
    reference.depth Z, unless its parameters say otherwise)."""
    try:
        config = read_yaml_file(Path(path), 'campaign spec', CAMPAIGN_MAX_BYTES,
                                CAMPAIGN_MAX_DEPTH)
    except ValueError as exc:
        raise CampaignError(str(exc)) from exc
    if not isinstance(config, dict) or not isinstance(config.get('groups'), list) \
            or not config['groups']:
        raise CampaignError(f'{path}: needs a `groups` list')
    top = {key: _parameters(config, key, str(path))
           for key in ('sim', 'controller', 'observer')}
    runs: list[RunSpec] = []
    for group in config['groups']:
        if not isinstance(group, dict):
            raise CampaignError(f'{path}: each group is a mapping with controllers and '
                                f'scenarios, not {group!r:.60}')
        if not group.get('controllers') or not group.get('scenarios'):
            raise CampaignError(f'group {group.get("name")!r}: needs controllers and scenarios')
        if group.get('columns', 'thesis') not in COLUMN_SETS:
            raise CampaignError(f'group {group.get("name")!r}: columns must be one of '
                                f'{list(COLUMN_SETS)}, not {group.get("columns")!r:.60}')
        what = f'group {group.get("name")!r}'
        shared = {key: {**top[key], **_parameters(group, key, what)} for key in top}
        for scenario in group['scenarios']:
            if not isinstance(scenario, dict):
                raise CampaignError(f'{what}: each scenario is a mapping, not '
                                    f'{scenario!r:.60}')
            step = _step(scenario)
            where = f'scenario {scenario.get("name")!r}'
            start = STEP_INITIAL_STATE if step is not None else DEFAULT_INITIAL_STATE
            reference = {} if step is None else {'reference.type': 'constant',
                                                 'reference.depth': step}
            for controller in group['controllers']:
                c_label, law, c_params = _entry(controller, 'law')
                for observer in group.get('observers') or ['none']:
                    o_label, name, o_params = _entry(observer, 'name')
                    sim = {'initial_state': scenario.get('initial_state', start),
                           **shared['sim'], **_parameters(scenario, 'sim', where)}
                    runs.append(RunSpec(
                        len(runs), str(group.get('name', f'group {len(runs)}')),
                        str(scenario.get('name', 'scenario')), c_label, law, o_label, name,
                        str(scenario.get('profile', group.get(
                            'profile', config.get('profile', 'remus_thesis')))),
                        float(scenario.get('duration', group.get(
                            'duration', config.get('duration', 30.0)))), sim,
                        {**reference, **shared['controller'],
                         **_parameters(scenario, 'controller', where), **c_params},
                        {**shared['observer'], **_parameters(scenario, 'observer', where),
                         **o_params}, step))
    return config, runs


# --- the run as auv_tools.run runs it, and its analysis (auv_bag.campaign, core_engine) ---

LATE_START = 0.025                    # s: a topic whose first stamp is later missed the start
INCOMPLETE = 'the bag misses the start of the run'


def loop_spec(spec: RunSpec, bag: Path | None = None, realtime: bool = False) -> LoopSpec:
    """The run as auv_tools.run runs it: every node on the run's vehicle profile, in lockstep
    (or with `realtime` at the sim's rates on the wall clock), recorded to `bag`."""
    from auv_tools.run import LoopSpec

    return LoopSpec(controller=spec.law, observer=spec.observer, profile=spec.profile,
                    duration=spec.duration, lockstep=not realtime, sim=spec.sim,
                    observer_params=spec.observer_params,
                    controller_params=spec.controller_params, bag=bag)


def published_topics(spec: RunSpec) -> list[str]:
    """The topics the run's nodes publish at every step, besides ground_truth."""
    return loop_spec(spec).topics()


def check_complete(result: RunResult) -> None:
    """Mark a run failed when its bag misses the start of a topic the loop publishes."""
    data = result.analysis.data
    decoded = {'ground_truth': data.truth, 'stern_plane': data.fin,
               'stern_plane_cmd': data.command, 'state_estimate': data.estimate,
               'depth_setpoint': data.setpoint}
    signals = {topic: decoded[topic] for topic in ['ground_truth', *published_topics(result.spec)]
               if topic in decoded}
    late = [f'{topic} from t = {signal.t[0]:.3f} s' if len(signal) else f'no {topic}'
            for topic, signal in signals.items()
            if not len(signal) or signal.t[0] > LATE_START]
    if late:
        result.failed = f'{INCOMPLETE}: ' + ', '.join(late)


def analyse_bag(result: RunResult, realtime: bool = False, data=None) -> None:
    """result.analysis from result.bag, or from `data` (an auv_bag.analyze.BagData: a core
    run's arrays, auv_bag.core_engine.run_data) where given; a missing or unreadable bag, or
    in lockstep one that misses the start of the run, makes the run failed."""
    from auv_bag.analyze import analyze, analyze_data

    if data is None and not result.bag.exists():
        result.failed = result.failed or 'no bag was written'
        return
    try:
        result.analysis = analyze(result.bag) if data is None else analyze_data(data)
        result.analysis.label = result.spec.label
    except Exception as exc:
        result.failed = (result.failed or '') + f' (bag unreadable: {exc})'
    else:
        if result.failed is None and not realtime:
            check_complete(result)
