"""`auv_bag play`: a bag written by rosbags' own rosbag2 MCAP writer is republished by BagPlayer
in-process and received with its values and its timing; --rate, --topics, --remap.

Timing tolerance: each message's receive time (test subscriber, same executor), relative to
the first one, against the schedule (log_time offset / rate): the median error must be < 20 ms
(2 sample periods at 100 Hz) and the median inter-arrival interval within 2 ms of the recorded
one. Measured on the idle 2-core machine: median 0.7 ms, 95th percentile 0.8 ms; with the two
cores busy with other runs, single stalls of up to ~130 ms occur (the player then catches up),
so neither the tail nor absolute wall-clock latency is asserted."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, \
    QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from auv_bag import player as player_module
from auv_bag.player import BagPlayer, parse_qos_profiles, playback_qos
from auv_tools.inprocess import loop

pytestmark = pytest.mark.ros
COUNT = 200
PERIOD_NS = 10_000_000                 # 100 Hz
T0 = 1_700_000_000_000_000_000
MEDIAN_TOLERANCE = 0.020
INTERVAL_TOLERANCE = 0.002
FOREVER = QosTime(sec=9223372036, nsec=854775807)


@pytest.fixture(scope='module')
def rosbags_bag(tmp_path_factory):
    """A rosbags-written MCAP bag: /depth (z = 0.01 i) and /stern_plane_cmd (position i),
    both at 100 Hz from T0, the commands 5 ms after the depths."""
    path = tmp_path_factory.mktemp('play') / 'foreign'
    store = get_typestore(Stores.ROS2_JAZZY)
    point, joint = store.types['geometry_msgs/msg/PointStamped'], \
        store.types['sensor_msgs/msg/JointState']
    header, stamp = store.types['std_msgs/msg/Header'], \
        store.types['builtin_interfaces/msg/Time']
    vector = store.types['geometry_msgs/msg/Point']
    qos = Qos(QosHistory.KEEP_LAST, 0, QosReliability.RELIABLE, QosDurability.VOLATILE,
              FOREVER, FOREVER, QosLiveliness.AUTOMATIC, FOREVER, False)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        depth = writer.add_connection('/depth', point.__msgtype__, typestore=store,
                                      offered_qos_profiles=[qos])
        command = writer.add_connection('/stern_plane_cmd', joint.__msgtype__,
                                        typestore=store, offered_qos_profiles=[qos])
        for i in range(COUNT):
            t = T0 + i * PERIOD_NS
            head = header(stamp=stamp(sec=t // 10**9, nanosec=t % 10**9), frame_id='odom_ned')
            writer.write(depth, t, store.serialize_cdr(
                point(header=head, point=vector(x=0.0, y=0.0, z=0.01 * i)), point.__msgtype__))
            writer.write(command, t + PERIOD_NS // 2, store.serialize_cdr(
                joint(header=head, name=['stern_plane'], position=np.array([float(i)]),
                      velocity=np.array([], dtype=float), effort=np.array([], dtype=float)),
                joint.__msgtype__))
    return path


def play(bag, listen=('depth', 'stern_plane_cmd'), **kwargs):
    """Play in-process; returns {topic: [(receive monotonic time, msg)]} and the player."""
    received: dict[str, list] = {t: [] for t in listen}
    with loop() as harness:
        sink = harness.add(Node, node_name='sink')
        subscriptions = []
        for topic in listen:
            cls = PointStamped if 'depth' in topic else JointState
            subscriptions.append(sink.create_subscription(
                cls, topic, lambda msg, t=topic: received[t].append((time.monotonic(), msg)),
                1000))
        player = harness.add(BagPlayer, bag=bag, **kwargs)
        assert player.wait_for_subscribers(1, timeout=10.0)
        # The reverse discovery as well: each sink subscription on a played topic has matched.
        played = {p.topic_name for p in player.publishers_by_topic.values()}
        harness.spin_until(lambda: all(s.get_publisher_count() >= 1 for s in subscriptions
                                       if s.topic_name in played), wall_timeout=10.0)
        player.start()
        harness.spin_until(lambda: player.done, wall_timeout=30.0)
        expected = len(player.messages)
        harness.spin_until(lambda: sum(map(len, received.values())) >= expected,
                           wall_timeout=5.0)
        player.stop()
        assert player.error is None
    return received, player


def schedule_error(times: list[float], offsets_ns: list[int], rate: float) -> np.ndarray:
    actual = np.array(times) - times[0]
    wanted = (np.array(offsets_ns) - offsets_ns[0]) * 1e-9 / rate
    return np.abs(actual - wanted)


def test_qos_from_metadata(rosbags_bag):
    text = (rosbags_bag / 'metadata.yaml').read_text()
    assert 'offered_qos_profiles' in text
    profile = playback_qos(parse_qos_profiles(
        '- {history: keep_last, depth: 0, reliability: best_effort, durability: '
        'transient_local}'))
    assert profile.depth == 1000
    assert profile.reliability.name == 'BEST_EFFORT'
    assert profile.durability.name == 'TRANSIENT_LOCAL'
    assert playback_qos([]).reliability.name == 'RELIABLE'
    assert playback_qos([{'reliability': 2, 'durability': 1, 'depth': 7}]).depth == 7


def test_values_and_timing(rosbags_bag):
    received, player = play(rosbags_bag)
    depths, commands = received['depth'], received['stern_plane_cmd']
    assert len(depths) == len(commands) == COUNT
    for i, (_, msg) in enumerate(depths):
        assert msg.point.z == 0.01 * i
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == T0 + i * PERIOD_NS
    assert [list(m.position) for _, m in commands] == [[float(i)] for i in range(COUNT)]
    merged = sorted([(t, (T0 + i * PERIOD_NS)) for i, (t, _) in enumerate(depths)]
                    + [(t, T0 + i * PERIOD_NS + PERIOD_NS // 2)
                       for i, (t, _) in enumerate(commands)])
    error = schedule_error([t for t, _ in merged], [o for _, o in merged], 1.0)
    p95, median = np.percentile(error, 95), np.median(error)
    print(f'schedule error: median {median * 1e3:.2f} ms, p95 {p95 * 1e3:.2f} ms, '
          f'max {error.max() * 1e3:.2f} ms')
    assert median < MEDIAN_TOLERANCE
    assert np.median(np.diff([t for t, _ in depths])) == pytest.approx(
        PERIOD_NS * 1e-9, abs=INTERVAL_TOLERANCE)
    duration = depths[-1][0] - depths[0][0]
    assert duration == pytest.approx((COUNT - 1) * PERIOD_NS * 1e-9, abs=0.25)


def test_rate_topics_remap(rosbags_bag):
    """--rate 2 halves the duration, --topics drops the commands, the remap renames depth."""
    received, player = play(rosbags_bag, listen=('renamed_depth', 'depth', 'stern_plane_cmd'),
                            rate=2.0, topics=['depth'], remaps={'depth': 'renamed_depth'})
    assert received['depth'] == [] and received['stern_plane_cmd'] == []
    renamed = received['renamed_depth']
    assert [m.point.z for _, m in renamed] == [0.01 * i for i in range(COUNT)]
    duration = renamed[-1][0] - renamed[0][0]
    assert duration == pytest.approx((COUNT - 1) * PERIOD_NS * 1e-9 / 2.0, abs=0.25)
    error = schedule_error([t for t, _ in renamed],
                           [T0 + i * PERIOD_NS for i in range(COUNT)], 2.0)
    assert np.median(error) < MEDIAN_TOLERANCE
    assert np.median(np.diff([t for t, _ in renamed])) == pytest.approx(
        PERIOD_NS * 1e-9 / 2.0, abs=INTERVAL_TOLERANCE)


def test_cli_plays_bare_mcap_with_clock(rosbags_bag):
    """The CLI verb on the bare .mcap file, --start-offset and --clock, as a subprocess."""
    mcap = next(rosbags_bag.glob('*.mcap'))
    received: list = []
    clocks: list = []
    with loop() as harness:
        sink = harness.add(Node, node_name='cli_sink')
        sink.create_subscription(PointStamped, 'depth', received.append, 1000)
        sink.create_subscription(Clock, '/clock', clocks.append, 1000)
        process = subprocess.Popen(
            [sys.executable, '-m', 'auv_bag.cli', 'play', str(mcap), '--topics', 'depth',
             '--start-offset', '1.0', '--rate', '4', '--clock', '--wait-for-subscribers', '1'],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            harness.spin_until(lambda: process.poll() is not None, wall_timeout=30.0)
            harness.spin_until(lambda: len(received) >= COUNT // 2, wall_timeout=5.0)
        finally:
            if process.poll() is None:
                process.kill()
        output = process.stdout.read()
    assert process.returncode == 0, output
    assert 'played 100 messages on 1 topic(s)' in output
    expected = [round(0.01 * i, 9) for i in range(100, COUNT)]
    assert [round(m.point.z, 9) for m in received] == expected
    times = [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks]
    assert times == sorted(times) and len(times) > 20
    assert T0 + 10**9 <= times[0] and times[-1] == T0 + (COUNT - 1) * PERIOD_NS


def test_stop_during_a_looping_playback_ends_its_reader(rosbags_bag, monkeypatch):
    """The messages are streamed by a reader thread, a few ahead (fewer than the bag holds, so
    it is waiting on the playback): stop() in the middle of a looping playback ends the
    playback and that reader (no thread, no open file left behind)."""
    monkeypatch.setattr(player_module, 'READ_AHEAD', 8)
    received: list = []
    with loop() as harness:
        sink = harness.add(Node, node_name='stop_sink')
        sink.create_subscription(PointStamped, 'depth', received.append, 1000)
        player = harness.add(BagPlayer, bag=rosbags_bag, loop=True, topics=['depth'])
        assert player.wait_for_subscribers(1, timeout=10.0)
        player.start()
        harness.spin_until(lambda: len(received) >= 10, wall_timeout=10.0)
        assert not player.done                  # looping: it only ends when stopped
        player.stop()
        assert player.done and player.error is None
    assert [t for t in threading.enumerate() if t.name == 'auv_bag_read'] == []
