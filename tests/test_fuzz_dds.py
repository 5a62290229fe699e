"""The running loop against an adversarial participant on its domain (issue 9): the three nodes
as a user starts them (entry points, real time) under SCHED_FIFO (`realtime_priority`, see
below), every node at its defaults (the profile's fin, sensor noise, `kalman`, `lqr`), a
LoopMonitor on ground_truth, state_estimate, stern_plane and stern_plane_cmd, and `python -m
auv_tools.fuzz` as a separate process sending 10^4 adversarial messages over every input topic
(the observer's stern_plane included) and 2000 parameter requests over the three nodes, once
the loop has settled from its 1 m start. Then: no node exited, no traceback in any log,
nothing non-finite or implausible (auv_model.plausibility bounds of the profile) on
ground_truth or on the sim's stern_plane, no invalid parameter accepted, every request
answered, the vehicle was not lost, the observer estimated most of the sim's samples during
the fuzz (MIN_ESTIMATED), and the depth settles within DEPTH_TOLERANCE on samples taken after
the fuzz.

What lost the vehicle before (docs/bad_input.md, sections 7 and 8): the fuzzer's messages
displaced valid samples from the one-deep best-effort real-time input queues (the observer
estimated 58-65 % of the samples during the fuzz, 100 % before) and the stale controller
commanded neutral for up to 4 s. The real-time inputs are now keep-last 10, and a sample stale
on arrival is dropped and counted (auv_ros.messages.REALTIME_INPUT_QOS, stale_on_arrival):
97.1 %, 97.4 %, 99.9 %, 89.2 % and 98.9 % estimated in five runs, the vehicle kept and
settled each time.
Earlier causes, fixed: a fuzzed pitch_noise_std of 1 rad for milliseconds (the fuzzer gives
the sim's plant tunables gentle values only), starvation with normal scheduling at a load of
12-25 (hence SCHED_FIFO for the nodes and this process's monitor, which fell 27-76 s behind
the loop otherwise; the samples are looked at every LOOK_PERIOD s and "after the fuzz" is taken
from the wall clock, the nodes' stamps), and two observer bugs (section 8).

With the defaults as they were before `kalman` became the observer's default (`luenberger`)
the vehicle was lost during the fuzz in 4 of 4 runs, also with only the adversarial messages:
under the default sensor noise `luenberger` makes `lqr` chatter the fin at its limit at rest,
and any gap then leaves the recoverable region (docs/bad_input.md, section 6). With `kalman`
3 of 3 runs kept the vehicle (|z| <= 0.029 m during the fuzz, 97-99.5 % of samples estimated);
with the thesis's conditions (ideal fin, no noise, luenberger: `run_fuzz(tmp, THESIS_SIM,
THESIS_CONTROLLER)`) 5 of 5.

Real time, not lockstep: the threat is a second node on a live vehicle's domain, whose
messages race the real samples; in lockstep the fuzzer would not be a participant either (it
cannot answer /clock), so lockstep would only add the scheduler's waits. The fuzzer's content
is seeded; its interleaving with the loop is not, which is what a fuzz test wants."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from auv_model.plausibility import plausible_range
from auv_model.profiles import load_profile
from auv_observer_node.parameters import OBSERVER_NODE_PARAMETERS
from auv_tools.faults import realtime_scheduling
from auv_tools.fuzz import NODES, TOPICS
from auv_tools.launching import spawn
from auv_tools.monitor import LoopMonitor, Series
from auv_tools.run import LoopRun, LoopSpec

pytestmark = [pytest.mark.ros, pytest.mark.solo]    # SCHED_FIFO: alone (conftest.py)

SEED = 9
MESSAGES = 10_000
PARAMETER_SETS = 2_000
RATE = 400.0                 # messages/s: 10^4 in 25 s
# Wall-time limits, not measurements of speed: at a load of 20 the nodes took 13-17 s to start.
SETTLE_TIMEOUT = 120.0       # s of wall time for the loop to settle before the fuzz
FUZZ_TIMEOUT = 120.0         # s for the fuzzer to finish
CONVERGE_TIMEOUT = 90.0      # s after the fuzzer to settle again
LOOK_PERIOD = 0.25           # s of wall time between looks at the samples (each look is O(n))
REALTIME_PRIORITY = 10       # SCHED_FIFO priority of the three nodes
FIFO_APPLIED = f'SCHED_FIFO priority {REALTIME_PRIORITY} on'    # the nodes' start-up line
LOOP_RUNS_NS = 1_000_000_000     # answered samples at least this long after the fuzz ended
# Converged: |depth - 0| below DEPTH_TOLERANCE on every ground_truth sample of the last
# WINDOW s. Measured without a fuzzer on the 2-core VM at a load of 18 (eight other test
# runs): from the 1 m start, max |z| per 2 s window fell below 0.03 m after 22 s of vehicle
# time and below 0.003 m after 28 s; unloaded, the 2 % band (0.02 m) is reached at 7.8 s.
# A starved sim publishes fewer samples (one per late tick: 9 to 30 per 2 s measured at a load
# of 12-14 with normal scheduling), hence MIN_WINDOW_SAMPLES.
DEPTH_TOLERANCE = 0.05       # m
WINDOW = 2.0                 # s of vehicle time
MIN_WINDOW_SAMPLES = 50      # of 200 at 100 Hz
# The fraction of the sim's samples stamped during the fuzz that the observer estimated:
# 97.1 %, 97.4 %, 99.9 %, 89.2 %, 98.9 % with keep-last-10 inputs (five runs, load 17-25;
# the last lost 232 samples to the stale-on-arrival drop at a load of 19.5: late, not
# displaced), 74.2 % with keep-last 1 (one run, load 18-25) and 58-65 % (two recorded runs).
MIN_ESTIMATED = 0.8
OBSERVER_DEFAULT = next(spec.default for spec in OBSERVER_NODE_PARAMETERS
                        if spec.name == 'observer')     # kalman


def depth_settled(truth: Series, after_ns: int) -> bool:
    """The last WINDOW s of ground_truth, all stamped after `after_ns`, within tolerance."""
    if not truth.values:
        return False
    stamps, states = truth.arrays()
    recent = stamps >= stamps[-1] - round(WINDOW * 1e9)
    return bool(stamps[recent][0] > after_ns and recent.sum() >= MIN_WINDOW_SAMPLES
                and np.abs(states[recent, 0]).max() < DEPTH_TOLERANCE)


def every(period: float, condition: Callable[[], bool]) -> Callable[[], bool]:
    """`condition`, evaluated at most once per `period` s of wall time (False in between).
    Evaluated on every spin, a look at all the samples so far made the monitor fall behind
    the loop as the run grew (a backlog of 34 s measured at a load of 12)."""
    next_look = time.monotonic()

    def throttled() -> bool:
        nonlocal next_look
        if time.monotonic() < next_look:
            return False
        next_look = time.monotonic() + period
        return condition()
    return throttled


def implausible(series: Series, check) -> list[str]:
    """'stamp: value (reason)' for each sample `check` refuses (at most 5)."""
    found = []
    for stamp, value in sorted(series.values.items()):
        reason = check(value)
        if reason:
            found.append(f'{stamp * 1e-9:.3f} s: {value} ({reason})')
            if len(found) == 5:
                break
    return found


def fuzz_window(monitor: LoopMonitor, start_ns: int, end_ns: int) -> dict[str, float]:
    """What the loop did with the sim's samples stamped during the fuzz: the fraction the
    observer estimated and the controller answered (same stamp), the largest |depth| and
    |pitch|, and the largest gap between answered samples (s)."""
    stamps, states = monitor.truth.arrays()
    inside = (stamps >= start_ns) & (stamps <= end_ns)
    if not inside.any():
        return {'samples': 0}
    window = stamps[inside]
    answered = np.array(sorted(s for s in monitor.command.values if start_ns <= s <= end_ns))
    gaps = np.diff(np.concatenate(([start_ns], answered, [end_ns]))) if len(answered) else \
        np.array([end_ns - start_ns])
    return {'samples': int(inside.sum()),
            'estimated': float(np.isin(window, list(monitor.estimate.values)).mean()),
            'answered': float(np.isin(window, list(monitor.command.values)).mean()),
            'max_abs_depth': float(np.abs(states[inside, 0]).max()),
            'max_abs_pitch': float(np.abs(states[inside, 1]).max()),
            'max_unanswered_s': float(gaps.max() * 1e-9)}


def run_fuzz(tmp_path: Path, sim: dict, controller: dict, fuzz_args: tuple = (),
             commands: dict | None = None, observer: str = 'luenberger') -> None:
    """The fuzz of the module docstring, with these parameters of the sim and the controller
    over their defaults (and `realtime_priority` for all three); `fuzz_args` and `commands`
    (LoopSpec.commands) are for experiments (docs/bad_input.md, section 7)."""
    bounds = plausible_range(load_profile('remus_thesis'))
    report_path = tmp_path / 'fuzz_report.json'
    priority = {'realtime_priority': REALTIME_PRIORITY}
    spec = LoopSpec(observer=observer, duration=None, lockstep=False, sim={**priority, **sim},
                    observer_params=priority, controller_params={**priority, **controller},
                    commands=commands or {})
    # The monitor of this process under SCHED_FIFO too: else it falls behind the loop.
    with realtime_scheduling(REALTIME_PRIORITY), LoopRun(spec, tmp_path) as run:
        monitor = run.add(LoopMonitor)
        run.start()
        settled_before = run.wait(every(LOOK_PERIOD, lambda: depth_settled(monitor.truth, -1)),
                                  SETTLE_TIMEOUT, 'the loop to settle before the fuzz')
        assert settled_before, run.outcome.failed
        fuzz_start_ns = time.time_ns()
        fuzzer = spawn('auv_tools.fuzz', [
            sys.executable, '-m', 'auv_tools.fuzz', '--seed', str(SEED),
            '--messages', str(MESSAGES), '--parameter-sets', str(PARAMETER_SETS),
            '--rate', str(RATE), '--report', str(report_path), *fuzz_args],
            tmp_path / 'auv_tools.fuzz.log', run.env)
        try:
            fuzzed = run.wait(lambda: fuzzer.process.poll() is not None, FUZZ_TIMEOUT,
                              'the fuzzer to finish')
        finally:
            fuzzer.stop()
        # Real time: stamps are the nodes' wall clock. The monitor's own newest stamp would lag
        # the loop on a loaded machine (its reliable queues deliver a backlog).
        fuzz_end_ns = time.time_ns()
        fifo = all(FIFO_APPLIED in p.output() for p in run.processes)
        # The loop runs and converges again: the controller answers samples taken after the
        # fuzz, and the depth settles on samples taken after it.
        running = fuzzed and run.wait(
            lambda: monitor.command.newest_ns > fuzz_end_ns + LOOP_RUNS_NS,
            CONVERGE_TIMEOUT, 'commands answering samples after the fuzz')
        settle_start = time.monotonic()
        settled = running and run.wait(
            every(LOOK_PERIOD, lambda: depth_settled(monitor.truth, fuzz_end_ns)),
            CONVERGE_TIMEOUT, 'the depth to settle after the fuzz')
        settle_s = time.monotonic() - settle_start
        during = fuzz_window(monitor, fuzz_start_ns, fuzz_end_ns)
        stamps, states = monitor.truth.arrays()
        last_z = np.abs(states[-200:, 0]).max() if len(states) else float('nan')
        print(f'\nSCHED_FIFO applied to the three nodes: {fifo}; during the fuzz: {during}; '
              f'settled after the fuzz: {settled} ({settle_s:.1f} s of wall time after the '
              f'first answers); last |z| {last_z:.3g} m')
    logs = {p.name: p.output() for p in run.outcome.processes}
    fuzz_log = fuzzer.output()
    lost = [line for line in logs.get('auv_sim_node', '').splitlines() if 'vehicle lost' in line]
    print(f'vehicle lost: {lost[:1] or "no"}')
    for name in ('auv_observer_node', 'auv_controller_node'):   # their counters at the end
        print([line for line in logs.get(name, '').splitlines() if 'stopped' in line][-1:])
    # No node exited (run.wait fails on the first that does) and none logged a traceback.
    assert fuzzed, f'{run.outcome.failed}\nfuzzer: {fuzz_log[-2000:]}'
    for name, output in logs.items():
        assert 'Traceback' not in output, f'{name}:\n{output[-4000:]}'
    # No callback raised: every bad input was refused and counted as such. The one
    # ValueError each node counted before was the fuzzer's out-of-enum parameter type id,
    # on which rclpy's parameter service raises while decoding the request (now refused
    # first: rejected_requests 'parameter_type_unknown'; tests/test_core_fuzz_valueerror.py).
    for name in ('auv_sim_node', 'auv_observer_node', 'auv_controller_node'):
        stopped = [line for line in logs[name].splitlines() if 'stopped' in line][-1:]
        failed = [line for line in logs[name].splitlines() if 'callback failed' in line]
        assert stopped and 'callback errors {}' in stopped[0] and not failed, (
            name, stopped, failed[:3])
    assert fuzzer.returncode == 0, fuzz_log[-3000:]
    report = json.loads(report_path.read_text())
    # The fuzzer did what it says: every topic matched and covered, every node answered.
    assert report['messages_sent'] >= MESSAGES and not report['topics_without_subscribers']
    assert set(report['messages_by_topic']) == set(TOPICS)
    assert min(report['messages_by_topic'].values()) >= MESSAGES // len(TOPICS) - 1
    assert sum(report['parameter_requests'].values()) >= PARAMETER_SETS
    assert set(report['parameter_requests']) == set(NODES) and not report['node_failures']
    assert not report['timeouts'], report['timeouts'][:5]
    assert not report['accepted_invalid'], report['accepted_invalid'][:10]
    assert not report['restore_failures'], report['restore_failures'][:5]
    # Nothing implausible reached the vehicle or came out of it. The fuzzer publishes on
    # stern_plane too: the sim's own angles are those stamped as its ground_truth samples.
    truth_violations = implausible(monitor.truth,
                                   lambda x: bounds.state_violation(x, 'ground_truth'))
    assert not truth_violations, truth_violations
    sim_fin = Series({s: v for s, v in monitor.fin.values.items() if s in monitor.truth.values})
    assert len(sim_fin.values) > 0.9 * len(monitor.truth.values)
    fin_violations = implausible(sim_fin, lambda d: bounds.command_violation(d[0], 'fin')
                                 if len(d) == 1 else 'not one angle')
    assert not fin_violations, fin_violations
    # The vehicle survived the fuzz and the loop converged after it. With the defaults
    # (kalman): 3 of 3 runs (|z| <= 0.029 m during the fuzz, 97-99.5 % estimated) and again
    # 0.0286 m, 99.3 % estimated, settled 2.0 s of wall time after the first answers, last |z|
    # 1.5 mm (2026-12-16 15:14). Thesis conditions with luenberger: 5 of 5 (max |z| 0.20,
    # 1.07, 0.012, 0.39, 0.18 m).
    assert not lost, lost[:3]
    assert during['estimated'] >= MIN_ESTIMATED, during
    assert running, f'{run.outcome.failed}; last |z| {last_z:.3g} m'
    assert settled, f'{run.outcome.failed}; last |z| {last_z:.3g} m'
    assert run.outcome.exit_codes == {'auv_sim_node': 0, 'auv_observer_node': 0,
                                      'auv_controller_node': 0}


def test_adversarial_messages_and_parameters_neither_crash_nor_steer_the_loop(tmp_path: Path):
    """The loop as a user starts it: every node at its defaults (the profile's fin, sensor
    noise, the `kalman` observer, `lqr`)."""
    run_fuzz(tmp_path, {}, {}, observer=OBSERVER_DEFAULT)
