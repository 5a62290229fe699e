"""ROS-free supervision of the controller: the minimum-phase guard (a law that cancels the zero
dynamics is refused on a vehicle whose zero dynamics are unstable), the runtime envelope (pitch
beyond a limit, or cos(pitch) too small for a law that divides by it) and the supervisor that
decides, for each state estimate and each control tick, which command to send and why
(staleness, the latched envelope fallback, rejected inputs, the generated reference of thesis
4.7). Time is injected: every entry point takes stamps in nanoseconds."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import Iterable, Sequence

import numpy as np

from auv_controller_node.laws.base import ControlLaw
from auv_model.analysis import zero_dynamics_eigenvalues
from auv_model.model import DivingPlaneModel
from auv_model.reference import Reference, ReferenceSpec


def zero_dynamics(model: DivingPlaneModel) -> np.ndarray:
    a, b = model.linearize()
    return zero_dynamics_eigenvalues(a, b, model.C)


def guard_refusal(law: type[ControlLaw], model: DivingPlaneModel,
                  laws: Iterable[type[ControlLaw]], profile_name: str) -> str | None:
    """Why `law` may not be engaged on this vehicle, or None if it may."""
    if not law.cancels_zero_dynamics:
        return None
    eigenvalues = zero_dynamics(model)
    if np.all(np.real(eigenvalues) < 0.0):
        return None
    shown = ', '.join(f'{complex(v).real:+.4g}' if abs(complex(v).imag) < 1e-9
                      else f'{complex(v):.4g}' for v in eigenvalues)
    valid = sorted(c.name for c in laws if not c.cancels_zero_dynamics)
    return (f'{law.name} cancels the zero dynamics of the depth output, which are unstable on '
            f'vehicle {profile_name} (eigenvalues {shown}: non-minimum phase); valid laws '
            f'here: {valid}; set allow_unstable_zero_dynamics to engage it anyway for study')


@dataclass(frozen=True)
class Envelope:
    max_pitch: float = math.radians(60.0)     # rad
    min_cos_pitch: float = 0.1

    def violation(self, law: ControlLaw, x: np.ndarray) -> str | None:
        """Why the state is outside the envelope for `law`, or None."""
        pitch = float(x[1])
        if abs(pitch) > self.max_pitch:
            return (f'|pitch| {math.degrees(abs(pitch)):.1f} deg > '
                    f'{math.degrees(self.max_pitch):.1f} deg under {law.name}')
        if law.divides_by_cos_pitch and abs(math.cos(pitch)) < self.min_cos_pitch:
            return (f'|cos(pitch)| {abs(math.cos(pitch)):.3f} < {self.min_cos_pitch} and '
                    f'{law.name} divides by it')
        return None


class Level(IntEnum):
    """Severity of the controller's status (the values of diagnostic_msgs' levels)."""
    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class Status:
    """Which law runs and why: what the node publishes on /diagnostics."""
    level: Level
    message: str
    values: dict[str, object]


class EventKind(Enum):
    """What happened; the node logs each kind at its own severity and throttling."""
    STATE_REJECTED = 'state_rejected'            # warn, throttled with the other rejections
    SETPOINT_REJECTED = 'setpoint_rejected'      # warn, throttled with the other rejections
    COMMAND_NOT_FINITE = 'command_not_finite'    # warn, throttled with the other rejections
    STALE = 'stale'                              # error, throttled (status on entering it)
    LAW_FAILED = 'law_failed'                    # error, throttled
    FALLBACK = 'fallback'                        # error, with a status
    FRESH_AGAIN = 'fresh_again'                  # info, with a status
    SELECTED = 'selected'                        # info, with a status


@dataclass(frozen=True)
class Event:
    kind: EventKind
    text: str                       # the log line
    status: Status | None = None    # a change of status to publish after the line, or None


@dataclass(frozen=True)
class Command:
    value: float                    # stern-plane angle (rad)
    stamp_ns: int                   # the estimate it answers (the tick's time when neutral)


@dataclass(frozen=True)
class ReferenceSample:
    stamp_ns: int
    depth: float                    # m, positive down


@dataclass(frozen=True)
class Decision:
    """What the node does, in this order: log each of `events` (and publish its status),
    publish the generated reference, log each of `command_events` (the law failed, or its
    command was not finite), then send `command`, or resend the last one (`republish`)."""
    events: tuple[Event, ...] = ()
    reference: ReferenceSample | None = None
    command_events: tuple[Event, ...] = ()
    command: Command | None = None
    republish: bool = False


_NOTHING = Decision()


class ControllerSupervisor:
    """The controller's decisions, ROS-free: `on_state` for each estimate, `on_tick` for each
    control period, `on_setpoint` for each depth setpoint, `select`/`configure` for parameter
    changes; `status` says which law runs and why.

    Event mode (`event_driven`): each new estimate is answered at once, with the estimate's
    stamp; a repeated stamp resends the last command (a lockstep republish). Timer mode: each
    tick computes from the latest estimate, stamped with its stamp. Either way an estimate
    older than `stale_periods` periods at a tick makes the command neutral (0 rad, stamped
    with the tick's time) until a fresh one arrives; in event mode nothing is sent before the
    first estimate. A law that leaves the envelope is replaced by the fallback until a law is
    selected again.
    """

    def __init__(self, law: ControlLaw, fallback: ControlLaw, envelope: Envelope,
                 reference_spec: ReferenceSpec, *, period_ns: int, stale_periods: int,
                 event_driven: bool, depth_reference: float, depth_limit: float,
                 profile_name: str) -> None:
        self.law = law                        # what runs
        self.selected = law                   # what the user chose
        self.fallback = fallback
        self.envelope = envelope
        self.reference_spec = reference_spec
        self.period_ns = period_ns
        self.stale_ns = stale_periods * period_ns
        self.event_driven = event_driven
        self.depth_reference = depth_reference
        self.depth_limit = depth_limit
        self.profile_name = profile_name
        self.fallback_reason: str | None = None
        self.fallback_stamp_ns: int | None = None      # the estimate that left the envelope
        self.reference_origin_ns: int | None = None    # t = 0 of a generated reference
        self.state: np.ndarray | None = None
        self.state_stamp_ns: int | None = None
        self.last_command: Command | None = None
        self.stale = False
        self.rejected: Counter[str] = Counter()

    # --- configuration --------------------------------------------------------------------
    def configure(self, fallback: ControlLaw, envelope: Envelope,
                  reference_spec: ReferenceSpec) -> None:
        """New fallback, envelope and reference (a running fallback and the reference's
        origin are kept)."""
        self.fallback, self.envelope, self.reference_spec = fallback, envelope, reference_spec

    def select(self, law: ControlLaw) -> Decision:
        """The user selected `law` (again): it runs, and a fallback latch is cleared."""
        self.selected = self.law = law
        self.fallback_reason = None
        return Decision(events=(Event(EventKind.SELECTED, f'now running {law.describe()}',
                                      self.status()),))

    def set_stale_periods(self, stale_periods: int) -> None:
        self.stale_ns = stale_periods * self.period_ns

    # --- inputs ---------------------------------------------------------------------------
    def on_state(self, state: Sequence[float], stamp_ns: int) -> Decision:
        """A state estimate [z, theta, w, q] stamped `stamp_ns`: rejected when not finite or
        older than the last, a republish when its stamp repeats (event mode), else kept and,
        in event mode, answered."""
        x = np.array(state)
        if not np.all(np.isfinite(x)):
            self.rejected['state_not_finite'] += 1
            return Decision(events=(self._rejection(
                EventKind.STATE_REJECTED, f'rejected state_estimate {x.tolist()} (not finite)'),))
        if self.state_stamp_ns is not None and stamp_ns < self.state_stamp_ns:
            self.rejected['state_out_of_order'] += 1
            return _NOTHING
        if self.event_driven and stamp_ns == self.state_stamp_ns:
            return Decision(republish=self.last_command is not None)
        self.state, self.state_stamp_ns = x, stamp_ns
        if not self.event_driven:
            return _NOTHING
        return self._send(self.law, stamp_ns, [])

    def on_setpoint(self, depth: float) -> Decision:
        """A depth setpoint (m): used when finite and |depth| <= depth_limit, ignored when the
        reference is generated here (our own publications come back)."""
        if self.reference_spec.kind != 'setpoint':
            return _NOTHING
        if not math.isfinite(depth) or abs(depth) > self.depth_limit:
            self.rejected['setpoint_invalid'] += 1
            return Decision(events=(self._rejection(
                EventKind.SETPOINT_REJECTED, f'rejected depth_setpoint {depth!r}: must be '
                f'finite, |z| <= {self.depth_limit:g} m'),))
        self.depth_reference = depth
        return _NOTHING

    def on_tick(self, now_ns: int) -> Decision:
        """The control tick at `now_ns`: neutral when the estimate is stale (or, in timer mode,
        never came); in timer mode the law's command from the latest estimate."""
        stamp = self.state_stamp_ns
        if stamp is not None and now_ns - stamp <= self.stale_ns:
            return _NOTHING if self.event_driven else self._send(self.law, stamp, [])
        if stamp is None and self.event_driven:
            return _NOTHING                   # no estimate yet: the loop has not started
        was_stale, self.stale = self.stale, True
        age = 'never received' if stamp is None else f'{(now_ns - stamp) * 1e-9:.3f} s old'
        event = Event(EventKind.STALE, f'state input stale ({age}); commanding neutral',
                      None if was_stale else self.status())
        return self._send(None, now_ns, [event])

    # --- output ---------------------------------------------------------------------------
    def _send(self, law: ControlLaw | None, stamp_ns: int, events: list[Event]) -> Decision:
        """The command of `law` (None: neutral, 0 rad) stamped `stamp_ns`; a law that raises
        or returns a non-finite value is answered with 0 rad and counted."""
        reference: ReferenceSample | None = None
        command_events: list[Event] = []
        if law is None:
            value = 0.0
        else:
            if self.stale:
                self.stale = False
                events.append(Event(EventKind.FRESH_AGAIN,
                                    f'state input fresh again; resuming {law.name}',
                                    self.status()))
            law = self._check_envelope(law, events)
            try:
                target, reference = self._reference(stamp_ns)
                value = law.command(self.state, target)
            except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
                value = math.nan
                command_events.append(Event(EventKind.LAW_FAILED, f'{law.name} failed: {exc}'))
            if not math.isfinite(value):
                self.rejected['command_not_finite'] += 1
                command_events.append(self._rejection(
                    EventKind.COMMAND_NOT_FINITE,
                    f'{law.name} produced a non-finite command; sending neutral'))
                value = 0.0
        self.last_command = Command(value, stamp_ns)
        return Decision(tuple(events), reference, tuple(command_events), self.last_command)

    def _reference(self, stamp_ns: int) -> tuple[Reference, ReferenceSample | None]:
        """The reference at `stamp_ns` (thesis 4.7) and, when generated here, the sample to
        publish; a generated reference starts (t = 0) at the first stamp it is asked for."""
        if self.reference_spec.kind == 'setpoint':
            return Reference(self.depth_reference), None
        if self.reference_origin_ns is None:
            self.reference_origin_ns = stamp_ns
        reference = self.reference_spec.at((stamp_ns - self.reference_origin_ns) * 1e-9)
        return reference, ReferenceSample(stamp_ns, reference.depth)

    def _check_envelope(self, law: ControlLaw, events: list[Event]) -> ControlLaw:
        """The law to use for this state: the running one, or the fallback (latched) when the
        running one has left the envelope."""
        if law is self.fallback or law.name == self.fallback.name:
            return law                        # nothing else to fall back to
        reason = self.envelope.violation(law, self.state)
        if reason is None:
            return law
        self.fallback_reason = reason
        self.fallback_stamp_ns = self.state_stamp_ns
        self.law = self.fallback
        events.append(Event(EventKind.FALLBACK,
                            f'envelope: {reason}; switching to {self.fallback.name} '
                            f'(select a law again to leave the fallback)', self.status()))
        return self.law

    def _rejection(self, kind: EventKind, text: str) -> Event:
        return Event(kind, f'{text}; rejected so far {dict(self.rejected)}')

    def status(self) -> Status:
        """Which law runs and why: OK, WARN on the fallback, ERROR when the input is stale."""
        if self.stale:
            level, message = Level.ERROR, 'state input stale: commanding neutral'
        elif self.fallback_reason is not None:
            level = Level.WARN
            message = (f'running fallback {self.law.name} instead of {self.selected.name}: '
                       f'{self.fallback_reason}')
        else:
            level, message = Level.OK, f'running {self.law.name}'
        return Status(level, message,
                      {'selected': self.selected.name, 'running': self.law.name,
                       'vehicle_profile': self.profile_name,
                       'reference': self.reference_spec.kind,
                       'rejected_inputs': dict(self.rejected)})
