"""Sensor noise of the simulated IMU and wrist force, and the noisy motion capture.

Each sensor channel reads ``clean + bias + walk(t) + white(t)``: a constant bias drawn per run (an uncalibrated
offset), a random walk (drift) and white noise per sample. The magnitudes are assumptions, stated here:

- gyroscope: white 0.003 rad/s, bias 0.002 rad/s, drift 0.0005 rad/s per sqrt(s) (a MEMS gyro at 100 Hz);
- accelerometer: white 0.04 m/s^2, bias 0.03 m/s^2, drift 0.005 m/s^2 per sqrt(s) (a MEMS accelerometer);
- force: white 1.5 N, bias 2 N, drift 0.5 N per sqrt(s): the paper's force was the robot's estimate from its joint
  torques, which the authors found unreliable; a wrist load cell would be far better.

Motion capture (:func:`noisy_joints`) reports every joint centre with independent Gaussian errors of
``mocap_std_m`` per axis (joint centres estimated from skin markers are off by centimetres).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["SENSOR_NOISE", "SENSORS", "NoiseModel", "noisy_joints"]

SENSORS: tuple[str, ...] = ("gyro", "accel", "force")


@dataclass(frozen=True)
class NoiseModel:
    """White noise, per-run bias and random-walk drift of one sensor (the sensor's units)."""

    white_std: float
    bias_std: float
    walk_std_per_sqrt_s: float

    def apply(self, clean: np.ndarray, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
        """``clean (T, C)`` -> the noisy reading (T, C)."""
        x = np.asarray(clean, np.float64)
        t, c = x.shape
        bias = rng.normal(0.0, self.bias_std, c)
        walk = np.cumsum(rng.normal(0.0, self.walk_std_per_sqrt_s / math.sqrt(rate_hz), (t, c)), axis=0)
        return x + bias + walk + rng.normal(0.0, self.white_std, (t, c))


SENSOR_NOISE: dict[str, NoiseModel] = {
    "gyro": NoiseModel(0.003, 0.002, 0.0005),
    "accel": NoiseModel(0.04, 0.03, 0.005),
    "force": NoiseModel(1.5, 2.0, 0.5),
}


def noisy_joints(truth: Mapping[str, np.ndarray], std_m: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Every joint of ``truth`` with independent Gaussian errors of ``std_m`` per axis."""
    return {k: np.asarray(v, np.float64) + rng.normal(0.0, std_m, 3) for k, v in truth.items()}
