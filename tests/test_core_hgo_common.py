"""What the high-gain observers share (auv_observer_node/observers/hgo_common.py): the
matched-pole gain, the parameter checks, the registry defaults at every node rate, and the
closed-loop helper the hgo tests use (true plant, 100 Hz, 1 ms RK4, LQR of thesis 3.28-3.37)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.linalg

from auv_controller_node.laws import make_law
from auv_model import Measurement
from auv_model.reference import Reference
from auv_observer_node.observers import (OBSERVERS, ObserverConfigError, default_parameters,
                                         make_observer)
from auv_observer_node.observers.base import StateObserver
from auv_observer_node.observers.hgo_common import DESIGNED_EPS, EPS_MIN, matched_gain
from auv_sim_node.plant import PlantConfig, PlantSimulator

PERIOD = 0.01                      # s, the node's default rate (100 Hz)
PROFILES = ('remus_thesis', 'remus_min_phase')
HGO = ('hgo_reduced', 'hgo_full')


def depth_rate(x: np.ndarray, u: float) -> np.ndarray:
    """xi2 = Lf h = w cos(theta) - u sin(theta) (thesis 4.12) of states x (n, 4)."""
    return x[:, 2] * np.cos(x[:, 1]) - u * np.sin(x[:, 1])


@dataclass(frozen=True)
class Trace:
    """Samples after each update: true state, saturated estimate, internal observer state."""

    x: np.ndarray
    estimate: np.ndarray
    internal: np.ndarray

    def error(self) -> np.ndarray:
        return np.abs(self.x - self.estimate)

    @staticmethod
    def index(seconds: float) -> int:
        return round(seconds / PERIOD)


def sensors(observer: StateObserver, plant: PlantSimulator) -> Measurement:
    """What the runner hands the observer: no imu values (NaN) unless it uses the imu."""
    m = plant.measure()
    return m if observer.uses_imu else Measurement(m.depth, math.nan, math.nan)


def closed_loop(observer: StateObserver, x0: tuple[float, ...],
                initial_estimate: list[float] | None, seconds: float,
                feedback: str = 'estimate', config: PlantConfig | None = None) -> Trace:
    """The true plant (PlantSimulator, RK4 1 ms, command held over each 10 ms period) under
    the LQR (Q = I, R = 1) of the observer's vehicle, fed the observer's estimate
    (feedback='estimate') or the true state ('true')."""
    law = make_law('lqr', observer.model)
    plant = PlantSimulator(observer.model, x0, config or PlantConfig())
    observer.reset(sensors(observer, plant),
                   None if initial_estimate is None else np.array(initial_estimate, float))
    xs, estimates, internals = [], [], []
    for _ in range(round(seconds / PERIOD)):
        x = np.array(plant.state)
        d = law.command(observer.estimate() if feedback == 'estimate' else x, Reference(0.0))
        plant.advance(PERIOD, d)
        observer.update(sensors(observer, plant), d, PERIOD)
        xs.append(np.array(plant.state))
        estimates.append(observer.estimate())
        internals.append(observer.observer_state())
    return Trace(np.array(xs), np.array(estimates), np.array(internals))


# --- tests ----------------------------------------------------------------------------------

@pytest.mark.parametrize('poles', [[-3.0, -5.0, -7.0, -11.0], [-20.0, -20.0, -20.0, -20.0],
                                   [-4.0 + 3.0j, -4.0 - 3.0j, -9.0, -30.0]])
def test_matched_gain_places_the_sampled_poles(thesis_ab, poles: list[complex]) -> None:
    """eig((I - L C) Phi) = exp(p dt) on the sampled linearised plant (thesis 3.6, which is
    unstable and non-minimum phase); compared as characteristic polynomials, which are well
    conditioned where repeated eigenvalues are not."""
    a, _ = thesis_ab
    phi = scipy.linalg.expm(a * PERIOD)
    c = np.array([[1.0, 0.0, 0.0, 0.0]])
    gain = matched_gain(phi, c, np.array(poles), PERIOD)
    error_map = (np.eye(4) - np.outer(gain, c)) @ phi
    np.testing.assert_allclose(np.poly(error_map), np.real(np.poly(np.exp(np.array(poles)
                                                                          * PERIOD))),
                               atol=1e-9)


@pytest.mark.parametrize('name', HGO)
def test_defaults_build_at_every_node_rate(any_model, name: str) -> None:
    """The node builds every observer with its defaults at startup (publish_rate 1..2000 Hz):
    the implemented one-step map (central differences of update() at the origin) is stable
    and equals the designed (I - L C) Phi, whose spectral radius is max |exp(p dt)|."""
    assert name in OBSERVERS
    for rate in (1.0, 10.0, 100.0, 2000.0):
        observer = make_observer(name, any_model, 1.0 / rate)
        dt = 1.0 / rate
        design = (np.eye(observer.state_size)
                  - np.outer(observer.gain(dt), observer._output_row())) \
            @ observer.linear_prediction(dt)
        implemented = observer.one_step_jacobian(dt)
        assert np.linalg.norm(implemented - design) <= 1e-9 * np.linalg.norm(design)
        exact = float(np.max(np.abs(np.exp(observer.continuous_poles * dt))))
        assert np.max(np.abs(np.linalg.eigvals(design))) < 1.0      # not the node's own check
        assert abs(observer.spectral_radius - exact) < 2e-3, (rate, exact)
    assert set(default_parameters(name)) == {spec.name for spec in OBSERVERS[name].parameters}


@pytest.mark.parametrize('name', HGO)
def test_every_eps_in_range_is_stable_at_100_hz(thesis_model, name: str) -> None:
    """Stable for eps from the smallest given (EPS_MIN, 1e-4) to the ParamSpec maximum (1)
    at 100 Hz, the thesis's 0.001..0.05 and the designed one (the ParamSpec minimum 0)
    included: no eps in the range has to be refused."""
    spec = next(s for s in OBSERVERS[name].parameters if s.name == 'eps')
    assert spec.minimum == DESIGNED_EPS
    for eps in (EPS_MIN, spec.minimum, 0.001, 0.005, 0.05, spec.maximum):
        observer = make_observer(name, thesis_model, PERIOD, {'eps': eps})
        design = (np.eye(observer.state_size)
                  - np.outer(observer.gain(PERIOD), observer._output_row())) \
            @ observer.linear_prediction(PERIOD)
        assert np.max(np.abs(np.linalg.eigvals(design))) < 1.0
    with pytest.raises(ObserverConfigError, match='sample period'):
        make_observer(name, thesis_model, 0.0)
