"""Bag I/O: round trips per storage (the bad-input cases through `serow-lcd info`: tests/integration/test_info_cli.py)."""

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
