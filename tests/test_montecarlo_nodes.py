"""A Monte Carlo run re-created through the lockstep nodes (`auv_bag montecarlo rerun`): the
nodes get exactly the draw's parameters, and one short run's metric columns, computed from its
bag, equal the fast loop's bit for bit."""

from __future__ import annotations

import pytest

from auv_bag.cli import main
from auv_bag.montecarlo_cli import nodes_parameters
from auv_tools.montecarlo.draws import run_draw
from auv_tools.montecarlo.spec import load_spec

pytestmark = pytest.mark.ros

CAMPAIGN = """
name: rerun
monte_carlo:
  seed: 4
  runs: 2
  laws: [lqr]
  observers: [kalman]
  duration: 1.0
  steps: [2.0]
  initial_state: {spread: [0.0, 0.02, 0.01, 0.01]}
  noise: on
  input_uncertainty: 0.02
  success_hold: 0.2
  min_time: false
  sim: {actuator: profile}
  controller: {actuator: profile}
  factors: {all: {dist: normal, percent: 20}}
"""


@pytest.fixture(scope='module')
def campaign(tmp_path_factory):
    path = tmp_path_factory.mktemp('rerun') / 'rerun.yaml'
    path.write_text(CAMPAIGN)
    return path, load_spec(path)


def test_nodes_get_exactly_the_drawn_parameters(campaign):
    _, spec = campaign
    run = run_draw(spec, 1)
    given = nodes_parameters(run)
    for role, drawn in (('sim', run.sim), ('observer', run.observer_params),
                        ('controller', run.controller_params)):
        assert {name: given[role][name] for name in drawn} == drawn
    assert given['sim']['lockstep'] is True and given['sim']['end_time'] == spec.duration


def test_rerun_through_the_nodes_matches_the_fast_loop(campaign, tmp_path, capsys):
    path, spec = campaign
    code = main(['montecarlo', 'rerun', str(path), '--index', '1', '--output-dir',
                 str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert 'the nodes match the core loop bit for bit' in out
    bags = list((tmp_path / 'bags').iterdir())
    assert len(bags) == 1 and (bags[0] / 'metadata.yaml').is_file()
    assert f'run #1 (all, lqr + kalman, draw 1, seed {spec.seed}' in out
