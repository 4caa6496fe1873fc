"""Other tools' message types: std_msgs labels (stamped at receive time), pose-only ground truth and mocap,
the vectorised decoders against rosbags' deserializer, and the finite-difference twist."""
import numpy as np
import pytest
from conftest import random_log
from plainbag import Msgs, plain_topics, typestore, write_plain_bag

from serow_lcd.errors import LogError
from serow_lcd.io import read_log
from serow_lcd.io.fastdecode import decode_fixed
from serow_lcd.io.msgtypes import (
    POSE_COV,
    SCALARS,
    TRANSFORM,
    decode_scalars,
    pose_rates,
    row,
)
from serow_lcd.pipeline.common import load_robot

TALOS_JOINTS = tuple(load_robot("talos").joint_names)
STORAGES = pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "mcap"])


def _bag(tmp_path, ros1, log=None, **kw):
    log = log or random_log(0.1, joint_names=TALOS_JOINTS)
    topics = plain_topics(log, ros1, **kw)
    return log, topics, (lambda name="p": write_plain_bag(tmp_path / (name + ".bag" if ros1 else name), topics, ros1))


@STORAGES
@pytest.mark.parametrize("label_type", [f"std_msgs/msg/{t}" for t in ("UInt8", "Int8", "UInt16", "Int32", "Bool", "Float32")])
def test_std_msgs_labels_read_at_receive_time(tmp_path, ros1, label_type):
    log, _topics, write = _bag(tmp_path, ros1, label_type=label_type)
    back = read_log(write())
    for foot, lab in log.labels.items():
        got = back.labels[foot]
        assert np.array_equal(got.t_ns, lab.t_ns)  # no header: the receive time, written at the label's stamp
        want = np.where(lab.label == 0, 0, 1) if label_type.endswith("Bool") else lab.label
        assert np.array_equal(got.label, want)
        assert np.all(np.isnan(got.mu)) and np.all(np.isnan(got.f_normal))


@STORAGES
@pytest.mark.parametrize("pose_type", ["geometry_msgs/msg/PoseStamped", POSE_COV, TRANSFORM, "nav_msgs/msg/Odometry"])
def test_pose_types_as_mocap(tmp_path, ros1, pose_type):
    log, _topics, write = _bag(tmp_path, ros1, mocap_type=pose_type)
    back = read_log(write())
    assert type(back.mocap).__name__ == "PoseStream" and back.mocap.frame_id == "world"
    assert back.mocap.equals(log.mocap, atol=1e-15)


def test_pose_only_ground_truth_gets_a_finite_difference_twist(tmp_path):
    """A base moving at constant linear and angular velocity, ground truth as TransformStamped: the
    velocities read back are the true ones (central differences are exact for constant rates)."""
    n, dt = 60, 0.002
    v, w = np.array([0.3, -0.1, 0.05]), np.array([0.2, -0.4, 0.9])
    ang = np.linalg.norm(w) * np.arange(n) * dt
    q = np.concatenate([np.sin(ang / 2)[:, None] * (w / np.linalg.norm(w)), np.cos(ang / 2)[:, None]], axis=1)
    log = random_log(n * dt, joint_names=TALOS_JOINTS)
    log.ground_truth.p_wb[:] = np.arange(n)[:, None] * dt * v
    log.ground_truth.quat_wb[:] = q
    t = log.ground_truth.t_ns
    assert len(t) == n and np.all(np.diff(t) == 2_000_000)
    back = read_log(_bag(tmp_path, True, log=log, truth_type=TRANSFORM)[2]())
    gt = back.ground_truth
    assert np.allclose(gt.v_wb, v, atol=1e-9) and np.allclose(gt.omega_b, w, atol=1e-9)
    vv, ww = pose_rates(t, gt.p_wb, gt.quat_wb)
    assert np.array_equal(vv, gt.v_wb) and np.array_equal(ww, gt.omega_b)


@STORAGES
def test_vectorised_decoders_match_the_deserializer(ros1):
    ts, m = typestore(ros1), Msgs(ros1)
    ser, de = (ts.serialize_ros1, ts.deserialize_ros1) if ros1 else (ts.serialize_cdr, ts.deserialize_cdr)
    rng = np.random.default_rng(3)
    for mt in (POSE_COV, TRANSFORM):
        msgs = [m.pose(mt, 10**9 + i, i, rng.normal(size=3), rng.normal(size=4)) for i in range(20)]
        raws = [ser(x, mt) for x in msgs]
        t, vals = decode_fixed(raws, mt, not ros1)
        assert np.array_equal(t, 10**9 + np.arange(20))
        assert np.array_equal(vals, np.array([row(de(r, mt), mt) for r in raws]))
    for mt in SCALARS:
        data = [True, False, True] if mt.endswith("Bool") else [0, 2, 1]
        raws = [ser(ts.types[mt](data=(float(d) if "Float" in mt else d)), mt) for d in data]
        got = decode_scalars(raws, mt, not ros1)
        assert np.array_equal(got, np.array([row(de(r, mt), mt) for r in raws]), equal_nan=True), mt


def test_bad_std_msgs_label_names_topic_and_field(tmp_path):
    log, topics, write = _bag(tmp_path, True, label_type="std_msgs/msg/Float32")
    F = typestore(True).types["std_msgs/msg/Float32"]
    topics["/ground_truth/left_contact"] = ("std_msgs/msg/Float32", [
        (t, F(data=1.5 if i == 3 else 0.0)) for i, t in enumerate(log.labels["left"].t_ns)])
    with pytest.raises(LogError, match=r"topic /ground_truth/left_contact: field 'data' must be a contact label "
                                       r"0, 1 or 2 \(message 3, value 1.5\)"):
        read_log(write())


def test_required_topic_of_another_type_is_an_error_optional_one_a_warning(tmp_path):
    log, topics, write = _bag(tmp_path, True)
    S = typestore(True).types["std_msgs/msg/String"]
    topics["/mocap/base_pose"] = ("std_msgs/msg/String", [(t, S(data="x")) for t in log.mocap.t_ns])
    topics["/ground_truth/right_contact"] = ("std_msgs/msg/String", [(t, S(data="x")) for t in log.mocap.t_ns])
    back = read_log(write())
    assert back.mocap is None and list(back.labels) == ["left"]
    w = sorted(back.meta["warnings"], key=lambda x: "mocap" not in x)
    assert len(w) == 2 and "optional topic /mocap/base_pose (mocap) has message type std_msgs/msg/String" in w[0]
    assert "geometry_msgs/msg/PoseStamped" in w[0] and w[0].endswith(": skipped")
    assert "/ground_truth/right_contact (labels/right)" in w[1] and "std_msgs/msg/{Bool,UInt8," in w[1]
    topics["/left_ankle_ft"] = topics.pop("/mocap/base_pose")
    with pytest.raises(LogError, match="topic /left_ankle_ft has message type std_msgs/msg/String, "
                                       "expected geometry_msgs/msg/WrenchStamped$"):
        read_log(write("q"))
