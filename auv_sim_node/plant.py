"""ROS-free core of auv_sim: the plant of thesis eq. 3.2 integrated with RK4 under a
zero-order-hold stern-plane command, with fin limit, first-order fin lag, fin rate limit,
bounded random input uncertainty (thesis 4.5.2) and seeded sensor noise.

The fin (issue 10, in this order): the target is the command plus the input uncertainty,
clipped to +-stern_plane_limit; on every integration substep h the fin takes the exact step of
its first-order lag toward the target, and that step's change is clamped to
+-fin_rate_limit * h (without a lag: the fin moves toward the target at the rate limit). With
fin_rate_limit 0 the arithmetic is the lag step alone, as before the rate limit existed. The fin
so never leaves the interval between its angle and the target: it passes a limit only when
the limit is lowered at run time below the angle it has, and then returns at the rate limit.

The plant integrates only plausible input and stays within the plausible range of its vehicle
(auv_model.plausibility): `advance` refuses a non-finite command or one beyond the command
bound (ValueError), and a state that would leave the range (or not be finite) makes the vehicle
*lost*: the plant keeps its last plausible state and fin angle and integrates no more."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from auv_model.actuator import ActuatorSpec
from auv_model.integrate import rk4_step, substeps
from auv_model.model import Batchable, DivingPlaneModel, Measurement
from auv_model.plausibility import PlausibleRange
from auv_model.profiles import DEFAULT_MAX_DEPTH

# (words, unit, PlausibleRange field) of each state component [z, theta, w, q].
_STATE_BOUNDS = (('depth', 'm', 'depth'), ('pitch', 'rad', 'pitch'),
                 ('heave velocity', 'm/s', 'heave_velocity'),
                 ('pitch rate', 'rad/s', 'pitch_rate'))


@dataclass(frozen=True)
class PlantConfig:
    integration_step: float = 0.001       # s, RK4 step (the period is split into equal steps)
    stern_plane_limit: float = 0.0        # rad, |d| <= limit; 0 = no limit (as in the thesis)
    fin_time_constant: float = 0.0        # s, first-order fin lag; 0 = none
    fin_rate_limit: float = 0.0           # rad/s, |d'| <= limit; 0 = none
    input_uncertainty: float = 0.0        # rad, uniform in [-a, a], redrawn every period
    depth_noise_std: float = 0.0          # m
    pitch_noise_std: float = 0.0          # rad
    pitch_rate_noise_std: float = 0.0     # rad/s
    seed: int = 0


def actuator_fields(actuator: ActuatorSpec) -> dict[str, float]:
    """The PlantConfig fin fields (stern_plane_limit, fin_time_constant, fin_rate_limit) that
    apply an ActuatorSpec; an infinite limit is the plant's 0 (none)."""
    def finite(value: float) -> float:
        return value if math.isfinite(value) else 0.0
    return {'stern_plane_limit': finite(actuator.angle_limit),
            'fin_time_constant': actuator.time_constant,
            'fin_rate_limit': finite(actuator.rate_limit)}


def state_outside(bounds: PlausibleRange, state: Sequence[float]) -> str | None:
    """Which bound of `bounds` the state [z, theta, w, q] leaves, in words ('pitch rate 25.1
    rad/s beyond +-20 rad/s'); None when it is within every bound."""
    if bounds.state_violation(state) is None:
        return None
    for (words, unit, field), value in zip(_STATE_BOUNDS, state):
        bound = getattr(bounds, field)
        if not abs(value) <= bound:              # a NaN too
            return f'{words} {value:.4g} {unit} beyond +-{bound:g} {unit}'
    return None


def fin_step(fin: Batchable, target: Batchable, decay: Batchable,
             max_change: Batchable) -> Batchable:
    """The fin's angle after one substep h (module docstring): the exact step of the
    first-order lag toward the held `target` (decay = exp(-h / tau), 0 without a lag), its
    change clamped to +-max_change (fin_rate_limit h; inf: no rate limit). On floats (the
    plant) or elementwise on the arrays of a batch of runs (auv_tools.batch_loop): one
    formula, the same arithmetic either way."""
    lagged = target + (fin - target) * decay
    change = lagged - fin
    if isinstance(change, np.ndarray):
        return np.where(change > max_change, fin + max_change,
                        np.where(change < -max_change, fin - max_change, lagged))
    if change > max_change:
        return fin + max_change
    return fin - max_change if change < -max_change else lagged


class PlantSimulator:
    """The vehicle: advance(period, command) integrates one sample period. `bounds`: the
    plausible range of the vehicle (default: the model's surge speed and the default rated
    depth); `lost` says which bound the vehicle left, None while it has not."""

    def __init__(self, model: DivingPlaneModel, initial_state: Sequence[float],
                 config: PlantConfig, bounds: PlausibleRange | None = None) -> None:
        if len(initial_state) != 4 or not all(math.isfinite(v) for v in initial_state):
            raise ValueError('initial_state must be 4 finite numbers [z, theta, w, q]')
        self.bounds = bounds or PlausibleRange.for_vehicle(model.u, DEFAULT_MAX_DEPTH)
        outside = state_outside(self.bounds, initial_state)
        if outside is not None:
            raise ValueError(f'initial_state {list(initial_state)} is not plausible: '
                             f'{outside} ({self.bounds.describe()})')
        self.model = model
        self.config = config
        self.state: tuple[float, float, float, float] = tuple(float(v) for v in initial_state)
        self.fin_angle = 0.0           # the angle actually applied (after limit and lag)
        self.disturbance = 0.0         # the input uncertainty drawn for the current period
        self.lost: str | None = None   # the bound the vehicle left (then the state is frozen)
        noise_seq, uncertainty_seq = np.random.SeedSequence(config.seed).spawn(2)
        self._noise_rng = np.random.default_rng(noise_seq)
        self._uncertainty_rng = np.random.default_rng(uncertainty_seq)

    def advance(self, period: float, command: float) -> None:
        """Integrate over `period` s with `command` held (zero-order hold). ValueError for a
        non-finite command or one beyond the command bound, or a period that is not a finite
        number >= 0; nothing happens once lost."""
        if not 0.0 <= period < math.inf:
            raise ValueError(f'period {period!r} s: must be a finite number >= 0')
        violation = self.bounds.command_violation(command)
        if violation is not None:
            raise ValueError(f'stern-plane command {command!r} refused ({violation}): the plant '
                             f'integrates only finite |d| <= {self.bounds.command:g} rad')
        if self.lost is not None:
            return
        cfg = self.config
        # Redrawn every period while configured; none once it is set back to 0 (a draw kept
        # from before would act as a constant input bias for good).
        self.disturbance = float(self._uncertainty_rng.uniform(
            -cfg.input_uncertainty, cfg.input_uncertainty)) if cfg.input_uncertainty > 0.0 \
            else 0.0
        target = command + self.disturbance
        bound = cfg.stern_plane_limit if cfg.stern_plane_limit > 0.0 else self.bounds.command
        target = max(-bound, min(bound, target))
        steps, h = substeps(period, cfg.integration_step)
        decay = math.exp(-h / cfg.fin_time_constant) if cfg.fin_time_constant > 0.0 else 0.0
        # rad per substep; inf = no rate limit (fin_rate_limit 0)
        max_change = cfg.fin_rate_limit * h if cfg.fin_rate_limit > 0.0 else math.inf
        rhs = self.model.derivatives
        x = self.state
        fin = self.fin_angle
        try:
            for _ in range(steps):
                # First-order lag, exact over the step for a held target, applied at step start.
                fin = fin_step(fin, target, decay, max_change)
                x = rk4_step(rhs, x, fin, h)
        except (ValueError, OverflowError) as exc:      # math.cos(inf), float overflow
            self.lost = f'integration failed ({exc})'
            return
        self.lost = state_outside(self.bounds, x)
        if self.lost is None:
            self.state = x
            self.fin_angle = fin

    def draws(self, samples: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The random values of a run of `samples` measurements and samples - 1 periods,
        drawn now from this plant's generators (which they consume): (the standard normals
        of measure(), (samples, 3), None without sensor noise; the input uncertainty of
        advance(), (samples - 1,), None without it). A generator's array draw gives the values
        of its draws one at a time, in order (tests/test_batch_loop.py), so a batch of runs
        (auv_tools.batch_loop) sees what each plant would (a lost plant draws no more
        disturbances; it integrates no more either)."""
        cfg = self.config
        noise = (self._noise_rng.standard_normal((samples, 3))
                 if cfg.depth_noise_std or cfg.pitch_noise_std or cfg.pitch_rate_noise_std
                 else None)
        uncertainty = (self._uncertainty_rng.uniform(
            -cfg.input_uncertainty, cfg.input_uncertainty, samples - 1)
            if cfg.input_uncertainty > 0.0 else None)
        return noise, uncertainty

    def measure(self) -> Measurement:
        """Sensor readings of the current state with the configured Gaussian noise."""
        cfg = self.config
        z, theta, _, q = self.state
        if cfg.depth_noise_std or cfg.pitch_noise_std or cfg.pitch_rate_noise_std:
            n = self._noise_rng.standard_normal(3)
            return Measurement(z + cfg.depth_noise_std * n[0],
                               theta + cfg.pitch_noise_std * n[1],
                               q + cfg.pitch_rate_noise_std * n[2])
        return Measurement(z, theta, q)
