"""The recorder's lockstep gate: ground_truth is subscribed to only once every gate topic has a
matched publisher, so a lockstep sim counting the recorder cannot leave t = 0 before the
recorder hears every node; refusals of a gate that cannot work."""

from __future__ import annotations

from typing import Callable

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import JointState

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_sim_node.parameters import THESIS_SIM
from auv_bag.bagfile import BagError
from auv_bag.recorder import BagRecorder
from auv_tools.inprocess import controller_node, lockstep_sim, loop, observer_node
from auv_ros.messages import SUITE_QOS
from auv_tools.monitor import LoopMonitor

pytestmark = pytest.mark.ros


class GateChecks:
    """Counts the checks of a recorder's gate (its 50 ms steady-clock timer), so that a test
    asserts the gate stayed shut after a check that saw the graph as it is, not after a fixed
    number of spins."""

    def __init__(self, recorder: BagRecorder) -> None:
        self.count = 0
        timer = recorder._gate_timer
        check = timer.callback

        def counted() -> None:
            check()
            self.count += 1
        timer.callback = counted

    def wait_after(self, harness, condition: Callable[[], bool]) -> None:
        """Spin until `condition` holds, then until the gate has been checked once more."""
        harness.spin_until(condition, wall_timeout=20.0)
        seen = self.count
        harness.spin_until(lambda: self.count > seen, wall_timeout=20.0)


def test_gate_holds_ground_truth_until_every_gate_topic_is_matched(tmp_path):
    with loop() as harness:
        recorder = harness.add(BagRecorder, output=tmp_path / 'bag',
                               gate=['depth', 'stern_plane_cmd'])
        checks = GateChecks(recorder)
        probe = harness.add(LoopMonitor)         # a node to look at the graph from
        # The probe sees the recorder's subscriptions (it has none on depth itself).
        checks.wait_after(harness, lambda: probe.count_subscribers('/depth') == 1)
        assert not recorder.gate_open
        assert probe.count_subscribers('/ground_truth') == 1     # the probe's own only
        depth = probe.create_publisher(PointStamped, 'depth', SUITE_QOS)
        # The recorder's depth subscription (the one the gate asks) has matched it.
        checks.wait_after(
            harness, lambda: recorder._topic_subscriptions['/depth'].get_publisher_count() == 1)
        assert not recorder.gate_open                             # stern_plane_cmd missing
        command = probe.create_publisher(JointState, 'stern_plane_cmd', SUITE_QOS)
        harness.spin_until(lambda: recorder.gate_open, wall_timeout=20.0)
        harness.spin_until(lambda: probe.count_subscribers('/ground_truth') == 2,
                           wall_timeout=20.0)
        probe.destroy_publisher(depth)
        probe.destroy_publisher(command)
        recorder.close()


def test_gated_lockstep_bag_starts_at_t0_on_every_topic(tmp_path, written_stamps):
    from auv_bag.analyze import load_bag

    bag = tmp_path / 'gated'
    with loop() as harness:
        recorder = harness.add(BagRecorder, output=bag, gate=[
            'depth', 'imu', 'stern_plane', '/clock', 'stern_plane_cmd', 'state_estimate'])
        written = written_stamps(recorder)
        lockstep_sim(harness, 1.0, **THESIS_SIM, lockstep_min_subscribers=1,
                     lockstep_start_delay=0.1)
        observer_node(harness, observer='luenberger')
        controller_node(harness, **THESIS_CONTROLLER, controller='lqr')
        # Until every loop topic has its sample at end_time (1 s) in the bag.
        harness.spin_until(lambda: written.complete(1.0))
        recorder.close()
    data = load_bag(bag)
    for name, signal in (('truth', data.truth), ('estimate', data.estimate),
                         ('command', data.command), ('fin', data.fin)):
        # one per 10 ms sample from t = 0 (repeats of a stamp folded), with no gap
        assert signal.t[0] == 0.0, name
        assert np.allclose(np.diff(signal.t), 0.01), name
        assert len(signal) >= 100, name


@pytest.mark.parametrize('gate, reason', [
    (['ground_truth'], 'the topic the gate holds'),
    (['nonsense'], "unknown topic 'nonsense'"),
])
def test_gate_refusals(tmp_path, gate, reason):
    with loop() as harness:
        with pytest.raises(BagError, match=reason):
            harness.add(BagRecorder, output=tmp_path / 'bag', gate=gate)
    assert not (tmp_path / 'bag').exists()


def test_gate_needs_its_topics_recorded(tmp_path):
    with loop() as harness:
        with pytest.raises(BagError, match='among the recorded topics'):
            harness.add(BagRecorder, output=tmp_path / 'bag', topics=['depth'],
                        gate=['depth'])
    assert not (tmp_path / 'bag').exists()


def test_suite_subscriptions_still_warn_of_incompatible_qos(capfd):
    """The suite drops rclpy's default QoS-event handlers for speed but keeps this warning."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    with loop() as harness:
        monitor = harness.add(LoopMonitor)
        talker = harness.add(lambda **kw: __import__('rclpy').node.Node('best_effort', **kw))
        talker.create_publisher(JointState, 'stern_plane_cmd', QoSProfile(
            depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))

        errors: list[str] = []

        def warned() -> bool:
            errors.append(capfd.readouterr().err)
            return 'offers QoS incompatible' in ''.join(errors)
        harness.spin_until(warned, wall_timeout=10.0)
        assert monitor.count_publishers('/stern_plane_cmd') == 1
