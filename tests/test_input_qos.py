"""The real-time control path's input queues (issue 9): deep enough that another participant's
messages do not displace the valid samples, and a sample stale on arrival is dropped and
counted ('stale_on_arrival') instead of being acted on, so that after a stall the nodes do not
replay a backlog. Lockstep keeps the reliable deep queues (its bit-identity is
tests/test_core_loop_equivalence.py)."""

from __future__ import annotations

import time

import pytest
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rclpy.qos import HistoryPolicy, ReliabilityPolicy
from sensor_msgs.msg import Imu

from auv_controller_node.parameters import PARAMETER_GROUPS as CONTROLLER_GROUPS
from auv_model.params import declared_parameters
from auv_model.plausibility import STAMP_MAX_AGE
from auv_ros.messages import (REALTIME_INPUT_DEPTH, REALTIME_MAX_INPUT_AGE, SUITE_QOS,
                              fill_depth, fill_odometry, fill_pitch_imu, input_qos,
                              pitch_imu_message, stale_on_arrival)
from auv_tools.inprocess import controller_node, loop, observer_node

pytestmark = pytest.mark.ros

MS = 1_000_000


def test_lockstep_keeps_the_reliable_deep_queues_and_real_time_is_best_effort_and_deeper():
    assert input_qos(True) is SUITE_QOS
    assert SUITE_QOS.reliability is ReliabilityPolicy.RELIABLE and SUITE_QOS.depth == 1000
    realtime = input_qos(False)
    assert realtime.reliability is ReliabilityPolicy.BEST_EFFORT
    assert realtime.history is HistoryPolicy.KEEP_LAST
    assert realtime.depth == REALTIME_INPUT_DEPTH > 1


def test_the_observers_age_limit_is_the_controllers_default_staleness_window():
    specs = declared_parameters(CONTROLLER_GROUPS)
    defaults = {name: spec.default for name, spec in specs.items()}
    window = defaults['stale_periods'] / defaults['control_rate']
    assert REALTIME_MAX_INPUT_AGE == pytest.approx(window)


def test_stale_on_arrival_is_older_than_the_limit_but_not_a_foreign_stamp():
    now, limit = 10_000 * MS, 150 * MS
    assert not stale_on_arrival(now, now, limit)
    assert not stale_on_arrival(now - limit, now, limit)             # at the limit: kept
    assert stale_on_arrival(now - limit - 1, now, limit)
    assert stale_on_arrival(now - round(STAMP_MAX_AGE * 1e9), now, limit)
    assert not stale_on_arrival(now - round(STAMP_MAX_AGE * 1e9) - 1, now, limit)  # too old
    assert not stale_on_arrival(now + 5 * MS, now, limit)            # ahead: not stale


def _depth(stamp_ns: int) -> PointStamped:
    return fill_depth(PointStamped(), 0.5, stamp_ns)


def _imu(stamp_ns: int) -> Imu:
    return fill_pitch_imu(pitch_imu_message(), stamp_ns, 0.01, 0.0, 0.0, 0.0)


def test_real_time_observer_drops_a_backlog_sample_and_counts_it():
    with loop() as harness:
        node = observer_node(harness, use_sim_time=False)
        assert not node.lockstep
        now = time.time_ns()
        node._on_depth(_depth(now - 500 * MS))          # a backlog sample: 0.5 s old
        node._on_imu(_imu(now - 400 * MS))
        assert node.rejected['stale_on_arrival'] == 2
        assert node.runner.last_stamp_ns is None        # nothing reached the observer
        node._on_depth(_depth(now - 3_000 * MS))        # beyond STAMP_MAX_AGE: its own key
        assert node.rejected['stale_on_arrival'] == 2 and node.rejected['stamp_too_old'] == 1
        fresh = time.time_ns()
        node._on_depth(_depth(fresh))
        node._on_imu(_imu(fresh))
        assert node.rejected['stale_on_arrival'] == 2   # a fresh sample passes
        assert 'stale_on_arrival' in node.runner.rejections()


def test_lockstep_observer_never_drops_an_old_sample_as_stale():
    with loop() as harness:
        node = observer_node(harness)                    # use_sim_time, clock at 0
        node._on_depth(_depth(0))
        assert node.rejected['stale_on_arrival'] == 0


def test_real_time_controller_does_not_answer_a_stale_estimate_and_counts_it():
    with loop() as harness:
        node = controller_node(harness, use_sim_time=False)
        sent = []
        node.command_pub.publish = lambda msg: sent.append(msg.position[0])
        window_ns = node.supervisor.stale_ns
        now = time.time_ns()
        node._on_state(fill_odometry(Odometry(), [0.5, 0.0, 0.0, 0.0], now - 2 * window_ns))
        assert node.supervisor.rejected['stale_on_arrival'] == 1 and not sent
        assert node.supervisor.state_stamp_ns is None
        node._on_state(fill_odometry(Odometry(), [0.5, 0.0, 0.0, 0.0], time.time_ns()))
        assert node.supervisor.rejected['stale_on_arrival'] == 1 and len(sent) == 1
