"""The controller's supervision without ROS: plausibility and stamps of the estimates,
staleness with hysteresis, rejected inputs, lockstep republish, the latched envelope fallback,
law failures and the command bound, the generated reference, the depth bounds of the profile,
the rate limit of log lines and statuses, and the status, on the real laws and the
remus_thesis model. Times are stamps and clock readings in ns, passed in."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auv_controller_node.laws import ControlLaw, make_law
from auv_controller_node.parameters import DEPTH_LIMIT, MAX_WAYPOINTS, REFERENCE_PARAMETERS
from auv_controller_node.supervisor import (FRESH_SAMPLES, TIMELINE_RESTART_NS,
                                            TRANSITION_LOG_INTERVAL_NS, Command,
                                            ControllerSupervisor, Decision, Envelope,
                                            EventKind, Level, RateLimit, ReferenceSample,
                                            depth_refusal, reference_refusal)
from auv_model import DivingPlaneModel, load_profile
from auv_model.plausibility import future_tolerance_ns, plausible_range
from auv_model.actuator import IDEAL_ACTUATOR
from auv_model.reference import (ACCELERATION_SHARE, Reference, ReferenceSpec,
                                 fin_depth_acceleration)

PROFILE = load_profile('remus_thesis')
MODEL = DivingPlaneModel.from_profile(PROFILE)
PLAUSIBLE = plausible_range(PROFILE)  # |z| <= 100 m (max_depth), |d| <= 1e3 rad
PERIOD_NS = 10_000_000                # 100 Hz
TOLERANCE_NS = future_tolerance_ns(False, PERIOD_NS * 1e-9)    # real time: 0.5 s
T0 = 3_000_000_000                    # the first estimate's stamp
X = (1.0, 0.02, 0.1, -0.05)
STEEP = (1.0, math.radians(70.0), 0.0, 0.0)     # beyond the 60 deg envelope
BEYOND = 1.0 + 1e-9                   # a bound times this is just beyond it


def supervisor(law: str | ControlLaw = 'lqr', fallback: str = 'lqr', event_driven: bool = True,
               reference: ReferenceSpec = ReferenceSpec(), envelope: Envelope = Envelope(),
               stale_periods: int = 5, depth: float = 0.0, fresh_samples: int = FRESH_SAMPLES,
               lockstep: bool = False) -> ControllerSupervisor:
    running = make_law(law, MODEL) if isinstance(law, str) else law
    return ControllerSupervisor(running, make_law(fallback, MODEL), envelope, reference,
                                period_ns=PERIOD_NS, stale_periods=stale_periods,
                                fresh_samples=fresh_samples, event_driven=event_driven,
                                depth_reference=depth, plausible=PLAUSIBLE,
                                future_tolerance_ns=future_tolerance_ns(lockstep,
                                                                        PERIOD_NS * 1e-9),
                                profile_name='remus_thesis', lockstep=lockstep)


def command_of(law: str, x, reference: Reference = Reference(0.0)) -> float:
    """What a freshly built law commands for x: the supervisor must pass it through."""
    return make_law(law, MODEL).command(np.array(x), reference)


def kinds(decision: Decision) -> list[EventKind]:
    return [e.kind for e in decision.events + decision.command_events]


class ScriptedLaw(ControlLaw):
    """A test double: commands what `behaviour(x)` returns, or raises what it raises."""

    name = 'scripted'
    summary = 'test double'

    def __init__(self, behaviour) -> None:
        super().__init__(MODEL, {})
        self.behaviour = behaviour

    def command(self, x: np.ndarray, reference: Reference) -> float:
        return self.behaviour(x)


def go_stale(sup: ControllerSupervisor, stamp: int) -> int:
    """An estimate at `stamp`, then a tick 6 periods later (stale: neutral, in real time
    stamped with the estimate's stamp); returns the tick's time."""
    sup.on_state(X, stamp, stamp)
    now = stamp + 6 * PERIOD_NS
    assert sup.on_tick(now).command == Command(0.0, stamp) and sup.stale
    return now


# --- event and timer mode -----------------------------------------------------------------
def test_event_mode_answers_each_estimate_with_its_stamp():
    sup = supervisor()
    decision = sup.on_state(X, T0, T0)
    assert decision.command == Command(command_of('lqr', X), T0)
    assert decision.events == decision.command_events == () and not decision.republish
    assert decision.reference is None                     # the setpoint comes from the topic
    later = (0.5, 0.0, 0.0, 0.0)
    assert sup.on_state(later, T0 + PERIOD_NS, T0 + PERIOD_NS + 2_000_000).command == \
        Command(command_of('lqr', later), T0 + PERIOD_NS)
    # The tick only checks staleness in event mode.
    assert sup.on_tick(T0 + 2 * PERIOD_NS) == Decision()


def test_event_mode_sends_nothing_before_the_first_estimate():
    sup = supervisor()
    for k in range(1, 20):
        assert sup.on_tick(k * PERIOD_NS) == Decision()
    assert not sup.stale and sup.last_command is None
    assert sup.status().level == Level.OK


def test_timer_mode_goes_neutral_when_the_estimate_never_came():
    sup = supervisor(event_driven=False)
    first = sup.on_tick(T0)
    assert first.command == Command(0.0, T0)              # neutral, stamped with the tick
    (event,) = first.events
    assert event.kind is EventKind.STALE
    assert event.text == 'state input stale (never received); commanding neutral'
    assert event.status.level == Level.ERROR
    assert event.status.message == 'state input stale: commanding neutral'
    second = sup.on_tick(T0 + PERIOD_NS)                  # still neutral; no new transition
    assert second.command == Command(0.0, T0 + PERIOD_NS) and second.events == ()
    assert sup.counts['stale_transitions'] == 1


def test_timer_mode_computes_on_the_tick_from_the_latest_estimate():
    sup = supervisor(event_driven=False)
    assert sup.on_state(X, T0, T0) == Decision()              # kept, not answered
    later = (0.8, 0.0, 0.0, 0.0)
    assert sup.on_state(later, T0 + PERIOD_NS, T0 + PERIOD_NS) == Decision()
    # Stamped with the estimate it was computed from, not with the tick.
    tick = sup.on_tick(T0 + PERIOD_NS + 3_000_000)
    assert tick.command == Command(command_of('lqr', later), T0 + PERIOD_NS)
    # A repeated stamp is no republish in timer mode, and no new estimate: the tick answers.
    assert sup.on_state((0.1, 0.0, 0.0, 0.0), T0 + PERIOD_NS, T0 + PERIOD_NS) == Decision()
    assert sup.on_tick(T0 + 2 * PERIOD_NS).command == tick.command


def test_timer_mode_resumes_on_the_tick_after_the_fresh_samples():
    sup = supervisor(event_driven=False, fresh_samples=2)
    assert sup.on_tick(T0).command == Command(0.0, T0)    # never received: stale
    assert sup.on_state(X, T0, T0) == Decision()          # 1 of 2 fresh
    assert sup.on_tick(T0 + 1).command == Command(0.0, T0)     # still neutral
    (event,) = sup.on_state(X, T0 + PERIOD_NS, T0 + PERIOD_NS).events
    assert event.kind is EventKind.FRESH_AGAIN and not sup.stale
    assert sup.on_tick(T0 + PERIOD_NS + 1).command == Command(command_of('lqr', X),
                                                              T0 + PERIOD_NS)


# --- staleness and its hysteresis ---------------------------------------------------------
def test_fresh_stale_fresh_with_the_events_and_statuses():
    sup = supervisor(stale_periods=5, fresh_samples=3)
    sup.on_state(X, T0, T0)
    assert sup.on_tick(T0 + 5 * PERIOD_NS) == Decision()  # exactly 5 periods old: fresh
    now = T0 + 5 * PERIOD_NS + 1
    stale = sup.on_tick(now)
    assert stale.command == Command(0.0, T0) and stale.reference is None
    (event,) = stale.events
    assert event.kind is EventKind.STALE
    assert event.text == 'state input stale (0.050 s old); commanding neutral'
    assert event.status.level == Level.ERROR and sup.stale
    again = sup.on_tick(now + PERIOD_NS)                  # neutral, no second transition
    assert again.command == Command(0.0, T0) and again.events == ()
    assert sup.status().level == Level.ERROR

    # The first two fresh estimates are answered with neutral (with their stamps: in
    # lockstep they are the answers the sim waits for); the third resumes the law.
    fresh_x = (0.9, 0.0, 0.0, 0.0)
    for k in (2, 3):
        stamp = now + k * PERIOD_NS
        recovering = sup.on_state(fresh_x, stamp, stamp)
        assert recovering.command == Command(0.0, stamp) and recovering.events == ()
        assert sup.stale and sup.on_tick(stamp + 1) == Decision()
    stamp = now + 4 * PERIOD_NS
    fresh = sup.on_state(fresh_x, stamp, stamp)
    (event,) = fresh.events
    assert event.kind is EventKind.FRESH_AGAIN
    assert event.text == 'state input fresh again; resuming lqr'
    assert event.status.level == Level.OK and event.status.message == 'running lqr'
    assert fresh.command == Command(command_of('lqr', fresh_x), stamp)
    assert not sup.stale
    # A further fresh estimate says nothing more.
    assert sup.on_state(fresh_x, stamp + PERIOD_NS, stamp + PERIOD_NS).events == ()
    assert (sup.counts['stale_transitions'], sup.counts['fresh_transitions']) == (1, 1)
    values = sup.status().values
    assert (values['stale_transitions'], values['fresh_transitions']) == (1, 1)


def test_one_fresh_sample_resumes_at_once():
    sup = supervisor(fresh_samples=1)
    now = go_stale(sup, T0)
    decision = sup.on_state(X, now, now)
    assert kinds(decision) == [EventKind.FRESH_AGAIN]
    assert decision.command == Command(command_of('lqr', X), now)


@pytest.mark.parametrize('interruption', ['stale estimate', 'stale tick', 'rejected estimate'])
def test_the_fresh_run_must_be_consecutive(interruption):
    sup = supervisor(fresh_samples=3)
    now = go_stale(sup, T0)
    for k in range(2):                                    # 2 of 3 fresh estimates
        sup.on_state(X, now + k * PERIOD_NS, now + k * PERIOD_NS)
    assert sup.fresh_run == 2
    t = now + 2 * PERIOD_NS
    if interruption == 'stale estimate':                  # arrives 6 periods old
        assert sup.on_state(X, t, t + 6 * PERIOD_NS).command == Command(0.0, t)
        t += 6 * PERIOD_NS
    elif interruption == 'stale tick':
        t += 5 * PERIOD_NS
        assert sup.on_tick(t).command == Command(0.0, now + PERIOD_NS)
    else:
        sup.on_state((math.nan, 0.0, 0.0, 0.0), t, t)
    assert sup.stale and sup.fresh_run == 0
    for k in range(1, 3):                                 # two more are not enough
        assert sup.on_state(X, t + k * PERIOD_NS, t + k * PERIOD_NS).command.value == 0.0
    decision = sup.on_state(X, t + 3 * PERIOD_NS, t + 3 * PERIOD_NS)
    assert kinds(decision) == [EventKind.FRESH_AGAIN] and decision.command.value != 0.0
    assert sup.counts['stale_transitions'] == 1           # stale all along: one transition


def test_an_estimate_stale_on_arrival_is_answered_with_neutral():
    sup = supervisor()
    sup.on_state(X, T0, T0)
    late = sup.on_state(X, T0 + PERIOD_NS, T0 + 7 * PERIOD_NS)   # 6 periods in transit
    assert late.command == Command(0.0, T0 + PERIOD_NS) and sup.stale
    (event,) = late.events
    assert event.kind is EventKind.STALE and '(0.060 s old)' in event.text


@pytest.mark.parametrize('event_driven', [True, False])
def test_a_ticks_neutral_is_never_newer_than_the_laws_next_command_in_real_time(event_driven):
    # The sim refuses, in real time, a command older than the newest it applied: a neutral
    # stamped with the clock would make it refuse the law's commands after the stale spell.
    sup = supervisor(event_driven=event_driven, fresh_samples=1)
    sup.on_state(X, T0, T0 + 2_000_000)                   # 2 ms in transit
    applied = [sup.on_tick(T0 + 3_000_000).command]       # timer mode: the law; event: None
    for k in range(6, 9):
        applied.append(sup.on_tick(T0 + k * PERIOD_NS).command)
    assert sup.stale and all(c == Command(0.0, T0) for c in applied[1:])
    resumed = sup.on_state(X, T0 + 9 * PERIOD_NS, T0 + 9 * PERIOD_NS + 40_000_000)
    command = resumed.command if event_driven else sup.on_tick(T0 + 10 * PERIOD_NS).command
    assert command == Command(command_of('lqr', X), T0 + 9 * PERIOD_NS)
    stamps = [c.stamp_ns for c in applied + [command] if c is not None]
    assert stamps == sorted(stamps)                       # the sim applies every one
    # In lockstep a stale tick answers nothing: the sim holds its last command after its
    # lockstep_timeout rather than run the vehicle open loop at full speed.
    lockstep = supervisor(event_driven=event_driven, lockstep=True)
    lockstep.on_state(X, T0, T0)
    stale = lockstep.on_tick(T0 + 6 * PERIOD_NS)
    assert stale.command is None and lockstep.stale and kinds(stale) == [EventKind.STALE]


def test_stale_periods_and_fresh_samples_can_be_changed():
    sup = supervisor(stale_periods=5, fresh_samples=3)
    sup.on_state(X, T0, T0)
    sup.set_stale_periods(2)
    assert sup.on_tick(T0 + 2 * PERIOD_NS) == Decision()
    assert sup.on_tick(T0 + 2 * PERIOD_NS + 1).command == Command(0.0, T0)
    sup.set_fresh_samples(1)
    t = T0 + 3 * PERIOD_NS
    assert kinds(sup.on_state(X, t, t)) == [EventKind.FRESH_AGAIN]


def test_flapping_logs_one_line_per_kind_every_2_s_with_the_count():
    # Stale and fresh again every 4 periods (a loaded machine with fresh_samples 1): 100
    # transitions of each in 4 s. Each transition has its status; the log lines are limited.
    sup = supervisor(fresh_samples=1)
    lines: dict[EventKind, list[tuple[int, str]]] = {EventKind.STALE: [],
                                                     EventKind.FRESH_AGAIN: []}
    transitions = 0
    for k in range(100):
        stamp = T0 + 40 * k * PERIOD_NS
        for event in sup.on_state(X, stamp, stamp).events + \
                sup.on_tick(stamp + 6 * PERIOD_NS).events:
            transitions += 1
            assert event.status is not None
            if event.text is not None:
                lines[event.kind].append((stamp, event.text))
    assert transitions == 199                             # the first estimate was no return
    assert sup.counts['stale_transitions'] == 100 and sup.counts['fresh_transitions'] == 99
    # 100 transitions 0.4 s apart over 39.6 s: a line every 2.0 s, 20 of each kind.
    for kind in lines:
        stamps = [stamp for stamp, _ in lines[kind]]
        assert len(stamps) == 20, kind
        assert all(b - a >= TRANSITION_LOG_INTERVAL_NS for a, b in zip(stamps, stamps[1:]))
    assert lines[EventKind.STALE][0][1].endswith('commanding neutral')
    assert lines[EventKind.STALE][1][1] == ('state input stale (0.060 s old); commanding '
                                            'neutral (5 transitions since the last such line)')
    assert lines[EventKind.FRESH_AGAIN][1][1].endswith('(5 transitions since the last such '
                                                       'line)')


# --- rejected estimates and the lockstep republish ----------------------------------------
def test_out_of_order_estimates_are_rejected_and_counted():
    sup = supervisor()
    sup.on_state(X, T0 + PERIOD_NS, T0 + PERIOD_NS)
    assert sup.on_state((5.0, 0.0, 0.0, 0.0), T0, T0 + PERIOD_NS) == Decision()
    # Up to 1 s behind the newest is a reordering, not a restart.
    assert sup.on_state(X, T0 + PERIOD_NS - TIMELINE_RESTART_NS,
                        T0 + PERIOD_NS) == Decision()
    assert sup.rejected == {'state_out_of_order': 2}
    assert sup.state_stamp_ns == T0 + PERIOD_NS
    np.testing.assert_array_equal(sup.state, X)
    assert sup.status().values['rejected_inputs'] == {'state_out_of_order': 2}


@pytest.mark.parametrize('bad', [(math.nan, 0.0, 0.0, 0.0), (0.0, math.inf, 0.0, 0.0),
                                 (0.0, 0.0, 0.0, -math.inf)])
def test_non_finite_estimates_are_rejected_and_counted(bad):
    sup = supervisor()
    first = sup.on_state(bad, T0, T0)
    assert first.command is None and not first.republish
    (event,) = first.events
    assert event.kind is EventKind.STATE_REJECTED and event.status is None
    assert event.text == (f'rejected state_estimate {list(bad)} (not finite); rejected so far '
                          "{'state_not_finite': 1}")
    assert sup.state is None and sup.state_stamp_ns is None
    sup.on_state(bad, T0 + PERIOD_NS, T0 + PERIOD_NS)
    assert sup.rejected == {'state_not_finite': 2}
    assert sup.on_tick(T0 + 10 * PERIOD_NS) == Decision()  # still no estimate: no loop yet


# Each quantity just beyond its bound (remus_thesis, u = 2 m/s), and the 1e300.
@pytest.mark.parametrize('bad', [
    (PLAUSIBLE.depth * BEYOND, 0.0, 0.0, 0.0), (-1e300, 0.0, 0.0, 0.0),
    (0.0, PLAUSIBLE.pitch * BEYOND, 0.0, 0.0), (0.0, 0.0, PLAUSIBLE.heave_velocity * BEYOND, 0.0),
    (0.0, 0.0, 0.0, -PLAUSIBLE.pitch_rate * BEYOND)])
def test_implausible_estimates_are_rejected_and_counted(bad):
    sup = supervisor()
    (event,) = sup.on_state(bad, T0, T0).events
    assert event.kind is EventKind.STATE_REJECTED
    assert event.text == (f'rejected state_estimate {list(bad)} (implausible for vehicle '
                          f'remus_thesis: {PLAUSIBLE.describe()}); rejected so far '
                          "{'state_implausible': 1}")
    assert PLAUSIBLE.describe().startswith('|z| <= 100 m, |theta| <= 3.142 rad')
    assert sup.rejected == {'state_implausible': 1} and sup.state is None
    # At the bounds an estimate is still plausible.
    edge = (PLAUSIBLE.depth, PLAUSIBLE.pitch, -PLAUSIBLE.heave_velocity, PLAUSIBLE.pitch_rate)
    assert sup.on_state(edge, T0, T0).command is not None
    assert sup.rejected == {'state_implausible': 1}


def test_a_repeated_stamp_in_event_mode_resends_the_last_command():
    sup = supervisor()
    answered = sup.on_state(X, T0, T0)
    repeat = sup.on_state((0.0, 0.0, 0.0, 0.0), T0, T0)
    assert repeat.republish and repeat.command is None and repeat.events == ()
    assert sup.last_command == answered.command
    np.testing.assert_array_equal(sup.state, X)           # the repeat is not a new estimate


# --- stamps and time ----------------------------------------------------------------------
def test_a_stamp_from_the_future_is_rejected_and_never_blocks_later_estimates():
    sup = supervisor()
    sup.on_state(X, T0, T0)
    hour = 3600 * 10 ** 9
    (event,) = sup.on_state(X, T0 + PERIOD_NS + hour, T0 + PERIOD_NS).events
    assert event.kind is EventKind.STATE_REJECTED
    assert event.text.startswith("rejected state_estimate stamped 3600.000 s ahead of this "
                                 "node's clock (tolerance 0.5 s)")
    assert sup.rejected == {'stamp_in_future': 1} and sup.state_stamp_ns == T0
    # The next, correctly stamped estimate is answered; the estimate stays fresh.
    later = (0.5, 0.0, 0.0, 0.0)
    decision = sup.on_state(later, T0 + 2 * PERIOD_NS, T0 + 2 * PERIOD_NS)
    assert decision.command == Command(command_of('lqr', later), T0 + 2 * PERIOD_NS)
    assert sup.on_tick(T0 + 3 * PERIOD_NS) == Decision() and not sup.stale


def test_the_future_tolerance_is_inclusive_and_wider_in_lockstep():
    sup = supervisor()
    assert sup.on_state(X, T0 + TOLERANCE_NS, T0).command is not None
    assert sup.on_state(X, T0 + 2 * TOLERANCE_NS + 1, T0 + TOLERANCE_NS).command is None
    assert sup.rejected == {'stamp_in_future': 1}
    # In lockstep two sample periods more (an estimate may come before its /clock).
    assert future_tolerance_ns(True, PERIOD_NS * 1e-9) == TOLERANCE_NS + 2 * PERIOD_NS


def test_an_estimate_ahead_of_a_clock_that_went_back_is_not_fresh():
    sup = supervisor(lockstep=True)
    tolerance = sup.future_tolerance_ns                   # 0.52 s in lockstep
    sup.on_state(X, T0, T0)
    # The clock went back (a restarted sim clock): an age below -tolerance is never fresh.
    assert sup.on_tick(T0 - tolerance) == Decision()      # within the tolerance: fresh
    now = T0 - tolerance - 1
    stale = sup.on_tick(now)
    assert stale.command is None and sup.stale            # lockstep: no answer (on_tick)
    assert 'stamped 0.520 s ahead of the clock' in stale.events[0].text


def test_a_restarted_source_starts_a_new_timeline():
    # Lockstep: the sim restarted from t = 0 while the controller ran at t = 5 s.
    spec = ReferenceSpec(kind='step', depth=0.0, target_depth=2.0, start_time=1.0)
    sup = supervisor(reference=spec, fresh_samples=3, lockstep=True)
    one, five = 10 ** 9, 5 * 10 ** 9
    sup.on_state(X, one, one)                             # the reference's t = 0
    assert sup.on_state(X, five, five).reference == ReferenceSample(five, 2.0)
    # The clock restarts at 0: the stale check sees an estimate 5 s ahead of it.
    assert sup.on_tick(PERIOD_NS).command is None and sup.stale
    decision = sup.on_state(X, 0, 0)
    assert kinds(decision) == [EventKind.TIME_JUMPED_BACK]
    assert decision.events[0].text.startswith('state_estimate stamped 5.000 s before the '
                                              'newest: its source restarted')
    assert sup.counts['time_jumped_back'] == 1 and sup.state_stamp_ns == 0
    assert not sup.rejected                               # accepted, not rejected
    for k in (1, 2):                                      # the rest of the fresh run
        sup.on_state(X, k * PERIOD_NS, k * PERIOD_NS)
    assert not sup.stale
    # The generated reference starts again at the new timeline's first command.
    resumed = sup.on_state(X, 3 * PERIOD_NS, 3 * PERIOD_NS)
    assert sup.reference_origin_ns == 2 * PERIOD_NS
    assert resumed.command == Command(command_of('lqr', X, Reference(0.0)), 3 * PERIOD_NS)
    assert sup.status().values['time_jumped_back'] == 1


def test_an_estimate_far_behind_this_nodes_clock_is_too_old_not_a_restart():
    # A plausible estimate stamped an hour behind (a second node, a replayed bag) while this
    # node's clock runs on: refused, and the timeline is kept.
    sup = supervisor()
    hour = 3600 * 10 ** 9
    sup.on_state(X, hour, hour)
    decision = sup.on_state(X, 0, hour + PERIOD_NS)
    assert decision.command is None and sup.rejected == {'stamp_too_old': 1}
    assert sup.state_stamp_ns == hour and sup.counts['time_jumped_back'] == 0
    # Exactly STAMP_MAX_AGE (1 s) behind the clock is still accepted (then stale: 1 s old).
    assert sup.on_state(X, hour + PERIOD_NS, hour + PERIOD_NS + 10 ** 9).command is not None


def test_a_restart_before_the_controller_noticed_is_answered_at_once():
    sup = supervisor()
    sup.on_state(X, 5 * 10 ** 9, 5 * 10 ** 9)
    decision = sup.on_state(X, 0, 0)                      # no tick in between
    assert kinds(decision) == [EventKind.TIME_JUMPED_BACK]
    assert decision.command == Command(command_of('lqr', X), 0)


# --- the envelope's latched fallback ------------------------------------------------------
def test_leaving_the_envelope_latches_the_fallback_until_a_law_is_selected():
    sup = supervisor(law='feedback_linearization', fallback='lqr')
    decision = sup.on_state(STEEP, T0, T0)
    (event,) = decision.events
    assert event.kind is EventKind.FALLBACK
    assert event.text == ('envelope: |pitch| 70.0 deg > 60.0 deg under feedback_linearization; '
                          'switching to lqr (select a law again to leave the fallback)')
    assert event.status.level == Level.WARN
    assert event.status.message == ('running fallback lqr instead of feedback_linearization: '
                                    '|pitch| 70.0 deg > 60.0 deg under feedback_linearization')
    assert decision.command == Command(command_of('lqr', STEEP), T0)
    assert sup.law.name == 'lqr' and sup.selected.name == 'feedback_linearization'
    assert sup.fallback_stamp_ns == T0

    # Back inside the envelope the fallback stays (latched), without further events.
    inside = sup.on_state(X, T0 + PERIOD_NS, T0 + PERIOD_NS)
    assert inside.events == () and inside.command == Command(command_of('lqr', X),
                                                             T0 + PERIOD_NS)
    values = sup.status().values
    assert values['selected'] == 'feedback_linearization' and values['running'] == 'lqr'

    selected = sup.select(make_law('feedback_linearization', MODEL))
    (event,) = selected.events
    assert event.kind is EventKind.SELECTED
    assert event.text.startswith('now running feedback_linearization')
    assert event.status.level == Level.OK
    assert event.status.message == 'running feedback_linearization'
    assert sup.on_state(X, T0 + 2 * PERIOD_NS, T0 + 2 * PERIOD_NS).command == \
        Command(command_of('feedback_linearization', X), T0 + 2 * PERIOD_NS)


def test_small_cos_pitch_only_matters_to_a_law_that_divides_by_it():
    envelope = Envelope(max_pitch=math.pi, min_cos_pitch=0.1)
    x = (1.0, math.radians(85.0), 0.0, 0.0)               # cos = 0.087
    dividing = supervisor(law='feedback_linearization', fallback='lqr', envelope=envelope)
    (event,) = dividing.on_state(x, T0, T0).events
    assert event.kind is EventKind.FALLBACK and '|cos(pitch)| 0.087 < 0.1' in event.text
    linear = supervisor(law='pole_placement', fallback='lqr', envelope=envelope)
    decision = linear.on_state(x, T0, T0)
    assert decision.events == ()
    assert decision.command == Command(command_of('pole_placement', x), T0)


def test_nothing_to_fall_back_to_when_the_law_is_the_fallback():
    sup = supervisor(law='lqr', fallback='lqr')           # two instances, the same law
    decision = sup.on_state(STEEP, T0, T0)
    assert decision.events == ()
    assert decision.command == Command(command_of('lqr', STEEP), T0)
    assert sup.fallback_reason is None and sup.status().level == Level.OK


def test_a_new_fallback_is_used_at_the_next_violation():
    sup = supervisor(law='feedback_linearization', fallback='lqr')
    sup.configure(make_law('pole_placement', MODEL), Envelope(), ReferenceSpec())
    decision = sup.on_state(STEEP, T0, T0)
    assert 'switching to pole_placement' in decision.events[0].text
    assert decision.command == Command(command_of('pole_placement', STEEP), T0)


def test_stale_takes_precedence_over_the_fallback_in_the_status():
    sup = supervisor(law='feedback_linearization', fallback='lqr', fresh_samples=1)
    sup.on_state(STEEP, T0, T0)
    stale = sup.on_tick(T0 + 6 * PERIOD_NS)
    assert stale.events[0].status.level == Level.ERROR
    (event,) = sup.on_state(X, T0 + 7 * PERIOD_NS, T0 + 7 * PERIOD_NS).events
    assert event.text == 'state input fresh again; resuming lqr'
    assert event.status.level == Level.WARN               # still on the fallback


# --- law failures and the command bound ---------------------------------------------------
@pytest.mark.parametrize('error', [RuntimeError('boom'), ZeroDivisionError('division by zero'),
                                   np.linalg.LinAlgError('singular'), KeyError('gain')])
def test_a_law_that_raises_anything_is_answered_with_neutral_and_counted(error):
    def raises(x):
        raise error
    sup = supervisor(law=ScriptedLaw(raises))
    decision = sup.on_state(X, T0, T0)
    assert decision.command == Command(0.0, T0)
    assert decision.events == ()
    failed, not_finite = decision.command_events
    assert failed.kind is EventKind.LAW_FAILED
    assert failed.text == f'scripted failed: {type(error).__name__}: {error}'
    assert not_finite.kind is EventKind.COMMAND_NOT_FINITE
    assert not_finite.text == ('scripted produced a non-finite command; sending '
                               "neutral; rejected so far {'command_not_finite': 1}")
    assert sup.rejected == {'command_not_finite': 1}
    assert sup.law.name == 'scripted' and sup.status().level == Level.OK


def test_a_non_finite_command_is_replaced_by_neutral_and_counted():
    sup = supervisor(law=ScriptedLaw(lambda x: math.nan if x[0] > 0.5 else 0.25))
    decision = sup.on_state(X, T0, T0)
    assert decision.command == Command(0.0, T0)
    assert kinds(decision) == [EventKind.COMMAND_NOT_FINITE]
    assert sup.rejected == {'command_not_finite': 1}
    # The next good estimate is answered by the law again.
    assert sup.on_state((0.1, 0.0, 0.0, 0.0), T0 + PERIOD_NS, T0 + PERIOD_NS).command == \
        Command(0.25, T0 + PERIOD_NS)


@pytest.mark.parametrize('value', [1e6, -1e300, PLAUSIBLE.command * (1.0 + 1e-12)])
def test_a_command_beyond_the_bound_is_clamped_and_counted(value):
    sup = supervisor(law=ScriptedLaw(lambda x: value))
    decision = sup.on_state(X, T0, T0)
    bound = math.copysign(PLAUSIBLE.command, value)
    assert decision.command == Command(bound, T0) and bound in (1e3, -1e3)
    (event,) = decision.command_events
    assert event.kind is EventKind.COMMAND_CLAMPED
    assert event.text == (f'scripted commanded {value:g} rad, beyond the bound; sending '
                          f"{bound:g} rad; rejected so far {{'command_clamped': 1}}")
    # At the bound it passes unchanged.
    at_bound = supervisor(law=ScriptedLaw(lambda x: -PLAUSIBLE.command))
    assert at_bound.on_state(X, T0, T0).command == Command(-1e3, T0)
    assert not at_bound.rejected


# --- the reference ------------------------------------------------------------------------
def test_a_generated_reference_starts_at_the_first_estimate_and_is_published():
    spec = ReferenceSpec(kind='sine', depth=1.0, amplitude=0.5, period=20.0)
    sup = supervisor(law='lqr', reference=spec)
    first = sup.on_state(X, T0, T0)
    assert sup.reference_origin_ns == T0
    assert first.reference == ReferenceSample(T0, spec.at(0.0).depth)
    assert first.command == Command(command_of('lqr', X, spec.at(0.0)), T0)
    later = T0 + 250 * PERIOD_NS                          # 2.5 s after the first estimate
    decision = sup.on_state(X, later, later)
    assert decision.reference == ReferenceSample(later, spec.at(2.5).depth)
    assert decision.reference.depth == pytest.approx(1.0 + 0.5 * math.sin(math.pi / 4.0))
    assert decision.command == Command(command_of('lqr', X, spec.at(2.5)), later)
    assert sup.reference_origin_ns == T0
    # Neutral commands carry no reference.
    assert sup.on_tick(later + 6 * PERIOD_NS).reference is None


def test_a_generated_reference_in_timer_mode_starts_at_the_first_commanded_estimate():
    spec = ReferenceSpec(kind='step', depth=0.0, target_depth=2.0, start_time=1.0)
    sup = supervisor(event_driven=False, reference=spec)
    sup.on_state(X, T0, T0)
    assert sup.reference_origin_ns is None                # nothing commanded yet
    sup.on_tick(T0 + 1)
    assert sup.reference_origin_ns == T0
    sup.on_state(X, T0 + 100 * PERIOD_NS, T0 + 100 * PERIOD_NS)
    tick = sup.on_tick(T0 + 100 * PERIOD_NS + 1)
    assert tick.reference == ReferenceSample(T0 + 100 * PERIOD_NS, 2.0)
    assert tick.command == Command(command_of('lqr', X, Reference(2.0)), T0 + 100 * PERIOD_NS)


def test_setpoints_are_validated_and_ignored_when_the_reference_is_generated():
    sup = supervisor()
    assert sup.on_setpoint(5.0, T0, T0) == Decision() and sup.depth_reference == 5.0
    assert sup.on_state(X, T0, T0).command == Command(command_of('lqr', X, Reference(5.0)), T0)
    # Beyond the rated depth of remus_thesis (100 m) though within DEPTH_LIMIT: rejected.
    for k, bad in enumerate((math.nan, math.inf, -100.5, DEPTH_LIMIT), start=1):
        (event,) = sup.on_setpoint(bad, T0, T0).events
        assert event.kind is EventKind.SETPOINT_REJECTED
        assert event.text == (f'rejected depth_setpoint {bad!r}: must be finite, |z| <= 100 m '
                              '(the rated depth of vehicle remus_thesis); rejected so far '
                              f"{{'setpoint_invalid': {k}}}")
    assert sup.depth_reference == 5.0
    assert sup.on_setpoint(-100.0, T0, T0).events == () and sup.depth_reference == -100.0
    # A plausible setpoint stamped an hour behind or ahead (a foreign or replayed one), or
    # unstamped (0) while the clock is at T0, is not a command.
    hour = 3600 * 10 ** 9
    for k, stamp in enumerate((T0 - hour, T0 + hour, 0), start=5):
        (event,) = sup.on_setpoint(2.0, stamp, T0).events
        assert 'stamp it with the current time' in event.text
        assert sup.rejected['setpoint_invalid'] == k and sup.depth_reference == -100.0
    assert sup.on_setpoint(2.0, T0 - 10 ** 9, T0).events == ()    # 1 s behind: accepted
    assert sup.depth_reference == 2.0

    generated = supervisor(reference=ReferenceSpec(kind='constant', depth=3.0))
    assert generated.on_setpoint(math.nan, T0, T0) == Decision()  # our own come back
    assert generated.on_setpoint(7.0, T0, T0) == Decision()
    assert generated.depth_reference == 0.0 and not generated.rejected
    assert generated.on_state(X, T0, T0).reference == ReferenceSample(T0, 3.0)


# --- the depth bounds of the parameters ---------------------------------------------------
def test_depth_parameters_beyond_the_rated_depth_are_refused_with_the_reason():
    assert depth_refusal('depth_setpoint', -100.0, PLAUSIBLE, 'remus_thesis') is None
    assert depth_refusal('depth_setpoint', 150.0, PLAUSIBLE, 'remus_thesis') == (
        'depth_setpoint = 150 m is beyond the rated depth of vehicle remus_thesis: must be '
        'within +-100 m (profile key max_depth)')
    assert reference_refusal(ReferenceSpec(), PLAUSIBLE, 'remus_thesis') is None
    refused = {
        ReferenceSpec(kind='step', target_depth=-101.0): 'reference.target_depth = -101 m',
        ReferenceSpec(kind='waypoints', waypoints=(1.0, 5.0, 1e6)):
            'reference.waypoints[2] = 1e+06 m',
        ReferenceSpec(kind='sine', depth=-99.0, amplitude=2.0):
            '|reference.depth| + reference.amplitude = 101 m',
    }
    for spec, start in refused.items():
        assert reference_refusal(spec, PLAUSIBLE, 'remus_thesis').startswith(
            start + ' is beyond the rated depth of vehicle remus_thesis'), spec
    # The amplitude only matters to a sine; a sine that reaches exactly 100 m is valid.
    assert reference_refusal(ReferenceSpec(kind='constant', depth=100.0, amplitude=5.0),
                             PLAUSIBLE, 'remus_thesis') is None
    assert reference_refusal(ReferenceSpec(kind='sine', depth=98.0, amplitude=2.0),
                             PLAUSIBLE, 'remus_thesis') is None


def test_waypoints_are_bounded_in_value_and_count():
    (spec,) = [s for s in REFERENCE_PARAMETERS if s.name == 'waypoints']
    assert spec.validate([1.0] * MAX_WAYPOINTS) == [1.0] * MAX_WAYPOINTS
    with pytest.raises(ValueError, match='reference.waypoints: 1001 elements'):
        spec.validate([1.0] * (MAX_WAYPOINTS + 1), 'reference.waypoints')
    with pytest.raises(ValueError, match=r'each in \[-10000, 10000\]'):
        spec.validate([0.0, 1e6], 'reference.waypoints')


# --- the feasible reference (issue 10) -----------------------------------------------------
FEASIBLE = ReferenceSpec(kind='feasible', depth=0.0, target_depth=10.0, start_time=2.0)


def sampled(spec: ReferenceSpec, until: float, dt: float = 1e-3):
    times = np.arange(0.0, until, dt)
    refs = [spec.at(float(t)) for t in times]
    return (times, np.array([r.depth for r in refs]), np.array([r.rate for r in refs]),
            np.array([r.acceleration for r in refs]))


def test_feasible_takes_speed_and_acceleration_from_the_vehicle():
    spec = FEASIBLE.for_model(MODEL)
    assert spec.speed == MODEL.u and spec.max_pitch == pytest.approx(math.radians(30.0))
    assert spec.max_depth_rate == pytest.approx(MODEL.u * 0.5)            # u sin 30 deg
    assert spec.max_acceleration == pytest.approx(
        ACCELERATION_SHARE * fin_depth_acceleration(MODEL))
    # fin_depth_acceleration: with the fin held at its limit in the steady pitching motion
    # of rows 3-4 (w' = q' = 0), the depth acceleration of row 1 at zero pitch is u |q|.
    limit = MODEL.actuator.angle_limit
    assert 0.0 < limit < math.inf
    block = np.array([[MODEL.A31, MODEL.A32], [MODEL.A41, MODEL.A42]])
    w, q = np.linalg.solve(block, -limit * np.array([MODEL.B31, MODEL.B41]))
    x = np.array([0.0, 0.0, w, q])
    np.testing.assert_allclose(MODEL.f(x, limit)[2:], 0.0, atol=1e-12)
    h = 1e-6
    depth_acceleration = (MODEL.f(x + h * MODEL.f(x, limit), limit)[0]
                          - MODEL.f(x, limit)[0]) / h
    assert abs(depth_acceleration) == pytest.approx(fin_depth_acceleration(MODEL), rel=1e-4)
    # Explicit values are kept; other kinds are unchanged.
    explicit = dataclasses.replace(FEASIBLE, speed=1.5, max_acceleration=0.3)
    assert explicit.for_model(MODEL) == explicit
    assert ReferenceSpec(kind='step', target_depth=3.0).for_model(MODEL) == ReferenceSpec(
        kind='step', target_depth=3.0)


@pytest.mark.parametrize('target, acceleration', [
    (10.0, 0.0), (-10.0, 0.0), (1.0, 0.0), (0.2, 0.0), (10.0, 0.5), (5.0, 2.0)])
def test_feasible_bounds_rate_and_acceleration_and_reaches_the_target(target, acceleration):
    spec = dataclasses.replace(FEASIBLE, target_depth=target,
                               max_acceleration=acceleration).for_model(MODEL)
    rate_bound, acc_bound = spec.max_depth_rate, spec.max_acceleration
    times, depth, rate, acc = sampled(spec, 2.0 + 80.0)
    assert np.all(np.abs(rate) <= rate_bound * (1.0 + 1e-12))
    assert np.all(np.abs(acc) <= acc_bound * (1.0 + 1e-12))
    assert np.all(depth[times < 2.0] == 0.0)
    # Monotone towards the target, never beyond it, then held there exactly.
    assert np.all(np.diff(depth) * math.copysign(1.0, target) >= 0.0)
    assert np.all(np.abs(depth) <= abs(target))
    held = (depth == target) & (rate == 0.0) & (acc == 0.0)
    arrived = times[np.argmax(held)]
    assert held[-1] and np.all(held[times >= arrived])
    # No step can be faster than at the top rate throughout.
    assert arrived - 2.0 >= abs(target) / rate_bound
    # The bounds are reached where the step is long enough (not loose bounds).
    top = min(rate_bound, math.sqrt(0.5 * acc_bound * abs(target)))
    assert np.max(np.abs(rate)) == pytest.approx(top, rel=1e-4)
    assert np.max(np.abs(acc)) == pytest.approx(acc_bound, rel=1e-4)


def test_a_10_m_feasible_step_takes_at_least_10_over_u_sin_30():
    minimum = 10.0 / (MODEL.u * math.sin(math.radians(30.0)))
    for acceleration in (0.0, 1.0, 100.0):
        spec = dataclasses.replace(FEASIBLE, max_acceleration=acceleration).for_model(MODEL)
        assert spec.at(2.0 + minimum - 1e-6).depth < 10.0
    # With a large acceleration it approaches that bound: D / V + 2 V / A.
    fast = dataclasses.replace(FEASIBLE, max_acceleration=100.0).for_model(MODEL)
    assert fast.at(2.0 + minimum + 2.0 * 1.0 / 100.0).depth == 10.0


@pytest.mark.parametrize('target', [10.0, -3.0, 0.5])
def test_feasible_depth_rate_and_acceleration_are_continuous(target):
    spec = dataclasses.replace(FEASIBLE, target_depth=target).for_model(MODEL)
    dt = 1e-3
    times, depth, rate, acc = sampled(spec, 60.0, dt)
    v, a = spec.max_depth_rate, spec.max_acceleration
    pulse = 2.0 * min(v, math.sqrt(0.5 * a * abs(target))) / a
    jerk = a * math.pi / pulse
    # Lipschitz steps everywhere, including the start, the ends of the pulses and the arrival.
    assert np.max(np.abs(np.diff(depth))) <= v * dt * (1.0 + 1e-9)
    assert np.max(np.abs(np.diff(rate))) <= a * dt * (1.0 + 1e-9)
    assert np.max(np.abs(np.diff(acc))) <= jerk * dt * (1.0 + 1e-9)
    # And they are each other's derivatives (central differences).
    np.testing.assert_allclose((depth[2:] - depth[:-2]) / (2 * dt), rate[1:-1],
                               atol=1e-3 * a * dt + 1e-9)
    np.testing.assert_allclose((rate[2:] - rate[:-2]) / (2 * dt), acc[1:-1],
                               atol=2.0 * jerk * dt)


def test_bad_feasible_parameters_are_refused_with_the_reason():
    for kwargs, reason in (
            ({'max_pitch': 0.0}, r'reference.max_pitch = 0 rad: must be in \(0, pi/2\)'),
            ({'max_pitch': math.pi / 2}, 'reference.max_pitch = 1.5708 rad'),
            ({'speed': -1.0}, 'reference.speed and reference.max_acceleration must be >= 0'),
            ({'max_acceleration': -0.1}, 'must be >= 0'),
            ({'max_acceleration': math.inf}, 'must be finite')):
        with pytest.raises(ValueError, match=reason):
            dataclasses.replace(FEASIBLE, **kwargs)
    ideal = dataclasses.replace(MODEL, actuator=IDEAL_ACTUATOR)
    with pytest.raises(ValueError, match='the vehicle\'s actuator has none'):
        FEASIBLE.for_model(ideal)
    assert dataclasses.replace(FEASIBLE, max_acceleration=0.2).for_model(ideal).speed == MODEL.u
    with pytest.raises(ValueError, match='resolve it with ReferenceSpec.for_model'):
        FEASIBLE.at(3.0)
    # The parameter ranges refuse them before the spec is built.
    specs = {s.name: s for s in REFERENCE_PARAMETERS}
    assert {'max_pitch', 'speed', 'max_acceleration'} <= set(specs)
    for name, value in (('max_pitch', 1.6), ('max_pitch', 0.0), ('speed', -1.0),
                        ('max_acceleration', -1.0)):
        with pytest.raises(ValueError, match=f'reference.{name}'):
            specs[name].validate(value, f'reference.{name}')
    # The declared defaults are the spec's and resolve on the model.
    defaults = {name: spec.default for name, spec in specs.items()}
    defaults['kind'] = 'feasible'
    del defaults['type']
    defaults['waypoints'] = tuple(defaults['waypoints'])
    assert ReferenceSpec(**defaults).for_model(MODEL).max_acceleration > 0.0


def test_the_supervisor_publishes_the_feasible_reference():
    spec = FEASIBLE.for_model(MODEL)
    sup = supervisor(law='lqr', reference=spec)
    sup.on_state(X, T0, T0)
    later = T0 + 500 * PERIOD_NS                          # 5 s: accelerating
    decision = sup.on_state(X, later, later)
    assert decision.reference == ReferenceSample(later, spec.at(5.0).depth)
    assert 0.0 < decision.reference.depth < 10.0


# --- rate limits --------------------------------------------------------------------------
def test_a_rate_limit_lets_one_event_out_per_interval_and_counts_the_others():
    limit = RateLimit(1000)
    assert limit.allow(5000) == 1                         # the first goes out
    assert [limit.allow(t) for t in (5001, 5500, 5999)] == [0, 0, 0]
    assert limit.allow(6000) == 4                         # the held three and this one
    assert limit.allow(6999) == 0
    assert limit.allow(9000) == 2
    assert limit.allow(100) == 1                          # the clock went back: out at once
    assert limit.allow(600) == 0


def test_diagnostics_keep_their_rate_on_a_flapping_loop():
    # The loaded real-time run: 27 s of a loop flapping between stale and fresh (here
    # the estimates stop for 6 of every 12 periods, fresh_samples 1: 449 transitions). The
    # node publishes its periodic status every diagnostics_period (1 s) and the newest
    # changed status at once through a RateLimit of one diagnostics period.
    period_ns = 1_000_000_000
    sup = supervisor(fresh_samples=1)
    immediate_limit = RateLimit(period_ns)
    periodic, immediate = [], []
    for k in range(2700):                                 # 100 Hz ticks on the clock
        now = T0 + k * PERIOD_NS
        events = sup.on_state(X, now, now).events if k % 12 < 6 else ()
        events += sup.on_tick(now).events
        changes = [e.status for e in events if e.status is not None]
        if changes and immediate_limit.allow(now):
            immediate.append(now)
        if k % 100 == 0:
            periodic.append(now)
    assert (sup.counts['stale_transitions'], sup.counts['fresh_transitions']) == (225, 224)
    # Without the limit 449 immediate statuses would go out; with it 25: each the first
    # change at least 1 s after the last (they come every 60 ms, so 1.08 s apart).
    assert len(periodic) == 27 and len(immediate) == 25
    assert all(b - a >= period_ns for a, b in zip(immediate, immediate[1:]))
    published = sorted(periodic + immediate)
    for second in range(27):                              # at most 2 in any second
        start = T0 + second * period_ns
        assert sum(start <= t < start + period_ns for t in published) <= 2


# --- status -------------------------------------------------------------------------------
def test_the_status_says_which_law_runs_and_why():
    sup = supervisor(law='pole_placement', reference=ReferenceSpec(kind='constant'))
    status = sup.status()
    assert (status.level, status.message) == (Level.OK, 'running pole_placement')
    assert status.values == {'selected': 'pole_placement', 'running': 'pole_placement',
                             'vehicle_profile': 'remus_thesis', 'reference': 'constant',
                             'rejected_inputs': {}, 'stale_transitions': 0,
                             'fresh_transitions': 0, 'time_jumped_back': 0,
                             # the thesis's ideal actuator: no limit, an infinite region
                             'actuator': 'ideal', 'actuator_clamped': 0,
                             'recoverable_margin': 'inf', 'recoverable_margin_min': 'inf',
                             'recoverable_margin_doubt': 'inf',
                             'recoveries': 0, 'predicted_commands': 0,
                             'law_solver_fallbacks': 0}
    sup.on_state((math.nan, 0.0, 0.0, 0.0), T0, T0)
    assert sup.status().values['rejected_inputs'] == {'state_not_finite': 1}
    assert status.values['rejected_inputs'] == {}         # a snapshot, not a live view


def test_own_generated_references_queued_before_the_switch_back_are_not_setpoints():
    """reference.type sine, then setpoint again at T0 + 1 s: a sine value this node published
    at T0 + 0.99 s and read after the switch is refused; the next setpoint is taken."""
    sup = supervisor(reference=ReferenceSpec(kind='sine'))
    assert sup.on_setpoint(0.7, T0, T0) == Decision() and sup.depth_reference == 0.0
    switch = T0 + 10 ** 9
    sup.configure(make_law('lqr', MODEL), Envelope(), ReferenceSpec(), switch)
    (event,) = sup.on_setpoint(0.7, switch - 10 ** 7, switch).events
    assert event.kind is EventKind.SETPOINT_REJECTED and 'before reference.type' in event.text
    assert sup.depth_reference == 0.0
    assert sup.on_setpoint(0.4, switch, switch).events == () and sup.depth_reference == 0.4
    # A configure that keeps the setpoint input does not move the boundary.
    sup.configure(make_law('lqr', MODEL), Envelope(), ReferenceSpec(), switch + 10 ** 9)
    assert sup.on_setpoint(0.3, switch + 10 ** 8, switch + 10 ** 9).events == ()
