"""Where one node's time goes inside the running loop (a profiling aid, not a benchmark).

The chosen node runs in this process with its subscription and timer callbacks and its
publishers' publish() wrapped by timers; the other two run as subprocesses. sim, observer,
controller: the suite's nodes (the others from their entry points); relay_a, relay_b,
relay_c: the lockstep relay of relay_nodes.py (the others as `relay_nodes.py b` etc.), for
comparison. Lockstep (config/lockstep.yaml) or real time (suite only). For each callback and
publish: calls per step, wall and main-thread CPU time per call; for the executor:
main-thread CPU outside the callbacks per spin_once (wait set built, message taken and
converted, dispatched; the blocking wait itself uses none); the process's CPU time per step
(all threads, DDS included).

    .venv/bin/python benchmarks/insitu_profile.py --node observer [--mode realtime]
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import io
import pstats
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Callable

import numpy as np
from rclpy.node import Node

from auv_observer_node.node import ObserverNode
from auv_sim_node.node import SimNode
from auv_tools.launching import NodeProcess, isolate_this_process
from auv_tools.run import ROLES, LoopRun, LoopSpec, Session, first_exit
from auv_ros.messages import stamp_to_ns
from bench_common import cpu_seconds, load_average, print_machine_info, print_table, start_relay
from relay_nodes import HopA, make_node

RELAY_STEPS = 10 ** 9


class CallbackTimes:
    """Wall and thread-CPU durations of the wrapped callbacks, by label."""

    def __init__(self) -> None:
        self.wall: dict[str, list[int]] = defaultdict(list)
        self.cpu: dict[str, list[int]] = defaultdict(list)
        self.cpu_in_callbacks = 0          # top-level calls only (publish runs inside one)
        self.enabled = False
        self._depth = 0

    def wrap(self, label: str, callback: Callable) -> Callable:
        def timed(*args):
            if not self.enabled:
                return callback(*args)
            wall, cpu = time.perf_counter_ns(), time.thread_time_ns()
            self._depth += 1
            try:
                return callback(*args)
            finally:
                self._depth -= 1
                cpu = time.thread_time_ns() - cpu
                self.wall[label].append(time.perf_counter_ns() - wall)
                self.cpu[label].append(cpu)
                if self._depth == 0:
                    self.cpu_in_callbacks += cpu
        return timed


def instrument(node: Node, times: CallbackTimes) -> None:
    for sub in node.subscriptions:
        sub.callback = times.wrap(f'sub {sub.topic_name}', sub.callback)
    for index, timer in enumerate(node.timers):
        name = getattr(timer.callback, '__name__', f'timer{index}')
        period_ms = timer.timer_period_ns * 1e-6
        timer.callback = times.wrap(f'timer {name} ({period_ms:g} ms)', timer.callback)
    for publisher in node.publishers:
        publisher.publish = times.wrap(f'  publish {publisher.topic_name}', publisher.publish)


class Relay:
    """The relay counterpart of auv_tools.run.LoopRun: one hop in this process, the other two
    as `relay_nodes.py` subprocesses."""

    def __init__(self, name: str, log_dir: Path) -> None:
        self.session = Session()
        role = name[-1]
        self.node = self.session.add(make_node, role=role, steps=RELAY_STEPS, bare=False,
                                     min_subscribers=0, namespace='/relay')
        self.processes = [start_relay(r, log_dir, steps=RELAY_STEPS,
                                      extra_args=['--min-subscribers', '0'])
                          for r in 'abc' if r != role]

    def stop(self) -> dict[str, int]:
        """SIGINT one by one, hop a last, spinning the in-process hop meanwhile;
        NodeProcess.stop reaps or escalates."""
        codes = {}
        for process in sorted(self.processes, key=lambda p: p.name == 'relay_a'):
            process.interrupt()
            self.session.wait(lambda: process.process.poll() is not None, 10.0)
            codes[process.name] = process.stop()
        self.session.close()
        return codes


Built = tuple[Node, Session, list[NodeProcess], LoopRun | Relay]


def build(name: str, lockstep: bool, log_dir: Path) -> Built:
    """The in-process node, its session, the two other processes of its loop, and what stops
    them: for the suite an auv_tools.run.LoopRun (config/lockstep.yaml in lockstep, no
    end_time) with the node `in_process`."""
    if name.startswith('relay_'):
        relay = Relay(name, log_dir)
        return relay.node, relay.session, relay.processes, relay
    assert name in ROLES
    loop = LoopRun(LoopSpec(controller='lqr', observer='luenberger', duration=None,
                            lockstep=lockstep, in_process=frozenset({name})), log_dir)
    loop.start()
    return loop.nodes[name], loop.session, loop.processes, loop


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--node', required=True,
                        choices=[*ROLES, 'relay_a', 'relay_b', 'relay_c'])
    parser.add_argument('--mode', choices=['lockstep', 'realtime'], default='lockstep')
    parser.add_argument('--gc', choices=['default', 'freeze', 'disable'], default='default',
                        help='in-process garbage collector during the run (an experiment)')
    parser.add_argument('--cprofile', type=Path, default=None,
                        help='also run cProfile over the measured loop, stats into this file '
                             '(slows the node down; top functions printed)')
    parser.add_argument('--seconds', type=float, default=20.0,
                        help='wall time measured after at least 3 s of warm-up, once the '
                             'loop runs (default 20)')
    args = parser.parse_args(argv)
    domain = isolate_this_process()
    log_dir = Path(tempfile.mkdtemp(prefix='auv_insitu_'))
    lockstep = args.mode == 'lockstep'
    if args.node.startswith('relay_') and not lockstep:
        parser.error('the relay is profiled in lockstep only')
    print(f'in-situ profile of the {args.node} ({args.mode}) on ROS_DOMAIN_ID {domain}; '
          f'logs in {log_dir}')
    print('machine:')
    print_machine_info()
    node, session, processes, run = build(args.node, lockstep, log_dir)
    executor = session.executor
    times = CallbackTimes()
    instrument(node, times)
    spins = 0
    spin_cpu = 0
    try:
        begin = time.monotonic()
        problem = session.wait(lambda: time.monotonic() - begin >= 3.0 and _step(node) > 0,
                               60.0, lambda: first_exit(processes))
        if problem:
            raise TimeoutError(f'the loop did not start: {problem}')
        if args.gc == 'freeze':
            gc.collect()
            gc.freeze()
        elif args.gc == 'disable':
            gc.disable()
        collections_before = sum(s['collections'] for s in gc.get_stats())
        profiler = cProfile.Profile(time.thread_time_ns, 1e-9) if args.cprofile else None
        times.enabled = True
        step0 = _step(node)
        cpu0 = cpu_seconds()
        start = time.monotonic()
        if profiler:
            profiler.enable()
        while time.monotonic() - start < args.seconds:
            cpu = time.thread_time_ns()
            executor.spin_once(timeout_sec=0.1)
            spin_cpu += time.thread_time_ns() - cpu
            spins += 1
        if profiler:
            profiler.disable()
        times.enabled = False
        collections = sum(s['collections'] for s in gc.get_stats()) - collections_before
        gc.enable()
        steps = _step(node) - step0
        process_cpu = cpu_seconds() - cpu0
    finally:
        codes = run.stop()
        codes = codes.exit_codes if isinstance(run, LoopRun) else codes
    rows = []
    for label in times.wall:
        wall = np.array(times.wall[label]) * 1e-3
        cpu = np.array(times.cpu[label]) * 1e-3
        rows.append([label, f'{len(wall) / steps:.2f}', f'{np.median(wall):.1f}',
                     f'{np.percentile(wall, 99):.1f}', f'{np.median(cpu):.1f}',
                     f'{cpu.sum() / steps:.1f}'])
    outside = (spin_cpu - times.cpu_in_callbacks) * 1e-3
    rows.append(['executor outside callbacks (per spin_once)', f'{spins / steps:.2f}', '', '',
                 f'{outside / spins:.1f}', f'{outside / steps:.1f}'])
    rows.append(['main thread total', '', '', '', '', f'{spin_cpu * 1e-3 / steps:.1f}'])
    rows.append(['process, all threads', '', '', '', '', f'{process_cpu * 1e6 / steps:.1f}'])
    print(f'\n{steps} steps in {args.seconds:g} s ({args.seconds * 1e3 / steps:.2f} ms/step); '
          f'load {load_average()}; exit codes {codes}; gc {args.gc}, {collections} collections')
    print_table(['callback', 'calls/step', 'wall median us', 'wall p99 us', 'CPU median us',
                 'CPU us/step'], rows)
    if profiler and args.cprofile:
        profiler.dump_stats(str(args.cprofile))
        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats('tottime').print_stats(20)
        print(f'cProfile (thread CPU time) over {steps} steps, by own time:')
        print(text.getvalue())
    return 0


def _step(node: Node) -> int:
    """Steps so far: the sim's (relay a's) counter, else the stamp of the newest estimate,
    command or relayed message in periods."""
    if isinstance(node, (SimNode, HopA)):
        return node.schedule.step if isinstance(node, SimNode) else node.step
    if hasattr(node, 'out'):                          # relay b or c
        return stamp_to_ns(node.out.header.stamp) // 10_000_000
    if isinstance(node, ObserverNode):
        latest = node.runner.latest()
        return 0 if latest is None else latest[0] // 10_000_000
    return (node.supervisor.state_stamp_ns or 0) // 10_000_000


if __name__ == '__main__':
    raise SystemExit(main())
