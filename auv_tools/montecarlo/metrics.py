"""Per-run metrics of a Monte Carlo run, from a trace in auv_tools.batch_loop's BatchTrace
layout (t (S,), truth (N, S, 4), fin (N, S), per-run lost flag and time), so that the batch
loop and the core loop (one run, `core_trace`) go through one function. ROS-free.

success = not lost, not diverged, and the depth settled in the 2 % band of the step
(auv_model.metrics.settling_time) at least `hold` s before the end and stayed there.
diverged is auv_model.metrics.diverged (auv_bag analyze's rule) for the constant reference:
the depth is not finite, or the final |error| exceeds DIVERGED_FACTOR x max(|initial error|,
DIVERGED_ERROR)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from auv_model import metrics

BAND = 0.02                 # the 2 % settling band

# The metric columns of a run, in order (the Parquet file's, after the draw's columns).
COLUMNS = ('success', 'lost', 'lost_time', 'lost_reason', 'diverged', 'settling_time',
           'overshoot_percent', 'final_error', 'peak_pitch_deg', 'peak_fin', 'peak_fin_rate',
           'samples')


@dataclass
class RunTrace:
    """A BatchTrace of N runs on one time grid (the fields this module reads)."""

    t: np.ndarray               # (S,) s
    truth: np.ndarray           # (N, S, 4) [z, theta, w, q]
    fin: np.ndarray             # (N, S) applied stern plane (rad)
    lost: np.ndarray            # (N,) bool
    lost_time: np.ndarray       # (N,) s, NaN while not lost
    lost_reason: tuple = ()     # (N,) str


def frozen_since(t: np.ndarray, truth: np.ndarray) -> float:
    """The time of the first sample from which a lost vehicle's truth stays frozen to the end
    (the plant keeps its last plausible state: auv_tools.batch_loop.trace_from_core_run's
    rule)."""
    if not len(t):
        return math.nan
    changed = np.flatnonzero(np.any(truth[1:] != truth[:-1], axis=1))
    first = int(changed[-1]) + 2 if changed.size else 1
    return float(t[min(first, len(t) - 1)])


def core_trace(run: Any, wire: bool = False) -> RunTrace:
    """The trace (N = 1) of an auv_tools.core_loop CoreLoopRun: the plant's state at each
    sample (`truth_sent`, as batch_loop's traces hold it) or, with `wire`, the state as a
    subscriber of ground_truth reads it (`truth`: the pitch through the message's quaternion,
    what a bag records; it differs in the last bits), the applied fin, and for a lost vehicle
    the first sample of its frozen state."""
    stamps, truth = (run.truth if wire else run.truth_sent).arrays()
    fin_stamps, fin = run.fin.arrays()
    t = stamps * 1e-9
    if len(fin):
        applied = np.interp(t, fin_stamps * 1e-9, fin[:, 0])
    else:
        applied = np.full(len(t), np.nan)
    lost = run.vehicle_lost is not None
    return RunTrace(t, truth[None, :, :], applied[None, :], np.array([lost]),
                    np.array([frozen_since(t, truth) if lost else math.nan]),
                    (run.vehicle_lost or '',))


def _lost_reason(trace: Any, k: int) -> str:
    reasons = getattr(trace, 'lost_reason', None)
    if reasons is None or len(reasons) <= k:
        return ''
    return str(reasons[k] or '')


def sample_times(samples: int, period_ns: int) -> np.ndarray:
    """t_k = k T (s) as the lockstep stamps give it (k period_ns ns, times 1e-9): one time
    grid whichever loop produced the trace, so their metrics agree bit for bit."""
    return (np.arange(samples, dtype=np.int64) * int(period_ns)) * 1e-9


def run_metrics(trace: Any, k: int, target: float, hold: float,
                period_ns: int | None = None) -> dict[str, Any]:
    """The metric columns (COLUMNS) of run k of `trace` for a step to depth `target` (m);
    with `period_ns` on the sample_times grid (and a lost run's time from its frozen truth),
    else on trace.t and trace.lost_time."""
    truth = np.asarray(trace.truth[k], dtype=float)
    fin = np.asarray(trace.fin[k], dtype=float).reshape(-1)
    lost = bool(np.asarray(trace.lost)[k])
    if period_ns is None:
        t = np.asarray(trace.t, dtype=float)
        lost_time = float(np.asarray(trace.lost_time, dtype=float)[k]) if lost else math.nan
    else:
        t = sample_times(len(truth), period_ns)
        lost_time = frozen_since(t, truth) if lost else math.nan
    depth, pitch = truth[:, 0], truth[:, 1]
    row: dict[str, Any] = {'lost': lost, 'lost_time': lost_time,
                           'lost_reason': _lost_reason(trace, k) if lost else '',
                           'samples': int(len(t))}
    finite = bool(np.all(np.isfinite(truth))) and len(t) > 1
    final = float(depth[-1] - target) if len(t) else math.nan
    row['final_error'] = final
    row['diverged'] = bool(not finite or metrics.diverged(depth, np.full(len(t), target)))
    row['peak_pitch_deg'] = float(np.degrees(np.nanmax(np.abs(pitch)))) if len(t) else math.nan
    row['peak_fin'] = metrics.peak_abs(fin)
    row['peak_fin_rate'] = metrics.peak_rate(t, fin)
    settling = metrics.settling_time(t, depth, target, BAND) if finite else math.nan
    row['overshoot_percent'] = metrics.overshoot_percent(depth, target) if finite \
        else math.nan
    end = float(t[-1] - t[0]) if len(t) else 0.0
    row['success'] = bool(not lost and not row['diverged'] and math.isfinite(settling)
                          and settling <= end - hold)
    row['settling_time'] = settling if not lost else math.nan
    return row
