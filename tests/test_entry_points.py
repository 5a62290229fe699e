"""The nodes started as a user starts them: console scripts with --ros-args, params files,
remaps and a namespace; one real-time run at 100 Hz (no timing thresholds asserted). The loop
runner (auv_tools.run) that starts them: a node that dies or a loop that never ends is a failed
outcome, not an exception."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from auv_tools.launching import start_node
from auv_tools.monitor import LoopMonitor
from auv_tools.run import ROLES, LoopRun, LoopSpec, final_sample_bound_ns, run_loop

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parent.parent / 'config'


def test_real_time_loop_closes_at_100_hz(tmp_path):
    # Each node with its params file (config/auv_*.yaml, the defaults), in a namespace, in
    # real time with no end_time: the run lasts until the monitor has seen 1200 commands.
    spec = LoopSpec(duration=None, lockstep=False, namespace='/auv1',
                    params_files={role: str(CONFIG / f'auv_{role}.yaml') for role in ROLES})
    with LoopRun(spec, tmp_path) as run:
        monitor = run.add(LoopMonitor, namespace='/auv1')
        run.start()
        # 12 s of vehicle time once the loop has closed (the sim starts on its own); a node
        # that exits before makes the wait fail.
        closed = run.wait(lambda: len(monitor.command.values) >= 1200, timeout=90.0,
                          what='1200 commands')
    assert closed, run.outcome.failed
    processes = run.outcome.processes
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
    assert run.outcome.exit_codes == {'auv_sim_node': 0, 'auv_observer_node': 0,
                                      'auv_controller_node': 0}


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


def test_a_loop_whose_nodes_refuse_their_configuration_is_a_failed_outcome(tmp_path):
    outcome, _ = run_loop(LoopSpec(profile='remus_9000', duration=1.0), tmp_path)
    # The first node found dead, with the tail of its log; the others were stopped (those
    # still starting up by the SIGINT).
    dead, _, rest = outcome.failed.partition(' exited 2: ')
    assert 'unknown vehicle profile' in rest
    assert outcome.exit_codes[dead] == 2
    assert sorted(outcome.exit_codes) == ['auv_controller_node', 'auv_observer_node',
                                          'auv_sim_node']
    assert all(p.log_path.parent == tmp_path for p in outcome.processes)


def test_a_loop_that_never_reaches_its_end_times_out_as_a_failed_outcome():
    # In process (no start-up cost): the sim holds t = 0 for 5 ground_truth subscribers, of
    # which there is one (the controller's, state feedback).
    spec = LoopSpec(observer='none', duration=1.0, in_process=frozenset(ROLES),
                    sim={'lockstep_min_subscribers': 5}, wall_timeout=3.0)
    outcome, _ = run_loop(spec)
    assert outcome.failed.startswith('timed out after')
    assert 'waiting for the sim to reach end_time; sim: ' in outcome.failed
    assert outcome.nodes['sim'].schedule.step == 0 and not outcome.nodes['sim'].schedule.finished


def test_the_final_sample_bound_separates_the_last_sample_from_the_one_before():
    """From the sim's final /diagnostics values: half a period below the last sample."""
    period = 10_000_000
    lockstep = {'time': '5.000', 'steps': '500', 'lockstep': 'True'}
    bound = final_sample_bound_ns(lockstep, stamp_ns=123)
    assert 500 * period >= bound > 499 * period
    # Real time: the samples are stamped with the wall clock, the status just after the last.
    realtime = {'time': '5.000', 'steps': '500', 'lockstep': 'False'}
    last = 1_700_000_000_000_000_000
    bound = final_sample_bound_ns(realtime, stamp_ns=last + 200_000)
    assert last >= bound > last - period
