"""The nodes started as a user starts them: console scripts with --ros-args, params files,
remaps and a namespace; one real-time run at 100 Hz (no timing thresholds asserted). The loop
runner (auv_tools.run) that starts them: a node that dies or a loop that never ends is a failed
outcome, not an exception. The entry-point wrapper's callback guard: a callback that raises is
counted and logged, and the node keeps spinning (bad start-up inputs: test_startup_errors)."""

from __future__ import annotations

import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.node import Node

from auv_model import load_profile
from auv_ros.ros_main import CallbackGuard, answer_every_request, spin_guarded
from auv_tools.launching import start_node
from auv_tools.monitor import LoopMonitor
from auv_tools.run import ROLES, LoopRun, LoopSpec, final_sample_bound_ns, run_loop

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parent.parent / 'config'


def test_real_time_loop_closes_at_100_hz(tmp_path):
    # Each node with its params file (config/auv_*.yaml, the defaults, for any namespace), in
    # a namespace, in real time with no end_time: the run lasts until the monitor has seen
    # 1200 commands.
    spec = LoopSpec(duration=None, lockstep=False, namespace='/auv1',
                    params_files={role: str(CONFIG / f'auv_{role}.yaml') for role in ROLES})
    with LoopRun(spec, tmp_path) as run:
        monitor = run.add(LoopMonitor, namespace='/auv1')
        run.start()
        # 12 s of vehicle time once the loop has closed (the sim holds its initial state until
        # the first command); a node that exits before makes the wait fail.
        closed = run.wait(lambda: len(monitor.command.values) >= 1200, timeout=90.0,
                          what='1200 commands')
    assert closed, run.outcome.failed
    processes = run.outcome.processes
    stamps, truth = monitor.truth.arrays()
    command_stamps, commands = monitor.command.arrays()
    fin_stamps, applied = monitor.fin.arrays()
    assert np.abs(commands).max() > 0.1               # the law acted on the estimates
    # The loop is closed through the vehicle's real fin (the params files' default `actuator:
    # profile`, REMUS 100: angle and rate limit, 0.1 s lag): the applied angle is never beyond
    # the angle limit, and it moves with the law's commands (no convergence threshold: on a
    # loaded machine real time may lag; lockstep tests that, and the fin's rate limit and lag:
    # tests/test_core_actuator.py, tests/test_default_conditions.py). In real time the sim
    # integrates the time since its last tick and a command may arrive after its period began,
    # so the applied angle is not a function of the commands the monitor saw: measured on a
    # loaded machine, only 29 % of the steps went towards the command answering the sample
    # before. The monitor may match the controller's publisher later than the sim's, so
    # compare from 0.1 s after the first command it saw.
    limit = load_profile('remus_thesis').actuator.angle_limit
    recent = fin_stamps > command_stamps[0] + 100_000_000
    assert np.abs(applied).max() <= limit
    assert np.abs(applied[recent, 0]).max() > 0.1              # the law's commands moved it
    assert np.count_nonzero(applied[recent, 0]) > 500
    est_stamps, _ = monitor.estimate.arrays()
    # Estimates carry the stamps of measurements (from the first ground_truth the monitor
    # received: it may match the sim's publisher after the observer's; up to the last one it
    # received: the run stops as the 1200th command arrives, an estimate may beat its truth).
    est_stamps = est_stamps[(est_stamps >= stamps[0]) & (est_stamps <= stamps[-1])]
    assert est_stamps.size > 100 and set(est_stamps) <= set(stamps)
    for process in processes:
        output = process.output()
        assert 'Traceback' not in output, output[-3000:]
        assert 'stopped' in output                     # counters logged at Ctrl-C
    assert run.outcome.exit_codes == {'auv_sim_node': 0, 'auv_observer_node': 0,
                                      'auv_controller_node': 0}


def exit_code(process, timeout: float = 30.0) -> int | None:
    """The exit code, or None (and the process stopped) if it is still running."""
    try:
        return process.process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.stop()
        return None


def test_a_node_refuses_a_bad_configuration_without_a_traceback(tmp_path):
    process = start_node('auv_sim_node', {'vehicle_profile': 'remus_9000'}, log_dir=tmp_path)
    assert exit_code(process) == 2
    output = process.output()
    assert 'unknown vehicle profile' in output and 'remus_thesis' in output
    assert 'Traceback' not in output
    process = start_node('auv_controller_node', {'pole_placement.poles': [1.0, 2.0]},
                         log_dir=tmp_path)
    assert exit_code(process) == 2
    assert 'expected 4 poles' in process.output()


def test_the_demo_runs_the_lockstep_loop_from_the_entry_points_and_stops_cleanly(capsys,
                                                                                 tmp_path):
    """`make demo`'s path, shortened: after the sim stops, the sim clock is frozen and nothing
    arrives; Ctrl-C must still stop every node (and the recorder) with exit code 0."""
    from auv_tools.demo import main as demo_main
    bag = tmp_path / 'demo_bag'
    assert demo_main(['--thesis', '--duration', '3', '--bag', str(bag)]) == 0
    table = capsys.readouterr().out
    assert '300 control steps' in table
    assert '| lqr        | luenberger |' in table
    assert f'recorded to {bag}' in table
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in metadata['rosbag2_bagfile_information']['topics_with_message_count']}
    # 301 samples; the t = 0 sample is re-sent every 0.2 s until the loop closes, so a few
    # identical repeats of it are recorded too.
    assert 301 <= counts['/ground_truth'] <= 340 and counts['/stern_plane_cmd'] >= 300


def test_the_dive_demo_runs_a_law_with_the_real_fin_and_reports_it_against_t_star(capsys):
    """`make demo` itself (one law, shortened): the 0 to 10 m dive through the entry points
    with the profile's fin and noise; the row gives the ratio to T* and stays within the fin."""
    from auv_tools.demo import DIVE_DEPTH, main as demo_main
    assert demo_main(['--controller', 'cascade', '--duration', '8', '--bag', 'none']) == 0
    out = capsys.readouterr().out
    t_star = float(out.split('minimum time T* = ')[1].split(' s')[0])
    assert 15.0 < t_star < 19.0         # 16.97 s measured (50 intervals; 16.87 s on 200)
    row = next(line for line in out.splitlines() if line.startswith('| cascade'))
    cells = [c.strip() for c in row.strip('|').split('|')]
    assert cells[:3] == ['cascade', 'luenberger', f'setpoint {DIVE_DEPTH:g} m']
    assert cells[3] == 'n/a'                        # 8 s is less than T*: not settled yet
    assert float(cells[6].split()[0]) <= 0.2374 + 1e-9      # peak fin within the REMUS fin
    # After 8 s the vehicle is on its way down: 7.07 m to go measured, from 10 m at the start.
    assert 1.0 < float(cells[7].split()[0]) < 9.0


def test_a_stall_timeout_fails_a_run_only_when_the_sim_stands_still(monkeypatch):
    """The demo's limit (auv_tools.demo.STALL_TIMEOUT): no total wall time, a failure only
    when the sim's reported time has not moved for stall_timeout s."""
    from types import SimpleNamespace

    import auv_tools.run as run_module
    assert LoopSpec(duration=60.0).timeout() == 600.0              # max(60, 10 x duration)
    spec = LoopSpec(duration=60.0, stall_timeout=5.0)
    assert spec.timeout() is None
    clock = [0.0]
    monkeypatch.setattr(run_module.time, 'monotonic', lambda: clock[0])
    watcher = SimpleNamespace(finished=False, sim_status={}, describe_sim=lambda: 'at t = 1 s')
    run = SimpleNamespace(spec=spec, watcher=watcher, _progress=None)
    stalled = LoopRun._stalled.__get__(run)
    for t in range(0, 100, 4):            # the sim's time moves every 4 s: never stalled
        clock[0] = float(t)
        watcher.sim_status = {'time': str(t)}
        assert stalled() is None
    clock[0] += 5.5                        # then stands still for more than 5 s
    assert 'no progress for 5 s' in stalled()
    watcher.finished = True                # the end is no stall
    assert stalled() is None


def test_a_loop_whose_nodes_refuse_their_configuration_is_a_failed_outcome(tmp_path):
    outcome, _ = run_loop(LoopSpec(profile='remus_9000', duration=1.0), tmp_path)
    # The first node found dead, with the tail of its log; the others were stopped (those
    # still starting up by the SIGINT).
    dead, _, rest = outcome.failed.partition(' exited 2: ')
    assert 'unknown vehicle profile' in rest
    assert outcome.exit_codes[dead] == 2
    assert sorted(outcome.exit_codes) == ['auv_controller_node', 'auv_observer_node',
                                          'auv_sim_node']
    assert all(p.log_path.parent == tmp_path for p in outcome.processes)


def test_a_loop_that_never_reaches_its_end_times_out_as_a_failed_outcome():
    # In process (no start-up cost): the sim holds t = 0 for 5 ground_truth subscribers, of
    # which there is one (the controller's, state feedback).
    spec = LoopSpec(observer='none', duration=1.0, in_process=frozenset(ROLES),
                    sim={'lockstep_min_subscribers': 5}, wall_timeout=3.0)
    outcome, _ = run_loop(spec)
    assert outcome.failed.startswith('timed out after')
    assert 'waiting for the sim to reach end_time; sim: ' in outcome.failed
    assert outcome.nodes['sim'].schedule.step == 0 and not outcome.nodes['sim'].schedule.finished


def test_the_final_sample_bound_separates_the_last_sample_from_the_one_before():
    """From the sim's final /diagnostics values: half a period below the last sample."""
    period = 10_000_000
    lockstep = {'time': '5.000', 'steps': '500', 'lockstep': 'True'}
    bound = final_sample_bound_ns(lockstep, stamp_ns=123)
    assert 500 * period >= bound > 499 * period
    # Real time: the samples are stamped with the wall clock, the status just after the last.
    realtime = {'time': '5.000', 'steps': '500', 'lockstep': 'False'}
    last = 1_700_000_000_000_000_000
    bound = final_sample_bound_ns(realtime, stamp_ns=last + 200_000)
    assert last >= bound > last - period


class _Logger:
    def __init__(self) -> None:
        self.errors: list[str] = []

    def error(self, text: str) -> None:
        self.errors.append(text)


class _Host:
    """What CallbackGuard uses of a node: its logger and (optionally) callback_errors."""

    def __init__(self, with_counter: bool) -> None:
        self.logger = _Logger()
        if with_counter:
            self.callback_errors: Counter[str] = Counter()

    def get_logger(self) -> _Logger:
        return self.logger


def test_the_callback_guard_counts_every_exception_and_logs_each_type_throttled():
    now = [100.0]
    host = _Host(with_counter=True)
    guard = CallbackGuard(host, throttle=2.0, clock=lambda: now[0])
    for _ in range(3):
        guard(ValueError('bad\nvalue'))
        now[0] += 0.5
    guard(ZeroDivisionError('float division by zero'))
    now[0] += 1.0                              # 2.5 s after the first ValueError
    guard(ValueError('again'))
    assert host.callback_errors == {'ValueError': 4, 'ZeroDivisionError': 1}
    assert guard.counts is host.callback_errors
    assert host.logger.errors == [
        'callback failed: ValueError: bad value; 1 so far',
        'callback failed: ZeroDivisionError: float division by zero; 1 so far',
        'callback failed: ValueError: again; 4 so far']
    bare = _Host(with_counter=False)           # a node without the attribute: the guard's own
    CallbackGuard(bare)(KeyError('k'))
    assert not hasattr(bare, 'callback_errors') and bare.logger.errors == [
        "callback failed: KeyError: 'k'; 1 so far"]


class _FaultyNode(Node):
    """A timer that raises every other tick, another that counts; stops itself after
    `ticks` ticks of the second."""

    def __init__(self, context, stop: list[int], ticks: int) -> None:
        super().__init__('faulty', context=context)
        self.callback_errors: Counter[str] = Counter()
        self.faulty_ticks = self.good_ticks = 0
        self.create_timer(0.005, self._faulty)
        self.create_timer(0.005, self._good)
        self._stop, self._ticks = stop, ticks

    def _faulty(self) -> None:
        self.faulty_ticks += 1
        if self.faulty_ticks % 2:
            raise RuntimeError(f'tick {self.faulty_ticks}')

    def _good(self) -> None:
        self.good_ticks += 1
        if self.good_ticks >= self._ticks:
            self._stop.append(0)


def test_a_node_whose_callback_raises_keeps_spinning(capfd):
    context = rclpy.Context()
    rclpy.init(context=context)
    stop: list[int] = []
    node = _FaultyNode(context, stop, ticks=40)
    try:
        spin_guarded(node, stop)
        assert stop and node.good_ticks == 40
        raised = (node.faulty_ticks + 1) // 2
        # Measured 40-42 faulty ticks per 40 good ones (the timers share a period) at a load
        # of 16 on 2 cores: 10 raised leaves room for a much slower machine.
        assert raised >= 10 and node.callback_errors == {'RuntimeError': raised}
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    log = capfd.readouterr().err
    assert 'callback failed: RuntimeError: tick 1; 1 so far' in log
    assert 'Traceback' not in log


def test_a_parameter_request_rclpy_cannot_decode_is_answered_with_a_refusal():
    # rclpy's parameter service raises ValueError on a type id it does not know (255): the
    # request would never be answered and `ros2 param set` would hang. It is refused before
    # rclpy decodes it, as bad input (rejected_requests), not a callback error.
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('answering', context=context)
    try:
        node.callback_errors, node.rejected_requests = Counter(), Counter()
        node.declare_parameter('gain', 1.0)
        answer_every_request(node, CallbackGuard(node))
        services = {service.srv_name: service for service in node.services}
        bad = ParameterMsg(name='gain')
        bad.value.type = 255
        request = SetParameters.Request(parameters=[bad, bad])
        response = services['answering/set_parameters'].callback(
            request, SetParameters.Response())
        assert [r.successful for r in response.results] == [False, False]
        assert response.results[0].reason.startswith(
            "request refused: parameter 'gain' has type id 255")
        atomic = services['answering/set_parameters_atomically'].callback(
            SetParametersAtomically.Request(parameters=[bad]),
            SetParametersAtomically.Response())
        assert not atomic.result.successful
        assert node.callback_errors == {}
        assert node.rejected_requests == {'parameter_type_unknown': 2}
        assert node.get_parameter('gain').value == 1.0
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
