"""Gain design from the linearised model: Ackermann pole placement (thesis 3.15-3.18), LQR
from the algebraic Riccati equation (3.31-3.34) and the Luenberger gain (3.21-3.22).

Every design checks what it claims before it returns: the gain (and the Riccati solution) is
finite and the computed closed loop is Hurwitz; DesignError says which values failed and what
to choose instead. Overflow inside a design is a refusal, never a numpy warning."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence, TypeVar

import numpy as np
import scipy.linalg

from auv_model.analysis import controllability_matrix, observability_matrix
from auv_model.params import ParamSpec, describe_values

Design = TypeVar('Design')


# The fastest pole (1/s) a pole-placement parameter accepts: 1 ms, beyond the Nyquist rate of
# every node rate here. Poles this far out already give gains of 1e11..1e13 and the placement
# is ill-conditioned (measured: [-1000] * 4 comes out unstable on both shipped profiles); the
# design then refuses them by its Hurwitz check.
FASTEST_POLE = -1000.0
# The largest LQR weight (and 1 / the smallest R): Q/R up to 1e18 gives a finite, stabilising
# solution on both shipped profiles (measured up to Q = 1e12 I, R = 1e-9); Q = 1e15 I with
# R = 1e-9 has no finite Riccati solution.
WEIGHT_MAXIMUM = 1e9


class DesignError(ValueError):
    """Design parameters that cannot give a valid gain; the message says what is valid."""


def refusing_design_failures(error: type[ValueError], owner: str,
                             values: Mapping[str, object], build: Callable[[], Design]) -> Design:
    """build() (a law's or an observer's design from its checked `values`) with numpy's
    overflow, invalid-operation and division-by-zero raised instead of warned about, and every
    exception it raises other than `error` itself (LinAlgError, ValueError, ArithmeticError,
    ...: a design is pure computation, so any failure means these values cannot be used)
    re-raised as `error` naming `owner`, the values and the reason (with any warning the
    design raised), in one line. Warnings (scipy's ill-conditioning ones) are not printed: an
    accepted design has passed its own checks, and a refusal says why."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        try:
            with np.errstate(over='raise', invalid='raise', divide='raise'):
                return build()
        except error:
            raise
        except Exception as exc:
            notes = ''.join(f' ({w.category.__name__}: {w.message})' for w in caught)
            raise error(' '.join(f'{owner}: no usable design for {describe_values(values)}: '
                                 f'{type(exc).__name__}: {exc}{notes}'.split())) from exc


def _checked(spec: ParamSpec, value: object) -> object:
    """`value` by the parameters' one kind, range and length check (ParamSpec.validate)."""
    try:
        return spec.validate(value)
    except ValueError as exc:
        raise DesignError(str(exc)) from exc


def _numbers(name: str, values: Sequence[float], n: int) -> np.ndarray:
    """n finite real numbers."""
    return np.array(_checked(ParamSpec(name, 'double_array', [0.0] * n, name, length=n), values))


def check_poles(poles: Sequence[float], n: int) -> np.ndarray:
    """Poles as an array of length n, all finite, real and strictly in the left half plane."""
    values = _numbers('poles', poles, n)
    if np.any(values >= 0.0):
        raise DesignError(f'poles {values.tolist()} must all be strictly in the left half '
                          'plane (every pole < 0)')
    return values


def ackermann_polynomial(a: np.ndarray, b: np.ndarray, coefficients: Sequence[float]
                         ) -> np.ndarray:
    """F (1 x n) = [0 ... 0 1] Ctrb^-1 Phi_d(A) (thesis 3.15-3.18), so that char(A - B F) =
    s^n + c1 s^(n-1) + ... + cn for coefficients [1, c1, ..., cn]; the caller has checked
    that (A, B) is controllable. Its dual (A^T, C^T) gives an observer gain L = F^T."""
    n = a.shape[0]
    last_row = np.zeros((1, n))
    last_row[0, -1] = 1.0
    return last_row @ np.linalg.solve(controllability_matrix(a, b),
                                      characteristic_matrix(a, coefficients))


def characteristic_matrix(a: np.ndarray, coefficients: Sequence[float]) -> np.ndarray:
    """Phi_d(A) = A^n + c1 A^(n-1) + ... + cn I by Horner's rule (thesis 3.18), for
    coefficients [1, c1, ..., cn]."""
    n = a.shape[0]
    phi = np.zeros_like(a)
    for c in coefficients:
        phi = phi @ a + c * np.eye(n)
    return phi


def observer_ackermann(a: np.ndarray, c: np.ndarray, coefficients: Sequence[float]
                       ) -> np.ndarray:
    """L (n,) = Phi_d(A) O^-1 e_n with O = [C; C A; ...; C A^(n-1)], so that char(A - L C) =
    s^n + c1 s^(n-1) + ... + cn: Ackermann's formula in observer form, the dual of
    `ackermann_polynomial` (the same gain up to rounding); the caller has checked that (A, C)
    is observable. The sampled high-gain observers use it (their gains, and so the published
    docs/results.md, were computed in this form)."""
    last = np.zeros(a.shape[0])
    last[-1] = 1.0
    return characteristic_matrix(a, coefficients) @ np.linalg.solve(
        observability_matrix(a, c), last)


def ackermann(a: np.ndarray, b: np.ndarray, poles: Sequence[float]) -> np.ndarray:
    """F = [0 ... 0 1] Ctrb^-1 Phi_d(A) (thesis 3.15), so that eig(A - B F) = poles; DesignError
    unless F is finite and the computed A - B F is Hurwitz (the design's claim: far from the
    open-loop eigenvalues Ackermann's formula is ill-conditioned and rounding can move the
    placed poles anywhere, into the right half plane included)."""
    values = check_poles(poles, a.shape[0])
    gain = placed_gain(a, b, values)
    unstable = hurwitz_violation(a - b @ gain)
    if unstable:
        raise DesignError(f'poles {values.tolist()} come out as eigenvalues {unstable} of the '
                          'closed loop, not all < 0: the placement is numerically '
                          'ill-conditioned for these poles; choose poles of moderate '
                          'magnitude (neither this fast nor this close to 0)')
    return gain


def placed_gain(a: np.ndarray, b: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Ackermann's F for the (checked) poles `values`, refused unless finite. Overflow is
    expected for poles far out (the coefficients of the desired polynomial grow like the
    product of the poles) and is reported as a refusal, not as a numpy warning."""
    n = a.shape[0]
    if np.linalg.matrix_rank(controllability_matrix(a, b)) < n:
        raise DesignError('the pair (A, B) is not controllable: no pole placement exists')
    with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
        # s^n + c1 s^(n-1) + ... + cn (thesis 3.17)
        gain = ackermann_polynomial(a, b, np.real(np.poly(values)))
    if not all_finite(gain):
        raise DesignError(f'poles {values.tolist()} give a gain that is not finite (it grows '
                          'with the product of the poles); choose poles nearer the origin')
    return gain


def all_finite(*arrays: np.ndarray | float) -> bool:
    """True when every element of every array is a finite number."""
    return all(bool(np.all(np.isfinite(np.asarray(v)))) for v in arrays)


def format_eigenvalues(values: Sequence[complex]) -> str:
    """Eigenvalues sorted by real part, '-1.5, -2+0.5j, ...' (4 significant digits)."""
    shown = []
    for v in sorted(np.asarray(values, dtype=complex), key=lambda v: (v.real, v.imag)):
        shown.append(f'{v.real:.4g}' if v.imag == 0.0 else f'{v.real:.4g}{v.imag:+.4g}j')
    return '[' + ', '.join(shown) + ']'


def hurwitz_violation(matrix: np.ndarray) -> str | None:
    """None when `matrix` is finite and every eigenvalue has real part < 0 (Hurwitz), else
    its eigenvalues in words (or 'not finite')."""
    if not all_finite(matrix):
        return 'not finite'
    eigenvalues = np.linalg.eigvals(matrix)
    return None if np.all(np.real(eigenvalues) < 0.0) else format_eigenvalues(eigenvalues)


@dataclass(frozen=True)
class LqrDesign:
    gain: np.ndarray        # F, with d = -F x (thesis 3.30/3.34)
    riccati: np.ndarray     # P of thesis 3.32


def check_weights(q_diagonal: Sequence[float], r: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Q = diag(q) positive semi-definite (every entry >= 0) and R > 0."""
    q = _numbers('q_diagonal', q_diagonal, n)
    if np.any(q < 0.0):
        raise DesignError(f'Q diagonal {q.tolist()} must be >= 0 (Q positive semi-definite)')
    r = _checked(ParamSpec('r', 'double', 1.0, 'input weight R'), r)
    if r <= 0.0:
        raise DesignError(f'R = {r} must be a finite number > 0')
    return np.diag(q), np.array([[float(r)]])


def lqr(a: np.ndarray, b: np.ndarray, q_diagonal: Sequence[float], r: float) -> LqrDesign:
    """Solve A^T P + P A - P B R^-1 B^T P + Q = 0 (thesis 3.32), F = R^-1 B^T P (3.31)."""
    q, r_matrix = check_weights(q_diagonal, r, a.shape[0])
    try:
        p = scipy.linalg.solve_continuous_are(a, b, q, r_matrix)
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        raise DesignError(f'no stabilising Riccati solution for Q = diag({q_diagonal}), '
                          f'R = {r}: {exc}; (Q^1/2, A) must be detectable') from exc
    gain = np.linalg.solve(r_matrix, b.T @ p)
    if not all_finite(p, gain):
        raise DesignError(f'Q = diag({list(q_diagonal)}), R = {r} give a Riccati solution or '
                          'a gain that is not finite; choose weights nearer 1')
    if hurwitz_violation(a - b @ gain):
        raise DesignError(f'Q = diag({list(q_diagonal)}) leaves unstable modes unweighted '
                          '((Q^1/2, A) not detectable): weight depth and pitch')
    return LqrDesign(gain=gain, riccati=p)


def luenberger_gain(a: np.ndarray, c: np.ndarray, poles: Sequence[float]) -> np.ndarray:
    """L (n x 1) with eig(A - L C) = poles (thesis 3.22), by duality with Ackermann."""
    return ackermann(a.T, c.T, poles).T


def output_injection_gain(a: np.ndarray, c: np.ndarray, poles: Sequence[float],
                          sweeps: int = 10) -> np.ndarray:
    """L (n x p) with eig(A - L C) = poles for the p outputs y = C x (thesis 3.22). One output:
    luenberger_gain (Ackermann's dual, the thesis's). Several: L is not unique; this is the
    eigenstructure assignment of Kautsky, Nichols and Van Dooren (1985, method 0) on the dual:
    each left eigenvector t_i of A - L C satisfies t_i (A - p_i I) = g_i C, so it lies in the
    left null space of [A - p_i I; C]; the t_i are chosen in turn as near orthogonal to the
    others as their spaces allow (`sweeps` rounds), which keeps T = [t_i] well conditioned and
    L = T^-1 G small, and L follows. DesignError unless (A, C) is observable, no pole repeats
    more often than there are outputs, L is finite and the computed A - L C is Hurwitz."""
    if c.shape[0] == 1:
        return luenberger_gain(a, c, poles)
    n, outputs = a.shape[0], c.shape[0]
    values = check_poles(poles, n)
    if np.linalg.matrix_rank(observability_matrix(a, c)) < n:
        raise DesignError('the pair (A, C) is not observable: no observer gain exists')
    if max(np.sum(values == value) for value in values) > outputs:
        raise DesignError(f'poles {values.tolist()}: a pole may repeat at most {outputs} '
                          f'times with {outputs} outputs')
    # Orthonormal bases of the allowed left eigenvectors, one per pole.
    spaces = [scipy.linalg.orth(scipy.linalg.null_space(
        np.vstack([a - value * np.eye(n), c]).T)[:n]) for value in values]
    seen: dict[float, int] = {}
    vectors = []
    for value, space in zip(values, spaces):
        k = seen.get(float(value), 0)
        seen[float(value)] = k + 1
        vectors.append(space[:, min(k, space.shape[1] - 1)])
    t = np.array(vectors)
    for _ in range(sweeps):
        for i, space in enumerate(spaces):
            others = np.delete(t, i, axis=0)
            normal = scipy.linalg.null_space(others)[:, 0]   # orthogonal to the others
            candidate = space @ (space.T @ normal)
            size = np.linalg.norm(candidate)
            if size > 1e-12:
                t[i] = candidate / size
    c_inverse = np.linalg.pinv(c)
    g = np.array([t[i] @ (a - value * np.eye(n)) @ c_inverse for i, value in enumerate(values)])
    with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
        try:
            gain = np.linalg.solve(t, g)
        except np.linalg.LinAlgError as exc:
            raise DesignError(f'poles {values.tolist()}: no independent eigenvectors ({exc})'
                              ) from exc
    if not all_finite(gain):
        raise DesignError(f'poles {values.tolist()} give a gain that is not finite; choose '
                          'poles nearer the origin')
    unstable = hurwitz_violation(a - gain @ c)
    if unstable:
        raise DesignError(f'poles {values.tolist()} come out as eigenvalues {unstable} of the '
                          'observer error, not all < 0; choose poles of moderate magnitude')
    return gain


def is_hurwitz(matrix: np.ndarray) -> bool:
    return hurwitz_violation(matrix) is None


def zoh_discretize(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: x[k+1] = Phi x[k] + Gamma u[k]."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    expm = scipy.linalg.expm(block * dt)
    return expm[:n, :n], expm[:n, n:]


def spectral_radius(matrix: np.ndarray) -> float:
    """max |eigenvalue|; inf for a matrix that is not finite."""
    if not all_finite(matrix):
        return float('inf')
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


@dataclass(frozen=True)
class SlidingSurfaceDesign:
    gain: np.ndarray        # F (1 x n): eig(A - B F) = {0} and the given poles (thesis 4.43)
    surface: np.ndarray     # S (n,): S^T (A - B F) = 0, scaled so that S[0] = 1 (or |S| = 1)


def sliding_surface(a: np.ndarray, b: np.ndarray, poles: Sequence[float]) -> SlidingSurfaceDesign:
    """Full-state sliding surface of thesis 4.43-4.44 (Healey-Lienard): F places one pole at 0
    and n - 1 poles at `poles`; S is the eigenvector of (A - B F)^T for the null eigenvalue,
    so that sigma = S^T x obeys sigma' = S^T B (d + F x) on the linear model. DesignError
    unless F and S are finite and the computed A - B F has one null eigenvalue and n - 1
    stable ones (the sliding motion)."""
    n = a.shape[0]
    others = check_poles(poles, n - 1)
    # Ackermann on a shifted spectrum: eig(A - B F) = P  <=>  eig((A - I) - B F) = P - 1 (the
    # null pole is no valid argument of `ackermann`); the stability of the result is checked
    # on A - B F itself below.
    gain = placed_gain(a - np.eye(n), b, np.concatenate(([0.0], others)) - 1.0)
    closed = a - b @ gain
    eigenvalues = np.linalg.eigvals(closed)
    sliding_motion = np.delete(eigenvalues, np.argmin(np.abs(eigenvalues)))
    if np.any(np.real(sliding_motion) >= 0.0):
        raise DesignError(f'poles {others.tolist()} come out as eigenvalues '
                          f'{format_eigenvalues(eigenvalues)} of A - B F: the sliding motion '
                          'is not stable (the placement is numerically ill-conditioned for '
                          'these poles); choose poles of moderate magnitude')
    _, singular, vh = np.linalg.svd(closed.T)
    if singular[-1] > 1e-8 * max(1.0, singular[0]):
        raise DesignError('A - B F has no null eigenvalue: the pole placement failed')
    surface = vh[-1]
    scale = surface[0] if abs(surface[0]) > 1e-6 else np.linalg.norm(surface)
    surface = surface / scale
    s_b = float(surface @ b[:, 0])
    if not all_finite(surface, s_b) \
            or abs(s_b) < 1e-9 * np.linalg.norm(surface) * np.linalg.norm(b):
        raise DesignError(f'poles {others.tolist()} give S^T B = {s_b:.4g}: the input cannot '
                          'move the sliding variable; choose other poles')
    return SlidingSurfaceDesign(gain=gain, surface=surface)
