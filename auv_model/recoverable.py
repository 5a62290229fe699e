"""The recoverable region of the open-loop unstable mode under a bounded, lagging,
rate-limited stern plane (issue 10, section 3).

The linearisation of thesis eq. 3.2 (3.6/3.7) has the open-loop eigenvalues 0, 0, -2.64 and
lambda = +0.81 1/s on both REMUS profiles (the [w, q] block of rows 3-4 has a negative
determinant). With the left eigenvector ell (ell^T A = lambda ell^T) the modal coordinate
xi = ell^T (x - x_eq) obeys

    xi' = lambda xi + b (d - d_eq),        b = ell^T B,

whatever the stable modes do. A bounded fin |d| <= D can hold it only if some admissible fin
history d(t) keeps xi bounded, i.e. xi(0) = -b int_0^inf e^(-lambda s) (d(s) - d_eq) ds.
With an instantaneous fin that gives the issue's bound |xi| < |b| D / lambda.

With the actuator of the sim (rate-limited first-order lag toward the clipped command,
delta' = sat_r((delta_c - delta) / tau), |delta_c| <= D) the fastest fin history towards -D
(or +D) bounds that integral. The lag and the rate limit are monotone in the command, so
the bang-bang command is best pointwise, and the recoverable set is the open interval

    lo(delta0) < xi < hi(delta0),
    hi = b ((D + d_eq) / lambda - E(delta0 + D)),  lo = -b ((D - d_eq) / lambda - E(D - delta0))

(b > 0), where E(e0) = int_0^inf e^(-lambda s) e(s) ds is the cost of the fin's travel e0 from
its current angle delta0 to the limit: it closes the distance e at rate r while e > r tau,
then as the lag, e(t) = r tau exp(-t / tau). Without a rate limit E(e0) = e0 tau /
(1 + lambda tau), which is the same as augmenting the fin as a state (delta' = (delta_c -
delta) / tau): the augmented unstable mode keeps lambda and has the left eigenvector
[ell, b tau / (1 + lambda tau)] and the bound |b| D / (lambda (1 + lambda tau)), sharper
than |b| D / lambda by the factor 1 / (1 + lambda tau) (0.925 for tau = 0.1 s). The rate
limit sharpens it further (x 0.825 of |b| D / lambda for the REMUS fin, docs/control_laws.md).

`coordinate` returns xi less the centre of that interval (with no rate limit: the augmented
coordinate ell^T x + b tau delta / (1 + lambda tau)), `bound_at(fin)` its half-width and
`margin` = 1 - |coordinate| / bound_at(fin): 1 at the equilibrium with the fin at rest, 0 on
the boundary, < 0 outside (then no admissible fin brings the vehicle back).

Rows 3-4 of eq. 3.2 are exactly linear in (w, q, d) and ell has no depth or pitch component
(the first two columns of A are 0 and [-u cos theta, 0, 0, 0]^T), so the bound is exact
on the nonlinear model too, up to the sample-and-hold of the command.

The ideal actuator (no angle limit) makes the region infinite: `bound` is inf and the margin
is 1 everywhere. So is a model without an open-loop unstable mode. A model with more than one
unstable eigenvalue or a complex pair is refused (ValueError): the region is then not an
interval on one coordinate.

`travel_cost`, `interval`, `modal`, `coordinate`, `margin` and `recovering_fin` take floats and
one state (the controller node) or arrays with one entry (row of x) per run of a batch
(auv_tools.batch_loop): one formula, branch-free through auv_model.actuator's `where`, each
element the float's value bit for bit. `exp` is math's (elementwise on arrays) unless a caller
that needs only a decision passes np.exp (within 2 ulp; batch_loop's screening).

Layer 1: no rclpy."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg

from auv_model.actuator import ActuatorSpec, Batchable, clip, exact_exp, where
from auv_model.model import DivingPlaneModel

# 1/s: eigenvalues with a real part above this are open-loop unstable (the double zero of
# depth and pitch is not: a bounded fin holds an integrator from anywhere).
UNSTABLE_TOLERANCE = 1e-9


Exp = Callable[[Batchable], Batchable]


def travel_cost(e0: Batchable, growth: float, rate_limit: float, time_constant: float,
                exp: Exp = exact_exp) -> Batchable:
    """E(e0) = int_0^inf exp(-growth s) e(s) ds for the fin's distance e(s) to its target
    when it starts e0 >= 0 away and moves as fast as the actuator lets it: at rate_limit
    while e > rate_limit * time_constant, then as the first-order lag (0 for e0 <= 0)."""
    lam, r, tau = growth, rate_limit, time_constant
    cost = e0 * tau / (1.0 + lam * tau)     # the lag alone
    if not math.isinf(r):
        ramp = e0 > r * tau
        t1 = where(ramp, (e0 - r * tau) / r, 0.0)       # the rate-limited stretch
        decay = exp(-lam * t1)
        cost = where(ramp, e0 * (1.0 - decay) / lam - r * (1.0 - decay * (1.0 + lam * t1))
                     / lam ** 2 + r * tau * decay * tau / (1.0 + lam * tau), cost)
    return where(e0 <= 0.0, 0.0, cost)


@dataclass(frozen=True)
class RecoverableRegion:
    """Where the unstable mode of `model` can still be reversed by its fin (module
    docstring). `eigenvalue` is lambda (None: no unstable mode), `left_eigenvector` ell
    (unit norm, signed so that b = ell^T B > 0), `input_gain` b."""

    model: DivingPlaneModel
    eigenvalue: float | None
    left_eigenvector: np.ndarray
    input_gain: float

    @classmethod
    def from_model(cls, model: DivingPlaneModel) -> 'RecoverableRegion':
        """The region of the linearisation at rest (thesis 3.6/3.7) with `model.actuator`."""
        x_eq, d_eq = model.equilibrium(0.0)
        a, b = model.linearize(x_eq, d_eq)
        values, left = scipy.linalg.eig(a, left=True, right=False)
        unstable = [k for k, v in enumerate(values) if v.real > UNSTABLE_TOLERANCE]
        if not unstable:
            return cls(model, None, np.zeros(a.shape[0]), 0.0)
        if len(unstable) > 1 or abs(values[unstable[0]].imag) > UNSTABLE_TOLERANCE:
            raise ValueError(f'open-loop unstable eigenvalues {values[unstable]}: the '
                             'recoverable region is computed for one real unstable mode only')
        k = unstable[0]
        ell = np.real(left[:, k])
        ell = ell / np.linalg.norm(ell)
        gain = float(ell @ b[:, 0])
        if abs(gain) < 1e-12:
            raise ValueError(f'the unstable mode (eigenvalue {values[k].real:.4g}) is not '
                             'controllable from the stern plane: nothing is recoverable')
        if gain < 0.0:
            ell, gain = -ell, -gain
        return cls(model, float(values[k].real), ell, gain)

    @property
    def actuator(self) -> ActuatorSpec:
        return self.model.actuator

    @property
    def infinite(self) -> bool:
        """No unstable mode, or no angle limit: every state is recoverable."""
        return self.eigenvalue is None or math.isinf(self.actuator.angle_limit)

    @property
    def instantaneous_bound(self) -> float:
        """|b| D / lambda: the bound with an instantaneous fin (the issue's condition)."""
        if self.infinite:
            return math.inf
        return self.input_gain * self.actuator.angle_limit / self.eigenvalue

    def _fin_rest(self) -> float:
        return self.model.equilibrium(0.0)[1]

    def interval(self, fin: Batchable | None = None,
                 exp: Exp = exact_exp) -> tuple[Batchable, Batchable]:
        """(lo, hi): the modal coordinate ell^T (x - x_eq) is recoverable iff lo < it < hi,
        with the fin at angle `fin` (rad, or an array of them; None: at rest, d_eq)."""
        if self.infinite:
            return -math.inf, math.inf
        lam, act = self.eigenvalue, self.actuator
        limit, rest = act.angle_limit, self._fin_rest()
        if fin is None:
            delta = rest
        else:
            delta = clip(fin if isinstance(fin, np.ndarray) else float(fin), limit)
        down, up = limit + rest, limit - rest          # fin travel from d_eq to -D and +D

        def cost(e0: Batchable) -> Batchable:
            return travel_cost(e0, lam, act.rate_limit, act.time_constant, exp)

        hi = self.input_gain * (down / lam - cost(delta + limit))
        lo = -self.input_gain * (up / lam - cost(limit - delta))
        return lo, hi

    def modal(self, x: np.ndarray, depth_ref: Batchable = 0.0) -> Batchable:
        """xi = ell^T (x - x_eq(depth_ref)): the plain unstable-mode coordinate; for a batch
        x (N, 4) and depth_ref (N,) per row (a stacked matmul: the 1-D product bit for bit)."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            if self.eigenvalue is None:
                return 0.0
            x_eq, _ = self.model.equilibrium(depth_ref)
            return float(self.left_eigenvector @ (x - x_eq))
        if self.eigenvalue is None:
            return np.zeros(x.shape[0])
        x_eq, _ = self.model.equilibrium(np.broadcast_to(np.asarray(depth_ref, dtype=float),
                                                         x.shape[:1]))
        return np.matmul((x - x_eq)[:, None, :], self.left_eigenvector[:, None])[:, 0, 0]

    def coordinate(self, x: np.ndarray, depth_ref: Batchable = 0.0,
                   fin: Batchable | None = None, exp: Exp = exact_exp) -> Batchable:
        """The unstable-mode coordinate less the centre of its recoverable interval for the
        fin at `fin` (None: at rest); without a rate limit the augmented coordinate
        ell^T (x - x_eq) + b tau (fin - d_eq) / (1 + lambda tau)."""
        xi = self.modal(x, depth_ref)
        if self.infinite:
            return xi
        lo, hi = self.interval(fin, exp)
        return xi - 0.5 * (lo + hi)

    def bound_at(self, fin: Batchable | None = None, exp: Exp = exact_exp) -> Batchable:
        """Half-width of the recoverable interval with the fin at `fin` (None: at rest)."""
        lo, hi = self.interval(fin, exp)
        return 0.5 * (hi - lo)

    def mode_deviation(self, covariance: np.ndarray | None) -> float:
        """sqrt(ell^T P ell): the standard deviation of the modal coordinate for an estimate
        with error covariance P (4 x 4 on [z, theta, w, q]); 0 when P is None, not a finite
        4 x 4 or gives no positive variance, and without an unstable mode."""
        if covariance is None or self.eigenvalue is None:
            return 0.0
        p = np.asarray(covariance, dtype=float)
        if p.shape != (4, 4) or not np.all(np.isfinite(p)):
            return 0.0
        variance = float(self.left_eigenvector @ p @ self.left_eigenvector)
        return math.sqrt(variance) if variance > 0.0 else 0.0

    @property
    def bound(self) -> float:
        """The bound on |coordinate| with the fin at rest: |b| D / (lambda (1 + lambda tau))
        without a rate limit, less with one; inf for an infinite region."""
        return self.bound_at(None)

    def margin(self, x: np.ndarray, depth_ref: Batchable = 0.0,
               fin: Batchable | None = None, exp: Exp = exact_exp) -> Batchable:
        """1 - |coordinate| / bound_at(fin): 1 at the equilibrium (fin at rest), 0 on the
        boundary, < 0 where no admissible fin can bring the vehicle back (-inf if the bound
        is not positive); 1 when infinite."""
        if self.infinite:
            return 1.0 if np.ndim(x) == 1 else np.ones(np.shape(x)[0])
        lo, hi = self.interval(fin, exp)
        bound = 0.5 * (hi - lo)
        xi = self.modal(x, depth_ref) - 0.5 * (lo + hi)
        empty = bound <= 0.0
        return where(empty, -math.inf, 1.0 - abs(xi) / where(empty, 1.0, bound))

    def push_back(self, coordinate: Batchable) -> Batchable:
        """-D sign(coordinate) (0 at 0): the bang-bang command against the unstable mode."""
        limit = self.actuator.angle_limit
        if isinstance(coordinate, np.ndarray):
            return np.where(coordinate != 0.0, -np.copysign(limit, coordinate), 0.0)
        return -math.copysign(limit, coordinate) if coordinate else 0.0

    def recovering_fin(self, x: np.ndarray, depth_ref: Batchable = 0.0,
                       fin: Batchable | None = None, exp: Exp = exact_exp) -> Batchable:
        """The best-effort (bang-bang) command -D sign(b) sign(coordinate): it pushes the
        unstable mode back as fast as the fin allows (0 when the region is infinite)."""
        if self.infinite:
            return 0.0 if np.ndim(x) == 1 else np.zeros(np.shape(x)[0])
        return self.push_back(self.coordinate(x, depth_ref, fin, exp))
