"""`auv_bag` as a user runs it: refusals, SIGINT (clean close) and SIGKILL (salvage), and
`info`/`reindex` on truncated and corrupted files; `read_bag`'s messages, streamed from the files
and merged in log-time order."""

from __future__ import annotations

import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from mcap.reader import make_reader
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from auv_bag import player
from auv_bag.bag_info import info_text, load, mcap_files, reindex
from auv_bag.bagfile import BagWriter
from auv_bag.player import read_bag
from auv_bag.scan import ScanError, scan
from auv_tools.launching import entry_point
from auv_ros.messages import SUITE_QOS, stern_plane_message


def auv_bag(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([entry_point('auv_bag'), *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture()
def written_bag(tmp_path) -> Path:
    """A 40-chunk bag written without ROS (2000 messages on one topic)."""
    writer = BagWriter(tmp_path / 'bag', chunk_size=4096)
    writer.add_topic('/stern_plane', 'sensor_msgs/msg/JointState', [])
    from rclpy.serialization import serialize_message
    for i in range(2000):
        data = serialize_message(stern_plane_message(0.001 * i, i * 10_000_000))
        writer.write('/stern_plane', data, i * 10_000_000 + 5, i * 10_000_000)
    writer.close()
    return tmp_path / 'bag'


def test_refuses_existing_output(tmp_path):
    (tmp_path / 'taken').mkdir()
    (tmp_path / 'taken' / 'keep.txt').write_text('mine')
    result = auv_bag('record', '-o', str(tmp_path / 'taken'))
    assert result.returncode != 0
    assert 'already exists' in result.stderr
    assert [p.name for p in (tmp_path / 'taken').iterdir()] == ['keep.txt']


def test_refuses_unknown_topic_and_unwritable_directory(tmp_path):
    result = auv_bag('record', '-o', str(tmp_path / 'new'), '--topics', 'depth', 'nonsense')
    assert result.returncode != 0
    assert "unknown topic 'nonsense'" in result.stderr
    result = auv_bag('record', '-o', str(tmp_path / 'missing' / 'new'))
    assert result.returncode != 0 and 'does not exist' in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_truncated_file_is_salvaged(written_bag, tmp_path):
    data = (written_bag / 'bag_0.mcap').read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * 0.6)])
    result = auv_bag('info', str(cut))
    assert result.returncode == 0, result.stderr
    salvaged = scan(cut).message_count
    assert 0 < salvaged < 2000
    assert f'file truncated after {salvaged} messages' in result.stdout
    assert 'the last chunk is incomplete' in result.stdout
    # A bag directory without metadata.yaml: reindex rebuilds it from what is left.
    shutil.copytree(written_bag, tmp_path / 'dir')
    (tmp_path / 'dir' / 'metadata.yaml').unlink()
    (tmp_path / 'dir' / 'bag_0.mcap').write_bytes(data[:int(len(data) * 0.6)])
    assert 'no metadata.yaml' in info_text(load(tmp_path / 'dir'))
    assert auv_bag('reindex', str(tmp_path / 'dir')).returncode == 0
    info = yaml.safe_load((tmp_path / 'dir' / 'metadata.yaml').read_text())
    assert info['rosbag2_bagfile_information']['message_count'] == salvaged
    # The player's reader salvages the same messages, and says why the rest is lost.
    bag = read_bag(cut)
    assert len(bag.messages) == sum(1 for _ in bag.messages) == salvaged
    assert any('file truncated after' in problem for problem in bag.problems)


def test_corrupted_chunk_is_reported_and_the_rest_salvaged(written_bag, tmp_path):
    with open(written_bag / 'bag_0.mcap', 'rb') as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    assert len(chunks) > 10
    chunk = chunks[len(chunks) // 2]
    begin = chunk.chunk_start_offset + 9          # after the opcode and length
    end = chunk.chunk_start_offset + chunk.chunk_length
    middle = (begin + end) // 2                   # inside the compressed records
    data = bytearray((written_bag / 'bag_0.mcap').read_bytes())
    data[middle:middle + 32] = bytes(b ^ 0xFF for b in data[middle:middle + 32])
    broken = tmp_path / 'broken.mcap'
    broken.write_bytes(bytes(data))
    result = auv_bag('info', str(broken))
    assert result.returncode == 0, result.stderr
    assert f'chunk at byte {begin - 9} is corrupt' in result.stdout
    salvaged = scan(broken).message_count
    assert 1900 < salvaged < 2000                 # only that chunk is lost
    not_mcap = tmp_path / 'junk.mcap'
    not_mcap.write_bytes(b'not an mcap file at all')
    result = auv_bag('info', str(not_mcap))
    assert result.returncode != 0 and 'not an MCAP file' in result.stderr


class Talker(Node):
    def __init__(self, context) -> None:
        super().__init__('bag_test_talker', context=context)
        self.publisher = self.create_publisher(JointState, 'stern_plane_cmd', SUITE_QOS)
        self.sent = 0
        self.create_timer(0.002, self.tick)

    def tick(self) -> None:
        self.sent += 1
        self.publisher.publish(stern_plane_message(0.01 * self.sent, self.sent * 1_000_000))


SALVAGEABLE = 150      # messages in complete chunks on disk before the recorder is stopped


def _salvageable(path: Path) -> int:
    """The messages in the complete chunks of a file being written (0 before it exists)."""
    try:
        return scan(path).message_count
    except (OSError, ScanError):          # not created, or its magic not written, yet
        return 0


def _record_while_talking(tmp_path: Path, stop: signal.Signals) -> tuple[Path, int, str]:
    bag = tmp_path / 'live'
    process = subprocess.Popen([entry_point('auv_bag'), 'record', '-o', str(bag),
                                '--topics', 'stern_plane_cmd', '--chunk-size', '2048'],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    talker = Talker(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(talker)
    try:
        # Stop the recorder once the file holds enough complete chunks (its writes reach the
        # file chunk by chunk), however long a loaded machine takes to deliver them.
        deadline, next_look, salvageable = time.monotonic() + 30.0, 0.0, 0
        while time.monotonic() < deadline and salvageable <= SALVAGEABLE:
            executor.spin_once(timeout_sec=0.01)
            if time.monotonic() >= next_look:
                salvageable = _salvageable(bag / 'live_0.mcap')
                next_look = time.monotonic() + 0.1
        assert talker.publisher.get_subscription_count() == 1, 'the recorder never subscribed'
        assert salvageable > SALVAGEABLE, f'{salvageable} messages on disk after 30 s'
        process.send_signal(stop)
        output, _ = process.communicate(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
        executor.shutdown()
        talker.destroy_node()
        rclpy.try_shutdown(context=context)
    return bag, process.returncode, output


@pytest.mark.ros
def test_sigint_closes_the_bag(tmp_path):
    bag, code, output = _record_while_talking(tmp_path, signal.SIGINT)
    assert code == 0, output
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    written = info['message_count']
    assert written > 100
    assert f'written {written:>7}' in output
    result = scan(bag / 'live_0.mcap')
    assert result.complete and not result.problems and result.message_count == written


@pytest.mark.ros
def test_sigkill_leaves_salvageable_chunks(tmp_path):
    bag, code, output = _record_while_talking(tmp_path, signal.SIGKILL)
    assert code == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    result = auv_bag('info', str(bag))
    assert result.returncode == 0, result.stderr
    assert 'no metadata.yaml' in result.stdout and 'file truncated after' in result.stdout
    salvaged = scan(bag / 'live_0.mcap').message_count
    assert salvaged > 100
    metadata = reindex(bag)
    assert metadata.message_count == salvaged
    assert metadata.topics[0].name == '/stern_plane_cmd'
    assert metadata.topics[0].type_description_hash.startswith('RIHS01_')


def test_split_by_size_reads_back_with_rosbags(tmp_path):
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import Reader
    writer = BagWriter(tmp_path / 'split', compression='none', chunk_size=2048,
                       max_bag_size=20_000)
    writer.add_topic('/stern_plane', 'sensor_msgs/msg/JointState', [])
    for i in range(1000):
        writer.write('/stern_plane', serialize_message(stern_plane_message(0.0, i)), i, i)
    metadata = writer.close()
    names = [f.path for f in metadata.files]
    assert len(names) > 2 and names[:2] == ['split_0.mcap', 'split_1.mcap']
    assert sum(f.message_count for f in metadata.files) == 1000
    with Reader(tmp_path / 'split') as reader:
        assert sum(1 for _ in reader.messages()) == 1000


def test_read_bag_merges_files_in_log_time_order_on_every_pass(tmp_path):
    """Log times going back and forth (and repeating) across chunks and split files: every pass
    over `messages` is the recorded messages stably sorted by log time (ties in file order)."""
    from rclpy.serialization import serialize_message
    writer = BagWriter(tmp_path / 'scrambled', compression='none', chunk_size=2048,
                       max_bag_size=20_000)
    topics = ('/stern_plane', '/stern_plane_cmd')
    for topic in topics:
        writer.add_topic(topic, 'sensor_msgs/msg/JointState', [])
    written = []
    for i in range(1000):
        log_time = (i * 7919) % 600 * 1000        # i and i + 600 tie
        data = serialize_message(stern_plane_message(0.001 * i, i))
        writer.write(topics[i % 2], data, log_time, i)
        written.append((topics[i % 2], log_time, i, data))
    writer.close()
    assert len(mcap_files(tmp_path / 'scrambled')) > 2
    bag = read_bag(tmp_path / 'scrambled')
    expected = sorted(written, key=lambda w: w[1])
    for _ in range(2):
        assert [(m.topic, m.log_time, m.publish_time, m.data) for m in bag.messages] == expected
    assert len(bag.messages) == 1000
    some = bag.messages.select(['/stern_plane_cmd'], first=300_000)
    wanted = [w for w in expected if w[0] == '/stern_plane_cmd' and w[1] >= 300_000]
    assert [(m.topic, m.log_time, m.publish_time, m.data) for m in some] == wanted
    assert len(some) == len(wanted) > 0


def test_read_bag_streams_chunk_by_chunk(written_bag, monkeypatch):
    """A bag recorded in time order: the first message comes after decoding one chunk, and a
    pass decodes each chunk once."""
    decoded = []

    def counting(result):
        for unit in iter_chunks(result):
            decoded.append(len(unit))
            yield unit
    iter_chunks = player.iter_chunks
    monkeypatch.setattr(player, 'iter_chunks', counting)
    bag = read_bag(written_bag)
    messages = iter(bag.messages)
    first = next(messages)
    assert first.log_time == 5 and len(decoded) == 1
    assert 1 + sum(1 for _ in messages) == 2000
    assert len(decoded) == scan(written_bag / 'bag_0.mcap').chunks and sum(decoded) == 2000


# --- inputs auv_bag cannot use: exit 2, one line on stderr, no traceback -------------------

def _refused(capfd, *argv: str) -> str:
    """Run `auv_bag ARGV` in process; assert exit 2 with nothing on stdout and one line on
    stderr (no traceback); return that line."""
    from auv_bag import cli
    code = cli.main(list(argv))
    out, err = capfd.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and not out.strip() and len(lines) == 1, (code, out, err)
    assert lines[0].startswith(f'auv_bag {argv[0]}: error: ') and 'Traceback' not in err
    return lines[0]


HOSTILE_METADATA = {
    'binary': (bytes(range(256)) * 4, 'not UTF-8 text'),
    'not_yaml': (b'rosbag2_bagfile_information: [\n', 'not valid YAML'),
    'a_list': (b'- rosbag2_bagfile_information\n', 'not rosbag2 metadata'),
    'wrong_key': (b'rosbag1_info: {message_count: 1}\n', 'not rosbag2 metadata'),
    'wrong_structure': (b'rosbag2_bagfile_information: [1, 2]\n', 'not rosbag2 metadata'),
    'count_not_a_number': (b'rosbag2_bagfile_information: {message_count: {a: 1}}\n',
                           'message_count is not an integer'),
    'nested_1e5_levels': (b'[' * 100_000 + b']' * 100_000, 'nesting depth'),
    'nested_block': (b''.join(b' ' * i + b'a:\n' for i in range(40)) + b' ' * 40 + b'1\n',
                     'nested deeper than 32 levels'),
    'a_directory': (None, 'cannot read the bag metadata file'),
}


@pytest.mark.parametrize('kind', sorted(HOSTILE_METADATA))
def test_info_refuses_a_hostile_metadata_file_in_one_line(written_bag, tmp_path, capfd, kind):
    content, reason = HOSTILE_METADATA[kind]
    bag = tmp_path / kind
    shutil.copytree(written_bag, bag)
    (bag / 'metadata.yaml').unlink()
    if content is None:
        (bag / 'metadata.yaml').mkdir()
    else:
        (bag / 'metadata.yaml').write_bytes(content)
    line = _refused(capfd, 'info', str(bag))
    assert f'{bag / "metadata.yaml"}: ' in line and reason in line, line
    assert f'`auv_bag reindex {bag}` rebuilds it' in line
    from auv_bag import cli                      # which it does
    if content is not None:
        assert cli.main(['reindex', str(bag)]) == 0
        assert cli.main(['info', str(bag)]) == 0
        assert 'Count: 2000' in capfd.readouterr().out


def test_analyze_refuses_a_bag_without_loop_data(written_bag, tmp_path, capfd):
    """The bag holds /stern_plane only: no ground_truth, nothing to measure. Refused (exit 2,
    no table, no file), where it printed a row of n/a and exited 0."""
    csv = tmp_path / 'rows.csv'
    line = _refused(capfd, 'analyze', str(written_bag), '--csv', str(csv))
    assert f'no loop data (fewer than 2 ground_truth samples) in {written_bag}' in line
    assert not csv.exists()


BAD_PATHS = {
    'missing': (lambda d: d / 'absent', 'does not exist'),
    'empty_directory': (lambda d: d / 'empty', 'holds no .mcap file'),
    'empty_file': (lambda d: d / 'empty.mcap', 'is not an MCAP file'),
    'not_mcap': (lambda d: d / 'junk.mcap', 'is not an MCAP file'),
    'directory_of_junk': (lambda d: d / 'junk', 'is not an MCAP file'),
}


@pytest.fixture()
def bad_paths(tmp_path) -> Path:
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'empty.mcap').write_bytes(b'')
    (tmp_path / 'junk.mcap').write_bytes(b'not an mcap file at all')
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'junk_0.mcap').write_bytes(bytes(range(256)) * 20)
    return tmp_path


@pytest.mark.parametrize('verb', ['info', 'reindex', 'analyze', 'reestimate'])
@pytest.mark.parametrize('kind', sorted(BAD_PATHS))
def test_every_subcommand_refuses_a_missing_empty_or_corrupt_bag(bad_paths, capfd, verb, kind):
    path, reason = BAD_PATHS[kind]
    bag = path(bad_paths)
    extra = ['-o', str(bad_paths / 'out')] if verb == 'reestimate' else []
    line = _refused(capfd, verb, str(bag), *extra)
    if verb == 'reindex' and kind in ('missing', 'empty_file', 'not_mcap'):
        reason = 'is not a bag directory'          # reindex rebuilds a directory's metadata
    assert f'{bag}' in line and reason in line, line


def test_out_of_range_options_and_bad_ros_arguments_are_refused(written_bag, tmp_path, capfd):
    """Checked before ROS starts (a start offset of 1e300 s overflowed the ns arithmetic with a
    traceback; a NaN split duration too)."""
    assert '--start-offset 1e+300: must be a finite number in [0, 1e+09]' in _refused(
        capfd, 'play', str(written_bag), '--start-offset', '1e300')
    assert '--rate nan: must be a finite number' in _refused(
        capfd, 'play', str(written_bag), '--rate', 'nan')
    assert '--max-bag-duration nan' in _refused(
        capfd, 'record', '-o', str(tmp_path / 'new'), '--max-bag-duration', 'nan')
    assert "Couldn't parse remap rule: '-r foo'; valid: -r FROM:=TO" in _refused(
        capfd, 'record', '-o', str(tmp_path / 'new'), '--ros-args', '-r', 'foo')
    assert "unknown ROS argument(s) ['foo'] after --ros-args" in _refused(
        capfd, 'play', str(written_bag), '--ros-args', 'foo')
    assert not (tmp_path / 'new').exists()


@pytest.mark.ros
def test_play_refuses_a_missing_bag_and_a_bag_with_nothing_to_play(tmp_path):
    """As a user runs it (play starts ROS before it reads the bag): one line, exit 2."""
    magic_only = tmp_path / 'magic_only.mcap'          # an MCAP cut right after its magic
    magic_only.write_bytes(b'\x89MCAP0\r\n' + bytes(range(256)) * 4)
    for bag, reason in ((tmp_path / 'absent', 'does not exist'),
                        (magic_only, 'no message to play')):
        result = auv_bag('play', str(bag))
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert result.returncode == 2 and len(lines) == 1, result.stderr
        assert lines[0].startswith('auv_bag play: error: ') and str(bag) in lines[0]
        assert reason in lines[0], lines[0]
        assert 'Traceback' not in result.stderr + result.stdout


def test_reindex_survives_a_channel_with_hostile_qos_metadata(tmp_path, capfd):
    """A channel whose offered_qos_profiles string nests 10^4 levels (PyYAML's pure-Python
    loader recursed out of its stack on it): reindex records no QoS for that topic."""
    from rclpy.serialization import serialize_message
    writer = BagWriter(tmp_path / 'hostile', chunk_size=4096)
    writer.add_topic('/stern_plane', 'sensor_msgs/msg/JointState', [])
    writer._channels['/stern_plane'].metadata['offered_qos_profiles'] = \
        '[' * 10_000 + ']' * 10_000
    for i in range(10):
        writer.write('/stern_plane', serialize_message(stern_plane_message(0.0, i)), i, i)
    writer.close()
    metadata = reindex(tmp_path / 'hostile')
    assert metadata.message_count == 10
    assert metadata.topics[0].offered_qos_profiles == []
