"""cascade: the depth autopilot practitioners use (issue 10, section 3), Fossen's REMUS 100
successive-loop structure (MSS, VESSELS/SIMremus100.m: theta_d = Kp_z (z - z_d), delta_s =
-Kp_theta (theta - theta_d) - Kd_theta q - K_w w, the stern plane saturated), with every gain
computed from the model instead of tuned by hand.

Outer loop, depth error e = z - z_ref to a saturated pitch reference (z' = w cos(theta) -
u sin(theta), thesis eq. 3.2: to go deeper the nose goes down, theta < 0, so theta_ref has the
sign of e):

    theta_ref = sat(theta_ff + sign(e) min(k_z |e|, sqrt(q_max |e| / u)), +-max_pitch)

with theta_ff = -asin(z_ref' / u) the glide pitch of the reference rate. The square-root
branch is a braking curve: pitching back from theta to 0 at the pitch rate q_max covers
u theta^2 / (2 q_max) of depth, so |theta_ref| <= sqrt(q_max |e| / u) leaves the vehicle twice
that distance to level off. Inner loop, pitch to stern plane, as a pitch-rate loop around a
saturated pitch-rate reference:

    q_ref = sat(-(k_theta / k_q) (theta - theta_ref), +-q_max)
    delta = sat(d_eq - k_q (q - q_ref) - k_w (w - w_eq), +-angle_limit)

Unsaturated, delta = d_eq - k_theta (theta - theta_ref) - k_q q - k_w w, i.e. the linear state
feedback F = [-k_theta k_z, k_theta, k_w, k_q] (thesis 3.11/3.12). Its gains come from one
pole placement on the linearisation (thesis 3.6/3.7), augmented with the fin lag delta' =
(delta_c - delta) / T when model.actuator.time_constant T > 0 (the fin angle is not fed back:
4 gains for 5 states, so 4 poles are placed and the 5th is where the trace of the augmented
matrix puts it; refused unless it is stable):

- the heave/pitch-rate modes (eigenvalues of [A31 A32; A41 A42], +0.81 and -2.64 on the REMUS
  profiles) mirrored into the left half plane: the least fin effort that stabilises them (the
  LQR limit of expensive control), the fin's authority being what the limit bounds;
- the pitch pole at -pitch_bandwidth;
- the depth pole at -pitch_bandwidth / time_scale_factor (the outer loop that much slower).

k_z = -F_z / k_theta follows from the placement; the reduced depth dynamics z' ~ -u theta would
give k_z = pitch_bandwidth / (time_scale_factor u), which the coupling of w into z' (the
non-minimum-phase zero of remus_thesis) makes wrong, so it is not used. Nothing is cancelled:
the law is full-state feedback with saturations, valid on either profile.

q_max = rate_authority * |q_ss| * angle_limit, where q_ss = -[0 1] [A31 A32; A41 A42]^-1
[B31; B41] is the steady pitch rate per radian of fin (the most a held fin can turn the
vehicle); the rest of the fin's range is left for holding the open-loop unstable mode. With the
ideal actuator (angle_limit inf) neither the fin nor the pitch rate is clipped. The law keeps
no state (no integral term), so it cannot wind up."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from auv_controller_node.laws.base import ControlLaw, LawConfigError
from auv_model.design import format_eigenvalues, hurwitz_violation
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamSpec, ParamValue
from auv_model.reference import Reference


def _augmented(model: DivingPlaneModel) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of the linearisation at the origin (thesis 3.6/3.7), with the fin as a 5th state
    when the actuator lags (delta' = (delta_c - delta) / T); b is the input column."""
    a, b = model.linearize()
    tau = model.actuator.time_constant
    if tau <= 0.0:
        return a, b[:, 0]
    augmented = np.zeros((5, 5))
    augmented[:4, :4] = a
    augmented[:4, 4] = b[:, 0]
    augmented[4, 4] = -1.0 / tau
    column = np.zeros(5)
    column[4] = 1.0 / tau
    return augmented, column


def structured_placement(a: np.ndarray, b: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """F (4,) feeding back the first 4 states only, so that eig(A - b [F, 0]) contains `poles`
    (4 of them; with a 5th, unmeasured state the 5th eigenvalue is then fixed by the trace).
    For a single input, det(sI - A + b k^T) = det(sI - A) + sum_i k_i c_i(s) is affine in k:
    matching it to the desired polynomial (times (s - s5) with s5 unknown, which keeps it
    linear) is a square linear system, also for repeated poles."""
    n = a.shape[0]
    open_loop = np.poly(a)
    columns = []
    for i in range(4):
        unit = np.zeros(n)
        unit[i] = 1.0
        columns.append((np.poly(a - np.outer(b, unit)) - open_loop)[1:])
    desired = np.real(np.poly(poles))
    if n == 4:
        return np.linalg.solve(np.column_stack(columns), desired[1:] - open_loop[1:])
    # conv(desired, [1, -s5]) = [desired, 0] - s5 [0, desired]
    matrix = np.column_stack(columns + [np.concatenate(([0.0], desired))[1:]])
    solution = np.linalg.solve(matrix, np.concatenate((desired, [0.0]))[1:] - open_loop[1:])
    return solution[:4]


class CascadeLaw(ControlLaw):
    name = 'cascade'
    summary = ('depth -> saturated pitch reference -> pitch-rate -> stern plane (Fossen REMUS '
               '100), gains by pole placement, fin and pitch rate clipped to the actuator')
    parameters = (
        ParamSpec('max_pitch', 'double', math.radians(30.0),
                  'bound of the pitch reference (rad; 30 deg as the MSS REMUS 100 autopilot)',
                  minimum=0.05, maximum=1.4),
        ParamSpec('pitch_bandwidth', 'double', 1.5,
                  'pitch-loop pole (1/s): the closed loop has a pole at -pitch_bandwidth; '
                  'refused unless the designed loop is stable',
                  minimum=0.05, maximum=20.0),
        ParamSpec('time_scale_factor', 'double', 4.0,
                  'the depth pole is at -pitch_bandwidth / time_scale_factor (the outer loop '
                  'this many times slower than the pitch loop)', minimum=1.5, maximum=100.0),
        ParamSpec('rate_authority', 'double', 0.5,
                  'pitch-rate reference bound as a fraction of the steady pitch rate the fin '
                  'holds at its angle limit (the rest is left for the unstable mode); no bound '
                  'with an unlimited fin', minimum=0.05, maximum=1.0),
    )

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        self.max_pitch = float(params['max_pitch'])
        bandwidth = float(params['pitch_bandwidth'])
        factor = float(params['time_scale_factor'])
        heave_pitch = np.array([[model.A31, model.A32], [model.A41, model.A42]])
        mirrored = [complex(-abs(v.real), v.imag) for v in np.linalg.eigvals(heave_pitch)]
        self.requested_poles = np.array(mirrored + [-bandwidth, -bandwidth / factor])
        if any(v.real == 0.0 for v in mirrored):
            raise LawConfigError(f'cascade: the heave/pitch-rate modes '
                                 f'{format_eigenvalues(mirrored)} lie on the imaginary axis: '
                                 'no mirrored placement')
        a, b = _augmented(model)
        f_z, self.k_theta, self.k_w, self.k_q = (float(v) for v in structured_placement(
            a, b, self.requested_poles))
        closed = a.copy()
        closed[:, :4] -= np.outer(b, [f_z, self.k_theta, self.k_w, self.k_q])
        self.poles = np.linalg.eigvals(closed)
        unstable = hurwitz_violation(closed)
        if unstable:
            raise LawConfigError(f'cascade.pitch_bandwidth = {bandwidth:g}, time_scale_factor = '
                                 f'{factor:g}: the designed loop has eigenvalues {unstable}, '
                                 'not all < 0 (with the fin lag the 5th pole is fixed by the '
                                 'others); choose a smaller pitch_bandwidth')
        if self.k_theta == 0.0:
            raise LawConfigError('cascade: the placement gives no pitch feedback (k_theta = 0)')
        self.k_z = -f_z / self.k_theta
        if not self.k_z > 0.0:
            raise LawConfigError(f'cascade.time_scale_factor = {factor:g}: the placement gives '
                                 f'k_z = {self.k_z:.4g}, which would pitch the nose up to go '
                                 'deeper; choose a larger time_scale_factor')
        limit = model.actuator.angle_limit
        # None: no clip (the ideal actuator). Stored as None, not inf: a design value is finite.
        self.angle_limit: float | None = None if math.isinf(limit) else float(limit)
        self.pitch_rate_limit: float | None = None
        self.steady_rate_per_fin = float(-np.linalg.solve(
            heave_pitch, np.array([model.B31, model.B41]))[1])
        if self.angle_limit is not None:
            self.pitch_rate_limit = (float(params['rate_authority'])
                                     * abs(self.steady_rate_per_fin) * self.angle_limit)
            if not (self.pitch_rate_limit > 0.0 and self.k_theta / self.k_q > 0.0):
                raise LawConfigError(
                    f'cascade: no pitch-rate loop (q_max = {self.pitch_rate_limit:.4g} rad/s, '
                    f'k_theta / k_q = {self.k_theta / self.k_q:.4g}; both must be > 0)')

    def pitch_reference(self, x: np.ndarray, reference: Reference, theta_eq: float) -> float:
        """theta_ref of the outer loop (module docstring): saturated, with the braking curve."""
        error = float(x[0]) - reference.depth
        glide = -math.asin(max(-1.0, min(1.0, reference.rate / self.model.u)))
        outer = self.k_z * abs(error)
        if self.pitch_rate_limit is not None:
            outer = min(outer, math.sqrt(self.pitch_rate_limit * abs(error) / self.model.u))
        theta_ref = theta_eq + glide + math.copysign(outer, error)
        return max(-self.max_pitch, min(self.max_pitch, theta_ref))

    def command(self, x: np.ndarray, reference: Reference) -> float:
        x_eq, d_eq = self.model.equilibrium(reference.depth)
        theta_ref = self.pitch_reference(x, reference, float(x_eq[1]))
        theta_error = float(x[1]) - theta_ref
        w_error = float(x[2]) - float(x_eq[2])
        q = float(x[3])
        if self.pitch_rate_limit is None:
            d = d_eq - self.k_theta * theta_error - self.k_q * q - self.k_w * w_error
        else:
            q_max = self.pitch_rate_limit
            q_ref = max(-q_max, min(q_max, -self.k_theta / self.k_q * theta_error))
            d = d_eq - self.k_q * (q - q_ref) - self.k_w * w_error
        if self.angle_limit is not None:
            d = max(-self.angle_limit, min(self.angle_limit, d))
        return float(d)

    def describe(self) -> str:
        fin = 'unlimited' if self.angle_limit is None else f'+-{self.angle_limit:.4g} rad'
        rate = 'unlimited' if self.pitch_rate_limit is None else \
            f'+-{self.pitch_rate_limit:.4g} rad/s'
        return (f'{self.name}: theta_ref = sat({self.k_z:.4g} (z - z_ref), '
                f'+-{self.max_pitch:.4g} rad), k_theta = {self.k_theta:.4g}, k_q = '
                f'{self.k_q:.4g}, k_w = {self.k_w:.4g}, q_ref {rate}, fin {fin}, '
                f'closed-loop poles {format_eigenvalues(self.poles)}')
