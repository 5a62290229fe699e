"""The vehicle campaign's metrics (auv_bag/vehicle_metrics.py) on synthetic signals, each
against an independent computation: peak fin rate, time at the angle limit, the recoverable
margin along a run (against RecoverableRegion.margin sample by sample), the run's actuator
from the sim parameters, the step metrics against a known step, and the fin limit analyze
reads from the sim's /diagnostics."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from auv_bag.analyze import Analysis, BagData, ParameterChange, Signal, plant_limit
from auv_bag.vehicle_metrics import (AT_LIMIT_TOLERANCE, recoverable_margins,
                                     recoverable_region, run_actuator, time_at_angle_limit,
                                     vehicle_metrics)
from auv_model.metrics import peak_rate
from auv_model.actuator import ActuatorSpec
from auv_model.profiles import load_profile

EMPTY = Signal(np.zeros(0), np.zeros((0, 1)))


def test_peak_rate_of_a_rate_limited_ramp_and_of_a_sine():
    t = np.arange(0.0, 10.0, 0.01)
    ramp = np.clip(0.5 * (t - 1.0), 0.0, 0.2374)      # slews at 0.5 rad/s, then holds
    assert peak_rate(t, ramp) == pytest.approx(0.5, rel=1e-9)
    fine = np.linspace(0.0, 2.0 * math.pi, 200_001)
    # max |d/dt 0.2 sin(3 t)| = 0.6; the difference quotient is below it by O(h^2)
    assert peak_rate(fine, 0.2 * np.sin(3.0 * fine)) == pytest.approx(0.6, rel=1e-8)
    assert math.isnan(peak_rate(t[:1], ramp[:1]))


def test_time_at_the_angle_limit_counts_a_fin_within_the_tolerance():
    limit = 0.2374
    t = np.linspace(0.0, math.pi, 300_001)
    fin = np.clip(2.0 * limit * np.sin(t), -limit, limit)
    # |d| >= limit - tol where sin t >= (limit - tol) / (2 limit): an interval around pi/2
    edge = math.asin((limit - AT_LIMIT_TOLERANCE) / (2.0 * limit))
    expected = math.pi - 2.0 * edge
    dt = t[1] - t[0]
    assert time_at_angle_limit(t, fin, limit) == pytest.approx(expected, abs=2 * dt)
    # A lagging fin that creeps up to within half the tolerance counts; one 10 x the
    # tolerance short does not.
    t = np.linspace(0.0, 4.0, 401)
    near = np.where(t >= 1.0, limit - 0.5 * AT_LIMIT_TOLERANCE, 0.0)
    short = np.where(t >= 1.0, limit - 10.0 * AT_LIMIT_TOLERANCE, 0.0)
    assert time_at_angle_limit(t, -near, limit) == pytest.approx(3.0, abs=0.011)
    assert time_at_angle_limit(t, short, limit) == 0.0
    assert math.isnan(time_at_angle_limit(t, near, math.inf))


@pytest.mark.parametrize('profile', ['remus_thesis', 'remus_min_phase'])
def test_recoverable_margins_are_the_regions_margin_sample_by_sample(profile):
    region = recoverable_region(profile, load_profile(profile).actuator)
    rng = np.random.default_rng(7)
    states = rng.normal(size=(300, 4)) * [3.0, 0.3, 0.3, 0.3]
    limit = region.actuator.angle_limit
    fins = rng.choice([-limit, 0.0, limit, 0.1], size=300) + np.repeat(
        rng.uniform(-0.05, 0.05, size=30), 10)      # held fins repeat, as a sampled fin does
    references = np.repeat([0.0, 5.0, 10.0], 100)
    expected = [region.margin(x, r, d) for x, r, d in zip(states, references, fins)]
    assert recoverable_margins(region, states, references, fins) == pytest.approx(
        expected, rel=1e-12, abs=1e-12)
    assert min(expected) < 0.0 < max(expected)          # both sides of the boundary drawn


def test_an_ideal_fin_has_an_infinite_region():
    region = recoverable_region('remus_thesis', ActuatorSpec())
    assert region.infinite
    assert np.all(recoverable_margins(region, np.ones((5, 4)), 0.0, 0.0) == 1.0)


def test_run_actuator_from_the_sim_parameters():
    profile = load_profile('remus_thesis')
    assert run_actuator(profile, {'actuator': 'profile'}) == profile.actuator
    assert not profile.actuator.ideal
    assert run_actuator(profile, {'stern_plane_limit': 0.3, 'fin_time_constant': 0.05}) == \
        ActuatorSpec(0.3, math.inf, 0.05)
    assert run_actuator(profile, {}).ideal
    assert run_actuator(profile, {'actuator': 'ideal'}).ideal


def synthetic_step(step: float, tau: float, limit: float, duration: float = 30.0,
                   rate: float = 100.0) -> tuple[BagData, np.ndarray]:
    """A first-order approach from rest at 0 m to `step` (time constant tau) with a fin that
    sits on the limit for the first second, then decays; the depth_setpoint topic holds the
    step. Returns the data and the time samples."""
    t = np.arange(0.0, duration + 0.5 / rate, 1.0 / rate)
    depth = step * (1.0 - np.exp(-t / tau))
    pitch = 0.2 * np.exp(-t) * np.sin(t)
    w = 0.05 * np.exp(-t)
    q = np.gradient(pitch, t)
    fin = np.where(t < 1.0, limit, limit * np.exp(-(t - 1.0)))
    data = BagData(Path('x'), Signal(t, np.column_stack([depth, pitch, w, q])), EMPTY,
                   Signal(t, fin[:, None]), Signal(t, fin[:, None]),
                   Signal(t, np.full((len(t), 1), step)))
    return data, t


def test_vehicle_metrics_of_a_synthetic_step():
    profile = 'remus_thesis'
    actuator = load_profile(profile).actuator
    region = recoverable_region(profile, actuator)
    step, tau = 5.0, 2.0
    data, t = synthetic_step(step, tau, actuator.angle_limit)
    analysis = Analysis('x', data=data, max_pitch_deg=11.0, diverged=False)
    result = vehicle_metrics(analysis, region, step, t_star=4.0)
    # |e| = step e^(-t/tau) enters the 2 % band at tau ln 50; settling is the first sample
    # after it
    assert result.settling_time == pytest.approx(tau * math.log(50.0), abs=0.011)
    assert result.settling_ratio == pytest.approx(result.settling_time / 4.0)
    assert result.t_star == 4.0 and result.step == step
    assert result.overshoot_percent == 0.0
    assert result.max_pitch_deg == 11.0 and not result.diverged
    assert result.peak_fin == pytest.approx(actuator.angle_limit)
    # on the limit over [0, 1) s and the first sample of the decay
    assert result.time_at_limit == pytest.approx(1.0, abs=0.011)
    fin = data.fin.values[:, 0]
    assert result.peak_fin_rate == pytest.approx(np.max(np.abs(np.diff(fin) / np.diff(t))))
    expected = min(region.margin(x, step, d) for x, d in zip(data.truth.values, fin))
    assert result.min_margin == pytest.approx(expected, rel=1e-12)
    assert result.notes == []
    # Without T* no ratio; a reference that does not end at the step is noted.
    again = vehicle_metrics(analysis, region, 6.0)
    assert math.isnan(again.settling_ratio) and math.isnan(again.t_star)
    assert 'not at the step target 6 m' in again.notes[0]


def test_vehicle_metrics_of_an_overshoot_and_of_an_ideal_fin():
    step, tau = 1.0, 1.0
    data, t = synthetic_step(step, tau, 0.2)
    overshooting = step * (1.0 - np.exp(-t / tau) * np.cos(2.0 * t))
    data.truth.values[:, 0] = overshooting
    region = recoverable_region('remus_thesis', ActuatorSpec())
    result = vehicle_metrics(Analysis('x', data=data), region, step)
    beyond = 100.0 * max(0.0, float((overshooting - step).max())) / step
    assert result.overshoot_percent == pytest.approx(beyond)
    assert beyond > 1.0
    assert math.isnan(result.min_margin) and math.isnan(result.time_at_limit)
    assert math.isinf(result.angle_limit)


def test_plant_limit_prefers_the_sims_diagnostics():
    data = BagData(Path('x'), *(EMPTY,) * 5)
    assert plant_limit(data) == 0.0
    data.parameters.append(ParameterChange('auv_sim', 'stern_plane_limit', 0.0, 0.0, True))
    assert plant_limit(data) == 0.0
    # actuator: profile leaves the parameter at 0; the plant's limit is in /diagnostics
    data.diagnostics['auv_sim'] = {'stern_plane_limit': '0.2374'}
    assert plant_limit(data) == 0.2374
    data = dataclasses.replace(data, diagnostics={})
    data.parameters[0] = ParameterChange('auv_sim', 'stern_plane_limit', 0.3, 0.0, True)
    assert plant_limit(data) == 0.3
