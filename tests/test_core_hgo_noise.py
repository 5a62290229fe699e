"""The high-gain observers under the default sensor noise (issue 10): their default eps (0) is
designed from the model and the noise (hgo_common.designed_eps, docs/observers.md, "The HGOs
under sensor noise"), and with it the vehicle settles where the thesis's eps lose it.

ROS-free: the eps rule on the observers themselves, and one lockstep run per observer through
auv_tools.core_loop.run_core_loop (the nodes' own objects): remus_thesis, lqr, the real fin
(`actuator: profile`) and the sim's default sensor noise, from rest to a 10 m constant
reference, 30 s."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_model import DivingPlaneModel, load_profile
from auv_observer_node.observers import make_observer
from auv_observer_node.observers.hgo_common import (heave_error_variance,
                                                    model_error_covariance, vehicle_speed)
from auv_tools.core_loop import run_core_loop

PERIOD = 0.01
HGOS = ('hgo_reduced', 'hgo_full')
STEP = 10.0
DURATION = 30.0
# The noise parameters each observer reads (hgo_full: depth only).
NOISE = {'hgo_reduced': ('depth_noise_std', 'pitch_noise_std', 'pitch_rate_noise_std'),
         'hgo_full': ('depth_noise_std',)}


@pytest.fixture(scope='module')
def model() -> DivingPlaneModel:
    return DivingPlaneModel.from_profile(load_profile('remus_thesis'))


def scaled_noise(model: DivingPlaneModel, name: str, factor: float) -> dict[str, float]:
    defaults = make_observer(name, model, PERIOD).params
    return {key: factor * float(defaults[key]) for key in NOISE[name]}


@pytest.mark.parametrize('name', HGOS)
def test_more_sensor_noise_gives_a_larger_eps_within_the_speed_bound(model, name) -> None:
    """Measured on remus_thesis (eps in s): hgo_reduced 0.184 / 0.346 at a quarter of / the
    default noise, hgo_full 0.273 / 0.378; the bound is 1 / max|eig(A)| = 0.378 s (both
    observers' slowest root is -1)."""
    quarter = make_observer(name, model, PERIOD, scaled_noise(model, name, 0.25)).eps
    default = make_observer(name, model, PERIOD).eps
    assert quarter < 0.9 * default
    assert default <= 1.0 / vehicle_speed(model) * (1.0 + 1e-9)
    assert make_observer(name, model, PERIOD, {'eps': 0.05}).eps == 0.05     # given: kept


@pytest.mark.parametrize('name', HGOS)
def test_the_designed_eps_minimises_the_heave_error(model, name) -> None:
    """No eps nearby (-10 %, and +10 % where the speed bound allows) has a smaller steady-state
    heave-velocity error variance under the same noise and model error."""
    noise = scaled_noise(model, name, 0.25)          # an interior minimum for both observers
    designed = make_observer(name, model, PERIOD, noise)
    model_error = model_error_covariance(model, PERIOD)
    best = heave_error_variance(designed, model_error)
    for factor in (0.9, 1.1):
        other = make_observer(name, model, PERIOD, {**noise, 'eps': designed.eps * factor})
        assert heave_error_variance(other, model_error) >= best
    # the thesis's eps under the same noise: orders of magnitude worse
    thesis = make_observer(name, model, PERIOD, {**noise, 'eps': 0.005})
    assert heave_error_variance(thesis, model_error) > 100.0 * best


@pytest.fixture(scope='module', params=HGOS)
def noisy_dive(request):
    run = run_core_loop(DURATION, {'actuator': 'profile', 'initial_state': [0.0] * 4},
                        {'observer': request.param},
                        {'actuator': 'profile', 'controller': 'lqr',
                         'reference.type': 'constant', 'reference.depth': STEP})
    return request.param, run


# Measured (this run, 30 s): the largest |w - w_hat| 0.0288 m/s (hgo_reduced) and 0.0318 m/s
# (hgo_full), against ~2.5 m/s rms with the thesis's eps (the vehicle lost); 2 % settling
# 19.43 s / 18.88 s, largest depth error after 25 s 0.008 m / 0.075 m (band 0.2 m).
W_ERROR_BOUND = 0.06
SETTLED_BY = 25.0


def test_the_heave_estimate_stays_accurate_under_noise(noisy_dive) -> None:
    name, run = noisy_dive
    assert run.vehicle_lost is None, name
    _, error = run.estimate_error()
    assert np.max(np.abs(error[:, 2])) < W_ERROR_BOUND, name


def test_the_dive_settles_under_noise(noisy_dive) -> None:
    name, run = noisy_dive
    stamps, truth = run.truth.arrays()
    t = stamps * 1e-9
    late = np.abs(truth[t >= SETTLED_BY, 0] - STEP)
    assert np.max(late) <= 0.02 * STEP, name
    assert math.isfinite(float(np.max(np.abs(truth[:, 1]))))
