"""How much the recoverable region moves under coefficient error (a measurement, not a test;
issue 10, docs/mpc.md "The band and the model's error"): for vehicles whose hydrodynamic
coefficients are each off by a uniform draw in +-X % (every coefficient of
HYDRODYNAMIC_COEFFICIENTS, as config/campaigns/robustness.yaml), the true region's half-width at
rest over the nominal one, and the true margin of the states on the edge of a nominal band.

A band of margin m keeps the estimate's unstable-mode coordinate at most (1 - m) of the nominal
half-width from the centre. The edge state taken here is the smallest [w, q] on that edge at
rest (x = (1 - m) h_nom ell_nom, ell_nom being unit norm; the fin at rest), on either side;
its margin on the drawn vehicle's own region says whether a vehicle riding the nominal band
there could still be brought back (margin > 0) on that vehicle.

    .venv/bin/python benchmarks/region_sensitivity.py [--draws 2000] [--seed 12]
        [--percent 10,20] [--margins 0.25,0.3,0.4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv_model import DivingPlaneModel, load_profile  # noqa: E402
from auv_model.profiles import HYDRODYNAMIC_COEFFICIENTS  # noqa: E402
from auv_model.recoverable import RecoverableRegion  # noqa: E402

PROFILES = ('remus_thesis', 'remus_min_phase')


def survey(profile: str, percent: float, margins: list[float], draws: int,
           seed: int) -> dict:
    """Half-width ratios (p5, p50, min) and, per band margin, the share of edge states that
    the drawn vehicle can no longer bring back (true margin <= 0)."""
    base = load_profile(profile)
    nominal = RecoverableRegion.from_model(DivingPlaneModel.from_profile(base))
    half = nominal.bound_at(0.0)
    ell = nominal.left_eigenvector
    rng = np.random.default_rng(np.random.SeedSequence([seed, int(percent * 100)]))
    ratios, lost = [], {m: 0 for m in margins}
    for _ in range(draws):
        factors = {name: 1.0 + percent / 100.0 * rng.uniform(-1.0, 1.0)
                   for name in HYDRODYNAMIC_COEFFICIENTS}
        true = RecoverableRegion.from_model(DivingPlaneModel.from_profile(base.scaled(factors)))
        ratios.append(true.bound_at(0.0) / half)
        for m in margins:
            edge = (1.0 - m) * half * ell
            if min(true.margin(edge, 0.0, 0.0), true.margin(-edge, 0.0, 0.0)) <= 0.0:
                lost[m] += 1
    r = np.array(ratios)
    return {'p5': float(np.percentile(r, 5)), 'p50': float(np.median(r)), 'min': float(r.min()),
            'lost': {m: lost[m] / draws for m in margins}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--draws', type=int, default=2000)
    parser.add_argument('--seed', type=int, default=12)
    parser.add_argument('--percent', default='10,20')
    parser.add_argument('--margins', default='0.25,0.3,0.4')
    args = parser.parse_args()
    margins = [float(m) for m in args.margins.split(',')]
    print(f'{args.draws} draws per row, seed {args.seed}; half-width at rest, true / nominal; '
          'share of nominal band-edge states outside the true region')
    print('| profile | error | half-width p5 / p50 / min | '
          + ' | '.join(f'edge of band {m:g} outside' for m in margins) + ' |')
    print('| --- | --- | --- | ' + ' | '.join('---' for _ in margins) + ' |')
    for profile in PROFILES:
        for percent in (float(p) for p in args.percent.split(',')):
            s = survey(profile, percent, margins, args.draws, args.seed)
            print(f"| {profile} | +-{percent:g} % | {s['p5']:.3f} / {s['p50']:.3f} / "
                  f"{s['min']:.3f} | "
                  + ' | '.join(f"{100 * s['lost'][m]:.1f} %" for m in margins) + ' |',
                  flush=True)


if __name__ == '__main__':
    main()
