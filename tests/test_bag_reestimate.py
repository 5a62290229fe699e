"""`auv_bag reestimate` on bags recorded in-process from lockstep runs (luenberger on
remus_thesis, hgo_reduced on remus_min_phase): the observer re-run without DDS reproduces, bit
for bit, the estimates the live observer published in the same run (fin_input applied, from
the bag's /stern_plane), and the new bag holds them; with the ideal fin, fin_input command
(from /stern_plane_cmd) gives the same estimates bit for bit."""

from __future__ import annotations

import subprocess
import sys
from typing import Callable

import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_sim_node.parameters import THESIS_SIM
from auv_bag.bagfile import BagError
from auv_bag.recorder import BagRecorder
from auv_bag.reestimate import parse_assignments, reestimate
from auv_tools.inprocess import controller_node, lockstep_sim, loop, observer_node
from auv_ros.messages import odometry_to_state, quaternion_to_pitch, state_to_odometry
from auv_tools.monitor import LoopMonitor

pytestmark = pytest.mark.ros
DURATION = 2.0
TOLERANCE = 1e-9


def record(bag, observer: str, profile: str | None, watch: Callable) -> LoopMonitor:
    """One lockstep run recorded by BagRecorder beside a LoopMonitor; `watch` is the
    written_stamps fixture."""
    common = {'vehicle_profile': profile} if profile else {}
    with loop() as harness:
        recorder = harness.add(BagRecorder, output=bag, parameter_overrides=[])
        written = watch(recorder)
        monitor = harness.add(LoopMonitor)
        lockstep_sim(harness, DURATION, **THESIS_SIM, lockstep_min_subscribers=2, **common)
        observer_node(harness, observer=observer, **common)
        controller_node(harness, **THESIS_CONTROLLER, **common)
        # Until the run is over and the recorder has written all the monitor heard.
        harness.spin_until(lambda: written.complete(DURATION, monitor))
        recorder.close()
    return monitor


RUNS = [('luenberger', None), ('hgo_reduced', 'remus_min_phase')]


@pytest.fixture(scope='module', params=RUNS, ids=[observer for observer, _ in RUNS])
def recorded(request, tmp_path_factory, written_stamps):
    observer, profile = request.param
    bag = tmp_path_factory.mktemp('reestimate') / f'run_{observer}'
    monitor = record(bag, observer, profile, written_stamps)
    return bag, observer, profile or 'remus_thesis', monitor


def test_reproduces_live_estimates(recorded, capsys):
    bag, observer, profile, monitor = recorded
    result = reestimate(bag, observer)
    print(result.report())
    assert result.vehicle_profile == profile
    assert 'parameter_events' in result.profile_source
    assert result.output == bag.with_name(f'{bag.name}_reestimated')
    live = monitor.estimate.values
    assert len(live) > DURATION * 50
    assert set(result.recorded) == set(live)
    assert set(result.estimates) == set(live)
    assert result.fin_input == 'applied' and 'fin input applied' in result.report()
    # The node's own input handling (EstimatorRunner.on_depth/on_imu/on_fin) on the same
    # inputs: the estimates the live node published, bit for bit through the same message.
    for stamp, value in live.items():
        assert odometry_to_state(state_to_odometry(result.estimates[stamp], stamp)) == value
    assert result.max_difference_to_recorded() < TOLERANCE
    rms = result.rms()
    assert set(rms) == {'depth', 'pitch', 'heave_velocity', 'pitch_rate'}
    assert all(0.0 <= v < 1.0 for v in rms.values())
    # The new bag, read by rosbags: the recorded topics plus the re-estimate, equal values.
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(result.output) as reader:
        topics = {c.topic for c in reader.connections}
        assert {'/depth', '/ground_truth', '/state_estimate',
                '/state_estimate_reestimated'} <= topics
        wanted = [c for c in reader.connections if c.topic == '/state_estimate_reestimated']
        for connection, _, raw in reader.messages(connections=wanted):
            msg = store.deserialize_cdr(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            assert msg.pose.pose.position.z == result.estimates[stamp][0]
            assert quaternion_to_pitch(msg.pose.pose.orientation) == pytest.approx(
                result.estimates[stamp][1], abs=1e-12)


def test_the_command_input_gives_the_same_estimates_with_the_ideal_fin(recorded, tmp_path):
    """The ideal fin applies the command held: re-estimated from /stern_plane_cmd, the
    estimates are the applied-angle ones bit for bit (the thesis rows do not change), up to
    the first sample whose applied angle is not the command answering the sample before: a
    lockstep miss on a loaded machine (the sim held the previous command; the late one is
    in the bag), where `applied` is right and `command` is not."""
    bag, observer, _, monitor = recorded
    result = reestimate(bag, observer, {'fin_input': 'command'}, tmp_path / 'command')
    assert result.fin_input == 'command'
    assert set(result.estimates) == set(monitor.estimate.values)
    stamps = sorted(monitor.estimate.values)
    held = [s for s, previous in zip(stamps[1:], stamps)
            if monitor.fin.values[s] != monitor.command.values[previous]]
    print('first sample whose angle is not the command held:', held[:1])
    same = [s for s in stamps if not held or s < held[0]]
    assert len(same) > 10
    for stamp in same:                                             # through the message
        value = monitor.estimate.values[stamp]
        assert odometry_to_state(state_to_odometry(result.estimates[stamp], stamp)) == value
    if held:
        assert result.estimates[held[-1]] != monitor.estimate.values[held[-1]]
    with pytest.raises(BagError, match="fin_input 'measured': valid are applied, command"):
        reestimate(bag, observer, output=tmp_path / 'bad', fin_input='measured')


def test_cli_parameters_and_refusals(recorded, tmp_path):
    bag, observer, profile, _ = recorded
    if observer != 'hgo_reduced':
        with pytest.raises(BagError, match='has no parameter'):
            reestimate(bag, 'luenberger', {'eps': 0.002}, tmp_path / 'bad')
        return
    out = tmp_path / 'eps'
    result = subprocess.run(
        [sys.executable, '-m', 'auv_bag.cli', 'reestimate', str(bag), '--observer',
         'hgo_reduced', '-p', 'eps:=0.002', '-o', str(out), '--topic', 'again'],
        capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    print(result.stdout)
    assert 'eps=0.002' in result.stdout and 'remus_min_phase' in result.stdout
    assert 'estimation error RMS vs ground_truth' in result.stdout
    assert (out / 'metadata.yaml').is_file() and 'again' in (out / 'metadata.yaml').read_text()
    again = subprocess.run(
        [sys.executable, '-m', 'auv_bag.cli', 'reestimate', str(bag), '-o', str(out)],
        capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and 'already exists' in again.stderr
    assert parse_assignments(['eps:=1', 'initial_estimate:=[1.0, 0, 0, 0]']) == {
        'eps': 1, 'initial_estimate': [1.0, 0, 0, 0]}
