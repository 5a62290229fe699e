"""mpc: linear model-predictive depth control with the stern plane's actuator in the model
(issue 10, section 3), one QP per control step: by default condensed to the fin-rate moves
(move blocking) and solved by qpOASES through CasADi, hot-started (CondensedQp); `solver:
osqp` solves the sparse QP below with OSQP, warm-started. docs/mpc.md has the measurements.

Prediction model: the linearisation of thesis eq. 3.2 about the equilibrium at the reference
depth (3.6/3.7; A does not depend on the depth, so one model serves every reference), with the
fin angle delta as a 5th state and its rate rho = delta' as the input (the formulation of
auv_model/min_time.py, which describes exactly the motions the sim's rate-limited lag toward a
clipped command can make):

    s = [z - z_ref, theta, w - w_eq, q, delta - d_eq],   s' = [A b; 0 0] s + [0; 1] rho,

discretised exactly (zero-order hold on rho, matrix exponential) with the prediction step h:
s_{k+1} = Ad s_k + bd rho_k. The command that makes a first-order lag delta' = (delta_c -
delta) / tau move at rho is delta_c = delta + tau rho. Over k = 0..N-1 (N = horizon):

    minimise  sum_{k=1}^{N-1} (s_k - r_k)' Q (s_k - r_k) + (s_N - r_N)' P (s_N - r_N)
              + sum_k R rho_k^2 + sum_k (W sigma_k + W sigma_k^2)
    s.t.      s_0 = [x - x_eq, delta_model - d_eq]                       (the law's fin model)
              |rho_k| <= rate_limit                                       (fin rate, hard)
              |delta_k + tau rho_k| <= D, |delta_{k+1} + tau rho_k| <= D   (fin command, hard)
              |theta_k| <= max_pitch + sigma_k, sigma_k >= 0             (pitch, soft)
              lo(delta_k) <= ell' (x_k - x_eq) <= hi(delta_k), k >= 1    (recoverable, hard)

with Q = diag(depth, pitch, heave, pitch-rate weights, 0), R = fin_rate_weight, W =
pitch_slack_weight, and P the solution of the discrete algebraic Riccati equation of (Ad, bd,
Q, R) (the unconstrained infinite-horizon cost to go). The reference r_k = [rate t_k, -rate / u,
0, 0, 0] extrapolates the depth reference at its rate (the glide pitch of row 1 of eq. 3.2
linearised, z' = w - u theta); for a setpoint it is 0.

Recoverable region (auv_model/recoverable.py): the unstable mode xi = ell' (x - x_eq) can be
reversed by the fin only while lo(delta) < xi < hi(delta); hi is concave and lo convex in the
fin angle (the travel cost E is convex), so the chords of hi and lo between delta = -D and +D
lie inside the region: the constraint is the band between the chords, narrowed about its centre
to (1 - recoverable_margin) of its width, and tightened on both sides by recoverable_sigmas
standard deviations of the estimate's error along the mode, sqrt(ell' P ell) with P the error
covariance the observer publishes with the estimate (0 when it publishes none, or under state
feedback): the constraint tightening of stochastic MPC, so that a narrower band stays safe with
a noisy estimate (off by default: the wide band is also what absorbs model error; docs/mpc.md).
It is imposed on every predicted step; the plan of one step, shifted, is feasible at the next
up to the last step and the model error, and the margin absorbs the rest.

The law keeps its own model of the fin: each command is propagated through the actuator (clip
to +-D, first-order lag over command_period). Every command is kept where the lag does not
reach the rate limit (|delta_c - delta| <= rate_limit tau; without a lag, rate_limit *
command_period), so the model follows the sim's fin exactly when the law's commands are the
ones applied.

Failure: on any OSQP status but solved / solved inaccurate (time limit, iteration limit,
infeasible, ...), an exception or a non-finite result, the law falls back to a bounded command
and counts the reason in `self.fallbacks`: the recovering (bang-bang) fin of RecoverableRegion
when the state's margin is below recoverable_margin, else the LQR of (Ad, bd, Q, R) on the fin
rate, saturated. Never an exception, never beyond the fin's limits.

The ideal actuator (no angle limit, no rate limit, no lag: the thesis's) is accepted: the fin
is then the command, rho its rate per command period, the fin and rate rows are unbounded and
the recoverable region is infinite (no rows), so the law is a rate-penalised MPC with the soft
pitch limit. A vehicle whose unstable modes are not one real eigenvalue (RecoverableRegion
refuses it) gets no recoverable-region rows either; describe() says so.

Layer: ROS-free (numpy, scipy, casadi, osqp)."""

from __future__ import annotations

import ctypes
import io
import math
import os
import sys
from collections import Counter
from contextlib import contextmanager, redirect_stdout
from types import SimpleNamespace
from typing import Iterator, Mapping

import casadi as ca
import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sparse

from auv_controller_node.laws.base import ControlLaw, LawConfigError
from auv_model.actuator import lagged_fin
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamSpec, ParamValue
from auv_model.recoverable import RecoverableRegion
from auv_model.reference import DEFAULT_MAX_PITCH, Reference

INFINITY = float(osqp.constant('OSQP_INFTY'))    # OSQP's "no bound" (1e30)
NX = 5                                           # [z, theta, w, q, delta]
# A fixed adaptive-rho interval: OSQP's default (0) picks it from the setup time, which would
# make the iterations, and so the commands, depend on the machine's load.
OSQP_SETTINGS = {'verbose': False, 'warm_starting': True, 'polishing': False,
                 'adaptive_rho_interval': 25, 'eps_abs': 1e-3, 'eps_rel': 1e-3,
                 'check_termination': 10}
# Quadratic slack weight per unit of the linear (exact-penalty) one.
SLACK_QUADRATIC = 1.0
# The supervisor's recovering fin takes over from mpc this far below the law's own
# recoverable_margin (ControlLaw.recovery_margin): the gap of the defaults before issue 10's
# tightening (band 0.4, envelope 0.3), so that the envelope does not fight the band.
RECOVERY_GAP = 0.1
# The tightening is at most this share of the narrowest half-width of the band: a covariance
# so large that it would close the band leaves the slack to keep the QP feasible.
MAX_TIGHTENING_SHARE = 0.9
_SOLVED = {int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)}
SOLVERS = ('qpoases', 'osqp')
QPOASES_INFINITY = 1e20                          # qpOASES's "no bound"
# CasADi's unified status of a conic -> the OSQP status code the law reads (one status space
# for both back ends). SOLVER_RET_LIMITED: qpOASES's working-set or CPU-time limit.
_UNIFIED = {
    'SOLVER_RET_SUCCESS': int(osqp.SolverStatus.OSQP_SOLVED),
    'SOLVER_RET_INFEASIBLE': int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE),
    'SOLVER_RET_LIMITED': int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED),
}
_REASONS = {
    int(osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED): 'time_limit',
    int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED): 'max_iterations',
    int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE): 'infeasible',
    int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE): 'infeasible',
    int(osqp.SolverStatus.OSQP_DUAL_INFEASIBLE): 'dual_infeasible',
    int(osqp.SolverStatus.OSQP_DUAL_INFEASIBLE_INACCURATE): 'dual_infeasible',
}


def discretise(model: DivingPlaneModel, step: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad (5, 5), bd (5,)) of s' = [A b; 0 0] s + [0; 1] rho (thesis 3.6/3.7 with the fin as a
    state, its rate the input), exact for rho held over `step` s."""
    a, b = model.linearize()
    continuous = np.zeros((NX + 1, NX + 1))
    continuous[:4, :4] = a
    continuous[:4, 4] = b[:, 0]
    continuous[4, 5] = 1.0
    exact = scipy.linalg.expm(continuous * step)
    return exact[:NX, :NX], exact[:NX, NX]


def move_blocks(horizon: int, moves: int) -> list[int]:
    """Lengths (in prediction steps) of the `moves` fin-rate moves over `horizon` steps: the
    first moves // 2 are one step each, the rest of the horizon is shared as evenly as possible
    among the other moves, the shorter first (N = 40, 20 moves: 10 x 1, then 10 x 3)."""
    moves = max(1, min(moves, horizon))
    single = moves // 2
    rest, blocks = horizon - single, moves - single
    base, extra = divmod(rest, blocks)
    return [1] * single + [base] * (blocks - extra) + [base + 1] * extra


@contextmanager
def _quiet_stdout() -> Iterator[None]:
    """sys.stdout to a discarded buffer and file descriptor 1 to /dev/null, C's stdio buffer
    flushed before it is restored (qpOASES prints its licence banner when its solver is
    created, through CasADi's output stream or printf)."""
    libc = ctypes.CDLL(None)
    try:
        sys.stdout.flush()
        libc.fflush(None)
        saved = os.dup(1)
    except (OSError, ValueError):
        yield
        return
    try:
        with open(os.devnull, 'w') as null:
            os.dup2(null.fileno(), 1)
            with redirect_stdout(io.StringIO()):
                yield
            libc.fflush(None)
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class CondensedQp:
    """The QP of the module docstring condensed to the fin-rate moves (the states eliminated
    with s_k = Phi_k s_0 + G_k rho) and two slacks, solved by qpOASES (the online active-set
    solver, hot-started from the previous step's working set) through CasADi. One CasADi
    function maps p = [s_0, reference rate, band tightening] to the first move: the QP's
    matrices are constants in it, only the linear cost and the bounds depend on p.

    `update(p)` then `solve()` returns an OSQP-shaped result (info.status_val in OSQP's codes,
    info.status, info.iter, x with x[0] = rho_0) so that the law reads both back ends alike."""

    def __init__(self, hessian: np.ndarray, cost: np.ndarray, cost_p: np.ndarray,
                 rows: np.ndarray, lower: np.ndarray, upper: np.ndarray, rows_p: np.ndarray,
                 var_lower: np.ndarray, var_upper: np.ndarray, time_limit: float,
                 max_iterations: int) -> None:
        def finite(v: np.ndarray) -> np.ndarray:
            return np.clip(v, -QPOASES_INFINITY, QPOASES_INFINITY)

        options: dict[str, object] = {'error_on_fail': False, 'printLevel': 'none',
                                      'sparse': False, 'hessian_type': 'posdef',
                                      'nWSR': int(max_iterations)}
        if time_limit > 0.0:
            options['CPUtime'] = float(time_limit)
        self.time_limit = time_limit
        h, a = ca.DM(hessian), ca.DM(rows)
        with _quiet_stdout():
            conic = ca.conic('mpc_qp', 'qpoases', {'h': h.sparsity(), 'a': a.sparsity()},
                             options)
        p = ca.MX.sym('p', cost_p.shape[1])
        offset = ca.mtimes(ca.DM(rows_p), p)
        answer = conic(h=h, g=ca.DM(cost) + ca.mtimes(ca.DM(cost_p), p), a=a,
                       lba=ca.DM(finite(lower)) - offset, uba=ca.DM(finite(upper)) - offset,
                       lbx=ca.DM(finite(var_lower)), ubx=ca.DM(finite(var_upper)))
        self.function = ca.Function('mpc_first_move', [p], [answer['x'][0]])
        self._p = np.zeros(cost_p.shape[1])
        with _quiet_stdout():                     # qpOASES's cold start, here
            self.solve()

    def update(self, p: np.ndarray) -> None:
        self._p = np.asarray(p, dtype=float)

    def solve(self, raise_error: bool = False) -> SimpleNamespace:
        rho = float(self.function(ca.DM(self._p)))
        stats = self.function.stats()
        status = _UNIFIED.get(str(stats.get('unified_return_status')), -100)
        if status == int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED) and self.time_limit > 0.0 \
                and float(stats.get('t_wall_solver', 0.0)) >= 0.95 * self.time_limit:
            status = int(osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED)
        info = SimpleNamespace(status_val=status, status=str(stats.get('return_status')),
                               iter=int(stats.get('iter_count', 0)))
        return SimpleNamespace(info=info, x=np.array([rho]), y=None)


class MpcLaw(ControlLaw):
    name = 'mpc'
    stateful = True
    summary = ('linear MPC (OSQP, warm-started) on the linearisation with the fin lag as a '
               'state: hard fin angle and rate limits, soft pitch limit, recoverable region')
    parameters = (
        ParamSpec('horizon', 'integer', 40,
                  'prediction steps N (the horizon is N prediction_step s)',
                  minimum=2, maximum=200),
        ParamSpec('prediction_step', 'double', 0.4,
                  'prediction step h (s), the fin rate held over each',
                  minimum=0.01, maximum=1.0),
        ParamSpec('command_period', 'double', 0.01,
                  'period (s) between two calls of the law: the law propagates its fin model '
                  'over it (the node re-synchronises that model before every command) and, '
                  'for a fin without lag, allows rate_limit times it per command',
                  minimum=1e-4, maximum=1.0),
        ParamSpec('depth_weight', 'double', 1.0, 'Q weight of the depth error (1/m^2)',
                  minimum=1e-6, maximum=1e6),
        ParamSpec('pitch_weight', 'double', 10.0, 'Q weight of the pitch (1/rad^2)',
                  minimum=0.0, maximum=1e6),
        ParamSpec('heave_weight', 'double', 0.0, 'Q weight of the heave velocity (s^2/m^2)',
                  minimum=0.0, maximum=1e6),
        ParamSpec('pitch_rate_weight', 'double', 0.0, 'Q weight of the pitch rate (s^2/rad^2)',
                  minimum=0.0, maximum=1e6),
        ParamSpec('fin_rate_weight', 'double', 0.1, 'R weight of the fin rate (s^2/rad^2)',
                  minimum=1e-6, maximum=1e6),
        ParamSpec('max_pitch', 'double', DEFAULT_MAX_PITCH,
                  'soft pitch limit (rad; 30 deg as the MSS REMUS 100 autopilot)',
                  minimum=0.05, maximum=1.4),
        ParamSpec('pitch_slack_weight', 'double', 1e4,
                  'weight of the pitch limit\'s slack (linear and quadratic, 1/rad, 1/rad^2)',
                  minimum=1e-3, maximum=1e9),
        ParamSpec('recoverable_margin', 'double', 0.4,
                  'share of the recoverable band (between the chords of its bounds) kept free; '
                  'the node\'s recovering fin takes over only 0.1 below it (or below '
                  'envelope.min_recoverable_margin, if lower); 0.25 with recoverable_sigmas 2 '
                  'is faster on the nominal model, less robust to model error (docs/mpc.md)',
                  minimum=0.1, maximum=0.9),
        ParamSpec('recoverable_sigmas', 'double', 0.0,
                  'the band is tightened on both sides by this many standard deviations of '
                  'the estimate\'s error along the unstable mode (from the covariance the '
                  'observer publishes; 0: no tightening)', minimum=0.0, maximum=10.0),
        ParamSpec('recoverable_slack_weight', 'double', 1e5,
                  'weight of the recoverable band\'s slack (linear and quadratic): an exact '
                  'penalty, so the QP stays feasible when the estimate leaves the band',
                  minimum=1e-3, maximum=1e9),
        ParamSpec('time_limit', 'double', 0.005,
                  'solver time limit per step (s; 0: none; qpOASES: its CPUtime, OSQP: its '
                  'time_limit); beyond it the law falls back', minimum=0.0, maximum=1.0),
        ParamSpec('max_iterations', 'integer', 4000,
                  'solver iteration limit per step (qpOASES: working-set changes)',
                  minimum=10, maximum=100000),
        ParamSpec('solver', 'string', 'qpoases',
                  'QP back end: qpoases (the condensed QP in the fin-rate moves, active set, '
                  'hot-started) or osqp (the sparse QP in states and inputs, ADMM)'),
        ParamSpec('moves', 'integer', 20,
                  'distinct fin-rate moves over the horizon (move blocking; the horizon '
                  'at most; qpoases only): the first moves // 2 last one prediction step',
                  minimum=1, maximum=200),
    )

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        self.horizon = n = int(params['horizon'])
        self.prediction_step = float(params['prediction_step'])
        self.command_period = float(params['command_period'])
        self.max_pitch = float(params['max_pitch'])
        self.margin = float(params['recoverable_margin'])
        self.sigmas = float(params['recoverable_sigmas'])
        self.tightening = 0.0                 # of the band, in the mode's units (xi)
        actuator = model.actuator
        self.time_constant = float(actuator.time_constant)
        # None: no limit (stored as None, not inf: a design value is finite).
        self.angle_limit: float | None = \
            None if math.isinf(actuator.angle_limit) else float(actuator.angle_limit)
        self.rate_limit: float | None = \
            None if math.isinf(actuator.rate_limit) else float(actuator.rate_limit)
        # The command moves the fin at rho: delta_c = delta + lead rho.
        self.lead = self.time_constant if self.time_constant > 0.0 else self.command_period
        x_eq, self.d_eq = model.equilibrium(0.0)
        self.w_eq = float(x_eq[2])
        if self.angle_limit is not None and not abs(self.d_eq) < self.angle_limit:
            raise LawConfigError(f'mpc: the equilibrium fin angle {self.d_eq:.4g} rad is not '
                                 f'within the angle limit {self.angle_limit:.4g} rad')
        self.ad, self.bd = discretise(model, self.prediction_step)
        self.q_weights = np.array([float(params['depth_weight']), float(params['pitch_weight']),
                                   float(params['heave_weight']),
                                   float(params['pitch_rate_weight']), 0.0])
        r = float(params['fin_rate_weight'])
        q = np.diag(self.q_weights)
        self.terminal = scipy.linalg.solve_discrete_are(self.ad, self.bd[:, None], q,
                                                        np.array([[r]]))
        self.fallback_gain = (self.bd @ self.terminal @ self.ad) / (
            r + self.bd @ self.terminal @ self.bd)
        closed = np.abs(np.linalg.eigvals(self.ad - np.outer(self.bd, self.fallback_gain)))
        if not (np.all(np.isfinite(self.terminal)) and np.max(closed) < 1.0):
            raise LawConfigError(f'mpc: the weights give no stabilising terminal LQR (closed-'
                                 f'loop |eigenvalues| up to {np.max(closed):.4g}); choose '
                                 'another depth_weight / fin_rate_weight')
        self.backend = str(params['solver'])
        if self.backend not in SOLVERS:
            raise LawConfigError(f'mpc.solver must be one of {", ".join(SOLVERS)}, not '
                                 f'{self.backend!r:.40}')
        self.blocks = move_blocks(n, int(params['moves'])) if self.backend == 'qpoases' \
            else [1] * n
        self.region, self.region_note = self._region(model)
        self.chords = self._chords()          # (u0, u1, l0, l1) or None
        self.max_tightening = self._max_tightening()
        self.fallbacks: Counter[str] = Counter()
        self.solver_notes: Counter[str] = Counter()
        self.fin = float(self.d_eq)           # the law's model of the applied fin angle
        self._fin_before = self.fin           # ... before the last command (`applied`)
        self.last_iterations = 0
        self.last_status = 'not run'
        weights = (q, r, float(params['pitch_slack_weight']),
                   float(params['recoverable_slack_weight']), float(params['time_limit']),
                   int(params['max_iterations']))
        if self.backend == 'osqp':
            self._build_qp(n, *weights)
        else:
            self._build_condensed(n, *weights)

    # --- design -----------------------------------------------------------------------------
    def _region(self, model: DivingPlaneModel) -> tuple[RecoverableRegion | None, str]:
        try:
            region = RecoverableRegion.from_model(model)
        except ValueError as exc:             # not one real unstable mode: no rows
            return None, f'no recoverable-region constraint ({exc})'
        if region.infinite:
            return None, 'no recoverable-region constraint (the region is infinite)'
        return region, (f'recoverable margin {self.margin:g}, tightened by '
                        f'{self.sigmas:g} sigma of the estimate')

    def _chords(self) -> tuple[float, float, float, float] | None:
        """(u0, u1, l0, l1): l0 + l1 delta <= xi <= u0 + u1 delta (delta the absolute fin
        angle), the chords of hi and lo between -D and +D narrowed about their centre."""
        if self.region is None or self.angle_limit is None:
            return None
        limit = self.angle_limit
        lo_minus, hi_minus = self.region.interval(-limit)
        lo_plus, hi_plus = self.region.interval(limit)
        keep = 1.0 - self.margin
        ends = []
        for lo, hi in ((lo_minus, hi_minus), (lo_plus, hi_plus)):
            if not hi > lo:
                raise LawConfigError(f'mpc: the recoverable region is empty with the fin at '
                                     f'a limit (interval [{lo:.4g}, {hi:.4g}])')
            centre, half = 0.5 * (hi + lo), 0.5 * (hi - lo)
            ends.append((centre + keep * half, centre - keep * half))
        (upper_m, lower_m), (upper_p, lower_p) = ends
        u1 = (upper_p - upper_m) / (2.0 * limit)
        l1 = (lower_p - lower_m) / (2.0 * limit)
        return upper_m + u1 * limit, u1, lower_m + l1 * limit, l1

    def _max_tightening(self) -> float:
        """MAX_TIGHTENING_SHARE of the band's narrowest half-width (the chords are lines, so
        at a fin limit); 0 without a band."""
        if self.chords is None:
            return 0.0
        u0, u1, l0, l1 = self.chords
        half = min(0.5 * ((u0 + u1 * d) - (l0 + l1 * d))
                   for d in (-self.angle_limit, self.angle_limit))
        return MAX_TIGHTENING_SHARE * max(half, 0.0)

    def _build_condensed(self, n: int, q: np.ndarray, r: float, slack: float,
                         recoverable_slack: float, time_limit: float,
                         max_iterations: int) -> None:
        """The QP of the module docstring in the moves v (rho = T v, T the move blocking) and
        one slack per soft constraint (pitch, recoverable band: the largest violation over the
        horizon, an exact penalty as the per-step slacks of the sparse QP), the states
        eliminated; p = [s_0, reference rate, band tightening]."""
        moves = len(self.blocks)
        blocking = np.zeros((n, moves))
        first = np.cumsum([0] + self.blocks[:-1])
        for j, (start, length) in enumerate(zip(first, self.blocks)):
            blocking[start:start + length, j] = 1.0
        recoverable = 1 if self.chords is not None else 0
        size = moves + 1 + recoverable
        pitch_slack, band_slack = moves, moves + 1
        # s_k = phi[k] s_0 + gain[k] v (prediction of the module docstring).
        phi, gain = [np.eye(NX)], [np.zeros((NX, n))]
        for k in range(n):
            phi.append(self.ad @ phi[-1])
            step = self.ad @ gain[-1]
            step[:, k] += self.bd
            gain.append(step)
        gain = [np.hstack([g @ blocking, np.zeros((NX, size - moves))]) for g in gain]
        hessian = np.zeros((size, size))
        hessian[:moves, :moves] = r * blocking.T @ blocking
        cost = np.zeros(size)
        cost_p = np.zeros((size, NX + 2))
        for k in range(1, n + 1):
            weight = self.terminal if k == n else q
            ref = np.array([k * self.prediction_step, -1.0 / self.model.u, 0.0, 0.0, 0.0])
            hessian += gain[k].T @ weight @ gain[k]
            cost_p[:, :NX] += gain[k].T @ weight @ phi[k]
            cost_p[:, NX] -= gain[k].T @ weight @ ref
        hessian[pitch_slack, pitch_slack] = slack * SLACK_QUADRATIC
        cost[pitch_slack] = slack
        if recoverable:
            hessian[band_slack, band_slack] = recoverable_slack * SLACK_QUADRATIC
            cost[band_slack] = recoverable_slack
        rows, rows_p, lower, upper = [], [], [], []

        def row(a: np.ndarray, a_s0: np.ndarray, lo: float, hi: float,
                tightening: float = 0.0) -> None:
            # the bounds are lo - a_s0 s_0 - tightening t and hi - (the same): +1 lowers an
            # upper bound by t, -1 raises a lower one
            rows.append(a)
            rows_p.append(np.concatenate([a_s0, [0.0, tightening]]))
            lower.append(lo)
            upper.append(hi)

        if self.angle_limit is not None:
            low, high = -self.angle_limit - self.d_eq, self.angle_limit - self.d_eq
            tau = self.time_constant
            lead = np.zeros((n, size))
            lead[:, :moves] = tau * blocking
            for k in range(n):
                for end in (k, k + 1):
                    row(gain[end][4] + lead[k], phi[end][4], low, high)
        unit = np.eye(size)
        for k in range(1, n + 1):
            row(gain[k][1] - unit[pitch_slack], phi[k][1], -math.inf, self.max_pitch)
            row(gain[k][1] + unit[pitch_slack], phi[k][1], -self.max_pitch, math.inf)
        if self.chords is not None:
            u0, u1, l0, l1 = self.chords
            ell = np.append(self.region.left_eigenvector, 0.0)
            upper_row, lower_row = ell - u1 * np.eye(NX)[4], ell - l1 * np.eye(NX)[4]
            for k in range(1, n + 1):
                row(upper_row @ gain[k] - unit[band_slack], upper_row @ phi[k], -math.inf,
                    u0 + u1 * self.d_eq, 1.0)
                row(lower_row @ gain[k] + unit[band_slack], lower_row @ phi[k],
                    l0 + l1 * self.d_eq, math.inf, -1.0)
        rate = self.rate_limit if self.rate_limit is not None else math.inf
        var_lower = np.concatenate([np.full(moves, -rate), np.zeros(size - moves)])
        var_upper = np.concatenate([np.full(moves, rate), np.full(size - moves, math.inf)])
        self._inputs = 0
        self.solver = CondensedQp(hessian, cost, cost_p, np.array(rows), np.array(lower),
                                  np.array(upper), np.array(rows_p), var_lower, var_upper,
                                  time_limit, max_iterations)
        self._good = None

    def _build_qp(self, n: int, q: np.ndarray, r: float, slack: float,
                  recoverable_slack: float, time_limit: float, max_iterations: int) -> None:
        """The constant QP matrices (module docstring); only q, l, u change per step."""
        self._states = NX * (n + 1)
        self._inputs = self._states
        self._slacks = self._states + n
        self._recoverable_slacks = self._slacks + n
        recoverable = n if self.chords is not None else 0
        size = self._recoverable_slacks + recoverable
        # s_0 is fixed: no cost on it.
        hessian = sparse.block_diag([sparse.csc_matrix((NX, NX))]
                                    + [sparse.csc_matrix(q)] * (n - 1) + [self.terminal]
                                    + [sparse.identity(n) * r,
                                       sparse.identity(n) * slack * SLACK_QUADRATIC]
                                    + [sparse.identity(recoverable) * recoverable_slack
                                       * SLACK_QUADRATIC],
                                    format='csc')
        self._q_unit = np.zeros(size)          # q per unit of reference rate
        self._q_base = np.zeros(size)
        self._q_base[self._slacks:self._recoverable_slacks] = slack
        self._q_base[self._recoverable_slacks:] = recoverable_slack
        for k in range(1, n + 1):
            weight = self.terminal if k == n else q
            ref = np.array([k * self.prediction_step, -1.0 / self.model.u, 0.0, 0.0, 0.0])
            self._q_unit[NX * k:NX * (k + 1)] = -weight @ ref
        rows, cols, vals, lower, upper = [], [], [], [], []
        self._band_upper: list[int] = []       # the band's rows (tightened per step)
        self._band_lower: list[int] = []

        def row(entries: list[tuple[int, float]], lo: float, hi: float) -> None:
            index = len(lower)
            for col, val in entries:
                rows.append(index)
                cols.append(col)
                vals.append(val)
            lower.append(lo)
            upper.append(hi)

        def s(k: int, i: int) -> int:
            return NX * k + i

        for i in range(NX):                    # s_0 = the current state (updated per step)
            row([(s(0, i), 1.0)], 0.0, 0.0)
        for k in range(n):                     # s_{k+1} = Ad s_k + bd rho_k
            for i in range(NX):
                row([(s(k + 1, i), 1.0)] + [(s(k, j), -self.ad[i, j]) for j in range(NX)
                                            if self.ad[i, j] != 0.0]
                    + [(self._inputs + k, -self.bd[i])], 0.0, 0.0)
        rate = self.rate_limit if self.rate_limit is not None else INFINITY
        for k in range(n):
            row([(self._inputs + k, 1.0)], -rate, rate)
        if self.angle_limit is not None:
            low, high = -self.angle_limit - self.d_eq, self.angle_limit - self.d_eq
            tau = self.time_constant
            for k in range(n):
                for end in (k, k + 1):
                    row([(s(end, 4), 1.0), (self._inputs + k, tau)], low, high)
        for k in range(1, n + 1):
            row([(s(k, 1), 1.0), (self._slacks + k - 1, -1.0)], -INFINITY, self.max_pitch)
            row([(s(k, 1), 1.0), (self._slacks + k - 1, 1.0)], -self.max_pitch, INFINITY)
            row([(self._slacks + k - 1, 1.0)], 0.0, INFINITY)
        if self.chords is not None:
            u0, u1, l0, l1 = self.chords
            ell = self.region.left_eigenvector
            for k in range(1, n + 1):
                body = [(s(k, i), float(ell[i])) for i in range(4) if ell[i] != 0.0]
                slack_k = self._recoverable_slacks + k - 1
                self._band_upper.append(len(lower))
                row(body + [(s(k, 4), -u1), (slack_k, -1.0)], -INFINITY, u0 + u1 * self.d_eq)
                self._band_lower.append(len(lower))
                row(body + [(s(k, 4), -l1), (slack_k, 1.0)], l0 + l1 * self.d_eq, INFINITY)
                row([(slack_k, 1.0)], 0.0, INFINITY)
        constraints = sparse.csc_matrix((vals, (rows, cols)), shape=(len(lower), size))
        self._lower, self._upper = np.array(lower), np.array(upper)
        self.solver = osqp.OSQP()
        self.solver.setup(sparse.triu(hessian, format='csc'), self._q_base.copy(), constraints,
                          self._lower.copy(), self._upper.copy(), **OSQP_SETTINGS,
                          max_iter=max_iterations,
                          time_limit=time_limit if time_limit > 0.0 else INFINITY)
        self._good: tuple[np.ndarray, np.ndarray] | None = None

    # --- the law ----------------------------------------------------------------------------
    def reset(self, fin: float | None = None) -> None:
        """Set the fin model to `fin` (rad; None: the equilibrium angle), e.g. when the law is
        engaged again after another law drove the fin."""
        self.fin = float(self.d_eq if fin is None else fin)
        if self.angle_limit is not None:
            self.fin = max(-self.angle_limit, min(self.angle_limit, self.fin))
        self._fin_before = self.fin

    def admissible(self, command: float) -> float:
        """`command` clipped to the fin's angle limit and to where the lag does not reach the
        rate limit from the modelled fin angle."""
        if self.rate_limit is not None:
            reach = self.rate_limit * self.lead
            command = max(self.fin - reach, min(self.fin + reach, command))
        if self.angle_limit is not None:
            command = max(-self.angle_limit, min(self.angle_limit, command))
        return float(command)

    def command(self, x: np.ndarray, reference: Reference) -> float:
        state = np.asarray(x, dtype=float)
        if not (np.all(np.isfinite(state)) and math.isfinite(reference.depth)
                and math.isfinite(reference.rate)):
            self.fallbacks['non_finite_input'] += 1
            return self._apply(self.fin)
        start = np.array([state[0] - reference.depth, state[1], state[2] - self.w_eq,
                          state[3], self.fin - self.d_eq])
        rho = self._solve(start, reference.rate)
        if rho is None:
            return self._apply(self._fallback(state, start, reference))
        return self._apply(self.fin + self.lead * rho)

    def _solve(self, start: np.ndarray, rate: float) -> float | None:
        """rho_0 of the QP, or None (the reason counted in `fallbacks`)."""
        try:
            if self.backend == 'osqp':
                lower, upper = self._lower.copy(), self._upper.copy()
                lower[:NX] = upper[:NX] = start
                upper[self._band_upper] -= self.tightening
                lower[self._band_lower] += self.tightening
                self.solver.update(q=self._q_base + rate * self._q_unit, l=lower, u=upper)
            else:
                self.solver.update(np.append(start, [rate, self.tightening]))
            result = self.solver.solve(raise_error=False)
        except Exception as exc:          # noqa: BLE001 - any solver failure is a fallback
            self.last_status = f'error: {type(exc).__name__}'
            self.fallbacks['solver_error'] += 1
            self._restore()
            return None
        status = int(result.info.status_val)
        self.last_status = str(result.info.status)
        self.last_iterations = int(result.info.iter)
        if status not in _SOLVED:
            self.fallbacks[_REASONS.get(status, f'status_{self.last_status}')] += 1
            self._restore()
            return None
        rho = float(result.x[self._inputs])
        if not math.isfinite(rho):
            self.fallbacks['non_finite_solution'] += 1
            self._restore()
            return None
        if status != int(osqp.SolverStatus.OSQP_SOLVED):
            self.solver_notes['solved_inaccurate'] += 1
        if self.backend == 'osqp':
            self._good = (result.x.copy(), result.y.copy())
        return rho

    def _restore(self) -> None:
        """Warm-start the next solve from the last solution that was used, not from the
        iterate a failed solve left."""
        if self._good is not None:
            try:
                self.solver.warm_start(x=self._good[0], y=self._good[1])
            except Exception:             # noqa: BLE001 - a cold start is still a start
                self._good = None

    def _fallback(self, state: np.ndarray, start: np.ndarray, reference: Reference) -> float:
        """The bounded command when the QP gave none: the recovering fin near the edge of the
        recoverable region, else the saturated LQR on the fin rate."""
        if self.region is not None and \
                self.region.margin(state, reference.depth, self.fin) < self.margin:
            return self.region.recovering_fin(state, reference.depth, self.fin)
        goal = np.array([0.0, -reference.rate / self.model.u, 0.0, 0.0, 0.0])
        rho = float(-self.fallback_gain @ (start - goal))
        if not math.isfinite(rho):
            return self.fin
        return self.fin + self.lead * rho

    def _apply(self, command: float) -> float:
        """The admissible command, with the fin model propagated over one command period."""
        command = self.admissible(command)
        self._fin_before = self.fin
        self.fin = self._propagate(self.fin, command)
        return command

    def _propagate(self, fin: float, command: float) -> float:
        rate = self.rate_limit if self.rate_limit is not None else math.inf
        if self.angle_limit is not None:
            command = max(-self.angle_limit, min(self.angle_limit, command))
        return lagged_fin(fin, command, self.command_period, self.time_constant, rate)

    def solver_fallbacks(self) -> int:
        return sum(self.fallbacks.values())

    def observe_uncertainty(self, covariance: np.ndarray | None) -> None:
        """The band's tightening for the next commands: recoverable_sigmas sqrt(ell' P ell)
        from the estimate's error covariance P on [z, theta, w, q]
        (RecoverableRegion.mode_deviation: 0 for None or a P that is not a finite 4 x 4),
        at most max_tightening."""
        if self.chords is None or self.sigmas == 0.0:    # no band, or off (the default)
            self.tightening = 0.0
            return
        self.tightening = min(self.sigmas * self.region.mode_deviation(covariance),
                              self.max_tightening)

    def recovery_margin(self) -> float | None:
        """recoverable_margin - RECOVERY_GAP: the law keeps its own band above it."""
        return None if self.chords is None else max(self.margin - RECOVERY_GAP, 0.0)

    def applied(self, command: float) -> None:
        """Tell the law that `command` was sent instead of its last one (a supervisor's
        override): the fin model is propagated again from before that step with it."""
        if math.isfinite(command):
            self.fin = self._propagate(self._fin_before, float(command))

    def describe(self) -> str:
        fin = 'unlimited' if self.angle_limit is None else f'+-{self.angle_limit:.4g} rad'
        rate = 'unlimited' if self.rate_limit is None else f'+-{self.rate_limit:.4g} rad/s'
        solver = f'{self.backend}, {len(self.blocks)} moves'
        return (f'{self.name}: {solver}, N = {self.horizon} x {self.prediction_step:g} s, Q = '
                f'{np.array2string(self.q_weights[:4], precision=4)}, R = '
                f'{self.params["fin_rate_weight"]:g}, fin {fin}, rate {rate}, lag '
                f'{self.time_constant:g} s, soft pitch limit {self.max_pitch:.4g} rad, '
                f'{self.region_note}')
