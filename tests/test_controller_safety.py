"""The controller's minimum-phase guard, runtime envelope, /diagnostics and reference
generator, in lockstep with the nodes in-process."""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from auv_controller_node.laws import LAWS
from auv_controller_node.node import ControllerNode
from auv_ros.messages import stamp_to_ns
from auv_tools.monitor import LoopMonitor
from auv_ros.ros_params import ConfigurationError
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
            if status.name == 'auv_controller':
                self.statuses.append((stamp_to_ns(msg.header.stamp), status))

    def _on_setpoint(self, msg):
        self.setpoints[stamp_to_ns(msg.header.stamp)] = msg.point.z


def test_the_guard_refuses_every_normal_form_law_on_the_non_minimum_phase_vehicle():
    assert len(NORMAL_FORM_LAWS) == 8
    with loop() as harness:
        lockstep_sim(harness, 1.0)
        controller = controller_node(harness, remap_state_to='ground_truth')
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
        lockstep_sim(harness, 5.0)
        controller = controller_node(harness, remap_state_to='ground_truth',
                                     controller='feedback_linearization',
                                     allow_unstable_zero_dynamics=True)
        harness.spin_until(lambda: monitor.latest_truth_time() >= 5.0)
        harness.spin_until(lambda: any(s.level == DiagnosticStatus.WARN
                                       for _, s in monitor.statuses), wall_timeout=10.0)
        assert controller.supervisor.law.name == 'lqr' and controller.supervisor.selected.name == \
            'feedback_linearization'
        switched_ns = controller.supervisor.fallback_stamp_ns
    stamps, truth = monitor.truth.arrays()
    pitch = np.degrees(np.abs(truth[:, 1]))
    crossed = np.argmax(pitch > 60.0)
    assert crossed > 0 and stamps[crossed] * 1e-9 < 1.0     # it does diverge, and fast
    # Switched on the first sample beyond 60 deg, before 90 deg (measured: 67.4 deg at
    # 0.15 s; the pitch rate is then -30 rad/s, so the unlimited fin cannot stop the roll-over
    # that follows: the envelope protects the law from dividing by cos(pitch) ~ 0).
    assert switched_ns == stamps[crossed]
    assert 60.0 < pitch[crossed] < 90.0
    warning = next(s for _, s in monitor.statuses if s.level == DiagnosticStatus.WARN)
    assert 'fallback lqr' in warning.message and 'feedback_linearization' in warning.message
    assert 'pitch' in warning.message


def test_diagnostics_report_the_running_law_and_staleness():
    with loop() as harness:
        monitor = harness.add(DiagnosticsMonitor)
        lockstep_sim(harness, 3.0)
        controller_node(harness, remap_state_to='ground_truth', controller='pole_placement')
        harness.spin_until(lambda: monitor.latest_truth_time() >= 3.0)
        harness.spin_until(lambda: len(monitor.statuses) >= 2, wall_timeout=10.0)
    levels = {s.level for _, s in monitor.statuses}
    assert levels == {DiagnosticStatus.OK}
    assert all(s.message == 'running pole_placement' for _, s in monitor.statuses)
    values = {kv.key: kv.value for kv in monitor.statuses[-1][1].values}
    assert values['selected'] == values['running'] == 'pole_placement'


def test_the_reference_generator_publishes_a_sine_that_lqr_follows():
    amplitude, period = 0.5, 20.0
    with loop() as harness:
        monitor = harness.add(DiagnosticsMonitor)
        lockstep_sim(harness, 30.0, initial_state=[0.0, 0.0, 0.0, 0.0])
        controller_node(harness, remap_state_to='ground_truth', controller='lqr',
                        **{'reference.type': 'sine', 'reference.amplitude': amplitude,
                           'reference.period': period})
        harness.spin_until(lambda: monitor.latest_truth_time() >= 30.0)
    t = np.array(sorted(monitor.setpoints)) * 1e-9
    setpoint = np.array([monitor.setpoints[s] for s in sorted(monitor.setpoints)])
    np.testing.assert_allclose(setpoint, amplitude * np.sin(2 * math.pi * t / period),
                               atol=1e-12)
    stamps, truth = monitor.truth.arrays()
    late = stamps * 1e-9 > 20.0
    reference = amplitude * np.sin(2 * math.pi * stamps[late] * 1e-9 / period)
    # LQR regulates to the moving setpoint without feed-forward: it follows with the full
    # amplitude but lags by about 2.5 s (measured: peak error 0.37 m, peak depth 0.483 m after
    # 20 s); the tracking law of 4.91 is what removes the lag (tests/test_core_laws_*).
    error = np.abs(truth[late, 0] - reference)
    assert error.max() < 0.45
    assert 0.9 * amplitude < np.abs(truth[late, 0]).max() < 1.05 * amplitude
