"""Sweep of the `mpc` law (a measurement, not a test; issue 10, sections 3 and 5): settling /
T* on every profile x step x observer x sensor noise of the vehicle campaign
(config/campaigns/vehicle.yaml), through the lockstep loop without ROS
(auv_tools.core_loop.run_core_loop, bit-identical to the nodes), with the profile's fin on
the sim and the controller (`actuator: profile`), from rest at 0 m to the constant reference
(reference.type constant, reference.depth = the step), 60 s, 100 Hz. Settling is the 2 % band
of the step (auv_model.metrics.settling_time on the ground truth, as auv_bag/vehicle_metrics.py),
T* the minimum time of the same step (auv_model/min_time.py, 50 intervals). The law's solve
time (CPU, time.process_time around MpcLaw.command) and its fallbacks are reported per run.
The solver's time limit is off (mpc.time_limit 0) unless --params sets it: the numbers are then
independent of the machine's load.

    .venv/bin/python benchmarks/mpc_sweep.py [--profiles remus_thesis,remus_min_phase]
        [--steps 1,5,10] [--observers none,luenberger,hgo_reduced,hgo_full,kalman]
        [--noise both|off|on] [--params '{"moves": 20}']
        [--observer-params '{"kalman.pitch_noise_std": 1.0}'] [--jobs 2] [--markdown]

--observer-params sets observer parameters over their defaults; for example the kalman filter
told that the imu is 1 rad / 1 rad/s noisy (their largest values) weighs the depth alone: the
depth-only filter of docs/mpc.md's "Depth alone under noise".
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv_controller_node.laws.mpc import MpcLaw  # noqa: E402
from auv_model import DivingPlaneModel, load_profile  # noqa: E402
from auv_model.metrics import overshoot_percent, settling_time  # noqa: E402
from auv_model.min_time import minimum_time_manoeuvre  # noqa: E402
from auv_tools.core_loop import run_core_loop  # noqa: E402

DURATION = 60.0                        # s, as the vehicle campaign
# The noisy scenarios' sensor noise (config/campaigns/vehicle.yaml, x-noise).
NOISE = {'depth_noise_std': 0.02, 'pitch_noise_std': 0.0035, 'pitch_rate_noise_std': 0.0012,
         'seed': 1}
QUIET = {'depth_noise_std': 0.0, 'pitch_noise_std': 0.0, 'pitch_rate_noise_std': 0.0,
         'seed': 1}


@lru_cache(maxsize=None)
def t_star(profile: str, step: float) -> float:
    model = DivingPlaneModel.from_profile(load_profile(profile))
    return float(minimum_time_manoeuvre(model, model.actuator, step).T)


def one_run(case: tuple[str, float, str, bool, str, str]) -> dict:
    """One run: {case, settling, ratio, overshoot, peak pitch, solve times, fallbacks, the
    supervisor's recoveries}."""
    profile, step, observer, noisy, params_json, observer_json = case
    laws: list[MpcLaw] = []
    times: list[float] = []
    command = MpcLaw.command

    def timed(self: MpcLaw, x: np.ndarray, reference: object) -> float:
        if not laws or laws[-1] is not self:
            laws.append(self)
        start = time.process_time()
        value = command(self, x, reference)
        times.append(time.process_time() - start)
        return value

    MpcLaw.command = timed                       # type: ignore[method-assign]
    try:
        params = {'mpc.time_limit': 0.0,
                  **{f'mpc.{k}': v for k, v in json.loads(params_json).items()}}
        wall = time.perf_counter()
        run = run_core_loop(
            DURATION, sim={'actuator': 'profile', 'vehicle_profile': profile,
                           'initial_state': [0.0, 0.0, 0.0, 0.0],
                           **(NOISE if noisy else QUIET)},
            observer={'observer': observer, 'vehicle_profile': profile,
                      **json.loads(observer_json)},
            controller={'controller': 'mpc', 'actuator': 'profile', 'vehicle_profile': profile,
                        'reference.type': 'constant', 'reference.depth': step, **params})
        wall = time.perf_counter() - wall
    finally:
        MpcLaw.command = command                 # type: ignore[method-assign]
    stamps, truth = run.truth.arrays()
    t = (stamps - stamps[0]) * 1e-9
    settle = settling_time(t, truth[:, 0], truth[0, 0] + step)
    ms = np.array(times) * 1e3
    fallbacks = dict(laws[-1].fallbacks) if laws else {}
    return {'profile': profile, 'step': step, 'observer': observer, 'noisy': noisy,
            'settling': settle, 'ratio': settle / t_star(profile, step),
            'overshoot': overshoot_percent(truth[:, 0], truth[0, 0] + step),
            'peak_pitch': math.degrees(float(np.max(np.abs(truth[:, 1])))),
            'p50': float(np.percentile(ms, 50)), 'p99': float(np.percentile(ms, 99)),
            'max': float(ms.max()), 'fallbacks': sum(fallbacks.values()),
            'reasons': fallbacks, 'lost': run.vehicle_lost, 'wall': wall,
            'recoveries': run.diagnostics['auv_controller'][2].get('recoveries', 0)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--profiles', default='remus_thesis,remus_min_phase')
    parser.add_argument('--steps', default='1,5,10')
    parser.add_argument('--observers', default='none,luenberger,hgo_reduced,hgo_full,kalman')
    parser.add_argument('--noise', choices=('both', 'off', 'on'), default='both')
    parser.add_argument('--params', default='{}', help='mpc parameters (JSON) over defaults')
    parser.add_argument('--observer-params', default='{}',
                        help='observer parameters (JSON, full names) over defaults')
    parser.add_argument('--jobs', type=int, default=1)
    parser.add_argument('--markdown', action='store_true')
    args = parser.parse_args()
    cases = []
    for profile in args.profiles.split(','):
        for step in (float(s) for s in args.steps.split(',')):
            for observer in args.observers.split(','):
                for noisy in {'both': (False, True), 'off': (False,), 'on': (True,)}[args.noise]:
                    if noisy and observer == 'none':
                        continue          # state feedback reads the exact ground truth
                    cases.append((profile, step, observer, noisy, args.params,
                                  args.observer_params))
    print(f'mpc parameters over the defaults: {args.params}; observer parameters: '
          f'{args.observer_params}', flush=True)
    if args.markdown:
        print('| profile | step | observer | noise | settling | settling / T* | overshoot | '
              'peak pitch | solve p50 / p99 / max (CPU) | fallbacks | recoveries |')
        print('| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |')
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for r in pool.map(one_run, cases):
            noise = 'noisy' if r['noisy'] else 'off'
            if args.markdown:
                print(f"| {r['profile']} | {r['step']:g} m | {r['observer']} | {noise} | "
                      f"{r['settling']:.2f} s | {r['ratio']:.3f} | {r['overshoot']:.2f} % | "
                      f"{r['peak_pitch']:.1f} deg | {r['p50']:.2f} / {r['p99']:.2f} / "
                      f"{r['max']:.1f} ms | {r['fallbacks']} | {r['recoveries']} |", flush=True)
            else:
                print(f"{r['profile']:16s} {r['step']:4g} m {r['observer']:12s} {noise:5s} "
                      f"settle {r['settling']:6.2f} s ratio {r['ratio']:.3f} overshoot "
                      f"{r['overshoot']:5.2f} % pitch {r['peak_pitch']:4.1f} deg cpu p50 "
                      f"{r['p50']:.2f} p99 {r['p99']:.2f} max {r['max']:.1f} ms fallbacks "
                      f"{r['reasons'] or 0} recoveries {r['recoveries']} lost {r['lost']} "
                      f"wall {r['wall']:.0f} s",
                      flush=True)


if __name__ == '__main__':
    main()
