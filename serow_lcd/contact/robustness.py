"""Checks of a contact source against real-sensor conditions on labelled logs: foot IMU noise raised to a real
robot's level, and the share of loaded stance samples that the source calls stable.

* :func:`with_foot_imu_noise`: a copy of a log whose foot IMUs get extra white noise (gyro std rad/s,
  accelerometer std m/s^2, per sample and axis, fixed seed): the real TALOS stance gyro std is 0.02-0.08 rad/s,
  the simulator's 0.011;
* :func:`loaded_stance_share`: among the samples with a stable label and a normal force of at least half the
  robot's weight (``fz >= 0.5 W``, the foot carries the robot), the share with P(stable) >= 0.5. A source
  that an estimator can trust keeps it near 100 %.
"""
from __future__ import annotations

import numpy as np

from ..log import LABEL_STABLE, ImuStream, Log
from .base import nearest_labels

LOADED_WEIGHT_FRACTION = 0.5


def with_foot_imu_noise(log: Log, gyro_std: float, accel_std: float = 0.0, seed: int = 0) -> Log:
    """``log`` with white noise added to every foot IMU (std ``gyro_std`` rad/s and ``accel_std`` m/s^2)."""
    rng = np.random.default_rng(seed)
    noisy = {}
    for foot, s in log.foot_imu.items():
        n = len(s)
        noisy[foot] = ImuStream(t_ns=s.t_ns, omega=s.omega + rng.normal(0.0, gyro_std, (n, 3)),
                                accel=s.accel + rng.normal(0.0, accel_std, (n, 3)), frame_id=s.frame_id)
    return Log(base_imu=log.base_imu, joints=log.joints, ft=log.ft, foot_imu=noisy, mocap=log.mocap,
               ground_truth=log.ground_truth, labels=log.labels,
               meta={**log.meta, "foot_imu_noise": {"gyro_std_rad_s": gyro_std, "accel_std_m_s2": accel_std,
                                                    "seed": seed}})


def loaded_stance_mask(log: Log, foot: str, t_ns: np.ndarray, weight_n: float,
                       fraction: float = LOADED_WEIGHT_FRACTION) -> np.ndarray:
    """At the stamps ``t_ns`` of the foot's F/T: stable label and F/T normal force >= ``fraction`` x weight."""
    ft = log.ft[foot]
    i = np.clip(np.searchsorted(ft.t_ns, t_ns), 0, len(ft) - 1)
    return (nearest_labels(log, foot, t_ns) == LABEL_STABLE) & (ft.force[i, 2] >= fraction * weight_n)


def loaded_stance_share(probs, log: Log, weight_n: float) -> tuple[float, int]:
    """(share of loaded stable samples with P(stable) >= 0.5, number of such samples), feet pooled."""
    called, total = 0, 0
    for foot in probs.feet:
        m = loaded_stance_mask(log, foot, probs.t_ns[foot], weight_n)
        called += int(np.count_nonzero(probs.p_stable[foot][m] >= 0.5))
        total += int(np.count_nonzero(m))
    return (called / total if total else float("nan")), total
