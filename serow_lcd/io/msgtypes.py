"""The message types each role of a log accepts, and how a message of each becomes one row of values.

Bags recorded by other tools carry other types than the ones :func:`serow_lcd.io.bag.write_bag` writes:
contact labels as ``std_msgs/UInt8`` (or another ``std_msgs`` integer, float or ``Bool``), ground truth and
mocap as ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``, ``TransformStamped`` or
``nav_msgs/Odometry``. Every type of a role decodes into that role's row layout:

* pose roles (``mocap``, ``ground_truth``): ``x y z qx qy qz qw`` (7 values), plus ``vx vy vz wx wy wz`` (the
  Odometry twist, child frame) for ``nav_msgs/Odometry`` (13 values);
* labels: ``label mu f_normal`` (3 values); a ``std_msgs`` scalar gives its ``data`` as the label (``Bool``:
  true means in contact, label 0; false no contact, label 1) with ``mu`` and ``f_normal`` unknown (NaN).

``std_msgs`` messages have no header: their stamp is the bag's receive time (see ``docs/log-format.md``).
A ground truth without a twist gets its velocities by finite differences of the pose (:func:`pose_rates`).
"""
from __future__ import annotations

import numpy as np

from ..errors import LogError
from ..geometry import so3

IMU = "sensor_msgs/msg/Imu"
JOINTS = "sensor_msgs/msg/JointState"
WRENCH = "geometry_msgs/msg/WrenchStamped"
POSE = "geometry_msgs/msg/PoseStamped"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
TRANSFORM = "geometry_msgs/msg/TransformStamped"
ODOM = "nav_msgs/msg/Odometry"
LABEL = "geometry_msgs/msg/Vector3Stamped"

# std_msgs scalars: little-endian dtype of ``data`` (the whole message: no header)
SCALARS = {
    "std_msgs/msg/Bool": "u1", "std_msgs/msg/UInt8": "u1", "std_msgs/msg/Int8": "i1",
    "std_msgs/msg/UInt16": "<u2", "std_msgs/msg/Int16": "<i2", "std_msgs/msg/UInt32": "<u4",
    "std_msgs/msg/Int32": "<i4", "std_msgs/msg/UInt64": "<u8", "std_msgs/msg/Int64": "<i8",
    "std_msgs/msg/Float32": "<f4", "std_msgs/msg/Float64": "<f8",
}
BOOL = "std_msgs/msg/Bool"
POSE_TYPES = (POSE, POSE_COV, TRANSFORM, ODOM)

# role kind (the part of a role name before '/') -> accepted types, the type write_bag writes first
ACCEPTED = {
    "base_imu": (IMU,), "joints": (JOINTS,), "ft": (WRENCH,), "foot_imu": (IMU,),
    "mocap": (POSE, POSE_COV, TRANSFORM, ODOM),
    "ground_truth": (ODOM, POSE, POSE_COV, TRANSFORM),
    "labels": (LABEL, *SCALARS),
}

WIDTH = {IMU: 6, WRENCH: 6, POSE: 7, POSE_COV: 7, TRANSFORM: 7, ODOM: 13, LABEL: 3, **{t: 3 for t in SCALARS}}

_POSE_FIELDS = ["position.x", "position.y", "position.z", "orientation.x", "orientation.y", "orientation.z",
                "orientation.w"]
_TF_FIELDS = ["translation.x", "translation.y", "translation.z", "rotation.x", "rotation.y", "rotation.z",
              "rotation.w"]
# field names of the row values, for error messages (the types bag.py already names are not repeated)
FIELDS = {
    POSE_COV: [f"pose.pose.{f}" for f in _POSE_FIELDS],
    TRANSFORM: [f"transform.{f}" for f in _TF_FIELDS],
    **{t: ["data", "mu", "f_normal"] for t in SCALARS},
}


def accepted_types(role: str) -> tuple:
    """The message types a role (``mocap``, ``labels/left``...) reads."""
    return ACCEPTED[role.split("/")[0]]


def describe(types) -> str:
    """Message types for a message: the std_msgs scalars in one group."""
    scal = [t.rsplit("/", 1)[1] for t in types if t in SCALARS]
    rest = [t for t in types if t not in SCALARS]
    return ", ".join(rest + ([f"std_msgs/msg/{{{','.join(scal)}}}"] if scal else []))


def check_type(path, topic: str, role: str, types: list, required: bool, warnings: list) -> str | None:
    """The message type to read ``topic`` as for ``role``, given the types of its connections. A type the role
    does not accept (or several types on one topic) is a LogError for a required role; for an optional one it
    appends a warning to ``warnings`` and returns None (the topic is skipped)."""
    got = sorted(set(types))
    accepted = accepted_types(role)
    if len(got) == 1 and got[0] in accepted:
        return got[0]
    want = accepted[0] if len(accepted) == 1 else f"one of {describe(accepted)}"
    if required:
        raise LogError(f"{path}: topic {topic} has message type {', '.join(got)}, expected {want}")
    warnings.append(f"{path}: optional topic {topic} ({role}) has message type {', '.join(got)}, "
                    f"not {want}: skipped")
    return None


def has_header(msgtype: str) -> bool:
    return msgtype not in SCALARS


def label_field(msgtype: str) -> str:
    """The message field that holds the contact label."""
    return "data" if msgtype in SCALARS else "vector.x"


def xyz(v) -> tuple:
    return (v.x, v.y, v.z)


def xyzw(q) -> tuple:
    return (q.x, q.y, q.z, q.w)


def row(msg, msgtype: str) -> tuple:
    """One deserialized pose or label message -> its row of values (module docstring)."""
    if msgtype in SCALARS:
        v = float(msg.data)
        return ((0.0 if msg.data else 1.0) if msgtype == BOOL else v, np.nan, np.nan)
    if msgtype == LABEL:
        return xyz(msg.vector)
    if msgtype == POSE:
        return xyz(msg.pose.position) + xyzw(msg.pose.orientation)
    if msgtype == POSE_COV:
        return xyz(msg.pose.pose.position) + xyzw(msg.pose.pose.orientation)
    if msgtype == TRANSFORM:
        return xyz(msg.transform.translation) + xyzw(msg.transform.rotation)
    if msgtype == ODOM:
        p, tw = msg.pose.pose, msg.twist.twist
        return xyz(p.position) + xyzw(p.orientation) + xyz(tw.linear) + xyz(tw.angular)
    raise KeyError(msgtype)


def decode_scalars(raws, msgtype: str, cdr: bool) -> np.ndarray | None:
    """(N, 3) label rows of serialized ``std_msgs`` scalar messages at once (a list of ``bytes`` or an (N, L)
    uint8 matrix), or None (big-endian CDR)."""
    dt = np.dtype(SCALARS[msgtype])
    off = 4 if cdr else 0  # CDR: 4-byte encapsulation header, then data (aligned to itself from there)
    if isinstance(raws, np.ndarray):
        if (cdr and np.any(raws[:, 1] != 1)) or raws.shape[1] < off + dt.itemsize:
            return None
        data = np.ascontiguousarray(raws[:, off:off + dt.itemsize]).view(dt).reshape(-1).astype(np.float64)
    else:
        if cdr and any(r[1] != 1 for r in raws):
            return None
        if any(len(r) < off + dt.itemsize for r in raws):
            return None
        data = np.frombuffer(b"".join(bytes(r[off:off + dt.itemsize]) for r in raws), dtype=dt).astype(np.float64)
    if msgtype == BOOL:
        data = np.where(data != 0, 0.0, 1.0)
    out = np.full((len(raws), 3), np.nan)
    out[:, 0] = data
    return out


# ----- a ground-truth twist from poses
def pose_rates(t_ns: np.ndarray, p_wb: np.ndarray, quat_wb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocities of a pose trajectory by finite differences (central inside, one-sided at the ends):
    ``v_wb`` (N,3) m/s in the world frame and ``omega_b`` (N,3) rad/s in the base frame."""
    n = len(t_ns)
    if n < 2:
        return np.zeros((n, 3)), np.zeros((n, 3))
    t = (np.asarray(t_ns, dtype=np.int64) - int(t_ns[0])) * 1e-9
    v = np.gradient(p_wb, t, axis=0)
    lo = np.r_[0, np.arange(n - 2), n - 2]
    hi = np.r_[1, np.arange(2, n), n - 1]
    R = so3.quats_xyzw_to_Rs(quat_wb)
    rel = np.swapaxes(R[lo], 1, 2) @ R[hi]  # rotation from sample lo to sample hi, in the base frame at lo
    omega = so3.logs(rel) / (t[hi] - t[lo])[:, None]
    return v, omega
