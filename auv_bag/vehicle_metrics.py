"""The metrics of the `vehicle` campaign (issue 10, section 5) on one recorded run: peak fin
angle and rate, time at the angle limit, the minimum recoverable margin along the run, the 2 %
settling time as a ratio to the minimum time T* of the same step, and whether it diverged.

Everything is computed from what the bag recorded (ground_truth, the applied stern_plane) and
what the campaign knows about the run (its vehicle profile, the sim's actuator, the step): it
does not depend on what a controller publishes about itself. The recoverable margin is
`RecoverableRegion.margin` (auv_model/recoverable.py) on the nominal model with the run's
actuator; T* is `refined_manoeuvre` (auv_model/min_time.py, the finest grid), solved once per
profile x actuator x step in a process (`minimum_time`). No rclpy."""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping

import numpy as np

from auv_model import metrics
from auv_model.actuator import ActuatorSpec
from auv_model.model import DivingPlaneModel
from auv_model.profiles import VehicleProfile, load_profile
from auv_model.recoverable import RecoverableRegion

if TYPE_CHECKING:
    from auv_model.min_time import MinTimeResult

AT_LIMIT_TOLERANCE = 1e-6       # rad: a fin this close to its angle limit is at the limit


def time_at_angle_limit(t: np.ndarray, d: np.ndarray, limit: float) -> float:
    """Time (s) the sample-and-hold fin spends within AT_LIMIT_TOLERANCE of |d| = limit; NaN
    without a finite limit."""
    if not math.isfinite(limit) or limit <= 0.0:
        return math.nan
    return metrics.time_at_limit(t, d, limit, tolerance=AT_LIMIT_TOLERANCE)


def run_actuator(profile: VehicleProfile, sim: Mapping[str, object]) -> ActuatorSpec:
    """The fin the sim applies for these sim parameters: the profile's actuator section with
    `actuator: profile`, else the explicit stern_plane_limit, fin_rate_limit,
    fin_time_constant (0 = none, as the plant reads them)."""
    if sim.get('actuator') == 'profile':
        return profile.actuator

    def bound(name: str) -> float:
        value = float(sim.get(name, 0.0))         # type: ignore[arg-type]
        return value if value > 0.0 else math.inf
    return ActuatorSpec(angle_limit=bound('stern_plane_limit'),
                        rate_limit=bound('fin_rate_limit'),
                        time_constant=float(sim.get('fin_time_constant', 0.0)))  # type: ignore


@functools.lru_cache(maxsize=None)
def nominal_model(profile: str, actuator: ActuatorSpec) -> DivingPlaneModel:
    """The nominal model (thesis eq. 3.2, A.2 coefficients) of `profile` with `actuator`."""
    model = DivingPlaneModel.from_profile(load_profile(profile))
    return dataclasses.replace(model, actuator=actuator)


@functools.lru_cache(maxsize=None)
def recoverable_region(profile: str, actuator: ActuatorSpec) -> RecoverableRegion:
    return RecoverableRegion.from_model(nominal_model(profile, actuator))


@functools.lru_cache(maxsize=None)
def minimum_time(profile: str, actuator: ActuatorSpec, step: float) -> 'MinTimeResult | None':
    """The minimum-time manoeuvre from rest at 0 m to rest in the 2 % band of `step` (m) on the
    finest grid of `refined_manoeuvre`; None when it is not defined (no angle limit: T* -> 0,
    or a zero step). Solved once per arguments in a process (seconds each)."""
    from auv_model.min_time import step_minimum_time   # CasADi: loaded only when needed

    return step_minimum_time(nominal_model(profile, actuator), actuator, step)


def recoverable_margins(region: RecoverableRegion, states: np.ndarray,
                        depth_reference: np.ndarray, fin: np.ndarray) -> np.ndarray:
    """RecoverableRegion.margin of each row of `states` [z, theta, w, q] with its reference
    depth and applied fin angle (1 everywhere when the region is infinite)."""
    states = np.atleast_2d(np.asarray(states, dtype=float))
    reference = np.broadcast_to(np.asarray(depth_reference, dtype=float), len(states))
    fin = np.broadcast_to(np.asarray(fin, dtype=float), len(states))
    if region.infinite:
        return np.ones(len(states))
    # margin = 1 - |xi - centre(fin)| / half_width(fin): the fin terms take one call per
    # distinct angle (a held or saturated fin repeats), xi = ell^T (x - x_eq(r)) is linear.
    centre, half = {}, {}
    for angle in np.unique(fin):
        lo, hi = region.interval(float(angle))
        centre[angle], half[angle] = 0.5 * (lo + hi), 0.5 * (hi - lo)
    x_eq = np.array([region.model.equilibrium(float(r))[0] for r in np.unique(reference)])
    eq_by_ref = dict(zip(np.unique(reference), x_eq))
    xi = np.einsum('ij,j->i', states - np.array([eq_by_ref[r] for r in reference]),
                   region.left_eigenvector)
    centres = np.array([centre[a] for a in fin])
    halves = np.array([half[a] for a in fin])
    with np.errstate(divide='ignore', invalid='ignore'):
        margins = np.where(halves > 0.0, 1.0 - np.abs(xi - centres) / halves, -math.inf)
    return margins


@dataclass
class VehicleMetrics:
    """One run's row of the vehicle columns (NaN where not measurable)."""

    step: float = math.nan               # m, the commanded step from the start depth
    settling_time: float = math.nan      # s, 2 % band of the step
    overshoot_percent: float = math.nan
    max_pitch_deg: float = math.nan
    peak_fin: float = math.nan           # rad, max |applied stern plane|
    peak_fin_rate: float = math.nan      # rad/s, max |d'| of the applied stern plane
    angle_limit: float = math.inf        # rad, the run's fin limit (inf: none)
    time_at_limit: float = math.nan      # s within AT_LIMIT_TOLERANCE of the limit
    min_margin: float = math.nan         # min recoverable margin (NaN: infinite region)
    t_star: float = math.nan             # s, minimum time of the step
    settling_ratio: float = math.nan     # settling_time / t_star
    diverged: bool = False
    notes: list[str] = dataclasses.field(default_factory=list)


def vehicle_metrics(analysis, region: RecoverableRegion | None, step: float | None,
                    t_star: float = math.nan) -> VehicleMetrics:
    """The vehicle columns of an analysed run (auv_bag.analyze.Analysis with its data): the
    step metrics against `step` (None: the final reference), the fin metrics of the applied
    stern plane, the minimum recoverable margin of `region` (None: not computed) over the
    ground-truth samples with the fin applied at each, and settling / t_star."""
    data = analysis.data
    result = VehicleMetrics(diverged=bool(analysis.diverged),
                            max_pitch_deg=float(analysis.max_pitch_deg))
    truth = data.truth
    if len(truth) < 2:
        result.notes.append('fewer than 2 ground_truth samples')
        return result
    t, depth = truth.t, truth.values[:, 0]
    if len(data.setpoint):
        reference = np.interp(t, data.setpoint.t, data.setpoint.values[:, 0])
    else:
        reference = np.full_like(t, _constant_reference(analysis))
    target = float(reference[-1]) if step is None else float(depth[0] + step)
    if step is not None and abs(float(reference[-1]) - target) > 1e-9 * max(1.0, abs(target)):
        result.notes.append(f'the recorded reference ends at {reference[-1]:g} m, not at the '
                            f'step target {target:g} m')
    result.step = target - float(depth[0])
    result.settling_time = metrics.settling_time(t, depth, target)
    result.overshoot_percent = metrics.overshoot_percent(depth, target)
    if region is not None:
        result.angle_limit = region.actuator.angle_limit
    if len(data.fin):
        fin_t, fin = data.fin.t, data.fin.values[:, 0]
        result.peak_fin = metrics.peak_abs(fin)
        result.peak_fin_rate = metrics.peak_rate(fin_t, fin)
        result.time_at_limit = time_at_angle_limit(fin_t, fin, result.angle_limit)
        if region is not None and not region.infinite:
            applied = np.interp(t, fin_t, fin)
            finite = np.all(np.isfinite(truth.values), axis=1) & np.isfinite(applied)
            if finite.any():
                result.min_margin = float(np.min(recoverable_margins(
                    region, truth.values[finite], reference[finite], applied[finite])))
    if math.isfinite(t_star) and t_star > 0.0:
        result.t_star = t_star
        result.settling_ratio = result.settling_time / t_star
    return result


def _constant_reference(analysis) -> float:
    """The constant reference analyze used ('5 m' -> 5.0; 0 otherwise)."""
    text = str(analysis.reference)
    try:
        return float(text.split()[0]) if text.endswith(' m') else 0.0
    except ValueError:
        return 0.0
