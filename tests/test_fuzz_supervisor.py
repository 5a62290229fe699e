"""Property-based fuzzing of the controller's supervisor (ROS-free): random sequences of
estimates (non-finite, 1e300, beyond the profile's bounds, stamped far in the future, before
zero, repeated, reordered, from a restarted source), control ticks on a clock that may restart,
setpoints and re-selections, for a random law among LAWS on the vehicle where it is valid.
After every call: no exception, every command finite and within the command bound, neutral
while stale, and no implausible or future-stamped estimate ever became the newest. After the
garbage, fresh valid estimates give the running law's command again. With the profile's fin
(the controller's `actuator: profile`) every command is also within its angle limit and the
recoverable margin stays finite. Seeded by tests/conftest.py (derandomized)."""

from __future__ import annotations

import functools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_controller_node.laws import LAWS, ControlLaw, make_law
from auv_controller_node.supervisor import (TIMELINE_RESTART_NS, ControllerSupervisor,
                                            Decision, Envelope, with_actuator)
from auv_model import DivingPlaneModel, load_profile
from auv_model.actuator import IDEAL_ACTUATOR
from auv_model.plausibility import future_tolerance_ns, plausible_range, stamp_in_future
from auv_model.reference import Reference, ReferenceSpec

PERIOD_NS = 10_000_000
HOUR_NS = 3600 * 10 ** 9
PROFILES = {name: load_profile(name) for name in ('remus_thesis', 'remus_min_phase')}
BOUNDS = plausible_range(PROFILES['remus_thesis'])   # the same on both profiles
assert BOUNDS == plausible_range(PROFILES['remus_min_phase'])
X = (1.0, 0.02, 0.1, -0.05)           # inside every law's envelope
REFERENCES = (ReferenceSpec(), ReferenceSpec(kind='sine', depth=2.0, amplitude=1.0),
              ReferenceSpec(kind='waypoints', waypoints=(0.0, 5.0, -3.0), dwell=1.0))


def profile_of(law: str) -> str:
    """The vehicle a law is valid on: normal-form laws need the minimum-phase one."""
    return 'remus_min_phase' if LAWS[law].cancels_zero_dynamics else 'remus_thesis'


@functools.lru_cache(maxsize=None)
def model_of(profile: str, real_fin: bool) -> DivingPlaneModel:
    """The nominal model with the controller's actuator: the profile's fin or the ideal one."""
    nominal = DivingPlaneModel.from_profile(PROFILES[profile])
    return with_actuator(nominal, nominal.actuator if real_fin else IDEAL_ACTUATOR)


@functools.lru_cache(maxsize=None)
def built(law: str, profile: str, real_fin: bool = False) -> ControlLaw:
    """The laws keep no state between commands, so one instance serves every example."""
    return make_law(law, model_of(profile, real_fin))


_BEYOND = 1.0 + 1e-9
_EXTREMES = (math.nan, math.inf, -math.inf, 1e300, -1e300, 1e308, 0.0,
             *(sign * bound * scale for sign in (1.0, -1.0) for scale in (1.0, _BEYOND)
               for bound in (BOUNDS.depth, BOUNDS.pitch, BOUNDS.heave_velocity,
                             BOUNDS.pitch_rate)))
garbage = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from(_EXTREMES), st.floats(-1.2 * BOUNDS.depth, 1.2 * BOUNDS.depth))
plausible_states = st.tuples(*(st.floats(-bound, bound) for bound in (
    BOUNDS.depth, BOUNDS.pitch, BOUNDS.heave_velocity, BOUNDS.pitch_rate)))
states = st.one_of(plausible_states, st.tuples(garbage, garbage, garbage, garbage))
# How the stamp relates to the receiver's clock: near it, at the edges of the tolerance or an
# hour off, anywhere (also before zero), or the last stamp again.
stamps = st.one_of(
    st.tuples(st.just('offset'), st.integers(-2 * TIMELINE_RESTART_NS, 2 * TIMELINE_RESTART_NS)),
    st.tuples(st.just('offset'), st.sampled_from(
        (0, HOUR_NS, -HOUR_NS, 500_000_000, 500_000_001, 520_000_001, -500_000_001))),
    st.tuples(st.just('absolute'), st.integers(-2 ** 62, 2 ** 62)),
    st.just(('repeat', 0)))
# How far the clock moves before a call; -1: it restarts at 0 (a restarted sim clock).
clock_steps = st.one_of(st.integers(0, 3 * PERIOD_NS), st.sampled_from((10 ** 9, 10 ** 10, -1)))
operations = st.lists(st.one_of(
    st.tuples(st.just('state'), states, stamps, clock_steps),
    st.tuples(st.just('tick'), clock_steps),
    st.tuples(st.just('setpoint'), garbage),
    st.just(('select',))), min_size=10, max_size=80)


def check_command(sup: ControllerSupervisor, decision: Decision) -> None:
    command = decision.command
    if command is None:
        assert not decision.republish or sup.last_command is not None
        return
    assert math.isfinite(command.value) and abs(command.value) <= sup.plausible.command
    assert abs(command.value) <= sup.actuator.angle_limit
    assert sup.margin is None or math.isfinite(sup.margin)
    if sup.stale and not sup.predicts():
        assert command.value == 0.0, 'stale means neutral (unless predicting through the gap)'


def expected_command(sup: ControllerSupervisor, x, stamp_ns: int) -> float:
    """The running law's command for x at stamp_ns, within the command bound."""
    spec = sup.reference_spec
    reference = (Reference(sup.depth_reference) if spec.kind == 'setpoint'
                 else spec.at((stamp_ns - sup.reference_origin_ns) * 1e-9))
    value = sup.law.command(np.array(x), reference)
    assert math.isfinite(value)
    bound = min(sup.plausible.command, sup.actuator.angle_limit)
    return min(bound, max(-bound, value))


@settings(max_examples=150)
@given(law=st.sampled_from(sorted(LAWS)), data=st.data(), event_driven=st.booleans(),
       lockstep=st.booleans(), stale_periods=st.integers(1, 10),
       fresh_samples=st.integers(1, 5), reference=st.sampled_from(REFERENCES),
       ops=operations, clock_start=st.sampled_from((0, 5 * 10 ** 9, 10 ** 11)),
       restart=st.booleans(), real_fin=st.booleans())
def test_garbage_never_reaches_the_fin_and_valid_estimates_bring_the_law_back(
        law, data, event_driven, lockstep, stale_periods, fresh_samples, reference, ops,
        clock_start, restart, real_fin):
    profile = profile_of(law)
    valid_fallbacks = sorted(n for n in LAWS if profile_of(n) == 'remus_thesis'
                             or profile == 'remus_min_phase')
    fallback = data.draw(st.sampled_from(valid_fallbacks), label='fallback')
    plausible = plausible_range(PROFILES[profile])
    tolerance = future_tolerance_ns(lockstep, PERIOD_NS * 1e-9)
    sup = ControllerSupervisor(
        built(law, profile, real_fin), built(fallback, profile, real_fin), Envelope(),
        reference, period_ns=PERIOD_NS, stale_periods=stale_periods,
        fresh_samples=fresh_samples, event_driven=event_driven, depth_reference=0.0,
        plausible=plausible, future_tolerance_ns=tolerance, profile_name=profile,
        lockstep=lockstep, model=model_of(profile, real_fin))
    now = last_stamp = latest_now = clock_start
    stale_ns = stale_periods * PERIOD_NS
    for op in ops:
        if op[0] in ('state', 'tick'):
            step = op[-1]
            now = 0 if step < 0 else now + step
            latest_now = max(latest_now, now)
        if op[0] == 'state':
            _, x, (how, value), _ = op
            stamp = {'offset': now + value, 'absolute': value, 'repeat': last_stamp}[how]
            last_stamp = stamp
            before = sup.state_stamp_ns
            decision = sup.on_state(x, stamp, now)
            if sup.state_stamp_ns != before:
                assert sup.state_stamp_ns == stamp
                assert not stamp_in_future(stamp, now, tolerance)
                assert plausible.state_violation(x) is None
        elif op[0] == 'tick':
            decision = sup.on_tick(now)
            newest = sup.state_stamp_ns
            if newest is not None and not -tolerance <= now - newest <= stale_ns:
                assert sup.stale, 'an estimate too old, or ahead of the clock, is not fresh'
        elif op[0] == 'setpoint':
            decision = sup.on_setpoint(op[1], now, now)
            assert abs(sup.depth_reference) <= plausible.depth
        else:
            decision = sup.select(sup.selected)
        check_command(sup, decision)

    # Recovery: fresh valid estimates, on a timeline after everything seen, or on one that
    # starts again at 0 (a restart) when that is more than 1 s before the newest.
    newest = sup.state_stamp_ns
    if restart and (newest is None or newest < 0 or newest > TIMELINE_RESTART_NS):
        start = 0
    else:
        start = max(latest_now, newest or 0) + 2 * 10 ** 9
    for k in range(fresh_samples + 1):
        stamp = start + k * PERIOD_NS
        decision = sup.on_state(X, stamp, stamp)
        check_command(sup, decision)
        if not event_driven:
            decision = sup.on_tick(stamp)
            check_command(sup, decision)
    assert not sup.stale and sup.state_stamp_ns == stamp
    assert sup.law.name in (sup.selected.name, sup.fallback.name)
    assert decision.command.stamp_ns == stamp
    if sup.recovering:          # the fin's margin (real fin only): the recovering fin
        assert abs(decision.command.value) == sup.actuator.angle_limit
    elif type(sup.law).stateful:  # mpc: a second call differs (fin model, warm start)
        bound = min(sup.plausible.command, sup.actuator.angle_limit)
        assert math.isfinite(decision.command.value) and abs(decision.command.value) <= bound
    else:
        assert decision.command.value == expected_command(sup, X, stamp)
