"""luenberger: full-order observer on the linearised model, y = depth (thesis 3.21-3.23),
discretised exactly (zero-order hold on u and y over the sample period).

Error covariance: with y_(k+1) = z_(k+1) + v_(k+1) and the plant the linear model with the
same held input, e = x - x_hat obeys e_(k+1) = Phi e_k - Gamma_y v_(k+1) (Phi, Gamma_y of the
nominal period); covariance() is its steady state for v ~ N(0, depth_noise_std^2)
(base.steady_error_covariance). Not in it: the plant's nonlinearity and the O(dt^2) mismatch
of holding the end-of-interval depth (docs/observers.md)."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from auv_model.design import (FASTEST_POLE, DesignError, all_finite, is_hurwitz,
                              luenberger_gain, spectral_radius, zoh_discretize)
from auv_model.model import Batchable, DivingPlaneModel, Measurement
from auv_model.params import ParamSpec, ParamValue
from auv_observer_node.observers.base import (ObserverConfigError, StateObserver,
                                              noise_parameter, steady_error_covariance)
from auv_model.sensors import DEPTH_NOISE_STD
from auv_observer_node.observers.zoh import ZohDiscretization


_JITTER = 0.1      # a sample interval within +-10 % of the period counts as one period
_MAX_CACHED = 64   # discretisations for whole numbers of periods kept besides the nominal one


def zoh_update(phi: np.ndarray, gamma: np.ndarray, x: np.ndarray, command: Batchable,
               depth: Batchable) -> np.ndarray:
    """x_hat_(k+1) = Phi x_hat_k + Gamma [d; y] (thesis 3.21 discretised, module docstring)
    for one estimate x (4,) or a batch (N, 4) with command and depth (N,): the batch as a
    stacked matmul, which gives each row the 1-D product's value bit for bit
    (tests/test_batch_loop.py)."""
    if x.ndim == 1:
        return phi @ x + gamma @ np.array([command, depth])
    inputs = np.stack([command, depth], axis=-1)
    return (np.matmul(phi, x[:, :, None])[:, :, 0]
            + np.matmul(gamma, inputs[:, :, None])[:, :, 0])


class LuenbergerObserver(StateObserver):
    name = 'luenberger'
    summary = 'Luenberger observer, x_hat\' = A x_hat + B d + L (y - C x_hat)'
    parameters = (
        ParamSpec('poles', 'double_array', [-1.5, -2.5, -3.5, -4.5],
                  'observer poles, eig(A - L C) (1/s): 4 real numbers in [-1000, 0) (thesis '
                  '3.6.1); refused unless the computed A - L C is Hurwitz and its discretisation '
                  'at the node rate has spectral radius < 1', minimum=FASTEST_POLE, length=4),
        noise_parameter('depth', DEPTH_NOISE_STD),
    )

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue],
                 sample_period: float) -> None:
        super().__init__(model, params, sample_period)
        a, b = model.linearize()
        c = model.C
        try:
            self.gain = luenberger_gain(a, c, params['poles'])
        except DesignError as exc:
            raise ObserverConfigError(f'luenberger.poles: {exc}') from exc
        self._error_matrix = a - self.gain @ c
        # Inputs [d, y] enter x_hat' = (A - L C) x_hat + [B L] [d; y].
        self._input_matrix = np.hstack([b, self.gain])
        self._period_ns = round(sample_period * 1e9)
        self._discrete: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._off_period = ZohDiscretization(self._error_matrix, self._input_matrix)
        phi, gamma = self._discretization(sample_period)
        radius = spectral_radius(phi) if all_finite(gamma) else math.inf
        if not is_hurwitz(self._error_matrix) or radius >= 1.0:
            raise ObserverConfigError(
                f'luenberger.poles {list(params["poles"])} give a discrete observer with '
                f'spectral radius {radius:.4f} >= 1 at {1.0 / sample_period:g} Hz')
        self._covariance = self.steady_covariance(phi, gamma)
        self._x = np.zeros(4)

    def steady_covariance(self, phi: np.ndarray, gamma: np.ndarray) -> np.ndarray | None:
        """P = Phi P Phi^T + Gamma_y sigma^2 Gamma_y^T (module docstring), Gamma_y the depth
        column of Gamma: the noise of the depth that ends the interval."""
        return steady_error_covariance(phi, np.zeros((4, 1)), -gamma[:, 1:2], np.eye(4),
                                       np.zeros((4, 1)),
                                       np.array([self.params['depth_noise_std'] ** 2]))

    def _discretization(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gamma) over dt. A whole number of periods (to the ns: every interval of a
        lockstep run) by expm, cached by the interval in ns, the nominal period's pair kept
        for good; any other interval (real time: a late or early sample) from the
        eigendecomposition computed once (zoh.py: the same to rounding, ~4x cheaper than an
        expm; expm if ill-conditioned)."""
        key = round(dt * 1e9)
        cached = self._discrete.get(key)
        if cached is not None:
            return cached
        if self._period_ns > 0 and key % self._period_ns != 0:
            return self._off_period(dt)
        if len(self._discrete) > _MAX_CACHED:
            nominal = self._discrete[self._period_ns]
            self._discrete.clear()
            self._discrete[self._period_ns] = nominal
        self._discrete[key] = zoh_discretize(self._error_matrix, self._input_matrix, dt)
        return self._discrete[key]

    def reset(self, measurement: Measurement, initial_estimate: np.ndarray | None) -> None:
        if initial_estimate is None:
            self._x = np.array([measurement.depth, 0.0, 0.0, 0.0])
        else:
            self._x = np.array(initial_estimate, dtype=float)

    def update(self, measurement: Measurement, command: float, dt: float) -> None:
        # d is the command held over the interval; y is held at the newest depth, the sample
        # that ends the interval (its stamp is the estimate's stamp). Phi does not depend on
        # which samples are held, so stability is that of exp((A - L C) dt).
        phi, gamma = self.discretization(dt)
        self._x = zoh_update(phi, gamma, self._x, command, measurement.depth)

    def discretization(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gamma) of the update over dt (s), as `update` uses them (auv_tools.batch_loop
        takes the lockstep period's for a batch of runs)."""
        if abs(dt - self.sample_period) <= _JITTER * self.sample_period:
            # Real-time stamps jitter around the period, but the sim integrates exactly one
            # period per sample: use the nominal discretisation (and do not compute an expm
            # per sample for jitter).
            dt = self.sample_period
        return self._discretization(dt)

    def estimate(self) -> np.ndarray:
        return self._x.copy()

    def covariance(self) -> np.ndarray | None:
        """The steady-state error covariance at the nominal period (module docstring); None
        where it cannot be computed reliably (base.steady_error_covariance)."""
        return None if self._covariance is None else self._covariance.copy()

    def describe(self) -> str:
        return (f'luenberger: L = {np.array2string(self.gain[:, 0], precision=4)}, '
                f'poles {list(self.params["poles"])}')
