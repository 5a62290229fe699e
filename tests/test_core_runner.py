"""EstimatorRunner without ROS (auv_observer_node/runner.py): the per-message handling the
observer node and `auv_bag reestimate` share (duplicates, rejections and their counters, the
initial estimate), and lockstep determinism: whatever order the depth, imu, command and their
republished copies arrive in, every observer computes the same estimates bit for bit. Then the
robustness rules (issue 9): plausibility of inputs and estimates, stamps ahead of the
receiver's clock, time jumping back, gaps, and the `observer: none` refusal, tested with
fin_input command (the rules are the same for both inputs). Last, the applied angle (issue
10): a sample waits for its own angle, never for the controller, the observer propagates
with that angle, and with the ideal fin the two inputs give the same estimates bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_model.model import DivingPlaneModel, Measurement
from auv_model.plausibility import future_tolerance_ns, plausible_range
from auv_model.profiles import load_profile
from auv_observer_node.observers import OBSERVERS, ObserverConfigError, make_observer
from auv_observer_node.observers import hgo_full
from auv_observer_node.observers.base import StateObserver
from auv_observer_node.runner import (APPLIED, COMMAND, FIN_INPUTS, MAX_GAP_NS,
                                      EstimatorRunner, FinInputError, InitialEstimateError,
                                      InputOutcome,
                                      initial_estimate, observer_none_refusal,
                                      orientation_violation)
from auv_sim_node.plant import PlantConfig, PlantSimulator, actuator_fields

PERIOD = 0.01
PERIOD_NS = 10_000_000
STEPS = 60
PROFILE = load_profile('remus_min_phase')
MODEL = DivingPlaneModel.from_profile(PROFILE)
BOUNDS = plausible_range(PROFILE)    # |z| <= 100 m (max_depth), |q| <= BOUNDS.pitch_rate
START = [0.5, 0.0, 0.0, 0.0]         # as the thesis campaign's hgo runs: 0.5 m off in depth
STERN = ['stern_plane']


# luenberger is these tests' observer without an imu: the thesis's, from depth alone (its
# default, use_imu, measures pitch and pitch rate too).
WITHOUT_IMU = {'luenberger': {'use_imu': False}}


def observer(name: str, params: dict | None = None):
    return make_observer(name, MODEL, PERIOD, {**WITHOUT_IMU.get(name, {}), **(params or {})})


def runner_for(name: str, start=None, lockstep: bool = True,
               fin_input: str = COMMAND, params: dict | None = None) -> EstimatorRunner:
    """A runner as the node builds it (lockstep: the tolerance of use_sim_time)."""
    return EstimatorRunner(observer(name, params), BOUNDS, start,
                           future_tolerance_ns(lockstep, PERIOD), fin_input)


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


def deliver(runner: EstimatorRunner, order: str, rng: np.random.Generator,
            fin_offset: float = 0.0) -> dict[int, tuple]:
    """Feed one run's inputs to the runner as the node's callbacks would, returning the first
    estimate published per stamp. `order`: 'canonical' (command k-1, depth k, imu k, applied
    angle k) or 'shuffled' (those four in a random order per sample, plus republished copies
    of the sample, of the command and stale repeats of the previous sample, as a lockstep sim
    and controller send them while waiting). The applied angle of sample k is the command
    k-1 (the ideal fin) plus `fin_offset`."""
    published: dict[int, tuple] = {}
    data = samples()
    for k, (stamp, depth, pitch, rate, _) in enumerate(data):
        messages = [('depth', stamp, depth), ('imu', stamp, (pitch, rate)),
                    ('fin', stamp, (data[k - 1][4] if k else 0.0) + fin_offset)]
        if k > 0:
            messages.insert(0, ('command', data[k - 1][0], data[k - 1][4]))
        if order == 'shuffled':
            messages = [messages[i] for i in rng.permutation(len(messages))]
            messages += [messages[i] for i in rng.integers(0, len(messages), 3)]
            if k > 1:
                previous = data[k - 1]
                messages.insert(int(rng.integers(0, len(messages))),
                                ('depth', previous[0], previous[1]))
        for topic, message_stamp, value in messages:         # the receiver's clock: t_k
            if topic == 'depth':
                outcome = runner.on_depth(message_stamp, value, stamp, True)
            elif topic == 'imu':
                outcome = runner.on_imu(message_stamp, *value, stamp, True)
            elif topic == 'fin':
                outcome = runner.on_fin(message_stamp, STERN, [value], stamp, True)
            else:
                outcome = runner.on_command(message_stamp, STERN, [value], stamp, True)
            assert outcome.rejected is None
            for s, estimate in outcome.estimates:
                published.setdefault(s, tuple(float(v) for v in estimate))
    return published


def spied(name: str, fin_input: str = COMMAND) -> tuple[EstimatorRunner, list[str]]:
    """A runner whose observer records (repr, exact) every measurement and angle it is
    handed."""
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
    return EstimatorRunner(inner, BOUNDS, initial_estimate(False, START),
                           fin_input=fin_input), calls


@pytest.mark.parametrize('fin_input', FIN_INPUTS)
@pytest.mark.parametrize('name', sorted(OBSERVERS))
def test_arrival_order_changes_nothing_bit_for_bit(name: str, fin_input: str) -> None:
    canonical_runner, canonical_calls = spied(name, fin_input)
    canonical = deliver(canonical_runner, 'canonical', np.random.default_rng(0))
    assert sorted(canonical) == [k * PERIOD_NS for k in range(STEPS)]
    for seed in range(5):
        runner, calls = spied(name, fin_input)
        assert deliver(runner, 'shuffled', np.random.default_rng(seed)) == canonical
        # What the observer is handed is the same too (an observer without imu never sees
        # the pitch of an imu that happened to arrive before the depth).
        assert calls == canonical_calls
        assert 'processed_without_command' not in runner.counters


def test_a_sample_waits_for_the_command_answering_the_previous_one() -> None:
    runner = runner_for('hgo_full')
    assert [s for s, _ in runner.on_depth(0, 1.0, 0, True).estimates] == [0]
    assert runner.on_depth(PERIOD_NS, 1.0, PERIOD_NS, True).estimates == []   # no command, t=0
    produced = runner.on_command(0, STERN, [0.3], PERIOD_NS, True).estimates
    assert [s for s, _ in produced] == [PERIOD_NS]
    reference = observer('hgo_full')
    reference.reset(runner._last_measurement, None)
    reference.update(runner._last_measurement, 0.3, PERIOD)
    np.testing.assert_array_equal(produced[0][1], reference.estimate())
    # Without waiting (real time) a sample is processed with the command held so far.
    eager = runner_for('hgo_full', lockstep=False)
    eager.on_depth(0, 1.0, 0, False)
    assert [s for s, _ in eager.on_depth(PERIOD_NS, 1.0, PERIOD_NS, False).estimates] == \
        [PERIOD_NS]


def test_duplicates_republish_and_rejections_are_counted() -> None:
    runner = runner_for('hgo_reduced')
    now = PERIOD_NS
    assert runner.on_depth(0, 1.0, now, True).estimates == []          # waits for the imu
    first = runner.on_imu(0, 0.1, 0.0, now, True).estimates
    assert len(first) == 1
    again = runner.on_depth(0, 1.0, now, True).estimates               # a lockstep republish
    assert len(again) == 1 and again[0][0] == 0 and again[0][1] is first[0][1]
    assert runner.on_imu(0, 0.1, 0.0, now, True).estimates == []
    for outcome, key in ((runner.on_depth(PERIOD_NS, math.nan, now, True), 'depth_not_finite'),
                         (runner.on_imu(PERIOD_NS, math.inf, 0.0, now, True),
                          'imu_not_finite'),
                         (runner.on_command(0, ['rudder'], [0.1], now, True),
                          'command_wrong_joint_name'),
                         (runner.on_command(0, STERN, [], now, True), 'command_no_position'),
                         (runner.on_command(0, STERN, [math.nan], now, True),
                          'command_not_finite')):
        assert outcome.rejected == key and outcome.estimates == []
        assert runner.counters[key] == 1
    assert runner.command_stamp_ns is None                            # nothing was accepted
    # No process (trigger timer, observer none): stored, not estimated.
    assert runner.on_depth(PERIOD_NS, 1.0, now, True, process=False).estimates == []
    assert runner.on_imu(PERIOD_NS, 0.1, 0.0, now, True, process=False).estimates == []
    assert [s for s, _ in runner.process_latest().estimates] == [PERIOD_NS]


def test_initial_estimate_is_validated_once_for_node_and_reestimate() -> None:
    assert initial_estimate(True, [math.nan]) is None
    np.testing.assert_array_equal(initial_estimate(False, (0.5, 0, 0, 0)), START)
    for values in ([0.0, 0.0, 0.0], [0.0, math.nan, 0.0, 0.0], [0.0, 0.0, math.inf, 0.0]):
        with pytest.raises(InitialEstimateError, match='^initial_estimate must be 4 finite '
                           'numbers$'):
            initial_estimate(False, values)
    assert issubclass(InitialEstimateError, ObserverConfigError)
    assert issubclass(InitialEstimateError, ValueError)
    runner = runner_for('hgo_full', initial_estimate(False, START))
    (_, estimate), = runner.on_depth(0, 1.0, 0, True).estimates
    np.testing.assert_allclose(estimate, START, atol=1e-12)


@pytest.mark.parametrize('imu_before_switch', [True, False])
def test_switch_to_an_imu_observer_never_starts_from_a_missing_pitch(
        imu_before_switch: bool) -> None:
    """luenberger does not wait for the imu, so its newest sample may have none yet: the
    hgo_reduced switched to starts once that sample's imu (or the next sample) is there."""
    runner = runner_for('luenberger')
    data = samples()
    for k in range(3):
        stamp, depth, pitch, rate, command = data[k]
        runner.on_depth(stamp, depth, stamp, True)       # estimated before its imu arrives
        if k < 2 or imu_before_switch:
            runner.on_imu(stamp, pitch, rate, stamp, True)
        runner.on_command(stamp, STERN, [command], stamp, True)
    runner.replace_observer(observer('hgo_reduced'))
    stamp, depth, pitch, rate, _ = data[3]
    if not imu_before_switch:
        runner.on_imu(data[2][0], data[2][2], data[2][3], stamp, True)  # late imu of t = 20 ms
    runner.on_depth(stamp, depth, stamp, True)
    (produced_stamp, estimate), = runner.on_imu(stamp, pitch, rate, stamp, True).estimates
    assert produced_stamp == stamp
    assert np.all(np.isfinite(estimate))
    assert estimate[1] == pitch                          # hgo_reduced reports the imu pitch


def test_switch_before_the_imu_arrives_starts_at_the_next_sample() -> None:
    runner = runner_for('luenberger')
    runner.on_depth(0, 1.0, 0, True)
    runner.on_command(0, STERN, [0.0], 0, True)
    runner.replace_observer(observer('hgo_reduced'))
    assert runner.latest()[1][0] == 1.0                  # still the luenberger estimate
    runner.on_depth(PERIOD_NS, 0.99, PERIOD_NS, True)
    (_, estimate), = runner.on_imu(PERIOD_NS, 0.05, 0.01, PERIOD_NS, True).estimates
    np.testing.assert_allclose(estimate[[0, 1, 3]], [0.99, 0.05, 0.01])
    assert np.all(np.isfinite(estimate))


# --- robustness (issue 9) -------------------------------------------------------------------
HOUR_NS = 3600 * 10 ** 9


class ScriptedObserver(StateObserver):
    """A stand-in observer: reset starts from the measured depth (or the start given), each
    update takes the next entry of `script` as its estimate, or raises it if it is an
    exception. Records what it was asked to do."""

    name = 'scripted'
    summary = 'test double'

    def __init__(self, script: list) -> None:
        super().__init__(MODEL, {}, PERIOD)
        self.script = list(script)
        self.calls: list[str] = []
        self._x = np.zeros(4)

    def reset(self, measurement: Measurement, initial_estimate: np.ndarray | None) -> None:
        self.calls.append('reset')
        self._x = np.array([measurement.depth, 0.0, 0.0, 0.0] if initial_estimate is None
                           else initial_estimate, dtype=float)

    def update(self, measurement: Measurement, command: float, dt: float) -> None:
        self.calls.append('update')
        entry = self.script.pop(0)
        if isinstance(entry, Exception):
            raise entry
        self._x = np.array(entry, dtype=float)

    def estimate(self) -> np.ndarray:
        return self._x.copy()


def test_inputs_beyond_the_plausible_range_are_rejected_and_change_nothing() -> None:
    runner = runner_for('hgo_reduced')
    now = PERIOD_NS
    runner.on_depth(0, 1.0, now, True)
    assert len(runner.on_imu(0, 0.0, 0.0, now, True, orientation=(0, 0, 0, 1)).estimates) == 1
    roll = (0.1, 0.0, 0.0, math.sqrt(0.99))                          # a unit quaternion, roll
    for outcome, key in (
            (runner.on_depth(PERIOD_NS, 100.5, now, True), 'depth_implausible'),
            (runner.on_depth(PERIOD_NS, -1e300, now, True), 'depth_implausible'),
            (runner.on_imu(PERIOD_NS, 0.0, 1.01 * BOUNDS.pitch_rate, now, True),
             'imu_implausible'),
            (runner.on_imu(PERIOD_NS, 4.0, 0.0, now, True), 'imu_implausible'),
            (runner.on_imu(PERIOD_NS, 0.0, 0.0, now, True, orientation=(0, 0, 0, 2)),
             'imu_orientation_invalid'),
            (runner.on_imu(PERIOD_NS, 0.0, 0.0, now, True, orientation=(0, 0, 0, 0)),
             'imu_orientation_invalid'),
            (runner.on_imu(PERIOD_NS, 0.0, 0.0, now, True, orientation=roll),
             'imu_orientation_invalid'),
            (runner.on_imu(PERIOD_NS, 0.0, 0.0, now, True, orientation=(math.nan, 0, 0, 1)),
             'imu_not_finite'),
            (runner.on_command(0, STERN, [1e308], now, True), 'command_implausible'),
            (runner.on_command(0, STERN, [-1000.5], now, True), 'command_implausible')):
        assert (outcome.rejected, outcome.estimates) == (key, [])
    assert runner.rejections() == {'depth_implausible': 2, 'imu_implausible': 2,
                                   'imu_orientation_invalid': 3, 'imu_not_finite': 1,
                                   'command_implausible': 2}
    assert runner.events() == {}
    assert (runner.last_stamp_ns, runner.command_stamp_ns, runner._pending) == (0, None, {})
    # At the bounds: accepted (a quaternion 5e-4 off unit norm, e.g. single precision, too).
    assert runner.on_command(0, STERN, [999.0], now, True).rejected is None
    assert runner.on_depth(PERIOD_NS, 100.0, now, True).rejected is None
    slightly_long = (0.0, 0.0, 0.0, 1.0005)
    (stamp, estimate), = runner.on_imu(PERIOD_NS, 0.0, BOUNDS.pitch_rate, now, True,
                                       orientation=slightly_long).estimates
    assert stamp == PERIOD_NS and estimate[3] == BOUNDS.pitch_rate


def test_orientation_must_be_a_unit_quaternion_of_a_pure_pitch() -> None:
    for pitch in np.linspace(-math.pi, math.pi, 9):
        assert orientation_violation(0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2)) is None
    for x, z in ((9e-4, 0.0), (0.0, -9e-4)):           # within ORIENTATION_TOLERANCE = 1e-3
        assert orientation_violation(x, 0.0, z, math.sqrt(1 - x * x - z * z)) is None
    for x, z in ((1.1e-3, 0.0), (0.0, -1.1e-3)):
        w = math.sqrt(1 - x * x - z * z)
        assert orientation_violation(x, 0.0, z, w) == 'imu_orientation_invalid'
    assert orientation_violation(0.0, 0.0, 0.0, 1.0011) == 'imu_orientation_invalid'
    assert orientation_violation(0.0, 1e200, 0.0, 1e200) == 'imu_orientation_invalid'
    assert orientation_violation(0.0, math.inf, 0.0, 1.0) == 'imu_not_finite'


@pytest.mark.parametrize('lockstep', [True, False])
def test_a_stamp_ahead_of_the_clock_is_rejected_and_blocks_nothing(lockstep: bool) -> None:
    tolerance = future_tolerance_ns(lockstep, PERIOD)     # 0.5 s (+ two periods in lockstep)
    runner = runner_for('luenberger', lockstep=lockstep)
    now = 5 * 10 ** 9
    assert len(runner.on_depth(now, 1.0, now, lockstep).estimates) == 1
    for outcome in (runner.on_depth(now + HOUR_NS, 2.0, now, lockstep),
                    runner.on_imu(now + HOUR_NS, 0.0, 0.0, now, lockstep),
                    runner.on_command(now + HOUR_NS, STERN, [0.2], now, lockstep),
                    runner.on_depth(now + tolerance + 1, 1.0, now, lockstep)):
        assert (outcome.rejected, outcome.estimates) == ('stamp_in_future', [])
    assert runner.counters['stamp_in_future'] == 4
    # Neither the newest stamp, nor a pending sample, nor the held command.
    assert (runner.last_stamp_ns, runner.command_stamp_ns, runner._pending) == (now, None, {})
    runner.on_command(now, STERN, [0.1], now, lockstep)
    (stamp, _), = runner.on_depth(now + tolerance, 1.0, now, lockstep).estimates
    assert stamp == now + tolerance                      # exactly the tolerance ahead: valid
    later = now + tolerance + PERIOD_NS
    runner.on_command(now + tolerance, STERN, [0.1], later, lockstep)
    assert [s for s, _ in runner.on_depth(later, 1.0, later, lockstep).estimates] == [later]
    assert runner.command == 0.1


def test_a_timeline_restarting_reinitialises_from_the_measurement() -> None:
    """The sim restarted (or a bag replays from its start): stamps jump back from 3.59 s to 0.
    The observer starts again from the measurement (not from initial_estimate), and the new
    timeline runs as a fresh one, waiting for its own commands; a small step back is still
    a reordering, dropped."""
    runner = runner_for('luenberger', initial_estimate(False, START))
    offset = 3 * 10 ** 9
    for stamp, depth, _, _, command in samples():
        runner.on_depth(stamp + offset, depth, stamp + offset, True)
        runner.on_command(stamp + offset, STERN, [command], stamp + offset, True)
    assert runner.last_stamp_ns == offset + (STEPS - 1) * PERIOD_NS
    assert runner.events() == {}
    outcome = runner.on_depth(0, 2.0, 0, True)
    assert outcome.notices == ('time_jumped_back',)
    (stamp, estimate), = outcome.estimates
    assert stamp == 0
    np.testing.assert_array_equal(estimate, [2.0, 0.0, 0.0, 0.0])
    assert runner.command_stamp_ns is None                # the old timeline's command is gone
    assert runner.on_depth(PERIOD_NS, 2.0, PERIOD_NS, True).estimates == []   # waits for it
    produced = runner.on_command(0, STERN, [0.0], PERIOD_NS, True).estimates
    assert [s for s, _ in produced] == [PERIOD_NS]
    runner.on_command(PERIOD_NS, STERN, [0.0], PERIOD_NS, True)
    assert len(runner.on_depth(2 * PERIOD_NS, 2.0, 2 * PERIOD_NS, True).estimates) == 1
    late = runner.on_depth(PERIOD_NS // 2, 2.0, 2 * PERIOD_NS, True)
    assert (late.estimates, late.notices) == ([], ())
    assert runner.counters['time_jumped_back'] == 1
    assert runner.last_stamp_ns == 2 * PERIOD_NS


def test_commands_jumping_back_start_a_new_timeline_of_commands() -> None:
    runner = runner_for('luenberger', lockstep=False)
    now = 5 * 10 ** 9
    runner.on_command(5 * 10 ** 9, STERN, [0.3], now, False)
    assert runner.on_command(5 * 10 ** 9 - PERIOD_NS, STERN, [0.1], now, False).notices == ()
    assert runner.command == 0.3                         # older, within 1 s: not applied
    # A command 2 s behind the receiver's clock is too old to be a restart: refused.
    assert runner.on_command(3 * 10 ** 9, STERN, [0.2], now, False).rejected == 'stamp_too_old'
    assert runner.command == 0.3
    # The receiver's clock went back with it (a restarted lockstep sim): a new timeline.
    outcome = runner.on_command(3 * 10 ** 9, STERN, [0.2], 3 * 10 ** 9, False)
    assert outcome.notices == ('command_time_jumped_back',)
    assert (runner.command, runner.command_stamp_ns) == (0.2, 3 * 10 ** 9)


def test_samples_far_behind_the_receivers_clock_are_refused_as_too_old() -> None:
    """A plausible depth stamped an hour (or 1.001 s) behind the receiver's clock, e.g. from a
    second node, is refused and does not re-initialise the observer; 1 s behind is accepted."""
    runner = runner_for('luenberger', lockstep=False)
    now = 3600 * 10 ** 9
    runner.on_depth(now, 1.0, now, False)
    for stamp in (0, now - MAX_GAP_NS - 1):
        assert runner.on_depth(stamp, 2.0, now, False).rejected == 'stamp_too_old'
    assert runner.counters['stamp_too_old'] == 2 and runner.counters['time_jumped_back'] == 0
    assert runner.latest()[0] == now
    later = now + MAX_GAP_NS
    assert runner.on_depth(now + PERIOD_NS, 1.0, later, False).rejected is None


@pytest.mark.parametrize('lockstep', [True, False])
def test_a_gap_reinitialises_without_waiting_for_a_command(lockstep: bool) -> None:
    """More than 1 s without a sample (the observer was stopped, SIGSTOP, or the sim was):
    the next sample re-initialises from its measurement, at once even in lockstep (a reset
    needs no command: the command answering the sample before the gap never came)."""
    runner = runner_for('luenberger', lockstep=lockstep)
    runner.on_depth(0, 1.0, 0, lockstep)
    after_gap = MAX_GAP_NS + PERIOD_NS
    outcome = runner.on_depth(after_gap, 3.0, after_gap, lockstep)
    assert outcome.notices == ('reinitialised_after_gap',)
    (stamp, estimate), = outcome.estimates
    assert stamp == after_gap
    np.testing.assert_array_equal(estimate, [3.0, 0.0, 0.0, 0.0])
    # Exactly 1 s is not a gap: an update.
    runner.on_command(after_gap, STERN, [0.0], after_gap, lockstep)
    outcome = runner.on_depth(after_gap + MAX_GAP_NS, 3.0, after_gap + MAX_GAP_NS, lockstep)
    assert outcome.notices == () and len(outcome.estimates) == 1
    assert runner.counters['reinitialised_after_gap'] == 1


@pytest.mark.parametrize('imu_first', [False, True])
@pytest.mark.parametrize('name', sorted(OBSERVERS))
def test_a_reinitialised_observer_starts_from_the_measured_pitch_and_pitch_rate(
        name: str, imu_first: bool) -> None:
    """After a gap the observer starts from the depth and the imu of the sample after it,
    whichever of the two arrives first (an observer without imu waits for that imu, so the
    start does not depend on the order), with heave velocity 0 (not measured)."""
    runner = runner_for(name, lockstep=False)
    runner.on_depth(0, 1.0, 0, False)
    runner.on_imu(0, 0.02, 0.01, 0, False)
    after = MAX_GAP_NS + PERIOD_NS
    if imu_first:
        assert runner.on_imu(after, 0.1, 0.05, after, False).estimates == []
        outcome = runner.on_depth(after, 3.0, after, False)
    else:
        assert runner.on_depth(after, 3.0, after, False).estimates == []   # waits for the imu
        outcome = runner.on_imu(after, 0.1, 0.05, after, False)
    assert outcome.notices == ('reinitialised_after_gap',)
    (stamp, estimate), = outcome.estimates
    assert stamp == after
    np.testing.assert_allclose(estimate[[0, 1, 3]], [3.0, 0.1, 0.05], rtol=0, atol=1e-12)
    # hgo_reduced reconstructs w from its depth rate (0 at the start) and the pitch.
    assert abs(estimate[2]) < (1e-3 if OBSERVERS[name].uses_imu else 1e-12)


@pytest.mark.parametrize('recent', [True, False])
@pytest.mark.parametrize('name', ['luenberger', 'hgo_full'])
def test_a_reinitialisation_without_its_own_imu_takes_the_newest_recent_one(
        name: str, recent: bool) -> None:
    """The sample after a gap lacks its imu and the next depth arrives: the observer starts
    from the newest imu reading at most 1 s older than that sample (not from one older, nor
    from one newer than the sample), and from pitch and pitch rate 0 when there is none."""
    second = 10 ** 9
    runner = runner_for(name, lockstep=False)
    runner.on_depth(0, 1.0, 0, False)
    runner.on_imu(0, 0.02, 0.01, 0, False)
    runner.on_imu(second // 2, 0.3, 0.2, second // 2, False)     # 1.5 s before the sample
    if recent:
        runner.on_imu(3 * second // 2, 0.1, 0.05, 3 * second // 2, False)
    now = 2 * second + 5 * PERIOD_NS
    runner.on_imu(now, 0.4, 0.3, now, False)                      # newer than the sample
    assert runner.on_depth(2 * second, 3.0, now, False).estimates == []
    outcome = runner.on_depth(2 * second + PERIOD_NS, 3.0, now, False)
    assert outcome.notices == ('reinitialised_after_gap',)
    assert [s for s, _ in outcome.estimates] == [2 * second, 2 * second + PERIOD_NS]
    start = [3.0, 0.1, 0.0, 0.05] if recent else [3.0, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(outcome.estimates[0][1], start, rtol=0, atol=1e-12)


def test_a_new_timeline_starts_from_its_own_imu() -> None:
    """A restarted lockstep sim: the sample at t = 0 waits for its own imu (the old
    timeline's, stamped 3 s and later, is never a start)."""
    runner = runner_for('luenberger')
    offset = 3 * 10 ** 9
    for stamp, depth, pitch, rate, command in samples()[:5]:
        runner.on_depth(stamp + offset, depth, stamp + offset, True)
        runner.on_imu(stamp + offset, pitch + 0.1, rate, stamp + offset, True)
        runner.on_command(stamp + offset, STERN, [command], stamp + offset, True)
    outcome = runner.on_depth(0, 2.0, 0, True)
    assert (outcome.notices, outcome.estimates) == (('time_jumped_back',), [])
    (stamp, estimate), = runner.on_imu(0, 0.1, 0.05, 0, True).estimates
    assert stamp == 0
    np.testing.assert_array_equal(estimate, [2.0, 0.1, 0.0, 0.05])
    # Its imu lost: the next depth (after the sim's lockstep timeout) starts it from 0.
    runner = runner_for('luenberger')
    runner.on_depth(offset, 1.0, offset, True)
    runner.on_imu(offset, 0.3, 0.2, offset, True)
    assert runner.on_depth(0, 2.0, 0, True).estimates == []
    (stamp, estimate), = runner.on_depth(PERIOD_NS, 2.0, PERIOD_NS, True).estimates
    assert stamp == 0                                    # 10 ms waits for its command
    np.testing.assert_array_equal(estimate, [2.0, 0.0, 0.0, 0.0])


def test_after_a_diverged_estimate_the_observer_restarts_from_the_imu() -> None:
    scripted = ScriptedObserver([[1.1, 0.0, 0.0, 0.0], [150.0, 0.0, 0.0, 0.0]])
    runner = EstimatorRunner(scripted, BOUNDS, fin_input=COMMAND)
    for k in range(2):
        stamp = k * PERIOD_NS
        runner.on_depth(stamp, 1.0 + k, stamp, True)
        runner.on_imu(stamp, 0.01, 0.02, stamp, True)
        runner.on_command(stamp, STERN, [0.0], stamp, True)
    outcome = runner.on_depth(2 * PERIOD_NS, 3.0, 2 * PERIOD_NS, True)
    assert (outcome.notices, outcome.estimates) == (('estimate_implausible',), [])
    assert runner.on_depth(3 * PERIOD_NS, 4.0, 3 * PERIOD_NS, True).estimates == []
    (stamp, estimate), = runner.on_imu(3 * PERIOD_NS, 0.2, -0.1, 3 * PERIOD_NS,
                                       True).estimates
    assert stamp == 3 * PERIOD_NS
    np.testing.assert_array_equal(estimate, [4.0, 0.2, 0.0, -0.1])
    assert scripted.calls == ['reset', 'update', 'update', 'reset']


@pytest.mark.parametrize('name', ['luenberger', 'hgo_full'])
def test_without_gaps_the_imu_changes_nothing_for_an_observer_without_imu(name: str) -> None:
    """The re-initialisation rule never acts in a run without gaps: its estimates are bit for
    bit those of the same run without any imu message (from the measurement and from an
    initial estimate)."""
    for start in (None, initial_estimate(False, START)):
        published = []
        for with_imu in (True, False):
            runner = EstimatorRunner(observer(name), BOUNDS, start, fin_input=COMMAND)
            estimates = {}
            data = samples()
            for k, (stamp, depth, pitch, rate, _) in enumerate(data):
                if k:
                    runner.on_command(data[k - 1][0], STERN, [data[k - 1][4]], stamp, True)
                outcomes = [runner.on_depth(stamp, depth, stamp, True)]
                if with_imu:
                    outcomes.append(runner.on_imu(stamp, pitch, rate, stamp, True))
                for outcome in outcomes:
                    for s, estimate in outcome.estimates:
                        estimates.setdefault(s, estimate.tolist())
            assert sorted(estimates) == [k * PERIOD_NS for k in range(STEPS)]
            assert runner.events() == {}
            published.append(estimates)
        assert published[0] == published[1]


def test_an_implausible_estimate_is_never_returned_and_the_next_sample_reinitialises() -> None:
    scripted = ScriptedObserver([[1.1, 0.0, 0.0, 0.0], [150.0, 0.0, 0.0, 0.0],
                                 [1.2, math.nan, 0.0, 0.0], FloatingPointError('overflow'),
                                 [1.3, 0.0, 0.0, 0.0]])
    runner = EstimatorRunner(scripted, BOUNDS, fin_input=COMMAND)
    published = []
    for k in range(8):
        stamp = k * PERIOD_NS
        outcome = runner.on_depth(stamp, 1.0 + k, stamp, True)
        published.append((outcome.estimates[0][1][0] if outcome.estimates else None,
                          outcome.notices))
        if k == 2:          # the sim republishing sample 2: nothing to publish again
            assert runner.on_depth(stamp, 3.0, stamp, True).estimates == []
            assert runner.latest() is None
        elif outcome.estimates:                           # the controller answers
            runner.on_command(stamp, STERN, [0.0], stamp, True)
    # Samples 3, 5 and 7 re-initialise from their depth, without waiting for the command of
    # the sample before (the controller never got an estimate for it).
    assert published == [(1.0, ()), (1.1, ()), (None, ('estimate_implausible',)),
                         (4.0, ()), (None, ('estimate_not_finite',)), (6.0, ()),
                         (None, ('observer_failed',)), (8.0, ())]
    assert scripted.calls == ['reset', 'update', 'update', 'reset', 'update', 'reset',
                              'update', 'reset']
    assert runner.events() == {'estimate_implausible': 1, 'estimate_not_finite': 1,
                               'observer_failed': 1}
    assert runner.rejections() == {}


def test_an_implausible_initial_estimate_is_not_published() -> None:
    runner = runner_for('luenberger', initial_estimate(False, [500.0, 0.0, 0.0, 0.0]))
    outcome = runner.on_depth(0, 1.0, 0, True)
    assert (outcome.estimates, outcome.notices) == ([], ('estimate_implausible',))
    (_, estimate), = runner.on_depth(PERIOD_NS, 1.0, PERIOD_NS, True).estimates
    np.testing.assert_array_equal(estimate, [1.0, 0.0, 0.0, 0.0])


def test_observer_none_is_refused_while_someone_listens() -> None:
    assert observer_none_refusal([]) is None
    assert observer_none_refusal(['auv_controller']) == (
        'observer none would stop state_estimate while auv_controller subscribes to it; '
        'remap the controller to ground_truth first')
    assert 'while auv_controller, auv_monitor subscribe to it' in \
        observer_none_refusal(['auv_monitor', 'auv_controller'])


@pytest.mark.parametrize('new_observer', ['luenberger', 'hgo_full', 'hgo_reduced'])
def test_a_switch_is_bumpless_in_the_unmeasured_states(new_observer: str) -> None:
    """A switch (here after 40 samples of luenberger, its heave estimate well away from 0)
    starts the new observer from the current estimate, with depth and, when the imu is there,
    pitch and pitch rate from the newest sample: a gain change does not zero the heave
    estimate (the fuzz of issue 9 lost the vehicle to such kicks, once per gain change)."""
    runner = runner_for('luenberger', START)
    data = samples()
    for stamp, depth, pitch, rate, command in data[:40]:
        runner.on_depth(stamp, depth, stamp, True)
        runner.on_imu(stamp, pitch, rate, stamp, True)
        runner.on_command(stamp, STERN, [command], stamp, True)
    stamp, before = runner.latest()
    assert abs(before[2]) > 1e-2                   # a heave estimate a reset to 0 would lose
    runner.replace_observer(observer(new_observer))
    same_stamp, after = runner.latest()
    _, depth, pitch, rate, _ = data[39]
    assert same_stamp == stamp
    np.testing.assert_allclose(after[[0, 1, 3]], [depth, pitch, rate], atol=1e-12)
    if new_observer != 'hgo_reduced':             # hgo_reduced keeps w in its coordinates
        assert after[2] == pytest.approx(before[2], abs=1e-12)
    else:
        assert after[2] == pytest.approx(before[2], rel=1e-6)


def test_a_switch_that_waits_for_the_imu_carries_the_estimate_to_the_next_sample() -> None:
    """hgo_reduced switched to before the newest sample's imu came, and that imu never
    coming: it starts at the next sample, from the carried heave estimate, not from 0."""
    runner = runner_for('luenberger', START)
    data = samples()
    for stamp, depth, pitch, rate, command in data[:40]:
        runner.on_depth(stamp, depth, stamp, True)
        if stamp != data[39][0]:
            runner.on_imu(stamp, pitch, rate, stamp, True)
        runner.on_command(stamp, STERN, [command], stamp, True)
    _, before = runner.latest()
    assert abs(before[2]) > 1e-2
    runner.replace_observer(observer('hgo_reduced'))
    stamp, depth, pitch, rate, _ = data[40]
    runner.on_depth(stamp, depth, stamp, True)
    (_, after), = runner.on_imu(stamp, pitch, rate, stamp, True).estimates
    np.testing.assert_allclose(after[[0, 1, 3]], [depth, pitch, rate], atol=1e-12)
    assert after[2] == pytest.approx(before[2], rel=1e-6)


# --- the applied angle (issue 10) -----------------------------------------------------------
@pytest.mark.parametrize('name', sorted(OBSERVERS))
def test_with_the_ideal_fin_the_applied_angle_gives_the_command_estimates_bit_for_bit(
        name: str) -> None:
    """The ideal fin applies the command held, and the sim stamps it at the end of the
    interval: fin_input applied then hands the observer the very numbers `command` does (the
    thesis rows do not change). An angle that differs from the command (here 0.05 rad off,
    as input uncertainty or a fin limit makes it) is what the observer propagates with."""
    command_runner, command_calls = spied(name, COMMAND)
    applied_runner, applied_calls = spied(name, APPLIED)
    rng = np.random.default_rng(0)
    assert deliver(applied_runner, 'canonical', rng) == deliver(command_runner, 'canonical', rng)
    assert applied_calls == command_calls
    offset_runner, offset_calls = spied(name, APPLIED)
    offset = deliver(offset_runner, 'canonical', rng, fin_offset=0.05)
    data = samples()
    updates = [c for c in offset_calls if c.startswith('update')]
    assert len(updates) == STEPS - 1
    for k, call in enumerate(updates, start=1):
        assert f' {data[k - 1][4] + 0.05!r} ' in call, call
    assert offset != deliver(spied(name, COMMAND)[0], 'canonical', rng, fin_offset=0.05)


@pytest.mark.parametrize('lockstep', [True, False])
def test_a_sample_waits_for_its_own_angle_never_for_the_command(lockstep: bool) -> None:
    runner = runner_for('hgo_full', lockstep=lockstep, fin_input=APPLIED)
    assert [s for s, _ in runner.on_depth(0, 1.0, 0, lockstep).estimates] == [0]   # a reset
    assert runner.on_depth(PERIOD_NS, 1.0, PERIOD_NS, lockstep).estimates == []
    # The controller's command is not what completes it (it is held, never used).
    assert runner.on_command(0, STERN, [0.3], PERIOD_NS, lockstep).estimates == []
    assert runner.awaiting_fin()
    produced = runner.on_fin(PERIOD_NS, STERN, [-0.2], PERIOD_NS, lockstep).estimates
    assert [s for s, _ in produced] == [PERIOD_NS] and not runner.awaiting_fin()
    reference = observer('hgo_full')
    reference.reset(runner._last_measurement, None)
    reference.update(runner._last_measurement, -0.2, PERIOD)
    np.testing.assert_array_equal(produced[0][1], reference.estimate())
    # The angle may come first; the sample is complete with its depth.
    assert runner.on_fin(2 * PERIOD_NS, STERN, [0.1], 2 * PERIOD_NS, lockstep).estimates == []
    assert len(runner.on_depth(2 * PERIOD_NS, 1.0, 2 * PERIOD_NS, lockstep).estimates) == 1
    assert 'processed_without_command' not in runner.counters
    # A sample whose angle was lost (best effort in real time) is passed over once the next
    # one is complete; that one holds its own angle over both periods.
    runner.on_depth(3 * PERIOD_NS, 1.0, 3 * PERIOD_NS, lockstep)
    runner.on_depth(4 * PERIOD_NS, 1.0, 4 * PERIOD_NS, lockstep)
    produced = runner.on_fin(4 * PERIOD_NS, STERN, [0.0], 4 * PERIOD_NS, lockstep).estimates
    assert [s for s, _ in produced] == [4 * PERIOD_NS]
    assert runner.on_fin(3 * PERIOD_NS, STERN, [0.0], 4 * PERIOD_NS, lockstep).estimates == []


def test_the_applied_angle_is_checked_as_the_command_is() -> None:
    runner = runner_for('hgo_reduced', fin_input=APPLIED)
    now = PERIOD_NS
    runner.on_depth(0, 1.0, now, True)
    assert len(runner.on_imu(0, 0.1, 0.0, now, True).estimates) == 1
    # A repeat of the processed sample's angle (a lockstep republish): ignored, not counted.
    repeats = [runner.on_fin(0, STERN, [angle], now, True) for angle in (0.0, 0.5)]
    assert repeats == [InputOutcome(), InputOutcome()]
    assert runner.counters == {}
    for outcome, key in (
            (runner.on_fin(PERIOD_NS, ['rudder'], [0.1], now, True), 'fin_wrong_joint_name'),
            (runner.on_fin(PERIOD_NS, STERN * 2, [0.1, 0.1], now, True),
             'fin_wrong_joint_name'),
            (runner.on_fin(PERIOD_NS, STERN, [], now, True), 'fin_no_position'),
            (runner.on_fin(PERIOD_NS, STERN, [math.nan], now, True), 'fin_not_finite'),
            (runner.on_fin(PERIOD_NS, STERN, [-math.inf], now, True), 'fin_not_finite'),
            (runner.on_fin(PERIOD_NS, STERN, [1e308], now, True), 'fin_implausible'),
            (runner.on_fin(now + HOUR_NS, STERN, [0.1], now, True), 'stamp_in_future'),
            (runner.on_fin(now + HOUR_NS, STERN, [0.1], now + 2 * HOUR_NS, True),
             'stamp_too_old')):
        assert (outcome.rejected, outcome.estimates) == (key, [])
    assert runner.rejections() == {'fin_wrong_joint_name': 2, 'fin_no_position': 1,
                                   'fin_not_finite': 2, 'fin_implausible': 1,
                                   'stamp_in_future': 1, 'stamp_too_old': 1}
    assert runner._pending == {}                   # none of them completes a sample
    runner.on_depth(PERIOD_NS, 1.0, now, True)
    runner.on_imu(PERIOD_NS, 0.1, 0.0, now, True)
    assert runner.on_fin(PERIOD_NS, STERN, [999.0], now, True).rejected is None   # the bound
    assert runner.latest()[0] == PERIOD_NS


def test_with_the_applied_angle_resets_need_no_angle_and_timelines_restart() -> None:
    """A gap or a restarted sim re-initialises from the measurement without an angle (none
    is used); the new timeline's next sample waits for its own angle, not the old one's."""
    runner = runner_for('luenberger', fin_input=APPLIED)
    offset = 3 * 10 ** 9
    data = samples()
    for k, (stamp, depth, _, _, _) in enumerate(data[:5]):
        runner.on_fin(stamp + offset, STERN, [data[k - 1][4] if k else 0.0], stamp + offset,
                      True)
        runner.on_depth(stamp + offset, depth, stamp + offset, True)
    assert runner.latest()[0] == offset + 4 * PERIOD_NS
    outcome = runner.on_depth(0, 2.0, 0, True)
    assert outcome.notices == ('time_jumped_back',)
    assert [s for s, _ in outcome.estimates] == [0]
    assert runner.on_depth(PERIOD_NS, 2.0, PERIOD_NS, True).estimates == []
    assert len(runner.on_fin(PERIOD_NS, STERN, [0.0], PERIOD_NS, True).estimates) == 1
    after_gap = PERIOD_NS + MAX_GAP_NS + PERIOD_NS
    outcome = runner.on_depth(after_gap, 3.0, after_gap, True)
    assert outcome.notices == ('reinitialised_after_gap',)
    np.testing.assert_array_equal(outcome.estimates[0][1], [3.0, 0.0, 0.0, 0.0])


def test_fin_input_is_validated() -> None:
    with pytest.raises(FinInputError, match="^fin_input 'measured': valid are applied, "
                       "command$"):
        runner_for('luenberger', fin_input='measured')
    assert issubclass(FinInputError, ObserverConfigError)
    assert EstimatorRunner(observer('luenberger'), BOUNDS).fin_input == APPLIED   # default


def test_the_covariance_of_each_estimate_is_kept_with_its_stamp() -> None:
    """An observer with `covariance()` (observers/base.py): its matrix at each estimate,
    by stamp, for the node to publish with that estimate; None for one without."""
    scripted = ScriptedObserver([[1.1, 0.0, 0.0, 0.0], [1.2, 0.0, 0.0, 0.0]])
    scripted.covariance = lambda: np.eye(4) * (len(scripted.calls) + 1)
    runner = EstimatorRunner(scripted, BOUNDS)
    for k in range(3):
        runner.on_fin(k * PERIOD_NS, STERN, [0.0], k * PERIOD_NS, True)
        runner.on_depth(k * PERIOD_NS, 1.0, k * PERIOD_NS, True)
    assert [runner.covariance_at(k * PERIOD_NS)[0, 0] for k in range(3)] == [2.0, 3.0, 4.0]
    assert runner.covariance_at(3 * PERIOD_NS) is None
    plain = EstimatorRunner(ScriptedObserver([]), BOUNDS)    # base class: no covariance
    plain.on_depth(0, 1.0, 0, True)
    assert plain.latest() is not None and plain.covariance_at(0) is None


def lagged_run(fin_input: str, interval_mean: bool = False) -> np.ndarray:
    """max |x - x_hat| over 3 s of hgo_full on remus_min_phase's own fin (limit, rate limit,
    0.1 s lag: the sim's `actuator: profile`) under the made-up command 0.2 sin(0.3 k) (it
    hits the rate limit): with fin_input applied the sim's stern_plane (the fin's angle at
    t_k, held over [t_(k-1), t_k)), or with `interval_mean` the fin's mean over the interval
    (what a zero-order hold should carry; the sim does not publish it)."""
    plant = PlantSimulator(MODEL, [1.0, 0.0, 0.0, 0.0],
                           PlantConfig(**actuator_fields(PROFILE.actuator)))
    # The thesis's eps (the measurements below were made with it; the default is designed for
    # sensor noise, and this run has none).
    runner = runner_for('hgo_full', fin_input=fin_input, params={'eps': hgo_full.THESIS_EPS})
    errors, mean = [], 0.0
    for k in range(300):
        stamp, m = k * PERIOD_NS, plant.measure()
        if k:
            runner.on_fin(stamp, STERN, [mean if interval_mean else plant.fin_angle], stamp,
                          True)
        runner.on_depth(stamp, m.depth, stamp, True)
        errors.append(np.abs(np.subtract(plant.state, runner.latest()[1])))
        command = 0.2 * math.sin(0.3 * k)
        runner.on_command(stamp, STERN, [command], stamp, True)
        probe = PlantSimulator(MODEL, plant.state, plant.config)
        probe.fin_angle, fins = plant.fin_angle, []
        for _ in range(10):                 # the fin over the interval, 1 ms apart
            probe.advance(PERIOD / 10, command)
            fins.append(probe.fin_angle)
        mean = float(np.mean(fins))
        plant.advance(PERIOD, command)
    return np.max(errors, axis=0)


def test_with_the_fin_lag_the_applied_angle_held_costs_little_the_command_much() -> None:
    """docs/observers.md, 'The fin input': the observers hold the angle measured at t_k over
    [t_(k-1), t_k); with the lag that is the interval's end, not its mean. Measured max errors
    [z, theta, w, q]: applied 1.1e-7, 1.3e-4, 2.5e-4, 1.5e-4; interval mean 6.5e-9, 5.0e-6,
    9.6e-6, 2.3e-6; command 7.9e-6, 7.7e-3, 1.5e-2, 8.9e-3 (60 times applied's)."""
    applied, mean, command = lagged_run(APPLIED), lagged_run(APPLIED, True), \
        lagged_run(COMMAND)
    print('applied', applied, 'interval mean', mean, 'command', command)
    assert np.all(applied[1:] < 1e-3) and np.all(applied[1:] > 5e-5), applied
    assert np.all(mean[1:] < 2e-5), mean
    assert np.all(command[1:] > 5e-3), command
