"""Frames and physical constants: gravity, and the base-IMU mount transforms.

World frame z up, gravity ``GRAVITY_W = (0, 0, -GRAVITY_M_S2)``; ``R_ab`` maps vectors in frame b into frame a
and ``p_ab`` is b's origin in a; the IMU mount is ``(R_bi, p_bi)``, the IMU frame i in the base frame b.
"""
from __future__ import annotations

import numpy as np

GRAVITY_M_S2 = 9.81  # standard gravity used everywhere (simulator, estimators, features), m/s^2
GRAVITY_W = np.array([0.0, 0.0, -GRAVITY_M_S2])  # gravity in the world frame, m/s^2 (never written)
GRAVITY_W.setflags(write=False)


def imu_to_base(R_wi: np.ndarray, p_wi: np.ndarray, R_bi: np.ndarray, p_bi: np.ndarray):
    """Base pose ``(R_wb, p_wb)`` from the IMU pose and the IMU mount: ``R_wb = R_wi R_bi^T``,
    ``p_wb = p_wi - R_wb p_bi``."""
    R_wb = R_wi @ R_bi.T
    return R_wb, p_wi - R_wb @ p_bi


def base_to_imu(R_wb: np.ndarray, p_wb: np.ndarray, R_bi: np.ndarray, p_bi: np.ndarray):
    """IMU pose ``(R_wi, p_wi)`` from the base pose and the IMU mount."""
    return R_wb @ R_bi, p_wb + R_wb @ p_bi
