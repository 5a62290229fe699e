"""The Luenberger observer (thesis 3.21-3.23) on the exactly discretised linear plant, and the
step-response metrics against an analytic second-order response."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq

from auv_controller_node.laws import make_law
from auv_model import DivingPlaneModel, Measurement
from auv_model.design import zoh_discretize
from auv_model.metrics import overshoot_percent, peak_abs, rms, settling_time, step_metrics
from auv_observer_node.observers import ObserverConfigError, make_observer
from auv_model.reference import Reference

PERIOD = 0.01


# --- Luenberger observer --------------------------------------------------------------------

@pytest.mark.parametrize('use_imu', [True, False])
def test_luenberger_converges_on_linear_plant(thesis_model: DivingPlaneModel,
                                              use_imu: bool) -> None:
    """Linear plant x[k+1] = Phi x[k] + Gamma d[k] (exact ZOH), LQR on the true state from
    [1, 0, 0, 0]; observer from a wrong estimate: |x - x_hat| < 1e-3 after 10 s (measured
    ~2e-5; initial error ~0.5). With the imu (the default) and from depth alone."""
    observer = make_observer('luenberger', thesis_model, PERIOD, {'use_imu': use_imu})
    a, b = thesis_model.linearize()
    phi, gamma = zoh_discretize(a, b, PERIOD)
    law = make_law('lqr', thesis_model)
    x = np.array([1.0, 0.0, 0.0, 0.0])
    x_hat0 = np.array([0.5, 0.2, 0.3, -0.1])
    observer.reset(Measurement(x[0], x[1], x[3]), x_hat0)
    np.testing.assert_array_equal(observer.estimate(), x_hat0)
    initial_error = np.max(np.abs(x - x_hat0))
    errors = []
    for _ in range(round(10.0 / PERIOD)):
        d = law.command(x, Reference(0.0))
        x = phi @ x + gamma[:, 0] * d
        observer.update(Measurement(x[0], x[1], x[3]), d, PERIOD)
        errors.append(np.max(np.abs(x - observer.estimate())))
    assert max(errors[-100:]) < 2e-4             # measured 4.6e-5 (imu), 7.7e-5 (depth)
    assert errors[-1] < 1e-2 * initial_error


@pytest.mark.parametrize('use_imu, rows', [(True, [0, 1, 3]), (False, [0])])
def test_luenberger_error_dynamics_without_input(thesis_model: DivingPlaneModel,
                                                 use_imu: bool, rows: list[int]) -> None:
    """With the plant at rest (x = 0, d = 0) the estimate evolves exactly as
    e[k+1] = expm((A - L C) dt) e[k] (thesis 3.22), C the measured rows: [z, theta, q] with
    the imu, z alone (the thesis's C) with use_imu false."""
    observer = make_observer('luenberger', thesis_model, PERIOD, {'use_imu': use_imu})
    a, _ = thesis_model.linearize()
    c = np.eye(4)[rows]
    if not use_imu:
        np.testing.assert_array_equal(c, thesis_model.C)
    assert observer.gain.shape == (4, len(rows))
    e = np.array([0.3, -0.1, 0.2, 0.05])
    observer.reset(Measurement(0.0, 0.0, 0.0), e)
    step = scipy.linalg.expm((a - observer.gain @ c) * PERIOD)
    for _ in range(50):
        observer.update(Measurement(0.0, 0.0, 0.0), 0.0, PERIOD)
        e = step @ e
    np.testing.assert_allclose(observer.estimate(), e, atol=1e-12)


@pytest.mark.parametrize('use_imu, measurement, expected', [
    (True, Measurement(4.0, 0.1, 0.2), [4.0, 0.1, 0.0, 0.2]),
    (True, Measurement(4.0, math.nan, 0.2), [4.0, 0.0, 0.0, 0.0]),    # no usable imu
    (True, Measurement(4.0, 0.1, math.inf), [4.0, 0.0, 0.0, 0.0]),
    (False, Measurement(4.0, 0.1, 0.2), [4.0, 0.0, 0.0, 0.0]),        # the thesis's
])
def test_luenberger_reset_from_measurement(thesis_model: DivingPlaneModel, use_imu: bool,
                                           measurement: Measurement,
                                           expected: list[float]) -> None:
    """From the measurement: depth, and with the imu (use_imu, both readings finite) the
    measured pitch and pitch rate; heave velocity 0."""
    observer = make_observer('luenberger', thesis_model, PERIOD, {'use_imu': use_imu})
    observer.reset(measurement, None)
    np.testing.assert_array_equal(observer.estimate(), expected)


@pytest.mark.parametrize('poles', [
    [-1.5, -2.5, -3.5, 0.0],
    [-1.5, 2.5, -3.5, -4.5],
    [-1.5, -2.5],
    [-1.5, float('nan'), -3.5, -4.5],
])
def test_luenberger_rejects_bad_poles(thesis_model: DivingPlaneModel, poles: list[float]) -> None:
    with pytest.raises(ObserverConfigError, match='luenberger.poles'):
        make_observer('luenberger', thesis_model, PERIOD, {'poles': poles})


def test_unknown_observer_lists_valid(thesis_model: DivingPlaneModel) -> None:
    with pytest.raises(ObserverConfigError) as info:
        make_observer('particle_filter', thesis_model, PERIOD)
    assert 'luenberger' in str(info.value) and 'none' in str(info.value)


# --- Metrics --------------------------------------------------------------------------------

def _second_order(t: np.ndarray | float, zeta: float, omega: float) -> np.ndarray | float:
    """Unit step response of w^2 / (s^2 + 2 z w s + w^2)."""
    sigma = zeta * omega
    omega_d = omega * math.sqrt(1.0 - zeta ** 2)
    return 1.0 - np.exp(-sigma * t) * (np.cos(omega_d * t)
                                       + zeta / math.sqrt(1.0 - zeta ** 2)
                                       * np.sin(omega_d * t))


def _exact_settling(zeta: float, omega: float, band: float = 0.02) -> float:
    """Last time |y - 1| = band. The extrema of y - 1 are at t_k = k pi / w_d with
    |y - 1| = exp(-sigma t_k); after the last extremum above the band, |y - 1| decreases
    monotonically to the next zero, so the crossing is bracketed there."""
    sigma = zeta * omega
    omega_d = omega * math.sqrt(1.0 - zeta ** 2)
    k = 0
    while math.exp(-sigma * (k + 1) * math.pi / omega_d) > band:
        k += 1
    t_k = k * math.pi / omega_d
    t_next = (k + 1) * math.pi / omega_d

    def error(t: float) -> float:
        return 1.0 - _second_order(t, zeta, omega)

    t_zero = brentq(error, t_k, t_next, xtol=1e-14)
    return brentq(lambda t: abs(error(t)) - band, t_k, t_zero, xtol=1e-14)


@pytest.mark.parametrize('zeta, omega', [(0.2, 2.0), (0.4, 2.0), (0.7, 3.0), (0.5, 1.0)])
@pytest.mark.parametrize('regulation', [False, True])
def test_step_metrics_on_second_order_response(zeta: float, omega: float,
                                               regulation: bool) -> None:
    dt = 1e-3
    t = np.arange(0.0, 40.0, dt)
    y = _second_order(t, zeta, omega)
    target = 1.0
    if regulation:          # a response from 1 to 0 (depth error regulated to zero)
        y, target = 1.0 - y, 0.0

    # Overshoot: 100 exp(-z pi / sqrt(1 - z^2)) at t_p = pi / w_d. The sampled maximum lies
    # within dt of t_p, so it is low by at most 0.5 max|y''| dt^2 with |y''| <= w^2/sqrt(1-z^2).
    exact_overshoot = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2))
    sampling = 100.0 * 0.5 * omega ** 2 / math.sqrt(1.0 - zeta ** 2) * dt ** 2 + 1e-9
    measured = overshoot_percent(y, target)
    assert exact_overshoot - sampling <= measured <= exact_overshoot + 1e-9

    # Settling: the metric reports the first sample after the last one outside the band, so
    # it lies in [T*, T* + dt) of the exact last crossing T*.
    exact = _exact_settling(zeta, omega)
    measured_ts = settling_time(t, y, target)
    assert exact - 1e-9 <= measured_ts <= exact + dt + 1e-9, (measured_ts, exact)


def test_settling_time_edge_cases() -> None:
    t = np.linspace(0.0, 1.0, 11)
    assert math.isnan(settling_time(t, np.linspace(1.0, 0.5, 11), 0.0))    # never settles
    assert settling_time(t, np.zeros(11), 0.0) == 0.0                      # starts on target
    y = np.array([1.0, 0.5, 0.01, 0.0, 0.015, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert settling_time(t, y, 0.0) == pytest.approx(0.2)
    y[4] = 0.03                                                             # re-leaves the band
    assert settling_time(t, y, 0.0) == pytest.approx(0.5)
    assert settling_time(t + 3.0, y, 0.0) == pytest.approx(0.5)            # relative to t[0]
    assert overshoot_percent(np.array([2.0, 1.0, -0.5, 0.0]), 0.0) == pytest.approx(25.0)
    assert overshoot_percent(np.array([0.0, 0.5, 1.0]), 1.0) == 0.0       # no overshoot


def test_peak_abs_and_rms() -> None:
    assert peak_abs(np.array([0.5, -3.0, 2.0])) == 3.0
    assert peak_abs(np.array([-0.25])) == 0.25
    assert math.isnan(peak_abs(np.array([])))
    assert rms(np.array([3.0, -4.0])) == pytest.approx(math.sqrt(12.5))
    assert rms(np.full(7, -2.0)) == pytest.approx(2.0)
    assert rms(np.sin(np.linspace(0.0, 2.0 * math.pi, 100001))) == pytest.approx(
        1.0 / math.sqrt(2.0), abs=1e-4)
    assert math.isnan(rms(np.array([])))


def test_step_metrics_row() -> None:
    t = np.linspace(0.0, 1.0, 11)
    depth = np.array([0.0, 0.6, 1.1, 1.05, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.01])
    fin = np.array([0.3, -0.4, 0.1] + [0.0] * 8)
    row = step_metrics(t, depth, 1.0, fin, np.array([[0.1, 0.0], [0.03, 0.04]]))
    assert row.settling_time == pytest.approx(0.4)
    assert row.overshoot_percent == pytest.approx(10.0)
    assert row.peak_stern_plane == 0.4
    assert row.final_depth_error == pytest.approx(0.01)
    assert row.final_estimate_error == pytest.approx(0.05)
    assert math.isnan(step_metrics(t, depth, 1.0, fin).final_estimate_error)


def test_luenberger_treats_stamp_jitter_as_one_period(thesis_model: DivingPlaneModel) -> None:
    """Real-time stamps jitter; the sim integrates one period per sample, so intervals within
    10 % of the period use the nominal discretisation (one cached expm, not one per sample)."""
    jittered = make_observer('luenberger', thesis_model, 0.01)
    nominal = make_observer('luenberger', thesis_model, 0.01)
    start = Measurement(1.0, 0.0, 0.0)
    jittered.reset(start, None)
    nominal.reset(start, None)
    rng = np.random.default_rng(0)
    for k in range(500):
        y = Measurement(1.0 - 0.001 * k, 0.0, 0.0)
        jittered.update(y, 0.1, 0.01 + rng.uniform(-0.0009, 0.0009))
        nominal.update(y, 0.1, 0.01)
    np.testing.assert_array_equal(jittered.estimate(), nominal.estimate())
    assert len(jittered._injection._discrete) == 1
    one, far = (make_observer('luenberger', thesis_model, 0.01) for _ in range(2))
    for observer in (one, far):
        observer.reset(start, None)
    one.update(Measurement(0.9, 0.0, 0.0), 0.1, 0.01)
    far.update(Measurement(0.9, 0.0, 0.0), 0.1, 0.02)     # a missed sample: exact 20 ms
    assert np.abs(far.estimate() - one.estimate()).max() > 1e-3
