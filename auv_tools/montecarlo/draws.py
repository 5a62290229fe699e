"""The draws of one Monte Carlo run, as plain node parameter values. ROS-free.

Run `index` of a campaign is (condition, law, observer, draw i) (MonteCarloSpec.cell); every
random number of the run comes from numpy's SeedSequence([seed, i]) in a fixed order and a
fixed count (9 uniform and 9 normal factor variates, a step variate, 4 initial-state variates,
a noise seed), so that a run is re-created alone, whatever N, whatever the order of execution,
and every law, observer and condition meets the same vehicles (common random numbers: the
+-10 % and +-20 % vehicles of draw i point the same way). The draw becomes the sim's
`parameter_scale.<coefficient>` factors (with parameter_uncertainty_percent 0), its
initial_state, noise levels, `seed` (noise and input-uncertainty streams) and
input_uncertainty, and the controller's constant reference (reference.type constant,
reference.depth = the step): what the nodes take, so the same run goes through the nodes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_model.profiles import HYDRODYNAMIC_COEFFICIENTS
from auv_tools.montecarlo.spec import Condition, MonteCarloSpec

NORMAL_SIGMAS = 3.0          # a `normal` factor's bound is at this many standard deviations
SEED_LIMIT = 2 ** 31 - 1     # the sim's `seed` parameter range


@dataclass(frozen=True)
class Variates:
    """The raw random numbers of draw i (independent of the condition)."""

    uniform: np.ndarray          # (9,) in [-1, 1): one per coefficient
    normal: np.ndarray           # (9,) standard normal
    step: float                  # in [0, 1)
    initial: np.ndarray          # (4,) in [-1, 1)
    noise_seed: int              # the sim's seed


def variates(seed: int, draw: int) -> Variates:
    """Draw i's variates from SeedSequence([seed, i]), always the same count and order."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(draw)]))
    count = len(HYDRODYNAMIC_COEFFICIENTS)
    uniform = rng.uniform(-1.0, 1.0, count)
    normal = rng.standard_normal(count)
    step = float(rng.uniform(0.0, 1.0))
    initial = rng.uniform(-1.0, 1.0, 4)
    noise_seed = int(rng.integers(0, SEED_LIMIT, endpoint=True))
    return Variates(uniform, normal, step, initial, noise_seed)


def factors(condition: Condition, v: Variates) -> dict[str, float]:
    """Each coefficient's factor 1 + X/100 u (uniform u, or normal u clipped to +-1 with the
    bound at NORMAL_SIGMAS)."""
    result = {}
    for k, name in enumerate(HYDRODYNAMIC_COEFFICIENTS):
        factor = condition.factors.get(name)
        if factor is None:
            result[name] = 1.0
            continue
        u = v.uniform[k] if factor.dist == 'uniform' else float(
            np.clip(v.normal[k] / NORMAL_SIGMAS, -1.0, 1.0))
        result[name] = float(1.0 + factor.percent / 100.0 * u)
    return result


@dataclass(frozen=True)
class RunDraw:
    """One run of the campaign: its cell, its draw and the three nodes' parameters."""

    index: int
    condition: str
    level: float                 # % (Condition.level)
    law: str
    observer: str
    draw: int
    seed: int                    # the campaign's seed: SeedSequence([seed, draw])
    noise_seed: int
    step: float
    profile: str
    duration: float
    factors: dict
    initial_state: tuple
    sim: dict
    observer_params: dict
    controller_params: dict


def run_draw(spec: MonteCarloSpec, index: int) -> RunDraw:
    """Run `index` of the campaign with every parameter its three nodes get."""
    c, l, o, i = spec.cell(index)
    condition = spec.conditions[c]
    v = variates(spec.seed, i)
    step = condition.steps[min(int(v.step * len(condition.steps)), len(condition.steps) - 1)]
    scale = factors(condition, v)
    initial = tuple(float(s * u) for s, u in zip(condition.spread, v.initial))
    sim = {**spec.sim, 'vehicle_profile': spec.profile, 'initial_state': list(initial),
           'parameter_uncertainty_percent': 0.0,
           **{f'parameter_scale.{name}': value for name, value in scale.items()},
           **(condition.noise or {}), 'seed': v.noise_seed,
           'input_uncertainty': condition.input_uncertainty}
    observer = {**spec.observer, 'observer': spec.observers[o], 'vehicle_profile': spec.profile}
    controller = {**spec.controller, 'controller': spec.laws[l],
                  'vehicle_profile': spec.profile, 'reference.type': 'constant',
                  'reference.depth': float(step)}
    return RunDraw(index, condition.name, condition.level, spec.laws[l], spec.observers[o], i,
                   spec.seed, v.noise_seed, float(step), spec.profile, spec.duration, scale,
                   initial, sim, observer, controller)
