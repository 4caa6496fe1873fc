"""The common time grid of the consistency checks: the log's streams resampled onto a uniform grid over the
joints' span, with forward kinematics (soles and IMU in the base frame) at every point.

Frames: ``R_bf``/``p_bf`` sole f in the base frame b, ``R_bi``/``p_bi`` the IMU sensor frame i (with the
config's mount rotation) in b, ``R_wb`` the mocap base orientation in the world w. Units SI; ``gyro`` rad/s
and ``accel`` m/s^2 as the log gives them (after any unit correction the checks decided on).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import so3
from ..log import Log
from . import limits as L
from .signals import resample, resample_quats, take_columns


@dataclass
class Grid:
    t_ns: np.ndarray                 # (M,) uniform stamps
    dt_s: float
    q: np.ndarray                    # (M, nj) joint positions in the robot's order, rad
    valid_q: np.ndarray              # (M,) inside the joints' span and not in a gap
    R_bf: dict                       # foot -> (M,3,3)
    p_bf: dict                       # foot -> (M,3) m
    R_bi: np.ndarray                 # (M,3,3)
    p_bi: np.ndarray                 # (M,3) m
    gyro: np.ndarray                 # (M,3) rad/s, IMU frame
    accel: np.ndarray                # (M,3) m/s^2, IMU frame (specific force)
    valid_imu: np.ndarray
    force: dict                      # foot -> (M,3) N in the F/T frame (as logged)
    valid_ft: dict
    R_wb: np.ndarray | None = None   # (M,3,3) mocap base orientation
    p_wb: np.ndarray | None = None   # (M,3) mocap base position (log units)
    valid_mocap: np.ndarray | None = None
    extra: dict = field(default_factory=dict)  # quantities the checks share, computed once (memo)

    def __len__(self) -> int:
        return len(self.t_ns)

    def memo(self, key, fn):
        """``fn()``, computed once per grid and ``key`` (a filtered gyro or a rate several checks use); the
        result is shared, never to be modified in place."""
        if key not in self.extra:
            self.extra[key] = fn()
        return self.extra[key]

    def forget(self, *kinds) -> None:
        """Drop the :meth:`memo` entries whose key starts with one of ``kinds`` (memory on long logs)."""
        for key in [k for k in self.extra if isinstance(k, tuple) and k[0] in kinds]:
            del self.extra[key]

    def n(self, seconds: float) -> int:
        """A window of ``seconds`` in grid samples (at least 1)."""
        return max(1, round(seconds / self.dt_s))


def grid_rate_hz(joint_rate_hz: float, duration_s: float) -> float:
    rate = min(L.GRID_MAX_RATE_HZ, joint_rate_hz)
    if duration_s * rate > L.GRID_MAX_SAMPLES:
        rate = max(L.GRID_MIN_RATE_HZ, L.GRID_MAX_SAMPLES / duration_s)
    return rate


def resampled_joints(log: Log, robot, t_ns: np.ndarray, q_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions in the robot's order (the reference posture where the log lacks a joint), the log's
    multiplied by ``q_scale`` (a degrees-to-radians correction), resampled onto the stamps ``t_ns`` (M,)
    (:func:`resample`, the joints sorted by stamp): ``(q (M, nj) rad, valid (M,))``. Only the log's columns
    are interpolated (the reference columns are constants, which interpolate to themselves), and the log's
    arrays are not copied when its joints are model joints in order, sorted, in radians."""
    lookup = {n: i for i, n in enumerate(robot.joint_names)}
    cols, src = [], []
    for k, n in enumerate(log.joints.names):
        if n in lookup:
            cols.append(lookup[n])
            src.append(k)
    q_log = take_columns(log.joints.q, src)
    if q_scale != 1.0:
        q_log = q_log * q_scale
    t_src = log.joints.t_ns
    if not (np.diff(t_src) >= 0).all():
        order = np.argsort(t_src, kind="stable")
        t_src, q_log = t_src[order], q_log[order]
    q_res, valid = resample(t_src, q_log, t_ns, L.GAP_FACTOR)
    ref = np.asarray(robot.reference_joints(), dtype=float)
    if sorted(cols) == list(range(len(ref))):  # every model joint logged: the columns put in the robot's order
        # by one gather along the rows (a column scatter into a (M, nj) array is several times slower)
        return np.take(q_res, np.argsort(cols), axis=1), valid
    q = np.tile(ref, (len(t_ns), 1))
    q[:, cols] = q_res
    return q, valid


def build_grid(log: Log, robot, q_scale: float = 1.0, accel_scale: float = 1.0, gyro_scale: float = 1.0,
               mocap_scale: float = 1.0) -> Grid | None:
    """The grid over the joints' span (None when the joints or the IMU have fewer than 3 samples)."""
    js, imu = log.joints, log.base_imu
    if len(js) < 3 or len(imu) < 3:
        return None
    order = np.argsort(js.t_ns, kind="stable")
    tj = js.t_ns[order]
    d = np.diff(tj)
    med = float(np.median(d[d > 0])) if (d > 0).any() else 0.0
    if med <= 0:
        return None
    span_s = (int(tj[-1]) - int(tj[0])) * 1e-9
    rate = grid_rate_hz(1e9 / med, span_s)
    dt_ns = round(1e9 / rate)
    t = np.arange(int(tj[0]), int(tj[-1]) + 1, dt_ns, dtype=np.int64)
    q, valid_q = resampled_joints(log, robot, t, q_scale)
    feet = list(robot.feet)
    fk, (R_bi, p_bi) = robot.sensor_poses(q)
    R_bf = {f: fk[f][0] for f in feet}
    p_bf = {f: fk[f][1] for f in feet}
    ti = np.sort(imu.t_ns)
    oi = np.argsort(imu.t_ns, kind="stable")
    gyro, valid_imu = resample(ti, imu.omega[oi] * gyro_scale, t, L.GAP_FACTOR)
    accel, _ = resample(ti, imu.accel[oi] * accel_scale, t, L.GAP_FACTOR)
    force, valid_ft = {}, {}
    for f in feet:
        w = log.ft[f]
        ow = np.argsort(w.t_ns, kind="stable")
        force[f], valid_ft[f] = resample(w.t_ns[ow], w.force[ow], t, L.GAP_FACTOR)
    g = Grid(t_ns=t, dt_s=dt_ns * 1e-9, q=q, valid_q=valid_q, R_bf=R_bf, p_bf=p_bf, R_bi=R_bi, p_bi=p_bi,
             gyro=gyro, accel=accel, valid_imu=valid_imu, force=force, valid_ft=valid_ft)
    mc = log.mocap
    if mc is not None and len(mc) >= 3 and np.isfinite(mc.quat_wb).all() and np.isfinite(mc.p_wb).all():
        om = np.argsort(mc.t_ns, kind="stable")
        qm, g.valid_mocap = resample_quats(mc.t_ns[om], mc.quat_wb[om], t, L.GAP_FACTOR)
        g.R_wb = so3.quats_xyzw_to_Rs(qm)
        g.p_wb, _ = resample(mc.t_ns[om], mc.p_wb[om] * mocap_scale, t, L.GAP_FACTOR)
    return g


def shift_rotations(t_ns: np.ndarray, R: np.ndarray, d_s: float) -> np.ndarray:
    """Rotations (M,3,3) on the grid ``t_ns`` delayed by ``d_s``: the value at t is R(t - d_s) (held at the
    ends)."""
    q, _ = resample_quats(t_ns, so3.Rs_to_quats_xyzw(R), t_ns - round(d_s * 1e9), np.inf)
    return so3.quats_xyzw_to_Rs(q)
