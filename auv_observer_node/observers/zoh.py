"""Zero-order-hold discretisation of a constant pair (M, N) for any interval from one
eigendecomposition of M (ROS-free), for the intervals off the node's period: a new interval
per late or early real-time sample, where scipy.linalg.expm of the augmented matrix costs
45-90 us and this 12-14 us (measured on the suite's 2-core VM, luenberger, remus_thesis).

With M = V diag(l) V^-1 (computed once),

    Phi(dt)   = exp(M dt)                     = V diag(exp(l dt)) V^-1
    Gamma(dt) = int_0^dt exp(M s) ds N        = V diag(expm1(l dt) / l) V^-1 N

which is what auv_model.design.zoh_discretize (expm of [[M, N], [0, 0]] dt) computes, to
rounding. The rounding grows with the condition number of V: the decomposition is used only
when cond(V) <= MAX_CONDITION and no eigenvalue is zero; otherwise every call falls back to
zoh_discretize. tests/test_core_discretization.py measures the difference from expm.
"""

from __future__ import annotations

import numpy as np

from auv_model.design import all_finite, zoh_discretize

# cond(V) up to which the decomposition is used. Measured against expm for luenberger error
# matrices (300 random pole sets per profile, 50 intervals of 0.1-5 periods each): the largest
# relative difference was 1.3e-16 * cond(V), i.e. 5e-14 at cond(V) <= 1e3 (the default poles:
# cond 193, 1.7e-14) and 9e-13 at cond(V) <= 1e4; above 1e5 it reached 1e-6.
MAX_CONDITION = 1e4


class ZohDiscretization:
    """Phi(dt), Gamma(dt) of x' = M x + N u with u held over dt, for any dt > 0."""

    def __init__(self, matrix: np.ndarray, input_matrix: np.ndarray,
                 max_condition: float = MAX_CONDITION) -> None:
        self.matrix = np.asarray(matrix, dtype=float)
        self.input_matrix = np.asarray(input_matrix, dtype=float)
        self.condition = np.inf
        self.diagonal = False
        if not all_finite(self.matrix, self.input_matrix):
            return
        try:
            values, vectors = np.linalg.eig(self.matrix)
            condition = float(np.linalg.cond(vectors))
            inverse = np.linalg.inv(vectors)
        except np.linalg.LinAlgError:
            return
        self.condition = condition
        if not (condition <= max_condition and np.all(values != 0.0)
                and all_finite(values, vectors, inverse)):
            return
        self.diagonal = True
        self._values = values
        self._vectors = vectors
        self._inverse = inverse
        self._inverse_input = inverse @ self.input_matrix
        self._complex = np.iscomplexobj(values)

    def __call__(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gamma) for the interval dt (s)."""
        if not self.diagonal:
            return zoh_discretize(self.matrix, self.input_matrix, dt)
        exponents = self._values * dt
        phi = (self._vectors * np.exp(exponents)) @ self._inverse
        gamma = (self._vectors * (np.expm1(exponents) / self._values)) @ self._inverse_input
        if self._complex:
            return phi.real, gamma.real
        return phi, gamma
