"""Degraded inputs: how the estimators live through sensor faults (shared by the EKF and the factor graph).

* **IMU gaps.** Base-IMU samples more than ``imu_gap_s`` apart leave a *blind* interval. The last reading is
  held for ``imu_gap_s``; past that, the state is propagated with the constant-velocity model
  (:func:`blind_readings`: zero world acceleration, zero bias-free angular rate) and white-noise
  acceleration and angular-rate densities ``blind_accel_m_s2_sqrt_hz`` / ``blind_gyro_rad_s_sqrt_hz``
  (:func:`white_noise_q`), so the covariance widens with the gap's length and the leg kinematics of the
  stance feet carry the base and, when the IMU returns, its velocity. EKF: the noise is added after every
  blind prediction; graph: a keyframe interval with a blind part is preintegrated with the blind readings
  and those densities (a loose IMU factor instead of a confident one through a straight-line bridge).
* **Kinematic gaps.** Joint samples more than ``kin_gap_s`` apart: the feet may have moved while nobody
  looked (a step taken during the gap), so the returning kinematics are a new contact anchor for every
  foot, not a measurement of the old one (EKF: re-anchoring; graph: no contact factor across the gap). The
  base itself is dead-reckoned by the IMU over the gap (widening its velocity covariance on return was
  tried: on the bundled log it only let the kinematic noise in, bench/bench_faults.py).
* **Saturated IMU samples** (:func:`saturated_samples`): readings at the configured range
  (``imu.accel_range_m_s2`` / ``imu.gyro_range_rad_s``), or flat-topped: the same extreme value of an axis
  repeated (``min_repeats`` times or more) beyond a floor no IMU range is below. The true value lay at or
  beyond the clipping level: an interval using a saturated reading gets an extra acceleration (angular rate)
  error of std ``saturation_ratio`` times that level held over the interval (:func:`held_error_q`).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from ..errors import ConfigError
from ..geometry.frames import GRAVITY_M_S2, GRAVITY_W

# flat-top detection floors: the smallest common full-scale ranges are +-2 g and +-125 deg/s
FLAT_TOP_FLOOR_ACCEL_M_S2 = 1.5 * GRAVITY_M_S2
FLAT_TOP_FLOOR_GYRO_RAD_S = 1.5


@dataclass
class FaultParams:
    """How the estimators treat degraded inputs (module docstring). ``None`` for a threshold switches that
    mechanism off; :meth:`off` switches everything off (the behaviour before fault handling)."""

    imu_gap_s: float | None = 0.025
    blind_accel_m_s2_sqrt_hz: float = 2.0
    blind_gyro_rad_s_sqrt_hz: float = 0.5
    blind_support_weight: float = 0.5
    blind_support_switch_m: float = 0.01
    kin_gap_s: float | None = 0.05
    saturation: bool = True
    saturation_ratio: float = 1.0
    min_repeats: int = 3

    def __post_init__(self) -> None:
        for name in ("imu_gap_s", "kin_gap_s"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ConfigError(f"faults: {name} must be a positive number of seconds or None (off), got {v}")
        for name in ("blind_accel_m_s2_sqrt_hz", "blind_gyro_rad_s_sqrt_hz", "saturation_ratio",
                     "blind_support_weight", "blind_support_switch_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"faults: {name} must be >= 0, got {v}")
        if not (isinstance(self.min_repeats, int) and self.min_repeats >= 2):
            raise ConfigError(f"faults: min_repeats must be an integer >= 2, got {self.min_repeats!r}")

    @classmethod
    def off(cls) -> FaultParams:
        return cls(imu_gap_s=None, kin_gap_s=None, saturation=False)

    @classmethod
    def make(cls, spec) -> FaultParams:
        """From an estimator option: a FaultParams, None (defaults), ``"off"``, or a dict of overrides."""
        if spec is None:
            return cls()
        if isinstance(spec, cls):
            return spec
        if spec == "off":
            return cls.off()
        if isinstance(spec, dict):
            known = {f.name for f in fields(cls)}
            bad = sorted(set(spec) - known)
            if bad:
                raise ConfigError(f"faults: unknown option(s) {', '.join(bad)} (known: {', '.join(sorted(known))})")
            return replace(cls(), **spec)
        raise ConfigError(f"faults: expected FaultParams, a dict, 'off' or None, got {spec!r}")


@dataclass
class Saturation:
    """Saturated base-IMU samples: ``accel`` / ``gyro`` (N,) bool masks and the clipping levels found
    (``accel_level_m_s2``, ``gyro_level_rad_s``: the smallest saturated magnitude, else the configured
    range)."""

    accel: np.ndarray
    gyro: np.ndarray
    accel_level_m_s2: float
    gyro_level_rad_s: float

    @property
    def count(self) -> int:
        return int(np.count_nonzero(self.accel | self.gyro))


def _saturated(x: np.ndarray, full_range: float, floor: float, min_repeats: int) -> tuple[np.ndarray, float]:
    """(N,) mask of rows of ``x`` (N,3) with an axis at the range or at a repeated extreme; the level."""
    ax = np.abs(x)
    hit = ax >= full_range * (1.0 - 1e-3)
    levels = [full_range] if hit.any() else []
    for j in range(x.shape[1]):
        for ext in (x[:, j].max(initial=0.0), x[:, j].min(initial=0.0)):
            if not floor <= abs(ext) < np.inf:  # below the floor, or not finite (a bad reading, rejected later)
                continue
            at = np.abs(x[:, j] - ext) <= 1e-6 * abs(ext)
            if np.count_nonzero(at) >= min_repeats:
                hit[:, j] |= at
                levels.append(abs(ext))
    return hit.any(axis=1), (min(levels) if levels else full_range)


def saturated_samples(imu, accel_range_m_s2: float, gyro_range_rad_s: float, min_repeats: int = 3) -> Saturation:
    """The saturated samples of an :class:`~serow_lcd.log.ImuStream` (module docstring): an axis at
    ``+-range`` (within 0.1 %), or at its log-wide extreme value when that value appears ``min_repeats``
    times or more and lies beyond :data:`FLAT_TOP_FLOOR_ACCEL_M_S2` / :data:`FLAT_TOP_FLOOR_GYRO_RAD_S`
    (a real signal peaks once; a clipped one is flat at the same value at every peak)."""
    acc, la = _saturated(np.asarray(imu.accel, dtype=float), accel_range_m_s2, FLAT_TOP_FLOOR_ACCEL_M_S2,
                         min_repeats)
    gyr, lg = _saturated(np.asarray(imu.omega, dtype=float), gyro_range_rad_s, FLAT_TOP_FLOOR_GYRO_RAD_S,
                         min_repeats)
    return Saturation(accel=acc, gyro=gyr, accel_level_m_s2=float(la), gyro_level_rad_s=float(lg))


def blind_readings(R_wi: np.ndarray, b_g: np.ndarray, b_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IMU readings ``(omega_m rad/s, accel_m m/s^2)`` of the constant-velocity model for an IMU at
    orientation ``R_wi`` with biases ``b_g``, ``b_a``: zero bias-free angular rate, and the specific force
    that cancels gravity (zero world acceleration)."""
    return np.asarray(b_g, dtype=float).copy(), np.asarray(R_wi).T @ (-GRAVITY_W) + np.asarray(b_a, dtype=float)


def support_foot(R_wi: np.ndarray, frame, current: str | None, switch_m: float) -> str:
    """The stance foot when the IMU is silent and the contact source trusts no foot: the lowest sole along
    gravity (kinematic sole positions ``frame.feet[f].p_if`` in the IMU frame, turned by ``R_wi``), the
    ``current`` one kept until another is lower by ``switch_m`` m (walking has no flight phase)."""
    z = {f: float(R_wi[2] @ m.p_if) for f, m in frame.feet.items()}
    low = min(z, key=z.get)
    if current is None or current not in z or z[low] < z[current] - switch_m:
        return low
    return current


def white_noise_q(dt: float, accel_m_s2_sqrt_hz: float, gyro_rad_s_sqrt_hz: float) -> np.ndarray:
    """Process noise (9,9) on ``[theta, p, v]`` over ``dt`` s of white acceleration (density
    ``accel_m_s2_sqrt_hz``) and white angular rate (``gyro_rad_s_sqrt_hz``): the exact discretisation,
    ``q_a [dt^3/3, dt^2/2; dt^2/2, dt]`` on (p, v) and ``q_w dt`` on theta."""
    qa, qw = accel_m_s2_sqrt_hz ** 2, gyro_rad_s_sqrt_hz ** 2
    return _pv_q(qa * dt ** 3 / 3.0, qa * dt ** 2 / 2.0, qa * dt, qw * dt)


def held_error_q(dt: float, accel_sigma_m_s2: float, gyro_sigma_rad_s: float) -> np.ndarray:
    """Process noise (9,9) on ``[theta, p, v]`` of a constant acceleration error (std ``accel_sigma_m_s2``) and
    angular-rate error (``gyro_sigma_rad_s``) held over ``dt`` s (a saturated reading)."""
    sa, sw = accel_sigma_m_s2 ** 2, gyro_sigma_rad_s ** 2
    return _pv_q(sa * dt ** 4 / 4.0, sa * dt ** 3 / 2.0, sa * dt ** 2, sw * dt ** 2)


def _pv_q(pp: float, pv: float, vv: float, tt: float) -> np.ndarray:
    Q = np.zeros((9, 9))
    i = np.arange(3)
    Q[i, i] = tt
    Q[3 + i, 3 + i] = pp
    Q[3 + i, 6 + i] = Q[6 + i, 3 + i] = pv
    Q[6 + i, 6 + i] = vv
    return Q
