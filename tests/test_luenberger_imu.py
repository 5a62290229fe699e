"""luenberger with the imu (`use_imu`, the default; issue 10): y = [z, theta, q], the 4 x 3 gain
by eigenstructure assignment (auv_model.design.output_injection_gain, thesis 3.22 with three
outputs). It places the requested poles, refuses what three outputs cannot place, and takes a
sample without a usable imu reading with the depth-only gain of the same poles. ROS-free.
The closed-loop covariance with the imu: tests/test_core_observer_covariance.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_model.design import luenberger_gain
from auv_model.model import Measurement
from auv_observer_node.observers import ObserverConfigError, make_observer
from auv_observer_node.observers.luenberger import DEPTH_ONLY, WITH_IMU

PERIOD = 0.01
PROFILES = ('remus_thesis', 'remus_min_phase')
POLE_SETS = (
    [-1.5, -2.5, -3.5, -4.5],               # the default (thesis 3.6.1)
    [-2.0, -2.0, -2.0, -5.0],               # a pole three times: as often as there are outputs
    [-1.0, -1.0, -4.0, -4.0],
    [-0.5, -50.0, -100.0, -200.0],
)


def output_matrix(rows: tuple[int, ...]) -> np.ndarray:
    return np.eye(4)[list(rows)]


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('poles', POLE_SETS)
def test_the_imu_gain_places_exactly_the_requested_poles(model_of, profile: str,
                                                         poles: list[float]) -> None:
    """eig(A - L C) with C = [z, theta, q] rows are the poles to rounding: measured
    |eig - pole| at most 7.9e-16 of the largest |pole| (1.8e-15 absolute for the triple
    pole, which Ackermann from depth alone misses by 2.0e-5: a defective eigenvalue there).
    The gain stays small: measured |L| 6.58 at the default poles against 42.8 from depth
    alone."""
    model = model_of(profile)
    observer = make_observer('luenberger', model, PERIOD, {'poles': poles})
    assert observer.uses_imu and observer.outputs == WITH_IMU
    a, _ = model.linearize()
    eigenvalues = np.linalg.eigvals(a - observer.gain @ output_matrix(WITH_IMU))
    eigenvalues = eigenvalues[np.argsort(eigenvalues.real)]
    np.testing.assert_allclose(eigenvalues, np.sort(poles), rtol=0,
                               atol=1e-12 * max(abs(p) for p in poles))
    depth_only = make_observer('luenberger', model, PERIOD, {'poles': poles, 'use_imu': False})
    assert np.linalg.norm(observer.gain) < np.linalg.norm(depth_only.gain)


def test_use_imu_false_is_the_thesis_ackermann_gain(thesis_model) -> None:
    """use_imu false: y = z and L is luenberger_gain (Ackermann, thesis 3.21) bit for bit;
    so is the fallback gain of the default observer for a sample without imu."""
    a, _ = thesis_model.linearize()
    ackermann = luenberger_gain(a, output_matrix(DEPTH_ONLY), [-1.5, -2.5, -3.5, -4.5])
    thesis = make_observer('luenberger', thesis_model, PERIOD, {'use_imu': False})
    assert not thesis.uses_imu and thesis.outputs == DEPTH_ONLY
    np.testing.assert_array_equal(thesis.gain, ackermann)
    with_imu = make_observer('luenberger', thesis_model, PERIOD)
    np.testing.assert_array_equal(with_imu._depth_only.gain, ackermann)


def test_a_pole_four_times_is_refused_with_the_imu_naming_the_limit(thesis_model) -> None:
    """Three outputs place a pole at most three times (one eigenvector each); four equal
    poles are refused with the reason, and accepted from depth alone (Ackermann, which
    places them as one defective eigenvalue: measured 3.0e-4 off at -3)."""
    poles = {'poles': [-3.0, -3.0, -3.0, -3.0]}
    with pytest.raises(ObserverConfigError, match=r'^luenberger\.poles: .*at most 3 times'):
        make_observer('luenberger', thesis_model, PERIOD, poles)
    make_observer('luenberger', thesis_model, PERIOD, {**poles, 'use_imu': False})


@pytest.mark.parametrize('pitch, pitch_rate', [(math.nan, 0.01), (0.02, math.inf),
                                               (math.nan, math.nan)])
def test_a_sample_without_a_usable_imu_reading_takes_the_depth_only_gain(
        thesis_model, pitch: float, pitch_rate: float) -> None:
    """A non-finite pitch or pitch rate: the update is that of the depth-only observer of
    the same poles from the same estimate, bit for bit; a finite one is used (the estimate
    differs)."""
    start = np.array([1.0, 0.05, 0.1, -0.02])
    imu = make_observer('luenberger', thesis_model, PERIOD)
    depth_only = make_observer('luenberger', thesis_model, PERIOD, {'use_imu': False})
    for observer in (imu, depth_only):
        observer.reset(Measurement(1.0, 0.0, 0.0), start)
    imu.update(Measurement(1.01, pitch, pitch_rate), 0.03, PERIOD)
    depth_only.update(Measurement(1.01, math.nan, math.nan), 0.03, PERIOD)
    assert np.all(np.isfinite(imu.estimate()))
    np.testing.assert_array_equal(imu.estimate(), depth_only.estimate())
    used = make_observer('luenberger', thesis_model, PERIOD)
    used.reset(Measurement(1.0, 0.0, 0.0), start)
    used.update(Measurement(1.01, 0.02, 0.01), 0.03, PERIOD)
    # measured 4.1e-3 (the pitch 0.03 rad below the estimate pulls it in one step)
    assert np.abs(used.estimate() - depth_only.estimate()).max() > 1e-3
