"""feedback_linearization_smc: the stabilising law with the sliding term, thesis 4.49.

    d = (v - Lf^2 h(x)) / (Lg Lf h(x)),
    v = -f1 xi1 - f2 xi2 - k sat(sigma / eps),   sigma = c1 xi1 + c2 xi2

with f1 = 8, f2 = 6, c1 = 0.5, c2 = 1.5, eps = 0.5, k = 1 (see smc for the gain k and
feedback_linearization for the dimensional erratum of the printed law).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from auv_controller_node.laws.normal_form_laws import (NormalFormLaw, SlidingTerm, format_gain,
                                                       hurwitz_gain, outer_gain_params,
                                                       sliding_params)
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue


class FeedbackLinearizationSmcLaw(NormalFormLaw):
    name = 'feedback_linearization_smc'
    summary = 'v = -f1 xi1 - f2 xi2 - k sat(sigma/eps) (thesis 4.49)'
    parameters = outer_gain_params() + sliding_params(switching_gain_minimum=0.0)

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        self.gain = hurwitz_gain(self.name, params)
        self.sliding = SlidingTerm(self.name, params)

    def outer(self, xi: np.ndarray) -> float:
        return -float(self.gain @ xi) + self.sliding(xi)

    def describe(self) -> str:
        s = self.sliding
        return (f'{self.name}: v = -F xi - {s.gain:g} sat(sigma/{s.eps:g}), F = '
                f'{format_gain(self.gain)}, sigma = {format_gain(s.coefficients)} xi')
