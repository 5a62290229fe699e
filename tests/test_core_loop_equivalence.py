"""The ROS-free core loop (auv_tools/core_loop.py) computes what the three lockstep nodes
compute: for representative law x observer pairs, with noise, input uncertainty, the profile's
fin, a generated reference and each fin input, the nodes' run (run_full_loop) and the core loop
give the same stamps and bit-identical truth, estimate, command and applied fin
(np.array_equal, no tolerance). A case that fails here means a node does something the core
loop does not (or the reverse); tests/test_core_matrix.py relies on this.

The node runs get a lockstep_timeout of 60 s of wall time: a lockstep miss (the sim advancing
without its command on a loaded machine) changes the trajectory, so it is ruled out, and
asserted absent, rather than compared."""

from __future__ import annotations

import numpy as np
import pytest

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_observer_node.observers import OBSERVERS
from auv_sim_node.parameters import THESIS_SIM
from auv_tools.core_loop import CoreLoopError, run_core_loop, wire_pitch
from auv_tools.inprocess import run_full_loop

pytestmark = pytest.mark.ros

THESIS = {'vehicle_profile': 'remus_thesis'}
MIN_PHASE = {'vehicle_profile': 'remus_min_phase'}
NOISE = {'depth_noise_std': 0.05, 'pitch_noise_std': 0.01, 'pitch_rate_noise_std': 0.01,
         'seed': 7}
NOISY_OBSERVER = 'kalman' if 'kalman' in OBSERVERS else 'hgo_reduced'
UNCERTAIN = {'input_uncertainty': 0.1, 'parameter_uncertainty_percent': 20.0, 'seed': 3}
# (end time s, sim, observer, controller): run_full_loop's parameter dicts; the thesis's ideal
# fin and noise-free sensors explicitly except in actuator_profile+cascade_feasible (the
# nodes' defaults: the profile's fin and sensor noise).
CASES = {
    'lqr+luenberger': (4.0, {**THESIS, **THESIS_SIM}, {'observer': 'luenberger', **THESIS},
                       {'controller': 'lqr', **THESIS, **THESIS_CONTROLLER}),
    'full_state_smc+hgo_full': (4.0, {**THESIS, **THESIS_SIM}, {'observer': 'hgo_full', **THESIS},
                                {'controller': 'full_state_smc', **THESIS, **THESIS_CONTROLLER}),
    'feedback_linearization+hgo_reduced': (
        4.0, {**MIN_PHASE, **THESIS_SIM}, {'observer': 'hgo_reduced', **MIN_PHASE},
        {'controller': 'feedback_linearization', **MIN_PHASE, **THESIS_CONTROLLER}),
    'smc+none': (4.0, {**MIN_PHASE, **THESIS_SIM}, {'observer': 'none'},
                 {'controller': 'smc', **MIN_PHASE, **THESIS_CONTROLLER}),
    f'noise+{NOISY_OBSERVER}': (4.0, {**THESIS, **THESIS_SIM, **NOISE},
                                {'observer': NOISY_OBSERVER, **THESIS},
                                {'controller': 'lqr', **THESIS, **THESIS_CONTROLLER}),
    'input_uncertainty+optimal_smc': (4.0, {**MIN_PHASE, **THESIS_SIM, **UNCERTAIN},
                                      {'observer': 'luenberger', **MIN_PHASE},
                                      {'controller': 'optimal_smc', **MIN_PHASE,
                                       **THESIS_CONTROLLER}),
    'actuator_profile+cascade_feasible': (
        5.0, {'actuator': 'profile', 'initial_state': [0.0, 0.0, 0.0, 0.0]},
        {'observer': 'luenberger'},
        {'controller': 'cascade', 'actuator': 'profile', 'reference.type': 'feasible',
         'reference.target_depth': 5.0}),
    'fin_input_command+sine': (
        3.0, {**MIN_PHASE, **THESIS_SIM, 'input_uncertainty': 0.05, 'seed': 11},
        {'observer': 'hgo_full', 'fin_input': 'command', **MIN_PHASE},
        {'controller': 'robust_optimal_tracking', 'reference.type': 'sine', **MIN_PHASE,
         **THESIS_CONTROLLER}),
    # the covariance each estimate carries: mpc's band tightened by it (kalman's changes every
    # sample), the envelope's margin lowered by it (hgo_full, recovering from the first
    # seconds); the nodes' defaults: the profile's fin and sensor noise
    'covariance+mpc+kalman': (
        4.0, {'actuator': 'profile', 'initial_state': [0.0, 0.0, 0.0, 0.0]},
        {'observer': 'kalman'},
        {'controller': 'mpc', 'actuator': 'profile', 'mpc.time_limit': 0.0,
         'mpc.recoverable_margin': 0.25, 'mpc.recoverable_sigmas': 2.0,
         'reference.type': 'constant', 'reference.depth': 10.0}),
    'covariance+pole_placement+hgo_full': (
        4.0, {'actuator': 'profile', 'initial_state': [0.0, 0.0, 0.0, 0.0], **MIN_PHASE},
        {'observer': 'hgo_full', **MIN_PHASE},
        {'controller': 'pole_placement', 'actuator': 'profile', **MIN_PHASE,
         'reference.type': 'constant', 'reference.depth': 10.0}),
}
TOPICS = ('truth', 'estimate', 'command', 'fin')


@pytest.mark.parametrize('case', sorted(CASES))
def test_the_core_loop_reproduces_the_nodes_bit_for_bit(case: str) -> None:
    end_time, sim, observer, controller = CASES[case]
    nodes = run_full_loop(end_time, sim={**sim, 'lockstep_timeout': 60.0},
                          observer=observer, controller=controller)
    core = run_core_loop(end_time, sim=sim, observer=observer, controller=controller)
    assert nodes.sim_misses == 0 and core.sim_misses == 0
    assert nodes.sim_rejected == core.sim_rejected == {}
    samples = round(end_time * 100) + 1
    for topic in TOPICS:
        node_stamps, node_values = getattr(nodes, topic).arrays()
        core_stamps, core_values = getattr(core, topic).arrays()
        expected = 0 if topic == 'estimate' and observer['observer'] == 'none' else samples
        assert len(node_stamps) == expected, topic
        assert np.array_equal(node_stamps, core_stamps), topic
        assert np.array_equal(node_values, core_values), topic


def test_the_cases_exercise_what_they_are_named_after() -> None:
    # Guards against a case that compares trivial runs: the input uncertainty and the
    # profile's fin separate the applied fin from the command (with the ideal fin they
    # coincide, one period later), and the depth noise reaches the estimate.
    gaps = {}
    for case in ('lqr+luenberger', 'input_uncertainty+optimal_smc',
                 'actuator_profile+cascade_feasible'):
        end_time, sim, observer, controller = CASES[case]
        run = run_core_loop(end_time, sim=sim, observer=observer, controller=controller)
        _, fin = run.fin.arrays()
        _, command = run.command.arrays()
        gaps[case] = np.abs(fin[1:, 0] - command[:-1, 0]).max()
    assert gaps['lqr+luenberger'] == 0.0
    # measured: 0.0999 rad (input uncertainty 0.1 rad), 0.0098 rad (the profile's fin lag)
    assert gaps['input_uncertainty+optimal_smc'] > 0.05
    assert gaps['actuator_profile+cascade_feasible'] > 0.005
    end_time, sim, observer, controller = CASES[f'noise+{NOISY_OBSERVER}']
    without = run_core_loop(end_time, sim={**sim, 'depth_noise_std': 0.0}, observer=observer,
                            controller=controller)
    noisy = run_core_loop(end_time, sim=sim, observer=observer, controller=controller)
    # measured (kalman): the 0.05 m depth noise moves the depth estimate by up to 0.10 m
    change = np.abs(noisy.estimate.arrays()[1] - without.estimate.arrays()[1])[:, 0].max()
    assert change > 0.02


def test_the_pitch_crosses_the_wire_as_a_subscriber_reads_it() -> None:
    # The quaternion round trip of the messages is not the identity in floating point:
    # that is why the core loop reproduces it (measured: 634 of these 2001 pitches change,
    # by at most 1.1e-16 rad).
    pitches = np.linspace(-1.0, 1.0, 2001)
    assert sum(wire_pitch(p) != p for p in pitches) > 100
    assert max(abs(wire_pitch(p) - p) for p in pitches) < 1e-15


@pytest.mark.parametrize('sim, observer, controller', [
    ({'no_such_parameter': 1.0}, {}, {}),
    ({'lockstep': False}, {}, {}),
    ({}, {'observer': 'no_such_observer'}, {}),
    ({}, {}, {'controller': 'smc'}),                 # non-minimum phase: the guard refuses
    ({'stern_plane_limit': 2.0}, {}, {}),            # beyond the spec's range
    ({}, {}, {**THESIS_CONTROLLER, 'reference.type': 'feasible'}),   # ideal: no fin limit
])
def test_the_core_loop_refuses_what_a_node_refuses(sim, observer, controller) -> None:
    with pytest.raises(CoreLoopError):
        run_core_loop(1.0, sim=sim, observer=observer, controller=controller)
