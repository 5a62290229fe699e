"""hgo_reduced: the reduced-order high-gain observer of thesis 4.94/4.95 on xi = [z, z'],
with pitch and pitch rate from the imu.

    xi1' = xi2 + h1 (y - xi1)
    xi2' = v   + h2 (y - xi1),      h1 = 2 / eps, h2 = 1 / eps^2   (poles -1/eps, twice)

In the thesis v is the normal form's linearised input (xi2' = v once the feedback-linearising
law is applied). With an arbitrary law that is not so, so here v is the model's own
xi2' = Lf^2 h(x_hat) + Lg Lf h(x_hat) d (4.2.1), evaluated along the model trajectory from
x_hat = [xi1, theta, w(xi2, theta), q] with theta and q measured and d the held command.
The full state follows from xi and the imu: w = (xi2 + u sin theta) / cos theta (4.15).
Sampled-data implementation and saturation: see hgo_common.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from auv_model.model import DivingPlaneModel, Measurement
from auv_model.params import ParamSpec, ParamValue
from auv_observer_node.observers.base import ObserverConfigError
from auv_model.sensors import DEPTH_NOISE_STD, PITCH_NOISE_STD, PITCH_RATE_NOISE_STD
from auv_observer_node.observers.hgo_common import (DESIGNED_EPS, SampledHighGainObserver,
                                                    hgo_noise_parameter)

# |cos(pitch)| used in w = (xi2 + u sin theta) / cos theta is kept >= this (pitch beyond
# ~84 deg): there the depth rate no longer carries the heave velocity.
MIN_COS_PITCH = 0.1
# The thesis's eps for the reduced-order HGO (its Figures 4.11-4.13 run 0.001..0.05; this
# was the default before the designed eps): exact, noise-free outputs.
THESIS_EPS = 0.005


class ReducedHighGainObserver(SampledHighGainObserver):
    name = 'hgo_reduced'
    summary = ('reduced-order high-gain observer of depth and depth rate (thesis 4.94/4.95), '
               'pitch and pitch rate from the imu')
    parameters = (
        ParamSpec('eps', 'double', DESIGNED_EPS,
                  'high-gain parameter eps (s): h1 = 2/eps, h2 = 1/eps^2, observer poles '
                  '-1/eps (thesis 4.95; the thesis uses 0.001..0.05 without noise); 0: designed '
                  'from the model and the *_noise_std parameters (least steady-state heave '
                  'error, poles at least as fast as the vehicle; docs/observers.md); else '
                  '>= 1e-4', minimum=0.0, maximum=1.0),
        ParamSpec('saturation', 'double_array', [1000.0, 5.0],
                  'bounds on |depth| (m) and |depth rate| (m/s) of the estimate the controller '
                  'sees, against peaking (thesis 4.8): 2 numbers > 0', minimum=1e-6,
                  length=2),
        hgo_noise_parameter('depth', DEPTH_NOISE_STD),
        hgo_noise_parameter('pitch', PITCH_NOISE_STD),
        hgo_noise_parameter('pitch_rate', PITCH_RATE_NOISE_STD),
    )
    uses_imu = True
    state_size = 2
    output_index = 0

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue],
                 sample_period: float) -> None:
        super().__init__(model, params, sample_period)
        self.bounds = np.asarray(params['saturation'], dtype=float)
        # xi = [x1, x3 - u x2] linearised at the origin (4.11).
        self._from_x = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, -model.u, 1.0, 0.0]])
        self.eps = self.resolve_eps(np.roots([1.0, 2.0, 1.0]))       # (4.95) at eps = 1
        self.h1, self.h2 = 2.0 / self.eps, 1.0 / self.eps ** 2        # (4.95)
        self._poles = np.roots([1.0, self.h1, self.h2])
        self.spectral_radius = self.check_discretisation(sample_period)
        self._covariance = self.steady_covariance()
        self._state = np.zeros(2)
        self._measurement = Measurement(0.0, 0.0, 0.0)

    @property
    def continuous_poles(self) -> np.ndarray:
        return self._poles

    def _heave(self, xi2: float, pitch: float) -> float:
        """w from xi2 = w cos(theta) - u sin(theta) (4.12/4.15), |cos| guarded."""
        c = math.cos(pitch)
        c = math.copysign(max(abs(c), MIN_COS_PITCH), c)
        return (xi2 + self.model.u * math.sin(pitch)) / c

    def _saturated(self, state: np.ndarray, measurement: Measurement) -> np.ndarray:
        z, xi2 = np.clip(state, -self.bounds, self.bounds)
        pitch = measurement.pitch
        return np.array([z, pitch, self._heave(xi2, pitch), measurement.pitch_rate])

    def _within_bounds(self, state: np.ndarray) -> bool:
        return bool(np.all(np.abs(state) <= self.bounds))

    def _linear_state(self, state: np.ndarray, measurement: Measurement) -> np.ndarray:
        """x = [xi1, theta, xi2 + u theta, q]: 4.15 linearised at the origin."""
        pitch = measurement.pitch
        return np.array([state[0], pitch, state[1] + self.model.u * pitch,
                         measurement.pitch_rate])

    def _coordinates(self, x: np.ndarray) -> np.ndarray:
        return np.array([x[0], x[2] * math.cos(x[1]) - self.model.u * math.sin(x[1])])

    def reset(self, measurement: Measurement, initial_estimate: np.ndarray | None) -> None:
        """xi1 from the depth (or the initial estimate), w = 0 (or the initial estimate's w)
        with the measured pitch; pitch and pitch rate always come from the imu."""
        if initial_estimate is None:
            depth, heave = measurement.depth, 0.0
        else:
            x0 = np.asarray(initial_estimate, dtype=float)
            if x0.shape != (4,) or not np.all(np.isfinite(x0)):
                raise ObserverConfigError(f'{self.name}: initial estimate must be 4 finite '
                                          'numbers [z, theta, w, q]')
            depth, heave = float(x0[0]), float(x0[2])
        self._measurement = measurement
        self._state = self._coordinates(np.array([depth, measurement.pitch, heave, 0.0]))

    def describe(self) -> str:
        gain = self.gain(self.sample_period)
        return (f'{self.name}: eps = {self.eps:g}, h1 = {self.h1:g}, h2 = {self.h2:g} (poles '
                f'-1/eps = {-1.0 / self.eps:g} 1/s); sampled gain L = '
                f'{np.array2string(gain, precision=4)}, spectral radius '
                f'{self.spectral_radius:.3g}; saturation |z| <= {self.bounds[0]:g} m, '
                f'|z\'| <= {self.bounds[1]:g} m/s')
