"""Faults of single nodes of the running loop (issue 9): each node killed with SIGKILL and
started again with the same command line, and each stopped with SIGSTOP for 2 s and continued,
in real time and in lockstep. After each fault the loop must recover by itself: commands that
answer new measurements arrive again, and the depth and the estimate settle within
RECOVERY_BOUNDS. Both loops run their nodes, and this process's monitor, under SCHED_FIFO
(`realtime_priority` REALTIME_PRIORITY): with normal scheduling, beside the other pytest
worker, the real-time loop is starved and the monitor falls behind it (docs/bad_input.md
sections 6 and 7), so its settling is a timing of the load, not of the recovery, and a
lockstep loop runs as slowly as the load lets it (a killed controller's replacement took 29 s
to answer at a load of 30). Where the OS refuses SCHED_FIFO (no root, no CAP_SYS_NICE) the
nodes keep normal scheduling: the lockstep bounds are asserted all the same, the real-time
settling is printed, not asserted. The observer is the observer node's default
(auv_tools.faults.FaultyLoop), the other parameters the nodes' defaults too.

One loop per mode (a module-scoped fixture), the faults one after another, each from a settled
loop. The faults and how recovery is timed (resumed, settled) are auv_tools.faults, which
`benchmarks/recovery_times.py` uses to measure the same faults without asserting. A fault the
loop does not recover from is a failure of that test only: the next one first resets the loop
(every node started again, the sim last)."""

from __future__ import annotations

import pytest

from auv_tools.faults import FAULTS, FaultyLoop, realtime_scheduling

pytestmark = [pytest.mark.ros, pytest.mark.solo]    # SCHED_FIFO: alone (conftest.py)
REALTIME_PRIORITY = 10        # SCHED_FIFO priority of the loop's nodes and of the monitor


@pytest.fixture(scope='module', params=['realtime', 'lockstep'])
def faulty_loop(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    lockstep = request.param == 'lockstep'
    # The monitor of this process under SCHED_FIFO too: else it falls behind the loop.
    with realtime_scheduling(REALTIME_PRIORITY):
        loop = FaultyLoop(lockstep, tmp_path_factory.mktemp(request.param), REALTIME_PRIORITY)
        try:
            loop.start()
            yield loop
        finally:
            loop.run.stop()


@pytest.mark.parametrize('kind, role', FAULTS, ids=[f'{k}-{r}' for k, r in FAULTS])
def test_the_loop_recovers_from_a_fault_of_one_node(faulty_loop: FaultyLoop, kind: str,
                                                    role: str):
    mode = 'lockstep' if faulty_loop.lockstep else 'realtime'
    if not faulty_loop.settled and faulty_loop.complete:   # the last one failed: afresh
        faulty_loop.reset()
    resets = ''.join(f'; before it {r.describe()}' for r in faulty_loop.resets)
    faulty_loop.resets.clear()
    assert faulty_loop.settled, f'{mode}: the loop did not settle before the fault{resets}'
    recovery = faulty_loop.inject(kind, role)
    print(f'\n{mode} {recovery.describe()}{resets}')
    assert recovery.resumed is not None, f'{mode} {recovery.describe()}'
    if faulty_loop.lockstep or faulty_loop.fifo_applied():
        assert recovery.settled is not None, f'{mode} {recovery.describe()}'
        assert recovery.settled <= RECOVERY_BOUNDS[mode][kind, role], \
            f'{mode} {recovery.describe()}'
    else:
        print(f'{mode}: SCHED_FIFO refused by the OS, settling not asserted')


def test_no_node_logged_a_traceback_through_the_faults(faulty_loop: FaultyLoop):
    for output in faulty_loop.logs():
        assert 'Traceback' not in output, output[-3000:]


# Settled within (s of wall time from the end of the fault). Measured on the 2-core VM at a
# load average of 18-28 (stress-ng --cpu 1, the DDS fuzz test and other helpers' test runs
# beside it), three runs of this test, settled s (2026-12-16):
#   real time, nodes and monitor under SCHED_FIFO 10
#              stop controller 4.72 4.84 4.82 | stop observer 6.66 6.34 5.89 |
#              stop sim 0.20 0.09 0.08 | kill controller 1.72 6.33 1.82 |
#              kill observer 9.18 1.74 7.08 | kill sim 6.13 6.23 5.64
#   lockstep, nodes and monitor under SCHED_FIFO 10
#              stop controller 0.79 1.46 2.91 | stop observer 1.16 0.45 1.31 |
#              stop sim 1.08 1.35 1.03 | kill controller 2.98 1.92 2.10 |
#              kill observer 2.52 1.54 1.93 | kill sim 6.10 6.15 7.87
#   a fourth run beside the DDS fuzz test (its nodes under SCHED_FIFO too, competing for the
#   2 cores): real time 4.88 6.40 0.10 6.11 1.58 8.01, lockstep 7.19 1.44 1.20 2.60 2.21 11.03
#   (same order)
# A kill includes the replacement's start-up (1.5 s idle, 13-20 s measured at a load of 20-26
# for nodes started together). The bounds are about twice the worst settled time measured and,
# for a kill, above that start-up; FAULT_TIMEOUT is above them. With normal scheduling the
# real-time times were a timing of the load (up to 62 s and "never" beside the other pytest
# worker): docs/bad_input.md, section 6.
# With the new defaults (REMUS fin, sensor noise; the observer node's default observer,
# luenberger) and the supervisor's prediction through a stale spell, real time, SCHED_FIFO 10,
# load 6-8, `-k realtime-stop`, three runs (2026-12-16 14:28-14:37): stop controller 3.87
# 9.27 never | stop observer 6.75 never 8.61 | stop sim 15.44 0.08 15.94 (settled s). "never":
# the vehicle lost, the luenberger estimate's noise chatters lqr's fin at its limit at rest
# (docs/bad_input.md, section 6: the fix left is the observer default, kalman); with kalman
# (/tmp/h8/rt_kalman.py) stop controller 10.36 0.10, stop observer 0.09 0.09. A whole run of
# this file (load 14-15): luenberger 12 of 14 passed (stop controller 33.11 s, kill sim
# never); kalman (FaultyLoop observer='kalman') 14 of 14, real time 9.77 0.10 0.08 2.32 2.16
# 7.77, lockstep 0.52 0.23 0.08 2.09 1.95 7.72 (FAULTS order). The real-time stop bound is
# twice the worst settled time of a loop that was not lost (15.94 s).
RECOVERY_BOUNDS = {
    'realtime': {**{('stop', role): 32.0 for role in ('controller', 'observer', 'sim')},
                 **{('kill', role): 30.0 for role in ('controller', 'observer', 'sim')}},
    'lockstep': {**{('stop', role): 15.0 for role in ('controller', 'observer', 'sim')},
                 **{('kill', role): 25.0 for role in ('controller', 'observer', 'sim')}},
}
