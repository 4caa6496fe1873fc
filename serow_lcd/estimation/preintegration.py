"""What the factor-graph back ends share: GTSAM's IMU preintegration parameters from our noise densities,
keyframe selection with per-interval contact weights, the base-IMU readings cut into preintegration
segments, and gtsam error messages on one line. Used by :mod:`.graph` and :mod:`.peers`."""
from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np

from ..errors import ConfigError
from ..geometry.frames import GRAVITY_M_S2
from .base import EstimationError, EstimatorInputs
from .models import NoiseParams, contact_scales


def preintegration_params(noise: NoiseParams, integration_sigma: float = 1e-4, combined: bool = True):
    """GTSAM preintegration parameters (z up, gravity :data:`GRAVITY_M_S2`) from the noise densities:
    gyro and accelerometer white noise, an integration noise ``integration_sigma``, and (``combined``: for
    ``CombinedImuFactor``) the bias random walks."""
    pp = (gtsam.PreintegrationCombinedParams if combined else gtsam.PreintegrationParams).MakeSharedU(GRAVITY_M_S2)
    I3 = np.eye(3)
    pp.setGyroscopeCovariance(I3 * noise.gyro_noise_rad_s_sqrt_hz ** 2)
    pp.setAccelerometerCovariance(I3 * noise.accel_noise_m_s2_sqrt_hz ** 2)
    pp.setIntegrationCovariance(I3 * integration_sigma ** 2)
    if combined:
        pp.setBiasOmegaCovariance(I3 * noise.gyro_bias_rw_rad_s2_sqrt_hz ** 2)
        pp.setBiasAccCovariance(I3 * noise.accel_bias_rw_m_s3_sqrt_hz ** 2)
    return pp


def gtsam_error_text(e: Exception) -> str:
    """A gtsam exception's message on one line (its first sentence, with the variable it names)."""
    words = " ".join(str(e).split())
    cut = words.find(" Thrown when")
    return words[:cut] if cut > 0 else words[:200]


@dataclass
class Keyframes:
    """Keyframe stamps (joint stamps), their joint indices, and the per-interval contact weights."""

    t_ns: np.ndarray          # (K,)
    kin_idx: np.ndarray       # (K,) index into inputs.t_kin_ns
    weight: dict              # foot -> (K,) weight of the interval ending at keyframe k (k >= 1)


INTERVAL_WEIGHTS = ("harmonic", "mean", "min")


def select_keyframes(inputs: EstimatorInputs, t0_ns: int, rate_hz: float, weighting: str, p_min: float,
                     interval_weight: str = "harmonic") -> Keyframes:
    """Keyframes at joint stamps at least ``1/rate_hz`` apart (within a quarter joint period), the first at
    ``t0_ns`` (the joint sample at or before it supplies its kinematics). A keyframe interval's contact weight
    is the harmonic mean of ``contact_scale(p)`` over the joint samples in it: the contact random walk of the
    interval is then exactly the EKF's, ``Q dt_i / w_i`` summed over the samples."""
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ConfigError(f"graph: keyframe rate must be a positive number of Hz, got {rate_hz}")
    tk = inputs.t_kin_ns
    if len(tk) < 2:
        raise EstimationError("graph: fewer than 2 joint samples; no keyframes to build")
    dt_kin = float(np.median(np.diff(tk)))
    period = 1e9 / rate_hz
    tol = 0.25 * dt_kin
    i0 = int(np.clip(np.searchsorted(tk, t0_ns, side="right") - 1, 0, len(tk) - 1))
    t_imu_end = int(inputs.imu.t_ns[-1])
    stamps, idx = [int(t0_ns)], [i0]
    last = float(t0_ns)
    for i in range(i0 + 1, len(tk)):
        t = int(tk[i])
        if t > t_imu_end:
            break
        if t - last >= period - tol and t > stamps[-1]:
            stamps.append(t)
            idx.append(i)
            last = t
    if len(stamps) < 2:
        raise EstimationError(f"graph: the log is too short for keyframes at {rate_hz:g} Hz")
    stamps, idx = np.asarray(stamps, dtype=np.int64), np.asarray(idx)
    weight = {}
    for f, p in inputs.p_stable.items():
        w_s = contact_scales(p, weighting, p_min)
        w = np.ones(len(stamps))
        a, b = idx[:-1] + 1, idx[1:] + 1  # joint samples in (t_{k-1}, t_k] of each interval k >= 1
        n = b - a
        # the contact random walk accumulated over the interval with each joint sample's weight (the EKF's
        # process noise summed over the interval): sum(Q dt_i / w_i) = Q dt / w_harmonic
        if interval_weight == "min":
            w[1:] = [np.min(w_s[i:j]) if j > i else w_s[j - 1] for i, j in zip(a, b)]
        else:
            v = 1.0 / w_s if interval_weight == "harmonic" else w_s
            cs = np.concatenate([[0.0], np.cumsum(v)])
            mean = (cs[b] - cs[a]) / np.maximum(n, 1)
            w[1:] = np.where(n > 0, 1.0 / mean if interval_weight == "harmonic" else mean, w_s[b - 1])
        weight[f] = w
    return Keyframes(t_ns=stamps, kin_idx=idx, weight=weight)


class ImuSegments:
    """The base-IMU readings cut at every IMU and keyframe stamp: for each piece its length and the reading
    interpolated (linearly between samples, held beyond the ends) to its middle.

    With ``imu_gap_ns`` (> 0), samples further apart than that leave a gap: its first ``imu_gap_ns`` holds
    the reading before it, the rest is *blind* (``blind`` per segment: :meth:`integrate` takes the
    constant-velocity readings there). ``saturation`` (a :class:`~serow_lcd.estimation.degraded.Saturation`)
    flags the segments whose reading comes from a clipped sample (``sat_accel``, ``sat_gyro``)."""

    def __init__(self, inputs: EstimatorInputs, kf_t_ns: np.ndarray, imu_gap_ns: int = 0, saturation=None):
        ti = inputs.imu.t_ns
        t0, t1 = int(kf_t_ns[0]), int(kf_t_ns[-1])
        inner = ti[(ti > t0) & (ti < t1)]
        cuts = np.union1d(inner, kf_t_ns)
        gaps = np.zeros(0, dtype=np.int64)
        if imu_gap_ns:  # samples gaps[i] and gaps[i] + 1 are more than imu_gap_ns apart: cut where the hold ends
            gaps = np.nonzero(np.diff(ti) > imu_gap_ns)[0]
            holds = ti[gaps] + imu_gap_ns
            cuts = np.union1d(cuts, holds[(holds > t0) & (holds < t1)])
        mid = 0.5 * (cuts[:-1] + cuts[1:]).astype(np.float64)
        tif = ti.astype(np.float64)
        self.dt = np.diff(cuts).astype(np.float64) * 1e-9
        self.omega = np.stack([np.interp(mid, tif, inputs.imu.omega[:, j]) for j in range(3)], axis=1)
        self.accel = np.stack([np.interp(mid, tif, inputs.imu.accel[:, j]) for j in range(3)], axis=1)
        n = len(mid)
        self.blind = np.zeros(n, dtype=bool)
        self.sat_accel = np.zeros(n, dtype=bool)
        self.sat_gyro = np.zeros(n, dtype=bool)
        after = np.searchsorted(ti, mid)  # the sample after each segment's middle (len(ti): none)
        if len(gaps):
            before = np.clip(after - 1, 0, len(ti) - 1)
            inside = (after > 0) & (after < len(ti))
            in_gap = inside & (ti[np.minimum(after, len(ti) - 1)] - ti[before] > imu_gap_ns)
            held = in_gap & (mid - ti[before] <= imu_gap_ns)
            self.blind = in_gap & ~held
            self.omega[held] = inputs.imu.omega[before[held]]  # the reading held, not a bridge across the gap
            self.accel[held] = inputs.imu.accel[before[held]]
        if saturation is not None:
            lo = np.clip(after - 1, 0, len(ti) - 1)
            hi = np.clip(after, 0, len(ti) - 1)
            self.sat_accel = (saturation.accel[lo] | saturation.accel[hi]) & ~self.blind
            self.sat_gyro = (saturation.gyro[lo] | saturation.gyro[hi]) & ~self.blind
        # segment range of each keyframe interval k-1 -> k
        self._sums = None
        self.start = np.searchsorted(cuts, kf_t_ns[:-1])
        self.stop = np.searchsorted(cuts, kf_t_ns[1:])
        self.omega_at_kf = np.stack([np.interp(kf_t_ns.astype(np.float64), tif, inputs.imu.omega[:, j])
                                     for j in range(3)], axis=1)

    def degraded(self, k: int) -> tuple[float, float, float, float]:
        """The interval ending at keyframe k: ``(blind s, (saturated-accel dt)^2 s^2, (saturated-gyro dt)^2,
        length s)``, the sums over its segments (for its preintegration noise)."""
        if self._sums is None:  # running sums over the segments: each interval's sums are two look-ups
            dt = self.dt
            self._sums = np.cumsum(np.stack([dt * self.blind, dt ** 2 * self.sat_accel, dt ** 2 * self.sat_gyro,
                                             dt], axis=1), axis=0)
            self._sums = np.concatenate([np.zeros((1, 4)), self._sums])
        d = self._sums[self.stop[k - 1]] - self._sums[self.start[k - 1]]
        return float(d[0]), float(d[1]), float(d[2]), float(d[3])

    def integrate(self, pim, k: int, blind_reading=None) -> None:
        """Integrate the interval ending at keyframe k (k >= 1) into ``pim``; ``blind_reading``
        ``(omega_m, accel_m)`` replaces the readings of its blind segments."""
        a, b = self.start[k - 1], self.stop[k - 1]
        acc, om, dt = self.accel, self.omega, self.dt
        blind = self.blind
        for j in range(a, b):
            if blind_reading is not None and blind[j]:
                pim.integrateMeasurement(blind_reading[1], blind_reading[0], dt[j])
            else:
                pim.integrateMeasurement(acc[j], om[j], dt[j])


