"""Lockstep determinism across processes: a thesis campaign run (config/campaigns/thesis.yaml:
the full-order HGO 0.5 m off under v = -0.3 xi1 - 0.8 xi2, which diverges, so that the least
difference in what a node received would grow), run twice with the sim, observer and
controller as separate processes from their entry points on a ROS domain of their own, gives
the same ground_truth, state_estimate, stern_plane and stern_plane_cmd series bit for bit,
every sample from t = 0. (The reduced-order HGO run with eps 0.005 was a second case; it tested
the same lockstep machinery at 18 s of CI time, and the campaign's `--check-nodes` compares
core-engine runs with the nodes on every `make vehicle-results`.)"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from auv_bag.campaign import loop_spec
from auv_bag.campaign_spec import RunSpec, load_campaign
from auv_tools.monitor import LoopMonitor
from auv_tools.run import run_loop

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
THESIS = ROOT / 'config' / 'campaigns' / 'thesis.yaml'
DURATION = 3.0                   # s of vehicle time
PERIOD_NS = 10_000_000           # the campaign's 100 Hz
RUNS = {'hgo_full': 'v = -0.3 xi1 - 0.8 xi2 + hgo_full 0.5 m off'}
SERIES = ('truth', 'estimate', 'fin', 'command')


def thesis_run(label: str) -> RunSpec:
    _, specs = load_campaign(THESIS)
    matches = [s for s in specs if s.label == label]
    assert len(matches) == 1, f'{label!r} is not one run of {THESIS.name}'
    return dataclasses.replace(matches[0], duration=DURATION)


def run_once(spec: RunSpec, log_dir: Path) -> dict[str, dict[int, tuple]]:
    """One lockstep run of `spec` through the entry points, as the campaign runs it (without
    the recorder); what an in-process LoopMonitor heard, by topic (stamp -> values, the first
    message of each stamp)."""
    outcome, (monitor,) = run_loop(loop_spec(spec), log_dir, nodes=[LoopMonitor])
    assert outcome.failed is None, outcome.failed
    return {name: dict(getattr(monitor, name).values) for name in SERIES}


@pytest.mark.parametrize('observer', sorted(RUNS))
def test_two_runs_through_the_node_processes_are_identical(observer: str, tmp_path: Path):
    spec = thesis_run(RUNS[observer])
    assert spec.observer == observer
    first = run_once(spec, tmp_path / 'first')
    second = run_once(spec, tmp_path / 'second')
    stamps = list(range(0, round(DURATION * 1e9) + 1, PERIOD_NS))
    for name in SERIES:
        assert sorted(first[name]) == stamps, f'{name}: not every sample from t = 0'
        assert first[name] == second[name], f'{name} differs between the two runs'
    # The runs are the campaign's: the observer starts 0.5 m off a vehicle 1 m deep.
    assert first['truth'][0][0] == 1.0 and first['estimate'][0][0] == 0.5
