"""The bulk ROS1 writer (serow_lcd.io.rawwrite) writes the bytes rosbags' own ROS1 writer writes, for the same
connections and messages; write_bag goes through it for uncompressed ROS1 bags."""
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from serow_lcd.io import rawwrite, read_log, write_log
from serow_lcd.io.rawwrite import Ros1Writer

BUNDLED = Path(__file__).parents[2] / "data" / "talos_mixed_friction_20s.bag"


def _both(messages, conns, tmp_path, threshold=None):
    """Write ``conns`` [(topic, msgtype)] and ``messages`` [(conn index, t_ns, bytes)] with both writers."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    paths = (tmp_path / "rosbags.bag", tmp_path / "ours.bag")
    ref = Writer(paths[0])
    if threshold is not None:
        ref.chunk_threshold = threshold
    with ref:
        rc = [ref.add_connection(t, m, typestore=ts) for t, m in conns]
        for c, t, data in messages:
            ref.write(rc[c], t, data)
    with Ros1Writer(paths[1]) as ours:
        oc = [ours.add_connection(t, m, typestore=ts) for t, m in conns]
        for c, t, data in messages:
            ours.write(oc[c], t, data)
    return [p.read_bytes() for p in paths]


def test_same_bytes_as_rosbags_on_a_real_bag(tmp_path):
    """Every message of the bundled 20 s log (40 MB: many chunks, ten connections), as stored."""
    with AnyReader([BUNDLED]) as r:
        conns = [(c.topic, c.msgtype) for c in r.connections]
        ids = {c.id: i for i, c in enumerate(r.connections)}
        messages = [(ids[c.id], t, bytes(raw)) for c, t, raw in r.messages()]
    a, b = _both(messages, conns, tmp_path)
    assert len(messages) > 50_000 and a == b


def test_same_bytes_with_small_chunks_and_unordered_stamps(tmp_path, monkeypatch):
    """Chunks closed every few messages, a connection with no message, stamps out of order inside a chunk, a
    message at t = 0 and one past 2^32 ns (sec and nsec both in use)."""
    monkeypatch.setattr(rawwrite, "CHUNK_THRESHOLD", 300)
    rng = np.random.default_rng(0)
    conns = [("/a", "std_msgs/msg/String"), ("/b", "std_msgs/msg/String"), ("/unused", "std_msgs/msg/String")]
    ts = [0, 5_000_000_123, 4_999_999_999, 2**33 + 7] + sorted(rng.integers(2**33, 2**40, 60).tolist())
    messages = [(int(rng.integers(0, 2)), int(t), bytes(rng.integers(0, 256, int(rng.integers(0, 90)), dtype=np.uint8)))
                for t in ts]
    a, b = _both(messages, conns, tmp_path, threshold=300)
    assert a == b


def test_write_bag_uses_it_and_reads_back(tmp_path):
    log = read_log(BUNDLED)
    out = write_log(log, tmp_path / "w.bag")
    back = read_log(out)
    for role, st in log.streams().items():  # ground truth's velocity goes through the base frame on disk
        assert st.equals(back.streams()[role], atol=1e-12 if role == "ground_truth" else 0.0), role
    with pytest.raises(FileExistsError):
        Ros1Writer(out)
