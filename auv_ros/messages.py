"""Conversions between the model's quantities and common_interfaces messages, in the marine
frames of draft REP-156: world `odom_ned` (z down), body `base_link_fsd` (forward, starboard,
down); depth is +z, pitch is a rotation about body y, positive nose up."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped, Quaternion
from nav_msgs.msg import Odometry
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from auv_model.frames import POSE_STATES, TWIST_STATES, pitch_quaternion, quaternion_pitch
from auv_model.plausibility import STAMP_MAX_AGE

WORLD_FRAME = 'odom_ned'
BODY_FRAME = 'base_link_fsd'
# Every suite topic: reliable, keep-last 1000 (lockstep needs every sample; a reliable writer
# drops its oldest unacknowledged sample when its history is full, so a subscriber whose DDS
# thread is starved for up to 1000 samples - 10 s at 100 Hz, 1 s at 1 kHz - still receives
# every one; with 100, a 150 ms stall of a loaded 2-core machine lost messages at 1 kHz).
SUITE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE)
# The real-time control path's subscriptions (the observer's depth, imu and stern_plane or
# stern_plane_cmd, the controller's state_estimate, the sim's stern_plane_cmd): best effort,
# keep-last REALTIME_INPUT_DEPTH, matched by the suite's reliable publishers, whose deep queues
# still serve lockstep and the recorder. Best effort: a reader that falls behind is never sent
# the samples again, so after a stall there is no resent backlog. Keep-last 1 was too shallow
# against a second participant on the domain: every message it publishes on an input topic,
# refused or not, takes the queue's one place, and a valid sample that arrived before the node
# took it is displaced (the observer estimated 58-65 % of the sim's samples during the DDS
# fuzz, 100 % before: docs/bad_input.md, section 8). What is still queued after a stall is at
# most REALTIME_INPUT_DEPTH samples, and the nodes drop, counted ('stale_on_arrival'), the
# samples older than REALTIME_MAX_INPUT_AGE (the controller: its staleness window) instead of
# acting on them; an older sample than the newest accepted is dropped as a reordering.
REALTIME_INPUT_DEPTH = 10
REALTIME_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=REALTIME_INPUT_DEPTH,
                                reliability=ReliabilityPolicy.BEST_EFFORT)
# The age (s, against the receiving node's clock) beyond which the observer drops a real-time
# measurement on arrival: the controller's default staleness window (stale_periods 15 at
# control_rate 100 Hz, tests/test_input_qos.py), since an estimate stamped with an older
# measurement is stale to the controller on arrival.
REALTIME_MAX_INPUT_AGE = 0.15


def stale_on_arrival(stamp_ns: int, now_ns: int, max_age_ns: int) -> bool:
    """A real-time sample stamped more than `max_age_ns` before `now_ns`, the receiver's clock:
    a backlog sample, to drop. Not one older than STAMP_MAX_AGE: the input checks refuse
    those as 'stamp_too_old' (a foreign or stale stamp), which keeps its own counter."""
    age_ns = now_ns - stamp_ns
    return max_age_ns < age_ns <= STAMP_MAX_AGE * 1e9


def input_qos(lockstep: bool) -> QoSProfile:
    """QoS of a control-path subscription: every sample in lockstep, the newest in real time."""
    return SUITE_QOS if lockstep else REALTIME_INPUT_QOS


# QoS events. rclpy's defaults give every publisher and subscription two event handlers
# (incompatible QoS, incompatible type), which every executor wait adds to its wait set again;
# on the suite's topics that cost a fifth of a lockstep run's CPU (benchmarks/README.md).
# Publishers keep none; a subscription keeps the one a user needs, the incompatible-QoS warning
# (a best-effort driver publishing to a reliable input would otherwise be ignored silently).
OUTPUT_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)


def input_events(node, topic: str, qos: QoSProfile = SUITE_QOS) -> SubscriptionEventCallbacks:
    """Event callbacks of a suite subscription: only the incompatible-QoS warning."""
    requested = f'{qos.reliability.name.lower()}, {qos.durability.name.lower()}'

    def incompatible(event) -> None:
        node.get_logger().warn(
            f'a publisher on {topic} offers QoS incompatible with this subscription '
            f'({requested}); its messages are not received (last incompatible policy: '
            f'{event.last_policy_kind.name})', throttle_duration_sec=5.0)
    return SubscriptionEventCallbacks(incompatible_qos=incompatible,
                                      use_default_callbacks=False)


# The type ids of rcl_interfaces/ParameterValue that rclpy decodes (rclpy.parameter.Parameter.Type,
# NOT_SET to STRING_ARRAY). rclpy's parameter service decodes a set-parameters request before a
# node sees it, and raises ValueError ('10 is not a valid Parameter.Type') on any other id: the
# one ValueError each node counted in `callback_errors` during the DDS fuzz (its type_id case).
PARAMETER_TYPE_IDS = frozenset(int(t.value) for t in Parameter.Type)
_SHOWN_NAME = 80                      # characters of a refused parameter's name in a reason


def parameter_type_refusal(parameters: Sequence) -> str | None:
    """Why a set-parameters request (its rcl_interfaces/Parameter messages) cannot be decoded:
    the first parameter whose value has a type id rclpy does not know (PARAMETER_TYPE_IDS), or
    None. For the service wrapper to refuse such a request before rclpy raises on it."""
    for parameter in parameters:
        type_id = int(parameter.value.type)
        if type_id not in PARAMETER_TYPE_IDS:
            name = parameter.name if len(parameter.name) <= _SHOWN_NAME else \
                f'{parameter.name[:_SHOWN_NAME]}... ({len(parameter.name)} characters)'
            return (f'parameter {name!r} has type id {type_id}, which is no '
                    f'rcl_interfaces/ParameterType (valid: {min(PARAMETER_TYPE_IDS)} to '
                    f'{max(PARAMETER_TYPE_IDS)})')
    return None


def stamp_to_ns(stamp: TimeMsg) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def fill_stamp(stamp: TimeMsg, nanoseconds: int) -> TimeMsg:
    """Set `stamp` in place to `nanoseconds` since the epoch; returns it."""
    stamp.sec = nanoseconds // 1_000_000_000
    stamp.nanosec = nanoseconds % 1_000_000_000
    return stamp


def ns_to_stamp(nanoseconds: int) -> TimeMsg:
    return fill_stamp(TimeMsg(), nanoseconds)


def fill_pitch_quaternion(q: Quaternion, pitch: float) -> Quaternion:
    """Set `q` in place to the rotation by `pitch` about body y; returns it."""
    q.x, q.y, q.z, q.w = pitch_quaternion(pitch)
    return q


def pitch_to_quaternion(pitch: float) -> Quaternion:
    """Rotation by `pitch` about body y."""
    return fill_pitch_quaternion(Quaternion(), pitch)


def quaternion_to_pitch(q: Quaternion) -> float:
    """Pitch of a quaternion (the y rotation; exact over (-pi, pi] for a pure pitch)."""
    return quaternion_pitch(q.x, q.y, q.z, q.w)


# Reusing one message per publisher. A node keeps one instance of each message it publishes
# (the *_message() templates below: frames, names and constant fields set once) and sets only
# what changes before each publish with the fill_*() functions. That is safe because rclpy
# serialises during publish(): rclpy/publisher.py Publisher.publish (rclpy 7.1.x, line 70)
# calls _rclpy Publisher::publish (src/rclpy/publisher.cpp), which converts the Python message
# into a C message (rclpy_convert_from_py), rcl_publish()es it and destroys the copy before
# returning, so nothing refers to the Python instance afterwards. The suite spins its nodes on
# single-threaded executors, so no other callback refills a message while it is published.
# The builders (state_to_odometry, stern_plane_message, ...) are template + fill: one
# implementation.

def odometry_message() -> Odometry:
    """An Odometry in the suite's frames (world WORLD_FRAME, child BODY_FRAME), state zero."""
    msg = Odometry()
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = BODY_FRAME
    return msg


def fill_odometry(msg: Odometry, state: Sequence[float], stamp_ns: int) -> Odometry:
    """Set the stamp and the state [z, theta, w, q] of an odometry_message() in place (frames
    and covariances are left as they are); returns it."""
    fill_stamp(msg.header.stamp, stamp_ns)
    pose = msg.pose.pose
    pose.position.z = float(state[0])
    fill_pitch_quaternion(pose.orientation, float(state[1]))
    twist = msg.twist.twist
    twist.linear.z = float(state[2])
    twist.angular.y = float(state[3])
    return msg


# Where the estimated states sit in an Odometry's covariances (row-major 6 x 6; pose over
# (x, y, z, rotation about x, y, z) in WORLD_FRAME, twist over (vx, vy, vz, wx, wy, wz) in
# BODY_FRAME): (state indices in [z, theta, w, q], field, indices in that field). z and
# theta are pose z and pitch, w and q twist linear z and angular y, as fill_odometry writes
# them.
COVARIANCE_BLOCKS = ((POSE_STATES, 'pose', (2, 4)), (TWIST_STATES, 'twist', (2, 4)))
# Variance written on the diagonal of the six components the diving-plane observer does not
# estimate (x, y, roll, yaw; vx, vy, roll and yaw rate), which the message carries as 0: a
# value so large that a fusing filter (robot_localization's convention) ignores them, where a
# 0 would claim they are known exactly. 1e6 is (1 km)^2 or (1000 rad)^2: no information.
UNESTIMATED_VARIANCE = 1e6
# COVARIANCE_BLOCKS as flat indices: (field, its 36-entry positions, P's 16-entry positions),
# and a field with only the unestimated diagonal (a fill by index costs a tenth of np.ix_'s).
_UNESTIMATED_FIELD = np.diag([UNESTIMATED_VARIANCE] * 6).ravel()
_COVARIANCE_INDICES = tuple(
    (name, np.array([6 * i + j for i in indices for j in indices]),
     np.array([4 * s + t for s in states for t in states]))
    for states, name, indices in COVARIANCE_BLOCKS)


def fill_odometry_covariance(msg: Odometry, covariance: np.ndarray | None) -> Odometry:
    """Set the pose and twist covariances of an Odometry in place from the 4 x 4 error
    covariance P on [z, theta, w, q] (an observer's `covariance()`); returns it. The blocks
    [z, theta] and [w, q] go to pose (2, 4) and twist (2, 4) with their cross terms; the
    pose-twist cross terms (z-w, z-q, theta-w, theta-q) have no place in nav_msgs/Odometry
    and are dropped; every other diagonal entry is UNESTIMATED_VARIANCE. None (an observer
    without a covariance): all zeros, nav_msgs' 'covariance unknown', as before covariances
    were published."""
    pose, twist = msg.pose.covariance, msg.twist.covariance
    if covariance is None:
        pose[:] = 0.0
        twist[:] = 0.0
        return msg
    p = np.asarray(covariance, dtype=float)
    if p.shape != (4, 4):
        raise ValueError(f'covariance of shape {p.shape}: must be 4 x 4 on [z, theta, w, q]')
    flat = p.ravel()
    for name, target, source in _COVARIANCE_INDICES:
        block = _UNESTIMATED_FIELD.copy()
        block[target] = flat[source]
        (pose if name == 'pose' else twist)[:] = block
    return msg


def odometry_covariance(msg: Odometry) -> np.ndarray:
    """The 4 x 4 covariance on [z, theta, w, q] an Odometry carries (fill_odometry_covariance's
    inverse; the pose-twist cross terms, not carried, are 0)."""
    p = np.zeros((4, 4))
    for states, name, indices in COVARIANCE_BLOCKS:
        field = np.asarray(msg.pose.covariance if name == 'pose' else msg.twist.covariance,
                           dtype=float).reshape(6, 6)
        p[np.ix_(states, states)] = field[np.ix_(indices, indices)]
    return p


def state_to_odometry(state: Sequence[float], stamp_ns: int) -> Odometry:
    """[z, theta, w, q] as Odometry: pose z, orientation pitch, twist.linear.z = w (body heave),
    twist.angular.y = q (body pitch rate)."""
    return fill_odometry(odometry_message(), state, stamp_ns)


def odometry_to_state(msg: Odometry) -> tuple[float, float, float, float]:
    return (msg.pose.pose.position.z, quaternion_to_pitch(msg.pose.pose.orientation),
            msg.twist.twist.linear.z, msg.twist.twist.angular.y)


def stern_plane_template(joint: str = 'stern_plane') -> JointState:
    """A JointState in BODY_FRAME with the one joint `joint` at angle 0."""
    msg = JointState()
    msg.header.frame_id = BODY_FRAME
    msg.name = [joint]
    msg.position = [0.0]
    return msg


def fill_stern_plane(msg: JointState, angle: float, stamp_ns: int) -> JointState:
    """Set the stamp and the angle of a stern_plane_template() in place; returns it. The
    element is written into the existing position array (assigning a new list would go
    through the generated setter's array.array conversion)."""
    fill_stamp(msg.header.stamp, stamp_ns)
    msg.position[0] = float(angle)
    return msg


def stern_plane_message(angle: float, stamp_ns: int, joint: str = 'stern_plane') -> JointState:
    return fill_stern_plane(stern_plane_template(joint), angle, stamp_ns)


def depth_message() -> PointStamped:
    """A PointStamped in WORLD_FRAME (depth is +z), at 0."""
    msg = PointStamped()
    msg.header.frame_id = WORLD_FRAME
    return msg


def fill_depth(msg: PointStamped, depth: float, stamp_ns: int) -> PointStamped:
    """Set the stamp and the depth (point.z) of a depth_message() in place; returns it."""
    fill_stamp(msg.header.stamp, stamp_ns)
    msg.point.z = depth
    return msg


# `depth_pose`: the depth measurement with its variance, for fusing filters (robot_localization
# reads a PoseWithCovarianceStamped's position z with covariance[DEPTH_VARIANCE_INDEX] when its
# pose0_config fuses z alone). Row-major 6 x 6 over (x, y, z, rotation about x, y, z) in
# WORLD_FRAME: z is the depth (+ down), its variance the sensor's noise std squared; the five
# unmeasured components carry UNESTIMATED_VARIANCE on the diagonal (no information), the
# orientation is the identity and no entry is meant to be fused but z.
DEPTH_VARIANCE_INDEX = 14                     # covariance[2 * 6 + 2]: z, z


def depth_pose_message() -> PoseWithCovarianceStamped:
    """A PoseWithCovarianceStamped in WORLD_FRAME at depth 0 with variance 0, every other
    diagonal entry UNESTIMATED_VARIANCE."""
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = WORLD_FRAME
    msg.pose.pose.orientation.w = 1.0
    covariance = np.diag([UNESTIMATED_VARIANCE] * 6)
    covariance[2, 2] = 0.0
    msg.pose.covariance[:] = covariance.ravel()
    return msg


def fill_depth_pose(msg: PoseWithCovarianceStamped, depth: float, variance: float,
                    stamp_ns: int) -> PoseWithCovarianceStamped:
    """Set the stamp, the depth (position z) and its variance of a depth_pose_message() in
    place; returns it."""
    fill_stamp(msg.header.stamp, stamp_ns)
    msg.pose.pose.position.z = depth
    msg.pose.covariance[DEPTH_VARIANCE_INDEX] = variance
    return msg


def pitch_imu_message() -> Imu:
    """An Imu in BODY_FRAME that gives orientation and angular velocity, no linear
    acceleration (linear_acceleration_covariance[0] = -1, sensor_msgs/Imu)."""
    msg = Imu()
    msg.header.frame_id = BODY_FRAME
    msg.linear_acceleration_covariance[0] = -1.0
    return msg


def fill_pitch_imu(msg: Imu, stamp_ns: int, pitch: float, pitch_rate: float,
                   pitch_variance: float, pitch_rate_variance: float) -> Imu:
    """Set the stamp, pitch, pitch rate (angular_velocity.y) and their variances (the y
    elements of the covariances) of a pitch_imu_message() in place; returns it."""
    fill_stamp(msg.header.stamp, stamp_ns)
    fill_pitch_quaternion(msg.orientation, pitch)
    msg.angular_velocity.y = pitch_rate
    msg.orientation_covariance[4] = pitch_variance
    msg.angular_velocity_covariance[4] = pitch_rate_variance
    return msg


# /diagnostics by the conventions of diagnostic_msgs, diagnostic_updater and the aggregator:
# one DiagnosticStatus per node named `<node>: <what>` (diagnostic_updater's `<node name>:
# <task>`), <node> the node's fully qualified name without its leading '/' (`auv_sim:
# vehicle`; in namespace /v1 `v1/auv_sim: vehicle`, so that two vehicles on one domain stay
# apart), hardware_id the vehicle profile, and one KeyValue per counter or quantity whose value
# is a plain number or word (flatten_values).
STATUS_SEPARATOR = ': '
STATUS_WHAT = {'auv_sim': 'vehicle', 'auv_observer': 'state estimate',
               'auv_controller': 'control law'}     # the <what> of each suite node's status
EMPTY_LIST = 'none'                                  # the value of an empty list
DEFAULT_HARDWARE_ID = 'auv_diving_plane'     # a status without a vehicle (the recorder's)


def status_name(node: str, what: str) -> str:
    """`<node>: <what>` for the node of fully qualified name `node` (leading '/' dropped)."""
    return f'{node.lstrip("/")}{STATUS_SEPARATOR}{what}'


def status_node(name: str) -> str:
    """The node's own name (no namespace) in a status name: 'v1/auv_sim: vehicle' ->
    'auv_sim'; a bare name ('auv_sim', '/v1/auv_sim': a bag written before the convention)
    gives its last path element."""
    return name.split(STATUS_SEPARATOR, 1)[0].rsplit('/', 1)[-1]


def plain_value(value) -> str:
    """A scalar as one KeyValue value: numbers plainly (floats by repr, so float() reads them
    back exactly: '0.2374', 'inf', 'nan'), bools 'True' / 'False', None 'none', a list or tuple
    its items joined by ', ' (EMPTY_LIST when empty), text as it is."""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if value is None:
        return 'none'
    if isinstance(value, (list, tuple)):
        return ', '.join(plain_value(v) for v in value) if value else EMPTY_LIST
    return str(value)


def _is_count(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def flatten_values(values: Mapping[str, object], prefix: str = '') -> list[tuple[str, str]]:
    """(key, value) pairs of a status's values, one per counter or quantity, every value a
    plain_value: a dict becomes one pair per entry, keyed `<key>.<entry>` (recursively); a dict
    of counters (ints) is preceded by `<key>`: their total ('rejected_commands: 3',
    'rejected_commands.stamp_not_finite: 3'; an empty one 'rejected_commands: 0'). Pure: no
    ROS."""
    pairs: list[tuple[str, str]] = []
    for key, value in values.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            if all(_is_count(v) for v in value.values()):
                pairs.append((name, str(sum(int(v) for v in value.values()))))
            pairs += flatten_values(value, f'{name}.')
        else:
            pairs.append((name, plain_value(value)))
    return pairs


def status_values(status: DiagnosticStatus) -> dict[str, str]:
    """{key: value} of a status's KeyValues."""
    return {kv.key: kv.value for kv in status.values}


def diagnostic_array(name: str, level: bytes, message: str, values: Mapping[str, object],
                     stamp: TimeMsg, hardware_id: str = DEFAULT_HARDWARE_ID) -> DiagnosticArray:
    """One status for /diagnostics (diagnostic_msgs levels OK, WARN, ERROR, STALE) named
    `name` (status_name) for the hardware `hardware_id` (the nodes: their vehicle profile),
    its values flattened (flatten_values)."""
    status = DiagnosticStatus(name=name, hardware_id=hardware_id, level=level, message=message,
                              values=[KeyValue(key=k, value=v)
                                      for k, v in flatten_values(values)])
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array
