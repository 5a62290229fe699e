"""The nonlinear model of thesis eq. 3.1/3.2, its linearisation (3.6/3.7), and the plant
simulator (RK4 under a zero-order hold, fin limit and lag, uncertainty, noise, command check)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from auv_controller_node.laws import make_law
from auv_model import DivingPlaneModel, load_profile
from auv_model.integrate import rk4_integrate, rk4_step
from auv_model.command import check_command
from auv_sim_node.plant import PlantConfig, PlantSimulator
from auv_model.reference import Reference

PERIOD = 0.01          # s, controller period (100 Hz)


def _numeric_jacobians(model: DivingPlaneModel, x0: np.ndarray, d0: float,
                       h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central finite differences of f(x, d)."""
    a = np.zeros((4, 4))
    for j in range(4):
        step = np.zeros(4)
        step[j] = h
        a[:, j] = (model.f(x0 + step, d0) - model.f(x0 - step, d0)) / (2.0 * h)
    b = ((model.f(x0, d0 + h) - model.f(x0, d0 - h)) / (2.0 * h))[:, None]
    return a, b


# --- Model ----------------------------------------------------------------------------------

@pytest.mark.parametrize('x0, d0', [
    (np.zeros(4), 0.0),
    (np.array([3.0, 0.2, -0.4, 0.1]), 0.05),
    (np.array([-1.0, -0.7, 1.3, -0.5]), -0.2),
    (np.array([10.0, 1.2, 0.8, 2.0]), 0.3),
])
def test_linearize_matches_finite_differences(any_model: DivingPlaneModel, x0: np.ndarray,
                                              d0: float) -> None:
    a, b = any_model.linearize(x0, d0)
    a_num, b_num = _numeric_jacobians(any_model, x0, d0)
    np.testing.assert_allclose(a, a_num, rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(b, b_num, rtol=0.0, atol=1e-6)


def test_linearize_at_origin_is_thesis_3_6_3_7(thesis_model: DivingPlaneModel) -> None:
    a, b = thesis_model.linearize()
    # Thesis (3.6): row 1 is [0, -u, 1, 0]; (3.7): B = [0, 0, B31, B41]^T.
    np.testing.assert_allclose(a[0], [0.0, -thesis_model.u, 1.0, 0.0])
    np.testing.assert_allclose(a[1], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(b[:2, 0], [0.0, 0.0])     # the fin acts on heave and pitch only


def test_coefficients_follow_appendix_a2() -> None:
    p = load_profile('remus_thesis')
    m = DivingPlaneModel.from_profile(p)
    # Thesis A.2 (with the added-mass terms of 3.1 in the denominators).
    assert m.A31 == pytest.approx(p.Zw / (p.m - p.Zwdot))
    assert m.A32 == pytest.approx((p.m * p.u - p.Xudot * p.u + p.Zq) / (p.m - p.Zwdot))
    assert m.B31 == pytest.approx(p.Zuud / (p.m - p.Zwdot))
    assert m.A41 == pytest.approx(p.Mw / (p.Iy - p.Mqdot))
    assert m.A42 == pytest.approx(p.Mq / (p.Iy - p.Mqdot))
    assert m.B41 == pytest.approx(p.Muud / (p.Iy - p.Mqdot))


@pytest.mark.parametrize('depth', [0.0, 1.0, -2.5, 25.0, 300.0])
def test_equilibrium_is_a_rest_point(any_model: DivingPlaneModel, depth: float) -> None:
    x_eq, d_eq = any_model.equilibrium(depth)
    assert x_eq[0] == depth
    np.testing.assert_allclose(any_model.f(x_eq, d_eq), np.zeros(4), atol=1e-12)


# --- Plant RK4 vs solve_ivp ----------------------------------------------------------------

def test_plant_sampled_lqr_matches_solve_ivp(thesis_model: DivingPlaneModel) -> None:
    """PlantSimulator (default PlantConfig: RK4, 1 ms step) under a 100 Hz sampled LQR with
    zero-order hold, 10 s from [1, 0, 0, 0], agrees with solve_ivp (DOP853, rtol=1e-10,
    atol=1e-12, one call per 10 ms interval with the same held command) to 1e-8 in every state
    at every sample (measured: ~1e-14)."""
    law = make_law('lqr', thesis_model)
    x0 = [1.0, 0.0, 0.0, 0.0]
    sim = PlantSimulator(thesis_model, x0, PlantConfig())
    reference = np.array(x0)

    def rhs(_t: float, y: np.ndarray, d: float) -> list[float]:
        return list(thesis_model.derivatives(*y, d))

    worst = 0.0
    for _ in range(round(10.0 / PERIOD)):
        command = law.command(np.array(sim.state), Reference(0.0))
        sim.advance(PERIOD, command)
        assert sim.fin_angle == command           # no limit, no lag, no uncertainty
        sol = solve_ivp(rhs, (0.0, PERIOD), reference, method='DOP853', rtol=1e-10,
                        atol=1e-12, args=(law.command(reference, Reference(0.0)),))
        assert sol.success
        reference = sol.y[:, -1]
        worst = max(worst, float(np.max(np.abs(np.array(sim.state) - reference))))
    assert worst < 1e-10                          # measured 8e-15; the solver's rtol
    assert abs(sim.state[0]) < 0.5                # the loop actually ran and converged


def test_rk4_continuous_feedback_matches_solve_ivp(thesis_model: DivingPlaneModel) -> None:
    """rk4_step with d = -F x inside the right-hand side, 1 ms step, 10 s, vs solve_ivp
    (DOP853, rtol=1e-12, atol=1e-14): max deviation over all samples < 1e-10 (measured
    ~5e-13; RK4's own error at h = 1 ms)."""
    gain = make_law('lqr', thesis_model).gain
    h = 0.001

    def closed_loop(x1: float, x2: float, x3: float, x4: float,
                    _d: float) -> tuple[float, float, float, float]:
        d = -(gain[0] * x1 + gain[1] * x2 + gain[2] * x3 + gain[3] * x4)
        return thesis_model.derivatives(x1, x2, x3, x4, d)

    steps = 10000
    states = np.empty((steps + 1, 4))
    x = (1.0, 0.0, 0.0, 0.0)
    states[0] = x
    for k in range(steps):
        x = rk4_step(closed_loop, x, 0.0, h)
        states[k + 1] = x
    times = np.arange(steps + 1) * h
    sol = solve_ivp(lambda _t, y: closed_loop(*y, 0.0), (0.0, times[-1]), states[0],
                    method='DOP853', rtol=1e-12, atol=1e-14, t_eval=times)
    assert sol.success
    assert np.max(np.abs(sol.y.T - states)) < 1e-10


def test_rk4_step_is_the_fourth_order_taylor_map_on_affine_systems() -> None:
    """For x' = M x + g d, one classical RK4 step equals
    x + sum_{k=1..4} h^k / k! M^(k-1) (M x + g d) exactly (up to round-off)."""
    rng = np.random.default_rng(12)
    m = rng.normal(size=(4, 4))
    g = rng.normal(size=4)

    def rhs(x1: float, x2: float, x3: float, x4: float,
            d: float) -> tuple[float, float, float, float]:
        return tuple(m @ np.array([x1, x2, x3, x4]) + g * d)

    x = rng.normal(size=4)
    for h, d in ((0.1, 0.3), (0.5, -1.0)):
        rate = m @ x + g * d
        expected = x.copy()
        term = rate
        for k in range(1, 5):
            expected = expected + h ** k / math.factorial(k) * term
            term = m @ term
        np.testing.assert_allclose(rk4_step(rhs, tuple(x), d, h), expected, rtol=0.0,
                                   atol=1e-13)


def test_rk4_integrate_splits_into_equal_steps(thesis_model: DivingPlaneModel) -> None:
    x = (0.5, 0.1, -0.2, 0.05)
    by_hand = x
    for _ in range(4):
        by_hand = rk4_step(thesis_model.derivatives, by_hand, 0.02, 0.0025)
    assert rk4_integrate(thesis_model.derivatives, x, 0.02, 0.01, 0.003) == pytest.approx(
        by_hand, abs=1e-15)


def test_plant_advance_uses_the_configured_rk4_step(thesis_model: DivingPlaneModel) -> None:
    """One period is ceil(period / integration_step) equal RK4 steps with d held."""
    x0 = (0.5, 0.1, -0.2, 0.05)
    for step, period in ((0.001, PERIOD), (0.003, PERIOD), (0.02, PERIOD)):
        sim = PlantSimulator(thesis_model, x0, PlantConfig(integration_step=step))
        sim.advance(period, 0.1)
        n = max(1, math.ceil(period / step - 1e-9))
        by_hand = x0
        for _ in range(n):
            by_hand = rk4_step(thesis_model.derivatives, by_hand, 0.1, period / n)
        assert sim.state == pytest.approx(by_hand, abs=1e-15)


def _run_closed_loop(model: DivingPlaneModel, law_name: str, duration: float,
                     config: PlantConfig = PlantConfig()) -> PlantSimulator:
    law = make_law(law_name, model)
    sim = PlantSimulator(model, [1.0, 0.0, 0.0, 0.0], config)
    for _ in range(round(duration / PERIOD)):
        sim.advance(PERIOD, law.command(np.array(sim.state), Reference(0.0)))
    return sim


@pytest.mark.parametrize('law_name, state_bound', [
    # Measured at 20 s from [1, 0, 0, 0], 100 Hz, no limit: LQR max |x| 1.8e-5 (slowest
    # closed-loop poles -0.55 +- 0.66j), pole placement 4.7e-9 (poles -1..-4).
    ('lqr', 1e-4),
    ('pole_placement', 1e-7),
])
def test_linear_laws_regulate_the_nonlinear_plant(thesis_model: DivingPlaneModel,
                                                  law_name: str, state_bound: float) -> None:
    sim = _run_closed_loop(thesis_model, law_name, 20.0)
    assert np.max(np.abs(sim.state)) < state_bound


# --- Actuator: limit, lag, uncertainty, noise -----------------------------------------------

def test_fin_limit_is_respected(thesis_model: DivingPlaneModel) -> None:
    limit = 0.2374
    law = make_law('pole_placement', thesis_model)     # asks for ~11 rad at t = 0
    sim = PlantSimulator(thesis_model, [1.0, 0.0, 0.0, 0.0],
                         PlantConfig(stern_plane_limit=limit))
    saturated = 0
    for _ in range(300):
        command = law.command(np.array(sim.state), Reference(0.0))
        sim.advance(PERIOD, command)
        assert abs(sim.fin_angle) <= limit
        if abs(command) > limit:
            saturated += 1
            assert sim.fin_angle == math.copysign(limit, command)
    assert saturated > 0


def test_fin_lag_is_first_order(thesis_model: DivingPlaneModel) -> None:
    tau, step = 0.1, 0.1
    sim = PlantSimulator(thesis_model, [0.0, 0.0, 0.0, 0.0],
                         PlantConfig(fin_time_constant=tau))
    for _ in range(10):                                # 0.1 s = one time constant
        sim.advance(PERIOD, step)
    # The plant applies the lag exactly for a held target, so it holds to round-off.
    assert sim.fin_angle == pytest.approx(step * (1.0 - math.exp(-1.0)), abs=1e-12)
    assert 0.0 < sim.fin_angle < step
    sim_no_lag = PlantSimulator(thesis_model, [0.0, 0.0, 0.0, 0.0], PlantConfig())
    sim_no_lag.advance(PERIOD, step)
    assert sim_no_lag.fin_angle == step


def _disturbances(model: DivingPlaneModel, seed: int, bound: float, n: int = 500) -> np.ndarray:
    sim = PlantSimulator(model, [0.0] * 4, PlantConfig(input_uncertainty=bound, seed=seed))
    values = []
    for _ in range(n):
        sim.advance(PERIOD, 0.0)
        values.append(sim.disturbance)
        assert sim.fin_angle == sim.disturbance        # command 0, no lag: fin = disturbance
    return np.array(values)


def test_input_uncertainty_bounded_and_seeded(thesis_model: DivingPlaneModel) -> None:
    bound = 0.05
    first = _disturbances(thesis_model, 7, bound)
    assert np.all(np.abs(first) <= bound)
    assert np.max(first) > 0.8 * bound and np.min(first) < -0.8 * bound
    np.testing.assert_array_equal(first, _disturbances(thesis_model, 7, bound))
    assert not np.array_equal(first, _disturbances(thesis_model, 8, bound))


def _measurements(model: DivingPlaneModel, seed: int, n: int = 1000) -> np.ndarray:
    config = PlantConfig(depth_noise_std=0.05, pitch_noise_std=0.01, pitch_rate_noise_std=0.02,
                         seed=seed)
    sim = PlantSimulator(model, [2.0, 0.0, 0.0, 0.0], config)
    rows = []
    for _ in range(n):
        m = sim.measure()
        rows.append((m.depth, m.pitch, m.pitch_rate))
    return np.array(rows)


def test_noise_reproducible_for_a_seed(thesis_model: DivingPlaneModel) -> None:
    first = _measurements(thesis_model, 3)
    np.testing.assert_array_equal(first, _measurements(thesis_model, 3))
    assert not np.array_equal(first, _measurements(thesis_model, 4))
    np.testing.assert_allclose(first.mean(axis=0), [2.0, 0.0, 0.0], atol=0.01)
    np.testing.assert_allclose(first.std(axis=0), [0.05, 0.01, 0.02], rtol=0.1)
    quiet = PlantSimulator(thesis_model, [2.0, 0.1, 0.3, 0.2], PlantConfig()).measure()
    assert (quiet.depth, quiet.pitch, quiet.pitch_rate) == (2.0, 0.1, 0.2)


def test_plant_rejects_bad_initial_state(thesis_model: DivingPlaneModel) -> None:
    for bad in ([0.0, 0.0, 0.0], [0.0, float('nan'), 0.0, 0.0]):
        with pytest.raises(ValueError):
            PlantSimulator(thesis_model, bad, PlantConfig())


# --- Command check --------------------------------------------------------------------------

@pytest.mark.parametrize('names, positions, reason', [
    (['stern_plane'], [float('nan')], 'not_finite'),
    (['stern_plane'], [float('inf')], 'not_finite'),
    (['stern_plane'], [-float('inf')], 'not_finite'),
    (['rudder'], [0.1], 'wrong_joint_name'),
    ([], [], 'wrong_joint_name'),
    (['stern_plane'], [], 'no_position'),
    (['rudder', 'stern_plane'], [0.1], 'no_position'),
    (['stern_plane', 'rudder'], [0.1], 'no_position'),      # positions must match names
    (['stern_plane', 'stern_plane'], [0.1, 0.2], 'wrong_joint_name'),
])
def test_check_command_rejects(names: list[str], positions: list[float], reason: str) -> None:
    result = check_command(names, positions, 0.4)
    assert result.value is None
    assert result.rejected == reason
    assert not result.saturated


@pytest.mark.parametrize('position, limit, value, saturated', [
    (0.1, 0.4, 0.1, False),
    (-0.4, 0.4, -0.4, False),
    (0.9, 0.4, 0.4, True),
    (-2.0, 0.4, -0.4, True),
    (5.0, 0.0, 5.0, False),          # limit 0 = no limit
])
def test_check_command_accepts_and_saturates(position: float, limit: float, value: float,
                                             saturated: bool) -> None:
    result = check_command(['stern_plane'], [position], limit)
    assert result.rejected is None
    assert result.value == value
    assert result.saturated is saturated


def test_check_command_picks_the_stern_plane_entry() -> None:
    result = check_command(['rudder', 'stern_plane'], [0.3, -0.1], 0.4)
    assert result.rejected is None and result.value == -0.1
