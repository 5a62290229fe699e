"""`auv_bag record|info|reindex`: the command-line front end."""

from __future__ import annotations

import argparse
import datetime
import shutil
import signal
import sys
from pathlib import Path

from auv_bag.bagfile import COMPRESSIONS, DEFAULT_CHUNK_SIZE, BagError, check_output
from auv_bag.scan import ScanError

EXIT_USAGE = 2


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
    record.add_argument('--use-sim-time', action='store_true',
                        help='stamp receive times with the /clock time')
    info = verbs.add_parser('info', help='summarise a bag directory or .mcap file (salvages '
                            'truncated files)')
    info.add_argument('bag')
    reindex = verbs.add_parser('reindex', help='rebuild metadata.yaml from the .mcap files')
    reindex.add_argument('bag')
    return parser


def _record(options: argparse.Namespace, ros_args: list[str]) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from auv_bag.recorder import BagRecorder, suite_topic

    output = Path(options.output or datetime.datetime.now().strftime(
        'rosbag2_%Y_%m_%d-%H_%M_%S'))
    for value, name in ((options.chunk_size, '--chunk-size'),
                        (options.max_bag_size, '--max-bag-size'),
                        (options.max_bag_duration, '--max-bag-duration')):
        if value < 0 or (name == '--chunk-size' and value == 0):
            raise BagError(f'{name} must be positive')
    for topic in options.topics or []:
        suite_topic(topic)
    check_output(output)

    stop = []

    def interrupt(signum, frame) -> None:
        stop.append(signum)
    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    rclpy.init(args=['auv_bag', *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        overrides = [Parameter('use_sim_time', value=True)] if options.use_sim_time else []
        node = BagRecorder(output, options.topics, options.compression, options.chunk_size,
                           options.max_bag_size, options.max_bag_duration,
                           parameter_overrides=overrides)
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
        from auv_bag.bag_info import info_text, load, reindex
        if options.verb == 'info':
            print(info_text(load(options.bag)))
            return 0
        metadata = reindex(options.bag)
        print(f'wrote {Path(options.bag) / "metadata.yaml"}: {metadata.message_count} messages '
              f'in {len(metadata.files)} file(s), {len(metadata.topics)} topic(s)')
        return 0
    except (BagError, ScanError, OSError) as exc:
        print(f'auv_bag {options.verb}: error: {exc}', file=sys.stderr)
        return EXIT_USAGE


if __name__ == '__main__':
    sys.exit(main())
