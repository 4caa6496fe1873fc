"""Training-time augmentation for real sensors: foot IMU noise and residual bias, F/T offset and gain, robot
mass error, drawn per chunk of a walk and redrawn every epoch.

A real robot's foot IMU in stance is noisier than the training data (real TALOS stance gyro std 0.02-0.08
rad/s, the ATLAS files 0.004-0.013; the virtual foot IMU of :mod:`serow_lcd.contact.virtual_imu` carries the
joint-velocity noise too), its F/T has offsets and gain errors, and the robot's mass in the URDF is not the
mass on the floor. :class:`Augmentation` perturbs the 12 channels in robot units (forces / weight, torques /
(weight x foot length), IMU in SI) before the features are computed, so the perturbation reaches raw channels
and derived ratios alike. Per chunk of ``chunk_rows`` consecutive rows of one stream (5 s at 100 Hz: a walk
segment with one sensor and one calibration) it draws, unless the chunk stays clean (``p_clean``):

* gyro white-noise std ~ U(0, ``gyro_noise_max``) rad/s and accelerometer std ~ U(0, ``accel_noise_max``)
  m/s^2, added per sample and axis;
* a residual IMU bias per axis ~ N(0, ``gyro_bias_std``) rad/s and N(0, ``accel_bias_std``) m/s^2 (what
  the stance-mean debiasing leaves);
* a mass error: forces and torques x 1 / m, m ~ U(1 - ``mass_rel``, 1 + ``mass_rel``) (the weight used
  for robot units is off by m);
* an F/T gain per axis ~ U(1 - ``ft_gain_rel``, 1 + ``ft_gain_rel``) and an offset per axis ~ N(0,
  ``force_offset_std``) (weight fractions; ``fz_offset_std`` for the normal force) and N(0,
  ``torque_offset_std``) (torque units).

Channels that are exactly zero in a row (a normal-force-only F/T) stay zero. The draws come from the training
seed, so training stays deterministic. The parameters go into the model metadata (``recipe.augmentation``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import SerowError


@dataclass(frozen=True)
class Augmentation:
    chunk_rows: int = 500
    p_clean: float = 0.25
    gyro_noise_max: float = 0.08
    accel_noise_max: float = 1.0
    gyro_bias_std: float = 0.005
    accel_bias_std: float = 0.1
    mass_rel: float = 0.1
    ft_gain_rel: float = 0.05
    force_offset_std: float = 0.01
    fz_offset_std: float = 0.02
    torque_offset_std: float = 0.005

    def __post_init__(self):
        vals = asdict(self)
        if self.chunk_rows < 1 or not 0.0 <= self.p_clean <= 1.0 or any(
                not np.isfinite(v) or v < 0 for v in vals.values()) or self.mass_rel >= 1 or self.ft_gain_rel >= 1:
            raise SerowError(f"augmentation parameters out of range: {vals}")

    def to_meta(self) -> dict:
        return {**asdict(self), "per": f"chunk of {self.chunk_rows} consecutive rows of one stream, redrawn every "
                                       f"epoch from the training seed", "units": "robot units (see module doc)"}

    def apply(self, X_units: np.ndarray, segments, rng: np.random.Generator) -> np.ndarray:
        """A perturbed copy of ``X_units`` (N, 12) in robot units; ``segments`` the row counts of its streams
        (chunks never straddle two streams)."""
        X = np.array(X_units, dtype=np.float64, copy=True)
        n = len(X)
        starts = []
        a = 0
        for s in segments:
            starts += list(range(a, a + s, self.chunk_rows))
            a += s
        if a != n:
            raise SerowError(f"augmentation: segments cover {a} rows, the data has {n}")
        bounds = np.append(starts, n)
        k = len(starts)
        chunk = np.repeat(np.arange(k), np.diff(bounds))
        dirty = rng.random(k) >= self.p_clean
        g_std = rng.uniform(0, self.gyro_noise_max, k) * dirty
        a_std = rng.uniform(0, self.accel_noise_max, k) * dirty
        g_b = rng.normal(0, self.gyro_bias_std, (k, 3)) * dirty[:, None]
        a_b = rng.normal(0, self.accel_bias_std, (k, 3)) * dirty[:, None]
        mass = np.where(dirty, rng.uniform(1 - self.mass_rel, 1 + self.mass_rel, k), 1.0)
        gain = np.where(dirty[:, None], rng.uniform(1 - self.ft_gain_rel, 1 + self.ft_gain_rel, (k, 6)), 1.0)
        off = np.column_stack([rng.normal(0, self.force_offset_std, (k, 2)), rng.normal(0, self.fz_offset_std, k),
                               rng.normal(0, self.torque_offset_std, (k, 3))]) * dirty[:, None]
        zero = X[:, :6] == 0.0
        X[:, :6] = (X[:, :6] * gain[chunk] + off[chunk]) / mass[chunk, None]
        X[:, :6][zero] = 0.0
        X[:, 6:9] += a_b[chunk] + rng.standard_normal((n, 3)) * a_std[chunk, None]
        X[:, 9:12] += g_b[chunk] + rng.standard_normal((n, 3)) * g_std[chunk, None]
        return X


ROBUST = Augmentation()
PRESETS = {"none": None, "robust": ROBUST}


def augmentation_preset(name: str) -> Augmentation | None:
    if name not in PRESETS:
        raise SerowError(f"unknown augmentation '{name}' (known: {', '.join(PRESETS)})")
    return PRESETS[name]
