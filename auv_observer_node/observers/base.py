"""The interface every state observer implements (ROS-free)."""

from __future__ import annotations

import math
import warnings
from abc import ABC, abstractmethod
from typing import ClassVar, Mapping

import numpy as np
import scipy.linalg

from auv_model.model import DivingPlaneModel, Measurement
from auv_model.params import ParamSpec, ParamValue


# The measurement noise channels v = [depth, pitch, pitch rate] of steady_error_covariance.
NOISE_CHANNELS = ('depth', 'pitch', 'pitch_rate')
# Relative residual of the Lyapunov equation and relative negative eigenvalue of P up to which
# steady_error_covariance trusts its solution (measured at the default gains, 1-2000 Hz: relative
# residual at most 7e-15).
COVARIANCE_RESIDUAL = 1e-8
_NOISE_UNITS = {'depth': ('m', 10.0), 'pitch': ('rad', 1.0), 'pitch_rate': ('rad/s', 1.0)}


def rounded_default(value: float) -> float:
    """A default to 2 significant digits (as kalman's and a parameter file show it)."""
    return float(f'{value:.2g}')


def noise_parameter(channel: str, default: float) -> ParamSpec:
    """`<channel>_noise_std`: the white sensor noise a deterministic observer's covariance()
    assumes (it does not change the estimate); 0 allowed (zero covariance)."""
    unit, maximum = _NOISE_UNITS[channel]
    what = channel.replace('_', '-')
    return ParamSpec(f'{channel}_noise_std', 'double', rounded_default(default),
                     f'standard deviation of the {what} measurement ({unit}, white, per sample) '
                     'assumed by the published error covariance (steady state of the '
                     'linearised error dynamics; docs/observers.md); does not change the '
                     'estimate; 0: covariance 0', minimum=0.0, maximum=maximum)


def steady_error_covariance(error_map: np.ndarray, previous_noise: np.ndarray,
                            new_noise: np.ndarray, error_to_state: np.ndarray,
                            noise_to_state: np.ndarray,
                            noise_variance: np.ndarray) -> np.ndarray | None:
    """Steady-state covariance of x - x_hat for the sampled error dynamics

        e_(k+1) = F e_k + G_p v_k + G_n v_(k+1),     x_k - x_hat_k = M e_k + N v_k,

    v_k = the measurement noise (e.g. [depth, pitch, pitch rate]), white, ~ N(0,
    diag(noise_variance)). With the augmented state a_k = [e_k; v_k]: a_(k+1) = [[F, G_p],
    [0, 0]] a_k + [G_n; I] v_(k+1), whose covariance solves the discrete Lyapunov equation
    P_a = F_a P_a F_a^T + G_a R G_a^T; P = [M N] P_a [M N]^T (4 x 4 on [z, theta, w, q]).
    F must have spectral radius < 1. None when the solution cannot be trusted (not finite,
    not positive semidefinite to rounding, or not solving the equation to COVARIANCE_RESIDUAL:
    gains so extreme or a mode so slow that the equation is ill-conditioned)."""
    n, m = error_map.shape[0], len(noise_variance)
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = error_map
    augmented[:n, n:] = previous_noise
    noise_input = np.vstack([new_noise, np.eye(m)])
    driving = noise_input @ np.diag(np.asarray(noise_variance, dtype=float)) @ noise_input.T
    if not np.all(np.isfinite(augmented)) or not np.all(np.isfinite(driving)):
        return None
    try:
        with warnings.catch_warnings():        # an ill-conditioned solve is judged below
            warnings.simplefilter('ignore', scipy.linalg.LinAlgWarning)
            p_augmented = scipy.linalg.solve_discrete_lyapunov(augmented, driving)
    except (np.linalg.LinAlgError, ValueError):
        return None
    p_augmented = 0.5 * (p_augmented + p_augmented.T)
    output = np.hstack([error_to_state, noise_to_state])
    p = output @ p_augmented @ output.T
    p = 0.5 * (p + p.T)
    if not (np.all(np.isfinite(p_augmented)) and np.all(np.isfinite(p))):
        return None
    residual = augmented @ p_augmented @ augmented.T + driving - p_augmented
    scale = np.linalg.norm(p_augmented)
    if np.linalg.norm(residual) > COVARIANCE_RESIDUAL * scale:
        return None
    eigenvalues = np.linalg.eigvalsh(p)
    if eigenvalues.size and eigenvalues.min() < -COVARIANCE_RESIDUAL * max(
            eigenvalues.max(), 0.0):
        return None
    return p


class ObserverConfigError(ValueError):
    """Observer settings that cannot be used; the message says what is valid."""


class StateObserver(ABC):
    """Estimates x = [z, theta, w, q]. make_observer checks every value against `parameters`
    (kind, range, length) before construction; construction designs the gains for the node's
    sample period (a finite number > 0) and raises ObserverConfigError if the result would not
    be stable at that period or a gain would not be finite."""

    name: ClassVar[str]
    summary: ClassVar[str]
    parameters: ClassVar[tuple[ParamSpec, ...]] = ()
    uses_imu: ClassVar[bool] = False

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue],
                 sample_period: float) -> None:
        if isinstance(sample_period, bool) or not (
                isinstance(sample_period, (int, float)) and math.isfinite(sample_period)
                and sample_period > 0.0):
            raise ObserverConfigError(f'{self.name}: sample period {sample_period!r} s must be '
                                      'a finite number > 0')
        self.model = model
        self.params = dict(params)
        self.sample_period = float(sample_period)

    @abstractmethod
    def reset(self, measurement: Measurement, initial_estimate: np.ndarray | None) -> None:
        """Start from `initial_estimate`, or from what the measurement gives if None."""

    @abstractmethod
    def update(self, measurement: Measurement, command: float, dt: float) -> None:
        """Propagate over dt (s) with `command` held since the previous sample, then
        incorporate `measurement` taken at the end of the interval."""

    def prepare(self, dt: float) -> None:
        """Precompute from the current estimate what the next `update` over `dt` needs that
        does not depend on the new measurement or input (off the real-time path: the runner
        calls it after an estimate went out, EstimatorRunner.prepare_next); never changes what
        update computes for that dt. A no-op by default (kalman implements it)."""

    @abstractmethod
    def estimate(self) -> np.ndarray:
        """The current estimate [z, theta, w, q]."""

    def covariance(self) -> np.ndarray | None:
        """The error covariance of the estimate, 4x4 on [z, theta, w, q], if the observer
        computes one (kalman's filter covariance; the steady state of the linearised error
        dynamics under the assumed sensor noise for luenberger, hgo_reduced and hgo_full:
        steady_error_covariance); None otherwise."""
        return None

    def describe(self) -> str:
        return self.name
