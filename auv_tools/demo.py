"""`make demo`: a 0 to 10 m dive of the REMUS 100 with its real stern plane (the profile's
actuator: 0.2374 rad, 0.5 rad/s, 0.1 s lag) and noisy sensors, through the three nodes started
from their entry points in lockstep, with the laws that survive it; then a table of metrics,
each settling time also as a ratio to the minimum-time manoeuvre T* of the same vehicle and fin
(auv_model.min_time). `--thesis` runs the thesis's regulation problem instead (LQR with the
Luenberger observer from a 1 m depth error, ideal fin, no noise); `--realtime` runs the dive in
real time at the sim's 100 Hz instead (the same code, auv_tools.run, as `auv_loop`).

The runs are on a private ROS domain of their own (auv_tools.launching.isolate_this_process)
unless ROS_DOMAIN_ID is set in the environment: then on that domain, with the user's discovery
settings, so that they can be watched from other terminals (and see whatever else is on it)."""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_model.metrics import peak_abs, settling_time, step_metrics
from auv_observer_node.parameters import THESIS_OBSERVER
from auv_sim_node.parameters import SENSOR_NOISE, THESIS_SIM
from auv_tools.launching import isolate_this_process, node_environment
from auv_tools.monitor import LoopMonitor
from auv_tools.run import LoopOutcome, LoopRun, LoopSpec

ROOT = Path(__file__).resolve().parent.parent
# Recordings go to runs/ of the source checkout, or of the working directory when the suite is
# installed (a colcon install: ROOT is then inside the install tree).
RUNS = ROOT / 'runs' if (ROOT / 'pyproject.toml').is_file() else Path.cwd() / 'runs'
DIVE_DEPTH = 10.0                     # m, the demo's target depth (positive down)
DIVE_PROFILE = 'remus_thesis'
# The vehicle's actuator and sensor noise, seeded: a pressure depth sensor and an AHRS of the
# REMUS class (docs/observers.md, "Sensor noise levels"; the `kalman` observer's defaults, the
# sim's defaults too, stated here so that the demo runs the same whatever the defaults).
VEHICLE_SIM = {'actuator': 'profile', 'initial_state': [0.0, 0.0, 0.0, 0.0], 'seed': 1,
               **SENSOR_NOISE}
VEHICLE_CONTROLLER = {'actuator': 'profile', 'depth_setpoint': DIVE_DEPTH}


@dataclass(frozen=True)
class DemoRun:
    """One row of the demo: a law, an observer and the controller's extra parameters."""

    controller: str
    observer: str
    label: str
    controller_params: dict = field(default_factory=dict)


# The laws that get the vehicle to 10 m with its fin (docs/control_laws.md, "At the actuator
# limit"): the cascade autopilot and the MPC on the raw setpoint, LQR on the generator's
# feasible trajectory (on the raw 10 m setpoint it saturates the fin and loses the vehicle).
DIVE_RUNS = (
    DemoRun('cascade', 'luenberger', 'setpoint 10 m'),
    DemoRun('lqr', 'luenberger', 'feasible reference',
            {'reference.type': 'feasible', 'reference.target_depth': DIVE_DEPTH}),
    DemoRun('mpc', 'kalman', 'setpoint 10 m'),
)


# A run fails when the sim's time stands still this long (s of wall time), not after a fixed
# total: on a loaded machine a lockstep run is slower (measured: a 60 s dive took 227 s beside
# a campaign on the 2 cores, where a total limit of 300 s had failed the next one at t = 33 s).
STALL_TIMEOUT = 120.0


def run_closed_loop(controller: str, observer: str, duration: float, log_dir: Path,
                    stall_timeout: float = STALL_TIMEOUT, sim_parameters: dict | None = None,
                    bag: Path | None = None, controller_parameters: dict | None = None,
                    profile: str | None = None, lockstep: bool = True,
                    observer_parameters: dict | None = None
                    ) -> tuple[LoopMonitor, LoopOutcome]:
    """Run the loop in lockstep (or real time) until the sim reaches `duration`
    (auv_tools.run), recording it to `bag` if given; returns the monitor (still holding its
    data) and the outcome (the stopped processes, the wall time of the run, why it failed if
    it did)."""
    spec = LoopSpec(controller=controller, observer=observer, duration=duration,
                    profile=profile, sim=sim_parameters or {},
                    controller_params=controller_parameters or {}, bag=bag,
                    observer_params=observer_parameters or {},
                    stall_timeout=stall_timeout, lockstep=lockstep)
    with LoopRun(spec, log_dir) as run:
        monitor = run.add(LoopMonitor)
        if run.start() and lockstep:
            run.wait_for_end()
        elif run.outcome.failed is None:
            # Real time: the end is the sim's status; its stamp (the clock when it was sent) is
            # no exact bound of the final sample's on a loaded machine, and the table does not
            # need the last few samples.
            run.wait(lambda: run.watcher.finished, what='the sim to reach end_time')
    return monitor, run.outcome


def _fmt(value: float, unit: str, digits: int = 3) -> str:
    return 'n/a' if math.isnan(value) else f'{value:.{digits}f}{unit}'


def metrics_row(monitor: LoopMonitor, controller: str, observer: str,
                target: float = 0.0) -> list[str]:
    """The thesis table's row: settling, overshoot, peak fin, final errors."""
    stamps, truth = monitor.truth.arrays()
    _, fin = monitor.fin.arrays()
    _, error = monitor.estimate_error()
    t = stamps * 1e-9
    m = step_metrics(t, truth[:, 0], target, fin[:, 0], error if observer != 'none' else None)
    return [controller, observer, _fmt(m.settling_time, ' s', 2),
            _fmt(m.overshoot_percent, ' %', 1), _fmt(m.peak_stern_plane, ' rad'),
            f'{m.final_depth_error:.2e} m', 'n/a' if math.isnan(m.final_estimate_error)
            else f'{m.final_estimate_error:.2e}']


def from_first_command(stamps: np.ndarray, command_stamps: np.ndarray) -> np.ndarray:
    """The samples from the one the first command answered on (real time: before it the sim
    holds the vehicle at rest, for as long as the nodes take to start)."""
    if command_stamps.size == 0:
        return np.ones(stamps.shape, dtype=bool)
    return stamps >= command_stamps[0]


def dive_row(monitor: LoopMonitor, run: DemoRun, minimum_time: float,
             realtime: bool = False) -> list[str]:
    """The dive table's row: settling in the 2 % band of the dive, its ratio to T*, peak
    pitch and fin, final depth error (in real time from the first command on)."""
    stamps, truth = monitor.truth.arrays()
    fin_stamps, fin = monitor.fin.arrays()
    if realtime:
        command_stamps, _ = monitor.command.arrays()
        moving = from_first_command(stamps, command_stamps)
        stamps, truth = stamps[moving], truth[moving]
        fin = fin[from_first_command(fin_stamps, command_stamps)]
    t = stamps * 1e-9
    settled = settling_time(t, truth[:, 0], DIVE_DEPTH)
    ratio = settled / minimum_time if math.isfinite(minimum_time) else math.nan
    return [run.controller, run.observer, run.label, _fmt(settled, ' s', 2),
            _fmt(ratio, '', 2), _fmt(math.degrees(peak_abs(truth[:, 1])), ' deg', 1),
            _fmt(peak_abs(fin[:, 0]), ' rad', 4), f'{abs(truth[-1, 0] - DIVE_DEPTH):.2e} m']


def print_table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, ['-' * w for w in widths], *rows]:
        print('| ' + ' | '.join(c.ljust(w) for c, w in zip(row, widths)) + ' |')


THESIS_HEADER = ['controller', 'observer', '2 % settling', 'overshoot', 'peak stern plane',
                 'final depth error', 'final |x - x_hat|']
DIVE_HEADER = ['controller', 'observer', 'reference', '2 % settling', 'settling / T*',
               'peak pitch', 'peak fin', 'final depth error']


def dive_minimum_time(profile: str) -> float:
    """T* of the dive for the profile's vehicle and actuator (s; NaN if the solver fails)."""
    from auv_model import DivingPlaneModel, load_profile
    from auv_model.min_time import minimum_time_manoeuvre
    model = DivingPlaneModel.from_profile(load_profile(profile))
    result = minimum_time_manoeuvre(model, model.actuator, DIVE_DEPTH)
    return result.T if result.success else math.nan


def _report_processes(outcome: LoopOutcome) -> bool:
    bad = [p for p in outcome.processes if p.returncode != 0]
    for process in bad:
        print(f'{process.name} exited with {process.returncode}; see {process.log_path}',
              file=sys.stderr)
    return not bad


def thesis_demo(args: argparse.Namespace, log_dir: Path, bag: Path | None) -> int:
    """The thesis's regulation problem: x0 = [1, 0, 0, 0], ideal fin, no noise."""
    print(f'{args.controller} + {args.observer}, {args.duration:g} s of vehicle time from '
          f'x0 = [1, 0, 0, 0] (remus_thesis, no noise, ideal fin as in the thesis); node logs '
          f'in {log_dir}', flush=True)
    monitor, outcome = run_closed_loop(args.controller, args.observer, args.duration,
                                       log_dir, bag=bag, sim_parameters=THESIS_SIM,
                                       controller_parameters=THESIS_CONTROLLER,
                                       observer_parameters=THESIS_OBSERVER)
    if outcome.failed:
        print(f'demo failed: {outcome.failed}', file=sys.stderr)
        return 1
    steps = len(monitor.truth.values) - 1
    print(f'{steps} control steps in {outcome.wall:.2f} s wall '
          f'({outcome.wall / max(steps, 1) * 1e3:.2f} ms per step)\n')
    print_table(THESIS_HEADER, [metrics_row(monitor, args.controller, args.observer)])
    if bag is not None:
        print(f'\nrecorded to {bag} (inspect with `.venv/bin/auv_bag info {bag}`)')
    return 0 if _report_processes(outcome) else 1


def dive_demo(args: argparse.Namespace, log_dir: Path, bag: Path | None) -> int:
    """The 0 to 10 m dive with the real fin and sensor noise, one run per law."""
    runs = DIVE_RUNS
    if args.controller is not None:
        runs = (DemoRun(args.controller, args.observer or 'luenberger', 'setpoint 10 m'),)
    minimum_time = dive_minimum_time(DIVE_PROFILE)
    mode = 'in real time' if args.realtime else 'in lockstep'
    print(f'0 to {DIVE_DEPTH:g} m dive of {DIVE_PROFILE} with its real fin (actuator: profile) '
          f'and sensor noise (seed {VEHICLE_SIM["seed"]}), {args.duration:g} s of vehicle '
          f'time per run {mode}; minimum time T* = {minimum_time:.2f} s; node logs in '
          f'{log_dir}', flush=True)
    rows, ok = [], True
    for index, run in enumerate(runs):
        run_bag = None if bag is None else bag.with_name(f'{bag.name}-{run.controller}')
        monitor, outcome = run_closed_loop(
            run.controller, run.observer, args.duration, log_dir / f'{index}-{run.controller}',
            sim_parameters=VEHICLE_SIM, profile=DIVE_PROFILE, bag=run_bag,
            controller_parameters={**VEHICLE_CONTROLLER, **run.controller_params},
            lockstep=not args.realtime)
        if outcome.failed:
            print(f'{run.controller} + {run.observer} failed: {outcome.failed}', file=sys.stderr)
            ok = False
            continue
        print(f'{run.controller} + {run.observer} ({run.label}): '
              f'{len(monitor.truth.values) - 1} {"samples" if args.realtime else "steps"} in '
              f'{outcome.wall:.1f} s wall'
              + (f', recorded to {run_bag}' if run_bag is not None else ''), flush=True)
        rows.append(dive_row(monitor, run, minimum_time, args.realtime))
        ok = _report_processes(outcome) and ok
    print()
    print_table(DIVE_HEADER, rows)
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--thesis', action='store_true',
                        help='the thesis regulation problem (1 m error, ideal fin, no noise)')
    parser.add_argument('--controller', help='one law instead of the demo\'s list '
                        '(--thesis: default lqr)')
    parser.add_argument('--observer', help='its observer (default luenberger)')
    parser.add_argument('--duration', type=float, help='vehicle time per run (s; default 60, '
                        '--thesis 30)')
    parser.add_argument('--bag', help='record into this bag directory (default: '
                        'runs/demo-<date>-<time>, one per run; "none" to not record)')
    parser.add_argument('--realtime', action='store_true',
                        help='run the dive in real time at 100 Hz instead of lockstep (not '
                        'with --thesis)')
    args = parser.parse_args(argv)
    if args.realtime and args.thesis:
        parser.error('--realtime runs the dive; --thesis runs in lockstep only')
    if args.duration is None:
        args.duration = 30.0 if args.thesis else 60.0
    if args.bag is None:
        args.bag = str(RUNS / time.strftime('demo-%Y%m%d-%H%M%S'))
    bag = None if args.bag == 'none' else Path(args.bag)
    if bag is not None:
        bag.parent.mkdir(parents=True, exist_ok=True)
    log_dir = Path(tempfile.mkdtemp(prefix='auv_demo_'))
    mode = 'real-time' if args.realtime else 'lockstep'
    if os.environ.get('ROS_DOMAIN_ID', '').strip():
        # The user's domain and discovery settings, the suite's Fast DDS profile unless the
        # user chose one (for the monitor of this process too, as for the nodes).
        os.environ.update(node_environment())
        print(f'{mode} runs on ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]} (set in the '
              'environment; unset it for a private domain)', flush=True)
    else:
        print(f'{mode} runs on ROS_DOMAIN_ID {isolate_this_process()} (a private domain; set '
              'ROS_DOMAIN_ID to watch them from other terminals)', flush=True)
    if args.thesis:
        args.controller = args.controller or 'lqr'
        args.observer = args.observer or 'luenberger'
        return thesis_demo(args, log_dir, bag)
    return dive_demo(args, log_dir, bag)


if __name__ == '__main__':
    raise SystemExit(main())
