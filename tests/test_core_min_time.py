"""The minimum-time manoeuvre (auv_model/min_time.py, issue 10 section 4): the solver reproduces
a double integrator's bang-bang time, and on both REMUS profiles with the REMUS 100 fin it
solves 1, 5 and 10 m steps within every bound, the optimal command flown by an independent RK4
with the sim's actuator law ends at rest in the band, and T* converges under grid refinement.

Tolerances are measured (docs/control_laws.md, "The minimum-time bound"); no timing is
asserted."""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import casadi as ca
import numpy as np
import pytest

from auv_model import DivingPlaneModel, load_profile
from auv_model.actuator import IDEAL_ACTUATOR, ActuatorSpec
from auv_model.min_time import (DEFAULT_BAND, DEFAULT_MAX_PITCH, MinTimeResult, OdeProblem,
                                minimum_time_manoeuvre, refined_manoeuvre, solve_min_time)

REMUS_FIN = ActuatorSpec(0.2374, 0.5, 0.1)   # Prestero 2001; 0.5 rad/s assumed; Fossen's lag
PROFILES = ('remus_thesis', 'remus_min_phase')
STEPS = (1.0, 5.0, 10.0)
INTERVALS = 50                # grids of 50, 100, 200 intervals
# Relative change of T* from 100 to 200 intervals: measured at most 1.65e-3 (remus_min_phase,
# 5 m); the threshold leaves a factor of 3.
CONVERGED = 5e-3
# Bounds hold on the grid to IPOPT's bound relaxation (1e-8 relative) and tolerance (1e-9).
ON_BOUND = 1e-6
# The optimum ends on the band's edge, so a flight of it is compared with the band widened by
# REPLAY or OPEN_LOOP. Measured: IPOPT's bound relaxation leaves the solver's final depth up to
# 1.2e-7 m outside the band; flown from the solver's state 2 s before the end, the flight ends
# within 2e-8 m of it and is at most 2.3e-7 m outside after the 2 s hold; flown from rest,
# through the unstable mode, it stays within 1.6e-5 of the solver's states.
REPLAY = 1e-6
OPEN_LOOP = 1e-4
HOLD = 2.0                    # s, the fin held at the equilibrium angle after T*


@lru_cache(maxsize=None)
def _model(profile: str) -> DivingPlaneModel:
    return dataclasses.replace(DivingPlaneModel.from_profile(load_profile(profile)),
                               actuator=REMUS_FIN)


@lru_cache(maxsize=None)
def _grids(profile: str, step: float) -> tuple[MinTimeResult, ...]:
    """The manoeuvre on 50, 100 and 200 intervals (solved once per session)."""
    return tuple(refined_manoeuvre(_model(profile), REMUS_FIN, step, intervals=INTERVALS))


# --- A case checked by hand: the double integrator ------------------------------------------

def _double_integrator(distance: float, a_max: float) -> OdeProblem:
    """p'' = a, |a| <= a_max, from rest at 0 to rest at `distance`."""
    return OdeProblem(rhs=lambda x, u: ca.vertcat(x[1], u[0]), x0=[0.0, 0.0],
                      u_lower=[-a_max], u_upper=[a_max], x_lower=[-ca.inf] * 2,
                      x_upper=[ca.inf] * 2, xf_lower=[distance, 0.0],
                      xf_upper=[distance, 0.0])


def _solve_double_integrator(distance: float, a_max: float, intervals: int) -> float:
    guess_x = np.zeros((intervals + 1, 2))
    guess_x[:, 0] = np.linspace(0.0, distance, intervals + 1)
    solution = solve_min_time(_double_integrator(distance, a_max), intervals, 1.0, guess_x,
                              np.zeros((intervals, 1)))
    assert solution.success, solution.status
    if intervals % 2 == 0:    # bang-bang: full acceleration, then full deceleration
        assert np.all(np.abs(np.abs(solution.u) - a_max) < 1e-6 * a_max), solution.u
    return solution.T


@pytest.mark.parametrize('distance, a_max', [(1.0, 1.0), (3.0, 0.5), (10.0, 0.2)])
def test_double_integrator_even_grid_reproduces_the_bang_bang_time(distance, a_max):
    """With an even N the switch at T*/2 lies on the grid and RK4 is exact for p'' = a: the
    solver must give T* = 2 sqrt(d / a_max) (measured: relative error <= 2.5e-8)."""
    exact = 2.0 * math.sqrt(distance / a_max)
    assert _solve_double_integrator(distance, a_max, 20) == pytest.approx(exact, rel=1e-6)


def test_double_integrator_odd_grids_converge_to_the_bang_bang_time():
    """With an odd N the switch falls inside an interval: T* is above the exact time and the
    gap shrinks as 1/N^2 (measured ratios 3.83, 3.91, 3.95 per doubling)."""
    exact = 2.0 * math.sqrt(3.0 / 0.5)
    errors = [_solve_double_integrator(3.0, 0.5, n) / exact - 1.0 for n in (21, 41, 81, 161)]
    assert all(e > 0.0 for e in errors), errors
    assert all(coarse / fine > 3.5 for coarse, fine in zip(errors, errors[1:])), errors
    assert errors[-1] < 5e-5


# --- The REMUS manoeuvres -------------------------------------------------------------------

@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('step', STEPS)
def test_manoeuvre_solves_and_respects_every_bound_on_the_grid(profile, step):
    limit, rate, tau = REMUS_FIN.angle_limit, REMUS_FIN.rate_limit, REMUS_FIN.time_constant
    x_eq, d_eq = _model(profile).equilibrium(step)
    for result in _grids(profile, step):
        assert result.success, (result.intervals, result.status)
        assert result.T > 0.0
        assert np.array_equal(result.states[0], np.zeros(4)) and result.fin[0] == 0.0
        assert np.max(np.abs(result.states[:, 1])) <= DEFAULT_MAX_PITCH + ON_BOUND
        assert np.max(np.abs(result.fin)) <= limit + ON_BOUND
        assert np.max(np.abs(result.fin_rate)) <= rate + ON_BOUND
        # The command that drives the lag, at both ends of every interval.
        assert np.max(np.abs(result.fin_command)) <= limit + ON_BOUND
        assert np.max(np.abs(result.fin[1:] + tau * result.fin_rate)) <= limit + ON_BOUND
        # Ends at rest in the band, fin at the equilibrium angle.
        assert abs(result.states[-1, 0] - step) <= DEFAULT_BAND * step + ON_BOUND
        assert np.allclose(result.states[-1, 1:], x_eq[1:], atol=ON_BOUND)
        assert result.fin[-1] == pytest.approx(d_eq, abs=ON_BOUND)


def _derivatives(model: DivingPlaneModel, actuator: ActuatorSpec, x: np.ndarray,
                 command: float) -> np.ndarray:
    """Thesis eq. 3.2 with the sim's actuator: a rate-limited first-order lag toward the
    clipped command (written out here, independent of auv_sim_node and auv_model.min_time)."""
    z, theta, w, q, fin = x
    del z
    target = min(max(command, -actuator.angle_limit), actuator.angle_limit)
    fin_rate = min(max((target - fin) / actuator.time_constant, -actuator.rate_limit),
                   actuator.rate_limit)
    return np.array([w * math.cos(theta) - model.u * math.sin(theta), q,
                     model.A31 * w + model.A32 * q + model.B31 * fin,
                     model.A41 * w + model.A42 * q + model.B41 * fin, fin_rate])


def _rk4(model: DivingPlaneModel, x: np.ndarray, command, t: float, h: float) -> np.ndarray:
    """One RK4 step with the command a function of time."""
    k1 = _derivatives(model, REMUS_FIN, x, command(t))
    k2 = _derivatives(model, REMUS_FIN, x + 0.5 * h * k1, command(t + 0.5 * h))
    k3 = _derivatives(model, REMUS_FIN, x + 0.5 * h * k2, command(t + 0.5 * h))
    k4 = _derivatives(model, REMUS_FIN, x + h * k3, command(t + h))
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _fly(model: DivingPlaneModel, result: MinTimeResult, first: int = 0, last: int | None = None,
         per_interval: int = 10, path: list | None = None) -> np.ndarray:
    """Fly the optimal command from the solver's state at node `first` to node `last` (the end
    by default): in interval k the command is fin_command[k] ramping at fin_rate[k]. Returns
    the states [z, theta, w, q, fin] at the nodes first..last (every RK4 step's appended to
    `path` if given)."""
    last = result.intervals if last is None else last
    x = np.append(result.states[first], result.fin[first])
    nodes = [x]
    h = result.T / result.intervals / per_interval
    for k in range(first, last):
        start = result.t[k]

        def command(t: float, k: int = k, start: float = start) -> float:
            return float(result.fin_command[k] + result.fin_rate[k] * (t - start))

        for i in range(per_interval):
            x = _rk4(model, x, command, start + i * h, h)
            if path is not None:
                path.append(x)
        nodes.append(x)
    return np.array(nodes)


def _hold(model: DivingPlaneModel, result: MinTimeResult, x: np.ndarray) -> np.ndarray:
    """States over HOLD s from x with the final (equilibrium) fin angle commanded."""
    held = []
    for i in range(int(HOLD / 0.01)):
        x = _rk4(model, x, lambda t: float(result.fin[-1]), result.T + i * 0.01, 0.01)
        held.append(x)
    return np.array(held)


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('step', STEPS)
def test_every_interval_is_a_flight_of_the_optimal_command(profile, step):
    """Each shooting interval, flown by an independent RK4 (10 steps per interval) with the
    sim's actuator law from the solver's node, lands on the next node: measured defects
    <= 7.7e-8 (remus_min_phase, 10 m)."""
    model, result = _model(profile), _grids(profile, step)[-1]
    solver = np.column_stack([result.states, result.fin])
    defects = [np.max(np.abs(_fly(model, result, k, k + 1)[-1] - solver[k + 1]))
               for k in range(result.intervals)]
    assert max(defects) < 1e-6, max(defects)


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('step', STEPS)
def test_the_last_seconds_flown_end_at_rest_in_the_band_and_stay(profile, step):
    """The last 2 s of the optimal command, flown from the solver's state, end at rest within
    the band (widened by REPLAY: the optimum lies on its edge), and the vehicle stays in it
    with the fin held at the equilibrium angle for HOLD s."""
    model, result = _model(profile), _grids(profile, step)[-1]
    first = result.intervals - math.ceil(2.0 / (result.T / result.intervals))
    nodes = _fly(model, result, first)
    band = DEFAULT_BAND * step + REPLAY
    assert abs(nodes[-1, 0] - step) <= band
    assert np.max(np.abs(nodes[-1, 1:4])) < 1e-5
    assert np.max(np.abs(_hold(model, result, nodes[-1])[:, 0] - step)) <= band


# Flown open loop from rest, an error e grows as e exp(0.81 T*) through the unstable mode:
# 3e2 (1 m) and 2e4 (5 m) on remus_thesis, 2e3 (1 m) on remus_min_phase, but 9e5 to 3e8 on the
# other steps, where the 1e-8-level defects grow to millimetres and metres: there the optimal
# trajectory, like any trajectory of this unstable vehicle, can only be flown with feedback.
@pytest.mark.parametrize('profile, step', [('remus_thesis', 1.0), ('remus_thesis', 5.0),
                                           ('remus_min_phase', 1.0)])
def test_the_optimal_command_flown_open_loop_from_rest_ends_at_rest_in_the_band(profile, step):
    """Measured: the flight stays within 1.6e-5 of the solver's states."""
    model, result = _model(profile), _grids(profile, step)[-1]
    path: list = []
    nodes = _fly(model, result, path=path)
    assert np.max(np.abs(nodes[:, :4] - result.states)) < OPEN_LOOP
    assert abs(nodes[-1, 0] - step) <= DEFAULT_BAND * step + OPEN_LOOP
    assert np.max(np.abs(nodes[-1, 1:4])) < OPEN_LOOP
    # Between the nodes too, the pitch stays within the limit and the fin within its own.
    flown = np.array(path)
    assert np.max(np.abs(flown[:, 1])) <= DEFAULT_MAX_PITCH + OPEN_LOOP
    assert np.max(np.abs(flown[:, 4])) <= REMUS_FIN.angle_limit + ON_BOUND


def test_command_at_is_the_ramp_that_drives_the_lag():
    result = _grids('remus_thesis', 1.0)[0]
    k = result.intervals // 3
    mid = 0.5 * (result.t[k] + result.t[k + 1])
    expected = (result.fin[k] + result.fin_rate[k] * (mid - result.t[k])
                + REMUS_FIN.time_constant * result.fin_rate[k])
    assert result.command_at(mid) == pytest.approx(expected, abs=1e-12)
    assert result.command_at(result.T + 1.0) == result.fin[-1]


@pytest.mark.parametrize('profile', PROFILES)
def test_t_star_grows_with_the_step(profile):
    times = [_grids(profile, step)[-1].T for step in STEPS]
    assert times == sorted(times) and len(set(times)) == len(times), times


@pytest.mark.parametrize('profile', PROFILES)
@pytest.mark.parametrize('step', STEPS)
def test_grid_refinement_converges(profile, step):
    times = [result.T for result in _grids(profile, step)]
    assert [r.intervals for r in _grids(profile, step)] == [50, 100, 200]
    assert abs(times[-1] - times[-2]) / times[-1] < CONVERGED, times
    # The change shrinks with each refinement.
    assert abs(times[-1] - times[-2]) < abs(times[-2] - times[-3]), times


def test_a_faster_actuator_gives_a_shorter_manoeuvre():
    """The lag only removes fin motions, and so does the rate limit: on one grid
    T*(lag, rate limit) >= T*(rate limit) >= T*(angle limit only)."""
    model = _model('remus_thesis')
    lagged, rated, angle_only = (
        minimum_time_manoeuvre(model, actuator, 1.0, intervals=INTERVALS).T
        for actuator in (REMUS_FIN, dataclasses.replace(REMUS_FIN, time_constant=0.0),
                         ActuatorSpec(angle_limit=REMUS_FIN.angle_limit)))
    assert lagged >= rated - 1e-6 and rated >= angle_only - 1e-6
    assert lagged > angle_only


def test_refuses_an_unbounded_fin_and_a_zero_step():
    model = _model('remus_thesis')
    with pytest.raises(ValueError, match='finite fin angle limit'):
        minimum_time_manoeuvre(model, IDEAL_ACTUATOR, 1.0)
    with pytest.raises(ValueError, match='non-zero'):
        minimum_time_manoeuvre(model, REMUS_FIN, 0.0)


def test_cli_prints_t_star_per_grid(capsys):
    from auv_model.min_time import main
    assert main(['--step', '1', '--profile', 'remus_thesis', '--intervals', '20',
                 '--refinements', '1']) == 0
    out = capsys.readouterr().out
    assert 'time_constant=0.1' in out       # the profile's actuator
    assert 'N =   20: T* = ' in out and 'N =   40: T* = ' in out
