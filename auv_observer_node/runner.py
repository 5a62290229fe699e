"""ROS-free scheduling of an observer over stamped measurements and commands.

Each sample k (stamp t_k) is processed once: the observer propagates from t_(k-1) with the
command held over that interval and incorporates the depth (and imu, if it uses it) of t_k.
In event mode (lockstep) a sample waits until the command answering sample k-1 has arrived,
so that a lockstep run is deterministic whatever order DDS delivers the topics in.

`on_depth`, `on_imu` and `on_command` are the whole handling of one input message (duplicate
stamps, rejection and its counter, then processing): the observer node's callbacks and
`auv_bag reestimate` both call them, so a re-estimate runs exactly what the live node ran. An
observer that does not use the imu is handed NaN pitch and pitch rate whether or not the imu
of that sample arrived first, so what it computes never depends on the arrival order.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from auv_model.command import check_command
from auv_model.model import Measurement
from auv_observer_node.observers.base import ObserverConfigError, StateObserver

_MAX_GAP_NS = 1_000_000_000      # a gap above 1 s between samples re-initialises the observer
_MAX_PENDING = 100

Estimates = list[tuple[int, np.ndarray]]


class InitialEstimateError(ObserverConfigError):
    """The initial estimate given is not 4 finite numbers."""


def initial_estimate(from_measurement: bool, values: Sequence[float]) -> np.ndarray | None:
    """The observer's start: None (from the first measurement) or the 4 given values
    [z, theta, w, q]; InitialEstimateError unless they are 4 finite numbers."""
    if from_measurement:
        return None
    values = list(values)
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise InitialEstimateError('initial_estimate must be 4 finite numbers')
    return np.array(values, dtype=float)


@dataclass(frozen=True)
class InputOutcome:
    """What one input message produced: the (stamp, estimate) pairs to publish, in order (for
    a repeated depth stamp, the latest estimate again), and the counter key it was rejected
    under (None if accepted)."""

    estimates: Estimates = field(default_factory=list)
    rejected: str | None = None


@dataclass
class _Sample:
    depth: float | None = None
    pitch: float = math.nan
    pitch_rate: float = math.nan


@dataclass
class EstimatorRunner:
    observer: StateObserver
    initial_estimate: np.ndarray | None = None   # None: initialise from the first measurement
    last_stamp_ns: int | None = None
    command: float = 0.0
    command_stamp_ns: int | None = None
    counters: Counter = field(default_factory=Counter)
    _pending: dict[int, _Sample] = field(default_factory=dict)
    _estimate: np.ndarray | None = None
    _last_measurement: Measurement | None = None   # what the observer was handed last
    _last_sample: _Sample | None = None            # the newest sample processed, imu included
    _restart: bool = False                         # reset at the next sample (observer switch)

    # --- one input message (the node's callbacks, auv_bag reestimate) ------------------
    def on_depth(self, stamp_ns: int, depth: float, wait_for_command: bool,
                 process: bool = True) -> InputOutcome:
        """A depth reading. A repeat of the newest processed stamp (a lockstep republish)
        returns the latest estimate to publish again; otherwise the reading is stored and,
        with `process`, every ready sample is processed (process_ready)."""
        if self.is_duplicate(stamp_ns):
            latest = self.latest()
            return InputOutcome([] if latest is None else [latest])
        if not self.add_depth(stamp_ns, depth):
            return InputOutcome(rejected='depth_not_finite')
        return InputOutcome(self._ready(wait_for_command, process))

    def on_imu(self, stamp_ns: int, pitch: float, pitch_rate: float, wait_for_command: bool,
               process: bool = True) -> InputOutcome:
        """An imu reading (pitch from the orientation, pitch rate). A repeat of the newest
        processed stamp only completes that sample's record (see replace_observer)."""
        if self.is_duplicate(stamp_ns):
            if math.isfinite(pitch) and math.isfinite(pitch_rate):
                self._complete_last_sample(pitch, pitch_rate)
            return InputOutcome()
        if not self.add_imu(stamp_ns, pitch, pitch_rate):
            return InputOutcome(rejected='imu_not_finite')
        return InputOutcome(self._ready(wait_for_command, process))

    def on_command(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                   wait_for_command: bool, process: bool = True) -> InputOutcome:
        """A stern_plane_cmd (JointState names and positions), checked as the sim checks it
        but without a limit (auv_model.command.check_command); rejections are counted as
        `command_<reason>`."""
        check = check_command(names, positions, limit=0.0)
        if check.rejected is not None:
            key = f'command_{check.rejected}'
            self.counters[key] += 1
            return InputOutcome(rejected=key)
        self.add_command(stamp_ns, check.value)
        return InputOutcome(self._ready(wait_for_command, process))

    def _ready(self, wait_for_command: bool, process: bool) -> Estimates:
        return self.process_ready(wait_for_command) if process else []

    # --- inputs (return False when the value was rejected) ------------------------------
    def add_depth(self, stamp_ns: int, depth: float) -> bool:
        if not math.isfinite(depth):
            self.counters['depth_not_finite'] += 1
            return False
        self._slot(stamp_ns).depth = depth
        return True

    def add_imu(self, stamp_ns: int, pitch: float, pitch_rate: float) -> bool:
        if not (math.isfinite(pitch) and math.isfinite(pitch_rate)):
            self.counters['imu_not_finite'] += 1
            return False
        slot = self._slot(stamp_ns)
        slot.pitch, slot.pitch_rate = pitch, pitch_rate
        return True

    def add_command(self, stamp_ns: int, value: float) -> bool:
        if not math.isfinite(value):
            self.counters['command_not_finite'] += 1
            return False
        if self.command_stamp_ns is None or stamp_ns >= self.command_stamp_ns:
            self.command, self.command_stamp_ns = value, stamp_ns
        return True

    def _slot(self, stamp_ns: int) -> _Sample:
        if len(self._pending) >= _MAX_PENDING:
            self._pending.pop(min(self._pending))
            self.counters['dropped_samples'] += 1
        return self._pending.setdefault(stamp_ns, _Sample())

    # --- processing -----------------------------------------------------------------------
    def _complete(self, sample: _Sample) -> bool:
        if sample.depth is None:
            return False
        return not self.observer.uses_imu or math.isfinite(sample.pitch)

    def is_duplicate(self, stamp_ns: int) -> bool:
        """A repeat of the sample already processed (a lockstep republish)."""
        return self.last_stamp_ns is not None and stamp_ns == self.last_stamp_ns

    def process_ready(self, wait_for_command: bool) -> Estimates:
        """Process every complete pending sample in stamp order; with `wait_for_command`, a
        sample waits for the command answering the previous one unless a newer sample is
        already complete. Returns the (stamp, estimate) pairs produced."""
        produced = []
        for stamp in sorted(self._pending):
            if self.last_stamp_ns is not None and stamp <= self.last_stamp_ns:
                del self._pending[stamp]
                continue
            sample = self._pending[stamp]
            if not self._complete(sample):
                continue
            if wait_for_command and self.last_stamp_ns is not None and (
                    self.command_stamp_ns is None
                    or self.command_stamp_ns < self.last_stamp_ns):
                newer = any(s > stamp and self._complete(v) for s, v in self._pending.items())
                if not newer:
                    break
                self.counters['processed_without_command'] += 1
            del self._pending[stamp]
            produced.append((stamp, self._incorporate(stamp, sample)))
        return produced

    def process_latest(self) -> Estimates:
        """Real-time mode: process only the newest complete sample, with the latest command."""
        complete = [s for s, v in self._pending.items() if self._complete(v)
                    and (self.last_stamp_ns is None or s > self.last_stamp_ns)]
        if not complete:
            return []
        stamp = max(complete)
        sample = self._pending[stamp]
        for s in [s for s in self._pending if s <= stamp]:
            del self._pending[s]
        return [(stamp, self._incorporate(stamp, sample))]

    def _measurement(self, observer: StateObserver, sample: _Sample) -> Measurement:
        """What `observer` is handed: the imu values only if it uses the imu."""
        if observer.uses_imu:
            return Measurement(sample.depth, sample.pitch, sample.pitch_rate)
        return Measurement(sample.depth, math.nan, math.nan)

    def _incorporate(self, stamp_ns: int, sample: _Sample) -> np.ndarray:
        measurement = self._measurement(self.observer, sample)
        gap = None if self.last_stamp_ns is None else stamp_ns - self.last_stamp_ns
        if gap is None or gap > _MAX_GAP_NS or self._restart:
            if gap is not None and gap > _MAX_GAP_NS:
                self.counters['reinitialised_after_gap'] += 1
            self.observer.reset(measurement, self.initial_estimate if gap is None else None)
            self._restart = False
        else:
            self.observer.update(measurement, self.command, gap * 1e-9)
        self.last_stamp_ns = stamp_ns
        self._last_measurement = measurement
        self._last_sample = sample
        self._estimate = self.observer.estimate()
        return self._estimate

    def latest(self) -> tuple[int, np.ndarray] | None:
        if self._estimate is None or self.last_stamp_ns is None:
            return None
        return self.last_stamp_ns, self._estimate

    # --- observer switch ------------------------------------------------------------------
    def replace_observer(self, observer: StateObserver) -> None:
        """Switch observer; the new one starts from the newest sample processed. If it uses
        the imu and that sample's imu has not arrived yet, it starts when the imu arrives or
        from the next sample, whichever comes first (never from a NaN pitch)."""
        self.observer = observer
        self._restart = False
        if self._last_sample is None:
            return
        if observer.uses_imu and not math.isfinite(self._last_sample.pitch):
            self._restart = True
            return
        self._reset_from_last_sample()

    def _complete_last_sample(self, pitch: float, pitch_rate: float) -> None:
        """The imu of the newest processed sample, arriving after it was processed."""
        sample = self._last_sample
        if sample is None or math.isfinite(sample.pitch):
            return
        sample.pitch, sample.pitch_rate = pitch, pitch_rate
        if self._restart:
            self._restart = False
            self._reset_from_last_sample()

    def _reset_from_last_sample(self) -> None:
        measurement = self._measurement(self.observer, self._last_sample)
        self.observer.reset(measurement, None)
        self._last_measurement = measurement
        self._estimate = self.observer.estimate()
