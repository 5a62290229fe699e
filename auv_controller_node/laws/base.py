"""The interface every control law implements (ROS-free)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar, Mapping

import numpy as np

from auv_model.model import DivingPlaneModel
from auv_model.params import ParamSpec, ParamValue
from auv_model.reference import Reference


class LawConfigError(ValueError):
    """Gains or settings a law cannot use; the message says what is valid."""


class ControlLaw(ABC):
    """A stern-plane law d = law(x, reference). make_law checks every value against
    `parameters` (kind, range, length) before construction; construction designs the gains
    from the model and raises LawConfigError for values the design cannot use; `command` is
    then cheap."""

    name: ClassVar[str]
    summary: ClassVar[str]
    parameters: ClassVar[tuple[ParamSpec, ...]] = ()
    # A law that cancels the zero dynamics (every normal-form law of thesis ch. 4) is only
    # valid on a minimum-phase vehicle; the node refuses it elsewhere (the guard).
    cancels_zero_dynamics: ClassVar[bool] = False
    # A law that divides by cos(pitch) (Lg Lf h = B31 cos x2) needs the runtime envelope.
    divides_by_cos_pitch: ClassVar[bool] = False

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        self.model = model
        self.params = dict(params)

    @abstractmethod
    def command(self, x: np.ndarray, reference: Reference) -> float:
        """Stern-plane angle (rad) for the (estimated) state x and the depth reference."""

    def describe(self) -> str:
        """One line with the designed gains, for the log."""
        return self.name


class LinearStateFeedback(ControlLaw, ABC):
    """d = d_eq - F (x - x_eq(reference)) about the equilibrium at the commanded depth
    (thesis 3.11/3.12 with the regulation error)."""

    gain: np.ndarray

    def command(self, x: np.ndarray, reference: Reference) -> float:
        x_eq, d_eq = self.model.equilibrium(reference.depth)
        return float(d_eq - self.gain @ (x - x_eq))

    def describe(self) -> str:
        a, b = self.model.linearize()
        poles = np.linalg.eigvals(a - b @ self.gain[None, :])
        poles = sorted(np.real_if_close(poles), key=np.real)
        return (f'{self.name}: F = {np.array2string(self.gain, precision=4)}, '
                f'closed-loop poles {np.array2string(np.array(poles), precision=4)}')
