"""The depth reference a control law tracks (thesis 4.7): the value and the derivatives the
tracking laws need, and the generators the controller can run (constant, step, ramp, sine,
waypoints with rate-limited transitions, and `feasible`: a step the actuator can follow,
issue 10). Regulation is the constant case."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:                     # only for the annotation: no import cycle at run time
    from auv_model.model import DivingPlaneModel

REFERENCE_TYPES = ('setpoint', 'constant', 'step', 'ramp', 'sine', 'waypoints', 'feasible')
# The pitch limit of MSS's REMUS 100 depth autopilot (Fossen, PythonVehicleSimulator
# remus100.py: the depth loop saturates the commanded pitch at 30 deg).
DEFAULT_MAX_PITCH = math.radians(30.0)
# The default depth acceleration of `feasible` is this share of what the fin can hold
# (fin_depth_acceleration): the rest of the fin stays free for holding the unstable mode and
# for the tracking error; a share of 1 would leave the law no authority while accelerating.
ACCELERATION_SHARE = 0.5


def fin_depth_acceleration(model: 'DivingPlaneModel') -> float:
    """The depth acceleration (m/s^2) the stern plane holds at its angle limit D in a steady
    pitching motion, from thesis eq. 3.2: rows 3-4 at w' = q' = 0 give the steady pitch rate
    per fin angle, q/d = (A41 B31 - A31 B41) / (A31 A42 - A32 A41), and row 1 at small pitch
    z'' = -u q, so |z''| = u |q/d| D. inf for the ideal actuator."""
    limit = model.actuator.angle_limit
    if math.isinf(limit):
        return math.inf
    block = np.array([[model.A31, model.A32], [model.A41, model.A42]])
    _, q_per_fin = np.linalg.solve(block, -np.array([model.B31, model.B41]))
    return model.u * abs(float(q_per_fin)) * limit


@dataclass(frozen=True)
class Reference:
    depth: float = 0.0           # m, positive down
    rate: float = 0.0            # m/s
    acceleration: float = 0.0    # m/s^2


@dataclass(frozen=True)
class ReferenceSpec:
    """A reference trajectory in time t (s) since the start of the run.

    constant:  depth
    step:      depth until start_time, then target_depth
    ramp:      depth until start_time, then towards target_depth at |rate|, then hold
    sine:      depth + amplitude sin(2 pi t / period)
    waypoints: waypoints[0] until start_time, then each next waypoint reached at max_rate
               (linear, rate-limited transitions) and held for dwell s
    setpoint:  not generated: the depth_setpoint topic (derivatives 0)
    feasible:  depth until start_time, then to target_depth with |rate| <= speed
               sin(max_pitch) (the depth rate at that pitch, eq. 3.2 row 1 with w = 0) and
               |acceleration| <= max_acceleration: raised-cosine acceleration pulses
               (a = A (1 - cos(2 pi t / Ta)) / 2) around a cruise at the top rate, so depth,
               rate and acceleration are continuous and the jerk bounded (A pi / Ta). A step
               of D m takes D / V + Ta s, V = min(speed sin(max_pitch), sqrt(A D / 2)),
               Ta = 2 V / A. speed = 0 and max_acceleration = 0 stand for the vehicle's:
               `for_model` sets u and ACCELERATION_SHARE * fin_depth_acceleration
    """

    kind: str = 'setpoint'
    depth: float = 0.0
    target_depth: float = 0.0
    start_time: float = 0.0
    rate: float = 0.1
    amplitude: float = 1.0
    period: float = 20.0
    waypoints: tuple[float, ...] = field(default_factory=tuple)
    dwell: float = 10.0
    max_rate: float = 0.2
    max_pitch: float = DEFAULT_MAX_PITCH     # rad, feasible
    speed: float = 0.0                       # m/s, feasible; 0: the vehicle's u (for_model)
    max_acceleration: float = 0.0            # m/s^2, feasible; 0: from the fin (for_model)

    def __post_init__(self) -> None:
        if self.kind not in REFERENCE_TYPES:
            raise ValueError(f'reference.type {self.kind!r}: valid are {list(REFERENCE_TYPES)}')
        values = (self.depth, self.target_depth, self.start_time, self.rate, self.amplitude,
                  self.period, self.dwell, self.max_rate, self.max_pitch, self.speed,
                  self.max_acceleration, *self.waypoints)
        if not all(math.isfinite(v) for v in values):
            raise ValueError('reference parameters must be finite')
        if self.kind == 'ramp' and self.rate <= 0.0:
            raise ValueError('reference.rate must be > 0 for a ramp')
        if self.kind == 'sine' and self.period <= 0.0:
            raise ValueError('reference.period must be > 0 for a sine')
        if self.kind == 'waypoints':
            if not self.waypoints:
                raise ValueError('reference.waypoints must list at least one depth')
            if self.max_rate <= 0.0 or self.dwell < 0.0:
                raise ValueError('reference.max_rate must be > 0 and reference.dwell >= 0')
        if self.kind == 'feasible':
            if not 0.0 < self.max_pitch < 0.5 * math.pi:
                raise ValueError(f'reference.max_pitch = {self.max_pitch:g} rad: must be in '
                                 '(0, pi/2) for a feasible reference (the depth rate is '
                                 'speed sin(max_pitch))')
            if self.speed < 0.0 or self.max_acceleration < 0.0:
                raise ValueError('reference.speed and reference.max_acceleration must be >= 0 '
                                 '(0: the vehicle\'s surge speed and fin acceleration)')

    def for_model(self, model: 'DivingPlaneModel') -> 'ReferenceSpec':
        """This spec with speed = 0 and max_acceleration = 0 of a `feasible` reference
        replaced by the vehicle's u and ACCELERATION_SHARE * fin_depth_acceleration(model);
        ValueError with the reason when the model has no fin limit to take it from."""
        if self.kind != 'feasible':
            return self
        speed = self.speed or model.u
        acceleration = self.max_acceleration
        if not acceleration:
            acceleration = ACCELERATION_SHARE * fin_depth_acceleration(model)
            if not math.isfinite(acceleration) or acceleration <= 0.0:
                raise ValueError('reference.max_acceleration = 0 takes the acceleration from '
                                 'the fin\'s angle limit, but the vehicle\'s actuator has none '
                                 '(ideal): set reference.max_acceleration > 0')
        return dataclasses.replace(self, speed=speed, max_acceleration=acceleration)

    @property
    def max_depth_rate(self) -> float:
        """speed sin(max_pitch) (m/s): the depth rate of a feasible reference's cruise."""
        return self.speed * math.sin(self.max_pitch)

    def at(self, t: float, setpoint: float = 0.0) -> Reference:
        """The reference at time t; `setpoint` is the topic value for kind 'setpoint'."""
        kind = self.kind
        if kind == 'setpoint':
            return Reference(setpoint)
        if kind == 'constant':
            return Reference(self.depth)
        if kind == 'step':
            return Reference(self.depth if t < self.start_time else self.target_depth)
        if kind == 'ramp':
            return _ramp(self.depth, self.target_depth, self.rate, t - self.start_time)
        if kind == 'sine':
            omega = 2.0 * math.pi / self.period
            return Reference(self.depth + self.amplitude * math.sin(omega * t),
                             self.amplitude * omega * math.cos(omega * t),
                             -self.amplitude * omega ** 2 * math.sin(omega * t))
        if kind == 'feasible':
            if self.speed <= 0.0 or self.max_acceleration <= 0.0:
                raise ValueError('a feasible reference needs speed and max_acceleration > 0: '
                                 'resolve it with ReferenceSpec.for_model(model)')
            return _smooth_step(self.depth, self.target_depth, self.max_depth_rate,
                                self.max_acceleration, t - self.start_time)
        return self._waypoint(t)

    def _waypoint(self, t: float) -> Reference:
        points = self.waypoints
        elapsed = t - self.start_time
        current = points[0]
        if elapsed <= 0.0:
            return Reference(current)
        for target in points[1:]:
            transition = abs(target - current) / self.max_rate
            if elapsed < transition:
                return _ramp(current, target, self.max_rate, elapsed)
            elapsed -= transition
            if elapsed < self.dwell:
                return Reference(target)
            elapsed -= self.dwell
            current = target
        return Reference(current)


def _ramp(start: float, target: float, rate: float, elapsed: float) -> Reference:
    """From start towards target at |rate| after `elapsed` s (accelerations at the corners
    are impulses and are left out)."""
    if elapsed <= 0.0:
        return Reference(start)
    distance = target - start
    travelled = rate * elapsed
    if travelled >= abs(distance):
        return Reference(target)
    return Reference(start + math.copysign(travelled, distance), math.copysign(rate, distance))


def _smooth_step(start: float, target: float, max_rate: float, max_acceleration: float,
                 elapsed: float) -> Reference:
    """From start to target in `elapsed` s: a raised-cosine acceleration pulse of peak A up
    to the rate V, a cruise at V, and the mirrored deceleration (ReferenceSpec, feasible)."""
    distance = abs(target - start)
    if elapsed <= 0.0 or distance == 0.0:
        return Reference(start if elapsed <= 0.0 else target)
    sign = math.copysign(1.0, target - start)
    peak = max_acceleration
    rate = min(max_rate, math.sqrt(0.5 * peak * distance))
    ramp = 2.0 * rate / peak                         # Ta: duration of each pulse
    total = distance / rate + ramp
    if elapsed >= total:
        return Reference(target)

    def pulse(s: float) -> tuple[float, float, float]:
        """(position, rate, acceleration) s into the accelerating pulse."""
        omega = 2.0 * math.pi / ramp
        return (0.5 * peak * (0.5 * s * s + (math.cos(omega * s) - 1.0) / omega ** 2),
                0.5 * peak * (s - math.sin(omega * s) / omega),
                0.5 * peak * (1.0 - math.cos(omega * s)))

    if elapsed < ramp:
        p, v, a = pulse(elapsed)
    elif elapsed <= total - ramp:
        p, v, a = 0.5 * rate * ramp + rate * (elapsed - ramp), rate, 0.0
    else:
        p, v, a = pulse(total - elapsed)
        p, a = distance - p, -a
    return Reference(start + sign * p, sign * v, sign * a)
