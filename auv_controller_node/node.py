"""auv_controller: publishes `stern_plane_cmd` from `state_estimate` (remap it to ground_truth
for state feedback) and `depth_setpoint`, with the law chosen by the `controller` parameter.

With `trigger: input` (the default, and always with use_sim_time) each new estimate is answered
at once, so commands come at the estimate rate; with `trigger: timer` a timer at
`control_rate` computes from the latest estimate. Either way the command's stamp is the stamp
of the estimate it was computed from, and the law goes neutral when the estimate is older
than `stale_periods` control periods (a neutral command is stamped with the current time).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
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
from auv_model.reference import Reference
from auv_tools.messages import SUITE_QOS, odometry_to_state, stamp_to_ns, stern_plane_message
from auv_tools.ros_main import run_node
from auv_tools.ros_params import ConfigurationError, ParameterSet, validate_selection

_LOG_THROTTLE = 2.0
_DEPTH_LIMIT = 10_000.0   # m; a setpoint outside +-this is rejected as implausible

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
)


class ControllerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('auv_controller', **kwargs)
        self.parameters = ParameterSet(self)
        self.parameters.declare(CONTROLLER_NODE_PARAMETERS)
        for name, cls in LAWS.items():
            self.parameters.declare(cls.parameters, prefix=f'{name}.')
        p = self.parameters.value
        try:
            self.model = DivingPlaneModel.from_profile(load_profile(p('vehicle_profile')))
            for name in LAWS:                 # every law's parameters must be usable
                self._build(name, {})
            self.law = self._build(p('controller'), {})
        except (ProfileError, LawConfigError) as exc:
            raise ConfigurationError(str(exc)) from exc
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
        self._candidate: ControlLaw | None = None

        self.command_pub = self.create_publisher(JointState, 'stern_plane_cmd', SUITE_QOS)
        self.create_subscription(Odometry, 'state_estimate', self._on_state, SUITE_QOS)
        self.create_subscription(PointStamped, 'depth_setpoint', self._on_setpoint, SUITE_QOS)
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
    def _build(self, name: str, overrides: dict) -> ControlLaw:
        if name not in LAWS:
            raise LawConfigError(f'unknown controller {name!r}; valid: {sorted(LAWS)}')
        values = self.parameters.values(f'{name}.')
        values.update(overrides)
        return make_law(name, self.model, values)

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        proposed = {p.name: p.value for p in parameters}
        try:
            changed, law = validate_selection(proposed, 'controller', self.law.name, LAWS,
                                              self._build)
        except LawConfigError as exc:
            self._candidate = None
            return SetParametersResult(successful=False, reason=str(exc))
        self._candidate = law if changed else None
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters) -> None:
        if self._candidate is not None:
            self.law, self._candidate = self._candidate, None
            self.get_logger().info(f'now running {self.law.describe()}')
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
            self.stale = True
            age = 'never received' if self.state_stamp_ns is None else \
                f'{(now - self.state_stamp_ns) * 1e-9:.3f} s old'
            self.get_logger().error(f'state input stale ({age}); commanding neutral',
                                    throttle_duration_sec=_LOG_THROTTLE)
            self._send(self.neutral, now)
        elif not self.event_driven:
            self._send(self.law, self.state_stamp_ns)

    def _send(self, law: ControlLaw, stamp_ns: int) -> None:
        if law is not self.neutral and self.stale:
            self.stale = False
            self.get_logger().info(f'state input fresh again; resuming {law.name}')
        try:
            value = 0.0 if law is self.neutral else \
                law.command(self.state, Reference(self.depth_reference))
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

    def report(self) -> None:
        self.get_logger().info(f'controller {self.law.name} stopped; rejected inputs '
                               f'{dict(self.rejected)}')


def main(args: list[str] | None = None) -> int:
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
