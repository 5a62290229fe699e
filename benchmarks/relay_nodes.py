"""A bare three-hop DDS relay with the message types, QoS and executor of the lockstep suite,
and no computation: the reference the suite's lockstep step time is compared with.

    python benchmarks/relay_nodes.py a|b|c --steps N [--bare] [--realtime] [--ros-args ...]

a (in place of auv_sim): publishes per step a Clock (/clock), PointStamped (depth), Imu (imu),
  Odometry (ground_truth) and JointState (stern_plane) stamped step * 10 ms, and publishes the
  next step only when the JointState on stern_plane_cmd stamped with the current step arrives.
  Like the sim in lockstep it stays at step 0 until ground_truth has a subscriber (the
  monitor) and republishes a sample not answered within 0.2 s (a 20 ms steady watchdog).
b (in place of auv_observer): depth -> state_estimate (Odometry with the same stamp).
c (in place of auv_controller): state_estimate -> stern_plane_cmd (JointState, same stamp).

Without --bare, b and c also carry the subscriptions the suite's nodes have, with callbacks
that do nothing: b imu, stern_plane_cmd and (use_sim_time) /clock; c depth_setpoint and
(use_sim_time) /clock. So every process wakes for the same messages as in the suite, and the
difference to the suite is what the suite's callbacks compute. Messages are built once and
only their stamps are set per step. Each node exits on its own after the last step (a after
publishing step N, as the sim at end_time, b and c after relaying it, then 0.5 s of
draining) or on SIGINT.

--realtime (the baseline of realtime_latency.py and realtime_under_load.py): a publishes its
sample (no /clock) on a 100 Hz wall-clock timer stamped with the current time, as auv_sim in
real time, and records receipt - stamp of each new answer, the periods without one and the
overruns (a tick more than auv_sim_node.lockstep.OVERRUN_PERIODS periods after the previous,
as auv_sim counts them) in the attributes auv_sim uses (command_timing.latencies_ns,
command_timing.periods_without_command, schedule.overruns, schedule.step); b and c do not use
sim time and run until SIGINT (--steps is ignored). --realtime-input-qos: b and c subscribe
with the suite's real-time input QoS (auv_ros.messages.input_qos(False): best effort,
keep-last 1) as the suite's observer and controller do, and so does a.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState

from auv_ros.messages import BODY_FRAME, SUITE_QOS, WORLD_FRAME, input_qos, stamp_to_ns
from auv_sim_node.lockstep import OVERRUN_PERIODS, CommandTiming

PERIOD_NS = 10_000_000            # 100 Hz, as the suite's sensor rate
_WATCHDOG_PERIOD = 0.02           # s, as auv_sim
_REPUBLISH_AFTER = 0.2            # s, as auv_sim
_DRAIN = 0.5                      # s spun after the last step before exiting


def _set_stamp(stamp: TimeMsg, stamp_ns: int) -> None:
    stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)


def sim_messages() -> tuple[PointStamped, Imu, Odometry, JointState]:
    """The four sample messages the sim publishes, with their frames, to be reused per step."""
    depth = PointStamped()
    depth.header.frame_id = WORLD_FRAME
    imu = Imu()
    imu.header.frame_id = BODY_FRAME
    imu.orientation.w = 1.0
    imu.linear_acceleration_covariance[0] = -1.0
    truth = Odometry()
    truth.header.frame_id = WORLD_FRAME
    truth.child_frame_id = BODY_FRAME
    truth.pose.pose.orientation.w = 1.0
    fin = JointState()
    fin.header.frame_id = BODY_FRAME
    fin.name = ['stern_plane']
    fin.position = [0.0]
    return depth, imu, truth, fin


class RelayNode(Node):
    """Common part: a step budget and a `done` time."""

    def __init__(self, name: str, steps: int, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.last_stamp_ns = steps * PERIOD_NS
        self.done_at: float | None = None

    def _finish(self) -> None:
        if self.done_at is None:
            self.done_at = time.monotonic()

    def _relay(self, msg) -> None:
        """Publish `out` with the stamp of the message that arrived (hops b and c)."""
        self.out.header.stamp = msg.header.stamp
        self.pub.publish(self.out)
        if stamp_to_ns(msg.header.stamp) >= self.last_stamp_ns:
            self._finish()


class HopA(RelayNode):
    """Publishes the sim's five messages per step and waits for the matching reply."""

    def __init__(self, steps: int, min_subscribers: int = 1, **kwargs) -> None:
        super().__init__('relay_a', steps, **kwargs)
        self.min_subscribers = min_subscribers
        self.step = 0
        self.clock_msg = ClockMsg()
        self.depth, self.imu, self.truth, self.fin = sim_messages()
        self.depth.point.z = 1.0
        self.clock_pub = self.create_publisher(ClockMsg, '/clock', SUITE_QOS)
        self.depth_pub = self.create_publisher(PointStamped, 'depth', SUITE_QOS)
        self.imu_pub = self.create_publisher(Imu, 'imu', SUITE_QOS)
        self.truth_pub = self.create_publisher(Odometry, 'ground_truth', SUITE_QOS)
        self.fin_pub = self.create_publisher(JointState, 'stern_plane', SUITE_QOS)
        self.create_subscription(JointState, 'stern_plane_cmd', self._on_reply, SUITE_QOS)
        self._messages = [(self.clock_pub, self.clock_msg), (self.depth_pub, self.depth),
                          (self.imu_pub, self.imu), (self.truth_pub, self.truth),
                          (self.fin_pub, self.fin)]
        self._last_sent = 0.0
        self._publish()
        self.create_timer(_WATCHDOG_PERIOD, self._watchdog,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _publish(self) -> None:
        stamp_ns = self.step * PERIOD_NS
        self.stamp_ns = stamp_ns
        _set_stamp(self.clock_msg.clock, stamp_ns)
        for message in (self.depth, self.imu, self.truth, self.fin):
            _set_stamp(message.header.stamp, stamp_ns)
        self._send()

    def _send(self) -> None:
        for publisher, message in self._messages:
            publisher.publish(message)
        self._last_sent = time.monotonic()

    def _on_reply(self, msg: JointState) -> None:
        if self.done_at is not None or stamp_to_ns(msg.header.stamp) != self.stamp_ns:
            return
        if self.step == 0 and self.truth_pub.get_subscription_count() < self.min_subscribers:
            return
        self.step += 1
        self._publish()
        if self.stamp_ns >= self.last_stamp_ns:
            self._finish()                 # as the sim at end_time: the last sample is out

    def _watchdog(self) -> None:
        if self.done_at is None and time.monotonic() - self._last_sent > _REPUBLISH_AFTER:
            self._send()


@dataclass
class RelayTicks:
    """Hop a's count of its ticks and overruns, under the names of auv_sim's schedule."""

    step: int = 0
    overruns: int = 0


class RealtimeHopA(Node):
    """Real time: the sim's four messages on a wall-clock timer, latency of the answers (the
    sim's CommandTiming) and overruns (as the sim counts them)."""

    def __init__(self, realtime_input_qos: bool = False, **kwargs) -> None:
        super().__init__('relay_a', **kwargs)
        self.period = PERIOD_NS * 1e-9
        self.schedule = RelayTicks()
        self.command_timing = CommandTiming()
        self._previous_tick_ns: int | None = None
        self.depth, self.imu, self.truth, self.fin = sim_messages()
        self._messages = [
            (self.create_publisher(PointStamped, 'depth', SUITE_QOS), self.depth),
            (self.create_publisher(Imu, 'imu', SUITE_QOS), self.imu),
            (self.create_publisher(Odometry, 'ground_truth', SUITE_QOS), self.truth),
            (self.create_publisher(JointState, 'stern_plane', SUITE_QOS), self.fin)]
        self.create_subscription(JointState, 'stern_plane_cmd', self._on_reply,
                                 _input_qos(realtime_input_qos))
        self.create_timer(self.period, self._tick)

    def _tick(self) -> None:
        now_ns = time.monotonic_ns()
        if self._previous_tick_ns is not None:
            if now_ns - self._previous_tick_ns > OVERRUN_PERIODS * PERIOD_NS:
                self.schedule.overruns += 1
            self.command_timing.on_period_end()
            self.schedule.step += 1
        self._previous_tick_ns = now_ns
        stamp_ns = self.get_clock().now().nanoseconds
        for publisher, message in self._messages:
            _set_stamp(message.header.stamp, stamp_ns)
            publisher.publish(message)

    def _on_reply(self, msg: JointState) -> None:
        self.command_timing.on_command(stamp_to_ns(msg.header.stamp),
                                       self.get_clock().now().nanoseconds)

    def report(self) -> None:
        percentiles = self.command_timing.latency_percentiles_ms()
        if percentiles is not None:
            self.get_logger().info(
                f'reply latency p50 {percentiles[0]:.2f} ms, p99 {percentiles[1]:.2f} ms; '
                f'periods without a reply {self.command_timing.periods_without_command}, '
                f'overruns {self.schedule.overruns}')


class HopB(RelayNode):
    """depth (PointStamped) -> state_estimate (Odometry), same stamp."""

    def __init__(self, steps: int, bare: bool, realtime_input_qos: bool = False,
                 **kwargs) -> None:
        super().__init__('relay_b', steps, **kwargs)
        qos = _input_qos(realtime_input_qos)
        self.out = Odometry()
        self.out.header.frame_id = WORLD_FRAME
        self.out.child_frame_id = BODY_FRAME
        self.out.pose.pose.orientation.w = 1.0
        self.pub = self.create_publisher(Odometry, 'state_estimate', SUITE_QOS)
        self.create_subscription(PointStamped, 'depth', self._relay, qos)
        if not bare:
            self.create_subscription(Imu, 'imu', _ignore, qos)
            self.create_subscription(JointState, 'stern_plane_cmd', _ignore, qos)


class HopC(RelayNode):
    """state_estimate (Odometry) -> stern_plane_cmd (JointState), same stamp."""

    def __init__(self, steps: int, bare: bool, realtime_input_qos: bool = False,
                 **kwargs) -> None:
        super().__init__('relay_c', steps, **kwargs)
        self.out = JointState()
        self.out.header.frame_id = BODY_FRAME
        self.out.name = ['stern_plane']
        self.out.position = [0.0]
        self.pub = self.create_publisher(JointState, 'stern_plane_cmd', SUITE_QOS)
        self.create_subscription(Odometry, 'state_estimate', self._relay,
                                 _input_qos(realtime_input_qos))
        if not bare:
            self.create_subscription(PointStamped, 'depth_setpoint', _ignore, SUITE_QOS)


def _input_qos(realtime_input_qos: bool):
    """The QoS of a relayed subscription: the suite's real-time input QoS, or SUITE_QOS."""
    return input_qos(False) if realtime_input_qos else SUITE_QOS


def _ignore(msg) -> None:
    """A subscription of the suite's topology whose data the relay does not need."""


def make_node(role: str, steps: int, bare: bool, realtime: bool = False,
              min_subscribers: int = 1, realtime_input_qos: bool = False, **kwargs) -> Node:
    """The node of `role`; kwargs (context, namespace) go to rclpy's Node."""
    if role == 'a':
        return RealtimeHopA(realtime_input_qos, **kwargs) if realtime \
            else HopA(steps, min_subscribers, **kwargs)
    if realtime:
        steps = 2 ** 62 // PERIOD_NS                  # stamps are wall-clock times: no end
    # In lockstep the suite's observer and controller run on sim time: rclpy then subscribes
    # /clock.
    overrides = [] if bare or realtime else [Parameter('use_sim_time', value=True)]
    factory = HopB if role == 'b' else HopC
    return factory(steps, bare, realtime_input_qos, parameter_overrides=overrides, **kwargs)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    own = rclpy.utilities.remove_ros_args(argv)[1:]
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('role', choices=['a', 'b', 'c'])
    parser.add_argument('--steps', type=int, default=6000,
                        help='last step (stamp steps * 10 ms); default 6000')
    parser.add_argument('--bare', action='store_true',
                        help='only the relayed subscriptions (no suite-like extras)')
    parser.add_argument('--min-subscribers', type=int, default=1,
                        help='a: stay at step 0 until ground_truth has this many subscribers')
    parser.add_argument('--executor', choices=['single', 'events'], default='single',
                        help='SingleThreadedExecutor (as the suite) or, as an experiment, '
                             'rclpy.experimental.EventsExecutor')
    parser.add_argument('--realtime', action='store_true',
                        help='a: 100 Hz wall-clock timer, latency recorded; b, c: no sim time')
    parser.add_argument('--realtime-input-qos', action='store_true',
                        help='with --realtime: b and c subscribe best effort, keep-last 1, as '
                             "the suite's real-time observer and controller")
    args = parser.parse_args(own)
    rclpy.init(args=argv)        # default signal handlers: SIGINT wakes the wait set
    node = None
    try:
        node = make_node(args.role, args.steps, args.bare, args.realtime, args.min_subscribers,
                         args.realtime_input_qos and args.realtime)
        executor = SingleThreadedExecutor() if args.executor == 'single' else EventsExecutor()
        executor.add_node(node)
        # spin_once() as spin() does; EventsExecutor (rclpy 7.1) needs a timeout to run timers.
        timeout = None if args.executor == 'single' else 0.1
        while getattr(node, 'done_at', None) is None:
            executor.spin_once(timeout_sec=timeout)
        while time.monotonic() - node.done_at < _DRAIN:
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if isinstance(node, RealtimeHopA):
                node.report()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
