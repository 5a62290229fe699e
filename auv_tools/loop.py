"""`auv_loop`: the closed loop of the three nodes (sim, observer, controller) in one command,
in real time (default) or `--lockstep`, the launch-file equivalent for users without
`ros2 launch` (those with it: launch/auv_loop.launch.xml starts the same executables with the
same params files and arguments).

Each node gets its params file with every parameter at its default (config/auv_<role>.yaml,
found in the source tree or in an installed share/auv_diving_control/config, as the vehicle
profiles are), then config/lockstep.yaml with --lockstep, then each --params-file that has a
section for it, in the order given; then `-p` for what the command line chose (--controller,
--observer, --profile, and on the sim `lockstep`, `end_time` from --duration and, in lockstep,
`lockstep_min_subscribers` / `lockstep_start_delay`). The nodes start the way `make demo` and
the campaign start them (auv_tools.run.LoopRun), on the user's ROS_DOMAIN_ID and discovery
settings (never a private domain: the loop is there to be watched from other terminals).

It prints the domain, the namespace and each node's log file, and runs until --duration s of
vehicle time or until Ctrl-C / SIGTERM: every node then gets SIGINT and is waited for, and the
exit code is 0 when each exited 0. A node that exits by itself is reported with the tail of
its log (exit 1). A bad argument is refused with one line naming what is valid (exit 2), as
the nodes refuse theirs (auv_ros.ros_main)."""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

PROGRAM = 'auv_loop'
ROLES = ('sim', 'observer', 'controller')
NODE_NAMES = {role: f'auv_{role}' for role in ROLES}
EXIT_FAILED = 1                        # a node exited by itself, or the run did not finish
EXIT_REFUSED = 2                       # a bad argument (as the nodes' start-up refusals)
CTRL_C_GRACE = 3.0                     # s for the nodes to stop on a terminal's Ctrl-C
_MISSING = object()


class UsageError(Exception):
    """An argument auv_loop refuses; its message is the one line printed."""


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are UsageError (one line with the valid options), not exit."""

    def error(self, message: str):
        raise UsageError(f'{message}; valid options: {valid_options(self)}')


def valid_options(parser: argparse.ArgumentParser) -> str:
    """The options of `parser` with their metavariables, on one line."""
    shown = []
    for action in parser._actions:
        if not action.option_strings or isinstance(action, argparse._HelpAction):
            continue
        name = max(action.option_strings, key=len)
        metavar = action.metavar or (action.dest.upper() if action.nargs != 0 else '')
        shown.append(f'{name} {metavar}'.strip())
    return ', '.join(shown) + ' (auv_loop --help)'


def parser() -> _Parser:
    p = _Parser(prog=PROGRAM, description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog='The README section "One command: auv_loop" has examples.')
    p.add_argument('--lockstep', action='store_true',
                   help='deterministic lockstep (the sim publishes /clock and waits for each '
                   'command) instead of real time at the sim\'s sensor_rate')
    p.add_argument('--namespace', default='', metavar='NS',
                   help='namespace of the three nodes, e.g. /auv1 (default: none)')
    p.add_argument('--profile', metavar='NAME|FILE',
                   help='vehicle_profile of every node (default: the params files\', '
                   'remus_thesis)')
    p.add_argument('--controller', metavar='LAW',
                   help='the control law (default: the params files\', lqr)')
    p.add_argument('--observer', metavar='NAME',
                   help='the observer; none = state feedback on ground_truth, no observer '
                   'node (default: the params files\', kalman)')
    p.add_argument('--params-file', action='extend', nargs='+', default=[], metavar='FILE',
                   dest='params_files',
                   help='more params files, applied after the defaults in the order given, '
                   'each to the nodes it has a section for (e.g. config/thesis_conditions.yaml)')
    p.add_argument('--duration', type=float, metavar='S',
                   help='stop at this vehicle time (s; the sim\'s end_time); default: run '
                   'until Ctrl-C')
    p.add_argument('--record', metavar='BAG',
                   help='record the run into this new bag directory (auv_bag record, started '
                   'first; in lockstep it gates the start so the bag begins at t = 0)')
    p.add_argument('--log-dir', metavar='DIR',
                   help='where the node logs go (default: a new auv_loop_* temporary '
                   'directory)')
    return p


def _one_line(text: object) -> str:
    return ' '.join(str(text).split())


def check_domain(environ: Mapping[str, str]) -> str:
    """The ROS_DOMAIN_ID the nodes will use, as printed; UsageError if the nodes would refuse
    it (auv_ros.ros_main's rule)."""
    from auv_ros.ros_main import MAX_DOMAIN_ID
    domain = environ.get('ROS_DOMAIN_ID', '').strip()
    if not domain:
        return '0 (ROS_DOMAIN_ID unset: the default)'
    if not (domain.isascii() and domain.isdigit() and int(domain) <= MAX_DOMAIN_ID):
        raise UsageError(f'ROS_DOMAIN_ID={domain!r}: valid is an integer in [0, '
                         f'{MAX_DOMAIN_ID}] (0-101 on Linux), or unset')
    return domain


def check_namespace(namespace: str) -> str:
    """The namespace as the nodes get it ('' for none, else absolute); UsageError if ROS
    refuses it."""
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace
    name = namespace.strip()
    if name in ('', '/'):
        return ''
    name = '/' + name.strip('/') if not name.startswith('/') else name.rstrip('/')
    try:
        validate_namespace(name)
    except InvalidNamespaceException as exc:
        reason = _one_line(str(exc).split(':\n')[0].split(':  ')[0])
        raise UsageError(f'--namespace {namespace!r}: {reason}; valid: a ROS namespace such '
                         f'as /auv1 (letters, digits, _ and /, not starting with a digit)')
    return name


def check_choice(option: str, value: str | None, valid: Sequence[str]) -> None:
    if value is not None and value not in valid:
        raise UsageError(f'{option} {value!r} is unknown; valid: {", ".join(valid)}')


def parameter_sections(document: Any) -> list[tuple[str, Mapping]]:
    """(node name pattern, its ros__parameters) of a params file document, in file order (as
    auv_ros.ros_params.params_file_sections names them)."""
    found: list[tuple[str, Mapping]] = []

    def walk(mapping: Mapping, prefix: str) -> None:
        for key, value in mapping.items():
            if key == 'ros__parameters' and isinstance(value, Mapping):
                found.append((prefix or '/', value))
            elif isinstance(value, Mapping):
                walk(value, f'{prefix.rstrip("/")}/{str(key).strip("/")}')
    if isinstance(document, Mapping):
        walk(document, '')
    return found


def file_value(documents: Sequence[Any], node: str, name: str) -> object:
    """The value the params file `documents` (in the order given) give the parameter `name`
    (dotted for a group: `reference.type`) of the node `node` (fully qualified): the last one
    wins, as rcl applies them; _MISSING when none sets it."""
    from auv_ros.ros_params import section_applies
    value = _MISSING
    for document in documents:
        for section, parameters in parameter_sections(document):
            if not section_applies(section, node):
                continue
            if name in parameters:
                value = parameters[name]
                continue
            node_value: object = parameters
            for part in name.split('.'):
                node_value = node_value.get(part, _MISSING) \
                    if isinstance(node_value, Mapping) else _MISSING
            if node_value is not _MISSING:
                value = node_value
    return value


@dataclass
class LoopPlan:
    """What auv_loop will run, its arguments checked."""

    spec: Any                              # auv_tools.run.LoopSpec
    log_dir: Path
    domain: str                            # as printed
    controller: str                        # the law the controller will run
    observer: str                          # the observer ('none': state feedback)


def plan(args: argparse.Namespace, environ: Mapping[str, str] | None = None) -> LoopPlan:
    """Check the arguments (UsageError naming what is valid) and make the LoopSpec."""
    from auv_controller_node.laws import LAWS
    from auv_model.profiles import ProfileError, load_profile
    from auv_observer_node.observers import NO_OBSERVER, OBSERVERS
    from auv_ros.ros_params import ConfigurationError, params_file_sections, read_params_files
    from auv_ros.ros_params import section_applies
    from auv_tools.run import LOCKSTEP_PARAMS, LoopSpec, config_dirs, config_file

    domain = check_domain(os.environ if environ is None else environ)
    namespace = check_namespace(args.namespace)
    check_choice('--controller', args.controller, sorted(LAWS))
    check_choice('--observer', args.observer, sorted([*OBSERVERS, NO_OBSERVER]))
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f'--duration {args.duration:g}: valid is a number of seconds > 0 '
                         '(or no --duration: run until Ctrl-C)')
    if args.profile is not None:
        try:
            load_profile(args.profile)
        except ProfileError as exc:
            raise UsageError(f'--profile: {_one_line(exc)}; valid: a vehicle profile name '
                             '(config/vehicles) or a profile YAML file') from None
    defaults = {role: config_file(f'auv_{role}.yaml') for role in ROLES}
    for path in [*defaults.values(), *([LOCKSTEP_PARAMS] if args.lockstep else [])]:
        if not path.is_file():
            raise UsageError(f'params file {path.name} not found in '
                             f'{", ".join(str(d) for d in config_dirs())}; valid: the source '
                             'tree or a colcon install of auv_diving_control')
    try:
        documents = read_params_files([*map(str, defaults.values()),
                                       *([str(LOCKSTEP_PARAMS)] if args.lockstep else []),
                                       *args.params_files])
    except ConfigurationError as exc:
        raise UsageError(_one_line(exc)) from None
    names = {role: f'{namespace}/{NODE_NAMES[role]}' for role in ROLES}
    files: dict[str, list[str]] = {role: [str(defaults[role])] for role in ROLES}
    if args.lockstep:
        for role in ROLES:
            files[role].append(str(LOCKSTEP_PARAMS))
    for name in args.params_files:
        sections = params_file_sections(documents[name])
        roles = [r for r in ROLES if any(section_applies(s, names[r]) for s in sections)]
        if not roles:
            raise UsageError(f'params file {name!r} has no section for {", ".join(names.values())}'
                             f' (its sections: {sections or "none"}); valid: a section '
                             '`/**/auv_sim:` (auv_observer, auv_controller, or `/**:`) with '
                             '`ros__parameters:`')
        for role in roles:
            files[role].append(name)

    def effective(role: str, parameter: str) -> object:
        value = file_value([documents[f] for f in files[role]], names[role], parameter)
        return '?' if value is _MISSING else value

    observer = args.observer or str(effective('observer', 'observer'))
    controller = args.controller or str(effective('controller', 'controller'))
    reference = effective('controller', 'reference.type')
    controller_params = {'reference.type': reference} \
        if isinstance(reference, str) and reference != 'setpoint' else {}
    if args.record is not None and Path(args.record).exists():
        raise UsageError(f'--record {args.record!r} exists; valid: a bag directory that does '
                         'not exist yet')
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix='auv_loop_'))
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        if args.record is not None:
            Path(args.record).resolve().parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f'{_one_line(exc)}; valid: a directory that can be created') from None
    spec = LoopSpec(controller=args.controller,
                    observer=args.observer or (NO_OBSERVER if observer == NO_OBSERVER else None),
                    profile=args.profile, duration=args.duration, lockstep=args.lockstep,
                    controller_params=controller_params, params_files=files,
                    bag=Path(args.record) if args.record else None, namespace=namespace)
    return LoopPlan(spec, log_dir, domain, controller, observer)


def _install(handler) -> None:
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _in_foreground() -> bool:
    """Whether this process is in the foreground process group of its terminal: a Ctrl-C there
    reaches the nodes too (they are in this process's group)."""
    for stream in (sys.stdin, sys.stdout, sys.stderr):
        try:
            if stream is not None and os.isatty(stream.fileno()):
                return os.tcgetpgrp(stream.fileno()) == os.getpgrp()
        except (OSError, ValueError):
            continue
    return False


def _report_exits(processes) -> bool:
    """Print each process that exited with non-zero, with its log's tail; True if none did
    but those stopped by a SIGINT while they were still starting (Python's default handler
    until the node installs its own: exit -2, nothing to clean up yet)."""
    from auv_tools.run import log_tail
    clean = True
    for process in processes:
        if process.returncode == 0:
            continue
        if process.interrupted and process.returncode == -signal.SIGINT:
            print(f'{PROGRAM}: {process.name} was still starting and stopped on the SIGINT '
                  f'(log {process.log_path})', flush=True)
            continue
        clean = False
        print(f'{PROGRAM}: {process.name} exited {process.returncode} (log {process.log_path}): '
              f'{log_tail(process)}', file=sys.stderr, flush=True)
    return clean


def run(loop: LoopPlan, stop: list[int]) -> int:
    """Start the loop, wait for its end (--duration), a signal (appended to `stop` by the
    handler main installed) or a node's exit, and stop it."""
    from auv_tools.launching import discover_as, node_environment
    from auv_tools.run import LoopRun

    handler = signal.getsignal(signal.SIGINT)
    spec = loop.spec
    discover_as(node_environment())          # this process's watcher discovers as the nodes
    environment = node_environment()
    with LoopRun(spec, loop.log_dir, watch=True) as run:
        _install(handler)                    # after rclpy.init: its handlers replaced
        mode = 'lockstep' if spec.lockstep else 'real time'
        print(f'{PROGRAM}: {mode} loop of {loop.controller} + {loop.observer} on ROS_DOMAIN_ID '
              f'{loop.domain}, namespace {spec.namespace or "/"}, discovery range '
              f'{environment.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "SUBNET (default)"}'
              + (f', static peers {environment["ROS_STATIC_PEERS"]}'
                 if environment.get('ROS_STATIC_PEERS') else ''), flush=True)
        started = not stop and run.start()
        for process in [*([run.recorder] if run.recorder else []), *run.processes]:
            print(f'  {process.name:<20} log: {process.log_path}', flush=True)
        if spec.bag is not None and started:
            print(f'  recording to {spec.bag}', flush=True)
        finished = False
        if started:
            until = f't = {spec.duration:g} s of vehicle time or ' if spec.duration else ''
            print(f'{PROGRAM}: running until {until}Ctrl-C', flush=True)
            ok = run.wait(lambda: bool(stop) or run.watcher.finished, what='a signal')
            finished = ok and not stop
            if finished:
                finished = run.wait_for_end()
        processes = [*([run.recorder] if run.recorder else []), *run.processes]
        if stop and stop[0] == signal.SIGINT and _in_foreground():
            # A Ctrl-C in the terminal reached every node too: they stop by themselves. A
            # second SIGINT from stop() could find one already in the interpreter's exit
            # (default handler back: killed, -2); those still running after the grace get it.
            run.session.wait(lambda: all(p.process.poll() is not None for p in processes),
                             CTRL_C_GRACE)
            for process in processes:
                process.interrupted = process.interrupted or process.process.poll() is not None
        reason = run.outcome.failed
        outcome = run.stop()
    if stop:
        print(f'{PROGRAM}: stopped on {signal.Signals(stop[0]).name}', flush=True)
    elif finished:
        print(f'{PROGRAM}: reached t = {spec.duration:g} s', flush=True)
    clean = _report_exits(outcome.processes)
    if reason and clean:                 # not a node's exit, reported above: a time-out
        print(f'{PROGRAM}: the loop failed: {reason}', file=sys.stderr, flush=True)
    if clean and not reason:
        stopped = 'exited 0' if all(p.returncode == 0 for p in outcome.processes) else 'stopped'
        print(f'{PROGRAM}: every node {stopped}; the sim: {run.watcher.describe_sim()}',
              flush=True)
    return 0 if clean and not reason else EXIT_FAILED


def main(argv: list[str] | None = None) -> int:
    """auv_loop's entry point: the exit code (module docstring)."""
    stop: list[int] = []

    def on_signal(signum, frame) -> None:
        stop.append(signum)
    # From the start: a Ctrl-C while the arguments are checked (the imports take seconds)
    # only means that nothing is started. The caller's handlers are back on return.
    previous = [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]
    _install(on_signal)
    try:
        args = parser().parse_args(sys.argv[1:] if argv is None else argv)
        loop = plan(args)
    except UsageError as exc:
        print(f'{PROGRAM}: cannot start: {exc}', file=sys.stderr, flush=True)
        return EXIT_REFUSED
    try:
        return run(loop, stop)
    except Exception as exc:            # e.g. an entry point not installed: one line, no trace
        print(f'{PROGRAM}: {type(exc).__name__}: {_one_line(exc)}', file=sys.stderr, flush=True)
        return EXIT_FAILED
    finally:
        for number, handler in zip((signal.SIGINT, signal.SIGTERM), previous):
            signal.signal(number, handler)


if __name__ == '__main__':
    raise SystemExit(main())
