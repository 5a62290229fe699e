"""The controller's minimum-phase guard, runtime envelope, /diagnostics, reference generator,
bad estimates, depth bounds of the parameters and input QoS, with the nodes in-process (in
lockstep, except where the real-time QoS is checked)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import ReliabilityPolicy

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_sim_node.parameters import THESIS_SIM
from auv_controller_node.laws import LAWS, make_law
from auv_controller_node.node import ControllerNode
from auv_controller_node.supervisor import Command, Decision, ReferenceSample, with_actuator
from auv_model import DivingPlaneModel, load_profile
from auv_model.actuator import IDEAL_ACTUATOR
from auv_model.plausibility import COMMAND_BOUND
from auv_model.reference import Reference
from auv_ros.messages import (REALTIME_INPUT_DEPTH, SUITE_QOS, odometry_to_state, stamp_to_ns,
                              state_to_odometry)
from auv_tools.monitor import LoopMonitor
from auv_ros.ros_params import ConfigurationError
from auv_tools.core_loop import run_core_loop
from auv_tools.inprocess import controller_node, lockstep_sim, loop, overrides

pytestmark = pytest.mark.ros
NORMAL_FORM_LAWS = sorted(n for n, c in LAWS.items() if c.cancels_zero_dynamics)


class DiagnosticsMonitor(LoopMonitor):
    def __init__(self, **kwargs):
        super().__init__(name='diagnostics_monitor', **kwargs)
        self.statuses: list[tuple[int, DiagnosticStatus]] = []
        self.setpoints: dict[int, float] = {}
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)
        self.create_subscription(PointStamped, 'depth_setpoint', self._on_setpoint, 100)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name == 'auv_controller: control law':
                self.statuses.append((stamp_to_ns(msg.header.stamp), status))

    def _on_setpoint(self, msg):
        self.setpoints[stamp_to_ns(msg.header.stamp)] = msg.point.z


def test_the_guard_refuses_every_normal_form_law_on_the_non_minimum_phase_vehicle():
    assert len(NORMAL_FORM_LAWS) == 8
    with loop() as harness:
        lockstep_sim(harness, 1.0, **THESIS_SIM)
        controller = controller_node(harness, **THESIS_CONTROLLER, remap_state_to='ground_truth')
        client = AsyncParameterClient(harness.add(LoopMonitor, name='client'),
                                      'auv_controller')
        assert client.wait_for_services(timeout_sec=10.0)
        for name in NORMAL_FORM_LAWS:
            future = client.set_parameters([Parameter('controller', value=name)])
            harness.spin_until(future.done)
            result = future.result().results[0]
            assert not result.successful, name
            # The reason gives the zero-dynamics eigenvalues and the laws valid here.
            assert '+10.8' in result.reason and '-2.163' in result.reason, result.reason
            for valid in ('full_state_smc', 'lqr', 'pole_placement'):
                assert valid in result.reason
            assert controller.supervisor.law.name == 'lqr'
        with pytest.raises(ConfigurationError, match='non-minimum phase'):
            harness.add(ControllerNode, parameter_overrides=overrides(
                {'controller': 'smc', 'use_sim_time': True}))


def test_the_envelope_switches_to_the_fallback_before_pitch_reaches_90_degrees():
    with loop() as harness:
        monitor = harness.add(DiagnosticsMonitor)
        lockstep_sim(harness, 5.0, **THESIS_SIM)
        controller = controller_node(harness, **THESIS_CONTROLLER, remap_state_to='ground_truth',
                                     controller='feedback_linearization',
                                     allow_unstable_zero_dynamics=True)
        harness.spin_until(lambda: monitor.latest_truth_time() >= 5.0, wall_timeout=600.0)
        harness.spin_until(lambda: any(s.level == DiagnosticStatus.WARN
                                       for _, s in monitor.statuses), wall_timeout=10.0)
        assert controller.supervisor.law.name == 'lqr' and controller.supervisor.selected.name == \
            'feedback_linearization'
        switched_ns = controller.supervisor.fallback_stamp_ns
    stamps, truth = monitor.truth.arrays()
    pitch = np.degrees(np.abs(truth[:, 1]))
    crossed = np.argmax(pitch > 60.0)
    assert crossed > 0 and stamps[crossed] * 1e-9 < 1.0     # it does diverge, and fast
    # Switched on the first sample beyond 60 deg, before 90 deg (measured: 66.7 deg at
    # 0.15 s; the pitch rate is then -28 rad/s, so the unlimited fin cannot stop the roll-over
    # that follows: the envelope protects the law from dividing by cos(pitch) ~ 0).
    assert switched_ns == stamps[crossed]
    assert 60.0 < pitch[crossed] < 90.0
    warning = next(s for _, s in monitor.statuses if s.level == DiagnosticStatus.WARN)
    assert 'fallback lqr' in warning.message and 'feedback_linearization' in warning.message
    assert 'pitch' in warning.message


def test_diagnostics_report_the_running_law_and_staleness():
    with loop() as harness:
        monitor = harness.add(DiagnosticsMonitor)
        lockstep_sim(harness, 3.0, **THESIS_SIM)
        controller_node(harness, **THESIS_CONTROLLER, remap_state_to='ground_truth',
                        controller='pole_placement')
        harness.spin_until(lambda: monitor.latest_truth_time() >= 3.0)
        harness.spin_until(lambda: len(monitor.statuses) >= 2, wall_timeout=10.0)
    levels = {s.level for _, s in monitor.statuses}
    assert levels == {DiagnosticStatus.OK}
    assert all(s.message == 'running pole_placement' for _, s in monitor.statuses)
    values = {kv.key: kv.value for kv in monitor.statuses[-1][1].values}
    assert values['selected'] == values['running'] == 'pole_placement'
    assert values['rejected_inputs'] == values['callback_errors'] == '0'      # counter totals
    assert values['stale_transitions'] == values['fresh_transitions'] == '0'
    assert values['time_jumped_back'] == '0'
    # The thesis's ideal actuator (the default): no limit, an infinite recoverable region.
    assert values['actuator'] == 'ideal' and values['actuator_clamped'] == '0'
    assert values['recoverable_margin'] == values['recoverable_margin_min'] == 'inf'
    assert values['recoveries'] == '0'


def test_the_actuator_and_the_recovery_envelope_parameters_are_validated():
    """`actuator: profile` gives the laws (and the supervisor) the profile's fin; a bad mode,
    a margin pair without hysteresis and a setpoint step the running law refuses are refused
    with the reason."""
    fin = load_profile('remus_thesis').actuator
    with loop() as harness:
        controller = controller_node(harness, actuator='profile', controller='pole_placement')
        assert controller.model.actuator == fin
        assert controller.supervisor.actuator == fin
        assert controller.supervisor.law.model.actuator == fin
        assert controller.supervisor.region.bound > 0.0
        ideal = harness.add(ControllerNode, parameter_overrides=overrides(
            {'use_sim_time': True, **THESIS_CONTROLLER}), namespace='ideal')
        assert ideal.model.actuator.ideal and ideal.supervisor.law.model.actuator.ideal
        for values, reason in (({'actuator': 'real'}, "actuator = 'real': must be ideal or "
                                                      'profile'),
                               ({'envelope.min_recoverable_margin': 0.5,
                                 'envelope.release_recoverable_margin': 0.5},
                                'must be above envelope.min_recoverable_margin'),
                               ({'envelope.min_recoverable_margin': 1.0},
                                r'must be in \[0, 1\)')):
            with pytest.raises(ConfigurationError, match=reason):
                harness.add(ControllerNode, parameter_overrides=overrides(
                    {'use_sim_time': True, **values}))
        client = AsyncParameterClient(harness.add(LoopMonitor, name='client'),
                                      'auv_controller')
        assert client.wait_for_services(timeout_sec=10.0)
        for parameter, reason in (
                (Parameter('envelope.release_recoverable_margin', value=0.2),
                 'envelope.release_recoverable_margin = 0.2: must be above'),
                # The law's step_refusal (laws/base.py, a simulation of the step with the fin)
                # refuses it: measured, pole_placement bounded by the fin is still 0.64 m off
                # a 1 m step after 40 s (tests/test_core_recovery_envelope.py's loop).
                (Parameter('depth_setpoint', value=1.0),
                 'depth_setpoint = 1 m: pole_placement with its default parameters does not '
                 'survive a 1 m setpoint step')):
            future = client.set_parameters([parameter])
            harness.spin_until(future.done)
            result = future.result().results[0]
            assert not result.successful and result.reason.startswith(reason), result.reason
        assert controller.supervisor.envelope.release_recoverable_margin == 0.6
        assert controller.supervisor.depth_reference == 0.0


SINE = {'reference.type': 'sine', 'reference.amplitude': 0.5, 'reference.period': 20.0}


def _sine(t: np.ndarray) -> np.ndarray:
    return SINE['reference.amplitude'] * np.sin(2 * math.pi * t / SINE['reference.period'])


def test_the_controller_node_publishes_the_generated_sine_setpoint():
    with loop() as harness:
        monitor = harness.add(DiagnosticsMonitor)
        lockstep_sim(harness, 3.0, **THESIS_SIM, initial_state=[0.0, 0.0, 0.0, 0.0])
        controller_node(harness, **THESIS_CONTROLLER, remap_state_to='ground_truth',
                        controller='lqr', **SINE)
        harness.spin_until(lambda: monitor.latest_truth_time() >= 3.0, wall_timeout=600.0)
    t = np.array(sorted(monitor.setpoints)) * 1e-9
    setpoint = np.array([monitor.setpoints[s] for s in sorted(monitor.setpoints)])
    assert len(t) >= 290 and t[-1] >= 2.9           # every sample of the run has its setpoint
    np.testing.assert_allclose(setpoint, _sine(t), atol=1e-12)


def test_lqr_follows_the_generated_sine():
    """The same loop for 30 s in the ROS-free core loop (bit for bit the nodes' loop:
    tests/test_core_loop_equivalence.py)."""
    run = run_core_loop(30.0, sim={**THESIS_SIM, 'initial_state': [0.0, 0.0, 0.0, 0.0]},
                        observer={'observer': 'none'},
                        controller={**THESIS_CONTROLLER, 'controller': 'lqr', **SINE})
    reference_stamps, reference = run.reference.arrays()
    np.testing.assert_allclose(reference[:, 0], _sine(reference_stamps * 1e-9), atol=1e-12)
    stamps, truth = run.truth.arrays()
    late = stamps * 1e-9 > 20.0
    # LQR regulates to the moving setpoint without feed-forward: it follows with the full
    # amplitude but lags by about 2.5 s (measured: peak error 0.37 m, peak depth 0.483 m after
    # 20 s); the tracking law of 4.91 is what removes the lag (tests/test_core_laws_*).
    error = np.abs(truth[late, 0] - _sine(stamps[late] * 1e-9))
    assert error.max() < 0.45
    amplitude = SINE['reference.amplitude']
    assert 0.9 * amplitude < np.abs(truth[late, 0]).max() < 1.05 * amplitude


HOUR_NS = 3600 * 10 ** 9


class BadEstimates(LoopMonitor):
    """Stands in for the observer: forwards each ground truth sample as the estimate, after
    three bad ones: the same state stamped an hour ahead (once froze the loop for good), a
    depth of 1e300 and one beyond the rated depth (finite: they once reached the fin)."""

    def __init__(self, **kwargs):
        super().__init__(name='bad_estimates', **kwargs)
        self.publisher = self.create_publisher(Odometry, 'state_estimate', SUITE_QOS)
        self.create_subscription(Odometry, 'ground_truth', self._forward, SUITE_QOS)

    def _forward(self, msg):
        stamp = stamp_to_ns(msg.header.stamp)
        state = odometry_to_state(msg)
        self.publisher.publish(state_to_odometry(state, stamp + HOUR_NS))
        self.publisher.publish(state_to_odometry((1e300, *state[1:]), stamp))
        self.publisher.publish(state_to_odometry((150.0, *state[1:]), stamp))
        self.publisher.publish(msg)


def test_bad_estimates_neither_freeze_the_loop_nor_reach_the_fin():
    with loop() as harness:
        script = harness.add(BadEstimates)
        sim = lockstep_sim(harness, 2.0, **THESIS_SIM, lockstep_timeout=5.0)
        controller = controller_node(harness, **THESIS_CONTROLLER, controller='lqr')
        harness.spin_until(lambda: script.command.newest_ns >= 2 * 10 ** 9, wall_timeout=600.0)
        rejected = dict(controller.supervisor.rejected)
        misses = sim.schedule.misses
    # No sample went unanswered. The old controller took the hour-ahead stamp as the newest
    # and dropped every later estimate as out of order: every step would have timed out (the
    # 5 s time-out is long enough that a stall of this loaded machine is not a miss).
    assert misses == 0
    # Every sample's three bad estimates were rejected (the t = 0 sample is sent a few times
    # until the loop closes, so at least 201 of each).
    assert rejected['stamp_in_future'] >= 201
    assert rejected['state_implausible'] >= 2 * 201
    assert set(rejected) == {'stamp_in_future', 'state_implausible'}
    # Each command is the law's on the true state: nothing of the bad estimates got through
    # (the law designed for the controller's default actuator, the thesis's ideal fin).
    law = make_law('lqr', with_actuator(
        DivingPlaneModel.from_profile(load_profile('remus_thesis')), IDEAL_ACTUATOR))
    stamps, commands = script.command.arrays()
    assert len(stamps) == 201
    expected = [law.command(np.array(script.truth.values[s]), Reference(0.0)) for s in stamps]
    np.testing.assert_array_equal(commands[:, 0], expected)
    assert np.abs(commands).max() <= COMMAND_BOUND


def test_depths_beyond_the_rated_depth_and_malformed_values_are_refused_with_the_reason():
    with loop() as harness:
        controller = controller_node(harness, **THESIS_CONTROLLER)
        client = AsyncParameterClient(harness.add(LoopMonitor, name='client'),
                                      'auv_controller')
        assert client.wait_for_services(timeout_sec=10.0)
        refused = [
            ([Parameter('depth_setpoint', value=150.0)],
             'depth_setpoint = 150 m is beyond the rated depth of vehicle remus_thesis: must '
             'be within +-100 m (profile key max_depth)'),
            ([Parameter('reference.waypoints', value=[0.0, 1e6])],
             'reference.waypoints = [0.0, 1000000.0]: must be a list of 1 to 1000 finite '
             'numbers, each in [-10000, 10000]'),
            ([Parameter('reference.waypoints', value=[1.0] * 1001)],
             'reference.waypoints: 1001 elements; must be a list of 1 to 1000 finite numbers'),
            ([Parameter('reference.type', value='waypoints'),
              Parameter('reference.waypoints', value=[0.0, 5.0, 120.0])],
             'reference.waypoints[2] = 120 m is beyond the rated depth'),
            ([Parameter('reference.type', value='sine'),
              Parameter('reference.depth', value=99.5)],
             '|reference.depth| + reference.amplitude = 100.5 m is beyond the rated depth'),
            ([Parameter('fallback_controller', value='lqr\n')],
             "fallback_controller = 'lqr\\n': must be a string of at most 256 printable "
             'characters'),
        ]
        for parameters, reason in refused:
            future = client.set_parameters_atomically(parameters)
            harness.spin_until(future.done)
            result = future.result().result
            assert not result.successful and result.reason.startswith(reason), result.reason
        supervisor = controller.supervisor
        assert supervisor.reference_spec.kind == 'setpoint'
        assert supervisor.reference_spec.waypoints == (0.0,)
        assert supervisor.depth_reference == 0.0 and supervisor.fallback.name == 'lqr'
        accepted = [Parameter('depth_setpoint', value=-100.0),
                    Parameter('reference.waypoints', value=[1.0] * 1000)]
        future = client.set_parameters_atomically(accepted)
        harness.spin_until(future.done)
        assert future.result().result.successful
        assert supervisor.depth_reference == -100.0
        assert supervisor.reference_spec.waypoints == (1.0,) * 1000
        for values, reason in (({'depth_setpoint': 100.5}, 'depth_setpoint = 100.5 m'),
                               ({'reference.waypoints': [0.0] * 1001}, '1001 elements')):
            with pytest.raises(ConfigurationError, match=reason):
                harness.add(ControllerNode, parameter_overrides=overrides(
                    {'use_sim_time': True, **values}))


@pytest.mark.parametrize('lockstep, reliability, depth', [
    (True, ReliabilityPolicy.RELIABLE, 1000),
    (False, ReliabilityPolicy.BEST_EFFORT, REALTIME_INPUT_DEPTH)])
def test_the_state_estimate_subscription_keeps_every_sample_only_in_lockstep(
        lockstep, reliability, depth):
    with loop() as harness:
        controller = harness.add(ControllerNode, parameter_overrides=overrides(
            {'use_sim_time': lockstep}))
        (subscription,) = [s for s in controller.subscriptions
                           if s.topic_name == '/state_estimate']
        assert subscription.qos_profile.reliability == reliability
        assert subscription.qos_profile.depth == depth
        assert controller.supervisor.future_tolerance_ns == (520_000_000 if lockstep
                                                             else 500_000_000)


def test_a_lockstep_republish_resends_the_generated_reference_with_the_command():
    """A repeated estimate stamp (the sim re-sending its held t = 0 sample) is answered with
    the last command and the last generated reference: a recorder that matched
    depth_setpoint only after its first message (seen once in a `--check-nodes` run of the
    vehicle campaign: the bag's depth_setpoint began at 0.01 s) gets the t = 0 one."""
    class Sent:
        def __init__(self):
            self.messages = []

        def publish(self, msg):
            self.messages.append((stamp_to_ns(msg.header.stamp), msg))

    with loop() as harness:
        node = controller_node(harness, **{'reference.type': 'constant',
                                           'reference.depth': 1.0})
        node.reference_pub, node.command_pub = Sent(), Sent()
        node._carry_out(Decision(reference=ReferenceSample(0, 1.0), command=Command(0.01, 0)))
        node._carry_out(Decision(republish=True))
        assert [s for s, _ in node.reference_pub.messages] == [0, 0]
        assert [s for s, _ in node.command_pub.messages] == [0, 0]
        assert node.reference_pub.messages[1][1].point.z == 1.0
