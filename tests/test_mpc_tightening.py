"""mpc's recoverable band tightened by the estimate's error covariance (issue 10; opt-in,
`mpc.recoverable_sigmas`): the tightening recoverable_sigmas sqrt(ell' P ell) from the
covariance the observer publishes, the supervisor passing the covariance on and handing over
to the recovering fin only below the law's own band, and, in closed loop through the lockstep
loop without ROS, a narrow band (0.25) with a noisy depth-only observer that loses the vehicle
without the tightening and keeps it with it. And the envelope's own use of the covariance
(`envelope.recoverable_sigmas`, default 1)."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest

from auv_controller_node.laws import make_law
from auv_controller_node.laws.base import ControlLaw
from auv_controller_node.laws.mpc import RECOVERY_GAP
from auv_controller_node.supervisor import ControllerSupervisor, Envelope, with_actuator
from auv_model import DivingPlaneModel, load_profile
from auv_model.frames import carried_covariance
from auv_model.metrics import settling_time
from auv_model.min_time import minimum_time_manoeuvre
from auv_model.plausibility import future_tolerance_ns, plausible_range
from auv_model.recoverable import RecoverableRegion
from auv_model.reference import Reference, ReferenceSpec
from auv_tools.core_loop import run_core_loop

PROFILE = load_profile('remus_thesis')
MODEL = DivingPlaneModel.from_profile(PROFILE)
REGION = RecoverableRegion.from_model(MODEL)
PERIOD_NS = 10_000_000
# The narrow band the tightening makes safe with a noisy estimate (docs/mpc.md).
FAST_BAND = {'recoverable_margin': 0.25, 'recoverable_sigmas': 2.0}
# The noisy scenarios' sensors (config/campaigns/vehicle.yaml, x-noise).
NOISE = {'depth_noise_std': 0.02, 'pitch_noise_std': 0.0035, 'pitch_rate_noise_std': 0.0012,
         'seed': 1}


def test_the_tightening_is_sigmas_standard_deviations_along_the_mode() -> None:
    law = make_law('mpc', MODEL, {'recoverable_sigmas': 2.0})
    ell = REGION.left_eigenvector
    p = np.diag([1e-4, 2e-4, 3e-5, 4e-4])
    p[0, 1] = p[1, 0] = 5e-5
    law.observe_uncertainty(p)
    assert law.tightening == pytest.approx(2.0 * math.sqrt(ell @ p @ ell), rel=1e-12)
    assert 0.0 < law.tightening < law.max_tightening
    for unknown in (None, np.zeros((4, 4)), np.full((4, 4), np.nan), np.eye(3)):
        law.observe_uncertainty(unknown)
        assert law.tightening == 0.0
    law.observe_uncertainty(np.eye(4) * 1e6)                # would close the band: capped
    assert law.tightening == law.max_tightening
    u0, u1, l0, l1 = law.chords
    limit = MODEL.actuator.angle_limit
    narrowest = min(0.5 * ((u0 + u1 * d) - (l0 + l1 * d)) for d in (-limit, limit))
    assert law.max_tightening == pytest.approx(0.9 * narrowest)
    off = make_law('mpc', MODEL, {'recoverable_sigmas': 0.0})
    off.observe_uncertainty(p)
    assert off.tightening == 0.0


def test_a_tightened_band_changes_the_plan_near_its_edge() -> None:
    """Near the band's upper edge the first move with a tightening differs from the one
    without it, on both back ends, in the same direction: the tightened plan pushes the mode
    back harder (here to the fin rate's limit)."""
    lo, hi = REGION.interval(0.0)
    xi = 0.5 * (lo + hi) + 0.4 * 0.5 * (hi - lo)            # margin 0.6 of the region
    x = xi * REGION.left_eigenvector                        # (nearer: the fin rate's limit)
    p = np.eye(4) * 1e-2                                    # the largest tightening
    for solver in ('qpoases', 'osqp'):
        plain = make_law('mpc', MODEL, {'solver': solver, 'recoverable_sigmas': 0.0,
                                        'time_limit': 0.0})
        tight = make_law('mpc', MODEL, {'solver': solver, 'recoverable_sigmas': 2.0,
                                        'time_limit': 0.0})
        tight.observe_uncertainty(p)
        assert tight.tightening == tight.max_tightening
        first_plain = plain.command(x, Reference(0.0))
        first_tight = tight.command(x, Reference(0.0))
        assert first_tight != first_plain
        assert np.sign(first_tight - first_plain) == -np.sign(REGION.input_gain)


class RecordingLaw(ControlLaw):
    """A law that returns 0.01 and records the covariances it is told."""

    name = 'recording'
    parameters = ()

    def __init__(self, own_margin: float | None) -> None:
        super().__init__(MODEL, {})
        self.own_margin = own_margin
        self.seen: list[np.ndarray | None] = []

    def command(self, x: np.ndarray, reference: Reference) -> float:
        return 0.01

    def observe_uncertainty(self, covariance: np.ndarray | None) -> None:
        self.seen.append(covariance)

    def recovery_margin(self) -> float | None:
        return self.own_margin


def supervisor(law: ControlLaw) -> ControllerSupervisor:
    model = with_actuator(MODEL, PROFILE.actuator)
    return ControllerSupervisor(law, make_law('lqr', model), Envelope(), ReferenceSpec(),
                                period_ns=PERIOD_NS, stale_periods=5, event_driven=True,
                                depth_reference=0.0, plausible=plausible_range(PROFILE),
                                future_tolerance_ns=future_tolerance_ns(True, 0.01),
                                profile_name=PROFILE.name, lockstep=True, model=model)


def at_margin(margin: float) -> np.ndarray:
    lo, hi = REGION.interval(0.0)
    return (0.5 * (lo + hi) + (1.0 - margin) * 0.5 * (hi - lo)) * REGION.left_eigenvector


@pytest.mark.parametrize('own_margin, recovers', [(None, True), (0.15, False)])
def test_the_supervisor_passes_the_covariance_and_respects_the_laws_band(
        own_margin: float | None, recovers: bool) -> None:
    """A margin of 0.2: below the envelope's 0.3, so a law without a band of its own is
    overridden by the recovering fin; a law that keeps its band above 0.15 is not."""
    law = RecordingLaw(own_margin)
    sup = supervisor(law)
    p = np.diag([1e-4, 2e-4, 3e-5, 4e-4])
    decision = sup.on_state(at_margin(0.9), 0, 0, p)
    assert decision.command.value == 0.01 and law.seen[-1] is p
    sup.fin_estimate, sup.held_command = 0.0, 0.0
    decision = sup.on_state(at_margin(0.2), PERIOD_NS, PERIOD_NS)
    assert sup.margin == pytest.approx(0.2, abs=0.02)
    assert sup.recovering is recovers
    assert (decision.command.value != 0.01) is recovers
    if not recovers:
        assert law.seen[-1] is None                      # no covariance with this estimate


def test_the_envelope_takes_over_from_mpc_0_1_below_its_band() -> None:
    law = make_law('mpc', MODEL)
    assert law.recovery_margin() == pytest.approx(law.margin - RECOVERY_GAP)
    assert law.recovery_margin() == pytest.approx(Envelope().min_recoverable_margin)  # 0.3
    narrow = make_law('mpc', MODEL, FAST_BAND)
    assert narrow.recovery_margin() == pytest.approx(0.15)
    assert make_law('lqr', MODEL).recovery_margin() is None


def test_the_carried_covariance_drops_the_pose_twist_terms() -> None:
    p = np.arange(16.0).reshape(4, 4)
    carried = carried_covariance(p)
    assert np.array_equal(carried[:2, :2], p[:2, :2]) and np.array_equal(carried[2:, 2:],
                                                                         p[2:, 2:])
    assert not carried[:2, 2:].any() and not carried[2:, :2].any()
    assert not carried_covariance(None).any()


@lru_cache(maxsize=None)
def t_star(step: float) -> float:
    return float(minimum_time_manoeuvre(MODEL, MODEL.actuator, step).T)


def dive(sigmas: float) -> tuple[float, str | None]:
    """mpc with the narrow band + hgo_full (depth only) under the sensor noise, 10 m step on
    remus_thesis with its fin, 60 s lockstep: (settling / T*, why the vehicle was lost)."""
    run = run_core_loop(60.0, sim={'actuator': 'profile', 'vehicle_profile': PROFILE.name,
                                   'initial_state': [0.0, 0.0, 0.0, 0.0], **NOISE},
                        observer={'observer': 'hgo_full', 'vehicle_profile': PROFILE.name},
                        controller={'controller': 'mpc', 'actuator': 'profile',
                                    'vehicle_profile': PROFILE.name, 'mpc.time_limit': 0.0,
                                    'mpc.recoverable_margin': FAST_BAND['recoverable_margin'],
                                    'mpc.recoverable_sigmas': sigmas,
                                    'reference.type': 'constant', 'reference.depth': 10.0})
    stamps, x = run.truth.arrays()
    return settling_time(stamps * 1e-9, x[:, 0], 10.0) / t_star(10.0), run.vehicle_lost


def test_a_noisy_estimate_keeps_the_vehicle_only_with_the_tightening() -> None:
    """Measured: with 2 sigma the 10 m dive settles in 1.133 T*; without the tightening (the
    band at the same 0.25) the vehicle is lost (pitch past 180 deg)."""
    ratio, lost = dive(2.0)
    assert lost is None and ratio < 1.25
    _, lost = dive(0.0)
    assert lost is not None


@pytest.mark.parametrize('doubt, recovers', [(0.0, False), (0.1, True)])
def test_the_envelope_takes_the_estimates_error_off_the_margin(doubt: float,
                                                               recovers: bool) -> None:
    """A margin of 0.35, above the envelope's 0.3: kept by a law without a band of its own
    unless the estimate's error along the mode (envelope.recoverable_sigmas = 1 standard
    deviation, here 0.1 of the half-width) takes it below; /diagnostics shows the doubt."""
    law = RecordingLaw(None)
    sup = supervisor(law)
    sup.on_state(at_margin(0.9), 0, 0)
    sup.fin_estimate, sup.held_command = 0.0, 0.0
    sigma = doubt * REGION.bound_at(0.0)
    p = sigma ** 2 * np.outer(REGION.left_eigenvector, REGION.left_eigenvector)
    decision = sup.on_state(at_margin(0.35), PERIOD_NS, PERIOD_NS, p)
    assert sup.margin == pytest.approx(0.35, abs=0.02)
    assert sup.margin_doubt == pytest.approx(doubt, abs=0.01)
    assert sup.recovering is recovers and (decision.command.value != 0.01) is recovers
    assert sup.status().values['recoverable_margin_doubt'] == f'{sup.margin_doubt:.4f}'
    if recovers:
        assert f'less {sup.margin_doubt:.4f} for the estimate' in sup.status().message
        (event,) = decision.events
        assert f'less {sup.margin_doubt:.3f} for the estimate\'s error) < 0.3' in event.text
