"""The nodes' core objects from plain parameter dicts, without a node (issue 9: one set-up shared
by the nodes, auv_tools.core_loop and batched loops): auv_sim_node.setup,
auv_observer_node.setup, auv_controller_node.setup build from defaults plus the given values
and refuse what the nodes refuse; the lockstep hold is the scheduler's explicit `held`; the
sensor noise lives in auv_model.sensors; the BLAS thread setting runs once, in auv_ros.entry,
before numpy is imported. That the factories give the nodes' objects bit for bit is
tests/test_core_loop_equivalence.py's."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from auv_controller_node.laws import LawConfigError
from auv_controller_node.setup import controller_from_parameters
from auv_model.profiles import load_profile
from auv_model.sensors import NOISE_PARAMETERS, SENSOR_NOISE
from auv_observer_node.observers import ObserverConfigError
from auv_observer_node.observers.kalman import KalmanObserver
from auv_observer_node.setup import observer_from_parameters
from auv_ros import entry
from auv_sim_node import parameters as sim_parameters
from auv_sim_node.lockstep import Answer, LockstepScheduler, RealTimeSchedule
from auv_sim_node.plant import actuator_fields
from auv_sim_node.setup import plant_from_parameters, sim_from_parameters

PACKAGES = ('auv_sim_node', 'auv_observer_node', 'auv_controller_node', 'auv_tools', 'auv_bag')


# --- the sim ---------------------------------------------------------------------------------

def test_the_sim_from_no_values_is_the_vehicle_s_real_time_sim() -> None:
    setup = sim_from_parameters()
    config = setup.plant.config
    assert isinstance(setup.schedule, RealTimeSchedule) and not setup.lockstep
    assert setup.period_ns == 10_000_000 and setup.end_step is None       # 100 Hz, no end
    assert {name: getattr(config, name) for name in NOISE_PARAMETERS} == SENSOR_NOISE
    fin = actuator_fields(load_profile('remus_thesis').actuator)          # actuator: profile
    assert {name: getattr(config, name) for name in fin} == fin
    assert setup.watchdog.timeout == 0.2 and setup.command_stamps.ordered


def test_a_given_profile_and_seed_give_the_scaled_vehicle_without_reloading() -> None:
    nominal = load_profile('remus_thesis')
    values = {'parameter_uncertainty_percent': 20.0, 'initial_state': (2.0, 0.0, 0.0, 0.0)}
    first, again, other = (plant_from_parameters({**values, 'seed': seed}, nominal)
                           for seed in (3, 3, 4))
    assert first.nominal is nominal and first.plant.state == (2.0, 0.0, 0.0, 0.0)
    assert first.factors == again.factors != other.factors
    assert first.model == again.model != other.model
    assert any(factor != 1.0 for factor in first.factors.values())


@pytest.mark.parametrize('values, words', [
    ({'stern_plane_limit': 0.3}, "actuator = 'profile' and stern_plane_limit = 0.3"),
    ({'command_timeout_action': 'brake'}, 'brake'),
    ({'vehicle_profile': 'no_such_vehicle'}, 'no_such_vehicle'),
    ({'initial_state': [1e6, 0.0, 0.0, 0.0]}, 'not plausible'),
])
def test_the_sim_refuses_what_the_node_refuses(values: dict, words: str) -> None:
    with pytest.raises(ValueError, match=words.replace('(', r'\(')):
        sim_from_parameters(values)


class Graph:
    """The sim's graph as the scheduler sees it at t = 0: a lockstep_hold subscriber or not,
    the ground_truth subscribers, and how often each was asked."""

    def __init__(self) -> None:
        self.holding, self.subscribers = True, 2
        self.asked: list[str] = []

    def held(self) -> bool:
        self.asked.append('held')
        return self.holding

    def count(self) -> int:
        self.asked.append('count')
        return self.subscribers


def test_lockstep_waits_at_t0_while_held_and_counts_subscribers_only_after() -> None:
    graph = Graph()
    setup = sim_from_parameters({'lockstep': True, 'end_time': 1.0,
                                 'lockstep_min_subscribers': 2},
                                subscriber_count=graph.count, held=graph.held)
    schedule = setup.schedule
    assert isinstance(schedule, LockstepScheduler) and setup.end_step == 100
    assert setup.watchdog.timeout == 0.0 and not setup.command_stamps.ordered
    schedule.on_sample_published(10.0)
    assert schedule.on_command(0, 10.1) is Answer.APPLY        # held: applied, no advance
    assert graph.asked == ['held']                             # the count is not asked
    graph.holding = False
    assert schedule.on_command(0, 10.2) is Answer.APPLY_AND_ADVANCE
    assert graph.asked == ['held', 'held', 'count']


# --- the observer and the controller ---------------------------------------------------------

def test_the_observer_from_values_and_what_it_refuses() -> None:
    setup = observer_from_parameters({'observer': 'kalman', 'fin_input': 'command'},
                                     lockstep=True)
    assert setup.observer.name == 'kalman' and setup.runner.observer is setup.observer
    assert setup.runner.fin_input == 'command' and setup.event_driven
    assert observer_from_parameters({'observer': 'none'}, lockstep=False).observer is None
    bad_other = {'observer': 'kalman', 'luenberger.poles': [-1.0, -2.0, -3.0]}
    observer_from_parameters(bad_other, lockstep=True)          # the others not built
    with pytest.raises(ObserverConfigError, match='luenberger.poles'):
        observer_from_parameters(bad_other, lockstep=True, check_all=True)   # as the node
    with pytest.raises(ValueError, match="trigger 'tick'"):
        observer_from_parameters({'trigger': 'tick'}, lockstep=True)


def test_the_controller_from_values_and_what_it_refuses() -> None:
    setup = controller_from_parameters({'controller': 'pole_placement', 'depth_setpoint': 5.0},
                                       lockstep=True)
    supervisor = setup.supervisor
    assert supervisor.law.name == 'pole_placement' and supervisor.lockstep
    assert supervisor.depth_reference == 5.0 and setup.event_driven
    assert setup.model.actuator == setup.profile.actuator and not setup.model.actuator.ideal
    ideal = controller_from_parameters({'actuator': 'ideal'}, lockstep=False)
    assert ideal.model.actuator.ideal and ideal.event_driven and not ideal.lockstep
    bad_other = {'pole_placement.poles': [-1.0, -2.0, -3.0]}
    controller_from_parameters(bad_other, lockstep=True)
    with pytest.raises(LawConfigError, match='pole_placement.poles'):
        controller_from_parameters(bad_other, lockstep=True, check_all=True)
    with pytest.raises(ValueError, match='rated depth'):
        controller_from_parameters({'depth_setpoint': 1e4}, lockstep=True)
    cancelling = {'controller': 'feedback_linearization'}      # remus_thesis: non-min. phase
    with pytest.raises(LawConfigError, match='cancels the zero dynamics'):
        controller_from_parameters(cancelling, lockstep=True)
    study = {**cancelling, 'allow_unstable_zero_dynamics': True}
    assert controller_from_parameters(study, lockstep=True).supervisor.law.name == \
        'feedback_linearization'


# --- the sensor noise, the BLAS threads ------------------------------------------------------

def test_one_place_for_the_sensor_noise() -> None:
    # docs/observers.md, "Sensor noise levels": 0.02 m, 0.0035 rad, 0.0012 rad/s.
    assert SENSOR_NOISE == {'depth_noise_std': 0.02, 'pitch_noise_std': 0.0035,
                            'pitch_rate_noise_std': 0.0012}
    assert sim_parameters.SENSOR_NOISE is SENSOR_NOISE
    kalman = {spec.name: spec.default for spec in KalmanObserver.parameters}
    assert {name: kalman[name] for name in NOISE_PARAMETERS} == SENSOR_NOISE


def test_blas_threads_one_unless_exported(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv('OPENBLAS_NUM_THREADS', '4')
    entry.limit_blas_threads()
    assert os.environ['OPENBLAS_NUM_THREADS'] == '4'            # the user's value wins
    monkeypatch.delenv('OPENBLAS_NUM_THREADS')
    entry.limit_blas_threads()
    assert os.environ['OPENBLAS_NUM_THREADS'] == '1'


def test_every_package_sets_blas_threads_before_numpy_is_imported() -> None:
    """One fresh interpreter imports each package in turn with the variable unset."""
    code = '\n'.join((
        'import importlib, os, sys',
        f'for package in {PACKAGES!r}:',
        '    os.environ.pop("OPENBLAS_NUM_THREADS", None)',
        '    importlib.import_module(package)',
        '    print(package, os.environ.get("OPENBLAS_NUM_THREADS"), "numpy" in sys.modules)'))
    env = {k: v for k, v in os.environ.items() if k not in entry.BLAS_THREADS}
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out == [f'{package} 1 False' for package in PACKAGES]
