"""`auv_bag record|info|reindex|play|reestimate|analyze|campaign`: the command-line front end.

Exit codes: 0 done; 1 a recording or playback that failed while it ran; EXIT_USAGE (2) an input
that cannot be used, after one line `auv_bag VERB: error: <reason>` on stderr and no traceback:
a missing, empty or corrupt bag path, an unusable metadata.yaml (`info`), a bag with no loop
data (`analyze`) or nothing to play (`play`), option values out of range, ROS arguments rcl
refuses (`record`, `play`)."""

from __future__ import annotations

import argparse
import datetime
import math
import shutil
import sys
from pathlib import Path

from auv_bag.bagfile import COMPRESSIONS, DEFAULT_CHUNK_SIZE, BagError, check_output
from auv_bag.metadata import MetadataError
from auv_bag.scan import ScanError

EXIT_USAGE = 2
# --hold-lockstep without topics: what the README's lockstep loop (with an observer) publishes
# at every step besides ground_truth (auv_tools.launching.loop_topics()).
HOLD_DEFAULT = ('depth', 'imu', 'stern_plane', '/clock', 'stern_plane_cmd', 'state_estimate')
# Bounds of the float options (beyond them a duration in ns or a timer period overflows).
MAX_SECONDS = 1e9                  # --start-offset, --max-bag-duration (s; 31 years)
MAX_RATE = 1e6                     # --rate
MAX_CLOCK_HZ = 1e4                 # --clock


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='auv_bag', description=__doc__)
    verbs = parser.add_subparsers(dest='verb', required=True)
    record = verbs.add_parser('record', help='record the suite topics into a rosbag2 MCAP bag',
                              epilog='ROS arguments follow --ros-args (e.g. -r __ns:=/auv1).')
    record.add_argument('-o', '--output', help='bag directory to create '
                        '(default: rosbag2_YYYY_MM_DD-HH_MM_SS)')
    record.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='record only these suite topics (default: all)')
    record.add_argument('--compression', choices=sorted(COMPRESSIONS), default='zstd',
                        help='MCAP chunk compression (default zstd)')
    record.add_argument('--chunk-size', type=int, default=DEFAULT_CHUNK_SIZE,
                        help='MCAP chunk size in bytes (default %(default)s)')
    record.add_argument('--max-bag-size', type=int, default=0, metavar='BYTES',
                        help='split into NAME_1.mcap, ... at this file size (0: never)')
    record.add_argument('--max-bag-duration', type=float, default=0.0, metavar='SECONDS',
                        help='split after this much recorded time per file (0: never)')
    record.add_argument('--lockstep-gate', nargs='+', metavar='TOPIC',
                        help='subscribe to ground_truth only once these topics have a matched '
                        'publisher, so that a lockstep sim counting the recorder '
                        '(lockstep_min_subscribers) holds t = 0 until the recorder hears '
                        'every node; the scripts\' form, which needs the sim\'s '
                        'lockstep_start_delay too (--hold-lockstep does not; docs/bags.md)')
    record.add_argument('--hold-lockstep', nargs='*', metavar='TOPIC',
                        help='hold a lockstep sim that counts the recorder '
                        '(lockstep_min_subscribers: 1) at t = 0 until the recorder has '
                        'received the t = 0 sample on ground_truth and these topics (default: '
                        f'{" ".join(HOLD_DEFAULT)}; name them for a loop without an observer '
                        'or with a generated depth_setpoint) (docs/bags.md)')
    record.add_argument('--use-sim-time', action='store_true',
                        help='stamp receive times with the /clock time')
    info = verbs.add_parser('info', help='summarise a bag directory or .mcap file (salvages '
                            'truncated files)')
    info.add_argument('bag')
    reindex = verbs.add_parser('reindex', help='rebuild metadata.yaml from the .mcap files')
    reindex.add_argument('bag')
    play = verbs.add_parser('play', help='republish a rosbag2 MCAP bag with its recorded timing',
                            epilog='ROS arguments follow --ros-args (e.g. -r __ns:=/auv1).')
    play.add_argument('bag', help='bag directory or .mcap file')
    play.add_argument('--rate', type=float, default=1.0, help='playback speed (default 1)')
    play.add_argument('--loop', action='store_true', help='repeat until Ctrl-C')
    play.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    play.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                      help='publish topic FROM as TO (repeatable)')
    play.add_argument('--start-offset', type=float, default=0.0, metavar='SECONDS',
                      help='start this many seconds (bag time) after the first message')
    play.add_argument('--clock', type=float, nargs='?', const=100.0, default=0.0,
                      metavar='HZ', help='publish /clock from the bag time at HZ of wall time '
                      '(default 100) and before each message; the recorded /clock is not '
                      'replayed')
    play.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                      help='wait (up to 10 s) until every topic has N subscribers')
    from auv_bag import analyze_cli, campaign, montecarlo_cli
    analyze_cli.add_parser(verbs)
    campaign.add_parser(verbs)
    montecarlo_cli.add_parser(verbs)
    again = verbs.add_parser(
        'reestimate', help='re-run an observer over a bag without DDS, write its estimates '
        'into a new bag and print the error RMS against ground_truth')
    again.add_argument('bag', help='bag directory or .mcap file')
    again.add_argument('--observer', help='observer to run (default: the recorded observer '
                       'parameter of the observer node, else luenberger)')
    again.add_argument('-p', '--param', action='append', default=[], metavar='NAME:=VALUE',
                       help='observer parameter (eps:=0.002) or observer node parameter '
                       '(initialize_from_measurement, initial_estimate, publish_rate); '
                       'repeatable; default: the values recorded in /parameter_events')
    again.add_argument('-o', '--output', help='bag to create (default: BAG_reestimated)')
    again.add_argument('--topic', default='state_estimate_reestimated',
                       help='estimate topic in the new bag (default %(default)s)')
    again.add_argument('--vehicle-profile', help='vehicle profile (default: the observer '
                       "node's recorded vehicle_profile, else remus_thesis)")
    again.add_argument('--namespace', default='', help='namespace of the recorded topics')
    again.add_argument('--observer-node', default='/auv_observer',
                       help='node whose recorded parameters give the defaults')
    again.add_argument('--no-wait-for-command', action='store_true',
                       help='do not wait for the command answering the previous sample '
                       '(a real-time bag; the default is the lockstep rule)')
    return parser


def _reestimate(options: argparse.Namespace) -> int:
    from auv_bag.reestimate import parse_assignments, reestimate

    result = reestimate(options.bag, options.observer, parse_assignments(options.param),
                        options.output, options.topic, options.vehicle_profile,
                        options.namespace, options.observer_node,
                        not options.no_wait_for_command)
    print(result.report())
    return 0


def _check_range(value: float, name: str, low: float, high: float) -> None:
    """BagError unless low <= value <= high (finite)."""
    if not (math.isfinite(value) and low <= value <= high):
        raise BagError(f'{name} {value:g}: must be a finite number in [{low:g}, {high:g}]')


def _init_ros(ros_args: list[str]) -> list[int]:
    """init_with_stop_flag with the command line's --ros-args, checked first as the node entry
    points check theirs (auv_ros.ros_main.check_command_line: rcl's init would log an error of
    its own besides its refusal); a refusal is a BagError with their one-line reason."""
    from auv_ros.ros_main import (STARTUP_ERRORS, check_command_line, init_with_stop_flag,
                                  startup_reason)
    argv = ['auv_bag', *ros_args]
    try:
        check_command_line(argv)
        return init_with_stop_flag(argv)
    except STARTUP_ERRORS as exc:
        raise BagError(startup_reason(exc)) from exc


def _play(options: argparse.Namespace, ros_args: list[str]) -> int:
    import rclpy
    from auv_bag.player import BagPlayer, parse_remaps

    _check_range(options.rate, '--rate', 1e-9, MAX_RATE)
    _check_range(options.start_offset, '--start-offset', 0.0, MAX_SECONDS)
    _check_range(options.clock, '--clock', 0.0, MAX_CLOCK_HZ)
    remaps = parse_remaps(options.remap)
    stop = _init_ros(ros_args)
    node = None
    try:
        node = BagPlayer(options.bag, options.rate, options.loop, options.topics, remaps,
                         options.start_offset, options.clock)
        if not len(node.messages):
            raise BagError(f'{options.bag}: no message to play'
                           + (f' on {options.topics}' if options.topics else ''))
        print(f'playing {len(node.messages)} messages on {len(node.publishers_by_topic)} '
              'topic(s); Ctrl-C stops', flush=True)
        if options.wait_for_subscribers:
            node.wait_for_subscribers(options.wait_for_subscribers)
        node.start()
        # The playback thread publishes; this thread only waits for it or for a signal.
        while not stop and not node.wait(0.1):
            pass
        node.stop()
        node.drain()
        print(node.summary(), flush=True)
        if node.error is not None:
            print(f'auv_bag play: error: {node.error}', file=sys.stderr)
            return 1
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def _record(options: argparse.Namespace, ros_args: list[str]) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from auv_bag.recorder import BagRecorder, suite_topic

    output = Path(options.output or datetime.datetime.now().strftime(
        'rosbag2_%Y_%m_%d-%H_%M_%S'))
    for value, name in ((options.chunk_size, '--chunk-size'),
                        (options.max_bag_size, '--max-bag-size'),
                        (options.max_bag_duration, '--max-bag-duration')):
        if value < 0 or (name == '--chunk-size' and value == 0):
            raise BagError(f'{name} must be positive')
    _check_range(options.max_bag_duration, '--max-bag-duration', 0.0, MAX_SECONDS)
    for topic in options.topics or []:
        suite_topic(topic)
    check_output(output)

    stop = _init_ros(ros_args)
    node = None
    code = 0
    try:
        overrides = [Parameter('use_sim_time', value=True)] if options.use_sim_time else []
        node = BagRecorder(output, options.topics, options.compression, options.chunk_size,
                           options.max_bag_size, options.max_bag_duration,
                           gate=options.lockstep_gate, parameter_overrides=overrides,
                           hold=None if options.hold_lockstep is None
                           else options.hold_lockstep or list(HOLD_DEFAULT))
        print(f'recording {len(node.counts)} topic(s) into {node.path}; Ctrl-C stops',
              flush=True)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # A bounded wait: the flag set by SIGINT/SIGTERM is seen within 0.1 s, and a signal
        # never interrupts a half-written chunk.
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    except Exception:
        if node is None and output.exists():
            shutil.rmtree(output, ignore_errors=True)
        raise
    finally:
        if node is not None:
            print(node.close(), flush=True)
            code = 1 if node.error else 0
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if '--ros-args' in argv:
        cut = argv.index('--ros-args')
        argv, ros_args = argv[:cut], argv[cut:]
    options = _parser().parse_args(argv)
    try:
        if options.verb == 'record':
            return _record(options, ros_args)
        if options.verb == 'play':
            return _play(options, ros_args)
        if options.verb == 'reestimate':
            return _reestimate(options)
        if hasattr(options, 'run'):                     # analyze, campaign
            return options.run(options)
        from auv_bag.bag_info import info_text, load, reindex
        if options.verb == 'info':
            print(info_text(load(options.bag)))
            return 0
        metadata = reindex(options.bag)
        print(f'wrote {Path(options.bag) / "metadata.yaml"}: {metadata.message_count} messages '
              f'in {len(metadata.files)} file(s), {len(metadata.topics)} topic(s)')
        return 0
    except (BagError, ScanError, MetadataError, OSError) as exc:
        print(f'auv_bag {options.verb}: error: {" ".join(str(exc).split())}', file=sys.stderr)
        return EXIT_USAGE


if __name__ == '__main__':
    sys.exit(main())
