"""ROS-free supervision of the controller: the minimum-phase guard (a law that cancels the zero
dynamics is refused on a vehicle whose zero dynamics are unstable), the runtime envelope (pitch
beyond a limit, or cos(pitch) too small for a law that divides by it), the depth bounds of the
vehicle profile on setpoints and references, a rate limit for log lines and statuses, and the
supervisor that decides, for each state estimate and each control tick, which command to send
and why (plausibility and stamps of the estimate, staleness with hysteresis, the latched
envelope fallback, the recoverable margin of the open-loop unstable mode and the recovery it
triggers, setpoint steps the running law refuses, the command bounded by the plausible bound
and the actuator's angle limit, the generated reference of thesis 4.7). Time is injected: every
entry point takes stamps and clock readings in nanoseconds."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from concurrent.futures import Future
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import Callable, Iterable, Sequence

import numpy as np

from auv_controller_node.laws.base import ControlLaw
from auv_controller_node.refusal_worker import RefusalWorker
from auv_model.actuator import (IDEAL_ACTUATOR, ActuatorSpec, Batchable, clip, exact_exp,
                                lagged_fin)
from auv_model.analysis import zero_dynamics_eigenvalues
from auv_model.integrate import rk4_step
from auv_model.model import DivingPlaneModel
from auv_model.plausibility import (STAMP_MAX_AGE, PlausibleRange, stamp_in_future,
                                    stamp_too_old)
from auv_model.recoverable import RecoverableRegion
from auv_model.reference import Reference, ReferenceSpec

# An estimate stamped this far behind the newest one comes from a restarted source (the
# observer or the sim started again; in lockstep from t = 0): a new timeline, not a reordering.
TIMELINE_RESTART_NS = 1_000_000_000
# The 'state input stale' and 'fresh again' lines: at most one of each per this interval.
TRANSITION_LOG_INTERVAL_NS = 2_000_000_000
# Consecutive fresh estimates that end a stale spell (the parameter's default): the first one
# after a stall may be the single sample a keep-last-1 queue kept; two more in a row show the
# estimates flow again. At 100 Hz that is 30 ms, inside the 50 ms staleness window.
FRESH_SAMPLES = 3
# The recovery envelope (issue 10): below this recoverable margin the command is the
# recovering fin, until the margin is back above the release margin. Measured (ROS-free, the
# REMUS 100 fin on remus_thesis, the law on the true state, 100 Hz, 60 s; tests/
# test_core_recovery_envelope.py): the thesis's lqr and pole_placement designed for the ideal
# fin and clamped to the real one are lost (pitch beyond 180 deg) 4.1-5.6 s into a 1 m or a
# 10 m step, the suite's fin-bounded pole_placement 6.2 s after a start at margin 0.15. With
# enter/release 0.3/0.6 none is lost, the margin never drops below 0.287 (the sample-and-hold
# and the lag overshoot the threshold by 0.013) and the clamped lqr ends 0.015 m from a 10 m
# target (peak pitch 44 deg); 0.2/0.4 and 0.1/0.3 keep the vehicle too, but lqr settles slower
# or not at all (10.6 m after 60 s at 0.1/0.3) and the pitch reaches 49 and 54 deg. The
# suite's fin-bounded lqr keeps a margin of 0.598 on a 10 m step, cascade 0.628: neither
# triggers it.
MIN_RECOVERABLE_MARGIN = 0.3
RELEASE_RECOVERABLE_MARGIN = 0.6
# The envelope compares the estimate's margin less this many standard deviations of its error
# along the unstable mode (from the covariance the observer publishes; margin_doubt), at most
# MAX_MARGIN_DOUBT, so that an observer's large initial covariance (kalman's prior) does not
# start a recovery from rest. Measured (ROS-free lockstep loop, the REMUS 100 fin, the
# vehicle campaign's sensor noise, 1 m and 10 m steps on both profiles, 60 s;
# docs/control_laws.md): with 0 pole_placement and full_state_smc on hgo_full (depth only:
# pitch error ~0.6 deg RMS) lose remus_min_phase on every step, with 1 none is lost, with 2
# none either but lqr and cascade on hgo_full settle in 2.3 and 2.2 T* on its 10 m step
# (1.67 and 1.38 with 1, 1.28 with 0). Not applied to a law with a band of its own (mpc, whose
# band mpc.recoverable_sigmas can tighten by the same covariance).
RECOVERABLE_SIGMAS = 1.0
MAX_MARGIN_DOUBT = 0.3
# Through a stale spell in real time, with a bounded fin (a finite recoverable region), the
# law keeps commanding on the state predicted from the newest estimate with the nominal model
# (thesis eq. 3.2) and the fin estimated from the commands sent, for up to this long after
# that estimate's stamp; then neutral. Neutral on the open-loop unstable vehicle (+0.81 1/s)
# lets the unstable mode grow e^(0.81 t): 5x in 2 s. Measured (ROS-free, /tmp/h8, the
# defaults: REMUS fin, sensor noise, luenberger, lqr at rest at 0 m, the observer silent for
# 2 s, 4 seeds x 3 fault times): with neutral 6 of 12 lost (true margin already < 0 when the
# estimates came back), with the prediction 2 of 12 (horizon 1 s: 6; 5 s: 2, as 3 s);
# docs/bad_input.md section 6.
PREDICTION_HORIZON_NS = 3_000_000_000
# The controller's `actuator` parameter, as the sim's (auv_sim_node/parameters.py).
ACTUATOR_MODES = ('ideal', 'profile')


def margin_doubt(region: RecoverableRegion, deviation: float, fin: Batchable,
                 exp: Callable[[Batchable], Batchable] = exact_exp) -> Batchable:
    """`deviation` of the modal coordinate (envelope.recoverable_sigmas standard deviations of
    the estimate's error, RecoverableRegion.mode_deviation) as a share of the recoverable
    half-width with the fin at `fin`, at most MAX_MARGIN_DOUBT (also where the region is
    empty): what the envelope takes off the estimate's margin. Floats, or arrays of a batch
    (auv_tools.batch_loop, `exp` numpy's there)."""
    if deviation == 0.0:
        return np.zeros(np.shape(fin)) if isinstance(fin, np.ndarray) else 0.0
    bound = region.bound_at(fin, exp)
    if isinstance(bound, np.ndarray):
        positive = bound > 0.0
        return np.where(positive, np.minimum(deviation / np.where(positive, bound, 1.0),
                                             MAX_MARGIN_DOUBT), MAX_MARGIN_DOUBT)
    return min(deviation / bound, MAX_MARGIN_DOUBT) if bound > 0.0 else MAX_MARGIN_DOUBT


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


def controller_actuator(mode: str, profile_actuator: ActuatorSpec,
                        profile_name: str) -> ActuatorSpec:
    """The actuator the laws design for and the supervisor bounds the command by: the
    thesis's IDEAL_ACTUATOR (`ideal`) or the nominal profile's actuator section (`profile`,
    refused for a profile without one); ValueError with the reason otherwise."""
    if mode == 'ideal':
        return IDEAL_ACTUATOR
    if mode != 'profile':
        raise ValueError(f'actuator = {mode!r}: must be {" or ".join(ACTUATOR_MODES)}')
    if profile_actuator.ideal:
        raise ValueError(f'actuator = \'profile\': vehicle profile {profile_name} has no '
                         'actuator section (its fin is the thesis\'s ideal one); add one or '
                         'use actuator = \'ideal\'')
    return profile_actuator


def with_actuator(model: DivingPlaneModel, actuator: ActuatorSpec) -> DivingPlaneModel:
    """The nominal model with the chosen actuator (what make_law gets)."""
    if model.actuator == actuator:
        return model
    return dataclasses.replace(model, actuator=actuator)


def fin_after(fin: Batchable, command: Batchable, actuator: ActuatorSpec,
              dt: float) -> Batchable:
    """The fin angle `dt` s after `fin` with `command` held: the command clipped to the angle
    limit, followed at the rate limit while farther than rate_limit * time_constant from it,
    then as the first-order lag (the sim's actuator in continuous time, the model of
    auv_model.recoverable's travel cost); floats, or arrays of a batch (auv_tools.batch_loop)."""
    target = clip(command, actuator.angle_limit)
    return lagged_fin(fin, target, dt, actuator.time_constant, actuator.rate_limit)


@dataclass(frozen=True)
class Envelope:
    """The runtime envelope: the pitch limits (the fallback law) and the recoverable margin
    (the recovering fin, with hysteresis; min_recoverable_margin 0 disables it)."""

    max_pitch: float = math.radians(60.0)     # rad
    min_cos_pitch: float = 0.1
    min_recoverable_margin: float = MIN_RECOVERABLE_MARGIN
    release_recoverable_margin: float = RELEASE_RECOVERABLE_MARGIN
    recoverable_sigmas: float = RECOVERABLE_SIGMAS

    def deviation(self, region: RecoverableRegion, covariance: np.ndarray | None) -> float:
        """recoverable_sigmas standard deviations of the modal coordinate of an estimate with
        error covariance `covariance` (RecoverableRegion.mode_deviation): margin_doubt's
        input."""
        return self.recoverable_sigmas * region.mode_deviation(covariance)

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_recoverable_margin < 1.0:
            raise ValueError(f'envelope.min_recoverable_margin = '
                             f'{self.min_recoverable_margin:g}: must be in [0, 1) (0 disables)')
        if self.min_recoverable_margin > 0.0 and not (
                self.min_recoverable_margin < self.release_recoverable_margin <= 1.0):
            raise ValueError(f'envelope.release_recoverable_margin = '
                             f'{self.release_recoverable_margin:g}: must be above '
                             f'envelope.min_recoverable_margin '
                             f'({self.min_recoverable_margin:g}) and at most 1 (hysteresis)')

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


class RateLimit:
    """At most one event per `interval_ns` of injected time: `allow` counts an event and says
    whether it may go out now. A clock that went backwards (a restarted sim clock) lets the
    next event out."""

    def __init__(self, interval_ns: int) -> None:
        self.interval_ns = interval_ns
        self.last_ns: int | None = None      # when the last event went out
        self.held = 0                        # events since then, held back

    def allow(self, now_ns: int) -> int:
        """The number of events since the last one that went out, this one included, when
        this one may go out at `now_ns`; 0 when it is held back."""
        self.held += 1
        if self.last_ns is not None and 0 <= now_ns - self.last_ns < self.interval_ns:
            return 0
        count, self.held, self.last_ns = self.held, 0, now_ns
        return count


def depth_refusal(name: str, depth: float, plausible: PlausibleRange,
                  profile_name: str) -> str | None:
    """Why the depth `name` = `depth` (m) cannot be commanded on this vehicle (beyond its
    rated depth, the profile's max_depth), or None."""
    if abs(depth) <= plausible.depth:
        return None
    return (f'{name} = {depth:g} m is beyond the rated depth of vehicle {profile_name}: must '
            f'be within +-{plausible.depth:g} m (profile key max_depth)')


def reference_refusal(spec: ReferenceSpec, plausible: PlausibleRange,
                      profile_name: str) -> str | None:
    """Why the generated reference can leave the vehicle's rated depth (its depths, every
    waypoint and, for a sine, |depth| + amplitude), or None."""
    depths = [('reference.depth', spec.depth), ('reference.target_depth', spec.target_depth)]
    depths += [(f'reference.waypoints[{k}]', v) for k, v in enumerate(spec.waypoints)]
    if spec.kind == 'sine':
        depths.append(('|reference.depth| + reference.amplitude',
                       abs(spec.depth) + spec.amplitude))
    for name, depth in depths:
        refusal = depth_refusal(name, depth, plausible, profile_name)
        if refusal:
            return refusal
    return None


@dataclass
class PendingSetpoint:
    """A setpoint step whose verdict the worker is computing; the setpoint in force stays
    until it is known."""
    depth: float                    # m
    law: type[ControlLaw]           # whose step_refusal
    model: DivingPlaneModel         # the law's
    step: float                     # m, from the newest estimate's depth at arrival
    future: Future
    parameter: bool                 # the depth_setpoint parameter (else the topic)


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
    """What happened; the node logs each kind at its own severity and throttling (a rejection
    per kind and counter key: one reason never hides another)."""
    STATE_REJECTED = 'state_rejected'            # warn, throttled per reason (Event.key)
    SETPOINT_REJECTED = 'setpoint_rejected'      # warn, throttled per reason (Event.key)
    COMMAND_NOT_FINITE = 'command_not_finite'    # warn, throttled
    COMMAND_CLAMPED = 'command_clamped'          # warn, throttled
    ACTUATOR_CLAMPED = 'actuator_clamped'        # warn, throttled
    RECOVERING = 'recovering'                    # warn, rate-limited here, with a status
    RECOVERED = 'recovered'                      # warn, rate-limited here, with a status
    TIME_JUMPED_BACK = 'time_jumped_back'        # warn, throttled
    STALE = 'stale'                              # error, rate-limited here, with a status
    LAW_FAILED = 'law_failed'                    # error, throttled
    FALLBACK = 'fallback'                        # error, with a status
    FRESH_AGAIN = 'fresh_again'                  # info, rate-limited here, with a status
    SELECTED = 'selected'                        # info, with a status


@dataclass(frozen=True)
class Event:
    kind: EventKind
    text: str | None                # the log line; None: held back by the rate limit
    status: Status | None = None    # a change of status to publish after the line, or None
    key: str | None = None          # a rejection's counter key (its own log throttle)


@dataclass(frozen=True)
class Command:
    value: float                    # stern-plane angle (rad)
    stamp_ns: int                   # the estimate it answers (a tick's neutral: see on_tick)


@dataclass(frozen=True)
class ReferenceSample:
    stamp_ns: int
    depth: float                    # m, positive down


@dataclass(frozen=True)
class Decision:
    """What the node does, in this order: log each of `events` (and publish the newest status
    they carry, rate-limited), publish the generated reference, log each of `command_events`
    (the law failed, its command was not finite or was clamped), then send `command`, or
    resend the last one (`republish`)."""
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

    An estimate is rejected (and counted) when it is not plausible for the vehicle
    (`plausible`: finite, within the profile's bounds), when its stamp is more than
    `future_tolerance_ns` ahead of the receiver's clock, or when it is older than the newest
    by up to TIMELINE_RESTART_NS (a reordering); one older by more starts a new timeline (the
    source restarted: accepted, counted 'time_jumped_back'). A rejected estimate never
    becomes the newest, so it cannot block later ones; a repeated stamp is no new estimate.

    Event mode (`event_driven`): each new estimate is answered at once, with the estimate's
    stamp; a repeated stamp resends the last command (a lockstep republish). Timer mode: each
    tick computes from the latest estimate, stamped with its stamp. An estimate is fresh while
    its age on the receiver's clock is within [-future tolerance, `stale_periods` periods].
    When the latest one is not (at a tick, or on arrival) the command is neutral (0 rad) until
    `fresh_samples` consecutive fresh estimates have arrived (hysteresis) - in real time with a
    bounded fin, for up to `prediction_ns` after the newest estimate's stamp, the law's command
    on the state predicted from it instead (`_predicted`, PREDICTION_HORIZON_NS); in event mode
    nothing is sent before the first estimate. A tick's neutral is stamped with the tick's
    time in `lockstep` (the answer to the sample the sim waits for) and in real time with the
    newest estimate's stamp (the tick's time before any): the sim refuses a command older
    than the newest it applied, so a neutral stamped with the clock would make it refuse the
    law's commands that follow, which answer estimates sampled before that tick. A law that
    leaves the envelope is replaced by the fallback until a law is selected again. Every
    command is finite, within `plausible.command` and within the angle limit of `model`'s
    actuator (clamped, counted; `model` None: the thesis's ideal actuator, no limit).

    The recoverable margin (auv_model.recoverable, issue 10) of `model`'s open-loop unstable
    mode is computed for each accepted estimate, with the fin estimated from the commands
    sent: the actuator model (`fin_after`: clipped, rate-limited first-order lag) driven by
    the last command from the stamp it answered to the next estimate's stamp, from 0 rad at
    the first estimate (the sim's fin starts at rest) and again after a restarted source.
    With the ideal actuator (or no unstable mode) the region is infinite: no margin is
    computed and the status reports 'inf'. Below `envelope.min_recoverable_margin` the
    command is the recovering fin (RecoverableRegion.recovering_fin: the angle limit against
    the unstable mode) instead of the law's, until the margin is above
    `envelope.release_recoverable_margin`; then the running law commands again (the law is
    not called meanwhile). A depth setpoint the running law's `step_refusal(model, step_m)`
    refuses is not taken (counted). With `refusals_off_path` (the real-time node) a verdict
    that costs a simulation is computed by a worker thread (RefusalWorker) while the setpoint
    in force stays, and applied at the first tick after it is known; otherwise (lockstep) at
    once, as before.
    """

    def __init__(self, law: ControlLaw, fallback: ControlLaw, envelope: Envelope,
                 reference_spec: ReferenceSpec, *, period_ns: int, stale_periods: int,
                 event_driven: bool, depth_reference: float, plausible: PlausibleRange,
                 future_tolerance_ns: int, profile_name: str,
                 fresh_samples: int = FRESH_SAMPLES, lockstep: bool = False,
                 model: DivingPlaneModel | None = None,
                 prediction_ns: int = PREDICTION_HORIZON_NS,
                 refusals_off_path: bool = False) -> None:
        self.law = law                        # what runs
        self.selected = law                   # what the user chose
        self.fallback = fallback
        self.envelope = envelope
        self.reference_spec = reference_spec
        self.period_ns = period_ns
        self.stale_ns = stale_periods * period_ns
        self.fresh_samples = fresh_samples
        self.event_driven = event_driven
        self.lockstep = lockstep
        self.depth_reference = depth_reference
        self.plausible = plausible
        self.future_tolerance_ns = future_tolerance_ns
        self.profile_name = profile_name
        self.fallback_reason: str | None = None
        self.fallback_stamp_ns: int | None = None      # the estimate that left the envelope
        self.reference_origin_ns: int | None = None    # t = 0 of a generated reference
        # Setpoints stamped before this (ns) are refused: the generated reference this node
        # published before `reference.type` went back to setpoint, arriving late.
        self.setpoints_from_ns: int | None = None
        self.state: np.ndarray | None = None
        self.state_stamp_ns: int | None = None
        self.last_command: Command | None = None
        self.stale = False
        self.fresh_run = 0                    # consecutive fresh estimates while stale
        self.rejected: Counter[str] = Counter()
        # Accepted but notable: 'stale_transitions', 'fresh_transitions', 'time_jumped_back'.
        self.counts: Counter[str] = Counter()
        self._stale_lines = RateLimit(TRANSITION_LOG_INTERVAL_NS)
        self._fresh_lines = RateLimit(TRANSITION_LOG_INTERVAL_NS)
        # The actuator (issue 10): the command bound and the recoverable region.
        self.actuator = IDEAL_ACTUATOR if model is None else model.actuator
        self.region: RecoverableRegion | None = None
        self.region_unavailable: str | None = None
        if model is not None:
            try:
                self.region = RecoverableRegion.from_model(model)
            except ValueError as exc:         # not one real unstable mode: no interval
                self.region_unavailable = str(exc)
        self.fin_estimate = 0.0               # rad, at fin_estimate_ns
        self.fin_estimate_ns: int | None = None
        self.held_command = 0.0               # rad, the last command sent
        self.margin: float | None = None      # of the newest estimate; None: none (infinite)
        self.covariance: np.ndarray | None = None   # of the newest estimate (None: unknown)
        self.margin_doubt = 0.0               # envelope.recoverable_sigmas std of the margin
        self.recovery_enter = envelope.min_recoverable_margin   # for the running law
        self.recovery_doubted = False         # the running law's margin has the doubt taken off
        self.min_margin: float | None = None  # the smallest since start
        self.recovering = False
        # The prediction through a stale spell (real time, finite region only): (the stamp
        # of the estimate it starts from, the predicted state, the predicted fin, its time).
        self.model = model
        self.prediction_ns = prediction_ns
        self._prediction: tuple[int, np.ndarray, float, int] | None = None
        self._recovering_lines = RateLimit(TRANSITION_LOG_INTERVAL_NS)
        self._recovered_lines = RateLimit(TRANSITION_LOG_INTERVAL_NS)
        # Setpoint steps a law must fly to judge (step_refusal): off the control path (the
        # worker; the verdict is applied at the first tick after it is known; the real-time
        # node), or at once (default; lockstep: the sample waits anyway, and a run must not
        # depend on the wall time a verdict takes).
        self.refusals_off_path = refusals_off_path
        self.refusal_worker: RefusalWorker | None = None     # started at the first step
        self.pending_setpoint: PendingSetpoint | None = None
        self._requested: tuple[type[ControlLaw], DivingPlaneModel, float, Future] | None = None
        # A deferred depth_setpoint parameter was refused: the depth (m) in force, which the
        # node sets the parameter back to (take_parameter_revert).
        self._parameter_revert: float | None = None

    # --- configuration --------------------------------------------------------------------
    def configure(self, fallback: ControlLaw, envelope: Envelope,
                  reference_spec: ReferenceSpec, now_ns: int | None = None) -> None:
        """New fallback, envelope and reference (a running fallback and the reference's
        origin are kept). When a generated reference gives way to the setpoint input at
        `now_ns`, setpoints stamped before `now_ns` are refused from then on: this node's own
        generated references, still in the subscription's queue, would otherwise become the
        setpoint (the node cannot tell its own publications from another node's)."""
        if (now_ns is not None and reference_spec.kind == 'setpoint'
                and self.reference_spec.kind != 'setpoint'):
            self.setpoints_from_ns = now_ns
        self.fallback, self.envelope, self.reference_spec = fallback, envelope, reference_spec

    def select(self, law: ControlLaw) -> Decision:
        """The user selected `law` (again): it runs, and a fallback latch is cleared."""
        self.selected = self.law = law
        self.fallback_reason = None
        return Decision(events=(Event(EventKind.SELECTED, f'now running {law.describe()}',
                                      self.status()),))

    def set_stale_periods(self, stale_periods: int) -> None:
        self.stale_ns = stale_periods * self.period_ns

    def set_fresh_samples(self, fresh_samples: int) -> None:
        self.fresh_samples = fresh_samples

    # --- inputs ---------------------------------------------------------------------------
    def on_state(self, state: Sequence[float], stamp_ns: int, now_ns: int,
                 covariance: np.ndarray | None = None) -> Decision:
        """A state estimate [z, theta, w, q] stamped `stamp_ns`, received at `now_ns` (the
        receiver's clock), with its error covariance (4 x 4 on [z, theta, w, q] as the
        message carries it; None or zeros: unknown, which the law is told): rejected when
        implausible, stamped in the future or reordered, a republish when its stamp repeats
        (event mode), else kept and, in event mode, answered (neutral while stale)."""
        x = np.array(state, dtype=float)
        violation = self.plausible.state_violation(x)
        if violation:
            reason = ('not finite' if violation.endswith('not_finite') else
                      f'implausible for vehicle {self.profile_name}: '
                      f'{self.plausible.describe()}')
            return self._reject_state(violation, f'{x.tolist()} ({reason})')
        if stamp_in_future(stamp_ns, now_ns, self.future_tolerance_ns):
            return self._reject_state('stamp_in_future', (
                f'stamped {(stamp_ns - now_ns) * 1e-9:.3f} s ahead of this node\'s clock '
                f'(tolerance {self.future_tolerance_ns * 1e-9:g} s)'))
        if stamp_too_old(stamp_ns, now_ns):
            # Too old to act on, and, being behind this node's own clock, not a restarted
            # source either (a restart in lockstep moves this clock back with it).
            return self._reject_state('stamp_too_old', (
                f'stamped {(now_ns - stamp_ns) * 1e-9:.3f} s behind this node\'s clock '
                f'(at most {STAMP_MAX_AGE:g} s)'))
        events: list[Event] = []
        newest = self.state_stamp_ns
        if newest is not None and stamp_ns < newest:
            if newest - stamp_ns <= TIMELINE_RESTART_NS:
                self.rejected['state_out_of_order'] += 1
                return _NOTHING
            self.counts['time_jumped_back'] += 1
            self.reference_origin_ns = None   # a generated reference starts again
            self.fin_estimate, self.fin_estimate_ns, self.held_command = 0.0, None, 0.0
            events.append(Event(EventKind.TIME_JUMPED_BACK, (
                f'state_estimate stamped {(newest - stamp_ns) * 1e-9:.3f} s before the newest: '
                f'its source restarted; following the new timeline (time jumped back '
                f'{self.counts["time_jumped_back"]} times)')))
        elif stamp_ns == newest:              # not a new estimate; in event mode answer again
            return Decision(republish=self.event_driven and self.last_command is not None)
        self.state, self.state_stamp_ns = x, stamp_ns
        self.covariance = covariance
        self._update_margin(stamp_ns)
        age_ns = now_ns - stamp_ns
        if not self._fresh(age_ns):
            self._enter_stale(now_ns, age_ns, events)
        elif self.stale:
            self._count_fresh(now_ns, events)
        if not self.event_driven:
            return Decision(events=tuple(events))
        if self.stale:
            return self._send_stale(now_ns, stamp_ns, events)
        return self._send(self.law, stamp_ns, events)

    def on_setpoint(self, depth: float, stamp_ns: int, now_ns: int) -> Decision:
        """A depth setpoint (m) stamped `stamp_ns`, received at `now_ns`: used when finite,
        within the vehicle's rated depth and stamped no further ahead of this node's clock
        than the future tolerance nor more than STAMP_MAX_AGE behind it (a stale or foreign
        setpoint is not a command); ignored when the reference is generated here (our own
        publications come back)."""
        if self.reference_spec.kind != 'setpoint':
            return _NOTHING
        if self.plausible.depth_violation(depth):
            reason = (f'must be finite, |z| <= {self.plausible.depth:g} m (the rated depth of '
                      f'vehicle {self.profile_name})')
        elif self.setpoints_from_ns is not None and stamp_ns < self.setpoints_from_ns:
            reason = (f'stamped {(self.setpoints_from_ns - stamp_ns) * 1e-9:.3f} s before '
                      'reference.type became setpoint (a generated reference of this node)')
        elif stamp_in_future(stamp_ns, now_ns, self.future_tolerance_ns) \
                or stamp_too_old(stamp_ns, now_ns):
            reason = (f'stamped {(stamp_ns - now_ns) * 1e-9:+.3f} s from this node\'s clock; '
                      f'must be within -{STAMP_MAX_AGE:g} s and '
                      f'+{self.future_tolerance_ns * 1e-9:g} s (stamp it with the current time)')
        else:
            return self._propose(depth, parameter=False)
        self.rejected['setpoint_invalid'] += 1
        return Decision(events=(self._rejection(
            EventKind.SETPOINT_REJECTED, f'rejected depth_setpoint {depth!r}: {reason}',
            'setpoint_invalid'),))

    def on_setpoint_parameter(self, depth: float) -> Decision:
        """The depth_setpoint parameter became `depth` (m; checked already: the node's
        parameter callback refused it if `setpoint_verdict` knew a refusal): taken now, or,
        when its verdict is still being computed (real time), once known (`on_tick`). A
        refusal then sets `take_parameter_revert` to the depth in force."""
        return self._propose(depth, parameter=True)

    def take_parameter_revert(self) -> float | None:
        """The depth (m) to set the depth_setpoint parameter back to after a deferred
        refusal of it, once; None otherwise."""
        revert, self._parameter_revert = self._parameter_revert, None
        return revert

    def step_refusal(self, depth: float, law: ControlLaw | None = None) -> str | None:
        """Why `law` (default: the running one) cannot take the depth setpoint `depth` (m) as
        a step, or None: its class's `step_refusal(model, step_m)` (None without one), for the
        step from the newest estimate's depth (before any, from the current setpoint). The
        current setpoint again is no step. Computed here and now (up to 2 s of CPU); a
        step_refusal that raises refuses the step, with its error."""
        law = self.law if law is None else law
        step = self._step(depth, law)
        return None if step is None else _refusal_of(type(law), law.model, step)

    def setpoint_verdict(self, depth: float,
                         law: ControlLaw | None = None) -> tuple[bool, str | None]:
        """(known, refusal) of `step_refusal(depth, law)` without waiting for it on the
        control path: without `refusals_off_path` (lockstep) always known, computed now;
        with it known when that costs no simulation (ControlLaw.known_step_refusal), else
        (False, None) and the worker starts computing it (a later call for the same step, or
        the pending setpoint, gets that computation)."""
        law = self.law if law is None else law
        step = self._step(depth, law)
        if step is None:
            return True, None
        if not self.refusals_off_path:
            return True, _refusal_of(type(law), law.model, step)
        known = getattr(type(law), 'known_step_refusal', None)
        if known is not None:
            verdict = known(law.model, step)
            if verdict[0]:
                return verdict
        self._request(type(law), law.model, step)
        return False, None

    def _step(self, depth: float, law: ControlLaw) -> float | None:
        """The step (m) `law` is asked to take for `depth`, None when it is none or the law
        has no step_refusal."""
        if depth == self.depth_reference or getattr(type(law), 'step_refusal', None) is None:
            return None
        return depth - (self.depth_reference if self.state is None else float(self.state[0]))

    def _request(self, law: type[ControlLaw], model: DivingPlaneModel,
                 step: float) -> Future:
        """The worker's future of law.step_refusal(model, step): the last one requested when
        it is for the same and not cancelled, else a new one."""
        last = self._requested
        if last is not None and last[:3] == (law, model, step) and not last[3].cancelled():
            return last[3]
        if self.refusal_worker is None:
            self.refusal_worker = RefusalWorker()
        future = self.refusal_worker.submit(_refusal_of, law, model, step)
        self._requested = (law, model, step, future)
        remember = getattr(law, 'remember_step_refusal', None)
        if remember is not None:

            def cache_here(done: Future) -> None:     # computed in the worker's child
                if not done.cancelled() and done.exception() is None:
                    remember(model, step, done.result())
            future.add_done_callback(cache_here)
        return future

    def _propose(self, depth: float, parameter: bool) -> Decision:
        """A valid setpoint `depth` (m) asks for a step: taken or refused when its verdict
        is known, else pending (the setpoint in force stays; a newer setpoint replaces it)."""
        known, refusal = self.setpoint_verdict(depth)
        if known:
            self._drop_pending()
            return self._decide(depth, refusal, parameter)
        law = self.law
        step = self._step(depth, law)
        future = self._request(type(law), law.model, step)
        if self.pending_setpoint is None or self.pending_setpoint.future is not future:
            self._drop_pending()
            self.counts['setpoint_verdicts_deferred'] += 1
        self.pending_setpoint = PendingSetpoint(depth, type(law), law.model, step, future,
                                                parameter)
        return _NOTHING

    def _drop_pending(self) -> None:
        pending, self.pending_setpoint = self.pending_setpoint, None
        if pending is not None:
            pending.future.cancel()           # no effect once the worker has started it

    def _decide(self, depth: float, refusal: str | None, parameter: bool) -> Decision:
        """Take the setpoint `depth`, or refuse it (counted) with the law's reason."""
        if refusal is None:
            self.depth_reference = depth
            return _NOTHING
        self.rejected['setpoint_step_refused'] += 1
        what = f'depth_setpoint {depth:g} m'
        if parameter:
            self._parameter_revert = self.depth_reference
            what = (f'the depth_setpoint parameter {depth:g} m (set back to '
                    f'{self.depth_reference:g} m)')
        return Decision(events=(self._rejection(
            EventKind.SETPOINT_REJECTED, f'refused {what}: {refusal}',
            'setpoint_step_refused'),))

    def _settle_pending(self) -> tuple[Event, ...]:
        """The pending setpoint once its verdict is known: taken or refused (by the running
        law: asked again when another law runs now); dropped when the reference is generated
        here now (a topic setpoint would be ignored then)."""
        pending = self.pending_setpoint
        if pending is None or not pending.future.done():
            return ()
        self.pending_setpoint = None
        if not pending.parameter and self.reference_spec.kind != 'setpoint':
            return ()
        if (pending.law, pending.model) != (type(self.law), self.law.model):
            return self._propose(pending.depth, pending.parameter).events
        try:
            refusal = pending.future.result()
        except Exception as exc:              # _refusal_of catches what the law raises
            refusal = f'its step refusal could not be computed ({type(exc).__name__}: {exc})'
        return self._decide(pending.depth, refusal, pending.parameter).events

    def on_tick(self, now_ns: int) -> Decision:
        """The control tick (`_tick`), after applying a setpoint verdict the worker has
        computed since the last tick (its events come first)."""
        settled = self._settle_pending()
        decision = self._tick(now_ns)
        if settled:
            return dataclasses.replace(decision, events=(*settled, *decision.events))
        return decision

    def _tick(self, now_ns: int) -> Decision:
        """The control tick at `now_ns`: neutral when the latest estimate is not fresh (or, in
        timer mode, never came) and until the stale spell ends, stamped with the newest
        estimate's stamp (real time; in lockstep a stale tick sends nothing and the sim's
        lockstep timeout holds the fin); in timer mode otherwise the law's command from the
        latest estimate."""
        stamp = self.state_stamp_ns
        if stamp is None:
            if self.event_driven:
                return _NOTHING               # no estimate yet: the loop has not started
        elif self._fresh(now_ns - stamp):
            if self.event_driven:
                return _NOTHING               # each estimate has been answered
            if self.stale:
                return self._send_stale(now_ns, self._neutral_stamp(now_ns), [])
            return self._send(self.law, stamp, [])
        events: list[Event] = []
        self._enter_stale(now_ns, None if stamp is None else now_ns - stamp, events)
        if self.lockstep:
            # No answer: the sim holds its last command and counts a miss after its
            # lockstep_timeout. A neutral answer would release the sample at once, and the
            # sim would run the vehicle open loop as fast as the CPU goes while the observer
            # is away (measured: lost within 3 s of wall time after an observer restart).
            return Decision(events=tuple(events))
        return self._send_stale(now_ns, self._neutral_stamp(now_ns), events)

    def _neutral_stamp(self, now_ns: int) -> int:
        """The stamp of a tick's neutral command (on_tick)."""
        if self.lockstep or self.state_stamp_ns is None:
            return now_ns
        return self.state_stamp_ns

    # --- the prediction through a stale spell ----------------------------------------------
    def predicts(self) -> bool:
        """A stale spell is bridged by the prediction (PREDICTION_HORIZON_NS): real time, a
        horizon > 0 and a finite recoverable region (a bounded fin on an unstable vehicle)."""
        region = self.region
        return (not self.lockstep and self.prediction_ns > 0 and self.model is not None
                and region is not None and not region.infinite)

    def _predicted(self, now_ns: int) -> np.ndarray | None:
        """The state at `now_ns` predicted from the newest estimate with the nominal model
        (thesis eq. 3.2, RK4 in steps of at most one period) and the fin model (`fin_after`)
        under the commands sent since; the fin estimate and the recoverable margin follow it.
        None (neutral) without an estimate, past the horizon, or when not predicting."""
        stamp = self.state_stamp_ns
        if not self.predicts() or stamp is None or self.state is None:
            return None
        if not 0 <= now_ns - stamp <= self.prediction_ns:
            return None
        if self._prediction is None or self._prediction[0] != stamp \
                or self._prediction[3] > now_ns:
            fin = self.fin_estimate
            self._prediction = (stamp, np.array(self.state, dtype=float), fin, stamp)
        _, x, fin, t_ns = self._prediction
        model, command = self.model, self.held_command
        while t_ns < now_ns:
            step_ns = min(self.period_ns, now_ns - t_ns)
            h = step_ns * 1e-9
            fin_next = fin_after(fin, command, self.actuator, h)
            d = 0.5 * (fin + fin_next)          # the fin over the step, to second order
            x = np.array(rk4_step(model.derivatives, tuple(x), d, h))
            fin, t_ns = fin_next, t_ns + step_ns
        if not np.all(np.isfinite(x)) or self.plausible.state_violation(x):
            return None
        self._prediction = (stamp, x, fin, t_ns)
        self.fin_estimate, self.fin_estimate_ns = fin, max(t_ns, self.fin_estimate_ns or t_ns)
        self.margin = self.region.margin(x, self.depth_reference, fin)
        if self.min_margin is None or self.margin < self.min_margin:
            self.min_margin = self.margin
        return x

    def _send_stale(self, now_ns: int, stamp_ns: int, events: list[Event]) -> Decision:
        """The command while stale: the law on the predicted state within the horizon,
        neutral otherwise (stamped `stamp_ns` either way)."""
        predicted = self._predicted(now_ns)
        if predicted is None:
            return self._send(None, stamp_ns, events)
        self.counts['predicted_commands'] += 1
        return self._send(self.law, stamp_ns, events, predicted)

    # --- staleness ------------------------------------------------------------------------
    def _fresh(self, age_ns: int) -> bool:
        """An estimate of this age is fresh: not older than the staleness window, and not
        ahead of the clock by more than the future tolerance (the clock went back)."""
        return -self.future_tolerance_ns <= age_ns <= self.stale_ns

    def _enter_stale(self, now_ns: int, age_ns: int | None, events: list[Event]) -> None:
        """The latest estimate is not fresh: stale (a transition, once), and a fresh run
        starts again."""
        self.fresh_run = 0
        if self.stale:
            return
        self.stale = True
        self.counts['stale_transitions'] += 1
        if age_ns is None:
            age = 'never received'
        elif age_ns < 0:
            age = f'stamped {-age_ns * 1e-9:.3f} s ahead of the clock'
        else:
            age = f'{age_ns * 1e-9:.3f} s old'
        count = self._stale_lines.allow(now_ns)
        what = ('commanding the law on the predicted state, then neutral' if self.predicts()
                else 'commanding neutral')
        text = (f'state input stale ({age}); {what}{_since_last_line(count)}'
                if count else None)
        events.append(Event(EventKind.STALE, text, self.status()))

    def _count_fresh(self, now_ns: int, events: list[Event]) -> None:
        """A fresh estimate while stale: the spell ends at `fresh_samples` in a row."""
        self.fresh_run += 1
        if self.fresh_run < self.fresh_samples:
            return
        self.stale, self.fresh_run = False, 0
        self.counts['fresh_transitions'] += 1
        count = self._fresh_lines.allow(now_ns)
        text = (f'state input fresh again; resuming {self.law.name}{_since_last_line(count)}'
                if count else None)
        events.append(Event(EventKind.FRESH_AGAIN, text, self.status()))

    def _reject_state(self, key: str, what: str) -> Decision:
        self.rejected[key] += 1
        self.fresh_run = 0                    # not a fresh estimate: the run starts again
        return Decision(events=(self._rejection(EventKind.STATE_REJECTED,
                                                f'rejected state_estimate {what}', key),))

    # --- the recoverable margin -----------------------------------------------------------
    def _update_margin(self, stamp_ns: int) -> None:
        """The fin estimate carried to `stamp_ns` under the last command, and the recoverable
        margin of the newest estimate with it (nothing with an infinite region)."""
        region = self.region
        if region is None or region.infinite:
            return
        if self.fin_estimate_ns is not None and stamp_ns > self.fin_estimate_ns:
            self.fin_estimate = fin_after(self.fin_estimate, self.held_command, self.actuator,
                                          (stamp_ns - self.fin_estimate_ns) * 1e-9)
        self.fin_estimate_ns = stamp_ns
        self.margin = region.margin(self.state, self.depth_reference, self.fin_estimate)
        if self.min_margin is None or self.margin < self.min_margin:
            self.min_margin = self.margin
        self.margin_doubt = margin_doubt(region, self.envelope.deviation(region, self.covariance),
                                         self.fin_estimate)

    def _check_recovery(self, law: ControlLaw, now_ns: int, events: list[Event]) -> bool:
        """Whether the recovering fin commands now: it starts when the margin drops below
        envelope.min_recoverable_margin and ends when it is above the release margin (or the
        envelope no longer asks for it); one event each way."""
        envelope, margin = self.envelope, self.margin
        enter = envelope.min_recoverable_margin
        active = enter > 0.0 and margin is not None
        own = law.recovery_margin()
        doubted = own is None and margin is not None and self.margin_doubt > 0.0
        if own is not None:                   # a band of its own, tightened by the law
            enter = min(enter, own)
        elif doubted:
            margin -= self.margin_doubt       # the margin kept with the estimate's error
        self.recovery_enter, self.recovery_doubted = enter, doubted
        if not self.recovering:
            if not (active and margin < enter):
                return False
            self.recovering = True
            self.counts['recoveries'] += 1
            count = self._recovering_lines.allow(now_ns)
            doubt = self._doubt_text() if doubted else ''
            text = (f'recoverable margin {margin:.3f}{doubt} < {enter:g}: '
                    f'commanding the recovering fin (+-{self.actuator.angle_limit:g} rad '
                    f'against the unstable mode) instead of {law.name} until it is above '
                    f'{envelope.release_recoverable_margin:g} (recoveries '
                    f'{self.counts["recoveries"]}){_since_last_line(count)}' if count else None)
            events.append(Event(EventKind.RECOVERING, text, self.status()))
            return True
        if active and margin <= envelope.release_recoverable_margin:
            return True
        self.recovering = False
        self.counts['recovery_releases'] += 1
        count = self._recovered_lines.allow(now_ns)
        doubt = self._doubt_text() if doubted and count else ''
        shown = 'disabled' if margin is None or not active else f'{margin:.3f}{doubt}'
        text = (f'recoverable margin {shown}: recovered; resuming {law.name}'
                f'{_since_last_line(count)}' if count else None)
        events.append(Event(EventKind.RECOVERED, text, self.status()))
        return False

    def _doubt_text(self) -> str:
        """What the log line says of a margin the estimate's error was taken off."""
        return f' ({self.margin:.3f} less {self.margin_doubt:.3f} for the estimate\'s error)'

    # --- output ---------------------------------------------------------------------------
    def _send(self, law: ControlLaw | None, stamp_ns: int, events: list[Event],
              state: np.ndarray | None = None) -> Decision:
        """The command of `law` (None: neutral, 0 rad) on `state` (default: the newest
        estimate) stamped `stamp_ns`; a law that raises or returns a non-finite value is
        answered with 0 rad, one beyond the command bound is clamped to it; both are
        counted."""
        reference: ReferenceSample | None = None
        command_events: list[Event] = []
        state = self.state if state is None else state
        if law is None:
            value = 0.0
        else:
            law = self._check_envelope(law, events, state)
            recovering = self._check_recovery(law, stamp_ns, events)
            try:
                target, reference = self._reference(stamp_ns)
                if recovering:
                    value = self.region.recovering_fin(state, target.depth,
                                                       self.fin_estimate)
                else:
                    if law.stateful and self.fin_estimate_ns is not None:
                        # Its fin model follows the commands actually sent (overrides by
                        # the clamp or the recovering fin, another law before it).
                        law.reset(self.fin_estimate)
                    law.observe_uncertainty(self.covariance)
                    value = float(law.command(state, target))
            except Exception as exc:          # any failure of a law is a neutral command
                value = math.nan
                command_events.append(Event(EventKind.LAW_FAILED,
                                            f'{law.name} failed: {type(exc).__name__}: {exc}'))
            value = self._bounded(law, value, command_events)
        self.held_command = value
        self.last_command = Command(value, stamp_ns)
        return Decision(tuple(events), reference, tuple(command_events), self.last_command)

    def _bounded(self, law: ControlLaw, value: float, command_events: list[Event]) -> float:
        """`value` when finite and within the command bound and the actuator's angle limit;
        0 when not finite, the bound when beyond it, then the angle limit when beyond that
        (each counted, with an event). The ideal actuator has no angle limit."""
        violation = self.plausible.command_violation(value)
        if violation == 'command_not_finite':
            self.rejected['command_not_finite'] += 1
            command_events.append(self._rejection(
                EventKind.COMMAND_NOT_FINITE,
                f'{law.name} produced a non-finite command; sending neutral',
                'command_not_finite'))
            return 0.0
        if violation is not None:
            bound = math.copysign(self.plausible.command, value)
            self.rejected['command_clamped'] += 1
            command_events.append(self._rejection(
                EventKind.COMMAND_CLAMPED,
                f'{law.name} commanded {value:g} rad, beyond the bound; sending {bound:g} rad',
                'command_clamped'))
            value = bound
        limit = self.actuator.angle_limit
        if abs(value) <= limit:
            return value
        clamped = math.copysign(limit, value)
        self.counts['actuator_clamped'] += 1
        command_events.append(Event(EventKind.ACTUATOR_CLAMPED, (
            f'{law.name} commanded {value:g} rad, beyond the actuator\'s angle limit; sending '
            f'{clamped:g} rad (clamped {self.counts["actuator_clamped"]} times)')))
        return clamped

    def _reference(self, stamp_ns: int) -> tuple[Reference, ReferenceSample | None]:
        """The reference at `stamp_ns` (thesis 4.7) and, when generated here, the sample to
        publish; a generated reference starts (t = 0) at the first stamp it is asked for."""
        if self.reference_spec.kind == 'setpoint':
            return Reference(self.depth_reference), None
        if self.reference_origin_ns is None:
            self.reference_origin_ns = stamp_ns
        reference = self.reference_spec.at((stamp_ns - self.reference_origin_ns) * 1e-9)
        return reference, ReferenceSample(stamp_ns, reference.depth)

    def _check_envelope(self, law: ControlLaw, events: list[Event],
                        state: np.ndarray) -> ControlLaw:
        """The law to use for `state`: the running one, or the fallback (latched) when the
        running one has left the envelope."""
        if law is self.fallback or law.name == self.fallback.name:
            return law                        # nothing else to fall back to
        reason = self.envelope.violation(law, state)
        if reason is None:
            return law
        self.fallback_reason = reason
        self.fallback_stamp_ns = self.state_stamp_ns
        self.law = self.fallback
        events.append(Event(EventKind.FALLBACK,
                            f'envelope: {reason}; switching to {self.fallback.name} '
                            f'(select a law again to leave the fallback)', self.status()))
        return self.law

    def _rejection(self, kind: EventKind, text: str, key: str) -> Event:
        return Event(kind, f'{text}; rejected so far {dict(self.rejected)}', key=key)

    def status(self) -> Status:
        """Which law runs and why: OK, WARN while recovering or on the fallback, ERROR when
        the input is stale; the counters and the recoverable margin ('inf' with an infinite
        region, 'none yet' before the first estimate)."""
        if self.stale:
            level, message = Level.ERROR, 'state input stale: commanding neutral'
            if self.predicts():
                message = (f'state input stale: {self.law.name} on the predicted state for '
                           f'up to {self.prediction_ns * 1e-9:g} s after the newest estimate, '
                           'then neutral')
        elif self.recovering:
            level = Level.WARN
            doubt = (f' less {self.margin_doubt:.4f} for the estimate\'s error'
                     if self.recovery_doubted else '')
            message = (f'recovering the unstable mode instead of {self.law.name}: recoverable '
                       f'margin {_margin_text(self.margin)}{doubt} below '
                       f'{self.recovery_enter:g}, the recovering fin until '
                       f'above {self.envelope.release_recoverable_margin:g}')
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
                       'rejected_inputs': dict(self.rejected),
                       'stale_transitions': self.counts['stale_transitions'],
                       'fresh_transitions': self.counts['fresh_transitions'],
                       'time_jumped_back': self.counts['time_jumped_back'],
                       'actuator': _actuator_text(self.actuator),
                       'actuator_clamped': self.counts['actuator_clamped'],
                       'recoverable_margin': self._margin_value(self.margin),
                       'recoverable_margin_min': self._margin_value(self.min_margin),
                       'recoverable_margin_doubt': self._margin_value(self.margin_doubt),
                       'recoveries': self.counts['recoveries'],
                       'predicted_commands': self.counts['predicted_commands'],
                       'law_solver_fallbacks': self.law.solver_fallbacks()})

    def _margin_value(self, margin: float | None) -> str:
        if self.region is None:
            return 'unavailable' if self.region_unavailable else 'inf'
        if self.region.infinite:
            return 'inf'
        return _margin_text(margin)


def _refusal_of(law: type[ControlLaw], model: DivingPlaneModel, step: float) -> str | None:
    """law.step_refusal(model, step); a step_refusal that raises refuses the step, with its
    error (the law cannot say that it survives it)."""
    try:
        return law.step_refusal(model, step)
    except Exception as exc:
        return (f'{law.name}: its step_refusal failed for a {abs(step):g} m step '
                f'({type(exc).__name__}: {exc})')


def _margin_text(margin: float | None) -> str:
    return 'none yet' if margin is None else f'{margin:.4f}'


def _actuator_text(actuator: ActuatorSpec) -> str:
    if actuator.ideal:
        return 'ideal'
    return (f'angle limit {actuator.angle_limit:g} rad, rate limit {actuator.rate_limit:g} '
            f'rad/s, lag {actuator.time_constant:g} s')


def _since_last_line(count: int) -> str:
    return f' ({count} transitions since the last such line)' if count > 1 else ''
