"""The controller's supervision without ROS: staleness, rejected inputs, lockstep republish,
the latched envelope fallback, law failures, the generated reference and the status, on the
real laws and the remus_thesis model. Times are stamps in ns, passed in."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_controller_node.laws import make_law
from auv_controller_node.parameters import DEPTH_LIMIT
from auv_controller_node.supervisor import (Command, ControllerSupervisor, Decision, Envelope,
                                            EventKind, Level, ReferenceSample)
from auv_model import DivingPlaneModel, load_profile
from auv_model.reference import Reference, ReferenceSpec

MODEL = DivingPlaneModel.from_profile(load_profile('remus_thesis'))
PERIOD_NS = 10_000_000                # 100 Hz
T0 = 3_000_000_000                    # the first estimate's stamp
X = (1.0, 0.02, 0.1, -0.05)
STEEP = (1.0, math.radians(70.0), 0.0, 0.0)     # beyond the 60 deg envelope


def supervisor(law: str = 'lqr', fallback: str = 'lqr', event_driven: bool = True,
               reference: ReferenceSpec = ReferenceSpec(), envelope: Envelope = Envelope(),
               stale_periods: int = 5, depth: float = 0.0) -> ControllerSupervisor:
    return ControllerSupervisor(make_law(law, MODEL), make_law(fallback, MODEL), envelope,
                                reference, period_ns=PERIOD_NS, stale_periods=stale_periods,
                                event_driven=event_driven, depth_reference=depth,
                                depth_limit=DEPTH_LIMIT, profile_name='remus_thesis')


def command_of(law: str, x, reference: Reference = Reference(0.0)) -> float:
    """What a freshly built law commands for x: the supervisor must pass it through."""
    return make_law(law, MODEL).command(np.array(x), reference)


def kinds(decision: Decision) -> list[EventKind]:
    return [e.kind for e in decision.events + decision.command_events]


# --- event and timer mode -----------------------------------------------------------------
def test_event_mode_answers_each_estimate_with_its_stamp():
    sup = supervisor()
    decision = sup.on_state(X, T0)
    assert decision.command == Command(command_of('lqr', X), T0)
    assert decision.events == decision.command_events == () and not decision.republish
    assert decision.reference is None                     # the setpoint comes from the topic
    later = (0.5, 0.0, 0.0, 0.0)
    assert sup.on_state(later, T0 + PERIOD_NS).command == \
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
    second = sup.on_tick(T0 + PERIOD_NS)                  # logged again, but no new status
    assert second.command == Command(0.0, T0 + PERIOD_NS)
    assert kinds(second) == [EventKind.STALE] and second.events[0].status is None


def test_timer_mode_computes_on_the_tick_from_the_latest_estimate():
    sup = supervisor(event_driven=False)
    assert sup.on_state(X, T0) == Decision()              # kept, not answered
    later = (0.8, 0.0, 0.0, 0.0)
    assert sup.on_state(later, T0 + PERIOD_NS) == Decision()
    # Stamped with the estimate it was computed from, not with the tick.
    tick = sup.on_tick(T0 + PERIOD_NS + 3_000_000)
    assert tick.command == Command(command_of('lqr', later), T0 + PERIOD_NS)
    # A repeated stamp is no republish in timer mode: the tick answers.
    assert sup.on_state(later, T0 + PERIOD_NS) == Decision()
    assert sup.on_tick(T0 + 2 * PERIOD_NS).command == tick.command


# --- staleness ----------------------------------------------------------------------------
def test_fresh_stale_fresh_with_the_events_and_statuses():
    sup = supervisor(stale_periods=5)
    sup.on_state(X, T0)
    assert sup.on_tick(T0 + 5 * PERIOD_NS) == Decision()  # exactly 5 periods old: fresh
    now = T0 + 5 * PERIOD_NS + 1
    stale = sup.on_tick(now)
    assert stale.command == Command(0.0, now) and stale.reference is None
    (event,) = stale.events
    assert event.kind is EventKind.STALE
    assert event.text == 'state input stale (0.050 s old); commanding neutral'
    assert event.status.level == Level.ERROR and sup.stale
    again = sup.on_tick(now + PERIOD_NS)
    assert again.command == Command(0.0, now + PERIOD_NS) and again.events[0].status is None
    assert '0.060 s old' in again.events[0].text
    assert sup.status().level == Level.ERROR

    fresh_x = (0.9, 0.0, 0.0, 0.0)
    fresh = sup.on_state(fresh_x, now + 2 * PERIOD_NS)
    (event,) = fresh.events
    assert event.kind is EventKind.FRESH_AGAIN
    assert event.text == 'state input fresh again; resuming lqr'
    assert event.status.level == Level.OK and event.status.message == 'running lqr'
    assert fresh.command == Command(command_of('lqr', fresh_x), now + 2 * PERIOD_NS)
    assert not sup.stale
    # A second fresh estimate says nothing more.
    assert sup.on_state(fresh_x, now + 3 * PERIOD_NS).events == ()


def test_stale_periods_can_be_changed():
    sup = supervisor(stale_periods=5)
    sup.on_state(X, T0)
    sup.set_stale_periods(2)
    assert sup.on_tick(T0 + 2 * PERIOD_NS) == Decision()
    assert sup.on_tick(T0 + 2 * PERIOD_NS + 1).command == Command(0.0, T0 + 2 * PERIOD_NS + 1)


# --- rejected estimates and the lockstep republish ----------------------------------------
def test_out_of_order_estimates_are_rejected_and_counted():
    sup = supervisor()
    sup.on_state(X, T0 + PERIOD_NS)
    assert sup.on_state((5.0, 0.0, 0.0, 0.0), T0) == Decision()
    assert sup.rejected == {'state_out_of_order': 1}
    assert sup.state_stamp_ns == T0 + PERIOD_NS
    np.testing.assert_array_equal(sup.state, X)
    assert sup.status().values['rejected_inputs'] == {'state_out_of_order': 1}


@pytest.mark.parametrize('bad', [(math.nan, 0.0, 0.0, 0.0), (0.0, math.inf, 0.0, 0.0),
                                 (0.0, 0.0, 0.0, -math.inf)])
def test_non_finite_estimates_are_rejected_and_counted(bad):
    sup = supervisor()
    first = sup.on_state(bad, T0)
    assert first.command is None and not first.republish
    (event,) = first.events
    assert event.kind is EventKind.STATE_REJECTED and event.status is None
    assert event.text == (f'rejected state_estimate {list(bad)} (not finite); rejected so far '
                          "{'state_not_finite': 1}")
    assert sup.state is None and sup.state_stamp_ns is None
    sup.on_state(bad, T0 + PERIOD_NS)
    assert sup.rejected == {'state_not_finite': 2}
    assert sup.on_tick(T0 + 10 * PERIOD_NS) == Decision()  # still no estimate: no loop yet


def test_a_repeated_stamp_in_event_mode_resends_the_last_command():
    sup = supervisor()
    answered = sup.on_state(X, T0)
    repeat = sup.on_state((0.0, 0.0, 0.0, 0.0), T0)
    assert repeat.republish and repeat.command is None and repeat.events == ()
    assert sup.last_command == answered.command
    np.testing.assert_array_equal(sup.state, X)           # the repeat is not a new estimate


# --- the envelope's latched fallback ------------------------------------------------------
def test_leaving_the_envelope_latches_the_fallback_until_a_law_is_selected():
    sup = supervisor(law='feedback_linearization', fallback='lqr')
    decision = sup.on_state(STEEP, T0)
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
    inside = sup.on_state(X, T0 + PERIOD_NS)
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
    assert sup.on_state(X, T0 + 2 * PERIOD_NS).command == \
        Command(command_of('feedback_linearization', X), T0 + 2 * PERIOD_NS)


def test_small_cos_pitch_only_matters_to_a_law_that_divides_by_it():
    envelope = Envelope(max_pitch=math.pi, min_cos_pitch=0.1)
    x = (1.0, math.radians(85.0), 0.0, 0.0)               # cos = 0.087
    dividing = supervisor(law='feedback_linearization', fallback='lqr', envelope=envelope)
    (event,) = dividing.on_state(x, T0).events
    assert event.kind is EventKind.FALLBACK and '|cos(pitch)| 0.087 < 0.1' in event.text
    linear = supervisor(law='pole_placement', fallback='lqr', envelope=envelope)
    decision = linear.on_state(x, T0)
    assert decision.events == ()
    assert decision.command == Command(command_of('pole_placement', x), T0)


def test_nothing_to_fall_back_to_when_the_law_is_the_fallback():
    sup = supervisor(law='lqr', fallback='lqr')           # two instances, the same law
    decision = sup.on_state(STEEP, T0)
    assert decision.events == ()
    assert decision.command == Command(command_of('lqr', STEEP), T0)
    assert sup.fallback_reason is None and sup.status().level == Level.OK


def test_a_new_fallback_is_used_at_the_next_violation():
    sup = supervisor(law='feedback_linearization', fallback='lqr')
    sup.configure(make_law('pole_placement', MODEL), Envelope(), ReferenceSpec())
    decision = sup.on_state(STEEP, T0)
    assert 'switching to pole_placement' in decision.events[0].text
    assert decision.command == Command(command_of('pole_placement', STEEP), T0)


def test_stale_takes_precedence_over_the_fallback_in_the_status():
    sup = supervisor(law='feedback_linearization', fallback='lqr')
    sup.on_state(STEEP, T0)
    stale = sup.on_tick(T0 + 6 * PERIOD_NS)
    assert stale.events[0].status.level == Level.ERROR
    (event,) = sup.on_state(X, T0 + 7 * PERIOD_NS).events
    assert event.text == 'state input fresh again; resuming lqr'
    assert event.status.level == Level.WARN               # still on the fallback


# --- law failures -------------------------------------------------------------------------
def test_a_law_that_raises_is_answered_with_neutral_and_counted():
    sup = supervisor(law='inverse_optimal', fallback='lqr')
    x = (0.0, 0.0, 1e200, 1e200)                          # finite, but overflows the law
    with pytest.raises(OverflowError):
        command_of('inverse_optimal', x)
    decision = sup.on_state(x, T0)
    assert decision.command == Command(0.0, T0)
    assert decision.events == ()
    failed, not_finite = decision.command_events
    assert failed.kind is EventKind.LAW_FAILED and failed.text.startswith(
        'inverse_optimal failed: ')
    assert not_finite.kind is EventKind.COMMAND_NOT_FINITE
    assert not_finite.text == ('inverse_optimal produced a non-finite command; sending '
                               "neutral; rejected so far {'command_not_finite': 1}")
    assert sup.rejected == {'command_not_finite': 1}
    assert sup.law.name == 'inverse_optimal' and sup.status().level == Level.OK


def test_a_non_finite_command_is_replaced_by_neutral_and_counted():
    sup = supervisor()
    x = (1e308, 0.0, 1e308, 0.0)
    with np.errstate(over='ignore', invalid='ignore'):
        assert not math.isfinite(command_of('lqr', x))
        decision = sup.on_state(x, T0)
    assert decision.command == Command(0.0, T0)
    assert kinds(decision) == [EventKind.COMMAND_NOT_FINITE]
    assert sup.rejected == {'command_not_finite': 1}
    # The next good estimate is answered by the law again.
    assert sup.on_state(X, T0 + PERIOD_NS).command == Command(command_of('lqr', X),
                                                              T0 + PERIOD_NS)


# --- the reference ------------------------------------------------------------------------
def test_a_generated_reference_starts_at_the_first_estimate_and_is_published():
    spec = ReferenceSpec(kind='sine', depth=1.0, amplitude=0.5, period=20.0)
    sup = supervisor(law='lqr', reference=spec)
    first = sup.on_state(X, T0)
    assert sup.reference_origin_ns == T0
    assert first.reference == ReferenceSample(T0, spec.at(0.0).depth)
    assert first.command == Command(command_of('lqr', X, spec.at(0.0)), T0)
    later = T0 + 250 * PERIOD_NS                          # 2.5 s after the first estimate
    decision = sup.on_state(X, later)
    assert decision.reference == ReferenceSample(later, spec.at(2.5).depth)
    assert decision.reference.depth == pytest.approx(1.0 + 0.5 * math.sin(math.pi / 4.0))
    assert decision.command == Command(command_of('lqr', X, spec.at(2.5)), later)
    assert sup.reference_origin_ns == T0
    # Neutral commands carry no reference.
    assert sup.on_tick(later + 6 * PERIOD_NS).reference is None


def test_a_generated_reference_in_timer_mode_starts_at_the_first_commanded_estimate():
    spec = ReferenceSpec(kind='step', depth=0.0, target_depth=2.0, start_time=1.0)
    sup = supervisor(event_driven=False, reference=spec)
    sup.on_state(X, T0)
    assert sup.reference_origin_ns is None                # nothing commanded yet
    sup.on_tick(T0 + 1)
    assert sup.reference_origin_ns == T0
    sup.on_state(X, T0 + 100 * PERIOD_NS)
    tick = sup.on_tick(T0 + 100 * PERIOD_NS + 1)
    assert tick.reference == ReferenceSample(T0 + 100 * PERIOD_NS, 2.0)
    assert tick.command == Command(command_of('lqr', X, Reference(2.0)), T0 + 100 * PERIOD_NS)


def test_setpoints_are_validated_and_ignored_when_the_reference_is_generated():
    sup = supervisor()
    assert sup.on_setpoint(5.0) == Decision() and sup.depth_reference == 5.0
    assert sup.on_state(X, T0).command == Command(command_of('lqr', X, Reference(5.0)), T0)
    for k, bad in enumerate((math.nan, math.inf, -(DEPTH_LIMIT + 1.0)), start=1):
        (event,) = sup.on_setpoint(bad).events
        assert event.kind is EventKind.SETPOINT_REJECTED
        assert event.text == (f'rejected depth_setpoint {bad!r}: must be finite, |z| <= '
                              f"{DEPTH_LIMIT:g} m; rejected so far {{'setpoint_invalid': {k}}}")
    assert sup.depth_reference == 5.0
    assert sup.on_setpoint(-DEPTH_LIMIT).events == () and sup.depth_reference == -DEPTH_LIMIT

    generated = supervisor(reference=ReferenceSpec(kind='constant', depth=3.0))
    assert generated.on_setpoint(math.nan) == Decision()  # our own publications come back
    assert generated.on_setpoint(7.0) == Decision()
    assert generated.depth_reference == 0.0 and not generated.rejected
    assert generated.on_state(X, T0).reference == ReferenceSample(T0, 3.0)


# --- status -------------------------------------------------------------------------------
def test_the_status_says_which_law_runs_and_why():
    sup = supervisor(law='pole_placement', reference=ReferenceSpec(kind='constant'))
    status = sup.status()
    assert (status.level, status.message) == (Level.OK, 'running pole_placement')
    assert status.values == {'selected': 'pole_placement', 'running': 'pole_placement',
                             'vehicle_profile': 'remus_thesis', 'reference': 'constant',
                             'rejected_inputs': {}}
    sup.on_state((math.nan, 0.0, 0.0, 0.0), T0)
    assert sup.status().values['rejected_inputs'] == {'state_not_finite': 1}
    assert status.values['rejected_inputs'] == {}         # a snapshot, not a live view
