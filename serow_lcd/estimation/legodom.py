"""``leg-odometry``: the base pose from the feet in stable contact and the leg kinematics alone.

A baseline with no filter: what the joint encoders and the contact source give without the IMU's dynamics.
At every joint sample, each foot with P(stable) >= 0.5 and a world anchor ``(R_wf, p_wf)`` gives a base pose
through its kinematics ``(R_bf, p_bf)`` (base frame, :meth:`serow_lcd.robot.Robot.foot_kinematics`):

    R_wb = R_wf R_bf^T,    p_wb = p_wf - R_wb p_bf

The base pose is the P(stable)-weighted mean of these (positions averaged; rotations averaged in the
tangent space of the first). A foot that becomes stable is anchored at its kinematic pose from that base
pose, so the anchors chain from step to step: the drift is that of the kinematics at each touchdown.

Orientation comes from the flat feet among them (``contact: flat``); with only point feet, or no foot stable,
the base orientation is carried on by the base gyro (through the IMU mount, bias from the initial state),
and with no foot stable the position moves on at the mean velocity of the last 0.1 s before. No covariance is estimated (``cov_diag`` has no columns);
``v_wb`` is the backward difference of ``p_wb``. The first pose comes from
:func:`~serow_lcd.estimation.base.initial_state`, as for the other back ends.
"""
from __future__ import annotations

import numpy as np

from ..geometry import so3
from .base import (
    Estimator,
    EstimatorInputs,
    InitialState,
    Trajectory,
    initial_state,
    register_estimator,
)


def _gyro_orientations(inputs: EstimatorInputs, t_ns: np.ndarray, b_g: np.ndarray) -> np.ndarray:
    """The IMU orientation ``R_i0_i(t)`` (N,3,3) at each stamp of ``t_ns`` relative to the first, from the
    base gyro (bias ``b_g`` removed), each reading held until the next."""
    ti = inputs.imu.t_ns
    om = inputs.imu.omega - np.asarray(b_g, dtype=float)
    cuts = np.union1d(t_ns, ti[(ti > t_ns[0]) & (ti < t_ns[-1])])
    reading = np.clip(np.searchsorted(ti, cuts[:-1], side="right") - 1, 0, len(ti) - 1)
    dt = np.diff(cuts).astype(np.float64) * 1e-9
    Rc = np.empty((len(cuts), 3, 3))
    Rc[0] = np.eye(3)
    for j in range(len(dt)):
        Rc[j + 1] = Rc[j] @ so3.exp(om[reading[j]] * dt[j])
    return Rc[np.searchsorted(cuts, t_ns)]


HOLD_WINDOW_NS = 100_000_000  # the velocity carried through a stretch without a stable foot: over the last 0.1 s


def _recent_velocity(t_ns: np.ndarray, p: np.ndarray, window_ns: int) -> np.ndarray:
    """Mean velocity (3,) m/s of positions ``p`` over the last ``window_ns`` of stamps ``t_ns`` (zero if
    fewer than two samples)."""
    if len(t_ns) < 2:
        return np.zeros(3)
    j = int(np.searchsorted(t_ns, int(t_ns[-1]) - window_ns))
    j = min(j, len(t_ns) - 2)
    return (p[-1] - p[j]) / ((int(t_ns[-1]) - int(t_ns[j])) * 1e-9)


@register_estimator("leg-odometry")
class LegOdometry(Estimator):
    """Leg odometry (see the module docstring). Options: ``use_mocap_init`` (default True)."""

    name = "leg-odometry"

    def __init__(self, robot, weighting: str = "prob", use_mocap_init: bool = True, **options):
        super().__init__(robot, weighting, **options)
        self.use_mocap_init = use_mocap_init
        self.feet = list(robot.feet)
        self.flat = {f: robot.config.feet[f].contact == "flat" for f in self.feet}

    def run(self, inputs: EstimatorInputs, init: InitialState | None = None) -> Trajectory:
        if init is None:
            init = initial_state(inputs, self.robot, use_mocap=self.use_mocap_init)
        t0 = int(init.t_ns)
        k0 = int(np.clip(np.searchsorted(inputs.t_kin_ns, t0, side="right") - 1, 0, len(inputs.t_kin_ns) - 1))
        t = inputs.t_kin_ns[k0:].copy()
        t[0] = max(int(t[0]), t0)
        q = inputs.q_j[k0:]
        Rg = _gyro_orientations(inputs, t, init.b_g)
        n = len(t)
        R_wb, p_wb = np.empty((n, 3, 3)), np.empty((n, 3))
        R, p = np.asarray(init.R_wb, dtype=float).copy(), np.asarray(init.p_wb, dtype=float).copy()
        anchors: dict = {}
        counters = {"touchdowns": 0, "no_stable_foot": 0, "gyro_orientation": 0}
        R_bi_prev = None
        counters_run, v_hold = 0, np.zeros(3)  # joint samples since the last stable foot; velocity carried on
        for k in range(n):
            kin = self.robot.foot_kinematics(q[k], jacobians=False)
            R_bi, _ = self.robot.imu_pose(q[k])
            if k > 0:  # orientation carried by the gyro: the fallback when no flat foot is stable
                R_gyro = R @ R_bi_prev @ (Rg[k - 1].T @ Rg[k]) @ R_bi.T
            else:
                R_gyro = R
            R_bi_prev = R_bi
            stable = {f: float(inputs.p_stable[f][k0 + k]) for f in self.feet
                      if inputs.p_stable[f][k0 + k] >= 0.5}
            have = [f for f in stable if f in anchors]
            for f in list(anchors):
                if f not in stable:
                    del anchors[f]  # lifted or unstable: re-anchored at its next touchdown
            if k > 0 and have:
                w = np.array([stable[f] for f in have])
                w = w / w.sum()
                flat = [f for f in have if self.flat[f]]
                if flat:
                    Rs = [anchors[f][0] @ kin[f].R_bf.T for f in flat]
                    wf = np.array([stable[f] for f in flat])
                    d = sum(wi * so3.log(Rs[0].T @ Ri) for wi, Ri in zip(wf / wf.sum(), Rs))
                    R = Rs[0] @ so3.exp(d)
                else:
                    R = R_gyro
                    counters["gyro_orientation"] += 1
                p = sum(wi * (anchors[f][1] - R @ kin[f].p_bf) for wi, f in zip(w, have))
            elif k > 0:  # no foot to stand on: orientation from the gyro, position at the latest velocity
                if counters_run == 0:
                    v_hold = _recent_velocity(t[:k], p_wb[:k], HOLD_WINDOW_NS)
                R = R_gyro
                p = p + v_hold * ((int(t[k]) - int(t[k - 1])) * 1e-9)
                counters["no_stable_foot"] += 1
            counters_run = counters_run + 1 if (k > 0 and not have) else 0
            for f in stable:
                if f not in anchors:
                    anchors[f] = (R @ kin[f].R_bf, p + R @ kin[f].p_bf)
                    counters["touchdowns"] += k > 0
            R_wb[k], p_wb[k] = R, p
        v_wb = np.zeros((n, 3))
        if n > 1:
            v_wb[1:] = np.diff(p_wb, axis=0) / (np.diff(t).astype(float)[:, None] * 1e-9)
        traj = Trajectory(t_ns=t, p_wb=p_wb, quat_wb=so3.Rs_to_quats_xyzw(R_wb), v_wb=v_wb, cov_diag=np.zeros((n, 0)),
                          info=dict(counters, init=init.source, weighting=self.weighting,
                                    contact_source=inputs.contact_source))
        traj.check_finite()
        return traj
