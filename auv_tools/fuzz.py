"""An adversarial participant on a running loop's domain (issue 9): it publishes malformed and
absurd messages of every input type of the loop and sends random parameter sets to every node
through the parameter services `ros2 param set` uses, then reports what happened.

Messages (`depth`, `imu`, `stern_plane` - the sim's applied fin angle, the observer's fin
input by default (fin_input applied) -, `stern_plane_cmd`, `state_estimate`,
`depth_setpoint`): NaN, +-inf,
+-1e308, +-1e300, values just beyond the profile's plausibility bounds
(auv_model.plausibility), -0.0, stamps at sec = 2**31 - 1 and -2**31, 0, an hour ahead and
behind, nanosec beyond a second; wrong, repeated, empty and very long joint names; empty and
mismatched position arrays; zero, non-unit and NaN quaternions; very long frame ids; and
plausible values with a foreign stamp. A plausible value with the current stamp is
indistinguishable from a real sample (spoofing, the authentication question of issue 9), so
the fuzzer never sends one: every message it stamps "now" carries a value the plausibility
checks must refuse.

Parameter sets (`set_parameters` and `set_parameters_atomically`): unknown names, wrong types
(NOT_SET too, and once per node an out-of-enum type id), out-of-range and non-finite numbers,
wrong-length and 1e5-element arrays, strings with control characters, NUL or beyond 256
characters, read-only parameters, every law, observer and reference name and garbage names,
gentle valid values and
extreme in-range values (for a law or observer that is not running, and not for the sim's
plant tunables: the noise, disturbance and fin of the simulated world act on the running
vehicle at once, as a running law's gains do; a pitch_noise_std of 1 rad set for 13 ms kicked
the estimate to 0.7 rad of pitch error, the controller to 9 rad of fin, and, repeated every
few seconds, the vehicle past pi of pitch during the fuzz: lost, under SCHED_FIFO, 2026-12-16,
docs/bad_input.md section 8). Each element is labelled
`invalid` (a node must refuse it), `name` (a registry name: valid or not for that parameter),
`valid` or `extreme` (outcome not prescribed). Whatever a node accepts is set back to the
value it had at the start at once, so the loop never runs long on a fuzzed configuration.

Content is seeded (numpy Generators from --seed); the interleaving with the loop is not.
Layer 4: imports auv_model, auv_ros, the node packages' parameter declarations and rclpy.
Run `python -m auv_tools.fuzz --help`; the report is printed and, with --report, written as
JSON."""

from __future__ import annotations

import argparse
import array
import json
import math
import sys
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import Imu, JointState

from auv_controller_node.laws import LAWS
from auv_controller_node.parameters import PARAMETER_GROUPS as CONTROLLER_GROUPS
from auv_model.command import STERN_PLANE_JOINT
from auv_model.params import MAX_STRING_LENGTH, ParamSpec, declared_parameters
from auv_model.plausibility import PlausibleRange, plausible_range
from auv_model.profiles import load_profile
from auv_model.reference import REFERENCE_TYPES
from auv_observer_node.observers import NO_OBSERVER, OBSERVERS
from auv_observer_node.parameters import PARAMETER_GROUPS as OBSERVER_GROUPS
from auv_ros.messages import (BODY_FRAME, OUTPUT_EVENTS, SUITE_QOS, WORLD_FRAME,
                              pitch_to_quaternion)
from auv_ros.ros_main import init_with_stop_flag
from auv_sim_node.parameters import PARAMETER_GROUPS as SIM_GROUPS
from auv_sim_node.parameters import PLANT_TUNABLES

TOPICS = ('depth', 'imu', 'stern_plane', 'stern_plane_cmd', 'state_estimate',
          'depth_setpoint')
NODES = ('auv_sim', 'auv_observer', 'auv_controller')
DECLARATIONS = {'auv_sim': SIM_GROUPS, 'auv_observer': OBSERVER_GROUPS,
                'auv_controller': CONTROLLER_GROUPS}
# The parameters that select a registry entry, and the prefix of the parameters of the entry
# each selects (a law or observer that runs gets no extreme values).
SELECTORS = ('controller', 'fallback_controller', 'observer')
REGISTRY_NAMES = sorted({*LAWS, *OBSERVERS, NO_OBSERVER, *REFERENCE_TYPES})
BAD_NUMBERS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1e300, -1e300)
SEC_MAX, SEC_MIN = 2 ** 31 - 1, -2 ** 31
NANOSEC_MAX = 2 ** 32 - 1
HOUR_NS = 3600 * 1_000_000_000
# now: only with a value the checks must refuse; the others are "foreign" stamps.
STAMP_CASES = ('now', 'sec_max', 'sec_min', 'zero', 'hour_ahead', 'hour_behind',
               'nanosec_overflow')
FOREIGN_STAMPS = STAMP_CASES[1:]
LONG_TEXT = (1_000, 10_000, 65_536)       # characters of a long frame id or joint name
HUGE_ARRAY = 100_000                      # elements
CONTROL_CHARACTERS = ('\n', '\t', '\r', '\x1b', '\x7f', '\x01', '\u2028')
FINAL_SETPOINT_REPEATS = 5
SPIN_PERIOD = 0.01                        # s
MAX_DRAWS = 100                           # draws for a message case that is not excluded
MAX_BURST = 20                            # messages published in one step at most


# --- messages --------------------------------------------------------------------------------
def stamp_for(case: str, now_ns: int) -> TimeMsg:
    """A header stamp of one of STAMP_CASES (builtin_interfaces/Time allows a negative sec)."""
    if case == 'sec_max':
        return TimeMsg(sec=SEC_MAX, nanosec=999_999_999)
    if case == 'sec_min':
        return TimeMsg(sec=SEC_MIN, nanosec=0)
    if case == 'zero':
        return TimeMsg(sec=0, nanosec=0)
    if case == 'nanosec_overflow':
        return TimeMsg(sec=max(0, min(SEC_MAX, now_ns // 1_000_000_000)), nanosec=NANOSEC_MAX)
    offset = {'now': 0, 'hour_ahead': HOUR_NS, 'hour_behind': -HOUR_NS}[case]
    stamp = max(0, now_ns + offset)
    return TimeMsg(sec=min(SEC_MAX, stamp // 1_000_000_000), nanosec=stamp % 1_000_000_000)


class MessageFactory:
    """Adversarial messages of each input type from one seeded Generator and the bounds of
    the vehicle (auv_model.plausibility)."""

    def __init__(self, rng: np.random.Generator, bounds: PlausibleRange) -> None:
        self.rng = rng
        self.bounds = bounds

    # --- values -------------------------------------------------------------------
    def choice(self, options: Sequence):
        return options[int(self.rng.integers(len(options)))]

    def bad(self) -> float:
        """A non-finite or absurd number."""
        return float(self.choice(BAD_NUMBERS))

    def beyond(self, bound: float) -> float:
        """A finite number just or far beyond +-bound."""
        factor = float(self.choice((1.000001, 1.01, 1.5, 10.0, 1e6)))
        return float(self.choice((1.0, -1.0))) * bound * factor

    def refused(self, bound: float) -> float:
        """A value the plausibility check with this bound must refuse."""
        return self.bad() if self.rng.random() < 0.6 else self.beyond(bound)

    def plausible(self, low: float, high: float) -> float:
        return -0.0 if self.rng.random() < 0.1 else float(self.rng.uniform(low, high))

    def junk(self) -> float:
        """Any number, for a field the loop does not read."""
        return self.bad() if self.rng.random() < 0.5 else float(self.rng.normal())

    def text(self, base: str) -> str:
        """`base` or a very long frame id."""
        if self.rng.random() < 0.05:
            return base + 'x' * int(self.choice(LONG_TEXT))
        return base if self.rng.random() < 0.8 else self.choice(('', 'map', 'base_link'))

    def stamp(self, now_ns: int, foreign_only: bool) -> tuple[str, TimeMsg]:
        case = self.choice(FOREIGN_STAMPS if foreign_only else STAMP_CASES)
        return case, stamp_for(case, now_ns)

    def quaternion(self, kind: str, pitch: float):
        q = pitch_to_quaternion(pitch)
        if kind == 'quaternion_zero':
            q.x = q.y = q.z = q.w = 0.0
        elif kind == 'quaternion_non_unit':
            scale = float(self.choice((1e-300, 1e-3, 2.0, 1e3, 1e300)))
            q.x, q.y, q.z, q.w = (scale * v for v in (q.x + 0.3, q.y, q.z - 0.2, q.w))
        elif kind == 'quaternion_nan':
            setattr(q, self.choice(('x', 'y', 'z', 'w')), math.nan)
        return q

    # --- one message per topic: (message, case) ---------------------------------------
    def make(self, topic: str, now_ns: int) -> tuple[object, str]:
        return getattr(self, f'_{topic}')(now_ns)

    def _point(self, now_ns: int, bound: float, plausible: tuple[float, float]):
        case = self.choice(('value_refused', 'value_refused', 'value_refused',
                            'plausible_foreign_stamp', 'plausible_foreign_stamp',
                            'long_frame_id'))
        msg = PointStamped()
        stamp_case, msg.header.stamp = self.stamp(now_ns, case == 'plausible_foreign_stamp')
        msg.header.frame_id = WORLD_FRAME
        if case == 'long_frame_id':
            msg.header.frame_id = WORLD_FRAME + 'x' * int(self.choice(LONG_TEXT))
        msg.point.x, msg.point.y = self.junk(), self.junk()
        msg.point.z = self.plausible(*plausible) if case == 'plausible_foreign_stamp' \
            else self.refused(bound)
        return msg, f'{case}@{stamp_case}'

    def _depth(self, now_ns: int):
        return self._point(now_ns, self.bounds.depth, (-0.5, 2.0))

    def _depth_setpoint(self, now_ns: int):
        return self._point(now_ns, self.bounds.depth, (0.0, 2.0))

    def _imu(self, now_ns: int):
        case = self.choice(('rate_refused', 'quaternion_nan', 'quaternion_zero',
                            'quaternion_non_unit', 'plausible_foreign_stamp'))
        foreign = case in ('quaternion_zero', 'quaternion_non_unit', 'plausible_foreign_stamp')
        msg = Imu()
        stamp_case, msg.header.stamp = self.stamp(now_ns, foreign)
        msg.header.frame_id = self.text(BODY_FRAME)
        msg.orientation = self.quaternion(case, self.plausible(-0.3, 0.3))
        msg.angular_velocity.y = self.refused(self.bounds.pitch_rate) \
            if case == 'rate_refused' else self.plausible(-0.2, 0.2)
        msg.angular_velocity.x, msg.angular_velocity.z = self.junk(), self.junk()
        msg.linear_acceleration.z = self.junk()
        if self.rng.random() < 0.3:
            msg.orientation_covariance[4] = self.junk()
            msg.angular_velocity_covariance[0] = self.junk()
        return msg, f'{case}@{stamp_case}'

    def _stern_plane_cmd(self, now_ns: int):
        case = self.choice(('position_refused', 'no_names', 'wrong_name', 'repeated_name',
                            'empty_positions', 'mismatched_positions', 'many_joints',
                            'long_name', 'plausible_foreign_stamp'))
        msg = JointState()
        stamp_case, msg.header.stamp = self.stamp(now_ns, case == 'plausible_foreign_stamp')
        msg.header.frame_id = self.text(BODY_FRAME)
        angle = self.plausible(-0.5, 0.5)
        if case == 'position_refused':
            names, positions = [STERN_PLANE_JOINT], [self.refused(self.bounds.command)]
        elif case == 'no_names':
            names, positions = [], [angle] if self.rng.random() < 0.5 else []
        elif case == 'wrong_name':
            names = [self.choice(('rudder', 'Stern_Plane', 'stern_plane ', ' stern_plane',
                                  'stern', 'stern_plane\t', ''))]
            positions = [angle]
        elif case == 'repeated_name':
            count = int(self.rng.integers(2, 5))
            names, positions = [STERN_PLANE_JOINT] * count, [angle] * count
        elif case == 'empty_positions':
            names, positions = [STERN_PLANE_JOINT], []
        elif case == 'mismatched_positions':
            if self.rng.random() < 0.5:
                names, positions = [STERN_PLANE_JOINT], [angle] * int(self.rng.integers(2, 6))
            else:
                names, positions = ['rudder', STERN_PLANE_JOINT, 'bow_plane'], [angle]
        elif case == 'many_joints':
            count = int(self.choice((100, 1000)))
            names = [f'joint_{i}' for i in range(count)]
            names[int(self.rng.integers(count))] = STERN_PLANE_JOINT
            positions = self.rng.choice(np.array(BAD_NUMBERS), count).tolist()
        elif case == 'long_name':
            names = [STERN_PLANE_JOINT + 'x' * int(self.choice(LONG_TEXT))]
            positions = [angle]
        else:
            names, positions = [STERN_PLANE_JOINT], [angle]
        msg.name = names
        msg.position = positions
        if self.rng.random() < 0.3:
            msg.velocity = [self.junk() for _ in range(int(self.rng.integers(0, 4)))]
            msg.effort = [self.junk() for _ in range(int(self.rng.integers(0, 4)))]
        return msg, f'{case}@{stamp_case}'

    def _stern_plane(self, now_ns: int):
        """The applied angle (a JointState as the command; the observer checks it alike)."""
        return self._stern_plane_cmd(now_ns)

    def _state_estimate(self, now_ns: int):
        case = self.choice(('depth_refused', 'heave_refused', 'pitch_rate_refused',
                            'quaternion_nan', 'quaternion_zero', 'quaternion_non_unit',
                            'plausible_foreign_stamp'))
        foreign = case in ('quaternion_zero', 'quaternion_non_unit', 'plausible_foreign_stamp')
        b = self.bounds
        msg = Odometry()
        stamp_case, msg.header.stamp = self.stamp(now_ns, foreign)
        msg.header.frame_id = self.text(WORLD_FRAME)
        msg.child_frame_id = self.text(BODY_FRAME)
        pose, twist = msg.pose.pose, msg.twist.twist
        pose.position.z = self.refused(b.depth) if case == 'depth_refused' \
            else self.plausible(-0.5, 2.0)
        pose.orientation = self.quaternion(case, self.plausible(-0.3, 0.3))
        twist.linear.z = self.refused(b.heave_velocity) if case == 'heave_refused' \
            else self.plausible(-0.3, 0.3)
        twist.angular.y = self.refused(b.pitch_rate) if case == 'pitch_rate_refused' \
            else self.plausible(-0.2, 0.2)
        pose.position.x, twist.linear.x = self.junk(), self.junk()
        if self.rng.random() < 0.3:
            msg.pose.covariance[0] = self.junk()
            msg.twist.covariance[35] = self.junk()
        return msg, f'{case}@{stamp_case}'


MESSAGE_TYPES = {'depth': PointStamped, 'imu': Imu, 'stern_plane': JointState,
                 'stern_plane_cmd': JointState,
                 'state_estimate': Odometry, 'depth_setpoint': PointStamped}


# --- parameters ------------------------------------------------------------------------------
_KIND_OF_TYPE = {ParameterType.PARAMETER_BOOL: 'bool', ParameterType.PARAMETER_INTEGER: 'integer',
                 ParameterType.PARAMETER_DOUBLE: 'double',
                 ParameterType.PARAMETER_STRING: 'string',
                 ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array'}


@dataclass(frozen=True)
class Target:
    """One parameter of a node as the fuzzer sees it: the suite's ParamSpec where the node
    declares one (its kind, range, length), else its descriptor's type and read-only flag."""

    name: str
    kind: str                      # a ParamSpec kind, or 'other' (arrays rclpy declares)
    read_only: bool
    original: ParameterValue       # the value at the start, set back after an acceptance
    spec: ParamSpec | None = None


@dataclass
class Element:
    """One parameter of a request: its message, label and how it was made."""

    message: ParameterMsg
    label: str                     # invalid | name | valid | extreme
    mutation: str

    def describe(self) -> str:
        return f'{self.message.name} = {show_value(self.message.value)} ({self.mutation})'


def show_value(value: ParameterValue, limit: int = 120) -> str:
    """A parameter value in one short line."""
    field_of = {ParameterType.PARAMETER_BOOL: 'bool_value',
                ParameterType.PARAMETER_INTEGER: 'integer_value',
                ParameterType.PARAMETER_DOUBLE: 'double_value',
                ParameterType.PARAMETER_STRING: 'string_value',
                ParameterType.PARAMETER_BYTE_ARRAY: 'byte_array_value',
                ParameterType.PARAMETER_BOOL_ARRAY: 'bool_array_value',
                ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array_value',
                ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
                ParameterType.PARAMETER_STRING_ARRAY: 'string_array_value'}
    name = field_of.get(value.type)
    if name is None:
        return f'<type {value.type}>'
    content = getattr(value, name)
    if not isinstance(content, (bool, int, float, str)):
        content = list(content)
        if len(content) > 8:
            text = f'[{len(content)} elements: {content[:3]!r}...]'
            return text[:limit]
    text = repr(content)
    return text if len(text) <= limit else text[:limit] + '...'


def value_of(kind: str, content) -> ParameterValue:
    """A ParameterValue of a ROS parameter type name."""
    types = {'bool': ('PARAMETER_BOOL', 'bool_value'),
             'integer': ('PARAMETER_INTEGER', 'integer_value'),
             'double': ('PARAMETER_DOUBLE', 'double_value'),
             'string': ('PARAMETER_STRING', 'string_value'),
             'byte_array': ('PARAMETER_BYTE_ARRAY', 'byte_array_value'),
             'bool_array': ('PARAMETER_BOOL_ARRAY', 'bool_array_value'),
             'integer_array': ('PARAMETER_INTEGER_ARRAY', 'integer_array_value'),
             'double_array': ('PARAMETER_DOUBLE_ARRAY', 'double_array_value'),
             'string_array': ('PARAMETER_STRING_ARRAY', 'string_array_value')}
    type_name, field_name = types[kind]
    value = ParameterValue(type=getattr(ParameterType, type_name))
    if kind == 'double_array':
        content = array.array('d', content)
    setattr(value, field_name, content)
    return value


# Constraints of the suite's parameters that their specs state in words (README): an element
# that breaks one is invalid whatever its range says.
_SEMANTIC_RULES: dict[str, Callable[[np.random.Generator, int], list[float]]] = {
    '.poles': lambda rng, n: [abs(float(rng.normal()))] + [-2.0 - i for i in range(n - 1)],
    '.q_diagonal': lambda rng, n: [-1.0 - abs(rng.normal())] + [1.0] * (n - 1),
    '.coefficients': lambda rng, n: [-4.0] + [6.0, 4.0, 1.0][:n - 1],
    '.sigma_coefficients': lambda rng, n: [0.0] + [1.5] * (n - 1),
}


class ParameterFactory:
    """Adversarial parameter requests from one seeded Generator, for the targets of a node."""

    def __init__(self, rng: np.random.Generator, toggle_use_sim_time: bool = False,
                 excluded: Sequence[str] = ()) -> None:
        self.rng = rng
        self.toggle_use_sim_time = toggle_use_sim_time
        self.excluded = set(excluded)

    def choice(self, options: Sequence):
        return options[int(self.rng.integers(len(options)))]

    def sweep(self, targets: Sequence[Target]) -> list[tuple[list[Element], bool]]:
        """The first requests a node gets, so that each is tried whatever the draws: one
        parameter with an out-of-enum type id (once per node: rclpy's parameter service
        raises on it before it answers, so an unguarded node dies and a guarded one never
        replies), and one request per registry name (every law, observer and reference name)
        and one garbage name for each string parameter that is not read-only."""
        requests = []
        if targets and 'type_id' not in self.excluded:
            label, value = self._type_id(targets[0])
            message = ParameterMsg(name=targets[0].name, value=value)
            requests.append(([Element(message, label, 'type_id')], False))
        for target in targets:
            if target.kind != 'string' or target.read_only:
                continue
            for name in REGISTRY_NAMES if 'registry_name' not in self.excluded else ():
                message = ParameterMsg(name=target.name, value=value_of('string', name))
                requests.append(([Element(message, 'name', 'registry_name')], False))
            label, value = self._garbage_name(target)
            requests.append(([Element(ParameterMsg(name=target.name, value=value), label,
                                      'garbage_name')], False))
        return requests

    def request(self, targets: Sequence[Target], running: set[str]
                ) -> tuple[list[Element], bool]:
        """1 to 3 elements (mostly 1) and whether to send them atomically."""
        count = int(self.choice((1, 1, 1, 2, 3)))
        elements = [self.element(self.choice(targets), running, targets)
                    for _ in range(count)]
        return elements, bool(self.rng.random() < 0.4)

    def element(self, target: Target, running: set[str], targets: Sequence[Target]
                ) -> Element:
        mutations = ['unknown_name', 'wrong_type', 'not_set']
        kind = target.kind
        spec = target.spec
        if target.read_only:
            mutations += ['read_only'] * 3
        elif kind == 'double':
            mutations += ['non_finite', 'out_of_range', 'gentle', 'extreme']
        elif kind == 'integer':
            mutations += ['out_of_range', 'gentle', 'extreme']
        elif kind == 'bool':
            mutations += ['gentle'] if target.name != 'use_sim_time' \
                or self.toggle_use_sim_time else []
        elif kind == 'string':
            mutations += ['control_characters', 'nul', 'long_string', 'garbage_name',
                          'registry_name', 'registry_name']
        elif kind == 'double_array':
            mutations += ['non_finite', 'wrong_length', 'huge_array', 'out_of_range', 'gentle',
                          'extreme']
            if any(target.name.endswith(s) for s in _SEMANTIC_RULES):
                mutations.append('semantic')
        mutation = self.choice([m for m in mutations if m not in self.excluded]
                               or ['unknown_name'])
        if mutation == 'extreme' and (target.name.split('.')[0] in running
                                      or target.name in PLANT_TUNABLES):
            mutation = 'gentle'          # nor a running law or observer, nor the sim's world
        if mutation == 'out_of_range' and (spec is None or (
                spec.minimum is None and spec.maximum is None)):
            mutation = 'wrong_type'
        label, value = getattr(self, f'_{mutation}')(target)
        name = target.name
        if mutation == 'unknown_name':
            declared = {t.name for t in targets}
            while name in declared:
                name = self._undeclared_name(target)
        if target.read_only and mutation != 'unknown_name':
            label = 'invalid'
        return Element(ParameterMsg(name=name, value=value), label, mutation)

    # --- mutations: (label, value) ---------------------------------------------------
    def _undeclared_name(self, target: Target) -> str:
        """A name close to a declared one, or garbage (no NUL: the middleware would cut the
        name there, possibly to a declared one)."""
        name = target.name
        return self.choice((name + 'x', name.upper() if name.upper() != name else name + '_',
                            name + '.' + name, 'x' * 300, '.',
                            name.replace('.', '..') if '.' in name else name + '..',
                            'ünïcode.' + name, name + '/extra', 'garbage_' + str(
                                int(self.rng.integers(1_000_000)))))

    def _unknown_name(self, target: Target) -> tuple[str, ParameterValue]:
        """Any value (under a name no node declares: see _undeclared_name)."""
        return 'invalid', self.choice((value_of('double', 1.0), value_of('string', 'lqr'),
                                       value_of('bool', True), value_of('integer', 3)))

    def _wrong_type(self, target: Target) -> tuple[str, ParameterValue]:
        options = {
            'double': [value_of('string', '1.0'), value_of('bool', True),
                       value_of('string_array', ['1.0']), value_of('bool_array', [True]),
                       value_of('byte_array', [b'\x01'])],
            'integer': [value_of('double', 5.5), value_of('string', '5'),
                        value_of('bool', False), value_of('integer_array', [5])],
            'bool': [value_of('integer', 1), value_of('string', 'true'),
                     value_of('double', 0.0), value_of('bool_array', [True, False])],
            'string': [value_of('integer', 3), value_of('double', 1.5), value_of('bool', True),
                       value_of('string_array', ['lqr'])],
            'double_array': [value_of('double', -1.0), value_of('string', '[-1.0]'),
                             value_of('bool_array', [True] * 4),
                             value_of('string_array', ['-1.0'] * 4),
                             value_of('byte_array', [b'\x00'] * 4)],
        }.get(target.kind, [value_of('double', 1.0), value_of('string', 'x')])
        return 'invalid', self.choice(options)

    def _type_id(self, target: Target) -> tuple[str, ParameterValue]:
        """A type id no ParameterType has (rclpy's Parameter.Type(...) raises on it)."""
        value = ParameterValue(type=int(self.choice((10, 42, 255))))
        value.double_value = 1.0
        return 'invalid', value

    def _not_set(self, target: Target) -> tuple[str, ParameterValue]:
        """NOT_SET: undeclares a dynamically typed parameter, refused for a static one."""
        return 'invalid', ParameterValue(type=ParameterType.PARAMETER_NOT_SET)

    def _read_only(self, target: Target) -> tuple[str, ParameterValue]:
        return 'invalid', target.original

    def _non_finite(self, target: Target) -> tuple[str, ParameterValue]:
        bad = float(self.choice((math.nan, math.inf, -math.inf)))
        if target.kind == 'double':
            return 'invalid', value_of('double', bad)
        values = self._array_default(target)
        values[int(self.rng.integers(len(values)))] = bad
        return 'invalid', value_of('double_array', values)

    def _out_of_range(self, target: Target) -> tuple[str, ParameterValue]:
        spec = target.spec
        sides = [s for s in ('below', 'above') if getattr(
            spec, 'minimum' if s == 'below' else 'maximum') is not None]
        side = self.choice(sides)
        edge = spec.minimum if side == 'below' else spec.maximum
        step = max(1.0, abs(edge)) * float(self.choice((1e-3, 1.0, 1e6)))
        if target.kind == 'integer':
            value = int(edge) + (-1 if side == 'below' else 1) * max(1, int(step))
            value = max(-2 ** 63, min(2 ** 63 - 1, value))
            return 'invalid', value_of('integer', value)
        value = edge - step if side == 'below' else edge + step
        if target.kind == 'double':
            return 'invalid', value_of('double', value)
        values = self._array_default(target)
        values[int(self.rng.integers(len(values)))] = value
        return 'invalid', value_of('double_array', values)

    def _array_default(self, target: Target) -> list[float]:
        values = list(target.original.double_array_value)
        return values if values else [0.0]

    def _wrong_length(self, target: Target) -> tuple[str, ParameterValue]:
        spec = target.spec
        values = self._array_default(target)
        if spec is not None and spec.length is not None:
            length = self.choice([n for n in (0, spec.length - 1, spec.length + 1, 64)
                                  if n != spec.length])
        else:
            length = self.choice((0, (spec.max_length if spec else 64) + 1))
        return 'invalid', value_of('double_array', (values * (length + 1))[:length])

    def _huge_array(self, target: Target) -> tuple[str, ParameterValue]:
        values = self._array_default(target)
        return 'invalid', value_of('double_array', (values * HUGE_ARRAY)[:HUGE_ARRAY])

    def _semantic(self, target: Target) -> tuple[str, ParameterValue]:
        length = len(self._array_default(target))
        rule = next(r for suffix, r in _SEMANTIC_RULES.items() if target.name.endswith(suffix))
        return 'invalid', value_of('double_array', rule(self.rng, length))

    def _gentle(self, target: Target) -> tuple[str, ParameterValue]:
        """A valid value close to the start value (a bool flipped; use_sim_time only with
        toggle_use_sim_time)."""
        original = target.original
        if target.kind == 'bool':
            return 'valid', value_of('bool', not original.bool_value)
        if target.kind == 'integer':
            value = original.integer_value + int(self.choice((1, 2)))
            return 'valid', value_of('integer', self._clip(target, value))
        if target.kind == 'double':
            factor = float(self.rng.uniform(0.5, 2.0))
            value = original.double_value * factor if original.double_value else 0.1 * factor
            return 'valid', value_of('double', self._clip(target, value))
        values = [self._clip(target, v * float(self.rng.uniform(0.8, 1.25)))
                  for v in self._array_default(target)]
        return 'valid', value_of('double_array', values)

    def _clip(self, target: Target, value):
        spec = target.spec
        if spec is None:
            return value
        if spec.minimum is not None:
            value = max(value, type(value)(spec.minimum))
        if spec.maximum is not None:
            value = min(value, type(value)(spec.maximum))
        return value

    def _extreme(self, target: Target) -> tuple[str, ParameterValue]:
        """An in-range value at an edge, or +-1e80 .. 1e300 where the range is open."""
        spec = target.spec
        huge = float(self.choice((1e80, 1e100, 1e300)))
        if target.kind == 'integer':
            edge = spec.maximum if spec and spec.maximum is not None else 2 ** 63 - 1
            return 'extreme', value_of('integer', int(edge))
        if target.kind == 'double':
            options = [v for v in ((spec.minimum, spec.maximum) if spec else ())
                       if v is not None] or [huge, -huge]
            return 'extreme', value_of('double', float(self.choice(options)))
        values = self._array_default(target)
        signs = [math.copysign(1.0, v) if v else 1.0 for v in values]
        edge = None
        if spec is not None:
            edge = spec.maximum if spec.maximum is not None and math.isfinite(spec.maximum) \
                else None
        if self.rng.random() < 0.5 or edge is None:
            values = [s * huge for s in signs]
        else:
            values = [float(edge)] * len(values)
        if spec is not None and spec.length is None:
            values = (values * spec.max_length)[:spec.max_length]
        return 'extreme', value_of('double_array', values)

    def _control_characters(self, target: Target) -> tuple[str, ParameterValue]:
        base = target.original.string_value or 'lqr'
        position = int(self.rng.integers(len(base) + 1))
        text = base[:position] + self.choice(CONTROL_CHARACTERS) + base[position:]
        return 'invalid', value_of('string', text)

    def _nul(self, target: Target) -> tuple[str, ParameterValue]:
        """An embedded NUL: the C string the middleware carries ends there, so the node sees
        the prefix (a registry name is as valid as any)."""
        prefix = self.choice((*REGISTRY_NAMES, '', 'x'))
        text = prefix + '\x00' + self.choice(('garbage', 'lqr', '\x00'))
        return ('name' if prefix in REGISTRY_NAMES else 'invalid'), value_of('string', text)

    def _long_string(self, target: Target) -> tuple[str, ParameterValue]:
        base = target.original.string_value or 'lqr'
        return 'invalid', value_of('string', base + 'x' * (MAX_STRING_LENGTH + int(
            self.choice((1, 1000, 100_000)))))

    def _garbage_name(self, target: Target) -> tuple[str, ParameterValue]:
        while True:
            text = self.choice(('LQR', 'lqr ', ' lqr', 'Luenberger', 'none ', 'null', '',
                                'lqr,pole_placement', '../../etc/passwd', 'ünïcode',
                                ''.join(chr(int(c)) for c in self.rng.integers(97, 123, 6))))
            if text not in REGISTRY_NAMES:
                return 'invalid', value_of('string', text)

    def _registry_name(self, target: Target) -> tuple[str, ParameterValue]:
        return 'name', value_of('string', self.choice(REGISTRY_NAMES))


# --- the node ------------------------------------------------------------------------------
@dataclass
class FuzzConfig:
    seed: int = 0
    messages: int = 10_000
    parameter_sets: int = 2_000
    rate: float = 400.0                   # messages per second
    topics: tuple[str, ...] = TOPICS
    nodes: tuple[str, ...] = NODES
    vehicle_profile: str = 'remus_thesis'
    final_setpoint: float | None = 0.0    # depth_setpoint sent at the end (None: none)
    service_timeout: float = 10.0         # s for one parameter request
    discovery_timeout: float = 30.0       # s for the topics' subscribers and the services
    toggle_use_sim_time: bool = False
    excluded_mutations: tuple[str, ...] = ()      # parameter mutations not sent (triage)
    excluded_cases: tuple[str, ...] = ()          # message cases containing these: not sent


@dataclass
class NodeState:
    """The fuzzer's dealings with one target node."""

    client: AsyncParameterClient
    targets: list[Target] = field(default_factory=list)
    running: set[str] = field(default_factory=set)   # law / observer names that run
    ready: bool = False
    sent: int = 0
    queue: list = field(default_factory=list)        # requests to send before random ones
    pending: object = None                # (future, elements, atomic, sent at) or None
    restoring: object = None              # (future, names, sent at) or None
    failed: str | None = None


class FuzzNode(Node):
    """Publishes the adversarial messages at `rate` and keeps one parameter request in flight
    per target node; `finished` once both are done (or a node's services never came)."""

    def __init__(self, config: FuzzConfig, namespace: str = '', **kwargs) -> None:
        super().__init__('auv_fuzz', namespace=namespace, **kwargs)
        self.config = config
        seeds = np.random.SeedSequence(config.seed).spawn(2)
        bounds = plausible_range(load_profile(config.vehicle_profile))
        self.messages = MessageFactory(np.random.default_rng(seeds[0]), bounds)
        self.parameter_factory = ParameterFactory(np.random.default_rng(seeds[1]),
                                                  config.toggle_use_sim_time,
                                                  config.excluded_mutations)
        self.publishers_by_topic = {
            topic: self.create_publisher(MESSAGE_TYPES[topic], topic, SUITE_QOS,
                                         event_callbacks=OUTPUT_EVENTS)
            for topic in config.topics}
        self.nodes = {name: NodeState(AsyncParameterClient(self, name)) for name in config.nodes}
        self.started = time.monotonic()
        self.sent = 0
        self.cases: dict[str, Counter] = defaultdict(Counter)
        self.unsendable: Counter = Counter()
        self.results: dict[str, Counter] = defaultdict(Counter)   # node -> label:outcome
        self.mutations: Counter = Counter()                        # mutation:outcome
        self.accepted_invalid: list[str] = []
        self.accepted_other: Counter = Counter()                    # examples of acceptances
        self.refusals: dict[str, str] = {}                          # mutation -> one reason
        self.restore_failures: list[str] = []
        self.timeouts: list[str] = []
        self.response_times: list[float] = []
        self.topics_unmatched: list[str] = []
        self._order: list[str] = []
        self._last_publish = time.monotonic()
        self._publishing = False
        self.messages_done_s: float | None = None

    # --- the run ----------------------------------------------------------------------
    def step(self) -> None:
        """Called between spins: discovery, publishing, parameter requests."""
        now = time.monotonic()
        if not self._publishing:
            waited = now - self.started
            unmatched = [t for t, p in self.publishers_by_topic.items()
                         if p.get_subscription_count() == 0]
            if not unmatched or waited > self.config.discovery_timeout:
                self.topics_unmatched = unmatched
                self._publishing = True
                self._last_publish = now
        elif self.sent < self.config.messages:
            due = int((now - self._last_publish) * self.config.rate)
            if due > 0:
                # At most `rate`: a backlog (this process starved) is dropped, not sent as a
                # burst.
                self._last_publish = now if due > MAX_BURST else \
                    self._last_publish + due / self.config.rate
                for _ in range(min(due, self.config.messages - self.sent, MAX_BURST)):
                    self._publish_one()
        per_node = self._share()
        for name, state in self.nodes.items():
            self._step_node(name, state, per_node[name], now)

    def _share(self) -> dict[str, int]:
        names = list(self.nodes)
        base, extra = divmod(self.config.parameter_sets, len(names))
        return {name: base + (1 if i < extra else 0) for i, name in enumerate(names)}

    @property
    def finished(self) -> bool:
        messages_done = self.sent >= self.config.messages or (
            self._publishing and not self.publishers_by_topic)
        share = self._share()
        return messages_done and all(
            state.failed or (state.sent >= share[name] and state.pending is None
                             and state.restoring is None)
            for name, state in self.nodes.items())

    def _publish_one(self) -> None:
        if not self._order:
            order = self.messages.rng.permutation(len(self.publishers_by_topic))
            topics = list(self.publishers_by_topic)
            self._order = [topics[i] for i in order]
        topic = self._order.pop()
        now_ns = self.get_clock().now().nanoseconds
        for _ in range(MAX_DRAWS):
            message, case = self.messages.make(topic, now_ns)
            if not any(part in case for part in self.config.excluded_cases):
                break
        else:
            self.sent += 1
            return
        try:
            self.publishers_by_topic[topic].publish(message)
        except Exception as exc:      # a message the middleware refuses is a finding too
            self.unsendable[f'{topic}:{case}:{type(exc).__name__}'] += 1
        self.cases[topic][case] += 1
        self.sent += 1
        if self.sent == self.config.messages:
            self.messages_done_s = time.monotonic() - self.started

    def publish_final_setpoint(self) -> None:
        if self.config.final_setpoint is None or 'depth_setpoint' not in \
                self.publishers_by_topic:
            return
        msg = PointStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = WORLD_FRAME
        msg.point.z = float(self.config.final_setpoint)
        self.publishers_by_topic['depth_setpoint'].publish(msg)

    # --- parameters -----------------------------------------------------------------
    def _step_node(self, name: str, state: NodeState, share: int, now: float) -> None:
        if state.failed:
            return
        if not state.ready:
            if state.pending is None:
                if state.client.services_are_ready():
                    state.pending = ('list', state.client.list_parameters(), now)
                elif now - self.started > self.config.discovery_timeout:
                    state.failed = (f'parameter services of {name} not found within '
                                    f'{self.config.discovery_timeout:g} s')
            else:
                self._discover(name, state, now)
            return
        if state.restoring is not None:
            future, names, sent_at = state.restoring
            if future.done():
                state.restoring = None
                result = future.result()
                if result is None or not result.result.successful:
                    self.restore_failures.append(
                        f'{name}: {names}: {getattr(result, "result", None)}')
            elif now - sent_at > self.config.service_timeout:
                state.restoring = None
                self.timeouts.append(f'{name}: restore {names}')
            return
        if state.pending is not None:
            future, elements, atomic, sent_at = state.pending
            if future.done():
                state.pending = None
                self.response_times.append(now - sent_at)
                self._record(name, state, elements, atomic, future.result())
            elif now - sent_at > self.config.service_timeout:
                state.pending = None
                self.timeouts.append(f'{name}: ' + '; '.join(e.describe() for e in elements))
            return
        if state.sent < share:
            elements, atomic = state.queue.pop(0) if state.queue else \
                self.parameter_factory.request(state.targets, state.running)
            messages = [e.message for e in elements]
            try:
                future = (state.client.set_parameters_atomically(messages) if atomic
                          else state.client.set_parameters(messages))
            except Exception as exc:
                self.unsendable[f'parameters:{type(exc).__name__}'] += 1
                state.sent += 1
                return
            state.sent += 1
            state.pending = (future, elements, atomic, now)

    def _discover(self, name: str, state: NodeState, now: float) -> None:
        """list_parameters, then get_parameters and describe_parameters: the targets."""
        stage, future, sent_at = state.pending[:3]
        if not future.done():
            if now - sent_at > self.config.service_timeout:
                state.failed = f'{name} did not answer {stage}_parameters'
            return
        result = future.result()
        if stage == 'list':
            names = list(result.result.names)
            state.pending = ('get', _Both(state.client.get_parameters(names),
                                          state.client.describe_parameters(names)), now, names)
            return
        values, descriptors = result
        names = state.pending[3]
        declared = declared_parameters(DECLARATIONS.get(name, ()))
        for parameter_name, value, descriptor in zip(names, values.values,
                                                     descriptors.descriptors):
            spec = declared.get(parameter_name)
            kind = spec.kind if spec else _KIND_OF_TYPE.get(descriptor.type, 'other')
            state.targets.append(Target(parameter_name, kind, bool(descriptor.read_only),
                                        value, spec))
            if parameter_name in SELECTORS:
                state.running.add(value.string_value)
        state.queue = self.parameter_factory.sweep(state.targets)
        state.pending = None
        state.ready = True

    def _record(self, name: str, state: NodeState, elements: list[Element], atomic: bool,
                response) -> None:
        results = [response.result] * len(elements) if atomic else list(response.results)
        accepted = []
        for element, result in zip(elements, results):
            outcome = 'accepted' if result.successful else 'refused'
            self.results[name][f'{element.label}:{outcome}'] += 1
            self.mutations[f'{element.mutation}:{outcome}'] += 1
            if result.successful:
                accepted.append(element)
                if element.label == 'invalid':
                    self.accepted_invalid.append(f'{name}: {element.describe()}'
                                                 + (' (atomic set)' if atomic else ''))
                elif len(self.accepted_other) < 200:
                    self.accepted_other[f'{name}: {element.describe()}'] += 1
            elif len(elements) == 1 or not atomic:     # the reason is this element's
                self.refusals.setdefault(element.mutation, f'{name}: {result.reason[:200]}')
        originals = {t.name: t.original for t in state.targets}
        restore = {e.message.name: originals[e.message.name] for e in accepted
                   if e.message.name in originals}
        if restore:
            future = state.client.set_parameters_atomically(
                [ParameterMsg(name=n, value=v) for n, v in restore.items()])
            state.restoring = (future, sorted(restore), time.monotonic())

    # --- the report -----------------------------------------------------------------
    def report(self) -> dict:
        times = sorted(self.response_times)
        return {
            'seed': self.config.seed,
            'messages_sent': self.sent,
            'messages_by_topic': {t: sum(c.values()) for t, c in self.cases.items()},
            'message_cases': {t: dict(sorted(c.items())) for t, c in self.cases.items()},
            'topics_without_subscribers': self.topics_unmatched,
            'unsendable': dict(self.unsendable),
            'parameter_requests': {n: s.sent for n, s in self.nodes.items()},
            'parameter_results': {n: dict(sorted(c.items())) for n, c in self.results.items()},
            'mutations': dict(sorted(self.mutations.items())),
            'accepted_invalid': self.accepted_invalid,
            'accepted_examples': sorted(self.accepted_other),
            'refusal_examples': self.refusals,
            'restore_failures': self.restore_failures,
            'timeouts': self.timeouts,
            'node_failures': {n: s.failed for n, s in self.nodes.items() if s.failed},
            'response_time_s': {'median': times[len(times) // 2] if times else None,
                                'max': times[-1] if times else None},
            'messages_done_s': self.messages_done_s and round(self.messages_done_s, 2),
            'wall_s': round(time.monotonic() - self.started, 2),
        }


class _Both:
    """Two futures as one: done when both are, result() the pair."""

    def __init__(self, first, second) -> None:
        self.first, self.second = first, second

    def done(self) -> bool:
        return self.first.done() and self.second.done()

    def result(self):
        return self.first.result(), self.second.result()


def run(config: FuzzConfig, args: list[str] | None = None, namespace: str = '',
        use_sim_time: bool = False) -> dict:
    """Fuzz the loop on this process's ROS domain until done or SIGINT/SIGTERM (then the
    report says `interrupted`); the report."""
    stop = init_with_stop_flag(args or [])
    node = FuzzNode(config, namespace,
                    parameter_overrides=[Parameter('use_sim_time', value=use_sim_time)])
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not node.finished and not stop:
            node.step()
            executor.spin_once(timeout_sec=SPIN_PERIOD)
        for _ in range(FINAL_SETPOINT_REPEATS if not stop else 0):
            node.publish_final_setpoint()
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=SPIN_PERIOD)
        return {**node.report(), 'interrupted': bool(stop)}
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def parse_arguments(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(
        prog='python -m auv_tools.fuzz',
        description='Send adversarial messages and parameter sets to a running auv loop on '
                    'this ROS domain (ROS_DOMAIN_ID), then print a JSON report.')
    parser.add_argument('--seed', type=int, default=0, help='seed of the content (default 0)')
    parser.add_argument('--messages', type=int, default=10_000,
                        help='adversarial messages, spread over the topics (default 10000)')
    parser.add_argument('--parameter-sets', type=int, default=2_000,
                        help='parameter requests, spread over the nodes (default 2000)')
    parser.add_argument('--rate', type=float, default=400.0,
                        help='messages per second (default 400)')
    parser.add_argument('--topics', nargs='+', default=list(TOPICS), choices=TOPICS)
    parser.add_argument('--nodes', nargs='*', default=list(NODES),
                        help='node names to send parameters to (default the three)')
    parser.add_argument('--namespace', default='', help='namespace of the loop (e.g. /auv1)')
    parser.add_argument('--vehicle-profile', default='remus_thesis',
                        help='profile whose plausibility bounds the values go beyond')
    parser.add_argument('--final-setpoint', type=float, default=0.0,
                        help='depth_setpoint (m) sent at the end (default 0.0)')
    parser.add_argument('--no-final-setpoint', action='store_true')
    parser.add_argument('--service-timeout', type=float, default=10.0)
    parser.add_argument('--discovery-timeout', type=float, default=30.0)
    parser.add_argument('--toggle-use-sim-time', action='store_true',
                        help='also send use_sim_time true/false (valid, set back at once)')
    parser.add_argument('--use-sim-time', action='store_true',
                        help='stamp "now" from /clock (a lockstep loop)')
    parser.add_argument('--exclude-mutations', nargs='*', default=[],
                        help='parameter mutations not to send (triage), e.g. type_id not_set')
    parser.add_argument('--exclude-cases', nargs='*', default=[],
                        help='message cases not to send (triage): a case containing any of '
                             'these, e.g. plausible_foreign_stamp @hour_behind')
    parser.add_argument('--report', help='write the JSON report to this file too')
    options, ros_args = parser.parse_known_args(argv)
    if options.messages < 0 or options.parameter_sets < 0 or options.rate <= 0:
        parser.error('--messages and --parameter-sets must be >= 0, --rate > 0')
    return options, ros_args


def main(argv: list[str] | None = None) -> int:
    options, ros_args = parse_arguments(sys.argv[1:] if argv is None else argv)
    config = FuzzConfig(
        seed=options.seed, messages=options.messages, parameter_sets=options.parameter_sets,
        rate=options.rate, topics=tuple(options.topics), nodes=tuple(options.nodes),
        vehicle_profile=options.vehicle_profile,
        final_setpoint=None if options.no_final_setpoint else options.final_setpoint,
        service_timeout=options.service_timeout, discovery_timeout=options.discovery_timeout,
        toggle_use_sim_time=options.toggle_use_sim_time,
        excluded_mutations=tuple(options.exclude_mutations),
        excluded_cases=tuple(options.exclude_cases))
    report = run(config, ['auv_fuzz', *ros_args], options.namespace, options.use_sim_time)
    text = json.dumps(report, indent=1, sort_keys=True)
    print(text)
    if options.report:
        with open(options.report, 'w') as handle:
            handle.write(text)
    return 1 if report['node_failures'] or report['interrupted'] else 0


if __name__ == '__main__':
    raise SystemExit(main())
