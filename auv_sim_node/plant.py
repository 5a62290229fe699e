"""ROS-free core of auv_sim: the plant of thesis eq. 3.2 integrated with RK4 under a
zero-order-hold stern-plane command, with fin limit, first-order fin lag, bounded random input
uncertainty (thesis 4.5.2) and seeded sensor noise."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from auv_model.integrate import rk4_step, substeps
from auv_model.model import DivingPlaneModel, Measurement


@dataclass(frozen=True)
class PlantConfig:
    integration_step: float = 0.001       # s, RK4 step (the period is split into equal steps)
    stern_plane_limit: float = 0.0        # rad, |d| <= limit; 0 = no limit (as in the thesis)
    fin_time_constant: float = 0.0        # s, first-order fin lag; 0 = none
    input_uncertainty: float = 0.0        # rad, uniform in [-a, a], redrawn every period
    depth_noise_std: float = 0.0          # m
    pitch_noise_std: float = 0.0          # rad
    pitch_rate_noise_std: float = 0.0     # rad/s
    seed: int = 0


class PlantSimulator:
    """The vehicle: advance(period, command) integrates one sample period."""

    def __init__(self, model: DivingPlaneModel, initial_state: Sequence[float],
                 config: PlantConfig) -> None:
        if len(initial_state) != 4 or not all(math.isfinite(v) for v in initial_state):
            raise ValueError('initial_state must be 4 finite numbers [z, theta, w, q]')
        self.model = model
        self.config = config
        self.state: tuple[float, float, float, float] = tuple(float(v) for v in initial_state)
        self.fin_angle = 0.0           # the angle actually applied (after limit and lag)
        self.disturbance = 0.0         # the input uncertainty drawn for the current period
        noise_seq, uncertainty_seq = np.random.SeedSequence(config.seed).spawn(2)
        self._noise_rng = np.random.default_rng(noise_seq)
        self._uncertainty_rng = np.random.default_rng(uncertainty_seq)

    def advance(self, period: float, command: float) -> None:
        """Integrate over one period with `command` held (zero-order hold)."""
        cfg = self.config
        if cfg.input_uncertainty > 0.0:
            self.disturbance = float(self._uncertainty_rng.uniform(
                -cfg.input_uncertainty, cfg.input_uncertainty))
        target = command + self.disturbance
        if cfg.stern_plane_limit > 0.0:
            target = max(-cfg.stern_plane_limit, min(cfg.stern_plane_limit, target))
        steps, h = substeps(period, cfg.integration_step)
        decay = math.exp(-h / cfg.fin_time_constant) if cfg.fin_time_constant > 0.0 else 0.0
        rhs = self.model.derivatives
        x = self.state
        fin = self.fin_angle
        for _ in range(steps):
            # First-order lag, exact over the step for a held target, applied at step start.
            fin = target + (fin - target) * decay
            x = rk4_step(rhs, x, fin, h)
        self.state = x
        self.fin_angle = fin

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
