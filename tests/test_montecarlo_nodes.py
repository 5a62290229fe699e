"""A Monte Carlo run re-created through the lockstep nodes (`auv_bag montecarlo rerun`): the
nodes get exactly the draw's parameters, and one short run's metric columns, computed from its
bag, equal the fast loop's bit for bit; `--check-nodes` with a Dask scheduler runs the listed
run through the nodes on a worker and compares it with its fast row."""

from __future__ import annotations

import pytest

from auv_bag.cli import main
from auv_bag.montecarlo_cli import CHECK_DIR, check_nodes, nodes_parameters
from auv_tools.montecarlo import engine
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


def test_check_nodes_on_a_dask_worker_matches_the_fast_row(campaign, tmp_path):
    """check_nodes with a scheduler (`--check-nodes K --scheduler ADDRESS`): the listed run is a
    task on the Dask worker (a LocalCluster in this process, processes=False), goes through
    the lockstep nodes there, and its metric columns equal its fast row bit for bit."""
    from distributed import Client, LocalCluster

    _, spec = campaign
    rows = {0: engine.run_chunk(spec, [0], 'core')[0]}
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        checks = check_nodes(spec, rows, [0], tmp_path, scheduler=client)
        ran = cluster.scheduler.task_prefixes['check_run']
        # the run was one task, computed on the worker (the scheduler's record of it)
        assert ran.state_counts['memory'] == 1 and ran.all_durations['compute'] > 0.0
    (check,) = checks
    assert check['index'] == 0 and check['loop'] == 'core'
    assert check['identical'], check['differences']
    assert check['nodes']['loop'] == 'nodes' and not check['nodes']['error']
    assert (tmp_path / CHECK_DIR / 'bags').is_dir()
