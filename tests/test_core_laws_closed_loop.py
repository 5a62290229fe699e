"""The chapter-4 laws in closed loop with the plant simulator (ROS-free): the law sees the true
state, the plant holds each command for one 10 ms period (100 Hz zero-order hold) and
integrates with 1 ms RK4 steps, no fin limit, lag or noise unless stated (as in the thesis).

Every threshold below was measured with this set-up and carries a margin; the measured values
are given next to it. Thesis figures (35 s, 0.63 %, ...) are not reproducible: the thesis
simulated the dimensionally inconsistent printed laws and gives no initial conditions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

from auv_controller_node.laws import make_law
from auv_controller_node.laws.base import ControlLaw
from auv_model import DivingPlaneModel, load_profile
from auv_model.command import STERN_PLANE_JOINT, check_command
from auv_model.metrics import overshoot_percent, settling_time
from auv_model.normal_form import lie_derivatives
from auv_model.profiles import HYDRODYNAMIC_COEFFICIENTS
from auv_model.reference import Reference
from auv_sim_node.plant import PlantConfig, PlantSimulator

PERIOD = 0.01                       # s, 100 Hz command rate
X0 = (1.0, 0.0, 0.0, 0.0)           # 1 m above the 0 m reference, at rest
BAND = 0.02                         # m, 2 % of the initial error


@dataclass
class Run:
    t: np.ndarray           # s, sample times (len n + 1)
    x: np.ndarray           # states at t (n + 1, 4)
    d: np.ndarray           # commands held over [t_k, t_k+1) (n,)


def simulate(law: ControlLaw, plant: DivingPlaneModel, x0, duration: float,
             config: PlantConfig = PlantConfig(),
             reference: Callable[[float], Reference] = lambda t: Reference(),
             stop_pitch: float = math.inf) -> Run:
    """Sampled loop; stops early once |pitch| > stop_pitch (rad). Each command passes the
    sim's check (auv_model.command): an implausible one is refused and the last one held."""
    sim = PlantSimulator(plant, x0, config)
    steps = round(duration / PERIOD)
    states, commands = [sim.state], []
    held = 0.0
    for k in range(steps):
        d = law.command(np.array(sim.state), reference(k * PERIOD))
        commands.append(d)
        check = check_command([STERN_PLANE_JOINT], [d], config.stern_plane_limit)
        held = held if check.value is None else check.value
        sim.advance(PERIOD, held)
        states.append(sim.state)
        if abs(sim.state[1]) > stop_pitch:
            break
    x = np.array(states)
    return Run(np.arange(len(x)) * PERIOD, x, np.array(commands))


# --- Every normal-form law on the minimum-phase vehicle -------------------------------------

# law: (|z| < 2 cm for t >= T [s], overshoot bound %, |pitch| bound deg). Measured from X0:
#   law                         2 % settling  overshoot  max |pitch|  peak |d|
#   feedback_linearization        2.30 s       0.00 %     42.5 deg     85.8 rad
#   smc                          10.65 s       0.00 %     11.1 deg     10.7 rad
#   feedback_linearization_smc    3.46 s       0.00 %     37.3 deg     96.6 rad
#   optimal                      10.00 s       2.51 %      8.9 deg      3.4 rad
#   optimal_smc                  10.64 s       0.00 %     11.9 deg     14.1 rad
#   lyapunov_redesign             6.63 s       0.00 %     21.7 deg     90.4 rad
#   inverse_optimal               8.07 s      16.27 %     21.3 deg     10.7 rad
#   robust_optimal_tracking       7.00 s       0.00 %     16.9 deg     21.5 rad
# (no fin limit, as in the thesis: a real fin stalls near 0.4 rad).
CONVERGENCE = {
    'feedback_linearization': (3.0, 1.0, 50.0),
    'smc': (12.5, 1.0, 20.0),
    'feedback_linearization_smc': (4.5, 1.0, 45.0),
    'optimal': (12.0, 4.0, 15.0),
    'optimal_smc': (12.5, 1.0, 20.0),
    'lyapunov_redesign': (8.0, 1.0, 30.0),
    'inverse_optimal': (9.5, 18.0, 30.0),
    'robust_optimal_tracking': (8.5, 1.0, 25.0),
}


@pytest.mark.parametrize('name', sorted(CONVERGENCE))
def test_normal_form_law_converges_on_min_phase(name: str,
                                                min_phase_model: DivingPlaneModel) -> None:
    settle, overshoot_bound, pitch_bound = CONVERGENCE[name]
    run = simulate(make_law(name, min_phase_model), min_phase_model, X0, settle + 1.0)
    z = run.x[:, 0]
    assert np.max(np.abs(z[run.t >= settle])) < BAND
    assert settling_time(run.t, z, 0.0) <= settle
    assert overshoot_percent(z, 0.0) <= overshoot_bound
    assert math.degrees(np.max(np.abs(run.x[:, 1]))) < pitch_bound


def test_inverse_optimal_overshoot_is_that_of_s2_s_1(min_phase_model: DivingPlaneModel) -> None:
    """v = -xi1 - xi2 makes depth obey s^2 + s + 1 exactly (zeta = 0.5): overshoot
    exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 %, not the < 0.6 % the thesis reports (4.6.2)."""
    roots = np.roots([1.0, 1.0, 1.0])
    zeta = -np.real(roots[0]) / abs(roots[0])
    expected = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta ** 2))
    run = simulate(make_law('inverse_optimal', min_phase_model), min_phase_model, X0, 5.0)
    assert overshoot_percent(run.x[:, 0], 0.0) == pytest.approx(expected, abs=0.1)


class _Printed429(ControlLaw):
    """(4.29) taken literally: -f1 xi1 - f2 xi2 added to the angle outside 1/(C15 cos)."""

    name = 'printed_4_29'
    summary = 'the dimensionally inconsistent printed form'

    def command(self, x: np.ndarray, reference: Reference) -> float:
        lf_h, lf2_h, lg_lf_h = lie_derivatives(self.model, x)
        return -lf2_h / lg_lf_h - 8.0 * (x[0] - reference.depth) - 6.0 * lf_h


def test_printed_4_29_diverges_on_min_phase(min_phase_model: DivingPlaneModel) -> None:
    """The printed form gives xi2' = B31 cos(x2) (-f1 xi1 - f2 xi2): with B31 < 0 that is
    positive feedback. Measured: depth runs from 1 m to 1.94 m while |pitch| passes 60 deg at
    1.37 s; the divided form (feedback_linearization) settles in 2.3 s."""
    run = simulate(_Printed429(min_phase_model, {}), min_phase_model, X0, 3.0,
                   stop_pitch=math.radians(60))
    assert run.t[-1] < 2.0
    assert run.x[-1, 0] > 1.5


# --- Full-state designs stabilise the non-minimum-phase vehicle -----------------------------

# Measured on remus_thesis from X0: 2 % settling / overshoot / peak |d| / max |pitch|
#   pole_placement  4.78 s  0.00 %  11.0 rad  17.1 deg
#   lqr             7.82 s  4.54 %   1.0 rad  10.3 deg
#   full_state_smc  4.92 s  0.00 %   5.5 rad  16.4 deg
FULL_STATE = {'pole_placement': (5.5, 1.0), 'lqr': (9.0, 6.0), 'full_state_smc': (5.5, 1.0)}


@pytest.mark.parametrize('name', sorted(FULL_STATE))
def test_full_state_law_stabilises_remus_thesis(name: str, thesis_model: DivingPlaneModel) -> None:
    settle, overshoot_bound = FULL_STATE[name]
    run = simulate(make_law(name, thesis_model), thesis_model, X0, settle + 1.0)
    z = run.x[:, 0]
    assert np.max(np.abs(z[run.t >= settle])) < BAND
    assert overshoot_percent(z, 0.0) <= overshoot_bound
    assert math.degrees(np.max(np.abs(run.x[:, 1]))) < 25.0
    assert np.max(np.abs(run.x[-1, 1:])) < 0.01


def test_full_state_smc_stabilises_min_phase_too(min_phase_model: DivingPlaneModel) -> None:
    """It does not rely on the zero dynamics: measured 2 % settling 2.45 s on remus_min_phase."""
    run = simulate(make_law('full_state_smc', min_phase_model), min_phase_model, X0, 4.0)
    assert np.max(np.abs(run.x[run.t >= 3.0, 0])) < BAND


# --- Why the guard exists: every normal-form law on remus_thesis ----------------------------

# Time for |pitch| to pass 60 deg from X0 (measured): feedback_linearization 0.15 s,
# feedback_linearization_smc 0.15 s, lyapunov_redesign 0.16 s, robust_optimal_tracking 0.24 s,
# optimal_smc 0.27 s, inverse_optimal 0.28 s, smc 0.29 s, optimal 0.38 s; depth has moved by
# less than 6 cm by then and the stern plane has reached 800-1600 rad.
@pytest.mark.parametrize('name', sorted(CONVERGENCE))
def test_normal_form_law_loses_pitch_on_remus_thesis(name: str,
                                                     thesis_model: DivingPlaneModel) -> None:
    limit = math.radians(60.0)
    run = simulate(make_law(name, thesis_model), thesis_model, X0, 1.0, stop_pitch=limit)
    assert abs(run.x[-1, 1]) > limit
    assert run.t[-1] < 0.5
    assert np.max(np.abs(run.x[:, 0] - 1.0)) < 0.1       # depth barely moved: it "holds" depth


# --- Robustness: input and parametric uncertainty --------------------------------------------

def _uncertain_plant(seed: int) -> DivingPlaneModel:
    """remus_min_phase with every hydrodynamic coefficient scaled by a factor in [0.8, 1.2]."""
    rng = np.random.default_rng(seed)
    factors = {k: float(rng.uniform(0.8, 1.2)) for k in HYDRODYNAMIC_COEFFICIENTS}
    return DivingPlaneModel.from_profile(load_profile('remus_min_phase').scaled(factors))


ROBUST = {'smc': 12.5, 'optimal_smc': 12.5, 'lyapunov_redesign': 8.0}
SEEDS = (1, 2, 3, 4, 5)


@pytest.mark.parametrize('name', sorted(ROBUST))
def test_robust_laws_converge_under_uncertainty(name: str,
                                                min_phase_model: DivingPlaneModel) -> None:
    """Input uncertainty uniform in +-0.1 rad (redrawn every period) and +-20 % on the
    hydrodynamic coefficients; the law keeps the nominal model. Measured 2 % settling over
    seeds 1-5: smc 10.51-10.83 s, optimal_smc 10.53-10.77 s, lyapunov_redesign 6.60-6.67 s
    (nominal: 10.65, 10.64, 6.63 s); max |pitch| 11.2, 12.0, 22.2 deg."""
    law = make_law(name, min_phase_model)
    settle = ROBUST[name]
    for seed in SEEDS:
        config = PlantConfig(input_uncertainty=0.1, seed=seed)
        run = simulate(law, _uncertain_plant(seed), X0, settle + 1.0, config)
        assert np.max(np.abs(run.x[run.t >= settle, 0])) < BAND, seed
        assert math.degrees(np.max(np.abs(run.x[:, 1]))) < 30.0


# Residual depth error the input uncertainty keeps, from rest at the reference, with the same
# uncertainties, max |z| over 2-6 s, seeds 1-5 (measured): smc 0.38 mm, optimal_smc 0.30 mm,
# lyapunov_redesign 0.14 mm (over 0-10 s, seeds 0-5, for comparison: optimal 1.16 mm,
# feedback_linearization 0.18 mm, inverse_optimal 0.75 mm). The thesis reports "within 4 %"
# for its 0.1 input uncertainty (4.5.2), without saying of what.
RESIDUAL = {'smc': 1.0e-3, 'optimal_smc': 1.0e-3, 'lyapunov_redesign': 5.0e-4}


@pytest.mark.parametrize('name', sorted(RESIDUAL))
def test_input_uncertainty_residual(name: str, min_phase_model: DivingPlaneModel) -> None:
    law = make_law(name, min_phase_model)
    for seed in SEEDS:
        config = PlantConfig(input_uncertainty=0.1, seed=seed)
        run = simulate(law, _uncertain_plant(seed), (0.0, 0.0, 0.0, 0.0), 6.0, config)
        residual = np.max(np.abs(run.x[run.t >= 2.0, 0]))
        assert 0.0 < residual < RESIDUAL[name], (seed, residual)


# --- Tracking a sine (thesis 4.7) ------------------------------------------------------------

AMPLITUDE, SINE_PERIOD = 1.0, 20.0          # m, s
OMEGA = 2.0 * math.pi / SINE_PERIOD


def sine(t: float) -> Reference:
    """r = A sin(w t) with its analytic derivatives."""
    return Reference(AMPLITUDE * math.sin(OMEGA * t), AMPLITUDE * OMEGA * math.cos(OMEGA * t),
                     -AMPLITUDE * OMEGA ** 2 * math.sin(OMEGA * t))


def _tracking_error(run: Run) -> np.ndarray:
    return run.x[:, 0] - AMPLITUDE * np.sin(OMEGA * run.t)


@pytest.mark.parametrize('uncertainty, seed', [(0.0, 0), (0.1, 3)])
def test_robust_optimal_tracking_follows_a_sine(uncertainty: float, seed: int,
                                                min_phase_model: DivingPlaneModel) -> None:
    """From rest at 0 m (e2(0) = -A w): the initial error peaks at 6.2 % of A and is within 1 %
    after 4.1 s; from 15 s to 30 s max |e| / A measured 0.0017 % nominal and 0.018 % with
    0.1 rad input uncertainty (0.58 % / 0.59 % from 5 s), inside the thesis's +-1 %."""
    law = make_law('robust_optimal_tracking', min_phase_model)
    run = simulate(law, min_phase_model, (0.0, 0.0, 0.0, 0.0), 30.0,
                   PlantConfig(input_uncertainty=uncertainty, seed=seed), sine)
    error = np.abs(_tracking_error(run)) / AMPLITUDE
    assert np.max(error[run.t >= 5.0]) < 0.01
    assert np.max(error[run.t >= 15.0]) < 5e-4
    assert math.degrees(np.max(np.abs(run.x[:, 1]))) < 20.0


def test_printed_4_91_without_reference_derivatives_does_not_track(
        min_phase_model: DivingPlaneModel) -> None:
    """(4.91) as printed uses xi2 (not xi2 - r') and no r'': the same law fed r only lags the
    sine by 55 % of A (measured, 15-30 s), far outside the claimed +-1 %."""
    law = make_law('robust_optimal_tracking', min_phase_model)
    run = simulate(law, min_phase_model, (0.0, 0.0, 0.0, 0.0), 30.0,
                   reference=lambda t: Reference(sine(t).depth))
    error = np.abs(_tracking_error(run)) / AMPLITUDE
    assert np.max(error[run.t >= 15.0]) > 0.3
