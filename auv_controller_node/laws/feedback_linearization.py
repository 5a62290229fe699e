"""feedback_linearization: the stabilising normal-form law of thesis 4.24/4.29.

    d = (v - Lf^2 h(x)) / (Lg Lf h(x)),   v = -f1 xi1 - f2 xi2,   f1 = 8, f2 = 6

Erratum: (4.29) prints -f1 xi1 - f2 xi2 outside the factor 1/(C15 cos eta1), which is
dimensionally inconsistent (m/s^2 added to rad); v is divided by Lg Lf h = C15 cos eta1 too,
so that xi'' = v exactly (see normal_form_laws). With f1 = 8, f2 = 6 the error poles are
s^2 + 6 s + 8 = (s + 2)(s + 4).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from auv_controller_node.laws.normal_form_laws import (NormalFormLaw, format_gain, hurwitz_gain,
                                                       outer_gain_params)
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue


class FeedbackLinearizationLaw(NormalFormLaw):
    name = 'feedback_linearization'
    summary = 'input-output linearisation, v = -f1 xi1 - f2 xi2 (thesis 4.29)'
    parameters = outer_gain_params()

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        self.gain = hurwitz_gain(self.name, params)

    def outer(self, xi: np.ndarray) -> float:
        return -float(self.gain @ xi)

    def describe(self) -> str:
        return f'{self.name}: v = -F xi, F = {format_gain(self.gain)}'
