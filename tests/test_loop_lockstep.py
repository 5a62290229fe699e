"""Closed-loop integration tests in lockstep: nodes in-process on a private ROS domain.

Thresholds come from measured runs (remus_thesis, x0 = [1, 0, 0, 0], 100 Hz, no noise, no fin
limit), recorded beside each assertion with a margin; the lockstep runs are deterministic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from geometry_msgs.msg import PointStamped

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_sim_node.parameters import THESIS_SIM
from auv_ros.messages import SUITE_QOS, stamp_to_ns, stern_plane_message
from auv_tools.monitor import LoopMonitor
from auv_tools.inprocess import controller_node, lockstep_sim, loop, observer_node, run_full_loop

pytestmark = pytest.mark.ros


def after(monitor: LoopMonitor, t0: float) -> np.ndarray:
    stamps, truth = monitor.truth.arrays()
    return truth[stamps * 1e-9 >= t0 - 1e-9]


def test_lqr_with_luenberger_converges_from_1m_error():
    # Observer deliberately started at x_hat = 0 (1 m estimate error) so it has work to do.
    # Measured: max |z| after 20 s = 1.8e-3 m; |x - x_hat| at 25 s <= 6.1e-7.
    monitor = run_full_loop(25.0, sim=THESIS_SIM, observer={'initialize_from_measurement': False},
                            controller={'controller': 'lqr', **THESIS_CONTROLLER})
    assert monitor.sim_misses == 0
    assert np.abs(after(monitor, 20.0)[:, 0]).max() < 5e-3
    _, error = monitor.estimate_error()
    assert np.abs(error[0, 0]) > 0.9                    # it did start 1 m off
    assert np.abs(error[-1]).max() < 1e-5
    assert len(monitor.truth.values) == 2501            # every sample of 25 s at 100 Hz


def test_pole_placement_on_ground_truth_converges():
    # Measured: max |z| after 10 s = 1.1e-4 m; peak stern plane 11.02 rad (= F1 for 1 m).
    monitor = run_full_loop(15.0, sim=THESIS_SIM, observer={'observer': 'none'},
                            controller={'controller': 'pole_placement', **THESIS_CONTROLLER})
    assert np.abs(after(monitor, 10.0)[:, 0]).max() < 1e-3
    _, fin = monitor.fin.arrays()
    assert 10.0 < np.abs(fin).max() < 12.0


def test_two_lockstep_runs_with_the_same_seed_are_identical():
    sim = {**THESIS_SIM, 'depth_noise_std': 0.01, 'pitch_noise_std': 0.001,
           'input_uncertainty': 0.1, 'seed': 7}
    # 2 s: 201 samples, each with its noise and input-uncertainty draws
    first = run_full_loop(2.0, sim=sim, controller=THESIS_CONTROLLER)
    second = run_full_loop(2.0, sim=sim, controller=THESIS_CONTROLLER)
    other_seed = run_full_loop(2.0, sim={**sim, 'seed': 8}, controller=THESIS_CONTROLLER)
    for a, b in ((first.truth, second.truth), (first.estimate, second.estimate),
                 (first.command, second.command), (first.fin, second.fin)):
        assert a.values == b.values                     # bit for bit, stamps included
    assert len(first.truth.values) == 201
    assert first.truth.values != other_seed.truth.values


def test_live_switch_from_neutral_to_lqr_changes_the_command_stream():
    with loop() as harness:
        monitor = harness.add(LoopMonitor)
        lockstep_sim(harness, 20.0, **THESIS_SIM)
        observer_node(harness, observer='luenberger')
        controller = controller_node(harness, **THESIS_CONTROLLER, controller='neutral')
        harness.spin_until(lambda: monitor.latest_truth_time() >= 2.0)
        client = AsyncParameterClient(monitor, 'auv_controller')
        assert client.wait_for_services(timeout_sec=10.0)
        future = client.set_parameters([Parameter('controller', value='lqr')])
        harness.spin_until(future.done)
        assert future.result().results[0].successful
        switched_at = monitor.latest_truth_time()
        harness.spin_until(lambda: monitor.latest_truth_time() >= 20.0)
        assert controller.supervisor.law.name == 'lqr'
    stamps, commands = monitor.command.arrays()
    t = stamps * 1e-9
    assert np.all(commands[t < 2.0] == 0.0)             # neutral before the switch
    first_active = t[np.nonzero(commands[:, 0])[0][0]]
    assert 2.0 <= first_active <= switched_at + 0.05     # within a few ticks of the reply
    assert np.all(commands[t > first_active + 1.0] != 0.0)
    assert np.abs(after(monitor, 19.0)[:, 0]).max() < 0.05   # lqr then regulates


def test_rejected_parameters_leave_the_law_unchanged_and_say_why():
    with loop() as harness:
        lockstep_sim(harness, 1.0, **THESIS_SIM)
        observer_node(harness, observer='luenberger')
        controller = controller_node(harness, **THESIS_CONTROLLER, controller='lqr')
        client_node = harness.add(LoopMonitor, name='param_client')
        client = AsyncParameterClient(client_node, 'auv_controller')
        assert client.wait_for_services(timeout_sec=10.0)
        gain = controller.supervisor.law.gain.copy()

        def set_one(name, value):
            future = client.set_parameters([Parameter(name, value=value)])
            harness.spin_until(future.done)
            return future.result().results[0]

        cases = [
            ('controller', 'bang_bang', 'valid'),
            ('pole_placement.poles', [1.0, -2.0, -3.0, -4.0], 'left half plane'),
            ('pole_placement.poles', [-1.0, -2.0, -3.0], 'expected 4 poles'),
            ('lqr.q_diagonal', [-1.0, 1.0, 1.0, 1.0], 'semi-definite'),
            ('lqr.r', 0.0, 'lqr.r'),
            ('lqr.r', 'one', 'type'),
            ('stale_periods', 0, 'stale_periods'),
        ]
        for name, value, expected in cases:
            result = set_one(name, value)
            assert not result.successful, (name, value)
            assert expected in result.reason, (name, value, result.reason)
            assert controller.supervisor.law.name == 'lqr'
            np.testing.assert_array_equal(controller.supervisor.law.gain, gain)
        unknown = set_one('controller', 'bang_bang')
        for law in ('lqr', 'neutral', 'pole_placement'):
            assert law in unknown.reason

        # Integers where doubles are expected are accepted (ros2 param set sends `1`).
        assert set_one('lqr.r', 2).successful
        assert controller.supervisor.law.params['r'] == 2.0
        assert not np.allclose(controller.supervisor.law.gain, gain)
        assert set_one('pole_placement.poles', [-1, -2, -3, -5]).successful
        assert set_one('controller', 'pole_placement').successful
        assert controller.supervisor.law.name == 'pole_placement'
        a, b = controller.model.linearize()
        poles = np.sort(np.linalg.eigvals(a - b @ controller.supervisor.law.gain[None, :]).real)
        np.testing.assert_allclose(poles, [-5, -3, -2, -1], atol=1e-8)


class CommandScript(LoopMonitor):
    """Stands in for the controller: answers each depth sample with the scripted command."""

    def __init__(self, script, **kwargs):
        super().__init__(name='command_script', **kwargs)
        self.script = script
        self.publisher = self.create_publisher(JointState, 'stern_plane_cmd', SUITE_QOS)
        self.create_subscription(PointStamped, 'depth', self._answer, SUITE_QOS)

    def _answer(self, msg):
        stamp = stamp_to_ns(msg.header.stamp)
        step = round(stamp / 1e7)
        self.publisher.publish(self.script(step, stamp))


def test_bad_commands_never_reach_the_plant():
    def script(step, stamp):
        msg = stern_plane_message(0.05 if step < 10 else 0.02 * (step % 7), stamp)
        if step == 10:
            msg.position = [math.nan]
        elif step == 11:
            msg.position = [math.inf]
        elif step == 12:
            msg.name = ['rudder']
        elif step == 13:
            msg.position = []
        elif step == 14:
            msg.position = [5.0]                      # out of range: saturated to the limit
        return msg

    with loop() as harness:
        script_node = harness.add(CommandScript, script=script)
        sim = lockstep_sim(harness, 0.3, **THESIS_SIM, stern_plane_limit=0.2374)
        harness.spin_until(lambda: sim.schedule.finished)
        harness.spin_until(lambda: script_node.latest_truth_time() >= 0.3)
    assert dict(sim.rejected) == {'not_finite': 2, 'wrong_joint_name': 1, 'no_position': 1}
    assert sim.saturated == 1
    stamps, applied = script_node.fin.arrays()
    applied = dict(zip(np.round(stamps * 1e-7).astype(int), applied[:, 0]))
    # The angle applied over step k is published with sample k + 1.
    for step in (10, 11, 12, 13):
        assert applied[step + 1] == pytest.approx(0.05)   # the last valid command, held
    assert applied[15] == pytest.approx(0.2374)
    assert all(math.isfinite(v) for v in applied.values())
    assert sim.schedule.misses == 0                                 # rejected answers still step


class EstimateScript(LoopMonitor):
    """Stands in for the observer: forwards ground truth as the estimate except in a gap."""

    def __init__(self, gap, **kwargs):
        super().__init__(name='estimate_script', **kwargs)
        self.gap = gap
        self.publisher = self.create_publisher(Odometry, 'state_estimate', SUITE_QOS)
        self.create_subscription(Odometry, 'ground_truth', self._forward, SUITE_QOS)

    def _forward(self, msg):
        t = stamp_to_ns(msg.header.stamp) * 1e-9
        if not self.gap[0] <= t < self.gap[1]:
            self.publisher.publish(msg)


def test_stale_state_input_in_lockstep_holds_the_fin_and_the_law_resumes():
    # No estimate for 0.3 s of vehicle time (30 samples). In lockstep the stale controller
    # answers nothing: each of those samples waits lockstep_timeout (0.05 s of wall time) and
    # the sim holds the last command (a neutral answer would release every sample at once and
    # run the vehicle open loop as fast as the CPU goes). The law resumes after the gap.
    with loop() as harness:
        script = harness.add(EstimateScript, gap=(1.0, 1.3))
        sim = lockstep_sim(harness, 2.0, **THESIS_SIM, lockstep_timeout=0.05)
        controller = controller_node(harness, **THESIS_CONTROLLER, controller='lqr',
                                     stale_periods=5)
        harness.spin_until(lambda: script.latest_truth_time() >= 2.0)
        misses = sim.schedule.misses
        assert not controller.supervisor.stale
        assert controller.supervisor.counts['stale_transitions'] == 1
    stamps, commands = script.command.arrays()
    t = stamps * 1e-9
    assert not np.any((t > 1.0 + 1e-9) & (t < 1.3 - 1e-9))  # nothing answered the gap
    assert np.all(commands[(t > 0.5) & (t < 1.0)] != 0.0)   # the law before
    assert np.all(commands[t > 1.35] != 0.0)                # and again after
    _, fin = script.fin.arrays()
    fin_stamps = script.fin.arrays()[0] * 1e-9
    held = fin[(fin_stamps > 1.0 + 0.005) & (fin_stamps < 1.3), 0]
    assert held.size and np.all(held == held[0]) and held[0] != 0.0   # the last law command
    # Every sample of the gap but the one answered before it was a miss.
    assert 28 <= misses <= 30


def test_nodes_survive_malformed_input():
    with loop() as harness:
        sim = lockstep_sim(harness, 1.0, **THESIS_SIM)
        observer = observer_node(harness, observer='luenberger')
        controller = controller_node(harness, **THESIS_CONTROLLER)
        junk = harness.add(LoopMonitor, name='junk')
        pubs = {name: junk.create_publisher(kind, name, SUITE_QOS) for name, kind in (
            ('depth', PointStamped), ('state_estimate', Odometry),
            ('stern_plane_cmd', JointState), ('depth_setpoint', PointStamped))}
        harness.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()),
                           wall_timeout=10.0)
        bad_depth = PointStamped()
        bad_depth.point.z = math.nan
        bad_state = Odometry()
        bad_state.pose.pose.position.z = math.inf
        bad_setpoint = PointStamped()
        bad_setpoint.point.z = -math.inf
        for _ in range(3):
            pubs['depth'].publish(bad_depth)
            pubs['state_estimate'].publish(bad_state)
            pubs['stern_plane_cmd'].publish(JointState(name=['a', 'b'], position=[1.0]))
            pubs['depth_setpoint'].publish(bad_setpoint)
        harness.spin_until(lambda: sim.schedule.finished)
        harness.spin_until(lambda: observer.rejected['depth_not_finite'] >= 3
                           and controller.supervisor.rejected['state_not_finite'] >= 3
                           and controller.supervisor.rejected['setpoint_invalid'] >= 3,
                           wall_timeout=10.0)
        assert controller.supervisor.depth_reference == 0.0
        assert sim.schedule.step == 100 and sim.schedule.misses == 0
