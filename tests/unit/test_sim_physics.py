"""Physics consistency of the simulator (issue 3): F/T against the weight, the base IMU against the
ground-truth motion expressed in the IMU frame (through the Pinocchio model, independently of MuJoCo's
sensors), mocap against ground truth, and each sensor's residual against the injected noise."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from serow_lcd.geometry.frames import GRAVITY_M_S2 as GRAVITY
from serow_lcd.sim.api import PHYSICS_DT_S, SENSOR_DECIMATION, simulate
from serow_lcd.sim.sensors import noise_specs

DURATION_S = 7.0


@pytest.fixture(scope="module")
def sim():
    return simulate("flat", DURATION_S, seed=3, progress=False, keep_truth=True)


def test_log_starts_settled(sim, robot):
    """No landing transient: the first 50 ms read gravity and the weight (the controller settles before t = 0)."""
    tr = sim.truth
    a = np.linalg.norm(tr["base_imu_accel"][:25], axis=1)
    fz = tr["left_sole_force"][:25, 2] + tr["right_sole_force"][:25, 2]
    assert np.all(np.abs(a - GRAVITY) < 0.3)
    assert np.all(np.abs(fz - robot.weight_n) < 0.05 * robot.weight_n)


def test_walks_without_falling_and_moves(sim):
    assert not sim.fell
    assert sim.duration_s == pytest.approx(DURATION_S, abs=0.01)
    assert sim.distance_m > 0.5          # commands start after 2 s


def test_streams_rates_and_frames(sim, robot):
    log = sim.log
    assert log.base_imu.rate_hz() == pytest.approx(500, rel=1e-3)
    assert log.mocap.rate_hz() == pytest.approx(200, rel=1e-3)
    assert log.base_imu.frame_id == "imu_link"
    assert set(log.ft) == set(log.foot_imu) == set(log.labels) == {"left", "right"}
    assert log.ft["left"].frame_id == "leg_left_6_link" and log.foot_imu["right"].frame_id == "right_sole_link"
    assert set(log.joints.names) == set(robot.joint_names)
    for k in ("robot", "scenario", "seed", "label_thresholds", "patches", "versions"):
        assert k in log.meta
    for s in log.streams().values():
        assert np.all(np.diff(s.t_ns) > 0)


def _stride_windows(sim, n_strides=3):
    T = 2 * sim.step_duration_s
    t0 = 3.0
    return [(t0 + i * T, t0 + (i + 1) * T) for i in range(n_strides) if t0 + (i + 1) * T <= sim.duration_s]


def test_vertical_ankle_forces_average_to_the_weight_over_a_stride(sim, robot):
    log = sim.log
    t = log.ft["left"].t_s
    fz = log.ft["left"].force[:, 2] + log.ft["right"].force[:, 2]
    windows = _stride_windows(sim)
    assert windows
    for a, b in windows:
        m = (t >= a) & (t < b)
        # the F/T streams are the wrench the floor applies to each foot: together they carry the whole robot
        assert fz[m].mean() == pytest.approx(robot.weight_n, rel=0.05)


def _imu_world(robot, q, p_wb, quat_wb):
    """IMU frame pose in the world for every sample, through Pinocchio: (R_wi (N,3,3), p_wi (N,3))."""
    R_wb = Rotation.from_quat(quat_wb).as_matrix()
    R, P = [], []
    for i in range(len(q)):
        R_bi, p_bi = robot.imu_pose(q[i])
        R.append(R_wb[i] @ R_bi)
        P.append(p_wb[i] + R_wb[i] @ p_bi)
    return np.array(R), np.array(P)


def test_base_imu_matches_ground_truth_motion_in_the_imu_frame(sim, robot):
    log, tr = sim.log, sim.truth
    sl = slice(int(2.5 / 0.002), int(6.5 / 0.002))
    gt = log.ground_truth
    R_wi, p_wi = _imu_world(robot, tr["q"][sl], gt.p_wb[sl], gt.quat_wb[sl])
    dt = PHYSICS_DT_S * SENSOR_DECIMATION
    # gyro: relative rotation between consecutive samples against the mean gyro reading of the two samples
    rel = np.einsum("nji,njk->nik", R_wi[:-1], R_wi[1:])
    w_fd = Rotation.from_matrix(rel).as_rotvec() / dt
    w_clean = 0.5 * (tr["base_imu_omega"][sl][:-1] + tr["base_imu_omega"][sl][1:])
    w_meas = 0.5 * (log.base_imu.omega[sl][:-1] + log.base_imu.omega[sl][1:])
    assert np.sqrt(np.mean((w_fd - w_clean) ** 2)) < 0.01
    ns = noise_specs(robot.config.noise, 500.0, 500.0)
    sigma_w = ns["gyro"].white
    res_w = w_meas - w_fd
    assert np.std(res_w) == pytest.approx(sigma_w / np.sqrt(2), rel=0.25)
    # accelerometer: over 0.5 s windows, mean world-frame specific force = velocity change / T + g (up)
    # (long windows average out the 1 kHz contact spikes the 500 Hz samples alias; a 1 degree IMU-frame error
    # would show as 0.1 m/s^2)
    a_w = np.einsum("nij,nj->ni", R_wi, log.base_imu.accel[sl])
    a_w_clean = np.einsum("nij,nj->ni", R_wi, tr["base_imu_accel"][sl])
    v = (p_wi[2:] - p_wi[:-2]) / (2 * dt)       # velocity at samples 1..N-2
    W = 250
    errs, errs_clean = [], []
    for k in range(1, len(v) - W, W):
        dv = (v[k + W - 1] - v[k - 1]) / (W * dt)          # mean acceleration over samples k..k+W-1 (approx.)
        f_kin = dv + np.array([0.0, 0.0, GRAVITY])
        errs.append(a_w[k + 1:k + 1 + W].mean(axis=0) - f_kin)
        errs_clean.append(a_w_clean[k + 1:k + 1 + W].mean(axis=0) - f_kin)
    errs, errs_clean = np.array(errs), np.array(errs_clean)
    assert np.sqrt(np.mean(errs_clean ** 2)) < 0.05
    assert np.sqrt(np.mean(errs ** 2)) < 0.06
    # per-sample residual of the measurement against the clean signal: the injected white noise (+ tiny bias)
    sigma_a = ns["accel"].white
    assert np.std(log.base_imu.accel[sl] - tr["base_imu_accel"][sl]) == pytest.approx(sigma_a, rel=0.15)
    assert np.std(log.base_imu.omega[sl] - tr["base_imu_omega"][sl]) == pytest.approx(sigma_w, rel=0.15)


def test_mocap_matches_ground_truth_within_its_noise(sim, robot):
    log = sim.log
    gt, mc = log.ground_truth, log.mocap
    idx = np.clip(np.searchsorted(gt.t_ns, mc.t_ns), 0, len(gt) - 1)
    common = gt.t_ns[idx] == mc.t_ns          # mocap at 200 Hz, ground truth at 500 Hz: every 10 ms in common
    assert common.sum() >= len(mc) // 2 - 1
    idx, mc = idx[common], mc.take(common)
    dp = mc.p_wb - gt.p_wb[idx]
    sp = robot.config.noise["mocap_position_noise_m"]
    assert np.std(dp) == pytest.approx(sp, rel=0.1)
    assert np.abs(dp).max() < 6 * sp
    dR = (Rotation.from_quat(gt.quat_wb[idx]).inv() * Rotation.from_quat(mc.quat_wb)).as_rotvec()
    sr = robot.config.noise["mocap_orientation_noise_rad"]
    assert np.std(dR) == pytest.approx(sr, rel=0.1)


def test_ft_and_joint_residuals_at_the_injected_noise(sim, robot):
    log, tr = sim.log, sim.truth
    ns = noise_specs(robot.config.noise, 500.0, 500.0)
    for k in ("left", "right"):
        assert np.std(log.ft[k].force - tr[f"{k}_ft_force"]) == pytest.approx(ns["force"].white, rel=0.1)
        assert np.std(log.ft[k].torque - tr[f"{k}_ft_torque"]) == pytest.approx(ns["torque"].white, rel=0.1)
    assert np.std(log.joints.q - tr["q"]) == pytest.approx(ns["encoder_q"].white, rel=0.1)
    assert np.std(log.joints.v - tr["v"]) == pytest.approx(ns["encoder_v"].white, rel=0.1)


def test_foot_imu_reads_gravity_in_the_sole_frame_in_stance(sim, robot):
    log = sim.log
    lab = log.labels["left"]
    stable = lab.label == 0
    assert stable.mean() > 0.2
    a = log.foot_imu["left"].accel[stable]
    # a stable, flat foot: specific force +g along the sole's z axis (sole frame z up)
    assert np.median(a[:, 2]) == pytest.approx(GRAVITY, abs=0.1)
    assert np.abs(np.median(a[:, :2], axis=0)).max() < 0.3


def test_loaded_feet_on_a_high_friction_floor_are_stable_and_do_not_slip(sim, robot):
    # the load feedforward, load-dependent ankle stiffness and flat swing sole (issue 3): a foot carrying at
    # least half the weight on mu = 1 is in stable contact (flat, CoP inside the sole, not moving), and slips
    # are rare; without the feedforward the stance foot rolled on its heel (about 30 % of such samples unstable)
    t = sim.log.labels["left"].t_s
    after = t >= 2.0
    for k in ("left", "right"):
        lab = sim.log.labels[k]
        heavy = after & (lab.f_normal > 0.5 * robot.weight_n)
        assert heavy.sum() > 500
        assert np.mean(lab.label[heavy] == 0) > 0.9
        assert np.mean(lab.label[after] == 2) < 0.01


def test_planned_loads_carry_the_weight_at_the_planned_zmp(robot):
    from serow_lcd.sim.walking import Command, GaitParams, Walker

    w = Walker(robot, GaitParams(step_duration_s=0.9, double_support_ratio=0.4), 0.002)
    w.set_command(Command(0.2, 0.0, 0.0))
    fc = robot.config.feet["left"]
    m = 90.0
    seen = set()
    for i in range(900):
        w.step(None)
        if i % 15:
            continue
        tr, t = w.traj, w.t
        loads = w.planned_loads(m, fc.length_m / 2, fc.width_m / 2)
        a = np.asarray(tr.get_a_world_CoM(t))
        f_tot = np.zeros(3)
        zmp_num = np.zeros(2)
        for foot, (f_s, tau_s) in loads.items():
            T = tr.get_T_world_left(t) if foot == "left" else tr.get_T_world_right(t)
            f_w = T[:3, :3] @ f_s
            f_tot += f_w
            cop_s = np.array([-tau_s[1] / f_s[2], tau_s[0] / f_s[2]])     # CoP in the sole frame
            zmp_num += f_w[2] * (T[:2, 3] + T[:2, :2] @ cop_s)
        assert f_tot == pytest.approx(m * np.array([a[0], a[1], 9.81 + a[2]]), abs=1e-6)
        both = tr.support_is_both(t)
        seen.add(both)
        if not both:      # single support: the stance foot's CoP is the planned ZMP, clipped 1 cm inside the sole
            (foot, (f_s, tau_s)), = loads.items()
            T = tr.get_T_world_left(t) if foot == "left" else tr.get_T_world_right(t)
            z_s = T[:2, :2].T @ (np.asarray(tr.get_p_world_ZMP(t, w.omega)) - T[:2, 3])
            lim = np.array([fc.length_m / 2 - 0.01, fc.width_m / 2 - 0.01])
            assert np.array([-tau_s[1], tau_s[0]]) / f_s[2] == pytest.approx(np.clip(z_s, -lim, lim), abs=1e-9)
    assert seen == {True, False}


def test_ankle_stiffness_schedule(robot):
    from serow_lcd.sim.walking import JointPD

    pd = JointPD(robot, kp_ankle_low=1500.0)
    i = [robot.joint_names.index(n) for n in ("leg_left_5_joint", "leg_left_6_joint")]
    knee = robot.joint_names.index("leg_left_4_joint")
    pd.set_ankle_stiffness("left", 0.0)
    assert pd.kp[i] == pytest.approx(1500.0) and pd.kd[i] == pytest.approx(100.0 * np.sqrt(1500.0 / 5000.0))
    assert pd.kp[knee] == 5000.0 and pd.kp[robot.joint_names.index("leg_right_5_joint")] == 5000.0
    pd.set_ankle_stiffness("left", 2.0)
    assert pd.kp[i] == pytest.approx(5000.0) and pd.kd[i] == pytest.approx(100.0)
