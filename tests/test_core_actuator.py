"""The stern-plane actuator of the sim (issue 10): angle limit, first-order lag and rate limit
in the plant (property tests, hypothesis seeded by tests/conftest.py), the unchanged arithmetic
without a rate limit, the sim's `actuator` parameter (ROS-free refusals), and one lockstep run
through the sim node with `actuator: profile` (marked ros)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_model.actuator import IDEAL_ACTUATOR, ActuatorSpec
from auv_model.integrate import rk4_step, substeps
from auv_model.model import DivingPlaneModel
from auv_model.plausibility import PlausibleRange
from auv_model.profiles import load_profile
from auv_sim_node.parameters import (ACTUATOR_TUNABLES, PLANT_TUNABLES, SIM_PARAMETERS,
                                     actuator_refusal)
from auv_sim_node.plant import PlantConfig, PlantSimulator, actuator_fields

PERIOD = 0.01                      # s, the suite's 100 Hz
REMUS_100_FIN = ActuatorSpec(angle_limit=0.2374, rate_limit=0.5, time_constant=0.1)
# No plausibility bound: these tests are about the fin, the vehicle must not be frozen as lost.
UNBOUNDED = PlausibleRange(math.inf, math.inf, math.inf, math.inf, math.inf)
# A test bench: a vehicle that does not move (every A.2 coefficient 0), so that the fin's
# properties are checked over long holds without the open-loop-unstable vehicle being lost.
BENCH = DivingPlaneModel(u=0.0, A31=0.0, A32=0.0, B31=0.0, A41=0.0, A42=0.0, B41=0.0)
REL = 1e-9                         # relative slack for sums of substeps in floating point

FINS = st.fixed_dictionaries({
    'stern_plane_limit': st.sampled_from([0.2374, 0.4, 1.0]),
    'fin_time_constant': st.sampled_from([0.0, 0.05, 0.1, 0.5]),
    'fin_rate_limit': st.sampled_from([0.1, 0.5, 2.0, 50.0]),
    'integration_step': st.sampled_from([0.001, 0.003, 0.01]),
})
COMMANDS = st.lists(st.one_of(st.floats(-1.0, 1.0), st.sampled_from([-1.0, 1.0, 0.0])),
                    min_size=1, max_size=80)


def plant_with(model: DivingPlaneModel, **fin: float) -> PlantSimulator:
    return PlantSimulator(model, [0.0, 0.0, 0.0, 0.0], PlantConfig(**fin), UNBOUNDED)


def bench(**fin: float) -> PlantSimulator:
    return plant_with(BENCH, **fin)


# --- the fin in the plant ---------------------------------------------------------------------

@settings(max_examples=120)
@given(fin=FINS, commands=COMMANDS, period=st.sampled_from([PERIOD, 0.0037, 0.05]))
def test_the_fin_never_passes_its_angle_limit_nor_its_rate_limit(
        fin: dict, commands: list[float], period: float) -> None:
    plant = bench(**fin)
    limit, rate = fin['stern_plane_limit'], fin['fin_rate_limit']
    for command in commands:
        before = plant.fin_angle
        plant.advance(period, command)
        assert plant.lost is None
        assert abs(plant.fin_angle) <= limit
        assert abs(plant.fin_angle - before) <= rate * period * (1.0 + REL)
        target = max(-limit, min(limit, command))
        # It moves toward the clipped command and never past it.
        assert min(before, target) <= plant.fin_angle <= max(before, target)


@settings(max_examples=60)
@given(fin=FINS, command=st.floats(-1.0, 1.0), start=st.floats(-1.0, 1.0))
def test_the_fin_converges_to_a_held_command(fin: dict, command: float, start: float) -> None:
    """From wherever a first command took it, the fin reaches a held command: at the rate
    limit over at most 2 * limit, then within the lag's decay (30 time constants: e^-30)."""
    plant = bench(**{**fin, 'integration_step': PERIOD})      # long holds: 10 ms substeps
    limit, rate, tau = (fin['stern_plane_limit'], fin['fin_rate_limit'],
                        fin['fin_time_constant'])
    plant.advance(1.0, start)
    settle = 2.0 * limit / rate + 30.0 * tau + PERIOD
    plant.advance(settle, command)
    target = max(-limit, min(limit, command))
    assert plant.lost is None
    assert plant.fin_angle == pytest.approx(target, abs=1e-9 * max(1.0, limit))
    if tau == 0.0:                     # no lag: the rate-limited fin lands on the target
        assert plant.fin_angle == target


def test_without_a_lag_the_fin_moves_at_the_rate_limit(thesis_model: DivingPlaneModel) -> None:
    plant = plant_with(thesis_model, stern_plane_limit=0.2374, fin_rate_limit=0.5)
    angles = []
    for _ in range(60):
        plant.advance(PERIOD, 1.0)
        angles.append(plant.fin_angle)
    expected = np.minimum(0.5 * PERIOD * np.arange(1, 61), 0.2374)
    np.testing.assert_allclose(angles, expected, rtol=0.0, atol=1e-12)
    assert angles[-1] == 0.2374


def test_with_a_lag_the_rate_limit_binds_first_then_the_lag(
        thesis_model: DivingPlaneModel) -> None:
    """REMUS 100 fin from 0 to the limit: the lag asks for 0.2374/0.1 = 2.4 rad/s at first
    (the rate limit, 0.5 rad/s, moves it), and once the error is below rate * tau = 0.05 rad
    the lag alone: the error decays by exp(-period / tau) per period."""
    plant = plant_with(thesis_model, **actuator_fields(REMUS_100_FIN))
    plant.advance(PERIOD, 1.0)
    assert plant.fin_angle == pytest.approx(0.5 * PERIOD, rel=REL)
    while 0.2374 - plant.fin_angle > 0.5 * 0.1:
        plant.advance(PERIOD, 1.0)
    error = 0.2374 - plant.fin_angle
    plant.advance(PERIOD, 1.0)
    assert 0.2374 - plant.fin_angle == pytest.approx(error * math.exp(-PERIOD / 0.1), rel=1e-9)


def _old_advance(model: DivingPlaneModel, state, fin: float, period: float, command: float,
                 cfg: PlantConfig):
    """The plant's fin and integration as they were before the rate limit (a copy of the
    expression, no input uncertainty): the reference of the bit-for-bit test."""
    target = max(-cfg.stern_plane_limit, min(cfg.stern_plane_limit, command)) \
        if cfg.stern_plane_limit > 0.0 else command
    steps, h = substeps(period, cfg.integration_step)
    decay = math.exp(-h / cfg.fin_time_constant) if cfg.fin_time_constant > 0.0 else 0.0
    for _ in range(steps):
        fin = target + (fin - target) * decay
        state = rk4_step(model.derivatives, state, fin, h)
    return state, fin


@pytest.mark.parametrize('limit, tau', [(0.0, 0.0), (0.2374, 0.0), (0.2374, 0.1), (0.0, 0.3)])
def test_without_a_rate_limit_the_arithmetic_is_unchanged(
        limit: float, tau: float, thesis_model: DivingPlaneModel) -> None:
    cfg = PlantConfig(stern_plane_limit=limit, fin_time_constant=tau)
    plant = PlantSimulator(thesis_model, [1.0, 0.0, 0.0, 0.0], cfg, UNBOUNDED)
    state, fin = plant.state, plant.fin_angle
    rng = np.random.default_rng(7)
    for command in rng.uniform(-0.6, 0.6, 150):
        plant.advance(PERIOD, float(command))
        state, fin = _old_advance(thesis_model, state, fin, PERIOD, float(command), cfg)
        assert (plant.state, plant.fin_angle) == (state, fin)      # bit for bit


def test_the_rate_limit_is_a_plant_tunable_with_a_parameter() -> None:
    assert 'fin_rate_limit' in PLANT_TUNABLES and PlantConfig().fin_rate_limit == 0.0
    specs = {spec.name: spec for spec in SIM_PARAMETERS}
    assert specs['fin_rate_limit'].default == 0.0 and not specs['fin_rate_limit'].read_only
    # The vehicle's real fin by default (issue 10, section 1); the explicit fin values stay 0
    # (with `profile` a non-zero one is refused), `ideal` is the thesis's fin.
    assert specs['actuator'].default == 'profile' and specs['actuator'].read_only


# --- the sim's `actuator` parameter, ROS-free --------------------------------------------------

NO_FIN = {name: 0.0 for name in ACTUATOR_TUNABLES}


def test_actuator_fields_map_a_spec_onto_the_plant() -> None:
    assert actuator_fields(REMUS_100_FIN) == {
        'stern_plane_limit': 0.2374, 'fin_time_constant': 0.1, 'fin_rate_limit': 0.5}
    assert actuator_fields(IDEAL_ACTUATOR) == NO_FIN
    assert set(actuator_fields(IDEAL_ACTUATOR)) == set(ACTUATOR_TUNABLES)


def test_actuator_profile_is_accepted_for_a_profile_with_a_fin() -> None:
    assert actuator_refusal('profile', 'remus_thesis', REMUS_100_FIN, NO_FIN) is None
    assert actuator_refusal('ideal', 'remus_thesis', REMUS_100_FIN,
                            {**NO_FIN, 'stern_plane_limit': 0.3}) is None
    assert actuator_refusal('ideal', 'plain', IDEAL_ACTUATOR, NO_FIN) is None


def test_actuator_profile_with_an_explicit_fin_value_names_both() -> None:
    reason = actuator_refusal('profile', 'remus_thesis', REMUS_100_FIN,
                              {**NO_FIN, 'stern_plane_limit': 0.3, 'fin_rate_limit': 2.0})
    assert reason is not None
    assert "actuator = 'profile' and stern_plane_limit = 0.3, fin_rate_limit = 2" in reason
    assert 'angle limit 0.2374 rad, rate limit 0.5 rad/s, lag 0.1 s' in reason


def test_actuator_profile_without_a_section_and_an_unknown_mode_are_refused() -> None:
    reason = actuator_refusal('profile', 'plain', IDEAL_ACTUATOR, NO_FIN)
    assert reason is not None and 'plain has no actuator section' in reason
    reason = actuator_refusal('real', 'remus_thesis', REMUS_100_FIN, NO_FIN)
    assert reason == "actuator = 'real': must be ideal or profile"


# --- through the sim node, in lockstep --------------------------------------------------------

@pytest.mark.ros
def test_with_actuator_profile_the_published_fin_respects_the_profile(tmp_path: Path) -> None:
    """The command jumps between +1 and -1 rad every 1.5 s; the published stern_plane (the
    applied angle) stays within 0.2374 rad and moves at most 0.5 rad/s * 10 ms per sample,
    and it does reach the limit. Explicit fin values with `actuator: profile` are refused at
    start-up and at run time, naming both; so is a profile without an actuator section."""
    # ROS only here: the rest of this file runs without it (-m "not ros").
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState
    from auv_ros.messages import SUITE_QOS, stamp_to_ns, stern_plane_message
    from auv_ros.ros_params import ConfigurationError
    from auv_sim_node.node import SimNode
    from auv_tools.inprocess import lockstep_sim, loop, overrides
    from auv_tools.monitor import LoopMonitor

    class BangBang(LoopMonitor):
        """Answers every depth sample with +-1 rad, switching every 150 samples."""

        def __init__(self, **kwargs) -> None:
            super().__init__(name='bang_bang', **kwargs)
            self.publisher = self.create_publisher(JointState, 'stern_plane_cmd', SUITE_QOS)
            self.create_subscription(PointStamped, 'depth', self._answer, SUITE_QOS)

        def _answer(self, msg) -> None:
            stamp = stamp_to_ns(msg.header.stamp)
            command = 1.0 if (round(stamp / 1e7) // 150) % 2 == 0 else -1.0
            self.publisher.publish(stern_plane_message(command, stamp))

    duration = 3.0
    with loop() as harness:
        commander = harness.add(BangBang)
        sim = lockstep_sim(harness, duration, actuator='profile')
        harness.spin_until(lambda: sim.schedule.finished
                           and commander.latest_truth_time() >= duration
                           and max(commander.fin.values, default=-1) >= round(duration * 1e9))
        assert sim.plant.lost is None and sim.schedule.misses == 0
        assert sim.saturated > 0                  # +-1 rad saturated to the profile's limit
        client = AsyncParameterClient(harness.add(LoopMonitor, name='client'), 'auv_sim')
        assert client.wait_for_services(timeout_sec=10.0)

        def set_one(name: str, value: float):
            future = client.set_parameters([Parameter(name, value=value)])
            harness.spin_until(future.done)
            return future.result().results[0]
        result = set_one('stern_plane_limit', 0.5)
        assert not result.successful
        assert "actuator = 'profile' and stern_plane_limit = 0.5" in result.reason
        assert set_one('fin_rate_limit', 0.0).successful          # 0 changes nothing
        assert set_one('depth_noise_std', 0.0).successful         # nor does another tunable
        assert (sim.plant.config.stern_plane_limit, sim.plant.config.fin_rate_limit,
                sim.plant.config.fin_time_constant) == (0.2374, 0.5, 0.1)
        with pytest.raises(ConfigurationError, match="and fin_time_constant = 0.2: the "
                                                     "profile remus_thesis states the fin"):
            harness.add(SimNode, parameter_overrides=overrides(
                {'actuator': 'profile', 'fin_time_constant': 0.2}))
        document = yaml.safe_load(load_profile_text('remus_thesis'))
        del document['actuator']
        document['profile'] = 'no_fin'
        plain = tmp_path / 'no_fin.yaml'
        plain.write_text(yaml.safe_dump(document))
        with pytest.raises(ConfigurationError, match='no_fin has no actuator section'):
            harness.add(SimNode, parameter_overrides=overrides(
                {'actuator': 'profile', 'vehicle_profile': str(plain)}))
    stamps, fin = commander.fin.arrays()
    order = np.argsort(stamps)
    stamps, fin = stamps[order], fin[order, 0]
    assert len(stamps) == round(duration / PERIOD) + 1
    assert np.all(np.diff(stamps) == round(PERIOD * 1e9))
    assert np.all(np.abs(fin) <= 0.2374)
    assert np.max(np.abs(np.diff(fin))) <= 0.5 * PERIOD * (1.0 + REL)
    # It did go to both limits and turn (the test can fail: an ideal fin jumps by 2 rad).
    assert fin.max() == pytest.approx(0.2374, abs=1e-5)
    assert fin.min() == pytest.approx(-0.2374, abs=1e-3)


def load_profile_text(name: str) -> str:
    """The shipped profile file's text (config/vehicles)."""
    assert load_profile(name).actuator == REMUS_100_FIN
    return (Path(__file__).resolve().parent.parent / 'config' / 'vehicles'
            / f'{name}.yaml').read_text()
