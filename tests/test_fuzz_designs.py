"""Property-based fuzzing of every law's and every observer's design (hypothesis, seeded by
tests/conftest.py): random parameter dicts built from each ParamSpec (in range, near the
default, out of range, huge, tiny, NaN/inf, the wrong length, the wrong kind, unknown names) on
both shipped vehicles. make_law / make_observer either refuses with LawConfigError /
ObserverConfigError (one line that starts with the law's or observer's name), or returns a
design whose gains are finite, whose stability claim holds when checked here independently
(A - B F Hurwitz, discrete error map inside the unit circle), and whose command / estimate on
random plausible states and measurements is finite. Nothing else may escape.

Each test also asserts that both outcomes occurred, so a strategy that only ever produces
refusals (or only defaults) cannot pass vacuously.
"""

from __future__ import annotations

import math
from collections import Counter
from functools import lru_cache

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_controller_node.laws import LAWS, ControlLaw, LawConfigError, make_law
from auv_controller_node.laws.base import LinearStateFeedback
from auv_controller_node.laws.full_state_smc import FullStateSmcLaw
from auv_controller_node.laws.normal_form_laws import DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B
from auv_controller_node.supervisor import Envelope
from auv_model import DivingPlaneModel, load_profile
from auv_model.model import Measurement
from auv_model.params import ParamSpec
from auv_model.plausibility import PlausibleRange, plausible_range
from auv_model.reference import Reference
from auv_observer_node.observers import OBSERVERS, ObserverConfigError, make_observer
from auv_observer_node.observers.hgo_common import SampledHighGainObserver
from auv_observer_node.observers.kalman import KalmanObserver
from auv_observer_node.observers.luenberger import LuenbergerObserver

PROFILES = ('remus_thesis', 'remus_min_phase')
# Examples per law or observer and profile. 12 laws x 2 profiles x 40 and 3 observers x 2 x 40
# took 7.7 s of CPU here (11.4 s with the interpreter's start; 42 s wall at a load average of
# 10 on the 2 shared cores). 400 per law and 200 per observer and profile, unseeded, found
# nothing more than the refusal of f1 = 1e-6, f2 = 6e5 fixed in normal_form_laws.hurwitz_gain.
EXAMPLES = 40
STATES_PER_EXAMPLE = 4
OBSERVER_STEPS = 12
MIN_COS_PITCH = Envelope().min_cos_pitch   # the supervisor falls back below it (cos-dividing laws)

HUGE = (1e300, -1e300, 1.7e308, -1.7e308, 10 ** 400, -(10 ** 400), 2 ** 63)
TINY = (1e-300, -1e-300, 5e-324, -5e-324, 0.0, -0.0)
NOT_FINITE = (math.nan, math.inf, -math.inf)
WRONG_KIND = ('1.0', b'1', None, True, {'a': 1.0}, [[1.0]], 'none\x00')
ADVERSARIAL_NUMBERS = st.sampled_from(HUGE + TINY + NOT_FINITE)


@lru_cache(maxsize=None)
def vehicle(profile: str) -> tuple[DivingPlaneModel, PlausibleRange]:
    loaded = load_profile(profile)
    return DivingPlaneModel.from_profile(loaded), plausible_range(loaded)


# --- parameter strategies from the ParamSpecs ------------------------------------------------

def in_range(spec: ParamSpec, default: float) -> st.SearchStrategy:
    """Numbers the spec accepts: anywhere in its range (an open side capped at 1e6 from the
    default) and, more often useful, the default scaled by 0.1..10 (clipped into the range)."""
    low = spec.minimum if spec.minimum is not None else min(default, 0.0) - 1e6
    high = spec.maximum if spec.maximum is not None else max(default, 0.0) + 1e6
    anywhere = st.floats(low, high, allow_nan=False)
    scaled = st.floats(0.1, 10.0).map(lambda f: min(high, max(low, default * f)))
    values = st.one_of(anywhere, scaled)
    if spec.kind == 'integer':
        values = st.integers(int(math.ceil(low)), int(math.floor(high)))
    return values


def out_of_range(spec: ParamSpec) -> st.SearchStrategy:
    """Just or far beyond each bound the spec has; nothing for an unbounded spec."""
    beyond = []
    if spec.minimum is not None:
        beyond.append(st.floats(1e-9, 1e12).map(lambda d: spec.minimum - d))
    if spec.maximum is not None:
        beyond.append(st.floats(1e-9, 1e12).map(lambda d: spec.maximum + d))
    return st.one_of(beyond) if beyond else st.nothing()


def element(spec: ParamSpec, default: float) -> st.SearchStrategy:
    """One number for a double (or one element of a double array): mostly valid."""
    valid = in_range(spec, default)
    return st.one_of(valid, valid, valid, out_of_range(spec), ADVERSARIAL_NUMBERS)


def array(spec: ParamSpec) -> st.SearchStrategy:
    length = spec.length
    defaults = list(spec.default)
    right_length = st.tuples(*[element(spec, d) for d in defaults]).map(list) if length \
        else st.lists(element(spec, defaults[0]), min_size=1, max_size=spec.max_length)
    wrong_length = st.lists(element(spec, defaults[0]), max_size=70).filter(
        lambda items: (len(items) != length) if length else not 1 <= len(items) <= spec.max_length)
    return st.one_of(right_length, right_length, right_length, wrong_length,
                     st.just([defaults[0]] * 200_000), st.sampled_from(WRONG_KIND))


def value(spec: ParamSpec) -> st.SearchStrategy:
    if spec.kind == 'double_array':
        return array(spec)
    if spec.kind in ('double', 'integer'):
        return st.one_of(element(spec, float(spec.default)), st.sampled_from(WRONG_KIND))
    if spec.kind == 'bool':
        return st.one_of(st.booleans(), st.sampled_from(WRONG_KIND))
    return st.one_of(st.just(spec.default), st.text(max_size=300), st.sampled_from(WRONG_KIND))


def parameters(specs: tuple[ParamSpec, ...]) -> st.SearchStrategy:
    """A random subset of the parameters (each drawn as above), sometimes an unknown name."""
    optional = {spec.name: value(spec) for spec in specs}
    optional['no_such_parameter'] = st.just(1.0)
    return st.fixed_dictionaries({}, optional=optional).map(
        lambda d: d if 'no_such_parameter' not in d or len(d) == 1 else
        {k: v for k, v in d.items() if k != 'no_such_parameter'})


# --- plausible inputs (numpy draws from a seed hypothesis picks: cheaper than strategies) -----

SEEDS = st.integers(0, 2 ** 32 - 1)
MAX_COS_PITCH_ANGLE = math.acos(MIN_COS_PITCH)


def plausible_states(seed: int, bounds: PlausibleRange, law: type[ControlLaw],
                     count: int) -> np.ndarray:
    """`count` states [z, theta, w, q] within the plausible range, the first one on a corner
    of it (every |component| at its bound); for a law that divides by cos(pitch) the pitch is
    kept where the supervisor lets it run (|cos(pitch)| >= the envelope's min_cos_pitch)."""
    rng = np.random.default_rng(seed)
    limits = np.array([bounds.depth, bounds.pitch, bounds.heave_velocity, bounds.pitch_rate])
    if law.divides_by_cos_pitch:
        limits[1] = MAX_COS_PITCH_ANGLE
    states = rng.uniform(-1.0, 1.0, (count, 4)) * limits
    states[0] = rng.choice([-1.0, 1.0], 4) * limits
    return states


def plausible_reference(seed: int, bounds: PlausibleRange) -> Reference:
    rng = np.random.default_rng(seed)
    return Reference(rng.uniform(-bounds.depth, bounds.depth),
                     rng.uniform(-bounds.heave_velocity, bounds.heave_velocity),
                     rng.uniform(-10.0, 10.0))


def plausible_samples(seed: int, bounds: PlausibleRange, count: int,
                      uses_imu: bool) -> tuple[list[Measurement], np.ndarray]:
    """`count` + 1 measurements and `count` commands, each anywhere in the plausible range
    (every sample a jump: the observer's worst case); without the imu the pitch and pitch rate
    are NaN, as the runner hands them."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(-bounds.depth, bounds.depth, count + 1)
    pitch = rng.uniform(-bounds.pitch, bounds.pitch, count + 1)
    rate = rng.uniform(-bounds.pitch_rate, bounds.pitch_rate, count + 1)
    if not uses_imu:
        pitch[:] = rate[:] = math.nan
    samples = [Measurement(*values) for values in zip(depth, pitch, rate)]
    return samples, rng.uniform(-bounds.command, bounds.command, count)


# --- the properties --------------------------------------------------------------------------

def finite_design_values(design: object) -> dict[str, object]:
    """Every array and number the design stored (its gains, Riccati solutions, surfaces, ...)
    that is not finite; lyapunov_redesign's epsilon_bound is documented as inf without rho1."""
    bad = {}
    for key, item in vars(design).items():
        documented_inf = key == 'epsilon_bound' and item == math.inf
        if key in ('model', 'params', 'sample_period') or documented_inf:
            continue
        if isinstance(item, (np.ndarray, float)) and not np.all(np.isfinite(item)):
            bad[key] = item
    return bad


def assert_law_claims(law: ControlLaw, model: DivingPlaneModel) -> None:
    """The stability the design claims, checked here from the stored gains: A - B F at the
    origin (the linear laws; full_state_smc inside its boundary layer), or the double
    integrator's A - B K of a normal-form law with a linear outer gain (2 x 2: Hurwitz exactly
    when its trace is < 0 and its determinant > 0)."""
    a, b = model.linearize()
    if isinstance(law, LinearStateFeedback):
        closed = a - b @ law.gain[None, :]
    elif isinstance(law, FullStateSmcLaw):
        closed = a - b @ law.boundary_layer_gain()[None, :]
    else:
        gain = getattr(law, 'nominal_gain', getattr(law, 'gain', None))
        if gain is None:
            return
        outer = DOUBLE_INTEGRATOR_A - DOUBLE_INTEGRATOR_B @ np.asarray(gain)[None, :]
        assert np.trace(outer) < 0.0 < np.linalg.det(outer), law.describe()
        return
    assert np.all(np.real(np.linalg.eigvals(closed)) < 0.0), law.describe()


def assert_refusal(exc: ValueError, name: str) -> None:
    message = str(exc)
    assert message.startswith(name), message
    assert '\n' not in message, message


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('name', sorted(LAWS))
def test_every_law_design_refuses_or_is_finite_and_stable(name: str, profile: str) -> None:
    model, bounds = vehicle(profile)
    outcomes: Counter = Counter()

    @settings(max_examples=EXAMPLES)
    @given(params=parameters(LAWS[name].parameters), seed=SEEDS)
    def check(params: dict, seed: int) -> None:
        try:
            law = make_law(name, model, params)
        except LawConfigError as exc:
            assert_refusal(exc, name)
            outcomes['refused'] += 1
            return
        outcomes['accepted'] += 1
        assert not finite_design_values(law), finite_design_values(law)
        assert_law_claims(law, model)
        assert law.describe().startswith(name)
        reference = plausible_reference(seed, bounds)
        for x in plausible_states(seed, bounds, LAWS[name], STATES_PER_EXAMPLE):
            assert math.isfinite(law.command(x, reference)), (params, x, reference)

    check()
    assert outcomes['refused'] > 0
    assert outcomes['accepted'] > 0 or not LAWS[name].parameters


SAMPLE_PERIODS = st.one_of(st.just(0.01), st.just(0.01), st.floats(1.0 / 2000.0, 1.0),
                           st.sampled_from((0.0, -0.01) + NOT_FINITE))


def discrete_error_map(observer: object, dt: float) -> np.ndarray:
    """The linearised one-step error map of the discrete observer, from its stored gains."""
    if isinstance(observer, LuenbergerObserver):
        # The gain of its outputs (with the imu or depth alone, use_imu); a sample without a
        # usable imu reading goes through the depth-only gain, checked in the fuzz below.
        return scipy.linalg.expm(observer._injection.error_matrix * dt)
    if isinstance(observer, KalmanObserver):
        return observer.error_map(dt)
    assert isinstance(observer, SampledHighGainObserver)
    return (np.eye(observer.state_size)
            - np.outer(observer.gain(dt), observer._output_row())) @ observer.linear_prediction(dt)


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('name', sorted(OBSERVERS))
def test_every_observer_design_refuses_or_is_finite_and_stable(name: str, profile: str) -> None:
    model, bounds = vehicle(profile)
    outcomes: Counter = Counter()

    @settings(max_examples=EXAMPLES)
    @given(params=parameters(OBSERVERS[name].parameters), period=SAMPLE_PERIODS, seed=SEEDS)
    def check(params: dict, period: float, seed: int) -> None:
        try:
            observer = make_observer(name, model, period, params)
        except ObserverConfigError as exc:
            assert_refusal(exc, name)
            outcomes['refused'] += 1
            return
        outcomes['accepted'] += 1
        assert not finite_design_values(observer), finite_design_values(observer)
        assert np.max(np.abs(np.linalg.eigvals(discrete_error_map(observer, period)))) < 1.0
        if isinstance(observer, LuenbergerObserver):
            fallback = scipy.linalg.expm(observer._depth_only.error_matrix * period)
            assert np.max(np.abs(np.linalg.eigvals(fallback))) < 1.0
        assert observer.describe().startswith(name)
        samples, commands = plausible_samples(seed, bounds, OBSERVER_STEPS, observer.uses_imu)
        observer.reset(samples[0], None)
        for sample, command in zip(samples[1:], commands):
            observer.update(sample, float(command), period)
            assert np.all(np.isfinite(observer.estimate())), (params, period, sample)

    check()
    assert outcomes['refused'] > 0 and outcomes['accepted'] > 0
