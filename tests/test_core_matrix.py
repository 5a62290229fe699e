"""Every control law with every observer (and with ground truth) on the vehicle where the law
is valid, in the ROS-free lockstep loop (auv_tools/core_loop.py, bit-identical to the nodes:
tests/test_core_loop_equivalence.py): the depth converges. The registries are iterated, so a
new law or observer is in the matrix without a line here.

Normal-form laws run on remus_min_phase, the full-state laws on remus_thesis, from
x0 = [1, 0, 0, 0], the thesis's ideal fin, no noise; observers start from the first
measurement (the node default). The threshold is 0.02 m on |z| after 15 s of a 16 s run, the
pitch below 60 degrees (the envelope) throughout.
Measured (2026-12-16, the loop below, 12 laws x 5 observers): max |z| over 15-16 s
9.0e-3 m (cascade), 3.8e-3 (smc and optimal_smc), at most 7.4e-4 for the other laws; peak
pitch 48.7 degrees (feedback_linearization with hgo_full), 40.4 (feedback_linearization_smc),
at most 21.7 for the others. Each case used to run through the three nodes (10-70 s of wall
time on the shared 2-core machine); here 0.5-12 s (benchmarks/README.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv_controller_node.laws import LAWS
from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_observer_node.observers import NO_OBSERVER, OBSERVERS
from auv_sim_node.parameters import THESIS_SIM
from auv_tools.core_loop import run_core_loop

ROOT = Path(__file__).resolve().parent.parent
DURATION = 16.0               # s of vehicle time
SETTLED_FROM = 15.0           # s
DEPTH_BAND = 0.02             # m
MAX_PITCH_DEG = 60.0          # the envelope's default (auv_controller_node.supervisor)
CASES = [(law, observer) for law in sorted(LAWS) if law != 'neutral'
         for observer in [*sorted(OBSERVERS), NO_OBSERVER]]


def test_the_matrix_covers_the_registries() -> None:
    assert len(CASES) == (len(LAWS) - 1) * (len(OBSERVERS) + 1)
    assert {'lqr', 'smc', 'cascade'} <= {law for law, _ in CASES}
    assert {'luenberger', 'hgo_reduced', 'hgo_full', NO_OBSERVER} <= {o for _, o in CASES}


@pytest.mark.parametrize('law, observer', CASES)
def test_depth_converges(law: str, observer: str) -> None:
    profile = 'remus_min_phase' if LAWS[law].cancels_zero_dynamics else 'remus_thesis'
    common = {'vehicle_profile': profile}
    run = run_core_loop(DURATION, sim={**common, **THESIS_SIM},
                        observer={'observer': observer, **common},
                        controller={'controller': law, **common, **THESIS_CONTROLLER})
    stamps, truth = run.truth.arrays()
    t = stamps * 1e-9
    assert len(stamps) == round(DURATION * 100) + 1 and run.sim_misses == 0
    assert run.vehicle_lost is None
    assert np.abs(truth[t >= SETTLED_FROM, 0]).max() < DEPTH_BAND
    assert np.degrees(np.abs(truth[:, 1])).max() < MAX_PITCH_DEG    # never near the envelope


def test_the_core_loop_loads_no_ros() -> None:
    # tests/test_layers.py checks the imports in the source; this checks what a fresh
    # interpreter actually loads (rclpy and the message packages would make a ROS module).
    code = ('import sys, auv_tools.core_loop; '
            'print(sorted({m.split(".")[0] for m in sys.modules} & set(sys.argv[1:])))')
    ros = ['rclpy', 'rosgraph_msgs', 'diagnostic_msgs', 'geometry_msgs', 'nav_msgs',
           'rcl_interfaces', 'sensor_msgs', 'std_msgs', 'builtin_interfaces']
    out = subprocess.run([sys.executable, '-c', code, *ros], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == '[]'
