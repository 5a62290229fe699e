"""The minimum-time manoeuvre (issue 10, section 4): the bound every depth law is measured
against.

From rest at 0 m (x = 0, fin 0) to rest within the band of a target depth, with the vehicle's
stern-plane actuator and a pitch limit, in the least time T*. The vehicle is the nonlinear model
of thesis eq. 3.2 (`DivingPlaneModel`). The actuator is the sim's: a first-order lag
delta' = (delta_c - delta) / tau (Fossen's MSS REMUS 100 model, tau = 0.1 s) toward the command
clipped to |delta_c| <= angle_limit (Prestero 2001: 13.6 deg), with |delta'| <= rate_limit.
When it lags or is rate limited the fin is a state and its rate the control (`auv_problem`
shows that this describes exactly the motions the lag can make); with neither, the fin angle is
the control. The terminal state is the equilibrium of `DivingPlaneModel.equilibrium` (pitch,
heave and pitch rate at rest, fin at the equilibrium angle) with the depth inside the band, so
the vehicle stays there with the fin held.

Free final time, direct multiple shooting: N intervals of length T/N, the control held over
each, RK4 substeps per interval, continuity as equality constraints, |pitch| <= max_pitch and
the fin bounds on every node; IPOPT (through CasADi) minimises T. `solve_min_time` does this for
any ODE (used for the double-integrator check, T* = 2 sqrt(d / a_max));
`minimum_time_manoeuvre` builds the AUV problem; `refined_manoeuvre` solves it on N, 2N, 4N
intervals, each warm-started from the coarser solution, to check convergence. Results and
measured convergence: docs/control_laws.md, "The minimum-time bound".

ROS-free (the auv_model layer)."""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from auv_model.actuator import ActuatorSpec
from auv_model.model import DivingPlaneModel
from auv_model.profiles import load_profile

DEFAULT_MAX_PITCH = math.radians(30.0)   # rad, the MSS REMUS 100 autopilot's pitch limit
DEFAULT_BAND = 0.02                      # settling band, fraction of the step
DEFAULT_INTERVALS = 50                   # shooting intervals of the coarsest grid
DEFAULT_SUBSTEPS = 2                     # RK4 steps per shooting interval
DEFAULT_TOLERANCE = 1e-9                 # IPOPT tol

Rhs = Callable[[ca.SX, ca.SX], ca.SX]


@dataclass(frozen=True)
class OdeProblem:
    """Minimise T subject to x' = rhs(x, u), x(0) = x0, u in [u_lower, u_upper], x in
    [x_lower, x_upper] on every node, x(T) in [xf_lower, xf_upper] and, at both ends of every
    interval (with that interval's u), path(x, u) in [path_lower, path_upper] (none if `path`
    is None)."""

    rhs: Rhs
    x0: Sequence[float]
    u_lower: Sequence[float]
    u_upper: Sequence[float]
    x_lower: Sequence[float]
    x_upper: Sequence[float]
    xf_lower: Sequence[float]
    xf_upper: Sequence[float]
    path: Rhs | None = None
    path_lower: Sequence[float] = ()
    path_upper: Sequence[float] = ()
    t_max: float = 1e3

    @property
    def nx(self) -> int:
        return len(self.x0)

    @property
    def nu(self) -> int:
        return len(self.u_lower)


@dataclass(frozen=True)
class ShootingSolution:
    """T, the node times t (N+1), states x (N+1, nx), controls u (N, nu) held over each
    interval, and IPOPT's verdict."""

    T: float
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: str
    success: bool
    iterations: int

    @property
    def intervals(self) -> int:
        return len(self.u)


def _rk4_interval(problem: OdeProblem, substeps: int) -> ca.Function:
    """x(t + h) from x(t) with u held: `substeps` classical RK4 steps of h / substeps."""
    x = ca.SX.sym('x', problem.nx)
    u = ca.SX.sym('u', problem.nu)
    h = ca.SX.sym('h')
    step = h / substeps
    xk = x
    for _ in range(substeps):
        k1 = problem.rhs(xk, u)
        k2 = problem.rhs(xk + 0.5 * step * k1, u)
        k3 = problem.rhs(xk + 0.5 * step * k2, u)
        k4 = problem.rhs(xk + step * k3, u)
        xk = xk + step / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return ca.Function('interval', [x, u, h], [xk])


Guess = tuple[float, np.ndarray, np.ndarray]     # (T, x (N+1, nx), u (N, nu))


def resample(solution: ShootingSolution, intervals: int) -> Guess:
    """(T, x, u) of `solution` on a grid of `intervals` intervals: states interpolated
    linearly, each control taken from the coarse interval holding the new one's midpoint."""
    s_old = np.linspace(0.0, 1.0, solution.intervals + 1)
    s_new = np.linspace(0.0, 1.0, intervals + 1)
    x = np.column_stack([np.interp(s_new, s_old, solution.x[:, i])
                         for i in range(solution.x.shape[1])])
    mid = 0.5 * (s_new[:-1] + s_new[1:])
    index = np.minimum((mid * solution.intervals).astype(int), solution.intervals - 1)
    return solution.T, x, solution.u[index]


def solve_min_time(problem: OdeProblem, intervals: int, guess_T: float,
                   guess_x: np.ndarray, guess_u: np.ndarray,
                   substeps: int = DEFAULT_SUBSTEPS,
                   tolerance: float = DEFAULT_TOLERANCE,
                   max_iterations: int = 3000) -> ShootingSolution:
    """Free-final-time direct multiple shooting of `problem` on `intervals` equal intervals,
    from the initial guess (guess_x: (N+1, nx), guess_u: (N, nu)); IPOPT minimises T."""
    if intervals < 1 or substeps < 1:
        raise ValueError('intervals and substeps must be at least 1')
    nx, nu, n = problem.nx, problem.nu, intervals
    guess_x = np.asarray(guess_x, dtype=float).reshape(n + 1, nx)
    guess_u = np.asarray(guess_u, dtype=float).reshape(n, nu)
    # MX variables and the interval map: the derivatives are built once on one interval's SX
    # function, not on the expanded graph of all of them (which takes seconds per grid).
    step = _rk4_interval(problem, substeps).map(n)
    T = ca.MX.sym('T')
    X = ca.MX.sym('X', nx, n + 1)      # column k: node k
    U = ca.MX.sym('U', nu, n)          # column k: interval k
    g = [ca.vec(step(X[:, :-1], U, T / n) - X[:, 1:])]
    g_lower = [0.0] * (nx * n)
    g_upper = [0.0] * (nx * n)
    if problem.path is not None:
        x = ca.SX.sym('x', nx)
        u = ca.SX.sym('u', nu)
        path = ca.Function('path', [x, u], [problem.path(x, u)]).map(n)
        g += [ca.vec(path(X[:, :-1], U)), ca.vec(path(X[:, 1:], U))]
        g_lower += list(problem.path_lower) * (2 * n)
        g_upper += list(problem.path_upper) * (2 * n)
    w = ca.vertcat(T, ca.vec(X), ca.vec(U))
    w_lower = [1e-6 * problem.t_max] + list(problem.x0)
    w_upper = [problem.t_max] + list(problem.x0)
    for k in range(1, n + 1):
        last = k == n
        lower = np.maximum(problem.x_lower, problem.xf_lower) if last else problem.x_lower
        upper = np.minimum(problem.x_upper, problem.xf_upper) if last else problem.x_upper
        w_lower += list(lower)
        w_upper += list(upper)
    w_lower += list(problem.u_lower) * n
    w_upper += list(problem.u_upper) * n
    w0 = np.concatenate([[guess_T], guess_x.ravel(), guess_u.ravel()])
    options = {'ipopt.print_level': 0, 'ipopt.sb': 'yes', 'print_time': False,
               'ipopt.tol': tolerance, 'ipopt.max_iter': max_iterations}
    solver = ca.nlpsol('min_time', 'ipopt', {'x': w, 'f': T, 'g': ca.vertcat(*g)}, options)
    result = solver(x0=w0, lbx=w_lower, ubx=w_upper, lbg=g_lower, ubg=g_upper)
    stats = solver.stats()
    values = np.asarray(result['x']).ravel()
    t_star = float(values[0])
    x = values[1:1 + (n + 1) * nx].reshape(n + 1, nx)
    u = values[1 + (n + 1) * nx:].reshape(n, nu)
    return ShootingSolution(T=t_star, t=np.linspace(0.0, t_star, n + 1), x=x, u=u,
                            status=str(stats['return_status']),
                            success=bool(stats['success']),
                            iterations=int(stats['iter_count']))


@dataclass(frozen=True)
class MinTimeResult:
    """The minimum-time manoeuvre on one grid: T* (s), node times t (N+1), states (N+1, 4)
    [z, theta, w, q], fin angle (N+1, linear between nodes), fin rate (N, held over each
    interval), fin command at the start of each interval (N), solver status.

    The command that makes a lagged fin follow the trajectory is delta + tau delta', a ramp
    within each interval: `command_at` evaluates it at any time."""

    depth_step: float
    time_constant: float
    T: float
    t: np.ndarray
    states: np.ndarray
    fin: np.ndarray
    fin_rate: np.ndarray
    fin_command: np.ndarray
    status: str
    success: bool
    iterations: int
    solution: ShootingSolution

    @property
    def intervals(self) -> int:
        return len(self.fin_rate)

    def command_at(self, time: float) -> float:
        """The fin command at `time` (s): delta(t) + tau delta'(t); the equilibrium fin angle
        (the final one) after T*."""
        if time >= self.T:
            return float(self.fin[-1])
        k = min(int(max(time, 0.0) / self.T * self.intervals), self.intervals - 1)
        fin = self.fin[k] + self.fin_rate[k] * (time - self.t[k])
        return float(fin + self.time_constant * self.fin_rate[k])


def auv_problem(model: DivingPlaneModel, actuator: ActuatorSpec, depth_step: float,
                max_pitch: float = DEFAULT_MAX_PITCH,
                band: float = DEFAULT_BAND) -> OdeProblem:
    """The AUV's rest-to-rest problem: state [z, theta, w, q] of eq. 3.2, plus the fin delta
    when the actuator lags or is rate limited.

    The fin is then a state and its rate r = delta' the control, with |r| <= rate_limit and
    |delta + tau r| <= angle_limit: these are exactly the fin motions the rate-limited lag
    toward a clipped command can make (the command delta_c = delta + tau r makes the lag move
    at r; a clipped command or the rate limit allow no other), with no grid imposed on the
    command. r is held over an interval, so delta is linear there and both constraints are
    checked at both ends of every interval, which holds them on the whole interval."""
    if not math.isfinite(actuator.angle_limit):
        raise ValueError('the minimum-time manoeuvre needs a finite fin angle limit: with an '
                         'unbounded fin T* tends to 0')
    if depth_step == 0.0 or not math.isfinite(depth_step):
        raise ValueError(f'depth_step must be finite and non-zero, not {depth_step!r}')
    if not 0.0 < max_pitch < math.pi / 2 or not 0.0 < band < 1.0:
        raise ValueError('max_pitch must be in (0, pi/2) rad and band in (0, 1)')
    limit, rate, tau = actuator.angle_limit, actuator.rate_limit, actuator.time_constant
    x_eq, d_eq = model.equilibrium(depth_step)
    if abs(d_eq) > limit:
        raise ValueError(f'the equilibrium fin angle {d_eq:g} rad is beyond the limit')
    tolerance = band * abs(depth_step)
    rest = [float(v) for v in x_eq[1:]]
    body_lower = [-ca.inf, -max_pitch, -ca.inf, -ca.inf]
    body_upper = [ca.inf, max_pitch, ca.inf, ca.inf]
    final_lower = [depth_step - tolerance, *rest]
    final_upper = [depth_step + tolerance, *rest]

    def body(x: ca.SX, fin: ca.SX) -> list[ca.SX]:
        """Thesis eq. 3.2 with the stern plane `fin`."""
        return [x[2] * ca.cos(x[1]) - model.u * ca.sin(x[1]),
                x[3],
                model.A31 * x[2] + model.A32 * x[3] + model.B31 * fin,
                model.A41 * x[2] + model.A42 * x[3] + model.B41 * fin]

    if tau > 0.0 or math.isfinite(actuator.rate_limit):
        def with_fin(x: ca.SX, u: ca.SX) -> ca.SX:
            return ca.vertcat(*body(x, x[4]), u[0])

        def command(x: ca.SX, u: ca.SX) -> ca.SX:
            return x[4] + tau * u[0]

        lagged = tau > 0.0
        return OdeProblem(rhs=with_fin, x0=[0.0] * 5, u_lower=[-rate], u_upper=[rate],
                          x_lower=body_lower + [-limit], x_upper=body_upper + [limit],
                          xf_lower=final_lower + [d_eq], xf_upper=final_upper + [d_eq],
                          path=command if lagged else None,
                          path_lower=[-limit] if lagged else (),
                          path_upper=[limit] if lagged else ())

    def direct(x: ca.SX, u: ca.SX) -> ca.SX:
        return ca.vertcat(*body(x, u[0]))

    return OdeProblem(rhs=direct, x0=[0.0] * 4, u_lower=[-limit], u_upper=[limit],
                      x_lower=body_lower, x_upper=body_upper,
                      xf_lower=final_lower, xf_upper=final_upper)


def ramp_guess(model: DivingPlaneModel, depth_step: float, intervals: int, nx: int,
               nu: int, max_pitch: float = DEFAULT_MAX_PITCH) -> Guess:
    """The initial guess: depth a linear ramp from 0 to the target over the time a descent at
    the pitch limit takes (|step| / (u sin max_pitch)) plus 2 s to pitch in and out; every
    other state and the control 0. Not dynamically consistent: multiple shooting does not need
    it to be."""
    duration = abs(depth_step) / (model.u * math.sin(max_pitch)) + 2.0
    x = np.zeros((intervals + 1, nx))
    x[:, 0] = np.linspace(0.0, depth_step, intervals + 1)
    return duration, x, np.zeros((intervals, nu))


def _as_result(depth_step: float, problem: OdeProblem, actuator: ActuatorSpec,
               solution: ShootingSolution) -> MinTimeResult:
    if problem.nx == 5:
        fin = solution.x[:, 4]
        rate = solution.u[:, 0]
    else:                     # the fin is the control: a step at each node
        fin = np.append(solution.u[:, 0], solution.u[-1, 0])
        rate = np.zeros(solution.intervals)
    tau = actuator.time_constant
    return MinTimeResult(depth_step=depth_step, time_constant=tau, T=solution.T,
                         t=solution.t, states=solution.x[:, :4], fin=fin, fin_rate=rate,
                         fin_command=fin[:-1] + tau * rate, status=solution.status,
                         success=solution.success, iterations=solution.iterations,
                         solution=solution)


def minimum_time_manoeuvre(model: DivingPlaneModel, actuator: ActuatorSpec,
                           depth_step: float, max_pitch: float = DEFAULT_MAX_PITCH,
                           band: float = DEFAULT_BAND, intervals: int = DEFAULT_INTERVALS,
                           substeps: int = DEFAULT_SUBSTEPS,
                           tolerance: float = DEFAULT_TOLERANCE,
                           warm_start: MinTimeResult | None = None) -> MinTimeResult:
    """T* and the trajectory from rest at 0 m to rest within `band` of `depth_step` (m,
    positive down) with |pitch| <= max_pitch; initial guess `ramp_guess`, or `warm_start`
    (a solution of the same problem on another grid) resampled."""
    problem = auv_problem(model, actuator, depth_step, max_pitch, band)
    if warm_start is not None:
        guess = resample(warm_start.solution, intervals)
    else:
        guess = ramp_guess(model, depth_step, intervals, problem.nx, problem.nu, max_pitch)
    solution = solve_min_time(problem, intervals, *guess, substeps=substeps,
                              tolerance=tolerance)
    return _as_result(depth_step, problem, actuator, solution)


REPORT_REFINEMENTS = 2      # the reports' T*: grids of 50, 100 and 200 intervals


def step_minimum_time(model: DivingPlaneModel, actuator: ActuatorSpec,
                      step: float) -> 'MinTimeResult | None':
    """The minimum-time manoeuvre from rest at 0 m to rest in the 2 % band of `step` (m) on the
    finest of refined_manoeuvre's REPORT_REFINEMENTS grids, as the campaign reports give T*;
    None when it is not defined (no angle limit: T* -> 0, or a zero or non-finite step)."""
    if not math.isfinite(actuator.angle_limit) or step == 0.0 or not math.isfinite(step):
        return None
    return refined_manoeuvre(model, actuator, step, refinements=REPORT_REFINEMENTS)[-1]


def refined_manoeuvre(model: DivingPlaneModel, actuator: ActuatorSpec, depth_step: float,
                      max_pitch: float = DEFAULT_MAX_PITCH, band: float = DEFAULT_BAND,
                      intervals: int = DEFAULT_INTERVALS, refinements: int = 2,
                      substeps: int = DEFAULT_SUBSTEPS) -> list[MinTimeResult]:
    """The manoeuvre on N, 2N, ... 2^refinements N intervals, each warm-started from the one
    before; T* per grid shows the convergence."""
    results: list[MinTimeResult] = []
    for level in range(refinements + 1):
        results.append(minimum_time_manoeuvre(
            model, actuator, depth_step, max_pitch, band, intervals * 2 ** level, substeps,
            warm_start=results[-1] if results else None))
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m auv_model.min_time --step 10 --profile remus_thesis`: T* per grid."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--step', type=float, default=10.0, help='depth step, m (down > 0)')
    parser.add_argument('--profile', default='remus_thesis', help='vehicle profile')
    parser.add_argument('--intervals', type=int, default=DEFAULT_INTERVALS,
                        help='shooting intervals of the coarsest grid')
    parser.add_argument('--refinements', type=int, default=2, help='grid doublings')
    parser.add_argument('--angle-limit', type=float, help="fin limit, rad (the profile's)")
    parser.add_argument('--rate-limit', type=float, help="fin rate limit, rad/s (the profile's)")
    parser.add_argument('--time-constant', type=float, help="fin lag, s (the profile's)")
    parser.add_argument('--max-pitch', type=float, default=math.degrees(DEFAULT_MAX_PITCH),
                        help='pitch limit, deg')
    args = parser.parse_args(argv)
    model = DivingPlaneModel.from_profile(load_profile(args.profile))
    overrides = {key: value for key in ('angle_limit', 'rate_limit', 'time_constant')
                 if (value := getattr(args, key)) is not None}
    actuator = dataclasses.replace(model.actuator, **overrides)
    model = dataclasses.replace(model, actuator=actuator)
    results = refined_manoeuvre(model, actuator, args.step, math.radians(args.max_pitch),
                                intervals=args.intervals, refinements=args.refinements)
    print(f'{args.profile}, step {args.step:g} m, {actuator}')
    for result in results:
        print(f'N = {result.intervals:4d}: T* = {result.T:.6f} s  ({result.status}, '
              f'{result.iterations} iterations)')
    return 0 if all(r.success for r in results) else 1


if __name__ == '__main__':
    raise SystemExit(main())
