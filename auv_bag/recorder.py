"""BagRecorder: an rclpy node that records the suite's topics into a rosbag2 MCAP bag.

Subscriptions are raw (the CDR bytes as they arrived, never deserialized), reliable,
keep-last 1000, volatile (which matches volatile and transient-local publishers). They exist
from construction on, before any publisher, so a lockstep sim waiting for subscribers counts
the recorder. A topic's channel is written with its first message, with the QoS its
publishers offer.

DDS matches a publisher that appears after the recorder at some point after it appears, which
on a loaded machine can be seconds later; whatever it publishes before is not recorded. With a
`gate` (a list of topics), the ground_truth subscription is created only once every gate topic
has a matched publisher: a lockstep sim that counts the recorder (`lockstep_min_subscribers`)
then holds t = 0 until the recorder hears every node (the scripts' mechanism, with
`lockstep_start_delay` for the recorder's own ground_truth match).

With `hold` (a list of topics; `auv_bag record --hold-lockstep`), the recorder first subscribes
to the lockstep sim's `lockstep_hold` topic, then to everything else, ground_truth included,
and unsubscribes from `lockstep_hold` once it has received a message on every hold topic and
ground_truth. A lockstep sim does not leave t = 0 while `lockstep_hold` has a subscriber, and
DDS announces a participant's subscriptions in order, so the sim, which counts the recorder on
ground_truth (`lockstep_min_subscribers: 1`), knows of the hold before it counts the recorder.
A received message proves both ends of that topic matched, which a matched count does not (the
publisher may not have matched the recorder yet, or the recorder the publisher): the bag then
starts at the held t = 0 sample on every hold topic, with no delay to tune.

The recorder's progress, per topic the messages received and the newest header stamp, is
published (not recorded) on `~/status` as a diagnostic_msgs/DiagnosticArray, at most every
STATUS_PERIOD s when it changed, transient-local so a late subscriber gets the latest: an
orchestrator (auv_tools.run) sees there that the last messages of a run have reached the bag."""

from __future__ import annotations

import shutil
import struct
from dataclasses import dataclass
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from std_msgs.msg import Empty
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from auv_bag.bagfile import DEFAULT_CHUNK_SIZE, BagError, BagWriter, check_output
from auv_bag.definitions import HEADER_FIRST, SUITE_TOPICS, message_class
from auv_bag.metadata import qos_to_dict
from auv_ros.messages import diagnostic_array, input_events

GATED_TOPIC = 'ground_truth'        # the topic a lockstep sim counts its audience on
# auv_sim_node.node's LOCKSTEP_HOLD_TOPIC and LOCKSTEP_HOLD_QOS (spelled out: the recorder never
# imports the sim; tests/test_recording_start.py compares them).
HOLD_TOPIC = 'lockstep_hold'
HOLD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE)
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
STATUS_TOPIC = '~/status'           # the recorder's progress (auv_tools.run reads it)
STATUS_PERIOD = 0.1                 # s of wall time between status messages, when it changed
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def suite_topic(name: str) -> str:
    """The SUITE_TOPICS key for a requested name ('depth', '/depth', ...); BagError if none."""
    for candidate in (name, name.lstrip('/'), '/' + name.lstrip('/')):
        if candidate in SUITE_TOPICS:
            return candidate
    raise BagError(f'unknown topic {name!r}; the recorder knows: {", ".join(SUITE_TOPICS)}')


def header_stamp_ns(data: bytes) -> int | None:
    """The std_msgs/Header stamp of a CDR message whose first field is a Header."""
    if len(data) < 12:
        return None
    order = '<' if data[1] & 1 else '>'
    sec, nanosec = struct.unpack_from(order + 'iI', data, 4)
    return sec * 1_000_000_000 + nanosec


@dataclass
class TopicCounts:
    received: int = 0
    written: int = 0
    newest_stamp_ns: int = -1       # the newest header stamp received (stamped types)


class BagRecorder(Node):
    """Records `topics` (default: every suite topic) into the bag directory `output`; `gate`
    or `hold` (topics besides ground_truth) make a lockstep sim wait for it at t = 0 (module
    docstring)."""

    def __init__(self, output: str | Path, topics: list[str] | None = None,
                 compression: str = 'zstd', chunk_size: int = DEFAULT_CHUNK_SIZE,
                 max_bag_size: int = 0, max_bag_duration: float = 0.0,
                 name: str = 'auv_bag_recorder', gate: list[str] | None = None,
                 hold: list[str] | None = None, **kwargs) -> None:
        keys = [suite_topic(t) for t in topics] if topics else list(SUITE_TOPICS)
        keys = list(dict.fromkeys(keys))
        gate_keys = list(dict.fromkeys(suite_topic(t) for t in gate or []))
        if gate_keys:
            missing = [k for k in [GATED_TOPIC, *gate_keys] if k not in keys]
            if missing:
                raise BagError(f'--lockstep-gate needs {", ".join(missing)} among the '
                               'recorded topics')
            if GATED_TOPIC in gate_keys:
                raise BagError(f'--lockstep-gate: {GATED_TOPIC} is the topic the gate holds; '
                               'list the others')
        hold_keys = list(dict.fromkeys(suite_topic(t) for t in [GATED_TOPIC, *hold])) \
            if hold is not None else []
        if hold_keys:
            if gate_keys:
                raise BagError('--hold-lockstep and --lockstep-gate: choose one')
            missing = [k for k in hold_keys if k not in keys]
            if missing:
                raise BagError(f'--hold-lockstep needs {", ".join(missing)} among the '
                               'recorded topics')
        check_output(Path(output))
        super().__init__(name, **kwargs)
        self.writer = BagWriter(Path(output), compression, chunk_size, max_bag_size,
                                max_bag_duration)
        self.counts: dict[str, TopicCounts] = {}
        self.error: str | None = None
        self._types: dict[str, str] = {}
        self._topic_subscriptions: dict[str, object] = {}
        # Before any other subscription (the module docstring says why).
        self._hold_sub = self.create_subscription(Empty, HOLD_TOPIC, lambda _: None, HOLD_QOS) \
            if hold_keys else None
        self._held = {self.resolve_topic_name(k) for k in hold_keys}   # no message yet
        try:
            for key in keys:
                resolved = self.resolve_topic_name(key)
                self._types[resolved] = SUITE_TOPICS[key]
                self.counts[resolved] = TopicCounts()
                if not (gate_keys and key == GATED_TOPIC):
                    self._subscribe(resolved)
        except Exception:
            self.writer.closed = True
            shutil.rmtree(self.writer.path, ignore_errors=True)
            raise
        self._gate = [self.resolve_topic_name(k) for k in gate_keys]
        # Wall time: with use_sim_time the sim clock stands still until the gate opens.
        self._gate_timer = self.create_timer(
            0.05, self._check_gate, clock=Clock(clock_type=ClockType.STEADY_TIME)) \
            if gate_keys else None
        self._status_changed = True
        self._status_pub = self.create_publisher(DiagnosticArray, STATUS_TOPIC, STATUS_QOS)
        self.create_timer(STATUS_PERIOD, self._publish_status,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _subscribe(self, topic: str) -> None:
        self._topic_subscriptions[topic] = self.create_subscription(
            message_class(self._types[topic]), topic, self._callback(topic), RECORD_QOS,
            raw=True, event_callbacks=input_events(self, topic, RECORD_QOS))

    @property
    def gate_open(self) -> bool:
        return self._gate_timer is None

    @property
    def holding(self) -> bool:
        """Subscribed to lockstep_hold: some hold topic has had no message yet."""
        return self._hold_sub is not None

    def _heard(self, topic: str) -> None:
        """A message on `topic`: let the sim go once every hold topic has had one."""
        self._held.discard(topic)
        if not self._held and self._hold_sub is not None:
            self.destroy_subscription(self._hold_sub)
            self._hold_sub = None
            self.get_logger().info(f'lockstep hold released: a message on every held topic; '
                                   f'the sim may leave t = 0 ({HOLD_TOPIC} unsubscribed)')

    def _check_gate(self) -> None:
        """Open the gate (subscribe to ground_truth) once every gate topic is matched."""
        if all(self._topic_subscriptions[t].get_publisher_count() > 0 for t in self._gate):
            self.destroy_timer(self._gate_timer)
            self._gate_timer = None
            self._subscribe(self.resolve_topic_name(GATED_TOPIC))
            self.get_logger().info(f'gate open: {", ".join(self._gate)} matched; recording '
                                   f'{GATED_TOPIC} too')

    def newest_stamps(self) -> dict[str, int]:
        """The newest header stamp received per topic (-1: none yet)."""
        return {topic: counts.newest_stamp_ns for topic, counts in self.counts.items()}

    def _publish_status(self) -> None:
        """`~/status`: per topic the messages received and the newest stamp, if changed."""
        if not self._status_changed:
            return
        self._status_changed = False
        values: dict[str, object] = {'gate_open': self.gate_open, 'holding': self.holding}
        for topic, counts in self.counts.items():
            values[f'{topic} received'] = counts.received
            values[f'{topic} newest_stamp_ns'] = counts.newest_stamp_ns
        level = DiagnosticStatus.OK if self.error is None else DiagnosticStatus.ERROR
        self._status_pub.publish(diagnostic_array(
            self.get_name(), level, self.error or 'recording', values,
            self.get_clock().now().to_msg()))

    @property
    def path(self) -> Path:
        return self.writer.path

    def _offered_qos(self, topic: str) -> list[dict]:
        infos = self.get_publishers_info_by_topic(topic)
        return [qos_to_dict(info.qos_profile) for info in infos] or [qos_to_dict(RECORD_QOS)]

    def _callback(self, topic: str):
        type_name = self._types[topic]
        stamped = type_name in HEADER_FIRST
        counts = self.counts[topic]
        held = topic in self._held

        def on_message(data: bytes) -> None:
            receive_ns = self.get_clock().now().nanoseconds
            counts.received += 1
            if held:
                self._heard(topic)
            publish_ns = header_stamp_ns(data) if stamped else None
            if publish_ns is not None and publish_ns > counts.newest_stamp_ns:
                counts.newest_stamp_ns = publish_ns
            self._status_changed = True
            if self.writer.closed or self.error is not None:
                return
            try:
                if counts.written == 0:
                    self.writer.add_topic(topic, type_name, self._offered_qos(topic))
                self.writer.write(topic, data, receive_ns,
                                  receive_ns if publish_ns is None else publish_ns)
            except (OSError, BagError) as exc:
                self.error = f'writing {topic} failed: {exc}; recording stopped'
                self.get_logger().error(self.error)
                return
            counts.written += 1
        return on_message

    def summary(self) -> str:
        lines = [f'bag {self.writer.path}: {self.writer.metadata.message_count} messages in '
                 f'{len(self.writer.metadata.files)} file(s)']
        width = max((len(t) for t in self.counts), default=5)
        for topic, counts in self.counts.items():
            lines.append(f'  {topic:<{width}}  received {counts.received:>7}  '
                         f'written {counts.written:>7}')
        if self.error:
            lines.append(f'  error: {self.error}')
        return '\n'.join(lines)

    def close(self) -> str:
        """Finish the bag (metadata.yaml) and return the per-topic counts (idempotent)."""
        if not self.writer.closed:
            try:
                self.writer.close()
            except OSError as exc:
                self.error = f'closing the bag failed: {exc}'
        return self.summary()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()
