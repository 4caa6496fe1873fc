"""Bag I/O: round trips per storage (the bad-input cases through `serow-lcd info`: tests/integration/test_info_cli.py)."""

from pathlib import Path

import pytest
from conftest import random_log

from serow_lcd.io import read_log, write_log
from serow_lcd.pipeline.common import load_robot

TALOS_JOINTS = tuple(load_robot("talos").joint_names)


@pytest.mark.parametrize("name", ["log.bag", "log.mcap", "log_sqlite3"])
def test_round_trip_each_storage(tmp_path, name):
    log = random_log(1.0, seed=1)
    path = write_log(log, tmp_path / name)
    back = read_log(path)
    for role, s in log.streams().items():
        # ground-truth velocity is rotated into the base frame on disk (ROS Odometry) and back
        tol = 1e-12 if role == "ground_truth" else 0.0
        assert s.equals(back.streams()[role], atol=tol), role
    assert back.meta["seed"] == 1
    assert back.base_imu.frame_id == "imu_link"


def test_compressed_ros1_round_trip(tmp_path):
    log = random_log(0.5, seed=2, with_optional=False)
    back = read_log(write_log(log, tmp_path / "c.bag", compression="lz4"))
    assert back.equals(log)


def test_optional_streams_absent(tmp_path):
    log = random_log(0.5, with_optional=False)
    back = read_log(write_log(log, tmp_path / "min.mcap"))
    assert back.mocap is None and back.ground_truth is None and back.labels == {} and back.foot_imu == {}


def test_write_is_atomic_and_leaves_no_temporaries(tmp_path):
    log = random_log(0.2)
    write_log(log, tmp_path / "a.bag")
    write_log(log, tmp_path / "a.bag")  # overwrite in place
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bag"]


# ------------------------------------------------------------------ bags written directly with rosbags


def test_ros1_bulk_serialisation_equals_rosbags_message_by_message():
    """Every stream of the bundled walk (IMUs, joints, F/T, mocap, ground truth, labels), 1 s of it: the bulk
    ROS1 payloads are rosbags' own bytes for every sample."""
    from rosbags.typesys import Stores, get_typestore

    from serow_lcd.io.bag import _messages, _MsgFactory, _ros1_payloads, role_topics
    from serow_lcd.robot import RobotConfig

    log = read_log(Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag")
    log = log.between(*(lambda t0: (t0, t0 + 1_000_000_000))(log.time_span_ns()[0]))
    ts = get_typestore(Stores.ROS1_NOETIC)
    fac = _MsgFactory(ts, True)
    streams, types = log.streams(), set()
    for role, spec in role_topics(RobotConfig.load("talos").topics, log.feet).items():
        if role not in streams:
            continue
        msgs = list(_messages(log, {role: spec}, fac))
        fast = _ros1_payloads(streams[role], spec[1], fac)
        assert len(fast) == len(msgs) > 100
        assert all(b == bytes(ts.serialize_ros1(m[3], spec[1])) for b, m in zip(fast, msgs)), role
        types.add(spec[1])
    assert len(types) == 6
