"""The vehicle campaign (issue 10, section 5): `step` scenarios and campaign/group parameters
in the campaign file, config/campaigns/vehicle.yaml against the controller's and the
observer's registries and the minimum time, the vehicle report (table, notes, the figure of the
fastest laws against the minimum-time trajectory, vehicle.csv) on synthetic runs, and a
two-run vehicle campaign end to end through the nodes."""

from __future__ import annotations

import csv
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv_bag.analyze import Analysis, BagData, Signal
from auv_bag.campaign_report import report
from auv_bag.campaign_spec import CampaignError, RunResult, load_campaign
from auv_bag.vehicle_metrics import minimum_time, run_actuator
from auv_bag.vehicle_report import write_csv
from auv_controller_node.laws import LAWS
from auv_controller_node.supervisor import guard_refusal
from auv_model import DivingPlaneModel, load_profile
from auv_model.metrics import settling_time
from auv_observer_node.observers import OBSERVERS
from auv_sim_node.parameters import NOISE_PARAMETERS

ROOT = Path(__file__).resolve().parent.parent
VEHICLE = ROOT / 'config' / 'campaigns' / 'vehicle.yaml'
SMOKE = ROOT / 'config' / 'campaigns' / 'vehicle_smoke.yaml'
# Laws the config lists before their module is in the registry (helper D's MPC).
PENDING_LAWS = {'mpc'}


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / 'campaign.yaml'
    path.write_text(text)
    return path


def test_a_step_scenario_starts_at_rest_and_generates_the_reference(tmp_path):
    path = write(tmp_path, """
duration: 10.0
sim: {actuator: profile, seed: 4}
controller: {actuator: profile}
groups:
  - name: g
    columns: vehicle
    sim: {seed: 5}
    controllers: [lqr, {law: cascade, params: {reference.type: step}}]
    scenarios:
      - {name: five, step: 5.0}
      - {name: from 1 m, step: 2.0, initial_state: [1.0, 0.0, 0.0, 0.0],
         sim: {depth_noise_std: 0.1}, controller: {reference.depth: 3.0}}
      - {name: regulation}
""")
    _, runs = load_campaign(path)
    five, cascade, shifted = runs[0], runs[1], runs[2]
    assert five.step == 5.0
    assert five.sim == {'initial_state': [0.0, 0.0, 0.0, 0.0], 'actuator': 'profile',
                        'seed': 5}
    assert five.controller_params == {'reference.type': 'constant', 'reference.depth': 5.0,
                                      'actuator': 'profile'}
    assert cascade.controller_params['reference.type'] == 'step'      # the law's own wins
    assert shifted.sim['initial_state'] == [1.0, 0.0, 0.0, 0.0]
    assert shifted.sim['depth_noise_std'] == 0.1 and shifted.sim['seed'] == 5
    assert shifted.controller_params['reference.depth'] == 3.0       # the scenario's wins
    regulation = runs[4]
    assert regulation.step is None
    assert regulation.sim['initial_state'] == [1.0, 0.0, 0.0, 0.0]
    assert 'reference.type' not in regulation.controller_params


@pytest.mark.parametrize('text, message', [
    ('groups: [{name: g, controllers: [lqr], scenarios: [{step: 0.0}]}]', 'step must be'),
    ('groups: [{name: g, controllers: [lqr], scenarios: [{step: "5 m"}]}]', 'step must be'),
    ('groups: [{name: g, controllers: [lqr], scenarios: [{step: .nan}]}]', 'step must be'),
    ('groups: [{name: g, columns: fancy, controllers: [lqr], scenarios: [{}]}]',
     'columns must be one of'),
    ('sim: [1, 2]\ngroups: [{name: g, controllers: [lqr], scenarios: [{}]}]',
     '`sim` must be a mapping'),
    ('groups: [{name: g, controllers: [lqr], scenarios: [5]}]', 'each scenario is a mapping'),
])
def test_bad_vehicle_keys_are_refused(tmp_path, text, message):
    with pytest.raises(CampaignError, match=message):
        load_campaign(write(tmp_path, text))


def guard_allowed(profile: str) -> set[str]:
    model = DivingPlaneModel.from_profile(load_profile(profile))
    return {name for name, law in LAWS.items() if name != 'neutral'
            and guard_refusal(law, model, LAWS.values(), profile) is None}


def test_the_vehicle_campaign_covers_every_allowed_law_observer_step_and_noise():
    config, runs = load_campaign(VEHICLE)
    assert all(g['columns'] == 'vehicle' for g in config['groups'])
    noise = config['x-noise']
    for profile in ('remus_thesis', 'remus_min_phase'):
        mine = [r for r in runs if r.profile == profile]
        laws = {r.law for r in mine}
        allowed = guard_allowed(profile)
        assert allowed <= laws and laws - allowed <= PENDING_LAWS - set(LAWS), profile
        for step in (1.0, 5.0, 10.0):
            # every run states its noise (the sim's default is noisy): 0 or the x-noise block
            assert all(set(NOISE_PARAMETERS) <= set(r.sim) for r in mine if r.step == step)
            quiet = [r for r in mine if r.step == step
                     and all(r.sim[k] == 0.0 for k in NOISE_PARAMETERS)]
            noisy = [r for r in mine if r.step == step and r.sim['depth_noise_std'] > 0.0]
            # every law x every observer without noise; with noise output feedback only (the
            # controller under state feedback reads the exact ground_truth)
            assert {(r.law, r.observer) for r in quiet} == {
                (law, o) for law in laws for o in [*OBSERVERS, 'none']}
            assert {(r.law, r.observer) for r in noisy} == {
                (law, o) for law in laws for o in OBSERVERS}
            # each entry of the law list once (mpc twice: its defaults and the fast band)
            entries = {r.controller_label for r in mine}
            assert len(quiet) + len(noisy) == len(entries) * (2 * len(OBSERVERS) + 1)
            assert all({k: r.sim[k] for k in noise} == noise for r in noisy)
    assert all(r.sim['actuator'] == 'profile' == r.controller_params['actuator']
               and r.sim['initial_state'] == [0.0] * 4 for r in runs)
    assert len({r.name for r in runs}) == len(runs)
    # the fast band is mpc, on both vehicles (its values: tests/test_config_files.py)
    fast = [r for r in runs if r.controller_label == 'mpc fast band']
    assert {r.profile for r in fast} == {'remus_thesis', 'remus_min_phase'}
    assert all(r.law == 'mpc' for r in fast)
    # The runs last long enough for the slowest minimum-time step (10 m on remus_min_phase:
    # T* measured 24.06 s) to be followed with room to settle: at least twice T*.
    for profile in ('remus_thesis', 'remus_min_phase'):
        t_star = minimum_time(profile, load_profile(profile).actuator, 10.0).T
        assert min(r.duration for r in runs if r.profile == profile) >= 2.0 * t_star


def test_the_vehicle_smoke_campaign_is_a_vehicle_campaign():
    config, runs = load_campaign(SMOKE)
    assert 2 <= len(runs) <= 6
    assert {r.step for r in runs} == {1.0}
    assert all(r.sim['actuator'] == 'profile' for r in runs)


def synthetic_run(spec, settle_tau: float, diverge: bool = False) -> RunResult:
    """A run of `spec` whose depth approaches the step as a first-order lag of time constant
    settle_tau (or runs away), the fin saturated for a second; without a step, from 1 m to 0."""
    t = np.arange(0.0, spec.duration + 0.005, 0.01)
    if spec.step is None:
        target, depth = 0.0, np.exp(-t / settle_tau)
    else:
        target, depth = spec.step, spec.step * (1.0 - np.exp(-t / settle_tau))
    if diverge:
        depth = np.exp(t / 2.0) - 1.0
    limit = load_profile(spec.profile).actuator.angle_limit
    fin = np.where(t < 1.0, limit, limit * np.exp(-(t - 1.0)))
    truth = Signal(t, np.column_stack([depth, 0.0 * t, 0.0 * t, 0.0 * t]))
    data = BagData(Path(spec.name), truth, truth, Signal(t, fin[:, None]),
                   Signal(t, fin[:, None]), Signal(t, np.full((len(t), 1), target)))
    analysis = Analysis(spec.name, label=spec.label, data=data, diverged=diverge,
                        max_pitch_deg=10.0, estimate_rms=(0.0,) * 4, lockstep_misses='0',
                        rejected='0')
    return RunResult(spec, Path(spec.name), analysis=analysis)


def test_the_vehicle_report_table_figure_and_csv(tmp_path):
    path = write(tmp_path, """
title: Vehicle
duration: 20.0
sim: {actuator: profile}
groups:
  - name: Thesis-style group
    profile: remus_thesis
    controllers: [lqr]
    scenarios: [{name: x0 1 m}]
  - name: Step group
    columns: vehicle
    figure_fastest: 2
    profile: remus_thesis
    controllers: [lqr, cascade, pole_placement]
    observers: [none, luenberger]
    scenarios: [{name: 1 m, step: 1.0}]
""")
    config, specs = load_campaign(path)
    taus = {'lqr': 1.0, 'cascade': 2.0, 'pole_placement': 3.0}
    results = [synthetic_run(s, taus[s.law], diverge=s.law == 'pole_placement'
                             and s.observer == 'luenberger') for s in specs]
    results[-2].failed = 'boom'                        # pole_placement, true state
    results[-2].analysis = None
    figures = tmp_path / 'report_figures'
    text = report(config, str(path), results, figures, tmp_path, 1.0, 1, 'cmd', 'now', 'c')
    thesis, vehicle = text.split('\n## ')[1:]
    assert 'settling / T*' not in thesis and '| J (3.28) |' in thesis
    rows = [[c.strip() for c in re.split(r'(?<!\\)\|', line)[1:-1]]
            for line in vehicle.splitlines() if line.startswith('| ') and '---' not in line]
    head, body = rows[0], rows[1:]
    assert head == ['run', 'status', 'settling 2 % (s)', 'settling / T*', 'overshoot (%)',
                    'peak \\|pitch\\| (deg)', 'peak \\|d\\| (rad)', "peak \\|d'\\| (rad/s)",
                    'at limit (s)', 'min margin', 'diverged', 'est RMS z/theta/w/q']
    t_star = minimum_time('remus_thesis', load_profile('remus_thesis').actuator, 1.0).T
    assert f'1 m: {t_star:.2f} s' in vehicle
    column = {name: [r[head.index(name)] for r in body] for name in head}
    t = np.arange(0.0, 20.005, 0.01)
    lqr_settling = settling_time(t, 1.0 - np.exp(-t), 1.0)
    assert column['settling 2 % (s)'][0] == f'{lqr_settling:.2f}'
    assert float(column['settling / T*'][0]) == pytest.approx(lqr_settling / t_star, rel=1e-3)
    assert column['run'][0] == 'lqr, true state' and column['est RMS z/theta/w/q'][0] == \
        'no observer'
    assert column['status'][4].startswith('FAILED: boom')
    assert column['status'][5].startswith('DIVERGED') and column['diverged'][5] == 'yes'
    assert column['diverged'][0] == 'no'
    assert float(column['at limit (s)'][0]) == pytest.approx(1.0, abs=0.011)
    assert float(column['min margin'][0]) < 1.0
    # The figure: the fastest two laws (lqr, cascade) against the minimum-time trajectory.
    shown = re.findall(r'!\[[^]]*\]\(([^)]+)\)', vehicle)
    assert shown == ['report_figures/01_step_group_1m_min_time.png']
    assert (tmp_path / shown[0]).read_bytes().startswith(b'\x89PNG')
    # vehicle.csv: a row per analysed run of the vehicle group
    assert write_csv(results, tmp_path / 'vehicle.csv') == 5
    rows = list(csv.DictReader((tmp_path / 'vehicle.csv').open()))
    assert [r['controller'] for r in rows] == ['lqr', 'lqr', 'cascade', 'cascade',
                                               'pole_placement']
    assert float(rows[0]['t_star']) == pytest.approx(t_star)
    assert rows[-1]['status'] == 'diverged'


def test_fastest_laws_take_the_best_run_of_each_law(tmp_path):
    from auv_bag.vehicle_report import annotate, fastest

    path = write(tmp_path, """
duration: 20.0
sim: {actuator: profile}
groups:
  - {name: g, columns: vehicle, controllers: [lqr, cascade], observers: [none, luenberger],
     scenarios: [{name: 1 m, step: 1.0}]}
""")
    config, specs = load_campaign(path)
    taus = iter([1.5, 1.0, 0.5, 3.0])          # lqr none/luenberger, cascade none/luenberger
    results = [synthetic_run(s, next(taus)) for s in specs]
    annotate(config, results)
    chosen = fastest(results, 2)
    assert [(r.spec.law, r.spec.observer) for r in chosen] == [('cascade', 'none'),
                                                               ('lqr', 'luenberger')]
    assert [r.spec.law for r in fastest(results, 1)] == ['cascade']


@pytest.mark.ros
def test_a_vehicle_campaign_end_to_end(tmp_path):
    """A 1 m step of 15 s with the REMUS 100 fin (cascade + luenberger) on the core engine
    (bit-identical to the nodes: tests/test_campaign_core_engine.py): the vehicle table, the
    minimum-time figure and vehicle.csv, with measured fin figures the fin can make."""
    path = write(tmp_path, """
title: Vehicle end to end
duration: 15.0
sim: {actuator: profile, depth_noise_std: 0.0, pitch_noise_std: 0.0, pitch_rate_noise_std: 0.0}
controller: {actuator: profile}
groups:
  - name: remus_thesis, 1 m step
    columns: vehicle
    profile: remus_thesis
    controllers: [cascade]
    observers: [luenberger]
    scenarios: [{name: 1 m, step: 1.0}]
""")
    output = tmp_path / 'out'
    bag_tool = str(Path(sys.executable).parent / 'auv_bag')
    done = subprocess.run([bag_tool, 'campaign', str(path), '-j', '1', '--engine', 'core',
                           '--output-dir',
                           str(output)], capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    text = (output / 'report.md').read_text()
    assert 'settling / T*' in text and '![' in text
    rows = list(csv.DictReader((output / 'vehicle.csv').open()))
    assert len(rows) == 1 and all(r['status'] == 'ok' for r in rows)
    actuator = run_actuator(load_profile('remus_thesis'), {'actuator': 'profile'})
    for row in rows:
        # the applied fin stays within the actuator's limits (the sim applies them)
        assert float(row['peak_fin']) <= actuator.angle_limit + 1e-12
        assert float(row['peak_fin_rate']) <= actuator.rate_limit * (1.0 + 1e-9)
        assert float(row['angle_limit']) == actuator.angle_limit
        assert 0.0 < float(row['min_margin']) <= 1.0
        # cascade settles a 1 m step within the 15 s, slower than the bound
        assert float(row['settling_ratio']) > 1.0
        assert math.isfinite(float(row['settling_time']))
