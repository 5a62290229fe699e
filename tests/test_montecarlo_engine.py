"""The Monte Carlo engines (auv_tools.montecarlo.engine): an interrupted and resumed campaign,
a Dask LocalCluster campaign and the CLI give the same rows and table as one uninterrupted
local run; runs.parquet loads with pyarrow, one row per run. Tiny: 8 runs of 1.5 s."""

from __future__ import annotations

import dataclasses
import math

import pyarrow.parquet as pq
import pytest

from auv_bag.cli import main
from auv_tools.montecarlo import engine, report
from auv_tools.montecarlo.spec import load_spec

CAMPAIGN = """
name: tiny
monte_carlo:
  seed: 21
  runs: 2
  laws: [lqr, cascade]
  observers: [none]
  duration: 1.5
  steps: [1.0, 2.0]
  initial_state: {spread: [0.0, 0.02, 0.0, 0.0]}
  noise: on
  success_hold: 0.5
  min_time: false
  chunk_size: 2
  sim: {actuator: profile}
  controller: {actuator: profile}
  conditions:
    - {name: "+-10 %", factors: {all: {dist: uniform, percent: 10}}}
    - {name: "+-20 %", factors: {all: {dist: uniform, percent: 20}}}
"""


def comparable(rows):
    """Rows with NaN made comparable (NaN != NaN)."""
    return [{k: ('nan' if isinstance(v, float) and math.isnan(v) else v)
             for k, v in r.items()} for r in rows]


@pytest.fixture(scope='module')
def campaign(tmp_path_factory):
    directory = tmp_path_factory.mktemp('mc')
    path = directory / 'tiny.yaml'
    path.write_text(CAMPAIGN)
    spec = load_spec(path)
    rows = engine.run_campaign(spec, directory / 'whole', jobs=1, loop='core',
                               progress=False)
    return spec, path, directory, rows


def test_uninterrupted_campaign_has_one_row_per_run(campaign):
    spec, _, directory, rows = campaign
    assert spec.total == 8 and [r['index'] for r in rows] == list(range(8))
    table = pq.read_table(directory / 'whole' / engine.RUNS_FILE)
    assert table.num_rows == 8 and table.column('index').to_pylist() == list(range(8))
    assert set(table.column_names) >= {'success', 'settling_time', 'lost', 'seed',
                                       'noise_seed', 'factor_Mw', 'condition', 'law'}
    assert comparable(table.to_pylist()) == comparable(rows)


def test_resumed_campaign_equals_uninterrupted(campaign):
    spec, _, directory, rows = campaign
    output = directory / 'resumed'
    first = engine.run_campaign(spec, output, loop='core', max_chunks=2, progress=False)
    assert len(first) == 4 and not (output / engine.RUNS_FILE).exists()
    ran = []
    rest = engine.run_campaign(spec, output, loop='core', progress=False,
                               on_chunk=lambda chunk: ran.extend(r['index'] for r in chunk))
    # the finished runs are not run again
    assert sorted(ran) == sorted(set(range(8)) - {r['index'] for r in first})
    assert comparable(rest) == comparable(rows)
    assert comparable(pq.read_table(output / engine.RUNS_FILE).to_pylist()) == \
        comparable(rows)
    assert report.table(rest) == report.table(rows)
    # A campaign of fewer runs is the prefix of this one (nothing to run).
    fewer = engine.run_campaign(dataclasses.replace(spec, runs=1), output, loop='core',
                                progress=False, on_chunk=lambda chunk: ran.append(-1))
    assert comparable(fewer) == comparable(rows[:4]) and -1 not in ran


def test_another_campaign_in_the_directory_is_refused(campaign):
    spec, _, directory, _ = campaign
    other = dataclasses.replace(load_spec(directory / 'tiny.yaml'), seed=22)
    with pytest.raises(engine.EngineError, match='holds another campaign'):
        engine.run_campaign(other, directory / 'whole', progress=False)


def test_dask_local_cluster_equals_local(campaign):
    from distributed import Client, LocalCluster

    spec, _, directory, rows = campaign
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        dask_rows = engine.run_campaign(spec, directory / 'dask', scheduler=client,
                                        loop='core', progress=False)
    assert comparable(dask_rows) == comparable(rows)
    assert report.table(dask_rows) == report.table(rows)


def test_cli_resumes_and_writes_report_and_parquet(campaign, capsys):
    # On the finished campaign's directory: nothing is run again, the report is written.
    _, path, directory, rows = campaign
    output = directory / 'whole'
    assert main(['montecarlo', str(path), '-j', '2', '--output-dir', str(output),
                 '--loop', 'core']) == 0
    assert '8/8 runs' in capsys.readouterr().err
    text = (output / 'report.md').read_text()
    assert report.table(rows).splitlines()[2] in text
    assert (output / 'report_figures' / 'tiny_settling.png').is_file()
    stored = pq.read_table(output / engine.RUNS_FILE).to_pylist()
    assert [r['index'] for r in stored] == list(range(8))
    assert all(math.isnan(r['t_star']) for r in stored)       # min_time: false
    assert main(['montecarlo', str(path), '--output-dir', str(output), '-j', '0']) == 2
    assert 'jobs must be at least 1' in capsys.readouterr().err
    # A report in a directory that does not exist (and is not the output) is refused before
    # anything is created; an output directory that does not exist yet is made, with the
    # report inside it (`make robustness` on a fresh clone).
    fresh = directory / 'new' / 'deeper'
    assert main(['montecarlo', str(path), '--output-dir', str(fresh), '--report',
                 str(directory / 'nowhere' / 'r.md')]) == 2
    assert 'is not a directory' in capsys.readouterr().err and not fresh.exists()
    assert main(['montecarlo', str(path), '--output-dir', str(fresh), '--report',
                 str(fresh / 'r.md'), '--loop', 'core']) == 0
    assert report.table(rows).splitlines()[2] in (fresh / 'r.md').read_text()


def test_the_batch_loop_gives_the_core_loops_rows(tmp_path):
    """`--loop batch` (auv_tools.batch_loop, the runs of one law and observer on arrays) and
    `--loop core` (one run at a time) give the same metric columns bit for bit: lqr with
    luenberger, noise on, +-20 % vehicles, 6 runs of 3 s in one chunk."""
    path = tmp_path / 'batch.yaml'
    path.write_text(CAMPAIGN.replace('laws: [lqr, cascade]', 'laws: [lqr]')
                    .replace('observers: [none]', 'observers: [luenberger]')
                    .replace('runs: 2', 'runs: 3').replace('duration: 1.5', 'duration: 3.0'))
    spec = load_spec(path)
    indices = list(range(spec.total))
    assert len(indices) == 6
    batch = engine.run_chunk(spec, indices, 'batch')
    core = engine.run_chunk(spec, indices, 'core')
    assert [r['loop'] for r in batch] == ['batch'] * 6
    assert [r['loop'] for r in core] == ['core'] * 6
    assert comparable([{**r, 'loop': ''} for r in batch]) == \
        comparable([{**r, 'loop': ''} for r in core])
    # `auto` leaves a group this small to the core loop (engine.MIN_AUTO_BATCH)
    assert {r['loop'] for r in engine.run_chunk(spec, indices, 'auto')} == {'core'}
    # The campaign's tasks hold the runs of one cell (condition 0: 0, 2, 4; condition 1: 1, 3,
    # 5), spec.chunk_size (2) to a task for the core loop, at least MIN_AUTO_BATCH where the
    # batch loop takes the cell, so that a campaign's batch runs reach the batch loop.
    assert engine.campaign_chunks(spec, indices, 'core') == [[0, 2], [1, 3], [4], [5]]
    assert engine.campaign_chunks(spec, indices, 'auto') == [[0, 2, 4], [1, 3, 5]]
    assert engine.campaign_chunks(spec, [2, 4], 'batch') == [[2, 4]]
