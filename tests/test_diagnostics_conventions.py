"""/diagnostics by the conventions of diagnostic_msgs, diagnostic_updater and the aggregator:
the flattening of a status's values (ROS-free), each node's status name (`<node>: <what>`, the
namespace in it), hardware_id (the vehicle profile) and plain values, and the controller's
rate on a loop flapping between stale and fresh, counted per period of its own clock."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.clock import ClockType
from rclpy.time import Time

from auv_ros.messages import (EMPTY_LIST, flatten_values, plain_value, stamp_to_ns,
                              state_to_odometry, status_name, status_node, status_values)


# --- the flattening (ROS-free) -----------------------------------------------------------
def test_plain_values_read_back_as_numbers_and_words():
    assert [plain_value(v) for v in (3, np.int64(3), True, np.bool_(False), None, 'lqr')] == \
        ['3', '3', 'True', 'False', 'none', 'lqr']
    for value in (0.2374, np.float64(0.1), 1e-6, -2.163, math.inf):
        assert float(plain_value(value)) == float(value)      # repr: exact round trip
    assert plain_value(math.nan) == 'nan' and plain_value(np.float64(0.1)) == '0.1'
    assert plain_value(['/auv_controller', '/intruder']) == '/auv_controller, /intruder'
    assert plain_value([]) == EMPTY_LIST == 'none'


def test_dicts_become_one_pair_per_entry_counters_with_their_total():
    values = {'rejected_commands': {'implausible': 1, 'stamp_in_future': 2},
              'callback_errors': {}, 'vehicle_factors': {'Zw': 1.0, 'Mq': 0.95},
              'nested': {'a': {'b': 4}}, 'lockstep': True}
    assert flatten_values(values) == [
        ('rejected_commands', '3'), ('rejected_commands.implausible', '1'),
        ('rejected_commands.stamp_in_future', '2'),
        ('callback_errors', '0'),                        # an empty counter dict: 0
        ('vehicle_factors.Zw', '1.0'), ('vehicle_factors.Mq', '0.95'),     # no total of floats
        ('nested.a', '4'), ('nested.a.b', '4'), ('lockstep', 'True')]
    assert not any(c in v for _, v in flatten_values(values) for c in '{}[]()')


def test_status_names_carry_the_node_and_what_it_reports():
    assert status_name('/auv_sim', 'vehicle') == 'auv_sim: vehicle'
    assert status_name('/v1/auv_sim', 'vehicle') == 'v1/auv_sim: vehicle'
    for name in ('auv_sim: vehicle', 'v1/auv_sim: vehicle', 'auv_sim', '/v1/auv_sim'):
        assert status_node(name) == 'auv_sim'           # bare names: bags from before


# --- the nodes' statuses -------------------------------------------------------------------
@pytest.fixture(scope='module')
def statuses():
    """({role: its status}, {role: (period ns, clock type) of its periodic status timer}) of
    the three nodes (a second sim in namespace /v1), each status published once into a list
    (no DDS traffic: the nodes never run a loop)."""
    from auv_controller_node.node import ControllerNode
    from auv_observer_node.node import ObserverNode
    from auv_sim_node.node import SimNode
    from auv_tools.inprocess import loop, overrides

    result, timers = {}, {}
    with loop() as harness:
        nodes = {
            'sim': harness.add(SimNode, parameter_overrides=overrides(
                {'lockstep': True, 'vehicle_profile': 'remus_min_phase'})),
            'sim_v1': harness.add(SimNode, namespace='/v1',
                                  parameter_overrides=overrides({'lockstep': True})),
            'observer': harness.add(ObserverNode, parameter_overrides=overrides(
                {'use_sim_time': True})),
            'controller': harness.add(ControllerNode, parameter_overrides=overrides(
                {'use_sim_time': True}))}
        for role, node in nodes.items():
            publish = (node.publish_diagnostics if role == 'controller'
                       else node._publish_diagnostics)
            (timers[role],) = [(t.timer_period_ns, t.clock.clock_type) for t in node.timers
                               if t.callback == publish]
            sent = []
            node.diagnostics_pub = SimpleNamespace(publish=sent.append)
            publish()
            (array,) = sent
            (result[role],) = array.status
    return result, timers


@pytest.mark.ros
def test_each_node_names_its_status_and_its_vehicle(statuses):
    names = {role: (s.name, s.hardware_id) for role, s in statuses[0].items()}
    assert names == {'sim': ('auv_sim: vehicle', 'remus_min_phase'),
                     'sim_v1': ('v1/auv_sim: vehicle', 'remus_thesis'),
                     'observer': ('auv_observer: state estimate', 'remus_thesis'),
                     'controller': ('auv_controller: control law', 'remus_thesis')}


@pytest.mark.ros
def test_every_value_is_a_plain_number_or_word(statuses):
    statuses, _ = statuses
    for role, status in statuses.items():
        values = status_values(status)
        assert len(values) == len(status.values), role            # one pair per key
        for key, value in values.items():
            assert not any(c in value for c in '{}[]'), (role, key, value)
            assert 'np.' not in value and 'Counter' not in value, (role, key, value)
    sim = status_values(statuses['sim'])
    assert sim['lockstep'] == 'True' and sim['rejected_commands'] == '0'
    # the node's namespace has no publisher on stern_plane_cmd: an empty list
    assert status_values(statuses['sim_v1'])['command_publishers'] == 'none'
    assert float(sim['stern_plane_limit']) > 0.0                # the profile's real fin
    factors = [k for k in sim if k.startswith('vehicle_factors.')]
    assert factors and all(float(sim[k]) == 1.0 for k in factors)
    observer = status_values(statuses['observer'])
    assert observer['observer'] == 'kalman' and observer['rejected_inputs'] == '0'
    controller = status_values(statuses['controller'])
    assert controller['selected'] == controller['running'] == 'lqr'
    assert controller['rejected_inputs'] == controller['callback_errors'] == '0'


# --- the rates ----------------------------------------------------------------------------
@pytest.mark.ros
def test_each_node_publishes_its_status_on_its_documented_clock(statuses):
    """Sim and observer: every second of the steady clock (wall time, whatever the load or
    the sim clock does); controller: every diagnostics_period (1 s) of its own clock."""
    second = 10 ** 9
    assert statuses[1] == {'sim': (second, ClockType.STEADY_TIME),
                           'sim_v1': (second, ClockType.STEADY_TIME),
                           'observer': (second, ClockType.STEADY_TIME),
                           'controller': (second, ClockType.ROS_TIME)}


FLAP_SECONDS = 10                  # s of node time
GAP = (6, 12)                      # no estimate in 6 of every 12 periods


@pytest.mark.ros
def test_the_controller_keeps_its_rate_on_a_flapping_loop():
    """The issue's loaded loop, on the node itself: estimates stop for 6 of every 12 periods
    (stale_periods 2, fresh_samples 1: a transition every 60 ms). The node clock is driven as
    /clock would drive it, its timers fire from the executor; every status it publishes is
    counted per diagnostics period of that clock."""
    from auv_controller_node.node import ControllerNode
    from auv_tools.inprocess import loop, overrides

    with loop() as harness:
        node = harness.add(ControllerNode, parameter_overrides=overrides(
            {'use_sim_time': True, 'stale_periods': 2, 'fresh_samples': 1}))
        sent = []
        node.diagnostics_pub = SimpleNamespace(publish=sent.append)
        clock = node.get_clock()
        period_ns = node.supervisor.period_ns
        diagnostics_ns = round(node.get_parameter('diagnostics_period').value * 1e9)
        timers = {t.callback.__name__: t for t in node.timers}
        assert timers['publish_diagnostics'].timer_period_ns == diagnostics_ns
        assert timers['publish_diagnostics'].clock.clock_type == ClockType.ROS_TIME
        start_ns = 10 ** 9
        steps = FLAP_SECONDS * diagnostics_ns // period_ns
        for k in range(steps + 1):
            now = start_ns + k * period_ns
            clock.set_ros_time_override(Time(nanoseconds=now, clock_type=ClockType.ROS_TIME))
            if k % GAP[1] < GAP[0]:
                node._on_state(state_to_odometry((0.0, 0.0, 0.0, 0.0), now))
            harness.executor.spin_once(timeout_sec=0.0)       # the timers due at `now`
            harness.executor.spin_once(timeout_sec=0.0)
        transitions = (node.supervisor.counts['stale_transitions']
                       + node.supervisor.counts['fresh_transitions'])
    stamps = [stamp_to_ns(array.header.stamp) for array in sent]
    per_period = [sum(start_ns + i * diagnostics_ns <= s < start_ns + (i + 1) * diagnostics_ns
                      for s in stamps) for i in range(FLAP_SECONDS)]
    # Measured: 166 transitions; 2 statuses in every period (the periodic one and one change).
    assert transitions > 100
    assert all(1 <= n <= 2 for n in per_period), per_period
    assert sum(per_period) > FLAP_SECONDS             # the on-change path did publish
