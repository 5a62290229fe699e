"""The `mpc` law through the three nodes in lockstep (issue 10): on a raw 10 m setpoint (the
`depth_setpoint` parameter, no generated reference) it dives the open-loop-unstable
`remus_thesis` from rest with the profile's fin (`actuator: profile`: 0.2374 rad, 0.5 rad/s,
0.1 s lag; the controller designs for the same fin, its `actuator: profile`), the controller
on ground truth (observer `none`), within 1.5 T* of the minimum-time manoeuvre, never beyond
the fin's angle limit. The solver's time limit is off (`mpc.time_limit: 0`): on this shared
machine the 5 ms default can be reached at load, and this test asserts behaviour, not timing.
The ROS-free cases (both profiles, 1 and 10 m, the rate limit, solver failures) are
tests/test_core_mpc.py's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_model import DivingPlaneModel, load_profile
from auv_model.metrics import settling_time
from auv_model.min_time import minimum_time_manoeuvre
from auv_tools.inprocess import run_full_loop

pytestmark = pytest.mark.ros

TARGET = 10.0                 # m
DURATION = 22.0               # s of vehicle time: settles at 16.09 s (below), 1.5 T* = 25.5 s
MAX_PITCH = math.radians(32.0)


def test_mpc_reaches_a_raw_10_m_setpoint_with_the_real_fin() -> None:
    profile = load_profile('remus_thesis')
    actuator = profile.actuator
    model = DivingPlaneModel.from_profile(profile)
    t_star = minimum_time_manoeuvre(model, actuator, TARGET).T      # 16.97 s (50 intervals)
    monitor = run_full_loop(
        DURATION, sim={'actuator': 'profile', 'initial_state': [0.0, 0.0, 0.0, 0.0]},
        observer={'observer': 'none'},
        controller={'controller': 'mpc', 'depth_setpoint': TARGET, 'actuator': 'profile',
                    'mpc.time_limit': 0.0})
    stamps, truth = monitor.truth.arrays()
    _, fin = monitor.fin.arrays()
    t = (stamps - stamps[0]) * 1e-9
    assert t[-1] >= DURATION - 0.02 and monitor.sim_misses == 0
    settle = settling_time(t, truth[:, 0], TARGET)
    # Measured (2026-12-16, the defaults: qpOASES, h = 0.4 s): 16.09 s, i.e. 0.948 T*.
    assert settle <= 1.5 * t_star, (settle, t_star)
    assert np.abs(truth[:, 1]).max() < MAX_PITCH
    assert np.abs(fin).max() <= actuator.angle_limit + 1e-12
