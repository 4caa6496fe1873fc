"""Raw messages of chosen topics straight from a bag's storage, a block at a time, without per-message objects.

``rosbags`` yields one ``(connection, time, bytes)`` tuple per message after building one index object per
message: on a 10-minute 500 Hz log (about 3 million messages) that alone takes most of a minute. Here the
storage is read in bulk instead and each topic's serialized messages come out as blocks: a ``(n, L)`` uint8
matrix when the ``n`` messages of the block have one length ``L`` (the fixed-layout case the decoders in
:mod:`.fastdecode` read in one go), a list of ``bytes`` otherwise, with the receive times (int64 ns).

* ROS1 ``.bag`` (format 2.0): the connection and chunk-info records of the index, then per chunk its index
  records (time, offset of every message) and its data (``none``, ``bz2`` or ``lz4``); the record headers of
  a connection's messages in a chunk are compared with the first one's in one vectorised step.
* MCAP (ROS2): the summary's schemas, channels and chunk indexes, then per chunk its message indexes and its
  records (no compression, ``lz4`` or ``zstd``; the checksum checked), the indexed messages checked to be
  every message record of the chunk.

ROS2 sqlite3 directories stay with rosbags: there the time goes to SQLite itself, which a bulk read does not
shorten (measured: ``bench/bench_io.py --storages sqlite3``).

Messages come out per topic in the order ``rosbags.highlevel.AnyReader`` yields them (receive time, ties in
storage order). Anything this reader does not handle the way rosbags does (another bag version, an unindexed
or encrypted bag, an MCAP file without a summary, a topic on several connections, receive times out of
order across chunks) makes ``open()`` return None; a damaged chunk raises. Either way the caller reads the
bag through rosbags instead, which reports damage in its own words.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

_U32 = struct.Struct("<I")
_IDX = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("off", "<u4")])


class RawTopic:
    """One topic as the storage describes it: ``msgtype`` (ROS2 spelling) and ``count`` messages."""

    def __init__(self, topic: str, msgtype: str, count: int):
        self.topic, self.msgtype, self.count = topic, msgtype, count


def _normalize_topic(name: str) -> str:
    """A topic name as rosbags spells it (no empty segments, the leading slash kept)."""
    return "/" * name.startswith("/") + "/".join(x for x in name.split("/") if x)


def _normalize_type(t: str) -> str:
    """``pkg/Type`` (ROS1) -> ``pkg/msg/Type``, as rosbags spells message types."""
    parts = t.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else t


def _fields(header: bytes) -> dict:
    """The ``name=value`` fields of a ROS1 record header."""
    out, i, n = {}, 0, len(header)
    while i + 4 <= n:
        (ln,) = _U32.unpack_from(header, i)
        i += 4
        name, _, value = header[i:i + ln].partition(b"=")
        out[name.decode()] = value
        i += ln
    return out


def _u64(v: bytes) -> int:
    return int.from_bytes(v[:8], "little")


def _u32(v: bytes) -> int:
    return int.from_bytes(v[:4], "little")


class _Storage:
    """A bag file opened by ``open()`` (``{topic: RawTopic}`` or None), read by ``blocks(topics)``."""

    cdr = False

    def __init__(self, path: Path):
        self.path, self.f = path, None

    def close(self) -> None:
        if self.f is not None:
            self.f.close()


def _gather(buf: bytes, starts: np.ndarray, lens: np.ndarray):
    """The messages at ``starts`` with ``lens`` bytes in ``buf``: an (n, L) uint8 matrix if they have one
    length, else a list of bytes."""
    mv = memoryview(buf)
    if np.all(lens == lens[0]):
        L = int(lens[0])
        return np.frombuffer(b"".join([mv[s:s + L] for s in starts.tolist()]), np.uint8).reshape(len(starts), L)
    return [bytes(mv[s:s + ln]) for s, ln in zip(starts.tolist(), lens.tolist())]


# ------------------------------------------------------------------------------------------------ ROS1
class _Ros1(_Storage):
    """A ROS1 bag's index and chunks (the fast path; see the module docstring)."""

    def _record(self, read_data: bool = True):
        """(header fields, data bytes or data length) of the record at the file position."""
        f = self.f
        (hl,) = _U32.unpack(f.read(4))
        h = _fields(f.read(hl))
        (dl,) = _U32.unpack(f.read(4))
        if read_data:
            return h, f.read(dl)
        return h, dl

    def open(self) -> dict | None:
        """``{topic: RawTopic}``, or None if this bag needs rosbags (module docstring)."""
        f = self.f = self.path.open("rb")
        if f.readline() != b"#ROSBAG V2.0\n":
            return None
        h, _ = self._record()
        if h.get("op") != b"\x03" or h.get("encryptor"):
            return None
        index_pos, n_conn, n_chunk = _u64(h["index_pos"]), _u32(h["conn_count"]), _u32(h["chunk_count"])
        if index_pos == 0:
            return None
        f.seek(index_pos)
        conns = {}
        for _ in range(n_conn):
            h, data = self._record()
            if h.get("op") != b"\x07":
                return None
            d = _fields(data)
            conns[_u32(h["conn"])] = (_normalize_topic(h["topic"].decode()), _normalize_type(d["type"].decode()))
        infos = []
        for _ in range(n_chunk):
            h, data = self._record()
            if h.get("op") != b"\x06" or _u32(h["ver"]) != 1:
                return None
            infos.append(_u64(h["chunk_pos"]))
        # every chunk's header and index records (the messages' times and offsets), in chunk order
        self.chunks = []
        per_conn: dict[int, list] = {}
        for pos in infos:
            f.seek(pos)
            h, dl = self._record(read_data=False)
            if h.get("op") != b"\x05":
                return None
            comp = h.get("compression", b"none").decode()
            if comp not in ("none", "bz2", "lz4"):
                return None
            data_pos = f.tell()
            f.seek(dl, 1)
            index = {}
            while True:
                at = f.tell()
                head = f.read(4)
                if len(head) < 4:
                    break
                (hl,) = _U32.unpack(head)
                h = _fields(f.read(hl))
                if h.get("op") != b"\x04":
                    f.seek(at)
                    break
                if _u32(h["ver"]) != 1:
                    return None
                (il,) = _U32.unpack(f.read(4))
                idx = np.frombuffer(f.read(il), _IDX)
                conn = _u32(h["conn"])
                index[conn] = idx
                per_conn.setdefault(conn, []).append(idx)
            self.chunks.append((data_pos, dl, comp, index))
        self.conns = conns
        self.times = {}
        topics: dict[str, RawTopic] = {}
        for cid, (topic, msgtype) in conns.items():
            if topic in topics:  # several connections on one topic: rosbags merges them
                return None
            parts = per_conn.get(cid, [])
            t = np.concatenate([p["sec"].astype(np.int64) * 1_000_000_000 + p["nsec"] for p in parts]) \
                if parts else np.zeros(0, np.int64)
            if len(t) > 1 and np.any(np.diff(t) < 0):  # rosbags sorts by time; chunk order would differ
                return None
            topics[topic] = RawTopic(topic, msgtype, len(t))
        self.topic_conn = {v[0]: k for k, v in conns.items()}
        return topics

    def blocks(self, topics):
        """Yield ``(topic, rx_ns, messages)`` per chunk and wanted topic, in chunk order."""
        import bz2

        want = {self.topic_conn[t]: t for t in topics}
        for data_pos, dl, comp, index in self.chunks:
            mine = [c for c in index if c in want]
            if not mine:
                continue
            self.f.seek(data_pos)
            buf = self.f.read(dl)
            if comp == "bz2":
                buf = bz2.decompress(buf)
            elif comp == "lz4":
                from lz4.frame import decompress
                buf = decompress(buf)
            u8 = np.frombuffer(buf, np.uint8)
            for cid in mine:
                idx = index[cid]
                t = idx["sec"].astype(np.int64) * 1_000_000_000 + idx["nsec"]
                yield want[cid], t, _chunk_messages(buf, u8, idx["off"].astype(np.int64), t, cid)


def _message_at(buf: bytes, off: int, cid: int, t_ns: int) -> tuple[int, int]:
    """(start, length) of the message data a chunk index entry points at (skipping connection records, as
    rosbags does); a ValueError if the record there is not that message."""
    while True:
        (hl,) = _U32.unpack_from(buf, off)
        h = _fields(buf[off + 4:off + 4 + hl])
        (dl,) = _U32.unpack_from(buf, off + 4 + hl)
        if h.get("op") != b"\x07":
            break
        off += 8 + hl + dl
    if h.get("op") != b"\x02" or _u32(h["conn"]) != cid:
        raise ValueError("expected to find message data")
    tv = h["time"]
    if _u32(tv) * 1_000_000_000 + _u32(tv[4:]) != t_ns:
        raise ValueError("message time differs from the chunk index")
    return off + 8 + hl, dl


def _chunk_messages(buf: bytes, u8: np.ndarray, offs: np.ndarray, t: np.ndarray, cid: int):
    """The data of one connection's messages in a chunk: an (n, L) uint8 matrix or a list of bytes."""
    n = len(offs)
    starts, lens = np.zeros(n, np.int64), np.zeros(n, np.int64)
    ok = np.zeros(n, dtype=bool)
    o0 = int(offs[0])
    (hl,) = _U32.unpack_from(buf, o0)
    head = buf[o0 + 4:o0 + 4 + hl]
    width = 8 + hl  # header length, header, data length
    if _fields(head).get("op") == b"\x02" and np.all(offs + width <= len(buf)):
        # every record header byte for byte like the first one (op, conn, field layout) but for its time
        hdr = u8[offs[:, None] + np.arange(width)]
        tpos = 4 + head.find(b"time=") + 5
        same = np.ones(width, dtype=bool)
        same[tpos:tpos + 8] = False
        same[width - 4:] = False
        ok = np.all(hdr[:, same] == hdr[0, same], axis=1)
        tt = np.ascontiguousarray(hdr[:, tpos:tpos + 8]).view("<u4").astype(np.int64)
        ok &= (tt[:, 0] * 1_000_000_000 + tt[:, 1]) == t
        lens = np.ascontiguousarray(hdr[:, width - 4:]).view("<u4").reshape(-1).astype(np.int64)
        starts = offs + width
    for i in np.flatnonzero(~ok):  # anything else record by record, as rosbags reads it
        starts[i], lens[i] = _message_at(buf, int(offs[i]), cid, int(t[i]))
    if np.any(starts + lens > len(buf)):
        raise ValueError("message data runs past the end of its chunk")
    return _gather(buf, starts, lens)


# ------------------------------------------------------------------------------------------------ MCAP
_MAGIC = b"\x89MCAP0\r\n"
_MIDX = np.dtype([("time", "<u8"), ("off", "<u8")])


def _mcap_str(b: bytes, i: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(b, i)
    return b[i + 4:i + 4 + n].decode(), i + 4 + n


class _Mcap(_Storage):
    """A ROS2 MCAP file with a summary (chunk indexes): chunks located and decoded through their message
    indexes, checked to account for every message record of the chunk."""

    cdr = True

    def open(self) -> dict | None:
        path = self.path
        if path.is_dir():  # a ros2 bag folder: its metadata.yaml must name one MCAP file, and that file be here
            import yaml

            info = (yaml.safe_load((path / "metadata.yaml").read_text()) or {})["rosbag2_bagfile_information"]
            files = info["relative_file_paths"]
            if info.get("storage_identifier") != "mcap" or len(files) != 1 or not (path / files[0]).is_file():
                return None
            path = path / files[0]
        f = self.f = path.open("rb")
        if f.read(8) != _MAGIC or f.read(1) != b"\x01":
            return None
        (ln,) = struct.unpack("<Q", f.read(8))
        if _mcap_str(f.read(ln), 0)[0] != "ros2":
            return None
        f.seek(-37, 2)
        foot = f.read(37)
        if foot[-8:] != _MAGIC or foot[:9] != b"\x02\x14" + bytes(7):
            return None
        (summary,) = struct.unpack_from("<Q", foot, 9)
        if not summary:
            return None
        f.seek(summary)
        schemas, channels, chunks = {}, {}, []
        while True:
            op = f.read(1)
            if op in (b"\x02", b"\x0e", b""):
                break
            (ln,) = struct.unpack("<Q", f.read(8))
            rec = f.read(ln)
            if op == b"\x03":
                (sid,) = struct.unpack_from("<H", rec, 0)
                schemas[sid] = _mcap_str(rec, 2)[0]
            elif op == b"\x04":
                cid, sid = struct.unpack_from("<HH", rec, 0)
                topic, i = _mcap_str(rec, 4)
                enc, _ = _mcap_str(rec, i)
                channels[cid] = (topic, schemas.get(sid), enc)
            elif op == b"\x08":
                start, _end, pos, length = struct.unpack_from("<QQQQ", rec, 0)
                (n,) = _U32.unpack_from(rec, 32)
                i = 36 + n
                (mi_len,) = struct.unpack_from("<Q", rec, i)
                comp, i = _mcap_str(rec, i + 8)
                csize, usize = struct.unpack_from("<QQ", rec, i)
                chunks.append((pos, length, mi_len, comp, csize, usize))
        if not chunks or comp_unknown(c[3] for c in chunks):
            return None
        chunks.sort()
        per_chan: dict[int, list] = {}
        self.chunks = []
        for pos, length, mi_len, comp, csize, usize in chunks:
            f.seek(pos + length)
            mi = f.read(mi_len)
            index, i = {}, 0
            while i < len(mi):
                op, ln = mi[i], struct.unpack_from("<Q", mi, i + 1)[0]
                if op == 0x07:
                    (cid,) = struct.unpack_from("<H", mi, i + 9)
                    (n,) = _U32.unpack_from(mi, i + 11)
                    e = np.frombuffer(mi, _MIDX, n // 16, i + 15)
                    e = e[np.argsort(e["off"], kind="stable")]  # record order, then rosbags' stable time sort
                    e = e[np.argsort(e["time"], kind="stable")]
                    index[cid] = e
                    per_chan.setdefault(cid, []).append(e["time"])
                i += 9 + ln
            self.chunks.append((pos, comp, csize, usize, index))
        topics: dict[str, RawTopic] = {}
        self.topic_chan = {}
        for cid, (topic, msgtype, enc) in channels.items():
            if topic in topics or msgtype is None or enc != "cdr":
                return None
            parts = per_chan.get(cid, [])
            t = np.concatenate(parts) if parts else np.zeros(0, np.uint64)
            if len(t) > 1 and np.any(t[1:] < t[:-1]):
                return None
            topics[topic] = RawTopic(topic, msgtype, len(t))
            self.topic_chan[topic] = cid
        return topics

    def blocks(self, topics):
        import zlib

        want = {self.topic_chan[t]: t for t in topics}
        for pos, comp, csize, usize, index in self.chunks:
            if not any(c in want for c in index):
                continue
            f = self.f
            f.seek(pos + 9 + 24)
            (crc,) = _U32.unpack(f.read(4))
            f.seek(pos + 9 + 40 + len(comp))
            buf = f.read(csize)
            if comp == "lz4":
                from lz4.frame import decompress
                buf = decompress(buf)
            elif comp == "zstd":
                buf = _zstd().decompress(buf)
            if len(buf) != usize or (crc and zlib.crc32(buf) != crc):
                raise ValueError("chunk size or checksum mismatch")
            u8 = np.frombuffer(buf, np.uint8)
            _check_covered(buf, u8, index)
            for cid, e in index.items():
                if cid not in want or not len(e):
                    continue
                offs = e["off"].astype(np.int64)
                hdr = u8[offs[:, None] + np.arange(1 + 8 + 2 + 4 + 8)]
                if np.any(hdr[:, 0] != 5) or np.any(hdr[:, 9:11].copy().view("<u2").reshape(-1) != cid):
                    raise ValueError("message index does not point at this channel's messages")
                t = hdr[:, 15:23].copy().view("<u8").reshape(-1)
                if np.any(t != e["time"]):
                    raise ValueError("message index time differs from the message's")
                lens = hdr[:, 1:9].copy().view("<u8").reshape(-1).astype(np.int64) - 22
                if np.any(lens < 0) or np.any(offs + 9 + 22 + lens > len(buf)):
                    raise ValueError("message record runs past the end of its chunk")
                yield want[cid], t.astype(np.int64), _gather(buf, offs + 9 + 22, lens)


def comp_unknown(comps) -> bool:
    return any(c not in ("", "lz4", "zstd") for c in comps)


def _zstd():
    try:
        from compression import zstd
    except ImportError:
        from backports import zstd
    return zstd


def _check_covered(buf: bytes, u8: np.ndarray, index: dict) -> None:
    """Every message record of a decompressed chunk is in its message index (rosbags reads the records, not
    the index): the indexed records and the other records between them tile the chunk."""
    offs = np.sort(np.concatenate([e["off"] for e in index.values()])) if index else np.zeros(0, np.uint64)
    offs = offs.astype(np.int64)
    if len(offs) and offs[-1] + 9 > len(buf):
        raise ValueError("message index points past its chunk")
    lens = u8[offs[:, None] + np.arange(1, 9)].copy().view("<u8").reshape(-1).astype(np.int64)
    ends = offs + 9 + lens
    gap_from = np.r_[0, ends]
    gap_to = np.r_[offs, len(buf)]
    for i in np.flatnonzero(gap_from != gap_to):  # schema or channel records, never a message
        j, stop = int(gap_from[i]), int(gap_to[i])
        while j < stop:
            if buf[j] == 0x05:
                raise ValueError("a message record the message index does not list")
            j += 9 + struct.unpack_from("<Q", buf, j + 1)[0]
        if j != stop:
            raise ValueError("records overlap")


def open_raw(path: Path, storage: str):
    """A raw reader (``.open()`` gives ``{topic: RawTopic}`` or None, then ``.blocks(topics)``, ``.close()``,
    ``.cdr``) for a storage, or None when rosbags must read it (module docstring)."""
    if storage == "ros1":
        return _Ros1(path)
    if storage == "mcap":
        return _Mcap(path)
    return None
