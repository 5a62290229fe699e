"""The depth reference a control law tracks (thesis 4.7): the value and the derivatives the
tracking laws need, and the generators the controller can run (constant, step, ramp, sine,
waypoints with rate-limited transitions). Regulation is the constant case."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

REFERENCE_TYPES = ('setpoint', 'constant', 'step', 'ramp', 'sine', 'waypoints')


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

    def __post_init__(self) -> None:
        if self.kind not in REFERENCE_TYPES:
            raise ValueError(f'reference.type {self.kind!r}: valid are {list(REFERENCE_TYPES)}')
        values = (self.depth, self.target_depth, self.start_time, self.rate, self.amplitude,
                  self.period, self.dwell, self.max_rate, *self.waypoints)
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
