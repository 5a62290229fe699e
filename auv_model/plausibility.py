"""Physical plausibility of what the nodes receive and publish (ROS-free): bounds derived from
the vehicle profile, beyond which a value is not a state the vehicle can be in, and the stamp
check every input passes.

The bounds (docs/bad_input.md) refuse values no vehicle of the profile can have, not unusual
ones; they are wide enough for every run of the thesis campaign (ideal fin, peaking observers):

- depth |z| <= the profile's rated `max_depth` (REMUS 100: 100 m);
- pitch |theta| <= pi (a pitch from a quaternion is always within; a state estimate's too);
- heave velocity |w| <= HEAVE_SPEED_FACTOR * u, pitch rate |q| <= PITCH_RATE_FACTOR * u per
  metre (u the surge speed of eq. 3.1: 200 m/s and 200 rad/s for u = 2 m/s). With the ideal
  fin, a normal-form law on the non-minimum-phase vehicle passes 20 rad/s of pitch rate
  before its pitch reaches 60 deg (tests/test_core_laws_closed_loop.py): the bounds leave
  that loss of pitch observable and refuse only values no model state reaches;
- stern-plane command |d| <= COMMAND_BOUND rad: beyond, a command is rejected, not saturated
  (with a fin limit set, commands within the bound are saturated to the limit). The ideal fin
  of the thesis reaches 142 rad in its campaign; 1e3 rad is still integrable over a period,
  1e308 is not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from auv_model.profiles import VehicleProfile

HEAVE_SPEED_FACTOR = 100.0
PITCH_RATE_FACTOR = 100.0
COMMAND_BOUND = 1.0e3          # rad
# A stamp more than this ahead of the receiver's clock is rejected (same-host clocks agree to
# microseconds; this leaves room for hosts synchronised by NTP). In lockstep the receivers
# add two sample periods (a sample may arrive just before the /clock that announces it).
FUTURE_STAMP_TOLERANCE = 0.5   # s
# A stamp more than this behind the receiver's clock is too old to act on (and, coming from a
# second node, would otherwise pass for a restarted source). A real restart in lockstep moves
# the receiver's clock (/clock) back with it, so its samples are never too old.
STAMP_MAX_AGE = 1.0            # s


@dataclass(frozen=True)
class PlausibleRange:
    """Bounds on |value| for each quantity; `*_violation` return a counter key or None."""

    depth: float                 # m
    heave_velocity: float        # m/s
    pitch_rate: float            # rad/s
    command: float = COMMAND_BOUND
    pitch: float = math.pi       # rad

    @classmethod
    def for_vehicle(cls, surge_speed: float, max_depth: float) -> 'PlausibleRange':
        """The bounds of a vehicle with surge speed u (m/s) and rated depth (m)."""
        return cls(depth=max_depth, heave_velocity=HEAVE_SPEED_FACTOR * surge_speed,
                   pitch_rate=PITCH_RATE_FACTOR * surge_speed)

    def depth_violation(self, depth: float, what: str = 'depth') -> str | None:
        return _bounded(depth, self.depth, what)

    def imu_violation(self, pitch: float, pitch_rate: float) -> str | None:
        return _bounded(pitch, self.pitch, 'imu') or _bounded(pitch_rate, self.pitch_rate,
                                                              'imu')

    def state_violation(self, x: Sequence[float], what: str = 'state') -> str | None:
        """[z, theta, w, q] within the bounds, else `<what>_not_finite` / `_implausible`."""
        for value, bound in zip(x, (self.depth, self.pitch, self.heave_velocity,
                                    self.pitch_rate)):
            violation = _bounded(float(value), bound, what)
            if violation:
                return violation
        return None

    def command_violation(self, value: float, what: str = 'command') -> str | None:
        return _bounded(value, self.command, what)

    def describe(self) -> str:
        """The bounds in one line, for logs and refusals."""
        return (f'|z| <= {self.depth:g} m, |theta| <= {self.pitch:.4g} rad, |w| <= '
                f'{self.heave_velocity:g} m/s, |q| <= {self.pitch_rate:g} rad/s, |d| <= '
                f'{self.command:g} rad')


def _bounded(value: float, bound: float, what: str) -> str | None:
    if not math.isfinite(value):
        return f'{what}_not_finite'
    if abs(value) > bound:
        return f'{what}_implausible'
    return None


def stamp_in_future(stamp_ns: int, now_ns: int, tolerance_ns: int) -> bool:
    """A stamp more than `tolerance_ns` ahead of the receiver's clock `now_ns` (never valid:
    accepting it would make every later, correctly stamped sample look out of order)."""
    return stamp_ns - now_ns > tolerance_ns


def stamp_too_old(stamp_ns: int, now_ns: int, max_age_ns: int = round(STAMP_MAX_AGE * 1e9)
                  ) -> bool:
    """A stamp more than `max_age_ns` behind the receiver's clock `now_ns`."""
    return now_ns - stamp_ns > max_age_ns


def future_tolerance_ns(lockstep: bool, period_s: float,
                        tolerance_s: float = FUTURE_STAMP_TOLERANCE) -> int:
    """The future-stamp tolerance of a receiver (ns): `tolerance_s`, plus two sample periods
    in lockstep."""
    return round((tolerance_s + (2.0 * period_s if lockstep else 0.0)) * 1e9)


def plausible_range(profile: VehicleProfile) -> PlausibleRange:
    """The bounds of a vehicle profile (its surge speed and rated depth)."""
    return PlausibleRange.for_vehicle(profile.u, profile.max_depth)
