"""Generate docs/results.md: the thesis's comparisons re-run in lockstep through the real
nodes (in-process, auv_tools.inprocess), with the conditions, the measured metrics and the
thesis's claim beside each.

    .venv/bin/python -m auv_tools.results            # about 2 minutes on 2 cores
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv_model.metrics import overshoot_percent, peak_abs, rms, settling_time
from auv_tools.inprocess import run_full_loop
from auv_tools.launching import isolate_this_process

ROOT = Path(__file__).resolve().parent.parent
X0 = [1.0, 0.0, 0.0, 0.0]


@dataclass(frozen=True)
class Run:
    label: str
    controller: str
    observer: str = 'none'
    controller_params: dict = field(default_factory=dict)
    observer_params: dict = field(default_factory=dict)
    sim_params: dict = field(default_factory=dict)
    claim: str = ''


@dataclass(frozen=True)
class Comparison:
    figures: str
    title: str
    profile: str
    runs: tuple[Run, ...]
    duration: float = 30.0
    note: str = ''
    sine: tuple[float, float] | None = None      # (amplitude, period) of a tracked sine
    findings: str = ''                           # where the measurement and the thesis differ


SINE = (1.0, 20.0)
OFF_BY_HALF_METRE = {'initialize_from_measurement': False,
                     'initial_estimate': [0.5, 0.0, 0.0, 0.0]}
THESIS_4_15_GAINS = {'feedback_linearization.f1': 0.3, 'feedback_linearization.f2': 0.8}
COMPARISONS = (
    Comparison('3.10 / 3.11', 'Linear designs, state feedback and with the Luenberger observer',
               'remus_thesis', (
                   Run('pole placement', 'pole_placement',
                       claim='settles in 7 s (3.5.1, 3.9); effort 3.5'),
                   Run('LQR', 'lqr', claim='settles in 9-10 s, overshoot 17-18 % (3.7.1, '
                       '3.9); effort 0.5'),
                   Run('pole placement + Luenberger', 'pole_placement', 'luenberger',
                       claim='estimates "perfectly" (3.6.1)'),
                   Run('LQR + Luenberger', 'lqr', 'luenberger',
                       claim='"a little estimation error" (3.8)'),
                   Run('pole placement + Luenberger from x_hat = 0', 'pole_placement',
                       'luenberger', observer_params={'initialize_from_measurement': False}),
                   Run('LQR + Luenberger from x_hat = 0', 'lqr', 'luenberger',
                       observer_params={'initialize_from_measurement': False}),
               ),
               note='The observer starts from the first depth measurement (the node default), '
                    'or at x_hat = 0 (a 1 m depth error) where stated; the thesis gives no '
                    'initial estimate.',
               findings='Pole placement settles faster than the thesis says and LQR overshoots '
                        'far less than its 17-18 %; the thesis\'s initial state and sample rate '
                        'are unknown. The ranking of effort holds (LQR uses about 1/25 of pole '
                        'placement\'s integral effort). Started from the measurement the '
                        'observer changes nothing visible; started 1 m off, the nonlinear '
                        'transient is violent (pitch near 90 deg): the linear observer is only '
                        'accurate near the origin.'),
    Comparison('4.3 / 4.4', 'Normal-form laws, state feedback', 'remus_min_phase', (
        Run('feedback linearization', 'feedback_linearization',
            claim='40 s, overshoot about 1 % (4.4; 4.3.1 says 35 s, 0.63 %)'),
        Run('SMC', 'smc', claim='overshoot 2.8 % at 1.25 s, within 15 s; effort 0.3'),
        Run('feedback linearization + SMC', 'feedback_linearization_smc',
            claim='overshoot 1.9 %, within 15 s'),
        Run('optimal', 'optimal', claim='40 s, about 1 %; least effort'),
        Run('optimal + SMC', 'optimal_smc', claim='overshoot 2.1 %, within 15 s; "the best"'),
    ), findings='The normal-form laws settle much faster than the thesis\'s 35-40 s (f1 = 8, '
                'f2 = 6 place the xi poles at -2 and -4: 2.3 s), with no overshoot, at the '
                'price of tens of radians of stern plane (no fin limit). SMC alone does not '
                'overshoot either. The printed 4.24-4.51 put v outside 1/(C15 cos eta1), '
                'which would diverge (docs/control_laws.md); these runs use the corrected law.'),
    Comparison('4.5 - 4.7', 'Lyapunov redesign, without and with input uncertainty',
               'remus_min_phase', (
                   Run('Lyapunov redesign', 'lyapunov_redesign',
                       claim='9 s, overshoot 1.2 %, effort 0.7'),
                   Run('Lyapunov redesign, input uncertainty 0.1', 'lyapunov_redesign',
                       sim_params={'input_uncertainty': 0.1, 'seed': 1},
                       claim='effect suppressed within 4 %'),
                   Run('Lyapunov redesign, input 0.1 and +-20 % coefficients',
                       'lyapunov_redesign',
                       sim_params={'input_uncertainty': 0.1,
                                   'parameter_uncertainty_percent': 20.0, 'seed': 1},
                       claim='(not in the thesis)'),
               ), findings='Faster (6.6 s) and without overshoot; the input uncertainty of 0.1 '
                           'rad leaves a residual of about 0.1 mm, far inside the 4 % claimed. '
                           'Its effort is the largest of all laws here (no fin limit).'),
    Comparison('4.8 / 4.9', 'Inverse optimal vs Lyapunov redesign', 'remus_min_phase', (
        Run('inverse optimal', 'inverse_optimal', claim='8 s, overshoot < 0.6 %, low effort'),
        Run('Lyapunov redesign', 'lyapunov_redesign', claim='8 s, overshoot 1.2 %'),
    ), findings='Inverse optimal with the thesis\'s q is v = -xi1 - xi2, whose closed loop '
                's^2 + s + 1 must overshoot 16.3 %: the claimed < 0.6 % is impossible. It does '
                'use far less effort than the Lyapunov redesign, as claimed.'),
    Comparison('4.10', 'Tracking a sine with the robust optimal law (4.91)', 'remus_min_phase', (
        Run('robust optimal tracking', 'robust_optimal_tracking',
            controller_params={'reference.type': 'sine', 'reference.amplitude': SINE[0],
                               'reference.period': SINE[1]},
            sim_params={'initial_state': [0.0, 0.0, 0.0, 0.0]},
            claim='error within +-1 % of the amplitude'),
        Run('LQR (no feed-forward)', 'lqr',
            controller_params={'reference.type': 'sine', 'reference.amplitude': SINE[0],
                               'reference.period': SINE[1]},
            sim_params={'initial_state': [0.0, 0.0, 0.0, 0.0]},
            claim='(not in the thesis)'),
    ), duration=40.0, sine=SINE,
        note='Reference r = 1 m sin(2 pi t / 20 s) from the controller\'s generator; the '
             'tracking error is measured after 15 s.',
        findings='The claim holds with a wide margin once the law uses the tracking error and '
                 'r\'\' (4.91 as printed uses xi2 and no r\'\', and lags by 55 % of the '
                 'amplitude). LQR, a regulator, follows with a large phase lag.'),
    Comparison('4.11 - 4.13', 'Reduced-order HGO (4.94) with depth, pitch and pitch rate',
               'remus_min_phase', tuple(
                   run for law, best, claim in (
                       ('inverse_optimal', 0.005, 'most accurate at eps = 0.005 (4.12)'),
                       ('smc', 0.001, 'most accurate at eps = 0.001 (4.13)'),
                       ('robust_optimal_tracking', 0.05, 'most accurate at eps = 0.05 (4.14)'))
                   for run in (Run(f'{law}, true state', law), *(
                       Run(f'{law} + hgo_reduced eps {eps}', law, 'hgo_reduced',
                           observer_params={'hgo_reduced.eps': eps, **OFF_BY_HALF_METRE},
                           claim=claim if eps == best else '')
                       for eps in (0.05, 0.005, 0.001)))),
               note='The observers start 0.5 m off in depth (x_hat(0) = [0.5, 0, 0, 0]); '
                    'started from the measurement they are exact at once in this noise-free '
                    'setting, which makes the comparison empty.',
               findings='With pitch and pitch rate measured, the reduced HGO recovers the state '
                        'feedback response for every eps tried; smaller eps gives a smaller '
                        'estimation error (no noise here), so the thesis\'s preference for '
                        'eps = 0.05 with the robust law (4.14) is not reproduced. The peaking '
                        'shows in the peak stern plane of the SMC runs.'),
    Comparison('4.14 / 4.15', 'Full-order HGO (4.97) from depth alone', 'remus_min_phase', (
        Run('v = -0.3 xi1 - 0.8 xi2, true state', 'feedback_linearization',
            controller_params=THESIS_4_15_GAINS),
        Run('v = -0.3 xi1 - 0.8 xi2 + hgo_full', 'feedback_linearization', 'hgo_full',
            controller_params=THESIS_4_15_GAINS, observer_params=OFF_BY_HALF_METRE,
            claim='stabilises in 15 s'),
        Run('SMC + inverse optimal + hgo_full', 'robust_optimal_tracking', 'hgo_full',
            observer_params=OFF_BY_HALF_METRE, claim='stabilises in 10 s'),
        Run('SMC + inverse optimal + hgo_full, 1 m off', 'robust_optimal_tracking', 'hgo_full',
            observer_params={'initialize_from_measurement': False,
                             'initial_estimate': [0.0, 0.0, 0.0, 0.0]}),
    ), note='The thesis\'s coefficients a = 1, 2, 3, 4 are not Hurwitz and are refused; the '
            'runs use the default coefficients (s + 1)^4 with eps = 0.05 (docs/observers.md). '
            'The observer starts 0.5 m off in depth, and in the last run 1 m off.',
        findings='hgo_full is only locally convergent in closed loop: from a 0.5 m depth error '
                 'the slow law of 4.15 loses the vehicle during the peaking transient, and from '
                 '1 m the robust law does too (docs/observers.md has the analysis). Started '
                 'from the measurement, every law converges with it '
                 '(tests/test_law_observer_matrix.py).'),
)


def measure(comparison: Comparison, run: Run) -> dict:
    profile = {'vehicle_profile': comparison.profile}
    start = time.monotonic()
    try:
        monitor = run_full_loop(
            comparison.duration,
            sim={'initial_state': X0, **profile, **run.sim_params},
            observer={'observer': run.observer, **profile, **run.observer_params},
            controller={'controller': run.controller, **profile, **run.controller_params})
    except Exception as exc:                      # reported in the table, never dropped
        return {'failed': f'{type(exc).__name__}: {exc}'}
    stamps, truth = monitor.truth.arrays()
    _, fin = monitor.fin.arrays()
    t = stamps * 1e-9
    depth, d = truth[:, 0], fin[:, 0]
    row = {'wall': time.monotonic() - start, 'misses': monitor.sim_misses,
           'max_pitch_deg': float(np.degrees(np.abs(truth[:, 1]).max())),
           'peak': peak_abs(d), 'effort': float(np.sum(d ** 2) * (t[1] - t[0])),
           'final': float(abs(depth[-1]))}
    row['diverged'] = bool(not np.all(np.isfinite(truth)) or np.abs(depth).max() > 10.0)
    if comparison.sine is None:
        row['settling'] = settling_time(t, depth, 0.0)
        row['overshoot'] = overshoot_percent(depth, 0.0)
    else:
        amplitude, period = comparison.sine
        late = t >= 15.0
        error = depth[late] - amplitude * np.sin(2 * math.pi * t[late] / period)
        row['tracking_percent'] = float(np.abs(error).max() / amplitude * 100.0)
    if run.observer != 'none':
        _, error = monitor.estimate_error()
        row['estimate_rms'] = [rms(error[:, i]) for i in range(4)]
    return row


def _fmt(value, digits=2, unit=''):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'not settled'
    return f'{value:.{digits}f}{unit}'


def table(comparison: Comparison, rows: list[dict]) -> list[str]:
    tracking = comparison.sine is not None
    head = ['run', 'tracking error (max, % of A)' if tracking else '2 % settling',
            '' if tracking else 'overshoot', 'peak \\|d\\|', 'effort int d^2 dt',
            'max \\|pitch\\|', 'estimate RMS (z, theta, w, q)', 'thesis claim']
    head = [h for h in head if h]
    lines = ['| ' + ' | '.join(head) + ' |', '|' + ' --- |' * len(head)]
    for run, row in zip(comparison.runs, rows):
        if 'failed' in row:
            cells = [run.label, f'FAILED: {row["failed"]}'] + [''] * (len(head) - 3) + [
                run.claim]
        else:
            estimate = ', '.join(f'{v:.2g}' for v in row['estimate_rms']) \
                if 'estimate_rms' in row else 'true state'
            first = [_fmt(row['tracking_percent'], 3, ' %')] if tracking else [
                _fmt(row['settling'], 2, ' s'), _fmt(row['overshoot'], 1, ' %')]
            if row['diverged']:
                first[0] = f'DIVERGED (final depth {row["final"]:.3g} m)'
            elif row['max_pitch_deg'] > 60.0:
                first[0] += ' (\\|pitch\\| > 60 deg at some point)'

            cells = [run.label, *first, _fmt(row['peak'], 2, ' rad'),
                     _fmt(row['effort'], 2, ' rad^2 s'), _fmt(row['max_pitch_deg'], 1, ' deg'),
                     estimate, run.claim]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--output', default=str(ROOT / 'docs' / 'results.md'))
    parser.add_argument('--only', help='run only the comparison whose figures contain this')
    args = parser.parse_args(argv)
    isolate_this_process()
    out = ['# Results: the thesis\'s comparisons, re-run', '',
           'Generated by `.venv/bin/python -m auv_tools.results` (do not edit by hand). Every '
           'run goes through the three real nodes in lockstep (in-process, one ROS domain), '
           'from x0 = [1 m, 0, 0, 0] unless stated, at 100 Hz with a 1 ms RK4 step, no noise '
           'and no fin limit (as in the thesis, which gives none of these conditions). '
           'Settling is the 2 % band of the initial 1 m error; overshoot is in % of it; '
           'effort is the integral of the squared applied stern plane over the run; '
           'estimate RMS is over the whole run. The thesis\'s claims are quoted beside; it '
           'gives no conditions, so differences are expected and explained in the notes.', '']
    for comparison in COMPARISONS:
        if args.only and args.only not in comparison.figures:
            continue
        rows = []
        for run in comparison.runs:
            print(f'{comparison.figures}: {run.label} ...', file=sys.stderr, flush=True)
            rows.append(measure(comparison, run))
        out += [f'## Figures {comparison.figures}: {comparison.title}', '',
                f'Vehicle `{comparison.profile}`, {comparison.duration:g} s of vehicle time.'
                + (f' {comparison.note}' if comparison.note else ''), '',
                *table(comparison, rows), '',
                *([comparison.findings, ''] if comparison.findings else [])]
    Path(args.output).write_text('\n'.join(out) + '\n')
    print(f'wrote {args.output}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
