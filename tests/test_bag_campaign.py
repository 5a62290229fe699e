"""`auv_bag campaign`: the campaign files expand into their runs, the report's pieces (claims,
tracking error), the smoke campaign end to end through the real nodes (entry points, lockstep,
a domain per run, a gated recorder each) with its report, figures and `--report-only`, a run
that fails reported rather than raised, and docs/results.md as the thesis campaign wrote it."""

from __future__ import annotations

import dataclasses

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv_bag.analyze import Analysis, BagData, Signal
from auv_controller_node.laws import make_law
from auv_model import DivingPlaneModel, load_profile
from auv_model.actuator import IDEAL_ACTUATOR
from auv_model.metrics import settling_time
from auv_model.reference import Reference
from auv_sim_node.plant import PlantConfig, PlantSimulator
from auv_bag.campaign import attempt_run
from auv_bag.campaign_spec import RunSpec, load_campaign
from auv_bag.campaign_report import claim_for, tracking_error_percent
from auv_tools.launching import allocate_domain_id

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ROOT / 'config' / 'campaigns' / 'smoke.yaml'
THESIS = ROOT / 'config' / 'campaigns' / 'thesis.yaml'


def test_campaign_files_expand():
    _, smoke = load_campaign(SMOKE)
    assert [(r.law, r.observer, r.duration) for r in smoke] == [
        ('pole_placement', 'luenberger', 5.0), ('lqr', 'luenberger', 5.0)]
    _, thesis = load_campaign(THESIS)
    assert len({r.name for r in thesis}) == len(thesis) > 30
    assert {r.profile for r in thesis} == {'remus_thesis', 'remus_min_phase'}


def test_claims_match_by_label_observer_and_scenario():
    group = {'claims': [{'controller': 'lqr', 'observer': 'none', 'text': 'A'},
                        {'scenario': 'noisy', 'text': 'B'}, {'text': 'C'}]}

    def spec(controller, observer, scenario):
        return RunSpec(0, 'g', scenario, controller, controller, observer, observer,
                       'remus_thesis', 1.0)
    assert claim_for(group, spec('lqr', 'none', 'x0')) == 'A'
    assert claim_for(group, spec('lqr', 'luenberger', 'noisy')) == 'B'
    assert claim_for(group, spec('smc', 'none', 'x0')) == 'C'
    assert claim_for({}, spec('smc', 'none', 'x0')) == ''


def test_tracking_error_after_a_time_in_percent_of_the_amplitude():
    t = np.linspace(0.0, 40.0, 4001)
    reference = 2.0 * np.sin(2 * math.pi * t / 20.0)
    depth = reference + np.where(t < 15.0, 0.5, 0.01 * np.cos(t))   # 0.01 m late: 0.5 %
    empty = Signal(np.zeros(0), np.zeros((0, 1)))
    data = BagData(Path('x'), Signal(t, np.column_stack([depth, 0 * t, 0 * t, 0 * t])),
                   empty, empty, empty, Signal(t, reference[:, None]))
    analysis = Analysis('x', data=data)
    assert tracking_error_percent(analysis, 15.0) == pytest.approx(0.5, rel=1e-3)
    assert tracking_error_percent(analysis, 0.0) == pytest.approx(25.0, rel=1e-3)
    data.setpoint = empty
    assert math.isnan(tracking_error_percent(analysis, 15.0))


def state_feedback_settling(law: str, duration: float) -> float:
    """2 % settling of the core loop (no ROS) from x0 = [1, 0, 0, 0] on remus_thesis, 100 Hz,
    with the ideal fin the thesis campaign's controller designs for (its `actuator: ideal`)."""
    model = dataclasses.replace(DivingPlaneModel.from_profile(load_profile('remus_thesis')),
                                actuator=IDEAL_ACTUATOR)
    controller = make_law(law, model)
    plant = PlantSimulator(model, [1.0, 0.0, 0.0, 0.0], PlantConfig())
    depth = [plant.state[0]]
    for _ in range(round(duration / 0.01)):
        plant.advance(0.01, controller.command(np.array(plant.state), Reference(0.0)))
        depth.append(plant.state[0])
    return settling_time(np.arange(len(depth)) * 0.01, np.array(depth), 0.0)


def table_rows(report: str) -> list[list[str]]:
    return [[c.strip() for c in re.split(r'(?<!\\)\|', line)[1:-1]]
            for line in report.splitlines() if line.startswith('| ') and '---' not in line]


@pytest.mark.ros
def test_smoke_campaign_end_to_end(tmp_path):
    output = tmp_path / 'campaign'
    bag_tool = str(Path(sys.executable).parent / 'auv_bag')
    done = subprocess.run([bag_tool, 'campaign', str(SMOKE), '-j', '2', '--output-dir',
                           str(output)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert '2/2 runs, 0 failed' in done.stderr
    report = (output / 'report.md').read_text()
    assert '## Linear designs with the Luenberger observer' in report
    rows = table_rows(report)
    head, body = rows[0], rows[1:]
    assert [(r[0], r[head.index('status')]) for r in body] == [
        ('pole_placement + luenberger', 'ok'), ('lqr + luenberger', 'ok')]
    assert [r[head.index('thesis claim')] for r in body] == ['', 'settles in 9-10 s (3.7.1)']
    # pole placement settles within the 5 s as the ROS-free loop does (to two samples: the
    # observer starts from the first measurement), LQR does not (7.8 s)
    settling = [r[head.index('settling 2 % (s)')] for r in body]
    assert float(settling[0]) == pytest.approx(state_feedback_settling('pole_placement', 5.0),
                                               abs=0.02)
    assert settling[1] == 'not settled'
    assert 'Five seconds are too short' in report
    figures = re.findall(r'!\[[^]]*\]\(([^)]+)\)', report)
    assert len(figures) == 3          # depth, stern plane, states (an observer ran)
    assert all((output / f).read_bytes().startswith(b'\x89PNG') for f in figures)
    assert sorted(p.name for p in (output / 'bags').iterdir()) == [
        '000_x0_1_m_pole_placement_luenberger', '001_x0_1_m_lqr_luenberger']
    assert (output / 'analysis.csv').read_text().count('\n') == 3
    record = json.loads((output / 'campaign.json').read_text())
    assert set(record['runs']) == {'000_x0_1_m_pole_placement_luenberger',
                                   '001_x0_1_m_lqr_luenberger'}
    assert all(run['failed'] is None for run in record['runs'].values())
    # Every recorder was gated: each bag's recorder opened its gate before the run began.
    for log in (output / 'logs').glob('*/auv_bag_record.log'):
        assert 'gate open' in log.read_text()

    again = tmp_path / 'again.md'
    done = subprocess.run([bag_tool, 'campaign', str(SMOKE), '--output-dir', str(output),
                           '--report', str(again), '--report-only'], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert table_rows(again.read_text()) == rows           # same bags, same numbers
    assert (tmp_path / 'again_figures').is_dir()


@pytest.mark.ros
def test_a_run_whose_nodes_refuse_their_configuration_is_reported_not_raised(tmp_path):
    spec = RunSpec(0, 'g', 'x0', 'lqr', 'lqr', 'luenberger', 'luenberger', 'remus_9000', 1.0)
    result = attempt_run(spec, tmp_path, allocate_domain_id())
    # The recorder started (a bag directory), then the first node found dead, with its log.
    assert ' cannot start: ' in result.failed and 'unknown vehicle profile' in result.failed
    assert result.bag == tmp_path / 'bags' / spec.name
    assert (tmp_path / 'logs' / spec.name / 'auv_sim_node.log').is_file()


def test_results_md_is_the_thesis_campaign_report():
    """docs/results.md was written by `auv_bag campaign config/campaigns/thesis.yaml` (make
    results) and holds a row for every run of that file, with its figures."""
    config, specs = load_campaign(THESIS)
    results = (ROOT / 'docs' / 'results.md').read_text()
    assert results.startswith(f'# {config["title"]}')
    assert 'Generated by `auv_bag campaign config/campaigns/thesis.yaml' in results
    sections = {}
    for part in results.split('\n## ')[1:]:
        title, _, body = part.partition('\n')
        sections[title] = body
    assert list(sections) == list(dict.fromkeys(spec.group for spec in specs))
    for spec in specs:
        rows = table_rows(sections[spec.group])
        head = rows[0]
        matching = [r for r in rows[1:] if r[0] == spec.label.replace('|', '\\|') and (
            'scenario' not in head or r[head.index('scenario')] == spec.scenario)]
        assert len(matching) == 1, spec.name
    figures = re.findall(r'!\[[^]]*\]\(([^)]+)\)', results)
    assert len(figures) >= 2 * len(sections)
    assert all((ROOT / 'docs' / f).is_file() for f in figures)
