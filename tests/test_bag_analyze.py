"""The analysis metrics on synthetic signals with known answers, and `auv_bag analyze` end to
end on a short in-process lockstep bag."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from auv_controller_node.parameters import THESIS_CONTROLLER
from auv_sim_node.parameters import THESIS_SIM
from auv_bag import cli
from auv_model import metrics

ZETA, OMEGA = 0.5, 2.0
OMEGA_D = OMEGA * math.sqrt(1.0 - ZETA ** 2)
PHI = math.atan2(ZETA, math.sqrt(1.0 - ZETA ** 2))


def second_order_error(t):
    """y - 1 of the unit step response of w^2 / (s^2 + 2 zeta w s + w^2) from rest."""
    return -np.exp(-ZETA * OMEGA * t) / math.sqrt(1.0 - ZETA ** 2) * np.cos(OMEGA_D * t - PHI)


def test_second_order_step_overshoot_and_settling():
    t = np.linspace(0.0, 20.0, 400_001)
    y = 1.0 + second_order_error(t)
    expected_overshoot = 100.0 * math.exp(-math.pi * ZETA / math.sqrt(1.0 - ZETA ** 2))
    assert metrics.overshoot_percent(y, 1.0) == pytest.approx(expected_overshoot, rel=1e-6)
    # The extrema of the error are at k pi / w_d; the last one outside the 2 % band is followed
    # by the band crossing, before the next zero of the error.
    peaks = np.arange(1, 40) * math.pi / OMEGA_D
    last = peaks[np.abs(second_order_error(peaks)) > 0.02][-1]
    zero = (math.pi / 2 + PHI + math.ceil((OMEGA_D * last - PHI - math.pi / 2) / math.pi)
            * math.pi) / OMEGA_D
    expected = brentq(lambda s: abs(second_order_error(s)) - 0.02, last, zero)
    assert metrics.settling_time(t, y, 1.0) == pytest.approx(expected, abs=1e-4)


def test_rise_time_of_first_order_and_second_order():
    t = np.linspace(0.0, 10.0, 100_001)
    first_order = 1.0 - np.exp(-t)
    assert metrics.rise_time(t, first_order, 1.0) == pytest.approx(math.log(9.0), abs=1e-6)
    # Downwards (a 1 m depth error regulated to 0) is the same fraction.
    assert metrics.rise_time(t, np.exp(-t), 0.0) == pytest.approx(math.log(9.0), abs=1e-6)
    y = 1.0 + second_order_error(t)
    t10 = brentq(lambda s: 1.0 + second_order_error(s) - 0.1, 0.0, 1.0)
    t90 = brentq(lambda s: 1.0 + second_order_error(s) - 0.9, 0.0, math.pi / OMEGA_D)
    assert metrics.rise_time(t, y, 1.0) == pytest.approx(t90 - t10, abs=1e-6)
    assert math.isnan(metrics.rise_time(t, 0.5 * (1.0 - np.exp(-t)), 1.0))


def test_effort_iae_ise_and_steady_state_error():
    t = np.linspace(0.0, math.pi, 20_001)
    assert metrics.control_effort(t, np.sin(t)) == pytest.approx(math.pi / 2, rel=1e-7)
    assert metrics.iae(t, -np.sin(t)) == pytest.approx(2.0, rel=1e-7)
    assert metrics.ise(t, np.sin(t)) == pytest.approx(math.pi / 2, rel=1e-7)
    t = np.linspace(0.0, 10.0, 10_001)
    error = np.where(t >= 9.0, 0.25, 1.0)
    assert metrics.steady_state_error(t, -error) == pytest.approx(0.25)
    assert metrics.iae(t, np.exp(-t)) == pytest.approx(1.0 - math.exp(-10.0), rel=1e-6)


def test_time_at_limit():
    t = np.linspace(0.0, math.pi, 200_001)
    d = np.clip(2.0 * np.sin(t), -1.0, 1.0)
    assert metrics.time_at_limit(t, d, 1.0) == pytest.approx(2.0 * math.pi / 3.0, abs=1e-4)
    assert metrics.time_at_limit(t, d, 0.0) == 0.0


def test_thesis_cost_on_an_exponential():
    t = np.linspace(0.0, 20.0, 200_001)
    x = np.outer(np.exp(-t), [1.0, 0.0, 0.0, 0.0])
    # J = 1/2 int e^-2t + e^-2t dt = 1/2 (1 - e^-40)
    assert metrics.quadratic_cost(t, x, np.exp(-t)) == pytest.approx(0.5, rel=1e-7)
    x = np.outer(np.exp(-t), [1.0, 1.0, 1.0, 1.0])
    assert metrics.quadratic_cost(t, x, 0.0 * t) == pytest.approx(1.0, rel=1e-7)


def test_divergence_rule_spares_a_lagging_tracker():
    from auv_model.metrics import diverged

    t = np.linspace(0.0, 40.0, 4001)
    reference = np.sin(2 * math.pi * t / 20.0)
    lagging = 0.5 * np.sin(2 * math.pi * t / 20.0 - 1.2)     # final error 0.75 m, as LQR's
    assert not diverged(lagging, reference)
    regulated = np.exp(-t)
    assert not diverged(regulated, 0.0 * t)
    assert not diverged(1.0 + 0.0 * t, 0.0 * t)              # never moved: not settled only
    assert diverged(np.exp(t / 4.0), 0.0 * t)                # e^10 m from a 1 m error
    assert diverged(np.where(t < 20.0, 1.0, np.nan), 0.0 * t)
    assert diverged(6.0 + 0.0 * t - np.exp(-t) * 5.0, 0.0 * t)   # 1 m -> 6 m: beyond 5 x 1 m


@pytest.fixture(scope='module')
def lockstep_bag(tmp_path_factory, written_stamps):
    """A 3 s lockstep run (LQR + Luenberger, fin limit 0.3 rad) recorded in-process."""
    from auv_bag.recorder import BagRecorder
    from auv_tools.inprocess import controller_node, lockstep_sim, loop, observer_node
    from auv_tools.monitor import LoopMonitor

    bag = tmp_path_factory.mktemp('analyze') / 'lqr_run'
    with loop() as harness:
        recorder = harness.add(BagRecorder, output=bag)
        written = written_stamps(recorder)
        monitor = harness.add(LoopMonitor)
        lockstep_sim(harness, 3.0, **THESIS_SIM, lockstep_min_subscribers=2, stern_plane_limit=0.3)
        observer_node(harness, observer='luenberger')
        controller_node(harness, **THESIS_CONTROLLER, controller='lqr')
        # Until the run is over and the recorder has written all the monitor heard.
        harness.spin_until(lambda: written.complete(3.0, monitor))
        recorder.close()
    return bag, monitor


@pytest.mark.ros
def test_analyze_recorded_bag(lockstep_bag, tmp_path, capsys):
    from auv_bag.analyze import analyze

    bag, monitor = lockstep_bag
    result = analyze(bag)
    assert (result.controller, result.observer) == ('lqr', 'luenberger')
    assert result.stern_plane_limit == 0.3
    assert result.peak_stern_plane == pytest.approx(0.3)
    assert result.time_at_limit > 0.0
    stamps, truth = monitor.truth.arrays()
    t = stamps * 1e-9
    assert result.iae == pytest.approx(metrics.iae(t, truth[:, 0]), rel=1e-9)
    assert result.max_pitch_deg == pytest.approx(np.degrees(np.abs(truth[:, 1]).max()))
    assert not result.diverged and result.rejected == '0'
    assert all(np.isfinite(result.estimate_rms))
    assert result.lockstep_misses == '0'

    out_csv, out_md, plots = tmp_path / 'out.csv', tmp_path / 'out.md', tmp_path / 'plots'
    code = cli.main(['analyze', str(bag), str(bag), '--csv', str(out_csv), '--markdown',
                     str(out_md), '--plots', str(plots)])
    assert code == 0
    table = capsys.readouterr().out
    assert 'lqr' in table and 'luenberger' in table
    rows = list(csv.DictReader(out_csv.open()))
    assert len(rows) == 2 and rows[0]['controller'] == 'lqr'
    assert '| lqr_run | lqr | luenberger |' in out_md.read_text()
    pngs = sorted(p.name for p in plots.iterdir())
    assert pngs == ['lqr_run_depth.png', 'lqr_run_states.png', 'lqr_run_stern_plane.png']
    assert all((plots / p).read_bytes().startswith(b'\x89PNG') for p in pngs)
    assert cli.main(['analyze', str(bag), str(bag), '--plots', str(plots), '--overlay']) == 0
    assert (plots / 'overlay_depth.png').stat().st_size > 1000
