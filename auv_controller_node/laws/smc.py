"""smc: the normal-form sliding-mode law of thesis 4.48.

    d = (v - Lf^2 h(x)) / (Lg Lf h(x)),   v = -k sat(sigma / eps),   sigma = c1 xi1 + c2 xi2

with c1 = 0.5, c2 = 1.5 (the surface printed with 4.49), eps = 0.5 and k = 1.

Ambiguities resolved here:
- (4.47) writes the switching term as (S^T B)^-1 rho^2 sat(sigma/eps) and states
  (S^T B)^-1 = -1 with rho^2 = 1. For the external part (4.26), B = [0, 1]^T and
  S = [0.5, 1.5] give S^T B = 1.5, not -1; the sign + of (4.42)/(4.45) also contradicts the
  reaching condition (4.36)/(4.39), which needs -sgn(sigma). The law implemented is the printed
  (4.48), v = -sat(sigma/0.5), with the gain k = rho^2 |(S^T B)^-1| as a parameter (default 1).
- The equivalent control -(S^T B)^-1 S^T A xi = -(c1/c2) xi2 of (4.39)/(4.41) is absent from
  (4.48); it is left out as printed. v = -k sat(sigma/eps) still stabilises the double
  integrator: inside the layer s^2 + (k c2/eps) s + k c1/eps is Hurwitz (for the defaults
  s^2 + 3 s + 1), outside it sigma sigma' < 0 while |c1 xi2| < k c2.
- The dimensional erratum of 4.29 applies: v is divided by Lg Lf h (see normal_form_laws).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from auv_controller_node.laws.normal_form_laws import (NormalFormLaw, SlidingTerm, format_gain,
                                                       sliding_params)
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue


class SmcLaw(NormalFormLaw):
    name = 'smc'
    summary = 'normal-form SMC, v = -k sat((c1 xi1 + c2 xi2)/eps) (thesis 4.48)'
    parameters = sliding_params()

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        self.sliding = SlidingTerm(self.name, params)

    def outer(self, xi: np.ndarray) -> float:
        return self.sliding(xi)

    def describe(self) -> str:
        s = self.sliding
        return (f'{self.name}: v = -{s.gain:g} sat(sigma/{s.eps:g}), sigma = '
                f'{format_gain(s.coefficients)} xi')
