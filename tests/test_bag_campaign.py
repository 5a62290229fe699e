"""`auv_bag campaign` on the smoke campaign: two laws through the real nodes (entry points,
lockstep, a domain per run) with a recorder each, analysed into one report."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from auv_bag.campaign import load_campaign

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
SMOKE = ROOT / 'config' / 'campaigns' / 'smoke.yaml'


def test_campaign_files_expand():
    _, smoke = load_campaign(SMOKE)
    assert [(r.law, r.observer, r.duration) for r in smoke] == [
        ('pole_placement', 'luenberger', 5.0), ('lqr', 'luenberger', 5.0)]
    _, thesis = load_campaign(ROOT / 'config' / 'campaigns' / 'thesis.yaml')
    assert len({r.name for r in thesis}) == len(thesis) > 30
    assert {r.profile for r in thesis} == {'remus_thesis', 'remus_min_phase'}


def test_smoke_campaign_end_to_end(tmp_path):
    output = tmp_path / 'campaign'
    done = subprocess.run(
        [str(Path(sys.executable).parent / 'auv_bag'), 'campaign', str(SMOKE), '-j', '2',
         '--output-dir', str(output)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert '2/2 runs, 0 failed' in done.stderr
    report = (output / 'report.md').read_text()
    assert '## Linear designs with the Luenberger observer' in report
    rows = [line for line in report.splitlines() if line.startswith('| ') and ' ok |' in line]
    assert [row.split(' | ')[0] for row in rows] == ['| pole_placement + luenberger',
                                                     '| lqr + luenberger']
    assert sorted(p.name for p in (output / 'bags').iterdir()) == [
        '000_x0_1_m_pole_placement_luenberger', '001_x0_1_m_lqr_luenberger']
    assert (output / 'analysis.csv').read_text().count('\n') == 3
    assert 'pole_placement' in done.stdout and 'lqr' in done.stdout
