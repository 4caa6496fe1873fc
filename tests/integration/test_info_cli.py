"""`serow-lcd info` on bags written by other tools, and every bad-input case of the bag reader: one line, exit 2,
no traceback."""
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import random_log
from plainbag import foreign_topics
from plainbag import write_plain_bag as _write_foreign

from serow_lcd.cli import main
from serow_lcd.errors import LogError
from serow_lcd.io import read_log, write_log
from serow_lcd.pipeline.common import load_robot

TALOS_JOINTS = tuple(load_robot("talos").joint_names)


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "mcap"])
def test_bag_written_by_another_tool(tmp_path, ros1, capsys):
    path = _write_foreign(tmp_path / ("f.bag" if ros1 else "f2"), foreign_topics(ros1), ros1)
    log = read_log(path)
    assert len(log.base_imu) == 50 and log.base_imu.accel[0, 2] == -9.81
    assert log.joints.names == TALOS_JOINTS and np.all(log.joints.v == 0)
    assert log.ft["right"].force[3, 2] == 440.0
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "/base_imu" in out and "500.00" in out


# ------------------------------------------------------------------ bad input: one line, exit 2, no traceback
def _cli_error(capsys, path, *extra):
    rc = main(["info", str(path), *extra])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


def test_missing_file(tmp_path, capsys):
    assert "no such file" in _cli_error(capsys, tmp_path / "nope.bag")


def test_empty_file(tmp_path, capsys):
    (tmp_path / "e.bag").write_bytes(b"")
    assert "empty file" in _cli_error(capsys, tmp_path / "e.bag")


@pytest.mark.parametrize("name", ["t.bag", "t.mcap"])
def test_truncated(tmp_path, capsys, name):
    good = write_log(random_log(0.5, joint_names=TALOS_JOINTS), tmp_path / ("g" + name))
    data = good.read_bytes()
    (tmp_path / name).write_bytes(data[: len(data) // 2])
    err = _cli_error(capsys, tmp_path / name)
    assert str(tmp_path / name) in err and ("truncated" in err or "corrupt" in err)


def test_corrupt(tmp_path, capsys):
    good = write_log(random_log(0.5, joint_names=TALOS_JOINTS), tmp_path / "g.bag")
    data = bytearray(good.read_bytes())
    rng = np.random.default_rng(0)
    for i in rng.integers(200, len(data) - 200, 400):
        data[i] = (data[i] + 1 + int(rng.integers(0, 250))) % 256
    (tmp_path / "c.bag").write_bytes(bytes(data))
    err = _cli_error(capsys, tmp_path / "c.bag")
    assert "c.bag" in err


@pytest.mark.parametrize("name", ["n.bag", "n.mcap", "dir_without_metadata"])
def test_not_a_bag(tmp_path, capsys, name):
    p = tmp_path / name
    if "." in name:
        p.write_text("this is a text file, not a bag\n" * 10)
    else:
        p.mkdir()
        (p / "notes.txt").write_text("hello")
    assert "not a readable" in _cli_error(capsys, p)


def test_missing_required_topic(tmp_path, capsys):
    p = _write_foreign(tmp_path / "m.bag", foreign_topics(True, drop=["/right_ankle_ft"]), True)
    assert "required topic /right_ankle_ft (ft/right) is missing" in _cli_error(capsys, p)


def test_wrong_message_type(tmp_path, capsys):
    p = _write_foreign(tmp_path / "w.bag", foreign_topics(True, imu_type="geometry_msgs/msg/WrenchStamped"), True)
    err = _cli_error(capsys, p)
    assert "topic /base_imu has message type geometry_msgs/msg/WrenchStamped, expected sensor_msgs/msg/Imu" in err


def test_non_finite_value(tmp_path, capsys):
    p = _write_foreign(tmp_path / "nan.bag", foreign_topics(True, nan_at=7), True)
    err = _cli_error(capsys, p)
    assert "topic /base_imu: field 'linear_acceleration.z' is not finite (message 7" in err
    with pytest.raises(LogError):
        read_log(p)


def test_stamps_backwards(tmp_path, capsys):
    st = [10**9 + i * 2_000_000 for i in range(50)]
    st[20], st[21] = st[21], st[20]
    p = _write_foreign(tmp_path / "b.bag", foreign_topics(True, stamps=st), True)
    assert "header stamps go backwards at message 21" in _cli_error(capsys, p)


def test_stamps_duplicated(tmp_path, capsys):
    st = [10**9 + i * 2_000_000 for i in range(50)]
    st[30] = st[29]
    p = _write_foreign(tmp_path / "d.bag", foreign_topics(True, stamps=st), True)
    assert "duplicate header stamp at message 30" in _cli_error(capsys, p)


def test_unknown_joint_is_ignored_and_listed(tmp_path, capsys):
    """A log joint the model lacks is ignored (info lists it); a model joint off the leg chains that the log
    lacks is held at the reference posture (info lists it too)."""
    joints = TALOS_JOINTS[:-1] + ("tail_joint",)
    p = _write_foreign(tmp_path / "j.bag", foreign_topics(True, joints=joints), True)
    assert main(["info", str(p), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["ignored_joints"] == ["tail_joint"] and res["held_joints"] == [TALOS_JOINTS[-1]]
    assert main(["info", str(p)]) == 0
    assert "joints the robot model lacks (ignored) (1): tail_joint" in capsys.readouterr().out


def test_missing_leg_joints(tmp_path, capsys):
    p = _write_foreign(tmp_path / "l.bag", foreign_topics(True, joints=("torso_1_joint",)), True)
    assert "joints the leg kinematics need are missing: leg_left_1_joint" in _cli_error(capsys, p)


def test_gaps_are_reported(tmp_path, capsys):
    st = [10**9 + i * 2_000_000 for i in range(40)] + [10**9 + 40 * 2_000_000 + 300_000_000 + i * 2_000_000 for i in range(40)]
    p = _write_foreign(tmp_path / "g.bag", foreign_topics(True, stamps=st), True)
    assert main(["info", str(p), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    gaps = [g for g in res["gaps"] if g["topic"] == "/base_imu"]
    assert len(gaps) == 1 and gaps[0]["duration_s"] == pytest.approx(0.302) and gaps[0]["start_s"] == pytest.approx(0.078)


def test_console_script_has_no_traceback(tmp_path):
    (tmp_path / "x.bag").write_text("garbage")
    r = subprocess.run([sys.executable, "-m", "serow_lcd", "info", str(tmp_path / "x.bag")], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.startswith("error: ")
