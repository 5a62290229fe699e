"""ROS-free core of auv_sim's timing: the sample schedule t_k = k T (the zero-order hold of the
plant of thesis eq. 3.2 is sampled there) up to `end_time`, the lockstep protocol, the real-time
schedule, the stamp checks of the commands and the real-time command bookkeeping.

Lockstep: sample k is published and the plant advances one period only when the command stamped
t_k has arrived. At t = 0 the sim waits without a time-out until the loop closes and its
audience is ready (nothing holds it, `lockstep_min_subscribers` ground_truth subscribers, then
`lockstep_start_delay` wall seconds); later, after `lockstep_timeout` wall seconds without the
answer it holds the last command, counts a miss and advances. An unanswered sample is sent again
every REPUBLISH_AFTER s (late joiners). Wall times are seconds of a monotonic clock, passed in.

Real time: the vehicle time follows the wall clock. Each tick integrates the time that actually
passed since the previous sample (a late tick integrates more), at most MAX_INTEGRATION_NS (the
rest is counted as lost time, so vehicle time then falls behind); a tick more than
OVERRUN_PERIODS periods after the previous sample counts an overrun.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np

from auv_model.plausibility import stamp_in_future

REPUBLISH_AFTER = 0.2          # s wall without an answer: send the sample again (late joiners)
# Real time: the most vehicle time one tick integrates (1 s: 100 periods at 100 Hz; a process
# stopped longer than that, e.g. by SIGSTOP, resumes without integrating its whole pause in one
# zero-order-hold step of the last command), and how late a tick is an overrun.
MAX_INTEGRATION_NS = 1_000_000_000
OVERRUN_PERIODS = 1.5


def end_step_for(end_time: float, period_ns: int) -> int | None:
    """The step k whose sample time k T is `end_time` (s); None for end_time 0 (never)."""
    return round(end_time * 1e9 / period_ns) if end_time > 0 else None


class SampleSchedule:
    """The sample counter k of t_k = k T and the end of the run (real time and lockstep)."""

    def __init__(self, period_ns: int, end_step: int | None) -> None:
        self.period_ns = period_ns
        self.end_step = end_step
        self.step = 0
        self.finished = False
        self.misses = 0                 # lockstep time-outs; always 0 in real time
        self.overruns = 0               # late real-time ticks; always 0 in lockstep
        self.lost_time_ns = 0           # real time not integrated; always 0 in lockstep

    def sample_time_ns(self) -> int:
        """t_k = k T in ns."""
        return self.step * self.period_ns

    def advance(self) -> None:
        """The plant has been integrated over one period: k -> k + 1."""
        self.step += 1

    def on_sample_published(self, now: float) -> bool:
        """Sample k has been sent at wall time `now`; True if it is at end_time (finished)."""
        if self.end_step is not None and self.step >= self.end_step:
            self.finished = True
        return self.finished


class RealTimeSchedule(SampleSchedule):
    """Real time (module docstring): `on_tick` with the monotonic time of each timer tick gives
    the vehicle time to integrate before its sample; `step` counts the integrated ticks. The
    run ends at the first sample within half a period of end_time."""

    def __init__(self, period_ns: int, end_step: int | None,
                 max_integration_ns: int = MAX_INTEGRATION_NS) -> None:
        super().__init__(period_ns, end_step)
        self.max_integration_ns = max_integration_ns
        self.vehicle_time_ns = 0
        self._previous_tick_ns: int | None = None

    def sample_time_ns(self) -> int:
        """The vehicle time: the time integrated since the first sample (ns)."""
        return self.vehicle_time_ns

    def on_tick(self, now_ns: int) -> int:
        """A tick at monotonic `now_ns` (ns): the vehicle time (ns) to integrate before its
        sample is published, 0 for the first sample."""
        previous, self._previous_tick_ns = self._previous_tick_ns, now_ns
        if previous is None:
            return 0
        elapsed = max(0, now_ns - previous)
        if elapsed > OVERRUN_PERIODS * self.period_ns:
            self.overruns += 1
        integrated = min(elapsed, self.max_integration_ns)
        self.lost_time_ns += elapsed - integrated
        self.vehicle_time_ns += integrated
        self.step += 1
        return integrated

    def on_sample_published(self, now: float) -> bool:
        if self.end_step is not None and \
                self.vehicle_time_ns >= self.end_step * self.period_ns - self.period_ns // 2:
            self.finished = True
        return self.finished


class CommandStamps:
    """The stamp checks of stern_plane_cmd: a stamp more than `future_tolerance_ns` ahead of the
    sim's clock is refused ('stamp_in_future'); with `ordered` (real time) so is one older than
    the newest applied command ('out_of_order'). A refused command changes nothing here, so it
    never blocks later valid ones."""

    def __init__(self, future_tolerance_ns: int, ordered: bool) -> None:
        self.future_tolerance_ns = future_tolerance_ns
        self.ordered = ordered
        self.newest_applied_ns: int | None = None

    def refusal(self, stamp_ns: int, now_ns: int) -> str | None:
        """Why a command stamped `stamp_ns`, received at the sim's time `now_ns`, is refused (a
        counter key); None if its stamp is acceptable."""
        if stamp_in_future(stamp_ns, now_ns, self.future_tolerance_ns):
            return 'stamp_in_future'
        if self.ordered and self.newest_applied_ns is not None \
                and stamp_ns < self.newest_applied_ns:
            return 'out_of_order'
        return None

    def on_applied(self, stamp_ns: int) -> None:
        """A command stamped `stamp_ns` has been applied."""
        if self.newest_applied_ns is None or stamp_ns > self.newest_applied_ns:
            self.newest_applied_ns = stamp_ns


class Answer(enum.Enum):
    """What to do with a stern_plane_cmd in lockstep."""

    IGNORE = 'ignore'                        # not the answer to the current sample, or finished
    APPLY = 'apply'                          # t = 0, audience not ready: apply it, keep waiting
    APPLY_AND_ADVANCE = 'apply_and_advance'  # apply it, then advance one period


class Action(enum.Enum):
    """What the lockstep watchdog does."""

    NOTHING = 'nothing'
    REPUBLISH = 'republish'                  # send the current sample again
    ADVANCE_WITH_MISS = 'advance_with_miss'  # time-out: hold the last command and advance


@dataclass(frozen=True)
class WatchdogDecision:
    action: Action
    waiting_at_start: bool = False     # republishing at t = 0: the loop has not closed yet
    audience_ready: bool = True        # at t = 0: enough subscribers and start delay passed


_NOTHING = WatchdogDecision(Action.NOTHING)


def never_held() -> bool:
    """The default `held` of LockstepScheduler: nothing holds t = 0."""
    return False


class LockstepScheduler(SampleSchedule):
    """The lockstep protocol (module docstring); `subscriber_count` gives the number of
    ground_truth subscribers and `held` whether something holds the run at t = 0 (the sim:
    a subscriber of lockstep_hold), both asked at t = 0 only, `held` first."""

    def __init__(self, period_ns: int, end_step: int | None, timeout: float,
                 start_delay: float, min_subscribers: int,
                 subscriber_count: Callable[[], int],
                 republish_after: float = REPUBLISH_AFTER, *,
                 held: Callable[[], bool] = never_held) -> None:
        super().__init__(period_ns, end_step)
        self.timeout = timeout                  # s wall, may change at run time
        self.start_delay = start_delay
        self.min_subscribers = min_subscribers
        self.subscriber_count = subscriber_count
        self.held = held
        self.republish_after = republish_after
        self.sample_stamp_ns: int | None = None     # the stamp of the sample awaiting an answer
        self.waiting_since = 0.0
        self.last_sent = 0.0
        self.loop_closed_at: float | None = None    # wall time the audience was first ready

    def on_sample_published(self, now: float) -> bool:
        self.sample_stamp_ns = self.sample_time_ns()
        self.last_sent = now
        self.waiting_since = now
        return super().on_sample_published(now)

    def on_republished(self, now: float) -> None:
        """The current sample has been sent again at `now`."""
        self.last_sent = now

    def audience_ready(self, now: float) -> bool:
        """At t = 0: not held, at least min_subscribers ground_truth subscribers, and
        start_delay has passed since the first call that saw both (the loop first closed)."""
        if self.held() or self.subscriber_count() < self.min_subscribers:
            return False
        if self.loop_closed_at is None:
            self.loop_closed_at = now
        return now - self.loop_closed_at >= self.start_delay

    def on_command(self, stamp_ns: int, now: float) -> Answer:
        """A command stamped `stamp_ns` arrived at `now`. Only the answer to the current sample
        counts (a rejected one too: the last valid command is then held)."""
        if self.finished or self.sample_stamp_ns is None or stamp_ns != self.sample_stamp_ns:
            return Answer.IGNORE
        if self.step > 0 or self.audience_ready(now):
            return Answer.APPLY_AND_ADVANCE
        return Answer.APPLY

    def on_watchdog(self, now: float) -> WatchdogDecision:
        """The periodic check: time-out (not at t = 0; counts the miss) or republish."""
        if self.finished or self.sample_stamp_ns is None:
            return _NOTHING
        if self.step > 0 and now - self.waiting_since > self.timeout:
            self.misses += 1
            return WatchdogDecision(Action.ADVANCE_WITH_MISS)
        if now - self.last_sent > self.republish_after:
            if self.step == 0:
                return WatchdogDecision(Action.REPUBLISH, waiting_at_start=True,
                                        audience_ready=self.audience_ready(now))
            return WatchdogDecision(Action.REPUBLISH)
        return _NOTHING


class CommandTiming:
    """Real time: receipt time - stamp of each new command (the measurement-to-command
    latency) and the sample periods that ended without a new command."""

    def __init__(self, max_latencies: int = 1_000_000) -> None:
        self.latencies_ns: deque[int] = deque(maxlen=max_latencies)
        self.periods_without_command = 0
        self._newest_stamp_ns = -1
        self._stamp_at_period_start = -1

    def on_command(self, stamp_ns: int, now_ns: int) -> None:
        """A command stamped `stamp_ns` received at `now_ns` (both ns of the same clock)."""
        if stamp_ns > self._newest_stamp_ns:      # first receipt of this stamp
            self.latencies_ns.append(now_ns - stamp_ns)
            self._newest_stamp_ns = stamp_ns

    def on_period_end(self) -> None:
        """A period ends; counted if commands have come but none newer during it."""
        if 0 <= self._newest_stamp_ns <= self._stamp_at_period_start:
            self.periods_without_command += 1
        self._stamp_at_period_start = self._newest_stamp_ns

    def latency_percentiles_ms(self) -> tuple[float, float] | None:
        """(p50, p99) of the latencies in ms; None before the first command."""
        if not self.latencies_ns:
            return None
        p50, p99 = np.percentile(np.array(self.latencies_ns) * 1e-6, [50, 99])
        return float(p50), float(p99)
