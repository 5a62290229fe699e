"""Monte Carlo campaigns, ROS-free (auv_tools.montecarlo): the spec's refusals, the draws'
reproducibility, a lost run counted, the Wilson interval."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from auv_model.profiles import HYDRODYNAMIC_COEFFICIENTS
from auv_tools.montecarlo import engine, report
from auv_tools.montecarlo.draws import run_draw, variates
from auv_tools.montecarlo.spec import SpecError, parse_spec

BASE = {'name': 'unit', 'monte_carlo': {
    'seed': 5, 'runs': 4, 'laws': ['lqr', 'cascade'], 'observers': ['none', 'kalman'],
    'duration': 3.0, 'steps': {'min': 1.0, 'max': 4.0, 'every': 1.0},
    'initial_state': {'spread': [0.0, 0.02, 0.0, 0.01]}, 'noise': 'on', 'min_time': False,
    'success_hold': 1.0, 'sim': {'actuator': 'profile'}, 'controller': {'actuator': 'profile'},
    'conditions': [{'name': 'u10', 'factors': {'all': {'dist': 'uniform', 'percent': 10}}},
                   {'name': 'n20', 'factors': {'all': {'dist': 'normal', 'percent': 20},
                                               'Mw': {'dist': 'uniform', 'percent': 5}}}]}}


def spec_with(**changes):
    config = copy.deepcopy(BASE)
    config['monte_carlo'].update(changes)
    return parse_spec(config)


def test_draws_reproducible_alone_and_independent_of_n_and_order():
    small, large = spec_with(runs=4), spec_with(runs=9)
    # Run i is the same run whatever N (the campaign of 9 draws extends the one of 4).
    for i in range(small.total):
        a, b = run_draw(small, i), run_draw(large, i)
        assert (a.draw, a.sim, a.controller_params, a.observer_params) == \
            (b.draw, b.sim, b.controller_params, b.observer_params)
    assert {run_draw(small, i).draw for i in range(small.total)} == {0, 1, 2, 3}
    # In any order, and alone: the same values.
    forward = [variates(5, i) for i in range(6)]
    backward = [variates(5, i) for i in reversed(range(6))][::-1]
    for x, y in zip(forward, backward):
        assert np.array_equal(x.uniform, y.uniform) and x.noise_seed == y.noise_seed
    assert not np.array_equal(variates(5, 0).uniform, variates(6, 0).uniform)
    assert not np.array_equal(variates(5, 0).uniform, variates(5, 1).uniform)


def test_draws_are_node_parameters_within_their_bounds():
    spec = spec_with()
    run = run_draw(spec, 0)
    assert run.sim['parameter_uncertainty_percent'] == 0.0
    assert run.controller_params['reference.type'] == 'constant'
    assert run.controller_params['reference.depth'] == run.step in (1.0, 2.0, 3.0, 4.0)
    # The same draw under +-10 % uniform and the n20 condition: every law and condition meets
    # the same vehicles; all factors within their bounds.
    u10 = [run_draw(spec, i) for i in range(spec.total) if spec.cell(i)[0] == 0]
    n20 = [run_draw(spec, i) for i in range(spec.total) if spec.cell(i)[0] == 1]
    assert all(abs(r.factors[n] - 1.0) <= 0.1 for r in u10 for n in HYDRODYNAMIC_COEFFICIENTS)
    assert all(abs(r.factors['Mw'] - 1.0) <= 0.05 and abs(r.factors['Zw'] - 1.0) <= 0.2
               for r in n20)
    same_draw = [r for r in u10 if r.draw == 1]
    assert len({tuple(sorted(r.factors.items())) for r in same_draw}) == 1
    assert all(r.sim[f'parameter_scale.{n}'] == r.factors[n] for r in u10
               for n in HYDRODYNAMIC_COEFFICIENTS)


@pytest.mark.parametrize('changes, words', [
    ({'laws': ['lqr', 'no_such_law']}, "unknown ['no_such_law']; valid:"),
    ({'observers': ['telepathy']}, 'valid:'),
    ({'factors': {'Mx': {'dist': 'uniform', 'percent': 5}}, 'conditions': None},
     "unknown coefficient 'Mx'; valid:"),
    ({'factors': {'all': {'dist': 'cauchy', 'percent': 5}}, 'conditions': None},
     "valid: ['uniform', 'normal']"),
    ({'factors': {'all': {'dist': 'uniform', 'percent': 95}}, 'conditions': None},
     'in [0, 90]'),
    ({'steps': [1.0, 0.0]}, 'non-zero'),
    ({'noise': 'loud'}, 'noise must be on, off or a mapping'),
    ({'seed': 'x'}, 'seed must be an integer'),
    ({'runs': 0}, 'runs must be an integer in [1,'),
    ({'colour': 'red'}, "unknown key(s) ['colour']; valid:"),
    ({'initial_state': [0, 0, 0, 0]}, 'initial_state must be {spread:'),
    ({'conditions': [{'name': 'a'}, {'name': 'a'}]}, 'distinct names'),
    ({'success_hold': 4.0}, 'success_hold must be a number in [0, 3]'),
])
def test_spec_refusals_name_what_is_valid(changes, words):
    config = copy.deepcopy(BASE)
    for key, value in changes.items():
        if value is None:
            config['monte_carlo'].pop(key, None)
        else:
            config['monte_carlo'][key] = value
    with pytest.raises(SpecError) as caught:
        parse_spec(config)
    assert words in str(caught.value)


def test_run_index_out_of_range_is_refused():
    spec = spec_with()
    with pytest.raises(SpecError, match='valid 0..31'):
        run_draw(spec, spec.total)


def test_lost_and_refused_runs_are_counted_never_dropped():
    # The open loop of remus_thesis is unstable: with the fin at 0 (neutral) and a pitch of up
    # to 3.1 rad and a pitch rate of up to 1 rad/s at the start, both draws leave the
    # plausible pitch (measured: lost at 0.14 s and 2.39 s with seed 3).
    config = {'monte_carlo': {
        'seed': 3, 'runs': 2, 'laws': ['neutral'], 'observers': ['none'], 'duration': 2.5,
        'steps': [1.0], 'initial_state': {'spread': [0.0, 3.1, 0.0, 1.0]}, 'noise': 'off',
        'min_time': False, 'success_hold': 1.0, 'sim': {'actuator': 'profile'},
        'controller': {'actuator': 'profile'}}}
    rows = engine.run_chunk(parse_spec(config), [0, 1], 'core')
    assert [r['lost'] for r in rows] == [True, True]
    assert [round(r['lost_time'], 2) for r in rows] == [0.14, 2.39]
    assert all('pitch' in r['lost_reason'] for r in rows)
    assert not any(r['success'] for r in rows)
    # A run whose parameters a node refuses is a row with its error, success False.
    config['monte_carlo']['sim'] = {'actuator': 'profile', 'sensor_rate': 0.5}
    refused = engine.run_chunk(parse_spec(config), [0], 'core')
    assert len(refused) == 1 and 'sensor_rate' in refused[0]['error']
    assert refused[0]['success'] is False
    summary = report.summary([*rows, *refused])
    assert (summary['n'], summary['successes'], summary['lost'], summary['errors']) == \
        (3, 0, 2, 1)
    assert summary['worst'][0][3].startswith('error:')
    assert 'lost at' in report.table(rows)


def test_wilson_interval():
    # Wilson (1927): 0 of 10 -> [0, 0.2775], 5 of 10 -> [0.2366, 0.7634] (95 %).
    low, high = report.wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775, abs=1e-4)
    low, high = report.wilson_interval(5, 10)
    assert (low, high) == (pytest.approx(0.2366, abs=1e-4), pytest.approx(0.7634, abs=1e-4))
    assert all(math.isnan(v) for v in report.wilson_interval(0, 0))


def test_the_robustness_campaign_parses():
    from pathlib import Path

    from auv_tools.montecarlo.spec import load_spec

    spec = load_spec(Path(__file__).resolve().parent.parent / 'config' / 'campaigns'
                     / 'robustness.yaml')
    assert (spec.total, [c.level for c in spec.conditions]) == (400, [10.0, 20.0])
    assert spec.conditions[0].steps == tuple(float(s) for s in range(1, 11))


def test_check_nodes_draws_a_reproducible_sample_or_every_run():
    # `--check-nodes K`: K distinct runs drawn by --check-seed; K >= the campaign's runs: all.
    from auv_bag.montecarlo_cli import check_indices
    spec = spec_with(runs=4)
    sample = check_indices(spec, 3, 1)
    assert len(set(sample)) == 3 and sample == check_indices(spec, 3, 1)
    assert set(sample) <= set(range(spec.total))
    assert check_indices(spec, spec.total + 5, 1) == list(range(spec.total))
