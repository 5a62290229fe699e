"""auv_observer: publishes `state_estimate` (nav_msgs/Odometry, the layout of ground_truth)
from `depth`, `imu` and `stern_plane_cmd`, with the observer chosen by the `observer` parameter.

With `trigger: input` (the default) every sample is estimated and published as soon as it is
complete, so the estimate rate is the sensor rate; with use_sim_time (lockstep) a sample also
waits for the command that answered the previous one, which makes lockstep deterministic.
With `trigger: timer` a wall-clock timer at `publish_rate` publishes the newest estimate. The
estimate's stamp is always the stamp of the newest measurement it incorporates.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from auv_model.model import DivingPlaneModel
from auv_model.profiles import ProfileError, load_profile
from auv_observer_node.observers import (NO_OBSERVER, OBSERVERS, ObserverConfigError,
                                         StateObserver, make_observer)
from auv_observer_node.parameters import PARAMETER_GROUPS
from auv_observer_node.runner import EstimatorRunner, initial_estimate
from auv_ros.messages import (OUTPUT_EVENTS, SUITE_QOS, diagnostic_array, input_events,
                              quaternion_to_pitch, stamp_to_ns, state_to_odometry)
from auv_ros.ros_main import run_node
from auv_ros.ros_params import ConfigurationError, ParameterSet, validate_selection

_LOG_THROTTLE = 2.0


class ObserverNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('auv_observer', **kwargs)
        self.parameters = ParameterSet(self)
        self.parameters.declare_groups(PARAMETER_GROUPS)
        p = self.parameters.value
        try:
            self.model = DivingPlaneModel.from_profile(load_profile(p('vehicle_profile')))
        except ProfileError as exc:
            raise ConfigurationError(str(exc)) from exc
        self.period = 1.0 / p('publish_rate')
        self.lockstep = bool(self.get_parameter('use_sim_time').value)
        trigger = p('trigger')
        if trigger not in ('input', 'timer'):
            raise ConfigurationError(f'trigger {trigger!r}: valid are input, timer')
        self.event_driven = self.lockstep or trigger == 'input'
        self.observer_name = p('observer')
        try:
            for name in OBSERVERS:            # every observer's parameters must be usable
                self._build(name, {})
            observer = self._build(self.observer_name, {})
            start = initial_estimate(p('initialize_from_measurement'), p('initial_estimate'))
        except ObserverConfigError as exc:
            raise ConfigurationError(str(exc)) from exc
        self.runner = EstimatorRunner(observer, start)
        self.rejected = self.runner.counters
        self._candidate: tuple[str, StateObserver | None] | None = None
        self.estimate_pub = self.create_publisher(Odometry, 'state_estimate', SUITE_QOS,
                                                  event_callbacks=OUTPUT_EVENTS)
        self.create_subscription(PointStamped, 'depth', self._on_depth, SUITE_QOS,
                                 event_callbacks=input_events(self, 'depth'))
        self.create_subscription(Imu, 'imu', self._on_imu, SUITE_QOS,
                                 event_callbacks=input_events(self, 'imu'))
        self.create_subscription(JointState, 'stern_plane_cmd', self._on_command, SUITE_QOS,
                                 event_callbacks=input_events(self, 'stern_plane_cmd'))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        if not self.event_driven:
            self.create_timer(self.period, self._on_timer)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                     event_callbacks=OUTPUT_EVENTS)
        self.create_timer(1.0, self._publish_diagnostics)
        self._log_observer(observer)

    # --- configuration --------------------------------------------------------------------
    def _build(self, name: str, overrides: dict) -> StateObserver | None:
        """The observer `name` with its parameters (current values plus `overrides`)."""
        if name == NO_OBSERVER:
            return None
        values = self.parameters.values(f'{name}.')
        values.update(overrides)
        return make_observer(name, self.model, self.period, values)

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        proposed = {p.name: p.value for p in parameters}
        try:
            changed, observer = validate_selection(proposed, 'observer', self.observer_name,
                                                   OBSERVERS, self._build)
            if 'initial_estimate' in proposed:
                initial_estimate(False, list(proposed['initial_estimate']))
        except (ObserverConfigError, ConfigurationError) as exc:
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

    def _log_observer(self, observer: StateObserver | None) -> None:
        if observer is None:
            self.get_logger().info('observer none: no state_estimate is published')
        else:
            self.get_logger().info(f'observer {observer.describe()} at {1 / self.period:g} Hz')

    # --- inputs (the handling itself is EstimatorRunner.on_depth/on_imu/on_command) ---------
    def _on_depth(self, msg: PointStamped) -> None:
        outcome = self.runner.on_depth(stamp_to_ns(msg.header.stamp), msg.point.z,
                                       self.lockstep, self._estimating())
        if outcome.rejected is not None:
            self._warn_rejected('depth', msg.point.z)
        self._publish(outcome.estimates)

    def _on_imu(self, msg: Imu) -> None:
        pitch = quaternion_to_pitch(msg.orientation)
        outcome = self.runner.on_imu(stamp_to_ns(msg.header.stamp), pitch,
                                     msg.angular_velocity.y, self.lockstep, self._estimating())
        if outcome.rejected is not None:
            self._warn_rejected('imu', (pitch, msg.angular_velocity.y))
        self._publish(outcome.estimates)

    def _on_command(self, msg: JointState) -> None:
        outcome = self.runner.on_command(stamp_to_ns(msg.header.stamp), msg.name,
                                         msg.position, self.lockstep, self._estimating())
        if outcome.rejected is not None:
            self._warn_rejected('stern_plane_cmd', (list(msg.name), list(msg.position)))
        self._publish(outcome.estimates)

    def _warn_rejected(self, topic: str, value) -> None:
        self.get_logger().warn(f'rejected {topic} input {value!r}; rejected so far: '
                               f'{dict(self.rejected)}', throttle_duration_sec=_LOG_THROTTLE)

    # --- output ---------------------------------------------------------------------------
    def _estimating(self) -> bool:
        """Inputs are estimated as they arrive (trigger input, lockstep) by an observer."""
        return self.event_driven and self.observer_name != NO_OBSERVER

    def _publish(self, estimates: list[tuple[int, np.ndarray]]) -> None:
        if self.observer_name != NO_OBSERVER:
            for stamp, estimate in estimates:
                self.estimate_pub.publish(state_to_odometry(estimate, stamp))

    def _on_timer(self) -> None:
        if self.observer_name == NO_OBSERVER:
            return
        self.runner.process_latest()
        latest = self.runner.latest()
        self._publish([] if latest is None else [latest])

    def _publish_diagnostics(self) -> None:
        """Once a second (node clock): which observer runs, what it rejected."""
        if self.observer_name == NO_OBSERVER:
            level, message = DiagnosticStatus.OK, 'observer none: no estimate published'
        elif self.runner.latest() is None:
            level, message = DiagnosticStatus.WARN, f'{self.observer_name}: no measurement yet'
        else:
            level, message = DiagnosticStatus.OK, f'running {self.observer_name}'
        self.diagnostics_pub.publish(diagnostic_array(
            'auv_observer', level, message,
            {'observer': self.observer_name, 'rejected_inputs': dict(self.rejected)},
            self.get_clock().now().to_msg()))

    def report(self) -> None:
        self.get_logger().info(f'observer {self.observer_name} stopped; rejected inputs '
                               f'{dict(self.rejected)}')


def main(args: list[str] | None = None) -> int:
    return run_node(ObserverNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
