"""auv_sim: publishes depth, imu, ground_truth and the applied stern plane of the simulated
vehicle at a fixed sensor rate and applies `stern_plane_cmd` (zero-order hold).

Real time (default): a wall-clock timer steps the plant. Lockstep (`lockstep: true`): the node
publishes /clock and advances one sensor period only when the command stamped with the current
sample time has arrived; after `lockstep_timeout` s of wall time it holds the last command and
counts a miss. The first sample waits without a timeout until the loop closes. The protocol
itself is the ROS-free auv_sim_node.lockstep; this node translates messages, timers and logs.
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import Imu, JointState

from auv_model.command import check_command
from auv_model.model import DivingPlaneModel
from auv_model.profiles import ProfileError, load_profile, perturbation_factors
from auv_sim_node.lockstep import (Action, Answer, CommandTiming, LockstepScheduler,
                                   SampleSchedule, end_step_for)
from auv_sim_node.parameters import PARAMETER_GROUPS, PLANT_TUNABLES
from auv_sim_node.plant import PlantConfig, PlantSimulator
from auv_ros.messages import (BODY_FRAME, OUTPUT_EVENTS, SUITE_QOS, WORLD_FRAME,
                              diagnostic_array, input_events, ns_to_stamp,
                              pitch_to_quaternion, stamp_to_ns, state_to_odometry,
                              stern_plane_message)
from auv_ros.ros_main import run_node
from auv_ros.ros_params import ConfigurationError, ParameterSet

_WATCHDOG_PERIOD = 0.02        # s wall, lockstep timeout and republish checks
_LOG_THROTTLE = 2.0            # s


class SimNode(Node):
    """The plant of thesis eq. 3.2 as a ROS node."""

    def __init__(self, **kwargs) -> None:
        super().__init__('auv_sim', **kwargs)
        self.parameters = ParameterSet(self)
        self.parameters.declare_groups(PARAMETER_GROUPS)
        p = self.parameters.value
        try:
            nominal = load_profile(p('vehicle_profile'))
            self.factors = perturbation_factors(self.parameters.values('parameter_scale.'),
                                                p('parameter_uncertainty_percent'), p('seed'))
            profile = nominal.scaled(self.factors)
            self.model = DivingPlaneModel.from_profile(profile)
            self.plant = PlantSimulator(self.model, p('initial_state'), PlantConfig(
                integration_step=p('integration_step'), seed=p('seed'),
                **{name: p(name) for name in PLANT_TUNABLES}))
        except (ProfileError, ValueError) as exc:
            raise ConfigurationError(str(exc)) from exc
        self.period_ns = round(1e9 / p('sensor_rate'))
        self.period = self.period_ns * 1e-9
        end_step = end_step_for(p('end_time'), self.period_ns)
        self.lockstep = p('lockstep')
        self.command = 0.0                 # last valid command, held (zero-order hold)
        self.rejected: Counter[str] = Counter()
        self.saturated = 0
        # Real time: command latency (receipt - stamp) and periods without a new command.
        self.command_timing = CommandTiming()

        self.depth_pub = self.create_publisher(PointStamped, 'depth', SUITE_QOS,
                                               event_callbacks=OUTPUT_EVENTS)
        self.imu_pub = self.create_publisher(Imu, 'imu', SUITE_QOS,
                                             event_callbacks=OUTPUT_EVENTS)
        self.truth_pub = self.create_publisher(Odometry, 'ground_truth', SUITE_QOS,
                                               event_callbacks=OUTPUT_EVENTS)
        self.fin_pub = self.create_publisher(JointState, 'stern_plane', SUITE_QOS,
                                             event_callbacks=OUTPUT_EVENTS)
        self.schedule: SampleSchedule | LockstepScheduler = (
            LockstepScheduler(self.period_ns, end_step, p('lockstep_timeout'),
                              p('lockstep_start_delay'), p('lockstep_min_subscribers'),
                              self.truth_pub.get_subscription_count)
            if self.lockstep else SampleSchedule(self.period_ns, end_step))
        self.create_subscription(JointState, 'stern_plane_cmd', self._on_command, SUITE_QOS,
                                 event_callbacks=input_events(self, 'stern_plane_cmd'))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                     event_callbacks=OUTPUT_EVENTS)
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._sample: list = []
        self.get_logger().info(
            f'vehicle {profile.name}: {profile.description}; sensor rate '
            f'{1.0 / self.period:g} Hz, {"lockstep" if self.lockstep else "real time"}, '
            f'initial state {p("initial_state")}')
        if any(f != 1.0 for f in self.factors.values()):
            self.get_logger().info('simulated vehicle differs from the nominal one by factors '
                                   + ', '.join(f'{k} x{v:.4f}' for k, v in self.factors.items()))
        if self.lockstep:
            self.clock_pub = self.create_publisher(ClockMsg, '/clock', SUITE_QOS,
                                                   event_callbacks=OUTPUT_EVENTS)
            self._publish_sample()
            self.create_timer(_WATCHDOG_PERIOD, self._lockstep_watchdog,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self.create_timer(self.period, self._realtime_tick)

    # --- time -------------------------------------------------------------------------
    def sample_time_ns(self) -> int:
        return self.schedule.sample_time_ns()

    def _realtime_tick(self) -> None:
        if self.schedule.finished:
            return
        if self._sample:
            self.command_timing.on_period_end()
            self.plant.advance(self.period, self.command)
            self.schedule.advance()
        self._publish_sample(self.get_clock().now().nanoseconds)

    def _lockstep_advance(self) -> None:
        self.plant.advance(self.period, self.command)
        self.schedule.advance()
        self._publish_sample()

    def _lockstep_watchdog(self) -> None:
        schedule = self.schedule
        decision = schedule.on_watchdog(time.monotonic())
        if decision.action is Action.ADVANCE_WITH_MISS:
            self.get_logger().warn(
                f'lockstep: no command for t = {self.sample_time_ns() * 1e-9:.3f} s within '
                f'{schedule.timeout} s; holding {self.command:.4f} rad '
                f'({schedule.misses} misses)', throttle_duration_sec=_LOG_THROTTLE)
            self._lockstep_advance()
        elif decision.action is Action.REPUBLISH:
            if decision.waiting_at_start:
                self.get_logger().info(
                    'lockstep: waiting for stern_plane_cmd to close the loop' + (
                        '' if decision.audience_ready else
                        f' and for {schedule.min_subscribers} ground_truth subscribers'),
                    throttle_duration_sec=5.0)
            self._send(self._sample)
            schedule.on_republished(time.monotonic())

    # --- publishing ---------------------------------------------------------------------
    def _publish_sample(self, stamp_ns: int | None = None) -> None:
        """Measure the plant and publish this sample (kept for republishing in lockstep)."""
        stamp_ns = self.sample_time_ns() if stamp_ns is None else stamp_ns
        self._sample_stamp_ns = stamp_ns
        stamp = ns_to_stamp(stamp_ns)
        reading = self.plant.measure()
        depth = PointStamped()
        depth.header.stamp = stamp
        depth.header.frame_id = WORLD_FRAME
        depth.point.z = reading.depth
        imu = Imu()
        imu.header.stamp = stamp
        imu.header.frame_id = BODY_FRAME
        imu.orientation = pitch_to_quaternion(reading.pitch)
        imu.angular_velocity.y = reading.pitch_rate
        cfg = self.plant.config
        imu.orientation_covariance[4] = cfg.pitch_noise_std ** 2
        imu.angular_velocity_covariance[4] = cfg.pitch_rate_noise_std ** 2
        imu.linear_acceleration_covariance[0] = -1.0      # not provided (sensor_msgs/Imu)
        truth = state_to_odometry(self.plant.state, stamp_ns)
        fin = stern_plane_message(self.plant.fin_angle, stamp_ns)
        messages = [(self.depth_pub, depth), (self.imu_pub, imu), (self.truth_pub, truth),
                    (self.fin_pub, fin)]
        if self.lockstep:
            messages.insert(0, (self.clock_pub, ClockMsg(clock=stamp)))
        self._sample = messages
        self._send(messages)
        if self.schedule.on_sample_published(time.monotonic()):
            self._publish_diagnostics()        # the final counters, without waiting a second
            self.get_logger().info(f'end_time reached at t = {stamp_ns * 1e-9:.3f} s')

    def _send(self, messages: list) -> None:
        for publisher, message in messages:
            publisher.publish(message)

    # --- input ----------------------------------------------------------------------------
    def _on_command(self, msg: JointState) -> None:
        answer = Answer.APPLY
        if self.lockstep:
            # Only the answer to the current sample counts; repeats of older ones are ignored.
            answer = self.schedule.on_command(stamp_to_ns(msg.header.stamp), time.monotonic())
            if answer is Answer.IGNORE:
                return
        else:
            self.command_timing.on_command(stamp_to_ns(msg.header.stamp),
                                           self.get_clock().now().nanoseconds)
        check = check_command(msg.name, msg.position, self.plant.config.stern_plane_limit)
        if check.rejected is not None:
            self.rejected[check.rejected] += 1
            self.get_logger().warn(
                f'rejected stern_plane_cmd ({check.rejected}: name={list(msg.name)}, '
                f'position={list(msg.position)}); holding {self.command:.4f} rad; rejected so '
                f'far: {dict(self.rejected)}', throttle_duration_sec=_LOG_THROTTLE)
        else:
            if check.saturated:
                self.saturated += 1
                self.get_logger().warn(
                    f'stern_plane_cmd {msg.position[msg.name.index("stern_plane")]:.4f} rad '
                    f'saturated to {check.value:.4f} ({self.saturated} so far)',
                    throttle_duration_sec=_LOG_THROTTLE)
            self.command = check.value
        if answer is Answer.APPLY_AND_ADVANCE:
            # The answer for this sample (a rejected one too: the last valid command is held).
            self._lockstep_advance()

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters if p.name in PLANT_TUNABLES}
        if changes:
            self.plant.config = dataclasses.replace(self.plant.config, **changes)
        if any(p.name == 'lockstep_timeout' for p in parameters) \
                and isinstance(self.schedule, LockstepScheduler):
            self.schedule.timeout = next(p.value for p in parameters
                                         if p.name == 'lockstep_timeout')
        return SetParametersResult(successful=True)

    def _publish_diagnostics(self) -> None:
        """Once a second (wall time): where the simulation is and what it refused."""
        if self.schedule.finished:
            level, message = DiagnosticStatus.OK, 'end_time reached'
        elif self.schedule.misses or self.rejected:
            level = DiagnosticStatus.WARN
            message = (f'{self.schedule.misses} lockstep misses, rejected commands '
                       f'{dict(self.rejected)}')
        else:
            level, message = DiagnosticStatus.OK, 'running'
        self.diagnostics_pub.publish(diagnostic_array(
            'auv_sim', level, message,
            {'time': f'{self.sample_time_ns() * 1e-9:.3f}', 'steps': self.schedule.step,
             'lockstep': self.lockstep, 'misses': self.schedule.misses,
             'saturated': self.saturated,
             'stern_plane_limit': self.plant.config.stern_plane_limit,
             'rejected_commands': dict(self.rejected),
             'vehicle_factors': {k: round(v, 4) for k, v in self.factors.items()}},
            ns_to_stamp(self.sample_time_ns()) if self.lockstep
            else self.get_clock().now().to_msg()))

    def report(self) -> None:
        """Counters at shutdown."""
        percentiles = self.command_timing.latency_percentiles_ms()
        if percentiles is not None:
            p50, p99 = percentiles
            self.get_logger().info(
                f'command latency (receipt - stamp) p50 {p50:.2f} ms, p99 {p99:.2f} ms over '
                f'{len(self.command_timing.latencies_ns)} commands; periods without a new '
                f'command: {self.command_timing.periods_without_command}')
        self.get_logger().info(
            f'stopped at t = {self.sample_time_ns() * 1e-9:.3f} s after {self.schedule.step} '
            f'steps; '
            f'lockstep misses {self.schedule.misses}, rejected commands {dict(self.rejected)}, '
            f'saturated {self.saturated}')


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
