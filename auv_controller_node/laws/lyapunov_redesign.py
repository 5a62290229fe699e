"""lyapunov_redesign: the Lyapunov redesign of thesis 4.52-4.76 on the external part xi'' = v.

    d = (v - Lf^2 h(x)) / (Lg Lf h(x)),   v = psi(xi) + v_r(xi)

psi is a nominal stabilising law and V = xi^T P xi its Lyapunov function; w = 2 xi^T P B
(4.74, the scalar dV/dxi B), eta = eta0 + rho1 |xi| / (1 - kappa0) (4.73) and the continuous
redesign term (4.68):

    v_r = -eta sgn(w)         if eta |w| >= eps
    v_r = -eta^2 w / eps      otherwise

Thesis defaults: P from the double-integrator Riccati equation with Q = I, R = 1 (eig(P) =
0.73, 2.73, 2 P B = [2, 3.46]), kappa0 = 0.5, rho1 = 2, eps = 0.5, eta0 = 1. Near the origin
v_r = -(eta0^2/eps) w = -4 xi1 - 6.93 xi2, the thesis's (4.76).

Choices and errata:
- Nominal psi: the thesis does not name it. Its Lyapunov function is V = xi^T P xi with P the
  Riccati solution for Q = I and alpha3(r) = r^2 (4.75); (4.56) holds with that alpha3 exactly
  for psi = -R^-1 B^T P xi, the LQR law of the same Riccati equation (V' <= -xi^T Q xi). That is
  the default nominal 'lqr' (psi = -xi1 - 1.73 xi2 for the defaults). With nominal
  'feedback_linearization' psi = -f1 xi1 - f2 xi2 (4.29), for which the Riccati P is not a
  Lyapunov function (for f = 8, 6 the derivative is indefinite); P is then the solution of the
  Lyapunov equation (A - B F)^T P + P (A - B F) = -Q instead.
- (4.75) requires eps < 2 (1 - kappa0) / rho1^2 = 0.25 for the defaults, but the thesis takes
  eps = 0.5 ("0.5 < 1.07", the other bound). eps = 0.5 is kept as the default (the bound is
  sufficient for exponential stability, not necessary); `epsilon_bound` holds the computed bound.
- The dimensional erratum of 4.29 applies: v is divided by Lg Lf h (see normal_form_laws).
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
import scipy.linalg

from auv_controller_node.laws.base import LawConfigError
from auv_controller_node.laws.normal_form_laws import (DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B,
                                                       NormalFormLaw, double_integrator_lqr,
                                                       format_gain, hurwitz_gain, lqr_params,
                                                       outer_gain_params)
from auv_model.design import all_finite
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamSpec, ParamValue

NOMINALS = ('lqr', 'feedback_linearization')


class LyapunovRedesignLaw(NormalFormLaw):
    name = 'lyapunov_redesign'
    summary = 'nominal psi + continuous Lyapunov redesign term (thesis 4.68, 4.73, 4.74)'
    parameters = (
        ParamSpec('nominal', 'string', 'lqr',
                  f'nominal stabilising law psi: one of {list(NOMINALS)}; lqr: psi = -R^-1 '
                  'B^T P xi with P of the Riccati equation (q_diagonal, r); '
                  'feedback_linearization: psi = -f1 xi1 - f2 xi2, P from its Lyapunov '
                  'equation with Q = diag(q_diagonal)'),
        *lqr_params((1.0, 1.0), 1.0),
        *outer_gain_params(note=' for nominal feedback_linearization'),
        ParamSpec('kappa0', 'double', 0.5, 'uncertainty bound |delta| <= rho + kappa0 |v| '
                  '(thesis 4.57): 0 <= kappa0 < 1', minimum=0.0, maximum=0.999999),
        ParamSpec('rho1', 'double', 2.0, 'uncertainty growth rho <= rho1 |xi| (thesis 4.72, '
                  'm/s^2 per unit |xi|), >= 0', minimum=0.0, maximum=1e6),
        ParamSpec('eta0', 'double', 1.0, 'constant part of eta = eta0 + rho1 |xi| / '
                  '(1 - kappa0) (thesis 4.71/4.73, m/s^2), > 0', minimum=1e-6, maximum=1e6),
        ParamSpec('eps', 'double', 0.5, 'width of the continuous region eta |w| < eps of '
                  '(4.68), > 0', minimum=1e-6, maximum=1e6),
    )

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        nominal = params.get('nominal')
        if nominal not in NOMINALS:
            raise LawConfigError(f'{self.name}.nominal = {nominal!r}: valid are '
                                 f'{list(NOMINALS)}')
        self.nominal = nominal
        design = double_integrator_lqr(self.name, params)
        q = np.diag([float(v) for v in params['q_diagonal']])
        linearising_gain = hurwitz_gain(self.name, params)    # checked even when unused
        if nominal == 'lqr':
            self.nominal_gain = design.gain[0]
            self.riccati = design.riccati
        else:
            self.nominal_gain = linearising_gain
            closed = DOUBLE_INTEGRATOR_A - DOUBLE_INTEGRATOR_B @ self.nominal_gain[None, :]
            self.riccati = scipy.linalg.solve_continuous_lyapunov(closed.T, -q)
        self.riccati = 0.5 * (self.riccati + self.riccati.T)
        if not all_finite(self.riccati) or np.any(np.linalg.eigvalsh(self.riccati) <= 0.0):
            raise LawConfigError(f'{self.name}.q_diagonal = {q.diagonal().tolist()} (nominal '
                                 f'{nominal}): P = {self.riccati.tolist()} is not a finite '
                                 'positive definite matrix, so V = xi^T P xi is no Lyapunov '
                                 'function; choose weights nearer 1')
        self.w_gain = 2.0 * (self.riccati @ DOUBLE_INTEGRATOR_B)[:, 0]      # (4.74)
        self.kappa0 = float(params['kappa0'])
        self.rho1 = float(params['rho1'])
        self.eta0 = float(params['eta0'])
        self.eps = float(params['eps'])
        # (4.75), first term (the one that binds for the thesis values); inf without rho1.
        self.epsilon_bound = (2.0 * (1.0 - self.kappa0) / self.rho1 ** 2 if self.rho1 > 0.0
                              else math.inf)

    def redesign_term(self, xi: np.ndarray) -> float:
        """v_r of (4.68) with eta of (4.73) and w of (4.74)."""
        w = float(self.w_gain @ xi)
        eta = self.eta0 + self.rho1 * math.hypot(float(xi[0]), float(xi[1])) / (1.0 - self.kappa0)
        if eta * abs(w) >= self.eps:
            return -eta * math.copysign(1.0, w)
        return -eta * eta * w / self.eps

    def outer(self, xi: np.ndarray) -> float:
        return -float(self.nominal_gain @ xi) + self.redesign_term(xi)

    def describe(self) -> str:
        return (f'{self.name}: psi = -{format_gain(self.nominal_gain)} xi ({self.nominal}), '
                f'w = {format_gain(self.w_gain)} xi, eig(P) '
                f'{format_gain(np.linalg.eigvalsh(self.riccati))}, eps = {self.eps:g} '
                f'(4.75 bound {self.epsilon_bound:.4g})')
