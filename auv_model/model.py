"""The nonlinear diving-plane model of thesis eq. 3.1/3.2 with the coefficients of A.2.

State x = [z, theta, w, q]: depth (m, positive down), pitch (rad, nose up), heave velocity
(m/s), pitch rate (rad/s). Input d: stern-plane angle (rad). Output y = z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from auv_model.actuator import IDEAL_ACTUATOR, ActuatorSpec
from auv_model.profiles import VehicleProfile

STATE_NAMES = ('depth', 'pitch', 'heave_velocity', 'pitch_rate')
# A float, or an array of one value per run of a batch (auv_tools.batch_loop).
Batchable = float | np.ndarray


@dataclass(frozen=True)
class Measurement:
    """What the sensors report at one sample: depth (m), pitch (rad), pitch rate (rad/s)."""

    depth: float
    pitch: float
    pitch_rate: float


@dataclass(frozen=True)
class DivingPlaneModel:
    """x' = f(x) + g(x) d of thesis eq. 3.2; coefficients as defined in A.2."""

    u: float
    A31: float
    A32: float
    B31: float
    A41: float
    A42: float
    B41: float
    # The stern-plane actuator the laws design for (issue 10); the thesis's ideal one unless
    # the profile states one.
    actuator: ActuatorSpec = IDEAL_ACTUATOR

    @classmethod
    def from_profile(cls, p: VehicleProfile) -> 'DivingPlaneModel':
        """Coefficients of thesis A.2 from the A.1 values of a profile."""
        heave_mass = p.m - p.Zwdot
        pitch_inertia = p.Iy - p.Mqdot
        return cls(
            u=p.u,
            A31=p.Zw / heave_mass,
            A32=(p.m * p.u - p.Xudot * p.u + p.Zq) / heave_mass,
            B31=p.Zuud / heave_mass,
            A41=p.Mw / pitch_inertia,
            A42=p.Mq / pitch_inertia,
            B41=p.Muud / pitch_inertia,
            actuator=p.actuator,
        )

    def derivatives(self, z: Batchable, theta: Batchable, w: Batchable, q: Batchable,
                    d: Batchable) -> tuple[Batchable, Batchable, Batchable, Batchable]:
        """Right-hand side of thesis eq. 3.2 on plain floats (the simulator's hot path) or,
        elementwise, on arrays of a batch of runs (auv_tools.batch_loop; the coefficients may
        then be arrays too, one per run). One formula for both: numpy's float64 cos and sin
        give math's values bit for bit on this suite's machines (tests/test_batch_loop.py)."""
        del z  # the dynamics do not depend on depth
        if isinstance(theta, np.ndarray):
            cos, sin = np.cos(theta), np.sin(theta)
        else:
            cos, sin = math.cos(theta), math.sin(theta)
        return (w * cos - self.u * sin,
                q,
                self.A31 * w + self.A32 * q + self.B31 * d,
                self.A41 * w + self.A42 * q + self.B41 * d)

    def f(self, x: np.ndarray, d: float) -> np.ndarray:
        """x' of thesis eq. 3.2 as an array."""
        return np.array(self.derivatives(*(float(v) for v in x), float(d)))

    @property
    def C(self) -> np.ndarray:
        """Output matrix of y = depth (thesis 3.9)."""
        return np.array([[1.0, 0.0, 0.0, 0.0]])

    def linearize(self, x0: np.ndarray | None = None,
                  d0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians A = df/dx, B = df/dd at (x0, d0); at the origin this is thesis 3.6/3.7."""
        theta, w = (0.0, 0.0) if x0 is None else (float(x0[1]), float(x0[2]))
        del d0  # the model is affine in d
        a = np.array([
            [0.0, -w * math.sin(theta) - self.u * math.cos(theta), math.cos(theta), 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, self.A31, self.A32],
            [0.0, 0.0, self.A41, self.A42],
        ])
        b = np.array([[0.0], [0.0], [self.B31], [self.B41]])
        return a, b

    @cached_property
    def _heave_and_fin_at_rest(self) -> tuple[float, float]:
        """(w_eq, d_eq), the same at every depth: rows 3-4 of eq. 3.2 at rest,
        [A31 B31; A41 B41] [w; d] = 0; computed once per model."""
        m = np.array([[self.A31, self.B31], [self.A41, self.B41]])
        if abs(np.linalg.det(m)) < 1e-12:
            raise ValueError('the heave/pitch equations are degenerate (A31 B41 = A41 B31): '
                             'no isolated equilibrium')
        w_eq, d_eq = np.linalg.solve(m, np.zeros(2))
        return float(w_eq), float(d_eq)

    def equilibrium(self, depth: float | np.ndarray) -> tuple[np.ndarray, float]:
        """Equilibrium (x_eq, d_eq) with depth x1 = `depth`; for an array of N depths (a batch
        of runs, auv_tools.batch_loop) x_eq is (N, 4), one row per depth.

        From x' = 0: q = 0 (eq. 3.2, row 2); rows 3-4 give [A31 B31; A41 B41] [w; d] = 0, so
        w = d = 0 unless that matrix is singular; row 1 then gives sin(theta) = 0, theta = 0.
        """
        w_eq, d_eq = self._heave_and_fin_at_rest
        if isinstance(depth, np.ndarray):
            x_eq = np.zeros((depth.size, 4))
            x_eq[:, 0], x_eq[:, 2] = depth.ravel(), w_eq
            return x_eq, d_eq
        return np.array([float(depth), 0.0, w_eq, 0.0]), d_eq
