"""Step-response and effort metrics of a recorded run (ROS-free, used by the demo, the tests
and the analysis tools). Signals are sampled arrays; times in s."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def settling_time(t: np.ndarray, y: np.ndarray, target: float, band: float = 0.02) -> float:
    """First time after which |y - target| stays within band * |y(0) - target| (2 % default).
    NaN if the response never settles in the record, 0 if it starts inside the band."""
    t = np.asarray(t, dtype=float)
    error = np.abs(np.asarray(y, dtype=float) - target)
    step = error[0]
    if step == 0.0:
        return 0.0
    outside = np.nonzero(error > band * step)[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == len(t) - 1:
        return math.nan
    return float(t[last + 1] - t[0])


def overshoot_percent(y: np.ndarray, target: float) -> float:
    """Largest excursion past the target, in percent of the initial error |y(0) - target|."""
    y = np.asarray(y, dtype=float)
    step = y[0] - target
    if step == 0.0:
        return 0.0
    beyond = -(y - target) * math.copysign(1.0, step)
    return float(max(0.0, beyond.max()) / abs(step) * 100.0)


def peak_abs(u: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(u, dtype=float)))) if len(u) else math.nan


def peak_rate(t: np.ndarray, d: np.ndarray) -> float:
    """max |d_{i+1} - d_i| / (t_{i+1} - t_i) over consecutive samples (rad/s); NaN with fewer
    than two samples."""
    t = np.asarray(t, dtype=float)
    d = np.asarray(d, dtype=float)
    dt = np.diff(t)
    valid = dt > 0.0
    if not valid.any():
        return math.nan
    return float(np.max(np.abs(np.diff(d)[valid] / dt[valid])))


# A run diverged when its depth is not finite, or its final |depth error| exceeds
# DIVERGED_FACTOR times the largest of the initial error, the reference's half range and
# DIVERGED_ERROR: a lagging tracker or a slow regulator is not called diverged.
DIVERGED_ERROR = 0.5        # m
DIVERGED_FACTOR = 5.0


def diverged(depth: np.ndarray, reference: np.ndarray) -> bool:
    """Not finite, or a final |error| beyond DIVERGED_FACTOR x max(|initial error|, half the
    reference's range, DIVERGED_ERROR)."""
    if not np.all(np.isfinite(depth)):
        return True
    error = depth - reference
    scale = max(abs(error[0]), float(np.ptp(reference)) / 2.0, DIVERGED_ERROR)
    return bool(abs(error[-1]) > DIVERGED_FACTOR * scale)


def rms(values: np.ndarray) -> float:
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values ** 2))) if values.size else math.nan


@dataclass(frozen=True)
class StepMetrics:
    settling_time: float          # s, 2 % band
    overshoot_percent: float
    peak_stern_plane: float       # rad
    final_depth_error: float      # m, |z(t_end) - reference|
    final_estimate_error: float   # norm of x - x_hat at the end (NaN without an estimate)


def step_metrics(t: np.ndarray, depth: np.ndarray, reference: float, stern_plane: np.ndarray,
                 estimate_error: np.ndarray | None = None) -> StepMetrics:
    """The demo's table row from sampled depth, applied stern plane and estimate error rows."""
    final_estimate = math.nan
    if estimate_error is not None and len(estimate_error):
        final_estimate = float(np.linalg.norm(np.asarray(estimate_error)[-1]))
    return StepMetrics(
        settling_time=settling_time(t, depth, reference),
        overshoot_percent=overshoot_percent(depth, reference),
        peak_stern_plane=peak_abs(stern_plane),
        final_depth_error=float(abs(np.asarray(depth)[-1] - reference)),
        final_estimate_error=final_estimate,
    )


# --- Bag analysis metrics (auv_bag analyze): integrals use the trapezoid rule --------------

def _integral(t: np.ndarray, values: np.ndarray) -> float:
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float)
    if t.size < 2:
        return 0.0
    return float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(t)))


def rise_time(t: np.ndarray, y: np.ndarray, target: float, low: float = 0.1,
              high: float = 0.9) -> float:
    """Time to go from 10 % to 90 % of the way from y(0) to target (linearly interpolated).
    NaN if the response never gets 90 % of the way, 0 if it starts at the target."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    step = target - y[0]
    if step == 0.0:
        return 0.0
    fraction = (y - y[0]) / step

    def crossing(level: float) -> float:
        above = np.nonzero(fraction >= level)[0]
        if above.size == 0:
            return math.nan
        i = above[0]
        if i == 0:
            return float(t[0])
        f0, f1 = fraction[i - 1], fraction[i]
        return float(t[i - 1] + (level - f0) / (f1 - f0) * (t[i] - t[i - 1]))
    return crossing(high) - crossing(low)


def steady_state_error(t: np.ndarray, error: np.ndarray, tail: float = 0.1) -> float:
    """Mean |error| over the last `tail` fraction (10 % default) of the run's duration."""
    t = np.asarray(t, dtype=float)
    error = np.abs(np.asarray(error, dtype=float))
    if t.size == 0:
        return math.nan
    late = t >= t[-1] - tail * (t[-1] - t[0])
    return float(error[late].mean())


def iae(t: np.ndarray, error: np.ndarray) -> float:
    """Integral of the absolute error, int |e| dt."""
    return _integral(t, np.abs(np.asarray(error, dtype=float)))


def ise(t: np.ndarray, error: np.ndarray) -> float:
    """Integral of the squared error, int e^2 dt."""
    return _integral(t, np.asarray(error, dtype=float) ** 2)


def control_effort(t: np.ndarray, d: np.ndarray) -> float:
    """Control effort int d^2 dt of the applied stern plane (rad^2 s)."""
    return _integral(t, np.asarray(d, dtype=float) ** 2)


def time_at_limit(t: np.ndarray, d: np.ndarray, limit: float, tolerance: float = 1e-9) -> float:
    """Time the fin spends at its limit: the intervals [t_i, t_i+1) whose sample has
    |d_i| >= limit - tolerance (a sample-and-hold signal). 0 if limit <= 0 (no limit)."""
    t = np.asarray(t, dtype=float)
    d = np.abs(np.asarray(d, dtype=float))
    if limit <= 0.0 or t.size < 2:
        return 0.0
    at = d[:-1] >= limit - tolerance
    return float(np.sum(np.diff(t)[at]))


def quadratic_cost(t: np.ndarray, x: np.ndarray, d: np.ndarray,
                   q: np.ndarray | None = None, r: float = 1.0) -> float:
    """The thesis's cost (3.28) J = 1/2 int x^T Q x + R d^2 dt (Q = I, R = 1 by default), with
    x the rows of state deviations from the equilibrium at the reference."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    q = np.eye(x.shape[1]) if q is None else np.asarray(q, dtype=float)
    integrand = np.einsum('ij,jk,ik->i', x, q, x) + r * np.asarray(d, dtype=float) ** 2
    return 0.5 * _integral(t, integrand)
