"""`colcon build` of ros_ws/ with the venv's colcon (colcon-core and colcon-ros from PyPI) into a
temporary directory, as a ROS user builds it, then every installed executable started from the
install tree as `ros2 run` starts it (lib/auv_diving_control/<name>, in the environment
install/setup.sh gives, from a directory outside the repository): `--help` of all of them, one
short lockstep loop of the three nodes stopped with Ctrl-C, `entry_point` finding the installed
scripts (`ros2 run auv_diving_control auv_demo`), and `colcon test` of the package running the
ROS-free tests on the installed code. One build for the module, shared by the pytest-xdist
workers of `make test` (a lock file: whichever worker comes first builds); nothing is written
into the repository."""

from __future__ import annotations

import fcntl
import json
import os
import re
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pytest

from auv_tools import launching
from auv_tools.monitor import LoopMonitor
from auv_tools.run import ENTRY_POINTS, ROLES, LoopSpec, run_loop

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parent.parent
WORKSPACE = REPO / 'ros_ws'
PACKAGE = 'auv_diving_control'
SOURCE = WORKSPACE / 'src' / PACKAGE
SUITE = ('auv_model', 'auv_ros', 'auv_sim_node', 'auv_observer_node', 'auv_controller_node',
         'auv_tools', 'auv_bag')
BUILD_TIMEOUT = 300.0          # s; measured 5 s on the 2-core machine (2026-12-16)
HELP_TIMEOUT = 120.0           # s for all six `--help` together
LOOP_DURATION = 2.0            # s of vehicle time of the installed nodes' lockstep loop
LOOP_PROFILE = 'remus_min_phase'    # not the nodes' default: found by name in the install
# Variables that would chain another workspace into the build's setup.sh.
_CHAINED = ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH')


def _pyproject_scripts() -> dict[str, str]:
    try:
        import tomllib
    except ImportError:                                   # Python 3.10
        from pip._vendor import tomli as tomllib
    return tomllib.loads((REPO / 'pyproject.toml').read_text())['project']['scripts']


def _entries(root: Path) -> set[str]:
    """Every path under `root` (symlinks not followed), relative to `root`."""
    found = set()
    for directory, subdirs, files in os.walk(root):
        for name in [*subdirs, *files]:
            found.add(os.path.relpath(os.path.join(directory, name), root))
    return found


def _tree() -> tuple[set[str], set[str]]:
    """What a build could leave in the repository: the ros_ws/ tree and the top-level names."""
    return _entries(WORKSPACE), set(os.listdir(REPO))


@dataclass(frozen=True)
class Workspace:
    root: Path                              # the temporary directory of the build
    returncode: int                         # of `colcon build`
    output: str                             # its stdout and stderr
    build_seconds: float                    # its wall time
    before: tuple[set[str], set[str]]       # _tree() before the build
    after: tuple[set[str], set[str]]        # and after it

    @property
    def install(self) -> Path:
        return self.root / 'install'

    @property
    def prefix(self) -> Path:
        return self.install / PACKAGE

    @property
    def lib(self) -> Path:
        """Where `ros2 run auv_diving_control <name>` finds the executables."""
        return self.prefix / 'lib' / PACKAGE

    @property
    def share(self) -> Path:
        return self.prefix / 'share' / PACKAGE

    @property
    def site_packages(self) -> Path:
        version = f'python{sys.version_info.major}.{sys.version_info.minor}'
        return self.prefix / 'lib' / version / 'site-packages'

    def sourced(self, *command: str) -> list[str]:
        """`command` run after `. install/setup.sh` (the environment a user sources)."""
        return ['sh', '-c', '. "$0" && exec "$@"', str(self.install / 'setup.sh'), *command]

    def colcon(self, *args: str) -> list[str]:
        """The venv's colcon with this workspace's paths (log, build and install bases)."""
        return [sys.executable, '-m', 'colcon', '--log-base', str(self.root / 'log'), *args,
                '--base-paths', str(WORKSPACE), '--build-base', str(self.root / 'build'),
                '--install-base', str(self.install)]


def colcon_environment(root: Path) -> dict[str, str]:
    """This process's environment without another workspace chained in, and a colcon home of
    the test's own (a user's ~/.colcon/defaults.yaml could change the build)."""
    env = {k: v for k, v in os.environ.items() if k not in _CHAINED}
    env['COLCON_HOME'] = str(root / 'colcon_home')
    return env


def _build(root: Path) -> dict:
    """`colcon build` into `root`: what Workspace records, as JSON can hold it."""
    before = _tree()
    start = time.monotonic()
    build = subprocess.run(Workspace(root, 0, '', 0.0, before, before).colcon('build'),
                           cwd=root, env=colcon_environment(root), capture_output=True,
                           text=True, timeout=BUILD_TIMEOUT)
    seconds = time.monotonic() - start
    print(f'\ncolcon build of ros_ws/: {seconds:.1f} s of wall time')
    after = _tree()
    return {'returncode': build.returncode, 'output': build.stdout + build.stderr,
            'build_seconds': seconds, 'before': [sorted(t) for t in before],
            'after': [sorted(t) for t in after]}


@pytest.fixture(scope='module')
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    """The build, once per `make test`: under pytest-xdist the workers share the parent of
    their temporary directories, and the first to take the lock builds there."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get('PYTEST_XDIST_WORKER'):
        base = base.parent
    root = base / 'colcon_ws'
    with open(base / 'colcon_ws.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        record = root / 'build.json'
        if not record.is_file():
            root.mkdir(exist_ok=True)
            record.write_text(json.dumps(_build(root)))
        data = json.loads(record.read_text())
    return Workspace(root, data['returncode'], data['output'], data['build_seconds'],
                     tuple(set(t) for t in data['before']),
                     tuple(set(t) for t in data['after']))


@pytest.fixture
def outside(tmp_path: Path) -> Path:
    """A working directory outside the repository."""
    cwd = tmp_path / 'cwd'
    cwd.mkdir()
    return cwd


def _files(root: Path) -> set[str]:
    """The files setup.py installs from `root` (hidden and __* names left out)."""
    return {str(p.relative_to(root)) for p in root.rglob('*') if p.is_file()
            and not any(part.startswith(('.', '__')) for part in p.relative_to(root).parts)}


def test_colcon_builds_the_workspace_without_writing_into_the_repository(workspace):
    assert workspace.returncode == 0, workspace.output
    assert f'Finished <<< {PACKAGE}' in workspace.output
    ros_ws_before, top_before = workspace.before
    ros_ws_after, top_after = workspace.after
    assert ros_ws_after == ros_ws_before, sorted(ros_ws_after ^ ros_ws_before)
    assert not {'build', 'install', 'log'} & (top_after - top_before)
    assert (workspace.root / 'log').is_dir() and (workspace.install / 'setup.sh').is_file()
    # The ament index marker, package.xml, every params file and vehicle profile of config/,
    # and launch/ when the package has one.
    assert (workspace.prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / PACKAGE).is_file()
    assert (workspace.share / 'package.xml').read_bytes() == (SOURCE / 'package.xml').read_bytes()
    for directory in ('config', 'launch'):         # _files of a missing directory: empty
        assert _files(workspace.share / directory) == _files(SOURCE / directory), directory
    assert {'auv_sim.yaml', 'auv_observer.yaml', 'auv_controller.yaml', 'lockstep.yaml',
            f'vehicles/{LOOP_PROFILE}.yaml'} <= _files(workspace.share / 'config')


def test_setup_sh_gives_the_installed_code_its_share_and_its_profiles(workspace, outside):
    """The environment of `. install/setup.sh`: the install's site-packages first on
    PYTHONPATH, its prefix on AMENT_PREFIX_PATH; in it every suite package is imported from the
    install tree, `ros2 pkg prefix` (ament_index) finds the package, and a vehicle profile is
    found by name in share/auv_diving_control/config/vehicles, from outside the repository."""
    probe = ('import importlib, json, os, sys\n'
             'from ament_index_python import get_package_prefix\n'
             'from auv_model.profiles import resolve_profile_path\n'
             f'packages = {SUITE!r}\n'
             'print(json.dumps({"PYTHONPATH": os.environ["PYTHONPATH"],\n'
             '                  "AMENT_PREFIX_PATH": os.environ["AMENT_PREFIX_PATH"],\n'
             '                  "modules": {p: importlib.import_module(p).__file__\n'
             '                              for p in packages},\n'
             f'                  "prefix": get_package_prefix({PACKAGE!r}),\n'
             f'                  "profile": str(resolve_profile_path({LOOP_PROFILE!r}))}}))\n')
    result = subprocess.run(workspace.sourced(sys.executable, '-c', probe), cwd=outside,
                            env=colcon_environment(workspace.root), capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    seen = json.loads(result.stdout.splitlines()[-1])
    assert seen['PYTHONPATH'].split(os.pathsep)[0] == str(workspace.site_packages)
    assert seen['AMENT_PREFIX_PATH'].split(os.pathsep)[0] == str(workspace.prefix)
    for package, path in seen['modules'].items():
        assert Path(path) == workspace.site_packages / package / '__init__.py', package
    assert seen['prefix'] == str(workspace.prefix)
    assert seen['profile'] == str(workspace.share / 'config' / 'vehicles'
                                  / f'{LOOP_PROFILE}.yaml')


def test_every_installed_executable_is_a_console_script_and_answers_help(workspace, outside,
                                                                         tmp_path):
    scripts = _pyproject_scripts()
    installed = sorted(p.name for p in workspace.lib.iterdir())
    assert installed == sorted(scripts)     # the 6 of pyproject.toml, auv_loop included
    interpreter = Path(sys.executable).resolve()
    processes = {}
    for name in installed:
        script = workspace.lib / name
        assert os.access(script, os.X_OK), name
        shebang = script.read_text().splitlines()[0]
        assert Path(shebang[2:].strip()).resolve() == interpreter, shebang   # the venv's
        log = open(tmp_path / f'{name}.log', 'w')
        processes[name] = (subprocess.Popen(workspace.sourced(str(script), '--help'),
                                            cwd=outside, stdout=log, stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL,
                                            env=colcon_environment(workspace.root)), log)
    codes = {}
    for name, (process, log) in processes.items():
        codes[name] = process.wait(timeout=HELP_TIMEOUT)
        log.close()
    for name in installed:
        output = (tmp_path / f'{name}.log').read_text()
        assert codes[name] == 0 and 'usage:' in output, f'{name} exited {codes[name]}: {output}'
        assert 'Traceback' not in output, output


def test_entry_point_finds_the_scripts_where_colcon_installs_them(workspace, monkeypatch):
    """auv_demo, auv_loop and the campaign start the nodes by `entry_point`: under `ros2 run`
    the installed scripts beside the running one; with a sourced workspace and no script
    beside the interpreter, lib/auv_diving_control/ of an AMENT_PREFIX_PATH entry; in the venv
    (the running script elsewhere), the venv's bin/ as before."""
    venv_bin = Path(sys.executable).parent
    elsewhere = workspace.root / 'elsewhere'
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    monkeypatch.setattr(sys, 'argv', [str(workspace.lib / 'auv_demo'), '--thesis'])
    assert launching.entry_point('auv_sim_node') == str(workspace.lib / 'auv_sim_node')
    monkeypatch.setattr(sys, 'argv', [str(elsewhere / 'auv_demo')])        # no such file
    assert launching.entry_point('auv_sim_node') == str(venv_bin / 'auv_sim_node')
    monkeypatch.setattr(sys, 'executable', str(elsewhere / 'python3'))
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([str(elsewhere),
                                                             str(workspace.prefix)]))
    monkeypatch.setenv('PATH', str(elsewhere))
    for role in ROLES:
        name = ENTRY_POINTS[role]
        assert launching.entry_point(name) == str(workspace.lib / name)
    with pytest.raises(FileNotFoundError, match='auv_no_such_node'):
        launching.entry_point('auv_no_such_node')


def test_the_installed_nodes_run_a_lockstep_loop_from_outside_the_repository(
        workspace, outside, tmp_path, monkeypatch):
    """The three installed scripts, each with its params file from share/auv_diving_control/
    config, a vehicle profile by name and use_sim_time, in lockstep for LOOP_DURATION s of
    vehicle time; Ctrl-C then stops each with exit code 0 and no traceback."""
    monkeypatch.chdir(outside)             # the nodes inherit it: nothing read from the repo
    config = workspace.share / 'config'
    sim_time = {'use_sim_time': True}
    spec = LoopSpec(controller='lqr', observer='kalman', profile=LOOP_PROFILE,
                    duration=LOOP_DURATION, observer_params=sim_time, controller_params=sim_time,
                    params_files={role: str(config / f'auv_{role}.yaml') for role in ROLES},
                    commands={role: workspace.sourced(str(workspace.lib / ENTRY_POINTS[role]))
                              for role in ROLES})
    outcome, (monitor,) = run_loop(spec, tmp_path / 'logs', nodes=(LoopMonitor,))
    assert outcome.failed is None, outcome.failed
    assert outcome.exit_codes == {name: 0 for name in ENTRY_POINTS.values()}
    for process in outcome.processes:
        assert str(workspace.lib / process.name) in process.process.args
        output = process.output()
        assert 'Traceback' not in output, output[-3000:]
        assert 'stopped' in output, output[-3000:]           # its counters, logged at Ctrl-C
    sim_log = next(p for p in outcome.processes if p.name == 'auv_sim_node').output()
    assert f'vehicle {LOOP_PROFILE}:' in sim_log and 'lockstep' in sim_log
    # One command per 0.01 s sample from t = 0 to the end: 201 measured.
    steps = round(LOOP_DURATION * 100)
    assert len(monitor.command.values) == steps + 1
    assert max(monitor.command.values) == round(LOOP_DURATION * 1e9)


def test_colcon_test_runs_the_ros_free_tests_on_the_installed_code(workspace):
    """`colcon test` runs pytest in the package (setup.cfg: test/ -> tests/, `-m "not ros"`).
    Here on two files only (the full ROS-free part takes minutes; ros_ws/README.md): the
    thesis model's tests pass on the installed code, and this ROS file is deselected."""
    assert workspace.returncode == 0
    env = colcon_environment(workspace.root)
    # Hypothesis caches into the working directory, the package's source directory here.
    env['HYPOTHESIS_STORAGE_DIRECTORY'] = str(workspace.root / 'hypothesis')
    result = subprocess.run(
        workspace.colcon('test', '--event-handlers', 'console_direct+', '--pytest-args',
                         'test/test_core_model.py', f'test/{Path(__file__).name}'),
        cwd=workspace.root, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    summary = re.search(r'(\d+) passed, (\d+) deselected', result.stdout)
    assert summary, result.stdout[-3000:]
    passed, deselected = map(int, summary.groups())
    this_module = sum(1 for line in Path(__file__).read_text().splitlines()
                      if line.startswith('def test_'))
    assert deselected == this_module
    junit = ET.parse(workspace.root / 'build' / PACKAGE / 'pytest.xml').getroot()
    suite = junit if junit.tag == 'testsuite' else junit.find('testsuite')
    assert int(suite.get('tests')) == passed > 0
    assert int(suite.get('failures')) == int(suite.get('errors')) == 0
    assert _entries(WORKSPACE) == workspace.before[0]      # nothing left in the source tree
