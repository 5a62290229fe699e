"""Fixed-step RK4 on the model's scalar right-hand side (the simulator's integrator)."""

from __future__ import annotations

import math
from typing import Callable

State = tuple[float, float, float, float]
Rhs = Callable[[float, float, float, float, float], State]


def rk4_step(rhs: Rhs, x: State, d: float, h: float) -> State:
    """One classical Runge-Kutta step of x' = rhs(x, d) with d held over the step."""
    x1, x2, x3, x4 = x
    k1 = rhs(x1, x2, x3, x4, d)
    h2 = 0.5 * h
    k2 = rhs(x1 + h2 * k1[0], x2 + h2 * k1[1], x3 + h2 * k1[2], x4 + h2 * k1[3], d)
    k3 = rhs(x1 + h2 * k2[0], x2 + h2 * k2[1], x3 + h2 * k2[2], x4 + h2 * k2[3], d)
    k4 = rhs(x1 + h * k3[0], x2 + h * k3[1], x3 + h * k3[2], x4 + h * k3[3], d)
    h6 = h / 6.0
    return (x1 + h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x2 + h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            x3 + h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            x4 + h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]))


def substeps(duration: float, max_step: float) -> tuple[int, float]:
    """(n, h): the fewest equal steps h <= max_step that make up `duration` (at least one)."""
    steps = max(1, math.ceil(duration / max_step - 1e-9))
    return steps, duration / steps


def rk4_integrate(rhs: Rhs, x: State, d: float, duration: float, max_step: float) -> State:
    """Integrate over `duration` with d held, in ceil(duration / max_step) equal RK4 steps."""
    steps, h = substeps(duration, max_step)
    for _ in range(steps):
        x = rk4_step(rhs, x, d, h)
    return x
