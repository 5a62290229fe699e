"""pole_placement: linear state feedback by Ackermann's formula (thesis 3.15-3.20)."""

from __future__ import annotations

from typing import Mapping

from auv_controller_node.laws.base import LawConfigError, LinearStateFeedback
from auv_model.design import FASTEST_POLE, DesignError, ackermann
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamSpec, ParamValue


class PolePlacementLaw(LinearStateFeedback):
    name = 'pole_placement'
    summary = 'Ackermann pole placement on the linearisation at the origin'
    parameters = (
        ParamSpec('poles', 'double_array', [-1.0, -2.0, -3.0, -4.0],
                  'closed-loop poles of A - B F (1/s): 4 real numbers in [-1000, 0) '
                  '(thesis 3.14); refused unless the computed A - B F is Hurwitz (fast poles '
                  'are ill-conditioned: |F| ~ 1e9 at -100 1/s)', minimum=FASTEST_POLE,
                  length=4),
    )

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        super().__init__(model, params)
        a, b = model.linearize()
        try:
            self.gain = ackermann(a, b, params['poles'])[0]
        except DesignError as exc:
            raise LawConfigError(f'pole_placement.poles: {exc}') from exc
