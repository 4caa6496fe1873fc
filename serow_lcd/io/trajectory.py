"""Estimated trajectories to and from files: TUM text (``t x y z qx qy qz qw``, the format evo reads) and a
ROS1 bag with one ``nav_msgs/Odometry`` topic. Writes are atomic."""
from __future__ import annotations

import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..geometry.so3 import quats_xyzw_to_Rs
from ..results import atomic_write_text

TRAJECTORY_TOPIC = "/estimate/base_odom"


def write_tum(path, t_ns: np.ndarray, p_wb: np.ndarray, quat_wb: np.ndarray) -> Path:
    """TUM text: one line per pose, ``t`` in seconds (9 decimals), position m, quaternion xyzw."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    sec, nsec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
    buf = io.StringIO()
    body = np.column_stack([np.asarray(p_wb, dtype=float), np.asarray(quat_wb, dtype=float)])
    for s, ns, row in zip(sec, nsec, body):
        buf.write(f"{s}.{ns:09d} " + " ".join(f"{v:.9f}" for v in row) + "\n")
    atomic_write_text(path, buf.getvalue())
    return Path(path)


def read_tum(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t_ns, p_wb (N,3), quat_wb (N,4) xyzw)`` from a TUM file (comment lines start with #)."""
    path = Path(path)
    t, rows = [], []
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise LogError(f"{path}: cannot read TUM trajectory: {e.strerror}") from None
    for k, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 8:
            raise LogError(f"{path}:{k}: a TUM line has 8 fields (t x y z qx qy qz qw), found {len(parts)}")
        s, _, frac = parts[0].partition(".")
        try:
            t.append(int(s) * 1_000_000_000 + int((frac + "000000000")[:9]) * (1 if not s.startswith("-") else -1))
            rows.append([float(x) for x in parts[1:]])
        except ValueError:
            raise LogError(f"{path}:{k}: not a number in a TUM line") from None
    a = np.asarray(rows, dtype=float).reshape(-1, 7)
    if not np.all(np.isfinite(a)):
        raise LogError(f"{path}: TUM trajectory has non-finite values")
    return np.asarray(t, dtype=np.int64), a[:, :3], a[:, 3:]


def write_trajectory_bag(path, t_ns, p_wb, quat_wb, v_wb, cov_diag=None, topic: str = TRAJECTORY_TOPIC,
                         frame_id: str = "world", child_frame_id: str = "base_link") -> Path:
    """A ROS1 bag with ``topic`` (nav_msgs/Odometry): pose in ``frame_id``, twist linear velocity in the child
    (base) frame as the message defines it; the pose covariance diagonal from ``cov_diag`` columns
    (theta_x..z, p_x..z: ROS orders position then orientation), the twist covariance left zero."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    Od, Hd, Tm = T["nav_msgs/msg/Odometry"], T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    PWC, TWC, Pose, Tw = (T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/TwistWithCovariance"],
                          T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Twist"])
    Pt, Q, V3 = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    t_ns = np.asarray(t_ns, dtype=np.int64)
    R = quats_xyzw_to_Rs(np.asarray(quat_wb, dtype=float))
    v_b = np.einsum("nji,nj->ni", R, np.asarray(v_wb, dtype=float))
    zero36 = np.zeros(36)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}."))
    try:
        tmp = tmpdir / "out.bag"
        with Writer(tmp) as w:
            conn = w.add_connection(topic, "nav_msgs/msg/Odometry", typestore=ts)
            for i in range(len(t_ns)):
                cov = zero36.copy()
                if cov_diag is not None and np.shape(cov_diag)[1] >= 6:  # back ends may report none
                    c = cov_diag[i]
                    cov[[0, 7, 14]] = c[3:6]
                    cov[[21, 28, 35]] = c[0:3]
                ti = int(t_ns[i])
                hdr = Hd(seq=i, stamp=Tm(sec=ti // 1_000_000_000, nanosec=ti % 1_000_000_000), frame_id=frame_id)
                p, q, v = p_wb[i], quat_wb[i], v_b[i]
                msg = Od(header=hdr, child_frame_id=child_frame_id,
                         pose=PWC(pose=Pose(position=Pt(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                            orientation=Q(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))),
                                  covariance=cov),
                         twist=TWC(twist=Tw(linear=V3(x=float(v[0]), y=float(v[1]), z=float(v[2])),
                                            angular=V3(x=0.0, y=0.0, z=0.0)), covariance=zero36))
                w.write(conn, ti, ts.serialize_ros1(msg, "nav_msgs/msg/Odometry"))
        os.replace(tmp, path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return path


def read_trajectory_bag(path, topic: str = TRAJECTORY_TOPIC) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t_ns, p_wb, quat_wb)`` of ``topic`` in a ROS1 bag written by :func:`write_trajectory_bag`."""
    from rosbags.rosbag1 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    t, rows = [], []
    with Reader(Path(path)) as r:
        conns = [c for c in r.connections if c.topic == topic]
        if not conns:
            raise LogError(f"{path}: no topic {topic}")
        for c, stamp, raw in r.messages(connections=conns):
            m = ts.deserialize_ros1(raw, c.msgtype)
            t.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
            pp, qq = m.pose.pose.position, m.pose.pose.orientation
            rows.append([pp.x, pp.y, pp.z, qq.x, qq.y, qq.z, qq.w])
    a = np.asarray(rows, dtype=float).reshape(-1, 7)
    return np.asarray(t, dtype=np.int64), a[:, :3], a[:, 3:]
