"""hgo_full: the full-order high-gain observer of thesis 4.97 in the normal-form coordinates
s = [eta1, eta2, xi1, xi2] of 4.11, from depth alone.

Model part: the normal form 4.22, integrated as the same flow in the original coordinates
(x = T^-1(s) by 4.13-4.16, RK4 on thesis 3.2, s = T(x)), which avoids the C1..C15 errata.

Output injection: not the printed one. 4.97 injects a1/eps into eta1', a2/eps^2 into eta2',
a3/eps^3 into xi1' and a4/eps^4 into xi2'. Linearised at the origin, the characteristic
polynomial of that error system is not s^4 + alpha1 s^3 + ... + alpha4: as eps -> 0 two
roots go to -inf with xi and the other two tend to the zero dynamics (eta is reached only
through xi2'). On remus_thesis (zero dynamics +10.80, -2.16) the printed structure is
unstable for every eps; on remus_min_phase it is stable but eta converges only at the
zero-dynamics rate (-0.92 1/s). Here L is placed (Ackermann) on the normal form linearised
at the origin, so that the error dynamics have exactly s^4 + alpha1 s^3 + alpha2 s^2 +
alpha3 s + alpha4, alpha_i = a_i / eps^i (poles roots(a) / eps), on any observable vehicle,
and sampled with matched poles (hgo_common).

eps: with the default 0.05 (poles -20 1/s, 7x the fastest LQR pole) the error converged in
all 64 trials from random errors up to [0.5 m, 0.3 rad, 0.3 m/s, 0.3 rad/s] (both profiles,
LQR on the estimate and on the true state; likewise for 0.03..0.06). With smaller eps the
gains into eta grow as 1/eps^4 (|L| ~ 1e6 at 0.001) and convergence becomes local: at
eps = 0.01 and 0.005, 1 to 6 of 16 such trials per case did not converge. Depth noise is
amplified accordingly: per 1 cm of depth noise the pitch estimate has a standard deviation of
1.6 rad at eps = 0.05, 0.14 rad at 0.1, 0.02 rad at 0.2 (steady state, linearised).
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from auv_model.design import ackermann_polynomial
from auv_model.model import DivingPlaneModel, Measurement
from auv_model.normal_form import from_normal_form, to_normal_form
from auv_model.params import ParamSpec, ParamValue
from auv_observer_node.observers.base import ObserverConfigError
from auv_observer_node.observers.hgo_common import (DESIGNED_EPS, SampledHighGainObserver,
                                                    hgo_noise_parameter, hurwitz_roots)
from auv_model.sensors import DEPTH_NOISE_STD


# The thesis's eps for the full-order HGO (its Figures 4.14/4.15; the default before the
# designed eps): exact, noise-free outputs.
THESIS_EPS = 0.05


class FullHighGainObserver(SampledHighGainObserver):
    name = 'hgo_full'
    summary = ('full-order high-gain observer in normal-form coordinates (thesis 4.97), '
               'depth only, error polynomial s^4 + a1/eps s^3 + ... + a4/eps^4')
    parameters = (
        ParamSpec('eps', 'double', DESIGNED_EPS,
                  'high-gain parameter eps (s): alpha_i = a_i / eps^i, observer poles = '
                  'roots(a) / eps (thesis 4.97); below ~0.03 convergence is only local and '
                  'depth noise is amplified ~1/eps^3 into pitch; 0: designed from the model and '
                  'depth_noise_std (least steady-state heave error, poles at least as fast as '
                  'the vehicle; docs/observers.md); else >= 1e-4', minimum=0.0, maximum=1.0),
        ParamSpec('coefficients', 'double_array', [4.0, 6.0, 4.0, 1.0],
                  'a1..a4 of s^4 + a1 s^3 + a2 s^2 + a3 s + a4, each in [0, 1e6], must be '
                  'Hurwitz (the thesis\'s 1, 2, 3, 4 are not); default (s + 1)^4',
                  minimum=0.0, maximum=1e6, length=4),
        ParamSpec('saturation', 'double_array', [1000.0, 1.0, 2.0, 2.0],
                  'bounds on |depth| (m), |pitch| (rad, < pi/2), |heave velocity| (m/s), '
                  '|pitch rate| (rad/s) of the estimate the controller sees, against peaking '
                  '(thesis 4.8)', minimum=1e-6, length=4),
        hgo_noise_parameter('depth', DEPTH_NOISE_STD),
    )
    uses_imu = False
    state_size = 4
    output_index = 2

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue],
                 sample_period: float) -> None:
        super().__init__(model, params, sample_period)
        self.coefficients = np.asarray(params['coefficients'], dtype=float)
        self.a_roots = hurwitz_roots(self.name, 'coefficients', self.coefficients)
        self.bounds = np.asarray(params['saturation'], dtype=float)
        if self.bounds[1] >= math.pi / 2.0:
            raise ObserverConfigError(f'{self.name}.saturation: the pitch bound '
                                      f'{self.bounds[1]:g} rad must be < pi/2 (T^-1, 4.15, '
                                      'divides by cos(pitch))')
        a, _ = model.linearize()
        # dT/dx at the origin (4.11): eta1 = x2, eta2 = x3/B31 - x4/B41, xi1 = x1,
        # xi2 = x3 - u x2 (linearised).
        t = np.array([[0.0, 1.0, 0.0, 0.0],
                      [0.0, 0.0, 1.0 / model.B31, -1.0 / model.B41],
                      [1.0, 0.0, 0.0, 0.0],
                      [0.0, -model.u, 1.0, 0.0]])
        self._from_x, self._to_x = t, np.linalg.inv(t)
        self.eps = self.resolve_eps(self.a_roots)            # the poles roots(a) at eps = 1
        self.alpha = self.coefficients / self.eps ** np.arange(1, 5)
        self._poles = self.a_roots / self.eps
        self.normal_form_matrix = t @ a @ self._to_x
        self.spectral_radius = self.check_discretisation(sample_period)
        self._covariance = self.steady_covariance()
        self._state = np.zeros(4)
        self._measurement = Measurement(0.0, 0.0, 0.0)

    @property
    def continuous_poles(self) -> np.ndarray:
        return self._poles

    def continuous_gain(self) -> np.ndarray:
        """L with char(A_nf - L C) = s^4 + alpha1 s^3 + ... + alpha4 (Ackermann, dual), the
        continuous observer this one samples."""
        return ackermann_polynomial(self.normal_form_matrix.T, self._output_row()[:, None],
                                    np.concatenate([[1.0], self.alpha]))[0]

    def _saturated(self, state: np.ndarray, measurement: Measurement) -> np.ndarray:
        eta = np.array([np.clip(state[0], -self.bounds[1], self.bounds[1]), state[1]])
        x = from_normal_form(self.model, eta, state[2:])
        return np.clip(x, -self.bounds, self.bounds)

    def _within_bounds(self, state: np.ndarray) -> bool:
        if abs(state[0]) > self.bounds[1]:
            return False
        x = from_normal_form(self.model, state[:2], state[2:])
        return bool(np.all(np.abs(x) <= self.bounds))

    def _linear_state(self, state: np.ndarray, measurement: Measurement) -> np.ndarray:
        return self._to_x @ state

    def _coordinates(self, x: np.ndarray) -> np.ndarray:
        eta, xi = to_normal_form(self.model, x)
        return np.concatenate([eta, xi])

    def reset(self, measurement: Measurement, initial_estimate: np.ndarray | None) -> None:
        """From the depth with the other states 0, or from the initial estimate (T, 4.11)."""
        if initial_estimate is None:
            x0 = np.array([measurement.depth, 0.0, 0.0, 0.0])
        else:
            x0 = np.asarray(initial_estimate, dtype=float)
            if x0.shape != (4,) or not np.all(np.isfinite(x0)):
                raise ObserverConfigError(f'{self.name}: initial estimate must be 4 finite '
                                          'numbers [z, theta, w, q]')
        self._measurement = measurement
        self._state = self._coordinates(x0)

    def describe(self) -> str:
        gain = self.gain(self.sample_period)
        return (f'{self.name}: eps = {self.eps:g}, a = {self.coefficients.tolist()}, alpha = '
                f'{np.array2string(self.alpha, precision=4)} (poles roots(a)/eps, slowest '
                f'real part {np.max(self._poles.real):.4g} 1/s); sampled gain L = '
                f'{np.array2string(gain, precision=4)}, spectral radius '
                f'{self.spectral_radius:.3g}; saturation {self.bounds.tolist()}')
