"""The longest gap between consecutive commands of the running controller when a depth setpoint
step its law refuses arrives (issue 9): the verdict (ControlLaw.step_refusal, a simulation of
the step: 1.4-2.4 s of CPU for pole_placement's 1 m limit cycle on remus_thesis's fin) computed
in the setpoint callback (`--mode before`, as until 2026-12-16) or by the supervisor's worker
thread while the commands go on (`--mode after`, the node's real-time default).

Real time: auv_sim and auv_observer (kalman) as subprocesses from their entry points, the
controller (pole_placement, actuator profile, the defaults otherwise) in this process, so that
each call of its command publisher is timed (time.monotonic) and `before` can put the
synchronous callback back. No sensor noise (the vehicle stays at rest at 0 m under
pole_placement, which the noise alone can take out of the recoverable region); after
`--settle` s one depth_setpoint of `--depth` + 0.01 k m (trial k, stamped now) is published
per trial, `--trials` times, a step no cache has (a first verdict each time; the first
trial of `after` includes starting the worker's process). The nodes and this process run
under SCHED_FIFO (`--realtime-priority`, default 10, as tests/test_fuzz_dds.py runs them:
the other load of a shared machine then takes nothing from the loop; the worker's process
runs under SCHED_OTHER at nice 10). Per trial: the longest gap
between consecutive commands from 1 s before the setpoint until 1 s after the verdict, the
time the verdict took, and the gap of the same length of time before the setpoint; at the end
the sim's command-watchdog firings (its `command timeouts`, 0.2 s without a command) of the
run.
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.node import Node

from auv_controller_node.laws import base
from auv_ros.messages import SUITE_QOS, depth_message, fill_depth
from auv_sim_node.parameters import NO_SENSOR_NOISE
from auv_tools.faults import realtime_scheduling
from auv_tools.launching import isolate_this_process
from auv_tools.run import LoopRun, LoopSpec
from bench_common import load_average, print_machine_info, print_table


class SetpointSender(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('setpoint_sender', **kwargs)
        self.pub = self.create_publisher(PointStamped, 'depth_setpoint', SUITE_QOS)

    def send(self, depth: float) -> None:
        self.pub.publish(fill_depth(depth_message(), depth, self.get_clock().now().nanoseconds))


def timed_publisher(controller) -> list[float]:
    """Wrap the controller's command publisher: the wall time of each publish."""
    times: list[float] = []
    publish = controller.command_pub.publish

    def timed(msg) -> None:
        times.append(time.monotonic())
        publish(msg)
    controller.command_pub.publish = timed
    return times


def synchronous_setpoints(controller) -> None:
    """The setpoint callback as before: the verdict computed in it."""
    supervisor = controller.supervisor

    def on_setpoint(msg: PointStamped) -> None:
        supervisor.refusals_off_path = False
        controller._carry_out(supervisor.on_setpoint(
            msg.point.z, msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec,
            controller.get_clock().now().nanoseconds))
    for subscription in controller.subscriptions:
        if subscription.topic_name.endswith('depth_setpoint'):
            subscription.callback = on_setpoint


def max_gap(times: list[float], start: float, end: float) -> float:
    inside = np.array([t for t in times if start <= t <= end])
    return float(np.diff(inside).max()) if len(inside) > 1 else float('nan')


def run(mode: str, depth: float, trials: int, settle: float, log_dir: Path,
        priority: int) -> dict:
    fifo = {'realtime_priority': priority} if priority else {}
    spec = LoopSpec(controller='pole_placement', observer='kalman', duration=None,
                    lockstep=False, in_process=frozenset({'controller'}),
                    sim={'initial_state': [0.0, 0.0, 0.0, 0.0], **NO_SENSOR_NOISE, **fifo},
                    observer_params=fifo)
    rows = []
    with realtime_scheduling(priority), LoopRun(spec, log_dir) as loop:
        sender = loop.add(SetpointSender)
        loop.start()
        controller = loop.nodes['controller']
        times = timed_publisher(controller)
        if mode == 'before':
            synchronous_setpoints(controller)
        supervisor = controller.supervisor
        assert loop.wait(lambda: len(times) > 100 * settle, 120.0, 'the loop to run')
        for trial in range(trials):
            if supervisor.law.name != 'pole_placement':
                break                                  # the envelope's fallback took over
            base._REFUSALS._verdicts.clear()           # a first verdict every time
            supervisor._requested = None
            refused = supervisor.rejected['setpoint_step_refused']
            in_force = supervisor.depth_reference
            wait_from = time.monotonic()
            loop.wait(lambda: time.monotonic() - wait_from > 1.0, 5.0)
            sent = time.monotonic()
            sender.send(depth + 0.01 * trial)          # a new step: no cache has it
            loop.wait(lambda: supervisor.rejected['setpoint_step_refused'] > refused
                      or supervisor.depth_reference != in_force, 30.0, 'the verdict')
            verdict = time.monotonic()
            loop.wait(lambda: time.monotonic() - verdict > 1.0, 5.0)
            span = verdict - sent + 2.0
            rows.append({'gap': max_gap(times, sent - 1.0, verdict + 1.0),
                         'verdict': verdict - sent,
                         'baseline': max_gap(times, sent - 1.0 - span, sent - 1.0),
                         'depth_reference': supervisor.depth_reference,
                         'running': supervisor.law.name})
            print(f'  {mode} trial {trial}: {rows[-1]}', flush=True)
        load = load_average()
    log = (log_dir / 'auv_sim_node.log').read_text()
    found = re.findall(r'command timeouts (\d+)', log)
    lost = re.findall(r'vehicle lost: (.*)', log)
    return {'rows': rows, 'timeouts': int(found[-1]) if found else None, 'load': load,
            'lost': lost[-1] if lost else 'no'}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--mode', choices=['before', 'after', 'both'], default='both')
    parser.add_argument('--depth', type=float, default=1.0)
    parser.add_argument('--trials', type=int, default=3)
    parser.add_argument('--settle', type=float, default=5.0)
    parser.add_argument('--realtime-priority', type=int, default=10,
                        help='SCHED_FIFO priority of the nodes and of this process (the '
                             'controller); 0: normal scheduling')
    parser.add_argument('--log-dir', type=Path, default=None)
    args = parser.parse_args(argv)
    domain = isolate_this_process()
    log_root = args.log_dir or Path(tempfile.mkdtemp(prefix='auv_bench_refusal_'))
    print(f'step refusal gap on ROS_DOMAIN_ID {domain}: real time, pole_placement, a '
          f'{args.depth:g} m setpoint step x {args.trials}, SCHED_FIFO '
          f'{args.realtime_priority or "off"}; logs in {log_root}')
    print('machine:')
    print_machine_info()
    table = []
    for mode in (['before', 'after'] if args.mode == 'both' else [args.mode]):
        result = run(mode, args.depth, args.trials, args.settle, log_root / mode,
                     args.realtime_priority)
        for k, row in enumerate(result['rows']):
            table.append([mode, str(k), f'{row["verdict"]:.3f}', f'{row["gap"] * 1e3:.1f}',
                          f'{row["baseline"] * 1e3:.1f}', f'{row["depth_reference"]:g}',
                          row['running']])
        print(f'  {mode}: sim command timeouts {result["timeouts"]}, vehicle lost: '
              f'{result["lost"]}; load {result["load"]}', flush=True)
    print()
    print_table(['mode', 'trial', 'verdict after s', 'max gap ms', 'max gap before ms',
                 'setpoint in force m', 'law running after'], table)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
