"""The observer node's parameters: validation through the parameter service, run-time
switching, and re-initialisation of the new observer from the latest measurement; its input
callbacks (duplicates republished, rejected inputs counted and logged)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import Imu

from auv_ros.messages import ns_to_stamp, stamp_to_ns, stern_plane_message
from auv_tools.monitor import LoopMonitor
from auv_tools.inprocess import controller_node, lockstep_sim, loop, observer_node

pytestmark = pytest.mark.ros


def test_observer_parameters_are_validated_and_switching_reinitialises():
    with loop() as harness:
        monitor = harness.add(LoopMonitor)
        lockstep_sim(harness, 6.0)
        observer = observer_node(harness, initialize_from_measurement=False,
                                 **{'luenberger.poles': [-0.5, -0.6, -0.7, -0.8]})
        controller_node(harness)
        client = AsyncParameterClient(monitor, 'auv_observer')
        assert client.wait_for_services(timeout_sec=10.0)

        def set_many(**values):
            future = client.set_parameters_atomically(
                [Parameter(k.replace('__', '.'), value=v) for k, v in values.items()])
            harness.spin_until(future.done)
            return future.result().result

        gain = observer.runner.observer.gain.copy()
        result = set_many(luenberger__poles=[0.5, -2.5, -3.5, -4.5])
        assert not result.successful and 'left half plane' in result.reason
        result = set_many(observer='kalman')
        assert not result.successful and 'luenberger' in result.reason and 'none' in result.reason
        # The thesis's full-order HGO coefficients (4.97) are not Hurwitz: refused with roots.
        result = set_many(hgo_full__coefficients=[1, 2, 3, 4])
        assert not result.successful and '0.5085' in result.reason, result.reason
        result = set_many(observer='hgo_full', hgo_full__eps=0.0)
        assert not result.successful and 'hgo_full.eps' in result.reason, result.reason
        np.testing.assert_array_equal(observer.runner.observer.gain, gain)
        assert observer.observer_name == 'luenberger'

        harness.spin_until(lambda: monitor.latest_truth_time() >= 0.2)
        assert set_many(luenberger__poles=[-3, -4, -5, -6]).successful   # integers accepted
        last_old = observer.runner.last_stamp_ns       # newest sample of the old observer
        assert not np.allclose(observer.runner.observer.gain, gain)
        harness.spin_until(lambda: monitor.latest_truth_time() >= 6.0)
    stamps, estimates = monitor.estimate.arrays()
    truth = np.array([monitor.truth.values[s] for s in stamps])
    error = np.abs(estimates[:, 0] - truth[:, 0])
    before, after = stamps <= last_old, stamps > last_old
    # Started at x_hat = 0 with a 1 m depth error and slow poles, the old observer was still far
    # off (measured: 0.80 m at the switch, 2.6e-5 m one sample after); the
    # rebuilt one restarted from the newest depth measurement.
    assert error[before][-1] > 0.2
    assert error[after][0] < 1e-3


def test_callbacks_republish_duplicates_and_log_rejected_inputs(capfd):
    """The node's callbacks hand each message to EstimatorRunner.on_depth/on_imu/on_command:
    a repeated depth stamp publishes the latest estimate again, rejected inputs are counted
    and logged."""
    with loop() as harness:
        node = observer_node(harness, observer='hgo_full')
        sent = []
        node.estimate_pub = SimpleNamespace(publish=sent.append)
        depth = PointStamped()
        depth.point.z = 1.0
        node._on_depth(depth)
        node._on_depth(depth)                       # the sim republishing sample 0
        assert [stamp_to_ns(m.header.stamp) for m in sent] == [0, 0] and sent[0] == sent[1]
        assert sent[0].pose.pose.position.z == 1.0
        depth.header.stamp = ns_to_stamp(10_000_000)
        depth.point.z = math.nan
        node._on_depth(depth)
        node._on_command(stern_plane_message(0.1, 0, joint='rudder'))
        imu = Imu()
        imu.header.stamp = ns_to_stamp(10_000_000)
        imu.orientation.w = 1.0
        imu.angular_velocity.y = math.inf
        node._on_imu(imu)
        assert len(sent) == 2
        assert dict(node.rejected) == {'depth_not_finite': 1, 'command_wrong_joint_name': 1,
                                       'imu_not_finite': 1}
    assert "rejected depth input nan; rejected so far: {'depth_not_finite': 1}" in \
        capfd.readouterr().err
