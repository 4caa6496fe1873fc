"""ROS bags (ROS1 ``.bag``, ROS2 ``.mcap`` and ROS2 sqlite3 directories) to and from a :class:`Log`.

Reading goes through ``rosbags.highlevel.AnyReader``, so bags written by other tools read like ours; ROS1
bags and MCAP files are read in bulk by :mod:`.rawread` (the same messages in the same order, decoded with
numpy where the layout is fixed), falling back to AnyReader for anything irregular.
Stamps are the message header stamps. Topic names come from the robot config (``topics:``).

Storage by path: ``*.bag`` ROS1; ``*.mcap`` a single ROS2 MCAP file (as ``ros2 bag`` writes inside its
directory; a directory holding ``metadata.yaml`` reads too); any other path is a ROS2 bag directory with
sqlite3 storage.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..geometry.so3 import rotate_by_quats_xyzw
from ..log import (
    BaseStateStream,
    ImuStream,
    JointStream,
    LabelStream,
    Log,
    PoseStream,
    WrenchStream,
)
from ..results import dumps_json
from . import msgtypes
from .msgtypes import xyz as _vec

T_IMU = "sensor_msgs/msg/Imu"
T_JOINTS = "sensor_msgs/msg/JointState"
T_WRENCH = "geometry_msgs/msg/WrenchStamped"
T_POSE = "geometry_msgs/msg/PoseStamped"
T_ODOM = "nav_msgs/msg/Odometry"
T_LABEL = "geometry_msgs/msg/Vector3Stamped"
T_META = "std_msgs/msg/String"
META_TOPIC = "/serow_lcd/meta"  # one JSON string with Log.meta


def storage_of(path: Path) -> str:
    """``ros1``, ``mcap`` or ``sqlite3`` from a path (see the module docstring)."""
    suffix = path.suffix.lower()
    if suffix == ".bag":
        return "ros1"
    if suffix == ".mcap":
        return "mcap"
    if path.is_dir():
        meta = path / "metadata.yaml"
        if meta.is_file() and "mcap" in meta.read_text(errors="replace"):
            return "mcap"
    return "sqlite3"


def role_topics(topics: dict, feet) -> dict:
    """``{role: (topic, msgtype, required)}`` for a config's ``topics`` mapping and foot names."""
    out = {
        "base_imu": (topics["base_imu"], T_IMU, True),
        "joints": (topics["joint_states"], T_JOINTS, True),
    }
    for foot in feet:
        out[f"ft/{foot}"] = (topics["ft"][foot], T_WRENCH, True)
        if topics.get("foot_imu", {}).get(foot):
            out[f"foot_imu/{foot}"] = (topics["foot_imu"][foot], T_IMU, False)
        if topics.get("labels", {}).get(foot):
            out[f"labels/{foot}"] = (topics["labels"][foot], T_LABEL, False)
    if topics.get("mocap"):
        out["mocap"] = (topics["mocap"], T_POSE, False)
    if topics.get("ground_truth"):
        out["ground_truth"] = (topics["ground_truth"], T_ODOM, False)
    return out


# --------------------------------------------------------------------------------------------- reading
def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class _NeedRosbags(Exception):
    """A message the raw reader's numpy decoders cannot read: the whole bag is read again through rosbags."""


class _Collector:
    """Decodes the messages of one role into arrays (any type :mod:`.msgtypes` accepts for the role)."""

    def __init__(self, role: str, topic: str, msgtype: str, count: int):
        self.role, self.topic, self.msgtype = role, topic, msgtype
        self.n = 0
        self.t = np.empty(count, dtype=np.int64)
        # preallocated: a 10-minute 500 Hz log must fit in ~1 GB
        self.vals = None if msgtype == T_JOINTS else np.empty((count, msgtypes.WIDTH[msgtype]))
        self.count = count
        self.names = None
        self.frame_id = ""
        self._raws: list = []
        self._rx: list = []  # receive times: the stamps of messages without a header
        self._blocks: list = []  # (messages, receive times) from add_block, not yet decoded
        self._nblock = 0
        self.header = msgtypes.has_header(msgtype)

    CHUNK = 5000  # raw messages decoded at a time (bounds the memory of the raw bytes)

    def add_raw(self, raw, reader, cdr: bool, t_rx: int = 0) -> None:
        """Queue one serialized message (received at ``t_rx`` ns); decoded in chunks, vectorised where the
        layout allows."""
        self._raws.append(raw)
        self._rx.append(t_rx)
        if len(self._raws) >= self.CHUNK:
            self.flush(reader, cdr)

    def add_block(self, msgs, rx: np.ndarray, cdr: bool) -> None:
        """Queue a block of serialized messages (an (n, L) uint8 matrix or a list of ``bytes``, received at
        ``rx`` ns) from :mod:`.rawread`; decoded in the same chunks of :attr:`CHUNK` messages as
        :meth:`add_raw`'s. A message only rosbags can deserialize raises :class:`_NeedRosbags`."""
        self._blocks.append((msgs, rx))
        self._nblock += len(rx)
        while self._nblock >= self.CHUNK:
            self._decode(*self._take(self.CHUNK), None, cdr)

    def _take(self, k: int):
        """The first ``k`` queued block rows: (a matrix if every piece is one of one width, else a list)."""
        pieces, rxs, need = [], [], k
        while need:
            msgs, rx = self._blocks[0]
            if len(rx) <= need:
                self._blocks.pop(0)
            else:
                self._blocks[0] = (msgs[need:], rx[need:])
                msgs, rx = msgs[:need], rx[:need]
            pieces.append(msgs)
            rxs.append(rx)
            need -= len(rx)
        self._nblock -= k
        if all(isinstance(m, np.ndarray) for m in pieces) and len({m.shape[1] for m in pieces}) == 1:
            msgs = pieces[0] if len(pieces) == 1 else np.concatenate(pieces)
        else:
            msgs = [bytes(r) if isinstance(m, np.ndarray) else r for m in pieces for r in m]
        return msgs, np.concatenate(rxs)

    def flush(self, reader, cdr: bool) -> None:
        """Decode what is queued (``reader``: the rosbags reader for messages numpy cannot decode, or None)."""
        if self._nblock:
            self._decode(*self._take(self._nblock), reader, cdr)
        raws, self._raws = self._raws, []
        rx, self._rx = self._rx, []
        if raws:
            self._decode(raws, np.asarray(rx, dtype=np.int64), reader, cdr)

    def _decode(self, raws, rx: np.ndarray, reader, cdr: bool) -> None:
        from .fastdecode import decode_fixed, decode_joint_states

        def deserialize(raw):
            if reader is None:
                raise _NeedRosbags(self.topic)
            return reader.deserialize(bytes(raw), self.msgtype)

        if not self.header:  # std_msgs scalars: stamped with the bag's receive time
            vals = msgtypes.decode_scalars(raws, self.msgtype, cdr)
            if vals is None:
                vals = np.array([msgtypes.row(deserialize(r), self.msgtype) for r in raws])
            self._block(rx, vals)
            return
        if self.msgtype == T_JOINTS:
            fast = decode_joint_states(raws, cdr)
            if fast is not None and (self.names is None or fast[1] == self.names):
                t, names, q, v, tau = fast
                if self.names is None:
                    self.names = names
                    self.vals = np.empty((self.count, 3 * len(names)))
                self._block(t, np.concatenate([q, v, tau], axis=1))
                return
        else:
            fast = decode_fixed(raws, self.msgtype, cdr)
            if fast is not None:
                if self.msgtype != T_LABEL:
                    self.frame_id = _frame_id(bytes(raws[0]), cdr)
                self._block(*fast)
                return
        if reader is None:
            raise _NeedRosbags(self.topic)
        for raw in raws:
            self.add(deserialize(raw))

    def _block(self, t: np.ndarray, vals: np.ndarray) -> None:
        k = len(t)
        while self.n + k > self.count:
            self.count = max(2 * self.count, self.n + k, 16)
            self.t = np.resize(self.t, self.count)
            self.vals = np.resize(self.vals, (self.count, self.vals.shape[1]))
        self.t[self.n:self.n + k] = t
        self.vals[self.n:self.n + k] = vals
        self.n += k

    def _row(self, row) -> None:
        if self.n >= self.count:  # more messages than the index said: grow
            self.count = max(2 * self.count, 16)
            self.t = np.resize(self.t, self.count)
            self.vals = np.resize(self.vals, (self.count, self.vals.shape[1]))
        self.vals[self.n] = row

    def add(self, msg) -> None:
        mt = self.msgtype
        if mt == T_IMU:
            self.frame_id = msg.header.frame_id
            self._row(_vec(msg.angular_velocity) + _vec(msg.linear_acceleration))
        elif mt == T_WRENCH:
            self.frame_id = msg.header.frame_id
            self._row(_vec(msg.wrench.force) + _vec(msg.wrench.torque))
        elif mt in msgtypes.WIDTH:  # pose and label types with a header
            if mt != T_LABEL:
                self.frame_id = msg.header.frame_id
            self._row(msgtypes.row(msg, mt))
        elif mt == T_JOINTS:
            names = tuple(msg.name)
            n = len(names)
            if self.names is None:
                self.names = names
                self.vals = np.empty((self.count, 3 * n))
            elif names != self.names:
                raise LogError(f"topic {self.topic}: field 'name' changes between messages "
                               f"(message {self.n}); every JointState must list the same joints")
            pos = np.asarray(msg.position, dtype=float)
            vel = np.asarray(msg.velocity, dtype=float) if len(msg.velocity) else np.zeros(n)
            eff = np.asarray(msg.effort, dtype=float) if len(msg.effort) else np.zeros(n)
            for field, arr in (("position", pos), ("velocity", vel), ("effort", eff)):
                if arr.shape != (n,):
                    raise LogError(f"topic {self.topic}: field '{field}' has {arr.shape[0]} values for {n} "
                                   f"joint names (message {self.n})")
            self._row(np.concatenate([pos, vel, eff]))
        self.t[self.n] = _stamp_ns(msg.header)
        self.n += 1


def _frame_id(raw: bytes, cdr: bool) -> str:
    """The header frame_id of one serialized message."""
    off = 4 + 8 if cdr else 4 + 8
    n = int(np.frombuffer(raw, np.dtype("<u4"), 1, off)[0])
    return bytes(raw[off + 4: off + 4 + n]).rstrip(b"\0").decode(errors="replace")


def _check_stream(path: Path, topic: str, t: np.ndarray, values: np.ndarray, fields: list[str],
                  stamp: str = "header stamp") -> None:
    """Non-finite values and stamps that go backwards or repeat: a one-line LogError."""
    if values.size:
        bad = ~np.isfinite(values)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise LogError(f"{path}: topic {topic}: field '{fields[j] if j < len(fields) else j}' is not finite "
                           f"(message {i}, value {values[i, j]})")
    d = np.diff(t)
    if (d < 0).any():
        i = int(np.argmax(d < 0)) + 1
        raise LogError(f"{path}: topic {topic}: {stamp}s go backwards at message {i} "
                       f"({t[i - 1] * 1e-9:.9f} s -> {t[i] * 1e-9:.9f} s)")
    if (d == 0).any():
        i = int(np.argmax(d == 0)) + 1
        raise LogError(f"{path}: topic {topic}: duplicate {stamp} at message {i} ({t[i] * 1e-9:.9f} s)")


_FIELDS = {
    T_IMU: ["angular_velocity.x", "angular_velocity.y", "angular_velocity.z",
            "linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z"],
    T_WRENCH: ["wrench.force.x", "wrench.force.y", "wrench.force.z",
               "wrench.torque.x", "wrench.torque.y", "wrench.torque.z"],
    T_POSE: ["pose.position.x", "pose.position.y", "pose.position.z", "pose.orientation.x",
             "pose.orientation.y", "pose.orientation.z", "pose.orientation.w"],
    T_ODOM: ["pose.pose.position.x", "pose.pose.position.y", "pose.pose.position.z",
             "pose.pose.orientation.x", "pose.pose.orientation.y", "pose.pose.orientation.z",
             "pose.pose.orientation.w", "twist.twist.linear.x", "twist.twist.linear.y", "twist.twist.linear.z",
             "twist.twist.angular.x", "twist.twist.angular.y", "twist.twist.angular.z"],
    T_LABEL: ["vector.x (label)", "vector.y (mu)", "vector.z (normal force)"],
}


def _build(path: Path, c: _Collector):
    t = c.t[:c.n]
    vals = c.vals[:c.n]
    if c.msgtype == T_JOINTS:
        n = len(c.names or ())
        fields = [f"{k}[{nm}]" for k in ("position", "velocity", "effort") for nm in (c.names or ())]
    else:
        fields = _FIELDS.get(c.msgtype) or msgtypes.FIELDS[c.msgtype]
    kind = c.role.split("/")[0]
    # a label's mu and normal force may be NaN (unknown); every other value must be finite
    _check_stream(path, c.topic, t, vals[:, :1] if kind == "labels" else vals, fields,
                  "header stamp" if c.header else "receive time")
    if kind in ("mocap", "ground_truth"):
        qn = np.linalg.norm(vals[:, 3:7], axis=1)
        if len(qn) and np.any(np.abs(qn - 1.0) > 1e-3):
            i = int(np.argmax(np.abs(qn - 1.0) > 1e-3))
            raise LogError(f"{path}: topic {c.topic}: orientation quaternion is not unit length "
                           f"(message {i}, norm {qn[i]:.4f})")
        off = np.abs(qn - 1.0) > 1e-12  # renormalise only where needed: round trips stay bit-exact
        vals[off, 3:7] /= qn[off, None]
    if c.msgtype == T_IMU:
        return ImuStream(t_ns=t, omega=vals[:, :3], accel=vals[:, 3:], frame_id=c.frame_id)
    if c.msgtype == T_WRENCH:
        return WrenchStream(t_ns=t, force=vals[:, :3], torque=vals[:, 3:], frame_id=c.frame_id)
    if kind == "mocap":
        return PoseStream(t_ns=t, p_wb=vals[:, :3], quat_wb=vals[:, 3:7], frame_id=c.frame_id or "world")
    if kind == "ground_truth":
        if c.msgtype == T_ODOM:
            # nav_msgs/Odometry: twist in the child (base) frame; the Log keeps v_wb in the world frame
            v_wb, omega_b = rotate_by_quats_xyzw(vals[:, 3:7], vals[:, 7:10]), vals[:, 10:13]
        else:  # a pose without a twist: velocities by finite differences
            v_wb, omega_b = msgtypes.pose_rates(t, vals[:, :3], vals[:, 3:7])
        return BaseStateStream(t_ns=t, p_wb=vals[:, :3], quat_wb=vals[:, 3:7], v_wb=v_wb, omega_b=omega_b,
                               frame_id=c.frame_id or "world")
    if kind == "labels":
        lab = vals[:, 0]
        if len(lab) and (np.any(lab != np.round(lab)) or np.any((lab < 0) | (lab > 2))):
            i = int(np.argmax((lab != np.round(lab)) | (lab < 0) | (lab > 2)))
            raise LogError(f"{path}: topic {c.topic}: field '{msgtypes.label_field(c.msgtype)}' must be a contact label 0, 1 or 2 "
                           f"(message {i}, value {lab[i]})")
        return LabelStream(t_ns=t, label=lab.astype(np.int8), mu=vals[:, 1], f_normal=vals[:, 2])
    n = len(c.names or ())
    return JointStream(t_ns=t, names=c.names or (), q=vals[:, :n], v=vals[:, n:2 * n], tau=vals[:, 2 * n:])


def _check_path(path: Path) -> None:
    if not path.exists():
        raise LogError(f"{path}: no such file or directory")
    if path.is_file() and path.stat().st_size == 0:
        raise LogError(f"{path}: empty file")


def open_reader(path: Path):
    """An opened ``AnyReader`` for a bag path, with every failure turned into a one-line LogError."""
    from rosbags.highlevel import AnyReader

    _check_path(path)
    st = storage_of(path)
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as e:  # rosbags raises many types for corrupt input
        first = (str(e).splitlines() or [type(e).__name__])[0]
        kind = {"ros1": "ROS1 bag", "mcap": "MCAP bag", "sqlite3": "ROS2 bag directory"}[st]
        raise LogError(f"{path}: not a readable {kind} (empty, truncated or corrupt): {first}") from None
    return reader


def _collectors(path: Path, roles: dict, types: dict, counts: dict):
    """``({topic: _Collector}, warnings)`` for the roles, given each topic's message types and count."""
    collectors, warnings = {}, []
    for role, (topic, _written, required) in roles.items():
        if not types.get(topic):
            if required:
                raise LogError(f"{path}: required topic {topic} ({role}) is missing")
            continue
        msgtype = msgtypes.check_type(path, topic, role, types[topic], required, warnings)
        if msgtype is not None:
            collectors[topic] = _Collector(role, topic, msgtype, counts[topic])
    return collectors, warnings


def _string_data(raw: bytes, cdr: bool) -> str:
    """The ``data`` of a serialized ``std_msgs/String``."""
    off = 4 if cdr else 0
    n = int.from_bytes(raw[off:off + 4], "little")
    if off + 4 + n > len(raw) or (cdr and raw[1] != 1):
        raise ValueError("not a little-endian std_msgs/String")
    return bytes(raw[off + 4:off + 4 + n]).rstrip(b"\0").decode()


def _read_raw(path: Path, roles: dict):
    """``(collectors, warnings, meta)`` read with :mod:`.rawread` (no per-message objects), or None when
    rosbags must read the bag: a storage or layout the raw reader leaves to rosbags, a message its numpy
    decoders cannot read, or any failure (rosbags then reports it the usual way)."""
    import json

    from .rawread import open_raw

    raw = open_raw(path, storage_of(path))
    if raw is None:
        return None
    try:
        topics = raw.open()
        if topics is None:
            return None
        collectors, warnings = _collectors(path, roles, {t: [r.msgtype] for t, r in topics.items()},
                                           {t: r.count for t, r in topics.items()})
        meta = {}
        wanted = list(collectors)
        if META_TOPIC in topics:
            if topics[META_TOPIC].msgtype != T_META:
                return None
            wanted.append(META_TOPIC)
        for topic, rx, msgs in raw.blocks(wanted):
            if topic == META_TOPIC:
                for m in msgs:  # the last one wins, as in the rosbags path
                    meta = json.loads(_string_data(bytes(m), raw.cdr))
            else:
                collectors[topic].add_block(msgs, rx, raw.cdr)
        for c in collectors.values():
            c.flush(None, raw.cdr)
        return collectors, warnings, meta
    except LogError:
        raise
    except Exception:  # _NeedRosbags, or anything rosbags should report in its own words
        return None
    finally:
        raw.close()


def _read_rosbags(path: Path, roles: dict):
    """``(collectors, warnings, meta)`` read message by message through rosbags' AnyReader."""
    import json

    reader = open_reader(path)
    try:
        by_topic = {}
        for conn in reader.connections:
            by_topic.setdefault(conn.topic, []).append(conn)
        collectors, warnings = _collectors(path, roles, {t: [c.msgtype for c in cs] for t, cs in by_topic.items()},
                                           {t: sum(c.msgcount for c in cs) for t, cs in by_topic.items()})
        meta = {}
        wanted = [c for c in reader.connections if c.topic in collectors or c.topic == META_TOPIC]
        try:
            cdr = bool(reader.is2)
            for conn, t_rx, raw in reader.messages(connections=wanted):
                if conn.topic == META_TOPIC:
                    meta = json.loads(reader.deserialize(raw, conn.msgtype).data)
                else:
                    collectors[conn.topic].add_raw(raw, reader, cdr, t_rx)
            for c in collectors.values():
                c.flush(reader, cdr)
        except LogError:
            raise
        except Exception as e:
            first = (str(e).splitlines() or [type(e).__name__])[0]
            raise LogError(f"{path}: truncated or corrupt bag while reading messages: {first}") from None
    finally:
        reader.close()
    return collectors, warnings, meta


def read_bag(path, config="talos", robot=None, raw: bool = True) -> Log:
    """Read a bag into a :class:`Log`, validating it (see ``docs/log-format.md``).

    ``config`` is a robot name, config path or :class:`RobotConfig`; ``robot`` (a :class:`Robot`), when
    given, is used to check joint names: the log must carry the joints the leg kinematics need (joints the
    robot does not have are kept in the Log and ignored by the estimators). ``raw``: read ROS1 bags and
    MCAP files in bulk with :mod:`.rawread` where it applies (the same Log, several times faster; anything
    else, and any failure, goes through rosbags); ``False`` reads every message through rosbags."""
    from ..robot import RobotConfig

    path = Path(path)
    cfg = config if isinstance(config, RobotConfig) else (robot.config if robot is not None else RobotConfig.load(config))
    roles = role_topics(cfg.topics, list(cfg.feet))
    _check_path(path)
    got = _read_raw(path, roles) if raw else None
    collectors, warnings, meta = got if got is not None else _read_rosbags(path, roles)

    streams = {}
    for topic, c in collectors.items():
        if c.n == 0:
            if roles[c.role][2]:
                raise LogError(f"{path}: required topic {topic} ({c.role}) has no messages")
            continue
        streams[c.role] = _build(path, c)
    joints = streams["joints"]
    if not joints.names:
        raise LogError(f"{path}: topic {roles['joints'][0]}: field 'name' is empty")
    if robot is not None:
        from ..errors import ConfigError
        try:  # joints the robot lacks are ignored; those the leg kinematics need must be there
            robot.check_joints(joints.names, where=f"topic {roles['joints'][0]}")
        except ConfigError as e:
            raise LogError(f"{path}: {e}") from None
    names = tuple(cfg.joint_map.get(n, n) for n in joints.names)
    joints = JointStream(t_ns=joints.t_ns, names=names, q=joints.q, v=joints.v, tau=joints.tau)
    feet = list(cfg.feet)
    meta = dict(meta)
    meta["source"] = str(path)  # the file read (a copy of a log carries its original's source)
    meta.pop("warnings", None)  # the warnings of this read only, not of the read before a write
    if warnings:
        meta["warnings"] = warnings
    return Log(
        base_imu=streams["base_imu"], joints=joints,
        ft={f: streams[f"ft/{f}"] for f in feet},
        foot_imu={f: streams[f"foot_imu/{f}"] for f in feet if f"foot_imu/{f}" in streams},
        mocap=streams.get("mocap"), ground_truth=streams.get("ground_truth"),
        labels={f: streams[f"labels/{f}"] for f in feet if f"labels/{f}" in streams},
        meta=meta,
    )


# --------------------------------------------------------------------------------------------- writing
class _MsgFactory:
    """Builds rosbags message objects for one storage (ROS1 headers carry ``seq``)."""

    def __init__(self, typestore, ros1: bool):
        self.ts, self.ros1 = typestore, ros1
        T = typestore.types
        self.Header, self.Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
        self.V3, self.Q, self.Pt = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Point"]
        self.T = T
        self.cov9 = np.zeros(9)
        self.cov36 = np.zeros(36)
        self.cov_unknown = np.array([-1.0] + [0.0] * 8)

    def header(self, t_ns: int, frame_id: str, seq: int):
        stamp = self.Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))
        if self.ros1:
            return self.Header(seq=seq, stamp=stamp, frame_id=frame_id)
        return self.Header(stamp=stamp, frame_id=frame_id)

    def v3(self, a):
        return self.V3(x=float(a[0]), y=float(a[1]), z=float(a[2]))

    def quat(self, q):
        return self.Q(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def pose(self, p, q):
        return self.T["geometry_msgs/msg/Pose"](position=self.T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                                orientation=self.quat(q))


def _messages(log: Log, roles: dict, f: _MsgFactory):
    """Yield ``(topic, msgtype, t_ns, msg)`` for every sample of the log."""
    T = f.T
    s = log.streams()
    for role, (topic, msgtype, _req) in roles.items():
        st = s.get(role)
        if st is None:
            continue
        t = st.t_ns
        if msgtype == T_IMU:
            Imu = T[T_IMU]
            for i in range(len(t)):
                yield topic, msgtype, t[i], Imu(
                    header=f.header(t[i], st.frame_id, i), orientation=f.Q(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=f.cov_unknown, angular_velocity=f.v3(st.omega[i]),
                    angular_velocity_covariance=f.cov9, linear_acceleration=f.v3(st.accel[i]),
                    linear_acceleration_covariance=f.cov9)
        elif msgtype == T_WRENCH:
            W, WS = T["geometry_msgs/msg/Wrench"], T[T_WRENCH]
            for i in range(len(t)):
                yield topic, msgtype, t[i], WS(header=f.header(t[i], st.frame_id, i),
                                               wrench=W(force=f.v3(st.force[i]), torque=f.v3(st.torque[i])))
        elif msgtype == T_POSE:
            PS = T[T_POSE]
            for i in range(len(t)):
                yield topic, msgtype, t[i], PS(header=f.header(t[i], st.frame_id, i), pose=f.pose(st.p_wb[i], st.quat_wb[i]))
        elif msgtype == T_ODOM:
            Od, PWC, TWC, Tw = T[T_ODOM], T["geometry_msgs/msg/PoseWithCovariance"], \
                T["geometry_msgs/msg/TwistWithCovariance"], T["geometry_msgs/msg/Twist"]
            q = st.quat_wb
            qinv = np.concatenate([-q[:, :3], q[:, 3:]], axis=1)
            v_b = rotate_by_quats_xyzw(qinv, st.v_wb)  # Odometry twist is in the child (base) frame
            for i in range(len(t)):
                yield topic, msgtype, t[i], Od(
                    header=f.header(t[i], st.frame_id, i), child_frame_id="base_link",
                    pose=PWC(pose=f.pose(st.p_wb[i], q[i]), covariance=f.cov36),
                    twist=TWC(twist=Tw(linear=f.v3(v_b[i]), angular=f.v3(st.omega_b[i])), covariance=f.cov36))
        elif msgtype == T_LABEL:
            VS = T[T_LABEL]
            for i in range(len(t)):
                yield topic, msgtype, t[i], VS(header=f.header(t[i], "", i),
                                               vector=f.V3(x=float(st.label[i]), y=float(st.mu[i]), z=float(st.f_normal[i])))
        elif msgtype == T_JOINTS:
            JS = T[T_JOINTS]
            names = list(st.names)
            for i in range(len(t)):
                yield topic, msgtype, t[i], JS(header=f.header(t[i], "", i), name=names,
                                               position=st.q[i].copy(), velocity=st.v[i].copy(), effort=st.tau[i].copy())


def _ros1_payloads(st, msgtype: str, f: _MsgFactory, seq0: int = 0) -> list | None:
    """Every sample of one stream serialised as ROS1 messages in one pass over its arrays (the fixed-layout
    types this module writes; the same bytes as ``_messages`` + rosbags' ``serialize_ros1``, which
    :func:`_fast_messages` checks on the first sample), or None for another type. ``seq0``: the header
    sequence number of the first sample (the stream's index of it)."""
    n = len(st.t_ns)
    t = np.asarray(st.t_ns, dtype=np.int64)
    hdr = np.empty((n, 3), dtype="<u4")          # Header: seq, stamp sec, stamp nsec, then frame_id
    hdr[:, 0], hdr[:, 1], hdr[:, 2] = np.arange(seq0, seq0 + n), t // 1_000_000_000, t % 1_000_000_000

    def text(s_: str) -> bytes:
        b = s_.encode()
        return len(b).to_bytes(4, "little") + b

    def f8(*cols) -> np.ndarray:
        return np.ascontiguousarray(np.column_stack([np.asarray(c, dtype=float).reshape(n, -1) for c in cols]), "<f8")

    const = lambda *a: np.concatenate([np.asarray(x, "<f8") for x in a]).tobytes()  # noqa: E731
    if msgtype == T_IMU:
        segs = [text(st.frame_id), const([0.0, 0.0, 0.0, 1.0], f.cov_unknown), f8(st.omega), const(f.cov9),
                f8(st.accel), const(f.cov9)]
    elif msgtype == T_WRENCH:
        segs = [text(st.frame_id), f8(st.force, st.torque)]
    elif msgtype == T_POSE:
        segs = [text(st.frame_id), f8(st.p_wb, st.quat_wb)]
    elif msgtype == T_ODOM:
        q = st.quat_wb
        v_b = rotate_by_quats_xyzw(np.concatenate([-q[:, :3], q[:, 3:]], axis=1), st.v_wb)
        segs = [text(st.frame_id), text("base_link"), f8(st.p_wb, q), const(f.cov36), f8(v_b, st.omega_b),
                const(f.cov36)]
    elif msgtype == T_LABEL:
        segs = [text(""), f8(st.label, st.mu, st.f_normal)]
    elif msgtype == T_JOINTS:
        names = list(st.names)
        cnt = len(names).to_bytes(4, "little")
        segs = [text(""), cnt + b"".join(text(x) for x in names), cnt, f8(st.q), cnt, f8(st.v), cnt, f8(st.tau)]
    else:
        return None
    parts = [hdr.view(np.uint8)] + [np.broadcast_to(np.frombuffer(x, np.uint8), (n, len(x))) if isinstance(x, bytes)
                                    else x.view(np.uint8) for x in segs]
    rows = np.concatenate(parts, axis=1) if n else np.zeros((0, 0), np.uint8)
    buf, w = rows.tobytes(), rows.shape[1]
    return [buf[i * w:(i + 1) * w] for i in range(n)]


def _fast_messages(log: Log, role: str, spec, f: _MsgFactory, ser):
    """``_messages`` of one role as ``(topic, msgtype, t_ns, payload bytes)``, serialised in bulk
    (:func:`_ros1_payloads`) when the first sample's bytes equal rosbags' own, else one by one."""
    topic, msgtype, _req = spec
    st = log.streams()[role]
    one = _messages(log, {role: spec}, f)
    first = next(one, None)
    chunk = 16384                               # samples serialised at once (bounds the memory held)
    payloads = _ros1_payloads(st.take(slice(0, chunk)), msgtype, f) if first is not None else None
    if payloads is None or payloads[0] != bytes(ser(first[3], msgtype)):
        if first is not None:
            yield first[:3] + (ser(first[3], msgtype),)
        for topic_, msgtype_, t, msg in one:
            yield topic_, msgtype_, t, ser(msg, msgtype_)
        return
    for lo in range(0, len(st.t_ns), chunk):
        if lo:
            payloads = _ros1_payloads(st.take(slice(lo, lo + chunk)), msgtype, f, seq0=lo)
        for t, b in zip(st.t_ns[lo:lo + chunk], payloads):
            yield topic, msgtype, t, b


def write_bag(log: Log, path, config="talos", compression: str | None = None) -> Path:
    """Write a :class:`Log` as a bag (storage from the path; see the module docstring), atomically.

    ``compression``: ``None``, ``"lz4"`` or ``"bz2"``: ROS1 chunk compression, which every ROS1 reader
    opens. It is ignored for ROS2 storages (their compression modes are not read by every tool)."""
    import heapq

    from rosbags.typesys import Stores, get_typestore

    from ..robot import RobotConfig

    path = Path(path)
    cfg = config if isinstance(config, RobotConfig) else RobotConfig.load(config)
    roles = role_topics(cfg.topics, log.feet)
    st = storage_of(path)
    ros1 = st == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    fac = _MsgFactory(ts, ros1)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}."))
    try:
        tmp = tmpdir / ("out.bag" if ros1 else "out")
        if ros1 and not compression:  # written in bulk, the same bytes as rosbags' writer (io/rawwrite.py)
            from .rawwrite import Ros1Writer
            w = Ros1Writer(tmp)
        elif ros1:
            from rosbags.rosbag1 import Writer
            w = Writer(tmp)
            w.set_compression(Writer.CompressionFormat[compression.upper()])
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer
            w = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP if st == "mcap" else StoragePlugin.SQLITE3)
        with w:
            conns = {}
            present = log.streams()
            for role, (topic, msgtype, _r) in roles.items():
                if role in present and topic not in conns:
                    conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            mconn = w.add_connection(META_TOPIC, T_META, typestore=ts)
            t0 = log.time_span_ns()[0]
            meta_msg = ts.types[T_META](data=dumps_json(log.meta, indent=None, default=str))
            ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
            w.write(mconn, int(t0), ser(meta_msg, T_META))
            # merge streams by stamp so the bag is in time order
            gens = []
            for role, spec in roles.items():
                if role in present:
                    gens.append(_fast_messages(log, role, spec, fac, ser) if ros1 else
                                ((tp, mt, t, ser(msg, mt)) for tp, mt, t, msg in _messages(log, {role: spec}, fac)))
            for topic, _msgtype, t, payload in heapq.merge(*gens, key=lambda x: x[2]):
                w.write(conns[topic], int(t), payload)
        if ros1:
            os.replace(tmp, path)
        elif st == "mcap":
            files = sorted(tmp.glob("*.mcap"))
            os.replace(files[0], path)
        else:
            if path.exists():
                shutil.rmtree(path)
            os.replace(tmp, path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return path
