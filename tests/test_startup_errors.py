"""Every bad start-up input an adversarial user types into the three node entry points (out-of-
range and wrong-type `-p`, malformed or missing params files, a file for another node, hostile
vehicle profiles, garbage ROS arguments, bad remaps, a bad ROS_DOMAIN_ID) ends in exit code 2
and ONE line that names the key, file or argument, never a traceback. All of them refuse before
their node spins, most before rclpy.init. Each case runs the entry point's `main` with its argv
and environment in a child forked from one interpreter that has imported the node modules
(tests/forkserver.py: the imports are most of a refusal's 1.2 s), two at a time; the cases in
CONSOLE_SCRIPT_CASES run as real processes of the installed console scripts as well, and must
give the same line. The ROS-free pieces of the refusal (rcl's messages reworded, params-file
sections matched as rclpy matches them) are unit-tested at the end."""

from __future__ import annotations

import os
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from auv_controller_node.parameters import PARAMETER_GROUPS as CONTROLLER_GROUPS
from auv_model.params import declared_parameters
from auv_model.profiles import MAX_PROFILE_BYTES
from auv_ros.ros_main import EXIT_REFUSED, startup_reason
from auv_ros.ros_params import (PARAMS_FILE_MAX_BYTES, ConfigurationError,
                                params_file_arguments, params_file_sections,
                                read_params_files, section_applies, unknown_parameter_reason)
from auv_tools.launching import entry_point, node_environment
from forkserver import Request, run_forked          # tests/forkserver.py

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parent.parent / 'config'
SIM, OBSERVER, CONTROLLER = 'auv_sim_node', 'auv_observer_node', 'auv_controller_node'
# s for one refusal; measured 0.8-1.3 s on an idle 2-core machine and up to 22 s at a load
# of 18 (other runs beside this one), so only a hung process reaches it.
TIMEOUT = 120.0
PROFILE = (CONFIG / 'vehicles' / 'remus_thesis.yaml').read_text()
WAYPOINTS = declared_parameters(CONTROLLER_GROUPS)['reference.waypoints']


@dataclass(frozen=True)
class Case:
    """One bad input: the entry point, its arguments ({dir} is the directory of the files),
    what the one line must contain, and environment variables to set."""

    name: str
    executable: str
    args: tuple[str, ...]
    expect: tuple[str, ...]
    env: dict[str, str] = field(default_factory=dict)


def _ros(*args: str) -> tuple[str, ...]:
    return ('--ros-args', *args)


# name -> file content (str: text, bytes: binary), written into {dir}.
FILES: dict[str, str | bytes] = {
    'bad_yaml.yaml': 'auv_sim:\n  ros__parameters:\n    sensor_rate: [1, \n',
    'list.yaml': '- auv_sim\n- sensor_rate\n',
    'no_ros_parameters.yaml': 'auv_sim:\n  sensor_rate: 5.0\n',
    'binary.yaml': bytes(range(256)) * 8,
    'other_node.yaml': 'auv_controller:\n  ros__parameters:\n    controller: lqr\n',
    'sim_section.yaml': 'auv_sim:\n  ros__parameters:\n    seed: 3\n',
    'unknown_parameter.yaml': 'auv_sim:\n  ros__parameters:\n    sensor_rat: 50.0\n',
    'out_of_range.yaml': 'auv_observer:\n  ros__parameters:\n    publish_rate: 1.0e9\n',
    'empty.yaml': '',
    'huge_params.yaml': 'auv_sim:\n  ros__parameters:\n    sensor_rate: 50.0\n'
                        + '#' * PARAMS_FILE_MAX_BYTES + '\n',
    'profile_binary.yaml': b'\xff\xfe\x00profile: x\n' + bytes(range(256)),
    'profile_huge.yaml': PROFILE + '#' * MAX_PROFILE_BYTES + '\n',
    'profile_deep.yaml': '[' * 100_000 + ']' * 100_000 + '\n',        # 10^5 levels, 200 kB
    'profile_deep_flow.yaml': '[' * 30_000 + ']' * 30_000 + '\n',     # within the size limit
    'profile_deep_block.yaml': ''.join(' ' * i + 'a:\n' for i in range(20)) + ' ' * 20 + '1\n',
    'profile_unknown_key.yaml': PROFILE + 'colour: yellow\n',
    'profile_nan.yaml': PROFILE.replace('{value: 30.48,', '{value: .nan,'),
    'profile_huge_int.yaml': PROFILE.replace('{value: -66.6,', '{value: ' + '9' * 400 + ','),
    'profile_empty.yaml': '',
}
assert FILES['profile_nan.yaml'] != PROFILE and FILES['profile_huge_int.yaml'] != PROFILE

CASES = [
    # -p values the nodes refuse: range, type, length, control characters.
    Case('double_out_of_range', SIM, _ros('-p', 'sensor_rate:=1e9'),
         ('sensor_rate', 'must be a finite number in [1, 2000]')),
    Case('double_wrong_type', SIM, _ros('-p', 'sensor_rate:=fast'), ('sensor_rate', 'must be')),
    Case('double_nan', OBSERVER, _ros('-p', 'publish_rate:=.nan'), ('publish_rate', 'finite')),
    Case('integer_out_of_range', SIM, _ros('-p', 'seed:=-1'), ('seed', 'an integer in')),
    Case('integer_wrong_type', SIM, _ros('-p', 'seed:=1.5'), ('seed', 'an integer')),
    Case('integer_beyond_int64', SIM, _ros('-p', 'seed:=99999999999999999999999'),
         ('seed', 'an integer')),
    Case('bool_wrong_type', SIM, _ros('-p', 'lockstep:=maybe'),
         ('lockstep', 'true or false')),
    Case('array_wrong_length', SIM, _ros('-p', 'initial_state:=[1.0]'),
         ('initial_state', 'a list of 4 finite numbers')),
    Case('array_of_strings', SIM, _ros('-p', 'initial_state:=[a,b,c,d]'),
         ('initial_state', 'finite numbers')),
    Case('array_of_mixed_types', SIM, _ros('-p', 'initial_state:=[1.0,a,0.0,0.0]'),
         ('initial_state', 'a list of one type')),
    Case('array_too_long', CONTROLLER,
         _ros('-p', 'reference.waypoints:=[' + ','.join(['1.0'] * (WAYPOINTS.max_length + 1))
              + ']'), ('reference.waypoints', f'1 to {WAYPOINTS.max_length}')),
    Case('array_element_out_of_range', CONTROLLER, _ros('-p', 'reference.waypoints:=[1e6]'),
         ('reference.waypoints', 'each in')),
    Case('string_too_long', SIM, _ros('-p', 'vehicle_profile:=' + 'a' * 300),
         ('vehicle_profile', 'at most 256 printable characters')),
    Case('string_with_control_character', OBSERVER, _ros('-p', 'vehicle_profile:=remus\tthesis'),
         ('vehicle_profile', 'printable')),
    Case('string_wrong_type', CONTROLLER, _ros('-p', 'controller:=5'), ('controller',)),
    Case('unknown_parameter', SIM, _ros('-p', 'sensor_rat:=50.0'),
         ('sensor_rat', 'did you mean sensor_rate', 'valid:')),
    Case('rclpy_parameter_wrong_type', OBSERVER, _ros('-p', 'use_sim_time:=5'),
         ('use_sim_time', "expecting type 'BOOL'")),
    # -p rules rcl cannot parse.
    Case('parameter_without_value', SIM, _ros('-p', 'sensor_rate'),
         ("'-p sensor_rate'", 'valid: -p NAME:=VALUE')),
    Case('parameter_flag_without_rule', SIM, _ros('-p'), ('-p flag', 'valid: -p NAME:=VALUE')),
    Case('parameter_malformed_yaml', SIM, _ros('-p', 'sensor_rate:={a:'),
         ("'-p sensor_rate:={a:'", 'valid: -p NAME:=VALUE')),
    # Params files.
    Case('params_file_missing', SIM, _ros('--params-file', '{dir}/absent.yaml'),
         ('absent.yaml', 'does not exist')),
    Case('params_file_is_a_directory', OBSERVER, _ros('--params-file', '{dir}'),
         ('not a regular file',)),
    Case('params_file_flag_without_file', SIM, _ros('--params-file'),
         ('--params-file flag', 'valid: --params-file FILE')),
    Case('params_file_bad_yaml', SIM, _ros('--params-file', '{dir}/bad_yaml.yaml'),
         ('bad_yaml.yaml', 'not valid YAML')),
    Case('params_file_wrong_structure', CONTROLLER, _ros('--params-file', '{dir}/list.yaml'),
         ('list.yaml', 'valid: --params-file FILE')),
    Case('params_file_without_ros_parameters', SIM,
         _ros('--params-file', '{dir}/no_ros_parameters.yaml'),
         ('no_ros_parameters.yaml', 'ros__parameters')),
    Case('params_file_binary', SIM, _ros('--params-file', '{dir}/binary.yaml'),
         ('binary.yaml', 'not UTF-8')),
    Case('params_file_too_large', OBSERVER, _ros('--params-file', '{dir}/huge_params.yaml'),
         ('huge_params.yaml', f'larger than {PARAMS_FILE_MAX_BYTES} bytes')),
    Case('params_file_for_another_node', SIM, _ros('--params-file', '{dir}/other_node.yaml'),
         ('other_node.yaml', 'no parameters for /auv_sim', "'/auv_controller'")),
    Case('params_file_for_another_namespace', SIM,
         _ros('--params-file', '{dir}/sim_section.yaml', '-r', '__ns:=/auv1'),
         ('sim_section.yaml', 'no parameters for /auv1/auv_sim', 'valid: a section')),
    Case('params_file_empty', CONTROLLER, _ros('--params-file', '{dir}/empty.yaml'),
         ('empty.yaml', 'no parameters for /auv_controller')),
    Case('params_file_unknown_parameter', SIM,
         _ros('--params-file', '{dir}/unknown_parameter.yaml'),
         ('sensor_rat', 'did you mean sensor_rate')),
    Case('params_file_out_of_range', OBSERVER, _ros('--params-file', '{dir}/out_of_range.yaml'),
         ('publish_rate', 'must be')),
    # Vehicle profiles.
    Case('profile_unknown_name', CONTROLLER, _ros('-p', 'vehicle_profile:=remus_9000'),
         ('remus_9000', 'available', 'remus_thesis')),
    Case('profile_missing_file', SIM, _ros('-p', 'vehicle_profile:={dir}/absent.yaml'),
         ('absent.yaml', 'does not exist')),
    Case('profile_directory', CONTROLLER, _ros('-p', 'vehicle_profile:={dir}/'),
         ('not a regular file',)),
    *(Case(f'profile_binary_{role}', executable,
           _ros('-p', 'vehicle_profile:={dir}/profile_binary.yaml'),
           ('profile_binary.yaml', 'not UTF-8'))
      for role, executable in (('sim', SIM), ('observer', OBSERVER),
                               ('controller', CONTROLLER))),
    Case('profile_huge', OBSERVER, _ros('-p', 'vehicle_profile:={dir}/profile_huge.yaml'),
         ('profile_huge.yaml', f'larger than {MAX_PROFILE_BYTES} bytes')),
    Case('profile_nested_1e5_levels', OBSERVER,
         _ros('-p', 'vehicle_profile:={dir}/profile_deep.yaml'),
         ('profile_deep.yaml', 'larger than')),
    Case('profile_nested_flow', SIM, _ros('-p', 'vehicle_profile:={dir}/profile_deep_flow.yaml'),
         ('profile_deep_flow.yaml', 'nesting depth')),
    Case('profile_nested_block', CONTROLLER,
         _ros('-p', 'vehicle_profile:={dir}/profile_deep_block.yaml'),
         ('profile_deep_block.yaml', 'nested deeper than 8 levels')),
    Case('profile_unknown_key', SIM, _ros('-p', 'vehicle_profile:={dir}/profile_unknown_key.yaml'),
         ("'colour'", 'allowed')),
    Case('profile_nan', OBSERVER, _ros('-p', 'vehicle_profile:={dir}/profile_nan.yaml'),
         ("'m'", 'non-finite')),
    Case('profile_integer_beyond_float', CONTROLLER,
         _ros('-p', 'vehicle_profile:={dir}/profile_huge_int.yaml'), ("'Zw'", 'non-finite')),
    Case('profile_empty', OBSERVER, _ros('-p', 'vehicle_profile:={dir}/profile_empty.yaml'),
         ('profile_empty.yaml', 'a profile is a mapping')),
    # Arguments rcl refuses, or that ROS would ignore.
    Case('garbage_after_ros_args', SIM, _ros('foo'), ("['foo']", 'valid: -p NAME:=VALUE')),
    Case('unknown_flag_after_ros_args', OBSERVER, _ros('--foo'), ("['--foo']",)),
    Case('argument_before_ros_args', CONTROLLER, ('foo', '--ros-args'),
         ("['foo'] before --ros-args", 'usage:')),
    Case('remap_without_target', SIM, _ros('-r', 'foo'), ("'-r foo'", 'valid: -r FROM:=TO')),
    Case('remap_empty_target', SIM, _ros('-r', 'foo:='), ("'-r foo:='", 'valid: -r FROM:=TO')),
    Case('remap_invalid_name', OBSERVER, _ros('-r', 'depth:=9depth'),
         ("'-r depth:=9depth'", 'no token starts with a digit')),
    Case('remap_flag_without_rule', SIM, _ros('-r'), ('-r flag', 'valid: -r FROM:=TO')),
    Case('remap_invalid_namespace', SIM, _ros('-r', '__ns:=auv-1'),
         ("'-r __ns:=auv-1'", "must lead with a '/'")),
    Case('remap_invalid_node_name', CONTROLLER, _ros('-r', '__node:=1controller'),
         ("'-r __node:=1controller'", 'must not start with a number')),
    Case('log_level_unknown', SIM, _ros('--log-level', 'loud'),
         ("'--log-level loud'", 'debug, info, warn, error, fatal')),
    Case('enclave_flag_without_path', OBSERVER, _ros('-e'), ('-e flag', 'valid: -e ENCLAVE')),
    Case('domain_id_too_large', SIM, (),
         ("ROS_DOMAIN_ID='300'", 'valid is an integer in [0, 232]'), env={'ROS_DOMAIN_ID': '300'}),
    Case('domain_id_not_a_number', CONTROLLER, (), ("ROS_DOMAIN_ID='auv'", 'valid is'),
         env={'ROS_DOMAIN_ID': 'auv'}),
]


@dataclass(frozen=True)
class Outcome:
    code: int | None              # None: still running after TIMEOUT (then killed)
    output: str                   # stdout and stderr, interleaved


def _run(command: list[str], env: dict[str, str]) -> Outcome:
    try:
        done = subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL, env=env, timeout=TIMEOUT, text=True,
                              errors='replace')
    except subprocess.TimeoutExpired as exc:
        output = exc.output.decode(errors='replace') if isinstance(exc.output, bytes) else ''
        return Outcome(None, output or '')
    return Outcome(done.returncode, done.stdout)


# One case of each kind (after rclpy.init, before it, through the environment, a remap) also
# through the console scripts, as a user starts them.
CONSOLE_SCRIPT_CASES = ('double_out_of_range', 'params_file_missing', 'domain_id_too_large',
                        'remap_invalid_node_name', 'profile_binary_observer')


@pytest.fixture(scope='module')
def inputs_directory(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp('startup_inputs')
    for name, content in FILES.items():
        path = directory / name
        path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
    return directory


def _command(case: Case, directory: Path) -> list[str]:
    return [entry_point(case.executable), *(a.replace('{dir}', str(directory)) for a in case.args)]


@pytest.fixture(scope='module')
def outcomes(inputs_directory: Path) -> dict[str, Outcome]:
    """Every case run once by the fork server, two at a time."""
    results = run_forked({case.name: Request(case.executable, _command(case, inputs_directory),
                                             node_environment(**case.env)) for case in CASES},
                         timeout=TIMEOUT)
    return {name: Outcome(result.code, result.output) for name, result in results.items()}


@pytest.fixture(scope='module')
def console_script_outcomes(inputs_directory: Path) -> dict[str, Outcome]:
    """The CONSOLE_SCRIPT_CASES run as processes of the console scripts, two at a time."""
    cases = {case.name: case for case in CASES if case.name in CONSOLE_SCRIPT_CASES}
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {name: pool.submit(_run, _command(case, inputs_directory),
                                     node_environment(**case.env))
                   for name, case in cases.items()}
        return {name: future.result() for name, future in futures.items()}


def test_the_cases_are_distinct():
    assert len({case.name for case in CASES}) == len(CASES) >= 50
    assert set(CONSOLE_SCRIPT_CASES) <= {case.name for case in CASES}


@pytest.mark.parametrize('name', CONSOLE_SCRIPT_CASES)
def test_the_console_script_refuses_with_the_same_line_and_code(
        name: str, outcomes: dict[str, Outcome], console_script_outcomes: dict[str, Outcome]):
    """A real process gives what the forked main gave: the fork server hides no difference."""
    def line(outcome: Outcome) -> str:
        return ''.join(part for part in outcome.output.splitlines() if part.strip())

    real = console_script_outcomes[name]
    assert real.code == outcomes[name].code == EXIT_REFUSED, real.output[-3000:]
    # The log line's time stamp differs; the reason after it does not.
    assert line(real).split('cannot start: ')[1] == line(outcomes[name]).split('cannot start: ')[1]


@pytest.mark.parametrize('case', CASES, ids=lambda case: case.name)
def test_a_bad_start_up_input_exits_2_with_one_line_naming_it(case: Case,
                                                              outcomes: dict[str, Outcome]):
    outcome = outcomes[case.name]
    lines = [line for line in outcome.output.splitlines() if line.strip()]
    assert outcome.code == EXIT_REFUSED, outcome.output[-3000:]
    assert 'Traceback' not in outcome.output
    assert len(lines) == 1, outcome.output[-3000:]
    assert 'cannot start: ' in lines[0]
    for expected in case.expect:
        assert expected in lines[0], lines[0]


@pytest.mark.parametrize('case, logger', [
    ('double_out_of_range', 'auv_sim'),                    # refused by the node, after init
    ('params_file_missing', 'auv_sim'),                    # before rclpy.init
    ('params_file_out_of_range', 'auv_observer'),
    ('params_file_for_another_namespace', 'auv1.auv_sim'),  # -r __ns:=/auv1
    ('remap_invalid_node_name', 'auv_controller'),          # an invalid name: the default
])
def test_a_refusal_is_logged_under_the_nodes_own_logger(case: str, logger: str,
                                                        outcomes: dict[str, Outcome]):
    """Under the node's logger name (its namespace and name, as rcl names it), never `auv`."""
    assert f'] [{logger}]: cannot start: ' in outcomes[case].output, outcomes[case].output


def test_help_prints_the_usage_and_exits_0():
    outcome = _run([entry_point(SIM), '--help'], node_environment())
    assert outcome.code == 0 and outcome.output.startswith('usage: auv_sim_node [--ros-args')


# --- the ROS-free pieces ---------------------------------------------------------------------

def test_a_params_file_section_applies_as_rclpy_applies_it():
    """rclpy 7.1 (Jazzy) matches a section name in full against the node's fully qualified
    name, '/*' one token, '/**' any: measured with rclpy's `_parameter_overrides`, `auv_sim:`
    gives /auv_sim its values and /auv1/auv_sim none; `/*/auv_sim:` the reverse; `/**/auv_sim`
    both."""
    assert section_applies('auv_sim', '/auv_sim')
    assert not section_applies('auv_sim', '/auv1/auv_sim')
    assert section_applies('/*/auv_sim', '/auv1/auv_sim')
    assert not section_applies('/*/auv_sim', '/auv_sim')
    assert section_applies('/**/auv_sim', '/auv_sim')
    assert section_applies('/**/auv_sim', '/a/b/auv_sim')
    assert not section_applies('/**/auv_sim', '/auv_simulator')
    assert section_applies('/**', '/auv1/auv_controller')
    assert not section_applies('auv.sim', '/auvXsim')          # '.' is not a wildcard


def test_params_file_sections_follow_nested_namespaces():
    document = {'auv1': {'auv_sim': {'ros__parameters': {'seed': 1}}},
                '/**': {'ros__parameters': {}}, 'notes': 'ignored'}
    assert params_file_sections(document) == ['/auv1/auv_sim', '/**']
    assert params_file_sections(None) == [] and params_file_sections(['a']) == []


def test_params_file_arguments_are_read_from_the_ros_sections_only():
    argv = ['node', '--params-file', 'not_ros.yaml', '--ros-args', '-p', 'a:=--params-file',
            '--params-file', 'one.yaml', '--', '--params-file', 'user.yaml', '--ros-args',
            '--params-file', 'two.yaml']
    assert params_file_arguments(argv) == ['one.yaml', 'two.yaml']


def test_read_params_files_refuses_before_rcl(tmp_path: Path):
    good = tmp_path / 'good.yaml'
    good.write_text('auv_sim:\n  ros__parameters:\n    seed: 3\n')
    assert read_params_files([str(good)]) == {
        str(good): {'auv_sim': {'ros__parameters': {'seed': 3}}}}
    deep = tmp_path / 'deep.yaml'
    deep.write_text(''.join(' ' * i + 'a:\n' for i in range(40)) + ' ' * 40 + '1\n')
    with pytest.raises(ConfigurationError, match='nested deeper than 32 levels'):
        read_params_files([str(deep)])
    with pytest.raises(ConfigurationError, match='does not exist'):
        read_params_files([str(tmp_path / 'absent.yaml')])


def test_an_unknown_parameter_is_named_with_close_matches_and_the_groups():
    reason = unknown_parameter_reason('lqr.qq', ['lqr.q', 'lqr.r', 'controller', 'seed'],
                                      'auv_controller')
    assert reason.startswith("unknown parameter 'lqr.qq' for auv_controller (did you mean "
                             'lqr.q')
    assert 'valid: controller, lqr.*, seed' in reason


def test_rcl_refusals_are_reworded_without_source_locations():
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    error = _rclpy.RCLInvalidROSArgsError(
        "Failed to parse ROS arguments: Couldn't parse remap rule: '-r foo'. Error: Expected "
        'lexeme type (19) not found, search ended at index 3, at /project/src/rcl/'
        'lexer_lookahead.c:239, at /project/src/rcl/arguments.c:380')
    reason = startup_reason(error)
    assert reason.startswith("Couldn't parse remap rule: '-r foo'; valid: -r FROM:=TO")
    assert 'lexeme' not in reason and '.c:' not in reason
    error = _rclpy.RCLError("failed to initialize rcl: Couldn't parse params file: "
                            "'--params-file x.yaml'. Error: Error parsing a event near line 3, "
                            'at /project/src/parse.c:782, at /project/src/rcl/arguments.c:415')
    assert startup_reason(error) == (
        "Couldn't parse params file: '--params-file x.yaml'. Error: Error parsing a event near "
        'line 3; valid: --params-file FILE, a YAML file `<node>: {ros__parameters: {<name>: '
        '<value>}}` such as config/auv_sim.yaml')
    assert startup_reason(ConfigurationError('line one\n  line two')) == 'line one line two'
    assert os.linesep not in startup_reason(_rclpy.UnknownROSArgsError("['x']"))
