"""The observer node's parameters: validation through the parameter service, run-time
switching, and re-initialisation of the new observer from the latest measurement, `observer:
none` refused at run time while a node subscribes to state_estimate; its input callbacks
(duplicates republished, rejected inputs counted and logged, one line per kind), its input
QoS, its /diagnostics, `fin_input` (read-only, which topic it subscribes) and the
covariance it publishes in state_estimate."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import Imu

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_sim_node.parameters import THESIS_SIM
from auv_ros.messages import (REALTIME_INPUT_DEPTH, UNESTIMATED_VARIANCE, ns_to_stamp,
                              odometry_covariance, pitch_to_quaternion, stamp_to_ns,
                              stern_plane_message)
from auv_ros.ros_params import ConfigurationError
from auv_tools.monitor import LoopMonitor
from auv_tools.inprocess import controller_node, lockstep_sim, loop, observer_node

# luenberger from depth alone (the thesis's): these tests feed it depth samples only.
DEPTH_ONLY = {'luenberger.use_imu': False}

pytestmark = pytest.mark.ros


def test_observer_parameters_are_validated_and_switching_reinitialises():
    with loop() as harness:
        monitor = harness.add(LoopMonitor)
        lockstep_sim(harness, 6.0, **THESIS_SIM)
        observer = observer_node(harness, observer='luenberger', initialize_from_measurement=False,
                                 **{'luenberger.poles': [-0.5, -0.6, -0.7, -0.8]})
        controller_node(harness, **THESIS_CONTROLLER)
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
        result = set_many(observer='particle_filter')      # unknown (kalman exists now)
        assert not result.successful and 'luenberger' in result.reason and 'none' in result.reason
        # The thesis's full-order HGO coefficients (4.97) are not Hurwitz: refused with roots.
        result = set_many(hgo_full__coefficients=[1, 2, 3, 4])
        assert not result.successful and '0.5085' in result.reason, result.reason
        # Between 0 (the designed eps) and 1e-4 s: refused with what is valid.
        result = set_many(observer='hgo_full', hgo_full__eps=5e-5)
        assert not result.successful and 'hgo_full.eps' in result.reason, result.reason
        assert '0.0001' in result.reason and 'designed' in result.reason, result.reason
        # An atomic set naming a parameter twice, invalid then valid (found by the DDS fuzz:
        # only the last value was checked, yet rclpy sets both in turn): refused whole.
        future = client.set_parameters_atomically(
            [Parameter('hgo_full.saturation', value=[1000.0, 1.0, -0.999999, 2.0]),
             Parameter('hgo_full.saturation', value=[1000.0, 1.0, 2.0, 2.0])])
        harness.spin_until(future.done)
        result = future.result().result
        assert not result.successful and 'hgo_full.saturation' in result.reason, result.reason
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
    # off (measured: 0.80 m at the switch). The rebuilt one started from the newest depth
    # measurement and the old estimate of the unmeasured states (bumpless: luenberger
    # measures only depth), so one sample later its depth error is 4.7e-3 m (measured; 2.6e-5
    # m when a switch zeroed pitch, heave and pitch rate, near their true values 0.2 s after
    # the start, but not during a manoeuvre: tests/test_core_runner.py).
    assert error[before][-1] > 0.2
    assert error[after][0] < 1e-2


def test_callbacks_republish_duplicates_and_log_rejected_inputs(capfd):
    """The node's callbacks hand each message to EstimatorRunner.on_depth/on_imu/on_fin (and
    on_command with fin_input command): a repeated depth stamp publishes the latest estimate
    again, rejected inputs are counted and logged, one warning per kind (rclpy's throttle is
    per call site: a second kind within the 2 s would be hidden), on /diagnostics too."""
    with loop() as harness:
        node = observer_node(harness, observer='hgo_full')    # sim time, no /clock: t = 0
        sent, diagnostics = [], []
        node.estimate_pub = SimpleNamespace(publish=sent.append)
        node.diagnostics_pub = SimpleNamespace(publish=diagnostics.append)
        depth = PointStamped()
        depth.point.z = 1.0
        node._on_depth(depth)
        node._on_depth(depth)                       # the sim republishing sample 0
        assert [stamp_to_ns(m.header.stamp) for m in sent] == [0, 0] and sent[0] == sent[1]
        assert sent[0].pose.pose.position.z == 1.0
        depth.header.stamp = ns_to_stamp(10_000_000)
        for z in (math.nan, 1e300, math.nan):
            depth.point.z = z
            node._on_depth(depth)
        depth.point.z = 1.0
        depth.header.stamp = ns_to_stamp(3600 * 10 ** 9)     # an hour ahead of the clock
        node._on_depth(depth)
        node._on_fin(stern_plane_message(0.1, 0, joint='rudder'))
        node._on_fin(stern_plane_message(1e308, 0))
        node._on_fin(stern_plane_message(math.nan, 0))
        imu = Imu()
        imu.header.stamp = ns_to_stamp(10_000_000)
        imu.orientation.w = 1.0
        imu.angular_velocity.y = math.inf
        node._on_imu(imu)
        imu.angular_velocity.y = 0.0
        imu.orientation.x = 0.2                     # not a pure pitch (nor a unit quaternion)
        node._on_imu(imu)
        imu.orientation = pitch_to_quaternion(0.1)
        node._on_imu(imu)                           # valid: stored (hgo_full needs a depth)
        assert len(sent) == 2
        rejected = {'depth_not_finite': 2, 'depth_implausible': 1, 'stamp_in_future': 1,
                    'fin_wrong_joint_name': 1, 'fin_implausible': 1, 'fin_not_finite': 1,
                    'imu_not_finite': 1, 'imu_orientation_invalid': 1}
        assert dict(node.rejected) == rejected
        node._publish_diagnostics()
    (status,), = [d.status for d in diagnostics]
    values = {kv.key: kv.value for kv in status.values}
    assert values['rejected_inputs'] == str(sum(rejected.values()))          # the total
    assert {k: values[f'rejected_inputs.{k}'] for k in rejected} == {
        k: str(n) for k, n in rejected.items()}
    assert values['callback_errors'] == '0' and values['estimate_events'] == '0'
    err = capfd.readouterr().err
    assert "rejected depth input (depth_not_finite): nan stamped 0.01 s; rejected so far: " \
        "{'depth_not_finite': 1}" in err
    for key in rejected:                            # each kind once (2 s throttle per kind)
        assert err.count(f'({key})') == 1, (key, err)
    assert 'stamped 3600 s' in err and 'Traceback' not in err
    assert "rejected stern_plane input (fin_wrong_joint_name): (['rudder'], [0.1])" in err
    assert values['fin_input'] == 'applied'


def test_fin_input_command_checks_the_command_as_before(capfd):
    with loop() as harness:
        node = observer_node(harness, observer='luenberger', fin_input='command',
                             **DEPTH_ONLY)              # estimates from depth samples alone
        sent = []
        node.estimate_pub = SimpleNamespace(
            publish=lambda msg: sent.append(stamp_to_ns(msg.header.stamp)))
        depth = PointStamped()
        depth.point.z = 1.0
        node._on_depth(depth)
        depth.header.stamp = ns_to_stamp(10_000_000)
        node._on_depth(depth)                        # waits for the command answering t = 0
        node._on_command(stern_plane_message(0.1, 0, joint='rudder'))
        node._on_command(stern_plane_message(1e308, 0))
        assert len(sent) == 1
        node._on_command(stern_plane_message(0.1, 0))
        assert sent == [0, 10_000_000]
        assert dict(node.rejected) == {'command_wrong_joint_name': 1, 'command_implausible': 1}
    err = capfd.readouterr().err
    assert 'rejected stern_plane_cmd input (command_implausible)' in err
    assert 'fin input command' in err


def test_fin_input_is_read_only_and_validated():
    with loop() as harness:
        with pytest.raises(ConfigurationError, match="fin_input 'measured': valid are "
                           "applied, command"):
            observer_node(harness, fin_input='measured')
        node = observer_node(harness)
        result, = node.set_parameters([Parameter('fin_input', value='command')])
        assert not result.successful and 'read-only' in result.reason, result.reason
        assert node.runner.fin_input == 'applied'


def test_the_observer_covariance_is_published_in_state_estimate():
    """An observer with `covariance()` (4 x 4 on [z, theta, w, q]): its [z, theta] block in
    pose (z, rotation y), its [w, q] block in twist (linear z, angular y), the unestimated
    diagonal at UNESTIMATED_VARIANCE; without one, the covariances are all 0 ('unknown')."""
    p = np.array([[1.0, 0.1, 0.2, 0.3], [0.1, 2.0, 0.4, 0.5],
                  [0.2, 0.4, 3.0, 0.6], [0.3, 0.5, 0.6, 4.0]]) * 1e-4
    with loop() as harness:
        node = observer_node(harness, observer='luenberger',    # estimates from these samples
                             **DEPTH_ONLY)
        sent = []
        node.estimate_pub = SimpleNamespace(publish=sent.append)
        depth = PointStamped()
        depth.point.z = 1.0
        node.runner.observer.covariance = lambda: None     # an observer without one
        node._on_depth(depth)
        assert not np.any(sent[-1].pose.covariance) and not np.any(sent[-1].twist.covariance)
        node.runner.observer.covariance = lambda: p
        depth.header.stamp = ns_to_stamp(10_000_000)
        node._on_depth(depth)
        node._on_fin(stern_plane_message(0.0, 10_000_000))
        msg = sent[-1]
        assert stamp_to_ns(msg.header.stamp) == 10_000_000
        carried = p.copy()
        carried[:2, 2:] = carried[2:, :2] = 0.0       # no pose-twist cross terms in Odometry
        np.testing.assert_array_equal(odometry_covariance(msg), carried)
        pose = np.asarray(msg.pose.covariance).reshape(6, 6)
        twist = np.asarray(msg.twist.covariance).reshape(6, 6)
        assert pose[2, 4] == pose[4, 2] == p[0, 1] and twist[2, 4] == twist[4, 2] == p[2, 3]
        for field in (pose, twist):
            assert [field[i, i] for i in (0, 1, 3, 5)] == [UNESTIMATED_VARIANCE] * 4


@pytest.mark.parametrize('fin_input', ['applied', 'command'])
@pytest.mark.parametrize('lockstep', [True, False])
def test_inputs_are_best_effort_keep_last_n_in_real_time(lockstep: bool, fin_input: str):
    """Real time: depth, imu and the fin angle (stern_plane, or stern_plane_cmd with fin_input
    command) are keep-last REALTIME_INPUT_DEPTH, samples stale on arrival dropped, so after a
    stall the observer estimates the present instead of replaying a backlog; lockstep keeps
    every sample (the suite's reliable keep-last 1000)."""
    with loop() as harness:
        node = observer_node(harness, use_sim_time=lockstep, fin_input=fin_input)
        qos = {s.topic_name: (s.qos_profile.reliability, s.qos_profile.depth)
               for s in node.subscriptions}
        timers = [t for t in node.timers if t.callback == node._publish_diagnostics]
        assert [t.clock.clock_type for t in timers] == [ClockType.STEADY_TIME]
    expected = (ReliabilityPolicy.RELIABLE, 1000) if lockstep else \
        (ReliabilityPolicy.BEST_EFFORT, REALTIME_INPUT_DEPTH)
    fin, other = ('/stern_plane', '/stern_plane_cmd') if fin_input == 'applied' else \
        ('/stern_plane_cmd', '/stern_plane')
    for topic in ('/depth', '/imu', fin):
        assert qos[topic] == expected
    assert other not in qos


def test_observer_none_is_refused_while_a_node_subscribes_to_the_estimate():
    """At run time `none` would silently stop the controller's input: refused with the reason
    while auv_controller subscribes to state_estimate, accepted once nobody does. At start-up
    it stays allowed (a loop whose controller runs on ground_truth)."""
    with loop() as harness:
        observer = observer_node(harness, observer='luenberger')
        controller = controller_node(harness, **THESIS_CONTROLLER)
        probe = harness.add(Node, node_name='observer_probe')
        client = AsyncParameterClient(probe, 'auv_observer')
        assert client.wait_for_services(timeout_sec=10.0)

        def set_observer(name: str):
            future = client.set_parameters([Parameter('observer', value=name)])
            harness.spin_until(future.done)
            return future.result().results[0]

        harness.spin_until(lambda: observer.count_subscribers('state_estimate') == 1)
        result = set_observer('none')
        assert not result.successful
        assert result.reason == ('observer none would stop state_estimate while auv_controller '
                                 'subscribes to it; remap the controller to ground_truth first')
        assert observer.observer_name == 'luenberger'
        assert set_observer('hgo_full').successful          # any other observer: as before
        harness.remove(controller)
        harness.spin_until(lambda: observer.count_subscribers('state_estimate') == 0)
        assert set_observer('none').successful
        assert observer.observer_name == 'none'
    with loop() as harness:
        controller_node(harness, **THESIS_CONTROLLER)
        assert observer_node(harness, observer='none').observer_name == 'none'
