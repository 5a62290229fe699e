"""KalmanObserver.prepare (issue 9): P^-, K and P^+ computed off the real-time path, right after
an estimate went out, and used by the next update. ROS-free: the filters run on one seeded
trajectory of auv_sim_node's PlantSimulator (default sensor noise, LQR on the true state)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_controller_node.laws import make_law
from auv_model import DivingPlaneModel, Measurement
from auv_model.plausibility import future_tolerance_ns, plausible_range
from auv_model.profiles import load_profile
from auv_model.reference import Reference
from auv_observer_node.observers import default_parameters, make_observer
from auv_observer_node.observers.kalman import PREPARED_JITTER, KalmanObserver
from auv_observer_node.runner import APPLIED, EstimatorRunner
from auv_sim_node.plant import PlantConfig, PlantSimulator

PERIOD = 0.01
PERIOD_NS = round(PERIOD * 1e9)
DT = PERIOD_NS * 1e-9          # the interval EstimatorRunner computes for a nominal sample
SAMPLES = 200
DEFAULTS = default_parameters('kalman')
NOISE = {key: DEFAULTS[key] for key in ('depth_noise_std', 'pitch_noise_std',
                                        'pitch_rate_noise_std')}

Samples = list[tuple[float, Measurement, float]]     # (dt, measurement, applied fin angle)


def trajectory(model: DivingPlaneModel, jitter: float, seed: int, count: int = SAMPLES,
               drop_imu: bool = True) -> Samples:
    """`count` seeded samples of the plant after the first from x0 = [1 m, 0, 0, 0] under
    LQR on the true state, the intervals DT (1 + U(-jitter, jitter)) in whole ns (a real-time
    sim's stamps); with `drop_imu` every 4th sample without imu (NaN pitch and pitch rate)."""
    sim = PlantSimulator(model, [1.0, 0.0, 0.0, 0.0], PlantConfig(seed=seed, **NOISE))
    law = make_law('lqr', model)
    rng = np.random.default_rng(seed)
    samples = [(0.0, sim.measure(), 0.0)]
    for k in range(count):
        dt = round(PERIOD_NS * (1.0 + rng.uniform(-jitter, jitter))) * 1e-9
        sim.advance(dt, law.command(np.array(sim.state), Reference(0.0)))
        measurement = sim.measure()
        if drop_imu and k % 4 == 3:
            measurement = Measurement(measurement.depth, math.nan, math.nan)
        samples.append((dt, measurement, sim.fin_angle))
    return samples


def run(observer: KalmanObserver, samples: Samples,
        prepare: bool) -> tuple[np.ndarray, np.ndarray]:
    """The full state and covariance after each update, with prepare(DT) before each update
    (as EstimatorRunner.prepare_next after each estimate) or without."""
    observer.reset(samples[0][1], None)
    states, covariances = [], []
    for dt, measurement, fin in samples[1:]:
        if prepare:
            observer.prepare(DT)
        observer.update(measurement, fin, dt)
        states.append(observer.full_state())
        covariances.append(observer.full_covariance())
    return np.array(states), np.array(covariances)


class DiscretizeCount:
    """Counts the observer's discretize calls (each one an expm)."""

    def __init__(self, observer: KalmanObserver) -> None:
        self.calls = 0
        original = observer.discretize

        def counted(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
            self.calls += 1
            return original(x, dt)
        observer.discretize = counted


@pytest.fixture(scope='module')
def lockstep(thesis_vehicle: DivingPlaneModel) -> Samples:
    return trajectory(thesis_vehicle, 0.0, seed=1)


@pytest.mark.parametrize('fin_state', [False, True])
def test_prepared_updates_are_bit_identical_at_the_period(thesis_vehicle: DivingPlaneModel,
                                                          lockstep: Samples,
                                                          fin_state: bool) -> None:
    """dt = the prepared interval exactly (lockstep): estimates and covariances bit for bit
    those of the filter that is never prepared, with and without the imu rows; and the update
    itself does no expm then (it took the prepared P^-, K and P^+)."""
    assert {dt for dt, _, _ in lockstep[1:]} == {DT}
    plain = make_observer('kalman', thesis_vehicle, PERIOD, {'fin_state': fin_state})
    prepared = make_observer('kalman', thesis_vehicle, PERIOD, {'fin_state': fin_state})
    count = DiscretizeCount(prepared)
    expected = run(plain, lockstep, prepare=False)
    got = run(prepared, lockstep, prepare=True)
    assert count.calls == SAMPLES       # one per prepare, none in update
    np.testing.assert_array_equal(got[0], expected[0])
    np.testing.assert_array_equal(got[1], expected[1])


def test_a_prepare_for_another_posterior_is_not_used(thesis_vehicle: DivingPlaneModel,
                                                     lockstep: Samples) -> None:
    """Prepared, then the posterior changes (a reset to another state, an update without a
    prepare in between, P changed in place): the next update computes from the posterior it
    has, bit for bit as a filter never prepared (the prepared values would differ: checked by
    the first case, where they are used)."""
    (_, first, _), (dt, measurement, fin), (dt2, measurement2, fin2) = lockstep[:3]
    other = Measurement(first.depth + 0.5, first.pitch, first.pitch_rate)

    def fresh(start: Measurement) -> KalmanObserver:
        observer = make_observer('kalman', thesis_vehicle, PERIOD, {})
        observer.reset(start, None)
        return observer

    def same(a: KalmanObserver, b: KalmanObserver) -> bool:
        return np.array_equal(a.full_state(), b.full_state()) \
            and np.array_equal(a.full_covariance(), b.full_covariance())

    # Used when it is the current posterior's: the stale one below would give another result.
    stale = fresh(first)
    stale.prepare(DT)
    stale.reset(other, None)
    assert not same(stale, fresh(first))
    reference = fresh(other)
    reference.update(measurement, fin, dt)
    stale.update(measurement, fin, dt)
    assert same(stale, reference)

    # Not used once the posterior changed without a prepare: an update in between (the next
    # one is not given the values prepared before it), or P changed in place.
    def update_between(observer: KalmanObserver) -> None:
        observer.update(measurement, fin, dt)
        observer.update(measurement2, fin2, dt2)

    def change_p_then_update(observer: KalmanObserver) -> None:
        observer._p[2, 2] *= 4.0
        observer.update(measurement, fin, dt)

    for steps in (update_between, change_p_then_update):
        changed, reference = fresh(first), fresh(first)
        changed.prepare(DT)
        for observer in (changed, reference):
            steps(observer)
        assert same(changed, reference), steps.__name__


def test_jittered_intervals_use_the_prepared_covariance_within_a_bound(
        thesis_vehicle: DivingPlaneModel) -> None:
    """Real time: dt = T (1 + U(-0.1, 0.1)), every update within PREPARED_JITTER of the
    prepared T, so each takes P^- (and with imu K, P^+) of T while the state is predicted over
    the true dt. Against the exact filter (never prepared), measured on this run (seed 2),
    after the first second (the initial transient): |x_prep - x_exact| at most 1.1e-5 m,
    6.6e-6 rad, 2.6e-5 m/s, 3.9e-5 rad/s (seeds 1 and 3: at most 1.2e-5, 6.6e-6, 2.5e-5,
    3.9e-5), the covariances within 4.9 % (|P_prep - P_exact| / sqrt(P_ii P_jj); seeds 1, 3:
    5.9 %, 6.5 %). Over 2000 updates: docs/observers.md, "kalman". An interval 20 % off is
    computed exactly."""
    samples = trajectory(thesis_vehicle, PREPARED_JITTER, seed=2)
    plain = make_observer('kalman', thesis_vehicle, PERIOD, {})
    prepared = make_observer('kalman', thesis_vehicle, PERIOD, {})
    count = DiscretizeCount(prepared)
    states, covariances = run(plain, samples, prepare=False)
    got_states, got_covariances = run(prepared, samples, prepare=True)
    assert count.calls == SAMPLES        # every update took the prepared values
    assert not np.array_equal(got_covariances, covariances)
    settled = slice(100, None)
    difference = np.max(np.abs(got_states[settled] - states[settled]), axis=0)
    np.testing.assert_array_less(difference, [2.2e-5, 1.4e-5, 5.2e-5, 8e-5])  # 2x measured
    scale = np.sqrt(np.einsum('kii,kjj->kij', covariances, covariances))
    relative = np.abs(got_covariances - covariances)[settled] / scale[settled]
    assert relative.max() < 0.1                                        # measured 0.049
    # An interval more than PREPARED_JITTER off the prepared one: computed as unprepared.
    observer, reference = (make_observer('kalman', thesis_vehicle, PERIOD, {})
                           for _ in range(2))
    _, measurement, fin = samples[1]
    for filter_ in (observer, reference):
        filter_.reset(samples[0][1], None)
    observer.prepare(DT)
    observer.update(measurement, fin, 1.2 * DT)
    reference.update(measurement, fin, 1.2 * DT)
    np.testing.assert_array_equal(observer.full_covariance(), reference.full_covariance())
    np.testing.assert_array_equal(observer.full_state(), reference.full_state())


def test_the_runner_prepares_the_interval_it_then_computes(
        thesis_vehicle: DivingPlaneModel) -> None:
    """EstimatorRunner.prepare_next after each estimate (as the node after publishing it):
    prepare gets the interval _incorporate computes for the next nominal sample, so in
    lockstep (stamps k * period) every update after the first sample takes the prepared
    values; nothing is prepared for a sample that re-initialises; a prepare that raises does
    not escape and counts nothing (the next update computes without it)."""
    runner = EstimatorRunner(make_observer('kalman', thesis_vehicle, PERIOD, {}),
                             plausible_range(load_profile('remus_thesis')), None,
                             future_tolerance_ns(True, PERIOD), APPLIED)
    count = DiscretizeCount(runner.observer)
    steps = 20
    samples = trajectory(thesis_vehicle, 0.0, seed=1, count=steps, drop_imu=False)
    for k, (_, measurement, fin) in enumerate(samples):
        stamp = k * PERIOD_NS           # as the node, prepare_next after each estimate
        outcomes = [runner.on_depth(stamp, measurement.depth, stamp, True),
                    runner.on_imu(stamp, measurement.pitch, measurement.pitch_rate, stamp,
                                  True),
                    runner.on_fin(stamp, ['stern_plane'], [fin], stamp, True)]
        assert [s for outcome in outcomes for s, _ in outcome.estimates] == [stamp]
        runner.prepare_next()
        assert runner.observer._prepared.dt == DT
    assert count.calls == steps + 1     # one per prepare_next, none in an update
    runner._restart = True              # as after an implausible estimate
    runner.observer._prepared = None
    runner.prepare_next()
    assert runner.observer._prepared is None

    def raising(dt: float) -> None:
        raise ValueError('prepare failed')
    runner._restart = False
    runner.observer.prepare = raising
    runner.prepare_next()
    assert not runner.counters
