"""The campaign file (`auv_bag campaign CONFIG.yaml`): its runs as RunSpecs and their outcomes
as RunResults. The file format is described in `auv_bag.campaign` and docs/bags.md."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from auv_model.profiles import read_yaml_file

DEFAULT_INITIAL_STATE = [1.0, 0.0, 0.0, 0.0]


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


def _entry(item, key: str) -> tuple[str, str, dict]:
    """(label, name, params) of a controllers/observers entry."""
    if isinstance(item, str):
        return item, item, {}
    if not isinstance(item, dict) or key not in item:
        raise CampaignError(f'{item!r}: expected a name or a mapping with {key!r}')
    return str(item.get('label', item[key])), str(item[key]), dict(item.get('params') or {})


CAMPAIGN_MAX_BYTES = 1 << 20      # a campaign spec is a short YAML file
CAMPAIGN_MAX_DEPTH = 32


def load_campaign(path: str | Path) -> tuple[dict, list[RunSpec]]:
    """The campaign's settings and its runs, in order (groups, scenarios, laws, observers)."""
    try:
        config = read_yaml_file(Path(path), 'campaign spec', CAMPAIGN_MAX_BYTES,
                                CAMPAIGN_MAX_DEPTH)
    except ValueError as exc:
        raise CampaignError(str(exc)) from exc
    if not isinstance(config, dict) or not isinstance(config.get('groups'), list) \
            or not config['groups']:
        raise CampaignError(f'{path}: needs a `groups` list')
    runs: list[RunSpec] = []
    for group in config['groups']:
        if not isinstance(group, dict):
            raise CampaignError(f'{path}: each group is a mapping with controllers and '
                                f'scenarios, not {group!r:.60}')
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
