import numpy as np
import pinocchio as pin
import pytest

from serow_lcd.errors import ConfigError
from serow_lcd.pipeline.common import load_robot
from serow_lcd.robot import Robot, RobotConfig


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def test_talos_model_facts(talos):
    assert talos.model.nq == 39 and talos.model.nv == 38
    assert talos.mass_kg == pytest.approx(90.27, abs=0.01)
    assert talos.feet == ["left", "right"]


def test_half_sitting_soles_on_the_ground(talos):
    # the SRDF's half_sitting carries the base reference pose; both soles must lie at z = 0
    q = talos.model.referenceConfigurations["half_sitting"]
    for frame in ("left_sole_link", "right_sole_link"):
        M = talos.frame_pose_world(frame, q)
        assert M.translation[2] == pytest.approx(0.0, abs=1e-3)
        assert np.degrees(np.linalg.norm(pin.log3(M.rotation))) < 0.2  # flat (the SRDF posture has 0.1 deg roll)
    # same through the base-frame API: sole z in the base frame = -(base height)
    kin = talos.foot_kinematics(talos.reference_joints())
    for k in kin.values():
        assert q[2] + k.p_bf[2] == pytest.approx(0.0, abs=1e-3)


def _finite_diff_jacobian(robot, q_j, foot, eps=1e-6):
    k0 = robot.foot_kinematics(q_j, jacobians=False)[foot]
    J = np.zeros((6, robot.nj))
    for i in range(robot.nj):
        dq = np.zeros(robot.nj)
        dq[i] = eps
        k1 = robot.foot_kinematics(q_j + dq, jacobians=False)[foot]
        J[:3, i] = (k1.p_bf - k0.p_bf) / eps
        J[3:, i] = pin.log3(k1.R_bf @ k0.R_bf.T) / eps  # rotation increment in the base frame
    return J


@pytest.mark.parametrize("name", ["talos", "icub"])
def test_foot_and_imu_jacobians_match_finite_differences(name):
    """The one finite-difference check of the sole and IMU Jacobians (relative to the base frame), and the
    one-pass sensor_kinematics against foot_kinematics and imu_pose."""
    robot = load_robot(name)
    rng = np.random.default_rng(3)
    for _ in range(3):
        q_j = robot.reference_joints() + rng.normal(scale=0.2, size=robot.nj)
        kin = robot.foot_kinematics(q_j)
        for foot in robot.feet:
            J_fd = _finite_diff_jacobian(robot, q_j, foot)
            assert np.allclose(kin[foot].J_bf, J_fd, atol=1e-5), (name, foot)
        feet, imu = robot.sensor_kinematics(q_j)
        R_bi, p_bi = robot.imu_pose(q_j)
        assert np.allclose(R_bi, imu.R_bf) and np.allclose(p_bi, imu.p_bf)
        for foot in robot.feet:
            assert np.allclose(kin[foot].J_bf, feet[foot].J_bf) and np.allclose(kin[foot].p_bf, feet[foot].p_bf)
        eps = 1e-6
        for j in range(robot.nj):
            dq = np.zeros(robot.nj)
            dq[j] = eps
            _, imu2 = robot.sensor_kinematics(q_j + dq, jacobians=False)
            assert np.allclose((imu2.p_bf - imu.p_bf) / eps, imu.J_bf[:3, j], atol=1e-5), (name, "imu", j)
            assert np.allclose(pin.log3(imu2.R_bf @ imu.R_bf.T) / eps, imu.J_bf[3:, j], atol=1e-5), (name, "imu", j)


def test_jacobian_with_base_frame_off_the_root_joint():
    # a base frame that moves with the joints exercises the relative-Jacobian terms
    cfg = RobotConfig.load("talos")
    cfg.base_frame = "torso_2_link"
    robot = Robot(cfg)
    q_j = robot.reference_joints() + np.random.default_rng(1).normal(scale=0.2, size=robot.nj)
    kin = robot.foot_kinematics(q_j)
    assert np.allclose(kin["left"].J_bf, _finite_diff_jacobian(robot, q_j, "left"), atol=1e-5)


@pytest.mark.parametrize("base_frame", [None, "torso_2_link"])
def test_sensor_poses_equal_sensor_kinematics_bit_for_bit(base_frame):
    """The batched poses (the checks' grid) are the per-sample ones exactly, on the root base frame and on one
    that moves with the joints."""
    cfg = RobotConfig.load("talos")
    if base_frame:
        cfg.base_frame = base_frame
    robot = Robot(cfg)
    Q = robot.reference_joints() + np.random.default_rng(2).normal(scale=0.3, size=(40, robot.nj))
    feet, (R_bi, p_bi) = robot.sensor_poses(Q)
    assert robot.kinematic_model().base_fixed == (base_frame is None)
    for k, q_j in enumerate(Q):
        fk, imu = robot.sensor_kinematics(q_j, jacobians=False)
        assert np.array_equal(imu.R_bf, R_bi[k]) and np.array_equal(imu.p_bf, p_bi[k])
        for foot in robot.feet:
            assert np.array_equal(fk[foot].R_bf, feet[foot][0][k]) and np.array_equal(fk[foot].p_bf, feet[foot][1][k])
    feet7, (R7, p7) = robot.kinematic_model().poses(Q, block=7)  # in blocks, a short last one
    assert np.array_equal(R7, R_bi) and np.array_equal(p7, p_bi)
    assert all(np.array_equal(feet7[f][0], feet[f][0]) and np.array_equal(feet7[f][1], feet[f][1]) for f in feet)
    with pytest.raises(ValueError, match="Q_j has shape"):
        robot.sensor_poses(Q[:, :-1])


def test_imu_mount_moves_with_the_torso(talos):
    q = talos.reference_joints()
    R0, p0 = talos.imu_pose(q)
    # TALOS's imu_link: z axis down
    assert R0[:, 2] @ np.array([0, 0, 1.0]) < -0.99
    q2 = q.copy()
    q2[talos.joint_names.index("torso_2_joint")] += 0.3
    R1, p1 = talos.imu_pose(q2)
    assert np.degrees(np.linalg.norm(pin.log3(R1 @ R0.T))) == pytest.approx(np.degrees(0.3), abs=1e-6)
    # moving a leg joint does not move the IMU
    q3 = q.copy()
    q3[talos.joint_names.index("leg_left_4_joint")] += 0.3
    R3, p3 = talos.imu_pose(q3)
    assert np.allclose(R3, R0) and np.allclose(p3, p0)


def test_mount_rotation_from_config():
    cfg = RobotConfig.load("talos")
    Rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    R_plain = Robot(cfg).imu_pose(Robot(cfg).reference_joints())[0]
    cfg.R_frame_imu = Rz
    robot = Robot(cfg)
    assert np.allclose(robot.imu_pose(robot.reference_joints())[0], R_plain @ Rz)


def test_second_humanoid_from_its_config():
    robot = Robot("icub")
    assert robot.config.name == "icub" and robot.feet == ["left", "right"]
    assert 25 < robot.mass_kg < 35
    q = robot.model.referenceConfigurations["half_sitting"]
    z = [robot.frame_pose_world(f.sole_frame, q).translation[2] for f in robot.config.feet.values()]
    assert z[0] == pytest.approx(z[1], abs=1e-3)
    assert "torso_yaw" in robot.required_joints()


def test_joint_names_are_checked(talos):
    assert list(talos.joint_index(["torso_1_joint", "leg_left_1_joint"])) == [12, 0]
    with pytest.raises(ConfigError, match="joint 'elbow_of_doom' is not a joint of robot 'talos'"):
        talos.joint_index(["elbow_of_doom"])


def test_joint_map_renames_log_joints():
    cfg = RobotConfig.load("talos")
    cfg.joint_map = {"LHipYaw": "leg_left_1_joint"}
    assert list(Robot(cfg).joint_index(["LHipYaw"])) == [0]


def test_bad_configs(tmp_path):
    with pytest.raises(ConfigError, match="no such robot config"):
        RobotConfig.load("nobot")
    p = tmp_path / "r.yaml"
    p.write_text("name: x\nurdf: a.urdf\n")
    with pytest.raises(ConfigError, match="lacks the field 'base_frame'"):
        RobotConfig.load(p)
    p.write_text(": : :\n  - [")
    with pytest.raises(ConfigError, match="cannot parse"):
        RobotConfig.load(p)
    text = (RobotConfig.load("talos").source and open(RobotConfig.load("talos").source).read())
    p.write_text(text.replace("imu_link", "imu_lnk"))
    with pytest.raises(ConfigError, match="frame 'imu_lnk' is not in talos_reduced.urdf"):
        Robot(RobotConfig.load(p))
