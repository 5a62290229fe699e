"""robust_optimal_tracking: inverse-optimal law plus sliding term for a time-varying depth
reference r(t), thesis 4.91.

    d = (v - Lf^2 h(x)) / (Lg Lf h(x)),
    v = r'' + nu_io(e) - k sat((c1 e1 + c2 e2) / eps),   e = [z - r, Lf h - r']

nu_io is Sontag's formula of inverse_optimal on the tracking error (-e1 - e2 for the default
q = e2^2 - e1^2), c1 = 0.5, c2 = 1.5, k = 1 as in 4.48.

Choices: (4.91) prints v = -(xi1 - xi_d) - xi2 - sat(...), with xi2 (not xi2 - r') and without
r''; that leaves a tracking error proportional to r' and r''. The error coordinates of the
tracking problem are used instead, with the feedforward r'' (reference.rate and
reference.acceleration). The thesis gives no eps for 4.91; the default 0.5 is that of 4.48.
The dimensional erratum of 4.29 applies: v is divided by Lg Lf h (see normal_form_laws).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from auv_controller_node.laws.normal_form_laws import (NormalFormLaw, SlidingTerm, format_gain,
                                                       sliding_params, sontag_cost,
                                                       sontag_double_integrator, sontag_params)
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue


class RobustOptimalTrackingLaw(NormalFormLaw):
    name = 'robust_optimal_tracking'
    summary = "v = r'' + Sontag(e) - k sat(sigma(e)/eps) for a time-varying depth (thesis 4.91)"
    parameters = sontag_params() + sliding_params(switching_gain_minimum=0.0)

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        self.q11, self.q22 = sontag_cost(self.name, params)
        self.sliding = SlidingTerm(self.name, params)

    def outer(self, xi: np.ndarray) -> float:
        return sontag_double_integrator(xi, self.q11, self.q22) + self.sliding(xi)

    def describe(self) -> str:
        s = self.sliding
        return (f"{self.name}: v = r'' + Sontag(e; q = {self.q11:g} e1^2 + {self.q22:g} e2^2)"
                f' - {s.gain:g} sat(sigma/{s.eps:g}), sigma = {format_gain(s.coefficients)} e')
