"""The sim under hostile input, in-process: absurd and non-finite commands, commands stamped an
hour ahead and a second node commanding the fin (lockstep, deterministic), a vehicle driven out
of its plausible range, the command source, and the real-time command watchdog when the
controller stops and comes back."""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_sim_node.parameters import THESIS_SIM
from auv_model import DivingPlaneModel, load_profile
from auv_model.plausibility import plausible_range
from auv_ros.messages import SUITE_QOS, stamp_to_ns, stern_plane_message
from auv_ros.ros_params import ConfigurationError
from auv_sim_node.node import SimNode
from auv_sim_node.plant import PlantConfig, PlantSimulator
from auv_tools.inprocess import controller_node, lockstep_sim, loop, overrides
from auv_tools.monitor import LoopMonitor

pytestmark = pytest.mark.ros
BOUNDS = plausible_range(load_profile('remus_thesis'))      # the sim's default vehicle
HOUR_NS = 3_600 * 10 ** 9


class Commander(LoopMonitor):
    """Answers each depth sample on stern_plane_cmd with `script(step, stamp)` (None: no
    answer) while `active`; also records the sim's /diagnostics."""

    def __init__(self, script, name: str = 'command_script', **kwargs):
        super().__init__(name=name, **kwargs)
        self.script = script
        self.active = True
        self.sent = 0
        self.newest_depth_ns = -1
        self.statuses: list[DiagnosticStatus] = []
        self.publisher = self.create_publisher(JointState, 'stern_plane_cmd', SUITE_QOS)
        self.create_subscription(PointStamped, 'depth', self._answer, SUITE_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)

    def _answer(self, msg):
        stamp = stamp_to_ns(msg.header.stamp)
        self.newest_depth_ns = max(self.newest_depth_ns, stamp)
        command = self.script(round(stamp / 1e7), stamp) if self.active else None
        if command is not None:
            self.publisher.publish(command)
            self.sent += 1

    def _on_diagnostics(self, msg):
        self.statuses += [s for s in msg.status if s.name == 'auv_sim: vehicle']


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def assert_plausible(monitor: LoopMonitor) -> None:
    """Every ground_truth and stern_plane sample the monitor heard is finite and in bound."""
    _, truth = monitor.truth.arrays()
    _, fin = monitor.fin.arrays()
    assert np.all(np.isfinite(truth)) and np.all(np.isfinite(fin))
    limits = [BOUNDS.depth, BOUNDS.pitch, BOUNDS.heave_velocity, BOUNDS.pitch_rate]
    assert np.all(np.abs(truth) <= limits)
    assert np.all(np.abs(fin) <= BOUNDS.command)


def test_absurd_commands_and_a_second_commander_never_reach_the_plant():
    def script(step, stamp):
        position = {10: 1e308, 11: math.inf}.get(step, 0.05)
        return stern_plane_message(position, stamp)

    def intruder_script(step, stamp):                # a valid angle, stamped an hour ahead
        return stern_plane_message(0.5, stamp + HOUR_NS)

    with loop() as harness:
        script_node = harness.add(Commander, script=script)
        intruder = harness.add(Commander, script=intruder_script, name='intruder')
        sim = lockstep_sim(harness, 0.3, **THESIS_SIM)
        final_ns = 30 * 10 ** 7
        harness.spin_until(lambda: sim.schedule.finished and script_node.statuses
                           and intruder.newest_depth_ns == final_ns
                           and script_node.latest_truth_time() >= 0.3)
        harness.spin_until(lambda: sim.rejected['stamp_in_future'] == intruder.sent)
    # It answered every sample (and the re-sent ones: the sim re-sends an unanswered sample).
    assert intruder.sent >= 31
    assert dict(sim.rejected) == {'implausible': 1, 'not_finite': 1,
                                  'stamp_in_future': intruder.sent}
    assert sim.schedule.misses == 0                   # neither blocked the loop
    stamps, applied = script_node.fin.arrays()
    applied = dict(zip(np.round(stamps * 1e-7).astype(int), applied[:, 0]))
    assert len(applied) == 31
    assert applied[11] == applied[12] == pytest.approx(0.05)     # the last valid one, held
    assert 0.5 not in applied.values()
    assert_plausible(script_node)
    # The final status: both publishers on the topic are an error, naming them.
    final = script_node.statuses[-1]
    assert final.message == 'end_time reached' and final.level == DiagnosticStatus.ERROR
    assert values(final)['command_publishers'] == '/command_script, /intruder'
    assert values(final)['rejected_commands.implausible'] == '1'


def test_with_a_command_source_a_second_publisher_is_never_applied():
    def script(step, stamp):
        return stern_plane_message(0.05, stamp)

    def hijack(step, stamp):                          # valid, answering the current sample
        return stern_plane_message(0.5, stamp)

    with loop() as harness:
        script_node = harness.add(Commander, script=script)
        intruder = harness.add(Commander, script=hijack, name='intruder')
        sim = lockstep_sim(harness, 1.0, **THESIS_SIM, command_source='command_script')
        # With another publisher on the topic no command can be attributed: all are refused,
        # so the loop does not close and the sim stays at t = 0 (re-sending the sample).
        harness.spin_until(lambda: sim.rejected['foreign_publisher'] >= 10)
        assert sim.schedule.step == 0
        harness.remove(intruder)
        harness.spin_until(lambda: sim.schedule.finished)
        harness.spin_until(lambda: script_node.latest_truth_time() >= 1.0)
    _, applied = script_node.fin.arrays()
    assert 0.5 not in applied[:, 0]
    assert applied[0, 0] == 0.0 and np.all(applied[1:, 0] == 0.05)
    assert set(sim.rejected) == {'foreign_publisher'} and sim.schedule.misses == 0
    assert_plausible(script_node)


def test_a_vehicle_driven_out_of_its_range_is_lost_and_the_run_still_ends(
        thesis_model: DivingPlaneModel):
    # The step at which the bare plant, under the same 900 rad, leaves the range.
    plant = PlantSimulator(thesis_model, [1.0, 0.0, 0.0, 0.0], PlantConfig(), BOUNDS)
    lost_step = 0
    while plant.lost is None:
        plant.advance(0.01, 900.0)
        lost_step += 1
    assert lost_step < 50
    with loop() as harness:
        script_node = harness.add(Commander, script=lambda step, stamp:
                                  stern_plane_message(900.0, stamp))
        sim = lockstep_sim(harness, 0.5, **THESIS_SIM)
        harness.spin_until(lambda: sim.schedule.finished and script_node.statuses)
        harness.spin_until(lambda: script_node.latest_truth_time() >= 0.5)
    assert sim.plant.lost == plant.lost               # (measured: pitch, in the 10th period)
    assert len(script_node.truth.values) == 51        # time went on to end_time, frozen
    _, truth = script_node.truth.arrays()
    assert np.all(truth[lost_step:] == truth[lost_step - 1])
    assert np.all(truth[lost_step - 1] != truth[lost_step - 2])
    assert_plausible(script_node)
    final = script_node.statuses[-1]
    assert final.level == DiagnosticStatus.ERROR
    assert values(final)['vehicle_lost'] == sim.plant.lost


def test_the_watchdog_goes_neutral_when_the_controller_stops_and_recovers():
    with loop() as harness:
        monitor = harness.add(Commander, script=lambda step, stamp: None, name='monitor')
        sim = harness.add(SimNode, parameter_overrides=overrides(
            {**THESIS_SIM, 'lockstep': False, 'command_timeout': 0.2}))
        controller = controller_node(harness, **THESIS_CONTROLLER,
                                     remap_state_to='ground_truth', use_sim_time=False)

        def fin_after(stamp_ns: int, condition) -> bool:
            return any(s > stamp_ns and condition(v[0]) for s, v in monitor.fin.values.items())

        harness.spin_until(lambda: sim.watchdog.last_command_ns is not None
                           and fin_after(0, lambda v: v != 0.0), wall_timeout=30.0)
        harness.remove(controller)                    # the controller stops
        harness.spin_until(lambda: sim.watchdog.fired, wall_timeout=30.0)
        fired_at = sim.get_clock().now().nanoseconds
        harness.spin_until(lambda: fin_after(fired_at, lambda v: v == 0.0), wall_timeout=30.0)
        harness.spin_until(lambda: any(
            s.level == DiagnosticStatus.ERROR and 'no valid stern_plane_cmd' in s.message
            and 'fin neutral' in s.message for s in monitor.statuses), wall_timeout=30.0)
        assert values(monitor.statuses[-1])['command_watchdog'] == 'fired'
        controller_node(harness, **THESIS_CONTROLLER, remap_state_to='ground_truth',
                        use_sim_time=False)
        harness.spin_until(lambda: not sim.watchdog.fired, wall_timeout=30.0)
        back_at = sim.get_clock().now().nanoseconds
        harness.spin_until(lambda: fin_after(back_at, lambda v: v != 0.0), wall_timeout=30.0)
        assert sim.watchdog.firings == 1
        assert sim.plant.lost is None
    assert_plausible(monitor)


def test_the_watchdog_parameters_are_validated_with_the_valid_values_named():
    with loop() as harness:
        sim = harness.add(SimNode)
        client = AsyncParameterClient(harness.add(LoopMonitor, name='client'), 'auv_sim')
        assert client.wait_for_services(timeout_sec=10.0)

        def set_one(name, value):
            future = client.set_parameters([Parameter(name, value=value)])
            harness.spin_until(future.done)
            return future.result().results[0]
        result = set_one('command_timeout_action', 'stop')
        assert not result.successful and 'must be one of hold, neutral' in result.reason
        # (A NUL would not arrive: DDS ends the string there.)
        for bad in ('neutral\x01', 'x' * 300):
            result = set_one('command_timeout_action', bad)
            assert not result.successful and 'printable' in result.reason, result.reason
        assert sim.watchdog.action == 'neutral'
        assert set_one('command_timeout_action', 'hold').successful
        assert set_one('command_timeout', 0.5).successful
        assert (sim.watchdog.action, sim.watchdog.timeout) == ('hold', 0.5)
        assert not set_one('command_source', 'auv_controller').successful     # read-only
        # At start-up; a node that refused its parameters is destroyed (not left answering).
        with pytest.raises(ConfigurationError, match='must be one of hold, neutral'):
            harness.add(SimNode, parameter_overrides=overrides(
                {'command_timeout_action': 'stop'}))
        with pytest.raises(ConfigurationError, match='command_source'):
            harness.add(SimNode, parameter_overrides=overrides({'command_source': 'a b'}))
        assert sorted(harness.nodes[0].get_node_names()) == ['auv_sim', 'client']
        assert set_one('command_timeout_action', 'neutral').successful
        assert sim.watchdog.action == 'neutral'
