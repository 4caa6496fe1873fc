"""The vectorised decoder agrees with rosbags' per-message deserializer, and steps aside when it must."""
import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from serow_lcd.io.fastdecode import decode_fixed, decode_joint_states


def _msgs(ros1: bool, frame_ids, rng):
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    V = lambda a: T["geometry_msgs/msg/Vector3"](x=a[0], y=a[1], z=a[2])  # noqa: E731
    out = {"imu": [], "odom": [], "js": []}
    for i, fid in enumerate(frame_ids):
        st = T["builtin_interfaces/msg/Time"](sec=100 + i, nanosec=int(rng.integers(0, 10**9)))
        h = T["std_msgs/msg/Header"](seq=i, stamp=st, frame_id=fid) if ros1 else T["std_msgs/msg/Header"](stamp=st, frame_id=fid)
        w, a, p, v = rng.normal(size=(4, 3))
        q = rng.normal(size=4)
        Q = T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])
        imu = T["sensor_msgs/msg/Imu"](header=h, orientation=Q, orientation_covariance=rng.normal(size=9),
                                       angular_velocity=V(w), angular_velocity_covariance=rng.normal(size=9),
                                       linear_acceleration=V(a), linear_acceleration_covariance=rng.normal(size=9))
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]), orientation=Q)
        od = T["nav_msgs/msg/Odometry"](
            header=h, child_frame_id="base" + "x" * (i % 2 if len(set(frame_ids)) > 1 else 0),
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=rng.normal(size=36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](linear=V(v), angular=V(w)),
                                                             covariance=rng.normal(size=36)))
        js = T["sensor_msgs/msg/JointState"](header=h, name=["a_joint", "bb_joint", "c"], position=rng.normal(size=3),
                                             velocity=rng.normal(size=3), effort=np.zeros(0))
        out["imu"].append((imu, ser(imu, "sensor_msgs/msg/Imu")))
        out["odom"].append((od, ser(od, "nav_msgs/msg/Odometry")))
        out["js"].append((js, ser(js, "sensor_msgs/msg/JointState")))
    return out


def _t(m):
    return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "cdr"])
@pytest.mark.parametrize("fid", ["", "imu_link", "odd"])
def test_matches_deserializer(ros1, fid):
    rng = np.random.default_rng(0)
    m = _msgs(ros1, [fid] * 20, rng)
    t, vals = decode_fixed([r for _, r in m["imu"]], "sensor_msgs/msg/Imu", cdr=not ros1)
    assert list(t) == [_t(x) for x, _ in m["imu"]]
    for (x, _), row in zip(m["imu"], vals):
        a, b = x.angular_velocity, x.linear_acceleration
        assert list(row) == [a.x, a.y, a.z, b.x, b.y, b.z]
    t, vals = decode_fixed([r for _, r in m["odom"]], "nav_msgs/msg/Odometry", cdr=not ros1)
    for (x, _), row in zip(m["odom"], vals):
        p, q, tw = x.pose.pose.position, x.pose.pose.orientation, x.twist.twist
        assert list(row) == [p.x, p.y, p.z, q.x, q.y, q.z, q.w, tw.linear.x, tw.linear.y, tw.linear.z,
                             tw.angular.x, tw.angular.y, tw.angular.z]
    t, names, q, v, tau = decode_joint_states([r for _, r in m["js"]], cdr=not ros1)
    assert names == ("a_joint", "bb_joint", "c")
    assert np.array_equal(q, np.array([x.position for x, _ in m["js"]]))
    assert np.array_equal(v, np.array([x.velocity for x, _ in m["js"]])) and np.all(tau == 0)


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "cdr"])
def test_varying_layout_falls_back(ros1):
    rng = np.random.default_rng(1)
    m = _msgs(ros1, ["a", "bbbbbbbbb"] * 5, rng)
    assert decode_fixed([r for _, r in m["imu"]], "sensor_msgs/msg/Imu", cdr=not ros1) is None
    # same total length, but the two strings trade bytes: must not decode with the first message's offsets
    m = _msgs(ros1, ["ab", "a"] * 5, rng)
    assert decode_fixed([r for _, r in m["odom"]], "nav_msgs/msg/Odometry", cdr=not ros1) is None
