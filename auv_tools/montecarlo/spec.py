"""The `monte_carlo:` block of a campaign file: N runs drawn from one seed for a list of laws
and observers, per condition (docs/robustness.md has the format). ROS-free.

```yaml
monte_carlo:
  seed: 12                  # the campaign's seed: run i draws from SeedSequence([seed, i])
  runs: 40                  # draws per law x observer x condition
  laws: [lqr, full_state_smc]
  observers: [kalman]       # `none` = state feedback
  profile: remus_thesis
  duration: 40.0            # s of vehicle time per run
  factors: {all: {dist: uniform, percent: 20}}   # or per coefficient (Mw: {...})
  steps: {min: 1, max: 10, every: 1}            # or a list [1, 5, 10]
  initial_state: {spread: [0.0, 0.02, 0.0, 0.0]} # uniform +- spread around rest at 0 m
  noise: on                 # on (the sim's default levels), off, or {depth_noise_std: ...}
  input_uncertainty: 0.0    # rad (thesis 4.5.2), the sim's uniform input disturbance
  success_hold: 5.0         # s the depth must stay in the 2 % band at the end
  min_time: true            # the ratio to T* (auv_model/min_time.py) per step
  sim: {}                   # further node parameters, the same for every run
  controller: {}
  observer: {}
  conditions:               # optional: each overrides the draw keys above
    - {name: "+-10 %", factors: {all: {dist: uniform, percent: 10}}}
    - {name: "+-20 %", factors: {all: {dist: uniform, percent: 20}}}
```"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from auv_model.profiles import HYDRODYNAMIC_COEFFICIENTS, read_yaml_file

DISTRIBUTIONS = ('uniform', 'normal')
ALL = 'all'
BLOCK = 'monte_carlo'
KEYS = ('seed', 'runs', 'laws', 'observers', 'profile', 'duration', 'factors', 'steps',
        'initial_state', 'noise', 'input_uncertainty', 'success_hold', 'min_time', 'sim',
        'controller', 'observer', 'conditions', 'chunk_size')
CONDITION_KEYS = ('name', 'factors', 'steps', 'initial_state', 'noise', 'input_uncertainty')
MAX_RUNS = 1_000_000
MAX_PERCENT = 90.0          # the sim's parameter_uncertainty_percent bound
MAX_BYTES = 1 << 20
MAX_DEPTH = 32


class SpecError(ValueError):
    """The monte_carlo block cannot be used; the message names what is valid."""


@dataclass(frozen=True)
class Factor:
    """One coefficient's factor draw: 1 + X/100 u, u uniform in [-1, 1], or for `normal`
    u ~ N(0, 1/3^2) clipped to [-1, 1] (the bound at three standard deviations)."""

    dist: str
    percent: float


@dataclass(frozen=True)
class Condition:
    """What is drawn for one row group of the table."""

    name: str
    factors: dict[str, Factor]          # coefficient -> its draw (every coefficient listed)
    steps: tuple[float, ...]            # m, chosen uniformly
    spread: tuple[float, float, float, float]
    noise: dict[str, float] | None      # None: the sim's default levels
    input_uncertainty: float

    @property
    def level(self) -> float:
        """The uncertainty level of the condition: its largest factor bound (%)."""
        return max((f.percent for f in self.factors.values()), default=0.0)


@dataclass(frozen=True)
class MonteCarloSpec:
    seed: int
    runs: int
    laws: tuple[str, ...]
    observers: tuple[str, ...]
    profile: str
    duration: float
    conditions: tuple[Condition, ...]
    success_hold: float = 5.0
    min_time: bool = True
    sim: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)
    observer: dict = field(default_factory=dict)
    chunk_size: int = 4
    name: str = 'monte_carlo'
    title: str = ''

    @property
    def cells(self) -> int:
        """Table rows: conditions x laws x observers."""
        return len(self.conditions) * len(self.laws) * len(self.observers)

    @property
    def total(self) -> int:
        """Runs in the campaign: cells x runs."""
        return self.cells * self.runs

    def cell(self, index: int) -> tuple[int, int, int, int]:
        """(condition, law, observer, draw) of global run `index`: the draw slowest, so that
        run `index` is the same run whatever `runs` (a campaign with more runs extends one
        with fewer: resume it with a larger N), the observer fastest."""
        if not 0 <= index < self.total:
            raise SpecError(f'run index {index} out of range: valid 0..{self.total - 1}')
        draw, index = divmod(index, self.cells)
        index, observer = divmod(index, len(self.observers))
        condition, law = divmod(index, len(self.laws))
        return condition, law, observer, draw


def _number(value: Any, what: str, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not low <= value <= high:
        raise SpecError(f'{what} must be a number in [{low:g}, {high:g}], not {value!r:.60}')
    return float(value)


def _integer(value: Any, what: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise SpecError(f'{what} must be an integer in [{low}, {high}], not {value!r:.60}')
    return value


def _names(value: Any, what: str, valid: list[str]) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise SpecError(f'{what} must be a non-empty list of names; valid: {valid}')
    unknown = [v for v in value if v not in valid]
    if unknown:
        raise SpecError(f'{what}: unknown {unknown}; valid: {valid}')
    return tuple(dict.fromkeys(str(v) for v in value))


def _factors(value: Any) -> dict[str, Factor]:
    valid = [ALL, *HYDRODYNAMIC_COEFFICIENTS]
    if not isinstance(value, dict):
        raise SpecError(f'factors must be a mapping {{coefficient or all: {{dist, percent}}}}; '
                        f'coefficients: {valid}')
    chosen: dict[str, Factor] = {}
    for key in sorted(value, key=lambda k: k != ALL):        # `all` first, the others over it
        if key not in valid:
            raise SpecError(f'factors: unknown coefficient {key!r}; valid: {valid}')
        entry = value[key]
        if not isinstance(entry, dict) or set(entry) - {'dist', 'percent'}:
            raise SpecError(f'factors.{key} must be {{dist: uniform|normal, percent: X}}')
        dist = entry.get('dist', 'uniform')
        if dist not in DISTRIBUTIONS:
            raise SpecError(f'factors.{key}.dist {dist!r}: valid: {list(DISTRIBUTIONS)}')
        factor = Factor(dist, _number(entry.get('percent'), f'factors.{key}.percent', 0.0,
                                      MAX_PERCENT))
        for name in HYDRODYNAMIC_COEFFICIENTS if key == ALL else [key]:
            chosen[name] = factor
    return chosen


def _steps(value: Any) -> tuple[float, ...]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value]
    if isinstance(value, dict):
        if set(value) - {'min', 'max', 'every'} or not {'min', 'max'} <= set(value):
            raise SpecError('steps as a range is {min: A, max: B, every: D} (m)')
        low = _number(value['min'], 'steps.min', -1e4, 1e4)
        high = _number(value['max'], 'steps.max', low, 1e4)
        every = _number(value.get('every', 1.0), 'steps.every', 1e-3, 1e4)
        count = int(math.floor((high - low) / every + 1e-9)) + 1
        value = [low + k * every for k in range(count)]
    if not isinstance(value, list) or not value:
        raise SpecError('steps must be a depth change (m), a list of them, or a range '
                        '{min, max, every}')
    steps = tuple(_number(v, 'a step', -1e4, 1e4) for v in value)
    if any(s == 0.0 for s in steps):
        raise SpecError('a step must be a non-zero depth change (m)')
    return steps


def _spread(value: Any) -> tuple[float, float, float, float]:
    if value is None:
        return (0.0, 0.0, 0.0, 0.0)
    spread = value.get('spread') if isinstance(value, dict) else None
    if not isinstance(spread, list) or len(spread) != 4 or set(value) - {'spread'}:
        raise SpecError('initial_state must be {spread: [dz m, dtheta rad, dw m/s, dq rad/s]} '
                        '(uniform +- spread around rest at 0 m)')
    return tuple(_number(v, 'initial_state.spread', 0.0, 10.0) for v in spread)  # type: ignore


def _noise(value: Any) -> dict[str, float] | None:
    from auv_sim_node.parameters import NOISE_PARAMETERS, NO_SENSOR_NOISE

    if value is True or value == 'on':
        return None
    if value is False or value == 'off':
        return dict(NO_SENSOR_NOISE)
    if isinstance(value, dict) and not set(value) - set(NOISE_PARAMETERS):
        return {name: _number(v, f'noise.{name}', 0.0, 10.0) for name, v in value.items()}
    raise SpecError(f'noise must be on, off or a mapping of {list(NOISE_PARAMETERS)}')


def _condition(raw: Mapping[str, Any], name: str) -> Condition:
    return Condition(
        name=str(raw.get('name', name)), factors=_factors(raw.get('factors', {})),
        steps=_steps(raw.get('steps', [10.0])), spread=_spread(raw.get('initial_state')),
        noise=_noise(raw.get('noise', True)),
        input_uncertainty=_number(raw.get('input_uncertainty', 0.0), 'input_uncertainty',
                                  0.0, 1.0))


def _mapping(block: Mapping[str, Any], key: str) -> dict:
    value = block.get(key) or {}
    if not isinstance(value, dict):
        raise SpecError(f'{key} must be a mapping of node parameters')
    return dict(value)


def parse_spec(config: Mapping[str, Any]) -> MonteCarloSpec:
    """The MonteCarloSpec of a campaign document (a mapping with a `monte_carlo` block);
    SpecError with the reason and what is valid."""
    from auv_controller_node.laws import LAWS
    from auv_observer_node.observers import NO_OBSERVER, OBSERVERS

    block = config.get(BLOCK) if isinstance(config, Mapping) else None
    if not isinstance(block, dict):
        raise SpecError(f'the campaign needs a `{BLOCK}:` mapping')
    unknown = sorted(set(block) - set(KEYS))
    if unknown:
        raise SpecError(f'{BLOCK}: unknown key(s) {unknown}; valid: {list(KEYS)}')
    raw_conditions = block.get('conditions')
    if raw_conditions is None:
        conditions = (_condition(block, 'all'),)
    else:
        if not isinstance(raw_conditions, list) or not raw_conditions:
            raise SpecError('conditions must be a non-empty list of mappings')
        parsed = []
        for k, raw in enumerate(raw_conditions):
            if not isinstance(raw, dict) or set(raw) - set(CONDITION_KEYS):
                raise SpecError(f'conditions[{k}] must be a mapping of {list(CONDITION_KEYS)}')
            parsed.append(_condition({**{key: block[key] for key in CONDITION_KEYS[1:]
                                         if key in block}, **raw}, f'condition {k}'))
        conditions = tuple(parsed)
    if len({c.name for c in conditions}) != len(conditions):
        raise SpecError('conditions need distinct names')
    duration = _number(block.get('duration', 40.0), 'duration', 0.01, 1e5)
    hold = _number(block.get('success_hold', 5.0), 'success_hold', 0.0, duration)
    return MonteCarloSpec(
        seed=_integer(block.get('seed'), 'seed', 0, 2 ** 63 - 1),
        runs=_integer(block.get('runs'), 'runs', 1, MAX_RUNS),
        laws=_names(block.get('laws'), 'laws', sorted(LAWS)),
        observers=_names(block.get('observers', ['kalman']), 'observers',
                         sorted([*OBSERVERS, NO_OBSERVER])),
        profile=str(block.get('profile', 'remus_thesis')),
        duration=duration, conditions=conditions, success_hold=hold,
        min_time=bool(block.get('min_time', True)),
        sim=_mapping(block, 'sim'), controller=_mapping(block, 'controller'),
        observer=_mapping(block, 'observer'),
        chunk_size=_integer(block.get('chunk_size', 4), 'chunk_size', 1, 10_000),
        name=str(config.get('name', 'monte_carlo')), title=str(config.get('title', '')))


def load_spec(path: str | Path) -> MonteCarloSpec:
    """parse_spec of a campaign YAML file."""
    try:
        config = read_yaml_file(Path(path), 'campaign spec', MAX_BYTES, MAX_DEPTH)
    except ValueError as exc:
        raise SpecError(str(exc)) from exc
    return parse_spec(config or {})
