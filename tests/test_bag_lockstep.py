"""Record an in-process lockstep run with BagRecorder beside a LoopMonitor, then read the bag
back with two independent readers (mcap + mcap_ros2, rosbags) and compare with the monitor."""

from __future__ import annotations

import math

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_sim_node.parameters import THESIS_SIM
from auv_bag.bag_info import info_text, load
from auv_bag.definitions import SUITE_TOPICS, type_hash
from auv_bag.recorder import BagRecorder
from auv_tools.inprocess import controller_node, lockstep_sim, loop, observer_node
from auv_ros.messages import quaternion_to_pitch, stamp_to_ns
from auv_tools.monitor import LoopMonitor

pytestmark = pytest.mark.ros
DURATION = 3.0
ODOMETRY = 'nav_msgs/msg/Odometry'


@pytest.fixture(scope='module')
def recorded(tmp_path_factory, written_stamps):
    """(bag path, monitor, recorder counts) of one 3 s lockstep run."""
    bag = tmp_path_factory.mktemp('bags') / 'run'
    with loop() as harness:
        recorder = harness.add(BagRecorder, output=bag, chunk_size=16 * 1024,
                               parameter_overrides=[])
        written = written_stamps(recorder)
        monitor = harness.add(LoopMonitor)
        lockstep_sim(harness, DURATION, **THESIS_SIM, lockstep_min_subscribers=2)
        observer_node(harness, observer='luenberger')
        controller_node(harness, **THESIS_CONTROLLER)
        # Until the run is over (the command answering the sample at end_time included) and
        # the recorder has written everything the monitor heard, and the sim's final counters.
        harness.spin_until(lambda: written.complete(DURATION, monitor))
        summary = recorder.close()
        counts = {t: (c.received, c.written) for t, c in recorder.counts.items()}
    return bag, monitor, counts, summary


def test_layout_and_metadata(recorded):
    bag, _, counts, summary = recorded
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'run_0.mcap']
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run_0.mcap']
    assert info['files'][0]['path'] == 'run_0.mcap'
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert {'/depth', '/imu', '/ground_truth', '/stern_plane', '/stern_plane_cmd',
            '/state_estimate', '/clock', '/diagnostics'} <= set(topics)
    assert info['message_count'] == sum(t['message_count'] for t in topics.values())
    assert info['files'][0]['message_count'] == info['message_count']
    for name, topic in topics.items():
        meta = topic['topic_metadata']
        assert meta['serialization_format'] == 'cdr'
        assert meta['type'] == SUITE_TOPICS.get(name.lstrip('/'), SUITE_TOPICS.get(name))
        assert meta['type_description_hash'] == type_hash(meta['type'])
        assert meta['type_description_hash'].startswith('RIHS01_')
        qos = meta['offered_qos_profiles'][0]
        # As rosbag2 records them: discovery carries no history or depth.
        assert qos['reliability'] == 'reliable' and qos['durability'] == 'volatile'
        assert topic['message_count'] == counts[name][1] == counts[name][0]
    assert info['duration']['nanoseconds'] > 0
    assert 'received' in summary and '/ground_truth' in summary


def test_mcap_reader_matches_monitor(recorded):
    bag, monitor, _, _ = recorded
    truth, fins = {}, {}
    with open(bag / 'run_0.mcap', 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == 'cdr' and schema.encoding == 'ros2msg'
            assert yaml.safe_load(channel.metadata['offered_qos_profiles'])
            assert channel.metadata['topic_type_hash'] == type_hash(schema.name)
            if schema.name == ODOMETRY:
                assert b'\n' + b'=' * 80 + b'\nMSG: std_msgs/Header\n' in schema.data
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            if channel.topic == '/ground_truth':
                stamp = stamp_to_ns(decoded.header.stamp)
                assert message.publish_time == stamp
                truth[stamp] = (decoded.pose.pose.position.z,
                                quaternion_to_pitch(decoded.pose.pose.orientation))
            elif channel.topic == '/stern_plane_cmd':
                fins[stamp_to_ns(decoded.header.stamp)] = tuple(decoded.position)
    assert len(truth) == len(monitor.truth.values) > DURATION * 50
    for stamp, value in monitor.truth.values.items():
        assert truth[stamp] == pytest.approx(value[:2], abs=1e-12)
    assert fins == monitor.command.values


def test_rosbags_reader_matches_monitor(recorded):
    bag, monitor, _, _ = recorded
    store = get_typestore(Stores.ROS2_JAZZY)
    estimate = {}
    log_times = []
    with Reader(bag) as reader:
        assert reader.message_count == sum(c.msgcount for c in reader.connections)
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types['/state_estimate'] == ODOMETRY
        assert types['/depth'] == 'geometry_msgs/msg/PointStamped'
        wanted = [c for c in reader.connections if c.topic == '/state_estimate']
        for connection, timestamp, raw in reader.messages(connections=wanted):
            msg = store.deserialize_cdr(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            estimate[stamp] = msg.pose.pose.position.z
            log_times.append(timestamp)
    assert log_times == sorted(log_times)
    # Receive time is the node (sim) clock: never before the stamp it carries.
    assert set(estimate) == set(monitor.estimate.values)
    for stamp, value in monitor.estimate.values.items():
        assert math.isclose(estimate[stamp], value[0], abs_tol=1e-12)


def test_info_on_complete_bag(recorded):
    bag = recorded[0]
    text = info_text(load(bag))
    assert 'Storage id:        mcap' in text
    assert 'Compression:       zstd' in text
    assert 'Topic: /ground_truth | Type: nav_msgs/msg/Odometry' in text
    assert 'Salvage' not in text
