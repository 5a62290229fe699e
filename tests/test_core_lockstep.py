"""The sim's timing without ROS: the lockstep protocol of auv_sim_node.lockstep on a fake wall
clock (waiting at t = 0, the audience, the start delay, answers, time-outs, end_time), the
real-time schedule (elapsed-time integration, overruns, lost time), the command stamp checks,
the real-time command bookkeeping (latency, periods without a new command) and the command
guards of auv_sim_node.watchdog (the command watchdog, the command source)."""

from __future__ import annotations

import pytest

from auv_model.plausibility import future_tolerance_ns
from auv_sim_node.lockstep import (MAX_INTEGRATION_NS, REPUBLISH_AFTER, Action, Answer,
                                   CommandStamps, CommandTiming, LockstepScheduler,
                                   RealTimeSchedule, SampleSchedule, end_step_for)
from auv_sim_node.watchdog import (NEUTRAL, CommandSource, CommandWatchdog,
                                   command_source_refusal, commanders_problem, fully_qualified,
                                   timeout_action_refusal)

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


# --- real time: the schedule follows the wall clock ---------------------------------------------

MS = 1_000_000


def test_real_time_ticks_integrate_the_time_that_passed():
    schedule = RealTimeSchedule(PERIOD_NS, end_step=None)
    assert schedule.on_tick(5_000 * MS) == 0                   # the first sample: t = 0
    assert schedule.step == 0 and schedule.sample_time_ns() == 0
    assert schedule.on_tick(5_010 * MS) == 10 * MS
    assert schedule.on_tick(5_024 * MS) == 14 * MS             # 1.4 periods: late, no overrun
    assert schedule.overruns == 0
    assert schedule.on_tick(5_040 * MS) == 16 * MS             # 1.6 periods: an overrun
    assert schedule.overruns == 1 and schedule.lost_time_ns == 0
    assert schedule.step == 3 and schedule.sample_time_ns() == 40 * MS   # = the wall time


def test_a_tick_integrates_at_most_the_cap_and_counts_the_rest_as_lost():
    schedule = RealTimeSchedule(PERIOD_NS, end_step=None)
    schedule.on_tick(0)
    assert schedule.on_tick(2_500 * MS) == MAX_INTEGRATION_NS  # a 2.5 s stall (SIGSTOP)
    assert schedule.lost_time_ns == 1_500 * MS and schedule.overruns == 1
    assert schedule.sample_time_ns() == MAX_INTEGRATION_NS     # behind the wall by the loss
    assert schedule.on_tick(2_510 * MS) == 10 * MS
    assert schedule.lost_time_ns == 1_500 * MS


def test_real_time_ends_at_the_first_sample_within_half_a_period_of_end_time():
    schedule = RealTimeSchedule(PERIOD_NS, end_step=end_step_for(0.05, PERIOD_NS))
    now = 0
    schedule.on_tick(now)
    assert not schedule.on_sample_published(0.0)
    for elapsed in (10, 10, 13, 11):                            # 44 ms of vehicle time
        now += elapsed * MS
        schedule.on_tick(now)
        assert not schedule.on_sample_published(0.0)
    schedule.on_tick(now + 1 * MS)                              # 45 ms: within half a period
    assert schedule.on_sample_published(0.0) and schedule.finished


# --- the command stamps --------------------------------------------------------------------------

def test_a_command_stamped_in_the_future_is_refused_and_blocks_nothing():
    tolerance = future_tolerance_ns(False, 0.01)                # 0.5 s in real time
    stamps = CommandStamps(tolerance, ordered=True)
    now = 1_000_000 * MS
    assert stamps.refusal(now + 3_600_000 * MS, now) == 'stamp_in_future'    # an hour ahead
    assert stamps.refusal(now + tolerance + 1, now) == 'stamp_in_future'
    assert stamps.refusal(now + tolerance, now) is None
    stamps.on_applied(now - 5 * MS)
    assert stamps.refusal(now, now) is None                     # later valid commands pass


def test_in_real_time_a_command_older_than_the_newest_applied_is_out_of_order():
    stamps = CommandStamps(future_tolerance_ns(False, 0.01), ordered=True)
    now = 1_000_000 * MS
    assert stamps.refusal(now - 3_600_000 * MS, now) is None    # nothing applied yet
    stamps.on_applied(now - 20 * MS)
    stamps.on_applied(now - 30 * MS)                            # never moves back
    assert stamps.refusal(now - 30 * MS, now) == 'out_of_order'
    assert stamps.refusal(now - 20 * MS, now) is None           # a repeat is not older
    assert stamps.refusal(now - 10 * MS, now) is None


def test_in_lockstep_the_future_check_uses_the_sample_time_and_order_is_the_schedulers():
    stamps = CommandStamps(future_tolerance_ns(True, 0.01), ordered=False)   # 0.52 s
    stamps.on_applied(50 * PERIOD_NS)
    assert stamps.refusal(0, 50 * PERIOD_NS) is None
    assert stamps.refusal(50 * PERIOD_NS + 520 * MS, 50 * PERIOD_NS) is None
    assert stamps.refusal(50 * PERIOD_NS + 521 * MS, 50 * PERIOD_NS) == 'stamp_in_future'


# --- the command watchdog ------------------------------------------------------------------------

def test_the_watchdog_fires_once_after_the_timeout_and_recovers_with_a_command():
    watchdog = CommandWatchdog(0.2, 'neutral', tick_cap_ns=15 * MS)
    for _ in range(50):
        assert not watchdog.on_tick(10 * MS)                    # not armed before a command
    assert watchdog.seconds_since_command(10_000 * MS) is None
    assert not watchdog.on_command(10_000 * MS)
    for _ in range(20):                                         # 0.2 s: not yet
        assert not watchdog.on_tick(10 * MS)
    assert watchdog.applied(0.3) == 0.3
    assert watchdog.on_tick(10 * MS) and watchdog.fired         # 0.21 s
    assert not watchdog.on_tick(10 * MS)                        # fires once per timeout
    assert watchdog.applied(0.3) == NEUTRAL
    assert watchdog.seconds_since_command(10_500 * MS) == pytest.approx(0.5)
    assert watchdog.on_command(10_600 * MS)                     # recovered
    assert not watchdog.fired and watchdog.applied(-0.2) == -0.2
    for _ in range(20):
        watchdog.on_tick(10 * MS)
    assert watchdog.on_tick(10 * MS) and watchdog.firings == 2


def test_a_stall_of_the_sim_itself_is_not_a_command_timeout():
    watchdog = CommandWatchdog(0.2, 'neutral', tick_cap_ns=15 * MS)
    watchdog.on_command(0)
    assert not watchdog.on_tick(2_000 * MS)                     # SIGSTOP: counted as 15 ms
    assert watchdog.silence_ns == 15 * MS
    for _ in range(18):
        assert not watchdog.on_tick(10 * MS)                    # 195 ms of its own running
    assert watchdog.on_tick(10 * MS)


def test_the_watchdog_can_hold_and_be_switched_off():
    watchdog = CommandWatchdog(0.2, 'hold', tick_cap_ns=15 * MS)
    watchdog.on_command(0)
    assert not watchdog.on_tick(150 * MS)                       # at most 15 ms per tick
    for _ in range(14):
        watchdog.on_tick(15 * MS)
    assert watchdog.fired and watchdog.applied(0.3) == 0.3      # 225 ms
    watchdog.configure(0.0, 'hold')                             # off: the timeout ends
    assert not watchdog.fired and not watchdog.on_tick(10_000 * MS)
    watchdog.configure(0.2, 'neutral')
    assert watchdog.on_tick(10 * MS) and watchdog.applied(0.3) == NEUTRAL


@pytest.mark.parametrize('action', ['stop', '', 'Neutral', 'neutral\x00', None])
def test_the_watchdog_refuses_an_unknown_action_naming_the_valid_ones(action):
    assert 'must be one of hold, neutral' in timeout_action_refusal(action)
    with pytest.raises(ValueError, match='hold, neutral'):
        CommandWatchdog(0.2, action, 15 * MS)
    with pytest.raises(ValueError, match='hold, neutral'):
        CommandWatchdog(0.2, 'hold', 15 * MS).configure(0.2, action)


# --- the command source ------------------------------------------------------------------------

def test_an_unrestricted_source_accepts_any_publisher():
    source = CommandSource('')
    source.update(['/auv_controller', '/intruder'], 2, 0)
    assert source.accepts() and source.foreign() == []


def test_a_restricted_source_accepts_only_while_the_source_alone_publishes():
    source = CommandSource('/auv_controller')
    assert not source.accepts()                                 # the graph not asked yet
    source.update(['/auv_controller'], 1, 0)
    assert source.accepts()
    source.update(['/auv_controller', '/intruder'], 2, 0)
    assert not source.accepts() and source.foreign() == ['/intruder']
    source.update(['/vehicle/auv_controller'], 1, 0)            # another namespace: foreign
    assert not source.accepts()
    source.update([], 0, 0)
    assert not source.accepts()


def test_the_source_asks_the_graph_again_when_the_match_count_changes_or_it_is_old():
    source = CommandSource('/auv_controller', refresh_ns=100 * MS)
    assert source.stale(1, 0)
    source.update(['/auv_controller'], 1, 0)
    assert not source.stale(1, 99 * MS)
    assert source.stale(2, 1 * MS)                              # a publisher matched
    assert source.stale(1, 100 * MS)                            # or it is old


def test_node_names_and_the_commanders_problem():
    assert fully_qualified('auv_controller', '/') == '/auv_controller'
    assert fully_qualified('auv_controller', '/vehicle') == '/vehicle/auv_controller'
    assert fully_qualified('/other/ctrl', '/vehicle') == '/other/ctrl'
    for valid in ('', 'auv_controller', '/vehicle/auv_controller'):
        assert command_source_refusal(valid) is None
    for invalid in ('auv controller', '1node', 'a//b', 'a/', 'ctrl\x00'):
        assert 'must be empty (any publisher) or a node name' in command_source_refusal(invalid)
    assert commanders_problem(['/auv_controller']) is None
    assert commanders_problem([]) is None
    assert commanders_problem(['/auv_controller', '/intruder']) == \
        '2 publishers on stern_plane_cmd: /auv_controller, /intruder'
