"""A virtual foot IMU: each sole's angular velocity and specific force, in the sole frame, from the base IMU,
the leg kinematics and the joint velocities (for robots and logs without foot IMUs).

Notation (frames: ``i`` the base IMU sensor frame, ``b`` the base, ``s`` a sole, ``w`` the world; vectors in
the frame named last): the robot model gives, for joint positions ``q_j``, the poses ``(R_bi, p_bi)`` and
``(R_bs, p_bs)`` and their Jacobians ``J_bi``, ``J_bs`` (6, nj) with respect to ``q_j`` (linear rows first, in
the base frame). With the joint velocities ``v_j`` (rad/s) and the base IMU's gyro ``omega_i`` (rad/s) and
specific force ``f_i`` (m/s^2, gravity included as an accelerometer measures it):

* ``R_is = R_bi^T R_bs``; ``r = R_bi^T (p_bs - p_bi)`` the sole's origin relative to the IMU, in the IMU frame;
* ``omega_rel = R_bi^T (J_bs[3:] - J_bi[3:]) v_j`` the sole's angular velocity relative to the IMU;
* ``r_dot = R_bi^T ((J_bs[:3] - J_bi[:3]) v_j - (J_bi[3:] v_j) x (p_bs - p_bi))`` the rate of ``r`` in IMU axes;
* ``u = omega_i x r + r_dot``: the sole's velocity relative to the IMU point, in the world, in IMU axes
  (``d/dt (R_wi r) = R_wi u``), so their relative acceleration is ``R_wi (du/dt + omega_i x u)``;
* **gyro** ``omega_s = R_is^T (omega_i + omega_rel)`` (rad/s, sole frame);
* **accelerometer** ``f_s = R_is^T (f_i + du/dt + omega_i x u)`` (m/s^2, sole frame): the specific force at
  the sole, gravity included, with no world orientation needed (gravity comes in through ``f_i``).

``du/dt`` is a causal smoothed derivative: ``u`` goes through two first-order low-pass stages of time constant
``tau = 1 / (2 pi cutoff_hz)`` (a critically damped second-order filter, per-sample ``dt`` from the stamps, so
jittery logs and gaps are handled) and ``du/dt = (y1 - y2) / tau`` (the derivative of the second stage). A
plain finite difference of ``u`` would turn joint-velocity noise (0.01 rad/s in simulation) into ~10 m/s^2 at
500 Hz. Optionally the gyro goes through one first-order stage (``gyro_cutoff_hz``; default: none). Every
output sample depends only on past and present inputs (causal), so it can run online.

The outputs are at the joint-state stamps (the base IMU is interpolated onto them). When a log's joint
velocities are all exactly zero (not recorded), ``v_j`` is the backward difference of ``q_j``. The base IMU
frame is the robot config's ``imu.frame`` with its mounting rotation, so a wrong IMU frame in the config shows
up here as a wrong virtual IMU.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError, LogError
from ..log import ImuStream, Log, interp_to

DEFAULT_CUTOFF_HZ = 8.0       # accelerometer derivative cutoff (chosen on the simulator: bench/virtual_foot_imu.py)
DEFAULT_GYRO_CUTOFF_HZ = None  # the gyro is not filtered by default
FOOT_IMU_MODES = ("auto", "real", "virtual")


def joint_arrays(log: Log, robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t_ns (N,), q_j (N, nj) rad, v_j (N, nj) rad/s)`` of a log in the robot's joint order (joints the log
    lacks keep the reference posture and zero velocity; the kinematic chains must all be present)."""
    js = log.joints
    if js is None or len(js) < 2:
        raise LogError("virtual foot IMU: the joints stream has fewer than 2 samples")
    if np.any(np.diff(js.t_ns) <= 0):
        raise LogError("virtual foot IMU: joints stamps are not strictly increasing")
    idx = robot.joint_index(js.names)
    need = set(robot.kinematic_joint_indices().tolist())
    lacking = sorted(robot.joint_names[i] for i in need - set(idx.tolist()))
    if lacking:
        raise LogError(f"virtual foot IMU: joints stream lacks joint(s) the leg kinematics need: {', '.join(lacking)}")
    for name in ("q", "v"):
        if not np.all(np.isfinite(getattr(js, name))):
            raise LogError(f"virtual foot IMU: joints field '{name}' has non-finite values")
    q = np.tile(robot.reference_joints(), (len(js), 1))
    q[:, idx] = js.q
    v = np.zeros_like(q)
    if np.any(js.v != 0.0):
        v[:, idx] = js.v
    else:                                   # velocities not recorded: backward difference of the positions
        dt = np.diff(js.t_ns).astype(np.float64) * 1e-9
        dq = np.diff(js.q, axis=0) / dt[:, None]
        v[1:, idx] = dq
        v[0, idx] = dq[0]
    return js.t_ns.copy(), q, v


def _lowpass2_derivative(t_s: np.ndarray, u: np.ndarray, tau: float) -> np.ndarray:
    """Causal smoothed derivative of ``u`` (N, d): two first-order low-pass stages (time constant ``tau`` s,
    per-sample dt) and the second stage's rate ``(y1 - y2) / tau``. Starts at rest on ``u[0]``."""
    n = len(u)
    out = np.zeros_like(u)
    y1 = u[0].copy()
    y2 = u[0].copy()
    a = 1.0 - np.exp(-np.diff(t_s, prepend=t_s[0]) / tau)
    for k in range(1, n):
        y1 += a[k] * (u[k] - y1)
        y2 += a[k] * (y1 - y2)
        out[k] = (y1 - y2) / tau
    return out


def _lowpass1(t_s: np.ndarray, x: np.ndarray, tau: float) -> np.ndarray:
    """Causal first-order low-pass of ``x`` (N, d), time constant ``tau`` s, per-sample dt."""
    out = np.empty_like(x)
    y = x[0].copy()
    out[0] = y
    a = 1.0 - np.exp(-np.diff(t_s, prepend=t_s[0]) / tau)
    for k in range(1, len(x)):
        y += a[k] * (x[k] - y)
        out[k] = y
    return out


def virtual_foot_imu(log: Log, robot, cutoff_hz: float = DEFAULT_CUTOFF_HZ,
                     gyro_cutoff_hz: float | None = DEFAULT_GYRO_CUTOFF_HZ, feet=None) -> dict:
    """``{foot: ImuStream}``: each sole's virtual IMU (``omega`` rad/s and ``accel`` m/s^2 specific force, sole
    frame, gravity included) at the joint stamps, from the log's base IMU, joints and the robot's kinematics
    (module docstring). ``feet`` defaults to the robot's feet."""
    if not (cutoff_hz and cutoff_hz > 0) or (gyro_cutoff_hz is not None and gyro_cutoff_hz <= 0):
        raise ConfigError(f"virtual foot IMU: cutoffs must be positive, got {cutoff_hz} and {gyro_cutoff_hz}")
    imu = log.base_imu
    if imu is None or len(imu) < 2:
        raise LogError("virtual foot IMU: the base_imu stream has fewer than 2 samples")
    for name in ("omega", "accel"):
        if not np.all(np.isfinite(getattr(imu, name))):
            raise LogError(f"virtual foot IMU: base_imu field '{name}' has non-finite values")
    t_ns, q, v = joint_arrays(log, robot)
    omega_i = interp_to(imu.t_ns, imu.omega, t_ns)
    f_i = interp_to(imu.t_ns, imu.accel, t_ns)
    feet = list(robot.feet if feet is None else feet)
    n = len(t_ns)
    R_is = {f: np.empty((n, 3, 3)) for f in feet}
    r = {f: np.empty((n, 3)) for f in feet}
    r_dot = {f: np.empty((n, 3)) for f in feet}
    w_rel = {f: np.empty((n, 3)) for f in feet}
    for k in range(n):
        kin, ik = robot.sensor_kinematics(q[k], jacobians=True)
        Rt = ik.R_bf.T
        v_i = ik.J_bf @ v[k]                     # IMU frame's linear / angular velocity wrt the base (base axes)
        for f in feet:
            fk = kin[f]
            d = fk.p_bf - ik.p_bf
            v_s = fk.J_bf @ v[k]
            R_is[f][k] = Rt @ fk.R_bf
            r[f][k] = Rt @ d
            r_dot[f][k] = Rt @ (v_s[:3] - v_i[:3] - np.cross(v_i[3:], d))
            w_rel[f][k] = Rt @ (v_s[3:] - v_i[3:])
    t_s = (t_ns - t_ns[0]).astype(np.float64) * 1e-9
    tau = 1.0 / (2.0 * np.pi * float(cutoff_hz))
    out = {}
    for f in feet:
        u = np.cross(omega_i, r[f]) + r_dot[f]
        a_rel = _lowpass2_derivative(t_s, u, tau) + np.cross(omega_i, u)
        w = np.einsum("nji,nj->ni", R_is[f], omega_i + w_rel[f])
        if gyro_cutoff_hz is not None:
            w = _lowpass1(t_s, w, 1.0 / (2.0 * np.pi * float(gyro_cutoff_hz)))
        acc = np.einsum("nji,nj->ni", R_is[f], f_i + a_rel)
        fc = robot.config.feet[f]
        out[f] = ImuStream(t_ns=t_ns.copy(), omega=w, accel=acc, frame_id=f"{fc.sole_frame} (virtual)")
    return out


def check_foot_imu_mode(mode: str) -> str:
    if mode not in FOOT_IMU_MODES:
        raise ConfigError(f"foot IMU mode '{mode}' is unknown (known: {', '.join(FOOT_IMU_MODES)})")
    return mode


def has_foot_imu(log: Log, foot: str) -> bool:
    imu = log.foot_imu.get(foot)
    return imu is not None and len(imu) > 0


def with_foot_imu(log: Log, robot, mode: str = "auto", **options) -> Log:
    """``log`` with the foot IMUs a contact source should read: ``auto`` keeps real foot IMUs and adds virtual
    ones (:func:`virtual_foot_imu`) for the feet that have none; ``virtual`` replaces every foot IMU by the
    virtual one; ``real`` keeps the log as it is (a foot without an IMU stays without). Returns the same
    object when nothing changes, else a shallow copy (the log passed in is never modified). The result's
    ``meta["foot_imu_source"]`` maps each foot to ``real`` or ``virtual``."""
    check_foot_imu_mode(mode)
    feet = list(log.ft)
    want = [] if mode == "real" else [f for f in feet if mode == "virtual" or not has_foot_imu(log, f)]
    if not want:
        return log
    if robot is None:
        raise ConfigError("a virtual foot IMU needs the robot (its leg kinematics)")
    missing = [f for f in want if f not in robot.config.feet]
    if missing:
        raise ConfigError(f"virtual foot IMU: robot '{robot.config.name}' has no foot {', '.join(missing)}")
    virt = virtual_foot_imu(log, robot, feet=want, **options)
    foot_imu = {**{f: s for f, s in log.foot_imu.items() if f not in virt}, **virt}
    src = {f: ("virtual" if f in virt else "real") for f in feet if f in foot_imu}
    return Log(base_imu=log.base_imu, joints=log.joints, ft=log.ft, foot_imu=foot_imu, mocap=log.mocap,
               ground_truth=log.ground_truth, labels=log.labels, meta={**log.meta, "foot_imu_source": src})
