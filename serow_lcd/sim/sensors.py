"""Sensor noise models (paper table "Simulation noise standard deviations"; densities from the robot config).

Continuous-time densities become discrete standard deviations at the sample rate ``f`` (Hz):
white noise ``sigma_d = sigma_c * sqrt(f)``; bias random walk step ``sigma_b * sqrt(1/f)`` per sample.
(At 100 Hz this reproduces the paper's "Discrete" column: 0.0008 m/s^2/sqrt(Hz) -> 0.008 m/s^2.)
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..geometry import so3


@dataclass
class NoiseSpec:
    """Discrete per-sample noise for one 3-axis quantity: white std and bias random-walk step std."""

    white: float
    bias_step: float = 0.0


def noise_specs(noise: dict, imu_rate_hz: float, ft_rate_hz: float) -> dict:
    """Discrete noise of every sensor from the config's continuous densities (SI units)."""
    def g(k, default=0.0):
        return float(noise.get(k, default))
    si, sf = np.sqrt(imu_rate_hz), np.sqrt(ft_rate_hz)
    return {
        "accel": NoiseSpec(g("accel_noise_m_s2_sqrt_hz") * si, g("accel_bias_rw_m_s3_sqrt_hz") / si),
        "gyro": NoiseSpec(g("gyro_noise_rad_s_sqrt_hz") * si, g("gyro_bias_rw_rad_s2_sqrt_hz") / si),
        "force": NoiseSpec(g("ft_force_noise_n_sqrt_hz") * sf, g("ft_force_bias_rw_n_s_sqrt_hz") / sf),
        "torque": NoiseSpec(g("ft_torque_noise_nm_sqrt_hz") * sf, g("ft_torque_bias_rw_nm_s_sqrt_hz") / sf),
        "encoder_q": NoiseSpec(g("encoder_noise_rad")),
        "encoder_v": NoiseSpec(g("encoder_velocity_noise_rad_s")),
        "effort": NoiseSpec(g("effort_noise_nm")),
        "mocap_p": NoiseSpec(g("mocap_position_noise_m")),
        "mocap_R": NoiseSpec(g("mocap_orientation_noise_rad")),
    }


def corrupt(clean: np.ndarray, spec: NoiseSpec, rng: np.random.Generator, bias0=None):
    """``clean`` (N, d) plus a bias random walk (starting at ``bias0``, default 0) and white noise.
    Returns ``(measured, bias)``, both (N, d)."""
    clean = np.asarray(clean, dtype=float)
    n, d = clean.shape
    if spec.bias_step > 0:
        steps = rng.normal(0.0, spec.bias_step, size=(n, d))
        bias = np.cumsum(steps, axis=0)
    else:
        bias = np.zeros((n, d))
    if bias0 is not None:
        bias = bias + np.asarray(bias0, dtype=float)
    white = rng.normal(0.0, spec.white, size=(n, d)) if spec.white > 0 else 0.0
    return clean + bias + white, bias


def perturb_quaternions(quat_xyzw: np.ndarray, std_rad: float, rng: np.random.Generator) -> np.ndarray:
    """Right-multiply each orientation by exp(w), w ~ N(0, std^2 I3) (a small rotation in the body frame)."""
    if std_rad <= 0:
        return np.asarray(quat_xyzw, dtype=float).copy()
    dR = so3.exps(rng.normal(0.0, std_rad, size=(len(quat_xyzw), 3)))
    q = so3.Rs_to_quats_xyzw(so3.quats_xyzw_to_Rs(quat_xyzw) @ dR)
    # keep a continuous sign (w >= 0 like the input where possible)
    flip = np.sum(q * quat_xyzw, axis=1) < 0
    q[flip] *= -1
    return q


# Sensor resolution: every recorded value is rounded to a power-of-two step far below its noise (or, for
# ground truth, far below any error that matters). This models ADC / encoder resolution and lets logs
# compress (the low mantissa bits become zeros). Steps in SI units.
RESOLUTION = {
    "accel": 2.0 ** -14,      # 6.1e-5 m/s^2   (white noise 0.018 m/s^2 at 500 Hz)
    "gyro": 2.0 ** -16,       # 1.5e-5 rad/s   (0.011 rad/s)
    "force": 2.0 ** -8,       # 3.9e-3 N       (1.6 N)
    "torque": 2.0 ** -12,     # 2.4e-4 N m     (0.067 N m)
    "encoder_q": 2.0 ** -20,  # 9.5e-7 rad     (1e-4 rad)
    "encoder_v": 2.0 ** -14,  # 6.1e-5 rad/s   (0.01 rad/s)
    "effort": 2.0 ** -10,     # 9.8e-4 N m     (0.1 N m)
    "position": 2.0 ** -20,   # 9.5e-7 m       (ground truth and mocap positions)
    "velocity": 2.0 ** -18,   # 3.8e-6 m/s, rad/s (ground truth)
    "quat": 2.0 ** -22,       # 2.4e-7         (ground truth and mocap quaternions; renormalised)
    "f_normal": 2.0 ** -8,    # labels' normal force
}


def quantize(x: np.ndarray, step: float) -> np.ndarray:
    """Round to the nearest multiple of ``step`` (a power of two keeps the result exact in binary)."""
    return np.round(np.asarray(x, dtype=float) / step) * step


def quantize_quat(q: np.ndarray) -> np.ndarray:
    q = quantize(q, RESOLUTION["quat"])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@dataclass
class RealSensorEffects:
    """What real robots' sensors add to the paper's noise model (a scenario's optional ``sensors:`` section).
    Each value is a standard deviation (0 = off), drawn from the seed:

    * ``foot_imu_gyro_noise_rad_s``, ``foot_imu_accel_noise_m_s2``: extra white noise per foot IMU sample (real
      TALOS foot IMUs show 0.02-0.08 rad/s of gyro noise in stance, against 0.011 rad/s of the paper's model);
    * ``ft_force_offset_n``, ``ft_torque_offset_nm``: a constant offset per F/T axis for the whole walk (an
      uncalibrated sensor); ``ft_scale_std``: a per-foot gain error ``1 + N(0, std)`` on force and torque;
    * ``stamp_jitter_s``: every sensor message (base and foot IMUs, joints, F/T; each stream its own draw) is
      stamped ``|N(0, std)|`` after its sampling time (a driver that stamps on receipt; clipped to 40 % of the
      period, so the order holds); the values are those at the sampling time. Ground truth, mocap and labels keep
      exact stamps.
    """

    foot_imu_gyro_noise_rad_s: float = 0.0
    foot_imu_accel_noise_m_s2: float = 0.0
    ft_force_offset_n: float = 0.0
    ft_torque_offset_nm: float = 0.0
    ft_scale_std: float = 0.0
    stamp_jitter_s: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)

    def apply(self, streams: dict, rng: np.random.Generator) -> dict:
        """The measured streams (``Log`` keyword arguments, as ``sim.api`` builds them) with these effects.
        Values stay at the resolution they had only where no effect applies (added noise is not re-quantised)."""
        from dataclasses import replace

        out = dict(streams)
        out["foot_imu"] = {k: replace(s, omega=s.omega + rng.normal(0.0, self.foot_imu_gyro_noise_rad_s, s.omega.shape),
                                      accel=s.accel + rng.normal(0.0, self.foot_imu_accel_noise_m_s2, s.accel.shape))
                           for k, s in streams["foot_imu"].items()}
        ft = {}
        for k, s in streams["ft"].items():
            gain = 1.0 + rng.normal(0.0, self.ft_scale_std)
            ft[k] = replace(s, force=gain * s.force + rng.normal(0.0, self.ft_force_offset_n, 3),
                            torque=gain * s.torque + rng.normal(0.0, self.ft_torque_offset_nm, 3))
        out["ft"] = ft
        if self.stamp_jitter_s > 0:
            def jitter(s):
                period = float(np.median(np.diff(s.t_ns))) if len(s.t_ns) > 1 else 0.0
                dt = np.minimum(np.abs(rng.normal(0.0, self.stamp_jitter_s * 1e9, len(s.t_ns))), 0.4 * period)
                return replace(s, t_ns=s.t_ns + np.round(dt).astype(np.int64))
            out["base_imu"] = jitter(out["base_imu"])
            out["joints"] = jitter(out["joints"])
            out["foot_imu"] = {k: jitter(s) for k, s in out["foot_imu"].items()}
            out["ft"] = {k: jitter(s) for k, s in out["ft"].items()}
        return out
