"""Every analytic Jacobian of the EKF and its models against finite differences."""
import numpy as np
import pytest

from serow_lcd.estimation.base import InitialState
from serow_lcd.estimation.ekf import ContactEKF
from serow_lcd.estimation.models import (
    NB,
    LegKinematics,
    base_error_jacobian,
    base_outputs,
    foot_from_kinematics,
    predict_foot_in_imu,
)
from serow_lcd.geometry import so3
from serow_lcd.robot import Robot

EPS = 1e-6


@pytest.fixture(scope="module", params=["talos", "icub"])
def robot(request):
    return Robot(request.param)


def _q(robot, seed=0):
    rng = np.random.default_rng(seed)
    return robot.reference_joints() + rng.normal(0, 0.1, robot.nj)


def test_foot_kinematics_matches_full_floating_base_model(robot):
    """The reduced fixed-base model gives the same relative poses as the full floating-base model."""
    import pinocchio as pin

    q = _q(robot, 3)
    qf = robot.full_q(q, p_wb=(0.3, -0.2, 1.0), quat_wb=so3.R_to_quat_xyzw(so3.exp([0.1, -0.2, 0.3])))
    M_b = robot.frame_pose_world(robot.config.base_frame, qf)
    fk = robot.foot_kinematics(q, jacobians=False)
    for k, f in robot.config.feet.items():
        M_f = robot.frame_pose_world(f.sole_frame, qf)
        M = M_b.inverse() * M_f
        assert np.allclose(M.rotation, fk[k].R_bf, atol=1e-10) and np.allclose(M.translation, fk[k].p_bf, atol=1e-10)
    assert isinstance(M_b, pin.SE3)


def test_leg_kinematics_relative_jacobian(robot):
    """d[p_if; theta_if]/dq with theta a right perturbation of R_if (sole frame)."""
    lk = LegKinematics(robot)
    q = _q(robot, 1)
    m = lk.measure(q)
    ref = LegKinematics.relative_pose(robot, q)
    for k, fm in m.feet.items():
        assert np.allclose(fm.R_if, ref[k][0]) and np.allclose(fm.p_if, ref[k][1])
        assert np.all(np.linalg.eigvalsh(fm.Sigma) > 0)
        num = np.zeros((6, robot.nj))
        for j in range(robot.nj):
            dq = np.zeros(robot.nj)
            dq[j] = EPS
            R2, p2 = LegKinematics.relative_pose(robot, q + dq)[k]
            num[:3, j] = (p2 - fm.p_if) / EPS
            num[3:, j] = so3.log(fm.R_if.T @ R2) / EPS
        assert np.allclose(num, fm.J_q, atol=1e-5), k
        # torso joints move the IMU, hence the relative pose: their columns are not zero
        torso = [i for i, n in enumerate(robot.joint_names) if n.startswith("torso")]
        assert np.abs(fm.J_q[:, torso]).max() > 1e-3


def _ekf(robot, seed=0):
    rng = np.random.default_rng(seed)
    ekf = ContactEKF(robot)
    q = _q(robot, seed)
    ekf.initialize(InitialState(t_ns=0, R_wb=so3.exp(rng.normal(0, 0.3, 3)), p_wb=rng.normal(0, 1, 3),
                                v_wb=rng.normal(0, 0.5, 3), b_g=rng.normal(0, 0.01, 3), q_j=q, source="test"),
                   b_a=rng.normal(0, 0.1, 3))
    # move the feet away from their anchors so that the residuals are not zero
    for f in ekf.feet:
        ekf.pf[f] = ekf.pf[f] + rng.normal(0, 0.05, 3)
        if ekf.flat[f]:
            ekf.Rf[f] = ekf.Rf[f] @ so3.exp(rng.normal(0, 0.1, 3))
    return ekf, q


def test_measurement_jacobian_by_finite_differences(robot):
    ekf, _ = _ekf(robot)
    x0 = ekf.nominal()
    for f in ekf.feet:
        h_R, h_p, H = ekf.measurement_jacobian(f)
        num = np.zeros_like(H)
        for k in range(ekf.n):
            dx = np.zeros(ekf.n)
            dx[k] = EPS
            x1 = ekf.nominal_plus(x0, dx)
            R2, p2 = predict_foot_in_imu(x1["R"], x1["p"], *x1["feet"][f])
            num[:3, k] = (p2 - h_p) / EPS
            if ekf.flat[f]:
                num[3:, k] = so3.log(h_R.T @ R2) / EPS
        assert np.allclose(num, H, atol=1e-5), f


def test_transition_jacobian_by_finite_differences(robot):
    ekf, _ = _ekf(robot, 2)
    rng = np.random.default_rng(5)
    w_m, a_m, dt = rng.normal(0, 1.0, 3), rng.normal(0, 3.0, 3) + [0, 0, 9.81], 0.01
    x0 = ekf.nominal()
    F = ekf.transition(dt, w_m, a_m)
    R1, p1, v1 = ekf.nominal_step(x0["R"], x0["p"], x0["v"], x0["bg"], x0["ba"], dt, w_m, a_m)
    num = np.zeros((NB, NB))
    for k in range(NB):
        dx = np.zeros(ekf.n)
        dx[k] = EPS
        x = ekf.nominal_plus(x0, dx)
        R2, p2, v2 = ekf.nominal_step(x["R"], x["p"], x["v"], x["bg"], x["ba"], dt, w_m, a_m)
        num[0:3, k] = so3.log(R1.T @ R2) / EPS
        num[3:6, k] = (p2 - p1) / EPS
        num[6:9, k] = (v2 - v1) / EPS
        num[9:15, k] = np.concatenate([x["bg"] - x0["bg"], x["ba"] - x0["ba"]]) / EPS
    assert np.allclose(num, F, atol=1e-5)


def test_anchor_jacobian_by_finite_differences(robot):
    """The re-anchored foot pose is a function of the IMU state: its covariance rows G match."""
    ekf, q = _ekf(robot, 4)
    m = ekf.kin.measure(q)
    x0 = ekf.nominal()
    f = ekf.feet[0]
    fm = m.feet[f]
    ekf.Pc = np.eye(ekf.n)  # with P = I and zero measurement noise, P_f,base = G
    fm0 = type(fm)(fm.R_if, fm.p_if, np.zeros((6, 6)), fm.flat)
    ekf._anchor(f, fm0, 1.0)
    o = ekf.off[f]
    G = ekf.Pc[o:o + 6, :NB]
    R0, p0 = foot_from_kinematics(x0["R"], x0["p"], fm)
    for k in range(NB):
        dx = np.zeros(ekf.n)
        dx[k] = EPS
        x = ekf.nominal_plus(x0, dx)
        R2, p2 = foot_from_kinematics(x["R"], x["p"], fm)
        assert np.allclose((p2 - p0) / EPS, G[:3, k], atol=1e-5), k
        assert np.allclose(so3.log(R0.T @ R2) / EPS, G[3:, k], atol=1e-5), k


def test_base_output_jacobian_by_finite_differences(robot):
    """The base-state error [theta_b, p_wb, v_wb, b_g, b_a] from the IMU-state error: T by finite differences,
    and cov_diag = diag(T P T^T)."""
    ekf, _ = _ekf(robot, 6)
    ekf._omega = np.array([0.3, -0.2, 0.5])
    ekf._p_ib_dot = np.array([0.01, 0.02, -0.01])
    x0 = ekf.nominal()
    raw0 = [np.asarray(v)[None] for v in ekf._raw()]
    R_wb0, p_wb0, v_wb0, _ = base_outputs(*raw0)
    R_bi, p_bi = ekf._frame.R_bi, ekf._frame.p_bi
    p_ib = -R_bi.T @ p_bi
    T = base_error_jacobian(x0["R"][None], R_bi[None], p_ib[None],
                            (np.cross(ekf._omega, p_ib) + ekf._p_ib_dot)[None])[0]
    num = np.zeros((NB, NB))
    for k in range(NB):
        dx = np.zeros(ekf.n)
        dx[k] = EPS
        x = ekf.nominal_plus(x0, dx)
        raw = list(raw0)
        raw[0], raw[1], raw[2] = x["R"][None], x["p"][None], x["v"][None]
        raw[3] = (ekf._omega - (x["bg"] - x0["bg"]))[None]  # omega = w_m - b_g
        R_wb, p_wb, v_wb, _ = base_outputs(*raw)
        num[:, k] = np.concatenate([so3.log(R_wb0[0].T @ R_wb[0]), p_wb[0] - p_wb0[0], v_wb[0] - v_wb0[0],
                                    x["bg"] - x0["bg"], x["ba"] - x0["ba"]]) / EPS
    assert np.allclose(num, T, atol=1e-5)
    rng = np.random.default_rng(0)
    A = rng.normal(size=(NB, NB))
    P = A @ A.T
    raw = list(raw0)
    raw[7] = P[None]
    assert np.allclose(base_outputs(*raw)[3][0], np.diag(T @ P @ T.T))
