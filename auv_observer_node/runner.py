"""ROS-free scheduling of an observer over stamped measurements and commands.

Each sample k (stamp t_k) is processed once: the observer propagates from t_(k-1) with the
command held over that interval and incorporates the depth (and imu, if it uses it) of t_k.
In event mode (lockstep) a sample waits until the command answering sample k-1 has arrived,
so that a lockstep run is deterministic whatever order DDS delivers the topics in.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from auv_model.model import Measurement
from auv_observer_node.observers.base import StateObserver

_MAX_GAP_NS = 1_000_000_000      # a gap above 1 s between samples re-initialises the observer
_MAX_PENDING = 100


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
    _last_measurement: Measurement | None = None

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

    def process_ready(self, wait_for_command: bool) -> list[tuple[int, np.ndarray]]:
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

    def process_latest(self) -> list[tuple[int, np.ndarray]]:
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

    def _incorporate(self, stamp_ns: int, sample: _Sample) -> np.ndarray:
        measurement = Measurement(sample.depth, sample.pitch, sample.pitch_rate)
        gap = None if self.last_stamp_ns is None else stamp_ns - self.last_stamp_ns
        if gap is None or gap > _MAX_GAP_NS:
            if gap is not None:
                self.counters['reinitialised_after_gap'] += 1
            self.observer.reset(measurement, self.initial_estimate if gap is None else None)
        else:
            self.observer.update(measurement, self.command, gap * 1e-9)
        self.last_stamp_ns = stamp_ns
        self._last_measurement = measurement
        self._estimate = self.observer.estimate()
        return self._estimate

    def latest(self) -> tuple[int, np.ndarray] | None:
        if self._estimate is None or self.last_stamp_ns is None:
            return None
        return self.last_stamp_ns, self._estimate

    def replace_observer(self, observer: StateObserver) -> None:
        """Switch observer; the new one starts from the newest measurement processed."""
        self.observer = observer
        if self._last_measurement is not None:
            observer.reset(self._last_measurement, None)
            self._estimate = observer.estimate()
