"""EstimatorRunner without ROS (auv_observer_node/runner.py): the per-message handling the
observer node and `auv_bag reestimate` share (duplicates, rejections and their counters, the
initial estimate), and lockstep determinism: whatever order the depth, imu, command and their
republished copies arrive in, every observer computes the same estimates bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_model.model import DivingPlaneModel
from auv_model.profiles import load_profile
from auv_observer_node.observers import OBSERVERS, ObserverConfigError, make_observer
from auv_observer_node.runner import EstimatorRunner, InitialEstimateError, initial_estimate
from auv_sim_node.plant import PlantConfig, PlantSimulator

PERIOD = 0.01
PERIOD_NS = 10_000_000
STEPS = 60
MODEL = DivingPlaneModel.from_profile(load_profile('remus_min_phase'))
START = [0.5, 0.0, 0.0, 0.0]         # as the thesis campaign's hgo runs: 0.5 m off in depth


def observer(name: str):
    return make_observer(name, MODEL, PERIOD)


def samples() -> list[tuple[int, float, float, float, float]]:
    """(stamp, depth, pitch, pitch rate, command answering it) of a plant under a made-up
    command sequence: the inputs of one lockstep run."""
    plant = PlantSimulator(MODEL, [1.0, 0.0, 0.0, 0.0], PlantConfig())
    out = []
    for k in range(STEPS):
        m = plant.measure()
        command = 0.2 * math.sin(0.3 * k)
        out.append((k * PERIOD_NS, m.depth, m.pitch, m.pitch_rate, command))
        plant.advance(PERIOD, command)
    return out


def deliver(runner: EstimatorRunner, order: str, rng: np.random.Generator) -> dict[int, tuple]:
    """Feed one run's inputs to the runner as the node's callbacks would, returning the first
    estimate published per stamp. `order`: 'canonical' (command k-1, depth k, imu k) or
    'shuffled' (those three in a random order per sample, plus republished copies of the
    sample, of the command and stale repeats of the previous sample, as a lockstep sim and
    controller send them while waiting)."""
    published: dict[int, tuple] = {}
    data = samples()
    for k, (stamp, depth, pitch, rate, _) in enumerate(data):
        messages = [('depth', stamp, depth), ('imu', stamp, (pitch, rate))]
        if k > 0:
            messages.insert(0, ('command', data[k - 1][0], data[k - 1][4]))
        if order == 'shuffled':
            messages = [messages[i] for i in rng.permutation(len(messages))]
            messages += [messages[i] for i in rng.integers(0, len(messages), 3)]
            if k > 1:
                previous = data[k - 1]
                messages.insert(int(rng.integers(0, len(messages))),
                                ('depth', previous[0], previous[1]))
        for topic, message_stamp, value in messages:
            if topic == 'depth':
                outcome = runner.on_depth(message_stamp, value, True)
            elif topic == 'imu':
                outcome = runner.on_imu(message_stamp, *value, True)
            else:
                outcome = runner.on_command(message_stamp, ['stern_plane'], [value], True)
            assert outcome.rejected is None
            for s, estimate in outcome.estimates:
                published.setdefault(s, tuple(float(v) for v in estimate))
    return published


def spied(name: str) -> tuple[EstimatorRunner, list[str]]:
    """A runner whose observer records (repr, exact) every measurement it is handed."""
    inner = observer(name)
    calls: list[str] = []
    reset, update = inner.reset, inner.update

    def spy_reset(measurement, start):
        calls.append(f'reset {measurement!r}')
        reset(measurement, start)

    def spy_update(measurement, command, dt):
        calls.append(f'update {measurement!r} {command!r} {dt!r}')
        update(measurement, command, dt)
    inner.reset, inner.update = spy_reset, spy_update
    return EstimatorRunner(inner, initial_estimate(False, START)), calls


@pytest.mark.parametrize('name', sorted(OBSERVERS))
def test_arrival_order_changes_nothing_bit_for_bit(name: str) -> None:
    canonical_runner, canonical_calls = spied(name)
    canonical = deliver(canonical_runner, 'canonical', np.random.default_rng(0))
    assert sorted(canonical) == [k * PERIOD_NS for k in range(STEPS)]
    for seed in range(5):
        runner, calls = spied(name)
        assert deliver(runner, 'shuffled', np.random.default_rng(seed)) == canonical
        # What the observer is handed is the same too (an observer without imu never sees
        # the pitch of an imu that happened to arrive before the depth).
        assert calls == canonical_calls
        assert 'processed_without_command' not in runner.counters


def test_a_sample_waits_for_the_command_answering_the_previous_one() -> None:
    runner = EstimatorRunner(observer('hgo_full'))
    assert [s for s, _ in runner.on_depth(0, 1.0, True).estimates] == [0]
    assert runner.on_depth(PERIOD_NS, 1.0, True).estimates == []      # no command for t = 0
    produced = runner.on_command(0, ['stern_plane'], [0.3], True).estimates
    assert [s for s, _ in produced] == [PERIOD_NS]
    reference = observer('hgo_full')
    reference.reset(runner._last_measurement, None)
    reference.update(runner._last_measurement, 0.3, PERIOD)
    np.testing.assert_array_equal(produced[0][1], reference.estimate())
    # Without waiting (real time) a sample is processed with the command held so far.
    eager = EstimatorRunner(observer('hgo_full'))
    eager.on_depth(0, 1.0, False)
    assert [s for s, _ in eager.on_depth(PERIOD_NS, 1.0, False).estimates] == [PERIOD_NS]


def test_duplicates_republish_and_rejections_are_counted() -> None:
    runner = EstimatorRunner(observer('hgo_reduced'))
    assert runner.on_depth(0, 1.0, True).estimates == []              # waits for the imu
    first = runner.on_imu(0, 0.1, 0.0, True).estimates
    assert len(first) == 1
    again = runner.on_depth(0, 1.0, True).estimates                   # a lockstep republish
    assert len(again) == 1 and again[0][0] == 0 and again[0][1] is first[0][1]
    assert runner.on_imu(0, 0.1, 0.0, True).estimates == []
    for outcome, key in ((runner.on_depth(PERIOD_NS, math.nan, True), 'depth_not_finite'),
                         (runner.on_imu(PERIOD_NS, math.inf, 0.0, True), 'imu_not_finite'),
                         (runner.on_command(0, ['rudder'], [0.1], True),
                          'command_wrong_joint_name'),
                         (runner.on_command(0, ['stern_plane'], [], True), 'command_no_position'),
                         (runner.on_command(0, ['stern_plane'], [math.nan], True),
                          'command_not_finite')):
        assert outcome.rejected == key and outcome.estimates == []
        assert runner.counters[key] == 1
    assert runner.command_stamp_ns is None                            # nothing was accepted
    # No process (trigger timer, observer none): stored, not estimated.
    assert runner.on_depth(PERIOD_NS, 1.0, True, process=False).estimates == []
    assert runner.on_imu(PERIOD_NS, 0.1, 0.0, True, process=False).estimates == []
    assert [s for s, _ in runner.process_latest()] == [PERIOD_NS]


def test_initial_estimate_is_validated_once_for_node_and_reestimate() -> None:
    assert initial_estimate(True, [math.nan]) is None
    np.testing.assert_array_equal(initial_estimate(False, (0.5, 0, 0, 0)), START)
    for values in ([0.0, 0.0, 0.0], [0.0, math.nan, 0.0, 0.0], [0.0, 0.0, math.inf, 0.0]):
        with pytest.raises(InitialEstimateError, match='^initial_estimate must be 4 finite '
                           'numbers$'):
            initial_estimate(False, values)
    assert issubclass(InitialEstimateError, ObserverConfigError)
    assert issubclass(InitialEstimateError, ValueError)
    runner = EstimatorRunner(observer('hgo_full'), initial_estimate(False, START))
    (_, estimate), = runner.on_depth(0, 1.0, True).estimates
    np.testing.assert_allclose(estimate, START, atol=1e-12)


@pytest.mark.parametrize('imu_before_switch', [True, False])
def test_switch_to_an_imu_observer_never_starts_from_a_missing_pitch(
        imu_before_switch: bool) -> None:
    """luenberger does not wait for the imu, so its newest sample may have none yet: the
    hgo_reduced switched to starts once that sample's imu (or the next sample) is there."""
    runner = EstimatorRunner(observer('luenberger'))
    data = samples()
    for k in range(3):
        stamp, depth, pitch, rate, command = data[k]
        runner.on_depth(stamp, depth, True)              # estimated before its imu arrives
        if k < 2 or imu_before_switch:
            runner.on_imu(stamp, pitch, rate, True)
        runner.on_command(stamp, ['stern_plane'], [command], True)
    runner.replace_observer(observer('hgo_reduced'))
    stamp, depth, pitch, rate, _ = data[3]
    if not imu_before_switch:
        runner.on_imu(data[2][0], data[2][2], data[2][3], True)    # the late imu of t = 20 ms
    runner.on_depth(stamp, depth, True)
    (produced_stamp, estimate), = runner.on_imu(stamp, pitch, rate, True).estimates
    assert produced_stamp == stamp
    assert np.all(np.isfinite(estimate))
    assert estimate[1] == pitch                          # hgo_reduced reports the imu pitch


def test_switch_before_the_imu_arrives_starts_at_the_next_sample() -> None:
    runner = EstimatorRunner(observer('luenberger'))
    runner.on_depth(0, 1.0, True)
    runner.on_command(0, ['stern_plane'], [0.0], True)
    runner.replace_observer(observer('hgo_reduced'))
    assert runner.latest()[1][0] == 1.0                  # still the luenberger estimate
    runner.on_depth(PERIOD_NS, 0.99, True)
    (_, estimate), = runner.on_imu(PERIOD_NS, 0.05, 0.01, True).estimates
    np.testing.assert_allclose(estimate[[0, 1, 3]], [0.99, 0.05, 0.01])
    assert np.all(np.isfinite(estimate))
