"""The depth reference a control law tracks: value and the derivatives the tracking laws of
thesis 4.7 need (regulation is the constant case)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Reference:
    depth: float = 0.0           # m, positive down
    rate: float = 0.0            # m/s
    acceleration: float = 0.0    # m/s^2
