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
