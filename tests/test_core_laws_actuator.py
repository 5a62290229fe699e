"""The chapter-3 and chapter-4 laws with the real stern-plane actuator (issue 10, section 3),
ROS-free: each law reads the fin limit from `model.actuator` and never commands beyond it; the
laws that survive a raw setpoint step settle with the REMUS 100 fin of the profiles (0.2374 rad,
0.5 rad/s, 0.1 s lag); the others are refused for that step by `step_refusal`, with the
measured reason; with the ideal actuator every command is the printed law's, bit for bit.

Closed loop as tests/test_core_cascade.py: the law sees the true state, its command is held for
10 ms (100 Hz zero-order hold) on auv_sim_node.plant.PlantSimulator (1 ms RK4) with the
profile's actuator, from rest at 0 m to the setpoint. Measured (benchmarks/vehicle_law_survey.py,
2 % settling time in s, 1 m / 10 m):
    lqr                          remus_thesis     9.30 / 19.29
    lqr                          remus_min_phase 14.00 / 31.43
    pole_placement               remus_thesis     (refused) / 17.65
    full_state_smc               remus_thesis     (refused) / 17.96
    feedback_linearization       remus_min_phase  (refused) / 32.01
    smc                          remus_min_phase 13.53 / 32.15
    feedback_linearization_smc   remus_min_phase 21.60 / 31.99
    optimal                      remus_min_phase  9.69 / 30.64
    optimal_smc                  remus_min_phase 13.02 / 32.25
    lyapunov_redesign            remus_min_phase 28.86 / 31.98
    inverse_optimal              remus_min_phase 11.36 / 30.87
    robust_optimal_tracking      remus_min_phase 11.02 / 32.06
The bound below is the measured value + 3 s (+ 10 % for 10 m)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auv_controller_node.laws import LAWS, make_law
from auv_controller_node.laws.base import LinearStateFeedback
from auv_controller_node.laws.full_state_smc import FullStateSmcLaw
from auv_controller_node.laws.normal_form_laws import NormalFormLaw
from auv_model import DivingPlaneModel, load_profile
from auv_model.actuator import IDEAL_ACTUATOR
from auv_model.metrics import settling_time
from auv_model.normal_form import lie_derivatives
from auv_model.reference import Reference
from auv_sim_node.plant import PlantConfig, PlantSimulator, actuator_fields

PERIOD = 0.01
PROFILES = ('remus_thesis', 'remus_min_phase')
# Laws designed from chapters 3 and 4 (cascade has its own tests, mpc is another helper's).
THESIS_LAWS = sorted(n for n, cls in LAWS.items()
                     if issubclass(cls, (LinearStateFeedback, NormalFormLaw, FullStateSmcLaw)))

# (law, profile, step m): measured 2 % settling time (s), module docstring.
SURVIVES = {
    ('lqr', 'remus_thesis', 1.0): 9.30, ('lqr', 'remus_thesis', 10.0): 19.29,
    ('lqr', 'remus_min_phase', 1.0): 14.00, ('lqr', 'remus_min_phase', 10.0): 31.43,
    ('pole_placement', 'remus_thesis', 10.0): 17.65,
    ('full_state_smc', 'remus_thesis', 10.0): 17.96,
    ('feedback_linearization', 'remus_min_phase', 10.0): 32.01,
    ('smc', 'remus_min_phase', 1.0): 13.53, ('smc', 'remus_min_phase', 10.0): 32.15,
    ('feedback_linearization_smc', 'remus_min_phase', 1.0): 21.60,
    ('feedback_linearization_smc', 'remus_min_phase', 10.0): 31.99,
    ('optimal', 'remus_min_phase', 1.0): 9.69, ('optimal', 'remus_min_phase', 10.0): 30.64,
    ('optimal_smc', 'remus_min_phase', 1.0): 13.02,
    ('optimal_smc', 'remus_min_phase', 10.0): 32.25,
    ('lyapunov_redesign', 'remus_min_phase', 1.0): 28.86,
    ('lyapunov_redesign', 'remus_min_phase', 10.0): 31.98,
    ('inverse_optimal', 'remus_min_phase', 1.0): 11.36,
    ('inverse_optimal', 'remus_min_phase', 10.0): 30.87,
    ('robust_optimal_tracking', 'remus_min_phase', 1.0): 11.02,
    ('robust_optimal_tracking', 'remus_min_phase', 10.0): 32.06,
}
# (law, profile, step m): what the refusal reports (measured: pitch past 90 deg at 4.53 s and
# 3.95 s on remus_min_phase; a limit cycle of about +-0.5 m around 1 m on remus_thesis; a
# limit cycle of about +-3 cm for feedback_linearization).
REFUSED = {
    ('pole_placement', 'remus_min_phase', 1.0): 'pitch past 90 deg',
    ('pole_placement', 'remus_min_phase', 10.0): 'pitch past 90 deg',
    ('full_state_smc', 'remus_min_phase', 10.0): 'pitch past 90 deg',
    ('pole_placement', 'remus_thesis', 1.0): 'not in the 2 % band',
    ('feedback_linearization', 'remus_min_phase', 1.0): 'not in the 2 % band',
}


def vehicle(profile: str) -> DivingPlaneModel:
    """The profile's model with its own actuator (the REMUS 100 fin on both)."""
    model = DivingPlaneModel.from_profile(load_profile(profile))
    assert math.isfinite(model.actuator.angle_limit)
    return model


def ideal(profile: str) -> DivingPlaneModel:
    return dataclasses.replace(vehicle(profile), actuator=IDEAL_ACTUATOR)


@pytest.mark.parametrize('law_name, profile, step', sorted(SURVIVES))
def test_a_surviving_law_settles_within_the_fin(law_name: str, profile: str,
                                                step: float) -> None:
    model = vehicle(profile)
    law = make_law(law_name, model)
    limit = model.actuator.angle_limit
    bound = SURVIVES[law_name, profile, step] * (1.1 if step > 5.0 else 1.0) + 3.0
    sim = PlantSimulator(model, (0.0, 0.0, 0.0, 0.0), PlantConfig(**actuator_fields(
        model.actuator)))
    depths, commands = [0.0], []
    for _ in range(round((bound + 8.0) / PERIOD)):
        d = law.command(np.array(sim.state), Reference(step))
        commands.append(d)
        sim.advance(PERIOD, d)
        assert sim.lost is None, sim.lost
        depths.append(sim.state[0])
    t = np.arange(len(depths)) * PERIOD
    assert np.max(np.abs(commands)) <= limit                  # never beyond the fin
    assert settling_time(t, np.array(depths), step) <= bound
    assert np.max(np.abs(np.array(depths)[t >= bound] - step)) <= 0.02 * step


@pytest.mark.parametrize('law_name, profile, step', sorted(REFUSED))
def test_a_law_that_does_not_survive_a_step_is_refused_with_the_reason(
        law_name: str, profile: str, step: float) -> None:
    reason = LAWS[law_name].step_refusal(vehicle(profile), step)
    assert reason is not None
    assert REFUSED[law_name, profile, step] in reason
    assert law_name in reason and f'{step:g} m' in reason
    assert '0.2374' in reason                                  # the fin it was measured with


@pytest.mark.parametrize('law_name, profile', [('lqr', 'remus_thesis'),
                                               ('optimal', 'remus_min_phase')])
def test_a_surviving_step_is_not_refused(law_name: str, profile: str) -> None:
    assert LAWS[law_name].step_refusal(vehicle(profile), 1.0) is None
    assert LAWS[law_name].step_refusal(vehicle(profile), -1.0) is None      # symmetric


def test_laws_outside_chapters_3_and_4_refuse_no_step() -> None:
    for law_name in ('neutral', 'cascade'):
        assert not LAWS[law_name].refusal_by_simulation
        assert LAWS[law_name].step_refusal(vehicle('remus_min_phase'), 10.0) is None


@pytest.mark.parametrize('law_name', THESIS_LAWS)
def test_nothing_is_refused_with_the_ideal_actuator(law_name: str) -> None:
    for profile in PROFILES:
        assert LAWS[law_name].step_refusal(ideal(profile), 10.0) is None


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('law_name', THESIS_LAWS)
def test_the_command_never_exceeds_the_fin_limit(law_name: str, profile: str) -> None:
    model = vehicle(profile)
    law = make_law(law_name, model)
    limit = model.actuator.angle_limit
    rng = np.random.default_rng(11)
    for _ in range(300):
        x = rng.uniform(-1.0, 1.0, 4) * [50.0, 1.2, 2.0, 2.0]
        ref = Reference(float(rng.uniform(0.0, 50.0)), float(rng.uniform(-1.0, 1.0)),
                        float(rng.uniform(-0.1, 0.1)))
        assert abs(law.command(x, ref)) <= limit


def _printed_command(law, model: DivingPlaneModel, x: np.ndarray, ref: Reference) -> float:
    """The law as printed (thesis 3.11/3.12, 4.24, 4.3.2), recomputed here from its gains."""
    if isinstance(law, LinearStateFeedback):
        x_eq, d_eq = model.equilibrium(ref.depth)
        return float(d_eq - law.gain @ (x - x_eq))
    if isinstance(law, FullStateSmcLaw):
        x_eq, d_eq = model.equilibrium(ref.depth)
        e = x - x_eq
        sigma = float(law.surface @ e)
        return float(d_eq - law.gain @ e - law.switching_gain
                     * max(-1.0, min(1.0, sigma / law.eps)) / law.surface_input)
    lf_h, lf2_h, lg_lf_h = lie_derivatives(model, x)
    xi = np.array([float(x[0]) - ref.depth, lf_h - ref.rate])
    return (ref.acceleration + law.outer(xi) - lf2_h) / lg_lf_h


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('law_name', THESIS_LAWS)
def test_with_the_ideal_actuator_the_command_is_the_printed_law_bit_for_bit(
        law_name: str, profile: str) -> None:
    """The thesis conditions (docs/results.md) are unchanged: no bound is built and every
    command equals the printed law's recomputed here, exactly (==, not approx)."""
    model = ideal(profile)
    law = make_law(law_name, model)
    assert law.bounded is None
    rng = np.random.default_rng(3)
    for _ in range(200):
        x = rng.uniform(-1.0, 1.0, 4) * [20.0, 1.2, 2.0, 2.0]
        ref = Reference(float(rng.uniform(0.0, 20.0)), float(rng.uniform(-1.0, 1.0)),
                        float(rng.uniform(-0.1, 0.1)))
        assert law.command(x, ref) == _printed_command(law, model, x, ref)


@pytest.mark.parametrize('profile', PROFILES)
def test_near_the_target_the_bounded_linear_law_is_the_printed_one(profile: str) -> None:
    """Unsaturated, the successive-loop form is d = d_eq - F (x - x_eq) (laws.bounded)."""
    model = vehicle(profile)
    law = make_law('lqr', model)
    assert law.bounded.mode == 'cascade'
    rng = np.random.default_rng(7)
    for _ in range(50):
        x = rng.uniform(-1.0, 1.0, 4) * [0.01, 0.002, 0.001, 0.0005]
        ref = Reference(float(rng.uniform(-0.01, 0.01)))
        assert law.command(x, ref) == pytest.approx(_printed_command(law, model, x, ref),
                                                    abs=1e-12)


def test_near_the_target_the_bounded_normal_form_law_is_the_printed_one() -> None:
    model = vehicle('remus_min_phase')
    law = make_law('feedback_linearization', model)
    assert law.bounded.slope == pytest.approx((8.0, 6.0), rel=1e-6)      # [f1, f2]
    rng = np.random.default_rng(9)
    for _ in range(50):
        x = rng.uniform(-1.0, 1.0, 4) * [0.001, 0.0002, 0.0001, 0.0001]
        assert law.command(x, Reference()) == pytest.approx(
            _printed_command(law, model, x, Reference()), abs=1e-9)


def test_the_bounded_linear_law_saturates_only_loops_that_are_stable_alone() -> None:
    """pole_placement on remus_min_phase: its [w, q] loop alone has a pole at +0.661 1/s
    (measured), so the pitch-rate reference is not bounded there (mode 'pitch')."""
    law = make_law('pole_placement', vehicle('remus_min_phase'))
    assert law.bounded.mode == 'pitch'
    assert np.max(np.real(law.bounded.rate_poles)) == pytest.approx(0.661, abs=0.01)
    assert make_law('pole_placement', vehicle('remus_thesis')).bounded.mode == 'cascade'


def test_full_state_smc_switching_term_normalised_to_the_fin() -> None:
    """|S^T B| = 1: the switching amplitude k / |S^T B| in rad of fin, 5.511 rad on
    remus_thesis (measured; 23 times the 0.2374 rad fin), the layer eps / |S^T B| rad."""
    law = make_law('full_state_smc', vehicle('remus_thesis'))
    _, b = law.model.linearize()
    normalised = law.surface / abs(law.surface_input)
    assert abs(float(normalised @ b[:, 0])) == pytest.approx(1.0)
    assert law.switching_amplitude == pytest.approx(law.switching_gain / abs(law.surface_input))
    assert law.switching_amplitude == pytest.approx(5.511, abs=0.001)
    assert law.layer_width_fin == pytest.approx(law.eps / abs(law.surface_input))
    # Inside the layer (and so with the real fin) the loop is the boundary-layer gain.
    np.testing.assert_array_equal(law.bounded.gain, law.boundary_layer_gain())
