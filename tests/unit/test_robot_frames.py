"""Sensor frames from URDF <sensor> elements and from config poses; the log-joint rules."""
import numpy as np
import pinocchio as pin
import pytest
import yaml

from serow_lcd.errors import ConfigError, LogError
from serow_lcd.estimation.base import prepare_inputs
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.log import JointStream
from serow_lcd.pipeline.common import load_robot
from serow_lcd.robot import CONFIG_DIR, Robot, RobotConfig
from serow_lcd.robot.frames import urdf_sensors

ICUB_URDF = CONFIG_DIR / "icub_genova04" / "icub_genova04.urdf"

# a two-legged toy: base, one hinge per leg, a sole on each; an IMU <sensor> on the base, an F/T <sensor> on
# the left hinge (parent joint), and a <sensor> inside <gazebo> that must not count
TOY_URDF = """<robot name="toy">
  <link name="base"/>
  <link name="leg_l"/><link name="leg_r"/><link name="sole_l"/><link name="sole_r"/>
  <joint name="hip_l" type="revolute"><parent link="base"/><child link="leg_l"/>
    <origin xyz="0 0.1 -0.1" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="hip_r" type="revolute"><parent link="base"/><child link="leg_r"/>
    <origin xyz="0 -0.1 -0.1" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="sole_l_joint" type="fixed"><parent link="leg_l"/><child link="sole_l"/><origin xyz="0 0 -0.5"/></joint>
  <joint name="sole_r_joint" type="fixed"><parent link="leg_r"/><child link="sole_r"/><origin xyz="0 0 -0.5"/></joint>
  <sensor name="imu_s" type="accelerometer"><parent link="base"/>
    <origin xyz="0.05 -0.02 0.1" rpy="0.3 -0.2 1.0"/></sensor>
  <sensor name="ft_l" type="force_torque"><parent joint="hip_l"/><origin xyz="0 0 -0.25" rpy="0 0 0.5"/></sensor>
  <gazebo reference="base"><sensor name="gz_only" type="imu"><pose>0 0 0 0 0 0</pose></sensor></gazebo>
</robot>
"""


def _toy_config(tmp_path, imu, extra=None):
    (tmp_path / "toy.urdf").write_text(TOY_URDF)
    cfg = {"name": "toy", "urdf": "toy.urdf", "base_frame": "base", "imu": imu,
           "feet": {"left": {"sole_frame": "sole_l", "ft_frame": "ft_l"},
                    "right": {"sole_frame": "sole_r", "ft_frame": "sole_r"}},
           "topics": {"base_imu": "/imu", "joint_states": "/js", "ft": {"left": "/l", "right": "/r"}}}
    cfg.update(extra or {})
    p = tmp_path / "toy.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def test_urdf_sensor_elements_are_parsed():
    s = urdf_sensors(ICUB_URDF)
    imu = s["root_link_imu_acc"]
    assert imu.parent == "root_link"
    assert np.allclose(imu.p_pf, [0.085155, -0.011, -0.112309])
    assert np.allclose(imu.R_pf, pin.rpy.rpyToMatrix(-2.09439521059, -3.88578058619e-16, -1.57079632679))
    assert s["l_foot_ft_sensor"].parent == "l_foot_ft_sensor"  # <parent joint=...>: the joint's frame


def test_gazebo_sensors_are_not_frames(tmp_path):
    (tmp_path / "toy.urdf").write_text(TOY_URDF)
    s = urdf_sensors(tmp_path / "toy.urdf")
    assert set(s) == {"imu_s", "ft_l"}


def test_icub_imu_sensor_equals_its_urdf_link():
    """The shipped config takes the IMU from the <sensor> element; the URDF also has the link
    root_link_imu_frame at the same pose: both routes give the same base-to-IMU transform."""
    robot = Robot("icub_genova04")
    assert robot.config.imu_frame == "root_link_imu_acc" and "root_link_imu_acc" in robot.added_frames
    cfg = RobotConfig.load("icub_genova04")
    cfg.imu_frame = "root_link_imu_frame"
    other = Robot(cfg)
    q = robot.reference_joints() + 0.05
    for a, b in zip(robot.imu_pose(q), other.imu_pose(q)):
        assert np.allclose(a, b, atol=1e-12)


def test_sensor_and_config_frames_follow_their_parents(tmp_path):
    sensor = Robot(RobotConfig.load(_toy_config(tmp_path, {"sensor": "imu_s"})))
    posed = Robot(RobotConfig.load(_toy_config(tmp_path, {"parent": "base", "xyz": [0.05, -0.02, 0.1],
                                                          "rpy": [0.3, -0.2, 1.0], "name": "my_imu"})))
    q = np.array([0.3, -0.2])
    R_s, p_s = sensor.imu_pose(q)
    assert np.allclose(p_s, [0.05, -0.02, 0.1]) and np.allclose(R_s, pin.rpy.rpyToMatrix(0.3, -0.2, 1.0))
    R_c, p_c = posed.imu_pose(q)
    assert np.allclose(R_c, R_s) and np.allclose(p_c, p_s)
    # the F/T <sensor> on the hinge turns with it: its world pose from the hinge angle by hand
    qq = sensor.full_q(q)
    M = sensor.frame_pose_world("ft_l", qq)
    R_hinge = pin.rpy.rpyToMatrix(q[sensor.joint_names.index("hip_l")], 0.0, 0.0)
    assert np.allclose(M.translation, np.array([0, 0.1, -0.1]) + R_hinge @ [0, 0, -0.25])
    assert np.allclose(M.rotation, R_hinge @ pin.rpy.rpyToMatrix(0, 0, 0.5))
    # a config frame on a sensor frame
    toe = Robot(RobotConfig.load(_toy_config(tmp_path, {"sensor": "imu_s"}, {
        "frames": {"toe_l": {"parent": "ft_l", "xyz": [0.1, 0, 0]}}})))
    toe.config.feet["left"].sole_frame = "toe_l"
    toe2 = Robot(toe.config)
    assert np.allclose(toe2.frame_pose_world("toe_l", qq).translation, M.translation + M.rotation @ [0.1, 0, 0])


def test_bad_frame_specs_are_one_line_errors(tmp_path):
    with pytest.raises(ConfigError, match="exactly one of 'frame', 'sensor' or 'parent'"):
        RobotConfig.load(_toy_config(tmp_path, {"frame": "base", "parent": "base"}))
    with pytest.raises(ConfigError, match="frame 'imu': 'xyz' must be 3 finite numbers"):
        RobotConfig.load(_toy_config(tmp_path, {"parent": "base", "xyz": [1, 2]}))
    with pytest.raises(ConfigError, match="parent 'nowhere' is not a link, joint, sensor or config frame"):
        Robot(RobotConfig.load(_toy_config(tmp_path, {"parent": "nowhere"})))
    with pytest.raises(ConfigError, match="frame 'gz_only' is not in toy.urdf"):
        Robot(RobotConfig.load(_toy_config(tmp_path, {"sensor": "gz_only"})))


# ----- joints in the log against the model's
def _with_joints(log, names, q):
    log.joints = JointStream(t_ns=log.joints.t_ns, names=tuple(names), q=q)
    return log


def test_log_joints_the_model_lacks_are_ignored_and_off_chain_joints_held(robot):
    log = synthetic_log(robot, "sway", duration_s=0.3, seed=2, noise=False)
    names = list(log.joints.names)
    arm = "arm_left_1_joint"
    assert arm in names and arm not in robot.required_joints()
    keep = [i for i, n in enumerate(names) if n != arm]
    q = np.hstack([log.joints.q[:, keep], np.full((len(log.joints), 1), 7.0)])
    _with_joints(log, [names[i] for i in keep] + ["tail_joint"], q)
    m = robot.match_joints(log.joints.names)
    assert m.ignored == ["tail_joint"] and m.held == [arm]
    inp = prepare_inputs(log, robot)
    j = robot.joint_names.index(arm)
    assert np.all(inp.q_j[:, j] == robot.reference_joints()[j])  # held at the reference posture
    assert np.allclose(inp.q_j[:, robot.joint_names.index(names[keep[0]])], log.joints.q[:, 0])


def test_log_without_a_leg_joint_is_an_error_naming_it(robot):
    log = synthetic_log(robot, "sway", duration_s=0.3, seed=2, noise=False)
    names = list(log.joints.names)
    leg = "leg_right_4_joint"
    keep = [i for i, n in enumerate(names) if n != leg]
    _with_joints(log, [names[i] for i in keep], log.joints.q[:, keep])
    with pytest.raises(LogError, match="joints the leg kinematics need are missing: leg_right_4_joint"):
        prepare_inputs(log, robot)


def test_required_joints_are_the_chains_from_the_base():
    icub = Robot("icub_genova04")  # IMU on the base: no torso joint is needed
    need = icub.required_joints()
    assert len(need) == 12 and all(n[:2] in ("l_", "r_") for n in need)
    talos = load_robot("talos")  # IMU on the torso: the torso joints are needed
    assert {"torso_1_joint", "torso_2_joint"} <= set(talos.required_joints())
