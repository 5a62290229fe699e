"""Start the suite's nodes as subprocesses from their entry points, each run on a ROS domain of
its own (so concurrent runs on one machine never see each other), and stop them cleanly."""

from __future__ import annotations

import atexit
import fcntl
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Mapping, Sequence

_LOCK_DIR = Path(tempfile.gettempdir()) / 'auv_ros_domains'
_DOMAIN_RANGE = range(1, 102)          # 0-101 are safe on Linux; 0 is everyone's default
_held_locks: list[IO] = []


@atexit.register
def _release_domains() -> None:
    """Close the held domain locks at exit (releasing them, as the exit would), so that no
    'unclosed file' ResourceWarning reaches the log."""
    while _held_locks:
        _held_locks.pop().close()


def allocate_domain_id() -> int:
    """A ROS_DOMAIN_ID no other process of this suite holds; held until this process exits."""
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(_DOMAIN_RANGE)
    for offset in range(len(_DOMAIN_RANGE)):
        domain = _DOMAIN_RANGE[(start + offset) % len(_DOMAIN_RANGE)]
        handle = open(_LOCK_DIR / f'{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _held_locks.append(handle)
        return domain
    raise RuntimeError(f'every ROS domain in {_DOMAIN_RANGE} is taken by another run')


# s of wall time a lockstep sim should hold t = 0 after a gated recorder subscribed to
# ground_truth, so that the recorder's own match of ground_truth completes too.
GATED_START_DELAY = 0.3


def loop_topics(observer: bool = True, generated_reference: bool = False) -> list[str]:
    """The topics the lockstep loop publishes at every step besides ground_truth: a lockstep
    gate that makes the bag start at t = 0 on all of them."""
    return ['depth', 'imu', 'stern_plane', '/clock', 'stern_plane_cmd',
            *(['state_estimate'] if observer else []),
            *(['depth_setpoint'] if generated_reference else [])]


# What discover_as copies: the discovery range, static peers and the Fast DDS profile choice
# (auv_ros.ros_main.FASTDDS_VARIABLES and its opt-out FASTDDS_OPT_OUT).
_DISCOVERY_VARIABLES = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS',
                        'FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
                        'AUV_FASTDDS_PROFILE')


def node_environment(base: Mapping[str, str] | None = None, **extra: str) -> dict[str, str]:
    """The environment for a node process: `base` (default os.environ) with unbuffered,
    uncoloured output and the suite's discovery settings unless the user chose a Fast DDS
    profile (auv_ros.ros_main.suite_discovery, the lookup every node applies at start-up
    too), plus `extra`."""
    from auv_ros.ros_main import suite_discovery     # rclpy: only where a node is started

    env = dict(os.environ if base is None else base, PYTHONUNBUFFERED='1',
               RCUTILS_COLORIZED_OUTPUT='0', **extra)
    env.update(suite_discovery(env))
    return env


def discover_as(env: Mapping[str, str]) -> None:
    """Make this process's ROS participants discover peers as processes started in `env` do
    (discovery range, static peers, Fast DDS profile); the domain is chosen per rclpy context.
    Call it before this process creates its first participant."""
    for name in _DISCOVERY_VARIABLES:
        if name in env and os.environ.get(name) != env[name]:
            os.environ[name] = env[name]


def isolate_this_process() -> int:
    """Put this process (and the children it starts) on a private domain, localhost only,
    with the suite's Fast DDS discovery profile unless one is set."""
    domain = allocate_domain_id()
    os.environ.update(node_environment(ROS_DOMAIN_ID=str(domain),
                                       ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
    return domain


def entry_point(name: str, package: str = 'auv_diving_control') -> str:
    """The console script `name`, looked for where the running program's installation has it:
    beside the running script (a colcon install's lib/<package>/, as `ros2 run` starts it, or
    the venv's bin/), beside this interpreter (the venv's bin/ under `python -m`), in
    lib/<package>/ of each AMENT_PREFIX_PATH entry (a sourced colcon workspace, where `ros2
    run` looks), then on PATH."""
    script = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    directories = [*([script.absolute().parent] if script and script.is_file() else []),
                   Path(sys.executable).parent,
                   *(Path(prefix) / 'lib' / package for prefix
                     in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if prefix)]
    for directory in directories:
        candidate = directory / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    found = shutil.which(name)
    if found is None:
        searched = ', '.join(str(d) for d in directories)
        raise FileNotFoundError(f'entry point {name!r} not found in {searched} or on PATH; run '
                                '`make` (or `colcon build` and source install/setup.sh)')
    return found


def format_parameter(value) -> str:
    """A value as `-p name:=value` expects it (YAML)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_parameter(v) for v in value) + ']'
    if isinstance(value, str) and (value == '' or value != value.strip()):
        return "'" + value.replace("'", "''") + "'"      # YAML would read these otherwise
    return str(value)


@dataclass
class NodeProcess:
    name: str
    process: subprocess.Popen
    log_path: Path
    returncode: int | None = field(default=None)
    interrupted: bool = field(default=False)

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT (as Ctrl-C) unless interrupt() sent it, then SIGKILL after `timeout` s.
        Returns the exit code. (A second SIGINT could arrive once the interpreter has put the
        default handler back on its way out, and kill the process with -2.)"""
        if self.process.poll() is None:
            if not self.interrupted:
                self.interrupt()
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.returncode = self.process.returncode
        return self.returncode

    def interrupt(self) -> None:
        """SIGINT (as Ctrl-C) without waiting; stop() then waits."""
        if self.process.poll() is None and not self.interrupted:
            self.process.send_signal(signal.SIGINT)
            self.interrupted = True

    def output(self) -> str:
        return self.log_path.read_text(errors='replace') if self.log_path.exists() else ''


def spawn(name: str, command: list[str], log_path: Path,
          env: Mapping[str, str] | None = None) -> NodeProcess:
    """Run `command` with stdin closed and its output in `log_path`, in `env` (default:
    node_environment())."""
    with open(log_path, 'w') as log:
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                   env=dict(env) if env is not None else node_environment(),
                                   stdin=subprocess.DEVNULL)
    return NodeProcess(name, process, log_path)


def params_file_options(files: str | Path | Sequence[str | Path] | None) -> list[str]:
    """`--params-file FILE` for each of `files` (one path, several, or None), in order."""
    files = [files] if isinstance(files, (str, Path)) else files or []
    return [arg for name in files for arg in ('--params-file', str(name))]


def start_node(executable: str, parameters: Mapping[str, object] | None = None,
               remaps: Mapping[str, str] | None = None, log_dir: Path | None = None,
               params_file: str | Path | Sequence[str | Path] | None = None,
               extra_args: list[str] | None = None,
               env: Mapping[str, str] | None = None,
               command: list[str] | None = None) -> NodeProcess:
    """Start one node from its entry point with `--ros-args -p name:=value -r from:=to`, in
    `env` (default: node_environment()); `command` runs instead of the entry point (a wrapper
    of the same node; the process and its log are still named after `executable`).
    `params_file` is one file or several, applied in order (a later one's values win; the
    `-p` overrides come after them all and win over every file)."""
    args = [*(command or [entry_point(executable)]), '--ros-args',
            *params_file_options(params_file)]
    for name, value in (parameters or {}).items():
        args += ['-p', f'{name}:={format_parameter(value)}']
    for source, target in (remaps or {}).items():
        args += ['-r', f'{source}:={target}']
    args += extra_args or []
    log_dir = Path(log_dir or tempfile.mkdtemp(prefix='auv_logs_'))
    log_dir.mkdir(parents=True, exist_ok=True)
    return spawn(executable, args, log_dir / f'{executable}.log', env)
