"""auv_sim: publishes depth, imu, ground_truth and the applied stern plane of the simulated
vehicle at a fixed sensor rate and applies `stern_plane_cmd` (zero-order hold).

Real time (default): a wall-clock timer steps the plant by the time that actually passed since
the previous sample (auv_sim_node.lockstep.RealTimeSchedule: overruns and lost time counted),
and a command watchdog takes the fin neutral (or holds) after `command_timeout` s without a
valid command (auv_sim_node.watchdog). Lockstep (`lockstep: true`): the node publishes /clock
and advances one period only when the command stamped with the current sample time has
arrived; after `lockstep_timeout` s of wall time it holds the last command and counts a miss.
The first sample waits without a timeout until the loop closes and its audience is there
(`lockstep_min_subscribers` ground_truth subscribers, and none left on `lockstep_hold`: a
recorder started with `--hold-lockstep` holds t = 0 there until it has the t = 0 sample on
every loop topic, docs/bags.md). The protocols are the ROS-free
auv_sim_node.lockstep and auv_sim_node.watchdog; this node translates messages, timers and
logs.

A command is applied only if it comes from `command_source` (when set), its stamp is not in
the future nor, in real time, older than the newest applied one, and it passes
auv_model.command.check_command (finite, within the plausible command bound). In real time
the command subscription is best effort keep-last REALTIME_INPUT_DEPTH
(auv_ros.messages.input_qos): another participant's messages on stern_plane_cmd do not
displace the controller's, and a backlog after a stall is in stamp order, so the rule above
applies its newest command last. A vehicle that
leaves its plausible range (auv_model.plausibility) is lost: the plant freezes at its last
plausible state and /diagnostics says ERROR 'vehicle lost: ...'.
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Empty

from auv_model.command import check_command
from auv_sim_node.lockstep import (Action, Answer, CommandTiming, LockstepScheduler,
                                   RealTimeSchedule)
from auv_sim_node.parameters import (ACTUATOR_TUNABLES, PARAMETER_GROUPS, PLANT_TUNABLES,
                                     actuator_refusal, actuator_summary)
from auv_sim_node.setup import SimSetup, sim_from_parameters
from auv_sim_node.watchdog import (CommandSource, commanders_problem, fully_qualified,
                                   timeout_action_refusal)
from auv_ros.log_throttle import KeyedThrottle
from auv_ros.messages import (OUTPUT_EVENTS, STATUS_WHAT, SUITE_QOS, depth_message,
                              depth_pose_message, diagnostic_array, fill_depth, fill_depth_pose,
                              fill_odometry, fill_pitch_imu, fill_stamp, fill_stern_plane,
                              input_events, input_qos, ns_to_stamp, odometry_message,
                              pitch_imu_message, stamp_to_ns, status_name,
                              stern_plane_template)
from auv_ros.ros_main import run_node
from auv_ros.ros_params import (ConfigurationError, ParameterSet, apply_process_parameters,
                                validate_proposed)

_WATCHDOG_PERIOD = 0.02        # s wall, lockstep timeout and republish checks
# Lockstep: a node subscribed to this topic holds the sim at t = 0 until it unsubscribes
# (auv_bag.recorder spells out the same name and QoS: it never imports the sim).
LOCKSTEP_HOLD_TOPIC = 'lockstep_hold'
LOCKSTEP_HOLD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                               reliability=ReliabilityPolicy.RELIABLE)
_LOG_THROTTLE = 2.0            # s


class SimNode(Node):
    """The plant of thesis eq. 3.2 as a ROS node."""

    def __init__(self, **kwargs) -> None:
        super().__init__('auv_sim', **kwargs)
        try:
            setup = self._configure()
        except ConfigurationError:
            self.destroy_node()     # in-process: no half-made node left answering services
            raise
        p = self.parameters.value
        vehicle = setup.vehicle
        profile = vehicle.profile
        self.profile_name = profile.name
        self.factors, self.actuator_mode = vehicle.factors, vehicle.actuator_mode
        self.model, self.bounds, self.plant = vehicle.model, vehicle.bounds, vehicle.plant
        self.period_ns, self.period = setup.period_ns, setup.period
        self.lockstep = setup.lockstep
        self.command = 0.0                 # last valid command, held (zero-order hold)
        self.rejected: Counter[str] = Counter()
        self.saturated = 0
        self.callback_errors: Counter[str] = Counter()   # run_node counts callback exceptions
        self.rejected_requests: Counter[str] = Counter()  # and the requests it refuses
        # Real time: command latency (receipt - stamp) and periods without a new command.
        self.command_timing = CommandTiming()
        self.command_stamps = setup.command_stamps
        # The watchdog is real time only (lockstep waits for each command, lockstep_timeout).
        self.watchdog = setup.watchdog
        source = p('command_source')
        self.source = CommandSource(fully_qualified(source, self.get_namespace())
                                    if source else '')
        self.command_publishers: list[str] = []     # the graph's, at the last diagnostics
        # One warning per kind of event every _LOG_THROTTLE s (each rejection kind its own).
        self._log_throttle = KeyedThrottle(_LOG_THROTTLE)

        self.depth_pub = self.create_publisher(PointStamped, 'depth', SUITE_QOS,
                                               event_callbacks=OUTPUT_EVENTS)
        # The same depth sample with its variance (auv_ros.messages.depth_pose_message).
        self.depth_pose_pub = self.create_publisher(PoseWithCovarianceStamped, 'depth_pose',
                                                    SUITE_QOS, event_callbacks=OUTPUT_EVENTS)
        self.imu_pub = self.create_publisher(Imu, 'imu', SUITE_QOS,
                                             event_callbacks=OUTPUT_EVENTS)
        self.truth_pub = self.create_publisher(Odometry, 'ground_truth', SUITE_QOS,
                                               event_callbacks=OUTPUT_EVENTS)
        self.fin_pub = self.create_publisher(JointState, 'stern_plane', SUITE_QOS,
                                             event_callbacks=OUTPUT_EVENTS)
        # One message per sample publisher, refilled for each sample (auv_ros.messages).
        self._depth_msg, self._imu_msg = depth_message(), pitch_imu_message()
        self._depth_pose_msg = depth_pose_message()
        self._truth_msg, self._fin_msg = odometry_message(), stern_plane_template()
        self._clock_msg = ClockMsg()
        # Lockstep: at t = 0 it asks _held (hold_pub) and _ground_truth_subscribers (truth_pub).
        self.schedule: RealTimeSchedule | LockstepScheduler = setup.schedule
        command_qos = input_qos(self.lockstep)
        self.command_sub = self.create_subscription(
            JointState, 'stern_plane_cmd', self._on_command, command_qos,
            event_callbacks=input_events(self, 'stern_plane_cmd', command_qos))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                     event_callbacks=OUTPUT_EVENTS)
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._sample: list = []
        self.get_logger().info(
            f'vehicle {profile.name}: {profile.description}; sensor rate '
            f'{1.0 / self.period:g} Hz, {"lockstep" if self.lockstep else "real time"}, '
            f'initial state {p("initial_state")}; plausible range {self.bounds.describe()}')
        if any(f != 1.0 for f in self.factors.values()):
            self.get_logger().info('simulated vehicle differs from the nominal one by factors '
                                   + ', '.join(f'{k} x{v:.4f}' for k, v in self.factors.items()))
        if self.source.restricted:
            self.get_logger().info(f'applying stern_plane_cmd only from {self.source.node}')
        if self.actuator_mode == 'profile':
            self.get_logger().info(f'actuator: the profile\'s fin, '
                                   f'{actuator_summary(self.model.actuator)}')
        if self.lockstep:
            self.clock_pub = self.create_publisher(ClockMsg, '/clock', SUITE_QOS,
                                                   event_callbacks=OUTPUT_EVENTS)
            # Never published on: its subscribers (`auv_bag record --hold-lockstep`) hold t = 0
            # until they unsubscribe (_held).
            self.hold_pub = self.create_publisher(Empty, LOCKSTEP_HOLD_TOPIC, LOCKSTEP_HOLD_QOS)
            self._publish_sample()
            self.create_timer(_WATCHDOG_PERIOD, self._lockstep_watchdog,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self.create_timer(self.period, self._realtime_tick)

    def _configure(self) -> SimSetup:
        """Declare the parameters and build the sim's core objects from their values
        (auv_sim_node.setup: the vehicle, the plant, the schedule, the command checks);
        ConfigurationError with the reason for a parameter or profile the sim cannot run
        with."""
        self.parameters = ParameterSet(self)
        self.parameters.declare_groups(PARAMETER_GROUPS)
        apply_process_parameters(self, self.parameters)
        try:
            return sim_from_parameters(self.parameters.values(''),
                                       subscriber_count=self._ground_truth_subscribers,
                                       held=self._held)
        except ValueError as exc:          # a ProfileError is one
            raise ConfigurationError(str(exc)) from exc

    # --- time -------------------------------------------------------------------------
    def sample_time_ns(self) -> int:
        return self.schedule.sample_time_ns()

    def _realtime_tick(self) -> None:
        schedule = self.schedule
        if schedule.finished:
            return
        if self.watchdog.last_command_ns is None:
            # The loop has not closed: the vehicle waits at its initial state, as in lockstep
            # (an open-loop-unstable plant integrated while the other nodes start up is lost
            # before the first command on a loaded machine). Vehicle time starts with it.
            self._publish_sample(self.get_clock().now().nanoseconds)
            return
        overruns, lost_ns = schedule.overruns, schedule.lost_time_ns
        duration_ns = schedule.on_tick(time.monotonic_ns())
        elapsed_ns = duration_ns + schedule.lost_time_ns - lost_ns
        if self.watchdog.on_tick(elapsed_ns) and self._log_throttle.due('command_timeout'):
            self.get_logger().error(
                f'no valid stern_plane_cmd for {self.watchdog.timeout:g} s: '
                f'{self._timeout_effect()} until commands return')
        held_back = self._log_throttle.suppressed('overrun')
        if schedule.overruns > overruns and self._log_throttle.due('overrun'):
            self.get_logger().warn(
                f'real time: a tick {elapsed_ns * 1e-6:.1f} ms after the previous sample '
                f'(period {self.period * 1e3:g} ms): {schedule.overruns} overruns, '
                f'{schedule.lost_time_ns * 1e-9:.3f} s not integrated so far'
                + (f' ({held_back} late ticks not logged since the last such line)'
                   if held_back else ''))
        if schedule.step:                  # not the first sample
            self.command_timing.on_period_end()
            self._advance_plant(duration_ns * 1e-9)
        self._publish_sample(self.get_clock().now().nanoseconds)

    def _advance_plant(self, duration: float) -> None:
        """Integrate the plant over `duration` s with the command the watchdog lets through;
        one error when the vehicle is lost."""
        lost = self.plant.lost
        self.plant.advance(duration, self.watchdog.applied(self.command))
        if self.plant.lost is not None and lost is None:
            self.get_logger().error(
                f'vehicle lost at t = {self.sample_time_ns() * 1e-9:.3f} s: {self.plant.lost}; '
                f'the plant keeps its last plausible state and integrates no more')

    def _lockstep_advance(self) -> None:
        self._advance_plant(self.period)
        self.schedule.advance()
        self._publish_sample()

    def _ground_truth_subscribers(self) -> int:
        """The ground_truth subscribers the lockstep start counts (lockstep_min_subscribers)."""
        return self.truth_pub.get_subscription_count()

    def _held(self) -> bool:
        """A subscriber of lockstep_hold holds t = 0 (the scheduler asks this before it counts
        the ground_truth subscribers). A holder subscribes to lockstep_hold before it
        subscribes to ground_truth, and DDS announces a participant's subscriptions in order,
        so its ground_truth subscription is never counted before its hold: it lets go
        (unsubscribes) once it has received the t = 0 sample on every topic it waits for,
        which no matched count can say."""
        return self.hold_pub.get_subscription_count() > 0

    def _lockstep_watchdog(self) -> None:
        schedule = self.schedule
        decision = schedule.on_watchdog(time.monotonic())
        if decision.action is Action.ADVANCE_WITH_MISS:
            if self._log_throttle.due('lockstep_miss'):
                self.get_logger().warn(
                    f'lockstep: no command for t = {self.sample_time_ns() * 1e-9:.3f} s '
                    f'within {schedule.timeout} s; holding {self.command:.4f} rad '
                    f'({schedule.misses} misses)')
            self._lockstep_advance()
        elif decision.action is Action.REPUBLISH:
            if decision.waiting_at_start and self._log_throttle.due('lockstep_waiting', 5.0):
                self.get_logger().info(
                    'lockstep: waiting for stern_plane_cmd to close the loop' + (
                        '' if decision.audience_ready else
                        f' and for {schedule.min_subscribers} ground_truth subscribers '
                        f'and every {LOCKSTEP_HOLD_TOPIC} subscriber to let go'))
            self._send(self._sample)
            schedule.on_republished(time.monotonic())

    # --- publishing ---------------------------------------------------------------------
    def _publish_sample(self, stamp_ns: int | None = None) -> None:
        """Measure the plant and publish this sample (kept for republishing in lockstep)."""
        stamp_ns = self.sample_time_ns() if stamp_ns is None else stamp_ns
        self._sample_stamp_ns = stamp_ns
        reading = self.plant.measure()
        cfg = self.plant.config
        depth = fill_depth(self._depth_msg, reading.depth, stamp_ns)
        depth_pose = fill_depth_pose(self._depth_pose_msg, reading.depth,
                                     cfg.depth_noise_std ** 2, stamp_ns)
        imu = fill_pitch_imu(self._imu_msg, stamp_ns, reading.pitch, reading.pitch_rate,
                             cfg.pitch_noise_std ** 2, cfg.pitch_rate_noise_std ** 2)
        truth = fill_odometry(self._truth_msg, self.plant.state, stamp_ns)
        fin = fill_stern_plane(self._fin_msg, self.plant.fin_angle, stamp_ns)
        messages = [(self.depth_pub, depth), (self.depth_pose_pub, depth_pose),
                    (self.imu_pub, imu), (self.truth_pub, truth), (self.fin_pub, fin)]
        if self.lockstep:
            fill_stamp(self._clock_msg.clock, stamp_ns)
            messages.insert(0, (self.clock_pub, self._clock_msg))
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
        stamp_ns = stamp_to_ns(msg.header.stamp)
        if self.source.restricted and not self._from_source():
            self._reject('foreign_publisher', msg)
            return
        now_ns = self.sample_time_ns() if self.lockstep else self.get_clock().now().nanoseconds
        refusal = self.command_stamps.refusal(stamp_ns, now_ns)
        if refusal is not None:
            self._reject(refusal, msg)
            return
        answer = Answer.APPLY
        if self.lockstep:
            # Only the answer to the current sample counts; repeats of older ones are ignored.
            answer = self.schedule.on_command(stamp_ns, time.monotonic())
            if answer is Answer.IGNORE:
                return
        check = check_command(msg.name, msg.position, self.plant.config.stern_plane_limit,
                              self.bounds.command)
        if check.rejected is not None:
            self._reject(check.rejected, msg)
        else:
            if check.saturated:
                self.saturated += 1
                if self._log_throttle.due('saturated'):
                    self.get_logger().warn(
                        f'stern_plane_cmd {msg.position[msg.name.index("stern_plane")]:.4f} '
                        f'rad saturated to {check.value:.4f} ({self.saturated} so far)')
            self.command = check.value
            self.command_stamps.on_applied(stamp_ns)
            if not self.lockstep:
                self.command_timing.on_command(stamp_ns, now_ns)
            self._on_valid_command()
        if answer is Answer.APPLY_AND_ADVANCE:
            # The answer for this sample (a rejected one too: the last valid command is held).
            self._lockstep_advance()

    def _on_valid_command(self) -> None:
        now = time.monotonic_ns()
        silent = self.watchdog.seconds_since_command(now)
        if self.watchdog.on_command(now) and self._log_throttle.due('command_back'):
            self.get_logger().info(
                f'stern_plane_cmd back after {silent:.2f} s: applying {self.command:.4f} rad '
                f'again (command timeouts so far: {self.watchdog.firings})')

    def _from_source(self) -> bool:
        """The graph shows only the command source's publishers on the command topic (asked
        again when the matched publishers change and every SOURCE_REFRESH_NS)."""
        matched = self.command_sub.get_publisher_count()
        now = time.monotonic_ns()
        if self.source.stale(matched, now):
            self.source.update(self._command_publisher_nodes(), matched, now)
        return self.source.accepts()

    def _command_publisher_nodes(self) -> list[str]:
        """The fully qualified node of every publisher on the command topic, from the graph."""
        return [fully_qualified(info.node_name, info.node_namespace)
                for info in self.get_publishers_info_by_topic(self.command_sub.topic_name)]

    def _reject(self, key: str, msg: JointState) -> None:
        """Count a refused command; one warning per kind every _LOG_THROTTLE s."""
        self.rejected[key] += 1
        held_back = self._log_throttle.suppressed(('rejected', key))
        if not self._log_throttle.due(('rejected', key)):
            return
        self.get_logger().warn(
            f'rejected stern_plane_cmd ({key}: stamp {stamp_to_ns(msg.header.stamp)} ns, '
            f'name={list(msg.name)[:4]}, position={list(msg.position)[:4]}); holding '
            f'{self.command:.4f} rad; rejected so far: {dict(self.rejected)}'
            + (f' ({held_back} more {key} since the last such line)' if held_back else ''))

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        try:
            proposed = validate_proposed(self.parameters.specs, parameters)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        action = proposed.get('command_timeout_action', self.watchdog.action)
        refusal = timeout_action_refusal(action)
        if refusal is not None:
            return SetParametersResult(successful=False, reason=refusal)
        changes = {name: value for name, value in proposed.items() if name in PLANT_TUNABLES}
        if self.actuator_mode == 'profile':
            # The profile's fin stays: an explicit fin value is refused, a 0 changes nothing.
            fin = {name: changes.pop(name) for name in ACTUATOR_TUNABLES if name in changes}
            refusal = actuator_refusal('profile', self.profile_name, self.model.actuator, fin)
            if refusal is not None:
                return SetParametersResult(successful=False, reason=refusal)
        if changes:
            self.plant.config = dataclasses.replace(self.plant.config, **changes)
        if 'lockstep_timeout' in proposed and isinstance(self.schedule, LockstepScheduler):
            self.schedule.timeout = proposed['lockstep_timeout']
        if not self.lockstep:
            self.watchdog.configure(proposed.get('command_timeout', self.watchdog.timeout),
                                    action)
        return SetParametersResult(successful=True)

    def _timeout_effect(self) -> str:
        return 'fin neutral' if self.watchdog.action == 'neutral' else \
            f'fin held at {self.command:.4f} rad'

    def _problems(self) -> list[tuple[bytes, str]]:
        """(level, text) of everything /diagnostics must report, worst first."""
        problems = []
        if self.plant.lost is not None:
            problems.append((DiagnosticStatus.ERROR, f'vehicle lost: {self.plant.lost}'))
        commanders = commanders_problem(self.command_publishers)
        if commanders is not None:
            problems.append((DiagnosticStatus.ERROR, commanders))
        if self.watchdog.fired:
            silent = self.watchdog.seconds_since_command(time.monotonic_ns())
            problems.append((DiagnosticStatus.ERROR,
                             f'no valid stern_plane_cmd for {silent:.2f} s: '
                             f'{self._timeout_effect()}'))
        if self.schedule.misses or self.rejected:
            problems.append((DiagnosticStatus.WARN,
                             f'{self.schedule.misses} lockstep misses, rejected commands '
                             f'{dict(self.rejected)}'))
        lost_time = self.schedule.lost_time_ns
        if lost_time:
            problems.append((DiagnosticStatus.WARN,
                             f'vehicle time {lost_time * 1e-9:.3f} s behind the wall clock'))
        if self.callback_errors:
            problems.append((DiagnosticStatus.WARN,
                             f'callback errors {dict(self.callback_errors)}'))
        return problems

    def _publish_diagnostics(self) -> None:
        """Once a second (wall time) and at end_time: where the simulation is, what it
        refused, who commands the fin."""
        self.command_publishers = self._command_publisher_nodes()
        problems = self._problems()
        level = max((lvl for lvl, _ in problems), default=DiagnosticStatus.OK)
        if self.schedule.finished:
            message = 'end_time reached'        # auv_tools.run waits for this message
        else:
            message = '; '.join(text for _, text in problems) or 'running'
        since = self.watchdog.seconds_since_command(time.monotonic_ns())
        schedule = self.schedule
        self.diagnostics_pub.publish(diagnostic_array(
            status_name(self.get_fully_qualified_name(), STATUS_WHAT['auv_sim']), level, message,
            {'time': f'{self.sample_time_ns() * 1e-9:.3f}', 'steps': schedule.step,
             'lockstep': self.lockstep, 'misses': schedule.misses,
             'saturated': self.saturated,
             'stern_plane_limit': self.plant.config.stern_plane_limit,
             'rejected_commands': dict(self.rejected),
             'vehicle_lost': self.plant.lost or '',
             'overruns': schedule.overruns,
             'lost_time': f'{schedule.lost_time_ns * 1e-9:.3f}',
             'command_watchdog': ('off' if self.watchdog.timeout <= 0.0 else
                                  'fired' if self.watchdog.fired else 'ok'),
             'since_command': 'none yet' if since is None else f'{since:.3f}',
             'command_timeouts': self.watchdog.firings,
             'command_publishers': self.command_publishers,
             'command_source': self.source.node or 'any',
             'callback_errors': dict(self.callback_errors),
             'rejected_requests': dict(self.rejected_requests),
             'vehicle_factors': {k: round(v, 4) for k, v in self.factors.items()}},
            ns_to_stamp(self.sample_time_ns()) if self.lockstep
            else self.get_clock().now().to_msg(), self.profile_name))

    def report(self) -> None:
        """Counters at shutdown."""
        percentiles = self.command_timing.latency_percentiles_ms()
        if percentiles is not None:
            p50, p99 = percentiles
            self.get_logger().info(
                f'command latency (receipt - stamp) p50 {p50:.2f} ms, p99 {p99:.2f} ms over '
                f'{len(self.command_timing.latencies_ns)} commands; periods without a new '
                f'command: {self.command_timing.periods_without_command}')
        realtime = '' if self.lockstep else (
            f'real-time overruns {self.schedule.overruns}, '
            f'{self.schedule.lost_time_ns * 1e-9:.3f} s not integrated, '
            f'command timeouts {self.watchdog.firings}, ')
        self.get_logger().info(
            f'stopped at t = {self.sample_time_ns() * 1e-9:.3f} s after {self.schedule.step} '
            f'steps; lockstep misses {self.schedule.misses}, {realtime}rejected commands '
            f'{dict(self.rejected)}, saturated {self.saturated}, rejected requests '
            f'{dict(self.rejected_requests)}, callback errors {dict(self.callback_errors)}'
            + (f'; vehicle lost: {self.plant.lost}' if self.plant.lost else ''))


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args, 'auv_sim')


if __name__ == '__main__':
    raise SystemExit(main())
