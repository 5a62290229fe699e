"""The error covariance of the deterministic observers (luenberger, hgo_reduced, hgo_full;
observers/base.py steady_error_covariance): the steady state of each observer's linearised
sampled error dynamics under the sensor noise it assumes (docs/observers.md, "Covariance in
state_estimate"). Its parameters and their defaults, the maps it is computed from against the
Jacobian of the implemented update, and the number itself against the empirical covariance of
x - x_hat in a noisy lockstep core-loop run (auv_tools.core_loop)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from auv_model.model import DivingPlaneModel, Measurement
from auv_model.plausibility import plausible_range
from auv_model.profiles import load_profile
from auv_observer_node.observers import default_parameters, make_observer
from auv_observer_node.observers.base import NOISE_CHANNELS
from auv_observer_node.runner import APPLIED, EstimatorRunner
from auv_tools.core_loop import run_core_loop

PERIOD = 0.01
PROFILES = ('remus_thesis', 'remus_min_phase')
DETERMINISTIC = ('luenberger', 'hgo_reduced', 'hgo_full')
KALMAN = default_parameters('kalman')
NOISE = {f'{c}_noise_std': KALMAN[f'{c}_noise_std'] for c in NOISE_CHANNELS}


def model(profile: str = 'remus_thesis') -> DivingPlaneModel:
    return DivingPlaneModel.from_profile(load_profile(profile))


def noise_names(name: str) -> list[str]:
    return [k for k in default_parameters(name) if k.endswith('_noise_std')]


def test_each_observer_assumes_kalmans_sensor_noise_levels_by_default() -> None:
    """luenberger and hgo_full use the depth only, hgo_reduced the imu too; every default is
    kalman's (which docs/observers.md, "Sensor noise levels", justifies)."""
    assert noise_names('luenberger') == noise_names('hgo_full') == ['depth_noise_std']
    assert noise_names('hgo_reduced') == list(NOISE)
    for name in DETERMINISTIC:
        for key in noise_names(name):
            assert default_parameters(name)[key] == KALMAN[key], (name, key)


@pytest.mark.parametrize('name', DETERMINISTIC)
def test_the_covariance_scales_with_the_noise_variance_and_is_zero_without_noise(
        name: str) -> None:
    """Linear in R: twice every std gives four times P; 0 noise gives exactly 0 (not None:
    the message then says 'known exactly', not 'unknown'). The noise does not change the
    estimate."""
    names = noise_names(name)
    # The HGOs' default eps (0) is designed from these noise levels: hold the nominal one.
    fixed = {'eps': make_observer(name, model(), PERIOD).eps} if name.startswith('hgo') else {}
    nominal = make_observer(name, model(), PERIOD, fixed)
    double = make_observer(name, model(), PERIOD,
                           {**fixed, **{k: 2.0 * default_parameters(name)[k] for k in names}})
    silent = make_observer(name, model(), PERIOD, {**fixed, **{k: 0.0 for k in names}})
    p = nominal.covariance()
    assert p.shape == (4, 4) and np.all(np.diag(p) > 0.0)
    np.testing.assert_allclose(p, p.T, rtol=0, atol=0)
    assert np.linalg.eigvalsh(p).min() > -1e-12 * np.abs(p).max()
    np.testing.assert_allclose(double.covariance(), 4.0 * p, rtol=1e-9, atol=0)
    np.testing.assert_array_equal(silent.covariance(), np.zeros((4, 4)))
    measurement = Measurement(0.3, 0.02, -0.01)
    for observer in (nominal, silent):
        observer.reset(measurement, np.array([0.2, 0.01, 0.05, 0.0]))
        observer.update(Measurement(0.31, 0.021, -0.011), 0.05, PERIOD)
    np.testing.assert_array_equal(nominal.estimate(), silent.estimate())


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('name, params', [('hgo_reduced', {}), ('hgo_reduced', {'eps': 0.05}),
                                          ('hgo_full', {}), ('hgo_full', {'eps': 0.2})])
def test_the_hgo_error_maps_are_the_jacobian_of_the_implemented_update(
        profile: str, name: str, params: dict) -> None:
    """F, G_p, G_n, M, N (hgo_common.error_maps) against central differences of the observer's
    own step and estimate at the origin: true state 0, so the internal state is -e and each
    measurement its noise. Measured agreement: 3.3e-13 relative at worst."""
    observer = make_observer(name, model(profile), PERIOD, params)
    f, g_previous, g_new, m, n = observer.error_maps(PERIOD)
    size, h = observer.state_size, 1e-6

    def step(e: np.ndarray, previous: np.ndarray, new: np.ndarray) -> np.ndarray:
        s = observer._step(-e, Measurement(*previous), Measurement(*new), 0.0, PERIOD)
        return -s

    def output(e: np.ndarray, v: np.ndarray) -> np.ndarray:
        return -observer._saturated(-e, Measurement(*v))

    def jacobian(function, width: int) -> np.ndarray:
        return np.column_stack([(function(d) - function(-d)) / (2.0 * h)
                                for d in np.eye(width) * h])

    zero_e, zero_v = np.zeros(size), np.zeros(3)
    expected = {
        'F': (f, jacobian(lambda d: step(d, zero_v, zero_v), size)),
        'G_p': (g_previous, jacobian(lambda d: step(zero_e, d, zero_v), 3)),
        'G_n': (g_new, jacobian(lambda d: step(zero_e, zero_v, d), 3)),
        'M': (m, jacobian(lambda d: output(d, zero_v), size)),
        'N': (n, jacobian(lambda d: output(zero_e, d), 3)),
    }
    for label, (analytic, numeric) in expected.items():
        scale = max(np.abs(numeric).max(), 1.0)
        np.testing.assert_allclose(analytic, numeric, rtol=0, atol=1e-9 * scale,
                                   err_msg=f'{name} {params} {label}')


def test_the_luenberger_error_map_is_its_update() -> None:
    """Luenberger's update is linear: from x_hat = -e with true state 0, input 0 and depth v,
    x - x_hat after one step is Phi e - Gamma_y v, the map the covariance propagates."""
    observer = make_observer('luenberger', model(), PERIOD)
    phi, gamma = observer._discretization(PERIOD)
    rng = np.random.default_rng(5)
    e, v = rng.normal(size=4), float(rng.normal())
    observer.reset(Measurement(0.0, 0.0, 0.0), -e)
    observer.update(Measurement(v, math.nan, math.nan), 0.0, PERIOD)
    np.testing.assert_allclose(-observer.estimate(), phi @ e - gamma[:, 1] * v, rtol=1e-12,
                               atol=1e-15)


def test_a_gain_change_publishes_the_new_observers_covariance() -> None:
    """The runner records covariance() with every estimate; after a gain change (a new
    observer, runner.replace_observer) the new gains' covariance, computed at its
    construction."""
    slow = make_observer('luenberger', model(), PERIOD)
    fast = make_observer('luenberger', model(), PERIOD, {'poles': [-3.0, -5.0, -7.0, -9.0]})
    runner = EstimatorRunner(slow, plausible_range(load_profile('remus_thesis')),
                             fin_input=APPLIED)
    for k in range(3):
        runner.on_fin(k * 10_000_000, ['stern_plane'], [0.0], k * 10_000_000, True)
        runner.on_depth(k * 10_000_000, 1.0, k * 10_000_000, True)
    np.testing.assert_array_equal(runner.covariance_at(20_000_000), slow.covariance())
    runner.replace_observer(fast)
    np.testing.assert_array_equal(runner.covariance_at(20_000_000), fast.covariance())
    # measured: faster poles, more of the depth noise into the estimate (z variance 2.17x)
    assert fast.covariance()[0, 0] > 1.3 * slow.covariance()[0, 0]


def test_gains_beyond_what_the_equation_resolves_give_no_covariance() -> None:
    """Poles so slow that the error map's spectral radius is 1 - 1e-5 (the Lyapunov equation
    ill-conditioned: measured, a pitch-rate variance of -5.9e-3 came out): None, published
    as 'unknown';
    the observer itself is still accepted as before."""
    observer = make_observer('luenberger', model(), PERIOD,
                             {'poles': [-1e-3, -2e-3, -3e-3, -4e-3]})
    assert observer.covariance() is None


# --- against a noisy closed loop --------------------------------------------------------------
END_TIME = 50.0             # s
SETTLE = 10.0               # s: LQR from x0 = [1 m, 0, 0, 0] has settled, the window is 40 s
SEED = 1
# Linear regime: hgo_reduced at eps 0.05 as well as its default 0.005 (whose 1.9 m/s heave
# velocity error std meets its 5 m/s saturation now and then), hgo_full at eps 0.2 (at its
# default 0.05 the linearised pitch std is 3.1 rad, beyond its 1 rad saturation: not tested).
CASES = {
    'luenberger': ('luenberger', {}),
    'hgo_reduced': ('hgo_reduced', {}),
    'hgo_reduced_eps0.05': ('hgo_reduced', {'eps': 0.05}),
    'hgo_full_eps0.2': ('hgo_full', {'eps': 0.2}),
}
# Tolerance on empirical / published variance: measured 0.964-1.006 (below); one seed's 20 s
# windows ranged 0.89-1.16, 40 s halve that spread.
LOW, HIGH = 0.8, 1.25


@functools.cache
def closed_loop(case: str) -> tuple[np.ndarray, np.ndarray]:
    """(published covariance, x - x_hat over the window) of a lockstep core-loop run:
    remus_thesis, the ideal fin and no input uncertainty given explicitly, the sim's noise at
    the levels the observer assumes (kalman's defaults), the fin input applied, LQR on the
    estimate holding depth 0."""
    name, params = CASES[case]
    profile = {'vehicle_profile': 'remus_thesis'}
    sim = {**profile, 'actuator': 'ideal', 'stern_plane_limit': 0.0, 'fin_time_constant': 0.0,
           'fin_rate_limit': 0.0, 'input_uncertainty': 0.0,
           'initial_state': [1.0, 0.0, 0.0, 0.0], 'seed': SEED, **NOISE}
    given = {**params, **{k: NOISE[k] for k in noise_names(name)}}
    observer = {'observer': name, 'fin_input': APPLIED, **profile,
                **{f'{name}.{k}': v for k, v in given.items()}}
    controller = {'controller': 'lqr', 'actuator': 'ideal', 'depth_setpoint': 0.0, **profile}
    run = run_core_loop(END_TIME, sim=sim, observer=observer, controller=controller)
    assert run.vehicle_lost is None and run.sim_misses == 0
    stamps, error = run.estimate_error()
    published = make_observer(name, model(), PERIOD, given).covariance()
    return published, error[stamps >= round(SETTLE * 1e9)]


def variance_ratio(case: str, against: str | None = None) -> np.ndarray:
    """Empirical variance of case's x - x_hat over the published variance of `against`."""
    _, error = closed_loop(case)
    published, _ = closed_loop(against or case)
    return np.var(error, axis=0) / np.diag(published)


@pytest.mark.parametrize('case', sorted(CASES))
def test_the_published_variance_is_what_the_closed_loop_shows(case: str) -> None:
    """Each published variance within [0.8, 1.25] of the empirical one over 40 s (4000
    correlated samples of one seed; pooled over 6 seeds of 20 s the ratios were 0.98-1.04).
    Measured empirical / published (z, theta, w, q), seed 1:
      luenberger           0.977 1.003 1.004 1.004
      hgo_reduced          0.985 1.006 0.981 0.984
      hgo_reduced eps 0.05 0.964 1.006 0.975 0.984
      hgo_full eps 0.2     0.965 0.975 0.976 0.980"""
    ratio = variance_ratio(case)
    assert np.all((ratio > LOW) & (ratio < HIGH)), ratio


@pytest.mark.parametrize('case', sorted(CASES))
def test_another_observers_covariance_would_not_pass(case: str) -> None:
    """The check above tells the observers (and hgo_reduced's two eps) apart: against any
    other case's published covariance at least one diagonal ratio falls outside [0.8, 1.25]
    (measured, the closest pair: luenberger's errors against hgo_full eps 0.2's covariance,
    0.565 0.094 0.037 0.048, and the reverse 1.67 10.4 26.2 20.6)."""
    for other in sorted(set(CASES) - {case}):
        ratio = variance_ratio(case, other)
        assert np.any((ratio < LOW) | (ratio > HIGH)), (case, other, ratio)


@pytest.mark.parametrize('name, key, values', [
    ('luenberger', 'poles', [[-0.01, -0.02, -0.03, -0.04], [-1.5, -2.5, -3.5, -4.5],
                             [-100.0, -200.0, -300.0, -400.0], [-1000.0, -990.0, -980.0, -970.0]]),
    ('hgo_reduced', 'eps', [0.0, 1e-4, 0.005, 0.05, 1.0]),
    ('hgo_full', 'eps', [0.0, 1e-4, 0.01, 0.05, 1.0]),
])
@pytest.mark.parametrize('period', [1.0 / 2000.0, 0.01, 1.0])
def test_the_covariance_is_none_or_a_covariance_across_the_ranges(
        name: str, key: str, values: list, period: float) -> None:
    """Over each gain parameter's range and node rates of 1-2000 Hz: either None (not
    trusted, base.steady_error_covariance) or finite, symmetric, positive semidefinite to
    rounding (always at the defaults); never a reason to refuse an observer that was accepted
    before. Measured: None only for luenberger at 2000 Hz with poles -0.01..-0.04 or
    -1000..-970."""
    assert default_parameters(name)[key] in values
    for value in values:
        p = make_observer(name, model(), period, {key: value}).covariance()
        if p is None:
            assert value != default_parameters(name)[key]
            continue
        assert np.all(np.isfinite(p)) and np.all(np.diag(p) >= 0.0), (value, period)
        np.testing.assert_array_equal(p, p.T)
        assert np.linalg.eigvalsh(p).min() >= -1e-8 * np.abs(p).max(), (value, period)
