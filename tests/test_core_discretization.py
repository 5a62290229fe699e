"""The observers' discretisation of intervals off the node's period (ROS-free):
auv_observer_node/observers/zoh.py (one eigendecomposition instead of an expm per interval),
used by luenberger for every interval that is not a whole number of periods. The hgo
observers design their gains per interval (hgo_common._design, expm of the open-loop model,
which has a double eigenvalue at 0) and do not use it.

Measured (these tests' samples; remus_thesis and remus_min_phase gave the same): the largest
difference from scipy.linalg.expm relative to the matrix was 2.1e-14 = 1.1e-16 * cond(V) for
the default poles (cond(V) 193), and 7.6e-17 * cond(V) over the random pole sets that use the
decomposition (28 of 80; the other 52 have cond(V) > MAX_CONDITION and use expm). The bound
asserted is 4 * machine epsilon * cond(V) = 8.9e-16 * cond(V)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from auv_model.design import zoh_discretize
from auv_model.model import DivingPlaneModel, Measurement
from auv_model.profiles import load_profile
from auv_observer_node.observers import hgo_common, make_observer
from auv_observer_node.observers.luenberger import LuenbergerObserver
from auv_observer_node.observers.zoh import MAX_CONDITION, ZohDiscretization

PERIOD = 0.01
PROFILES = ('remus_thesis', 'remus_min_phase')
# Observers whose off-period intervals go through ZohDiscretization.
USERS = ('luenberger',)
EPS = np.finfo(float).eps


def model(profile: str) -> DivingPlaneModel:
    return DivingPlaneModel.from_profile(load_profile(profile))


def expm_zoh(matrix: np.ndarray, inputs: np.ndarray,
             dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The reference: expm of the augmented matrix [[M, N], [0, 0]] dt."""
    n, m = inputs.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = matrix, inputs
    full = scipy.linalg.expm(block * dt)
    return full[:n, :n], full[:n, n:]


def relative_error(got: tuple[np.ndarray, np.ndarray],
                   want: tuple[np.ndarray, np.ndarray]) -> float:
    """max |difference| / max |reference| over Phi and over Gamma, the larger."""
    return max(float(np.max(np.abs(g - w)) / np.max(np.abs(w))) for g, w in zip(got, want))


def off_period_intervals(rng: np.random.Generator, count: int) -> list[float]:
    """Random intervals of 0.1-5 periods that are not a whole number of periods to the ns."""
    intervals = []
    while len(intervals) < count:
        dt = float(PERIOD * rng.uniform(0.1, 5.0))
        if round(dt * 1e9) % round(PERIOD * 1e9):
            intervals.append(dt)
    return intervals


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('name', USERS)
def test_default_poles_match_expm_off_the_period(name, profile):
    observer = make_observer(name, model(profile), PERIOD)
    zoh = observer._injection._off_period
    assert zoh.diagonal, f'cond(V) {zoh.condition:.3g}: the decomposition is not used'
    worst = 0.0
    for dt in off_period_intervals(np.random.default_rng(1), 500):
        got = observer._injection._exact(dt)
        worst = max(worst, relative_error(got, expm_zoh(zoh.matrix, zoh.input_matrix, dt)))
    assert worst <= 4 * EPS * zoh.condition, worst


# The decomposition's error bound in units of EPS x cond(V): from depth alone 4; with the imu
# (3 output columns in Gamma) the largest draw reached 4.6 on an Intel Xeon and 7.6 on an AMD
# EPYC (the same draws: the rounding of the BLAS differs), so 12 (3 matrix products of size 4,
# n EPS cond(V) each, the textbook bound's order).
BOUND = {False: 4, True: 12}


@pytest.mark.parametrize('use_imu', [False, True])
@pytest.mark.parametrize('profile', PROFILES)
def test_random_poles_match_expm_or_fall_back_to_it(profile, use_imu):
    rng = np.random.default_rng(2)
    used = fell_back = 0
    for _ in range(80):
        poles = sorted((-10 ** rng.uniform(-1, 2.5) * rng.uniform(0.05, 1.0, 4)).tolist())
        observer = make_observer('luenberger', model(profile), PERIOD,
                                 {'poles': poles, 'use_imu': use_imu})
        zoh = observer._injection._off_period
        for dt in off_period_intervals(rng, 20):
            want = expm_zoh(zoh.matrix, zoh.input_matrix, dt)
            got = observer._injection._exact(dt)
            if zoh.diagonal:
                assert zoh.condition <= MAX_CONDITION
                assert relative_error(got, want) <= BOUND[use_imu] * EPS * zoh.condition, \
                    poles
            else:               # ill-conditioned: expm itself, bit for bit
                assert zoh.condition > MAX_CONDITION
                reference = zoh_discretize(zoh.matrix, zoh.input_matrix, dt)
                assert all(np.array_equal(g, r) for g, r in zip(got, reference))
        used += zoh.diagonal
        fell_back += not zoh.diagonal
    if use_imu:     # the gain's eigenvectors are chosen well conditioned: never a fallback
        assert fell_back == 0, fell_back
    else:
        assert used >= 20 and fell_back >= 5, (used, fell_back)     # both paths exercised


def test_a_defective_matrix_falls_back_to_expm():
    """Repeated poles: A - L C is a Jordan block, no eigenvector basis."""
    observer = make_observer('luenberger', model('remus_thesis'), PERIOD,
                             {'poles': [-2.0, -2.0, -2.0, -2.0], 'use_imu': False})
    zoh = observer._injection._off_period
    assert not zoh.diagonal
    for dt in (0.0037, 0.0115, 0.0321):
        got = observer._injection._exact(dt)
        want = zoh_discretize(zoh.matrix, zoh.input_matrix, dt)
        assert all(np.array_equal(g, w) for g, w in zip(got, want))


def test_complex_eigenvalues_match_expm():
    matrix = np.array([[-0.5, 3.0, 0.0], [-3.0, -0.5, 0.0], [1.0, 0.0, -2.0]])
    inputs = np.array([[0.0, 1.0], [1.0, 0.0], [0.5, 0.2]])
    zoh = ZohDiscretization(matrix, inputs)
    assert zoh.diagonal and np.iscomplexobj(zoh._values)
    for dt in np.linspace(0.001, 0.05, 37):
        phi, gamma = zoh(float(dt))
        assert phi.dtype == gamma.dtype == np.float64
        assert relative_error((phi, gamma), expm_zoh(matrix, inputs, float(dt))) \
            <= 4 * EPS * zoh.condition


def test_a_zero_eigenvalue_or_non_finite_matrix_falls_back():
    integrator = np.array([[0.0, 1.0], [0.0, -1.0]])
    assert not ZohDiscretization(integrator, np.ones((2, 1))).diagonal
    assert not ZohDiscretization(np.full((2, 2), np.nan), np.ones((2, 1))).diagonal
    phi, gamma = ZohDiscretization(integrator, np.ones((2, 1)))(0.02)
    want = zoh_discretize(integrator, np.ones((2, 1)), 0.02)
    assert np.array_equal(phi, want[0]) and np.array_equal(gamma, want[1])


@pytest.mark.parametrize('profile', PROFILES)
def test_the_period_and_its_multiples_stay_expm_and_cached(profile):
    """Lockstep's intervals (one period, or whole periods after a gap): the pairs computed by
    expm as before, the nominal one the very arrays cached at construction, whatever was
    computed in between."""
    observer = make_observer('luenberger', model(profile), PERIOD)
    assert isinstance(observer, LuenbergerObserver)
    nominal = observer._injection._exact(PERIOD)
    injection = observer._injection
    want = zoh_discretize(injection.error_matrix, injection.input_matrix, PERIOD)
    assert all(np.array_equal(n, w) for n, w in zip(nominal, want))
    rng = np.random.default_rng(3)
    for k in range(2, 80):          # more whole multiples than the cache holds
        dt = k * PERIOD
        got = observer._injection._exact(dt)
        want = zoh_discretize(injection.error_matrix, injection.input_matrix, dt)
        assert all(np.array_equal(g, w) for g, w in zip(got, want))
        observer._injection._exact(off_period_intervals(rng, 1)[0])
        assert all(a is b for a, b in zip(observer._injection._exact(PERIOD), nominal))
    # update() snaps an interval within +-10 % of the period to the nominal pair.
    start = np.array([1.0, 0.01, 0.0, 0.0])
    for dt in (PERIOD, 0.0095, 0.0105):
        observer.reset(Measurement(1.0, 0.0, 0.0), start)
        observer.update(Measurement(1.1, 0.0, 0.0), 0.02, dt)
        expected = nominal[0] @ start + nominal[1] @ np.array([0.02, 1.1, 0.0, 0.0])
        assert np.array_equal(observer.estimate(), expected)


@pytest.mark.parametrize('name', ('hgo_reduced', 'hgo_full'))
def test_hgo_designs_do_not_depend_on_the_cache(name, monkeypatch):
    """Clearing the design cache keeps the period's design and recomputes the others bit for
    bit (so its size changes no number)."""
    monkeypatch.setattr(hgo_common, '_MAX_CACHED', 4)
    observer = make_observer(name, model('remus_thesis'), PERIOD)
    nominal = observer._design(PERIOD)
    first = observer._design(0.0113)
    for k in range(12):
        observer._design(0.009 + k * 1e-5)
    assert len(observer._designs) <= 4
    assert all(a is b for a, b in zip(observer._design(PERIOD), nominal))
    again = observer._design(0.0113)
    assert again is not first and all(np.array_equal(a, b) for a, b in zip(again, first))
