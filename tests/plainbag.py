"""Bags written with rosbags alone (no serow_lcd code), the way another ROS tool would write them."""
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore


def typestore(ros1: bool):
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def write_plain_bag(path: Path, topics: dict, ros1: bool) -> Path:
    """Write ``topics = {name: (msgtype, [(receive_t_ns, msg)])}`` as a ROS1 bag or a ROS2 MCAP bag directory;
    returns the ``.bag`` or the ``.mcap`` file inside the directory."""
    ts = typestore(ros1)
    if ros1:
        from rosbags.rosbag1 import Writer
        w = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    with w:
        conns = {t: w.add_connection(t, mt, typestore=ts) for t, (mt, _) in topics.items()}
        allmsgs = sorted(((tt, t, m) for t, (mt, ms) in topics.items() for tt, m in ms), key=lambda x: x[0])
        for tt, t, m in allmsgs:
            w.write(conns[t], int(tt), ser(m, topics[t][0]))
    return path if ros1 else next(path.glob("*.mcap"))


class Msgs:
    """Builders of standard messages for one typestore (ROS1 headers carry ``seq``)."""

    def __init__(self, ros1: bool):
        self.ros1, self.T = ros1, typestore(ros1).types

    def header(self, t_ns: int, seq: int, frame: str = ""):
        st = self.T["builtin_interfaces/msg/Time"](sec=int(t_ns) // 10**9, nanosec=int(t_ns) % 10**9)
        H = self.T["std_msgs/msg/Header"]
        return H(seq=seq, stamp=st, frame_id=frame) if self.ros1 else H(stamp=st, frame_id=frame)

    def v3(self, a):
        return self.T["geometry_msgs/msg/Vector3"](x=float(a[0]), y=float(a[1]), z=float(a[2]))

    def quat(self, q):
        return self.T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def imu(self, t, i, s, frame):
        z9 = np.zeros(9)
        return self.T["sensor_msgs/msg/Imu"](
            header=self.header(t, i, frame), orientation=self.quat((0, 0, 0, 1)), orientation_covariance=z9,
            angular_velocity=self.v3(s.omega[i]), angular_velocity_covariance=z9,
            linear_acceleration=self.v3(s.accel[i]), linear_acceleration_covariance=z9)

    def pose(self, msgtype, t, i, p, q):
        """A ``PoseStamped``, ``PoseWithCovarianceStamped``, ``TransformStamped`` or ``Odometry`` (zero twist)
        of one pose."""
        T = self.T
        pt = T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2]))
        pose = T["geometry_msgs/msg/Pose"](position=pt, orientation=self.quat(q))
        h = self.header(t, i, "world")
        if msgtype == "geometry_msgs/msg/PoseStamped":
            return T[msgtype](header=h, pose=pose)
        pwc = T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36))
        if msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
            return T[msgtype](header=h, pose=pwc)
        if msgtype == "nav_msgs/msg/Odometry":
            tw = T["geometry_msgs/msg/Twist"](linear=self.v3((0, 0, 0)), angular=self.v3((0, 0, 0)))
            return T[msgtype](header=h, child_frame_id="base_link", pose=pwc,
                              twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36)))
        tf = T["geometry_msgs/msg/Transform"](translation=self.v3(p), rotation=self.quat(q))
        return T[msgtype](header=h, child_frame_id="base_link", transform=tf)


def plain_topics(log, ros1: bool, label_type="std_msgs/msg/UInt8", truth_type="geometry_msgs/msg/PoseStamped",
                 mocap_type=None) -> dict:
    """A Log's streams as plain-rosbags topics under the TALOS config's names: the sensors as serow-lcd
    writes them, the labels as ``label_type`` (a std_msgs scalar holding the label, received at the label's
    stamp), the ground truth as ``truth_type`` (a pose type); mocap only when ``mocap_type`` is given."""
    m, T = Msgs(ros1), typestore(ros1).types
    t_js = log.joints.t_ns
    js = log.joints
    topics = {
        "/base_imu": ("sensor_msgs/msg/Imu", [(t, m.imu(t, i, log.base_imu, "imu_link"))
                                              for i, t in enumerate(log.base_imu.t_ns)]),
        "/joint_states": ("sensor_msgs/msg/JointState", [
            (t, T["sensor_msgs/msg/JointState"](header=m.header(t, i), name=list(js.names), position=js.q[i].copy(),
                                                velocity=js.v[i].copy(), effort=js.tau[i].copy()))
            for i, t in enumerate(t_js)]),
    }
    for foot in log.feet:
        ft, imu, lab = log.ft[foot], log.foot_imu[foot], log.labels[foot]
        W = T["geometry_msgs/msg/Wrench"]
        topics[f"/{foot}_ankle_ft"] = ("geometry_msgs/msg/WrenchStamped", [
            (t, T["geometry_msgs/msg/WrenchStamped"](header=m.header(t, i, ft.frame_id), wrench=W(
                force=m.v3(ft.force[i]), torque=m.v3(ft.torque[i])))) for i, t in enumerate(ft.t_ns)])
        topics[f"/{foot}_foot_imu"] = ("sensor_msgs/msg/Imu", [(t, m.imu(t, i, imu, imu.frame_id))
                                                                for i, t in enumerate(imu.t_ns)])
        cast = bool if label_type == "std_msgs/msg/Bool" else (float if "Float" in label_type else int)
        topics[f"/ground_truth/{foot}_contact"] = (label_type, [
            (t, T[label_type](data=cast(v == 0) if cast is bool else cast(v))) for t, v in zip(lab.t_ns, lab.label)])
    gt = log.ground_truth
    topics["/ground_truth/base_odom"] = (truth_type, [(t, m.pose(truth_type, t, i, gt.p_wb[i], gt.quat_wb[i]))
                                                      for i, t in enumerate(gt.t_ns)])
    if mocap_type:
        mc = log.mocap
        topics["/mocap/base_pose"] = (mocap_type, [(t, m.pose(mocap_type, t, i, mc.p_wb[i], mc.quat_wb[i]))
                                                   for i, t in enumerate(mc.t_ns)])
    return topics


def foreign_topics(ros1: bool, n=50, joints=None, imu_type="sensor_msgs/msg/Imu", nan_at=None,
                   stamps=None, drop=()):
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if joints is None:  # TALOS's joints, in the model's order
        from serow_lcd.pipeline.common import load_robot

        joints = tuple(load_robot("talos").joint_names)
    T = ts.types
    t_ns = stamps if stamps is not None else [10**9 + i * 2_000_000 for i in range(n)]

    def hdr(t, i, frame="x"):
        st = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        return T["std_msgs/msg/Header"](seq=i, stamp=st, frame_id=frame) if ros1 else T["std_msgs/msg/Header"](stamp=st, frame_id=frame)

    V = lambda x, y, z: T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)  # noqa: E731
    imu, ft_l, ft_r, js = [], [], [], []
    for i, t in enumerate(t_ns):
        rx = 10**9 + i * 2_000_000 if stamps is None or sorted(stamps) != list(stamps) else t  # receive time
        az = float("nan") if nan_at == i else -9.81
        imu.append((rx, T["sensor_msgs/msg/Imu"](
            header=hdr(t, i, "imu_link"), orientation=T["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1),
            orientation_covariance=np.zeros(9), angular_velocity=V(0.01, 0.0, 0.0), angular_velocity_covariance=np.zeros(9),
            linear_acceleration=V(0.0, 0.0, az), linear_acceleration_covariance=np.zeros(9))))
        for lst in (ft_l, ft_r):
            lst.append((rx, T["geometry_msgs/msg/WrenchStamped"](header=hdr(t, i), wrench=T["geometry_msgs/msg/Wrench"](
                force=V(1.0, 2.0, 440.0), torque=V(0.1, 0.2, 0.3)))))
        # a real robot's driver: positions only, velocity and effort left empty
        js.append((rx, T["sensor_msgs/msg/JointState"](header=hdr(t, i), name=list(joints),
                                                      position=np.full(len(joints), 0.1), velocity=np.zeros(0),
                                                      effort=np.zeros(0))))
    if imu_type != "sensor_msgs/msg/Imu":
        imu = ft_l
    topics = {"/base_imu": (imu_type, imu), "/left_ankle_ft": ("geometry_msgs/msg/WrenchStamped", ft_l),
              "/right_ankle_ft": ("geometry_msgs/msg/WrenchStamped", ft_r),
              "/joint_states": ("sensor_msgs/msg/JointState", js)}
    for d in drop:
        topics.pop(d)
    return topics
