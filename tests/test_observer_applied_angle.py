"""The observer uses the angle actually applied (issue 10, section 2), through the nodes in
lockstep: the sim perturbs the input (thesis 4.5.2, `input_uncertainty: 0.1` rad, seeded),
so the fin's measured angle (stern_plane) differs from the controller's command. hgo_full
predicts with the nonlinear model itself, so fed the applied angle it estimates the state to
round-off; fed the command it carries the input error into its estimate. The thresholds fail
the first run if the observer uses the command."""

from __future__ import annotations

import numpy as np
import pytest

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_observer_node.observers import hgo_full
from auv_sim_node.parameters import THESIS_SIM
from auv_tools.inprocess import run_full_loop

pytestmark = pytest.mark.ros

DURATION = 3.0
SIM = {**THESIS_SIM, 'input_uncertainty': 0.1, 'seed': 3}
PERIOD_NS = 10_000_000


def estimate_error(fin_input: str) -> tuple[np.ndarray, float]:
    """max |truth - estimate| per state [z, theta, w, q] over the run, and the largest
    difference between the applied angle of a sample and the command answering the one before
    (what the command misses)."""
    monitor = run_full_loop(DURATION, sim=dict(SIM), controller=THESIS_CONTROLLER,
                            observer={'observer': 'hgo_full', 'fin_input': fin_input,
                                      # the thesis's eps, which the numbers below are of
                                      'hgo_full.eps': hgo_full.THESIS_EPS})
    stamps = sorted(monitor.estimate.values)
    assert stamps == list(range(0, round(DURATION * 1e9) + 1, PERIOD_NS))
    error = np.array([np.subtract(monitor.truth.values[s], monitor.estimate.values[s])
                      for s in stamps])
    miss = max(abs(monitor.fin.values[s][0] - monitor.command.values[s - PERIOD_NS][0])
               for s in stamps[1:])
    return np.abs(error).max(axis=0), miss


def test_the_observer_uses_the_applied_angle_not_the_command():
    applied, miss = estimate_error('applied')
    print('applied', applied, 'miss', miss)
    # The premise: the applied angle is not the command (measured: up to 0.0999 rad off).
    assert miss > 0.05
    # Measured over the 3 s (and over 5 s): max errors 5.6e-17 m, 2.6e-14 rad, 5.2e-14 m/s,
    # 1.8e-14 rad/s: round-off. Using the command instead makes it 6e-3 (below).
    assert np.all(applied < 1e-9), applied
    command, _ = estimate_error('command')
    print('command', command)
    # Measured over the 3 s: 2.5e-6 m, 3.0e-3 rad, 6.1e-3 m/s, 4.3e-3 rad/s (the depth is
    # the measured state, so only the others are asserted); a third of that is still 1e8
    # times the applied input's error.
    assert command[1] > 1e-3 and command[2] > 2e-3 and command[3] > 1e-3, command
