"""auv_sim: publishes depth, imu, ground_truth and the applied stern plane of the simulated
vehicle at a fixed sensor rate and applies `stern_plane_cmd` (zero-order hold).

Real time (default): a wall-clock timer steps the plant. Lockstep (`lockstep: true`): the node
publishes /clock and advances one sensor period only when the command stamped with the current
sample time has arrived; after `lockstep_timeout` s of wall time it holds the last command and
counts a miss. The first sample waits without a timeout until the loop closes.
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter, deque

import numpy as np

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import Imu, JointState

from auv_model.model import DivingPlaneModel
from auv_model.params import ParamSpec
from auv_model.profiles import (HYDRODYNAMIC_COEFFICIENTS, ProfileError, load_profile,
                                perturbation_factors)
from auv_sim_node.plant import PlantConfig, PlantSimulator, check_command
from auv_tools.messages import (BODY_FRAME, OUTPUT_EVENTS, SUITE_QOS, WORLD_FRAME,
                                diagnostic_array, input_events, ns_to_stamp,
                                pitch_to_quaternion, stamp_to_ns, state_to_odometry,
                                stern_plane_message)
from auv_tools.ros_main import run_node
from auv_tools.ros_params import ConfigurationError, ParameterSet

_WATCHDOG_PERIOD = 0.02        # s wall, lockstep timeout and republish checks
_REPUBLISH_AFTER = 0.2         # s wall without an answer: send the sample again (late joiners)
_LOG_THROTTLE = 2.0            # s

# Noise and plant-input parameters may change at run time; the rest is fixed at start-up.
_PLANT_TUNABLES = ('stern_plane_limit', 'fin_time_constant', 'input_uncertainty',
                   'depth_noise_std', 'pitch_noise_std', 'pitch_rate_noise_std')

SCALE_PARAMETERS = tuple(
    ParamSpec(name, 'double', 1.0, f'factor on {name} of the simulated vehicle only',
              minimum=-10.0, maximum=10.0, read_only=True)
    for name in HYDRODYNAMIC_COEFFICIENTS)

_PLANT = PlantConfig()      # the plant's defaults are the parameters' defaults
SIM_PARAMETERS = (
    ParamSpec('vehicle_profile', 'string', 'remus_thesis',
              'vehicle profile name in config/vehicles (remus_thesis, remus_min_phase) or a '
              'YAML path', read_only=True),
    ParamSpec('initial_state', 'double_array', [1.0, 0.0, 0.0, 0.0],
              'initial [depth m, pitch rad, heave velocity m/s, pitch rate rad/s]',
              read_only=True),
    ParamSpec('sensor_rate', 'double', 100.0, 'sample rate of every published topic (Hz)',
              minimum=1.0, maximum=2000.0, read_only=True),
    ParamSpec('integration_step', 'double', _PLANT.integration_step,
              'largest RK4 step (s); each sensor period is split into equal steps',
              minimum=1e-5, maximum=0.1, read_only=True),
    ParamSpec('stern_plane_limit', 'double', _PLANT.stern_plane_limit,
              'stern-plane saturation |d| <= limit (rad); 0 = none as in the thesis; '
              'Prestero: 0.2374 (13.6 deg)', minimum=0.0, maximum=1.5708),
    ParamSpec('fin_time_constant', 'double', _PLANT.fin_time_constant,
              'first-order fin lag (s); 0 = none',
              minimum=0.0, maximum=10.0),
    ParamSpec('input_uncertainty', 'double', _PLANT.input_uncertainty,
              'amplitude (rad) of a uniform random input added to the command, redrawn each '
              'sensor period (thesis 4.5.2 uses 0.1)', minimum=0.0, maximum=1.0),
    ParamSpec('depth_noise_std', 'double', _PLANT.depth_noise_std,
              'depth sensor noise standard deviation (m)',
              minimum=0.0, maximum=10.0),
    ParamSpec('pitch_noise_std', 'double', _PLANT.pitch_noise_std,
              'pitch noise standard deviation (rad)',
              minimum=0.0, maximum=1.0),
    ParamSpec('pitch_rate_noise_std', 'double', _PLANT.pitch_rate_noise_std,
              'pitch-rate noise standard deviation (rad/s)', minimum=0.0, maximum=1.0),
    ParamSpec('seed', 'integer', _PLANT.seed,
              'seed of the noise and input-uncertainty generators',
              minimum=0, maximum=2 ** 31 - 1, read_only=True),
    ParamSpec('parameter_uncertainty_percent', 'double', 0.0,
              'draw every hydrodynamic coefficient of the simulated vehicle within +-X % of '
              'its (scaled) value, from seed; the observer and controller keep the nominal '
              'model', minimum=0.0, maximum=90.0, read_only=True),
    ParamSpec('lockstep', 'bool', False,
              'publish /clock and advance only when the command for the current sample '
              'arrived (run the other nodes with use_sim_time:=true)', read_only=True),
    ParamSpec('lockstep_timeout', 'double', 1.0,
              'wall time (s) to wait for a command in lockstep before holding the last one '
              'and counting a miss', minimum=0.001, maximum=3600.0),
    ParamSpec('lockstep_min_subscribers', 'integer', 0,
              'lockstep: stay at t = 0 until ground_truth has at least this many subscribers '
              '(so a recorder or monitor sees the whole run)', minimum=0, maximum=100,
              read_only=True),
    ParamSpec('lockstep_start_delay', 'double', 0.0,
              'lockstep: once the loop has closed at t = 0, keep re-sending the first sample '
              'for this many wall seconds before advancing, so that late DDS matches (a '
              'recorder\'s subscription to the commands) complete first', minimum=0.0,
              maximum=60.0, read_only=True),
    ParamSpec('end_time', 'double', 0.0,
              'vehicle time (s) at which the simulation stops advancing; 0 = never',
              minimum=0.0, maximum=1e9, read_only=True),
)


class SimNode(Node):
    """The plant of thesis eq. 3.2 as a ROS node."""

    def __init__(self, **kwargs) -> None:
        super().__init__('auv_sim', **kwargs)
        self.parameters = ParameterSet(self)
        self.parameters.declare(SIM_PARAMETERS)
        self.parameters.declare(SCALE_PARAMETERS, prefix='parameter_scale.')
        p = self.parameters.value
        try:
            nominal = load_profile(p('vehicle_profile'))
            self.factors = perturbation_factors(self.parameters.values('parameter_scale.'),
                                                p('parameter_uncertainty_percent'), p('seed'))
            profile = nominal.scaled(self.factors)
            self.model = DivingPlaneModel.from_profile(profile)
            self.plant = PlantSimulator(self.model, p('initial_state'), PlantConfig(
                integration_step=p('integration_step'), seed=p('seed'),
                **{name: p(name) for name in _PLANT_TUNABLES}))
        except (ProfileError, ValueError) as exc:
            raise ConfigurationError(str(exc)) from exc
        self.period_ns = round(1e9 / p('sensor_rate'))
        self.period = self.period_ns * 1e-9
        end_time = p('end_time')
        self.end_step = round(end_time * 1e9 / self.period_ns) if end_time > 0 else None
        self.lockstep = p('lockstep')
        self.lockstep_timeout = p('lockstep_timeout')
        self.min_subscribers = p('lockstep_min_subscribers')
        self.start_delay = p('lockstep_start_delay')
        self._loop_closed_at: float | None = None     # wall time the t = 0 answer came
        self.step = 0
        self.command = 0.0                 # last valid command, held (zero-order hold)
        self.rejected: Counter[str] = Counter()
        self.saturated = 0
        self.misses = 0
        self.finished = False
        # Real time: receipt time - stamp of each command (the measurement-to-command latency)
        # and the periods that ended without a new command.
        self.command_latencies_ns: deque[int] = deque(maxlen=1_000_000)
        self.periods_without_command = 0
        self._newest_command_stamp_ns = -1
        self._command_stamp_at_tick = -1

        self.depth_pub = self.create_publisher(PointStamped, 'depth', SUITE_QOS,
                                               event_callbacks=OUTPUT_EVENTS)
        self.imu_pub = self.create_publisher(Imu, 'imu', SUITE_QOS,
                                             event_callbacks=OUTPUT_EVENTS)
        self.truth_pub = self.create_publisher(Odometry, 'ground_truth', SUITE_QOS,
                                               event_callbacks=OUTPUT_EVENTS)
        self.fin_pub = self.create_publisher(JointState, 'stern_plane', SUITE_QOS,
                                             event_callbacks=OUTPUT_EVENTS)
        self.create_subscription(JointState, 'stern_plane_cmd', self._on_command, SUITE_QOS,
                                 event_callbacks=input_events(self, 'stern_plane_cmd'))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                     event_callbacks=OUTPUT_EVENTS)
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._sample: list = []
        self._waiting_since = 0.0
        self._last_sent = 0.0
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
        return self.step * self.period_ns

    def _realtime_tick(self) -> None:
        if self.finished:
            return
        if self._sample:
            if 0 <= self._newest_command_stamp_ns <= self._command_stamp_at_tick:
                self.periods_without_command += 1
            self._command_stamp_at_tick = self._newest_command_stamp_ns
            self.plant.advance(self.period, self.command)
            self.step += 1
        self._publish_sample(self.get_clock().now().nanoseconds)

    def _lockstep_advance(self) -> None:
        self.plant.advance(self.period, self.command)
        self.step += 1
        self._publish_sample()

    def _lockstep_watchdog(self) -> None:
        if self.finished or not self._sample:
            return
        now = time.monotonic()
        if self.step > 0 and now - self._waiting_since > self.lockstep_timeout:
            self.misses += 1
            self.get_logger().warn(
                f'lockstep: no command for t = {self.sample_time_ns() * 1e-9:.3f} s within '
                f'{self.lockstep_timeout} s; holding {self.command:.4f} rad '
                f'({self.misses} misses)', throttle_duration_sec=_LOG_THROTTLE)
            self._lockstep_advance()
        elif now - self._last_sent > _REPUBLISH_AFTER:
            if self.step == 0:
                self.get_logger().info(
                    'lockstep: waiting for stern_plane_cmd to close the loop' + (
                        '' if self._audience_ready() else
                        f' and for {self.min_subscribers} ground_truth subscribers'),
                    throttle_duration_sec=5.0)
            self._send(self._sample)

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
        self._waiting_since = time.monotonic()
        if self.end_step is not None and self.step >= self.end_step:
            self.finished = True
            self._publish_diagnostics()        # the final counters, without waiting a second
            self.get_logger().info(f'end_time reached at t = {stamp_ns * 1e-9:.3f} s')

    def _send(self, messages: list) -> None:
        for publisher, message in messages:
            publisher.publish(message)
        self._last_sent = time.monotonic()

    # --- input ----------------------------------------------------------------------------
    def _on_command(self, msg: JointState) -> None:
        awaited = False
        if self.lockstep:
            # Only the answer to the current sample counts; repeats of older ones are ignored.
            if self.finished or not self._sample \
                    or stamp_to_ns(msg.header.stamp) != self._sample_stamp_ns:
                return
            awaited = True
        else:
            stamp_ns = stamp_to_ns(msg.header.stamp)
            if stamp_ns > self._newest_command_stamp_ns:      # first receipt of this stamp
                self.command_latencies_ns.append(self.get_clock().now().nanoseconds - stamp_ns)
                self._newest_command_stamp_ns = stamp_ns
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
        if awaited and (self.step > 0 or self._audience_ready()):
            # The answer for this sample (a rejected one too: the last valid command is held).
            self._lockstep_advance()

    def _audience_ready(self) -> bool:
        """At t = 0: enough ground_truth subscribers, and the start delay has passed since the
        loop first closed."""
        if self.truth_pub.get_subscription_count() < self.min_subscribers:
            return False
        now = time.monotonic()
        if self._loop_closed_at is None:
            self._loop_closed_at = now
        return now - self._loop_closed_at >= self.start_delay

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters if p.name in _PLANT_TUNABLES}
        if changes:
            self.plant.config = dataclasses.replace(self.plant.config, **changes)
        if any(p.name == 'lockstep_timeout' for p in parameters):
            self.lockstep_timeout = next(p.value for p in parameters
                                         if p.name == 'lockstep_timeout')
        return SetParametersResult(successful=True)

    def _publish_diagnostics(self) -> None:
        """Once a second (wall time): where the simulation is and what it refused."""
        if self.finished:
            level, message = DiagnosticStatus.OK, 'end_time reached'
        elif self.misses or self.rejected:
            level = DiagnosticStatus.WARN
            message = f'{self.misses} lockstep misses, rejected commands {dict(self.rejected)}'
        else:
            level, message = DiagnosticStatus.OK, 'running'
        self.diagnostics_pub.publish(diagnostic_array(
            'auv_sim', level, message,
            {'time': f'{self.sample_time_ns() * 1e-9:.3f}', 'steps': self.step,
             'lockstep': self.lockstep, 'misses': self.misses, 'saturated': self.saturated,
             'stern_plane_limit': self.plant.config.stern_plane_limit,
             'rejected_commands': dict(self.rejected),
             'vehicle_factors': {k: round(v, 4) for k, v in self.factors.items()}},
            ns_to_stamp(self.sample_time_ns()) if self.lockstep
            else self.get_clock().now().to_msg()))

    def report(self) -> None:
        """Counters at shutdown."""
        if self.command_latencies_ns:
            p50, p99 = np.percentile(np.array(self.command_latencies_ns) * 1e-6, [50, 99])
            self.get_logger().info(
                f'command latency (receipt - stamp) p50 {p50:.2f} ms, p99 {p99:.2f} ms over '
                f'{len(self.command_latencies_ns)} commands; periods without a new command: '
                f'{self.periods_without_command}')
        self.get_logger().info(
            f'stopped at t = {self.sample_time_ns() * 1e-9:.3f} s after {self.step} steps; '
            f'lockstep misses {self.misses}, rejected commands {dict(self.rejected)}, '
            f'saturated {self.saturated}')


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
