"""The robust laws under input and parametric uncertainty, and the tracking law on a sine,
in lockstep through the real nodes. The law x observer matrix itself (every law with every
observer: the depth converges) runs on the ROS-free core loop, bit-identical to the nodes:
tests/test_core_matrix.py and tests/test_core_loop_equivalence.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_sim_node.parameters import THESIS_SIM
from auv_tools.inprocess import run_full_loop

pytestmark = pytest.mark.ros


@pytest.mark.parametrize('law', ['smc', 'optimal_smc', 'lyapunov_redesign'])
def test_robust_laws_converge_with_input_and_parametric_uncertainty(law):
    # Input uncertainty 0.1 rad (thesis 4.5.2) and every hydrodynamic coefficient of the
    # simulated vehicle drawn within +-20 %; the controller keeps the nominal model.
    # Measured (seed 3): max |z| over 13-14 s is 6.2e-3 (smc), 6.7e-3 (optimal_smc) and
    # 1.6e-4 m (lyapunov_redesign).
    common = {'vehicle_profile': 'remus_min_phase'}
    sim = {**common, **THESIS_SIM, 'input_uncertainty': 0.1, 'parameter_uncertainty_percent': 20.0,
           'seed': 3}
    monitor = run_full_loop(14.0, sim=sim, observer={'observer': 'none'},
                            controller={'controller': law, **common, **THESIS_CONTROLLER})
    stamps, truth = monitor.truth.arrays()
    assert np.abs(truth[stamps * 1e-9 >= 13.0, 0]).max() < 0.02
    _, fin = monitor.fin.arrays()
    _, command = monitor.command.arrays()
    # The uncertainty did act: the applied angle differs from the command by up to 0.1 rad.
    n = min(len(fin) - 1, len(command))
    offset = np.abs(fin[1:n + 1, 0] - command[:n, 0])
    assert 0.05 < offset.max() <= 0.1 + 1e-12


def test_robust_optimal_tracking_follows_a_sine_through_the_nodes():
    amplitude, period = 1.0, 20.0
    common = {'vehicle_profile': 'remus_min_phase'}
    monitor = run_full_loop(
        30.0, sim={**common, **THESIS_SIM, 'initial_state': [0.0, 0.0, 0.0, 0.0]},
        observer={'observer': 'none'},
        controller={'controller': 'robust_optimal_tracking', **common, **THESIS_CONTROLLER,
                    'reference.type': 'sine', 'reference.amplitude': amplitude,
                    'reference.period': period})
    stamps, truth = monitor.truth.arrays()
    t = stamps * 1e-9
    late = t >= 15.0
    error = truth[late, 0] - amplitude * np.sin(2 * np.pi * t[late] / period)
    # Thesis 4.10 claims |error| <= 1 % of the amplitude after the transient; measured here
    # 0.0017 % (max over 15-30 s, a deterministic lockstep run); asserted below 0.01 %.
    assert np.abs(error).max() < 1e-4 * amplitude
