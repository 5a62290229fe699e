"""The one ValueError each node counted in `callback_errors` during the DDS fuzz (issue 9),
without a ROS graph (no rclpy.init). Its cause: the fuzzer's `type_id` case, a set-parameters
request with a parameter type id no rcl_interfaces/ParameterType has, on which rclpy's
parameter service raises ValueError ('10 is not a valid Parameter.Type', every node's log of
the fuzz, 2026-12-16) while decoding it, before the node sees it; auv_ros.ros_main's service
wrapper caught it as a callback error. Now such a request is refused with the reason and
counted as a rejected request (auv_ros.messages.parameter_type_refusal, `rejected_requests`),
not raised. The fuzzer's message families, through the nodes' decoders and the ROS-free
cores, raise nothing (they were not the cause)."""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.parameter import Parameter

from auv_controller_node.parameters import PARAMETER_GROUPS as CONTROLLER_GROUPS
from auv_controller_node.supervisor import ControllerSupervisor
from auv_model.plausibility import future_tolerance_ns, plausible_range
from auv_model.profiles import load_profile
from auv_observer_node.parameters import PARAMETER_GROUPS as OBSERVER_GROUPS
from auv_observer_node.setup import observer_from_parameters
from auv_ros.messages import (PARAMETER_TYPE_IDS, odometry_to_state, parameter_type_refusal,
                              quaternion_to_pitch, stamp_to_ns)
from auv_ros.ros_main import CallbackGuard, _answering
from auv_tools.core_loop import NodeParameters, build_controller
from auv_tools.fuzz import TOPICS, MessageFactory, ParameterFactory, Target, value_of

SEED = 9                                        # the DDS fuzz's
PROFILE = load_profile('remus_thesis')
MESSAGES = 3000                                 # of each family, in turn: 500 per topic


def type_id_message(seed: int = SEED) -> ParameterMsg:
    """The fuzzer's type_id element for a node's first parameter (ParameterFactory.sweep)."""
    target = Target('gain', 'double', False, value_of('double', 1.0))
    (elements, atomic), *_ = ParameterFactory(np.random.default_rng(seed)).sweep([target])
    (element,) = elements
    assert element.mutation == 'type_id' and not atomic
    return element.message


def test_the_cause_rclpy_cannot_decode_the_fuzzers_type_id():
    for seed in range(6):                      # the fuzzer draws 10, 42 or 255
        message = type_id_message(seed)
        assert message.value.type not in PARAMETER_TYPE_IDS
        with pytest.raises(ValueError, match='is not a valid Parameter.Type'):
            Parameter.from_parameter_msg(message)      # what rclpy's parameter service does
        refusal = parameter_type_refusal([ParameterMsg(name='ok', value=value_of('bool', True)),
                                          message])
        assert refusal == (f"parameter 'gain' has type id {message.value.type}, which is no "
                           'rcl_interfaces/ParameterType (valid: 0 to 9)')
    # Every id rclpy decodes passes (NOT_SET included: the node refuses it itself).
    for type_id in range(ParameterType.PARAMETER_NOT_SET,
                         ParameterType.PARAMETER_STRING_ARRAY + 1):
        message = ParameterMsg(name='gain')
        message.value.type = type_id
        Parameter.from_parameter_msg(message)
        assert parameter_type_refusal([message]) is None
    long_name = ParameterMsg(name='x' * 300)
    long_name.value.type = 42
    assert parameter_type_refusal([long_name]).startswith(
        f"parameter '{'x' * 80}... (300 characters)' has type id 42")


class _Logger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def error(self, text: str) -> None:
        self.lines.append(('error', text))

    def warn(self, text: str) -> None:
        self.lines.append(('warn', text))


class _Host:
    """What CallbackGuard uses of a node: its logger and its counters."""

    def __init__(self) -> None:
        self.logger = _Logger()
        self.callback_errors: Counter[str] = Counter()
        self.rejected_requests: Counter[str] = Counter()

    def get_logger(self) -> _Logger:
        return self.logger


def _rclpy_service(request, response):
    """The decoding step of rclpy's ParameterService callbacks (rclpy/parameter_service.py:
    Parameter.from_parameter_msg for each parameter)."""
    for parameter in request.parameters:
        Parameter.from_parameter_msg(parameter)
    return response


def test_a_request_rclpy_cannot_decode_is_a_rejected_request_not_a_callback_error():
    now = [100.0]
    host = _Host()
    guard = CallbackGuard(host, throttle=2.0, clock=lambda: now[0])
    answer = _answering(_rclpy_service, guard)
    bad = type_id_message()
    response = answer(SetParameters.Request(parameters=[bad, bad]), SetParameters.Response())
    reason = (f"request refused: parameter 'gain' has type id {bad.value.type}, which is no "
              'rcl_interfaces/ParameterType (valid: 0 to 9)')
    assert [(r.successful, r.reason) for r in response.results] == [(False, reason)] * 2
    atomic = answer(SetParametersAtomically.Request(parameters=[bad]),
                    SetParametersAtomically.Response())
    assert not atomic.result.successful and atomic.result.reason == reason
    assert host.callback_errors == {}                   # was {'ValueError': 2}
    assert host.rejected_requests == {'parameter_type_unknown': 2}
    assert host.logger.lines == [                       # one line per 2 s, the counts so far
        ('warn', f'refused a request: {reason[len("request refused: "):]}; refused so far '
                 "{'parameter_type_unknown': 1}")]
    # A callback that raises is still a callback error, answered with a refusal.
    broken = _answering(lambda request, response: 1 / 0, guard)
    response = broken(SetParameters.Request(parameters=[ParameterMsg(name='gain')]),
                      SetParameters.Response())
    assert response.results[0].reason == 'request refused: ZeroDivisionError: division by zero'
    assert host.callback_errors == {'ZeroDivisionError': 1}


def test_the_fuzzers_messages_raise_nothing_in_the_decoders_and_cores():
    """Real time, the defaults (kalman, lqr on the profile's fin): each message family of the
    fuzz (seed 9) decoded as the observer's and the controller's callbacks do and handed to
    EstimatorRunner and ControllerSupervisor; every one is refused and counted."""
    setup = observer_from_parameters(NodeParameters('auv_observer', OBSERVER_GROUPS,
                                                    {}).values(''), lockstep=False)
    runner = setup.runner
    built = build_controller(NodeParameters('auv_controller', CONTROLLER_GROUPS, {}))
    supervisor = ControllerSupervisor(
        built.law, built.fallback, built.envelope, built.reference_spec,
        period_ns=built.period_ns, stale_periods=15, event_driven=True, depth_reference=0.0,
        plausible=built.plausible, future_tolerance_ns=future_tolerance_ns(False, 0.01),
        profile_name=PROFILE.name, model=built.model, refusals_off_path=True)
    factory = MessageFactory(np.random.default_rng(SEED), plausible_range(PROFILE))
    now = time.time_ns()
    for k in range(MESSAGES):
        topic = TOPICS[k % len(TOPICS)]
        now += 2_500_000                                # the fuzz's 400 messages/s
        msg, _ = factory.make(topic, now)
        stamp = stamp_to_ns(msg.header.stamp)
        if topic == 'depth':
            outcome = runner.on_depth(stamp, msg.point.z, now, False, True)
        elif topic == 'imu':
            q = msg.orientation
            outcome = runner.on_imu(stamp, quaternion_to_pitch(q), msg.angular_velocity.y,
                                    now, False, True, orientation=(q.x, q.y, q.z, q.w))
        elif topic in ('stern_plane', 'stern_plane_cmd'):
            handle = runner.on_fin if topic == 'stern_plane' else runner.on_command
            outcome = handle(stamp, msg.name, msg.position, now, False, True)
        else:
            outcome = None
            decision = (supervisor.on_state(odometry_to_state(msg), stamp, now)
                        if topic == 'state_estimate'
                        else supervisor.on_setpoint(msg.point.z, stamp, now))
            assert decision.command is None
        assert outcome is None or (outcome.rejected is not None and not outcome.estimates)
        supervisor.on_tick(now)
    per_topic = MESSAGES // len(TOPICS)
    assert sum(runner.counters.values()) == 4 * per_topic      # depth, imu, both fins
    assert sum(supervisor.rejected.values()) == 2 * per_topic  # state_estimate, setpoint
    assert supervisor.depth_reference == 0.0 and supervisor.pending_setpoint is None
