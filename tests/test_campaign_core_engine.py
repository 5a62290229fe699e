"""`auv_bag campaign --engine core`: a campaign through the ROS-free core loop writes bags that
the analysis reads as the nodes' own, with the same recorded arrays bit for bit and the same
report rows as `--engine nodes`; a start-up refusal is a failed row in the same words on both
engines; `--check-nodes` reruns a seeded draw through the nodes and a mismatch makes the
command exit 1."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from auv_bag import core_engine
from auv_bag.analyze import analyze, load_bag
from auv_bag.campaign import startup_refusal
from auv_bag.campaign_spec import LATE_START, load_campaign
from auv_bag.cli import main
from auv_bag.core_engine import SIGNALS, bag_engine, execute_core, node_parameters
from auv_bag.player import read_bag
from auv_bag.reestimate import recorded_parameters

pytestmark = pytest.mark.ros

# lqr x 2 observers x one noisy 1 m step on the REMUS 100 fin (5 s: the fin saturates and
# rate-limits within it), and in the same group (so that the table's columns do not depend on
# whether a refused run's bag caught the sim's status) the normal-form law the minimum-phase
# guard refuses on remus_thesis. Sensor noise and fin given explicitly (the defaults are not
# relied on). The nodes' lockstep_timeout is raised from 1 s: on this loaded 2-core machine a
# nodes run once missed a sample (the sim held the fin for a command 1 s late), which the
# lockstep loop, and so the core engine, never does (--check-nodes reports that a mismatch).
# Other laws (cascade, mpc, ...) are tied to the nodes bit for bit by
# tests/test_core_loop_equivalence.py; this file checks the engine's bags and report.
CAMPAIGN = """
name: engines
title: engines
duration: 5.0
sim: {actuator: profile, lockstep_timeout: 60.0}
controller: {actuator: profile}
groups:
  - name: remus_thesis, 1 m noisy
    profile: remus_thesis
    controllers: [lqr, feedback_linearization]
    observers: [none, luenberger]
    scenarios:
      - name: 1 m noisy
        step: 1.0
        sim: {depth_noise_std: 0.02, pitch_noise_std: 0.0035, pitch_rate_noise_std: 0.0012,
              seed: 7}
"""
REFUSAL = ('auv_controller_node cannot start: feedback_linearization cancels the zero dynamics '
           'of the depth output, which are unstable on vehicle remus_thesis')


def table_rows(report: Path) -> list[str]:
    """The report's table rows (Markdown lines starting with |)."""
    return [line for line in report.read_text().splitlines() if line.startswith('|')]


@pytest.fixture(scope='module')
def both_engines(tmp_path_factory) -> tuple[Path, Path, Path, list[int]]:
    root = tmp_path_factory.mktemp('engines')
    config = root / 'engines.yaml'
    config.write_text(CAMPAIGN)
    # --bags all: every core run's bag is written (by default only the failed and diverged
    # ones are; the analysis is from the arrays either way, tests/test_core_engine_arrays.py).
    codes = [main(['campaign', str(config), '-j', '2' if engine == 'core' else '1',
                   '--engine', engine, *(['--bags', 'all'] if engine == 'core' else []),
                   '--output-dir', str(root / engine)]) for engine in ('core', 'nodes')]
    return config, root / 'core', root / 'nodes', codes


def test_the_core_engine_records_the_nodes_arrays_bit_for_bit(both_engines):
    config, core, nodes, codes = both_engines
    assert codes == [1, 1]                    # the refused run is a failure on both
    _, specs = load_campaign(config)
    ran = [spec for spec in specs if spec.law != 'feedback_linearization']
    assert len(ran) == 2
    for spec in ran:
        a, b = load_bag(core / 'bags' / spec.name), load_bag(nodes / 'bags' / spec.name)
        for topic, attribute in SIGNALS.items():
            x, y = getattr(a, attribute), getattr(b, attribute)
            expected = 0 if topic == 'state_estimate' and spec.observer == 'none' else 501
            assert len(x) == expected, (spec.name, topic)
            # The nodes' recorder can miss what was published before it had matched that
            # publisher (a fresh-clone CI run lost depth_setpoint at t = 0: the gate waits for
            # the recorder's subscriptions, not for every suite publisher, issue 11); never a
            # sample after LATE_START, which is what the campaign calls complete. The rest is
            # bit for bit.
            missed = len(x) - len(y)
            assert missed == 0 or (0 < missed and x.t[missed - 1] <= LATE_START), \
                (spec.name, topic, missed)
            assert np.array_equal(x.t[missed:], y.t) and \
                np.array_equal(x.values[missed:], y.values), (spec.name, topic)
        # The noise is on: the estimate is not the truth (measured RMS depth error ~5 mm).
        if spec.observer != 'none':
            assert analyze(core / 'bags' / spec.name).estimate_rms[0] > 1e-3
        assert bag_engine(core / 'bags' / spec.name) == 'core'
        assert bag_engine(nodes / 'bags' / spec.name) == 'nodes'
    assert table_rows(core / 'report.md') == table_rows(nodes / 'report.md')
    assert json.loads((core / 'campaign.json').read_text())['engine'] == 'core'


def test_a_refused_run_is_a_failed_row_with_the_same_reason_on_both_engines(both_engines):
    _, core, nodes, _ = both_engines
    records = [json.loads((path / 'campaign.json').read_text())['runs'] for path in (core, nodes)]
    refused = [name for name in records[0] if 'feedback_linearization' in name]
    assert len(refused) == 2                  # true state and luenberger
    for name in refused:
        reasons = [record[name]['failed'] for record in records]
        assert reasons[0] == reasons[1] and reasons[0].startswith(REFUSAL), reasons
    for path in (core, nodes):
        assert REFUSAL in (path / 'report.md').read_text()


def test_the_nodes_path_reports_a_refusal_in_the_core_engines_words():
    tail = ('auv_controller_node exited 2: [FATAL] [1797427670.552334328] [auv]: cannot '
            'start: feedback_linearization cancels ...')
    assert startup_refusal(tail) == ('auv_controller_node cannot start: '
                                     'feedback_linearization cancels ...')
    assert startup_refusal('auv_sim_node exited 1: crashed') == 'auv_sim_node exited 1: crashed'
    assert startup_refusal(None) is None


def test_a_core_bag_carries_the_nodes_parameters_for_reestimate(tmp_path):
    config = tmp_path / 'one.yaml'
    config.write_text(CAMPAIGN)
    _, specs = load_campaign(config)
    spec = next(s for s in specs if s.observer == 'luenberger')
    given = node_parameters(spec)
    assert given['sim']['vehicle_profile'] == given['controller']['vehicle_profile'] \
        == given['observer']['vehicle_profile'] == 'remus_thesis'
    assert given['sim']['end_time'] == 5.0 and given['sim']['lockstep'] is True
    assert given['controller']['reference.depth'] == 1.0
    result = execute_core(spec, tmp_path, 'all')
    assert result.failed is None and result.analysis.controller == spec.law
    recorded = recorded_parameters(read_bag(result.bag), '/auv_observer')
    assert recorded['observer'] == 'luenberger' and recorded['vehicle_profile'] == 'remus_thesis'


def test_check_nodes_reports_a_mismatch_and_exits_1(tmp_path, monkeypatch):
    config = tmp_path / 'one.yaml'
    config.write_text("""
name: one
duration: 2.0
sim: {actuator: profile, depth_noise_std: 0.0, pitch_noise_std: 0.0, pitch_rate_noise_std: 0.0,
      lockstep_timeout: 60.0}
controller: {actuator: profile}
groups:
  - name: g
    profile: remus_thesis
    controllers: [lqr]
    scenarios: [{name: 1 m, step: 1.0}]
""")
    original = core_engine.node_parameters

    def perturbed(spec, bag=None):
        given = original(spec, bag)
        given['sim'] = {**given['sim'], 'parameter_scale.Mw': 1.01}   # the core side only
        return given
    # The pool's workers are forked when the runs are submitted: they inherit the patch.
    monkeypatch.setattr(core_engine, 'node_parameters', perturbed)
    output = tmp_path / 'out'
    code = main(['campaign', str(config), '-j', '1', '--engine', 'core', '--check-nodes', '1',
                 '--output-dir', str(output)])
    assert code == 1
    check = json.loads((output / 'campaign.json').read_text())['check_nodes']
    assert check['count'] == 1 and check['identical'] == 0 and check['worst'] > 0.0
    run = next(iter(check['runs'].values()))
    assert any(d.startswith('ground_truth: values differ') for d in run['differences'])
    assert 'MISMATCH' in (output / 'report.md').read_text()


def test_check_nodes_needs_the_core_engine(tmp_path):
    config = tmp_path / 'c.yaml'
    config.write_text(CAMPAIGN)
    assert main(['campaign', str(config), '--check-nodes', '1',
                 '--output-dir', str(tmp_path / 'o')]) == 2
