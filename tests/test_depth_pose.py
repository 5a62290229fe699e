"""`depth_pose`: the sim's depth measurement with its variance as a
geometry_msgs/PoseWithCovarianceStamped (what robot_localization fuses), beside `depth`: the
same sample, the same stamp, the variance the sim's depth noise std squared (0 without noise),
the unmeasured components at UNESTIMATED_VARIANCE."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped

from auv_ros.messages import (DEPTH_VARIANCE_INDEX, UNESTIMATED_VARIANCE, WORLD_FRAME,
                              stamp_to_ns)
from auv_sim_node.parameters import NO_SENSOR_NOISE, SENSOR_NOISE

pytestmark = pytest.mark.ros

SAMPLES = 5


def published(sim) -> list[dict[str, tuple]]:
    """SAMPLES samples of `sim` as it sends them: per sample {topic: (stamp, frame, depth,
    covariance or None, truth depth)} (messages are refilled: read at send time)."""
    sent: list[dict[str, tuple]] = []

    def capture(messages) -> None:
        sample = {}
        for publisher, msg in messages:
            topic = publisher.topic_name.rsplit('/', 1)[-1]
            if topic == 'depth':
                sample['depth'] = (stamp_to_ns(msg.header.stamp), msg.header.frame_id,
                                   msg.point.z, None)
            elif topic == 'depth_pose':
                sample['depth_pose'] = (stamp_to_ns(msg.header.stamp), msg.header.frame_id,
                                        msg.pose.pose.position.z,
                                        np.array(msg.pose.covariance).reshape(6, 6),
                                        tuple(getattr(msg.pose.pose.orientation, a)
                                              for a in 'xyzw'))
        sample['truth'] = float(sim.plant.state[0])
        sent.append(sample)
    sim._send = capture
    sim.diagnostics_pub = SimpleNamespace(publish=lambda msg: None)
    for k in range(SAMPLES):
        sim._publish_sample(k * sim.period_ns)
    return sent


@pytest.fixture(scope='module')
def samples():
    """{'noisy': ..., 'quiet': ...}: the samples of a sim with its default sensor noise and of
    one without (NO_SENSOR_NOISE), with the (topic, type) of each depth_pose publisher."""
    from auv_sim_node.node import SimNode
    from auv_tools.inprocess import loop, overrides

    result = {}
    with loop() as harness:
        for name, params in (('noisy', {}), ('quiet', NO_SENSOR_NOISE)):
            sim = harness.add(SimNode, namespace=f'/{name}',
                              parameter_overrides=overrides({'lockstep': True, **params}))
            publisher = (sim.depth_pose_pub.topic_name, sim.depth_pose_pub.msg_type)
            result[name] = (published(sim), publisher, sim.plant.config)
    return result


def test_the_sim_publishes_depth_pose_beside_depth(samples):
    for name, (_, publisher, _) in samples.items():
        assert publisher == (f'/{name}/depth_pose', PoseWithCovarianceStamped)


def test_depth_pose_is_the_depth_sample_with_its_variance(samples):
    for name, (sent, _, config) in samples.items():
        variance = config.depth_noise_std ** 2
        expected = {'noisy': SENSOR_NOISE['depth_noise_std'] ** 2, 'quiet': 0.0}[name]
        assert variance == expected, name
        for sample in sent:
            stamp, frame, depth, _ = sample['depth']
            pose_stamp, pose_frame, pose_depth, covariance, orientation = sample['depth_pose']
            assert (pose_stamp, pose_frame, pose_depth) == (stamp, frame, depth) \
                and frame == WORLD_FRAME
            assert covariance.ravel()[DEPTH_VARIANCE_INDEX] == covariance[2, 2] == variance
            assert np.all(np.delete(np.diag(covariance), 2) == UNESTIMATED_VARIANCE)
            assert np.count_nonzero(covariance - np.diag(np.diag(covariance))) == 0
            assert orientation == (0.0, 0.0, 0.0, 1.0)
        assert [s['depth'][0] for s in sent] == [k * sent[1]['depth'][0] for k in range(SAMPLES)]
    # With noise the depth is the noisy sample, not the true depth; without, the true depth.
    noisy = samples['noisy'][0]
    assert all(s['depth'][2] != s['truth'] for s in noisy)
    assert all(s['depth'][2] == s['truth'] for s in samples['quiet'][0])
