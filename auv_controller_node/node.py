"""auv_controller: publishes `stern_plane_cmd` from `state_estimate` (remap it to ground_truth
for state feedback) and `depth_setpoint`, with the law chosen by the `controller` parameter.

With `trigger: input` (the default, and always with use_sim_time) each new estimate is answered
at once, so commands come at the estimate rate (in real time every estimate re-arms the
staleness timer, which then fires only after a control period without one); with `trigger:
timer` a timer at `control_rate` computes from the latest estimate. Either way the command's
stamp is the stamp of the estimate it was computed from, and the law goes neutral when the
estimate is older than `stale_periods` control periods (a neutral command is stamped with the
current time in lockstep, with the newest estimate's stamp in real time, so the sim, which
refuses commands older than the newest it applied, accepts the law's commands that follow),
and resumes it after `fresh_samples` consecutive fresh estimates.

Input: an estimate that is not plausible for the vehicle profile (auv_model.plausibility), or
stamped further in the future than the tolerance, is rejected and counted; one more than 1 s
older than the newest starts a new timeline (its source restarted). With use_sim_time the
estimates come reliable and in full (lockstep); in real time best effort, keep-last
REALTIME_INPUT_DEPTH (`input_qos`), and an estimate older than the staleness window on arrival
(stale_periods control periods, but not beyond 1 s: those are 'stamp_too_old') is dropped and
counted ('stale_on_arrival'), so that a backlog after a stall is not answered. Setpoints and
the depth parameters must lie within the profile's `max_depth`.
Output: every command is finite, within the plausible command bound and within the angle
limit of the `actuator` the laws design for (`ideal`, the default for now: the thesis's fin,
no limit; `profile`: the vehicle profile's actuator section, as the sim's `actuator`).

Safety: a law that cancels the zero dynamics is refused on a non-minimum-phase vehicle (unless
`allow_unstable_zero_dynamics`), and a law that leaves the envelope (|pitch| above
`envelope.max_pitch`, or cos(pitch) too small for a law that divides by it) is replaced by
`fallback_controller` until the user selects a law again; with a bounded fin, below
`envelope.min_recoverable_margin` of the open-loop unstable mode's recoverable margin the
recovering fin commands until the margin is above `envelope.release_recoverable_margin`, and a
depth setpoint step the running law refuses (its `step_refusal`; in real time computed off the
control path, in the supervisor's child process) is not taken. `/diagnostics`
says which law runs and why (and the recoverable margin, its minimum since start: `inf` with
the ideal actuator), every `diagnostics_period` s and at once on a change, but at most one
immediate status per `diagnostics_period` (the next periodic one carries later changes). With
`reference.type` other than `setpoint` the node generates the depth reference itself (thesis
4.7) and publishes it on `depth_setpoint`.

These decisions are `ControllerSupervisor`'s (supervisor.py, ROS-free, time injected); this
node translates messages and parameters for it, runs its timers, and logs and publishes what
it decides.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import JointState

from auv_controller_node.laws import LAWS, ControlLaw, LawConfigError
from auv_controller_node.parameters import PARAMETER_GROUPS
from auv_controller_node.setup import build_law, controller_from_parameters, reference_spec
from auv_controller_node.supervisor import (Decision, Envelope, Event, EventKind, Level,
                                            RateLimit, Status, depth_refusal)
from auv_model.reference import ReferenceSpec
from auv_ros.log_throttle import KeyedThrottle
from auv_ros.messages import (OUTPUT_EVENTS, STATUS_WHAT, SUITE_QOS, depth_message,
                              diagnostic_array, fill_depth, fill_stern_plane, input_events,
                              input_qos, odometry_covariance, odometry_to_state,
                              stale_on_arrival, stamp_to_ns, status_name,
                              stern_plane_template)
from auv_ros.ros_main import run_node
from auv_ros.ros_params import (ConfigurationError, ParameterSet, apply_process_parameters,
                                short_names, validate_proposed, validate_selection)

_LOG_THROTTLE = 2.0
_LEVELS = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
           Level.ERROR: DiagnosticStatus.ERROR}
_REJECTIONS = (EventKind.STATE_REJECTED, EventKind.SETPOINT_REJECTED,
               EventKind.COMMAND_NOT_FINITE, EventKind.COMMAND_CLAMPED)
_WARNINGS = frozenset({*_REJECTIONS, EventKind.TIME_JUMPED_BACK, EventKind.ACTUATOR_CLAMPED,
                       EventKind.RECOVERING, EventKind.RECOVERED})
_THROTTLED = frozenset({*_REJECTIONS, EventKind.TIME_JUMPED_BACK, EventKind.LAW_FAILED,
                        EventKind.ACTUATOR_CLAMPED})


class ControllerNode(Node):
    """The ROS shell of `ControllerSupervisor`: messages, parameters, timers, logs."""

    def __init__(self, **kwargs) -> None:
        super().__init__('auv_controller', **kwargs)
        self.parameters = ParameterSet(self)
        self.parameters.declare_groups(PARAMETER_GROUPS)
        apply_process_parameters(self, self.parameters)
        p = self.parameters.value
        self.allow_unstable = p('allow_unstable_zero_dynamics')
        self.callback_errors: Counter[str] = Counter()   # counted by run_node
        self.rejected_requests: Counter[str] = Counter()  # refused by run_node
        lockstep = bool(self.get_parameter('use_sim_time').value)
        self.lockstep = lockstep
        try:
            # The model with the chosen actuator, every law checked, the law, the fallback,
            # the envelope, the reference and the supervisor (auv_controller_node.setup).
            setup = controller_from_parameters(self.parameters.values(''), lockstep=lockstep,
                                               check_all=True)
        except ValueError as exc:             # LawConfigError, ProfileError
            raise ConfigurationError(str(exc)) from exc
        self.profile, self.plausible, self.model = setup.profile, setup.plausible, setup.model
        period_ns, event_driven = setup.period_ns, setup.event_driven
        self.supervisor = setup.supervisor
        law = self.supervisor.law
        self.last_command: JointState | None = None
        self.last_reference: PointStamped | None = None   # the last generated reference
        self._candidate: tuple | None = None
        # At most one status on a change per diagnostics period (the periodic one goes out
        # anyway and carries later changes).
        self._immediate_statuses = RateLimit(round(p('diagnostics_period') * 1e9))
        self._log_throttle = KeyedThrottle(_LOG_THROTTLE)    # per kind and reason (_log)

        self.command_pub = self.create_publisher(JointState, 'stern_plane_cmd', SUITE_QOS,
                                                 event_callbacks=OUTPUT_EVENTS)
        self.reference_pub = self.create_publisher(PointStamped, 'depth_setpoint', SUITE_QOS,
                                                   event_callbacks=OUTPUT_EVENTS)
        # One message per publisher, refilled for each command / reference (auv_ros.messages).
        self._command_msg, self._reference_msg = stern_plane_template(), depth_message()
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                     event_callbacks=OUTPUT_EVENTS)
        self.create_timer(p('diagnostics_period'), self.publish_diagnostics)
        state_qos = input_qos(lockstep)
        self.create_subscription(Odometry, 'state_estimate', self._on_state, state_qos,
                                 event_callbacks=input_events(self, 'state_estimate',
                                                              state_qos))
        self.create_subscription(PointStamped, 'depth_setpoint', self._on_setpoint, SUITE_QOS,
                                 event_callbacks=input_events(self, 'depth_setpoint'))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        # trigger timer: the control tick. trigger input: the same timer (on the sim clock in
        # lockstep) only checks staleness; commands are sent on each new estimate. In real
        # time every estimate re-arms it, so it wakes the executor only after a period without
        # one (issue 9: no timer wake-up competing with the estimates on the control path).
        self._tick_timer = self.create_timer(period_ns * 1e-9, self._on_timer)
        self._rearm_tick = event_driven and not lockstep
        clock = 'sim time' if self.get_parameter('use_sim_time').value else 'wall clock'
        self.get_logger().info(f'{law.describe()}; actuator {p("actuator")}; trigger '
                               f'{"input" if event_driven else "timer"}, '
                               f'{1e9 / period_ns:g} Hz periods on the {clock}')

    # --- configuration --------------------------------------------------------------------
    def _build(self, name: str, overrides: dict, engage: bool = False,
               allow_unstable: bool | None = None) -> ControlLaw:
        """The law `name` with its parameters (current values plus `overrides`); with
        `engage`, also refused where the minimum-phase guard forbids it."""
        allow = self.allow_unstable if allow_unstable is None else allow_unstable
        values = self.parameters.values(f'{name}.')
        values.update(overrides)
        return build_law(name, self.model, values, profile_name=self.profile.name,
                         engage=engage, allow_unstable=allow)

    def _reference_spec(self, overrides: dict) -> ReferenceSpec:
        values: dict[str, Any] = self.parameters.values('reference.')
        values.update(overrides)
        return reference_spec(values, self.model, self.plausible, self.profile.name)

    def _check_depth(self, name: str, depth: float) -> None:
        """ValueError with the reason when the depth parameter is beyond the rated depth."""
        refusal = depth_refusal(name, depth, self.plausible, self.profile.name)
        if refusal:
            raise ValueError(refusal)

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        proposed = {p.name: p.value for p in parameters}
        allow = proposed.get('allow_unstable_zero_dynamics', self.allow_unstable)
        name = proposed.get('controller', self.supervisor.selected.name)

        def build(law_name: str, values: dict) -> ControlLaw:
            return self._build(law_name, values, engage=law_name == name, allow_unstable=allow)
        try:
            validate_proposed(self.parameters.specs, parameters)
            changed, law = validate_selection(proposed, 'controller',
                                              self.supervisor.selected.name, LAWS, build)
            if not changed and proposed.keys() & {'controller', 'allow_unstable_zero_dynamics'}:
                law = build(name, {})         # re-selected: checked again, clears a fallback
            fallback_name = proposed.get('fallback_controller', self.supervisor.fallback.name)
            fallback = self._build(fallback_name, short_names(proposed, fallback_name),
                                   engage=True, allow_unstable=allow)
            envelope = Envelope(**{**self.parameters.values('envelope.'),
                                   **short_names(proposed, 'envelope')})
            reference = self._reference_spec(short_names(proposed, 'reference'))
            if 'depth_setpoint' in proposed:
                self._check_depth('depth_setpoint', proposed['depth_setpoint'])
                # By the law that will run; in real time without waiting for a simulation
                # (not known yet: accepted, and taken or set back once known).
                _, refusal = self.supervisor.setpoint_verdict(proposed['depth_setpoint'], law)
                if refusal:
                    raise ValueError(f'depth_setpoint = {proposed["depth_setpoint"]:g} m: '
                                     f'{refusal}')
        except (LawConfigError, ValueError, TypeError) as exc:
            self._candidate = None
            return SetParametersResult(successful=False, reason=str(exc))
        self._candidate = (law, fallback, envelope, reference, allow)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters) -> None:
        if self._candidate is not None:
            law, fallback, envelope, reference, self.allow_unstable = self._candidate
            self._candidate = None
            self.supervisor.configure(fallback, envelope, reference,
                                      self.get_clock().now().nanoseconds)
            if law is not None:               # a selection (again) clears a fallback latch
                self._carry_out(self.supervisor.select(law))
        for parameter in parameters:
            if parameter.name == 'stale_periods':
                self.supervisor.set_stale_periods(parameter.value)
            elif parameter.name == 'fresh_samples':
                self.supervisor.set_fresh_samples(parameter.value)
            elif parameter.name == 'depth_setpoint':
                self._carry_out(self.supervisor.on_setpoint_parameter(parameter.value))

    # --- inputs and the control tick ------------------------------------------------------
    def _on_state(self, msg: Odometry) -> None:
        stamp, now = stamp_to_ns(msg.header.stamp), self.get_clock().now().nanoseconds
        if not self.lockstep and stale_on_arrival(stamp, now, self.supervisor.stale_ns):
            self.supervisor.rejected['stale_on_arrival'] += 1    # the tick goes neutral
            return
        self._carry_out(self.supervisor.on_state(odometry_to_state(msg), stamp, now,
                                                 odometry_covariance(msg)))
        if self._rearm_tick:
            if self.supervisor.pending_setpoint is not None:
                self._on_timer()              # a step verdict the worker may have computed
            self._tick_timer.reset()

    def _on_setpoint(self, msg: PointStamped) -> None:
        # A step the law must fly to judge: in real time judged by the supervisor's worker.
        self._carry_out(self.supervisor.on_setpoint(msg.point.z, stamp_to_ns(msg.header.stamp),
                                                    self.get_clock().now().nanoseconds))

    def _on_timer(self) -> None:
        self._carry_out(self.supervisor.on_tick(self.get_clock().now().nanoseconds))
        revert = self.supervisor.take_parameter_revert()
        if revert is not None:                # a deferred depth_setpoint refused: set back
            self.set_parameters([Parameter('depth_setpoint', Parameter.Type.DOUBLE,
                                           float(revert))])

    # --- output ---------------------------------------------------------------------------
    def _carry_out(self, decision: Decision) -> None:
        """Log, publish and send what the supervisor decided, in the order it gives; the
        newest change of status goes out at once unless one already did this diagnostics
        period (the periodic status carries it then)."""
        for event in decision.events:
            self._log(event)
        changes = [event.status for event in decision.events if event.status is not None]
        if changes:
            now = self.get_clock().now()
            if self._immediate_statuses.allow(now.nanoseconds):
                self._publish_status(changes[-1], now)
        if decision.reference is not None:
            self.last_reference = fill_depth(self._reference_msg, decision.reference.depth,
                                             decision.reference.stamp_ns)
            self.reference_pub.publish(self.last_reference)
        for event in decision.command_events:
            self._log(event)
        if decision.command is not None:
            self.last_command = fill_stern_plane(self._command_msg, decision.command.value,
                                                 decision.command.stamp_ns)
            self.command_pub.publish(self.last_command)
        elif decision.republish:              # a lockstep republish: answer again
            # the generated reference too: a recorder whose match of depth_setpoint came after
            # the first one (a matched count proves one end only) gets the held t = 0 one
            if self.last_reference is not None:
                self.reference_pub.publish(self.last_reference)
            self.command_pub.publish(self.last_command)

    def _log(self, event: Event) -> None:
        """One line per event (none when the supervisor held it back); the rejections, a
        time jump, a command clamped to the actuator and a failed law at most once per
        _LOG_THROTTLE s per event kind and rejection reason (one never hides another)."""
        logger = self.get_logger()
        kind, text = event.kind, event.text
        if text is None:
            pass                              # stale, fresh, recovery: rate-limited upstream
        elif kind in _THROTTLED and not self._log_throttle.due((kind, event.key)):
            pass
        elif kind in _WARNINGS:
            logger.warn(text)
        elif kind is EventKind.LAW_FAILED:
            logger.error(text)
        elif kind in (EventKind.FALLBACK, EventKind.STALE):
            logger.error(text)
        else:                                 # fresh again, selected
            logger.info(text)

    def publish_diagnostics(self) -> None:
        """One status: which law runs and why (OK, WARN on fallback, ERROR when stale)."""
        self._publish_status(self.supervisor.status(), self.get_clock().now())

    def _publish_status(self, status: Status, now: Time) -> None:
        values = {**status.values, 'rejected_requests': dict(self.rejected_requests),
                  'callback_errors': dict(self.callback_errors)}
        self.diagnostics_pub.publish(diagnostic_array(
            status_name(self.get_fully_qualified_name(), STATUS_WHAT['auv_controller']),
            _LEVELS[status.level], status.message, values, now.to_msg(), self.profile.name))

    def report(self) -> None:
        supervisor = self.supervisor
        self.get_logger().info(f'controller {supervisor.law.name} stopped; rejected inputs '
                               f'{dict(supervisor.rejected)}; {dict(supervisor.counts)}; '
                               f'rejected requests {dict(self.rejected_requests)}; '
                               f'callback errors {dict(self.callback_errors)}')


def main(args: list[str] | None = None) -> int:
    return run_node(ControllerNode, args, 'auv_controller')


if __name__ == '__main__':
    raise SystemExit(main())
