"""ROS-free scheduling of an observer over stamped measurements and the stern-plane angle.

Each sample k (stamp t_k) is processed once: the observer propagates from t_(k-1) with the
fin angle held over that interval and incorporates the depth (and imu, if it uses it) of t_k.
Which angle is `fin_input` (FIN_INPUTS):
- APPLIED (default): the sim's `stern_plane`, the fin's position sensor, stamped t_k with the
  angle the fin had at t_k. With the ideal actuator that is exactly the angle held over
  [t_(k-1), t_k) (command + input uncertainty, clipped to the fin limit); with a lag it is
  the fin's end position, which the observer holds over the whole interval (docs/observers.md
  measures what that costs). Sample k is complete when its depth, its imu (if the observer
  uses it) and its angle have arrived, in any order: it never waits for the controller, and
  a lockstep run is deterministic whatever order DDS delivers the topics in.
- COMMAND: the controller's `stern_plane_cmd` stamped t_(k-1), held (a vehicle with no fin
  position sensor). In event mode (lockstep) a sample waits until the command answering
  sample k-1 has arrived, which makes lockstep deterministic.
A sample that re-initialises the observer needs no angle in either mode.

`on_depth`, `on_imu`, `on_fin` and `on_command` are the whole handling of one input message
(stamp checks, plausibility, duplicates, rejection and its counter, then processing): the
observer node's callbacks and `auv_bag reestimate` both call them, so a re-estimate runs
exactly what the live node ran. The applied angle is checked as a command is
(auv_model.command.check_command: one `stern_plane` joint, a finite position within the
plausible command bound; rejections counted as `fin_<reason>`); a repeat of the newest
processed stamp is ignored, as a repeated imu is. An observer that does not use the imu is
handed NaN pitch and pitch rate whether or not the imu of that sample arrived first, so what
it computes never depends on the arrival order.

What is never processed (each counted under its key, auv_model.plausibility):
- a value beyond the vehicle's PlausibleRange or not finite ('depth_implausible',
  'imu_implausible', 'fin_implausible', 'command_implausible', '..._not_finite'), an imu
  orientation that is not a unit quaternion of a pure pitch ('imu_orientation_invalid',
  ORIENTATION_TOLERANCE);
- a stamp more than `future_tolerance_ns` ahead of the receiver's clock ('stamp_in_future'):
  it never becomes the newest stamp or a pending sample, so it blocks nothing; a stamp more
  than STAMP_MAX_AGE behind that clock ('stamp_too_old': a stale or foreign sample).
Time: a stamp more than MAX_GAP_NS behind the newest processed sample, yet current by the
receiver's clock (the clock went back with it: a restarted lockstep sim, a bag replayed from
its start), starts a new timeline: the observer re-initialises from that measurement
('time_jumped_back'); a smaller step back is a reordering and is dropped. A gap of
more than MAX_GAP_NS between samples re-initialises it too ('reinitialised_after_gap').
An estimate that leaves the PlausibleRange (a diverged observer), or an observer step that
raises ('observer_failed'), is never returned: it is counted ('estimate_implausible',
'estimate_not_finite') and the observer re-initialises from the next measurement, which then
needs no angle to be processed. NOTICES says what each such event means; the node logs it.

Re-initialisation (any of the above, never the first sample, which starts from
initial_estimate or from the depth with the rest 0): the observer starts from the depth of
the sample, the pitch and pitch rate of the newest imu reading stamped at most MAX_GAP_NS
before it (the sample's own when it has one; the gap rule of the depth), 0 only when there is
none, and heave velocity 0: it is not measured, and the observer's own estimate is no better
(more than 1 s old after a gap, of another timeline after a jump, diverged after a failure).
So that this does not depend on the arrival order, an observer without imu that
re-initialises waits for the sample's imu, once any imu has arrived, until a newer sample
has its depth (then it starts from the newest imu there is).
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from auv_model.command import check_command
from auv_model.model import Measurement
from auv_model.plausibility import (PlausibleRange, future_tolerance_ns, stamp_in_future,
                                    stamp_too_old)
from auv_observer_node.observers.base import ObserverConfigError, StateObserver

MAX_GAP_NS = 1_000_000_000   # a gap above 1 s between samples re-initialises the observer
_MAX_PENDING = 100
# |quaternion norm - 1|, |x| and |z| of an imu orientation above this are not a pure pitch
# (the sim's quaternions are exact to 1e-16; 1e-3 admits a single-precision or renormalised
# one, and a roll or yaw of ~0.1 degree).
ORIENTATION_TOLERANCE = 1e-3
# The exceptions an observer step can raise on numbers it was not designed for, counted,
# never propagated: e.g. hgo_full's sampled design for two samples 1 ns apart (not observable:
# ObserverConfigError, found by tests/test_fuzz_runner.py), an overflow in math.*.
_OBSERVER_FAILURES = (ArithmeticError, ValueError)

# Counter keys that are not a rejected input but a change of the estimate the user must hear
# about (the node logs each one, throttled), with what happened.
NOTICES = {
    'reinitialised_after_gap': 'more than 1 s between samples: re-initialised from the '
                               'measurement',
    'time_jumped_back': 'the stamps jumped back more than 1 s (a restarted sim, a replayed '
                        'bag): new timeline, re-initialised from the measurement',
    'command_time_jumped_back': 'the command stamps jumped back more than 1 s: new timeline '
                                'of commands',
    'estimate_implausible': 'the estimate left the plausible range (a diverged observer): '
                            'not published, re-initialising from the next measurement',
    'estimate_not_finite': 'the estimate is not finite: not published, re-initialising from '
                           'the next measurement',
    'observer_failed': 'the observer step failed: not published, re-initialising from the '
                       'next measurement',
}

# Every counter key that is not a rejected input.
EVENT_KEYS = frozenset({*NOTICES, 'processed_without_command', 'dropped_samples'})

Estimates = list[tuple[int, np.ndarray]]

APPLIED = 'applied'     # fin_input: the fin's measured angle (the sim's stern_plane)
COMMAND = 'command'     # fin_input: the controller's command (no fin position sensor)
FIN_INPUTS = (APPLIED, COMMAND)


class InitialEstimateError(ObserverConfigError):
    """The initial estimate given is not 4 finite numbers."""


class FinInputError(ObserverConfigError):
    """A fin_input that is not one of FIN_INPUTS."""


def check_fin_input(fin_input: object) -> str:
    """`fin_input` if it is one of FIN_INPUTS, else FinInputError saying what is valid."""
    if fin_input not in FIN_INPUTS:
        raise FinInputError(f'fin_input {fin_input!r}: valid are {", ".join(FIN_INPUTS)}')
    return str(fin_input)


def initial_estimate(from_measurement: bool, values: Sequence[float]) -> np.ndarray | None:
    """The observer's start: None (from the first measurement) or the 4 given values
    [z, theta, w, q]; InitialEstimateError unless they are 4 finite numbers."""
    if from_measurement:
        return None
    values = list(values)
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise InitialEstimateError('initial_estimate must be 4 finite numbers')
    return np.array(values, dtype=float)


def orientation_violation(x: float, y: float, z: float, w: float,
                          tolerance: float = ORIENTATION_TOLERANCE) -> str | None:
    """None if (x, y, z, w) is a unit quaternion of a rotation about body y alone (the only
    rotation the diving-plane model has), else the counter key."""
    if not all(math.isfinite(v) for v in (x, y, z, w)):
        return 'imu_not_finite'
    if abs(math.hypot(x, y, z, w) - 1.0) > tolerance or abs(x) > tolerance \
            or abs(z) > tolerance:
        return 'imu_orientation_invalid'
    return None


def observer_none_refusal(subscribers: Sequence[str]) -> str | None:
    """Why `observer: none` must not be set at run time while the nodes `subscribers` listen to
    state_estimate (None if nobody does): the estimate would stop under them."""
    if not subscribers:
        return None
    names = ', '.join(sorted(subscribers))
    verb = 'subscribes' if len(subscribers) == 1 else 'subscribe'
    return (f'observer none would stop state_estimate while {names} {verb} to it; remap the '
            'controller to ground_truth first')


@dataclass(frozen=True)
class InputOutcome:
    """What one input message produced: the (stamp, estimate) pairs to publish, in order (for
    a repeated depth stamp, the latest estimate again), the counter key it was rejected under
    (None if accepted) and the NOTICES keys it caused, in order."""

    estimates: Estimates = field(default_factory=list)
    rejected: str | None = None
    notices: tuple[str, ...] = ()


@dataclass
class _Sample:
    depth: float | None = None
    pitch: float = math.nan
    pitch_rate: float = math.nan
    fin: float = math.nan        # the applied angle held over the interval ending here


@dataclass
class EstimatorRunner:
    observer: StateObserver
    bounds: PlausibleRange                       # the vehicle's (plausible_range(profile))
    initial_estimate: np.ndarray | None = None   # None: initialise from the first measurement
    future_tolerance_ns: int = future_tolerance_ns(False, 0.0)   # the node sets lockstep's
    fin_input: str = APPLIED                     # FIN_INPUTS: which angle the observer uses
    last_stamp_ns: int | None = None
    command: float = 0.0
    command_stamp_ns: int | None = None
    counters: Counter = field(default_factory=Counter)
    _pending: dict[int, _Sample] = field(default_factory=dict)
    _estimate: np.ndarray | None = None
    _last_measurement: Measurement | None = None   # what the observer was handed last
    _last_sample: _Sample | None = None            # the newest sample processed, imu included
    _restart: bool = False       # reset from the next sample (observer switch, bad estimate)
    _started: bool = False       # the first sample (initial_estimate) has been processed
    _imu_seen: bool = False      # an imu reading was accepted (re-initialisations wait for one)
    # (stamp, pitch, pitch rate) of the newest imu readings of this timeline, arrival order
    _imus: deque = field(default_factory=lambda: deque(maxlen=_MAX_PENDING))
    _notices: list[str] = field(default_factory=list)
    _fin_seen: bool = False      # an applied angle was accepted (diagnostics: none yet)
    # stamp -> the observer's covariance (None: it has none) of the estimate of that stamp
    _covariances: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.fin_input = check_fin_input(self.fin_input)

    # --- one input message (the node's callbacks, auv_bag reestimate) ------------------
    def on_depth(self, stamp_ns: int, depth: float, now_ns: int, wait_for_command: bool,
                 process: bool = True) -> InputOutcome:
        """A depth reading received at `now_ns` (the receiver's clock). A repeat of the newest
        processed stamp (a lockstep republish) returns the latest estimate to publish again;
        otherwise the reading is stored and, with `process`, every ready sample is processed
        (process_ready)."""
        self._notices = []
        rejected = self._stamp_rejection(stamp_ns, now_ns) or self.bounds.depth_violation(depth)
        if rejected is not None:
            return self._rejected(rejected)
        if self.is_duplicate(stamp_ns):
            latest = self.latest()
            return InputOutcome([] if latest is None else [latest])
        self._follow_timeline(stamp_ns)
        self._slot(stamp_ns).depth = depth
        return self._outcome(wait_for_command, process)

    def on_imu(self, stamp_ns: int, pitch: float, pitch_rate: float, now_ns: int,
               wait_for_command: bool, process: bool = True,
               orientation: Sequence[float] | None = None) -> InputOutcome:
        """An imu reading: pitch (from the orientation), pitch rate and, when the message had
        one, the orientation quaternion (x, y, z, w) it came from. A repeat of the newest
        processed stamp only completes that sample's record (see replace_observer)."""
        self._notices = []
        rejected = self._stamp_rejection(stamp_ns, now_ns) \
            or (None if orientation is None else orientation_violation(*orientation)) \
            or self.bounds.imu_violation(pitch, pitch_rate)
        if rejected is not None:
            return self._rejected(rejected)
        self._imu_seen = True
        if self.is_duplicate(stamp_ns):
            self._imus.append((stamp_ns, pitch, pitch_rate))
            self._complete_last_sample(pitch, pitch_rate)
            return InputOutcome()
        self._follow_timeline(stamp_ns)
        self._imus.append((stamp_ns, pitch, pitch_rate))
        slot = self._slot(stamp_ns)
        slot.pitch, slot.pitch_rate = pitch, pitch_rate
        return self._outcome(wait_for_command, process)

    def on_fin(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
               now_ns: int, wait_for_command: bool, process: bool = True) -> InputOutcome:
        """The applied stern-plane angle (the sim's `stern_plane` JointState, stamped t_k: the
        angle held over the interval that ended at t_k), checked as a command is
        (check_command without a fin limit; rejections counted as `fin_<reason>`). It is part
        of sample t_k, like the imu: a repeat of the newest processed stamp is ignored. With
        fin_input COMMAND it is checked and stored but not used."""
        angle = self._checked_angle('fin', stamp_ns, names, positions, now_ns)
        if isinstance(angle, InputOutcome):
            return angle
        self._fin_seen = True
        if self.is_duplicate(stamp_ns):
            return InputOutcome()
        self._follow_timeline(stamp_ns)
        self._slot(stamp_ns).fin = angle
        return self._outcome(wait_for_command, process)

    def on_command(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                   now_ns: int, wait_for_command: bool, process: bool = True) -> InputOutcome:
        """A stern_plane_cmd (JointState names and positions), checked as the sim checks it
        but without a fin limit (auv_model.command.check_command, the default plausibility
        bound); rejections are counted as `command_<reason>`. With fin_input APPLIED it is
        held but not used."""
        angle = self._checked_angle('command', stamp_ns, names, positions, now_ns)
        if isinstance(angle, InputOutcome):
            return angle
        self.add_command(stamp_ns, angle)
        return self._outcome(wait_for_command, process)

    def _checked_angle(self, kind: str, stamp_ns: int, names: Sequence[str],
                       positions: Sequence[float], now_ns: int) -> float | InputOutcome:
        """The stern-plane angle of a JointState (`kind` 'fin' or 'command'), or the
        rejection (stamp, then check_command without a fin limit, counted as
        `<kind>_<reason>`)."""
        self._notices = []
        rejected = self._stamp_rejection(stamp_ns, now_ns)
        if rejected is not None:
            return self._rejected(rejected)
        check = check_command(names, positions, limit=0.0)
        if check.rejected is not None:
            return self._rejected(f'{kind}_{check.rejected}')
        return check.value

    def _stamp_rejection(self, stamp_ns: int, now_ns: int) -> str | None:
        if stamp_in_future(stamp_ns, now_ns, self.future_tolerance_ns):
            return 'stamp_in_future'
        if stamp_too_old(stamp_ns, now_ns):
            return 'stamp_too_old'
        return None

    def _rejected(self, key: str) -> InputOutcome:
        self.counters[key] += 1
        return InputOutcome(rejected=key)

    def _outcome(self, wait_for_command: bool, process: bool) -> InputOutcome:
        estimates = self.process_ready(wait_for_command) if process else []
        return InputOutcome(estimates, notices=tuple(self._notices))

    def _notice(self, key: str) -> None:
        self.counters[key] += 1
        self._notices.append(key)

    # --- inputs ---------------------------------------------------------------------------
    def add_command(self, stamp_ns: int, value: float) -> bool:
        """Hold `value` from `stamp_ns` on unless a newer command is held (a command more than
        MAX_GAP_NS older than the held one starts a new timeline of commands); False if the
        value is not finite."""
        if not math.isfinite(value):
            self.counters['command_not_finite'] += 1
            return False
        held = self.command_stamp_ns
        if held is not None and stamp_ns < held - MAX_GAP_NS:
            self._notice('command_time_jumped_back')
            held = None
        if held is None or stamp_ns >= held:
            self.command, self.command_stamp_ns = value, stamp_ns
        return True

    def _follow_timeline(self, stamp_ns: int) -> None:
        """A sample more than MAX_GAP_NS behind the newest processed one starts a new timeline:
        nothing of the old one is kept but the held command's value, and the sample
        re-initialises the observer (from the measurement, not initial_estimate)."""
        if self.last_stamp_ns is None or stamp_ns >= self.last_stamp_ns - MAX_GAP_NS:
            return
        self._notice('time_jumped_back')
        self._pending.clear()
        self._imus.clear()
        self.last_stamp_ns = None
        self._estimate = None
        if self.command_stamp_ns is not None and self.command_stamp_ns > stamp_ns:
            self.command_stamp_ns = None          # the old timeline's: wait for a new one

    def _slot(self, stamp_ns: int) -> _Sample:
        if len(self._pending) >= _MAX_PENDING and stamp_ns not in self._pending:
            self._pending.pop(min(self._pending))
            self.counters['dropped_samples'] += 1
        return self._pending.setdefault(stamp_ns, _Sample())

    # --- processing -----------------------------------------------------------------------
    def _complete(self, stamp_ns: int, sample: _Sample) -> bool:
        if sample.depth is None:
            return False
        if self.fin_input == APPLIED and not math.isfinite(sample.fin) \
                and not self._resets_at(stamp_ns):
            return False                 # an update needs the angle applied up to t_k
        if math.isfinite(sample.pitch):
            return True
        return not self.observer.uses_imu and not self._awaits_imu(stamp_ns)

    def _awaits_imu(self, stamp_ns: int) -> bool:
        """An observer without imu re-initialising from sample `stamp_ns` waits for that
        sample's imu (its pitch and pitch rate), once any imu has arrived, until a newer sample
        has its depth: the start then does not depend on which of the two arrived first."""
        return self._imu_seen and self._started and self._resets_at(stamp_ns) and not any(
            s > stamp_ns and v.depth is not None for s, v in self._pending.items())

    def is_duplicate(self, stamp_ns: int) -> bool:
        """A repeat of the sample already processed (a lockstep republish)."""
        return self.last_stamp_ns is not None and stamp_ns == self.last_stamp_ns

    def _resets_at(self, stamp_ns: int) -> bool:
        """Sample `stamp_ns` re-initialises the observer (so it needs no angle)."""
        return self.last_stamp_ns is None or self._restart \
            or stamp_ns - self.last_stamp_ns > MAX_GAP_NS

    def process_ready(self, wait_for_command: bool) -> Estimates:
        """Process every complete pending sample in stamp order (a sample whose input never
        completes is passed over once a newer one is complete). With fin_input COMMAND and
        `wait_for_command`, a sample that is not a re-initialisation waits for the command
        answering the previous one unless a newer sample is already complete; with APPLIED
        nothing waits for a command (the angle is part of the sample). Returns the (stamp,
        estimate) pairs produced (an implausible estimate is not among them)."""
        produced = []
        wait_for_command = wait_for_command and self.fin_input == COMMAND
        for stamp in sorted(self._pending):
            if self.last_stamp_ns is not None and stamp <= self.last_stamp_ns:
                del self._pending[stamp]
                continue
            sample = self._pending[stamp]
            if not self._complete(stamp, sample):
                continue
            if wait_for_command and not self._resets_at(stamp) and (
                    self.command_stamp_ns is None
                    or self.command_stamp_ns < self.last_stamp_ns):
                newer = any(s > stamp and self._complete(s, v)
                            for s, v in self._pending.items())
                if not newer:
                    break
                self.counters['processed_without_command'] += 1
            del self._pending[stamp]
            estimate = self._incorporate(stamp, sample)
            if estimate is not None:
                produced.append((stamp, estimate))
        return produced

    def process_latest(self) -> InputOutcome:
        """Trigger timer: process only the newest complete sample, with the latest command
        (COMMAND) or that sample's applied angle (APPLIED), held since the sample processed
        before it."""
        self._notices = []
        complete = [s for s, v in self._pending.items() if self._complete(s, v)
                    and (self.last_stamp_ns is None or s > self.last_stamp_ns)]
        if not complete:
            return InputOutcome()
        stamp = max(complete)
        sample = self._pending[stamp]
        for s in [s for s in self._pending if s <= stamp]:
            del self._pending[s]
        estimate = self._incorporate(stamp, sample)
        return InputOutcome([] if estimate is None else [(stamp, estimate)],
                            notices=tuple(self._notices))

    def _measurement(self, observer: StateObserver, sample: _Sample) -> Measurement:
        """What `observer` is handed: the imu values only if it uses the imu."""
        if observer.uses_imu:
            return Measurement(sample.depth, sample.pitch, sample.pitch_rate)
        return Measurement(sample.depth, math.nan, math.nan)

    def _incorporate(self, stamp_ns: int, sample: _Sample) -> np.ndarray | None:
        """Reset or update the observer with the sample; the estimate, or None (counted) if
        it left the plausible range, in which case the next sample re-initialises."""
        measurement = self._measurement(self.observer, sample)
        gap = None if self.last_stamp_ns is None else stamp_ns - self.last_stamp_ns
        try:
            # Over- and underflow are caught by the range check of the result.
            with np.errstate(over='ignore', invalid='ignore', under='ignore'):
                if self._resets_at(stamp_ns):
                    if gap is not None and gap > MAX_GAP_NS:
                        self._notice('reinitialised_after_gap')
                    if not self._started:
                        start = self.initial_estimate
                    elif self._restart and self._estimate is not None and gap is not None \
                            and gap <= MAX_GAP_NS:
                        start = self._carried_estimate(sample)   # a switch that waited
                    else:
                        start = self._reinitialisation(stamp_ns, sample)
                    self._started, self._restart = True, False
                    self.observer.reset(measurement, start)
                else:
                    self.observer.update(measurement, self.fin_angle(sample), gap * 1e-9)
                estimate = self.observer.estimate()
            violation = self.bounds.state_violation(estimate, 'estimate')
        except _OBSERVER_FAILURES:
            violation = 'observer_failed'
        self.last_stamp_ns = stamp_ns
        self._last_measurement = measurement
        self._last_sample = sample
        if violation is not None:
            self._notice(violation)
            self._estimate, self._restart = None, True
            return None
        self._estimate = estimate
        self._record_covariance(stamp_ns)
        return estimate

    def fin_angle(self, sample: _Sample) -> float:
        """The angle the observer holds from the previous sample to `sample`: the sample's
        applied angle (APPLIED) or the newest command held (COMMAND)."""
        return sample.fin if self.fin_input == APPLIED else self.command

    def _record_covariance(self, stamp_ns: int) -> None:
        """Keep the observer's covariance (observers/base.py `covariance`, None when it has
        none) of the estimate of `stamp_ns`, for covariance_at; the newest _MAX_PENDING."""
        covariance = getattr(self.observer, 'covariance', lambda: None)()
        self._covariances[stamp_ns] = None if covariance is None \
            else np.array(covariance, dtype=float)
        if len(self._covariances) > _MAX_PENDING:
            self._covariances.pop(next(iter(self._covariances)))

    def covariance_at(self, stamp_ns: int) -> np.ndarray | None:
        """The 4x4 error covariance on [z, theta, w, q] the observer had with its estimate of
        `stamp_ns` (one of the newest _MAX_PENDING returned), None if it has none."""
        return self._covariances.get(stamp_ns)

    def awaiting_fin(self) -> bool:
        """fin_input APPLIED, no applied angle ever accepted, and a sample waits for one: the
        stern_plane topic is missing (a vehicle without a fin sensor needs COMMAND)."""
        return self.fin_input == APPLIED and not self._fin_seen and any(
            v.depth is not None for v in self._pending.values())

    def _reinitialisation(self, stamp_ns: int, sample: _Sample) -> np.ndarray:
        """Where a re-initialised observer starts (module docstring): [the sample's depth,
        the pitch of the newest imu reading at most MAX_GAP_NS older than the sample (the
        sample's own if it has one), 0 heave velocity, that reading's pitch rate]; pitch and
        pitch rate 0 when there is no such reading. Heave velocity is not measured, and the
        observer's own estimate is no better: over 1 s old after a gap, of another timeline
        after a jump, diverged after a failure."""
        pitch, rate = sample.pitch, sample.pitch_rate
        if not math.isfinite(pitch):
            recent = [imu for imu in self._imus if 0 <= stamp_ns - imu[0] <= MAX_GAP_NS]
            _, pitch, rate = max(reversed(recent), key=lambda imu: imu[0],
                                 default=(0, 0.0, 0.0))
        return np.array([sample.depth, pitch, 0.0, rate])

    def rejections(self) -> dict[str, int]:
        """The counters of rejected inputs (every key but EVENT_KEYS)."""
        return {k: v for k, v in self.counters.items() if k not in EVENT_KEYS}

    def events(self) -> dict[str, int]:
        """The counters of what happened to the estimate (EVENT_KEYS)."""
        return {k: v for k, v in self.counters.items() if k in EVENT_KEYS}

    def latest(self) -> tuple[int, np.ndarray] | None:
        if self._estimate is None or self.last_stamp_ns is None:
            return None
        return self.last_stamp_ns, self._estimate

    def prepare_next(self) -> None:
        """After an estimate went out: let the observer precompute what its next update needs
        that does not depend on the sample (StateObserver.prepare), for the interval
        _incorporate computes for the next nominal sample (gap * 1e-9, gap = its sample period
        in ns). Nothing when the next sample re-initialises. An exception of prepare leaves
        nothing prepared and is not counted here: the next update computes the same from the
        same posterior and, if that fails, counts 'observer_failed' as any step failure."""
        prepare = getattr(self.observer, 'prepare', None)
        if prepare is None or self._restart or self._estimate is None \
                or self.last_stamp_ns is None:
            return
        gap = round(self.observer.sample_period * 1e9)
        try:
            with np.errstate(over='ignore', invalid='ignore', under='ignore'):
                prepare(gap * 1e-9)
        except _OBSERVER_FAILURES:
            pass

    # --- observer switch ------------------------------------------------------------------
    def replace_observer(self, observer: StateObserver) -> None:
        """Switch observer (another one, or the same with new gains): bumpless, the new one
        starts at the newest sample processed from the current estimate, with the states that
        sample measures (depth; pitch and pitch rate when its imu is there) taken from the
        measurement (`_carried_estimate`). Starting from the measurement alone would set the
        unmeasured states to 0 at every gain change, a kick to the controller each time. If the
        new observer uses the imu and that sample's imu has not arrived yet, it starts when the
        imu arrives or from the next sample (the estimate carried to it, unless a gap came
        between), whichever comes first (never from a NaN pitch)."""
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
        if self._restart and self._estimate is not None:
            self._restart = False
            self._reset_from_last_sample()

    def _reset_from_last_sample(self) -> None:
        measurement = self._measurement(self.observer, self._last_sample)
        self.observer.reset(measurement, self._carried_estimate())
        self._last_measurement = measurement
        self._estimate = self.observer.estimate()
        if self.last_stamp_ns is not None:
            self._record_covariance(self.last_stamp_ns)

    def _carried_estimate(self, sample: _Sample | None = None) -> np.ndarray | None:
        """What a switched-to observer starts from: the current estimate with the measured
        states of `sample` (default: the newest processed) in place of their estimates; None
        (start from the measurement) when there is no current estimate."""
        if self._estimate is None:
            return None
        carried = np.array(self._estimate, dtype=float)
        sample = self._last_sample if sample is None else sample
        carried[0] = sample.depth
        if math.isfinite(sample.pitch) and math.isfinite(sample.pitch_rate):
            carried[1], carried[3] = sample.pitch, sample.pitch_rate
        return carried
