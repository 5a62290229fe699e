"""The chapter-4 laws without simulation: registry and flags, the normal-form equations, the
designed gains against the numbers the thesis prints, the formulas each law evaluates, and the
rejection of parameters a law cannot use.

Thesis numbers appear here only as expected values; the laws compute everything from the
model and their parameters.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from auv_controller_node.laws import LAWS, LawConfigError, default_parameters, make_law
from auv_controller_node.laws.feedback_linearization import FeedbackLinearizationLaw
from auv_controller_node.laws.normal_form_laws import (DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B,
                                                       NormalFormLaw, sat,
                                                       sontag_double_integrator)
from auv_model import DivingPlaneModel
from auv_model.analysis import zero_dynamics_eigenvalues
from auv_model.design import DesignError, sliding_surface
from auv_model.normal_form import (from_normal_form, lie_derivatives, normal_form_rhs,
                                   to_normal_form)
from auv_model.params import MAX_STRING_LENGTH, ParamSpec
from auv_model.reference import Reference
from auv_observer_node.observers import OBSERVERS, ObserverConfigError, make_observer

NORMAL_FORM_LAWS = ('feedback_linearization', 'smc', 'feedback_linearization_smc', 'optimal',
                    'optimal_smc', 'lyapunov_redesign', 'inverse_optimal',
                    'robust_optimal_tracking')
CHAPTER_4_LAWS = NORMAL_FORM_LAWS + ('full_state_smc',)


def _random_states(rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """States with |pitch| < 1.2 rad (cos > 0.36), moderate velocities."""
    return [np.array([rng.uniform(-5.0, 5.0), rng.uniform(-1.2, 1.2), rng.uniform(-1.5, 1.5),
                      rng.uniform(-1.0, 1.0)]) for _ in range(count)]


# --- Registry and flags ----------------------------------------------------------------------

def test_every_chapter_4_law_is_registered_with_its_flags() -> None:
    for name in CHAPTER_4_LAWS:
        assert name in LAWS and LAWS[name].name == name
    for name in NORMAL_FORM_LAWS:
        assert issubclass(LAWS[name], NormalFormLaw)
        assert LAWS[name].cancels_zero_dynamics and LAWS[name].divides_by_cos_pitch
    assert not LAWS['full_state_smc'].cancels_zero_dynamics
    assert not LAWS['full_state_smc'].divides_by_cos_pitch


@pytest.mark.parametrize('name', LAWS)
def test_defaults_construct_on_both_profiles(name: str, any_model: DivingPlaneModel) -> None:
    """The node builds every law at start-up on either profile, so defaults must be valid
    (ParamSpec itself refuses a default outside its kind, range or length)."""
    specs = LAWS[name].parameters
    assert all(isinstance(s, ParamSpec) and s.description for s in specs)
    assert len({s.name for s in specs}) == len(specs)
    law = make_law(name, any_model)
    assert law.describe().startswith(name)
    d = law.command(np.array([1.0, 0.05, 0.1, -0.02]), Reference(0.5))
    assert math.isfinite(d)


# --- The normal form (4.11-4.22) against the Lie derivatives --------------------------------

def test_c_form_xi2_dot_equals_lie_derivatives(any_model: DivingPlaneModel) -> None:
    """xi2' of the C1..C15 form (4.22, errata applied) = Lf^2 h + Lg Lf h d at random states."""
    rng = np.random.default_rng(41)
    for x in _random_states(rng, 200):
        d = rng.uniform(-2.0, 2.0)
        eta, xi = to_normal_form(any_model, x)
        eta_dot, xi_dot = normal_form_rhs(any_model, eta, xi, d)
        lf_h, lf2_h, lg_lf_h = lie_derivatives(any_model, x)
        assert xi_dot[0] == pytest.approx(lf_h, abs=1e-12)
        assert xi_dot[1] == pytest.approx(lf2_h + lg_lf_h * d, rel=1e-9, abs=1e-9)
        assert lg_lf_h == pytest.approx(any_model.B31 * math.cos(x[1]), abs=1e-15)
        # eta' of the C-form is the chain rule dT/dx f(x, d) (finite differences of T).
        h = 1e-6
        xdot = any_model.f(x, d)
        plus, minus = to_normal_form(any_model, x + h * xdot), to_normal_form(any_model,
                                                                              x - h * xdot)
        np.testing.assert_allclose(eta_dot, (plus[0] - minus[0]) / (2.0 * h), atol=1e-6)
        np.testing.assert_allclose(from_normal_form(any_model, eta, xi), x, atol=1e-12)


def test_linearising_term_gives_xi_double_dot_equal_v(any_model: DivingPlaneModel) -> None:
    """With d from feedback_linearization the C-form gives e2' = r'' - f1 e1 - f2 e2."""
    law = make_law('feedback_linearization', any_model, {'f1': 3.0, 'f2': 2.5})
    rng = np.random.default_rng(42)
    for x in _random_states(rng, 100):
        ref = Reference(*rng.uniform(-1.0, 1.0, size=3))
        d = law.command(x, ref)
        eta, xi = to_normal_form(any_model, x)
        _, xi_dot = normal_form_rhs(any_model, eta, xi, d)
        e1, e2 = xi[0] - ref.depth, xi[1] - ref.rate
        assert xi_dot[1] == pytest.approx(ref.acceleration - 3.0 * e1 - 2.5 * e2, abs=1e-8)


def test_linearised_zero_dynamics_of_the_c_form(any_model: DivingPlaneModel) -> None:
    """eta' = f0(eta, 0) of (4.22) linearised at 0 has the invariant zeros of (A, B, C)."""
    h = 1e-6
    jacobian = np.zeros((2, 2))
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        plus = normal_form_rhs(any_model, step, np.zeros(2), 0.0)[0]
        minus = normal_form_rhs(any_model, -step, np.zeros(2), 0.0)[0]
        jacobian[:, j] = (plus - minus) / (2.0 * h)
    a, b = any_model.linearize()
    expected = zero_dynamics_eigenvalues(a, b, any_model.C)
    ours = np.array(sorted(np.linalg.eigvals(jacobian), key=lambda v: -np.real(v)))
    np.testing.assert_allclose(ours, expected, rtol=1e-6, atol=1e-6)


def test_zero_dynamics_sign_per_profile(model_of) -> None:
    """remus_thesis: one unstable zero (non-minimum phase); remus_min_phase: both stable."""
    for name, stable in (('remus_thesis', False), ('remus_min_phase', True)):
        model = model_of(name)
        a, b = model.linearize()
        zeros = np.real(zero_dynamics_eigenvalues(a, b, model.C))
        assert bool(np.all(zeros < 0.0)) is stable, (name, zeros)


# --- Designed gains against the thesis ------------------------------------------------------

def test_optimal_gain_matches_thesis_4_50(min_phase_model: DivingPlaneModel) -> None:
    law = make_law('optimal', min_phase_model)
    np.testing.assert_allclose(law.gain, [0.316, 0.856], atol=1e-3)
    # Closed form of the double-integrator ARE with Q = diag(q1, q2), R = 1.
    np.testing.assert_allclose(law.gain, [math.sqrt(0.1), math.sqrt(0.1 + 2 * math.sqrt(0.1))],
                               atol=1e-9)
    np.testing.assert_allclose(law.gain, [0.31, 0.85], atol=0.01)     # thesis 4.3.4 rounding
    p, q, r = law.riccati, 0.1 * np.eye(2), 1.0
    a, b = DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B
    residual = a.T @ p + p @ a - p @ b @ b.T @ p / r + q
    assert np.max(np.abs(residual)) < 1e-10
    np.testing.assert_allclose(law.gain, (b.T @ p)[0] / r, atol=1e-12)
    assert make_law('optimal_smc', min_phase_model).gain == pytest.approx(law.gain, abs=1e-12)


def test_lyapunov_redesign_design_matches_thesis_4_74_4_76(
        min_phase_model: DivingPlaneModel) -> None:
    law = make_law('lyapunov_redesign', min_phase_model)
    np.testing.assert_allclose(np.linalg.eigvalsh(law.riccati), [0.732, 2.732], atol=1e-3)
    np.testing.assert_allclose(law.riccati, [[math.sqrt(3), 1.0], [1.0, math.sqrt(3)]],
                               atol=1e-9)                           # closed form, Q = I
    np.testing.assert_allclose(law.w_gain, [2.0, 3.46], atol=5e-3)      # w = 2 xi^T P B
    np.testing.assert_allclose(law.nominal_gain, (DOUBLE_INTEGRATOR_B.T @ law.riccati)[0],
                               atol=1e-12)
    # Near the origin eta = eta0 = 1 and |eta w| < eps: v_r = -(eta0^2/eps) w, i.e. K = 2 and
    # v = -4 xi1 - 6.93 xi2 (4.76 prints 6.92).
    xi = np.array([1e-4, -2e-4])
    eta = 1.0 + 2.0 * np.linalg.norm(xi) / 0.5
    assert law.redesign_term(xi) == pytest.approx(-eta ** 2 / 0.5 * (law.w_gain @ xi), rel=1e-12)
    np.testing.assert_allclose(law.w_gain / 0.5, [4.0, 6.93], atol=0.01)
    # (4.75): eps < 2 (1 - kappa0) / rho1^2 = 0.25, which the thesis's eps = 0.5 violates.
    assert law.epsilon_bound == pytest.approx(0.25)
    assert law.eps > law.epsilon_bound


def test_riccati_nominal_is_the_one_v_certifies(min_phase_model: DivingPlaneModel) -> None:
    """V = xi^T P xi decreases along psi = -B^T P xi with V' <= -|xi|^2 (alpha3 = r^2 of 4.75),
    but not along the f1 = 8, f2 = 6 law of 4.29 (indefinite): hence the default nominal and
    the Lyapunov-equation P for nominal feedback_linearization."""
    law = make_law('lyapunov_redesign', min_phase_model)
    a, b, p = DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B, law.riccati
    lqr_closed = a - b @ law.nominal_gain[None, :]
    derivative = lqr_closed.T @ p + p @ lqr_closed
    assert np.max(np.linalg.eigvalsh(derivative + np.eye(2))) < 1e-9
    fl_closed = a - b @ np.array([[8.0, 6.0]])
    assert np.max(np.linalg.eigvalsh(fl_closed.T @ p + p @ fl_closed)) > 0.0
    fl = make_law('lyapunov_redesign', min_phase_model, {'nominal': 'feedback_linearization'})
    np.testing.assert_allclose(fl.nominal_gain, [8.0, 6.0])
    residual = fl_closed.T @ fl.riccati + fl.riccati @ fl_closed + np.eye(2)
    assert np.max(np.abs(residual)) < 1e-10


def test_lyapunov_redesign_term_is_continuous_and_bounded(
        min_phase_model: DivingPlaneModel) -> None:
    law = make_law('lyapunov_redesign', min_phase_model)
    rng = np.random.default_rng(43)
    for _ in range(200):
        xi = rng.normal(size=2) * rng.choice([1e-3, 0.1, 3.0])
        v = law.redesign_term(xi)
        w = float(law.w_gain @ xi)
        eta = 1.0 + 2.0 * np.linalg.norm(xi) / 0.5
        assert abs(v) <= eta + 1e-12
        assert v * w <= 0.0                      # w^T v <= 0 (4.64)
    # On the switching curve eta |w| = eps both branches give -eta sgn(w) (bisection on a ray).
    direction = np.array([1.0, 0.3])
    lo, hi = 0.0, 1.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        xi = mid * direction
        eta = 1.0 + 2.0 * np.linalg.norm(xi) / 0.5
        lo, hi = (mid, hi) if eta * abs(law.w_gain @ xi) < law.eps else (lo, mid)
    inside, outside = law.redesign_term(lo * direction), law.redesign_term(hi * direction)
    assert inside == pytest.approx(outside, abs=1e-9)


def test_full_state_surface_is_the_null_eigenvector(any_model: DivingPlaneModel) -> None:
    a, b = any_model.linearize()
    law = make_law('full_state_smc', any_model)
    closed = a - b @ law.gain[None, :]
    assert np.max(np.abs(law.surface @ closed)) < 1e-9          # S^T (A - B F) = 0
    assert law.surface[0] == 1.0 and law.gain[0] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(np.sort(np.real(np.linalg.eigvals(closed))),
                               [-4.0, -3.0, -1.0, 0.0], atol=1e-7)
    # Inside the boundary layer: A - B F - (k/eps) B S^T / (S^T B) has {-k/eps} + the poles,
    # i.e. the chapter-3 set [-1, -2, -3, -4] for the defaults.
    layer = closed - (law.switching_gain / law.eps) * b @ law.surface[None, :] \
        / law.surface_input
    np.testing.assert_allclose(np.sort(np.real(np.linalg.eigvals(layer))),
                               [-4.0, -3.0, -2.0, -1.0], atol=1e-7)
    x = np.array([1.3, 0.1, -0.2, 0.05])
    x_eq, _ = any_model.equilibrium(0.3)
    sigma = float(law.surface @ (x - x_eq))
    expected = -law.gain @ (x - x_eq) - sat(sigma / law.eps) / law.surface_input
    assert law.command(x, Reference(0.3)) == pytest.approx(expected, abs=1e-12)


def test_sliding_surface_design_rejects_bad_poles(any_model: DivingPlaneModel) -> None:
    a, b = any_model.linearize()
    for poles in ([-1.0, -2.0], [-1.0, 0.0, -2.0], [1.0, -2.0, -3.0]):
        with pytest.raises(DesignError):
            sliding_surface(a, b, poles)


# --- The formulas of the outer laws ---------------------------------------------------------

def test_inverse_optimal_with_the_thesis_q_is_minus_xi1_minus_xi2(
        min_phase_model: DivingPlaneModel) -> None:
    """Sontag's formula with q = xi2^2 - xi1^2 evaluates to v = -xi1 - xi2 (4.89)."""
    law = make_law('inverse_optimal', min_phase_model)
    rng = np.random.default_rng(44)
    for _ in range(2000):
        xi = rng.normal(size=2) * rng.choice([1e-3, 1.0, 30.0])
        assert law.outer(xi) == pytest.approx(-xi[0] - xi[1], rel=1e-9, abs=1e-12)
    # b = Lg V = xi2 = 0: the removable factor a/b = xi1 is kept (not v = 0, see the module).
    assert law.outer(np.array([1.0, 0.0])) == -1.0
    assert law.outer(np.zeros(2)) == 0.0
    # Why not v = 0 at b = 0: at xi = [1, 0] both a = Lf V = xi1 xi2 and b = Lg V vanish and
    # xi' = [xi2, v] = 0, so (4.83) would hold the vehicle at 1 m for ever.


def test_sontag_formula_meets_its_definition() -> None:
    """For any admissible q: a + b v = -sqrt(a^2 + q b^2) (4.82/4.83), so V' <= 0."""
    rng = np.random.default_rng(45)
    for q11, q22 in ((-1.0, 1.0), (0.0, 1.0), (2.0, 0.5), (-0.5, 3.0)):
        for _ in range(300):
            xi = rng.normal(size=2)
            v = sontag_double_integrator(xi, q11, q22)
            a, b = xi[0] * xi[1], xi[1]
            q = q11 * xi[0] ** 2 + q22 * xi[1] ** 2
            assert a + b * v == pytest.approx(-math.sqrt(a * a + q * b * b), abs=1e-9)


@pytest.mark.parametrize('name, extra', [
    ('smc', lambda xi: 0.0),
    ('feedback_linearization_smc', lambda xi: -8.0 * xi[0] - 6.0 * xi[1]),
    # Double-integrator LQR, Q = diag(q1, q2), R = 1: K = [sqrt(q1), sqrt(q2 + 2 sqrt(q1))].
    ('optimal_smc', lambda xi: -math.sqrt(0.1) * xi[0]
     - math.sqrt(0.1 + 2.0 * math.sqrt(0.1)) * xi[1]),
    ('robust_optimal_tracking', lambda xi: -xi[0] - xi[1]),
])
def test_sliding_laws_evaluate_thesis_4_48_to_4_51_and_4_91(
        name: str, extra, min_phase_model: DivingPlaneModel) -> None:
    law = make_law(name, min_phase_model)
    rng = np.random.default_rng(46)
    for _ in range(300):
        xi = rng.normal(size=2) * 2.0
        expected = extra(xi) - sat((0.5 * xi[0] + 1.5 * xi[1]) / 0.5)
        assert law.outer(xi) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize('name', NORMAL_FORM_LAWS)
def test_every_normal_form_law_linearises(name: str, any_model: DivingPlaneModel) -> None:
    """d = (r'' + nu(e) - Lf^2 h) / (Lg Lf h): the depth acceleration is r'' + nu(e)."""
    law = make_law(name, any_model)
    rng = np.random.default_rng(47)
    for x in _random_states(rng, 50):
        ref = Reference(*rng.uniform(-1.0, 1.0, size=3))
        d = law.command(x, ref)
        lf_h, lf2_h, lg_lf_h = lie_derivatives(any_model, x)
        e = np.array([x[0] - ref.depth, lf_h - ref.rate])
        assert lf2_h + lg_lf_h * d == pytest.approx(ref.acceleration + law.outer(e), abs=1e-9)


class _ZeroCosLaw(FeedbackLinearizationLaw):
    """feedback_linearization with Lg Lf h reported as exactly 0."""

    @staticmethod
    def errors(model, x, reference):
        xi, lf2_h, _ = NormalFormLaw.errors(model, x, reference)
        return xi, lf2_h, 0.0


def test_normal_form_law_at_cos_pitch_zero(min_phase_model: DivingPlaneModel) -> None:
    """Near 90 deg the command grows like 1/cos (the envelope's job); at Lg Lf h = 0 exactly it
    raises ZeroDivisionError (an ArithmeticError, which the node turns into neutral)."""
    x = np.array([0.0, math.pi / 2, 0.0, 0.0])
    assert abs(make_law('feedback_linearization', min_phase_model).command(x, Reference())) > 1e10
    with pytest.raises(ZeroDivisionError, match='cos'):
        _ZeroCosLaw(min_phase_model, default_parameters('feedback_linearization')).command(
            x, Reference())


# --- Rejected parameters --------------------------------------------------------------------
# Generated from the ParamSpecs of every registered law and observer: a new law, observer or
# parameter is covered without a hand-written case.

PERIOD = 0.01          # s, the observer node's default rate
_WRONG_KIND = {'double': 'one', 'integer': 1.5, 'bool': 'yes', 'string': 1.0,
               'double_array': 'ones'}


def _beyond(bound: float, direction: float, integer: bool) -> float:
    """A value just outside an inclusive bound: by 1 for an integer, by half the bound (0.5
    for a bound of 0) for a double."""
    if integer:
        return bound + direction
    return bound + direction * (0.5 * abs(bound) if bound else 0.5)


def unusable_values(spec: ParamSpec) -> list[tuple[str, object]]:
    """(what, value) pairs the spec refuses: the wrong kind, non-finite numbers, each bound
    crossed (by the number or by an element of an array), an array one element too long or
    too short."""
    cases: list[tuple[str, object]] = [('kind', _WRONG_KIND[spec.kind])]
    bounds = [(what, bound, direction) for what, bound, direction in
              (('below-minimum', spec.minimum, -1.0), ('above-maximum', spec.maximum, 1.0))
              if bound is not None]
    if spec.kind in ('double', 'integer'):
        cases += [(what, _beyond(bound, direction, spec.kind == 'integer'))
                  for what, bound, direction in bounds]
    if spec.kind == 'double':
        cases += [('nan', math.nan), ('inf', math.inf)]
    if spec.kind == 'double_array' and spec.default:
        rest = list(spec.default[1:])
        cases += [('element-nan', [math.nan, *rest]), ('element-kind', ['a', *rest])]
        cases += [(f'element-{what}', [_beyond(bound, direction, False), *rest])
                  for what, bound, direction in bounds]
        if spec.length is not None:
            cases += [('too-long', [*spec.default, spec.default[-1]]),
                      ('too-short', list(spec.default[:-1]))]
    return cases


def _cases(registry: dict) -> list:
    return [pytest.param(name, spec, value, id=f'{name}.{spec.name}-{what}')
            for name, entry in registry.items() for spec in entry.parameters
            for what, value in unusable_values(spec)]


def _assert_names_what_is_valid(message: str, name: str, spec: ParamSpec) -> None:
    assert message.startswith(f'{name}.{spec.name} = '), message
    assert spec.valid() in message, message


@pytest.mark.parametrize('name, spec, value', _cases(LAWS))
def test_every_law_parameter_refuses_what_its_spec_does_not_allow(
        name: str, spec: ParamSpec, value: object, min_phase_model: DivingPlaneModel) -> None:
    with pytest.raises(LawConfigError) as info:
        make_law(name, min_phase_model, {spec.name: value})
    _assert_names_what_is_valid(str(info.value), name, spec)


@pytest.mark.parametrize('name, spec, value', _cases(OBSERVERS))
def test_every_observer_parameter_refuses_what_its_spec_does_not_allow(
        name: str, spec: ParamSpec, value: object, min_phase_model: DivingPlaneModel) -> None:
    with pytest.raises(ObserverConfigError) as info:
        make_observer(name, min_phase_model, PERIOD, {spec.name: value})
    _assert_names_what_is_valid(str(info.value), name, spec)


def test_an_unknown_parameter_is_refused_with_the_valid_names(
        min_phase_model: DivingPlaneModel) -> None:
    for name, law in LAWS.items():
        with pytest.raises(LawConfigError, match=f'{name} has no parameter .no_such.'):
            make_law(name, min_phase_model, {'no_such': 1.0})
    for name, observer in OBSERVERS.items():
        with pytest.raises(ObserverConfigError) as info:
            make_observer(name, min_phase_model, PERIOD, {'no_such': 1.0})
        assert all(spec.name in str(info.value) for spec in observer.parameters)


# Refusals that depend on the design, not on the spec (stable sliding motion, detectability,
# a^2 + q b^2 >= 0, the left half plane): still named by the law's parameter.
SEMANTIC_REJECTIONS = [
    ('smc', {'sigma_coefficients': [-0.5, 1.5]}, 'sigma_coefficients'),
    ('optimal_smc', {'sigma_coefficients': [0.0, 1.0]}, 'sigma_coefficients'),
    ('optimal', {'q_diagonal': [0.0, 0.1]}, 'q_diagonal'),
    ('optimal', {'q_diagonal': [0.1, -1.0]}, 'q_diagonal'),
    ('lyapunov_redesign', {'nominal': 'pid'}, 'nominal'),
    ('inverse_optimal', {'q_coefficients': [-2.0, 1.0]}, 'q_coefficients'),
    ('inverse_optimal', {'q_coefficients': [0.0, 0.0]}, 'q_coefficients'),
    ('robust_optimal_tracking', {'q_coefficients': [0.0, -1.0]}, 'q_coefficients'),
    ('full_state_smc', {'poles': [0.0, -1.0, -2.0]}, 'poles'),
    ('full_state_smc', {'poles': [1.0, -2.0, -3.0]}, 'poles'),
    ('pole_placement', {'poles': [-1.0, -2.0, 0.5, -4.0]}, 'poles'),
]


@pytest.mark.parametrize('name, overrides, parameter', SEMANTIC_REJECTIONS)
def test_design_checks_refuse_naming_the_parameter(
        name: str, overrides: dict, parameter: str, min_phase_model: DivingPlaneModel) -> None:
    with pytest.raises(LawConfigError) as info:
        make_law(name, min_phase_model, overrides)
    assert f'{name}.{parameter}' in str(info.value)


def test_make_law_and_make_observer_take_given_values_in_their_kind(
        min_phase_model: DivingPlaneModel) -> None:
    """Given values replace the defaults, integers for doubles become floats (what
    `ros2 param set` sends); what is not given keeps its default."""
    law = make_law('lqr', min_phase_model, {'r': 2, 'q_diagonal': (2, 1, 1, 1)})
    assert law.params == {'q_diagonal': [2.0, 1.0, 1.0, 1.0], 'r': 2.0}
    assert isinstance(law.params['r'], float)
    assert make_law('smc', min_phase_model, {'eps': 1}).params == {
        'sigma_coefficients': [0.5, 1.5], 'eps': 1.0, 'switching_gain': 1.0}
    observer = make_observer('hgo_reduced', min_phase_model, PERIOD, {'saturation': [3, 4]})
    assert {k: observer.params[k] for k in ('eps', 'saturation')} == {
        'eps': 0.0, 'saturation': [3.0, 4.0]}
    assert observer.params['depth_noise_std'] == make_observer(
        'hgo_reduced', min_phase_model, PERIOD).params['depth_noise_std']
    np.testing.assert_array_equal(observer.bounds, [3.0, 4.0])


def test_param_spec_validation() -> None:
    """Inclusive bounds, numbers in their kind, and refusals that say what is valid."""
    gain = ParamSpec('gain', 'double', 1.0, 'a gain', minimum=0.5, maximum=2)
    assert gain.validate(0.5) == 0.5
    assert gain.validate(2) == 2.0 and isinstance(gain.validate(2), float)
    assert gain.validate(np.float64(1.5)) == 1.5
    for value in (0.4999, 2.0001, True, 'x', math.nan, [1.0]):
        with pytest.raises(ValueError, match=r': must be a finite number in \[0\.5, 2\]$'):
            gain.validate(value, 'law.gain')
    poles = ParamSpec('poles', 'double_array', [-1.0, -2.0], 'poles', maximum=0.0, length=2)
    assert poles.validate((-1, np.float64(-2.5))) == [-1.0, -2.5]
    with pytest.raises(ValueError, match=r'^law\.poles = \[-1\.0, -2\.0, -3\.0\]: expected 2 '
                       r'poles, got 3; must be a list of 2 finite numbers, each <= 0$'):
        poles.validate([-1.0, -2.0, -3.0], 'law.poles')
    with pytest.raises(ValueError, match=r'^poles = \[-1\.0, 0\.5\]: must be a list'):
        poles.validate([-1.0, 0.5])
    count = ParamSpec('count', 'integer', 3, 'a count', minimum=1)
    assert count.validate(1) == 1
    for value in (0, 1.0, True):
        with pytest.raises(ValueError, match=r'^count = .*: must be an integer >= 1$'):
            count.validate(value)
    for kind, default, limits in (('double', 1, {}), ('double', 5.0, {'maximum': 1.0}),
                                  ('double_array', [1.0], {'length': 2}),
                                  ('string', 'a', {'minimum': 0.0}), ('float', 1.0, {})):
        with pytest.raises(ValueError):
            ParamSpec('bad', kind, default, 'an invalid declaration', **limits)


# --- Design checks of issue 9: bounded specs, finite and stable derived gains ----------------

@pytest.mark.parametrize('name, spec', [
    pytest.param(name, spec, id=f'{name}.{spec.name}')
    for registry in (LAWS, OBSERVERS) for name, entry in registry.items()
    for spec in entry.parameters if spec.kind in ('double', 'double_array')])
def test_every_number_parameter_has_a_stated_range(name: str, spec: ParamSpec) -> None:
    """A double has both bounds; a double array a fixed length (or the max_length cap) and at
    least one bound, the other side being a design condition (poles < 0, q1 > 0, ...) that
    the design checks with its own reason."""
    if spec.kind == 'double':
        assert spec.minimum is not None and spec.maximum is not None
    else:
        assert spec.length is not None or spec.max_length <= 64
        assert spec.minimum is not None or spec.maximum is not None


def test_full_state_smc_checks_the_loop_inside_the_boundary_layer(
        thesis_model: DivingPlaneModel) -> None:
    """Inside |sigma| < eps the linearised loop has {-k/eps, p2, p3, p4}: [-4, -3, -2, -1] for
    the defaults. k/eps = 1e12 (k = 1e6, eps = 1e-6, both in range) comes out unstable on
    remus_thesis (measured) and is refused naming the three parameters."""
    law = make_law('full_state_smc', thesis_model)
    a, b = thesis_model.linearize()
    poles = np.linalg.eigvals(a - b @ law.boundary_layer_gain()[None, :])
    np.testing.assert_allclose(np.sort(poles.real), [-4.0, -3.0, -2.0, -1.0], atol=1e-8)
    with pytest.raises(LawConfigError, match=r'^full_state_smc\.poles/full_state_smc\.'
                       r'switching_gain/full_state_smc\.eps: inside the boundary layer'):
        make_law('full_state_smc', thesis_model, {'switching_gain': 1e6, 'eps': 1e-6})


def test_outer_gain_is_decided_on_its_coefficients(min_phase_model: DivingPlaneModel) -> None:
    """s^2 + f2 s + f1 with f1 = 1e-6, f2 = 598203 is Hurwitz (a pole at -1.7e-12); computed
    eigenvalues put it at 0 and the law was refused "both must be > 0" (found by the fuzz)."""
    law = make_law('feedback_linearization', min_phase_model, {'f1': 1e-6, 'f2': 598203.0})
    np.testing.assert_array_equal(law.gain, [1e-6, 598203.0])


def test_lyapunov_redesign_needs_a_positive_definite_p(min_phase_model: DivingPlaneModel) -> None:
    """Nominal feedback_linearization with f2 = 1e-6 (nearly undamped) and Q = diag(1e-9, 0):
    the Lyapunov equation's computed P is negative definite (measured -4.5e-6, -4.5e-12), so
    V = xi^T P xi certifies nothing: refused."""
    with pytest.raises(LawConfigError, match=r'^lyapunov_redesign\.q_diagonal = .*not a finite '
                       'positive definite matrix'):
        make_law('lyapunov_redesign', min_phase_model,
                 {'nominal': 'feedback_linearization', 'q_diagonal': [1e-9, 0.0], 'f1': 1e6,
                  'f2': 1e-6})


def test_param_spec_refuses_what_dds_or_floats_cannot_carry() -> None:
    """Strings with a control character (DDS cuts at a NUL: 'none\\x00x' arrived as 'none')
    or longer than 256 characters; arrays without a fixed length beyond 1..max_length (the
    issue's 200 000 waypoints); numbers beyond the float range (10**400, an OverflowError
    before), shown without converting 5000-digit integers to text."""
    name = ParamSpec('name', 'string', 'lqr', 'a name')
    assert name.validate('hgo_reduced') == 'hgo_reduced'
    for text in ('none\x00x', 'a\nb', 'tab\there', 'x' * (MAX_STRING_LENGTH + 1)):
        with pytest.raises(ValueError, match='at most 256 printable characters$'):
            name.validate(text)
    waypoints = ParamSpec('waypoints', 'double_array', [0.0], 'depths', max_length=8)
    assert waypoints.validate([1.0] * 8) == [1.0] * 8
    for items in ([], [1.0] * 9, [1.0] * 200_000):
        with pytest.raises(ValueError, match=f'{len(items)} elements; must be a list of 1 to 8'):
            waypoints.validate(items)
    gain = ParamSpec('gain', 'double', 1.0, 'a gain')
    for huge, shown in ((10 ** 400, '1' + '0' * 10), (Fraction(10 ** 400, 3), '<Fraction beyond'),
                        (10 ** 5000, '<an integer of 16610 bits>')):
        with pytest.raises(ValueError, match=f'^gain = {shown}.*: must be a finite number$'):
            gain.validate(huge)
    assert gain.validate(Fraction(1, 4)) == 0.25
