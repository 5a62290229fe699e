"""lqr: linear optimal state feedback from the algebraic Riccati equation (thesis 3.28-3.37)."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from auv_controller_node.laws.base import LawConfigError, LinearStateFeedback
from auv_model.design import WEIGHT_MAXIMUM, DesignError, lqr
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamSpec, ParamValue


class LqrLaw(LinearStateFeedback):
    name = 'lqr'
    summary = 'LQR, Q = diag(q_diagonal), R = r (scipy solve_continuous_are)'
    parameters = (
        ParamSpec('q_diagonal', 'double_array', [1.0, 1.0, 1.0, 1.0],
                  'diagonal of the state weight Q (thesis 3.28): 4 numbers in [0, 1e9]',
                  maximum=WEIGHT_MAXIMUM, length=4),
        ParamSpec('r', 'double', 1.0, 'input weight R > 0 (thesis 3.28)',
                  minimum=1.0 / WEIGHT_MAXIMUM, maximum=WEIGHT_MAXIMUM),
    )

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        a, b = model.linearize()
        try:
            design = lqr(a, b, params['q_diagonal'], params['r'])
        except DesignError as exc:
            raise LawConfigError(f'lqr: {exc}') from exc
        self.gain = design.gain[0]
        self.riccati = design.riccati

    def describe(self) -> str:
        eig = np.linalg.eigvalsh(self.riccati)
        return f'{super().describe()}, eig(P) {np.array2string(eig, precision=4)}'
