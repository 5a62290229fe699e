"""The nodes started as a user starts them: console scripts with --ros-args, params files,
remaps and a namespace; one real-time run at 100 Hz (no timing thresholds asserted)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor

from auv_tools.launching import start_node
from auv_tools.monitor import LoopMonitor

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parent.parent / 'config'
NAMESPACE = ['-r', '__ns:=/auv1']


def test_real_time_loop_closes_at_100_hz(tmp_path):
    context = rclpy.Context()
    rclpy.init(context=context)
    monitor = LoopMonitor(context=context, namespace='/auv1')
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(monitor)
    processes = [
        start_node('auv_sim_node', log_dir=tmp_path, params_file=str(CONFIG / 'auv_sim.yaml'),
                   extra_args=NAMESPACE),
        start_node('auv_observer_node', log_dir=tmp_path,
                   params_file=str(CONFIG / 'auv_observer.yaml'), extra_args=NAMESPACE),
        start_node('auv_controller_node', {'controller': 'lqr'}, log_dir=tmp_path,
                   params_file=str(CONFIG / 'auv_controller.yaml'), extra_args=NAMESPACE),
    ]
    try:
        start = time.monotonic()
        # 12 s of vehicle time once the loop has closed (the sim starts on its own).
        while len(monitor.command.values) < 1200 and time.monotonic() - start < 90.0:
            executor.spin_once(timeout_sec=0.1)
            assert all(p.process.poll() is None for p in processes), \
                [p.output()[-2000:] for p in processes]
    finally:
        codes = [p.stop() for p in processes]
        executor.shutdown()
        monitor.destroy_node()
        rclpy.try_shutdown(context=context)
    assert len(monitor.command.values) >= 1200, 'the loop did not close'
    stamps, truth = monitor.truth.arrays()
    command_stamps, commands = monitor.command.arrays()
    fin_stamps, applied = monitor.fin.arrays()
    assert np.abs(commands).max() > 0.1               # the law acted on the estimates
    # The loop is closed: what the sim applied is what the controller commanded (no
    # convergence threshold: on a loaded machine real time may lag; lockstep tests that).
    # The monitor is not part of the loop and may match the controller's publisher later
    # than the sim's, so compare from 0.1 s after the first command it saw; and it may miss a
    # message on a loaded machine, hence 95 %.
    commanded = set(commands[:, 0])
    recent = fin_stamps > command_stamps[0] + 100_000_000
    applied_nonzero = [a for a in applied[recent, 0] if a != 0.0]
    matched = sum(a in commanded for a in applied_nonzero)
    assert len(applied_nonzero) > 500 and matched >= 0.95 * len(applied_nonzero)
    est_stamps, _ = monitor.estimate.arrays()
    # Estimates carry the stamps of measurements (from the first ground_truth the monitor
    # received: it may match the sim's publisher after the observer's).
    est_stamps = est_stamps[est_stamps >= stamps[0]]
    assert est_stamps.size > 100 and set(est_stamps) <= set(stamps)
    for process in processes:
        output = process.output()
        assert 'Traceback' not in output, output[-3000:]
        assert 'stopped' in output                     # counters logged at Ctrl-C
    assert codes == [0, 0, 0]


def exit_code(process, timeout: float = 30.0) -> int | None:
    """The exit code, or None (and the process stopped) if it is still running."""
    try:
        return process.process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.stop()
        return None


def test_a_node_refuses_a_bad_configuration_without_a_traceback(tmp_path):
    process = start_node('auv_sim_node', {'vehicle_profile': 'remus_9000'}, log_dir=tmp_path)
    assert exit_code(process) == 2
    output = process.output()
    assert 'unknown vehicle profile' in output and 'remus_thesis' in output
    assert 'Traceback' not in output
    process = start_node('auv_controller_node', {'pole_placement.poles': [1.0, 2.0]},
                         log_dir=tmp_path)
    assert exit_code(process) == 2
    assert 'expected 4 poles' in process.output()


def test_the_demo_runs_the_lockstep_loop_from_the_entry_points_and_stops_cleanly(capsys,
                                                                                 tmp_path):
    """`make demo`'s path, shortened: after the sim stops, the sim clock is frozen and nothing
    arrives; Ctrl-C must still stop every node (and the recorder) with exit code 0."""
    from auv_tools.demo import main as demo_main
    bag = tmp_path / 'demo_bag'
    assert demo_main(['--duration', '3', '--bag', str(bag)]) == 0
    table = capsys.readouterr().out
    assert '300 control steps' in table
    assert '| lqr        | luenberger |' in table
    assert f'recorded to {bag}' in table
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in metadata['rosbag2_bagfile_information']['topics_with_message_count']}
    # 301 samples; the t = 0 sample is re-sent every 0.2 s until the loop closes, so a few
    # identical repeats of it are recorded too.
    assert 301 <= counts['/ground_truth'] <= 340 and counts['/stern_plane_cmd'] >= 300
