"""The recoverable region of the open-loop unstable mode (auv_model.recoverable, issue 10):
the eigen-relations it rests on, the sharper bounds with the fin's lag and rate limit, and,
on the NONLINEAR model with the REMUS 100 actuator, that the bound separates the states the
best-effort fin brings back from those no admissible fin can."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auv_model import DivingPlaneModel, load_profile
from auv_model.actuator import IDEAL_ACTUATOR, ActuatorSpec
from auv_model.integrate import rk4_step
from auv_model.recoverable import RecoverableRegion, travel_cost
from auv_sim_node.plant import PlantConfig, PlantSimulator

PROFILES = ('remus_thesis', 'remus_min_phase')
REMUS_FIN = ActuatorSpec(0.2374, 0.5, 0.1)      # Prestero 2001, issue 10 assumption, MSS
LAG_ONLY = ActuatorSpec(0.2374, math.inf, 0.1)
PERIOD = 0.01         # s, the control period (100 Hz), command held over it
STEP = 0.001          # s, RK4 and fin step
# Measured (bisection on the scale of x0 along ell, bang-bang fin, 15 s): the threshold on
# the nonlinear model is 1.0004 (REMUS fin), 1.0008 (lag only), 0.99999 (no lag) times the
# bound; the margins below are 10 times that discrepancy.
EPS = 0.01


def model_with(profile: str, actuator: ActuatorSpec = REMUS_FIN) -> DivingPlaneModel:
    return dataclasses.replace(DivingPlaneModel.from_profile(load_profile(profile)),
                               actuator=actuator)


def fin_step(fin: float, command: float, act: ActuatorSpec, h: float) -> float:
    """The sim's actuator over h: rate-limited first-order lag toward the clipped command."""
    command = max(-act.angle_limit, min(act.angle_limit, command))
    if act.time_constant == 0.0:
        speed = (command - fin) / h
    else:
        speed = (command - fin) / act.time_constant
    if abs(speed) <= act.rate_limit:
        if act.time_constant == 0.0:
            return command
        return command + (fin - command) * math.exp(-h / act.time_constant)
    return fin + math.copysign(act.rate_limit * h, speed)


def simulate(model: DivingPlaneModel, x0: np.ndarray, fin0: float, policy,
             duration: float) -> tuple[list[float], float]:
    """RK4 on the nonlinear eq. 3.2 with the actuator of `model`; `policy(x, fin)` gives the
    command, held over each PERIOD. Returns the modal coordinate after each period and the
    final fin angle."""
    region = RecoverableRegion.from_model(model)
    x, fin = tuple(float(v) for v in x0), fin0
    modal = []
    for _ in range(round(duration / PERIOD)):
        command = policy(np.array(x), fin)
        assert abs(command) <= model.actuator.angle_limit     # only admissible commands
        for _ in range(round(PERIOD / STEP)):
            fin = fin_step(fin, command, model.actuator, STEP)
            x = rk4_step(model.derivatives, x, fin, STEP)
        modal.append(region.modal(np.array(x)))
    return modal, fin


def state_at_margin(region: RecoverableRegion, margin: float, fin: float | None,
                    side: float) -> np.ndarray:
    """A state with the given margin for the fin at `fin`, on the side `side` (+-1) of the
    interval, with depth and pitch away from rest (they do not enter the coordinate)."""
    lo, hi = region.interval(fin)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    xi = centre + side * (1.0 - margin) * half
    x = xi * region.left_eigenvector        # |ell| = 1
    return x + np.array([2.0, 0.3, 0.0, 0.0])


# --- the eigen-relations ------------------------------------------------------------------
@pytest.mark.parametrize('profile', PROFILES)
def test_the_left_eigenvector_and_the_modal_equation(profile: str) -> None:
    model = model_with(profile)
    region = RecoverableRegion.from_model(model)
    a, b = model.linearize()
    ell, lam = region.left_eigenvector, region.eigenvalue
    assert lam == pytest.approx(max(np.linalg.eigvals(a).real))
    assert lam > 0.5                                      # the open loop is unstable
    np.testing.assert_allclose(ell @ a, lam * ell, atol=1e-12)
    assert np.linalg.norm(ell) == pytest.approx(1.0)
    assert region.input_gain == pytest.approx(float(ell @ b[:, 0])) and region.input_gain > 0
    # No depth or pitch component: xi' = lambda xi + b d holds exactly on the nonlinear model.
    assert ell[0] == 0.0 and ell[1] == 0.0
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, d = rng.uniform(-1.0, 1.0, 4) * [5.0, 1.0, 1.0, 1.0], rng.uniform(-0.3, 0.3)
        assert ell @ model.f(x, d) == pytest.approx(lam * (ell @ x) + region.input_gain * d)
    assert region.instantaneous_bound == pytest.approx(
        region.input_gain * model.actuator.angle_limit / lam)


@pytest.mark.parametrize('profile', PROFILES)
def test_the_lag_bound_is_the_augmented_unstable_mode(profile: str) -> None:
    """Fin as a state, delta' = (delta_c - delta) / tau: the augmented unstable mode has the
    same eigenvalue, left eigenvector [ell, b tau / (1 + lambda tau)] and input gain
    b / (1 + lambda tau); its bound is the region's bound without a rate limit."""
    model = model_with(profile, LAG_ONLY)
    region = RecoverableRegion.from_model(model)
    a, b = model.linearize()
    tau = model.actuator.time_constant
    aug_a = np.block([[a, b], [np.zeros((1, 4)), -np.ones((1, 1)) / tau]])
    aug_b = np.vstack([np.zeros((4, 1)), np.ones((1, 1)) / tau])
    lam, gain = region.eigenvalue, region.input_gain
    ell_aug = np.append(region.left_eigenvector, gain * tau / (1.0 + lam * tau))
    np.testing.assert_allclose(ell_aug @ aug_a, lam * ell_aug, atol=1e-12)
    aug_gain = float(ell_aug @ aug_b[:, 0])
    assert aug_gain == pytest.approx(gain / (1.0 + lam * tau))
    limit = model.actuator.angle_limit
    assert region.bound == pytest.approx(aug_gain * limit / lam)
    # The coordinate is the augmented one, at any fin angle.
    x = np.array([1.0, 0.1, 0.05, -0.02])
    for fin in (-limit, -0.1, 0.0, 0.2, limit):
        assert region.coordinate(x, 1.0, fin) == pytest.approx(
            ell_aug @ np.append(x - [1.0, 0, 0, 0], fin))
        assert region.bound_at(fin) == pytest.approx(region.bound)


@pytest.mark.parametrize('profile', PROFILES)
def test_each_actuator_property_sharpens_the_bound(profile: str) -> None:
    bounds = [RecoverableRegion.from_model(model_with(profile, act)).bound for act in (
        ActuatorSpec(0.2374, math.inf, 0.0), LAG_ONLY, REMUS_FIN)]
    assert bounds[0] > bounds[1] > bounds[2] > 0.0
    region = RecoverableRegion.from_model(model_with(profile))
    assert bounds[0] == pytest.approx(region.instantaneous_bound)
    lam, tau = region.eigenvalue, REMUS_FIN.time_constant
    assert bounds[1] / bounds[0] == pytest.approx(1.0 / (1.0 + lam * tau))


def test_travel_cost_matches_quadrature() -> None:
    """E(e0) = int exp(-lambda s) e(s) ds for the rate-limited lag, against a fine sum."""
    lam, act = 0.8, ActuatorSpec(math.inf, REMUS_FIN.rate_limit, REMUS_FIN.time_constant)
    for e0 in (0.0, 0.03, 0.05, 0.2, 0.47):
        fin, total, h = 0.0, 0.0, 1e-4
        for k in range(int(30.0 / h)):
            total += math.exp(-lam * (k + 0.5) * h) * (e0 - fin) * h
            fin = fin_step(fin, e0, act, h)
        assert travel_cost(e0, lam, act.rate_limit, act.time_constant) == pytest.approx(
            total, rel=1e-3, abs=1e-7)
    # On an array (a batch, auv_tools.batch_loop): each element the float's value bit for bit,
    # both sides of rate_limit * time_constant, e0 <= 0, and without a rate limit.
    e0 = np.array([-0.1, 0.0, 0.03, 0.05, 0.2, 0.47])
    for rate in (act.rate_limit, math.inf):
        assert np.array_equal(travel_cost(e0, lam, rate, act.time_constant), [
            travel_cost(float(e), lam, rate, act.time_constant) for e in e0])


@pytest.mark.parametrize('profile', PROFILES)
def test_margin_is_one_at_rest_zero_on_the_boundary_negative_outside(profile: str) -> None:
    region = RecoverableRegion.from_model(model_with(profile))
    x_eq, _ = region.model.equilibrium(7.0)
    assert region.margin(x_eq, 7.0) == pytest.approx(1.0)
    assert region.margin(x_eq + [3.0, 0.4, 0.0, 0.0], 7.0) == pytest.approx(1.0)
    for fin in (None, -0.2, 0.1):
        for side in (1.0, -1.0):
            for margin in (0.5, 0.0, -0.3):
                x = state_at_margin(region, margin, fin, side)
                assert region.margin(x, 0.0, fin) == pytest.approx(margin, abs=1e-12)


def test_the_ideal_actuator_or_no_unstable_mode_make_the_region_infinite() -> None:
    region = RecoverableRegion.from_model(model_with('remus_thesis', IDEAL_ACTUATOR))
    assert region.infinite and region.bound == math.inf
    assert region.margin(np.array([0.0, 1.0, 50.0, 20.0])) == 1.0
    assert region.eigenvalue > 0.5                  # the mode is there, the fin is unbounded
    stable = dataclasses.replace(model_with('remus_thesis'), A41=-1.0)
    assert np.all(np.linalg.eigvals(stable.linearize()[0]).real <= 1e-12)
    region = RecoverableRegion.from_model(stable)
    assert region.eigenvalue is None and region.bound == math.inf
    assert region.margin(np.array([0.0, 0.0, 5.0, 5.0])) == 1.0


# --- the nonlinear model with the REMUS actuator ----------------------------------------------
@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('fin_at', [0.0, 1.0, -1.0])       # at rest, at +D, at -D
@pytest.mark.parametrize('side', [1.0, -1.0])
def test_inside_the_bound_the_bang_bang_fin_brings_the_mode_back(
        profile: str, fin_at: float, side: float) -> None:
    model = model_with(profile)
    region = RecoverableRegion.from_model(model)
    fin0 = fin_at * model.actuator.angle_limit
    x0 = state_at_margin(region, EPS, fin0, side)
    modal, _ = simulate(model, x0, fin0,
                        lambda x, fin: region.recovering_fin(x, 0.0, fin), duration=15.0)
    assert max(abs(v) for v in modal[-100:]) < 0.05 * region.bound


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('fin_at', [0.0, 1.0, -1.0])
@pytest.mark.parametrize('side', [1.0, -1.0])
def test_outside_the_bound_no_admissible_fin_brings_it_back(
        profile: str, fin_at: float, side: float) -> None:
    model = model_with(profile)
    region = RecoverableRegion.from_model(model)
    limit = model.actuator.angle_limit
    fin0 = fin_at * limit
    x0 = state_at_margin(region, -EPS, fin0, side)
    start = region.modal(x0)
    rng = np.random.default_rng(11)
    policies = [lambda x, fin: region.recovering_fin(x, 0.0, fin),   # the best effort
                lambda x, fin: -math.copysign(limit, start),        # full fin against it
                lambda x, fin: 0.0,
                lambda x, fin: float(rng.uniform(-limit, limit))]
    finals = []
    for policy in policies:
        modal, _ = simulate(model, x0, fin0, policy, duration=8.0)
        assert all(v * start > 0.0 for v in modal)           # never brought back to zero
        assert abs(modal[-1]) > 2.0 * abs(start)               # it grows
        finals.append(abs(modal[-1]))
    assert finals[0] == pytest.approx(min(finals), rel=1e-6)   # bang-bang grows least


@pytest.mark.parametrize('profile', PROFILES)
def test_the_sim_plant_with_fin_limit_and_lag_agrees(profile: str) -> None:
    """The suite's PlantSimulator (angle limit and lag, no rate limit) on both sides of the
    bound without a rate limit."""
    model = model_with(profile, LAG_ONLY)
    region = RecoverableRegion.from_model(model)
    config = PlantConfig(stern_plane_limit=LAG_ONLY.angle_limit,
                         fin_time_constant=LAG_ONLY.time_constant)
    for margin, recovers in ((EPS, True), (-EPS, False)):
        x0 = state_at_margin(region, margin, None, 1.0)
        plant = PlantSimulator(model, x0, config)
        for _ in range(round(8.0 / PERIOD)):
            x = np.array(plant.state)
            plant.advance(PERIOD, region.recovering_fin(x, 0.0, plant.fin_angle))
        xi = region.modal(np.array(plant.state))
        if recovers:
            assert plant.lost is None and abs(xi) < 0.2 * region.bound
        else:
            assert plant.lost is not None or xi > 2.0 * region.modal(x0)
