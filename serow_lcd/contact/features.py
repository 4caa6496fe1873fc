"""LCD input features: robot-independent units, per-dimension scaling, outlier removal, foot-IMU debiasing.

The 12 raw channels of one foot, in this order (:data:`FEATURES`): ``fx fy fz`` (N) and ``tx ty tz`` (N m)
the F/T wrench the ground applies to the foot, ``ax ay az`` (m/s^2) the foot IMU linear acceleration with
gravity and bias removed, ``wx wy wz`` (rad/s) the foot IMU angular velocity with its bias removed.

Robot-independent units (:func:`to_robot_units`): forces over the robot's weight ``weight_n``, torques over
``weight_n * foot_length_m``, IMU channels stay in SI. A model's scaling is then a per-feature constant
fitted on its training data in these units (the max of |x| after 3-sigma outlier removal), so a model
never looks at test data. The paper's protocol instead divides each data set by its own per-feature max
(:func:`per_dataset_scale`); it is kept as an option to reproduce the published table.

Scale-free ratio features (:data:`RATIO_FEATURES`, ``serow-lcd train --features ratio``): the load share
``fz`` = Fz / (m g), the friction utilisation ``mu_util`` = |F_t| / Fz, the CoP offsets ``cop_x`` = tau_y /
(Fz L) and ``cop_y`` = tau_x / (Fz L) (in foot lengths, from the wrench at the F/T sensor), the torsion
``torsion`` = |tau_z| / (Fz L), and the six foot IMU channels. The ratios are 0 below a minimum load and
clipped (:func:`ratio_values`); they are the same numbers for any robot mass, so no per-robot scaling is
involved (the model's fixed training scale only normalises the network inputs).

Foot IMU of a :class:`serow_lcd.log.Log` (gravity and bias included): :class:`StanceDebias` subtracts,
per foot and causally, the running mean of the accelerometer and gyro over the stance samples seen so far
(stance: vertical force at least ``stance_weight_fraction`` of the weight). In stance the sole is flat and
still, so that mean is gravity plus bias in the sole frame, which is what the paper's CSVs had removed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SerowError
from ..geometry.frames import GRAVITY_M_S2

FEATURES = ("fx", "fy", "fz", "tx", "ty", "tz", "ax", "ay", "az", "wx", "wy", "wz")
REDUCED_FEATURES = ("fz", "ax", "ay", "az", "wx", "wy", "wz")

# Scale-free contact ratios (:func:`ratio_values`), computed from the channels in robot units. With
# fz_u = Fz / W, f_u = F / W, tau_u = tau / (W L):
#   mu_util  = |F_t| / Fz                 = hypot(fx_u, fy_u) / fz_u   (friction utilisation)
#   cop_x    = tau_y / (Fz L)             = ty_u / fz_u                (CoP offset along the sole, in foot lengths)
#   cop_y    = tau_x / (Fz L)             = tx_u / fz_u                (CoP offset across the sole)
#   torsion  = |tau_z| / (Fz L)           = tz_u / fz_u
# Each is 0 while Fz < RATIO_MIN_LOAD * W (the ratio is undefined without load) and clipped to [-clip, clip].
# ``fz`` itself (= Fz / W, the load share) is already scale-free.
RATIO_MIN_LOAD = 0.02
RATIO_CLIP = {"mu_util": 1.0, "cop_x": 1.0, "cop_y": 1.0, "torsion": 1.0}
DERIVED_FEATURES = tuple(RATIO_CLIP)
RATIO_FEATURES = ("fz", "mu_util", "cop_x", "cop_y", "torsion", "ax", "ay", "az", "wx", "wy", "wz")
KNOWN_FEATURES = FEATURES + DERIVED_FEATURES


def feature_index(names) -> np.ndarray:
    """Column indices of raw channel names in :data:`FEATURES` (derived features have none)."""
    bad = [n for n in names if n not in FEATURES]
    if bad:
        raise SerowError(f"unknown LCD feature(s) {bad} (known: {' '.join(FEATURES)})")
    return np.array([FEATURES.index(n) for n in names], dtype=int)


def check_features(names) -> tuple:
    """``names`` as a tuple if every one is a raw channel or a derived ratio; else a one-line SerowError."""
    names = tuple(names)
    bad = [n for n in names if n not in KNOWN_FEATURES]
    if bad or not names:
        raise SerowError(f"unknown LCD feature(s) {bad or names} (known: {' '.join(KNOWN_FEATURES)})")
    return names


def is_raw(names) -> bool:
    """True if every feature is a raw channel (the input is a column selection of the 12 channels)."""
    return all(n in FEATURES for n in names)


def ratio_values(X_units: np.ndarray, name: str) -> np.ndarray:
    """(N,12) channels in robot units -> (N,) derived ratio ``name`` (see :data:`RATIO_CLIP`); finite for
    every finite input (0 below the minimum load)."""
    X = np.asarray(X_units, dtype=np.float64)
    fz = X[:, 2]
    num = {"mu_util": np.hypot(X[:, 0], X[:, 1]), "cop_x": X[:, 4], "cop_y": X[:, 3],
           "torsion": np.abs(X[:, 5])}[name]
    loaded = fz >= RATIO_MIN_LOAD
    r = np.zeros(len(X))
    np.divide(num, fz, out=r, where=loaded)
    c = RATIO_CLIP[name]
    return np.clip(r, -c, c)


def feature_matrix(X_units: np.ndarray, names) -> np.ndarray:
    """(N,12) channels in robot units -> (N, len(names)) feature values (before |x| / scale): raw channels
    by column, derived ratios by :func:`ratio_values`."""
    X = np.asarray(X_units)
    if is_raw(names):
        return X[:, feature_index(names)]
    check_features(names)
    return np.column_stack([X[:, FEATURES.index(n)] if n in FEATURES else ratio_values(X, n) for n in names])


@dataclass(frozen=True)
class RobotUnits:
    """The constants of robot-independent units: ``weight_n`` (N) and ``foot_length_m`` (m)."""

    weight_n: float
    foot_length_m: float

    def __post_init__(self):
        if not (np.isfinite(self.weight_n) and self.weight_n > 0 and np.isfinite(self.foot_length_m)
                and self.foot_length_m > 0):
            raise SerowError(f"robot units need a positive weight and foot length, got {self.weight_n} N, "
                             f"{self.foot_length_m} m")

    def divisors(self) -> np.ndarray:
        """(12,) divisors turning raw SI channels into robot units."""
        w, wl = self.weight_n, self.weight_n * self.foot_length_m
        return np.array([w, w, w, wl, wl, wl, 1, 1, 1, 1, 1, 1], dtype=np.float64)


def to_robot_units(X: np.ndarray, units: RobotUnits) -> np.ndarray:
    """(N,12) raw channels (N, N m, m/s^2, rad/s) -> robot-independent units."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 12:
        raise SerowError(f"LCD features: expected (N, 12) channels, got shape {X.shape}")
    return X / units.divisors()


def inlier_mask(X: np.ndarray, n_sigma: float = 3.0) -> np.ndarray:
    """Rows whose every channel lies strictly inside mean +- n_sigma * std (per channel)."""
    mu, sd = X.mean(axis=0), X.std(axis=0)
    lo, hi = mu - n_sigma * sd, mu + n_sigma * sd
    return np.all((X > lo) | (sd == 0), axis=1) & np.all((X < hi) | (sd == 0), axis=1)


def fit_scale(X: np.ndarray) -> np.ndarray:
    """Per-channel max of |x| (channels that are all zero get 1)."""
    s = np.max(np.abs(X), axis=0) if len(X) else np.ones(X.shape[1])
    return np.where(s > 0, s, 1.0)


def per_dataset_scale(X: np.ndarray, n_sigma: float = 3.0) -> np.ndarray:
    """The paper's protocol: a data set's own per-channel max of |x| over its 3-sigma inlier rows (the public
    LCD code removes outliers, then divides by the max). Every row is still evaluated; outliers exceed 1."""
    m = inlier_mask(X, n_sigma)
    return fit_scale(X[m] if m.any() else X)


def scale_features(X: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """|x| / scale, the network input (absolute values: slip is bidirectional)."""
    return np.abs(X) / scale


def lagged(Z: np.ndarray, window: int) -> np.ndarray:
    """(N, d) -> (N, window * d): row t holds Z[t], Z[t-1], ..., Z[t-window+1] (rows before the start repeat
    Z[0]), the input of a temporal model. ``window=1`` returns Z."""
    Z = np.asarray(Z)
    if window <= 1:
        return Z
    n = len(Z)
    idx = np.arange(n)[:, None] - np.arange(window)[None, :]
    return Z[np.maximum(idx, 0)].reshape(n, -1)


class StanceDebias:
    """Causal gravity and bias removal of a foot IMU (see the module docstring), streaming and batched.

    ``step(fz_n, accel, omega)`` -> (accel - mean_stance_accel, omega - mean_stance_omega) for one sample;
    ``batch(fz_n, accel, omega)`` does the same for arrays (N,), (N,3), (N,3) and equals the loop."""

    def __init__(self, weight_n: float, stance_weight_fraction: float = 0.3):
        self.threshold_n = float(stance_weight_fraction) * float(weight_n)
        self.reset()

    def reset(self) -> None:
        self._n = 0
        self._sa = np.zeros(3)
        self._sw = np.zeros(3)
        self._ba = self._A0.copy()      # current bias estimates (gravity + accelerometer bias, gyro bias)
        self._bw = np.zeros(3)

    # before any stance sample: gravity along the sole's z axis, no gyro bias
    _A0 = np.array([0.0, 0.0, GRAVITY_M_S2])

    def step(self, fz_n: float, accel, omega):
        a = np.asarray(accel, dtype=np.float64)
        w = np.asarray(omega, dtype=np.float64)
        out_a, out_w = np.empty(3), np.empty(3)
        self.step_into(fz_n, a, w, out_a, out_w)
        return out_a, out_w

    def step_into(self, fz_n: float, accel, omega, out_a, out_w) -> None:
        """:meth:`step` writing into ``out_a`` and ``out_w`` (3,) (the allocation-free streaming path)."""
        if fz_n >= self.threshold_n:
            self._n += 1
            self._sa += accel
            self._sw += omega
            np.divide(self._sa, self._n, out=self._ba)
            np.divide(self._sw, self._n, out=self._bw)
        np.subtract(accel, self._ba, out=out_a)
        np.subtract(omega, self._bw, out=out_w)

    def batch(self, fz_n, accel, omega):
        fz = np.asarray(fz_n, dtype=np.float64)
        a = np.asarray(accel, dtype=np.float64)
        w = np.asarray(omega, dtype=np.float64)
        st = fz >= self.threshold_n
        n = self._n + np.cumsum(st)
        sa = self._sa + np.cumsum(a * st[:, None], axis=0)
        sw = self._sw + np.cumsum(w * st[:, None], axis=0)
        safe = np.maximum(n, 1)[:, None]
        ba = np.where(n[:, None] > 0, sa / safe, self._A0)
        bw = np.where(n[:, None] > 0, sw / safe, 0.0)
        if len(fz):
            self._n, self._sa, self._sw = int(n[-1]), sa[-1].copy(), sw[-1].copy()
            self._ba, self._bw = ba[-1].copy(), bw[-1].copy()
        return a - ba, w - bw
