"""`auv_bag campaign --engine core` analyses each run from its arrays (core_engine.run_data)
instead of from its bag: the Analysis is the one `analyze` gives on the run's bag, every
metric and every decoded array bit for bit, for the real fin with sensor noise and a Kalman
filter, lqr + luenberger on the ideal fin, a diverging run and a refused one; and `--bags
none`, `failed` and `all` give the same report rows and campaign.json failures. No DDS:
the bags are written and read without rclpy.init."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from auv_bag.analyze import Analysis, BagData, analyze
from auv_bag.campaign_spec import load_campaign
from auv_bag.cli import main
from auv_bag.core_engine import execute_core

# Four groups of one 5 s run each, every fin and noise parameter given explicitly (the
# defaults are not relied on): the REMUS 100 fin with sensor noise under a Kalman filter; lqr
# + luenberger on the ideal fin without noise (the thesis's conditions); feedback
# linearization on remus_thesis with the minimum-phase guard off (its unstable zero dynamics:
# the run diverges); the same law with the guard on (refused at start-up).
NOISE = '{depth_noise_std: 0.02, pitch_noise_std: 0.0035, pitch_rate_noise_std: 0.0012, seed: 7}'
QUIET = '{depth_noise_std: 0.0, pitch_noise_std: 0.0, pitch_rate_noise_std: 0.0}'
CAMPAIGN = f"""
name: arrays
title: arrays
duration: 5.0
profile: remus_thesis
groups:
  - name: real fin, noise, kalman
    sim: {{actuator: profile}}
    controller: {{actuator: profile}}
    controllers: [lqr]
    observers: [kalman]
    scenarios: [{{name: 1 m noisy, step: 1.0, sim: {NOISE}}}]
  - name: ideal fin, luenberger
    sim: {{actuator: ideal}}
    controller: {{actuator: ideal}}
    controllers: [lqr]
    observers: [luenberger]
    scenarios: [{{name: 1 m, step: 1.0, sim: {QUIET}}}]
  - name: diverging
    sim: {{actuator: ideal}}
    controller: {{actuator: ideal, allow_unstable_zero_dynamics: true}}
    controllers: [feedback_linearization]
    observers: [none]
    scenarios: [{{name: 1 m, step: 1.0, sim: {QUIET}}}]
  - name: refused
    sim: {{actuator: ideal}}
    controller: {{actuator: ideal}}
    controllers: [feedback_linearization]
    observers: [none]
    scenarios: [{{name: 1 m, step: 1.0, sim: {QUIET}}}]
"""


def same(a: object, b: object) -> bool:
    """Equal bit for bit: arrays of the same shape and values (NaN equal to NaN), NaN equal
    to NaN in floats and tuples, dataclasses field by field."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and np.array_equal(a, b, equal_nan=True))
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(
            same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, (tuple, list)):
        return (type(a) is type(b) and len(a) == len(b)
                and all(same(x, y) for x, y in zip(a, b)))
    if isinstance(a, dict):
        return (isinstance(b, dict) and list(a) == list(b)
                and all(same(a[k], b[k]) for k in a))
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return type(a) is type(b) and a == b


def differences(a: Analysis, b: Analysis) -> list[str]:
    """The fields of two Analyses (and of their BagData) that are not bit-identical."""
    out = [f.name for f in dataclasses.fields(Analysis)
           if f.name != 'data' and not same(getattr(a, f.name), getattr(b, f.name))]
    return out + [f'data.{f.name}' for f in dataclasses.fields(BagData)
                  if not same(getattr(a.data, f.name), getattr(b.data, f.name))]


@pytest.fixture(scope='module')
def runs(tmp_path_factory) -> dict[str, tuple]:
    """{group: (result from the arrays, Analysis of its bag)}, every bag written."""
    root = tmp_path_factory.mktemp('arrays')
    config = root / 'arrays.yaml'
    config.write_text(CAMPAIGN)
    _, specs = load_campaign(config)
    out = {}
    for spec in specs:
        result = execute_core(spec, root / 'out', 'all')
        out[spec.group] = (result, analyze(result.bag))
    return out


@pytest.mark.parametrize('group', ['real fin, noise, kalman', 'ideal fin, luenberger',
                                   'diverging', 'refused'])
def test_the_analysis_from_the_arrays_is_the_bags_bit_for_bit(runs, group):
    result, from_bag = runs[group]
    from_bag.label = result.spec.label              # set by campaign.analyse_bag
    assert result.analysis is not None
    assert differences(result.analysis, from_bag) == []


def test_the_runs_are_what_their_groups_say(runs):
    noisy, _ = runs['real fin, noise, kalman']
    # 501 samples of 5 s at 100 Hz; the noise is on (measured RMS depth error 2.8 mm).
    assert len(noisy.analysis.data.truth) == 501 and noisy.analysis.observer == 'kalman'
    assert noisy.analysis.estimate_rms[0] > 1e-3 and noisy.analysis.stern_plane_limit > 0
    ideal, _ = runs['ideal fin, luenberger']
    assert ideal.failed is None and not ideal.analysis.diverged
    assert ideal.analysis.stern_plane_limit == 0.0
    diverging, _ = runs['diverging']
    assert diverging.failed is None and diverging.analysis.diverged
    refused, _ = runs['refused']
    assert refused.failed.startswith('auv_controller_node cannot start: '
                                     'feedback_linearization cancels the zero dynamics')
    assert len(refused.analysis.data.truth) == 0 and len(refused.analysis.data.fin) == 1


def table_rows(report: Path) -> list[str]:
    return [line for line in report.read_text().splitlines() if line.startswith('|')]


def test_the_report_is_the_same_whichever_bags_are_written(tmp_path):
    config = tmp_path / 'arrays.yaml'
    config.write_text(CAMPAIGN)
    outputs = {bags: tmp_path / bags for bags in ('none', 'failed', 'all')}
    for bags, output in outputs.items():
        assert main(['campaign', str(config), '-j', '2', '--engine', 'core', '--bags', bags,
                     '--output-dir', str(output)]) == 1           # the refused run
    rows = {bags: table_rows(output / 'report.md') for bags, output in outputs.items()}
    assert len(rows['all']) > 4 and rows['none'] == rows['failed'] == rows['all']
    failures = {bags: {name: run['failed'] for name, run in json.loads(
        (output / 'campaign.json').read_text())['runs'].items()}
        for bags, output in outputs.items()}
    assert failures['none'] == failures['failed'] == failures['all']
    written = {bags: sorted(p.name for p in (output / 'bags').glob('*'))
               if (output / 'bags').exists() else [] for bags, output in outputs.items()}
    _, specs = load_campaign(config)
    assert written['all'] == sorted(spec.name for spec in specs)
    assert written['failed'] == sorted(spec.name for spec in specs
                                       if spec.group in ('diverging', 'refused'))
    assert written['none'] == []
    # --report-only without the bags runs the core loop again: the same rows.
    assert main(['campaign', str(config), '--engine', 'core', '--report-only',
                 '--output-dir', str(outputs['none'])]) == 1
    assert table_rows(outputs['none'] / 'report.md') == rows['all']


def test_bags_needs_the_core_engine(tmp_path):
    config = tmp_path / 'c.yaml'
    config.write_text(CAMPAIGN)
    assert main(['campaign', str(config), '--bags', 'none',
                 '--output-dir', str(tmp_path / 'o')]) == 2
