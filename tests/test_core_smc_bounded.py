"""full_state_smc at the fin limit (issue 10): a sliding-mode law there too, not pole placement.

With the real fin the law is d = sat(d_eq - F e_g - k sat(S^T e_g / eps) / (S^T B), +-D) on the
governed error e_g of laws.bounded (BoundedStateFeedback.governed_error). Inside the boundary
layer (|S^T e_g| <= eps) that is the boundary-layer gain F + (k/eps) S^T / (S^T B) in the
saturated successive-loop form, which with the default poles (-k/eps = -2 completing [-1, -3,
-4]) is pole_placement's gain: there the two laws are equal by design. Outside the layer the
switching term acts and the commands differ. ROS-free; the law fed the true state
(bounded.simulate_step, 100 Hz hold, 1 ms RK4, the profile's fin)."""

from __future__ import annotations

import numpy as np
import pytest

from auv_controller_node.laws import make_law
from auv_controller_node.laws.bounded import simulate_step
from auv_model import DivingPlaneModel, load_profile
from auv_model.reference import Reference

STEP = 10.0


@pytest.fixture(scope='module')
def laws() -> tuple[DivingPlaneModel, object, object]:
    model = DivingPlaneModel.from_profile(load_profile('remus_thesis'))
    return model, make_law('full_state_smc', model), make_law('pole_placement', model)


def states_along_a_step(model: DivingPlaneModel, law) -> np.ndarray:
    """The states the SMC visits on a 10 m step, every 10 ms sample for 30 s (recorded from
    its own closed loop)."""
    visited: list[np.ndarray] = []

    def recording(x: np.ndarray, reference: Reference) -> float:
        visited.append(np.array(x))
        return law.command(x, reference)

    simulate_step(recording, model, STEP, duration=30.0, hold=30.0)
    return np.array(visited)


def test_the_boundary_layer_gain_is_pole_placements_gain_with_the_defaults(laws) -> None:
    """The design behind the equality: the same poles [-1, -2, -3, -4], single input."""
    _, smc, pole_placement = laws
    np.testing.assert_allclose(smc.boundary_layer_gain(), pole_placement.gain, rtol=1e-9)


def test_the_smc_equals_pole_placement_inside_the_layer_and_differs_outside(laws) -> None:
    model, smc, pole_placement = laws
    reference = Reference(STEP)
    inside, outside = [], []
    for x in states_along_a_step(model, smc):
        error, _ = smc.bounded.governed_error(x, reference)
        sigma = float(smc.surface @ error)
        pair = (smc.command(x, reference), pole_placement.command(x, reference))
        (inside if abs(sigma) < smc.eps else outside).append(pair)
    inside_arr, outside_arr = np.array(inside), np.array(outside)
    # Measured: 2917 of the 3000 samples inside the layer (there at most 5.6e-15 rad apart,
    # rounding), 83 outside.
    assert len(inside) > 1000 and len(outside) > 40
    np.testing.assert_allclose(inside_arr[:, 0], inside_arr[:, 1], rtol=0.0, atol=1e-12)
    # Outside, the switching term acts (measured: up to 0.273 rad apart).
    assert np.max(np.abs(outside_arr[:, 0] - outside_arr[:, 1])) > 0.1
    assert np.max(np.abs(outside_arr)) <= model.actuator.angle_limit


def test_the_smc_step_response_is_its_own(laws) -> None:
    """The 10 m step settles with the real fin, differently from pole placement (measured:
    17.96 s against 17.65 s, peak pitch 0.513 against 0.565 rad)."""
    model, smc, pole_placement = laws
    own = simulate_step(smc.command, model, STEP)
    linear = simulate_step(pole_placement.command, model, STEP)
    assert own.settled and linear.settled
    assert own.settling_time != linear.settling_time
    assert own.peak_pitch < linear.peak_pitch - 0.02
