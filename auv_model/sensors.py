"""The vehicle's sensors' white noise: the standard deviations per 100 Hz sample that the sim
adds by default and that the observers' noise parameters (kalman's R, the covariance the
deterministic observers publish) assume. One place for the numbers, so that the sensors the
sim simulates and the filter that assumes them cannot drift apart.

Justified in docs/observers.md, "Sensor noise levels": a pressure depth sensor of a 100 m rated
REMUS 100 (assumed between quartz, 0.01 % of full scale, and piezoresistive, 0.05-0.1 %), an
AHRS's pitch (Xsens MTi-300: 0.2 deg RMS) and a MEMS gyro's pitch rate (MTi-300 noise density
0.01 deg/s/sqrt(Hz) over the 50 Hz Nyquist band of 100 Hz samples). The thesis's own runs
have no sensor noise (auv_sim_node.parameters.NO_SENSOR_NOISE)."""

from __future__ import annotations

import math

# The rows of x = [z, theta, w, q] these sensors measure: depth, pitch and pitch rate (the
# observers' y with the imu: kalman, luenberger with use_imu).
MEASURED_STATES = (0, 1, 3)

DEPTH_NOISE_STD = 0.02                      # m (assumed: 0.01-0.05 % of a 100 m range)
PITCH_NOISE_STD = math.radians(0.2)         # rad (Xsens MTi-300: 0.2 deg RMS pitch)
# Gyro noise density 0.01 deg/s/sqrt(Hz) (Xsens MTi-300) over the 50 Hz Nyquist band of 100 Hz.
PITCH_RATE_NOISE_STD = math.radians(0.01) * math.sqrt(50.0)     # rad/s


def shown(value: float) -> float:
    """`value` to 2 significant digits, as a parameter's default and a parameter file show
    it (0.0034906... rad -> 0.0035)."""
    return float(f'{value:.2g}')


# The parameters of the noise (the sim's and kalman's names) and their defaults, as shown:
# 0.02 m, 0.0035 rad, 0.0012 rad/s.
NOISE_PARAMETERS = ('depth_noise_std', 'pitch_noise_std', 'pitch_rate_noise_std')
SENSOR_NOISE: dict[str, float] = dict(zip(NOISE_PARAMETERS, (
    shown(DEPTH_NOISE_STD), shown(PITCH_NOISE_STD), shown(PITCH_RATE_NOISE_STD))))
