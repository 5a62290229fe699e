"""Recorder throughput: every suite topic at 1 kHz into `auv_bag record`, the messages lost
(goal: 0) and the recorder's CPU share of one core.

    python benchmarks/recorder_throughput.py [--rate 1000] [--duration 60]
                                             [--compression zstd|none] [--keep]

The recorder is `auv_bag record -o DIR/bag` from the venv's entry point, with its defaults (every
suite topic). A publisher process (this script in `publish` mode) publishes, per tick of an
absolute time.sleep schedule at --rate, one message on each of depth, imu, ground_truth,
stern_plane, stern_plane_cmd, state_estimate, depth_setpoint and /clock, with SUITE_QOS and the
suite's message content (frames, a JointState named stern_plane, ...). /parameter_events and
/diagnostics are not published at the rate (the suite publishes them rarely); what the nodes
publish there by themselves is listed too. The publisher starts once the recorder's
subscriptions are in the graph (auv_tools.run's watcher), and publishes when it has matched
every topic.
Tick i is stamped base + i * period (base = the publisher's wall time at the start, in the
header stamp, or in Clock.clock), so the bag gives each message's sequence number exactly and
lost, duplicated and reordered messages are counted. The recorder's CPU time (/proc, all
threads) is sampled when publishing starts and ends; 1 s after the end it is stopped with
SIGINT, its summary (received, written per topic) is parsed and the bag is read back with the
`mcap` package's reader.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import signal
import statistics
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from auv_bag.definitions import SUITE_TOPICS
from auv_tools.launching import NodeProcess, entry_point, isolate_this_process
from auv_tools.run import RECORDER_NODE, LoopWatcher, Session, first_exit
from bench_common import cpu_seconds, load_average, print_machine_info, print_table, \
    start_process

HERE = Path(__file__).resolve().parent
# The topics published at the rate: every suite topic but the two the suite publishes rarely.
RARE_TOPICS = ('/parameter_events', '/diagnostics')
BENCH_TOPICS = [t for t in SUITE_TOPICS if t not in RARE_TOPICS]
MATCH_TIMEOUT = 30.0              # s the publisher waits for the recorder's subscriptions
SETTLE = 0.5                      # s after matching, for the recorder's side of discovery
ACK_TIMEOUT = 10.0                # s the publisher waits for the recorder's acknowledgements
TAIL = 1.0                        # s between the end of publishing and the recorder's SIGINT
POLL = 0.01                       # s between looks at the publisher's log


def topic_key(name: str) -> str:
    """The resolved name of a suite topic (as the recorder's summary prints it)."""
    return name if name.startswith('/') else '/' + name


# --- publish mode (a subprocess) -------------------------------------------------------------
def _messages() -> dict[str, object]:
    """One message per published topic, with the suite's frames, reused for every tick."""
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    from auv_ros.messages import BODY_FRAME, WORLD_FRAME

    messages: dict[str, object] = {}
    for name in ('depth', 'depth_setpoint'):
        point = PointStamped()
        point.header.frame_id = WORLD_FRAME
        point.point.z = 10.0
        messages[name] = point
    imu = Imu()
    imu.header.frame_id = BODY_FRAME
    imu.orientation.w = 1.0
    imu.orientation_covariance[4] = 1e-6
    imu.angular_velocity_covariance[4] = 1e-6
    imu.linear_acceleration_covariance[0] = -1.0      # not provided (sensor_msgs/Imu)
    messages['imu'] = imu
    for name in ('ground_truth', 'state_estimate'):
        odometry = Odometry()
        odometry.header.frame_id = WORLD_FRAME
        odometry.child_frame_id = BODY_FRAME
        odometry.pose.pose.orientation.w = 1.0
        messages[name] = odometry
    for name in ('stern_plane', 'stern_plane_cmd'):
        joint = JointState()
        joint.header.frame_id = BODY_FRAME
        joint.name = ['stern_plane']
        joint.position = [0.0]
        messages[name] = joint
    messages['/clock'] = Clock()
    assert set(messages) == set(BENCH_TOPICS), sorted(messages)
    return messages


def _update(messages: dict, stamp_ns: int, t: float) -> None:
    """Stamp every message with stamp_ns and give it plausible values at time t (s)."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    for name, msg in messages.items():
        stamp = msg.clock if name == '/clock' else msg.header.stamp
        stamp.sec, stamp.nanosec = sec, nanosec
    pitch = 0.05 * math.sin(0.5 * t)
    depth = 10.0 + 0.5 * math.sin(0.1 * t)
    half_sin, half_cos = math.sin(0.5 * pitch), math.cos(0.5 * pitch)
    messages['depth'].point.z = depth + 0.01 * math.sin(37.0 * t)
    imu = messages['imu']
    imu.orientation.y, imu.orientation.w = half_sin, half_cos
    imu.angular_velocity.y = 0.025 * math.cos(0.5 * t)
    for name in ('ground_truth', 'state_estimate'):
        pose = messages[name].pose.pose
        pose.position.z = depth
        pose.orientation.y, pose.orientation.w = half_sin, half_cos
        messages[name].twist.twist.linear.z = 0.05 * math.cos(0.1 * t)
    angle = 0.1 * math.sin(0.3 * t)
    messages['stern_plane'].position = [angle]
    messages['stern_plane_cmd'].position = [angle]


def publish(rate: float, duration: float, report: Path) -> int:
    """Publish round(rate * duration) ticks on BENCH_TOPICS and write a JSON report."""
    import rclpy
    from rclpy.duration import Duration

    from auv_bag.definitions import message_class
    from auv_ros.messages import SUITE_QOS

    period_ns = round(1e9 / rate)
    ticks = round(rate * duration)
    rclpy.init()
    node = rclpy.create_node('recorder_throughput_publisher')
    try:
        publishers = {name: node.create_publisher(message_class(SUITE_TOPICS[name]), name,
                                                  SUITE_QOS) for name in BENCH_TOPICS}
        messages = _messages()
        deadline = time.monotonic() + MATCH_TIMEOUT
        while any(p.get_subscription_count() < 1 for p in publishers.values()):
            if time.monotonic() > deadline:
                missing = [n for n, p in publishers.items() if p.get_subscription_count() < 1]
                print(f'no subscriber on {missing} after {MATCH_TIMEOUT:g} s', flush=True)
                return 1
            time.sleep(0.05)
        time.sleep(SETTLE)
        pairs = [(publishers[name], messages[name]) for name in BENCH_TOPICS]
        counts = dict.fromkeys(BENCH_TOPICS, 0)
        late_ticks, max_late_ns = 0, 0
        print(f'started: {len(pairs)} topics matched, publishing {ticks} ticks at {rate:g} Hz',
              flush=True)
        cpu_start = cpu_seconds()
        base_ns = time.time_ns()
        start = tick_ns = time.monotonic_ns()
        for index in range(ticks):
            due = start + index * period_ns
            ahead = due - time.monotonic_ns()
            if ahead > 0:
                time.sleep(ahead * 1e-9)
            tick_ns = time.monotonic_ns()
            if tick_ns - due > period_ns:
                late_ticks += 1
                max_late_ns = max(max_late_ns, tick_ns - due)
            _update(messages, base_ns + index * period_ns, index * period_ns * 1e-9)
            for name, (publisher, msg) in zip(BENCH_TOPICS, pairs):
                publisher.publish(msg)
                counts[name] += 1
        elapsed = (time.monotonic_ns() - start) * 1e-9
        cpu = cpu_seconds() - cpu_start
        print(f'finished: {ticks} ticks in {elapsed:.3f} s', flush=True)
        acked = {name: p.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT))
                 for name, p in publishers.items()}
        report.write_text(json.dumps({
            'published': counts, 'base_ns': base_ns, 'period_ns': period_ns, 'ticks': ticks,
            'elapsed_s': elapsed, 'span_s': (tick_ns - start) * 1e-9, 'cpu_s': cpu,
            'late_ticks': late_ticks, 'max_late_ms': max_late_ns * 1e-6, 'acked': acked}))
        print(f'report written to {report}', flush=True)
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


# --- the benchmark ---------------------------------------------------------------------------
@dataclass
class BagCounts:
    """Per topic of the bag: messages, and for the published topics their sequence check."""
    messages: Counter = field(default_factory=Counter)
    unique: Counter = field(default_factory=Counter)
    duplicates: Counter = field(default_factory=Counter)
    gaps: Counter = field(default_factory=Counter)
    reordered: Counter = field(default_factory=Counter)
    foreign: Counter = field(default_factory=Counter)    # stamps not on the publisher's grid
    missing_by_second: Counter = field(default_factory=Counter)   # all topics, schedule time
    latencies_ms: list[float] = field(default_factory=list)
    reader: str = 'mcap.reader.make_reader'


def _sequence_of(data: bytes, base_ns: int, period_ns: int, ticks: int) -> int | None:
    """The tick index of a published message from its CDR bytes (the Header stamp or
    Clock.clock: both are the first field, a builtin_interfaces/Time), None if off the grid."""
    from auv_bag.recorder import header_stamp_ns
    stamp = header_stamp_ns(data)
    if stamp is None:
        return None
    index, rest = divmod(stamp - base_ns, period_ns)
    return index if rest == 0 and 0 <= index < ticks else None


def _iter_bag(bag: Path, counts: BagCounts):
    """(topic, log_time, data) of every message in file order; the salvaging scanner of
    auv_bag.scan if the mcap reader refuses a file (a recorder that did not close it)."""
    from mcap.reader import make_reader

    from auv_bag.bag_info import mcap_files
    from auv_bag.scan import read_messages
    for path in mcap_files(bag):
        done = 0
        try:
            with open(path, 'rb') as handle:
                for _, channel, message in make_reader(handle).iter_messages(
                        log_time_order=False):
                    yield channel.topic, message.log_time, message.data
                    done += 1
        except Exception as exc:            # reported, then salvaged
            print(f'  mcap reader failed on {path.name} ({exc}); auv_bag.scan salvages it')
            counts.reader = 'auv_bag.scan.read_messages (salvaged)'
            result, messages = read_messages(path)
            for message in messages[done:]:      # the reader yielded the first `done`
                channel = result.channels.get(message.channel_id)
                topic = channel.topic if channel else f'<channel {message.channel_id}>'
                yield topic, message.log_time, message.data


def read_bag(bag: Path, report: dict) -> BagCounts:
    """Count the bag's messages per topic; for the published topics check the sequence numbers
    (duplicates, gaps, order) and note log time (recorder receipt) - scheduled stamp."""
    from auv_bag.recorder import header_stamp_ns
    counts = BagCounts()
    published = {topic_key(t) for t in BENCH_TOPICS}
    seen: dict[str, set[int]] = {t: set() for t in published}
    last: dict[str, int] = {}
    base, period, ticks = report['base_ns'], report['period_ns'], report['ticks']
    for topic, log_time, data in _iter_bag(bag, counts):
        counts.messages[topic] += 1
        if topic not in published:
            continue
        index = _sequence_of(data, base, period, ticks)
        if index is None:
            counts.foreign[topic] += 1
            continue
        if index in seen[topic]:
            counts.duplicates[topic] += 1
        seen[topic].add(index)
        if index < last.get(topic, -1):
            counts.reordered[topic] += 1
        last[topic] = index
        counts.latencies_ms.append((log_time - header_stamp_ns(data)) * 1e-6)
    for topic, indices in seen.items():
        counts.unique[topic] = len(indices)
        ordered = sorted(indices)
        edges = [-1, *ordered, ticks]
        counts.gaps[topic] = sum(1 for a, b in zip(edges, edges[1:]) if b - a > 1)
        for index in set(range(ticks)) - indices:
            counts.missing_by_second[index * period // 1_000_000_000] += 1
    return counts


def wait_for_subscriptions(session: Session, watcher: LoopWatcher, recorder: NodeProcess,
                           timeout: float) -> None:
    """Until the watcher sees the recorder's subscriptions to every published topic in the
    graph; RuntimeError if it exits first or they do not appear within `timeout` s."""
    topics = [topic_key(t) for t in BENCH_TOPICS]
    problem = session.wait(lambda: not watcher.not_subscribed(RECORDER_NODE, topics), timeout,
                           lambda: first_exit([recorder]))
    if problem:
        raise RuntimeError(f'the recorder did not subscribe: {problem}:\n'
                           f'{recorder.output()[-2000:]}')


def wait_for_line(process: NodeProcess, prefix: str, timeout: float) -> None:
    """Poll the publisher's log until a line starts with prefix (its protocol: started,
    finished); RuntimeError if it exits."""
    deadline = time.monotonic() + timeout
    pattern = re.compile(rf'^{re.escape(prefix)}', re.MULTILINE)
    while not pattern.search(process.output()):
        if process.process.poll() is not None:
            raise RuntimeError(f'{process.name} exited with {process.process.returncode} '
                               f'before "{prefix}":\n{process.output()[-2000:]}')
        if time.monotonic() > deadline:
            raise TimeoutError(f'no "{prefix}" from {process.name} within {timeout:g} s:\n'
                               f'{process.output()[-2000:]}')
        time.sleep(POLL)


def parse_summary(text: str) -> dict[str, tuple[int, int]]:
    """The recorder's closing summary: topic -> (received, written)."""
    return {m.group(1): (int(m.group(2)), int(m.group(3))) for m in re.finditer(
        r'^\s+(\S+)\s+received\s+(\d+)\s+written\s+(\d+)\s*$', text, re.MULTILINE)}


def directory_size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob('*') if p.is_file())


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q / 100 * len(ordered)) - 1))]


def run(args: argparse.Namespace, work: Path) -> int:
    """One recording; prints the tables and returns 0 unless a process failed."""
    bag = work / 'bag'
    report_path = work / 'publisher.json'
    # The watcher's node exists before the recorder: its /parameter_events are not recorded.
    session = Session()
    watcher = session.add(LoopWatcher)
    recorder = start_process('auv_bag_record', [entry_point('auv_bag'), 'record', '-o', str(bag),
                                                '--compression', args.compression], work)
    publisher: NodeProcess | None = None
    codes: dict[str, int] = {}
    try:
        try:
            wait_for_subscriptions(session, watcher, recorder, 60.0)
        finally:
            session.close()
        publisher = start_process('publisher', [str(Path(__file__).resolve()), 'publish',
                                                '--rate', str(args.rate), '--duration',
                                                str(args.duration), '--report',
                                                str(report_path)], work)
        wait_for_line(publisher, 'started', MATCH_TIMEOUT + 30.0)
        wall0, cpu0 = time.monotonic(), cpu_seconds(recorder.process.pid)
        wait_for_line(publisher, 'finished', 3 * args.duration + 60.0)
        wall1, cpu1 = time.monotonic(), cpu_seconds(recorder.process.pid)
        load_end = load_average()
        publisher.process.wait(ACK_TIMEOUT + 30.0)
        time.sleep(TAIL)
        wall2, cpu2 = time.monotonic(), cpu_seconds(recorder.process.pid)
        if recorder.process.poll() is not None:
            raise RuntimeError(f'the recorder exited early with {recorder.process.returncode}:'
                               f'\n{recorder.output()[-2000:]}')
    finally:
        codes['auv_bag record'] = recorder.stop()
        if publisher is not None:
            codes['publisher'] = publisher.stop()
    report = json.loads(report_path.read_text())
    summary = parse_summary(recorder.output())
    counts = read_bag(bag, report)
    print_results(args, report, summary, counts)
    publishing = wall1 - wall0
    in_bag = sum(counts.messages[topic_key(t)] for t in BENCH_TOPICS)
    ticks, elapsed, span = report['ticks'], report['elapsed_s'], report['span_s']
    print(f'\nrecorded: {in_bag} messages of the published topics in {publishing:.2f} s of '
          f'publishing = {in_bag / publishing:.0f} messages/s')
    print(f'recorder CPU (user + system, all threads): {cpu1 - cpu0:.2f} s in {publishing:.2f} s '
          f'of publishing = {(cpu1 - cpu0) / publishing:.1%} of one core; until its SIGINT '
          f'({wall2 - wall1:.2f} s later: catching up, acknowledgements, the {TAIL:g} s wait): '
          f'{(cpu2 - cpu0) / (wall2 - wall0):.1%}')
    achieved = (ticks - 1) / span if span > 0 else float('nan')
    print(f'publisher: {ticks} ticks of {len(BENCH_TOPICS)} messages in {elapsed:.2f} s, '
          f'{achieved:.1f} ticks/s between the first and the last tick (goal {args.rate:g}), '
          f'{achieved * len(BENCH_TOPICS):.0f} messages/s; ticks > 1 period late '
          f'{report["late_ticks"]} (max {report["max_late_ms"]:.1f} ms); CPU '
          f'{report["cpu_s"] / elapsed:.1%} of one core; all acknowledged within '
          f'{ACK_TIMEOUT:g} s: {all(report["acked"].values())}')
    if counts.latencies_ms:
        lat = counts.latencies_ms
        print(f'recorder receipt - scheduled stamp (ms): p50 {statistics.median(lat):.2f}, '
              f'p99 {percentile(lat, 99):.2f}, max {max(lat):.2f}')
    size = directory_size(bag)
    print(f'bag: {size / 1e6:.2f} MB ({args.compression}), {size / max(in_bag, 1):.1f} bytes '
          f'per message; read with {counts.reader}')
    print(f'load average at the end of publishing: {load_end}')
    lost = sum(report['published'][t] - counts.messages[topic_key(t)] for t in BENCH_TOPICS)
    missing = sum(report['published'][t] - counts.unique[topic_key(t)] for t in BENCH_TOPICS)
    print(f'\ngoal 0 lost: {"met" if lost == 0 and missing == 0 else "NOT met"} '
          f'({lost} lost, {missing} sequence numbers missing)')
    print(f'exit codes: {codes}')
    if not args.keep:
        shutil.rmtree(bag, ignore_errors=True)
    return 1 if any(codes.values()) else 0


def print_results(args: argparse.Namespace, report: dict, summary: dict[str, tuple[int, int]],
                  counts: BagCounts) -> None:
    """The per-topic table, and where in the schedule sequence numbers are missing."""
    header = ['topic', 'published', 'received', 'written', 'in bag', 'lost', 'missing seq',
              'gaps', 'dup', 'reordered']
    rows = []
    totals: list[int | None] = [0] * 9

    def cell(value: int | None) -> str:
        return '?' if value is None else str(value)
    for name in BENCH_TOPICS:
        topic = topic_key(name)
        published = report['published'][name]
        received, written = summary.get(topic, (None, None))     # None: not in the summary
        in_bag = counts.messages[topic]
        values = [published, received, written, in_bag, published - in_bag,
                  published - counts.unique[topic], counts.gaps[topic],
                  counts.duplicates[topic], counts.reordered[topic]]
        totals = [None if a is None or b is None else a + b for a, b in zip(totals, values)]
        rows.append([topic] + [cell(v) for v in values])
    rows.append(['total'] + [cell(v) for v in totals])
    others = sorted((set(summary) | set(counts.messages))
                    - {topic_key(t) for t in BENCH_TOPICS})
    for topic in others:
        received, written = summary.get(topic, (None, None))
        rows.append([f'{topic} (not published here)', '-', cell(received), cell(written),
                     str(counts.messages[topic])] + ['-'] * 5)
    print(f'\n{report["ticks"]} ticks at {args.rate:g} Hz on {len(BENCH_TOPICS)} topics '
          f'(received, written: the recorder\'s summary; lost = published - in bag):')
    print_table(header, rows)
    if counts.missing_by_second:
        print('missing sequence numbers (all topics) by second of the schedule: '
              + ', '.join(f's{s} {n}' for s, n in sorted(counts.missing_by_second.items())))
    foreign = sum(counts.foreign.values())
    if foreign:
        print(f'messages with a stamp off the publisher\'s grid: {dict(counts.foreign)}')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('mode', nargs='?', choices=['run', 'publish'], default='run',
                        help='run: the benchmark (default); publish: the publisher subprocess')
    parser.add_argument('--rate', type=float, default=1000.0,
                        help='messages per second on each topic (default 1000)')
    parser.add_argument('--duration', type=float, default=60.0,
                        help='seconds of publishing (default 60)')
    parser.add_argument('--compression', choices=['zstd', 'none'], default='zstd',
                        help='auv_bag record --compression (default zstd)')
    parser.add_argument('--keep', action='store_true', help='keep the bag directory')
    parser.add_argument('--report', type=Path, help='publish: where to write the JSON report')
    args = parser.parse_args(argv)
    if args.mode == 'publish':
        if args.report is None:
            parser.error('publish needs --report')
        return publish(args.rate, args.duration, args.report)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    domain = isolate_this_process()
    work = Path(tempfile.mkdtemp(prefix='auv_bench_recorder_'))
    print(f'recorder throughput on ROS_DOMAIN_ID {domain}: {len(BENCH_TOPICS)} topics '
          f'({", ".join(BENCH_TOPICS)}) at {args.rate:g} Hz each for {args.duration:g} s, '
          f'SUITE_QOS, into auv_bag record --compression {args.compression}; not published: '
          f'{", ".join(RARE_TOPICS)}; logs in {work}')
    print('machine:')
    print_machine_info()
    return run(args, work)


if __name__ == '__main__':
    sys.exit(main())
