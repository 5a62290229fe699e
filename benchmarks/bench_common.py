"""Shared helpers of the benchmarks: machine information, a timed loop monitor, tables, and a
background load (CPU workers from stress-ng, other real-time loops on other ROS domains)."""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from auv_tools.launching import (NodeProcess, allocate_domain_id, node_environment, spawn,
                                 start_node)
from auv_ros.messages import stamp_to_ns
from auv_tools.monitor import LoopMonitor

HERE = Path(__file__).resolve().parent

_TICKS = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid: int | str = 'self') -> float:
    """User + system CPU time of a process (all its threads) from /proc."""
    with open(f'/proc/{pid}/stat') as handle:
        fields = handle.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICKS


def start_process(name: str, args: list[str], log_dir: Path) -> NodeProcess:
    """A Python script of this directory as a subprocess (as start_node does for entry
    points), its output in log_dir/name.log."""
    log_dir.mkdir(parents=True, exist_ok=True)
    return spawn(name, [sys.executable, *args], log_dir / f'{name}.log')


def start_relay(role: str, log_dir: Path, steps: int = 0, bare: bool = False,
                realtime: bool = False, extra_args: list[str] | None = None,
                executor: str = 'single') -> NodeProcess:
    """benchmarks/relay_nodes.py `role` as a subprocess in the /relay namespace."""
    args = [str(HERE / 'relay_nodes.py'), role, '--steps', str(steps)]
    args += (['--bare'] if bare else []) + (['--realtime'] if realtime else [])
    args += (extra_args or []) + ['--executor', executor]
    args += ['--ros-args', '-r', '__ns:=/relay']
    return start_process(f'relay_{role}', args, log_dir)


def stress_ng_path() -> str | None:
    """The stress-ng executable (Debian package `stress-ng`), None if it is not installed."""
    return shutil.which('stress-ng')


def start_cpu_stress(workers: int, log_dir: Path) -> NodeProcess | None:
    """`stress-ng --cpu workers` (each worker a busy loop on one CPU) until stopped; None for
    0 workers. FileNotFoundError when stress-ng is not installed."""
    if workers <= 0:
        return None
    executable = stress_ng_path()
    if executable is None:
        raise FileNotFoundError('stress-ng not found (apt-get install -y stress-ng)')
    log_dir.mkdir(parents=True, exist_ok=True)
    return spawn('stress-ng', [executable, '--cpu', str(workers), '--quiet'],
                 log_dir / 'stress-ng.log')


def start_background_loop(log_dir: Path, parameters: dict[str, dict[str, object]],
                          remaps: dict[str, dict[str, str]] | None = None
                          ) -> tuple[int, list[NodeProcess]]:
    """One more loop as load: a node process per role of `parameters` ({entry point: -p
    values}) on a ROS domain of its own (held by this process), so it never talks to the
    measured loop. Returns (domain, processes)."""
    domain = allocate_domain_id()
    env = node_environment(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    processes = [start_node(executable, values, (remaps or {}).get(executable),
                            log_dir / f'domain{domain}', env=env)
                 for executable, values in parameters.items()]
    return domain, processes


def stop_processes(processes: list[NodeProcess]) -> dict[str, int]:
    """SIGINT to all of them at once, then wait for each (SIGKILL after its timeout)."""
    for process in processes:
        process.interrupt()
    return {f'{p.name}[{p.process.pid}]': p.stop() for p in processes}


def _version(distribution: str) -> str:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return 'n/a'


def cpu_model() -> str:
    """The `model name` of the first CPU in /proc/cpuinfo."""
    try:
        with open('/proc/cpuinfo') as handle:
            for line in handle:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def code_version() -> str:
    """The suite's git commit (and whether its work tree outside benchmarks/ differs)."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(['git', '-C', str(root), 'rev-parse', '--short', 'HEAD'],
                                capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', '-C', str(root), 'status', '--porcelain',
                                '--untracked-files=no', '--', '.', ':!benchmarks'],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    return commit + (' (modified work tree)' if dirty else '')


def load_average() -> str:
    return ', '.join(f'{v:.2f}' for v in os.getloadavg())


def machine_info() -> list[tuple[str, str]]:
    """(label, value) rows describing this machine and the ROS stack."""
    from rclpy.utilities import get_rmw_implementation_identifier
    return [
        ('date', datetime.datetime.now().astimezone().isoformat(timespec='seconds')),
        ('nproc', f'{len(os.sched_getaffinity(0))} (os.cpu_count {os.cpu_count()})'),
        ('cpu', cpu_model()),
        ('load average at start', load_average()),
        ('python', f'{platform.python_version()} ({platform.python_implementation()})'),
        ('rclpy', f'{_version("rclpy")} (wheel ros-rclpy {_version("ros-rclpy")})'),
        ('rmw', f'{get_rmw_implementation_identifier()} (ros-fastrtps '
                f'{_version("ros-fastrtps")})'),
        ('kernel', platform.release()),
        ('suite commit', code_version()),
    ]


def print_machine_info() -> None:
    for label, value in machine_info():
        print(f'  {label:<22} {value}')


def print_table(header: list[str], rows: list[list[str]]) -> None:
    """A Markdown table."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, ['-' * w for w in widths], *rows]:
        print('| ' + ' | '.join(c.ljust(w) for c, w in zip(row, widths)) + ' |', flush=True)


class TimedMonitor(LoopMonitor):
    """auv_tools.monitor.LoopMonitor that also notes the wall time (monotonic ns) of the first
    receipt of each ground_truth stamp; subscriptions and callbacks are otherwise the same.

    With KEEP_LAST (SUITE_QOS) a monitor that falls behind loses samples, so the window is
    measured between the first samples received at or after its start and end stamps."""

    def __init__(self, **kwargs) -> None:
        self.truth_receipt_ns: dict[int, int] = {}
        self.latest_truth_ns = -1
        super().__init__(**kwargs)

    def _odometry(self, series):
        inner = LoopMonitor._odometry(series)
        if series is not getattr(self, 'truth', None):
            return inner
        receipts = self.truth_receipt_ns

        def callback(msg) -> None:
            stamp = stamp_to_ns(msg.header.stamp)
            receipts.setdefault(stamp, time.monotonic_ns())
            self.latest_truth_ns = max(self.latest_truth_ns, stamp)
            inner(msg)
        return callback

    def window(self, start_ns: int, end_ns: int) -> tuple[int, int]:
        """The first received stamps at or after start_ns and end_ns."""
        stamps = sorted(self.truth_receipt_ns)
        return (next(s for s in stamps if s >= start_ns), next(s for s in stamps if s >= end_ns))

    def ms_per_step(self, start_ns: int, end_ns: int, period_ns: int) -> float:
        """Wall time between the receipts of the window's samples, per step."""
        first, last = self.window(start_ns, end_ns)
        wall = self.truth_receipt_ns[last] - self.truth_receipt_ns[first]
        return wall * 1e-6 / ((last - first) // period_ns)

    def median_interval_ms(self, start_ns: int, end_ns: int, period_ns: int) -> float:
        """Median wall time between the receipts of consecutive samples in the window (less
        sensitive than the mean to bursts of load from other processes)."""
        first, last = self.window(start_ns, end_ns)
        receipts = self.truth_receipt_ns
        gaps = [receipts[s + period_ns] - receipts[s] for s in range(first, last, period_ns)
                if s in receipts and s + period_ns in receipts]
        return statistics.median(gaps) * 1e-6

    def fraction_received(self, start_ns: int, end_ns: int, period_ns: int) -> float:
        """Share of the window's samples the monitor received."""
        first, last = self.window(start_ns, end_ns)
        got = sum(1 for s in self.truth_receipt_ns if first <= s <= last)
        return got / ((last - first) // period_ns + 1)
