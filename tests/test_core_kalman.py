"""The `kalman` observer (issue 10): a discrete EKF on the nonlinear model (thesis 3.2) with
depth, pitch and pitch rate measured. ROS-free: the plant is auv_sim_node's PlantSimulator
with seeded sensor noise, the loop closed by LQR (thesis 3.31-3.34)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import quad_vec
from scipy.stats import chi2

from auv_controller_node.laws import make_law
from auv_model import DivingPlaneModel, Measurement
from auv_model.actuator import IDEAL_ACTUATOR
from auv_model.reference import Reference
from auv_observer_node.observers import (OBSERVERS, ObserverConfigError, default_parameters,
                                         make_observer)
from auv_observer_node.observers.kalman import KalmanObserver
from auv_sim_node.plant import PlantConfig, PlantSimulator, actuator_fields


PERIOD = 0.01
DEFAULTS = default_parameters('kalman')
# The sim's noise at the kalman defaults (docs/observers.md, "Sensor noise levels").
NOISE = {'depth_noise_std': DEFAULTS['depth_noise_std'],
         'pitch_noise_std': DEFAULTS['pitch_noise_std'],
         'pitch_rate_noise_std': DEFAULTS['pitch_rate_noise_std']}
X0 = [1.0, 0.0, 0.0, 0.0]


def closed_loop(model: DivingPlaneModel, observers: dict, seconds: float, seed: int,
                feedback: str | None = None, law: str = 'lqr', fin_input: str = 'applied',
                start: np.ndarray | None = None, **plant) -> dict[str, np.ndarray]:
    """Run the plant with noise (seed) under `law` on the estimate of observers[feedback]
    (None: on the true state); every observer gets the same measurements and the applied fin
    angle (or the command). Returns the estimation errors x_hat - x per sample, per observer,
    and under 'nees' the normalised errors e^T P^-1 e of every observer with a covariance."""
    sim = PlantSimulator(model, X0, PlantConfig(seed=seed, **{**NOISE, **plant}))
    controller = make_law(law, model)
    first = sim.measure()
    for observer in observers.values():
        observer.reset(first, start)
    errors: dict[str, list] = {name: [] for name in observers}
    nees: dict[str, list] = {name: [] for name in observers}
    for _ in range(round(seconds / PERIOD)):
        state = np.array(sim.state) if feedback is None else observers[feedback].estimate()
        command = controller.command(state, Reference(0.0))
        sim.advance(PERIOD, command)
        measurement = sim.measure()
        for name, observer in observers.items():
            observer.update(measurement, sim.fin_angle if fin_input == 'applied' else command,
                            PERIOD)
            error = observer.estimate() - np.array(sim.state)
            errors[name].append(error)
            covariance = observer.covariance()
            if covariance is not None:
                nees[name].append(error @ np.linalg.solve(covariance, error))
    out = {name: np.array(e) for name, e in errors.items()}
    out['nees'] = {name: np.array(v) for name, v in nees.items() if v}
    return out


def rms(errors: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(errors ** 2, axis=0))


# --- the discretisation -------------------------------------------------------------------

@pytest.mark.parametrize('fin_state', [False, True])
def test_van_loan_discretisation_matches_quadrature(thesis_vehicle: DivingPlaneModel,
                                                    fin_state: bool) -> None:
    """Phi = expm(A dt) and Q_d = int e^(A s) G Q_c G^T e^(A^T s) ds + sigma_d^2 Gamma Gamma^T
    at an estimate away from the origin (A depends on theta and w), over a long interval:
    the one expm equals the quadrature to rounding (measured 7e-21 / 2e-18, |Q_d| ~ 1e-4)."""
    observer = make_observer('kalman', thesis_vehicle, PERIOD, {'fin_state': fin_state})
    x = np.array([1.0, 0.3, 0.2, 0.1, 0.05][:observer.size])
    dt = 0.37
    phi, q_d = observer.discretize(x, dt)
    a, b = observer.jacobians(x)
    q_c = np.zeros((observer.size, observer.size))
    q_c[2, 2], q_c[3, 3] = observer.acceleration_noise
    expected = quad_vec(lambda s: scipy.linalg.expm(a * s) @ q_c @ scipy.linalg.expm(a.T * s),
                        0.0, dt)[0]
    gamma = quad_vec(lambda s: scipy.linalg.expm(a * s) @ b[:, 0], 0.0, dt)[0]
    expected += observer.fin_variance * np.outer(gamma, gamma)
    np.testing.assert_allclose(phi, scipy.linalg.expm(a * dt), rtol=0, atol=1e-14)
    np.testing.assert_allclose(q_d, expected, rtol=0, atol=1e-15)
    assert np.abs(expected).max() > 1e-5


# --- convergence and accuracy -------------------------------------------------------------

def test_converges_from_a_wrong_initial_estimate(thesis_vehicle: DivingPlaneModel) -> None:
    """Output feedback (LQR on the estimate) from x0 = [1, 0, 0, 0] with the estimate started
    0.5 m, 0.2 rad, 0.3 m/s, -0.1 rad/s off, default noise, seed 3: after 5 s every error is
    within 4 standard deviations of the filter's own covariance and small in absolute terms.
    Measured max |e| over 5-10 s: z 3.9e-3 m, theta 1.9e-4 rad, w 2.4e-3 m/s, q 2.0e-3 rad/s;
    final std 2.2e-3, 2.1e-4, 4.5e-3, 9.0e-4."""
    observer = make_observer('kalman', thesis_vehicle, PERIOD)
    run = closed_loop(thesis_vehicle, {'kalman': observer}, 10.0, seed=3, feedback='kalman',
                      start=np.array([0.5, 0.2, 0.3, -0.1]))
    errors = run['kalman']
    assert np.max(np.abs(errors[:3])) > 0.1                        # it did start off
    late = np.max(np.abs(errors[500:]), axis=0)
    assert np.all(late < [0.01, 0.001, 0.01, 0.005]), late
    assert np.all(late < 4.0 * np.sqrt(np.diag(observer.covariance()))), late
    # Measured 1.64: below 4 (the defaults' process noise is more than this plant has).
    assert np.mean(run['nees']['kalman'][500:]) < 4.0


def test_lower_rms_error_of_w_and_q_than_depth_only_luenberger_and_the_hgos(
        thesis_vehicle: DivingPlaneModel) -> None:
    """Default noise, seed 1, LQR on the kalman estimate from [1, 0, 0, 0], 10 s, every
    observer fed the same samples and applied fin angle. RMS of w (m/s) and q (rad/s),
    measured: kalman 2.31e-3 / 7.23e-4, luenberger from depth alone (use_imu false, the
    thesis's) 6.75e-3 / 1.51e-2, hgo_reduced 7.38e-3 / 1.17e-3 (its q is the gyro's own
    noise), hgo_full 6.00e-3 / 1.34e-2. Asserted: kalman below 0.8 of the best of these
    (measured ratios 0.38 for w, 0.62 for q).
    luenberger with the imu (its default) is better still here: 1.51e-4 / 3.50e-4, 0.065 and
    0.48 of kalman's (theta 4.32e-4 against 5.32e-4, z 2.74e-3 against 2.41e-3). This plant is
    the observers' model with no process noise; kalman's default acceleration noise assumes
    model error it does not meet (NEES 1.64, test above) and so weighs the measurements more.
    Asserted as measured, so that a change either way is seen: below kalman on w and q."""
    names = ('luenberger_depth_only', 'hgo_reduced', 'hgo_full', 'luenberger', 'kalman')
    observers = {name: make_observer(name, thesis_vehicle, PERIOD) for name in names
                 if name in OBSERVERS}
    observers['luenberger_depth_only'] = make_observer('luenberger', thesis_vehicle, PERIOD,
                                                       {'use_imu': False})
    run = closed_loop(thesis_vehicle, observers, 10.0, seed=1, feedback='kalman')
    errors = {name: rms(run[name]) for name in names}
    for index in (2, 3):
        best_other = min(errors[name][index] for name in names[:3])
        assert errors['kalman'][index] < 0.8 * best_other, errors
        assert errors['luenberger'][index] < errors['kalman'][index], errors


# --- consistency ----------------------------------------------------------------------------

CONSISTENCY_SEEDS = 8
INPUT_UNCERTAINTY = 0.05          # rad: the plant's fin error, uniform, redrawn every period


def test_normalised_estimation_error_squared_is_within_the_chi_square_bounds(
        thesis_vehicle: DivingPlaneModel) -> None:
    """The filter told the truth (fin_noise_std = a / sqrt(3) for the plant's input
    uncertainty a, no acceleration noise, the sensor noise it assumes, the initial estimate
    drawn from N(x0, P0)), the command as its input so that the fin error is its process
    noise: the NEES averaged over 8 seeds (ANEES) at each sample is chi-square with 4 * 8
    degrees of freedom / 8. Measured over 4 s: mean ANEES 4.18, 99 % of the samples within
    the two-sided 95 % bounds [2.29, 6.19]. The same runs judged with P scaled by 3 or 1/3
    fail (mean 1.39 / 12.5), and so does a filter told twice the sensor noise (mean ANEES
    measured 1.64; told half of it: 14.2, not run here to save time)."""
    honest = {'fin_noise_std': INPUT_UNCERTAINTY / math.sqrt(3.0),
              'heave_acceleration_noise': 0.0, 'pitch_acceleration_noise': 0.0}
    mis_told = {'twice': {**honest, **{k: 2.0 * v for k, v in NOISE.items()}}}
    nees: dict[str, list] = {'honest': [], 'twice': []}
    for seed in range(CONSISTENCY_SEEDS):
        observers = {'honest': make_observer('kalman', thesis_vehicle, PERIOD, honest),
                     **{name: make_observer('kalman', thesis_vehicle, PERIOD, params)
                        for name, params in mis_told.items()}}
        draw = np.random.default_rng(1000 + seed).standard_normal(4)
        start = np.array(X0) + draw * np.sqrt(np.diag(observers['honest'].covariance()))
        run = closed_loop(thesis_vehicle, observers, 4.0, seed=seed, fin_input='command',
                          start=start, input_uncertainty=INPUT_UNCERTAINTY)
        for name in nees:
            nees[name].append(run['nees'][name])
    n = CONSISTENCY_SEEDS
    low, high = chi2.ppf(0.025, 4 * n) / n, chi2.ppf(0.975, 4 * n) / n
    anees = {name: np.mean(values, axis=0) for name, values in nees.items()}
    assert low < np.mean(anees['honest']) < high, np.mean(anees['honest'])
    assert np.mean((anees['honest'] >= low) & (anees['honest'] <= high)) > 0.9   # 0.99
    for scale in (3.0, 1.0 / 3.0):
        assert not low < np.mean(anees['honest'] / scale) < high
    assert np.mean(anees['twice']) < low                          # measured 1.64


# --- the covariance -------------------------------------------------------------------------

def test_covariance_is_symmetric_positive_definite_even_on_jumping_samples(
        thesis_vehicle: DivingPlaneModel) -> None:
    """Every sample a jump anywhere in a wide range (the fuzz tests' worst case), the
    covariance stays exactly symmetric with every eigenvalue > 0, and 4x4 with the fin state
    (the other observers' steady-state covariance: tests/test_core_observer_covariance.py)."""
    rng = np.random.default_rng(7)
    for params in ({}, {'fin_state': True}):
        observer = make_observer('kalman', thesis_vehicle, PERIOD, params)
        observer.reset(Measurement(0.0, 0.0, 0.0), None)
        np.testing.assert_array_equal(observer.covariance(),
                                      observer.initial_covariance[:4, :4])
        for _ in range(200):
            sample = Measurement(*rng.uniform([-100, -3, -4], [100, 3, 4]))
            observer.update(sample, float(rng.uniform(-1.0, 1.0)), PERIOD)
            full = observer.full_covariance()
            assert full.shape == (observer.size, observer.size)
            np.testing.assert_array_equal(full, full.T)
            assert np.min(np.linalg.eigvalsh(full)) > 0.0
            assert observer.covariance().shape == (4, 4)
            assert np.all(np.isfinite(observer.estimate()))
    assert OBSERVERS['kalman'] is KalmanObserver


def test_refuses_non_finite_input_and_updates_without_a_missing_imu(
        thesis_vehicle: DivingPlaneModel) -> None:
    observer = make_observer('kalman', thesis_vehicle, PERIOD)
    observer.reset(Measurement(1.0, 0.0, 0.0), None)
    observer.update(Measurement(1.0, 0.0, 0.0), 0.0, PERIOD)
    before, covariance = observer.estimate(), observer.covariance()
    for measurement, command, dt in ((Measurement(math.nan, 0.0, 0.0), 0.0, PERIOD),
                                     (Measurement(1.0, 0.0, 0.0), math.inf, PERIOD),
                                     (Measurement(1.0, 0.0, 0.0), 0.0, 0.0),
                                     (Measurement(1.0, 0.0, 0.0), 0.0, math.nan)):
        with pytest.raises(ValueError, match='^kalman: '):
            observer.update(measurement, command, dt)
        np.testing.assert_array_equal(observer.estimate(), before)
        np.testing.assert_array_equal(observer.covariance(), covariance)
    # Without the imu only the depth corrects: the pitch variance grows.
    observer.update(Measurement(1.0, math.nan, math.nan), 0.0, PERIOD)
    assert observer.covariance()[1, 1] > covariance[1, 1]
    assert np.all(np.isfinite(observer.estimate()))


# --- parameters -----------------------------------------------------------------------------

@pytest.mark.parametrize('overrides, reason', [
    ({'depth_noise_std': 0.0}, r'kalman\.depth_noise_std = 0\.0: must be a finite number in'),
    ({'pitch_rate_noise_std': math.nan}, r'kalman\.pitch_rate_noise_std = nan'),
    ({'fin_noise_std': -0.1}, r'kalman\.fin_noise_std = -0\.1'),
    ({'initial_std': [0.1, 0.1, 0.1]}, r'kalman\.initial_std = .*expected 4'),
    ({'fin_state': 1}, r'kalman\.fin_state = 1: must be true or false'),
    ({'heave_acceleration_noise': 0.0, 'pitch_acceleration_noise': 0.0, 'fin_noise_std': 0.0},
     r'^kalman: no steady-state filter at 100 Hz'),
])
def test_bad_parameters_are_refused_with_a_reason(thesis_vehicle: DivingPlaneModel,
                                                  overrides: dict, reason: str) -> None:
    with pytest.raises(ObserverConfigError, match=reason):
        make_observer('kalman', thesis_vehicle, PERIOD, overrides)


def test_fin_state_needs_an_actuator_with_a_lag(thesis_vehicle: DivingPlaneModel) -> None:
    ideal = dataclasses.replace(thesis_vehicle, actuator=IDEAL_ACTUATOR)
    with pytest.raises(ObserverConfigError, match=r'^kalman\.fin_state: .*no lag'):
        make_observer('kalman', ideal, PERIOD, {'fin_state': True})
    assert make_observer('kalman', ideal, PERIOD).size == 4


# --- the fin as a state ---------------------------------------------------------------------

def test_fin_state_helps_when_the_input_is_the_command_of_a_lagging_fin(
        thesis_vehicle: DivingPlaneModel) -> None:
    """The profile's fin on the plant (0.2374 rad, 0.5 rad/s, 0.1 s lag), the cascade law
    (designed for it) on the true state, default noise, seed 1, 10 s. RMS of w, measured:
    given the command, 4 states 4.8e-3 m/s, with the fin state 2.3e-3; given the applied
    angle, 4 states 2.3e-3 (so with the applied angle as input the fin state adds nothing)."""
    model = thesis_vehicle
    observers = {'command4': make_observer('kalman', model, PERIOD),
                 'command5': make_observer('kalman', model, PERIOD, {'fin_state': True})}
    command = closed_loop(model, observers, 10.0, seed=1, law='cascade', fin_input='command',
                          **actuator_fields(model.actuator))
    applied = closed_loop(model, {'applied4': make_observer('kalman', model, PERIOD)}, 10.0,
                          seed=1, law='cascade', **actuator_fields(model.actuator))
    w = {name: rms(run[name])[2] for run in (command, applied) for name in run
         if name != 'nees'}
    assert w['command5'] < 0.7 * w['command4'], w
    assert w['applied4'] < 0.7 * w['command4'], w
