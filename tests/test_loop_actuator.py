"""The loop with the vehicle's real stern-plane actuator (issue 10, under way), through the
three nodes in lockstep: `cascade` with the `feasible` reference dives the open-loop-unstable
`remus_thesis` from rest at 0 m to 10 m with the profile's fin (`actuator: profile`: 0.2374
rad, 0.5 rad/s, 0.1 s lag), with the Luenberger observer (output feedback; the true-state case
is tests/test_core_cascade.py's, without DDS), never beyond the fin's angle limit. What the
README's "A realistic fin" promises."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_sim_node.parameters import NO_SENSOR_NOISE
from auv_model.profiles import load_profile
from auv_tools.inprocess import run_full_loop

pytestmark = pytest.mark.ros

TARGET = 10.0                 # m
BAND = 0.02 * TARGET          # the 2 % band of the step
DURATION = 45.0               # s of vehicle time
# Measured (2026-12-16, this suite's lockstep loop): the depth last left the band at 32.5 s
# (true state) and 28.5 s (luenberger); peak pitch 27.9 and 29.4 deg, peak fin 0.164 and
# 0.168 rad.
SETTLED_BY = 38.0             # s
MAX_PITCH = math.radians(32.0)


def test_cascade_dives_to_10_m_with_the_real_fin_and_an_observer() -> None:
    actuator = load_profile('remus_thesis').actuator
    monitor = run_full_loop(
        DURATION, sim={'actuator': 'profile', **NO_SENSOR_NOISE,
                       'initial_state': [0.0, 0.0, 0.0, 0.0]},
        observer={'observer': 'luenberger'},
        controller={'controller': 'cascade', 'actuator': 'profile',
                    'reference.type': 'feasible', 'reference.target_depth': TARGET},
        wall_timeout=900.0)          # about behaviour, not speed: the machine may be loaded
    stamps, truth = monitor.truth.arrays()
    _, fin = monitor.fin.arrays()
    t = (stamps - stamps[0]) * 1e-9
    assert t[-1] >= DURATION - 0.02 and monitor.sim_misses == 0
    outside = np.abs(truth[:, 0] - TARGET) > BAND
    assert outside[0] and not outside[t > SETTLED_BY].any()
    assert np.abs(truth[:, 1]).max() < MAX_PITCH
    assert np.abs(fin).max() <= actuator.angle_limit + 1e-12
