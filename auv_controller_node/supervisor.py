"""ROS-free safety logic of the controller: the minimum-phase guard (a law that cancels the
zero dynamics is refused on a vehicle whose zero dynamics are unstable) and the runtime
envelope (pitch beyond a limit, or cos(pitch) too small for a law that divides by it)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from auv_controller_node.laws.base import ControlLaw
from auv_model.analysis import zero_dynamics_eigenvalues
from auv_model.model import DivingPlaneModel


def zero_dynamics(model: DivingPlaneModel) -> np.ndarray:
    a, b = model.linearize()
    return zero_dynamics_eigenvalues(a, b, model.C)


def guard_refusal(law: type[ControlLaw], model: DivingPlaneModel,
                  laws: Iterable[type[ControlLaw]], profile_name: str) -> str | None:
    """Why `law` may not be engaged on this vehicle, or None if it may."""
    if not law.cancels_zero_dynamics:
        return None
    eigenvalues = zero_dynamics(model)
    if np.all(np.real(eigenvalues) < 0.0):
        return None
    shown = ', '.join(f'{complex(v).real:+.4g}' if abs(complex(v).imag) < 1e-9
                      else f'{complex(v):.4g}' for v in eigenvalues)
    valid = sorted(c.name for c in laws if not c.cancels_zero_dynamics)
    return (f'{law.name} cancels the zero dynamics of the depth output, which are unstable on '
            f'vehicle {profile_name} (eigenvalues {shown}: non-minimum phase); valid laws '
            f'here: {valid}; set allow_unstable_zero_dynamics to engage it anyway for study')


@dataclass(frozen=True)
class Envelope:
    max_pitch: float = math.radians(60.0)     # rad
    min_cos_pitch: float = 0.1

    def violation(self, law: ControlLaw, x: np.ndarray) -> str | None:
        """Why the state is outside the envelope for `law`, or None."""
        pitch = float(x[1])
        if abs(pitch) > self.max_pitch:
            return (f'|pitch| {math.degrees(abs(pitch)):.1f} deg > '
                    f'{math.degrees(self.max_pitch):.1f} deg under {law.name}')
        if law.divides_by_cos_pitch and abs(math.cos(pitch)) < self.min_cos_pitch:
            return (f'|cos(pitch)| {abs(math.cos(pitch)):.3f} < {self.min_cos_pitch} and '
                    f'{law.name} divides by it')
        return None
