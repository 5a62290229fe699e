"""Recordings that start at the start, with the nodes and the recorder started by hand as the
README says (entry-point processes, one after the other), in a user's shell: no Fast DDS profile
in the environment, so each process applies the suite's own (auv_ros.ros_main.suite_discovery).

(a) Real time: `auv_bag record` started beside running nodes has each loop topic's first
message soon after it starts (Fast DDS's default 3 s announcements would lose seconds).
(b) Lockstep: `auv_bag record --hold-lockstep` first, then the sim with
`lockstep_min_subscribers:=1`, the observer and the controller: every loop topic starts at
t = 0 in the bag, with no start delay. Plus the ROS-free pieces: the profile lookup (source
tree and colcon install) and the logger names of start-up refusals."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from auv_bag.recorder import HOLD_QOS, HOLD_TOPIC
from auv_ros.ros_main import (FASTDDS_PROFILE_NAME, FASTDDS_VARIABLES, node_logger_name,
                              suite_discovery, suite_fastdds_profile, user_chose_discovery)
from auv_sim_node.node import LOCKSTEP_HOLD_QOS, LOCKSTEP_HOLD_TOPIC
from auv_tools.launching import NodeProcess, entry_point, node_environment, spawn

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config'
LOOP_TOPICS = ('/ground_truth', '/depth', '/imu', '/stern_plane', '/stern_plane_cmd',
               '/state_estimate')
STARTED = 'recording '          # the recorder's line once its node and subscriptions exist
WAIT = 120.0                    # s of wall time for a process's line (a loaded machine)


def user_environment() -> dict[str, str]:
    """This test process's domain and discovery range, without the Fast DDS profile variable
    that the suite's scripts set: a user's shell."""
    env = node_environment()
    for name in FASTDDS_VARIABLES:
        env.pop(name, None)
    return env


def start(name: str, args: list[str], log_dir: Path, env: dict[str, str]) -> NodeProcess:
    return spawn(name, [entry_point(name.split()[0]), *args], log_dir / f'{name}.log', env)


def wait_for_line(process: NodeProcess, text: str, timeout: float = WAIT) -> float:
    """time.time() (s) when `text` first appears in the process's log; fails on exit or
    time-out."""
    limit = time.monotonic() + timeout
    while time.monotonic() < limit:
        if text in process.output():
            return time.time()
        assert process.process.poll() is None, process.output()[-2000:]
        time.sleep(0.01)
    pytest.fail(f'{process.name}: no {text!r} within {timeout:g} s: {process.output()[-2000:]}')


def first_messages(bag: Path) -> dict[str, tuple[int, int]]:
    """topic -> (log_time, publish_time) of its first message in the bag (ns)."""
    first: dict[str, tuple[int, int]] = {}
    with open(bag / f'{bag.name}_0.mcap', 'rb') as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            first.setdefault(channel.topic, (message.log_time, message.publish_time))
    return first


def bag_stamps(bag: Path) -> dict[str, set[int]]:
    """loop topic -> the header stamps (ns) of its messages in the bag."""
    stamps: dict[str, set[int]] = {topic: set() for topic in LOOP_TOPICS}
    with open(bag / f'{bag.name}_0.mcap', 'rb') as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            if channel.topic in stamps:
                stamps[channel.topic].add(message.publish_time)
    return stamps


def stop_all(processes: list[NodeProcess], recorder: NodeProcess) -> None:
    """SIGINT to the nodes together, then to the recorder (which closes the bag)."""
    for process in processes:
        process.interrupt()
    for process in processes:
        process.stop()
    assert recorder.stop(30.0) == 0, recorder.output()[-2000:]


def node_args(role: str, *extra: str) -> list[str]:
    return ['--ros-args', '--params-file', str(CONFIG / f'auv_{role}.yaml'), *extra]


def test_recorder_beside_hand_started_real_time_nodes_gets_their_first_samples(tmp_path):
    env = user_environment()
    nodes = [start(f'auv_{role}_node', node_args(role), tmp_path, env)
             for role in ('sim', 'observer', 'controller')]
    recorder = None
    try:
        # The loop runs (the controller's first line comes after it has built its law).
        wait_for_line(nodes[2], 'auv_controller')
        recorder = start('auv_bag record', ['record', '-o', str(tmp_path / 'bag'), '--topics',
                                            *LOOP_TOPICS], tmp_path, env)
        started_ns = round(wait_for_line(recorder, STARTED) * 1e9)
        # A fixed 2 s of wall time to hear every topic (a topic without a message fails).
        time.sleep(2.0)
    finally:
        if recorder is not None:
            stop_all(nodes, recorder)
        else:
            for node in nodes:
                node.stop()
    first = first_messages(tmp_path / 'bag')
    assert set(first) == set(LOOP_TOPICS), first
    late = {topic: (log_ns - started_ns) * 1e-9 for topic, (log_ns, _) in first.items()}
    # Measured on the 2-core machine at a load of 13-19: the last topic's first message
    # 0.10-0.27 s after the recorder's `recording` line in 6 runs (the suite's profile:
    # announcements every 250 ms); with Fast DDS's defaults (AUV_FASTDDS_PROFILE=none)
    # stern_plane_cmd came 2.2 s late in 1 of 3 runs.
    assert max(late.values()) < 1.5, late


def test_hold_lockstep_started_by_hand_records_every_topic_from_t0(tmp_path):
    env = user_environment()
    bag = tmp_path / 'bag'
    lockstep = ['--params-file', str(CONFIG / 'lockstep.yaml')]
    recorder = start('auv_bag record', ['record', '-o', str(bag), '--use-sim-time',
                                        '--hold-lockstep'], tmp_path, env)
    nodes = []
    try:
        wait_for_line(recorder, STARTED)
        nodes.append(start('auv_sim_node', node_args(
            'sim', *lockstep, '-p', 'lockstep_min_subscribers:=1', '-p', 'end_time:=1.0'),
            tmp_path, env))
        for role in ('observer', 'controller'):
            nodes.append(start(f'auv_{role}_node', node_args(role, *lockstep), tmp_path, env))
        wait_for_line(nodes[0], 'end_time reached')
        wait_for_line(recorder, 'lockstep hold released', 1.0)
        time.sleep(0.5)               # the answers to the final samples reach the bag
    finally:
        stop_all(nodes, recorder)
    first = first_messages(bag)
    # The held t = 0 sample is the first message of every loop topic (stamp 0; /clock has
    # none: its log time is the sim time, 0), and every 10 ms sample follows without a gap,
    # up to end_time (the answers to the final samples may still be in flight at the stop).
    assert {topic: first[topic][1] for topic in LOOP_TOPICS} == dict.fromkeys(LOOP_TOPICS, 0)
    assert first['/clock'][0] == 0
    stamps = bag_stamps(bag)
    gaps = {topic: set(range(0, max(seen) + 1, 10_000_000)) - seen
            for topic, seen in stamps.items()}
    assert gaps == {topic: set() for topic in LOOP_TOPICS}
    assert min(max(seen) for seen in stamps.values()) >= 900_000_000, stamps


def test_the_sim_stays_at_t0_while_a_recorder_holds_it(tmp_path):
    """In-process: a recorder holding on a topic nobody publishes yet keeps the closed loop
    at t = 0 (the controller answers the republished t = 0 sample again and again); one
    message there releases it, and the run goes on."""
    from geometry_msgs.msg import PointStamped

    from auv_bag.recorder import BagRecorder
    from auv_controller_node.parameters import THESIS_CONTROLLER
    from auv_ros.messages import SUITE_QOS
    from auv_sim_node.parameters import THESIS_SIM
    from auv_tools.inprocess import controller_node, lockstep_sim, loop, observer_node
    from auv_tools.monitor import LoopMonitor

    with loop() as harness:
        recorder = harness.add(BagRecorder, output=tmp_path / 'bag', hold=['depth_setpoint'])
        monitor = harness.add(LoopMonitor)
        sim = lockstep_sim(harness, 0.5, **THESIS_SIM, lockstep_min_subscribers=2)
        observer_node(harness, observer='luenberger')
        controller_node(harness, **THESIS_CONTROLLER, controller='lqr')
        # Every loop topic in the bag and five answers to the held sample: the loop has
        # closed and been held for a second of republishing.
        harness.spin_until(lambda: recorder._held == {'/depth_setpoint'}
                           and recorder.counts['/stern_plane_cmd'].received >= 5,
                           wall_timeout=60.0)
        assert sim.schedule.step == 0 and recorder.holding
        assert set(monitor.command.values) == {0}
        probe = harness.add(LoopMonitor)
        setpoint = probe.create_publisher(PointStamped, 'depth_setpoint', SUITE_QOS)
        harness.spin_until(lambda: setpoint.get_subscription_count() > 0, wall_timeout=20.0)
        setpoint.publish(PointStamped())
        harness.spin_until(lambda: sim.schedule.finished, wall_timeout=60.0)
        assert not recorder.holding
        recorder.close()


# --- the ROS-free pieces ---------------------------------------------------------------------

@pytest.mark.parametrize('kwargs, reason', [
    ({'gate': ['depth'], 'hold': []}, 'choose one'),
    ({'topics': ['depth'], 'hold': []}, 'needs ground_truth among the recorded topics'),
    ({'hold': ['nonsense']}, "unknown topic 'nonsense'"),
])
def test_hold_refusals(tmp_path, kwargs, reason):
    from auv_bag.bagfile import BagError
    from auv_bag.recorder import BagRecorder

    with pytest.raises(BagError, match=reason):          # before the node or the bag exists
        BagRecorder(tmp_path / 'bag', **kwargs)
    assert not (tmp_path / 'bag').exists()


def test_the_hold_topic_is_the_same_on_both_sides():
    assert (HOLD_TOPIC, HOLD_QOS) == (LOCKSTEP_HOLD_TOPIC, LOCKSTEP_HOLD_QOS)


def test_the_profile_is_found_in_the_source_tree_and_in_a_colcon_install(tmp_path):
    assert suite_fastdds_profile() == CONFIG / FASTDDS_PROFILE_NAME
    # A colcon install (no symlinks): <prefix>/lib/python3.X/site-packages/auv_ros/ and
    # <prefix>/share/auv_diving_control/config/.
    prefix = tmp_path / 'install' / 'auv_diving_control'
    module = prefix / 'lib' / 'python3.11' / 'site-packages' / 'auv_ros' / 'ros_main.py'
    module.parent.mkdir(parents=True)
    module.touch()
    installed = prefix / 'share' / 'auv_diving_control' / 'config' / FASTDDS_PROFILE_NAME
    installed.parent.mkdir(parents=True)
    installed.write_text('<profiles/>')
    assert suite_fastdds_profile(module, env={}) == installed


def test_a_users_choice_of_profile_wins(tmp_path):
    profile = str(CONFIG / FASTDDS_PROFILE_NAME)
    assert suite_discovery({}, tmp_path) == {'FASTRTPS_DEFAULT_PROFILES_FILE': profile}
    for env in ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine.xml'},
                {'FASTDDS_DEFAULT_PROFILES_FILE': '/mine.xml'}, {'AUV_FASTDDS_PROFILE': 'none'}):
        assert user_chose_discovery(env, tmp_path) and suite_discovery(env, tmp_path) == {}
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text('<profiles/>')
    assert suite_discovery({}, tmp_path) == {}
    assert node_environment({})['FASTRTPS_DEFAULT_PROFILES_FILE'] == profile
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in node_environment(
        {'AUV_FASTDDS_PROFILE': 'none'})


def test_the_logger_name_follows_the_remaps_as_rcl_names_it():
    assert node_logger_name('auv_sim', ['x']) == 'auv_sim'
    assert node_logger_name('auv_sim', ['x', '--ros-args', '-r', '__ns:=/auv1']) == \
        'auv1.auv_sim'
    assert node_logger_name('auv_sim', ['x', '--ros-args', '-r', '__node:=sim2', '-r',
                                        '__ns:=/a/b']) == 'a.b.sim2'
    assert node_logger_name('auv_sim', ['x', '--ros-args', '-r', 'other:__node:=y']) == \
        'auv_sim'
    assert node_logger_name('auv_sim', ['x', '--ros-args', '-r', '__ns:=bad-ns']) == 'auv_sim'
    # The entry points' refusals under these names: tests/test_startup_errors.py.
