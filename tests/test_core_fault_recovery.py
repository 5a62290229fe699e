"""A 2 s silence of the observer in real time with the real fin and noisy sensors (issue 9,
Watchdogs and recovery; issue 10, the recoverable region), ROS-free: the nodes' own objects
(PlantSimulator, EstimatorRunner, ControllerSupervisor, built by auv_tools.core_loop from the
nodes' parameters) driven as the real-time loop drives them, the observer receiving nothing
for 2 s (SIGSTOP) and then the newest sample only (keep-last-1), the controller ticking.

Neutral through the silence (the old behaviour, prediction_ns 0) lets the open-loop unstable
mode (+0.81 1/s) grow e^1.6 ~ 5x and the vehicle leaves the recoverable region before the
estimates come back; the supervisor's prediction through the stale spell
(PREDICTION_HORIZON_NS) keeps it inside (docs/bad_input.md, section 6)."""

from __future__ import annotations

import numpy as np
import pytest

from auv_controller_node.supervisor import PREDICTION_HORIZON_NS, ControllerSupervisor
from auv_model.frames import pitch_quaternion, quaternion_pitch
from auv_tools.core_loop import (CONTROLLER_GROUPS, OBSERVER_GROUPS, SIM_GROUPS, NodeParameters,
                                 build_controller, build_observer, build_sim)

STOP = 2.0                   # s the observer is stopped
WATCHDOG = 0.2               # s: the sim's command_timeout (action neutral)


def run_with_observer_stop(seed: int, t_fault: float, prediction_ns: int,
                           after: float = 8.0) -> tuple[float, str | None]:
    """(the smallest true recoverable margin from the end of the stop on, the plant's
    `lost`) of the default loop (REMUS fin, sensor noise, lqr, 1 m to 0 m) with luenberger from
    depth alone (use_imu false: the observer these cases were measured with)."""
    end = t_fault + STOP + after
    sim = build_sim(NodeParameters('auv_sim', SIM_GROUPS, {
        'lockstep': True, 'end_time': end, 'actuator': 'profile', 'seed': seed,
        'depth_noise_std': 0.02, 'pitch_noise_std': 0.0035, 'pitch_rate_noise_std': 0.0012}))
    runner = build_observer(NodeParameters('auv_observer', OBSERVER_GROUPS,
                                           {'observer': 'luenberger',
                                            'luenberger.use_imu': False})).runner
    sup: ControllerSupervisor = build_controller(NodeParameters(
        'auv_controller', CONTROLLER_GROUPS, {'controller': 'lqr', 'actuator': 'profile'}))
    sup.lockstep, sup.prediction_ns = False, prediction_ns     # as the real-time node
    plant, period_ns = sim.plant, sim.period_ns
    command, commanded_ns, due = 0.0, 0, []
    stop = range(round(t_fault / sim.period), round((t_fault + STOP) / sim.period))
    smallest = np.inf
    for k in range(round(end / sim.period)):
        stamp = k * period_ns
        for value in due:                              # the commands of the last period
            command, commanded_ns = value, stamp
        due = []
        applied = command if stamp - commanded_ns <= WATCHDOG * 1e9 else 0.0
        reading = plant.measure()
        estimates = []
        if k not in stop:
            q = pitch_quaternion(float(reading.pitch))
            for outcome in (runner.on_depth(stamp, float(reading.depth), stamp, False),
                            runner.on_imu(stamp, quaternion_pitch(*q),
                                          float(reading.pitch_rate), stamp, False,
                                          orientation=q),
                            runner.on_fin(stamp, ('stern_plane',), (float(plant.fin_angle),),
                                          stamp, False)):
                estimates += outcome.estimates
        for s, estimate in estimates[-1:]:
            decision = sup.on_state(tuple(estimate), s, stamp)
            if decision.command is not None:
                due.append(decision.command.value)
        decision = sup.on_tick(stamp + period_ns // 2)
        if decision.command is not None:
            due.append(decision.command.value)
        if k >= stop.stop:
            smallest = min(smallest, sup.region.margin(np.array(plant.state), 0.0,
                                                       plant.fin_angle))
        plant.advance(sim.period, applied)
        if plant.lost:
            break
    return smallest, plant.lost


# Three (seed, fault time) cases that neutral loses. Measured (this loop, 2026-12-16): neutral
# lost all three (true margin -0.05, -0.03, -0.32 when the estimates came back); with the
# prediction none is lost, the smallest true margin after the stop 0.26, 0.30, 0.41.
CASES = [(3, 20.0), (4, 20.0), (4, 31.7)]


@pytest.mark.parametrize('seed, t_fault', CASES)
def test_neutral_through_a_2_s_observer_stop_loses_the_vehicle(seed: int, t_fault: float):
    _, lost = run_with_observer_stop(seed, t_fault, 0)
    assert lost is not None


@pytest.mark.parametrize('seed, t_fault', CASES)
def test_the_prediction_through_the_stop_keeps_the_vehicle(seed: int, t_fault: float):
    smallest, lost = run_with_observer_stop(seed, t_fault, PREDICTION_HORIZON_NS)
    assert lost is None
    assert smallest > 0.15          # measured 0.26-0.41


def test_the_prediction_follows_the_nominal_model_and_ends_at_the_horizon():
    sup: ControllerSupervisor = build_controller(NodeParameters(
        'auv_controller', CONTROLLER_GROUPS, {'controller': 'lqr', 'actuator': 'profile'}))
    sup.lockstep = False
    period_ns = sup.period_ns
    x0 = (0.0, 0.01, 0.02, 0.01)
    sup.on_state(x0, 0, 0)
    first = sup.on_tick(sup.stale_ns + period_ns)          # stale: predicted, not neutral
    assert sup.stale and first.command.value != 0.0
    assert sup.counts['predicted_commands'] == 1
    assert 'predicted state' in sup.status().message
    # The prediction is the nominal model's RK4 from the estimate under the commands sent:
    # it differs from the estimate and the command follows the law on it.
    assert not np.allclose(sup._prediction[1], x0)
    late = sup.on_tick(PREDICTION_HORIZON_NS + period_ns)  # past the horizon: neutral
    assert late.command.value == 0.0
    sup.lockstep = True                                    # lockstep: no answer at all
    assert sup.on_tick(PREDICTION_HORIZON_NS + 2 * period_ns).command is None


def test_with_the_ideal_fin_a_stale_tick_stays_neutral():
    sup: ControllerSupervisor = build_controller(NodeParameters(
        'auv_controller', CONTROLLER_GROUPS, {'controller': 'lqr', 'actuator': 'ideal'}))
    sup.lockstep = False
    sup.on_state((0.0, 0.01, 0.02, 0.01), 0, 0)
    decision = sup.on_tick(sup.stale_ns + sup.period_ns)
    assert sup.stale and decision.command.value == 0.0 and not sup.predicts()
