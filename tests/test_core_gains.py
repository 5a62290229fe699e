"""Gain design and structural analysis against the numbers printed in thesis chapter 3.

Signs: the thesis writes d = -F x (3.12, 3.30). Where the thesis prints a gain with lost signs
(3.19), the signs are taken from the control law it prints next to it (3.20).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.signal

from auv_controller_node.laws import LAWS, LawConfigError, make_law
from auv_model.analysis import (controllability_matrix, controllability_rank, is_minimum_phase,
                                observability_matrix, observability_rank,
                                zero_dynamics_eigenvalues)
from auv_model.design import (FASTEST_POLE, WEIGHT_MAXIMUM, DesignError, ackermann,
                              format_eigenvalues, hurwitz_violation, lqr, luenberger_gain,
                              refusing_design_failures, spectral_radius)
from auv_model.reference import Reference
from auv_observer_node.observers import OBSERVERS, ObserverConfigError, make_observer

PLACEMENT_POLES = [-1.0, -2.0, -3.0, -4.0]          # thesis 3.5, (3.17)
OBSERVER_POLES = [-1.5, -2.5, -3.5, -4.5]           # thesis 3.6.1


def _sorted_real(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values)
    assert np.allclose(np.imag(values), 0.0, atol=1e-9), f'complex values {values}'
    return np.sort(np.real(values))


# --- Pole placement (thesis 3.15-3.20) -----------------------------------------------------

def test_ackermann_reproduces_thesis_3_19_3_20(thesis_ab) -> None:
    """F for poles [-1 -2 -3 -4] agrees with thesis (3.19)/(3.20) to within 0.45 per entry."""
    a, b = thesis_ab
    gain = ackermann(a, b, PLACEMENT_POLES)
    assert gain.shape == (1, 4)
    # Thesis (3.19) prints magnitudes [11.2 38.2 3.6 11.5]; (3.20) gives the signs:
    # d = -11.2 x1 + 38.2 x2 - 3.6 x3 + 11.5 x4 = -F x  =>  F = [11.2, -38.2, 3.6, -11.5].
    thesis_gain = np.array([11.2, -38.2, 3.6, -11.5])
    # The thesis is off by up to ~0.4 (x2: 38.2 vs ~37.77): its rounding is coarse, so the
    # tolerance is 0.45 per entry rather than the printed precision.
    np.testing.assert_allclose(gain[0], thesis_gain, rtol=0.0, atol=0.45)


def test_ackermann_places_poles_exactly_and_thesis_gain_does_not(thesis_ab) -> None:
    """Our F places eig(A - B F) at [-1..-4] to 1e-8; the printed thesis F (3.19/3.20) does not
    place them exactly (its eigenvalues are off by ~0.12), i.e. the thesis values are rounded
    from a different computation, not a pole-exact gain."""
    a, b = thesis_ab
    gain = ackermann(a, b, PLACEMENT_POLES)
    ours = _sorted_real(np.linalg.eigvals(a - b @ gain))
    np.testing.assert_allclose(ours, sorted(PLACEMENT_POLES), rtol=0.0, atol=1e-8)
    ours_dev = np.max(np.abs(ours - sorted(PLACEMENT_POLES)))

    thesis_gain = np.array([[11.2, -38.2, 3.6, -11.5]])    # thesis (3.19) with signs of (3.20)
    thesis_eigs = np.linalg.eigvals(a - b @ thesis_gain)
    assert np.all(np.real(thesis_eigs) < 0.0), 'the thesis gain still stabilises'
    thesis_dev = np.max(np.abs(_sorted_real(thesis_eigs) - sorted(PLACEMENT_POLES)))
    assert thesis_dev > 0.05 > ours_dev


def test_ackermann_matches_scipy_place_poles(thesis_ab) -> None:
    a, b = thesis_ab
    for poles in (PLACEMENT_POLES, [-0.5, -1.5, -2.0, -6.0]):
        reference = scipy.signal.place_poles(a, b, poles).gain_matrix
        np.testing.assert_allclose(ackermann(a, b, poles), reference, rtol=1e-8, atol=1e-8)


def test_pole_placement_law_uses_the_designed_gain(thesis_model, thesis_ab) -> None:
    a, b = thesis_ab
    law = make_law('pole_placement', thesis_model)
    np.testing.assert_allclose(law.gain, ackermann(a, b, PLACEMENT_POLES)[0], atol=1e-12)
    x = np.array([0.3, -0.1, 0.2, 0.05])
    # About the origin (reference 0): d = -F x (thesis 3.12).
    assert law.command(x, Reference(0.0)) == pytest.approx(-float(law.gain @ x), abs=1e-12)
    # About a 5 m reference only the depth error enters.
    shifted = x + np.array([5.0, 0.0, 0.0, 0.0])
    assert law.command(shifted, Reference(5.0)) == pytest.approx(
        law.command(x, Reference(0.0)), abs=1e-12)


# --- LQR (thesis 3.31-3.41) ----------------------------------------------------------------

def test_lqr_gain_matches_thesis_3_36_3_37(thesis_ab) -> None:
    a, b = thesis_ab
    design = lqr(a, b, [1.0, 1.0, 1.0, 1.0], 1.0)
    gain = design.gain[0]
    # Thesis (3.36): F = [1, -4.8, -3.7, -3.6], to the thesis rounding (0.1).
    np.testing.assert_allclose(gain, [1.0, -4.8, -3.7, -3.6], rtol=0.0, atol=0.1)
    # Thesis (3.37): d = -x1 + 4.8 x2 + 3.8 x3 + 3.6 x4, i.e. -F = [-1, 4.8, 3.8, 3.6].
    np.testing.assert_allclose(-gain, [-1.0, 4.8, 3.8, 3.6], rtol=0.0, atol=0.1)
    # F = R^-1 B^T P (3.31) with R = 1.
    np.testing.assert_allclose(gain, (b.T @ design.riccati)[0], rtol=1e-12, atol=1e-12)
    assert np.all(np.real(np.linalg.eigvals(a - b @ design.gain)) < 0.0)


def test_lqr_riccati_eigenvalues_match_thesis_3_41(thesis_ab) -> None:
    a, b = thesis_ab
    p = lqr(a, b, [1.0, 1.0, 1.0, 1.0], 1.0).riccati
    np.testing.assert_allclose(p, p.T, atol=1e-10)
    eig = np.linalg.eigvalsh(0.5 * (p + p.T))
    # Thesis (3.41): 0.18, 0.84, 11, 24.6; tolerances follow the printed rounding.
    thesis = np.array([0.18, 0.84, 11.0, 24.6])
    tolerance = np.array([0.01, 0.01, 0.2, 0.05])
    assert np.all(np.abs(eig - thesis) <= tolerance), f'eig(P) = {eig}'
    assert eig[0] > 0.0, 'P must be positive definite'


def test_lqr_riccati_residual(thesis_ab) -> None:
    """A^T P + P A - P B R^-1 B^T P + Q = 0 (thesis 3.32), residual computed here."""
    a, b = thesis_ab
    q_diag, r = [1.0, 2.0, 0.5, 3.0], 0.7
    for qd, rr in (([1.0, 1.0, 1.0, 1.0], 1.0), (q_diag, r)):
        design = lqr(a, b, qd, rr)
        p = design.riccati
        np.testing.assert_allclose(design.gain, b.T @ p / rr, atol=1e-12)   # (3.31)
        residual = a.T @ p + p @ a - p @ b @ b.T @ p / rr + np.diag(qd)
        assert np.max(np.abs(residual)) < 1e-8


def test_lqr_law_uses_the_design(thesis_model, thesis_ab) -> None:
    a, b = thesis_ab
    law = make_law('lqr', thesis_model, {'q_diagonal': [2.0, 1.0, 1.0, 1.0], 'r': 0.5})
    np.testing.assert_allclose(law.gain, lqr(a, b, [2.0, 1.0, 1.0, 1.0], 0.5).gain[0],
                               atol=1e-12)


# --- Luenberger gain (thesis 3.21-3.22, 3.6.1) ----------------------------------------------

def test_luenberger_gain_matches_thesis_3_6_1(thesis_model, thesis_ab) -> None:
    a, _ = thesis_ab
    c = thesis_model.C
    gain = luenberger_gain(a, c, OBSERVER_POLES)
    assert gain.shape == (4, 1)
    # Thesis 3.6.1 / 3.8: K = [10.1 -24.3 -13.7 -30.7], tolerance 0.1 (printed rounding).
    np.testing.assert_allclose(gain[:, 0], [10.1, -24.3, -13.7, -30.7], rtol=0.0, atol=0.1)
    eig = _sorted_real(np.linalg.eigvals(a - gain @ c))
    np.testing.assert_allclose(eig, sorted(OBSERVER_POLES), rtol=0.0, atol=1e-8)


# --- Structure: open loop, controllability, observability, zero dynamics -------------------

def test_open_loop_eigenvalues_unstable(thesis_ab) -> None:
    """Open loop 0, 0, -2.64, +0.81 (notes section 1): unstable, not 'stable' as thesis 3.5
    says."""
    a, _ = thesis_ab
    eig = _sorted_real(np.linalg.eigvals(a))
    np.testing.assert_allclose(eig, [-2.64, 0.0, 0.0, 0.81], rtol=0.0, atol=0.005)
    # Independent check: A (3.6) is block upper triangular, so its spectrum is {0, 0} and the
    # roots of s^2 - (A31 + A42) s + (A31 A42 - A32 A41).
    trace = a[2, 2] + a[3, 3]
    det = a[2, 2] * a[3, 3] - a[2, 3] * a[3, 2]
    disc = math.sqrt(trace ** 2 - 4.0 * det)
    roots = sorted([0.5 * (trace - disc), 0.5 * (trace + disc), 0.0, 0.0])
    np.testing.assert_allclose(eig, roots, rtol=0.0, atol=1e-7)
    assert max(roots) > 0.0


def test_controllable_and_observable(any_model) -> None:
    """Rank 4 (thesis 3.4.1 / 3.4.2)."""
    a, b = any_model.linearize()
    c = any_model.C
    assert controllability_rank(a, b) == 4
    assert observability_rank(a, c) == 4
    ctrb = controllability_matrix(a, b)
    np.testing.assert_allclose(ctrb[:, 3:4], a @ a @ a @ b, atol=1e-12)
    obsv = observability_matrix(a, c)
    np.testing.assert_allclose(obsv[3:4, :], c @ a @ a @ a, atol=1e-12)


@pytest.mark.parametrize('profile, expected, tolerance, minimum_phase', [
    # notes section 2: thesis signs -> +10.8 and -2.16 (non-minimum phase)
    ('remus_thesis', [10.8, -2.16], [0.05, 0.005], False),
    # notes section 2: Muud = +6.15 -> -0.92 and -9.37 (minimum phase)
    ('remus_min_phase', [-0.92, -9.37], [0.005, 0.005], True),
])
def test_zero_dynamics(model_of, profile: str, expected: list[float], tolerance: list[float],
                       minimum_phase: bool) -> None:
    model = model_of(profile)
    a, b = model.linearize()
    c = model.C
    zeros = np.asarray(zero_dynamics_eigenvalues(a, b, c))
    assert zeros.shape == (2,)
    zeros = np.sort(np.real(zeros))[::-1]
    assert np.all(np.abs(zeros - np.array(expected)) <= np.array(tolerance)), zeros
    assert is_minimum_phase(a, b, c) is minimum_phase

    # Independent cross-check: the roots of the numerator of C (sI - A)^-1 B.
    numerator, _ = scipy.signal.ss2tf(a, b, c, np.zeros((1, 1)))
    numerator = np.asarray(numerator[0], dtype=float)
    scale = np.max(np.abs(numerator))
    first = np.argmax(np.abs(numerator) > 1e-9 * scale)   # drop round-off leading terms
    roots = np.sort(np.real_if_close(np.roots(numerator[first:])))[::-1]
    np.testing.assert_allclose(roots, zeros, rtol=1e-8, atol=1e-8)


# --- Error cases ----------------------------------------------------------------------------

BAD_POLES = [
    pytest.param([-1.0, -2.0, -3.0, 0.0], id='zero'),
    pytest.param([-1.0, -2.0, 3.0, -4.0], id='positive'),
    pytest.param([-1.0, -2.0, -3.0], id='too-short'),
    pytest.param([-1.0, -2.0, -3.0, -4.0, -5.0], id='too-long'),
    pytest.param([-1.0, float('nan'), -3.0, -4.0], id='nan'),
    pytest.param([-1.0, -float('inf'), -3.0, -4.0], id='inf'),
]


@pytest.mark.parametrize('poles', BAD_POLES)
def test_ackermann_rejects_bad_poles(thesis_ab, poles: list[float]) -> None:
    a, b = thesis_ab
    with pytest.raises(DesignError):
        ackermann(a, b, poles)


@pytest.mark.parametrize('poles', BAD_POLES)
def test_luenberger_rejects_bad_poles(thesis_model, thesis_ab, poles: list[float]) -> None:
    a, _ = thesis_ab
    with pytest.raises(DesignError):
        luenberger_gain(a, thesis_model.C, poles)


@pytest.mark.parametrize('q_diagonal, r', [
    pytest.param([1.0, -0.1, 1.0, 1.0], 1.0, id='negative-q'),
    pytest.param([1.0, 1.0, 1.0], 1.0, id='short-q'),
    pytest.param([1.0, float('nan'), 1.0, 1.0], 1.0, id='nan-q'),
    pytest.param([1.0, 1.0, 1.0, 1.0], 0.0, id='zero-r'),
    pytest.param([1.0, 1.0, 1.0, 1.0], -1.0, id='negative-r'),
    pytest.param([1.0, 1.0, 1.0, 1.0], float('nan'), id='nan-r'),
])
def test_lqr_rejects_bad_weights(thesis_ab, q_diagonal: list[float], r: float) -> None:
    a, b = thesis_ab
    with pytest.raises(DesignError):
        lqr(a, b, q_diagonal, r)


def test_ackermann_rejects_uncontrollable_pair() -> None:
    a = np.diag([-1.0, -2.0])
    b = np.array([[1.0], [0.0]])
    with pytest.raises(DesignError, match='not controllable'):
        ackermann(a, b, [-1.0, -3.0])


@pytest.mark.parametrize('name, params, fragment', [
    ('pole_placement', {'poles': [-1.0, -2.0, -3.0, 0.0]}, '< 0'),
    ('pole_placement', {'poles': [-1.0, -2.0, 1.0, -3.0]}, '< 0'),
    ('pole_placement', {'poles': [-1.0, -2.0]}, 'expected 4 poles'),
    ('pole_placement', {'poles': [-1.0, float('nan'), -3.0, -4.0]}, 'finite'),
    ('lqr', {'q_diagonal': [1.0, 1.0, -1.0, 1.0]}, '>= 0'),
    ('lqr', {'q_diagonal': [1.0, 1.0, 1.0]}, 'expected 4'),
    ('lqr', {'r': 0.0}, 'in [1e-09, 1e+09]'),
    ('lqr', {'r': -2.0}, 'in [1e-09, 1e+09]'),
])
def test_laws_reject_bad_parameters(thesis_model, name: str, params: dict,
                                    fragment: str) -> None:
    with pytest.raises(LawConfigError) as info:
        make_law(name, thesis_model, params)
    message = str(info.value)
    assert message.startswith(name), message
    assert fragment in message, message


def test_make_law_unknown_name_lists_valid_laws(thesis_model) -> None:
    with pytest.raises(LawConfigError) as info:
        make_law('nope', thesis_model)
    message = str(info.value)
    assert 'nope' in message
    assert {'neutral', 'pole_placement', 'lqr'} <= set(LAWS)
    for valid in LAWS:
        assert valid in message, message


# --- Every derived gain is checked before it is accepted (issue 9) ----------------------------

def test_ackermann_refuses_a_gain_that_is_not_finite(thesis_ab) -> None:
    """[-1e80] * 4: the desired polynomial overflows (c4 = 1e320), and the NaN gain that came
    out used to be accepted. Now a refusal, without a numpy warning on the way."""
    a, b = thesis_ab
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        with pytest.raises(DesignError, match='not finite'):
            ackermann(a, b, [-1e80] * 4)
        with pytest.raises(DesignError, match='not finite'):
            luenberger_gain(a.T.copy(), b.T.copy(), [-1e100] * 4)


def test_ackermann_refuses_a_placement_that_comes_out_unstable(any_model) -> None:
    """[-1000] * 4 gives a finite gain (|F| 5.4e11 on remus_thesis, 3.6e12 on remus_min_phase)
    whose computed A - B F has eigenvalues +7.7 and +3965 / +0.35 and +42520 (measured):
    ill-conditioned, refused by the Hurwitz check with the eigenvalues it came out with."""
    a, b = any_model.linearize()
    with pytest.raises(DesignError,
                       match=r'come out as eigenvalues \[.*\] of the closed loop, not all < 0'):
        ackermann(a, b, [FASTEST_POLE] * 4)


def test_luenberger_gain_far_poles_are_a_design_error(thesis_model, thesis_ab) -> None:
    """The issue's luenberger.poles = [-1e100, ...]: before, a LinAlgError escaped from the
    discretisation; the design now refuses it itself (one pole placed, the others not)."""
    a, _ = thesis_ab
    with pytest.raises(DesignError, match='come out as eigenvalues'):
        luenberger_gain(a, thesis_model.C, [-1e100, -2.5, -3.5, -4.5])


@pytest.mark.parametrize('poles', [[-100.0] * 4, [-100.0, -1.0, -1.0, -1.0], [-1e-3] * 4])
def test_poles_of_moderate_magnitude_are_placed_stable(any_model, poles: list[float]) -> None:
    """Within the range the check accepts what it should: [-100] * 4 comes out with its slowest
    eigenvalue at -96.9 (remus_thesis) / -77.5 (remus_min_phase), measured; [-1e-3] * 4 near
    -8.6e-7..-1e-3. Both Hurwitz, with a finite gain."""
    a, b = any_model.linearize()
    gain = ackermann(a, b, poles)
    assert np.all(np.isfinite(gain))
    assert np.all(np.real(np.linalg.eigvals(a - b @ gain)) < 0.0)
    observer = luenberger_gain(a, any_model.C, poles)
    assert np.all(np.real(np.linalg.eigvals(a - observer @ any_model.C)) < 0.0)


def test_lqr_at_the_ends_of_the_weight_range(any_model) -> None:
    """Q = 1e9 I with R = 1e-9 (the range's extreme ratio) gives |F| = 2.7e9, stable
    (measured); 1e15 is beyond the range and has no finite Riccati solution: a refusal."""
    a, b = any_model.linearize()
    design = lqr(a, b, [WEIGHT_MAXIMUM] * 4, 1.0 / WEIGHT_MAXIMUM)
    assert np.all(np.isfinite(design.gain)) and np.all(np.isfinite(design.riccati))
    assert np.all(np.real(np.linalg.eigvals(a - b @ design.gain)) < 0.0)
    with pytest.raises(DesignError, match='Riccati'):
        lqr(a, b, [1e15] * 4, 1e-9)
    with pytest.raises(LawConfigError, match=r'^lqr\.q_diagonal = .*each <= 1e\+09$'):
        make_law('lqr', any_model, {'q_diagonal': [1e15] * 4})


def test_hurwitz_violation_and_spectral_radius_of_bad_matrices() -> None:
    assert hurwitz_violation(np.diag([-1.0, -2.0])) is None
    assert hurwitz_violation(np.diag([-1.0, 0.0])) == '[-1, 0]'
    assert hurwitz_violation(np.array([[0.0, 1.0], [-1.0, 0.0]])) == '[0-1j, 0+1j]'
    assert hurwitz_violation(np.diag([-1.0, math.nan])) == 'not finite'
    assert spectral_radius(np.diag([0.5, -0.9])) == pytest.approx(0.9)
    assert spectral_radius(np.diag([0.5, math.inf])) == math.inf
    assert format_eigenvalues([-2.0, -1.0 + 0.5j, -1.0 - 0.5j]) == '[-2, -1-0.5j, -1+0.5j]'


# The issue's parameters and the design-level refusals, as the nodes call the registries.
ISSUE_REFUSALS = [
    ('law', 'pole_placement', {'poles': [-1e80] * 4}, r'^pole_placement\.poles = .* >= -1000$'),
    ('law', 'pole_placement', {'poles': [FASTEST_POLE] * 4},
     r'^pole_placement\.poles: .*come out as eigenvalues'),
    ('law', 'full_state_smc', {'poles': [-1e-300] * 3},
     r'^full_state_smc\.poles: .*sliding motion is not stable'),
    ('law', 'lqr', {'r': 10 ** 400}, r'^lqr\.r = 1000.*must be a finite number'),
    ('observer', 'luenberger', {'poles': [-1e100, -2.5, -3.5, -4.5]},
     r'^luenberger\.poles = .* >= -1000$'),
    ('observer', 'luenberger', {'poles': [-1e-300] * 4, 'use_imu': False},
     r'^luenberger\.poles: .*not all < 0'),
    ('observer', 'luenberger', {'poles': [-1e-300] * 4},
     r'^luenberger\.poles: .*a pole may repeat at most 3 times with 3 outputs'),
    # which check refuses these first depends on the BLAS's rounding: "not all < 0" (the
    # computed poles) on an Intel Xeon, "no independent eigenvectors" on an AMD EPYC
    ('observer', 'luenberger', {'poles': [-1e-300, -2e-300, -3e-300, -4e-300]},
     r'^luenberger\.poles: .*(not all < 0|no independent eigenvectors)'),
    ('observer', 'hgo_full', {'coefficients': [4e75, 6e150, 4e225, 1e300]},
     r'^hgo_full\.coefficients = .*in \[0, 1e\+06\]$'),
]


@pytest.mark.parametrize('kind, name, params, match', ISSUE_REFUSALS)
def test_unusable_designs_are_refusals_naming_the_parameter(
        thesis_model, kind: str, name: str, params: dict, match: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        if kind == 'law':
            with pytest.raises(LawConfigError, match=match):
                make_law(name, thesis_model, params)
        else:
            with pytest.raises(ObserverConfigError, match=match):
                make_observer(name, thesis_model, 0.01, params)


@pytest.mark.parametrize('failure', [
    np.linalg.LinAlgError('Singular matrix'), ZeroDivisionError('float division by zero'),
    OverflowError('math range error'), ValueError('array must not contain infs or NaNs'),
    KeyError('f1'), RuntimeError('no\nnewline'),
], ids=lambda exc: type(exc).__name__)
def test_every_exception_of_a_design_becomes_a_refusal(failure: Exception) -> None:
    def build() -> None:
        raise failure
    with pytest.raises(LawConfigError) as info:
        refusing_design_failures(LawConfigError, 'lqr', {'r': 2.0, 'q_diagonal': [1.0]}, build)
    message = str(info.value)
    assert message.startswith(f"lqr: no usable design for r = 2.0, q_diagonal = [1.0]: "
                              f"{type(failure).__name__}: "), message
    assert '\n' not in message and info.value.__cause__ is failure


def test_a_design_refusal_passes_unchanged_and_numpy_overflow_is_one() -> None:
    own = ObserverConfigError('luenberger.poles: poles [...] must all be < 0')

    def refuse() -> None:
        raise own
    with pytest.raises(ObserverConfigError) as info:
        refusing_design_failures(ObserverConfigError, 'luenberger', {}, refuse)
    assert info.value is own
    with pytest.raises(LawConfigError, match='FloatingPointError: overflow'):
        refusing_design_failures(LawConfigError, 'x', {},
                                 lambda: np.array([1e308]) * np.array([10.0]))
    with pytest.raises(LawConfigError, match=r'LinAlgError: .*\(RuntimeWarning: ill\)'):
        refusing_design_failures(LawConfigError, 'x', {}, _warn_then_fail)
    assert refusing_design_failures(LawConfigError, 'x', {}, lambda: 42) == 42


def _warn_then_fail() -> None:
    warnings.warn('ill', RuntimeWarning)
    raise np.linalg.LinAlgError('singular')


@pytest.mark.parametrize('name', sorted(OBSERVERS))
@pytest.mark.parametrize('period', [0.0, -0.01, math.nan, math.inf])
def test_every_observer_refuses_a_sample_period_it_cannot_use(
        thesis_model, name: str, period: float) -> None:
    with pytest.raises(ObserverConfigError, match=f'^{name}: sample period .* must be a finite'):
        make_observer(name, thesis_model, period)
