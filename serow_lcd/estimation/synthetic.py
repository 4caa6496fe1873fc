"""Short, kinematically consistent synthetic logs for estimator tests and benchmarks (not a simulator).

A known smooth base trajectory (sway and bob, small roll/pitch/yaw oscillations, a slow torso motion) and
known world trajectories of the soles (fixed, stepping or sliding) are turned into the streams a robot
would record: leg joint angles by inverse kinematics so that forward kinematics reproduces the soles
exactly, the base IMU's angular rate and specific force by differentiating the IMU frame's world pose
(through the torso joints), mocap and ground truth from the base trajectory, contact labels from the
scenario, and a plausible static F/T split of the robot's weight. Sensor noise from the robot config.

Scenarios: ``sway`` (both feet fixed), ``step`` (the last foot lifts, moves 0.1 m forward and lands),
``slip`` (the last foot slides 0.06 m forward while loaded, label 2 = slip).
"""
from __future__ import annotations

import numpy as np

from ..geometry import so3
from ..geometry.frames import GRAVITY_W
from ..log import (
    LABEL_NO_CONTACT,
    LABEL_SLIP,
    LABEL_STABLE,
    BaseStateStream,
    ImuStream,
    JointStream,
    LabelStream,
    Log,
    PoseStream,
    WrenchStream,
)

SCENARIOS = ("sway", "step", "slip")


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)


class _Scenario:
    def __init__(self, robot, scenario: str, duration_s: float, still_s: float = 0.0):
        self.robot = robot
        self.still_s = still_s
        self.scenario = scenario
        self.T = duration_s
        self.q_ref = robot.reference_joints()
        self.torso = [i for i, n in enumerate(robot.joint_names) if n.startswith("torso")]
        fk = robot.foot_kinematics(self.q_ref, jacobians=False)
        self.p0 = np.array([0.0, 0.0, -min(f.p_bf[2] for f in fk.values())])
        self.feet0 = {k: (f.R_bf.copy(), self.p0 + f.p_bf) for k, f in fk.items()}
        self.moving = robot.feet[-1]
        t1, t2 = still_s + 0.35 * (duration_s - still_s), still_s + 0.65 * (duration_s - still_s)
        self.window = (t1, t2)

    def ramp(self, t):
        return float(_smoothstep((t - self.still_s) / 0.5)) if self.still_s > 0 else 1.0

    def base(self, t):
        w = 2 * np.pi * 0.6
        s = self.ramp(t)
        p = self.p0 + s * np.array([0.02 * np.sin(w * t), 0.03 * np.sin(0.5 * w * t), 0.015 * (np.cos(w * t) - 1)])
        th = s * np.array([0.02 * np.sin(0.7 * w * t), 0.03 * np.sin(0.9 * w * t + 0.3), 0.05 * np.sin(0.4 * w * t)])
        return so3.exp(th), p

    def q_torso(self, t):
        q = self.q_ref[self.torso].copy()
        return q + 0.05 * self.ramp(t) * np.sin(2 * np.pi * 0.3 * t + np.arange(len(q)))

    def foot(self, foot, t):
        R, p = self.feet0[foot]
        if foot != self.moving or self.scenario == "sway":
            return R, p
        t1, t2 = self.window
        s = float(_smoothstep((t - t1) / (t2 - t1)))
        dp = np.array([0.1 * s, 0.0, 0.0]) if self.scenario == "step" else np.array([0.06 * s, 0.0, 0.0])
        if self.scenario == "step":
            dp[2] = 0.04 * np.sin(np.pi * s)
        return R, p + dp

    def label(self, foot, t):
        t1, t2 = self.window
        if foot == self.moving and self.scenario != "sway" and t1 < t < t2:
            return LABEL_NO_CONTACT if self.scenario == "step" else LABEL_SLIP
        return LABEL_STABLE


def _ik(robot, q, targets, iters=6):
    """Leg joints so that each sole's pose in the base frame equals ``targets[foot] = (R_bf, p_bf)``."""
    for _ in range(iters):
        fk = robot.foot_kinematics(q)
        worst = 0.0
        for k, (R_t, p_t) in targets.items():
            f = fk[k]
            e = np.concatenate([p_t - f.p_bf, so3.log(R_t @ f.R_bf.T)])
            worst = max(worst, float(np.abs(e).max()))
            cols = np.flatnonzero(np.abs(f.J_bf).sum(axis=0) > 1e-12)
            cols = [c for c in cols if not robot.joint_names[c].startswith("torso")]
            dq, *_ = np.linalg.lstsq(f.J_bf[:, cols], e, rcond=None)
            q[cols] += dq
        if worst < 1e-11:
            break
    return q


def synthetic_log(robot, scenario: str = "sway", duration_s: float = 3.0, rate_hz: float = 500.0,
                  mocap_rate_hz: float = 200.0, seed: int = 0, noise: bool = True, still_s: float = 0.3,
                  gyro_bias=(0.002, -0.001, 0.0015), accel_bias=(0.02, -0.01, 0.015)) -> Log:
    """A synthetic log of ``scenario`` (see the module docstring) for ``robot``; stamps from 1 s. The robot
    stands still for the first ``still_s`` seconds, then the motion ramps in over 0.5 s."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown synthetic scenario '{scenario}' (known: {', '.join(SCENARIOS)})")
    rng = np.random.default_rng(seed)
    sc = _Scenario(robot, scenario, duration_s, still_s)
    n = round(duration_s * rate_hz) + 1
    ts = np.arange(n) / rate_hz
    t_ns = (1_000_000_000 + np.round(ts * 1e9)).astype(np.int64)
    nz = robot.config.noise or {}
    q = sc.q_ref.copy()
    Q = np.empty((n, robot.nj))
    omega, accel = np.empty((n, 3)), np.empty((n, 3))
    p_b, q_b, v_b, w_b = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))
    h = 1e-4

    def imu_pose(t):
        R_wb, p_wb = sc.base(t)
        qq = sc.q_ref.copy()
        qq[sc.torso] = sc.q_torso(t)
        R_bi, p_bi = robot.imu_pose(qq)
        return R_wb @ R_bi, p_wb + R_wb @ p_bi

    for k, t in enumerate(ts):
        R_wb, p_wb = sc.base(t)
        q[sc.torso] = sc.q_torso(t)
        targets = {}
        for foot in robot.feet:
            R_wf, p_wf = sc.foot(foot, t)
            targets[foot] = (R_wb.T @ R_wf, R_wb.T @ (p_wf - p_wb))
        q = _ik(robot, q, targets)
        Q[k] = q
        (Rm, pm), (R0, p0), (Rp, pp) = imu_pose(t - h), imu_pose(t), imu_pose(t + h)
        omega[k] = so3.log(Rm.T @ Rp) / (2 * h)
        a_w = (pp - 2 * p0 + pm) / (h * h)
        accel[k] = R0.T @ (a_w - GRAVITY_W)
        (Rbm, pbm), (Rbp, pbp) = sc.base(t - h), sc.base(t + h)
        p_b[k], q_b[k] = p_wb, so3.R_to_quat_xyzw(R_wb)
        v_b[k] = (pbp - pbm) / (2 * h)
        w_b[k] = so3.log(Rbm.T @ Rbp) / (2 * h)
    if noise:
        sq = np.sqrt(rate_hz)
        omega = omega + np.asarray(gyro_bias) + rng.normal(0, nz.get("gyro_noise_rad_s_sqrt_hz", 5e-4) * sq, (n, 3))
        accel = accel + np.asarray(accel_bias) + rng.normal(0, nz.get("accel_noise_m_s2_sqrt_hz", 8e-4) * sq, (n, 3))
        Qm = Q + rng.normal(0, nz.get("encoder_noise_rad", 1e-4), Q.shape)
    else:
        Qm = Q
    imu = ImuStream(t_ns=t_ns, omega=omega, accel=accel, frame_id=robot.config.imu_frame)
    joints = JointStream(t_ns=t_ns, names=tuple(robot.joint_names), q=Qm)
    ft, labels, foot_imu = {}, {}, {}
    for foot in robot.feet:
        lab = np.array([sc.label(foot, t) for t in ts], dtype=np.int8)
        loaded = lab != LABEL_NO_CONTACT
        share = np.where(loaded, 1.0, 0.0)
        others = sum(np.array([sc.label(f, t) != LABEL_NO_CONTACT for t in ts], dtype=float) for f in robot.feet)
        fz = robot.weight_n * share / np.maximum(others, 1.0)
        R_wf = sc.feet0[foot][0]
        force = (R_wf.T @ np.stack([np.zeros(n), np.zeros(n), fz])).T + rng.normal(0, 1.0, (n, 3))
        torque = rng.normal(0, 0.1, (n, 3))
        ft[foot] = WrenchStream(t_ns=t_ns, force=force, torque=torque, frame_id=robot.config.feet[foot].ft_frame)
        labels[foot] = LabelStream(t_ns=t_ns, label=lab, mu=np.where(lab == LABEL_SLIP, 0.1, 0.8), f_normal=fz)
        g_f = R_wf.T @ -GRAVITY_W
        foot_imu[foot] = ImuStream(t_ns=t_ns, omega=rng.normal(0, 1e-3, (n, 3)), accel=g_f + rng.normal(0, 0.01, (n, 3)),
                                   frame_id=robot.config.feet[foot].sole_frame)
    step = max(1, round(rate_hz / mocap_rate_hz))
    mi = np.arange(0, n, step)
    mp = p_b[mi] + (rng.normal(0, nz.get("mocap_position_noise_m", 1e-3), (len(mi), 3)) if noise else 0.0)
    mq = q_b[mi].copy()
    if noise:
        s_o = nz.get("mocap_orientation_noise_rad", 1.7e-3)
        mq = np.array([so3.R_to_quat_xyzw(so3.quat_xyzw_to_R(qq) @ so3.exp(rng.normal(0, s_o, 3))) for qq in mq])
    mocap = PoseStream(t_ns=t_ns[mi], p_wb=mp, quat_wb=mq)
    gt = BaseStateStream(t_ns=t_ns, p_wb=p_b, quat_wb=q_b, v_wb=v_b, omega_b=w_b)
    return Log(base_imu=imu, joints=joints, ft=ft, foot_imu=foot_imu, mocap=mocap, ground_truth=gt, labels=labels,
               meta={"robot": robot.config.name, "scenario": f"synthetic-{scenario}", "seed": seed,
                     "duration_s": duration_s})
