"""BagRecorder: an rclpy node that records the suite's topics into a rosbag2 MCAP bag.

Subscriptions are raw (the CDR bytes as they arrived, never deserialized), reliable,
keep-last 1000, volatile (which matches volatile and transient-local publishers). They exist
from construction on, before any publisher, so a lockstep sim waiting for subscribers counts
the recorder. A topic's channel is written with its first message, with the QoS its
publishers offer."""

from __future__ import annotations

import shutil
import struct
from dataclasses import dataclass
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from auv_bag.bagfile import DEFAULT_CHUNK_SIZE, BagError, BagWriter, check_output
from auv_bag.definitions import HEADER_FIRST, SUITE_TOPICS, message_class
from auv_bag.metadata import qos_to_dict

RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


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


class BagRecorder(Node):
    """Records `topics` (default: every suite topic) into the bag directory `output`."""

    def __init__(self, output: str | Path, topics: list[str] | None = None,
                 compression: str = 'zstd', chunk_size: int = DEFAULT_CHUNK_SIZE,
                 max_bag_size: int = 0, max_bag_duration: float = 0.0,
                 name: str = 'auv_bag_recorder', **kwargs) -> None:
        keys = [suite_topic(t) for t in topics] if topics else list(SUITE_TOPICS)
        keys = list(dict.fromkeys(keys))
        check_output(Path(output))
        super().__init__(name, **kwargs)
        self.writer = BagWriter(Path(output), compression, chunk_size, max_bag_size,
                                max_bag_duration)
        self.counts: dict[str, TopicCounts] = {}
        self.error: str | None = None
        self._types: dict[str, str] = {}
        try:
            for key in keys:
                resolved = self.resolve_topic_name(key)
                self._types[resolved] = SUITE_TOPICS[key]
                self.counts[resolved] = TopicCounts()
                self.create_subscription(message_class(SUITE_TOPICS[key]), resolved,
                                         self._callback(resolved), RECORD_QOS, raw=True)
        except Exception:
            self.writer.closed = True
            shutil.rmtree(self.writer.path, ignore_errors=True)
            raise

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

        def on_message(data: bytes) -> None:
            receive_ns = self.get_clock().now().nanoseconds
            counts.received += 1
            if self.writer.closed or self.error is not None:
                return
            publish_ns = header_stamp_ns(data) if stamped else None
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

    def report(self) -> None:
        """Shutdown hook (as auv_tools.ros_main.run_node calls it): close and log the counts."""
        self.get_logger().info(self.close())

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()
