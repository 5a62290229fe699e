"""Every test process runs on a ROS domain of its own, localhost only, so concurrent test runs
on one machine never talk to each other (set before rclpy is initialised anywhere).

The shared fixtures: the two shipped vehicle models (thesis A.1/A.2, immutable, built once per
session), the thesis linearisation (3.6/3.7), and what a bag recorder has written (the
condition `Loop.spin_until` waits on for a recorded lockstep run to be complete)."""

from __future__ import annotations

# First: auv_tools sets one BLAS thread before numpy is imported (its __init__ says why: 4x
# on the kalman tests of a loaded machine); the node processes inherit it.
import auv_tools  # noqa: F401, I100

import dataclasses
from functools import lru_cache
from typing import TYPE_CHECKING, Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from auv_model import DivingPlaneModel, load_profile
from auv_model.actuator import IDEAL_ACTUATOR
from auv_tools.launching import isolate_this_process

if TYPE_CHECKING:                   # rclpy is imported only by the tests that use ROS
    from auv_bag.recorder import BagRecorder
    from auv_tools.monitor import LoopMonitor

DOMAIN_ID = isolate_this_process()
# Property-based tests are seeded (derandomize: the same examples on every run, so a red run
# reproduces) and untimed (timings belong in benchmarks/; this machine is shared).
settings.register_profile('suite', derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile('suite')
PROFILES = ('remus_thesis', 'remus_min_phase')


def pytest_configure(config: pytest.Config) -> None:
    """The `solo` marker: tests that run their nodes under SCHED_FIFO (test_faults,
    test_fuzz_dds) starve whatever else runs on the cores, so `make test` runs them after the
    parallel part, one at a time (`-m solo -p no:xdist`)."""
    config.addinivalue_line('markers', 'solo: runs alone, after the parallel part of make test')


@lru_cache(maxsize=None)
def _model(profile: str) -> DivingPlaneModel:
    """A DivingPlaneModel (frozen) per profile, built once, with the thesis's ideal actuator:
    the conditions the thesis's laws and observers are checked under (the controller's
    `actuator: ideal`, THESIS_CONTROLLER; its default is `profile`). `vehicle_model_of` has
    the profile's own fin."""
    return dataclasses.replace(vehicle_model(profile), actuator=IDEAL_ACTUATOR)


@lru_cache(maxsize=None)
def vehicle_model(profile: str) -> DivingPlaneModel:
    """The model with the profile's stern-plane actuator (`actuator: profile`)."""
    return DivingPlaneModel.from_profile(load_profile(profile))


@pytest.fixture(scope='session')
def vehicle_model_of() -> Callable[[str], DivingPlaneModel]:
    """The model of a shipped profile with its real fin (the REMUS 100's), by name."""
    return vehicle_model


@pytest.fixture(scope='session')
def thesis_vehicle() -> DivingPlaneModel:
    """remus_thesis with its REMUS 100 fin."""
    return vehicle_model('remus_thesis')


@pytest.fixture(scope='session', params=PROFILES)
def any_vehicle(request: pytest.FixtureRequest) -> DivingPlaneModel:
    """Each shipped vehicle in turn, with its real fin."""
    return vehicle_model(request.param)


@pytest.fixture(scope='session')
def model_of() -> Callable[[str], DivingPlaneModel]:
    """The model of a shipped profile by name, for tests parametrised by profile name."""
    return _model


@pytest.fixture(scope='session')
def thesis_model() -> DivingPlaneModel:
    """remus_thesis: the thesis A.1 values (non-minimum phase)."""
    return _model('remus_thesis')


@pytest.fixture(scope='session')
def min_phase_model() -> DivingPlaneModel:
    """remus_min_phase: Muud = +6.15, minimum phase (the normal-form laws' vehicle)."""
    return _model('remus_min_phase')


@pytest.fixture(scope='session', params=PROFILES)
def any_model(request: pytest.FixtureRequest) -> DivingPlaneModel:
    """Each shipped vehicle in turn."""
    return _model(request.param)


@pytest.fixture(scope='session')
def thesis_ab(thesis_model: DivingPlaneModel) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of remus_thesis at the origin (thesis 3.6/3.7), read-only: shared by every test."""
    a, b = thesis_model.linearize()
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


class WrittenStamps:
    """What a BagRecorder has written so far: the header stamps (ns) per topic and whether the
    sim's final /diagnostics ('end_time reached') is among it. Installed on a recorder before
    the run starts, it gives the positive event a test waits on (`complete`) instead of a
    fixed number of spins to drain what is in flight."""

    LOOP_TOPICS = ('/depth', '/imu', '/ground_truth', '/stern_plane', '/state_estimate',
                   '/stern_plane_cmd')

    def __init__(self, recorder: BagRecorder) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message

        from auv_ros.messages import status_node

        self.recorder = recorder
        self.stamps: dict[str, set[int]] = {}
        self.sim_finished = False
        write = recorder.writer.write

        def write_and_note(topic: str, data: bytes, log_time: int, publish_time: int) -> None:
            write(topic, data, log_time, publish_time)
            self.stamps.setdefault(topic, set()).add(publish_time)
            if topic == '/diagnostics' and not self.sim_finished:
                self.sim_finished = any(
                    status_node(s.name) == 'auv_sim' and s.message == 'end_time reached'
                    for s in deserialize_message(data, DiagnosticArray).status)
        recorder.writer.write = write_and_note

    def complete(self, end_time: float, monitor: LoopMonitor | None = None) -> bool:
        """True once a lockstep run that stops at `end_time` (s) is recorded to its end: every
        loop topic written so far has its sample stamped end_time (the command answering the
        final sample included), the sim's final /diagnostics is written when /diagnostics is
        recorded, and, given a LoopMonitor, the monitor has reached end_time on every topic it
        hears and the recorder has written every stamp the monitor has."""
        last = round(end_time * 1e9)
        # Cheap checks first: this runs at every spin of the run.
        if '/stern_plane_cmd' in self.recorder.counts \
                and last not in self.stamps.get('/stern_plane_cmd', ()):
            return False
        if any(stamps and last not in stamps for topic, stamps in self.stamps.items()
               if topic in self.LOOP_TOPICS):
            return False
        if '/diagnostics' in self.recorder.counts and not self.sim_finished:
            return False
        if monitor is None:
            return True
        shared = {'/ground_truth': monitor.truth, '/state_estimate': monitor.estimate,
                  '/stern_plane': monitor.fin, '/stern_plane_cmd': monitor.command}
        return last in monitor.command.values and all(
            (not series.values or last in series.values)
            and (topic not in self.recorder.counts
                 or set(series.values) <= self.stamps.get(topic, set()))
            for topic, series in shared.items())


@pytest.fixture(scope='session')
def written_stamps() -> Callable[..., WrittenStamps]:
    """`written_stamps(recorder)`: watch what a BagRecorder writes (see WrittenStamps)."""
    return WrittenStamps
