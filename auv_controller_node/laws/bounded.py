"""What the chapter-3 and chapter-4 laws do at the fin's limit (issue 10, section 3), ROS-free.

With the thesis's ideal actuator (angle limit inf) nothing here is used: every law keeps its
printed, unbounded form bit for bit. With a real actuator (`model.actuator.angle_limit` D
finite) a law never commands beyond +-D, and its depth error reaches the fin through a bounded
outer law designed from the model:

- full-state linear laws (pole_placement, lqr; full_state_smc runs its sliding-mode law on
  `governed_error`, the error whose linear feedback is this form before the fin's clip),
  d = d_eq - F (x - x_eq): F = [F_z, F_theta, F_w, F_q] is read as the successive loops of the
  cascade law (Fossen's REMUS 100 autopilot; laws/cascade.py), k_z = -F_z / F_theta,
  k_theta = F_theta, k_w = F_w, k_q = F_q, and the depth and pitch loops are saturated:

      theta_ref = sat(theta_ff + sign(e) min(k_z |e|, sqrt(q_max |e| / u)), +-max_pitch)
      q_ref     = sat(-(k_theta / k_q) (theta - theta_ref), +-q_max)
      d         = sat(d_eq - k_q (q - q_ref) - k_w (w - w_eq), +-D)

  Unsaturated this is exactly d = d_eq - F (x - x_eq). max_pitch is the 30 deg of MSS's REMUS
  100 autopilot (auv_model.reference.DEFAULT_MAX_PITCH), q_max = ACCELERATION_SHARE |q_ss| D
  with q_ss the steady pitch rate per radian of held fin (rows 3-4 of eq. 3.2 at w' = q' = 0):
  half the fin's pitching authority, the other half left for the open-loop unstable mode. The
  square root is the braking curve (leveling off at q_max from theta takes u theta^2 /
  (2 q_max) of depth). A saturated loop leaves the loops inside it on their own, so a loop is
  saturated only if those are stable by themselves (mode 'cascade': the [w, q] block under
  [k_w, k_q] and the [theta, w, q] block under [k_theta, k_w, k_q] are Hurwitz; 'pitch': only
  the latter, theta_ref bounded and q_ref not; 'clip': the fin only, also when k_z <= 0).
- normal-form laws (thesis 4.24), d = (r'' + nu(e) - Lf^2 h) / (Lg Lf h): nu is kept, fed a
  governed depth error, and v is bounded:

      e1_g = sign(e1) min(|e1|, (k2/k1) V, (k2/k1) sqrt(a |e1|)),   V = u sin(max_pitch)
      v    = sat(r'' + nu([e1_g, e2]), +-a),   d = sat((v - Lf^2 h) / (Lg Lf h), +-D)

  with [k1, k2] the slope of nu at the origin (-dnu/de; for feedback_linearization [f1, f2]),
  so that near the target (|e1| <= (k2/k1)^2 a) the law is unchanged; far away nu's own rate
  equilibrium e2 = -(k1/k2) e1_g is at most the glide rate V at max_pitch and the braking rate
  sqrt(a |e1|) (stopping at a/2 within |e1|). a = ACCELERATION_SHARE fin_depth_acceleration:
  the depth acceleration of the `feasible` reference (auv_model.reference).

`step_refusal` (on ControlLaw) runs `simulate_step` to say where a law with its defaults still
diverges or does not settle."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from auv_model.design import format_eigenvalues
from auv_model.integrate import rk4_step, substeps
from auv_model.model import Batchable, DivingPlaneModel
from auv_model.reference import (ACCELERATION_SHARE, DEFAULT_MAX_PITCH, Reference,
                                 fin_depth_acceleration)

LINEARISATION_STEP = 1e-6       # finite-difference step for the slope of nu at the origin


def fin_limit(model: DivingPlaneModel) -> float | None:
    """The actuator's angle limit D (rad), None for an unlimited fin (the thesis)."""
    limit = model.actuator.angle_limit
    return None if math.isinf(limit) else float(limit)


def clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def steady_pitch_rate_per_fin(model: DivingPlaneModel) -> float:
    """q_ss per radian of held fin: rows 3-4 of eq. 3.2 at w' = q' = 0; 0 when that block is
    singular (no steady pitching: the pitch-rate reference is then not bounded)."""
    block = np.array([[model.A31, model.A32], [model.A41, model.A42]])
    try:
        return float(-np.linalg.solve(block, np.array([model.B31, model.B41]))[1])
    except np.linalg.LinAlgError:
        return 0.0


class Ops:
    """The operations of BoundedStateFeedback.command_on and LinearStateFeedback (laws/base.py)
    on floats (math, the nodes) or on arrays of a batch of runs (numpy, elementwise): the
    same values bit for bit. numpy's arcsin differs from math.asin in the last bit, so the
    array asin is math's elementwise (only for a non-zero reference rate: asin(+-0) is that
    zero)."""

    def __init__(self, batch: bool) -> None:
        self.batch = batch
        self.minimum = np.minimum if batch else min
        self.sqrt = np.sqrt if batch else math.sqrt
        self.copysign = np.copysign if batch else math.copysign

    def clip(self, value: Batchable, limit: float) -> Batchable:
        """laws.bounded.clip: max(-limit, min(limit, value))."""
        if self.batch:
            return np.maximum(-limit, np.minimum(limit, value))
        return max(-limit, min(limit, value))

    def asin(self, value: Batchable) -> Batchable:
        if not self.batch:
            return math.asin(value)
        return value.copy() if not np.any(value) else _ASIN(value).astype(float)

    def minus_equilibrium(self, x: np.ndarray, depth: Batchable, w_eq: float) -> np.ndarray:
        """x - x_eq(depth), x_eq = [depth, 0, w_eq, 0] (DivingPlaneModel.equilibrium)."""
        if not self.batch:
            return x - np.array([float(depth), 0.0, w_eq, 0.0])
        x_eq = np.zeros_like(x)
        x_eq[:, 0], x_eq[:, 2] = depth, w_eq
        return x - x_eq

    def columns(self, x: np.ndarray) -> tuple[Batchable, Batchable, Batchable, Batchable]:
        """(z, theta, w, q): floats of one state, or the columns of a batch (N, 4)."""
        if not self.batch:
            return float(x[0]), float(x[1]), float(x[2]), float(x[3])
        return x[:, 0], x[:, 1], x[:, 2], x[:, 3]

    def dot(self, gain: np.ndarray, error: np.ndarray) -> Batchable:
        """gain @ error, per row of a batch (a stacked matmul: numpy's 1-D dot bit for bit)."""
        if not self.batch:
            return gain @ error
        return np.matmul(error[:, None, :], gain[:, None])[:, 0, 0]


_ASIN = np.frompyfunc(math.asin, 1, 1)      # math's asin elementwise
SCALAR_OPS, ARRAY_OPS = Ops(False), Ops(True)


class BoundedStateFeedback:
    """The saturated successive-loop form of d = d_eq - F (x - x_eq) (module docstring)."""

    def __init__(self, model: DivingPlaneModel, gain: np.ndarray, limit: float) -> None:
        self.model = model
        self.gain = np.asarray(gain, dtype=float)
        self.limit = limit
        self.max_pitch = DEFAULT_MAX_PITCH
        f_z, self.k_theta, self.k_w, self.k_q = (float(v) for v in self.gain)
        self.pitch_rate_limit = ACCELERATION_SHARE * abs(steady_pitch_rate_per_fin(model)) * limit
        self.k_z = -f_z / self.k_theta if self.k_theta != 0.0 else math.nan
        # Which loops can be saturated (module docstring): a saturated outer loop leaves the
        # loops inside it on their own, so each must be stable by itself. pitch_poles: the
        # [theta, w, q] block under [k_theta, k_w, k_q] (theta_ref saturated); rate_poles: the
        # [w, q] block under [k_w, k_q] (q_ref saturated too).
        a, b = model.linearize()
        self.pitch_poles = np.linalg.eigvals(a[1:, 1:] - np.outer(b[1:, 0], self.gain[1:]))
        self.rate_poles = np.linalg.eigvals(a[2:, 2:] - np.outer(b[2:, 0], self.gain[2:]))
        outer_ok = bool(self.k_z > 0.0 and np.all(np.real(self.pitch_poles) < 0.0))
        rate_ok = bool(self.k_q != 0.0 and self.k_theta / self.k_q > 0.0
                       and self.pitch_rate_limit > 0.0 and np.all(np.real(self.rate_poles) < 0.0))
        self.mode = ('cascade' if outer_ok and rate_ok else 'pitch' if outer_ok else 'clip')

    def pitch_reference(self, ops: Ops, error: Batchable, rate: Batchable) -> Batchable:
        """theta_ref = sat(theta_ff + sign(e) min(k_z |e|, sqrt(q_max |e| / u)), +-max_pitch)
        (module docstring) for the depth error e and the reference's depth rate (the glide
        pitch theta_ff = -asin(rate / u); the equilibrium pitch is 0)."""
        glide = -ops.asin(ops.clip(rate / self.model.u, 1.0))
        outer = ops.minimum(self.k_z * abs(error),
                            ops.sqrt(self.pitch_rate_limit * abs(error) / self.model.u))
        return ops.clip(0.0 + glide + ops.copysign(outer, error), self.max_pitch)

    def command(self, x: np.ndarray, reference: Reference) -> float:
        """The saturated successive-loop command for the state x (module docstring)."""
        rest, d_eq = self.model.equilibrium(reference.depth)
        return float(self.command_on(SCALAR_OPS, np.asarray(x, dtype=float), reference.depth,
                                     reference.rate, float(rest[2]), d_eq))

    def command_on(self, ops: Ops, x: np.ndarray, depth: Batchable, rate: Batchable,
                   w_eq: float, d_eq: float) -> Batchable:
        """`command` on one state (SCALAR_OPS) or a batch of states (ARRAY_OPS, x (N, 4),
        depth and rate per row), with the equilibrium's heave velocity w_eq and fin d_eq: the
        one implementation of the bounded form (LinearStateFeedback and auv_tools.batch_loop
        call it)."""
        if self.mode == 'clip':
            return ops.clip(d_eq - ops.dot(self.gain, ops.minus_equilibrium(x, depth, w_eq)),
                            self.limit)
        z, theta, w, q = ops.columns(x)
        theta_ref = self.pitch_reference(ops, z - depth, rate)
        w_error = w - w_eq
        if self.mode == 'pitch':
            d = d_eq - self.k_theta * (theta - theta_ref) - self.k_q * q - self.k_w * w_error
            return ops.clip(d, self.limit)
        q_ref = ops.clip(-self.k_theta / self.k_q * (theta - theta_ref), self.pitch_rate_limit)
        d = d_eq - self.k_q * (q - q_ref) - self.k_w * w_error
        return ops.clip(d, self.limit)

    def governed_error(self, x: np.ndarray, reference: Reference) -> tuple[np.ndarray, float]:
        """(e_g, d_eq): the state error with its depth component governed so that
        d_eq - F e_g is the saturated successive-loop command before the fin's clip
        (`command`): e_g = [(e_theta - p) / k_z, e_theta, e_w, e_q] with p = theta - theta_ref
        ('pitch') or p = sat(theta - theta_ref, +-(k_q / k_theta) q_max) ('cascade'), since
        F_z e_z + F_theta e_theta = k_theta (e_theta - k_z e_z); e_g = x - x_eq in mode 'clip'
        (module docstring)."""
        x_eq, d_eq = self.model.equilibrium(reference.depth)
        error = np.asarray(x, dtype=float) - x_eq
        if self.mode == 'clip':
            return error, float(d_eq)
        theta_ref = self.pitch_reference(SCALAR_OPS, float(x[0]) - reference.depth,
                                         reference.rate)
        pitch_loop = float(x[1]) - theta_ref
        if self.mode == 'cascade':
            pitch_loop = clip(pitch_loop, self.k_q / self.k_theta * self.pitch_rate_limit)
        governed = error.copy()
        governed[0] = (float(error[1]) - pitch_loop) / self.k_z
        return governed, float(d_eq)

    def describe(self) -> str:
        fin = f'fin +-{self.limit:.4g} rad'
        if self.mode == 'clip':
            return f'at the fin limit: {fin} (F has no successive-loop reading)'
        text = (f'at the fin limit: theta_ref = sat({self.k_z:.4g} (z - z_ref), '
                f'+-{self.max_pitch:.4g} rad), ')
        if self.mode == 'pitch':
            rate = format_eigenvalues(self.rate_poles)
            return text + f'q_ref not bounded ([w, q] loop alone has poles {rate}), {fin}'
        return text + f'q_ref +-{self.pitch_rate_limit:.4g} rad/s, {fin}'


class BoundedOuterLaw:
    """Governed depth error and bounded v for a normal-form law (module docstring)."""

    def __init__(self, model: DivingPlaneModel, outer: Callable[[np.ndarray], float],
                 limit: float) -> None:
        self.model = model
        self.outer = outer
        self.limit = limit
        try:
            self.acceleration = ACCELERATION_SHARE * fin_depth_acceleration(model)
        except np.linalg.LinAlgError:       # rows 3-4 singular: no steady pitching motion
            self.acceleration = math.inf
        if not self.acceleration > 0.0:
            self.acceleration = math.inf
        self.glide_rate = model.u * math.sin(DEFAULT_MAX_PITCH)
        h = LINEARISATION_STEP
        origin = outer(np.zeros(2))
        k1 = -(outer(np.array([h, 0.0])) - origin) / h
        k2 = -(outer(np.array([0.0, h])) - origin) / h
        self.slope = (k1, k2)
        # The error is governed only when nu has a rate equilibrium to scale (k1, k2 > 0).
        self.ratio = k2 / k1 if k1 > 0.0 and k2 > 0.0 else math.inf

    def governed(self, e1: float) -> float:
        if math.isinf(self.ratio):
            return e1
        size = min(abs(e1), self.ratio * self.glide_rate,
                   self.ratio * math.sqrt(self.acceleration * abs(e1)))
        return math.copysign(size, e1)

    def command(self, xi: np.ndarray, lf2_h: float, lg_lf_h: float,
                reference: Reference) -> float:
        governed = np.array([self.governed(float(xi[0])), float(xi[1])])
        v = clip(reference.acceleration + self.outer(governed), self.acceleration)
        return clip((v - lf2_h) / lg_lf_h, self.limit)

    def describe(self) -> str:
        return (f'at the fin limit: |v| <= {self.acceleration:.4g} m/s^2, depth error governed '
                f'to the rate {self.glide_rate:.3g} m/s and the braking curve, fin '
                f'+-{self.limit:.4g} rad')


@dataclass(frozen=True)
class StepOutcome:
    settled: bool
    settling_time: float        # s after the step; nan unless settled
    peak_pitch: float           # rad
    peak_command: float         # rad
    diverged: str               # '' or what happened, with the time


def _fin_step(model: DivingPlaneModel, fin: float, target: float, h: float) -> float:
    """The fin after one substep h: first-order lag toward the clipped target, rate limited
    (as the sim's plant applies model.actuator, auv_sim_node.plant)."""
    act = model.actuator
    tau, rate = act.time_constant, act.rate_limit
    lagged = target + (fin - target) * math.exp(-h / tau) if tau > 0.0 else target
    if math.isfinite(rate):
        lagged = fin + clip(lagged - fin, rate * h)
    return lagged


def simulate_step(law: Callable[[np.ndarray, Reference], float], model: DivingPlaneModel,
                  step: float, duration: float = 120.0, period: float = 0.01,
                  max_step: float = 0.001, hold: float = 10.0) -> StepOutcome:
    """The law fed the true state of eq. 3.2 (RK4, `max_step`), its command held for `period`
    (zero-order hold) through model.actuator, from rest at 0 m to the setpoint `step`; stops
    when |pitch| passes 90 deg (diverged) or the depth has stayed in the 2 % band for `hold` s
    (settled)."""
    limit = fin_limit(model)
    x = (0.0, 0.0, 0.0, 0.0)
    fin = 0.0
    n, h = substeps(period, max_step)
    reference = Reference(step)
    band = 0.02 * abs(step)
    entered: float | None = None
    peak_pitch = peak_command = 0.0
    errors: list[float] = []
    for k in range(round(duration / period)):
        d = float(law(np.array(x), reference))
        if not math.isfinite(d):
            return StepOutcome(False, math.nan, peak_pitch, math.inf,
                               f'non-finite command at {k * period:.2f} s')
        peak_command = max(peak_command, abs(d))
        target = d if limit is None else clip(d, limit)
        for _ in range(n):
            fin = _fin_step(model, fin, target, h)
            x = rk4_step(model.derivatives, x, fin, h)
        t = (k + 1) * period
        peak_pitch = max(peak_pitch, abs(x[1]))
        if not all(math.isfinite(v) for v in x) or abs(x[1]) > 0.5 * math.pi:
            return StepOutcome(False, math.nan, peak_pitch, peak_command,
                               f'pitch past 90 deg at {t:.2f} s')
        errors.append(abs(x[0] - step))
        if errors[-1] <= band:
            entered = t if entered is None else entered
            if t - entered >= hold:
                return StepOutcome(True, entered, peak_pitch, peak_command, '')
        else:
            entered = None
    late = max(errors[-round(20.0 / period):])
    return StepOutcome(False, math.nan, peak_pitch, peak_command,
                       f'not in the 2 % band for {hold:g} s within {duration:g} s (depth error '
                       f'still up to {late:.3g} m over the last 20 s)')
