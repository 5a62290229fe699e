"""optimal: the normal-form LQR law of thesis 4.50.

    d = (v - Lf^2 h(x)) / (Lg Lf h(x)),   v = -K xi,   K = R^-1 B^T P

with P the stabilising solution of the Riccati equation of the double integrator xi'' = v
(the external part 4.26) for Q = 0.1 I, R = 1 (thesis 4.3.4: K = [0.31, 0.85]). K is computed
with scipy's ARE at construction. The dimensional erratum of 4.29 applies (see
normal_form_laws): v is divided by Lg Lf h.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from auv_controller_node.laws.normal_form_laws import (NormalFormLaw, double_integrator_lqr,
                                                       format_gain, lqr_params)
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue


class OptimalLaw(NormalFormLaw):
    name = 'optimal'
    summary = 'normal-form LQR, v = -K xi, K from the double-integrator ARE (thesis 4.50)'
    parameters = lqr_params()

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        design = double_integrator_lqr(self.name, params)
        self.gain = design.gain[0]
        self.riccati = design.riccati

    def outer(self, xi: np.ndarray) -> float:
        return -float(self.gain @ xi)

    def describe(self) -> str:
        return f'{self.name}: v = -K xi, K = {format_gain(self.gain)}'
