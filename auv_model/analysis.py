"""Structural analysis of the linearised model (thesis 3.4.1/3.4.2) and its zero dynamics."""

from __future__ import annotations

import numpy as np
import scipy.linalg


def controllability_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[B AB ... A^(n-1)B] of thesis 3.8."""
    n = a.shape[0]
    blocks = [b]
    for _ in range(n - 1):
        blocks.append(a @ blocks[-1])
    return np.hstack(blocks)


def observability_matrix(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """[C; CA; ...; CA^(n-1)] of thesis 3.9."""
    n = a.shape[0]
    rows = [c]
    for _ in range(n - 1):
        rows.append(rows[-1] @ a)
    return np.vstack(rows)


def controllability_rank(a: np.ndarray, b: np.ndarray) -> int:
    return int(np.linalg.matrix_rank(controllability_matrix(a, b)))


def observability_rank(a: np.ndarray, c: np.ndarray) -> int:
    return int(np.linalg.matrix_rank(observability_matrix(a, c)))


def zero_dynamics_eigenvalues(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Eigenvalues of the linearised zero dynamics = invariant zeros of (A, B, C, 0): the
    finite generalized eigenvalues of the Rosenbrock pencil [[A, B], [C, 0]] - s [[I, 0], [0, 0]].
    Sorted by real part, descending (the unstable ones first)."""
    n, m = b.shape
    p = c.shape[0]
    pencil_a = np.block([[a, b], [c, np.zeros((p, m))]])
    pencil_e = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((p, n + m))]])
    values = scipy.linalg.eigvals(pencil_a, pencil_e)
    finite = values[np.isfinite(values)]
    finite = np.real_if_close(finite, tol=1e6)
    return np.array(sorted(finite, key=lambda v: -np.real(v)))


def is_minimum_phase(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    """True when every zero-dynamics eigenvalue is strictly in the left half plane."""
    return bool(np.all(np.real(zero_dynamics_eigenvalues(a, b, c)) < 0.0))
