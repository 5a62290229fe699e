"""full_state_smc: the sliding-mode construction of thesis 4.3.2 (4.30-4.46) on the full linear
4-state model (Healey-Lienard), which does not rely on minimum phase.

    F:      eig(A - B F) = {0, p2, p3, p4}            (pole placement, 4.43)
    S:      (A - B F)^T S = 0, scaled to S[0] = 1     (the null eigenvector, after 4.43)
    sigma = S^T (x - x_eq)                             (4.32)
    d     = d_eq - F (x - x_eq) - k sat(sigma / eps) / (S^T B)

On the linear model sigma' = -k sat(sigma/eps): sigma reaches the layer in finite time and,
inside it, the closed loop has the poles {-k/eps, p2, p3, p4}.

Defaults: p2..p4 = [-1, -3, -4] with k = 1, eps = 0.5, so that the pole -k/eps = -2 of the
boundary layer completes the chapter-3 set [-1, -2, -3, -4] (thesis 3.17): inside the layer the
linearised loop has the same poles as pole_placement, which makes the two comparable; eps = 0.5
and k = rho^2 = 1 are the thesis's 4.47 values.

Erratum: (4.42)/(4.45) print +(S^T B)^-1 rho^2 sat(sigma/eps); the reaching condition
(4.36)/(4.39) needs the minus sign used here. (4.45) feeds back -F X rather than the error;
the error x - x_eq about the equilibrium at the commanded depth is used. With a pole at 0 the
depth gain F[0] is 0 (S^T (A - B F) = 0 has first column -S^T B F[0]): depth enters only
through sigma.

At the actuator limit (issue 10): in the units above (S[0] = 1, sigma in m) the switching term
k sat(sigma/eps) / (S^T B) has the amplitude k / |S^T B| rad of fin: 5.5 rad on remus_thesis
(S^T B = -0.18), 23 times the REMUS 100 fin. Normalised to |S^T B| = 1 (S_fin = S / |S^T B|,
sigma in rad of fin, eps_fin = eps / |S^T B|) the same law reads d = d_eq - F e - sgn(S^T B) k
sat(sigma_fin / eps_fin): k is a fin angle, the layer is eps_fin rad wide, and the boundary-layer
pole -k/eps is unchanged. Neither form fits a 0.24 rad fin for a depth step (F e alone asks for
more), so with a real fin (model.actuator.angle_limit finite) the same law runs on the governed
error e_g of laws.bounded (BoundedStateFeedback.governed_error of the boundary-layer gain
K = F + (k/eps) S^T / (S^T B)), clipped to the fin:

    sigma_g = S^T e_g,   d = sat(d_eq - F e_g - k sat(sigma_g / eps) / (S^T B), +-D)

e_g has the depth error replaced so that K e_g is the saturated successive-loop command (the
depth error reaches the fin through a bounded pitch reference). Inside the layer (|sigma_g| <=
eps) the law is that bounded loop, which with the default poles is pole_placement's (the same
four poles, single input: the same gain); outside it the switching term acts, bounded by the
fin's clip (docs/control_laws.md, "At the actuator limit"). With the ideal actuator the printed
law is computed exactly as before.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from auv_controller_node.laws.base import ControlLaw, LawConfigError
from auv_controller_node.laws.bounded import BoundedStateFeedback, clip, fin_limit
from auv_controller_node.laws.normal_form_laws import format_gain, sat
from auv_model.design import FASTEST_POLE, DesignError, hurwitz_violation, sliding_surface
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamSpec, ParamValue
from auv_model.reference import Reference


class FullStateSmcLaw(ControlLaw):
    name = 'full_state_smc'
    summary = 'full-state SMC, S = null eigenvector of (A - B F)^T (thesis 4.3.2)'
    refusal_by_simulation = True
    parameters = (
        ParamSpec('poles', 'double_array', [-1.0, -3.0, -4.0],
                  'the three poles of A - B F besides 0 (1/s; the sliding dynamics): 3 real '
                  'numbers in [-1000, 0); refused unless the computed sliding motion and the '
                  'loop inside the boundary layer are stable', minimum=FASTEST_POLE, length=3),
        ParamSpec('switching_gain', 'double', 1.0,
                  'gain k of -k sat(sigma/eps) / (S^T B) (thesis 4.45: rho^2), > 0; the '
                  'boundary-layer pole is -k/eps', minimum=1e-6, maximum=1e6),
        ParamSpec('eps', 'double', 0.5, 'boundary-layer width of sat(sigma/eps), in the units '
                  'of sigma (m, S[0] = 1), > 0', minimum=1e-6, maximum=1e6),
    )

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        a, b = model.linearize()
        try:
            design = sliding_surface(a, b, params['poles'])
        except DesignError as exc:
            raise LawConfigError(f'{self.name}.poles: {exc}') from exc
        self.gain = design.gain[0]
        self.surface = design.surface
        self.surface_input = float(self.surface @ b[:, 0])          # S^T B
        self.switching_gain = float(params['switching_gain'])
        self.eps = float(params['eps'])
        unstable = hurwitz_violation(a - b @ self.boundary_layer_gain()[None, :])
        if unstable:
            raise LawConfigError(
                f'{self.name}.poles/{self.name}.switching_gain/{self.name}.eps: inside the '
                f'boundary layer the linearised loop has eigenvalues {unstable}, not all < 0 '
                f'(designed: -k/eps = {-self.switching_gain / self.eps:.4g} and the poles '
                f'{list(params["poles"])}); choose poles and k/eps of moderate magnitude')
        # The |S^T B| = 1 normalisation (module docstring): the switching amplitude in rad of
        # fin and the layer width in rad of fin.
        self.switching_amplitude = self.switching_gain / abs(self.surface_input)
        self.layer_width_fin = self.eps / abs(self.surface_input)
        limit = fin_limit(model)
        self.bounded = None if limit is None else BoundedStateFeedback(
            model, self.boundary_layer_gain(), limit)

    def boundary_layer_gain(self) -> np.ndarray:
        """F + (k / eps) S^T / (S^T B): the state feedback the law is inside the boundary layer
        |sigma| < eps, where the linearised loop has the poles {-k/eps, p2, p3, p4}."""
        return self.gain + self.switching_gain / (self.eps * self.surface_input) * self.surface

    def command(self, x: np.ndarray, reference: Reference) -> float:
        if self.bounded is not None:
            # The real fin (module docstring): the same law on the governed error, clipped.
            error, d_eq = self.bounded.governed_error(x, reference)
        else:
            x_eq, d_eq = self.model.equilibrium(reference.depth)
            error = np.asarray(x, dtype=float) - x_eq
        sigma = float(self.surface @ error)
        d = float(d_eq - self.gain @ error
                  - self.switching_gain * sat(sigma / self.eps) / self.surface_input)
        return d if self.bounded is None else clip(d, self.bounded.limit)

    def describe(self) -> str:
        return (f'{self.name}: F = {format_gain(self.gain)}, S = {format_gain(self.surface)}, '
                f'S^T B = {self.surface_input:.4g}, k = {self.switching_gain:g}, '
                f'eps = {self.eps:g} (|S^T B| = 1: amplitude {self.switching_amplitude:.4g} rad, '
                f'layer {self.layer_width_fin:.4g} rad)'
                + ('' if self.bounded is None else
                   f'; {self.bounded.describe()} (loops of the boundary-layer gain), sigma and '
                   'the switching term on the governed error, clipped to the fin'))
