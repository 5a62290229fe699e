"""auv_controller: publishes `stern_plane_cmd` from `state_estimate` (remap it to ground_truth
for state feedback) and `depth_setpoint`, with the law chosen by the `controller` parameter.

With `trigger: input` (the default, and always with use_sim_time) each new estimate is answered
at once, so commands come at the estimate rate; with `trigger: timer` a timer at
`control_rate` computes from the latest estimate. Either way the command's stamp is the stamp
of the estimate it was computed from, and the law goes neutral when the estimate is older
than `stale_periods` control periods (a neutral command is stamped with the current time).

Safety: a law that cancels the zero dynamics is refused on a non-minimum-phase vehicle (unless
`allow_unstable_zero_dynamics`), and a law that leaves the envelope (|pitch| above
`envelope.max_pitch`, or cos(pitch) too small for a law that divides by it) is replaced by
`fallback_controller` until the user selects a law again. `/diagnostics` says which law runs
and why. With `reference.type` other than `setpoint` the node generates the depth reference
itself (thesis 4.7) and publishes it on `depth_setpoint`.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState

from auv_controller_node.laws import LAWS, ControlLaw, LawConfigError, make_law
from auv_controller_node.laws.neutral import NeutralLaw
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamSpec
from auv_model.profiles import ProfileError, load_profile
from auv_controller_node.supervisor import Envelope, guard_refusal
from auv_model.reference import REFERENCE_TYPES, Reference, ReferenceSpec
from auv_tools.messages import (OUTPUT_EVENTS, SUITE_QOS, WORLD_FRAME, diagnostic_array,
                                input_events, ns_to_stamp, odometry_to_state, stamp_to_ns,
                                stern_plane_message)
from auv_tools.ros_main import run_node
from auv_tools.ros_params import (ConfigurationError, ParameterSet, short_names,
                                  validate_selection)

_LOG_THROTTLE = 2.0
_DEPTH_LIMIT = 10_000.0   # m; a setpoint outside +-this is rejected as implausible

_ENVELOPE = Envelope()        # the envelope's defaults are the parameters' defaults
CONTROLLER_NODE_PARAMETERS = (
    ParamSpec('controller', 'string', 'lqr', f'control law: one of {sorted(LAWS)}'),
    ParamSpec('vehicle_profile', 'string', 'remus_thesis',
              'nominal vehicle model the gains are designed on (name or YAML path)',
              read_only=True),
    ParamSpec('trigger', 'string', 'input',
              'input: answer each new state estimate at once (lowest latency; always so with '
              'use_sim_time); timer: compute from the latest estimate at control_rate',
              read_only=True),
    ParamSpec('control_rate', 'double', 100.0,
              'command rate (Hz) with trigger timer; the period staleness is counted in',
              minimum=1.0, maximum=2000.0, read_only=True),
    ParamSpec('stale_periods', 'integer', 5,
              'go neutral when the state estimate is older than this many control periods',
              minimum=1, maximum=100000),
    ParamSpec('depth_setpoint', 'double', 0.0,
              'commanded depth (m, positive down) until a depth_setpoint message arrives',
              minimum=-_DEPTH_LIMIT, maximum=_DEPTH_LIMIT),
    ParamSpec('allow_unstable_zero_dynamics', 'bool', False,
              'engage a law that cancels the zero dynamics even when they are unstable (for '
              'study: the pitch diverges)'),
    ParamSpec('fallback_controller', 'string', 'lqr',
              'law that takes over when the running law leaves the envelope'),
    ParamSpec('diagnostics_period', 'double', 1.0,
              'period (s, node clock) of the /diagnostics status', minimum=0.01,
              maximum=3600.0, read_only=True),
)
ENVELOPE_PARAMETERS = (
    ParamSpec('max_pitch', 'double', _ENVELOPE.max_pitch,
              'switch to the fallback law when |pitch| exceeds this (rad; 60 deg)',
              minimum=0.01, maximum=math.pi),
    ParamSpec('min_cos_pitch', 'double', _ENVELOPE.min_cos_pitch,
              'switch to the fallback when |cos(pitch)| drops below this under a law that '
              'divides by cos(pitch)', minimum=0.0, maximum=1.0),
)
_DEFAULT_SPEC = ReferenceSpec()
REFERENCE_PARAMETERS = (
    ParamSpec('type', 'string', _DEFAULT_SPEC.kind,
              f'depth reference: one of {list(REFERENCE_TYPES)}; setpoint = the '
              'depth_setpoint topic, the others are generated here and published on it'),
    ParamSpec('depth', 'double', _DEFAULT_SPEC.depth,
              'constant depth; start depth of step and ramp; mean of the sine (m)',
              minimum=-_DEPTH_LIMIT, maximum=_DEPTH_LIMIT),
    ParamSpec('target_depth', 'double', _DEFAULT_SPEC.target_depth,
              'final depth of step and ramp (m)', minimum=-_DEPTH_LIMIT, maximum=_DEPTH_LIMIT),
    ParamSpec('start_time', 'double', _DEFAULT_SPEC.start_time,
              'time of the step, start of the ramp and of the waypoints (s since the first '
              'state estimate)', minimum=0.0, maximum=1e9),
    ParamSpec('rate', 'double', _DEFAULT_SPEC.rate, 'ramp rate (m/s)', minimum=1e-6,
              maximum=100.0),
    ParamSpec('amplitude', 'double', _DEFAULT_SPEC.amplitude, 'sine amplitude (m)',
              minimum=0.0, maximum=_DEPTH_LIMIT),
    ParamSpec('period', 'double', _DEFAULT_SPEC.period, 'sine period (s)', minimum=1e-3,
              maximum=1e9),
    ParamSpec('waypoints', 'double_array', [0.0],
              'waypoint depths (m), visited in order'),
    ParamSpec('dwell', 'double', _DEFAULT_SPEC.dwell, 'hold at each waypoint (s)',
              minimum=0.0, maximum=1e9),
    ParamSpec('max_rate', 'double', _DEFAULT_SPEC.max_rate,
              'rate limit of the waypoint transitions (m/s)', minimum=1e-6, maximum=100.0),
)


class ControllerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('auv_controller', **kwargs)
        self.parameters = ParameterSet(self)
        self.parameters.declare(CONTROLLER_NODE_PARAMETERS)
        self.parameters.declare(ENVELOPE_PARAMETERS, prefix='envelope.')
        self.parameters.declare(REFERENCE_PARAMETERS, prefix='reference.')
        for name, cls in LAWS.items():
            self.parameters.declare(cls.parameters, prefix=f'{name}.')
        p = self.parameters.value
        self.allow_unstable = p('allow_unstable_zero_dynamics')
        try:
            self.profile = load_profile(p('vehicle_profile'))
            self.model = DivingPlaneModel.from_profile(self.profile)
            for name in LAWS:                 # every law's parameters must be usable
                self._build(name, {})
            self.law = self._build(p('controller'), {}, engage=True)
            self.fallback = self._build(p('fallback_controller'), {}, engage=True)
            self.envelope = Envelope(**self.parameters.values('envelope.'))
            self.reference_spec = self._reference_spec({})
        except (ProfileError, LawConfigError, ValueError) as exc:
            raise ConfigurationError(str(exc)) from exc
        self.selected = self.law              # what the user chose; self.law is what runs
        self.fallback_reason: str | None = None
        self.fallback_stamp_ns: int | None = None     # the estimate that left the envelope
        self.reference_origin_ns: int | None = None
        self.neutral = NeutralLaw(self.model, {})
        self.period_ns = round(1e9 / p('control_rate'))
        self.stale_ns = p('stale_periods') * self.period_ns
        trigger = p('trigger')
        if trigger not in ('input', 'timer'):
            raise ConfigurationError(f'trigger {trigger!r}: valid are input, timer')
        self.event_driven = bool(self.get_parameter('use_sim_time').value) \
            or trigger == 'input'
        self.depth_reference = p('depth_setpoint')
        self.state: np.ndarray | None = None
        self.state_stamp_ns: int | None = None
        self.last_command: JointState | None = None
        self.stale = False
        self.rejected: Counter[str] = Counter()
        self._candidate: tuple | None = None

        self.command_pub = self.create_publisher(JointState, 'stern_plane_cmd', SUITE_QOS,
                                                 event_callbacks=OUTPUT_EVENTS)
        self.reference_pub = self.create_publisher(PointStamped, 'depth_setpoint', SUITE_QOS,
                                                   event_callbacks=OUTPUT_EVENTS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                     event_callbacks=OUTPUT_EVENTS)
        self.create_timer(p('diagnostics_period'), self.publish_diagnostics)
        self.create_subscription(Odometry, 'state_estimate', self._on_state, SUITE_QOS,
                                 event_callbacks=input_events(self, 'state_estimate'))
        self.create_subscription(PointStamped, 'depth_setpoint', self._on_setpoint, SUITE_QOS,
                                 event_callbacks=input_events(self, 'depth_setpoint'))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        # trigger timer: the control tick. trigger input: the same timer (on the sim clock in
        # lockstep) only checks staleness; commands are sent on each new estimate.
        self.create_timer(self.period_ns * 1e-9, self._on_timer)
        clock = 'sim time' if self.get_parameter('use_sim_time').value else 'wall clock'
        self.get_logger().info(f'{self.law.describe()}; trigger '
                               f'{"input" if self.event_driven else "timer"}, '
                               f'{1e9 / self.period_ns:g} Hz periods on the {clock}')

    # --- configuration --------------------------------------------------------------------
    def _build(self, name: str, overrides: dict, engage: bool = False,
               allow_unstable: bool | None = None) -> ControlLaw:
        """The law `name` with its parameters (current values plus `overrides`); with
        `engage`, also refused where the minimum-phase guard forbids it."""
        if name not in LAWS:
            raise LawConfigError(f'unknown controller {name!r}; valid: {sorted(LAWS)}')
        allow = self.allow_unstable if allow_unstable is None else allow_unstable
        if engage and not allow:
            refusal = guard_refusal(LAWS[name], self.model, LAWS.values(), self.profile.name)
            if refusal:
                raise LawConfigError(refusal)
        values = self.parameters.values(f'{name}.')
        values.update(overrides)
        return make_law(name, self.model, values)

    def _reference_spec(self, overrides: dict) -> ReferenceSpec:
        values: dict[str, Any] = self.parameters.values('reference.')
        values.update(overrides)
        values['kind'] = values.pop('type')
        values['waypoints'] = tuple(values['waypoints'])
        return ReferenceSpec(**values)

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        proposed = {p.name: p.value for p in parameters}
        allow = proposed.get('allow_unstable_zero_dynamics', self.allow_unstable)
        name = proposed.get('controller', self.selected.name)

        def build(law_name: str, values: dict) -> ControlLaw:
            return self._build(law_name, values, engage=law_name == name, allow_unstable=allow)
        try:
            changed, law = validate_selection(proposed, 'controller', self.selected.name, LAWS,
                                              build)
            if not changed and proposed.keys() & {'controller', 'allow_unstable_zero_dynamics'}:
                law = build(name, {})         # re-selected: checked again, clears a fallback
            fallback_name = proposed.get('fallback_controller', self.fallback.name)
            fallback = self._build(fallback_name, short_names(proposed, fallback_name),
                                   engage=True, allow_unstable=allow)
            envelope = Envelope(**{**self.parameters.values('envelope.'),
                                   **short_names(proposed, 'envelope')})
            reference = self._reference_spec(short_names(proposed, 'reference'))
        except (LawConfigError, ValueError, TypeError) as exc:
            self._candidate = None
            return SetParametersResult(successful=False, reason=str(exc))
        self._candidate = (law, fallback, envelope, reference, allow)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters) -> None:
        if self._candidate is not None:
            law, self.fallback, self.envelope, self.reference_spec, self.allow_unstable = \
                self._candidate
            self._candidate = None
            if law is not None:               # a selection (again) clears a fallback latch
                self.selected = self.law = law
                self.fallback_reason = None
                self.get_logger().info(f'now running {self.law.describe()}')
                self.publish_diagnostics()
        for parameter in parameters:
            if parameter.name == 'stale_periods':
                self.stale_ns = parameter.value * self.period_ns
            elif parameter.name == 'depth_setpoint':
                self.depth_reference = parameter.value

    # --- inputs ---------------------------------------------------------------------------
    def _on_state(self, msg: Odometry) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        state = np.array(odometry_to_state(msg))
        if not np.all(np.isfinite(state)):
            self.rejected['state_not_finite'] += 1
            self._warn(f'rejected state_estimate {state.tolist()} (not finite)')
            return
        if self.state_stamp_ns is not None and stamp < self.state_stamp_ns:
            self.rejected['state_out_of_order'] += 1
            return
        if self.event_driven and stamp == self.state_stamp_ns:
            if self.last_command is not None:          # a lockstep republish: answer again
                self.command_pub.publish(self.last_command)
            return
        self.state, self.state_stamp_ns = state, stamp
        if self.event_driven:
            self._send(self.law, stamp)

    def _on_setpoint(self, msg: PointStamped) -> None:
        if self.reference_spec.kind != 'setpoint':
            return                            # we are the source (our own messages return)
        depth = msg.point.z
        if not math.isfinite(depth) or abs(depth) > _DEPTH_LIMIT:
            self.rejected['setpoint_invalid'] += 1
            self._warn(f'rejected depth_setpoint {depth!r}: must be finite, |z| <= '
                       f'{_DEPTH_LIMIT:g} m')
            return
        self.depth_reference = depth

    def _warn(self, text: str) -> None:
        self.get_logger().warn(f'{text}; rejected so far {dict(self.rejected)}',
                               throttle_duration_sec=_LOG_THROTTLE)

    # --- output ---------------------------------------------------------------------------
    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        fresh = self.state_stamp_ns is not None and now - self.state_stamp_ns <= self.stale_ns
        if not fresh:
            if self.state_stamp_ns is None and self.event_driven:
                return                      # no estimate yet: the loop has not started
            was_stale, self.stale = self.stale, True
            age = 'never received' if self.state_stamp_ns is None else \
                f'{(now - self.state_stamp_ns) * 1e-9:.3f} s old'
            self.get_logger().error(f'state input stale ({age}); commanding neutral',
                                    throttle_duration_sec=_LOG_THROTTLE)
            if not was_stale:
                self.publish_diagnostics()
            self._send(self.neutral, now)
        elif not self.event_driven:
            self._send(self.law, self.state_stamp_ns)

    def _reference(self, stamp_ns: int) -> Reference:
        if self.reference_spec.kind == 'setpoint':
            return Reference(self.depth_reference)
        if self.reference_origin_ns is None:
            self.reference_origin_ns = stamp_ns
        reference = self.reference_spec.at((stamp_ns - self.reference_origin_ns) * 1e-9)
        message = PointStamped()
        message.header.stamp = ns_to_stamp(stamp_ns)
        message.header.frame_id = WORLD_FRAME
        message.point.z = reference.depth
        self.reference_pub.publish(message)
        return reference

    def _send(self, law: ControlLaw, stamp_ns: int) -> None:
        if law is not self.neutral:
            if self.stale:
                self.stale = False
                self.get_logger().info(f'state input fresh again; resuming {law.name}')
                self.publish_diagnostics()
            law = self._check_envelope(law)
        try:
            value = 0.0 if law is self.neutral else \
                law.command(self.state, self._reference(stamp_ns))
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            value = math.nan
            self.get_logger().error(f'{law.name} failed: {exc}',
                                    throttle_duration_sec=_LOG_THROTTLE)
        if not math.isfinite(value):
            self.rejected['command_not_finite'] += 1
            self._warn(f'{law.name} produced a non-finite command; sending neutral')
            value = 0.0
        self.last_command = stern_plane_message(value, stamp_ns)
        self.command_pub.publish(self.last_command)

    def _check_envelope(self, law: ControlLaw) -> ControlLaw:
        """The law to use for this state: the running one, or the fallback (latched) when the
        running one has left the envelope."""
        if law is self.fallback or law.name == self.fallback.name:
            return law                        # nothing else to fall back to
        reason = self.envelope.violation(law, self.state)
        if reason is None:
            return law
        self.fallback_reason = reason
        self.fallback_stamp_ns = self.state_stamp_ns
        self.law = self.fallback
        self.get_logger().error(f'envelope: {reason}; switching to {self.fallback.name} '
                                f'(select a law again to leave the fallback)')
        self.publish_diagnostics()
        return self.law

    def publish_diagnostics(self) -> None:
        """One status: which law runs and why (OK, WARN on fallback, ERROR when stale)."""
        if self.stale:
            level, message = DiagnosticStatus.ERROR, 'state input stale: commanding neutral'
        elif self.fallback_reason is not None:
            level = DiagnosticStatus.WARN
            message = (f'running fallback {self.law.name} instead of {self.selected.name}: '
                       f'{self.fallback_reason}')
        else:
            level, message = DiagnosticStatus.OK, f'running {self.law.name}'
        self.diagnostics_pub.publish(diagnostic_array(
            'auv_controller', level, message,
            {'selected': self.selected.name, 'running': self.law.name,
             'vehicle_profile': self.profile.name, 'reference': self.reference_spec.kind,
             'rejected_inputs': dict(self.rejected)},
            self.get_clock().now().to_msg()))

    def report(self) -> None:
        self.get_logger().info(f'controller {self.law.name} stopped; rejected inputs '
                               f'{dict(self.rejected)}')


def main(args: list[str] | None = None) -> int:
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
