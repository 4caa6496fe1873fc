"""The bulk bag reader (serow_lcd/io/rawread.py) reads the very Log rosbags' AnyReader reads, bit for bit, on
every storage, on the bundled and the real logs, and hands anything irregular back to rosbags."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import random_log
from plainbag import foreign_topics, write_plain_bag

from serow_lcd.errors import LogError
from serow_lcd.io import bag, read_log, write_log
from serow_lcd.robot import RobotConfig

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = ROOT / "data" / "talos_mixed_friction_20s.bag"
ICUB_EXCERPT = ROOT / "data" / "icub_com_sinusoid_6s.bag"
ICUB_REAL = ROOT.parent / "shared" / "datasets" / "icub-real" / "com_sinusoid.bag"  # shared/ beside the checkout


def assert_same(a, b):
    """Every stream, array (values, dtype, shape), name, frame id and the meta identical."""
    sa, sb = a.streams(), b.streams()
    assert sa.keys() == sb.keys()
    for role in sa:
        for f in dataclasses.fields(sa[role]):
            x, y = getattr(sa[role], f.name), getattr(sb[role], f.name)
            if isinstance(x, np.ndarray):
                assert (x.dtype, x.shape) == (y.dtype, y.shape) and x.tobytes() == y.tobytes(), (role, f.name)
            else:
                assert x == y, (role, f.name, x, y)
    assert a.meta == b.meta


def took_raw_path(path, config="talos") -> bool:
    cfg = RobotConfig.load(config)
    return bag._read_raw(Path(path), bag.role_topics(cfg.topics, list(cfg.feet))) is not None


@pytest.mark.parametrize("name,compression,raw", [("log.bag", None, True), ("log.bag", "lz4", True),
                                                  ("log.bag", "bz2", True), ("log.mcap", None, True),
                                                  ("log_sqlite3", None, False)])
def test_same_log_as_rosbags_each_storage(tmp_path, monkeypatch, name, compression, raw):
    monkeypatch.setattr(bag._Collector, "CHUNK", 97)  # decode blocks that straddle the bag's chunks
    path = write_log(random_log(1.0, seed=3), tmp_path / name, compression=compression)
    assert took_raw_path(path) is raw  # sqlite3 stays with rosbags (rawread's docstring)
    assert_same(bag.read_bag(path, raw=True), bag.read_bag(path, raw=False))


@pytest.mark.parametrize("path,config", [(BUNDLED, "talos"), (ICUB_EXCERPT, "icub_genova04"),
                                         (ICUB_REAL, "icub_genova04")], ids=["bundled", "icub-excerpt", "icub-real"])
def test_same_log_as_rosbags_on_real_logs(path, config):
    if not path.exists():
        pytest.skip(f"{path} is not here")
    assert took_raw_path(path, config)
    assert_same(bag.read_bag(path, config, raw=True), bag.read_bag(path, config, raw=False))


def test_same_log_as_rosbags_bundled_as_mcap(tmp_path):
    path = write_log(read_log(BUNDLED), tmp_path / "walk.mcap")
    assert took_raw_path(path)
    assert_same(bag.read_bag(path, raw=True), bag.read_bag(path, raw=False))


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "mcap-folder"])
def test_bags_of_other_tools_read_in_bulk(tmp_path, ros1):
    """Bags written by rosbags alone (a ros2 MCAP bag folder, as `ros2 bag record -s mcap` leaves it)."""
    out = write_plain_bag(tmp_path / ("p.bag" if ros1 else "p"), foreign_topics(ros1, n=60), ros1)
    path = out if ros1 else out.parent
    assert took_raw_path(path)
    assert_same(bag.read_bag(path, raw=True), bag.read_bag(path, raw=False))


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "mcap"])
def test_irregular_messages_go_to_rosbags(tmp_path, monkeypatch, ros1):
    monkeypatch.setattr(bag._Collector, "CHUNK", 7)
    topics = foreign_topics(ros1, n=50)
    for i, (_, msg) in enumerate(topics["/base_imu"][1]):  # a frame_id whose length changes
        if i % 3 == 0:
            msg.header.frame_id = "imu_link_renamed"
    path = write_plain_bag(tmp_path / ("b.bag" if ros1 else "b"), topics, ros1)
    assert not took_raw_path(path)
    got = bag.read_bag(path)
    assert_same(got, bag.read_bag(path, raw=False))
    assert got.base_imu.frame_id == "imu_link"  # the last message's


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "mcap"])
def test_changing_joint_set_is_the_same_one_line_error(tmp_path, ros1):
    topics = foreign_topics(ros1, n=40)
    js = topics["/joint_states"][1]
    js[25][1].name = list(reversed(js[25][1].name))
    path = write_plain_bag(tmp_path / ("j.bag" if ros1 else "j"), topics, ros1)
    errs = []
    for raw in (True, False):
        with pytest.raises(LogError) as e:
            bag.read_bag(path, raw=raw)
        errs.append(str(e.value))
    assert errs[0] == errs[1] and "field 'name' changes between messages (message 25)" in errs[0]


def _outcome(path, raw: bool):
    try:
        return bag.read_bag(path, raw=raw)
    except LogError as e:
        return str(e)


@pytest.mark.parametrize("name", ["t.bag", "t.mcap"])
@pytest.mark.parametrize("damage", ["truncated", "zeroed"])
def test_damaged_bag_reads_as_through_rosbags(tmp_path, name, damage):
    """A truncated bag is the same one-line error; a zeroed stretch inside the chunks the same error or
    (where neither reader can tell, as in an MCAP file without checksums) the same Log."""
    path = write_log(random_log(1.0, seed=4), tmp_path / name)
    data = path.read_bytes()
    h = len(data) // 2
    path.write_bytes(data[:h] if damage == "truncated" else data[:h] + bytes(64) + data[h + 64:])
    fast, slow = _outcome(path, True), _outcome(path, False)
    if isinstance(slow, str) or damage == "truncated":
        assert fast == slow and str(path) in slow
    else:
        assert_same(fast, slow)
