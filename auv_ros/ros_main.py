"""Entry-point wrapper: check the command line, spin one node, survive its callbacks' exceptions,
exit cleanly on Ctrl-C or external shutdown.

Exit codes: 0 after Ctrl-C, SIGTERM or an external shutdown; EXIT_REFUSED (2) when the node
cannot start with what it was given, after ONE line `cannot start: <reason>` that names the
argument, file or parameter and what is valid, never a traceback. Refused at start-up:
- a command line rcl cannot parse (malformed `-p`, `-r`, `--params-file`, `--log-level`, `-e`,
  unknown arguments after --ros-args: rcl's RCLInvalidROSArgsError / UnknownROSArgsError,
  raised by `rclpy.utilities.remove_ros_args` before anything starts) and arguments outside
  --ros-args (`--help` prints the usage and exits 0);
- a params file that is missing, not a regular file, not UTF-8, larger than 1 MiB, nested
  deeper than 32 levels (`ros_params.read_params_files`), invalid for rcl, or with no section
  for this node; an override of a parameter the node does not declare
  (`ros_params.check_overrides`, from the node's ParameterSet.declare_groups, before the node
  logs anything);
- a parameter value the node refuses (ConfigurationError from the node: range, type, length,
  vehicle profile), a name rclpy refuses (NameValidationException), a value of the wrong type
  for a parameter rclpy declares itself (`use_sim_time`: ParameterException) and rcl/rmw
  failing to create the node (RCLError); a ROS_DOMAIN_ID that is not an integer in
  [0, MAX_DOMAIN_ID].

Discovery: before rclpy.init (`init_with_stop_flag`, which `auv_bag record` and `play` use too)
every node applies the suite's Fast DDS profile, config/fastdds_localhost.xml (discovery
announcements every 250 ms instead of Fast DDS's 3 s, so a node or recorder started beside
running ones is matched within a fraction of a second), from the source tree or a colcon
install (share/auv_diving_control/config/), unless the user chose one:
FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE set, a
DEFAULT_FASTRTPS_PROFILES.xml in the working directory (Fast DDS loads it), or
AUV_FASTDDS_PROFILE=none (Fast DDS's own defaults). `suite_discovery` is the one lookup
(auv_tools.launching.node_environment uses it for the processes it starts).

Logging: every line, start-up refusals included, is under the node's own logger name (its
name and namespace after the command line's remaps, as rcl names a node's logger).

Callbacks: rclpy re-raises a callback's exception from `executor.spin_once`. The spin loop
catches it (`CallbackGuard`), counts it in `node.callback_errors` (a Counter by exception type
name, which the nodes report on /diagnostics) and logs one line per exception type at most
every CALLBACK_LOG_THROTTLE s, 'callback failed: <Type>: <message>; <n> so far', without a
traceback, and keeps spinning."""

from __future__ import annotations

import os
import re
import signal
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, Callable, Mapping

from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rclpy.validate_namespace import validate_namespace
from rclpy.validate_node_name import validate_node_name

from auv_model.config_paths import find_config
from auv_ros.log_throttle import KeyedThrottle
from auv_ros.messages import parameter_type_refusal
from auv_ros.ros_params import (ConfigurationError, expect_command_line, params_file_arguments,
                                read_params_files, ros_flag_values)

EXIT_REFUSED = 2
# Fast DDS derives its ports from the domain: above 232 they exceed 65535 (and it exits 1 with
# an error of its own); 0-101 also stay clear of Linux's ephemeral ports.
MAX_DOMAIN_ID = 232
CALLBACK_LOG_THROTTLE = 2.0        # s between two log lines of one exception type
_MESSAGE_LIMIT = 400               # characters of a callback's exception message in a log line
_REASON_LIMIT = 1500               # characters of a start-up refusal (it lists what is valid)
# What rclpy raises for a command line, a name or a parameter it cannot use (besides
# ConfigurationError, the suite's own refusals).
_RCL_ERRORS = (_rclpy.RCLError, _rclpy.RCLInvalidROSArgsError, _rclpy.UnknownROSArgsError)
STARTUP_ERRORS = (ConfigurationError, NameValidationException, ParameterException,
                  *_RCL_ERRORS)
ROS_ARGUMENTS = ('-p NAME:=VALUE, --params-file FILE, -r FROM:=TO, --log-level LEVEL, '
                 '-e ENCLAVE, --enable/--disable-rosout-logs, --enable/--disable-stdout-logs, '
                 '-- (ends the ROS arguments)')
_VALID_REMAP = ('valid: -r FROM:=TO with ROS names (letters, digits, _, / and ~; no token '
                'starts with a digit), -r __ns:=/NAMESPACE, -r __node:=NAME')
# What is valid for each kind of argument rcl names in its refusal.
_VALID_FORMS = (
    (('parameter override', '-p flag'),
     'valid: -p NAME:=VALUE with VALUE a YAML scalar or a list of one type, e.g. '
     '-p sensor_rate:=50.0 or -p initial_state:=[1.0,0.0,0.0,0.0]'),
    (('params file', '--params-file flag'),
     'valid: --params-file FILE, a YAML file `<node>: {ros__parameters: {<name>: <value>}}` '
     'such as config/auv_sim.yaml'),
    (('remap', '-r flag'), _VALID_REMAP),
    (('log level', '--log-level flag'),
     'valid: --log-level LEVEL or --log-level LOGGER:=LEVEL, LEVEL one of debug, info, warn, '
     'error, fatal'),
    (('enclave', '-e flag'), 'valid: -e ENCLAVE, an absolute name such as /auv'),
)
# The suite's Fast DDS discovery profile (module docstring) and how a user overrides it.
FASTDDS_PROFILE_NAME = 'fastdds_localhost.xml'
FASTDDS_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
FASTDDS_OPT_OUT = 'AUV_FASTDDS_PROFILE'          # =none: Fast DDS's own discovery defaults
FASTDDS_CWD_PROFILE = 'DEFAULT_FASTRTPS_PROFILES.xml'   # Fast DDS loads it from the cwd
_RCL_LOCATION = re.compile(r',? at [^,\s]+:\d+')       # ", at /project/src/rcl/arguments.c:380"
_RCL_PREFIXES = ('failed to initialize rcl: ', 'Failed to parse ROS arguments: ')


def suite_fastdds_profile(module: str | Path = __file__,
                          env: Mapping[str, str] | None = None) -> Path | None:
    """The suite's Fast DDS profile, found as every config file is (auv_model.config_paths,
    from `module`: the source tree, a colcon install, sys.prefix, AMENT_PREFIX_PATH). None if
    none exists."""
    return find_config(FASTDDS_PROFILE_NAME, module, env)


def user_chose_discovery(env: Mapping[str, str], cwd: str | Path | None = None) -> bool:
    """Whether `env` (and the working directory) already decide the Fast DDS profile: a
    profiles variable set, a DEFAULT_FASTRTPS_PROFILES.xml in `cwd` (default: this process's),
    or the opt-out AUV_FASTDDS_PROFILE=none."""
    if any(env.get(name) for name in FASTDDS_VARIABLES):
        return True
    if env.get(FASTDDS_OPT_OUT, '').strip().lower() == 'none':
        return True
    return (Path.cwd() if cwd is None else Path(cwd)).joinpath(FASTDDS_CWD_PROFILE).is_file()


def suite_discovery(env: Mapping[str, str], cwd: str | Path | None = None) -> dict[str, str]:
    """The variables a process started in `env` needs for the suite's discovery settings:
    {FASTRTPS_DEFAULT_PROFILES_FILE: the suite's profile}, or {} when the user chose
    (user_chose_discovery) or no profile is installed."""
    if user_chose_discovery(env, cwd):
        return {}
    profile = suite_fastdds_profile(env=env)
    return {FASTDDS_VARIABLES[0]: str(profile)} if profile is not None else {}


def use_suite_discovery() -> dict[str, str]:
    """Apply suite_discovery to this process's environment (call it before rclpy.init: Fast
    DDS reads the profile when the first participant is created). Returns what was set."""
    extra = suite_discovery(os.environ)
    os.environ.update(extra)
    return extra


def node_logger_name(name: str, argv: list[str]) -> str:
    """The logger name rcl gives the node `name` started with `argv`: its namespace and name
    after the `__ns` and `__node` remaps (global, or `name:__node:=...`), '/' as '.', without
    the leading one (`-r __ns:=/auv1` -> 'auv1.auv_sim'). Remaps that are not valid names are
    ignored (the refusal then names them)."""
    namespace = '/'
    renamed = name
    for _, rule in ros_flag_values(argv, ('-r', '--remap')):
        source, _, target = rule.partition(':=')
        scope, _, key = source.rpartition(':')
        if scope not in ('', name):
            continue
        try:
            if key == '__ns':
                validate_namespace(target)
                namespace = target
            elif key in ('__node', '__name'):
                validate_node_name(target)
                renamed = target
        except NameValidationException:
            continue
    return '.'.join([*(part for part in namespace.split('/') if part), renamed])


def one_line(text: str, limit: int = _MESSAGE_LIMIT) -> str:
    """`text` on one line (whitespace runs collapsed), cut to `limit` characters."""
    line = ' '.join(str(text).split())
    return line if len(line) <= limit else line[:limit - 4] + ' ...'


def startup_reason(exc: BaseException) -> str:
    """The one-line reason of a start-up refusal: what was refused (rcl names the argument)
    and what is valid, without rcl's source locations."""
    if isinstance(exc, _rclpy.UnknownROSArgsError):
        return one_line(f'unknown ROS argument(s) {exc} after --ros-args; valid: '
                        f'{ROS_ARGUMENTS}', _REASON_LIMIT)
    if not isinstance(exc, _RCL_ERRORS):
        return one_line(str(exc), _REASON_LIMIT)
    text = _RCL_LOCATION.sub('', str(exc))
    for prefix in _RCL_PREFIXES:
        text = text.removeprefix(prefix)
    # rcl's lexer details ("Expected lexeme type (19) not found") name no rule a user knows.
    text = re.sub(r'\. Error: (error not set|Expected lexeme[^.]*|Expecting token or '
                  r'wildcard)\s*$', '', text.strip())
    lowered = text.lower()
    for keys, valid in _VALID_FORMS:
        if any(key.lower() in lowered for key in keys):
            return one_line(f'{text.rstrip(".")}; {valid}', _REASON_LIMIT)
    return one_line(f'{text.rstrip(".")}; valid ROS arguments: {ROS_ARGUMENTS}', _REASON_LIMIT)


def usage(program: str) -> str:
    return (f'usage: {Path(program).name} [--ros-args [-p NAME:=VALUE] [--params-file FILE] '
            '[-r FROM:=TO] [--log-level LEVEL] ...]; parameters and defaults: config/*.yaml, '
            'README')


def check_command_line(argv: list[str]) -> tuple[list[str], dict[str, Any]]:
    """(the non-ROS arguments after the program name, {params file: document}) of a command
    line, checked without initialising anything, in this order (ConfigurationError unless
    said otherwise): ROS_DOMAIN_ID (Fast DDS would exit with an error of its own); namespace
    and node-name remaps, with rclpy's validators, which say what is wrong with the name (rcl
    would log a warning of its own besides its refusal); the params files
    (`ros_params.read_params_files`); then every ROS argument with rcl's own parser
    (_RCL_ERRORS)."""
    domain = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if domain and not (domain.isascii() and domain.isdigit() and int(domain) <= MAX_DOMAIN_ID):
        raise ConfigurationError(f'ROS_DOMAIN_ID={domain!r}: valid is an integer in [0, '
                                 f'{MAX_DOMAIN_ID}] (0-101 on Linux), or unset')
    for _, rule in ros_flag_values(argv, ('-r', '--remap')):
        source, _, target = rule.partition(':=')
        validate = {'__ns': validate_namespace, '__node': validate_node_name,
                    '__name': validate_node_name}.get(source.rsplit(':', 1)[-1])
        if validate is not None:
            try:
                validate(target)
            except NameValidationException as exc:
                reason = str(exc).splitlines()[0].rstrip(':')
                raise ConfigurationError(f"remap rule '-r {rule}': {reason}; "
                                         f'{_VALID_REMAP}') from exc
    documents = read_params_files(params_file_arguments(argv))
    return remove_ros_args(argv)[1:], documents


def init_with_stop_flag(args: list[str]) -> list[int]:
    """rclpy.init(args) with the suite's discovery settings (use_suite_discovery) and without
    rclpy's signal handler: SIGINT and SIGTERM only append to the returned list, which the
    caller's spin loop checks between callbacks, so a signal never interrupts a callback, a
    write or a call into rclpy's C++."""
    use_suite_discovery()
    stop: list[int] = []

    def interrupt(signum, frame) -> None:
        stop.append(signum)
    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return stop


class CallbackGuard:
    """Count and log the exceptions callbacks raise (module docstring): into the node's
    `callback_errors` Counter when it has one, else into the guard's own; one log line per
    exception type at most every `throttle` s of `clock`. Requests refused before their
    callback runs (`reject`: bad input, not a callback error) go into the node's
    `rejected_requests` Counter when it has one, else into the guard's own `rejected`."""

    def __init__(self, node: Node, throttle: float = CALLBACK_LOG_THROTTLE,
                 clock: Callable[[], float] = time.monotonic) -> None:
        counter = getattr(node, 'callback_errors', None)
        self.counts: Counter[str] = counter if isinstance(counter, Counter) else Counter()
        rejected = getattr(node, 'rejected_requests', None)
        self.rejected: Counter[str] = rejected if isinstance(rejected, Counter) else Counter()
        self._logger = node.get_logger()
        self._throttle = KeyedThrottle(throttle, clock)

    def reject(self, key: str, reason: str) -> None:
        """A request refused for `reason` before its callback ran: counted under `key`, one
        warning per key at most every `throttle` s, with the counts so far."""
        self.rejected[key] += 1
        if self._throttle.due(('rejected', key)):
            self._logger.warn(one_line(f'refused a request: {reason}; refused so far '
                                       f'{dict(self.rejected)}'))

    def __call__(self, exc: Exception) -> None:
        kind = type(exc).__name__
        self.counts[kind] += 1
        if self._throttle.due(kind):
            self._logger.error(one_line(f'callback failed: {kind}: {exc}; '
                                        f'{self.counts[kind]} so far'))


def answer_every_request(node: Node, guard: CallbackGuard) -> None:
    """Make each of the node's services answer every request: a set-parameters request with
    a parameter type id rclpy does not know (its parameter service would raise ValueError on
    it before the node sees it: auv_ros.messages.parameter_type_refusal) is refused with the
    reason and counted as a rejected request ('parameter_type_unknown', `guard.reject`); a
    request its callback raises on is refused with the exception, counted and logged by
    `guard` as a callback error. The client never waits for an answer that never comes."""
    for service in node.services:
        service.callback = _answering(service.callback, guard)


def _answering(callback: Callable, guard: CallbackGuard) -> Callable:
    def answer(request, response):
        refusal = parameter_type_refusal(getattr(request, 'parameters', ()))
        if refusal is not None:               # bad input: rejected, not raised
            guard.reject('parameter_type_unknown', refusal)
            return _refused(request, response, f'request refused: {refusal}')
        try:
            return callback(request, response)
        except Exception as exc:            # answered as a refusal, never left hanging
            guard(exc)
            return _refused(request, response, f'request refused: {type(exc).__name__}: {exc}')
    return answer


def _refused(request, response, reason: str):
    """`response` refusing every parameter of a set-parameters `request` for `reason`."""
    reason = one_line(reason)
    if hasattr(response, 'results'):          # SetParameters
        response.results = [SetParametersResult(successful=False, reason=reason)
                            for _ in getattr(request, 'parameters', ())]
    elif hasattr(response, 'result'):         # SetParametersAtomically
        response.result = SetParametersResult(successful=False, reason=reason)
    return response


def spin_guarded(node: Node, stop: list[int], guard: CallbackGuard | None = None) -> None:
    """Spin `node` on its context until that shuts down or `stop` has a signal; an exception
    a callback raises is counted and logged by `guard` (default: a CallbackGuard of the node)
    and the spin goes on."""
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    guard = guard or CallbackGuard(node)
    answer_every_request(node, guard)
    try:
        # A bounded wait returns to the interpreter at least every 0.1 s, so the flag is seen
        # even when nothing arrives (a stopped lockstep sim freezes the sim clock).
        while node.context.ok() and not stop:
            try:
                executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                break
            except Exception as exc:        # a callback's: counted and logged, never fatal
                guard(exc)
    finally:
        executor.shutdown()


def _refuse(exc: BaseException, logger: str) -> int:
    rclpy.logging.get_logger(logger).fatal(f'cannot start: {startup_reason(exc)}')
    return EXIT_REFUSED


def run_node(factory: Callable[[], Node], args: list[str] | None = None,
             name: str = 'auv') -> int:
    """Check the command line, rclpy.init with it (--ros-args ...), build the node, check its
    overrides, spin it with its callbacks guarded, shut down cleanly. Returns the exit code
    (module docstring). `name` is the node's name (a refusal is logged under its logger,
    node_logger_name).

    SIGINT and SIGTERM end the spin through init_with_stop_flag's flag (a KeyboardInterrupt
    raised inside rclpy's C++ once made a node exit with 1), and the node can still log its
    counters before the context goes down."""
    argv = list(sys.argv if args is None else args)
    logger = node_logger_name(name, argv)
    try:
        extra, documents = check_command_line(argv)
        if extra in (['-h'], ['--help']):
            print(usage(argv[0] if argv else 'node'))
            return 0
        if extra:
            raise ConfigurationError(f'unexpected argument(s) {extra} before --ros-args; '
                                     f'{usage(argv[0] if argv else "node")}')
        expect_command_line(documents)
        stop = init_with_stop_flag(argv)
    except STARTUP_ERRORS as exc:
        return _refuse(exc, logger)
    node = None
    try:
        try:
            node = factory()              # its ParameterSet checks the overrides first
        except STARTUP_ERRORS as exc:
            return _refuse(exc, logger)
        spin_guarded(node, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            shutdown_hook = getattr(node, 'report', None)
            if callable(shutdown_hook):
                shutdown_hook()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
