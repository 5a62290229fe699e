"""auv_observer: publishes `state_estimate` (nav_msgs/Odometry, the layout of ground_truth,
with the observer's error covariance when it has one: auv_ros.messages.fill_odometry_covariance)
from `depth`, `imu` and the stern-plane angle, with the observer chosen by the `observer`
parameter. The angle is `fin_input` (read-only): `applied` (default) subscribes `stern_plane`,
the fin's position sensor, stamped t_k with the angle held over [t_(k-1), t_k); `command`
subscribes `stern_plane_cmd` (a vehicle with no fin position sensor).

With `trigger: input` (the default) every sample is estimated and published as soon as it is
complete (its depth, its imu if the observer uses it and, with `applied`, its angle), so the
estimate rate is the sensor rate; with `command` and use_sim_time (lockstep) a sample also
waits for the command that answered the previous one. Either makes lockstep deterministic.
With `trigger: timer` a wall-clock timer at `publish_rate` publishes the newest estimate. The
estimate's stamp is always the stamp of the newest measurement it incorporates.

Every input is checked by EstimatorRunner (stamp ahead of this node's clock, plausibility
against the vehicle profile, orientation a pure pitch); a rejected one is counted and logged
(one warning per kind every 2 s) and reported on /diagnostics (1 Hz, steady clock). In real
time the inputs are best effort keep-last REALTIME_INPUT_DEPTH (auv_ros.messages.input_qos,
deep enough that another participant's messages do not displace the sim's samples), and a
sample older than REALTIME_MAX_INPUT_AGE on arrival is dropped and counted
('stale_on_arrival'): after a stall the node does not replay a backlog, and the gap rule
re-initialises the observer from the newest sample. `observer: none`
is refused at run time while a node subscribes to state_estimate.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from auv_observer_node.observers import (NO_OBSERVER, OBSERVERS, ObserverConfigError,
                                         StateObserver)
from auv_observer_node.parameters import PARAMETER_GROUPS
from auv_observer_node.runner import (APPLIED, NOTICES, InputOutcome, initial_estimate,
                                      observer_none_refusal)
from auv_observer_node.setup import build_observer, observer_from_parameters
from auv_ros.log_throttle import KeyedThrottle
from auv_ros.messages import (OUTPUT_EVENTS, REALTIME_MAX_INPUT_AGE, STATUS_WHAT, SUITE_QOS,
                              diagnostic_array, fill_odometry, fill_odometry_covariance,
                              input_events, input_qos, odometry_message, quaternion_to_pitch,
                              stale_on_arrival, stamp_to_ns, status_name)
from auv_ros.ros_main import run_node
from auv_ros.ros_params import (ConfigurationError, ParameterSet, apply_process_parameters,
                                validate_proposed, validate_selection)

_LOG_THROTTLE = 2.0
_LOGGED_VALUE = 200            # characters of a rejected input's value in its warning


class ObserverNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('auv_observer', **kwargs)
        self.parameters = ParameterSet(self)
        self.parameters.declare_groups(PARAMETER_GROUPS)
        apply_process_parameters(self, self.parameters)
        self.lockstep = bool(self.get_parameter('use_sim_time').value)
        try:
            # The model, every observer checked, the selected one, its runner (fin_input is
            # read-only: auv_observer_node.setup says why).
            setup = observer_from_parameters(self.parameters.values(''),
                                             lockstep=self.lockstep, check_all=True)
        except ValueError as exc:        # ObserverConfigError, ProfileError
            raise ConfigurationError(str(exc)) from exc
        self.model = setup.model
        self.profile_name = setup.profile.name   # the hardware_id of its /diagnostics status
        self.callback_errors: Counter[str] = Counter()   # run_node counts callback exceptions
        self.rejected_requests: Counter[str] = Counter()  # and the requests it refuses
        self._log_throttle = KeyedThrottle(_LOG_THROTTLE)   # one warning per counter key
        self.period = setup.period
        self.event_driven = setup.event_driven
        self.observer_name = setup.observer_name
        observer = setup.observer
        self.fin_input = setup.fin_input
        self.runner = setup.runner
        self.rejected = self.runner.counters
        self.max_input_age_ns = round(REALTIME_MAX_INPUT_AGE * 1e9)
        self._candidate: tuple[str, StateObserver | None] | None = None
        self.estimate_pub = self.create_publisher(Odometry, 'state_estimate', SUITE_QOS,
                                                  event_callbacks=OUTPUT_EVENTS)
        self._estimate_msg = odometry_message()   # refilled per estimate (auv_ros.messages)
        qos = input_qos(self.lockstep)
        fin = ('stern_plane', self._on_fin) if self.fin_input == APPLIED \
            else ('stern_plane_cmd', self._on_command)
        for message_type, topic, callback in ((PointStamped, 'depth', self._on_depth),
                                              (Imu, 'imu', self._on_imu),
                                              (JointState, *fin)):
            self.create_subscription(message_type, topic, callback, qos,
                                     event_callbacks=input_events(self, topic, qos))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        if not self.event_driven:
            self.create_timer(self.period, self._on_timer)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                     event_callbacks=OUTPUT_EVENTS)
        # Steady clock: 1 Hz of wall time whatever the sim clock does (stopped, or faster).
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._log_observer(observer)

    # --- configuration --------------------------------------------------------------------
    def _build(self, name: str, overrides: dict) -> StateObserver | None:
        """The observer `name` with its parameters (current values plus `overrides`)."""
        values = self.parameters.values(f'{name}.')
        values.update(overrides)
        return build_observer(name, self.model, self.period, values)

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        proposed = {p.name: p.value for p in parameters}
        if proposed.get('observer', self.observer_name) == NO_OBSERVER != self.observer_name:
            reason = observer_none_refusal(self._estimate_subscribers())
            if reason is not None:
                self._candidate = None
                return SetParametersResult(successful=False, reason=reason)
        try:
            validate_proposed(self.parameters.specs, parameters)
            changed, observer = validate_selection(proposed, 'observer', self.observer_name,
                                                   OBSERVERS, self._build)
            if 'initial_estimate' in proposed:
                initial_estimate(False, list(proposed['initial_estimate']))
        except (ObserverConfigError, ConfigurationError, ValueError) as exc:
            self._candidate = None
            return SetParametersResult(successful=False, reason=str(exc))
        self._candidate = (proposed.get('observer', self.observer_name), observer) \
            if changed else None
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters) -> None:
        if self._candidate is not None:
            self.observer_name, observer = self._candidate
            self._candidate = None
            if observer is not None:
                self.runner.replace_observer(observer)
            self._log_observer(observer)
        names = {p.name for p in parameters}
        if names & {'initialize_from_measurement', 'initial_estimate'}:
            p = self.parameters.value
            self.runner.initial_estimate = initial_estimate(
                p('initialize_from_measurement'), p('initial_estimate'))

    def _estimate_subscribers(self) -> list[str]:
        """The nodes subscribed to state_estimate, from the graph."""
        return sorted({info.node_name if info.node_namespace == '/'
                       else f'{info.node_namespace}/{info.node_name}'
                       for info in self.get_subscriptions_info_by_topic(
                           self.estimate_pub.topic_name)})

    def _log_observer(self, observer: StateObserver | None) -> None:
        if observer is None:
            self.get_logger().info('observer none: no state_estimate is published')
        else:
            self.get_logger().info(f'observer {observer.describe()} at {1 / self.period:g} Hz, '
                                   f'fin input {self.fin_input}')

    # --- inputs (the handling itself is EstimatorRunner.on_depth/on_imu/on_fin/on_command) --
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _stale(self, stamp_ns: int, now_ns: int) -> bool:
        """Real time: a sample older than REALTIME_MAX_INPUT_AGE on arrival, dropped and
        counted (a backlog after a stall; auv_ros.messages.stale_on_arrival)."""
        if self.lockstep or not stale_on_arrival(stamp_ns, now_ns, self.max_input_age_ns):
            return False
        self.rejected['stale_on_arrival'] += 1
        return True

    def _on_depth(self, msg: PointStamped) -> None:
        stamp, now = stamp_to_ns(msg.header.stamp), self._now_ns()
        if self._stale(stamp, now):
            return
        outcome = self.runner.on_depth(stamp, msg.point.z, now, self.lockstep,
                                       self._estimating())
        self._handle(outcome, 'depth', stamp, msg.point.z)

    def _on_imu(self, msg: Imu) -> None:
        stamp, now = stamp_to_ns(msg.header.stamp), self._now_ns()
        if self._stale(stamp, now):
            return
        q = msg.orientation
        outcome = self.runner.on_imu(stamp, quaternion_to_pitch(q), msg.angular_velocity.y,
                                     now, self.lockstep, self._estimating(),
                                     orientation=(q.x, q.y, q.z, q.w))
        self._handle(outcome, 'imu', stamp, ((q.x, q.y, q.z, q.w), msg.angular_velocity.y))

    def _on_fin(self, msg: JointState) -> None:
        """stern_plane (fin_input applied): the angle held over the interval ending at its
        stamp."""
        stamp, now = stamp_to_ns(msg.header.stamp), self._now_ns()
        if self._stale(stamp, now):
            return
        outcome = self.runner.on_fin(stamp, msg.name, msg.position, now, self.lockstep,
                                     self._estimating())
        self._handle(outcome, 'stern_plane', stamp, (list(msg.name), list(msg.position)))

    def _on_command(self, msg: JointState) -> None:
        stamp, now = stamp_to_ns(msg.header.stamp), self._now_ns()
        if self._stale(stamp, now):
            return
        outcome = self.runner.on_command(stamp, msg.name, msg.position, now, self.lockstep,
                                         self._estimating())
        self._handle(outcome, 'stern_plane_cmd', stamp, (list(msg.name), list(msg.position)))

    def _handle(self, outcome: InputOutcome, topic: str, stamp_ns: int, value) -> None:
        """Log what the input caused (throttled per counter key), publish the estimates."""
        if outcome.rejected is not None and self._log_throttle.due(outcome.rejected):
            shown = repr(value)
            if len(shown) > _LOGGED_VALUE:
                shown = shown[:_LOGGED_VALUE] + f'... ({len(shown)} characters)'
            self.get_logger().warn(f'rejected {topic} input ({outcome.rejected}): {shown} '
                                   f'stamped {stamp_ns * 1e-9:.9g} s; rejected so far: '
                                   f'{self.runner.rejections()}')
        self._log_notices(outcome)
        self._publish(outcome.estimates)

    def _log_notices(self, outcome: InputOutcome) -> None:
        for key in outcome.notices:
            if self._log_throttle.due(key):
                self.get_logger().warn(f'{self.observer_name}: {NOTICES[key]} '
                                       f'({self.rejected[key]} so far)')

    # --- output ---------------------------------------------------------------------------
    def _estimating(self) -> bool:
        """Inputs are estimated as they arrive (trigger input, lockstep) by an observer."""
        return self.event_driven and self.observer_name != NO_OBSERVER

    def _publish(self, estimates: list[tuple[int, np.ndarray]]) -> None:
        if self.observer_name != NO_OBSERVER:
            msg = self._estimate_msg
            for stamp, estimate in estimates:
                fill_odometry_covariance(msg, self.runner.covariance_at(stamp))
                self.estimate_pub.publish(fill_odometry(msg, estimate, stamp))
            if estimates:                 # off the critical path: while the next sample comes
                self.runner.prepare_next()

    def _on_timer(self) -> None:
        if self.observer_name == NO_OBSERVER:
            return
        self._log_notices(self.runner.process_latest())
        latest = self.runner.latest()
        self._publish([] if latest is None else [latest])

    def _publish_diagnostics(self) -> None:
        """Once a second (steady clock): which observer runs, what it rejected, what happened
        to the estimate (re-initialisations, implausible estimates), callback exceptions."""
        if self.observer_name == NO_OBSERVER:
            level, message = DiagnosticStatus.OK, 'observer none: no estimate published'
        elif self.runner.last_stamp_ns is None:
            level, message = DiagnosticStatus.WARN, f'{self.observer_name}: no measurement yet'
        elif self.runner.latest() is None:
            level, message = DiagnosticStatus.WARN, (
                f'{self.observer_name}: last estimate implausible, re-initialising from the '
                'next measurement')
        elif self.runner.awaiting_fin():
            level, message = DiagnosticStatus.WARN, (
                f'{self.observer_name}: no stern_plane angle received, samples wait for it '
                '(fin_input applied; a vehicle without a fin sensor needs fin_input command)')
        else:
            level, message = DiagnosticStatus.OK, f'running {self.observer_name}'
        self.diagnostics_pub.publish(diagnostic_array(
            status_name(self.get_fully_qualified_name(), STATUS_WHAT['auv_observer']), level,
            message,
            {'observer': self.observer_name, 'fin_input': self.fin_input,
             'rejected_inputs': self.runner.rejections(),
             'estimate_events': self.runner.events(),
             'rejected_requests': dict(self.rejected_requests),
             'callback_errors': dict(self.callback_errors)},
            self.get_clock().now().to_msg(), self.profile_name))

    def report(self) -> None:
        self.get_logger().info(f'observer {self.observer_name} stopped; rejected inputs '
                               f'{self.runner.rejections()}, estimate events '
                               f'{self.runner.events()}, rejected requests '
                               f'{dict(self.rejected_requests)}, callback errors '
                               f'{dict(self.callback_errors)}')


def main(args: list[str] | None = None) -> int:
    return run_node(ObserverNode, args, 'auv_observer')


if __name__ == '__main__':
    raise SystemExit(main())
