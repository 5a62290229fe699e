"""The recoverable margin on /diagnostics and the recovery envelope acting on it, through the
nodes in lockstep (issue 10, section 6: "the recoverable margin is published and the envelope
acts on it"): the sim with the profile's fin (`actuator: profile`), the controller designing
for it (`actuator: profile`) on ground_truth (no observer, as tests/test_loop_actuator.py
with `none`). From a state whose unstable mode has a recoverable margin of 0.15 (heave
velocity and pitch rate; computed from the model), pole_placement at its default gains (the
suite's fin-bounded form) loses the vehicle without the envelope and keeps it with it; the
ROS-free counterpart is tests/test_core_recovery_envelope.py."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from auv_model import DivingPlaneModel, load_profile
from auv_model.recoverable import RecoverableRegion
from auv_ros.messages import stamp_to_ns
from auv_tools.inprocess import controller_node, lockstep_sim, loop
from auv_tools.monitor import LoopMonitor

pytestmark = pytest.mark.ros

DURATION = 12.0               # s of vehicle time; lost at 6.17 s without the envelope (ROS-free)
REGION = RecoverableRegion.from_model(DivingPlaneModel.from_profile(load_profile('remus_thesis')))


def low_margin_state(margin: float = 0.15) -> list[float]:
    """At 1 m, level, with the heave velocity and pitch rate that give the unstable mode this
    recoverable margin (fin at rest), on the side pole_placement does not bring back."""
    lo, hi = REGION.interval(0.0)
    xi = 0.5 * (lo + hi) - (1.0 - margin) * 0.5 * (hi - lo)
    return [float(v) for v in xi * REGION.left_eigenvector + np.array([1.0, 0.0, 0.0, 0.0])]


class DiagnosticsMonitor(LoopMonitor):
    def __init__(self, **kwargs):
        super().__init__(name='diagnostics_monitor', **kwargs)
        self.statuses: list[tuple[int, DiagnosticStatus]] = []
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name == 'auv_controller: control law':
                self.statuses.append((stamp_to_ns(msg.header.stamp), status))


def fly(min_margin: float | None):
    """The loop for DURATION s; returns (sim, controller supervisor, monitor)."""
    envelope = {} if min_margin is None else {'envelope.min_recoverable_margin': min_margin}
    with loop() as harness:
        monitor = harness.add(DiagnosticsMonitor)
        # A long lockstep timeout: on a loaded machine a held command (a miss) would change
        # the run; the wall time-outs are generous for the same reason.
        sim = lockstep_sim(harness, DURATION, actuator='profile',
                           initial_state=low_margin_state(), lockstep_timeout=30.0)
        controller = controller_node(harness, remap_state_to='ground_truth',
                                     controller='pole_placement', actuator='profile',
                                     **envelope)
        harness.spin_until(lambda: monitor.latest_truth_time() >= DURATION, wall_timeout=600.0)
        harness.spin_until(lambda: len(monitor.statuses) >= 3, wall_timeout=60.0)
        misses = sim.schedule.misses
    assert misses == 0
    return sim, controller.supervisor, monitor


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_without_the_envelope_the_vehicle_is_lost():
    sim, supervisor, _ = fly(0.0)
    assert sim.plant.lost is not None                   # measured: pitch beyond 180 deg
    assert supervisor.min_margin < 0.0 and supervisor.counts['recoveries'] == 0


def test_the_margin_is_published_and_the_envelope_keeps_the_vehicle():
    sim, supervisor, monitor = fly(None)               # the default envelope (0.3 / 0.6)
    assert sim.plant.lost is None
    # Measured (ROS-free, the same start): minimum margin 0.15, the start's own; one recovery.
    assert supervisor.min_margin > 0.1 and supervisor.counts['recoveries'] >= 1
    stamps, truth = monitor.truth.arrays()
    assert np.abs(truth[:, 1]).max() < np.radians(60.0)
    _, fin = monitor.fin.arrays()
    assert np.abs(fin).max() <= load_profile('remus_thesis').actuator.angle_limit + 1e-12
    # On /diagnostics: the margin of the newest estimate, the minimum since start, the count.
    last = values(monitor.statuses[-1][1])
    assert 0.0 < float(last['recoverable_margin']) <= 1.0
    assert float(last['recoverable_margin_min']) == pytest.approx(supervisor.min_margin,
                                                                  abs=1e-4)
    assert int(last['recoveries']) == supervisor.counts['recoveries']
    assert last['actuator'].startswith('angle limit 0.2374 rad')
    # The envelope acting: a WARN status while recovering.
    warnings = [s for _, s in monitor.statuses if s.level == DiagnosticStatus.WARN]
    assert warnings and warnings[0].message.startswith('recovering the unstable mode instead '
                                                       'of pole_placement')
