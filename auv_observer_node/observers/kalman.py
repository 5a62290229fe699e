"""kalman: a discrete extended Kalman filter on the nonlinear diving-plane model (thesis eq.
3.2), measuring depth, pitch and pitch rate (issue 10), with its error covariance.

State x = [z, theta, w, q], and with `kalman.fin_state` the fin angle delta as a fifth state
(delta' = (d - delta) / T, the first-order lag of the model's actuator, T > 0, within its
angle and rate limits; d the input given to update(), then the *command*). Off by default:
with the applied angle as the input (the observer node's default) the fin state adds nothing
measurable, and the shipped profiles state a lagging fin that the sim applies only with
`actuator: profile` (docs/observers.md, "kalman"). Per sample interval dt, input d held:

    predict:  x^- = flow of eq. 3.2 over dt from x^+ (RK4, steps <= 1 ms)
              P^- = Phi P^+ Phi^T + Q_d
              Phi = expm(A(x^+) dt), A = df/dx of eq. 3.2 at the estimate (model.linearize)
              Q_d = int_0^dt e^(A s) G Q_c G^T e^(A^T s) ds        (Van Loan)
                    + Gamma sigma_d^2 Gamma^T,  Gamma = int_0^dt e^(A s) ds B
    update:   y = [z, theta, q] + v,  v ~ N(0, R),  R = diag(depth, pitch, pitch-rate std)^2
              K = P^- H^T (H P^- H^T + R)^-1
              x^+ = x^- + K (y - H x^-)
              P^+ = (I - K H) P^- (I - K H)^T + K R K^T               (Joseph form)

Q_c = diag(heave, pitch acceleration noise)^2 is white noise on w' and q' (the model's
errors: unmodelled hydrodynamics, waves); sigma_d is a fin-angle error held over each interval
(the input uncertainty of thesis 4.5.2: uniform in [-a, a] has sigma_d = a / sqrt(3)). The
measurement is linear in x, so the update is exact; the nonlinearity is in the prediction.
A measurement with a non-finite pitch or pitch rate (no imu) updates with the depth alone; a
non-finite depth, command or interval, or a step whose result is not finite, raises
ValueError and leaves the filter as it was.

Construction checks the design: the steady-state filter of the linearisation at the origin
(the discrete algebraic Riccati equation at the node's period) must exist, be finite and give
a stable error map (I - K H) Phi.

Off the critical path (issue 9): Phi, Q_d, P^- and, for the full measurement (all three rows),
S, K and P^+ depend only on the posterior (x^+, P^+), dt and the rows measured, not on the new
sample. prepare(dt) computes them right after an estimate goes out (by the same code as update,
so the bits are the same) and keeps them with a token of the posterior they came from (its
bytes: reset, update or any other change of x or P makes them stale). update uses them when they
were prepared for the current posterior and its interval is within PREPARED_JITTER (10 %) of
the prepared one: bit-equal in lockstep; in real time (the stamps follow the wall clock) the
state is still predicted over the true dt, only P and K are those of the prepared (nominal)
interval (measured in docs/observers.md, "kalman"). A sample without imu rows takes the
prepared P^- and computes its depth-only K and P^+; any other interval, or a posterior that
changed, is computed as without prepare.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import scipy.linalg

from auv_model.design import all_finite, spectral_radius
from auv_model.integrate import rk4_step, substeps
from auv_model.model import DivingPlaneModel, Measurement
from auv_model.params import ParamSpec, ParamValue
# Default sensor noise: the sensors' (auv_model.sensors; docs/observers.md, "Sensor noise
# levels"), the noise the sim adds by default.
from auv_model.sensors import (DEPTH_NOISE_STD, MEASURED_STATES, PITCH_NOISE_STD,
                               PITCH_RATE_NOISE_STD)
from auv_observer_node.observers.base import ObserverConfigError, StateObserver, rounded_default

PREDICTION_STEP = 0.001      # s, largest RK4 step of the prediction (as the HGOs')
ALL_ROWS = [0, 1, 2]         # the rows of y with the imu there (the full measurement)
# A steady-state filter whose estimation error decays slower than this (the time constant
# -dt / ln(spectral radius) of its error map) is refused as no filter: without process noise
# the DARE's solution leaves one error mode all but uncorrected (radius 1 - 8e-9 at 100 Hz,
# 1.25e6 s; where the BLAS rounds otherwise, the DARE solver fails instead). Defaults: 2.7 s.
MAX_ERROR_TIME_CONSTANT = 1000.0
# update takes P and K from prepare() for an interval within this fraction of the prepared one
# (real-time jitter; docs/observers.md, "kalman", measures what that costs).
PREPARED_JITTER = 0.1


@dataclass(frozen=True)
class _Prepared:
    """What prepare(dt) computed from the posterior `token` for the next update over dt:
    P^- and, for the full measurement (ALL_ROWS), H, R, K and P^+."""

    dt: float
    token: tuple[bytes, bytes]
    p_predicted: np.ndarray
    correction: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class KalmanObserver(StateObserver):
    name = 'kalman'
    summary = ('discrete extended Kalman filter on the nonlinear model (eq. 3.2), depth, '
               'pitch and pitch rate measured, with its error covariance')
    parameters = (
        ParamSpec('depth_noise_std', 'double', DEPTH_NOISE_STD,
                  'standard deviation of the depth measurement (m), R(1, 1) = std^2',
                  minimum=1e-6, maximum=10.0),
        ParamSpec('pitch_noise_std', 'double', rounded_default(PITCH_NOISE_STD),
                  'standard deviation of the pitch measurement (rad), R(2, 2) = std^2',
                  minimum=1e-6, maximum=1.0),
        ParamSpec('pitch_rate_noise_std', 'double', rounded_default(PITCH_RATE_NOISE_STD),
                  'standard deviation of the pitch-rate measurement (rad/s), R(3, 3) = std^2',
                  minimum=1e-6, maximum=1.0),
        ParamSpec('heave_acceleration_noise', 'double', 0.01,
                  'process noise: white noise density on the heave acceleration w\' '
                  '(m/s^2/sqrt(Hz)), the model\'s error', minimum=0.0, maximum=10.0),
        ParamSpec('pitch_acceleration_noise', 'double', 0.01,
                  'process noise: white noise density on the pitch acceleration q\' '
                  '(rad/s^2/sqrt(Hz)), the model\'s error', minimum=0.0, maximum=10.0),
        ParamSpec('fin_noise_std', 'double', 0.01,
                  'process noise: standard deviation of the fin angle (rad) held over each '
                  'sample interval (input uncertainty a: a / sqrt(3))', minimum=0.0,
                  maximum=1.0),
        ParamSpec('initial_std', 'double_array', [0.1, 0.05, 0.5, 0.05],
                  'initial standard deviations of [z (m), theta (rad), w (m/s), q (rad/s)], '
                  'P0 = diag(std^2): 4 numbers > 0', minimum=1e-6, maximum=1e3, length=4),
        ParamSpec('fin_state', 'bool', False,
                  'carry the fin angle as a fifth state lagging the input with the model\'s '
                  'actuator time constant (for a command input with a lagging fin; needs a '
                  'time constant > 0); its initial std is 0.1 rad'),
    )
    uses_imu = True

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue],
                 sample_period: float) -> None:
        super().__init__(model, params, sample_period)
        actuator = model.actuator
        self.fin_state = bool(params['fin_state'])
        if self.fin_state and not actuator.time_constant > 0.0:
            raise ObserverConfigError(
                f'kalman.fin_state: the model\'s actuator has no lag (time constant '
                f'{actuator.time_constant:g} s); a fin state needs a time constant > 0')
        self.size = 5 if self.fin_state else 4
        self.measurement_noise = np.array([params['depth_noise_std'], params['pitch_noise_std'],
                                           params['pitch_rate_noise_std']], dtype=float) ** 2
        self.acceleration_noise = np.array([params['heave_acceleration_noise'],
                                            params['pitch_acceleration_noise']],
                                           dtype=float) ** 2
        self.fin_variance = float(params['fin_noise_std']) ** 2
        initial = [*params['initial_std'], 0.1] if self.fin_state else params['initial_std']
        self.initial_covariance = np.diag(np.asarray(initial, dtype=float) ** 2)
        self._h = np.zeros((3, self.size))
        self._h[range(3), MEASURED_STATES] = 1.0
        # Steady state at the origin: the design check (and the linear error map it gives).
        self.steady_gain, self.spectral_radius = self._steady_state(sample_period)
        self._x = np.zeros(self.size)
        self._p = self.initial_covariance.copy()
        self._prepared: _Prepared | None = None

    # --- model ----------------------------------------------------------------------------
    def jacobians(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A, B): df/dx at the estimate x and the input column (thesis 3.6/3.7 at the
        origin; with the fin state, delta' = (d - delta) / T)."""
        a4, b4 = self.model.linearize(x[:4])
        if not self.fin_state:
            return a4, b4
        tau = self.model.actuator.time_constant
        a = np.zeros((5, 5))
        a[:4, :4] = a4
        a[:4, 4] = b4[:, 0]
        a[4, 4] = -1.0 / tau
        b = np.zeros((5, 1))
        b[4, 0] = 1.0 / tau
        return a, b

    def discretize(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Q_d) of the linearisation at x over dt (module docstring), by one expm
        (Van Loan): of M = [[-A, G Q_c G^T, 0], [0, A^T, 0], [0, B^T, 0]] dt, whose blocks are
        E12 = Phi^-1 Q_d(accelerations), E22 = Phi^T and E32 = Gamma^T."""
        a, b = self.jacobians(x)
        n = self.size
        m = np.zeros((2 * n + 1, 2 * n + 1))
        m[:n, :n] = -a
        m[2, n + 2], m[3, n + 3] = self.acceleration_noise
        m[n:2 * n, n:2 * n] = a.T
        m[2 * n, n:2 * n] = b[:, 0]
        e = scipy.linalg.expm(m * dt)
        phi = e[n:2 * n, n:2 * n].T
        gamma = e[2 * n, n:2 * n]
        q_d = phi @ e[:n, n:2 * n] + self.fin_variance * np.outer(gamma, gamma)
        return phi, 0.5 * (q_d + q_d.T)

    def predict_state(self, x: np.ndarray, command: float, dt: float) -> np.ndarray:
        """The model's flow over dt with the input held (RK4, steps <= 1 ms). The fin state
        follows the sim's fin (auv_sim_node/plant.py): the input clipped to the actuator's
        angle limit is the target, and at each substep the fin takes the exact step of its lag
        toward it, that step clamped to the rate limit."""
        steps, h = substeps(dt, PREDICTION_STEP)
        state = tuple(float(v) for v in x[:4])
        rhs = self.model.derivatives
        if not self.fin_state:
            for _ in range(steps):
                state = rk4_step(rhs, state, command, h)
            return np.array(state)
        actuator = self.model.actuator
        target = min(actuator.angle_limit, max(-actuator.angle_limit, command))
        decay = math.exp(-h / actuator.time_constant)
        max_change = actuator.rate_limit * h            # inf: no rate limit
        fin = float(x[4])
        for _ in range(steps):
            change = (target - fin) * (1.0 - decay)
            fin += min(max_change, max(-max_change, change))
            state = rk4_step(rhs, state, fin, h)
        return np.array([*state, fin])

    def _steady_state(self, dt: float) -> tuple[np.ndarray, float]:
        """The steady-state gain of the linearisation at the origin at period dt and the
        spectral radius of its error map (I - K H) Phi; ObserverConfigError unless it exists,
        is finite and the map is stable."""
        phi, q_d = self.discretize(np.zeros(self.size), dt)
        r = np.diag(self.measurement_noise)
        try:
            p = scipy.linalg.solve_discrete_are(phi.T, self._h.T, q_d, r)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ObserverConfigError(
                f'kalman: no steady-state filter at {1.0 / dt:g} Hz with this process noise '
                f'({exc}); give heave/pitch acceleration or fin noise > 0') from exc
        gain = np.linalg.solve(self._h @ p @ self._h.T + r, self._h @ p).T
        radius = spectral_radius((np.eye(self.size) - gain @ self._h) @ phi) \
            if all_finite(p, gain) else math.inf
        if not radius < 1.0:
            raise ObserverConfigError(
                f'kalman: the steady-state filter at {1.0 / dt:g} Hz has spectral radius '
                f'{radius:.4g} >= 1 with this process and measurement noise')
        slowest = -dt / math.log(radius) if radius > 0.0 else 0.0
        if slowest > MAX_ERROR_TIME_CONSTANT:
            raise ObserverConfigError(
                f'kalman: no steady-state filter at {1.0 / dt:g} Hz with this process noise '
                f'(its estimation error would decay with a time constant of {slowest:.3g} s, '
                f'more than {MAX_ERROR_TIME_CONSTANT:g} s); give heave/pitch acceleration or '
                'fin noise > 0')
        return gain, radius

    def error_map(self, dt: float) -> np.ndarray:
        """(I - K H) Phi of the steady-state filter linearised at the origin for interval dt:
        the linearised one-step map of the estimation error."""
        phi, _ = self.discretize(np.zeros(self.size), dt)
        gain, _ = self._steady_state(dt)
        return (np.eye(self.size) - gain @ self._h) @ phi

    # --- StateObserver ----------------------------------------------------------------------
    def reset(self, measurement: Measurement, initial_estimate: np.ndarray | None) -> None:
        """x from `initial_estimate`, or [depth, pitch, 0, pitch rate] of the measurement
        (0 for a missing imu); the fin state starts at 0; P = P0."""
        if initial_estimate is None:
            pitch, rate = measurement.pitch, measurement.pitch_rate
            if not (math.isfinite(pitch) and math.isfinite(rate)):
                pitch = rate = 0.0
            x = np.array([measurement.depth, pitch, 0.0, rate])
        else:
            x = np.asarray(initial_estimate, dtype=float)
        if x.shape != (4,) or not np.all(np.isfinite(x)):
            raise ObserverConfigError('kalman: initial estimate must be 4 finite numbers '
                                      '[z, theta, w, q]')
        self._x = np.concatenate([x, [0.0]]) if self.fin_state else x.copy()
        self._p = self.initial_covariance.copy()

    def _token(self) -> tuple[bytes, bytes]:
        """The posterior (x^+, P^+) a prepare() came from, bit for bit."""
        return self._x.tobytes(), self._p.tobytes()

    def _predicted_covariance(self, dt: float) -> np.ndarray:
        """P^- = Phi P^+ Phi^T + Q_d over dt from the current posterior (module docstring)."""
        phi, q_d = self.discretize(self._x, dt)
        return phi @ self._p @ phi.T + q_d

    def _correction(self, p: np.ndarray, rows: list[int]) -> tuple[
            np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(H, R, K, P^+) of the measured `rows` of y given P^- = p: K = P^- H^T S^-1 with
        S = H P^- H^T + R symmetrised, P^+ in Joseph form, symmetrised (module docstring)."""
        h, r = self._h[rows], np.diag(self.measurement_noise[rows])
        s = h @ p @ h.T + r
        gain = np.linalg.solve(0.5 * (s + s.T), h @ p).T
        joseph = np.eye(self.size) - gain @ h
        p = joseph @ p @ joseph.T + gain @ r @ gain.T
        return h, r, gain, 0.5 * (p + p.T)

    def prepare(self, dt: float) -> None:
        """P^- over dt and the full-measurement H, R, K, P^+ from the current posterior, for
        the next update (module docstring); nothing for a dt that is not finite and > 0. An
        exception (as update would raise for the same numbers) leaves nothing prepared."""
        token = self._token()
        prepared = self._prepared
        if prepared is not None and prepared.dt == dt and prepared.token == token:
            return
        self._prepared = None
        if not (math.isfinite(dt) and dt > 0.0):
            return
        p = self._predicted_covariance(dt)
        self._prepared = _Prepared(dt, token, p, self._correction(p, ALL_ROWS))

    def _usable_prepared(self, dt: float) -> _Prepared | None:
        """The prepared values if they came from the current posterior for an interval within
        PREPARED_JITTER of dt (bit-equal included), else None."""
        prepared = self._prepared
        if prepared is None or prepared.token != self._token():
            return None
        if dt == prepared.dt or abs(dt - prepared.dt) <= PREPARED_JITTER * prepared.dt:
            return prepared
        return None

    def update(self, measurement: Measurement, command: float, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'kalman: dt = {dt} s must be a finite number > 0')
        if not (math.isfinite(command) and math.isfinite(measurement.depth)):
            raise ValueError(f'kalman: refused non-finite input (command {command}, depth '
                             f'{measurement.depth})')
        prepared = self._usable_prepared(dt)
        x = self.predict_state(self._x, command, dt)
        y = np.array([measurement.depth, measurement.pitch, measurement.pitch_rate])
        rows = ALL_ROWS if np.all(np.isfinite(y)) else [0]
        if prepared is not None and rows == ALL_ROWS:
            h, _, gain, p = prepared.correction
        else:                            # no imu rows: the prepared P^- still applies
            p = self._predicted_covariance(dt) if prepared is None else prepared.p_predicted
            h, _, gain, p = self._correction(p, rows)
        x = x + gain @ (y[rows] - h @ x)
        if not all_finite(x, p):
            raise ValueError('kalman: the step gave a non-finite estimate or covariance; '
                             'the filter keeps its previous state')
        self._x, self._p = x, p

    def estimate(self) -> np.ndarray:
        return self._x[:4].copy()

    def covariance(self) -> np.ndarray:
        """The error covariance P of [z, theta, w, q] (4x4, symmetric positive definite)."""
        return self._p[:4, :4].copy()

    def full_state(self) -> np.ndarray:
        """The internal state (with the fin angle when fin_state)."""
        return self._x.copy()

    def full_covariance(self) -> np.ndarray:
        return self._p.copy()

    def describe(self) -> str:
        std = np.sqrt(self.measurement_noise)
        return (f'kalman: EKF on [z, theta, w, q{", delta" if self.fin_state else ""}], R = '
                f'diag({std[0]:g} m, {std[1]:g} rad, {std[2]:g} rad/s)^2, process noise '
                f'w\' {math.sqrt(self.acceleration_noise[0]):g}, q\' '
                f'{math.sqrt(self.acceleration_noise[1]):g}, fin {math.sqrt(self.fin_variance):g}'
                f' rad; steady-state gain at the origin has spectral radius '
                f'{self.spectral_radius:.4g}')
