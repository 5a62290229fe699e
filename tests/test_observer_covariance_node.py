"""state_estimate carries the observer's error covariance through the nodes (luenberger's
steady state, observers/base.py steady_error_covariance; auv_ros.messages
fill_odometry_covariance), and a zero covariance (0 sensor noise) is not sent as 'unknown'."""

from __future__ import annotations

import numpy as np
import pytest
from nav_msgs.msg import Odometry

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_model.model import DivingPlaneModel
from auv_model.profiles import load_profile
from auv_observer_node.observers import make_observer
from auv_ros.messages import (SUITE_QOS, UNESTIMATED_VARIANCE, fill_odometry_covariance,
                              odometry_covariance, stamp_to_ns, state_to_odometry)
from auv_sim_node.parameters import THESIS_SIM
from auv_tools.inprocess import run_full_loop
from auv_tools.monitor import LoopMonitor

pytestmark = pytest.mark.ros

PROFILE = {'vehicle_profile': 'remus_thesis'}
MODEL = DivingPlaneModel.from_profile(load_profile('remus_thesis'))
UNESTIMATED = (0, 1, 3, 5)          # x, y, roll, yaw (pose); vx, vy, roll and yaw rate (twist)


class CovarianceMonitor(LoopMonitor):
    """LoopMonitor that also keeps each state_estimate's pose and twist covariance."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.covariances: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.create_subscription(Odometry, 'state_estimate', self._keep, SUITE_QOS)

    def _keep(self, msg: Odometry) -> None:
        self.covariances.setdefault(stamp_to_ns(msg.header.stamp), (
            np.array(msg.pose.covariance).reshape(6, 6),
            np.array(msg.twist.covariance).reshape(6, 6)))


def carried(p: np.ndarray) -> np.ndarray:
    """What Odometry carries of P: no pose-twist cross terms."""
    p = p.copy()
    p[:2, 2:] = p[2:, :2] = 0.0
    return p


def test_state_estimate_carries_the_luenberger_covariance() -> None:
    """Lockstep through the nodes (1 s, the thesis's ideal fin, lqr): every estimate carries
    the covariance luenberger computes for depth_noise_std 0.03 m, non-zero, with the
    unestimated diagonal at UNESTIMATED_VARIANCE."""
    given = {'depth_noise_std': 0.03}
    monitor = run_full_loop(1.0, sim={**THESIS_SIM, **PROFILE},
                            observer={'observer': 'luenberger', **PROFILE,
                                      **{f'luenberger.{k}': v for k, v in given.items()}},
                            controller={'controller': 'lqr', **THESIS_CONTROLLER, **PROFILE},
                            monitor_type=CovarianceMonitor)
    expected = make_observer('luenberger', MODEL, 0.01, given).covariance()
    assert np.all(np.diag(expected) > 0.0)
    stamps = sorted(monitor.estimate.values)
    assert len(stamps) == 101 and sorted(monitor.covariances) == stamps
    for stamp in stamps:
        pose, twist = monitor.covariances[stamp]
        message = Odometry()
        message.pose.covariance, message.twist.covariance = pose.ravel(), twist.ravel()
        np.testing.assert_array_equal(odometry_covariance(message), carried(expected))
        for field in (pose, twist):
            assert [field[i, i] for i in UNESTIMATED] == [UNESTIMATED_VARIANCE] * 4


def test_zero_noise_is_a_zero_covariance_not_unknown() -> None:
    """0 assumed noise: the estimated entries are 0 ('known exactly'), the unestimated ones
    UNESTIMATED_VARIANCE, so the message is not all zeros (nav_msgs' 'unknown')."""
    for name, noise in (('luenberger', ['depth', 'pitch', 'pitch_rate']), ('hgo_full', ['depth']),
                        ('hgo_reduced', ['depth', 'pitch', 'pitch_rate'])):
        observer = make_observer(name, MODEL, 0.01, {f'{c}_noise_std': 0.0 for c in noise})
        msg = fill_odometry_covariance(state_to_odometry([0.0] * 4, 0), observer.covariance())
        assert np.any(msg.pose.covariance) and np.any(msg.twist.covariance)
        np.testing.assert_array_equal(odometry_covariance(msg), np.zeros((4, 4)))
