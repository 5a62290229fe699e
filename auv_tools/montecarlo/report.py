"""The tables and figures of a Monte Carlo campaign, from its rows (engine.run_campaign or
runs.parquet): one row per law x observer x condition with the success probability and its
Wilson 95 % interval, settling-time quantiles (of the successful runs) in s and as a ratio to
the minimum time T* of the step (auv_model/min_time.py), peak pitch and fin, and the three worst
runs with their index and seeds; a paired comparison of two laws on the same draws; figures
(matplotlib): settling distributions per law, success against the uncertainty level. ROS-free."""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from auv_tools.montecarlo.spec import MonteCarloSpec

CONFIDENCE = 0.95
WORST = 3


def z_value(confidence: float = CONFIDENCE) -> float:
    """The two-sided standard normal quantile of `confidence`."""
    from statistics import NormalDist

    return NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE
                    ) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson 1927); (nan, nan) for n = 0."""
    if n <= 0:
        return (math.nan, math.nan)
    z = z_value(confidence)
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return (low, high)


@functools.lru_cache(maxsize=None)
def t_star(profile: str, step: float) -> float:
    """T* (s) of a step from rest with the profile's fin and a 30 deg pitch limit, on the
    finest grid of auv_model.min_time.step_minimum_time (as the campaign reports); NaN when
    not defined or not solved."""
    from auv_model.min_time import step_minimum_time
    from auv_model.model import DivingPlaneModel
    from auv_model.profiles import load_profile

    nominal = load_profile(profile)
    actuator = nominal.actuator
    model = dataclasses.replace(DivingPlaneModel.from_profile(nominal), actuator=actuator)
    result = step_minimum_time(model, actuator, step)
    return float(result.T) if result is not None and result.success else math.nan


def add_t_star(spec: MonteCarloSpec, rows: Sequence[dict[str, Any]],
               cache: dict[float, float] | None = None) -> list[dict[str, Any]]:
    """Rows with `t_star` and `settling_ratio` (NaN without spec.min_time, or without the
    profile's fin: `actuator: ideal` on the sim); `cache` {step: T*} is used and filled."""
    cache = {} if cache is None else cache
    ideal = spec.sim.get('actuator', 'profile') != 'profile'
    out = []
    for row in rows:
        step = float(row['step'])
        if not spec.min_time or ideal:
            value = math.nan
        else:
            key = round(step, 9)
            if key not in cache:
                cache[key] = t_star(spec.profile, step)
            value = cache[key]
        ratio = row['settling_time'] / value if math.isfinite(value) and value > 0 else math.nan
        out.append({**row, 't_star': value, 'settling_ratio': ratio})
    return out


def _quantile(values: Sequence[float], q: float) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.quantile(finite, q)) if finite else math.nan


def _max(values: Sequence[float]) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(max(finite)) if finite else math.nan


def outcome(row: dict[str, Any]) -> str:
    """What became of a run, in words."""
    if row.get('error'):
        return f'error: {row["error"]}'
    if row['lost']:
        return f'lost at {row["lost_time"]:.2f} s ({row["lost_reason"]})'
    if row['diverged']:
        return f'diverged (final error {row["final_error"]:.3g} m)'
    if not row['success']:
        return f'not settled (final error {row["final_error"]:.3g} m)'
    return f'settled in {row["settling_time"]:.2f} s'


def _badness(row: dict[str, Any]) -> tuple:
    """Sort key, worst first: errors, lost (earliest first), diverged, not settled (largest
    final error), then the slowest to settle."""
    if row.get('error'):
        return (0, 0.0)
    if row['lost']:
        return (1, row['lost_time'])
    if row['diverged']:
        return (2, -abs(row['final_error']))
    if not row['success']:
        return (3, -abs(row['final_error']))
    ratio = row.get('settling_ratio', math.nan)
    key = ratio if ratio is not None and math.isfinite(ratio) else row['settling_time']
    return (4, -key)


def cells(rows: Sequence[dict[str, Any]]) -> dict[tuple[str, str, str], list[dict]]:
    """{(condition, law, observer): rows}, in the order of first appearance (index order)."""
    grouped: dict[tuple[str, str, str], list[dict]] = {}
    for row in sorted(rows, key=lambda r: r['index']):
        grouped.setdefault((row['condition'], row['law'], row['observer']), []).append(row)
    return grouped


def summary(group: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The table's figures of one cell."""
    n = len(group)
    good = [r for r in group if r['success']]
    low, high = wilson_interval(len(good), n)
    worst = sorted(group, key=_badness)[:WORST]
    return {
        'n': n, 'successes': len(good), 'p': len(good) / n if n else math.nan,
        'low': low, 'high': high, 'lost': sum(1 for r in group if r['lost']),
        'diverged': sum(1 for r in group if r['diverged'] and not r['lost']),
        'errors': sum(1 for r in group if r.get('error')),
        'settle_p50': _quantile([r['settling_time'] for r in good], 0.5),
        'settle_p90': _quantile([r['settling_time'] for r in good], 0.9),
        'ratio_p50': _quantile([r.get('settling_ratio', math.nan) for r in good], 0.5),
        'ratio_p90': _quantile([r.get('settling_ratio', math.nan) for r in good], 0.9),
        'pitch_p50': _quantile([r['peak_pitch_deg'] for r in group], 0.5),
        'pitch_max': _max([r['peak_pitch_deg'] for r in group]),
        'fin_p50': _quantile([r['peak_fin'] for r in group], 0.5),
        'fin_max': _max([r['peak_fin'] for r in group]),
        'worst': [(r['index'], r['draw'], r['noise_seed'], outcome(r)) for r in worst]}


def _f(value: float, digits: int = 2) -> str:
    return 'n/a' if value is None or not math.isfinite(value) else f'{value:.{digits}f}'


def table(rows: Sequence[dict[str, Any]]) -> str:
    """The Markdown table, one line per law x observer x condition."""
    head = ('| condition | law | observer | N | success | 95 % CI | lost | settling p50 / p90 '
            '(s) | / T* p50 / p90 | peak pitch p50 / max (deg) | peak fin p50 / max (rad) | '
            'worst runs (index: outcome) |')
    lines = [head, '|' + ' --- |' * (head.count('|') - 1)]
    for (condition, law, observer), group in cells(rows).items():
        s = summary(group)
        worst = '; '.join(f'#{index} (draw {draw}, seed {seed}): {text}'
                          for index, draw, seed, text in s['worst'])
        lines.append(
            f'| {condition} | {law} | {observer} | {s["n"]} | {_f(s["p"])} | '
            f'[{_f(s["low"])}, {_f(s["high"])}] | {s["lost"]} | '
            f'{_f(s["settle_p50"])} / {_f(s["settle_p90"])} | {_f(s["ratio_p50"])} / '
            f'{_f(s["ratio_p90"])} | {_f(s["pitch_p50"], 1)} / {_f(s["pitch_max"], 1)} | '
            f'{_f(s["fin_p50"], 4)} / {_f(s["fin_max"], 4)} | {worst} |')
    return '\n'.join(lines) + '\n'


def paired(rows: Sequence[dict[str, Any]], first: str, second: str) -> str:
    """`first` against `second` on the same draws (common random numbers), per condition and
    observer: both succeed / only one / neither, and where both settle, how often `first` is
    faster and the median of its settling time minus the other's."""
    by_key = {(r['condition'], r['observer'], r['law'], r['draw']): r for r in rows}
    head = (f'| condition | observer | draws | both succeed | only {first} | only {second} | '
            f'neither | {first} faster (both) | median settling {first} - {second} (s) |')
    lines = [head, '|' + ' --- |' * (head.count('|') - 1)]
    pairs: dict[tuple[str, str], list[tuple[dict, dict]]] = {}
    for (condition, observer, law, draw), row in by_key.items():
        other = by_key.get((condition, observer, second, draw))
        if law == first and other is not None:
            pairs.setdefault((condition, observer), []).append((row, other))
    for (condition, observer), matched in pairs.items():
        both = [(a, b) for a, b in matched if a['success'] and b['success']]
        only_a = sum(1 for a, b in matched if a['success'] and not b['success'])
        only_b = sum(1 for a, b in matched if b['success'] and not a['success'])
        neither = len(matched) - len(both) - only_a - only_b
        faster = sum(1 for a, b in both if a['settling_time'] < b['settling_time'])
        delta = _quantile([a['settling_time'] - b['settling_time'] for a, b in both], 0.5)
        lines.append(f'| {condition} | {observer} | {len(matched)} | {len(both)} | {only_a} | '
                     f'{only_b} | {neither} | {faster} of {len(both)} | {_f(delta)} |')
    return '\n'.join(lines) + '\n'


def figures(rows: Sequence[dict[str, Any]], directory: Path, stem: str) -> list[Path]:
    """settling distributions per law (one panel per condition) and success against the
    uncertainty level (one line per law x observer, Wilson 95 % bars); the files written."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    grouped = cells(rows)
    conditions = list(dict.fromkeys(c for c, _, _ in grouped))
    written = []
    fig, axes = plt.subplots(1, len(conditions), figsize=(5.5 * len(conditions), 4.5),
                             squeeze=False, sharey=True)
    for ax, condition in zip(axes[0], conditions):
        labels, data = [], []
        for (c, law, observer), group in grouped.items():
            if c != condition:
                continue
            ratio = [r.get('settling_ratio', math.nan) for r in group if r['success']]
            use_ratio = any(math.isfinite(v) for v in ratio)
            values = [v for v in (ratio if use_ratio else [
                r['settling_time'] for r in group if r['success']]) if math.isfinite(v)]
            labels.append(f'{law}\n{observer}')
            data.append(values or [math.nan])
        ax.boxplot(data)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=60, fontsize=7)
        ax.set_title(condition)
        ax.set_ylabel('settling / T* (successful runs)')
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    path = directory / f'{stem}_settling.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    series: dict[tuple[str, str], list[tuple[float, float, float, float]]] = {}
    levels = {r['condition']: r['level'] for r in rows}
    for (condition, law, observer), group in grouped.items():
        s = summary(group)
        series.setdefault((law, observer), []).append(
            (levels[condition], s['p'], s['low'], s['high']))
    for (law, observer), points in series.items():
        points.sort()
        x, p, low, high = (np.array(v) for v in zip(*points))
        ax.errorbar(x, p, yerr=[np.maximum(p - low, 0.0), np.maximum(high - p, 0.0)],
                    marker='o', capsize=3, label=f'{law} + {observer}')
    ax.set_xlabel('coefficient uncertainty (+- %)')
    ax.set_ylabel('success probability (Wilson 95 %)')
    ax.set_ylim(-0.05, 1.05)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = directory / f'{stem}_success.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written


def report(spec: MonteCarloSpec, rows: Sequence[dict[str, Any]], command: str = '',
           figure_paths: Sequence[Path] = (), relative_to: Path | None = None,
           extra: str = '') -> str:
    """The Markdown report: the conditions, the table, the paired comparisons, figures."""
    lines = [f'# {spec.title or spec.name}', '']
    if command:
        lines += [f'Generated by `{command}`: {len(rows)} runs (seed {spec.seed}, '
                  f'{spec.runs} draws per law x observer x condition, {spec.duration:g} s '
                  f'each, profile {spec.profile}).', '']
    lines += ['Success: not lost, not diverged, and inside the 2 % band of the step at least '
              f'{spec.success_hold:g} s before the end and there to the end. Settling '
              'quantiles are of the successful runs; / T* divides by the minimum time of the '
              'same step. The interval is Wilson\'s 95 % score interval.', '', table(rows)]
    laws = {r['law'] for r in rows}
    for first, second in (('full_state_smc', 'lqr'), ('mpc', 'lqr'), ('cascade', 'lqr')):
        if first in laws and second in laws:
            lines += [f'Paired on the same draws: {first} against {second}.', '',
                      paired(rows, first, second)]
    for path in figure_paths:
        shown = path.relative_to(relative_to) if relative_to else path
        lines += [f'![{path.stem}]({shown})', '']
    if extra:
        lines += [extra, '']
    return '\n'.join(lines)
