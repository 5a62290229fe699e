"""The sim's timing without ROS: the lockstep protocol of auv_sim_node.lockstep on a fake wall
clock (waiting at t = 0, the audience, the start delay, answers, time-outs, end_time) and the
real-time command bookkeeping (latency, periods without a new command)."""

from __future__ import annotations

import pytest

from auv_sim_node.lockstep import (REPUBLISH_AFTER, Action, Answer, CommandTiming,
                                   LockstepScheduler, SampleSchedule, end_step_for)

PERIOD_NS = 10_000_000          # 100 Hz


class Audience:
    """A settable ground_truth subscriber count that remembers how often it was asked."""

    def __init__(self, count: int = 0) -> None:
        self.count = count
        self.asked = 0

    def __call__(self) -> int:
        self.asked += 1
        return self.count


def scheduler(audience: Audience | None = None, *, end_step: int | None = None,
              timeout: float = 1.0, start_delay: float = 0.0, min_subscribers: int = 0,
              now: float = 100.0) -> LockstepScheduler:
    """A scheduler whose first sample (t = 0) was published at wall time `now`."""
    schedule = LockstepScheduler(PERIOD_NS, end_step, timeout, start_delay, min_subscribers,
                                 audience or Audience())
    schedule.on_sample_published(now)
    return schedule


def step_to(schedule: LockstepScheduler, step: int, now: float) -> None:
    """Answer every sample up to `step` at wall time `now` (the node's advance + publish)."""
    while schedule.step < step:
        assert schedule.on_command(schedule.sample_time_ns(), now) is Answer.APPLY_AND_ADVANCE
        schedule.advance()
        schedule.on_sample_published(now)


# --- t = 0 -----------------------------------------------------------------------------------

def test_before_the_first_sample_nothing_is_awaited():
    schedule = LockstepScheduler(PERIOD_NS, None, 1.0, 0.0, 0, Audience())
    assert schedule.on_command(0, 1.0) is Answer.IGNORE
    assert schedule.on_watchdog(50.0).action is Action.NOTHING


def test_t0_republishes_every_republish_after_and_never_times_out():
    schedule = scheduler(now=100.0, timeout=0.05)
    assert schedule.on_watchdog(100.0 + REPUBLISH_AFTER / 2).action is Action.NOTHING
    decision = schedule.on_watchdog(100.25)
    assert decision.action is Action.REPUBLISH
    assert decision.waiting_at_start and decision.audience_ready
    schedule.on_republished(100.25)
    assert schedule.on_watchdog(100.25 + REPUBLISH_AFTER / 2).action is Action.NOTHING
    for now in (100.5, 110.0, 1000.0):             # far beyond the 0.05 s time-out
        decision = schedule.on_watchdog(now)
        assert decision.action is Action.REPUBLISH
        schedule.on_republished(now)
    assert schedule.misses == 0 and schedule.step == 0


def test_t0_answer_advances_at_once_with_no_audience_needed():
    schedule = scheduler()
    assert schedule.on_command(0, 100.01) is Answer.APPLY_AND_ADVANCE


def test_t0_waits_for_enough_ground_truth_subscribers():
    audience = Audience(1)
    schedule = scheduler(audience, min_subscribers=2)
    assert schedule.on_command(0, 100.1) is Answer.APPLY          # applied, but t stays 0
    assert schedule.step == 0
    decision = schedule.on_watchdog(100.5)
    assert decision.action is Action.REPUBLISH and decision.waiting_at_start
    assert not decision.audience_ready
    audience.count = 2
    assert schedule.on_command(0, 100.6) is Answer.APPLY_AND_ADVANCE


def test_start_delay_runs_from_the_first_close_with_the_audience_there():
    audience = Audience(0)
    schedule = scheduler(audience, min_subscribers=1, start_delay=0.5)
    assert schedule.on_command(0, 101.0) is Answer.APPLY           # no audience: no close yet
    assert schedule.loop_closed_at is None
    audience.count = 1
    assert schedule.on_command(0, 102.0) is Answer.APPLY           # first close: 102.0
    assert schedule.loop_closed_at == 102.0
    assert schedule.on_command(0, 102.25) is Answer.APPLY
    assert schedule.on_command(0, 102.5) is Answer.APPLY_AND_ADVANCE


def test_a_republish_at_t0_with_the_audience_there_starts_the_delay_too():
    schedule = scheduler(Audience(1), min_subscribers=1, start_delay=0.5, now=100.0)
    decision = schedule.on_watchdog(101.0)
    assert decision.action is Action.REPUBLISH and not decision.audience_ready
    assert schedule.loop_closed_at == 101.0
    assert schedule.on_command(0, 101.25) is Answer.APPLY
    assert schedule.on_command(0, 101.5) is Answer.APPLY_AND_ADVANCE


def test_the_audience_is_asked_at_t0_only():
    audience = Audience(0)
    schedule = scheduler(audience, min_subscribers=3)
    audience.count = 3
    step_to(schedule, 1, 100.0)
    asked = audience.asked
    audience.count = 0                                             # the audience leaves
    assert schedule.on_command(schedule.sample_time_ns(), 100.0) is Answer.APPLY_AND_ADVANCE
    schedule.advance()
    schedule.on_sample_published(100.0)
    decision = schedule.on_watchdog(100.5)
    assert decision.action is Action.REPUBLISH and not decision.waiting_at_start
    assert audience.asked == asked


# --- answers ---------------------------------------------------------------------------------

def test_only_the_answer_stamped_with_the_current_sample_counts():
    schedule = scheduler()
    step_to(schedule, 3, 100.0)
    assert schedule.sample_time_ns() == 3 * PERIOD_NS
    for stale in (0, PERIOD_NS, 2 * PERIOD_NS, 4 * PERIOD_NS, 3 * PERIOD_NS + 1):
        assert schedule.on_command(stale, 100.0) is Answer.IGNORE
    assert schedule.on_command(3 * PERIOD_NS, 100.0) is Answer.APPLY_AND_ADVANCE
    assert schedule.step == 3                      # advancing is the caller's, after applying
    schedule.advance()
    schedule.on_sample_published(100.0)
    assert schedule.on_command(3 * PERIOD_NS, 100.0) is Answer.IGNORE    # a repeat
    assert schedule.sample_stamp_ns == 4 * PERIOD_NS


# --- time-out ----------------------------------------------------------------------------------

def test_time_out_after_t0_counts_a_miss_and_advances():
    schedule = scheduler(timeout=1.0, now=100.0)
    step_to(schedule, 1, 100.0)
    decision = schedule.on_watchdog(100.5)
    assert decision.action is Action.REPUBLISH and not decision.waiting_at_start
    schedule.on_republished(100.5)
    assert schedule.on_watchdog(101.0).action is Action.REPUBLISH    # exactly 1 s: not yet
    schedule.on_republished(101.0)
    assert schedule.misses == 0
    assert schedule.on_watchdog(101.0625).action is Action.ADVANCE_WITH_MISS
    assert schedule.misses == 1 and schedule.step == 1
    schedule.advance()
    schedule.on_sample_published(101.0625)         # the wait starts again with the new sample
    assert schedule.on_watchdog(101.125).action is Action.NOTHING
    assert schedule.on_watchdog(102.125).action is Action.ADVANCE_WITH_MISS
    assert schedule.misses == 2


def test_a_changed_timeout_applies_to_the_current_wait():
    schedule = scheduler(timeout=10.0, now=100.0)
    step_to(schedule, 1, 100.0)
    assert schedule.on_watchdog(100.125).action is Action.NOTHING
    schedule.timeout = 0.0625
    assert schedule.on_watchdog(100.125).action is Action.ADVANCE_WITH_MISS


def test_an_answer_restarts_the_wait():
    schedule = scheduler(timeout=1.0, now=100.0)
    step_to(schedule, 1, 100.0)
    step_to(schedule, 2, 100.75)
    assert schedule.on_watchdog(101.5).action is Action.REPUBLISH     # 0.75 s since sample 2
    assert schedule.misses == 0


# --- end_time ------------------------------------------------------------------------------------

def test_end_step_of_end_time():
    assert end_step_for(1.0, PERIOD_NS) == 100
    assert end_step_for(0.25, PERIOD_NS) == 25
    assert end_step_for(0.0, PERIOD_NS) is None


def test_finishes_at_end_time_and_then_ignores_everything():
    schedule = scheduler(end_step=3, now=100.0)
    step_to(schedule, 2, 100.0)
    assert not schedule.finished
    assert schedule.on_command(2 * PERIOD_NS, 100.0) is Answer.APPLY_AND_ADVANCE
    schedule.advance()
    assert schedule.on_sample_published(100.0) is True
    assert schedule.finished and schedule.sample_time_ns() == 3 * PERIOD_NS
    assert schedule.on_command(3 * PERIOD_NS, 100.0) is Answer.IGNORE
    for now in (100.5, 200.0):
        assert schedule.on_watchdog(now).action is Action.NOTHING
    assert schedule.step == 3 and schedule.misses == 0


def test_end_time_zero_never_finishes():
    schedule = scheduler(end_step=end_step_for(0.0, PERIOD_NS))
    step_to(schedule, 2000, 100.0)
    assert not schedule.finished
    assert schedule.on_command(2000 * PERIOD_NS, 100.0) is Answer.APPLY_AND_ADVANCE


def test_end_step_zero_finishes_on_the_first_sample():
    schedule = scheduler(end_step=0)
    assert schedule.finished
    assert schedule.on_command(0, 100.0) is Answer.IGNORE


def test_real_time_schedule_counts_steps_to_end_time():
    schedule = SampleSchedule(PERIOD_NS, end_step=2)
    assert schedule.on_sample_published(0.0) is False
    schedule.advance()
    assert schedule.on_sample_published(0.0) is False
    schedule.advance()
    assert schedule.on_sample_published(0.0) is True
    assert schedule.sample_time_ns() == 2 * PERIOD_NS and schedule.misses == 0


# --- real time: command timing -------------------------------------------------------------------

def test_periods_without_a_new_command_count_only_once_commands_flow():
    timing = CommandTiming()
    timing.on_period_end()
    timing.on_period_end()
    assert timing.periods_without_command == 0     # none came yet: not counted
    timing.on_command(0, 3_000_000)
    timing.on_period_end()                         # a new command in this period
    assert timing.periods_without_command == 0
    timing.on_period_end()                         # none in this one
    assert timing.periods_without_command == 1
    timing.on_command(0, 25_000_000)               # a repeat of an old stamp: not new
    timing.on_period_end()
    assert timing.periods_without_command == 2
    timing.on_command(PERIOD_NS, 12_000_000)
    timing.on_period_end()
    assert timing.periods_without_command == 2


def test_latency_is_recorded_once_per_new_stamp():
    timing = CommandTiming()
    assert timing.latency_percentiles_ms() is None
    timing.on_command(0, 3_000_000)
    timing.on_command(0, 9_000_000)                 # the same stamp again
    timing.on_command(PERIOD_NS, 12_000_000)
    timing.on_command(0, 13_000_000)                # older than the newest
    assert list(timing.latencies_ns) == [3_000_000, 2_000_000]
    p50, p99 = timing.latency_percentiles_ms()
    assert p50 == pytest.approx(2.5)
    assert p99 == pytest.approx(2.99)               # linear interpolation between 2 and 3 ms


def test_latency_record_is_bounded():
    timing = CommandTiming(max_latencies=3)
    for k in range(5):
        timing.on_command(k * PERIOD_NS, k * PERIOD_NS + 1000 * (k + 1))
    assert list(timing.latencies_ns) == [3000, 4000, 5000]
