"""The error covariance of the deterministic observers (luenberger, hgo_reduced, hgo_full;
observers/base.py steady_error_covariance): the steady state of each observer's linearised
sampled error dynamics under the sensor noise it assumes (docs/observers.md, "Covariance in
state_estimate"). Its parameters and their defaults, the maps it is computed from against the
Jacobian of the implemented update, and the number itself against the empirical covariance of
x - x_hat in a noisy lockstep core-loop run (auv_tools.core_loop)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from auv_model.frames import pitch_quaternion, quaternion_pitch
from auv_model.model import DivingPlaneModel, Measurement
from auv_model.plausibility import plausible_range
from auv_model.profiles import load_profile
from auv_observer_node.observers import default_parameters, make_observer
from auv_observer_node.observers.base import NOISE_CHANNELS, StateObserver
from auv_observer_node.runner import APPLIED, EstimatorRunner
from auv_tools.core_loop import CoreLoopRun, run_core_loop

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
    """hgo_full uses the depth only, hgo_reduced and luenberger (with use_imu, its default)
    the imu too; every default is kalman's (which docs/observers.md, "Sensor noise levels",
    justifies)."""
    assert noise_names('hgo_full') == ['depth_noise_std']
    assert noise_names('hgo_reduced') == noise_names('luenberger') == list(NOISE)
    for name in DETERMINISTIC:
        for key in noise_names(name):
            assert default_parameters(name)[key] == KALMAN[key], (name, key)


@pytest.mark.parametrize('name, given', [(name, {}) for name in DETERMINISTIC]
                         + [('luenberger', {'use_imu': False})])
def test_the_covariance_scales_with_the_noise_variance_and_is_zero_without_noise(
        name: str, given: dict) -> None:
    """Linear in R: twice every std gives four times P; 0 noise gives exactly 0 (not None:
    the message then says 'known exactly', not 'unknown'). The noise does not change the
    estimate. luenberger with the imu (its default) and from depth alone (use_imu false)."""
    names = noise_names(name)
    # The HGOs' default eps (0) is designed from these noise levels: hold the nominal one.
    fixed = {'eps': make_observer(name, model(), PERIOD).eps} if name.startswith('hgo') \
        else dict(given)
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


@pytest.mark.parametrize('use_imu', [True, False])
def test_the_luenberger_error_map_is_its_update(use_imu: bool) -> None:
    """Luenberger's update is linear: from x_hat = -e with true state 0, input 0 and
    measurement noise v, x - x_hat after one step is Phi e - Gamma_y v, the map the covariance
    propagates. With the imu v = [depth, pitch, pitch rate] and Gamma_y its three output
    columns; use_imu false (the thesis's observer): the depth column, the imu not used."""
    observer = make_observer('luenberger', model(), PERIOD, {'use_imu': use_imu})
    phi, gamma = observer.discretization(PERIOD)
    rng = np.random.default_rng(5)
    e, v = rng.normal(size=4), rng.normal(size=3)
    observer.reset(Measurement(0.0, 0.0, 0.0), -e)
    observer.update(Measurement(*v), 0.0, PERIOD)
    used = 3 if use_imu else 1
    assert gamma.shape == (4, 1 + used)
    np.testing.assert_allclose(-observer.estimate(), phi @ e - gamma[:, 1:] @ v[:used],
                               rtol=1e-12, atol=1e-15)


def test_a_gain_change_publishes_the_new_observers_covariance() -> None:
    """The runner records covariance() with every estimate; after a gain change (a new
    observer, runner.replace_observer) the new gains' covariance, computed at its
    construction."""
    slow = make_observer('luenberger', model(), PERIOD)
    fast = make_observer('luenberger', model(), PERIOD, {'poles': [-3.0, -5.0, -7.0, -9.0]})
    runner = EstimatorRunner(slow, plausible_range(load_profile('remus_thesis')),
                             fin_input=APPLIED)
    for k in range(3):     # the default luenberger uses the imu: a sample waits for it
        runner.on_fin(k * 10_000_000, ['stern_plane'], [0.0], k * 10_000_000, True)
        runner.on_imu(k * 10_000_000, 0.0, 0.0, k * 10_000_000, True)
        runner.on_depth(k * 10_000_000, 1.0, k * 10_000_000, True)
    np.testing.assert_array_equal(runner.covariance_at(20_000_000), slow.covariance())
    runner.replace_observer(fast)
    np.testing.assert_array_equal(runner.covariance_at(20_000_000), fast.covariance())
    # measured: faster poles, more of the depth noise into the estimate (z variance 2.02x with
    # the imu, the default; 2.17x from depth alone)
    assert fast.covariance()[0, 0] > 1.3 * slow.covariance()[0, 0]


def test_gains_beyond_what_the_equation_resolves_give_no_covariance() -> None:
    """The thesis's observer from depth alone (use_imu false): poles so slow that the error
    map's spectral radius is 1 - 1e-5 (the Lyapunov equation ill-conditioned: measured, a
    pitch-rate variance of -5.9e-3 came out): None, published as 'unknown'; the observer
    itself is still accepted as before. With the imu the same poles resolve (measured z std
    0.44 m, theta 1.8e-3 rad): a number is published."""
    slow = {'poles': [-1e-3, -2e-3, -3e-3, -4e-3]}
    observer = make_observer('luenberger', model(), PERIOD, {**slow, 'use_imu': False})
    assert observer.covariance() is None
    assert make_observer('luenberger', model(), PERIOD, slow).covariance() is not None


# --- against a noisy closed loop --------------------------------------------------------------
END_TIME = 50.0             # s
SETTLE = 10.0               # s: LQR from x0 = [1 m, 0, 0, 0] has settled, the window is 40 s
SEED = 1
# Linear regime: hgo_reduced at eps 0.05 as well as its default 0.005 (whose 1.9 m/s heave
# velocity error std meets its 5 m/s saturation now and then), hgo_full at eps 0.2 (at its
# default 0.05 the linearised pitch std is 3.1 rad, beyond its 1 rad saturation: not tested).
# luenberger with the imu (its default) in the loop; from depth alone (use_imu false, the
# thesis's observer) fed the samples of that same run (REPLAYED: one core-loop run for both).
CASES = {
    'luenberger': ('luenberger', {}),
    'luenberger_depth_only': ('luenberger', {'use_imu': False}),
    'hgo_reduced': ('hgo_reduced', {}),
    'hgo_reduced_eps0.05': ('hgo_reduced', {'eps': 0.05}),
    'hgo_full_eps0.2': ('hgo_full', {'eps': 0.2}),
}
REPLAYED = {'luenberger_depth_only': 'luenberger'}
# Tolerance on empirical / published variance: measured 0.826-1.013 (below); one seed's 20 s
# windows ranged 0.89-1.16, 40 s halve that spread (luenberger with the imu, 40 s windows of
# seeds 1-6: 0.80-1.23, pooled 1.01-1.05).
LOW, HIGH = 0.8, 1.25


def given_parameters(case: str) -> dict:
    """The observer parameters of `case`: its own and the noise levels the sim has."""
    name, params = CASES[case]
    return {**params, **{k: NOISE[k] for k in noise_names(name)}}


def replay(run: CoreLoopRun, observer: StateObserver) -> np.ndarray:
    """x - x_hat of `observer` fed the samples of `run` as the runner feeds them: reset at
    the first, then each sample's depth, imu pitch (after the wire's quaternion round trip)
    and pitch rate, with its applied fin angle, over the interval since the previous one."""
    stamps, depth = run.depth.arrays()
    imu, fin, truth = run.imu.arrays()[1], run.fin.arrays()[1], run.truth.arrays()[1]
    estimates = []
    for k, stamp in enumerate(stamps):
        pitch = quaternion_pitch(*pitch_quaternion(imu[k, 0]))
        measurement = Measurement(depth[k, 0], pitch, imu[k, 1])
        if k == 0:
            observer.reset(measurement, None)
        else:
            observer.update(measurement, fin[k, 0], (stamp - stamps[k - 1]) * 1e-9)
        estimates.append(observer.estimate())
    return truth - np.array(estimates)


@functools.cache
def core_run(case: str) -> CoreLoopRun:
    """A lockstep core-loop run with case's observer: remus_thesis, the ideal fin and no
    input uncertainty given explicitly, the sim's noise at the levels the observer assumes
    (kalman's defaults), the fin input applied, LQR on the estimate holding depth 0."""
    name = CASES[case][0]
    profile = {'vehicle_profile': 'remus_thesis'}
    sim = {**profile, 'actuator': 'ideal', 'stern_plane_limit': 0.0, 'fin_time_constant': 0.0,
           'fin_rate_limit': 0.0, 'input_uncertainty': 0.0,
           'initial_state': [1.0, 0.0, 0.0, 0.0], 'seed': SEED, **NOISE}
    observer = {'observer': name, 'fin_input': APPLIED, **profile,
                **{f'{name}.{k}': v for k, v in given_parameters(case).items()}}
    controller = {'controller': 'lqr', 'actuator': 'ideal', 'depth_setpoint': 0.0, **profile}
    run = run_core_loop(END_TIME, sim=sim, observer=observer, controller=controller)
    assert run.vehicle_lost is None and run.sim_misses == 0
    return run


@functools.cache
def closed_loop(case: str) -> tuple[np.ndarray, np.ndarray]:
    """(published covariance, x - x_hat over the window) of case's observer in core_run(case),
    or for a REPLAYED case fed the samples of the run it names."""
    name = CASES[case][0]
    observer = make_observer(name, model(), PERIOD, given_parameters(case))
    if case in REPLAYED:
        run = core_run(REPLAYED[case])
        stamps, error = run.depth.arrays()[0], replay(run, observer)
    else:
        stamps, error = core_run(case).estimate_error()
    published = observer.covariance()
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
      luenberger (imu)        0.922 0.994 0.826 0.885
      luenberger (depth only) 0.974 0.999 1.000 1.000  (replayed on the run above)
      hgo_reduced             0.937 1.006 1.013 0.984
      hgo_reduced eps 0.05    0.964 1.006 0.975 0.984
      hgo_full eps 0.2        0.965 0.975 0.976 0.980
    luenberger with the imu spreads more from seed to seed: 40 s of seeds 1-6 gave 0.80-1.23,
    pooled 1.05 1.03 1.02 1.01."""
    ratio = variance_ratio(case)
    assert np.all((ratio > LOW) & (ratio < HIGH)), ratio


def test_the_replay_is_what_the_loop_estimated() -> None:
    """replay() feeds an observer as the runner does: luenberger fed the samples of its own
    run reproduces the run's estimates (measured max difference 2.8e-17), so the depth-only
    case is the depth-only observer on that loop's samples."""
    run = core_run('luenberger')
    error = replay(run, make_observer('luenberger', model(), PERIOD,
                                      given_parameters('luenberger')))
    stamps, loop_error = run.estimate_error()
    np.testing.assert_array_equal(stamps, run.depth.arrays()[0])
    np.testing.assert_allclose(error, loop_error, rtol=0, atol=1e-12)


def test_the_imu_makes_the_published_pitch_variance_far_smaller() -> None:
    """With the imu luenberger's published pitch variance is a small fraction of the
    depth-only one (measured 1.13e-3: std 3.98e-4 against 1.18e-2 rad), and so is the
    empirical one on the same samples (measured 1.13e-3); every other state is lower too
    (published variance ratios z 0.255, w 2.5e-4, q 3.5e-4)."""
    imu, _ = closed_loop('luenberger')
    depth_only, _ = closed_loop('luenberger_depth_only')
    published = np.diag(imu) / np.diag(depth_only)
    assert published[1] < 0.01, published
    assert np.all(published < 0.5), published
    empirical = np.var(closed_loop('luenberger')[1], axis=0) \
        / np.var(closed_loop('luenberger_depth_only')[1], axis=0)
    assert empirical[1] < 0.01, empirical


@pytest.mark.parametrize('case', sorted(CASES))
def test_another_observers_covariance_would_not_pass(case: str) -> None:
    """The check above tells the observers (and hgo_reduced's two eps) apart: against any
    other case's published covariance at least one diagonal ratio falls outside [0.8, 1.25]
    (measured, the closest pair: luenberger depth-only's errors against hgo_full eps 0.2's
    covariance, 0.564 0.094 0.037 0.048, and the reverse 1.67 10.4 26.2 20.6)."""
    for other in sorted(set(CASES) - {case}):
        ratio = variance_ratio(case, other)
        assert np.any((ratio < LOW) | (ratio > HIGH)), (case, other, ratio)


LUENBERGER_POLES = [[-0.01, -0.02, -0.03, -0.04], [-1.5, -2.5, -3.5, -4.5],
                    [-100.0, -200.0, -300.0, -400.0], [-1000.0, -990.0, -980.0, -970.0]]


@pytest.mark.parametrize('name, key, values, fixed', [
    ('luenberger', 'poles', LUENBERGER_POLES, {}),
    ('luenberger', 'poles', LUENBERGER_POLES, {'use_imu': False}),
    ('hgo_reduced', 'eps', [0.0, 1e-4, 0.005, 0.05, 1.0], {}),
    ('hgo_full', 'eps', [0.0, 1e-4, 0.01, 0.05, 1.0], {}),
])
@pytest.mark.parametrize('period', [1.0 / 2000.0, 0.01, 1.0])
def test_the_covariance_is_none_or_a_covariance_across_the_ranges(
        name: str, key: str, values: list, fixed: dict, period: float) -> None:
    """Over each gain parameter's range and node rates of 1-2000 Hz: either None (not
    trusted, base.steady_error_covariance) or finite, symmetric, positive semidefinite to
    rounding (always at the defaults); never a reason to refuse an observer that was accepted
    before. Measured: None only for luenberger from depth alone (use_imu false) at 2000 Hz
    with poles -0.01..-0.04 or -1000..-970; with the imu never."""
    assert default_parameters(name)[key] in values
    for value in values:
        p = make_observer(name, model(), period, {**fixed, key: value}).covariance()
        if p is None:
            assert value != default_parameters(name)[key]
            continue
        assert np.all(np.isfinite(p)) and np.all(np.diag(p) >= 0.0), (value, period)
        np.testing.assert_array_equal(p, p.T)
        assert np.linalg.eigvalsh(p).min() >= -1e-8 * np.abs(p).max(), (value, period)
