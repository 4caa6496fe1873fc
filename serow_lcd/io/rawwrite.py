"""ROS1 bags (format 2.0) written in bulk: the records of a whole chunk assembled in memory and written at once.

:func:`serow_lcd.io.bag.write_bag` writes uncompressed ROS1 bags through :class:`Ros1Writer` (compressed ones,
and ROS2 storages, through rosbags' writers). The layout is the one rosbags' ``rosbag1.Writer`` produces, record
for record (tests/unit/test_io_rawwrite.py checks the bytes are the same), so a bag does not depend on which
writer made it:

* ``#ROSBAG V2.0\\n``, then the bag header record (``op`` 0x03: ``index_pos``, ``conn_count``, ``chunk_count``)
  padded with spaces to 4096 bytes, rewritten in place when the bag is closed;
* chunks (``op`` 0x05, ``compression=none``, ``size``) of at most a little over 1 MiB: the connection records
  (``op`` 0x07) in the first one, then message records (``op`` 0x02: ``conn``, ``time``), each chunk followed by
  one index record per connection (``op`` 0x04: ``ver`` 1, ``conn``, ``count``; per message its time and offset
  in the chunk), connections in the order of their first message in the chunk;
* after the last chunk, every connection record again, then one chunk-info record per chunk (``op`` 0x06:
  ``ver`` 1, ``chunk_pos``, ``start_time``, ``end_time``, ``count``; per connection its message count).

A record is ``header_len`` (u32), the header (fields ``len`` (u32) + ``name=value``), ``data_len`` (u32) and
the data; integers little-endian, times as ``sec``, ``nsec`` (u32 each) of the nanosecond stamp.
"""
from __future__ import annotations

import struct
from pathlib import Path

CHUNK_THRESHOLD = 1 << 20  # a chunk is closed once its data grows past this many bytes

_U32 = struct.Struct("<L")
_MSG_HEAD = struct.Struct("<L L4s L5sL L5sLL L")  # header length, op, conn, time, then the data length
_MSG_HEAD_LEN = 4 + 4 + (4 + 9) + (4 + 13)        # the message header's fields with their lengths


def _field(name: str, value: bytes) -> bytes:
    kv = name.encode() + b"=" + value
    return _U32.pack(len(kv)) + kv


def _head(fields: list) -> bytes:
    """A record's header: its length, then ``fields`` [(name, value bytes)] in order."""
    head = b"".join(_field(k, v) for k, v in fields)
    return _U32.pack(len(head)) + head


def _record(fields: list, data: bytes = b"") -> bytes:
    """One record: the header of ``fields``, then ``data`` with its length."""
    return _head(fields) + _U32.pack(len(data)) + data


def _time(t_ns: int) -> bytes:
    return struct.pack("<LL", t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def _op(code: int) -> tuple:
    return ("op", bytes([code]))


class Ros1Writer:
    """An uncompressed ROS1 bag at ``path`` (a new file): :meth:`add_connection` for every topic first, then
    :meth:`write` the messages in time order, then :meth:`close` (or use it as a context manager)."""

    def __init__(self, path):
        self.path = Path(path)
        self._f = self.path.open("xb")
        self._f.write(b"#ROSBAG V2.0\n")
        self._f.write(self._bag_header(0, 0, 0))
        self._conns: list[bytes] = []      # each connection's record
        self._chunks: list[tuple] = []     # (chunk_pos, start_ns, end_ns, [(conn, count)])
        self._new_chunk()

    # ----- records
    @staticmethod
    def _bag_header(index_pos: int, n_conns: int, n_chunks: int) -> bytes:
        head = _head([_op(3), ("index_pos", struct.pack("<Q", index_pos)), ("conn_count", _U32.pack(n_conns)),
                      ("chunk_count", _U32.pack(n_chunks))])
        pad = 4096 - 4 - len(head)  # the record, padded with spaces: 4096 bytes after the magic line
        return head + _U32.pack(pad) + b" " * pad

    def add_connection(self, topic: str, msgtype: str, *, typestore) -> int:
        """A new connection of ``msgtype`` (``pkg/msg/Type``, its definition and MD5 sum from rosbags'
        ``typestore``); returns its id (what :meth:`write` takes)."""
        from rosbags.typesys.msg import denormalize_msgtype

        msgdef, md5sum = typestore.generate_msgdef(msgtype)
        cid = len(self._conns)
        data = b"".join(_field(k, v.encode()) for k, v in [("topic", topic), ("type", denormalize_msgtype(msgtype)),
                                                            ("md5sum", md5sum), ("message_definition", msgdef)])
        rec = _record([_op(7), ("conn", _U32.pack(cid)), ("topic", topic.encode())], data)
        self._conns.append(rec)
        self._parts.append(rec)
        self._size += len(rec)
        return cid

    def _new_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._size = 0
        self._index: dict[int, list] = {}  # conn -> [time bytes + offset bytes, ...] (insertion: first message)
        self._start = self._end = None

    def write(self, conn: int, t_ns: int, data: bytes) -> None:
        """One message of connection ``conn`` stamped ``t_ns`` (int ns, time order) with serialised ``data``."""
        sec, nsec = divmod(t_ns, 1_000_000_000)
        idx = self._index.get(conn)
        if idx is None:
            idx = self._index[conn] = []
        idx.append((sec, nsec, self._size))
        if self._start is None or t_ns < self._start:
            self._start = t_ns
        if self._end is None or t_ns > self._end:
            self._end = t_ns
        head = _MSG_HEAD.pack(_MSG_HEAD_LEN, 4, b"op=\x02", 9, b"conn=", conn, 13, b"time=", sec, nsec, len(data))
        self._parts.append(head)
        self._parts.append(data)
        self._size += len(head) + len(data)
        if self._size > CHUNK_THRESHOLD:
            self._flush()

    def _flush(self) -> None:
        if self._size == 0:
            return
        f = self._f
        pos = f.tell()
        size = _U32.pack(self._size)  # uncompressed: the data length is the chunk's size
        f.write(_head([_op(5), ("compression", b"none"), ("size", size)]) + size)
        f.write(b"".join(self._parts))
        for cid, items in self._index.items():
            body = b"".join(struct.pack("<LLL", s, n, o) for s, n, o in items)
            f.write(_record([_op(4), ("ver", _U32.pack(1)), ("conn", _U32.pack(cid)), ("count", _U32.pack(len(items)))],
                            body))
        start = 0 if self._start is None else self._start
        self._chunks.append((pos, start, self._end or 0, [(c, len(v)) for c, v in self._index.items()]))
        self._new_chunk()

    def close(self) -> None:
        """Write the last chunk, the index (connections, chunk infos) and the final bag header."""
        self._flush()
        f = self._f
        index_pos = f.tell()
        for rec in self._conns:
            f.write(rec)
        for pos, start, end, counts in self._chunks:
            body = b"".join(struct.pack("<LL", c, n) for c, n in counts)
            f.write(_record([_op(6), ("ver", _U32.pack(1)), ("chunk_pos", struct.pack("<Q", pos)),
                             ("start_time", _time(start)), ("end_time", _time(end)), ("count", _U32.pack(len(counts)))],
                            body))
        f.seek(13)
        f.write(self._bag_header(index_pos, len(self._conns), len(self._chunks)))
        f.close()

    def abort(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False
