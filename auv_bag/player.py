"""BagPlayer: an rclpy node that republishes a rosbag2 MCAP bag (a directory or a bare .mcap)
with its recorded timing (scheduled by log_time), as raw CDR bytes.

Publishers are created with the type named by each channel's schema (`pkg/msg/Type`) and the
QoS the channel's `offered_qos_profiles` metadata records (reliability, durability; depth from
the metadata, 1000 if 0 or unknown); without that metadata, reliable volatile keep-last 1000.
Playback runs on a thread of its own (`start()`, `wait()`, `stop()`), so the node can sit in
any executor beside the subscribers it feeds. The messages are not held in memory: each pass
streams them from the files (`BagMessages`), decoded a bounded number ahead on a reader
thread."""

from __future__ import annotations

import heapq
import itertools
import math
import queue
import threading
import time
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import yaml
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from auv_bag.bag_info import mcap_files
from auv_bag.bagfile import BagError
from auv_bag.definitions import message_class
from auv_bag.scan import ScanResult, iter_chunks, scan

DEFAULT_DEPTH = 1000
# Messages the playback thread's reader may decode ahead of the schedule: a 768 KiB chunk
# (~2500 thesis messages) takes 15-100 ms to decompress and parse on the 2-core machine, which
# would otherwise delay the messages after each chunk boundary.
READ_AHEAD = 4096
CLOCK_TOPIC = '/clock'
DRAIN_TIMEOUT = 2.0       # s the CLI waits for the last messages to be acknowledged
# rmw enum values, as older rosbag2 versions (and rosbags' v8 writer) store them.
_RELIABILITY = {1: 'reliable', 2: 'best_effort'}
_DURABILITY = {1: 'transient_local', 2: 'volatile'}


@dataclass
class BagTopic:
    name: str
    type: str
    qos_profiles: list[dict]


@dataclass
class BagMessage:
    topic: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass(frozen=True)
class _BagFile:
    """What the scan of one .mcap file found, for re-reading it."""

    path: Path
    names: dict[int, str]              # channel id -> topic, of the playable channels
    counts: dict[int, int]             # messages per playable channel
    unit_starts: tuple[int, ...]       # ScanResult.unit_starts


class BagMessages:
    """The messages of a bag's playable channels (CDR, with a schema), merged over its files in
    log_time order, ties in file order (files in index order), optionally only some topics and
    from a log time on: a lazy view that streams the files again each time it is iterated.

    The merge is bounded: a message is held back only while a later chunk (in file order, over
    the files) starts before it, so memory stays at about one chunk for a bag recorded in time
    order (messages logged in arrival order), and reaches the whole bag only if every chunk
    overlaps a later one."""

    def __init__(self, files: Iterable[_BagFile] = (), topics: Iterable[str] | None = None,
                 first: int | None = None) -> None:
        self._files = tuple(files)
        self._topics = None if topics is None else frozenset(topics)
        self._first = first
        self._count: int | None = None

    def select(self, topics: Iterable[str], first: int) -> 'BagMessages':
        """The messages of `topics` logged at or after `first` (ns)."""
        return BagMessages(self._files, topics, first)

    def _wanted(self, topic: str | None) -> bool:
        return topic is not None and (self._topics is None or topic in self._topics)

    def __iter__(self) -> Iterator[BagMessage]:
        starts = [start for file in self._files for start in file.unit_starts]
        later = list(itertools.accumulate(reversed(starts[1:] + [math.inf]), min))[::-1]
        first = -math.inf if self._first is None else self._first
        heap: list[tuple[int, int, BagMessage]] = []
        order = itertools.count()
        base = 0
        for file in self._files:
            with closing(iter_chunks(ScanResult(file.path))) as units:
                # zip stops at the units the scan saw (a file still being written may have more).
                for unit, bound in zip(units, later[base:base + len(file.unit_starts)]):
                    for m in unit:
                        topic = file.names.get(m.channel_id)
                        if self._wanted(topic) and m.log_time >= first:
                            heapq.heappush(heap, (m.log_time, next(order), BagMessage(
                                topic, m.log_time, m.publish_time, m.data)))
                    while heap and heap[0][0] <= bound:
                        yield heapq.heappop(heap)[2]
            base += len(file.unit_starts)
        while heap:
            yield heapq.heappop(heap)[2]

    def __len__(self) -> int:
        if self._count is None:
            earliest = min((s for file in self._files for s in file.unit_starts), default=0)
            if self._first is None or self._first <= earliest:   # from the scan's counts
                self._count = sum(count for file in self._files
                                  for channel_id, count in file.counts.items()
                                  if self._wanted(file.names[channel_id]))
            else:
                self._count = sum(1 for _ in self)
        return self._count

    def __bool__(self) -> bool:
        return len(self) > 0

    def first_log_time(self) -> int | None:
        """The log time of the first message, None if there is none."""
        with closing(iter(self)) as messages:
            message = next(messages, None)
        return None if message is None else message.log_time


@dataclass
class BagData:
    """Every salvageable message of a bag, merged over its files in log_time order
    (`messages` streams them from the files each time it is iterated)."""

    topics: dict[str, BagTopic] = field(default_factory=dict)
    messages: BagMessages = field(default_factory=BagMessages)
    problems: list[str] = field(default_factory=list)


def parse_qos_profiles(text: str | None) -> list[dict]:
    """The `offered_qos_profiles` channel metadata (a YAML list); [] if absent or unreadable."""
    if not text:
        return []
    try:
        profiles = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    return [p for p in profiles if isinstance(p, dict)] if isinstance(profiles, list) else []


def read_bag(path: str | Path) -> BagData:
    """Scan a bag directory's .mcap files (or one bare .mcap) with the salvaging scanner:
    topics and problems now, the messages streamed when `messages` is iterated."""
    bag = BagData()
    files = []
    for file in mcap_files(Path(path)):
        result = scan(file)
        bag.problems += [f'{file.name}: {p}' for p in result.problems]
        names: dict[int, str] = {}
        for channel in result.channels.values():
            schema = result.schemas.get(channel.schema_id)
            if schema is None or channel.message_encoding != 'cdr':
                continue
            names[channel.id] = channel.topic
            bag.topics.setdefault(channel.topic, BagTopic(
                channel.topic, schema.name,
                parse_qos_profiles(channel.metadata.get('offered_qos_profiles'))))
        counts = {channel_id: n for channel_id, n in result.counts.items() if channel_id in names}
        files.append(_BagFile(file, names, counts, tuple(result.unit_starts)))
    bag.messages = BagMessages(files)
    return bag


def _read_ahead(messages: Iterable[BagMessage], depth: int) -> Iterator[BagMessage]:
    """`messages`, read on a thread of its own at most `depth` messages ahead; closing this
    generator stops that thread (within one chunk's decoding) and closes the files."""
    items: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    end = object()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                items.put(item, timeout=0.1)
                return True
            except queue.Full:
                pass
        return False

    def read() -> None:
        try:
            with closing(iter(messages)) as source:
                for message in source:
                    if not put(message):
                        return
            put(end)
        except BaseException as exc:      # re-raised in the playback thread
            put(exc)

    reader = threading.Thread(target=read, name='auv_bag_read', daemon=True)
    reader.start()
    try:
        while (item := items.get()) is not end:
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        reader.join()


def _policy(value, names: dict[int, str]) -> str:
    if isinstance(value, int):
        return names.get(value, '')
    return str(value or '').lower()


def playback_qos(profiles: list[dict]) -> QoSProfile:
    """The publisher QoS for a topic: the recorded reliability and durability when every
    recorded publisher offered the same; else reliable, volatile. Keep-last, depth from the
    metadata (1000 if 0 or unknown)."""
    reliability = {_policy(p.get('reliability'), _RELIABILITY) for p in profiles}
    durability = {_policy(p.get('durability'), _DURABILITY) for p in profiles}
    depths = [p.get('depth') for p in profiles if isinstance(p.get('depth'), int)]
    depth = max(depths, default=0) or DEFAULT_DEPTH
    best_effort = reliability == {'best_effort'}
    transient = durability == {'transient_local'}
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


def _absolute(name: str) -> str:
    return '/' + name.lstrip('/')


def parse_remaps(items: list[str] | None) -> dict[str, str]:
    """['from:=to', ...] as {'/from': '/to'}; BagError on a malformed item."""
    remaps = {}
    for item in items or []:
        source, sep, target = item.partition(':=')
        if not sep or not source or not target:
            raise BagError(f'remap {item!r}: expected from:=to')
        remaps[_absolute(source)] = _absolute(target)
    return remaps


class BagPlayer(Node):
    """Republishes `bag`; `start()` begins playback, `wait()` blocks until it ends.

    `clock_rate` > 0 publishes /clock (the bag's log time at the playback position) at that
    many Hz of wall time, and the recorded /clock topic is then not replayed."""

    def __init__(self, bag: str | Path, rate: float = 1.0, loop: bool = False,
                 topics: list[str] | None = None, remaps: dict[str, str] | None = None,
                 start_offset: float = 0.0, clock_rate: float = 0.0,
                 name: str = 'auv_bag_player', **kwargs) -> None:
        if not rate > 0.0:
            raise BagError('--rate must be positive')
        if start_offset < 0.0 or clock_rate < 0.0:
            raise BagError('--start-offset and --clock must not be negative')
        data = read_bag(bag)
        super().__init__(name, **kwargs)
        self.rate = float(rate)
        self.loop = loop
        self.clock_rate = float(clock_rate)
        self.problems = data.problems
        self.skipped: dict[str, str] = {}
        wanted = {_absolute(t) for t in topics} if topics else None
        remaps = {_absolute(k): _absolute(v) for k, v in (remaps or {}).items()}
        unknown = sorted((wanted or set()) - {_absolute(t) for t in data.topics})
        if unknown:
            raise BagError(f'topics not in the bag: {", ".join(unknown)}')
        self.publishers_by_topic = {}
        for topic in data.topics.values():
            key = _absolute(topic.name)
            if wanted is not None and key not in wanted:
                continue
            if self.clock_rate and key == CLOCK_TOPIC:
                self.skipped[topic.name] = '--clock publishes /clock'
                continue
            try:
                cls = message_class(topic.type)
            except (ImportError, AttributeError, ValueError) as exc:
                self.skipped[topic.name] = f'type {topic.type} not importable ({exc})'
                continue
            self.publishers_by_topic[topic.name] = self.create_publisher(
                cls, remaps.get(key, key), playback_qos(topic.qos_profiles))
        self.bag_start = data.messages.first_log_time() or 0
        self.first = self.bag_start + int(start_offset * 1e9)
        self.messages = data.messages.select(self.publishers_by_topic, self.first)
        self.clock_pub = (self.create_publisher(Clock, CLOCK_TOPIC, 10)
                          if self.clock_rate else None)
        self.published = 0
        # (log_time, wall time offset from the schedule in s) of each message of the last pass.
        self.lateness: list[tuple[int, float]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    @property
    def done(self) -> bool:
        return self._thread is not None and not self._thread.is_alive()

    def wait_for_subscribers(self, count: int = 1, timeout: float = 10.0) -> bool:
        """Wait until every publisher has `count` matched subscriptions (discovery)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() >= count
                   for p in self.publishers_by_topic.values()):
                return True
            time.sleep(0.01)
        return False

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name='auv_bag_play', daemon=True)
        self._thread.start()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until playback ends (True) or `timeout` passes (False)."""
        if self._thread is not None:
            self._thread.join(timeout)
        return self.done

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def drain(self, timeout: float = DRAIN_TIMEOUT) -> bool:
        """Wait up to `timeout` s in all for every reliable publisher's messages to be
        acknowledged by their subscribers, so that the last messages are not lost when the
        process exits right after publishing them (on a loaded machine they may still be in
        flight); True if all were."""
        deadline = time.monotonic() + timeout
        publishers = [*self.publishers_by_topic.values(),
                      *([self.clock_pub] if self.clock_pub is not None else [])]
        return all(publisher.wait_for_all_acked(Duration(
            seconds=max(0.0, deadline - time.monotonic()))) for publisher in publishers)

    def _publish_clock(self, bag_ns: int) -> None:
        bag_ns = max(bag_ns, self._last_clock)         # never backwards within a pass
        self._last_clock = bag_ns
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(bag_ns, 1_000_000_000)
        self.clock_pub.publish(msg)

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._play_once()
                if not self.loop or not self.messages:
                    break
        except BaseException as exc:     # reported by the caller; the thread must not vanish
            self.error = exc

    def _play_once(self) -> None:
        self.lateness = []
        self._last_clock = 0
        with closing(_read_ahead(self.messages, READ_AHEAD)) as messages:
            first = next(messages, None)          # the first chunk is read before the clock
            if first is not None:
                self._schedule(itertools.chain([first], messages))

    def _schedule(self, messages: Iterator[BagMessage]) -> None:
        start_wall = time.monotonic()
        period = 1.0 / self.clock_rate if self.clock_rate else None
        next_clock = start_wall

        def bag_time(wall: float) -> int:
            return self.first + int((wall - start_wall) * self.rate * 1e9)
        for message in messages:
            due = start_wall + (message.log_time - self.first) * 1e-9 / self.rate
            while True:
                now = time.monotonic()
                if period is not None and next_clock <= min(now, due):
                    self._publish_clock(min(bag_time(next_clock), message.log_time))
                    next_clock += period
                    continue
                if now >= due:
                    break
                wake = due if period is None else min(due, next_clock)
                if self._stop.wait(max(0.0, wake - now)):
                    return
            if period is not None:
                self._publish_clock(message.log_time)
            self.publishers_by_topic[message.topic].publish(message.data)
            self.lateness.append((message.log_time, time.monotonic() - due))
            self.published += 1

    def summary(self) -> str:
        lines = [f'played {self.published} messages on {len(self.publishers_by_topic)} '
                 f'topic(s) at rate {self.rate:g}']
        lines += [f'  skipped {topic}: {why}' for topic, why in self.skipped.items()]
        lines += [f'  salvage: {p}' for p in self.problems]
        return '\n'.join(lines)

    def destroy_node(self) -> None:
        self.stop()
        super().destroy_node()
