"""What the two high-gain observers (thesis 4.94/4.95 and 4.97) share: the Hurwitz check of
the coefficients and their sampled-data implementation (make_observer has checked every
parameter against its ParamSpec).

Sampled-data implementation. A continuous HGO has its error poles at p_i = r_i / eps (r_i the
roots of its coefficient polynomial): -200 to -1000 1/s for the thesis's eps, at or above the
Nyquist rate of a 100 Hz node. The depth is only known at the samples, so a discretisation has
to say what y is between them. Holding y (an exact ZOH of the continuous error dynamics) makes
the observer track a staircase: for eps << dt it settles inside each interval on the held
value and reports a depth rate near zero (measured in tests/test_core_hgo_reduced.py). The
observers therefore use the predictor-corrector form with matched poles:

    predict:  s^- = flow of the vehicle model over dt from the estimate, command held
    correct:  s^+ = s^- + L (y_k - C s^-)

with L placed (Ackermann) so that the linearised error map e^+ = (I - L C) Phi e has the
eigenvalues exp(p_i dt), the images under z = exp(s dt) of the continuous observer's poles.
The prediction has no high gain in it (RK4 on thesis 3.2 with steps <= 1 ms), so the map is
stable for every eps > 0 at any rate; as eps -> 0 it tends to the deadbeat observer (a
finite-difference reconstruction from the last samples).

Error covariance (covariance()). Linearised at the origin, with the true state in the same
coordinates s_t and v = [depth, pitch, pitch rate] noise: the prediction starts from
x_start = Lambda_s s + Lambda_m [pitch, pitch rate] of the previous sample (_linear_state;
Lambda_m = 0 for hgo_full), so e = s_t - s obeys

    e_(k+1) = (I - L C) Phi e_k - (I - L C) from_x Phi_x Lambda_m [v_pitch, v_rate]_k
              - L v_depth,(k+1)
    x - x_hat = Lambda_s e_k - Lambda_m [v_pitch, v_rate]_k

whose steady state for v ~ N(0, diag(noise_std)^2) is base.steady_error_covariance (the
measured pitch and pitch rate passed through: their sensor variance). The prediction is the
vehicle model itself, so with the fin input applied the plant adds no error of its own.

Peaking (thesis 4.8). The internal state s is never saturated: clipping it would change the
designed error dynamics. estimate(), what the controller sees, is s mapped to x and clipped to
the `saturation` bounds. While s lies outside the bounds (a peaking transient) the prediction
uses the model linearised at the origin instead of the nonlinear one: the transient is then
governed by the designed linear error map, and sec/tan of a peaking pitch are never
evaluated. Evaluating the nonlinear model at the clipped estimate instead (a globally bounded
nominal model) was tried: in normal-form coordinates the mismatch it leaves enters below the
top of the observability chain, is amplified by the 1/eps^4-scale gains, and kept hgo_full
from converging from a 0.1 m depth error for eps <= 0.07 (remus_thesis) and eps <= 0.1
(remus_min_phase).

Designed eps (eps = 0, the default; issue 10). The thesis's eps (0.005, 0.05) are for exact
sensors: under the default sensor noise they make the heave-velocity estimate error ~2 m/s
(steady state, linearised) and the vehicle is lost with every law. eps = 0 asks for the eps
that minimises the steady-state variance of the heave-velocity estimate error w - w_hat (the
state an HGO reconstructs by differentiating the depth) with

- the sensor noise of the observer's `*_noise_std` parameters (measurement noise), and
- the model error the suite's `kalman` assumes by default (white noise on w' and q' and a held
  fin error: its Q_d, kalman.KalmanObserver.discretize), entering the true state each
  interval: e gets (I - L C) from_x w_k,

so that a larger eps filters the noise and a smaller one follows the model error (the
Kalman trade-off: more sensor noise, a larger eps), subject to the observer being faster than
the vehicle: its slowest pole |Re(roots(a))| / eps at least the fastest open-loop mode
max |eig(A)| of the linearisation (2.64 1/s, pitch, on both profiles), eps <= eps_speed.
Bounded golden-section search on log eps in [EPS_MIN, eps_speed] (`designed_eps`). With the
default noise: hgo_reduced 0.346, hgo_full 0.378 (= eps_speed); measured in closed loop
(docs/observers.md, "The HGOs under sensor noise"). The thesis campaign sets the thesis's eps.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from typing import Callable, ClassVar, Mapping

import numpy as np

from auv_model.analysis import observability_matrix
from auv_model.design import (all_finite, format_eigenvalues, observer_ackermann,
                              spectral_radius, zoh_discretize)
from auv_model.integrate import rk4_integrate
from auv_model.model import DivingPlaneModel, Measurement
from auv_model.params import ParamSpec, ParamValue
from auv_observer_node.observers.base import (NOISE_CHANNELS, ObserverConfigError,
                                              StateObserver, noise_parameter,
                                              steady_error_covariance)

PREDICTION_STEP = 0.001          # s, largest RK4 step of the model prediction
_GAIN_KEY = 1e-6                 # s, gains are designed for dt rounded to this
# Designs kept (~1 KB each). Real-time intervals jitter around the period, and each distinct
# interval (to _GAIN_KEY) costs a design (expm, rank, Ackermann: 1-2 ms on the suite's VM): 2048
# hold every interval within +-1 ms of the period. Each design depends on its key only, so the
# cache size changes no number.
_MAX_CACHED = 2048


DESIGNED_EPS = 0.0               # the eps parameter's value asking for designed_eps
EPS_MIN = 1e-4                   # s, the smallest eps given or designed
_EPS_TOLERANCE = 2e-2            # relative tolerance of the search on eps (2 %)


def hgo_noise_parameter(channel: str, default: float) -> ParamSpec:
    """base.noise_parameter, saying what it does here too: with eps 0 it sets the designed
    eps as well as the published covariance."""
    spec = noise_parameter(channel, default)
    described = spec.description.replace(
        'does not change the estimate', 'with eps 0 it also sets the designed eps, otherwise '
        'it does not change the estimate')
    return dataclasses.replace(spec, description=described)


def vehicle_speed(model: DivingPlaneModel) -> float:
    """max |eig(A)| (1/s) of the linearisation at the origin: the fastest open-loop mode, the
    speed the observer's slowest pole must at least have (module docstring)."""
    a, _ = model.linearize()
    return float(np.max(np.abs(np.linalg.eigvals(a))))


_MODEL_ERRORS: dict[tuple, np.ndarray] = {}     # model_error_covariance by (model, period)
_DESIGNED: dict[tuple, float] = {}      # designed_eps by (observer, model, period, parameters)


def model_error_covariance(model: DivingPlaneModel, sample_period: float) -> np.ndarray:
    """Q_d (4 x 4) of the model error over one period: the default process noise of the suite's
    kalman (its parameter defaults), by its own Van Loan discretisation at the origin
    (cached per model and period)."""
    from auv_observer_node.observers.kalman import KalmanObserver

    key = (model, float(sample_period))
    if key not in _MODEL_ERRORS:
        defaults = {spec.name: spec.default for spec in KalmanObserver.parameters}
        kalman = KalmanObserver(model, defaults, sample_period)
        _MODEL_ERRORS[key] = kalman.discretize(np.zeros(4), sample_period)[1]
    return _MODEL_ERRORS[key].copy()


def heave_error_variance(observer: 'SampledHighGainObserver', model_error: np.ndarray,
                         poles: np.ndarray | None = None) -> float:
    """Steady-state variance of w - w_hat of `observer` at its period (with the continuous
    `poles` instead of its own, if given) under its sensor noise and the model error Q_d
    (module docstring); inf where it cannot be computed."""
    dt = observer.sample_period
    if poles is None:
        maps, gain = observer.error_maps(dt), observer.gain(dt)
    else:
        maps, gain = observer.error_maps_for(poles, dt)
    error_map, previous, new, to_x, to_state = maps
    values, vectors = np.linalg.eigh(0.5 * (model_error + model_error.T))
    root = vectors * np.sqrt(np.clip(values, 0.0, None))          # Q_d = root root^T
    correction = np.eye(observer.state_size) - np.outer(gain, observer._output_row())
    process = correction @ observer._from_x @ root
    covariance = steady_error_covariance(
        error_map, np.hstack([previous, process]), np.hstack([new, np.zeros_like(process)]),
        to_x, np.hstack([to_state, np.zeros((4, 4))]),
        np.concatenate([observer.noise_variance(), np.ones(4)]))
    return math.inf if covariance is None else float(covariance[2, 2])


def designed_eps(observer: 'SampledHighGainObserver', unit_poles: np.ndarray) -> float:
    """The eps of the module docstring for `observer` (its model, period and noise; poles
    unit_poles / eps, unit_poles = the poles at eps = 1): minimises heave_error_variance over
    [EPS_MIN, eps_speed], eps_speed = min |Re unit_poles| / vehicle_speed(model). Linear
    design only per trial eps (the observer built with the result checks itself)."""
    model = observer.model
    slowest = float(np.min(np.abs(np.real(unit_poles))))
    upper = max(EPS_MIN, slowest / vehicle_speed(model))
    model_error = model_error_covariance(model, observer.sample_period)
    unit = np.asarray(unit_poles)

    def cost(log_eps: float) -> float:
        try:
            variance = heave_error_variance(observer, model_error, unit / math.exp(log_eps))
        except (np.linalg.LinAlgError, ValueError, ArithmeticError):
            return math.inf
        return variance if math.isfinite(variance) else math.inf

    high = math.log(upper)
    if cost(high) <= cost(high - _EPS_TOLERANCE):       # still falling at the speed bound
        return upper
    return _golden_minimum(cost, math.log(EPS_MIN), high)


def _golden_minimum(cost: Callable[[float], float], low: float, high: float) -> float:
    """exp of the minimiser of a unimodal `cost` on [low, high] (log eps) by golden-section
    search to _EPS_TOLERANCE; the better end when the minimum is at a bound."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = low, high
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = cost(c), cost(d)
    while b - a > _EPS_TOLERANCE:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = cost(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = cost(d)
    best = 0.5 * (a + b)
    ends = [(cost(high), high), (cost(best), best)]
    return math.exp(min(ends)[1])


def hurwitz_roots(observer: str, name: str, coefficients: np.ndarray) -> np.ndarray:
    """Roots of s^n + a1 s^(n-1) + ... + an (thesis 4.97); ObserverConfigError unless every
    root is strictly in the left half plane."""
    roots = np.roots(np.concatenate([[1.0], coefficients]))
    if np.any(np.real(roots) >= 0.0):
        raise ObserverConfigError(
            f'{observer}.{name} = {coefficients.tolist()}: s^{len(coefficients)} + '
            f'a1 s^{len(coefficients) - 1} + ... is not Hurwitz, roots '
            f'{format_eigenvalues(roots)}; give '
            'coefficients whose polynomial has every root with real part < 0, e.g. the '
            'binomial [4, 6, 4, 1] of (s + 1)^4')
    return roots


def matched_gain(phi: np.ndarray, c: np.ndarray, poles: np.ndarray, dt: float) -> np.ndarray:
    """L (n,) with eig((I - L C) Phi) = exp(poles dt): Ackermann for the pair (Phi, C Phi),
    L = phi_d(Phi) O^-1 e_n with O = [C Phi; C Phi^2; ...; C Phi^n]."""
    desired = np.real(np.poly(np.exp(np.asarray(poles) * dt)))
    if np.linalg.matrix_rank(observability_matrix(phi, c @ phi)) < phi.shape[0]:
        raise np.linalg.LinAlgError('the sampled linearisation is not observable from depth')
    return observer_ackermann(phi, c @ phi, desired)


def integrate_model(model: DivingPlaneModel, x: np.ndarray, command: float,
                    dt: float) -> np.ndarray:
    """The vehicle model (thesis 3.2) over dt with the command held, RK4 steps <= 1 ms."""
    state = tuple(float(v) for v in x)
    return np.array(rk4_integrate(model.derivatives, state, float(command), dt,
                                  PREDICTION_STEP))


class SampledHighGainObserver(StateObserver, ABC):
    """Predictor-corrector HGO with matched poles (module docstring). A subclass defines the
    internal coordinates s (y = s[output_index]), the continuous poles, the maps between s
    and the saturated estimate x, and their linearisation at the origin (_linear_state,
    s = from_x x)."""

    state_size: ClassVar[int]
    output_index: ClassVar[int]
    _from_x: np.ndarray
    _state: np.ndarray
    _measurement: Measurement
    _covariance: np.ndarray | None

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue],
                 sample_period: float) -> None:
        super().__init__(model, params, sample_period)
        self._a, self._b = model.linearize()
        self._designs: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._trial_prediction: tuple[float, np.ndarray, np.ndarray] | None = None

    # --- subclass interface --------------------------------------------------------------
    @property
    @abstractmethod
    def continuous_poles(self) -> np.ndarray:
        """Poles of the continuous observer's error dynamics (1/s)."""

    @abstractmethod
    def _saturated(self, state: np.ndarray, measurement: Measurement) -> np.ndarray:
        """The estimate x the controller sees for internal state s."""

    @abstractmethod
    def _within_bounds(self, state: np.ndarray) -> bool:
        """True when s maps into the saturation bounds without clipping."""

    @abstractmethod
    def _coordinates(self, x: np.ndarray) -> np.ndarray:
        """Internal coordinates s of a state x (inverse of _saturated inside the bounds)."""

    @abstractmethod
    def _linear_state(self, state: np.ndarray, measurement: Measurement) -> np.ndarray:
        """x of internal state s by the map linearised at the origin (linear in s)."""

    # --- the sampled observer ------------------------------------------------------------
    def linear_prediction(self, dt: float) -> np.ndarray:
        """Phi: the prediction linearised at the origin, from_x expm(A dt) dx/ds."""
        return self._design(dt)[2]

    def gain(self, dt: float) -> np.ndarray:
        """L of the correction for a sample interval dt."""
        return self._design(dt)[3]

    def _design(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Phi_x, Gamma_x, Phi, L) for a sample interval dt, cached."""
        key = round(dt / _GAIN_KEY)
        if key not in self._designs:
            if len(self._designs) >= _MAX_CACHED:
                nominal = self._designs.get(round(self.sample_period / _GAIN_KEY))
                self._designs.clear()
                if nominal is not None:       # the period's design stays
                    self._designs[round(self.sample_period / _GAIN_KEY)] = nominal
            design_dt = key * _GAIN_KEY if key > 0 else dt
            phi_x, gamma_x = zoh_discretize(self._a, self._b, design_dt)
            rest = Measurement(0.0, 0.0, 0.0)
            to_x = np.column_stack([self._linear_state(column, rest)
                                    for column in np.eye(self.state_size)])
            phi = self._from_x @ phi_x @ to_x
            try:
                gain = matched_gain(phi, self._output_row()[None, :], self.continuous_poles,
                                    design_dt)
            except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
                raise ObserverConfigError(f'{self.name}: no gain at {1.0 / dt:g} Hz: '
                                          f'{exc}') from exc
            if not all_finite(phi_x, gamma_x, gain):
                raise ObserverConfigError(f'{self.name}: eps = {self.eps:g} gives a '
                                          f'gain that is not finite at {1.0 / dt:g} Hz')
            self._designs[key] = (phi_x, gamma_x[:, 0], phi, gain)
        return self._designs[key]

    def _output_row(self) -> np.ndarray:
        c = np.zeros(self.state_size)
        c[self.output_index] = 1.0
        return c

    def _predict(self, state: np.ndarray, previous: Measurement, command: float,
                 dt: float) -> np.ndarray:
        """The model flow from the estimate inside the bounds; outside them (a peaking
        transient) the flow of the linearisation at the origin, so that the transient is
        governed by the designed error map and not by sec/tan of a peaking pitch."""
        if self._within_bounds(state):
            x_start = self._saturated(state, previous)
            return self._coordinates(integrate_model(self.model, x_start, command, dt))
        phi_x, gamma_x, _, _ = self._design(dt)
        x_start = self._linear_state(state, previous)
        return self._from_x @ (phi_x @ x_start + gamma_x * command)

    def _step(self, state: np.ndarray, previous: Measurement, measurement: Measurement,
              command: float, dt: float) -> np.ndarray:
        predicted = self._predict(state, previous, command, dt)
        return predicted + self.gain(dt) * (measurement.depth - predicted[self.output_index])

    def noise_variance(self) -> np.ndarray:
        """[depth, pitch, pitch rate] noise variances the covariance assumes (0 for a
        measurement the observer does not use)."""
        return np.array([float(self.params.get(f'{channel}_noise_std', 0.0)) ** 2
                         for channel in NOISE_CHANNELS])

    def resolve_eps(self, unit_poles: np.ndarray) -> float:
        """params['eps'], or designed_eps when it is DESIGNED_EPS (module docstring; needs
        _from_x and _linear_state, not the eps); ObserverConfigError for 0 < eps < EPS_MIN.
        unit_poles: the continuous poles at eps = 1."""
        eps = float(self.params['eps'])
        if eps == DESIGNED_EPS:
            key = (self.name, self.model, float(self.sample_period), tuple(sorted(
                (name, tuple(value) if isinstance(value, list) else value)
                for name, value in self.params.items() if name != 'eps')))
            if key not in _DESIGNED:      # the same arguments give the same eps: computed once
                _DESIGNED[key] = designed_eps(self, unit_poles)
            return _DESIGNED[key]
        if eps < EPS_MIN:
            raise ObserverConfigError(f'{self.name}.eps = {eps:g}: give eps >= {EPS_MIN:g} s, '
                                      f'or {DESIGNED_EPS:g} for the designed eps')
        return eps

    def error_maps_for(self, poles: np.ndarray,
                       dt: float) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """(error_maps, L) of the observer with the continuous `poles` instead of its own
        (the same sampled design as _design, not cached)."""
        if self._trial_prediction is None or self._trial_prediction[0] != dt:
            phi_x, _ = zoh_discretize(self._a, self._b, dt)
            rest = Measurement(0.0, 0.0, 0.0)
            to_x = np.column_stack([self._linear_state(column, rest)
                                    for column in np.eye(self.state_size)])
            self._trial_prediction = (dt, phi_x, self._from_x @ phi_x @ to_x)
        _, phi_x, phi = self._trial_prediction
        gain = matched_gain(phi, self._output_row()[None, :], poles, dt)
        return self._maps(phi_x, phi, gain), gain

    def error_maps(self, dt: float) -> tuple[np.ndarray, ...]:
        """(F, G_p, G_n, M, N) of the linearised sampled error dynamics (module docstring;
        base.steady_error_covariance) for the interval dt."""
        phi_x, _, phi, gain = self._design(dt)
        return self._maps(phi_x, phi, gain)

    def _maps(self, phi_x: np.ndarray, phi: np.ndarray,
              gain: np.ndarray) -> tuple[np.ndarray, ...]:
        n = self.state_size
        rest = Measurement(0.0, 0.0, 0.0)
        to_x = np.column_stack([self._linear_state(column, rest) for column in np.eye(n)])
        imu = np.column_stack([self._linear_state(np.zeros(n), Measurement(0.0, 1.0, 0.0)),
                               self._linear_state(np.zeros(n), Measurement(0.0, 0.0, 1.0))])
        correction = np.eye(n) - np.outer(gain, self._output_row())
        previous = np.zeros((n, 3))
        previous[:, 1:] = -correction @ self._from_x @ phi_x @ imu
        new = np.zeros((n, 3))
        new[:, 0] = -gain
        to_state = np.zeros((4, 3))
        to_state[:, 1:] = -imu
        return correction @ phi, previous, new, to_x, to_state

    def steady_covariance(self) -> np.ndarray | None:
        """The steady-state error covariance at the nominal period (module docstring); None
        where it cannot be computed reliably (base.steady_error_covariance)."""
        return steady_error_covariance(*self.error_maps(self.sample_period),
                                       self.noise_variance())

    def covariance(self) -> np.ndarray | None:
        """4 x 4 on [z, theta, w, q], computed when the observer was built (None: see
        steady_covariance)."""
        return None if self._covariance is None else self._covariance.copy()

    def one_step_jacobian(self, dt: float, step: float = 1e-6) -> np.ndarray:
        """Central-difference Jacobian of the implemented update at the origin (x = 0,
        d = 0, y = 0): the linearised error map of the discrete observer."""
        rest = Measurement(0.0, 0.0, 0.0)
        columns = []
        for delta in np.eye(self.state_size) * step:
            plus = self._step(delta, rest, rest, 0.0, dt)
            minus = self._step(-delta, rest, rest, 0.0, dt)
            columns.append((plus - minus) / (2.0 * step))
        return np.column_stack(columns)

    def check_discretisation(self, dt: float) -> float:
        """Spectral radius of the implemented one-step map; ObserverConfigError if >= 1."""
        radius = spectral_radius(self.one_step_jacobian(dt))
        if not math.isfinite(radius) or radius >= 1.0:
            raise ObserverConfigError(
                f'{self.name}: eps = {self.eps:g} gives a discrete observer with '
                f'spectral radius {radius:.4f} >= 1 at {1.0 / dt:g} Hz')
        return radius

    def update(self, measurement: Measurement, command: float, dt: float) -> None:
        if not dt > 0.0:
            raise ValueError(f'{self.name}: dt = {dt} s must be > 0')
        self._state = self._step(self._state, self._measurement, measurement, command, dt)
        self._measurement = measurement

    def estimate(self) -> np.ndarray:
        return self._saturated(self._state, self._measurement)

    def observer_state(self) -> np.ndarray:
        """The internal (unsaturated) observer state s."""
        return self._state.copy()
