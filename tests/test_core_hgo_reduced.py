"""hgo_reduced: the reduced-order high-gain observer of thesis 4.94/4.95 on the true plant at
100 Hz, the output-feedback LQR loop it closes, peaking and its saturation, and why the
output is not held (ZOH) between samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_controller_node.laws import make_law
from auv_model import Measurement
from auv_model.design import zoh_discretize
from auv_model.normal_form import lie_derivatives
from auv_model.reference import Reference
from auv_observer_node.observers import ObserverConfigError, make_observer
from auv_sim_node.plant import PlantConfig, PlantSimulator
from test_core_hgo_common import PERIOD, Trace, closed_loop, depth_rate

X0 = (1.0, 0.0, 0.0, 0.0)               # 1 m below the reference, at rest
WRONG = [0.9, 0.0, 0.2, 0.0]            # estimate 0.1 m shallow, heave 0.2 m/s


def test_gains_poles_and_parameters(thesis_model) -> None:
    """h1 = 2/eps, h2 = 1/eps^2 (4.95): both poles at -1/eps; sampled at exp(-dt/eps); at the
    thesis's eps 0.005 (the default, 0, is designed for the noise: test_core_hgo_noise.py)."""
    observer = make_observer('hgo_reduced', thesis_model, PERIOD, {'eps': 0.005})
    assert observer.uses_imu
    assert observer.eps == 0.005
    assert (observer.h1, observer.h2) == (400.0, 40000.0)
    np.testing.assert_allclose(observer.continuous_poles, [-200.0, -200.0])
    assert observer.spectral_radius == pytest.approx(math.exp(-2.0), abs=1e-6)
    np.testing.assert_array_equal(observer.bounds, [1000.0, 5.0])
    assert 'h1 = 400' in observer.describe()


@pytest.mark.parametrize('params, match', [
    ({'eps': 5e-5}, r'hgo_reduced\.eps = 5e-05: give eps >= 0\.0001 s'),
    ({'eps': -0.005}, r'hgo_reduced\.eps'),
    ({'eps': math.nan}, r'hgo_reduced\.eps'),
    ({'saturation': [1000.0]},
     r'hgo_reduced\.saturation .*list of 2 finite numbers, each >= 1e-06'),
    ({'saturation': [1000.0, 0.0]}, r'hgo_reduced\.saturation'),
])
def test_rejects_unusable_parameters(thesis_model, params: dict, match: str) -> None:
    with pytest.raises(ObserverConfigError, match=match):
        make_observer('hgo_reduced', thesis_model, PERIOD, params)


def test_reset_takes_pitch_and_pitch_rate_from_the_imu(thesis_model) -> None:
    observer = make_observer('hgo_reduced', thesis_model, PERIOD)
    observer.reset(Measurement(4.0, 0.1, 0.2), None)
    np.testing.assert_allclose(observer.estimate(), [4.0, 0.1, 0.0, 0.2], atol=1e-15)
    observer.reset(Measurement(4.0, 0.1, 0.2), np.array([3.0, 0.0, 0.3, 0.0]))
    np.testing.assert_allclose(observer.estimate(), [3.0, 0.1, 0.3, 0.2], atol=1e-15)


@pytest.mark.parametrize('eps', [0.005, 0.001])
def test_output_feedback_lqr_converges(thesis_model, eps: float) -> None:
    """LQR on the estimate, plant from 1 m, estimate 0.1 m and 0.2 m/s wrong. Measured: the
    first sample peaks (internal depth rate 7.5 / 9.9 m/s, the estimate's w error 5.0 m/s at
    the clip); after 0.5 s the depth error is 0 and the heave-velocity and depth-rate errors
    are < 5e-14 (eps 0.005) and < 3e-14 (eps 0.001); depth 1.6e-5 m and 1.7e-5 m after 20 s,
    |z| < 2.6e-4 m after 15 s."""
    observer = make_observer('hgo_reduced', thesis_model, PERIOD, {'eps': eps})
    trace = closed_loop(observer, X0, WRONG, 20.0)
    assert np.all(np.isfinite(trace.estimate))
    assert np.max(np.abs(trace.internal[:, 1])) < 50.0   # bounded: peak 7.5 / 9.9 m/s
    settled = slice(Trace.index(0.5), None)
    error = trace.error()[settled]
    assert np.max(error[:, 0]) < 1e-10
    assert np.max(error[:, 2]) < 1e-11
    np.testing.assert_array_equal(error[:, [1, 3]], 0.0)          # measured by the imu
    rate_error = np.abs(depth_rate(trace.x, thesis_model.u) - trace.internal[:, 1])[settled]
    assert np.max(rate_error) < 1e-11
    assert np.max(np.abs(trace.x[Trace.index(15.0):, 0])) < 1e-3


@pytest.mark.parametrize('eps', [0.005, 0.001])
def test_error_stays_bounded_under_input_uncertainty(thesis_model, eps: float) -> None:
    """The plant gets d + U(-0.05, 0.05) rad (thesis 4.5.2), the observer only knows d.
    Measured after 0.5 s: depth error <= 1e-8 m, heave-velocity error <= 3.5e-5 m/s (eps
    0.005) and 2.2e-5 m/s (eps 0.001); the loop still converges (|z| 2.9e-4 m at 20 s)."""
    observer = make_observer('hgo_reduced', thesis_model, PERIOD, {'eps': eps})
    trace = closed_loop(observer, X0, WRONG, 20.0,
                        config=PlantConfig(input_uncertainty=0.05, seed=3))
    error = trace.error()[Trace.index(0.5):]
    assert np.max(error[:, 0]) < 1e-7
    assert np.max(error[:, 2]) < 1e-4
    assert abs(trace.x[-1, 0]) < 1e-3                     # measured 2.9e-4


def test_peaking_is_clipped_in_the_estimate_only(thesis_model) -> None:
    """eps = 0.001, estimate 3 m too deep: the internal depth rate peaks far beyond the 5 m/s
    bound (measured 298 m/s) and the internal depth starts beyond a 2 m bound, while the
    estimate's depth and depth rate stay within [2 m, 5 m/s]; the error still converges
    (measured 2.5e-14 after 0.5 s)."""
    observer = make_observer('hgo_reduced', thesis_model, PERIOD,
                             {'eps': 0.001, 'saturation': [2.0, 5.0]})
    observer.reset(Measurement(1.0, 0.0, 0.0), np.array([4.0, 0.0, 0.0, 0.0]))
    assert observer.observer_state()[0] == 4.0 and observer.estimate()[0] == 2.0
    trace = closed_loop(observer, X0, [4.0, 0.0, 0.0, 0.0], 3.0, feedback='true')
    assert np.max(np.abs(trace.internal[:, 1])) > 100.0
    assert np.max(np.abs(trace.estimate[:, 0])) <= 2.0
    assert np.max(np.abs(depth_rate(trace.estimate, thesis_model.u))) <= 5.0 + 1e-9
    assert np.max(trace.error()[Trace.index(0.5):]) < 1e-10


@pytest.mark.parametrize('eps', [0.005, 0.001])
def test_holding_the_output_loses_the_depth_rate(thesis_model, eps: float) -> None:
    """Why the observer is not the exact ZOH discretisation of 4.94 with y held over the
    interval: the held y is a staircase, which the HGO tracks when eps is not << dt. For a
    ramp y = r t the sampled xi2 is then r (dt/eps)^2 q / (1 - q)^2, q = exp(-dt/eps): 0.724 r
    at eps = 0.005 and 0.0045 r at eps = 0.001 (100 Hz). Simulated on the LQR trajectory
    (v = Lf^2 h + Lg Lf h d held, from the reconstructed state) the median ratio xi2 / z'
    over 1..3 s is 0.7273 and 0.0068; the matched-pole observer's depth rate error is
    2e-16."""
    h1, h2 = 2.0 / eps, 1.0 / eps ** 2
    phi, gamma = zoh_discretize(np.array([[-h1, 1.0], [-h2, 0.0]]),
                                np.array([[h1, 0.0], [h2, 1.0]]), PERIOD)
    q = math.exp(-PERIOD / eps)
    ramp_ratio = (PERIOD / eps) ** 2 * q / (1.0 - q) ** 2
    law = make_law('lqr', thesis_model)
    plant = PlantSimulator(thesis_model, X0, PlantConfig())
    m = plant.measure()
    xi = np.array([m.depth, 0.0])
    observer = make_observer('hgo_reduced', thesis_model, PERIOD, {'eps': eps})
    observer.reset(m, None)
    ratios, errors = [], []
    for k in range(300):
        d = law.command(np.array(plant.state), Reference(0.0))
        w = (xi[1] + thesis_model.u * math.sin(m.pitch)) / math.cos(m.pitch)
        _, lf2_h, lg_lf_h = lie_derivatives(thesis_model,
                                            np.array([xi[0], m.pitch, w, m.pitch_rate]))
        plant.advance(PERIOD, d)
        m = plant.measure()
        xi = phi @ xi + gamma @ np.array([m.depth, lf2_h + lg_lf_h * d])
        observer.update(m, d, PERIOD)
        true_rate = depth_rate(np.array([plant.state]), thesis_model.u)[0]
        if k >= 100 and abs(true_rate) > 0.05:
            ratios.append(xi[1] / true_rate)
            errors.append(abs(observer.observer_state()[1] - true_rate))
    if eps == 0.005:         # the ramp formula holds to 0.5 % (0.7273 against 0.7241)
        assert np.median(ratios) == pytest.approx(ramp_ratio, rel=0.01)
    else:                    # the ramp formula is 50 % off there; what matters is << 1
        assert 0.0 < np.median(ratios) < 0.01
    assert max(errors) < 1e-12
