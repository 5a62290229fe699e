"""Every control law with every observer (and with ground truth) on the vehicle where the law
is valid, in lockstep through the real nodes: the depth converges.

Normal-form laws run on remus_min_phase, the full-state laws on remus_thesis, from
x0 = [1, 0, 0, 0]; observers start from the first measurement (the node default).
Measured (tools: the loop below at 20 s): max |z| over 15-20 s is at most 4.1e-3 m (smc and
optimal_smc, which settle slowest, ~11 s) for every pair; the threshold is 0.02 m after 15 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from auv_controller_node.laws import LAWS
from auv_tools.inprocess import run_full_loop

pytestmark = pytest.mark.ros
OBSERVERS = ('none', 'luenberger', 'hgo_reduced', 'hgo_full')
CASES = [(law, observer) for law in sorted(LAWS) if law != 'neutral' for observer in OBSERVERS]


@pytest.mark.parametrize('law, observer', CASES)
def test_depth_converges(law, observer):
    profile = 'remus_min_phase' if LAWS[law].cancels_zero_dynamics else 'remus_thesis'
    common = {'vehicle_profile': profile}
    monitor = run_full_loop(16.0, sim=common, observer={'observer': observer, **common},
                            controller={'controller': law, **common})
    stamps, truth = monitor.truth.arrays()
    t = stamps * 1e-9
    assert len(stamps) == 1601 and monitor.sim_misses == 0
    assert np.abs(truth[t >= 15.0, 0]).max() < 0.02
    assert np.degrees(np.abs(truth[:, 1])).max() < 60.0       # never near the envelope
