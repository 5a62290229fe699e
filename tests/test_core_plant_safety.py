"""The sim's plausibility guards without ROS: the command check (implausible before saturated),
the plant refusing a command it cannot integrate, and the lost vehicle (the plant freezes at
its last plausible state, so nothing it reports is non-finite or out of bound)."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_model.command import check_command
from auv_model.model import DivingPlaneModel
from auv_model.plausibility import COMMAND_BOUND, PlausibleRange
from auv_model.profiles import DEFAULT_MAX_DEPTH
from auv_sim_node.plant import PlantConfig, PlantSimulator, state_outside

PERIOD = 0.01                    # s, the suite's 100 Hz
# Bounds of the tests' own (tighter than the profile's, so a state leaves them in a few
# periods); the default bounds are checked separately.
BOUNDS = PlausibleRange(depth=100.0, heave_velocity=20.0, pitch_rate=20.0)
REJECTIONS = {'wrong_joint_name', 'no_position', 'not_finite', 'implausible'}


def within(bounds: PlausibleRange, state) -> bool:
    z, theta, w, q = state
    return (all(math.isfinite(v) for v in state) and abs(z) <= bounds.depth
            and abs(theta) <= bounds.pitch and abs(w) <= bounds.heave_velocity
            and abs(q) <= bounds.pitch_rate)


# --- the command check ------------------------------------------------------------------------

@pytest.mark.parametrize('position, reason', [
    (1e308, 'implausible'), (-1e308, 'implausible'), (COMMAND_BOUND * (1 + 1e-12), 'implausible'),
    (math.inf, 'not_finite'), (math.nan, 'not_finite'),
])
@pytest.mark.parametrize('limit', [0.0, 0.2374])
def test_a_command_beyond_the_bound_is_refused_not_saturated(position: float, reason: str,
                                                             limit: float) -> None:
    result = check_command(['stern_plane'], [position], limit)
    assert result.value is None and result.rejected == reason and not result.saturated


def test_within_the_bound_a_fin_limit_still_saturates() -> None:
    result = check_command(['stern_plane'], [-COMMAND_BOUND], 0.2374)
    assert result.rejected is None and result.saturated and result.value == -0.2374
    assert check_command(['stern_plane'], [COMMAND_BOUND], 0.0).value == COMMAND_BOUND


def test_the_bound_is_a_parameter() -> None:
    assert check_command(['stern_plane'], [5.0], 0.0, bound=4.0).rejected == 'implausible'
    assert check_command(['stern_plane'], [4.0], 0.0, bound=4.0).value == 4.0


@settings(max_examples=300)
@given(names=st.lists(st.sampled_from(['stern_plane', 'rudder', '']), max_size=3),
       positions=st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=3),
       limit=st.sampled_from([0.0, 0.2374, 1.5708]))
def test_whatever_passes_the_check_is_finite_and_bounded(names, positions, limit) -> None:
    result = check_command(names, positions, limit)
    if result.rejected is None:
        assert math.isfinite(result.value) and abs(result.value) <= COMMAND_BOUND
        assert limit == 0.0 or abs(result.value) <= limit
    else:
        assert result.value is None and result.rejected in REJECTIONS


# --- the plant refuses what it cannot integrate ---------------------------------------------

@pytest.mark.parametrize('command', [1e308, -1e308, math.inf, -math.inf, math.nan, 1000.5])
def test_the_plant_refuses_a_non_finite_or_implausible_command(
        command: float, thesis_model: DivingPlaneModel) -> None:
    plant = PlantSimulator(thesis_model, [1.0, 0.0, 0.0, 0.0], PlantConfig(), BOUNDS)
    with pytest.raises(ValueError, match='refused'):
        plant.advance(PERIOD, command)
    assert plant.state == (1.0, 0.0, 0.0, 0.0) and plant.fin_angle == 0.0
    assert plant.lost is None
    plant.advance(PERIOD, 0.1)                      # and it goes on with a valid one
    assert plant.state != (1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('period', [math.nan, math.inf, -0.01])
def test_the_plant_refuses_a_period_it_cannot_integrate(
        period: float, thesis_model: DivingPlaneModel) -> None:
    plant = PlantSimulator(thesis_model, [1.0, 0.0, 0.0, 0.0], PlantConfig())
    with pytest.raises(ValueError, match='period'):
        plant.advance(period, 0.0)


def test_an_implausible_initial_state_is_refused(thesis_model: DivingPlaneModel) -> None:
    with pytest.raises(ValueError, match='depth 150 m beyond'):
        PlantSimulator(thesis_model, [150.0, 0.0, 0.0, 0.0], PlantConfig(), BOUNDS)


def test_the_default_bounds_are_the_models_speed_and_the_default_rated_depth(
        thesis_model: DivingPlaneModel) -> None:
    assert PlantSimulator(thesis_model, [0.0] * 4, PlantConfig()).bounds == \
        PlausibleRange.for_vehicle(thesis_model.u, DEFAULT_MAX_DEPTH)


def test_the_fin_never_passes_the_bound_with_input_uncertainty(
        thesis_model: DivingPlaneModel) -> None:
    plant = PlantSimulator(thesis_model, [0.0] * 4, PlantConfig(input_uncertainty=1.0, seed=3),
                           BOUNDS)
    for _ in range(5):
        plant.advance(1e-4, COMMAND_BOUND)         # short periods: not lost yet
        assert abs(plant.fin_angle) <= COMMAND_BOUND
    assert plant.fin_angle == COMMAND_BOUND        # 1000 + a positive draw, clipped


# --- the lost vehicle ---------------------------------------------------------------------------

def test_state_outside_names_the_bound_it_leaves() -> None:
    assert state_outside(BOUNDS, [1.0, 0.1, 0.2, 0.3]) is None
    assert state_outside(BOUNDS, [-100.5, 0.0, 0.0, 0.0]) == 'depth -100.5 m beyond +-100 m'
    assert state_outside(BOUNDS, [0.0, 3.2, 0.0, 0.0]) == 'pitch 3.2 rad beyond +-3.14159 rad'
    assert state_outside(BOUNDS, [0.0, 0.0, 21.0, 0.0]) == \
        'heave velocity 21 m/s beyond +-20 m/s'
    assert state_outside(BOUNDS, [0.0, 0.0, 0.0, math.nan]) == \
        'pitch rate nan rad/s beyond +-20 rad/s'


def test_a_lost_vehicle_freezes_at_its_last_plausible_state(
        thesis_model: DivingPlaneModel) -> None:
    plant = PlantSimulator(thesis_model, [1.0, 0.0, 0.0, 0.0], PlantConfig(), BOUNDS)
    previous = plant.state, plant.fin_angle
    steps = 0
    while plant.lost is None:
        previous = plant.state, plant.fin_angle
        plant.advance(PERIOD, 900.0)               # a plausible command no vehicle survives
        steps += 1
        assert steps < 100
    # Measured: the pitch rate passes 20 rad/s in the 4th period (0.04 s) at 900 rad.
    assert plant.lost.startswith('pitch rate') and 'beyond +-20 rad/s' in plant.lost
    assert (plant.state, plant.fin_angle) == previous
    assert within(BOUNDS, plant.state)
    for command in (0.0, -900.0, 900.0):           # it integrates no more
        plant.advance(PERIOD, command)
        assert (plant.state, plant.fin_angle) == previous
    reading = plant.measure()
    assert (reading.depth, reading.pitch, reading.pitch_rate) == (
        previous[0][0], previous[0][1], previous[0][3])


def test_a_failing_integration_makes_the_vehicle_lost(thesis_model: DivingPlaneModel) -> None:
    """Without bounds (a study of the bare model) 1e308 reaches the integration: the float
    overflow or math.cos(inf) it causes is a lost vehicle, not an exception."""
    unbounded = PlausibleRange(math.inf, math.inf, math.inf, math.inf)
    plant = PlantSimulator(thesis_model, [1.0, 0.0, 0.0, 0.0], PlantConfig(), unbounded)
    for _ in range(20):
        plant.advance(PERIOD, 1e308)
    assert plant.lost is not None
    assert all(math.isfinite(v) for v in plant.state)


@settings(max_examples=60)
@given(commands=st.lists(st.one_of(st.floats(-COMMAND_BOUND, COMMAND_BOUND),
                                   st.sampled_from([1e308, -math.inf, math.nan, 1e4])),
                         min_size=1, max_size=60),
       limit=st.sampled_from([0.0, 0.2374]))
def test_no_command_sequence_makes_the_plant_report_an_implausible_state(
        commands, limit, thesis_model: DivingPlaneModel) -> None:
    plant = PlantSimulator(thesis_model, [1.0, 0.0, 0.0, 0.0],
                           PlantConfig(stern_plane_limit=limit), BOUNDS)
    for command in commands:
        refused = not (math.isfinite(command) and abs(command) <= COMMAND_BOUND)
        try:
            plant.advance(PERIOD, command)
        except ValueError:
            assert refused
        else:
            assert not refused
        assert within(BOUNDS, plant.state)
        assert abs(plant.fin_angle) <= (limit or COMMAND_BOUND)


def test_input_uncertainty_set_back_to_zero_leaves_no_bias(thesis_model: DivingPlaneModel
                                                           ) -> None:
    """Set at run time and back to 0 (as `ros2 param set` does), the input uncertainty stops:
    the last draw must not stay on the fin as a constant bias. Found by the DDS fuzz (issue
    9): a kept draw of 0.119 rad held the vehicle 0.85 m off its setpoint for good."""
    plant = PlantSimulator(thesis_model, [0.0, 0.0, 0.0, 0.0], PlantConfig(seed=3))
    plant.config = dataclasses.replace(plant.config, input_uncertainty=0.2)
    for _ in range(5):
        plant.advance(0.01, 0.05)
    assert plant.disturbance != 0.0 and plant.fin_angle != 0.05
    plant.config = dataclasses.replace(plant.config, input_uncertainty=0.0)
    plant.advance(0.01, 0.05)
    assert plant.disturbance == 0.0 and plant.fin_angle == 0.05
