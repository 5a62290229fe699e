"""hgo_full: the full-order high-gain observer of thesis 4.97 in normal-form coordinates, from
depth alone: the coefficient check, the printed output injection against the one
implemented, and convergence on the true plant at 100 Hz on both vehicle profiles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_model import Measurement
from auv_model.analysis import zero_dynamics_eigenvalues
from auv_observer_node.observers import ObserverConfigError, make_observer
from test_core_hgo_common import PERIOD, PROFILES, Trace, closed_loop

X0 = (1.0, 0.0, 0.0, 0.0)
WRONG = [0.9, 0.1, 0.1, -0.1]       # 0.1 m, 0.1 rad, 0.1 m/s, -0.1 rad/s off
C_NF = np.array([[0.0, 0.0, 1.0, 0.0]])    # y = xi1 (4.23)


def test_thesis_coefficients_are_rejected_with_the_roots(thesis_model) -> None:
    """a = 1, 2, 3, 4 (4.97): s^4 + s^3 + 2 s^2 + 3 s + 4 has roots 0.5085 +- 1.445j."""
    with pytest.raises(ObserverConfigError) as info:
        make_observer('hgo_full', thesis_model, PERIOD,
                      {'coefficients': [1.0, 2.0, 3.0, 4.0]})
    message = str(info.value)
    assert 'hgo_full.coefficients' in message and 'not Hurwitz' in message
    assert '0.5085+1.445j' in message and '0.5085-1.445j' in message
    assert '-1.008+0.8291j' in message


@pytest.mark.parametrize('params, match', [
    ({'coefficients': [4.0, 6.0, 4.0]}, r'hgo_full\.coefficients .*expected 4 coefficients'),
    ({'coefficients': [4.0, 6.0, 4.0, 1.0, 1.0]}, r'hgo_full\.coefficients'),
    ({'coefficients': [4.0, 6.0, 0.0, 1.0]}, r'hgo_full\.coefficients'),
    ({'coefficients': [1.0, 1.0, 1.0, 1.0]}, r'hgo_full\.coefficients .*not Hurwitz'),
    ({'eps': 5e-5}, r'hgo_full\.eps = 5e-05: give eps >= 0\.0001 s, or 0 for the designed'),
    ({'eps': -0.05}, r'hgo_full\.eps .*in \[0, 1\]'),
    ({'eps': math.inf}, r'hgo_full\.eps'),
    ({'saturation': [1000.0, 1.0, 2.0]}, r'hgo_full\.saturation'),
    ({'saturation': [1000.0, math.pi / 2.0, 2.0, 2.0]}, r'hgo_full\.saturation.*< pi/2'),
])
def test_rejects_unusable_parameters(thesis_model, params: dict, match: str) -> None:
    with pytest.raises(ObserverConfigError, match=match):
        make_observer('hgo_full', thesis_model, PERIOD, params)


def test_defaults_with_the_thesis_eps(thesis_model) -> None:
    """Binomial (s + 1)^4 (the default) scaled by the thesis campaign's eps = 0.05: four
    poles at -20 1/s, exp(-0.2) = 0.819 per 10 ms sample; from depth alone. (The default eps,
    0, is designed for the sensor noise: tests/test_core_hgo_noise.py.)"""
    observer = make_observer('hgo_full', thesis_model, PERIOD, {'eps': 0.05})
    assert not observer.uses_imu
    np.testing.assert_array_equal(observer.coefficients, [4.0, 6.0, 4.0, 1.0])
    np.testing.assert_allclose(observer.alpha, [80.0, 2400.0, 32000.0, 160000.0])
    np.testing.assert_allclose(np.poly(observer.continuous_poles),
                               [1.0, 80.0, 2400.0, 32000.0, 160000.0], rtol=1e-9)
    assert observer.spectral_radius == pytest.approx(math.exp(-0.2), abs=1e-3)
    assert 'alpha' in observer.describe()


@pytest.mark.parametrize('profile', PROFILES)
def test_printed_injection_against_the_implemented_one(model_of, profile: str) -> None:
    """Linearised at the origin, 4.97 as printed has the error matrix A_nf - alpha C (alpha_i
    into eta1', eta2', xi1', xi2'). Its characteristic polynomial is not the a-polynomial:
    as eps -> 0 two eigenvalues go to -inf with xi and the other two tend to the zero
    dynamics (eta reached only through xi2'). Measured with the default a = (s + 1)^4:
    remus_thesis: eigenvalue +4.34, +5.45, +9.19, +10.39 at eps = 0.1, 0.05, 0.005, 0.001
    (zero dynamics +10.80, -2.16): unstable for every eps; remus_min_phase: stable, but the slowest
    eigenvalue is -0.99 at eps = 0.05 (zero dynamics -9.37, -0.92), not -20. The implemented
    gain gives exactly s^4 + alpha1 s^3 + ... + alpha4 on both."""
    model = model_of(profile)
    a, b = model.linearize()
    zeros = np.real(zero_dynamics_eigenvalues(a, b, model.C))
    slowest = {}
    for eps in (0.1, 0.05, 0.005, 0.001):
        observer = make_observer('hgo_full', model, PERIOD, {'eps': eps})
        a_nf = observer.normal_form_matrix
        printed = np.linalg.eigvals(a_nf - observer.alpha[:, None] @ C_NF)
        slowest[eps] = float(np.max(printed.real))
        implemented = np.poly(a_nf - observer.continuous_gain()[:, None] @ C_NF)
        np.testing.assert_allclose(implemented, np.concatenate([[1.0], observer.alpha]),
                                   rtol=1e-6)
    if profile == 'remus_thesis':
        assert all(value > 4.0 for value in slowest.values()), slowest
        assert slowest[0.001] == pytest.approx(max(zeros), abs=0.5), (
            'printed 4.97 is unstable on remus_thesis: its slow eigenvalues tend to the '
            f'unstable zero dynamics {zeros}')
    else:
        assert all(value < 0.0 for value in slowest.values()), slowest
        assert slowest[0.05] > -1.5, ('printed 4.97 on remus_min_phase converges only at the '
                                      f'zero-dynamics rate {zeros}')


@pytest.mark.parametrize('profile, settle', [('remus_min_phase', 2.94), ('remus_thesis', 2.05)])
def test_output_feedback_lqr_converges(model_of, profile: str, settle: float) -> None:
    """LQR of the profile on the estimate, plant from 1 m, estimate [0.1 m, 0.1 rad, 0.1 m/s,
    -0.1 rad/s] off, depth only (no imu values). Measured: error < 1e-6 from `settle` s on
    (2.94 s, 2.05 s), 4.4e-15 / 5.0e-15 at 5 s; depth 5.6e-4 m / 3.7e-5 m at 20 s. The
    estimate never leaves the saturation bounds. The thesis's eps 0.05 (no noise here)."""
    observer = make_observer('hgo_full', model_of(profile), PERIOD, {'eps': 0.05})
    trace = closed_loop(observer, X0, WRONG, 20.0)
    error = trace.error().max(axis=1)
    assert np.max(error[Trace.index(settle + 0.5):]) < 1e-6
    assert np.max(error[Trace.index(5.0):]) < 1e-12
    assert np.all(np.abs(trace.estimate) <= observer.bounds)
    assert abs(trace.x[-1, 0]) < 1e-3                     # measured 5.6e-4 / 3.7e-5


def test_stable_at_100_hz_for_the_smallest_thesis_eps(any_model) -> None:
    """eps = 0.001 (poles -1000 1/s, 10 x the 100 Hz sample rate; spectral radius measured
    9.3e-4 / 7.1e-4): from a small error [0.01 m, 0.01 rad, 0.01 m/s, 0] the estimate error
    is < 1e-6 after 0.47 s / 0.12 s (measured, LQR on the estimate); what remains after 1 s,
    3.1e-10 / 1.2e-9, is rounding amplified by the near-deadbeat gains (|L| ~ 1e6)."""
    observer = make_observer('hgo_full', any_model, PERIOD, {'eps': 0.001})
    assert observer.spectral_radius < 2e-3
    trace = closed_loop(observer, X0, [0.99, 0.01, 0.01, 0.0], 3.0)
    assert np.max(trace.error()[Trace.index(1.0):]) < 1e-7


def test_peaking_is_clipped_in_the_estimate_only(any_model) -> None:
    """eps = 0.005 from [0.5 m, 0.2 rad, 0.3 m/s, -0.1 rad/s] off: the internal eta2 peaks
    above 1e6 (measured 1.3e6 / 1.1e6) and the internal pitch eta1 above 5e4 rad, far out of
    the bounds, while the estimate stays inside [1000 m, 1 rad, 2 m/s, 2 rad/s]; the error
    is < 1e-6 after 0.86 s / 0.67 s and 1.3e-10 / 7.4e-11 after 1.2 s (measured, true-state
    LQR)."""
    observer = make_observer('hgo_full', any_model, PERIOD, {'eps': 0.005})
    trace = closed_loop(observer, X0, [0.5, 0.2, 0.3, -0.1], 2.0, feedback='true')
    assert np.max(np.abs(trace.internal[:, 1])) > 1e6
    assert np.max(np.abs(trace.internal[:, 0])) > 5e4
    assert np.all(np.abs(trace.estimate) <= observer.bounds)
    assert np.max(trace.error()[Trace.index(1.2):]) < 1e-8


def test_reset_from_the_measurement_or_the_initial_estimate(thesis_model) -> None:
    observer = make_observer('hgo_full', thesis_model, PERIOD)
    observer.reset(Measurement(4.0, math.nan, math.nan), None)
    np.testing.assert_allclose(observer.estimate(), [4.0, 0.0, 0.0, 0.0], atol=1e-15)
    x0 = np.array([3.0, 0.1, 0.2, -0.3])
    observer.reset(Measurement(4.0, math.nan, math.nan), x0)
    np.testing.assert_allclose(observer.estimate(), x0, atol=1e-12)
