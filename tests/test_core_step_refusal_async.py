"""Setpoint steps judged off the control path (issue 9), ROS-free: with `refusals_off_path`
(the real-time controller) a step whose verdict costs a simulation (ControlLaw.step_refusal
flies it: 0.06-2 s of CPU) is judged by the supervisor's worker thread while the setpoint in
force stays and the estimates are answered; the verdict is applied at the first tick after it
is known, with the same refusal text and counter as the immediate verdict of lockstep. The
law double's step_refusal waits for the test to release it, so nothing here depends on how
long a verdict takes."""

from __future__ import annotations

import threading

import numpy as np

from auv_controller_node.laws import ControlLaw, make_law
from auv_controller_node.refusal_worker import RefusalWorker
from auv_controller_node.supervisor import ControllerSupervisor, Envelope, EventKind, with_actuator
from auv_model import DivingPlaneModel, load_profile
from auv_model.plausibility import future_tolerance_ns, plausible_range
from auv_model.reference import Reference, ReferenceSpec

PROFILE = load_profile('remus_thesis')
MODEL = with_actuator(DivingPlaneModel.from_profile(PROFILE), PROFILE.actuator)
PERIOD_NS = 10_000_000                          # 100 Hz
T0 = 5_000_000_000
WAIT = 60.0                                     # s: a bound on a wait, never asserted
AT_REST = (0.0, 0.0, 0.0, 0.0)


class Gated(ControlLaw):
    """Commands the depth error times a gain; its step_refusal, a simulation for the
    supervisor (refusal_by_simulation), refuses steps beyond `refuse_beyond` m and returns
    only once `release` is set."""

    name = 'gated'
    summary = 'test double'
    refusal_by_simulation = True
    refuse_beyond = 5.0
    release = threading.Event()
    asked: list[float] = []

    def command(self, x: np.ndarray, reference: Reference) -> float:
        return 0.01 * (reference.depth - float(x[0]))

    @classmethod
    def step_refusal(cls, model: DivingPlaneModel, step_m: float) -> str | None:
        cls.asked.append(step_m)
        assert cls.release.wait(WAIT)
        if step_m == 17.0:
            raise FloatingPointError('overflow in the flown step')
        if abs(step_m) <= cls.refuse_beyond:
            return None
        return f'{cls.name} cannot survive a {abs(step_m):g} m step (measured)'


def supervisor(law: ControlLaw, off_path: bool) -> ControllerSupervisor:
    """Lockstep, or real time with the verdicts off the path, on a worker thread (the law
    double's class, local to a test and waiting for an Event of this process, cannot go to
    the worker's default child process)."""
    sup = ControllerSupervisor(law, make_law('lqr', MODEL), Envelope(), ReferenceSpec(),
                               period_ns=PERIOD_NS, stale_periods=5, event_driven=True,
                               depth_reference=0.0, plausible=plausible_range(PROFILE),
                               future_tolerance_ns=future_tolerance_ns(not off_path, 0.01),
                               profile_name=PROFILE.name, lockstep=not off_path,
                               model=MODEL, refusals_off_path=off_path)
    sup.refusal_worker = RefusalWorker(process=False)
    return sup


def fresh_law() -> type[Gated]:
    class Law(Gated):
        release = threading.Event()
        asked: list[float] = []
    return Law


def test_a_refused_step_is_judged_while_the_old_setpoint_stays_and_the_loop_runs():
    law = fresh_law()
    sup = supervisor(law(MODEL, {}), off_path=True)
    stamp = T0
    sup.on_state(AT_REST, stamp, stamp)
    assert sup.on_setpoint(10.0, stamp, stamp).events == ()      # returns without a verdict
    assert sup.depth_reference == 0.0 and sup.pending_setpoint is not None
    assert sup.counts['setpoint_verdicts_deferred'] == 1
    for _ in range(3):                       # meanwhile: answered, on the setpoint in force
        stamp += PERIOD_NS
        decision = sup.on_state(AT_REST, stamp, stamp)
        assert decision.command.value == 0.0 and decision.events == ()
        assert sup.on_tick(stamp + 1).events == ()
    law.release.set()
    sup.pending_setpoint.future.result(WAIT)
    (event,) = sup.on_tick(stamp + 2).events               # applied at the next tick
    assert event.kind is EventKind.SETPOINT_REJECTED and event.key == 'setpoint_step_refused'
    assert event.text.startswith('refused depth_setpoint 10 m: gated cannot survive a 10 m '
                                 'step (measured)')
    assert sup.depth_reference == 0.0 and sup.rejected['setpoint_step_refused'] == 1
    assert sup.pending_setpoint is None and sup.take_parameter_revert() is None
    # The same verdict, event and counter as lockstep's, where it comes at once.
    locked = supervisor(law(MODEL, {}), off_path=False)
    locked.on_state(AT_REST, T0, T0)
    (immediate,) = locked.on_setpoint(10.0, T0, T0).events
    assert immediate == event and locked.rejected == sup.rejected
    # A step it survives is taken at the tick after its verdict; then the law flies it.
    assert sup.on_setpoint(4.0, stamp, stamp).events == () and sup.depth_reference == 0.0
    sup.pending_setpoint.future.result(WAIT)
    assert sup.on_tick(stamp + 3).events == () and sup.depth_reference == 4.0
    stamp += PERIOD_NS
    assert sup.on_state(AT_REST, stamp, stamp).command.value == 0.01 * 4.0
    assert law.asked == [10.0, 10.0, 4.0]
    # A step_refusal that raises refuses the step, with its error.
    assert sup.on_setpoint(17.0, stamp, stamp).events == ()
    sup.pending_setpoint.future.result(WAIT)
    (event,) = sup.on_tick(stamp + 4).events
    assert event.text.startswith('refused depth_setpoint 17 m: gated: its step_refusal failed '
                                 'for a 17 m step (FloatingPointError: overflow in the flown '
                                 'step)')
    assert sup.depth_reference == 4.0 and sup.rejected['setpoint_step_refused'] == 2


def test_a_newer_setpoint_replaces_a_pending_one():
    law = fresh_law()
    sup = supervisor(law(MODEL, {}), off_path=True)
    sup.on_state(AT_REST, T0, T0)
    sup.on_setpoint(10.0, T0, T0)
    first = sup.pending_setpoint.future
    sup.on_setpoint(3.0, T0, T0)             # the worker is still on 10 m (or about to be)
    assert sup.pending_setpoint.depth == 3.0 and sup.pending_setpoint.future is not first
    assert sup.counts['setpoint_verdicts_deferred'] == 2
    law.release.set()
    sup.pending_setpoint.future.result(WAIT)
    assert sup.on_tick(T0 + 1).events == () and sup.depth_reference == 3.0
    assert sup.rejected['setpoint_step_refused'] == 0      # 10 m was never decided
    # The setpoint in force again drops a pending step: no step, nothing to judge.
    law.release.clear()
    sup.on_setpoint(9.0, T0, T0)
    sup.on_setpoint(3.0, T0, T0)
    assert sup.pending_setpoint is None and sup.depth_reference == 3.0
    law.release.set()


def test_a_deferred_parameter_is_taken_or_set_back_once_judged():
    """The node's parameter path: a verdict not known yet accepts the parameter; a refusal
    then leaves the setpoint in force and asks the node to set the parameter back to it."""
    law = fresh_law()
    sup = supervisor(law(MODEL, {}), off_path=True)
    sup.on_state((1.0, 0.0, 0.0, 0.0), T0, T0)
    assert sup.setpoint_verdict(12.0) == (False, None)     # the worker starts on it
    assert sup.on_setpoint_parameter(12.0).events == ()    # accepted, not taken yet
    assert sup.depth_reference == 0.0
    law.release.set()
    sup.pending_setpoint.future.result(WAIT)
    (event,) = sup.on_tick(T0 + 1).events
    assert event.text.startswith('refused the depth_setpoint parameter 12 m (set back to 0 m): '
                                 'gated cannot survive a 11 m step (measured)')
    assert sup.take_parameter_revert() == 0.0 and sup.take_parameter_revert() is None
    assert law.asked == [11.0]                             # one computation, not two
    assert sup.depth_reference == 0.0
    # One it survives is taken at the tick after its verdict, and nothing is set back.
    assert sup.setpoint_verdict(4.0) == (False, None)
    sup.on_setpoint_parameter(4.0)
    sup.pending_setpoint.future.result(WAIT)
    assert sup.on_tick(T0 + 2).events == () and sup.depth_reference == 4.0
    assert sup.take_parameter_revert() is None


def test_a_real_law_is_judged_in_the_child_process_then_known_at_once():
    """pole_placement on remus_min_phase with the profile's fin diverges on a 1.234 m step
    (measured: pitch past 90 deg at 4.45 s, 0.15 s of CPU): judged the first time by the
    worker's child process (the default RefusalWorker), whose verdict this process caches;
    from that cache (ControlLaw.known_step_refusal) at once the next time. Then the
    depth_setpoint parameter's deferred path through the same child: set back after a refusal,
    kept after a verdict that it is survived."""
    profile = load_profile('remus_min_phase')
    model = with_actuator(DivingPlaneModel.from_profile(profile), profile.actuator)
    law = make_law('pole_placement', model)
    sup = ControllerSupervisor(law, make_law('lqr', model), Envelope(), ReferenceSpec(),
                               period_ns=PERIOD_NS, stale_periods=5, event_driven=True,
                               depth_reference=0.0, plausible=plausible_range(profile),
                               future_tolerance_ns=future_tolerance_ns(False, 0.01),
                               profile_name=profile.name, model=model,
                               refusals_off_path=True)
    sup.on_state((0.0, 0.0, 0.0, 0.0), T0, T0)
    assert type(law).known_step_refusal(model, 1.234) == (False, None)    # not flown yet
    assert sup.on_setpoint(1.234, T0, T0).events == () and sup.pending_setpoint is not None
    sup.pending_setpoint.future.result(WAIT)
    (event,) = sup.on_tick(T0 + 1).events
    known, refusal = type(law).known_step_refusal(model, 1.234)
    assert known and refusal.startswith('pole_placement with its default parameters does not '
                                        'survive a 1.234 m setpoint step with this fin')
    assert type(law).known_step_refusal(model, -1.234) == (known, refusal)   # |step|
    assert event.text.startswith(f'refused depth_setpoint 1.234 m: {refusal}')
    (again,) = sup.on_setpoint(1.234, T0, T0).events         # at once now, no worker
    assert sup.pending_setpoint is None and sup.counts['setpoint_verdicts_deferred'] == 1
    assert again.text == event.text.replace("{'setpoint_step_refused': 1}",
                                            "{'setpoint_step_refused': 2}")
    # The depth_setpoint parameter's path as the node's parameter callback takes it
    # (setpoint_verdict, then on_setpoint_parameter), judged by the same child: a verdict not
    # known yet accepts the parameter without taking it; a refusal sets it back, with the log
    # line (the event) and the counter /diagnostics carries; a step the law survives is kept.
    assert sup.setpoint_verdict(1.567) == (False, None)       # accepted: no refusal known
    assert sup.on_setpoint_parameter(1.567).events == () and sup.depth_reference == 0.0
    sup.pending_setpoint.future.result(WAIT)
    assert sup.take_parameter_revert() is None                 # not before the next tick
    (event,) = sup.on_tick(T0 + 2).events
    assert event.kind is EventKind.SETPOINT_REJECTED and event.key == 'setpoint_step_refused'
    assert event.text.startswith('refused the depth_setpoint parameter 1.567 m (set back to '
                                 '0 m): pole_placement with its default parameters does not '
                                 'survive a 1.567 m setpoint step')
    assert sup.take_parameter_revert() == 0.0 and sup.take_parameter_revert() is None
    assert sup.depth_reference == 0.0
    assert sup.status().values['rejected_inputs'] == {'setpoint_step_refused': 3}
    # lqr survives a 0.543 m step on this vehicle and fin (measured: 0.18 s of CPU).
    lqr = make_law('lqr', model)
    sup.select(lqr)
    assert sup.setpoint_verdict(0.543) == (False, None)
    assert sup.on_setpoint_parameter(0.543).events == () and sup.depth_reference == 0.0
    sup.pending_setpoint.future.result(WAIT)
    assert sup.on_tick(T0 + 3).events == () and sup.depth_reference == 0.543
    sup.on_state((0.0, 0.0, 0.0, 0.0), T0 + PERIOD_NS, T0 + PERIOD_NS)
    assert sup.on_tick(T0 + PERIOD_NS + 1).events == () and sup.depth_reference == 0.543
    assert sup.take_parameter_revert() is None and sup.pending_setpoint is None
    assert type(lqr).known_step_refusal(model, 0.543) == (True, None)    # cached here
    assert sup.counts['setpoint_verdicts_deferred'] == 3
    worker = sup.refusal_worker
    assert worker.process and worker._child.poll() is None and worker.thread_calls == 0
    sup.refusal_worker.close()
