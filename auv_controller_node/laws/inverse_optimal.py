"""inverse_optimal: Sontag's formula on a CLF of the external part, thesis 4.80-4.89.

    d = (v - Lf^2 h(x)) / (Lg Lf h(x)),   v = -(a + sqrt(a^2 + q b^2)) / b   (b != 0)

with V = (xi1^2 + xi2^2)/2, a = Lf V = xi1 xi2, b = Lg V = xi2 on xi'' = v (4.88), and the
state cost q(xi) = q11 xi1^2 + q22 xi2^2 of J = int (q + v^2) dt (4.81).

Errata and choices:
- (4.89) states q = xi1^2 - xi2^2 gives v = -xi1 - xi2. The formula gives
  v = -xi1 - sgn(xi2) sqrt(xi1^2 + q), which is -xi1 - xi2 for q = xi2^2 - xi1^2: the default
  q_coefficients are [-1, 1] (q11 = -1, q22 = 1). That q is indefinite, so the law is inverse
  optimal only in a formal sense; V' = -xi2^2 is negative semi-definite and convergence rests
  on LaSalle (the thesis's 4.90 calls it negative definite).
- (4.83) sets v = 0 where b = 0, but this V is not a strict CLF (a = 0 wherever b = 0, xi1
  arbitrary), so that rule would make every [xi1, 0] an equilibrium, including the start
  [1, 0] of the thesis's simulations. At b = 0 the removable factor a/b = xi1 is kept:
  v = -xi1 (see normal_form_laws.sontag_double_integrator).
- (4.86) prints a minus sign under the root; (4.82)/(4.83) have the plus sign used here.
- The dimensional erratum of 4.29 applies: v is divided by Lg Lf h (see normal_form_laws).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from auv_controller_node.laws.normal_form_laws import (NormalFormLaw, sontag_cost,
                                                       sontag_double_integrator, sontag_params)
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue


class InverseOptimalLaw(NormalFormLaw):
    name = 'inverse_optimal'
    summary = "Sontag's formula on V = |xi|^2/2, q = q11 xi1^2 + q22 xi2^2 (thesis 4.83/4.89)"
    parameters = sontag_params()

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        self.q11, self.q22 = sontag_cost(self.name, params)

    def outer(self, xi: np.ndarray) -> float:
        return sontag_double_integrator(xi, self.q11, self.q22)

    def describe(self) -> str:
        return (f"{self.name}: Sontag's formula, V = |xi|^2/2, q = {self.q11:g} xi1^2 + "
                f'{self.q22:g} xi2^2')
