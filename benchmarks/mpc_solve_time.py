"""The `mpc` law's solve time per control step in the running node, and the wall-time ratio of
a lockstep run with `mpc` to one with `lqr` (issue 10, section 6).

Both runs are in-process lockstep loops (auv_tools.inprocess.run_full_loop: the three nodes of
the suite, the controller on ground truth) of the same vehicle time, `remus_thesis` with the
profile's fin (`actuator: profile`) from rest at 0 m to a raw setpoint (default 10 m), in the
same process, one after the other. The solve time is `MpcLaw.command` timed around each call
(time.perf_counter, wall; and time.thread_time, the CPU of the controller's thread, which the
other processes' load does not inflate) inside the controller node: the QP update, the
solver's solve and the fin-model step. The goal: p99 < 2 ms at 100 Hz on this machine.

    .venv/bin/python benchmarks/mpc_solve_time.py --duration 30 --setpoint 10
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

from auv_controller_node.laws.mpc import MpcLaw
from auv_tools.inprocess import run_full_loop
from bench_common import print_machine_info

SOLVE_TIMES: list[float] = []
SOLVE_CPU: list[float] = []
FALLBACKS: Counter[str] = Counter()
_COMMAND = MpcLaw.command


def _timed_command(self: MpcLaw, x: np.ndarray, reference: object) -> float:
    """MpcLaw.command, timed; the law's fallback counter copied after each call."""
    start, cpu = time.perf_counter(), time.thread_time()
    value = _COMMAND(self, x, reference)
    SOLVE_TIMES.append(time.perf_counter() - start)
    SOLVE_CPU.append(time.thread_time() - cpu)
    FALLBACKS.clear()
    FALLBACKS.update(self.fallbacks)
    return value


def run(controller: str, duration: float, setpoint: float) -> float:
    """Wall time (s) of one lockstep run of `duration` s of vehicle time with `controller`."""
    start = time.perf_counter()
    run_full_loop(duration, sim={'actuator': 'profile', 'initial_state': [0.0, 0.0, 0.0, 0.0]},
                  observer={'observer': 'none'},
                  controller={'controller': controller, 'depth_setpoint': setpoint,
                              'actuator': 'profile'})
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=30.0, help='s of vehicle time')
    parser.add_argument('--setpoint', type=float, default=10.0, help='raw depth setpoint, m')
    args = parser.parse_args()
    print_machine_info()
    MpcLaw.command = _timed_command                 # the node builds its laws from this class
    try:
        mpc_wall = run('mpc', args.duration, args.setpoint)
    finally:
        MpcLaw.command = _COMMAND
    times = np.array(SOLVE_TIMES) * 1e3
    cpu = np.array(SOLVE_CPU) * 1e3
    lqr_wall = run('lqr', args.duration, args.setpoint)
    print(f'mpc solve time per control step ({len(times)} steps): p50 '
          f'{np.percentile(times, 50):.3f} ms, p99 {np.percentile(times, 99):.3f} ms, max '
          f'{times.max():.3f} ms (wall); CPU of the thread p50 {np.percentile(cpu, 50):.3f} ms, '
          f'p99 {np.percentile(cpu, 99):.3f} ms, max {cpu.max():.3f} ms; fallbacks '
          f'{dict(FALLBACKS) or "none"}')
    print(f'lockstep wall time, {args.duration:g} s of vehicle time: mpc {mpc_wall:.2f} s, '
          f'lqr {lqr_wall:.2f} s, ratio {mpc_wall / lqr_wall:.2f}')


if __name__ == '__main__':
    main()
