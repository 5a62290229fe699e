"""The campaign report (auv_bag campaign): a Markdown section per group with every run's
measured figures beside the thesis's claim, the group's overlay figures and its findings."""

from __future__ import annotations

import datetime
import math
import os
import platform
import subprocess
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from auv_bag.analyze import format_number, format_settling, markdown_row

if TYPE_CHECKING:
    from auv_bag.campaign_spec import RunResult, RunSpec

REPOSITORY = Path(__file__).resolve().parent.parent


def claim_for(group: dict, spec: RunSpec) -> str:
    """The group's claim text whose controller/observer/scenario (each optional) match."""
    for claim in group.get('claims') or []:
        if all(claim.get(key) in (None, value) for key, value in (
                ('controller', spec.controller_label), ('observer', spec.observer_label),
                ('scenario', spec.scenario))):
            return str(claim.get('text', ''))
    return ''


def tracking_error_percent(analysis, after: float) -> float:
    """max |depth - reference| for t >= after, in % of the reference's largest |value|."""
    data = analysis.data
    if not len(data.setpoint) or len(data.truth) < 2:
        return math.nan
    t, depth = data.truth.t, data.truth.values[:, 0]
    reference = np.interp(t, data.setpoint.t, data.setpoint.values[:, 0])
    late = t >= after
    amplitude = float(np.abs(reference).max())
    if not late.any() or amplitude == 0.0:
        return math.nan
    return float(np.abs(depth[late] - reference[late]).max() / amplitude * 100.0)


def _slug(text: str) -> str:
    slug = ''.join(c.lower() if c.isalnum() else '_' for c in text)
    return '_'.join(part for part in slug.split('_') if part)[:60]


# Notes analyze adds that say nothing about the run itself (parameter declarations are
# published before the recorder can match /parameter_events; /diagnostics then name the laws).
_ROUTINE = ('from /diagnostics (no parameter event recorded)',)


def _group_table(group: dict, members: list[RunResult]) -> tuple[list[str], list[str]]:
    """The group's Markdown table and the notes below it."""
    scenarios = len({m.spec.scenario for m in members}) > 1
    limited = any(m.analysis is not None and m.analysis.stern_plane_limit > 0 for m in members)
    after = group.get('tracking_after')
    # Settling and overshoot are step measures: a tracking group shows its tracking error.
    step = ['settling 2 % (s)', 'overshoot (%)'] if after is None else [
        f'max |e| after {after:g} s (% of amplitude)']
    head = ['run', *(['scenario'] if scenarios else []), 'status', *step, 'ss error (m)',
            'IAE (m s)', 'effort (rad^2 s)', 'peak |d| (rad)', 'max |pitch| (deg)',
            *(['at limit (s)'] if limited else []), 'J (3.28)', 'est RMS z/theta/w/q',
            'thesis claim']
    lines = [markdown_row(head), '|' + ' --- |' * len(head)]
    for result in members:
        analysis, spec = result.analysis, result.spec
        cells = [spec.label, *([spec.scenario] if scenarios else [])]
        if result.failed or analysis is None:
            state = f'FAILED: {result.failed or "no analysis"}'
            metrics = [''] * (len(head) - len(cells) - 2)
        else:
            state = 'ok'
            if analysis.diverged:
                state = f'DIVERGED (final depth {analysis.data.truth.values[-1, 0]:.3g} m)'
            n = format_number
            measured = [n(tracking_error_percent(analysis, float(after)), 2)] \
                if after is not None else [format_settling(analysis.settling_time),
                                           n(analysis.overshoot_percent)]
            metrics = [*measured, n(analysis.steady_state_error), n(analysis.iae),
                       n(analysis.effort), n(analysis.peak_stern_plane), n(analysis.max_pitch_deg),
                       *([n(analysis.time_at_limit) if analysis.stern_plane_limit > 0
                          else 'no limit'] if limited else []),
                       n(analysis.cost_j),
                       'no observer' if spec.observer == 'none'
                       else '/'.join(n(v, 2) for v in analysis.estimate_rms)]
        cells += [state, *metrics, claim_for(group, spec)]
        lines.append(markdown_row(cells))
    return lines, run_notes(members)


def run_notes(members: list[RunResult]) -> list[str]:
    """The lines under a group's table: the lockstep health of its runs, then each run's
    switches, notes and retries (failed runs have theirs in the table)."""
    notes, health = [], []
    for result in members:
        analysis, spec = result.analysis, result.spec
        if result.failed or analysis is None:
            continue
        notes += [f'- {spec.label} ({spec.scenario}): {item}'
                  for item in analysis.switches + analysis.notes
                  + ([f'recorded twice: the first bag was incomplete ({result.retried})']
                     if result.retried else [])
                  if not item.endswith(_ROUTINE)]
        if analysis.lockstep_misses not in ('0', 'n/a') or analysis.rejected not in (
                '0', 'n/a'):
            health.append(f'{spec.label} ({spec.scenario}): lockstep misses '
                          f'{analysis.lockstep_misses}, rejected {analysis.rejected}')
    head_note = ('Every run: 0 lockstep misses, 0 rejected inputs.' if not health else
                 'Lockstep misses or rejected inputs: ' + '; '.join(health) + '.')
    return [head_note, *([''] + notes if notes else []), '']


def _figures(group: dict, members: list[RunResult], index: int, directory: Path,
             report_dir: Path) -> list[str]:
    """Overlay PNGs of the group's runs; the Markdown that shows them."""
    from auv_bag.plots import write_plots

    analysed = [m.analysis for m in members if m.analysis is not None and not m.failed]
    if not analysed:
        return []
    plots = ['depth', 'stern_plane']
    if any(m.spec.observer != 'none' for m in members):
        plots.append('states')
    prefix = f'{index:02d}_{_slug(str(group.get("name", "group")))}'
    paths = write_plots(analysed, directory, overlay=True, prefix=prefix, plots=tuple(plots))
    return [' '.join(f'![{path.stem}]({os.path.relpath(path, report_dir)})'
                     for path in paths), '']


# How the runs of a report were made, by campaign.json's `engine`.
ENGINES = {
    'nodes': 'Every run goes through the three nodes started from their entry points in '
             'lockstep, on a ROS domain of its own, recorded by `auv_bag record --use-sim-time` '
             'and measured by `auv_bag analyze` (docs/bags.md).',
    'core': 'Every run goes through the nodes\' own ROS-free cores in one process (`--engine '
            'core`: auv_tools.core_loop, bit for bit the lockstep nodes, '
            'tests/test_core_loop_equivalence.py), its arrays measured by `auv_bag analyze` as a '
            'recorded bag is (docs/bags.md).',
}


def report(config: dict, source: str, results: list[RunResult], figures: Path | None = None,
           report_dir: Path | None = None, wall: float | None = None, jobs: int = 1,
           command: str = '', when: str = '', commit: str = '', engine: str = 'nodes') -> str:
    """The Markdown report: one section per group (its note, a table of every run with the
    thesis's claim beside, the overlay figures, the findings); `engine` says how the runs
    were made (campaign.json's: nodes or core)."""
    groups: dict[str, list[RunResult]] = {}
    for result in results:
        groups.setdefault(result.spec.group, []).append(result)
    configs = {str(g.get('name')): g for g in config.get('groups', [])}
    timing = (f' {len(results)} runs, {jobs} at a time, took {wall:.0f} s of wall time on '
              f'{_machine()}.' if wall is not None else '')
    lines = [f'# {config.get("title", "Campaign " + str(config.get("name", Path(source).stem)))}',
             '', f'Generated by `{command or "auv_bag campaign " + source}`, run on '
             f'{when or datetime.datetime.now().isoformat(timespec="seconds")} at commit '
             f'{commit or commit_id()}; do not edit by hand.{timing} {ENGINES[engine]} '
             'Settling (2 % band) and overshoot are relative to the initial '
             'error; effort is the integral of the squared applied stern plane; J is the '
             'thesis\'s cost 3.28 with Q = I, R = 1; estimate RMS is over the whole run.', '']
    if config.get('intro'):
        lines += [str(config['intro']).strip(), '']
    # The vehicle columns (SciPy, CasADi) load only for a campaign that asks for them: every
    # `auv_bag` command, `record` included, builds the campaign parser at start.
    from auv_bag.vehicle_report import (VEHICLE, annotate, min_time_figures, step_note,
                                        vehicle_table)

    annotate(config, results)
    for index, (name, members) in enumerate(groups.items()):
        group = configs.get(name, {})
        spec = members[0].spec
        vehicle = group.get('columns') == VEHICLE
        table, notes = vehicle_table(group, members, run_notes) if vehicle else \
            _group_table(group, members)
        note = str(group.get('note', '')).strip()
        if vehicle:
            note = f'{note} {step_note(members)}'.strip()
        lines += [f'## {name}', '', f'Vehicle `{spec.profile}`, {spec.duration:g} s of vehicle '
                  f'time. {note}'.rstrip(), '', *table, '', *notes]
        if figures is not None:
            if vehicle:
                prefix = f'{index:02d}_{_slug(str(group.get("name", "group")))}'
                lines += min_time_figures(group, members, prefix, figures,
                                          report_dir or figures.parent)
            else:
                lines += _figures(group, members, index, figures, report_dir or figures.parent)
        if group.get('findings'):
            lines += [str(group['findings']).strip(), '']
    return '\n'.join(lines).rstrip() + '\n'


def commit_id() -> str:
    try:
        done = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                              text=True, cwd=REPOSITORY, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    commit = done.stdout.strip() or 'unknown'
    try:
        status = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                                capture_output=True, text=True, cwd=REPOSITORY, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return commit
    return commit + (' (with uncommitted changes)' if status.stdout.strip() else '')


def _machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return f'{os.cpu_count()} cores ({model}), Python {platform.python_version()}'
