"""`auv_loop` (auv_tools.loop), the one command for the loop, and its `ros2 launch` equivalent
(ros_ws/src/auv_diving_control/launch/auv_loop.launch.xml): bad arguments are one line and
exit 2; the params files each node gets, in order; one short lockstep run, recorded, that ends
at its duration with the logs where it said; one real-time run on this process's
ROS_DOMAIN_ID (conftest's: the user's, as auv_loop sees it), watched from here and stopped by
SIGINT; the launch file parses and names the executables, parameters and params files that
exist."""

from __future__ import annotations

import ast
import os
import re
import signal
import subprocess
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
import yaml

from auv_bag.analyze import load_bag
from auv_ros.ros_params import params_file_sections, section_applies
from auv_tools.launching import entry_point
from auv_tools.loop import main, parser, plan
from auv_tools.monitor import LoopMonitor
from auv_tools.reference_tables import node_parameters
from auv_tools.run import ENTRY_POINTS, LOCKSTEP_PARAMS, STATE_FEEDBACK_REMAP, Session

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config'
PACKAGE_DIR = ROOT / 'ros_ws' / 'src' / 'auv_diving_control'
LAUNCH_FILE = PACKAGE_DIR / 'launch' / 'auv_loop.launch.xml'
WALL_LIMIT = 180.0          # s for a run to end (node start-up takes ~20 s on a loaded machine)


def _params_file(tmp_path: Path, name: str, document: dict) -> str:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(document))
    return str(path)


BAD_ARGUMENTS = [
    (['--controller', 'pid'], "--controller 'pid' is unknown; valid: cascade,"),
    (['--observer', 'ukf'], "--observer 'ukf' is unknown; valid: hgo_full,"),
    (['--profile', 'remus_9000'], "unknown vehicle profile 'remus_9000'; available:"),
    (['--namespace', '/auv 1'], "--namespace '/auv 1':"),
    (['--duration', '-1'], '--duration -1: valid is a number of seconds > 0'),
    (['--params-file', '/nonexistent.yaml'], "params file '/nonexistent.yaml' does not exist"),
    (['--speed', '2'], 'unrecognized arguments: --speed 2; valid options: --lockstep,'),
    (['--duration', 'long'], "argument --duration: invalid float value: 'long'; valid "),
]


@pytest.mark.parametrize('argv, reason', BAD_ARGUMENTS, ids=[a[0] for a, _ in BAD_ARGUMENTS])
def test_a_bad_argument_is_one_line_naming_what_is_valid_and_exit_2(argv, reason, capsys):
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == ''
    assert err.count('\n') == 1 and err.startswith('auv_loop: cannot start: '), err
    assert reason in err and 'valid' in err, err


def test_refused_files_domain_and_bag_before_anything_starts(tmp_path, capsys, monkeypatch):
    other = _params_file(tmp_path, 'other.yaml', {'/**/auv_bag_recorder': {
        'ros__parameters': {'x': 1}}})
    bag = tmp_path / 'bag'
    bag.mkdir()
    cases = [(['--params-file', other], "has no section for /auv_sim, /auv_observer, "
              "/auv_controller (its sections: ['/**/auv_bag_recorder']); valid:"),
             (['--record', str(bag)], 'exists; valid: a bag directory that does not exist')]
    for argv, reason in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and reason in err, err
    monkeypatch.setenv('ROS_DOMAIN_ID', 'auv')
    assert main([]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and "ROS_DOMAIN_ID='auv': valid is an integer" in err, err


def test_each_node_gets_the_defaults_then_lockstep_then_the_files_for_it(tmp_path):
    """The params files each node gets, in order, and what the command line overrides: a file
    goes only to the nodes it has a section for; `observer: none` in a file means state
    feedback (no observer node, the controller on ground_truth)."""
    thesis = str(CONFIG / 'thesis_conditions.yaml')
    mine = _params_file(tmp_path, 'mine.yaml', {'/**/auv_observer': {'ros__parameters': {
        'observer': 'none'}}, '/auv9/auv_controller': {'ros__parameters': {
            'reference': {'type': 'sine'}}}})
    args = parser().parse_args(['--lockstep', '--namespace', 'auv9', '--params-file', thesis,
                                mine, '--duration', '5', '--controller', 'cascade',
                                '--log-dir', str(tmp_path)])
    loop = plan(args, {'ROS_DOMAIN_ID': '7'})
    spec = loop.spec
    defaults = {role: str(CONFIG / f'auv_{role}.yaml') for role in ENTRY_POINTS}
    lockstep = str(LOCKSTEP_PARAMS)
    assert spec.role_params_files('sim') == [defaults['sim'], lockstep, thesis]
    assert spec.role_params_files('observer') == [defaults['observer'], lockstep, thesis, mine]
    assert spec.role_params_files('controller') == [defaults['controller'], lockstep, thesis,
                                                    mine]
    assert (loop.domain, spec.namespace, loop.controller, loop.observer) == \
        ('7', '/auv9', 'cascade', 'none')
    assert spec.roles == ['sim', 'controller'] and spec.state_feedback
    assert spec.node_parameters('controller', 0) == {'controller': 'cascade',
                                                     'reference.type': 'sine'}
    sim = spec.node_parameters('sim', 1)
    assert sim['lockstep'] is True and sim['end_time'] == 5.0
    # Without choices on the command line nothing overrides the files (observer: kalman).
    loop = plan(parser().parse_args(['--log-dir', str(tmp_path)]), {})
    assert loop.domain.startswith('0 ') and (loop.controller, loop.observer) == \
        ('lqr', 'kalman')
    assert loop.spec.node_parameters('observer', 0) == {}
    assert loop.spec.node_parameters('sim', 0) == {'lockstep': False}


def _run(argv: list[str], timeout: float = WALL_LIMIT) -> subprocess.CompletedProcess:
    return subprocess.run([entry_point('auv_loop'), *argv], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def _logs(out: str) -> dict[str, Path]:
    """The log file auv_loop printed for each process."""
    return {m[1]: Path(m[2]) for m in re.finditer(r'^  (\S.*?)\s+log: (.+)$', out, re.M)}


def test_a_recorded_lockstep_run_ends_at_its_duration_with_the_logs_where_it_said(tmp_path):
    """`auv_loop --lockstep --duration 2 --record BAG` with a user params file: exit 0 at
    t = 2 s, each node's log where it printed it, the bag from t = 0 to 2 s of a loop run
    with what the command line and the files gave."""
    bag = tmp_path / 'bag'
    result = _run(['--lockstep', '--duration', '2', '--controller', 'cascade', '--record',
                   str(bag), '--params-file', str(CONFIG / 'thesis_conditions.yaml'),
                   '--log-dir', str(tmp_path / 'logs')])
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'auv_loop: reached t = 2 s' in result.stdout
    assert result.stderr == ''
    logs = _logs(result.stdout)
    assert set(logs) == {'auv_bag record', *ENTRY_POINTS.values()}
    for name, path in logs.items():
        assert path.parent == tmp_path / 'logs', path
        text = path.read_text()
        assert 'Traceback' not in text, text[-2000:]
    for name in ENTRY_POINTS.values():
        assert 'stopped' in logs[name].read_text()        # the node's report at Ctrl-C
    data = load_bag(bag)
    assert len(data.truth) == 201                         # t = 0, 0.01, ..., 2.0 s
    assert data.truth.t[0] == 0.0 and data.truth.t[-1] == pytest.approx(2.0)
    # What the nodes ran with, from their last /diagnostics status in the bag.
    status = {node: next(values for name, values in data.diagnostics.items()
                         if name.startswith(node)) for node in ('auv_sim', 'auv_observer',
                                                                'auv_controller')}
    assert 'cascade' in status['auv_controller'].values()          # -p from the command line
    assert status['auv_controller']['actuator'] == 'ideal'         # the user's file
    assert 'kalman' in status['auv_observer'].values()             # the defaults file
    assert status['auv_sim']['lockstep'].lower() == 'true'         # and lockstep.yaml


def test_a_real_time_loop_on_the_users_domain_stops_cleanly_on_sigint(tmp_path):
    """auv_loop in real time (no --duration) on the ROS_DOMAIN_ID of this process's
    environment: a monitor here, on that domain, sees the loop close in the namespace; SIGINT
    stops every node (exit 0, no traceback in any log)."""
    namespace = '/loop_cli'
    process = subprocess.Popen([entry_point('auv_loop'), '--namespace', namespace,
                                '--log-dir', str(tmp_path)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    session = Session()              # ROS_DOMAIN_ID from the environment, as auv_loop's
    try:
        monitor = session.add(LoopMonitor, namespace=namespace)
        # 100 commands: 1 s of the closed loop at 100 Hz (the sim holds the vehicle until the
        # first command).
        session.spin_until(lambda: len(monitor.command.values) >= 100
                           or process.poll() is not None, WALL_LIMIT)
        assert process.poll() is None, process.communicate()
        assert len(monitor.truth.values) > 0 and len(monitor.estimate.values) > 0
    finally:
        session.close()
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=60)
    assert process.returncode == 0, out + err
    assert err == ''
    assert f'on ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, namespace {namespace},' in out
    assert 'auv_loop: stopped on SIGINT' in out and 'every node exited 0' in out
    logs = _logs(out)
    assert set(logs) == set(ENTRY_POINTS.values())
    for path in logs.values():
        text = path.read_text()
        assert 'Traceback' not in text and 'stopped' in text, text[-2000:]


# --- the launch file ---------------------------------------------------------------------

def _console_scripts() -> set[str]:
    """The console_scripts names in ros_ws's setup.py."""
    tree = ast.parse((PACKAGE_DIR / 'setup.py').read_text())
    scripts = next(node for node in ast.walk(tree) if isinstance(node, ast.Dict)
                   and any(isinstance(k, ast.Constant) and k.value == 'console_scripts'
                           for k in node.keys))
    entries = ast.literal_eval(scripts.values[0])
    return {entry.split('=')[0].strip() for entry in entries}


def _substitute(text: str, values: dict[str, str]) -> str:
    """`$(var NAME)` and `$(find-pkg-share auv_diving_control)` of a launch attribute, with
    the launch arguments' `values` and the package directory (its share dir's layout)."""
    text = text.replace('$(find-pkg-share auv_diving_control)', str(PACKAGE_DIR))
    return re.sub(r'\$\(var (\w+)\)', lambda m: values[m[1]], text)


def _yaml_value(text: str) -> object:
    return yaml.safe_load(text)       # as launch_ros types a <param value>


def test_the_launch_file_starts_the_loop_auv_loop_starts():
    root = ElementTree.parse(LAUNCH_FILE).getroot()
    assert root.tag == 'launch'
    package = ElementTree.parse(PACKAGE_DIR / 'package.xml').getroot().findtext('name')
    arguments = {a.get('name'): a.get('default') for a in root.findall('arg')}
    assert set(arguments) == {'namespace', 'profile', 'controller', 'observer', 'lockstep',
                              'duration'}
    values = dict(arguments)
    for let in root.findall('let'):
        values[let.get('name')] = _substitute(let.get('value'), values)
    used = set(re.findall(r'\$\(var (\w+)\)', LAUNCH_FILE.read_text()))
    assert used <= set(values), used - set(values)
    scripts = _console_scripts()
    names = {role: f'auv_{role}' for role in ENTRY_POINTS}
    declared = {name: {f'{prefix}{s.name}' for prefix, specs in groups for s in specs}
                | {'use_sim_time'} for name, groups in node_parameters().items()}
    lockstep = yaml.safe_load(LOCKSTEP_PARAMS.read_text())
    started: dict[str, list[ElementTree.Element]] = {}
    for node in root.findall('node'):
        role = next(r for r, e in ENTRY_POINTS.items() if e == node.get('exec'))
        started.setdefault(role, []).append(node)
        assert node.get('pkg') == package and node.get('exec') in scripts
        assert node.get('name') == names[role]
        assert node.get('namespace') == '$(var namespace)'
        files = [_substitute(p.get('from'), values) for p in node.findall('param')
                 if p.get('from')]
        # The same params file as auv_loop's default, and it is for this node.
        assert [Path(f).resolve() for f in files] == [(CONFIG / f'auv_{role}.yaml').resolve()]
        sections = params_file_sections(yaml.safe_load(Path(files[0]).read_text()))
        assert any(section_applies(s, f'/{names[role]}') for s in sections)
        params = {p.get('name'): p.get('value') for p in node.findall('param') if p.get('name')}
        assert set(params) <= declared[names[role]], set(params) - declared[names[role]]
        assert params['vehicle_profile'] == '$(var profile)'
        # lockstep:=true sets what config/lockstep.yaml sets for this node.
        section = lockstep[f'/**/{names[role]}']['ros__parameters']
        assert {k for k, v in params.items() if v == '$(var lockstep)'} == set(section)
        assert all(v is True for v in section.values())
        # Each argument's default is the params file's value.
        defaults = yaml.safe_load(Path(files[0]).read_text())[f'/**/{names[role]}'][
            'ros__parameters']
        for name, value in params.items():
            argument = re.fullmatch(r'\$\(var (\w+)\)', value)[1]
            expected = defaults.get(name, False)      # use_sim_time: rclpy's, false
            assert _yaml_value(arguments[argument]) == expected, (role, name)
    assert set(started) == set(ENTRY_POINTS)
    # observer:=none: no observer, the controller on ground_truth (auv_loop's remap).
    none = '$(equals $(var observer) none)'
    assert [n.get('unless') for n in started['observer']] == [none]
    feedback = [n for n in started['controller'] if n.get('if') == none]
    assert len(feedback) == 1 and len(started['controller']) == 2
    assert [n.get('unless') for n in started['controller'] if n not in feedback] == [none]
    assert {r.get('from'): r.get('to') for r in feedback[0].findall('remap')} == \
        STATE_FEEDBACK_REMAP
