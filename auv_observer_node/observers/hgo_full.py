"""hgo_full: the full-order high-gain observer of thesis 4.97 in the normal-form coordinates
s = [eta1, eta2, xi1, xi2] of 4.11, from depth alone.

The model part of 4.97 is the normal form 4.22 (integrated in the original coordinates, which
is the same flow: x = T^-1(s), RK4 on thesis 3.2, s = T(x)). The output injection is not the
printed one. 4.97 injects a1/eps into eta1', a2/eps^2 into eta2', a3/eps^3 into xi1' and
a4/eps^4 into xi2'; the characteristic polynomial of that error system is not
s^4 + alpha1 s^3 + ... + alpha4, and as eps -> 0 two of its roots tend to the zero dynamics
(eta is reached only through xi2' = ...), which are unstable on the chapter-3 vehicle: on
remus_thesis the printed structure is unstable for every eps (see the tests). Here the gain
is placed on the linearised normal form at the origin so that the error dynamics have exactly
the characteristic polynomial s^4 + alpha1 s^3 + alpha2 s^2 + alpha3 s + alpha4,
alpha_i = a_i / eps^i (poles = roots of the a-polynomial / eps), on any observable vehicle;
sampled with matched poles (hgo_common).
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from auv_model.model import DivingPlaneModel, Measurement
from auv_model.normal_form import from_normal_form, to_normal_form
from auv_model.params import ParamSpec, ParamValue
from auv_observer_node.observers.base import ObserverConfigError
from auv_observer_node.observers.hgo_common import (SampledHighGainObserver, check_array,
                                                    check_eps, hurwitz_roots)


class FullHighGainObserver(SampledHighGainObserver):
    name = 'hgo_full'
    summary = ('full-order high-gain observer in normal-form coordinates (thesis 4.97), '
               'depth only, error polynomial s^4 + a1/eps s^3 + ... + a4/eps^4')
    parameters = (
        ParamSpec('eps', 'double', 0.1,
                  'high-gain parameter eps (s): alpha_i = a_i / eps^i, observer poles = '
                  'roots(a) / eps (thesis 4.97)', minimum=1e-4, maximum=1.0),
        ParamSpec('coefficients', 'double_array', [4.0, 6.0, 4.0, 1.0],
                  'a1..a4 of s^4 + a1 s^3 + a2 s^2 + a3 s + a4, must be Hurwitz (the thesis\'s '
                  '1, 2, 3, 4 are not); default (s + 1)^4'),
        ParamSpec('saturation', 'double_array', [1000.0, 1.2, 5.0, 3.0],
                  'bounds on |depth| (m), |pitch| (rad, < pi/2), |heave velocity| (m/s), '
                  '|pitch rate| (rad/s) of the estimate the controller sees, against peaking '
                  '(thesis 4.8)'),
    )
    uses_imu = False
    state_size = 4
    output_index = 2

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue],
                 sample_period: float) -> None:
        super().__init__(model, params, sample_period)
        self.eps = check_eps(self.name, params['eps'])
        self.coefficients = check_array(self.name, 'coefficients', params['coefficients'],
                                        ('a1', 'a2', 'a3', 'a4'))
        self.a_roots = hurwitz_roots(self.name, 'coefficients', self.coefficients)
        self.alpha = self.coefficients / self.eps ** np.arange(1, 5)
        self.bounds = check_array(self.name, 'saturation', params['saturation'],
                                  ('depth m', 'pitch rad', 'heave velocity m/s',
                                   'pitch rate rad/s'))
        if self.bounds[1] >= math.pi / 2.0:
            raise ObserverConfigError(f'{self.name}.saturation: the pitch bound '
                                      f'{self.bounds[1]:g} rad must be < pi/2 (T^-1, 4.15, '
                                      'divides by cos(pitch))')
        self._poles = self.a_roots / self.eps
        a, _ = model.linearize()
        # dT/dx at the origin (4.11): eta1 = x2, eta2 = x3/B31 - x4/B41, xi1 = x1,
        # xi2 = x3 - u x2 (linearised).
        t = np.array([[0.0, 1.0, 0.0, 0.0],
                      [0.0, 0.0, 1.0 / model.B31, -1.0 / model.B41],
                      [1.0, 0.0, 0.0, 0.0],
                      [0.0, -model.u, 1.0, 0.0]])
        self._from_x, self._to_x = t, np.linalg.inv(t)
        self._measured_to_x = np.zeros((4, 2))
        self.normal_form_matrix = t @ a @ self._to_x
        self.spectral_radius = self.check_discretisation(sample_period)
        self._state = np.zeros(4)
        self._measurement = Measurement(0.0, 0.0, 0.0)

    @property
    def continuous_poles(self) -> np.ndarray:
        return self._poles

    def continuous_gain(self) -> np.ndarray:
        """L with char(A_nf - L C) = s^4 + alpha1 s^3 + ... + alpha4 (Ackermann, dual), the
        continuous observer this one samples."""
        a, c = self.normal_form_matrix, self._output_row()
        obs = np.vstack([c @ np.linalg.matrix_power(a, k) for k in range(4)])
        polynomial = np.zeros((4, 4))
        for coefficient in np.concatenate([[1.0], self.alpha]):
            polynomial = polynomial @ a + coefficient * np.eye(4)
        return polynomial @ np.linalg.solve(obs, np.eye(4)[:, -1])

    def _saturated(self, state: np.ndarray, measurement: Measurement) -> np.ndarray:
        eta = np.array([np.clip(state[0], -self.bounds[1], self.bounds[1]), state[1]])
        x = from_normal_form(self.model, eta, state[2:])
        return np.clip(x, -self.bounds, self.bounds)

    def _within_bounds(self, state: np.ndarray) -> bool:
        if abs(state[0]) > self.bounds[1]:
            return False
        x = from_normal_form(self.model, state[:2], state[2:])
        return bool(np.all(np.abs(x) <= self.bounds))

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
        roots = ', '.join(f'{p.real:.4g}{p.imag:+.3g}j' for p in self._poles)
        return (f'{self.name}: eps = {self.eps:g}, a = {self.coefficients.tolist()}, poles '
                f'{roots} 1/s; sampled gain L = {np.array2string(gain, precision=4)}, '
                f'spectral radius {self.spectral_radius:.3g}; saturation '
                f'{self.bounds.tolist()}')
