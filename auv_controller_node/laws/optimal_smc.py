"""optimal_smc: the normal-form LQR law with the sliding term, thesis 4.51.

    d = (v - Lf^2 h(x)) / (Lg Lf h(x)),   v = -K xi - k sat(sigma / eps)

K from the double-integrator ARE with Q = 0.1 I, R = 1 (as optimal), sigma = c1 xi1 + c2 xi2
with c1 = 0.5, c2 = 1.5, eps = 0.5, k = 1 (as smc, which documents the gain k).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from auv_controller_node.laws.normal_form_laws import (NormalFormLaw, SlidingTerm,
                                                       double_integrator_lqr, format_gain,
                                                       lqr_params, sliding_params)
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue


class OptimalSmcLaw(NormalFormLaw):
    name = 'optimal_smc'
    summary = 'v = -K xi - k sat(sigma/eps), K from the double-integrator ARE (thesis 4.51)'
    parameters = lqr_params() + sliding_params(switching_gain_minimum=0.0)

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        design = double_integrator_lqr(self.name, params)
        self.gain = design.gain[0]
        self.sliding = SlidingTerm(self.name, params)

    def outer(self, xi: np.ndarray) -> float:
        return -float(self.gain @ xi) + self.sliding(xi)

    def describe(self) -> str:
        s = self.sliding
        return (f'{self.name}: v = -K xi - {s.gain:g} sat(sigma/{s.eps:g}), K = '
                f'{format_gain(self.gain)}, sigma = {format_gain(s.coefficients)} xi')
