"""Registry of control laws: adding a law is one module plus one line here."""

from __future__ import annotations

from typing import Mapping

from auv_controller_node.laws.base import ControlLaw, LawConfigError
from auv_controller_node.laws.feedback_linearization import FeedbackLinearizationLaw
from auv_controller_node.laws.feedback_linearization_smc import FeedbackLinearizationSmcLaw
from auv_controller_node.laws.full_state_smc import FullStateSmcLaw
from auv_controller_node.laws.inverse_optimal import InverseOptimalLaw
from auv_controller_node.laws.lqr import LqrLaw
from auv_controller_node.laws.lyapunov_redesign import LyapunovRedesignLaw
from auv_controller_node.laws.neutral import NeutralLaw
from auv_controller_node.laws.optimal import OptimalLaw
from auv_controller_node.laws.optimal_smc import OptimalSmcLaw
from auv_controller_node.laws.pole_placement import PolePlacementLaw
from auv_controller_node.laws.robust_optimal_tracking import RobustOptimalTrackingLaw
from auv_controller_node.laws.smc import SmcLaw
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue

LAWS: dict[str, type[ControlLaw]] = {
    NeutralLaw.name: NeutralLaw,
    PolePlacementLaw.name: PolePlacementLaw,
    LqrLaw.name: LqrLaw,
    FeedbackLinearizationLaw.name: FeedbackLinearizationLaw,
    SmcLaw.name: SmcLaw,
    FeedbackLinearizationSmcLaw.name: FeedbackLinearizationSmcLaw,
    OptimalLaw.name: OptimalLaw,
    OptimalSmcLaw.name: OptimalSmcLaw,
    LyapunovRedesignLaw.name: LyapunovRedesignLaw,
    InverseOptimalLaw.name: InverseOptimalLaw,
    RobustOptimalTrackingLaw.name: RobustOptimalTrackingLaw,
    FullStateSmcLaw.name: FullStateSmcLaw,
}


def default_parameters(name: str) -> dict[str, ParamValue]:
    return {spec.name: spec.default for spec in LAWS[name].parameters}


def make_law(name: str, model: DivingPlaneModel,
             params: Mapping[str, ParamValue] | None = None) -> ControlLaw:
    """Build the law `name` with its parameters (defaults where not given)."""
    if name not in LAWS:
        raise LawConfigError(f'unknown controller {name!r}; valid: {sorted(LAWS)}')
    values = default_parameters(name)
    values.update(params or {})
    return LAWS[name](model, values)


__all__ = ['LAWS', 'ControlLaw', 'LawConfigError', 'default_parameters', 'make_law']
