"""luenberger: full-order observer on the linearised model (thesis 3.21-3.23), discretised
exactly (zero-order hold on u and y over the sample period).

Outputs: with `use_imu` (the default) y = [z, theta, q], the depth sensor and the AHRS the
vehicle carries, the gain L (4 x 3) by eigenstructure assignment on the dual (Kautsky, Nichols
and Van Dooren, method 0: `design.output_injection_gain`); with `use_imu: false` y = z alone,
the thesis's observer (3.21, Ackermann; the thesis campaign's). Measured under the default
sensor noise (docs/observers.md, "Luenberger"): from depth alone the pitch estimate has an RMS
error of 0.66 deg, and pole placement and full_state_smc were lost with it on remus_min_phase;
with the imu 0.024 deg, at the same poles (docs/vehicle_results.md). A sample without a usable
imu reading (none came, or it was not finite) is incorporated with the depth-only gain of the
same poles.

Error covariance: with y_(k+1) = H x_(k+1) + v_(k+1) and the plant the linear model with the
same held input, e = x - x_hat obeys e_(k+1) = Phi e_k - Gamma_y v_(k+1) (Phi, Gamma_y of the
nominal period); covariance() is its steady state for v ~ N(0, diag(noise std)^2)
(base.steady_error_covariance). Not in it: the plant's nonlinearity and the O(dt^2) mismatch
of holding the end-of-interval measurement (docs/observers.md)."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from auv_model.design import (FASTEST_POLE, DesignError, all_finite, is_hurwitz,
                              output_injection_gain, spectral_radius,
                              zoh_discretize)
from auv_model.model import Batchable, DivingPlaneModel, Measurement
from auv_model.params import ParamSpec, ParamValue
from auv_observer_node.observers.base import (NOISE_CHANNELS, ObserverConfigError,
                                              StateObserver, noise_parameter,
                                              steady_error_covariance)
from auv_model.sensors import (DEPTH_NOISE_STD, MEASURED_STATES, PITCH_NOISE_STD,
                               PITCH_RATE_NOISE_STD)
from auv_observer_node.observers.zoh import ZohDiscretization


_JITTER = 0.1      # a sample interval within +-10 % of the period counts as one period
_MAX_CACHED = 64   # discretisations for whole numbers of periods kept besides the nominal one


# The rows of x = [z, theta, w, q] that y measures: depth alone, or with the imu.
DEPTH_ONLY = (0,)
WITH_IMU = MEASURED_STATES


def zoh_update(phi: np.ndarray, gamma: np.ndarray, x: np.ndarray, command: Batchable,
               *outputs: Batchable) -> np.ndarray:
    """x_hat_(k+1) = Phi x_hat_k + Gamma [d; y] (thesis 3.21 discretised, module docstring)
    for one estimate x (4,) or a batch (N, 4) with command and each output of y (N,): the
    batch as a stacked matmul, which gives each row the 1-D product's value bit for bit
    (tests/test_batch_loop.py)."""
    if x.ndim == 1:
        return phi @ x + gamma @ np.array([command, *outputs])
    inputs = np.stack([command, *outputs], axis=-1)
    return (np.matmul(phi, x[:, :, None])[:, :, 0]
            + np.matmul(gamma, inputs[:, :, None])[:, :, 0])


class LuenbergerObserver(StateObserver):
    name = 'luenberger'
    summary = 'Luenberger observer, x_hat\' = A x_hat + B d + L (y - C x_hat)'
    parameters = (
        ParamSpec('poles', 'double_array', [-1.5, -2.5, -3.5, -4.5],
                  'observer poles, eig(A - L C) (1/s): 4 real numbers in [-1000, 0) (thesis '
                  '3.6.1), with use_imu none repeated more than 3 times; refused unless the '
                  'computed A - L C is Hurwitz and its discretisation at the node rate has '
                  'spectral radius < 1', minimum=FASTEST_POLE, length=4),
        ParamSpec('use_imu', 'bool', True,
                  'measure pitch and pitch rate (the imu) besides depth, y = [z, theta, q], '
                  'gain by robust pole placement; false: depth alone, y = z, the thesis\'s '
                  'observer (3.21)'),
        noise_parameter('depth', DEPTH_NOISE_STD),
        noise_parameter('pitch', PITCH_NOISE_STD),
        noise_parameter('pitch_rate', PITCH_RATE_NOISE_STD),
    )

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue],
                 sample_period: float) -> None:
        super().__init__(model, params, sample_period)
        self.uses_imu = bool(params['use_imu'])
        self.outputs = WITH_IMU if self.uses_imu else DEPTH_ONLY
        a, b = model.linearize()
        self._injection = _OutputInjection(a, b, self.outputs, params['poles'], sample_period)
        # A sample without a usable imu reading: the depth-only gain of the same poles.
        self._depth_only = _OutputInjection(a, b, DEPTH_ONLY, params['poles'], sample_period) \
            if self.uses_imu else self._injection
        self.gain = self._injection.gain
        self._covariance = self.steady_covariance(*self._injection.discretization(sample_period))
        self._x = np.zeros(4)

    def steady_covariance(self, phi: np.ndarray, gamma: np.ndarray) -> np.ndarray | None:
        """P = Phi P Phi^T + Gamma_y R Gamma_y^T (module docstring), Gamma_y the output columns
        of Gamma: the noise of the measurement that ends the interval, R = diag(std^2) of the
        measured channels."""
        channels = len(self.outputs)
        variances = [self.params[f'{channel}_noise_std'] ** 2
                     for channel in NOISE_CHANNELS[:channels]]
        return steady_error_covariance(phi, np.zeros((4, channels)), -gamma[:, 1:], np.eye(4),
                                       np.zeros((4, channels)), np.array(variances))

    def reset(self, measurement: Measurement, initial_estimate: np.ndarray | None) -> None:
        """x_hat from `initial_estimate`, or from the measurement: [depth, pitch, 0, pitch
        rate] with a usable imu reading (use_imu), else [depth, 0, 0, 0]."""
        if initial_estimate is not None:
            self._x = np.array(initial_estimate, dtype=float)
        elif self._imu_usable(measurement):
            self._x = np.array([measurement.depth, measurement.pitch, 0.0,
                                measurement.pitch_rate])
        else:
            self._x = np.array([measurement.depth, 0.0, 0.0, 0.0])

    def update(self, measurement: Measurement, command: float, dt: float) -> None:
        # d is the command held over the interval; y is held at the newest measurement, the
        # sample that ends the interval (its stamp is the estimate's stamp). Phi does not
        # depend on which samples are held, so stability is that of exp((A - L C) dt).
        if self._imu_usable(measurement):
            phi, gamma = self.discretization(dt)
            self._x = zoh_update(phi, gamma, self._x, command, measurement.depth,
                                 measurement.pitch, measurement.pitch_rate)
        else:
            phi, gamma = self._depth_only.discretization(dt)
            self._x = zoh_update(phi, gamma, self._x, command, measurement.depth)

    def _imu_usable(self, measurement: Measurement) -> bool:
        return self.uses_imu and math.isfinite(measurement.pitch) \
            and math.isfinite(measurement.pitch_rate)

    def discretization(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gamma) of the update over dt (s) with every output of y, as `update` uses them
        (auv_tools.batch_loop takes the lockstep period's for a batch of runs)."""
        return self._injection.discretization(dt)

    def estimate(self) -> np.ndarray:
        return self._x.copy()

    def covariance(self) -> np.ndarray | None:
        """The steady-state error covariance at the nominal period (module docstring); None
        where it cannot be computed reliably (base.steady_error_covariance)."""
        return None if self._covariance is None else self._covariance.copy()

    def describe(self) -> str:
        measured = 'y = [z, theta, q]' if self.uses_imu else 'y = z'
        return (f'luenberger ({measured}): L = '
                f'{np.array2string(self.gain.ravel(), precision=4)}, '
                f'poles {list(self.params["poles"])}')


class _OutputInjection:
    """x_hat' = (A - L C) x_hat + [B L] [d; y] for the measured rows `outputs` of x, with
    eig(A - L C) = poles, and its zero-order-hold discretisations; ObserverConfigError unless
    the design exists and its discretisation at the sample period is stable."""

    def __init__(self, a: np.ndarray, b: np.ndarray, outputs: tuple[int, ...],
                 poles: ParamValue, sample_period: float) -> None:
        c = np.zeros((len(outputs), 4))
        c[range(len(outputs)), outputs] = 1.0
        try:
            self.gain = output_injection_gain(a, c, poles)
        except DesignError as exc:
            raise ObserverConfigError(f'luenberger.poles: {exc}') from exc
        self.error_matrix = a - self.gain @ c
        # Inputs [d, y] enter x_hat' = (A - L C) x_hat + [B L] [d; y].
        self.input_matrix = np.hstack([b, self.gain])
        self.sample_period = sample_period
        self._period_ns = round(sample_period * 1e9)
        self._discrete: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._off_period = ZohDiscretization(self.error_matrix, self.input_matrix)
        phi, gamma = self.discretization(sample_period)
        radius = spectral_radius(phi) if all_finite(gamma) else math.inf
        if not is_hurwitz(self.error_matrix) or radius >= 1.0:
            raise ObserverConfigError(
                f'luenberger.poles {list(poles)} give a discrete observer with '
                f'spectral radius {radius:.4f} >= 1 at {1.0 / sample_period:g} Hz')

    def discretization(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gamma) over dt (s), as the update uses them."""
        if abs(dt - self.sample_period) <= _JITTER * self.sample_period:
            # Real-time stamps jitter around the period: use the nominal discretisation (and
            # do not compute an expm per sample for jitter).
            dt = self.sample_period
        return self._exact(dt)

    def _exact(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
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
        self._discrete[key] = zoh_discretize(self.error_matrix, self.input_matrix, dt)
        return self._discrete[key]
