"""The nodes' defaults are the vehicle's (issue 10, section 1): the profile's real stern plane
on the sim and the controller, and sensor noise at the `kalman` observer's levels, seeded. The
thesis's conditions (ideal fin, no noise) are one parameter set away (THESIS_SIM,
THESIS_CONTROLLER, config/thesis_conditions.yaml), and every campaign states the conditions it
depends on: its runs get the same node parameters whichever the defaults are."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from auv_bag.campaign import loop_spec
from auv_bag.campaign_spec import load_campaign
from auv_controller_node import parameters as controller_parameters
from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_model.params import declared_parameters, defaults
from auv_observer_node import parameters as observer_parameters
from auv_observer_node.parameters import THESIS_OBSERVER
from auv_observer_node.observers.kalman import KalmanObserver
from auv_sim_node import parameters as sim_parameters
from auv_sim_node.parameters import NOISE_PARAMETERS, SENSOR_NOISE, THESIS_SIM
from auv_sim_node.plant import PlantConfig
from auv_tools.core_loop import CoreLoopError, run_core_loop
from auv_tools.run import LoopSpec
from test_config_files import flatten         # the params-file tree as dotted names

ROOT = Path(__file__).resolve().parent.parent
CAMPAIGNS = ROOT / 'config' / 'campaigns'
NODES = {'sim': ('auv_sim', sim_parameters.PARAMETER_GROUPS),
         'observer': ('auv_observer', observer_parameters.PARAMETER_GROUPS),
         'controller': ('auv_controller', controller_parameters.PARAMETER_GROUPS)}
# The defaults each node had before issue 10 made them the vehicle's: the thesis's.
THESIS_DEFAULTS = {'sim': THESIS_SIM, 'observer': THESIS_OBSERVER,
                   'controller': THESIS_CONTROLLER}
REMUS_100_ANGLE_LIMIT = 0.2374        # rad, Prestero (config/vehicles/*.yaml)
REMUS_100_RATE_LIMIT = 0.5            # rad/s, the profiles' stated assumption
PERIOD = 0.01                         # s, the default sensor rate of 100 Hz
DURATION = 20.0                       # s of vehicle time of the default runs


def node_values(spec: LoopSpec, role: str, default_overrides: dict) -> dict:
    """Every parameter the role's node runs with in `spec`: its declared defaults (with
    `default_overrides` in their place), then its params file, then its `-p` parameters (the
    order ROS applies them in)."""
    node, groups = NODES[role]
    values = {**{name: s.default for name, s in declared_parameters(groups).items()},
              **default_overrides}
    params_file = spec.params_file(role)
    if params_file:
        document = yaml.safe_load(Path(params_file).read_text())
        values.update(flatten(document.get(f'/**/{node}', {}).get('ros__parameters', {})))
    values.update(spec.node_parameters(role, audience=1))
    return values


def test_the_defaults_are_the_real_fin_and_the_kalman_noise_levels() -> None:
    sim = defaults(sim_parameters.SIM_PARAMETERS)
    controller = defaults(controller_parameters.CONTROLLER_NODE_PARAMETERS)
    assert sim['actuator'] == controller['actuator'] == 'profile'
    kalman = defaults(KalmanObserver.parameters)
    assert {name: sim[name] for name in NOISE_PARAMETERS} == SENSOR_NOISE \
        == {name: kalman[name] for name in NOISE_PARAMETERS}
    # docs/observers.md, "Sensor noise levels": 0.02 m, 0.0035 rad, 0.0012 rad/s.
    assert SENSOR_NOISE == {'depth_noise_std': 0.02, 'pitch_noise_std': 0.0035,
                            'pitch_rate_noise_std': 0.0012}
    assert sim['seed'] == 0 and sim['input_uncertainty'] == 0.0


def test_the_thesis_conditions_are_the_plant_defaults_and_the_ideal_fin() -> None:
    """THESIS_SIM restores exactly what the ROS-free PlantConfig (the thesis model) has: no
    noise; the ideal fin from stern_plane_limit, fin_time_constant, fin_rate_limit at 0."""
    plant = PlantConfig()
    assert THESIS_SIM == {'actuator': 'ideal',
                          **{name: getattr(plant, name) for name in NOISE_PARAMETERS}}
    assert all(getattr(plant, name) == 0.0 for name in NOISE_PARAMETERS)
    assert THESIS_CONTROLLER == {'actuator': 'ideal'}
    sim = defaults(sim_parameters.SIM_PARAMETERS)
    # Every other sim parameter that is a plant field keeps the plant's (thesis) default.
    for field in dataclasses.fields(PlantConfig):
        if field.name in sim and field.name not in THESIS_SIM:
            assert sim[field.name] == getattr(plant, field.name), field.name


def test_thesis_conditions_file_is_generated_from_the_constants() -> None:
    from auv_tools.reference_tables import THESIS_CONDITIONS, thesis_conditions_file
    text = (ROOT / THESIS_CONDITIONS).read_text()
    assert text == thesis_conditions_file()
    document = yaml.safe_load(text)
    assert {node: flatten(section['ros__parameters']) for node, section in document.items()} \
        == {'/**/auv_sim': THESIS_SIM, '/**/auv_observer': THESIS_OBSERVER,
            '/**/auv_controller': THESIS_CONTROLLER}


def monte_carlo_campaign(path) -> bool:
    """A `monte_carlo:` campaign (auv_bag montecarlo, auv_tools.montecarlo.spec), not groups."""
    return 'monte_carlo' in (yaml.safe_load(path.read_text()) or {})


def campaign_runs() -> list[tuple[str, object]]:
    return [(path.stem, run) for path in sorted(CAMPAIGNS.glob('*.yaml'))
            if not monte_carlo_campaign(path) for run in load_campaign(path)[1]]


def test_the_monte_carlo_campaigns_run_the_real_fin_with_noise() -> None:
    """Every `monte_carlo:` file loads, and states the REMUS fin on the sim and the
    controller and the sensor noise (docs/robustness.md)."""
    from auv_tools.montecarlo.spec import load_spec

    paths = [path for path in sorted(CAMPAIGNS.glob('*.yaml')) if monte_carlo_campaign(path)]
    assert {path.stem for path in paths} >= {'robustness', 'robustness_smc_lqr'}
    for path in paths:
        block = yaml.safe_load(path.read_text())['monte_carlo']
        assert load_spec(path).total > 0
        assert block['sim']['actuator'] == block['controller']['actuator'] == 'profile', path
        assert block['noise'] in ('on', True), path


RUNS = campaign_runs()


def test_every_campaign_is_read() -> None:
    names = {name for name, _ in RUNS}
    assert {'thesis', 'smoke', 'vehicle', 'vehicle_smoke'} <= names
    assert len(RUNS) > 500          # 506 when written (vehicle: 486)


@pytest.mark.parametrize('role', ['sim', 'controller'])
def test_campaign_runs_get_the_same_parameters_under_the_old_and_new_defaults(
        role: str) -> None:
    """Each run of each campaign states the fin and the noise it depends on: its node
    parameters are the same under the thesis's defaults (as before issue 10) and under the
    vehicle's (now), so docs/results.md and docs/vehicle_results.md stay what they were.
    Measured before and after the change of defaults (/tmp comparison of all 1518 node
    parameter sets): identical for the sim and the controller of every run."""
    differing = []
    for campaign, run in RUNS:
        spec = loop_spec(run)
        if role not in spec.roles:
            continue
        old = node_values(spec, role, THESIS_DEFAULTS[role])
        new = node_values(spec, role, {})
        if old != new:
            differing.append((campaign, run.name, {k: (old[k], new[k]) for k in old
                                                   if old[k] != new[k]}))
    assert not differing, differing[:3]


def test_the_thesis_campaigns_run_in_the_thesis_conditions() -> None:
    """thesis.yaml and smoke.yaml: the ideal fin on sim and controller, no noise (except the
    group that states its own noise and fin limit)."""
    for campaign, run in RUNS:
        if campaign not in ('thesis', 'smoke'):
            continue
        spec = loop_spec(run)
        sim, controller = node_values(spec, 'sim', {}), node_values(spec, 'controller', {})
        assert sim['actuator'] == controller['actuator'] == 'ideal', run.name
        if 'noise' not in run.scenario:
            assert all(sim[name] == 0.0 for name in NOISE_PARAMETERS), run.name
            assert sim['stern_plane_limit'] == 0.0, run.name
        if 'observer' in spec.roles:
            # the thesis's eps, stated where an HGO runs (the default eps is now designed)
            old, new = (node_values(spec, 'observer', d) for d in (THESIS_OBSERVER, {}))
            group = f"{new['observer']}."
            assert {k: v for k, v in old.items() if k.startswith(group)} \
                == {k: v for k, v in new.items() if k.startswith(group)}, run.name


def test_the_vehicle_campaigns_run_the_real_fin_with_stated_noise() -> None:
    for campaign, run in RUNS:
        if not campaign.startswith('vehicle'):
            continue
        spec = loop_spec(run)
        sim, controller = node_values(spec, 'sim', {}), node_values(spec, 'controller', {})
        assert sim['actuator'] == controller['actuator'] == 'profile', run.name
        noise = {name: sim[name] for name in NOISE_PARAMETERS}
        expected = SENSOR_NOISE if 'noisy' in run.scenario else dict.fromkeys(noise, 0.0)
        assert noise == expected, run.name
        assert set(NOISE_PARAMETERS) <= set(run.sim), run.name       # stated, not defaulted


def _profile_without_actuator(tmp_path: Path) -> Path:
    document = yaml.safe_load((ROOT / 'config' / 'vehicles' / 'remus_thesis.yaml')
                              .read_text())
    del document['actuator']
    document['profile'] = 'users_vehicle'
    path = tmp_path / 'users_vehicle.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


def test_a_profile_without_an_actuator_is_refused_by_default_with_the_way_out(
        tmp_path: Path) -> None:
    """With the default `actuator: profile` a user's profile without an actuator section is
    refused (not silently run with an ideal fin, which no vehicle has), by the sim and by the
    controller, each saying to set `actuator: ideal`; with it the loop runs."""
    plain = str(_profile_without_actuator(tmp_path))
    with pytest.raises(CoreLoopError) as refused:
        run_core_loop(0.1, sim={'vehicle_profile': plain})
    assert refused.value.node == 'auv_sim'
    assert 'users_vehicle has no actuator section' in str(refused.value)
    assert "actuator = 'ideal'" in str(refused.value)
    with pytest.raises(CoreLoopError) as refused:
        run_core_loop(0.1, sim={'vehicle_profile': plain, 'actuator': 'ideal'},
                      observer={'vehicle_profile': plain},
                      controller={'vehicle_profile': plain})
    assert refused.value.node == 'auv_controller'
    assert "actuator = 'ideal'" in str(refused.value)
    run = run_core_loop(0.1, sim={'vehicle_profile': plain, 'actuator': 'ideal'},
                        observer={'vehicle_profile': plain},
                        controller={'vehicle_profile': plain, 'actuator': 'ideal'})
    assert run.vehicle_lost is None and len(run.truth.values) == 11


def _check_default_run(stamps: np.ndarray, truth: np.ndarray, fin: np.ndarray,
                       depth_error: np.ndarray) -> None:
    """A default run: the REMUS 100 fin applied, noisy depth, back to the 0 m setpoint."""
    t = stamps * 1e-9
    assert np.all(np.abs(fin) <= REMUS_100_ANGLE_LIMIT)      # measured max 0.201 rad
    # The fin moves at its rate limit at the start (measured: 0.5 rad/s exactly); ideal: the
    # first command's jump.
    rate = np.max(np.abs(np.diff(fin))) / PERIOD
    assert rate <= REMUS_100_RATE_LIMIT * (1.0 + 1e-9)
    assert rate == pytest.approx(REMUS_100_RATE_LIMIT, rel=1e-6)
    # The depth sensor's error: std 0.0202 m measured over 20 s (0.02 m set); ideal: 0.
    assert 0.015 < np.std(depth_error) < 0.025
    # From x0 = [1 m, 0, 0, 0] to the 0 m setpoint (LQR + Luenberger with the imu): measured
    # |z| <= 0.0032 m over 15-20 s, rms 0.0026 m (the sensor noise through the observer and
    # the law). From depth alone (luenberger.use_imu false): 0.073 m and 0.039 m.
    assert np.max(np.abs(truth[t >= 15.0, 0])) < 0.01
    assert np.sqrt(np.mean(truth[t >= 15.0, 0] ** 2)) < 0.008


def test_the_core_loop_with_defaults_only_has_the_real_fin_and_noise() -> None:
    run = run_core_loop(DURATION)
    assert run.vehicle_lost is None and run.sim_misses == 0
    stamps, truth = run.truth.arrays()
    _, fin = run.fin.arrays()
    depth_stamps, depth = run.depth.arrays()
    error = depth[:, 0] - np.array([run.truth.values[s][0] for s in depth_stamps])
    _check_default_run(stamps, truth, fin[:, 0], error)


@pytest.mark.ros
def test_the_nodes_started_with_defaults_only_have_the_real_fin_and_noise() -> None:
    """run_full_loop with no parameters: the nodes as a user starts them (in lockstep)."""
    from geometry_msgs.msg import PointStamped

    from auv_ros.messages import SUITE_QOS, stamp_to_ns
    from auv_tools.inprocess import run_full_loop
    from auv_tools.monitor import LoopMonitor

    class DepthMonitor(LoopMonitor):
        def __init__(self, **kwargs) -> None:
            super().__init__(**kwargs)
            self.depth: dict[int, float] = {}
            self.create_subscription(
                PointStamped, 'depth',
                lambda msg: self.depth.__setitem__(stamp_to_ns(msg.header.stamp),
                                                   msg.point.z), SUITE_QOS)

    # A generous wall bound: this is about behaviour, and the machine may be loaded.
    monitor = run_full_loop(DURATION, monitor_type=DepthMonitor, wall_timeout=900.0)
    assert monitor.sim_misses == 0
    stamps, truth = monitor.truth.arrays()
    fin_stamps, fin = monitor.fin.arrays()
    order = np.argsort(fin_stamps)
    common = sorted(set(monitor.depth) & set(monitor.truth.values))
    assert len(common) == len(stamps) == round(DURATION / PERIOD) + 1
    error = np.array([monitor.depth[s] - monitor.truth.values[s][0] for s in common])
    _check_default_run(stamps, truth, fin[order, 0], error)


@pytest.mark.ros
def test_thesis_conditions_file_sets_the_thesis_conditions_on_the_nodes() -> None:
    from auv_controller_node.node import ControllerNode
    from auv_sim_node.node import SimNode
    from auv_tools.inprocess import loop

    path = str(ROOT / 'config' / 'thesis_conditions.yaml')
    with loop() as harness:
        sim = harness.add(SimNode, cli_args=['--ros-args', '--params-file', path])
        controller = harness.add(ControllerNode, cli_args=['--ros-args', '--params-file', path])
        for name, value in THESIS_SIM.items():
            assert sim.parameters.value(name) == value, name
        assert controller.parameters.value('actuator') == 'ideal'
        config = sim.plant.config
        assert (config.stern_plane_limit, config.fin_time_constant, config.fin_rate_limit,
                config.depth_noise_std) == (0.0, 0.0, 0.0, 0.0)
