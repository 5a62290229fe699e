"""The `mpc` law (issue 10, section 3) ROS-free, with its default back end (the condensed QP
in 20 fin-rate moves, qpOASES hot-started; the sparse OSQP QP is `solver: osqp`): designed
from the model, in closed loop on the NONLINEAR plant with each profile's own stern-plane
actuator (config/vehicles: 0.2374 rad, 0.5 rad/s, 0.1 s lag) applied by the sim's
PlantSimulator, the law seeing the true state every 10 ms (100 Hz zero-order hold, 1 ms RK4
steps), from rest at 0 m to a raw setpoint (a constant
reference). T* is the minimum-time manoeuvre of auv_model/min_time.py on 50 intervals,
computed here.

The solver's time limit is off in these loops (time_limit 0; the iteration limit stays): a
time limit makes the command depend on the machine's load, and these tests assert behaviour,
not timing (benchmarks/mpc_solve_time.py measures the time).

The ratios asserted are the measured settling / T* of this loop with the defaults (h = 0.4 s,
N = 40, 20 moves, Q = diag(1, 10, 0, 0), R = 0.1), 2026-12-16; docs/mpc.md has the sweep
through the lockstep loop (benchmarks/mpc_sweep.py)."""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import osqp
import pytest
import yaml

import fin_loop

from auv_controller_node.laws import LAWS, LawConfigError, make_law
from auv_controller_node.laws import mpc as mpc_module
from auv_controller_node.laws.mpc import MpcLaw, move_blocks
from auv_model import DivingPlaneModel, load_profile
from auv_model.actuator import IDEAL_ACTUATOR, lagged_fin
from auv_model.metrics import settling_time
from auv_model.min_time import minimum_time_manoeuvre
from auv_model.recoverable import RecoverableRegion
from auv_model.reference import Reference
from auv_sim_node.plant import PlantConfig, PlantSimulator, actuator_fields


PERIOD = 0.01                                   # s, 100 Hz command rate
DETERMINISTIC = {'time_limit': 0.0}
# (profile, setpoint m) -> the measured settling time / T* of this loop (module docstring),
# asserted with a margin of 0.1; the goal is 1.5 (docs/mpc.md).
RATIO = {('remus_thesis', 1.0): 1.267, ('remus_thesis', 10.0): 0.948,
         ('remus_min_phase', 1.0): 1.020, ('remus_min_phase', 10.0): 1.286}
# Fallbacks per run: measured 0 in all four (qpOASES never reached its iteration limit).
FALLBACKS = 0
MAX_PITCH = math.radians(30.0)


@lru_cache(maxsize=None)
def vehicle(profile: str) -> DivingPlaneModel:
    return DivingPlaneModel.from_profile(load_profile(profile))


@lru_cache(maxsize=None)
def t_star(profile: str, setpoint: float) -> float:
    model = vehicle(profile)
    return minimum_time_manoeuvre(model, model.actuator, setpoint).T


def simulate(law: MpcLaw, model: DivingPlaneModel, setpoint: float, duration: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, states, commands, applied fin angles) from rest at 0 m towards `setpoint` with the
    profile's actuator in the plant (tests/fin_loop.py)."""
    return fin_loop.simulate(law, model, PlantConfig(**actuator_fields(model.actuator)),
                             setpoint, duration)


@pytest.mark.parametrize('profile, setpoint', sorted(RATIO))
def test_a_setpoint_step_settles_within_1_5_t_star(profile: str, setpoint: float) -> None:
    model = vehicle(profile)
    actuator = model.actuator
    law = make_law('mpc', model, DETERMINISTIC)
    bound = (RATIO[profile, setpoint] + 0.1) * t_star(profile, setpoint)
    t, x, commands, fins = simulate(law, model, setpoint, bound + 5.0)
    z = x[:, 0]
    assert settling_time(t, z, setpoint) <= bound
    assert np.max(np.abs(z[t >= bound] - setpoint)) < 0.02 * setpoint       # and stays
    assert np.max(np.abs(commands)) <= actuator.angle_limit                # never beyond
    assert np.max(np.abs(fins)) <= actuator.angle_limit
    assert np.max(np.abs(np.diff(fins))) <= actuator.rate_limit * PERIOD + 1e-12
    assert np.max(np.abs(x[:, 1])) <= MAX_PITCH + math.radians(1.0)        # soft limit
    assert sum(law.fallbacks.values()) <= FALLBACKS, law.fallbacks


# The fast band (config/mpc_fast_band.yaml: recoverable_margin 0.25; its tightening needs a
# covariance, none here) on the 10 m steps, measured in this loop 2026-12-17: 0.901
# (remus_thesis) and 1.145 (remus_min_phase) T*. Asserted: the goal for the best law
# on the 10 m steps.
FAST_BAND = yaml.safe_load((Path(__file__).resolve().parent.parent / 'config' /
                            'mpc_fast_band.yaml').read_text())['/**/auv_controller'][
                                'ros__parameters']['mpc']
BEST_LAW_GOAL = 1.2


@pytest.mark.parametrize('profile', ['remus_thesis', 'remus_min_phase'])
def test_the_fast_band_settles_a_10_m_step_within_1_2_t_star(profile: str) -> None:
    model = vehicle(profile)
    law = make_law('mpc', model, {**DETERMINISTIC, **FAST_BAND})
    bound = BEST_LAW_GOAL * t_star(profile, 10.0)
    t, x, commands, fins = simulate(law, model, 10.0, bound + 5.0)
    assert settling_time(t, x[:, 0], 10.0) <= bound
    assert np.max(np.abs(x[t >= bound, 0] - 10.0)) < 0.2                     # and stays
    assert np.max(np.abs(commands)) <= model.actuator.angle_limit
    assert np.max(np.abs(fins)) <= model.actuator.angle_limit
    assert np.max(np.abs(np.diff(fins))) <= model.actuator.rate_limit * PERIOD + 1e-12
    assert sum(law.fallbacks.values()) <= FALLBACKS, law.fallbacks


def test_the_fin_model_is_the_sims_fin() -> None:
    """lagged_fin in closed form = PlantSimulator's rate-limited lag over 1 ms substeps, for
    targets inside and beyond the lag's linear range."""
    model = vehicle('remus_thesis')
    act = model.actuator
    for target in (0.01, -0.04, 0.2, -0.2374):
        sim = PlantSimulator(model, (0.0, 0.0, 0.0, 0.0), PlantConfig(**actuator_fields(act)))
        fin = 0.0
        for _ in range(30):
            sim.advance(PERIOD, target)
            fin = lagged_fin(fin, target, PERIOD, act.time_constant, act.rate_limit)
            assert fin == pytest.approx(sim.fin_angle, abs=1e-4)


def test_the_recoverable_band_lies_inside_the_region(any_vehicle: DivingPlaneModel) -> None:
    """The chords of the region's bounds (narrowed by the margin) are inside the interval
    RecoverableRegion gives for every fin angle in the range."""
    law = make_law('mpc', any_vehicle)
    region = RecoverableRegion.from_model(any_vehicle)
    u0, u1, l0, l1 = law.chords
    limit = any_vehicle.actuator.angle_limit
    for fin in np.linspace(-limit, limit, 41):
        lo, hi = region.interval(fin)
        assert lo < l0 + l1 * fin < u0 + u1 * fin < hi


def _forced(status: int, text: str) -> SimpleNamespace:
    return SimpleNamespace(info=SimpleNamespace(status_val=status, status=text, iter=7),
                           x=np.full(1000, np.nan), y=np.zeros(2000))


@pytest.mark.parametrize('failure, reason', [
    ('raise', 'solver_error'),
    (int(osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED), 'time_limit'),
    (int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED), 'max_iterations'),
    (int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE), 'infeasible'),
    (int(osqp.SolverStatus.OSQP_SOLVED), 'non_finite_solution'),
])
def test_a_solver_failure_gives_a_bounded_counted_fallback(
        failure: object, reason: str, monkeypatch: pytest.MonkeyPatch,
        thesis_vehicle: DivingPlaneModel) -> None:
    law = make_law('mpc', thesis_vehicle)
    limit, rate = thesis_vehicle.actuator.angle_limit, thesis_vehicle.actuator.rate_limit

    def solve(**_: object) -> SimpleNamespace:
        if failure == 'raise':
            raise ValueError('forced')
        return _forced(int(failure), 'forced')

    monkeypatch.setattr(law.solver, 'solve', solve)
    rng = np.random.default_rng(3)
    fin = law.fin
    for k in range(50):
        x = rng.uniform(-1.0, 1.0, 4) * [20.0, 1.0, 2.0, 2.0]
        d = law.command(x, Reference(float(rng.uniform(0.0, 20.0))))
        assert math.isfinite(d) and abs(d) <= limit
        assert abs(d - fin) <= rate * thesis_vehicle.actuator.time_constant + 1e-12
        fin = law.fin
    assert law.fallbacks == {reason: 50}


def test_after_a_failure_the_law_solves_again(monkeypatch: pytest.MonkeyPatch,
                                              thesis_vehicle: DivingPlaneModel) -> None:
    law = make_law('mpc', thesis_vehicle, DETERMINISTIC)
    solve = law.solver.solve
    x = np.array([0.99, 0.0, 0.0, 0.0])
    law.command(x, Reference(1.0))
    monkeypatch.setattr(law.solver, 'solve', lambda **_: _forced(
        int(osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED), 'forced'))
    law.command(x, Reference(1.0))
    monkeypatch.setattr(law.solver, 'solve', solve)
    law.command(x, Reference(1.0))
    assert law.fallbacks == {'time_limit': 1} and law.last_status == 'Successful return.'


def test_the_condensed_qp_is_the_sparse_qp(monkeypatch: pytest.MonkeyPatch,
                                           any_vehicle: DivingPlaneModel) -> None:
    """With one move per prediction step (moves = horizon) the condensed qpOASES QP and the
    sparse OSQP QP (eps 1e-9, polished) give the same first move, where the soft constraints
    are inactive (there the two slack formulations coincide). Measured: equal to 1e-12 where
    the fin is at a limit, within 0.9 % (relative) elsewhere (docs/mpc.md, "Not done")."""
    monkeypatch.setitem(mpc_module.OSQP_SETTINGS, 'eps_abs', 1e-9)
    monkeypatch.setitem(mpc_module.OSQP_SETTINGS, 'eps_rel', 1e-9)
    monkeypatch.setitem(mpc_module.OSQP_SETTINGS, 'polishing', True)
    condensed = make_law('mpc', any_vehicle, {**DETERMINISTIC, 'moves': 40})
    sparse = make_law('mpc', any_vehicle, {**DETERMINISTIC, 'solver': 'osqp',
                                           'max_iterations': 100000})
    rng = np.random.default_rng(11)
    starts = [np.array([-1.0, 0.0, 0.0, 0.0, 0.0]), np.array([-0.5, 0.1, 0.05, -0.02, 0.03])]
    starts += [rng.uniform(-1.0, 1.0, 5) * [0.1, 0.02, 0.02, 0.01, 0.01] for _ in range(4)]
    for k, start in enumerate(starts):
        rate = 0.5 if k == 1 else 0.0
        first = condensed._solve(start, rate)
        assert first is not None
        assert first == pytest.approx(sparse._solve(start, rate), rel=0.02, abs=1e-6)
    assert not condensed.fallbacks and not sparse.fallbacks


def test_the_moves_block_the_horizon() -> None:
    assert move_blocks(40, 20) == [1] * 10 + [3] * 10
    assert move_blocks(40, 7) == [1, 1, 1, 9, 9, 9, 10]
    assert move_blocks(10, 40) == [1] * 10
    for horizon, moves in ((40, 1), (33, 5), (200, 17)):
        assert sum(move_blocks(horizon, moves)) == horizon


def test_it_prints_nothing_on_creation(capfd: pytest.CaptureFixture,
                                       thesis_vehicle: DivingPlaneModel) -> None:
    """qpOASES's licence banner (printf on creation) does not reach the node's stdout."""
    make_law('mpc', thesis_vehicle)
    assert capfd.readouterr().out == ''


def test_outside_the_recoverable_region_it_falls_back_to_the_recovering_fin(
        monkeypatch: pytest.MonkeyPatch, thesis_vehicle: DivingPlaneModel) -> None:
    law = make_law('mpc', thesis_vehicle)
    monkeypatch.setattr(law.solver, 'solve', lambda **_: _forced(
        int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE), 'forced'))
    region = RecoverableRegion.from_model(thesis_vehicle)
    x = 2.0 * region.bound * region.left_eigenvector      # far outside the region
    assert region.margin(x, 0.0, law.fin) < 0.0
    expected = region.recovering_fin(x, 0.0, law.fin)
    admissible = law.admissible(expected)         # from the fin angle before the command
    d = law.command(x, Reference(0.0))
    assert d == pytest.approx(admissible) and np.sign(d) == np.sign(expected)
    assert law.fallbacks == {'infeasible': 1}


def test_with_the_ideal_actuator_it_is_an_unbounded_rate_penalised_mpc(
        thesis_vehicle: DivingPlaneModel) -> None:
    """Sensible behaviour, not a refusal: no fin or rate rows, no recoverable band."""
    model = dataclasses.replace(thesis_vehicle, actuator=IDEAL_ACTUATOR)
    law = make_law('mpc', model, DETERMINISTIC)
    assert law.angle_limit is None and law.rate_limit is None and law.chords is None
    d = law.command(np.array([-5.0, 0.0, 0.0, 0.0]), Reference(0.0))
    assert math.isfinite(d) and d != 0.0 and not law.fallbacks
    assert 'no recoverable-region constraint' in law.describe()


@pytest.mark.parametrize('params, named', [
    ({'horizon': 1}, 'mpc.horizon'),
    ({'horizon': 2.5}, 'mpc.horizon'),
    ({'prediction_step': 0.0}, 'mpc.prediction_step'),
    ({'depth_weight': 0.0}, 'mpc.depth_weight'),
    ({'fin_rate_weight': -1.0}, 'mpc.fin_rate_weight'),
    ({'max_pitch': math.nan}, 'mpc.max_pitch'),
    ({'recoverable_margin': 1.0}, 'mpc.recoverable_margin'),
    ({'time_limit': -0.001}, 'mpc.time_limit'),
    ({'solver': 'cplex'}, 'mpc.solver'),
    ({'moves': 0}, 'mpc.moves'),
])
def test_bad_parameters_are_refused_naming_what_is_valid(params: dict, named: str,
                                                         thesis_vehicle: DivingPlaneModel) -> None:
    with pytest.raises(LawConfigError, match=named) as info:
        make_law('mpc', thesis_vehicle, params)
    assert 'must be' in str(info.value)


def test_is_allowed_on_the_non_minimum_phase_vehicle_and_describes_itself(
        thesis_vehicle: DivingPlaneModel) -> None:
    assert not LAWS['mpc'].cancels_zero_dynamics and not LAWS['mpc'].divides_by_cos_pitch
    text = make_law('mpc', thesis_vehicle).describe()
    assert text.startswith('mpc: ') and '\n' not in text and 'recoverable margin' in text


def test_an_overridden_command_moves_the_fin_model(thesis_vehicle: DivingPlaneModel) -> None:
    """`applied` (a supervisor's override) re-propagates the fin model from before the step;
    `reset` sets it."""
    law = make_law('mpc', thesis_vehicle, DETERMINISTIC)
    act = thesis_vehicle.actuator
    law.command(np.array([0.0, 0.0, 0.0, 0.0]), Reference(5.0))
    law.applied(act.angle_limit)
    assert law.fin == pytest.approx(lagged_fin(0.0, act.angle_limit, PERIOD,
                                               act.time_constant, act.rate_limit))
    law.reset(-1.0)
    assert law.fin == -act.angle_limit
