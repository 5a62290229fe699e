"""The pitch as a quaternion (REP 103 / draft REP-156 body frame base_link_fsd: a pure rotation
about body y, nose-up positive): what the sim writes into imu and ground_truth and every
subscriber reads back.

Both functions take floats (the nodes) or arrays with one entry per run of a batch
(auv_tools.batch_loop), elementwise with the same bits: numpy's float64 sin and cos are math's
on this suite's machines (tests/test_batch_loop.py), its arctan2 is not (last bit), so the
array atan2 is math's elementwise. carried_covariance says which entries of the state's
covariance an Odometry carries.

Layer 1: imports nothing of the suite."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def pitch_quaternion(pitch: Any) -> tuple[Any, Any, Any, Any]:
    """(x, y, z, w) of the rotation by `pitch` (rad) about body y."""
    if isinstance(pitch, np.ndarray):
        return 0.0, np.sin(0.5 * pitch), 0.0, np.cos(0.5 * pitch)
    return 0.0, math.sin(0.5 * pitch), 0.0, math.cos(0.5 * pitch)


def _atan2_elementwise(y: Any, x: Any) -> np.ndarray:
    """math.atan2 elementwise (numpy's arctan2 differs from it in the last bit)."""
    y, x = np.broadcast_arrays(np.asarray(y, dtype=float), np.asarray(x, dtype=float))
    return np.fromiter(map(math.atan2, y.ravel().tolist(), x.ravel().tolist()), float,
                       y.size).reshape(y.shape)


def quaternion_pitch(x: Any, y: Any, z: Any, w: Any) -> Any:
    """The pitch (the y rotation) of a quaternion; exact over (-pi, pi] for a pure pitch."""
    sine, cosine = 2.0 * (w * y - x * z), 1.0 - 2.0 * (x * x + y * y)
    if isinstance(sine, np.ndarray) or isinstance(cosine, np.ndarray):
        return _atan2_elementwise(sine, cosine)
    return math.atan2(sine, cosine)


# The estimated states [z, theta, w, q] an Odometry carries in its pose covariance (z, pitch)
# and in its twist covariance (heave, pitch rate) (auv_ros.messages.COVARIANCE_BLOCKS); the
# cross terms between the two blocks have no place in the message.
POSE_STATES = (0, 1)
TWIST_STATES = (2, 3)


def carried_covariance(covariance: np.ndarray | None) -> np.ndarray:
    """The 4 x 4 covariance on [z, theta, w, q] as an Odometry carries it and a subscriber
    reads it back (auv_ros.messages.odometry_covariance): the pose-twist cross terms 0; None
    (an observer without a covariance) is the message's zeros."""
    if covariance is None:
        return np.zeros((4, 4))
    carried = np.array(covariance, dtype=float)
    carried[np.ix_(POSE_STATES, TWIST_STATES)] = 0.0
    carried[np.ix_(TWIST_STATES, POSE_STATES)] = 0.0
    return carried
