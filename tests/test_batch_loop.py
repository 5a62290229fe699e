"""auv_tools.batch_loop runs a batch of lockstep runs on arrays and gives each run what
run_core_loop gives it, bit for bit (np.array_equal, no tolerance); run_core_loop gives what the
nodes give (tests/test_core_loop_equivalence.py), so batch == core_loop == nodes. The batch
calls the nodes' own functions on arrays; each is checked here on arrays against its float
path (numpy's sin and cos against math's, the supervisor's fin estimate and recoverable margin,
the wire's pitch, the law, the observer update, the plant's draws)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auv_controller_node.laws import make_law
from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_controller_node.supervisor import fin_after
from auv_model.actuator import IDEAL_ACTUATOR, exact_exp
from auv_model.frames import pitch_quaternion, quaternion_pitch
from auv_model.model import DivingPlaneModel
from auv_model.profiles import load_profile
from auv_model.recoverable import RecoverableRegion
from auv_model.reference import Reference
from auv_observer_node.observers.luenberger import zoh_update
from auv_observer_node.parameters import THESIS_OBSERVER
from auv_sim_node.parameters import THESIS_SIM
from auv_sim_node.plant import PlantConfig, PlantSimulator, fin_step
from auv_tools import batch_loop
from auv_tools.batch_loop import (BatchError, RunParameters, batch_supported, run_batch,
                                  trace_from_core_run)
from auv_tools.core_loop import run_core_loop, wire_pitch

END_TIME = 4.0          # s of vehicle time per run
FIELDS = ('truth', 'estimate', 'fin', 'command', 'reference')
STEP = {'reference.type': 'constant'}      # auv_bag.campaign_spec's `step` scenario
REST = {'initial_state': [0.0, 0.0, 0.0, 0.0]}
# The vehicle's defaults (the profile's fin, sensor noise, luenberger, lqr): eight runs that
# differ in factors, step, seed, noise, input uncertainty and initial state; the fifth is lost
# (2.5 times the pitch moment's heave coefficient Mw: the pitch passes 180 deg).
RUNS = [
    RunParameters({**REST, 'seed': 1}, {}, {**STEP, 'reference.depth': 10.0}),
    RunParameters({**REST, 'seed': 2, 'parameter_uncertainty_percent': 20.0}, {},
                  {**STEP, 'reference.depth': 5.0}),
    RunParameters({**REST, 'seed': 3, 'parameter_scale.Mw': 1.2, 'parameter_scale.Zw': 0.8},
                  {}, {**STEP, 'reference.depth': 1.0}),
    RunParameters({**REST, 'seed': 4, 'input_uncertainty': 0.02}, {},
                  {**STEP, 'reference.depth': -2.0}),
    RunParameters({**REST, 'seed': 5, 'parameter_scale.Mw': 2.5}, {},
                  {**STEP, 'reference.depth': 10.0}),
    RunParameters({'seed': 6, 'initial_state': [3.0, 0.1, 0.05, -0.02]}, {},
                  {**STEP, 'reference.depth': 3.0}),
    RunParameters({**REST, 'seed': 7, 'depth_noise_std': 0.0, 'pitch_noise_std': 0.0,
                   'pitch_rate_noise_std': 0.0}, {}, {**STEP, 'reference.depth': 8.0}),
    RunParameters({**REST, 'seed': 8, 'parameter_uncertainty_percent': 20.0,
                   'input_uncertainty': 0.01}, {}, {**STEP, 'reference.depth': 20.0}),
]
LOST = 4


def single(run: RunParameters, end_time: float = END_TIME) -> batch_loop.BatchTrace:
    setpoint = float(run.controller.get('depth_setpoint', 0.0))
    return trace_from_core_run(run_core_loop(end_time, dict(run.sim), dict(run.observer),
                                             dict(run.controller)), setpoint)


def assert_same(batch: batch_loop.BatchTrace, n: int, one: batch_loop.BatchTrace) -> None:
    np.testing.assert_array_equal(batch.t, one.t)
    for name in FIELDS:
        assert np.array_equal(getattr(batch, name)[n], getattr(one, name)[0],
                              equal_nan=True), (n, name)
    assert batch.lost[n] == one.lost[0]
    assert batch.lost_reason[n] == one.lost_reason[0]
    assert np.array_equal(batch.lost_time[n], one.lost_time[0], equal_nan=True)


@pytest.fixture(scope='module')
def vehicle_batch() -> tuple[batch_loop.BatchTrace, list[batch_loop.BatchTrace]]:
    return run_batch(END_TIME, RUNS), [single(run) for run in RUNS]


def test_batch_equals_core_loop_bit_for_bit(vehicle_batch) -> None:
    batch, singles = vehicle_batch
    assert batch.truth.shape == (len(RUNS), round(END_TIME * 100) + 1, 4)
    for n, one in enumerate(singles):
        assert_same(batch, n, one)
    # All but the lost run stay on the batch's path, the recovering fin included: measured
    # (6 s runs), six of the eight pass below the 0.3 recoverable margin (the supervisor's
    # recovering fin, recoveries 1-4 each), runs 3 and 6 keep 0.31 and 0.60. The lost
    # vehicle's pitch passes 180 deg, and the luenberger with the imu (the default) follows
    # it out of the plausible range (measured: at 3.82 s): that run is re-run one at a time.
    assert batch.rerun.tolist() == [n == LOST for n in range(len(RUNS))], batch.rerun_reason
    assert batch.rerun_reason[LOST].startswith('estimate implausible')
    assert batch.lost.tolist() == [n == LOST for n in range(len(RUNS))]


DEPTH_ONLY = {'luenberger.use_imu': False}      # the thesis's observer, y = z (3.21)


@pytest.fixture(scope='module')
def depth_only_batch() -> batch_loop.BatchTrace:
    """Runs 0 and LOST with luenberger from depth alone, whose estimate stays plausible while
    the vehicle is lost, so the batch's own lost path runs (and equals the core loop's)."""
    runs = [run._replace(observer=DEPTH_ONLY) for run in (RUNS[0], RUNS[LOST])]
    batch = run_batch(END_TIME, runs)
    for n, run in enumerate(runs):
        assert_same(batch, n, single(run))
    return batch


def test_a_lost_run_is_flagged_frozen_and_kept(depth_only_batch) -> None:
    batch, lost = depth_only_batch, 1          # the lost run's index in this batch
    assert not batch.rerun.any(), batch.rerun_reason
    assert batch.lost.tolist() == [False, True]
    assert batch.lost_reason[lost].startswith('pitch ')
    lost_at = int(round(batch.lost_time[lost] / 0.01))
    assert 0 < lost_at < batch.t.size - 1            # measured: lost at 3.48 s
    frozen = batch.truth[lost, lost_at:]
    assert np.all(frozen == frozen[0]) and np.all(batch.fin[lost, lost_at:]
                                                  == batch.fin[lost, lost_at])
    assert np.all(np.isfinite(batch.truth)) and np.all(np.isfinite(batch.command))


def test_thesis_conditions_fallback_and_a_rerun() -> None:
    """The thesis's ideal fin without noise (no recoverable region, the printed law);
    pole_placement whose lost run leaves the envelope (fallback lqr, on arrays); the same run
    with fallback full_state_smc (not vectorised): re-run one at a time."""
    thesis = [RunParameters({**THESIS_SIM, 'initial_state': [1.0, 0.0, 0.0, 0.0]},
                            dict(THESIS_OBSERVER), dict(THESIS_CONTROLLER)),
              RunParameters({**THESIS_SIM, 'parameter_scale.Mq': 1.3}, dict(THESIS_OBSERVER),
                            {**THESIS_CONTROLLER, 'depth_setpoint': 2.0})]
    batch = run_batch(2.0, thesis)
    for n, run in enumerate(thesis):
        assert_same(batch, n, single(run, 2.0))
    assert not batch.rerun.any()
    lost = {**REST, 'seed': 5, 'parameter_scale.Mw': 2.5}
    for fallback, rerun in (('lqr', False), ('full_state_smc', True)):
        law = {'controller': 'pole_placement', 'fallback_controller': fallback, **STEP}
        # from depth alone: with the imu the estimate leaves the plausible range first
        runs = [RunParameters({**REST, 'seed': 1}, DEPTH_ONLY, {**law, 'reference.depth': 2.0}),
                RunParameters(lost, DEPTH_ONLY, {**law, 'reference.depth': 10.0})]
        batch = run_batch(END_TIME, runs)
        for n, run in enumerate(runs):
            assert_same(batch, n, single(run))
        assert batch.rerun.tolist() == [False, rerun]
    # measured: the second leaves the envelope at 2.85 s (2.73 s without the margin's doubt)
    assert batch.rerun_reason[1].startswith('envelope fallback at t = 2.85')


@pytest.mark.parametrize('controller, observer, reference, fin_input', [
    ('cascade', 'luenberger', 'setpoint', 'applied'),
    ('full_state_smc', 'luenberger', 'setpoint', 'applied'),
    ('mpc', 'luenberger', 'setpoint', 'applied'),
    ('lqr', 'kalman', 'setpoint', 'applied'),
    ('lqr', 'luenberger', 'feasible', 'applied'),
    ('lqr', 'luenberger', 'setpoint', 'command'),
])
def test_not_vectorised_is_refused(controller, observer, reference, fin_input) -> None:
    assert not batch_supported(controller, observer, reference, fin_input)
    with pytest.raises(BatchError):
        run_batch(0.05, [RunParameters(
            {}, {'observer': observer, 'fin_input': fin_input},
            {'controller': controller, 'reference.type': reference})])


def test_supported_and_shared_parameters() -> None:
    assert batch_supported('lqr', 'luenberger', 'constant')
    assert batch_supported('pole_placement', 'luenberger')
    with pytest.raises(BatchError):      # the runs of a batch share the law's parameters
        run_batch(0.05, [RunParameters(), RunParameters({}, {}, {'lqr.r': 2.0})])


# --- the functions the batch calls on arrays against their float path ----------------------

def test_elementwise_pieces_are_the_scalar_ones() -> None:
    rng = np.random.default_rng(11)
    n = 3000
    profile = load_profile('remus_thesis')
    model = DivingPlaneModel.from_profile(profile)
    region = RecoverableRegion.from_model(model)
    x = rng.normal(size=(n, 4)) * [5.0, 0.6, 0.5, 0.3]
    fin = rng.uniform(-0.3, 0.3, n)
    command = rng.uniform(-0.4, 0.4, n)
    depth = rng.uniform(-20.0, 20.0, n)
    # eq. 3.2 on arrays (numpy's sin and cos are math's) and the fin's substep
    derivatives = np.array(model.derivatives(*x.T, fin)).T
    assert np.array_equal(derivatives, [model.derivatives(*row, d) for row, d in zip(x, fin)])
    for max_change in (0.0005, math.inf):
        stepped = fin_step(fin, command, 0.99, max_change)
        assert np.array_equal(stepped, [fin_step(float(f), float(c), 0.99, max_change)
                                        for f, c in zip(fin, command)])
    # the supervisor's fin estimate (over 0.01 s and over 0.1 s: at the rate limit, the lag
    # after the ramp (measured: 1.5 % of these with dt 0.01 s, 14 % with 0.1 s), the lag alone
    # or the fin already there) and recoverable margin (also beyond the angle limit, and
    # unrecoverable states: 5 x the state), the wire's pitch
    fins = np.concatenate([fin, command[:50], [0.5, -0.5]])
    commands = np.concatenate([command, command[:50], [0.4, 0.4]])
    for dt in (0.01, 0.1):
        assert np.array_equal(fin_after(fins, commands, region.actuator, dt), [
            fin_after(f, c, region.actuator, dt) for f, c in zip(fins, commands)])
    big = np.concatenate([x, 5.0 * x[:100]])
    fins, depths = np.concatenate([fin, 2.0 * fin[:100]]), np.concatenate([depth, depth[:100]])
    margins = region.margin(big, depths, fins)
    assert np.array_equal(margins, [region.margin(r, d, f)
                                    for r, d, f in zip(big, depths, fins)])
    assert np.any(margins < 0.0) and np.any(margins > 0.5)
    assert np.array_equal(region.recovering_fin(big, depths, fins), [
        region.recovering_fin(r, d, f) for r, d, f in zip(big, depths, fins)])
    # numpy's exp for the screened decisions (batch_loop._SCREEN 1e-9): measured at most
    # 7.1e-15 from the exact margins here
    assert np.max(np.abs(region.margin(big, depths, fins, np.exp) - margins)) < 1e-13
    values = np.concatenate([rng.normal(size=200), np.full(50, -0.1)])
    assert np.array_equal(exact_exp(values), [math.exp(v) for v in values])
    pitch = x[:, 1] * 5.0
    assert np.array_equal(quaternion_pitch(*pitch_quaternion(pitch)),
                          [wire_pitch(p) for p in pitch])
    # the laws (fin-bounded and the thesis's printed one) and the observer's update
    rate = np.where(rng.random(n) < 0.5, 0.0, rng.normal(0.0, 0.5, n))
    for law_model in (model, dataclasses.replace(model, actuator=IDEAL_ACTUATOR)):
        for name in ('lqr', 'pole_placement'):
            law = make_law(name, law_model, {})
            assert np.array_equal(law.command_batch(x, depth, rate), [
                law.command(r, Reference(d, v)) for r, d, v in zip(x, depth, rate)]), name
    phi, gamma = rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
    assert np.array_equal(zoh_update(phi, gamma, x, fin, depth), [
        zoh_update(phi, gamma, r, f, d) for r, f, d in zip(x, fin, depth)])
    # a plant's draws ahead are its draws one at a time
    config = PlantConfig(input_uncertainty=0.01, depth_noise_std=0.02, seed=9)
    ahead, measured, advanced = (PlantSimulator(model, [0.0] * 4, config) for _ in range(3))
    noise, uncertainty = ahead.draws(50)
    assert np.array_equal([measured.measure().depth for _ in range(50)], 0.0 + 0.02 * noise[:, 0])
    disturbances = []
    for _ in range(49):
        advanced.advance(0.01, 0.0)
        disturbances.append(advanced.disturbance)
    assert np.array_equal(disturbances, uncertainty)
