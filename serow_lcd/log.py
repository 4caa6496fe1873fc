"""The in-memory representation of a TALOS-style log.

A :class:`Log` is a set of named, time-stamped streams of numpy arrays. It knows nothing
about files (see :mod:`serow_lcd.io`). Conventions (``docs/log-format.md``):

* stamps are int64 nanoseconds (``t_ns``), strictly increasing inside a stream;
* world frame z up, gravity (0, 0, -9.81) m/s^2;
* ``R_ab`` maps vectors in frame b into frame a, ``p_ab`` is b's origin in a;
* quaternions are (x, y, z, w);
* feet are addressed by name (``"left"``, ``"right"`` for TALOS);
* contact labels: 0 stable, 1 no contact, 2 slip.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

LABEL_STABLE, LABEL_NO_CONTACT, LABEL_SLIP = 0, 1, 2
LABEL_NAMES = {LABEL_STABLE: "stable", LABEL_NO_CONTACT: "no_contact", LABEL_SLIP: "slip"}


@dataclass
class Stream:
    """Base class: a stream of samples with int64 nanosecond stamps ``t_ns`` (N,)."""

    t_ns: np.ndarray

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64).reshape(-1)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def t_s(self) -> np.ndarray:
        """Stamps in float seconds."""
        return self.t_ns.astype(np.float64) * 1e-9

    def array_fields(self) -> list[str]:
        return [f.name for f in dataclasses.fields(self)
                if isinstance(getattr(self, f.name), np.ndarray)]

    def rate_hz(self) -> float:
        """Mean sample rate over the stream (0 for fewer than two samples)."""
        if len(self) < 2:
            return 0.0
        span = (self.t_ns[-1] - self.t_ns[0]) * 1e-9
        return float((len(self) - 1) / span) if span > 0 else 0.0

    def take(self, idx) -> "Stream":
        """A new stream of the same type holding the samples ``idx`` (slice, mask or indices)."""
        kw = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            kw[f.name] = v[idx] if isinstance(v, np.ndarray) else v
        return type(self)(**kw)

    def between(self, t0_ns: int, t1_ns: int) -> "Stream":
        """Samples with ``t0_ns <= t_ns < t1_ns``."""
        i0, i1 = np.searchsorted(self.t_ns, [t0_ns, t1_ns], side="left")
        return self.take(slice(int(i0), int(i1)))

    def equals(self, other: "Stream", rtol: float = 0.0, atol: float = 0.0) -> bool:
        if type(self) is not type(other):
            return False
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray):
                if a.shape != b.shape or not np.allclose(a, b, rtol=rtol, atol=atol, equal_nan=False):
                    return False
            elif a != b:
                return False
        return True


@dataclass
class ImuStream(Stream):
    """IMU samples in the sensor frame: ``omega`` (N,3) rad/s, ``accel`` (N,3) m/s^2 specific force
    (gravity included: an IMU at rest reads +9.81 along the world's up axis)."""

    omega: np.ndarray = None
    accel: np.ndarray = None
    frame_id: str = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        self.omega = np.asarray(self.omega, dtype=np.float64).reshape(-1, 3)
        self.accel = np.asarray(self.accel, dtype=np.float64).reshape(-1, 3)


@dataclass
class JointStream(Stream):
    """Joint encoders: ``names`` (model names after the config's joint map), ``q`` (N,J) rad or m,
    ``v`` (N,J) rad/s, ``tau`` (N,J) N m."""

    names: tuple = ()
    q: np.ndarray = None
    v: np.ndarray = None
    tau: np.ndarray = None

    def __post_init__(self) -> None:
        super().__post_init__()
        self.names = tuple(self.names)
        n, j = len(self.t_ns), len(self.names)
        self.q = np.asarray(self.q, dtype=np.float64).reshape(n, j)
        self.v = (np.zeros((n, j)) if self.v is None else np.asarray(self.v, dtype=np.float64)).reshape(n, j)
        self.tau = (np.zeros((n, j)) if self.tau is None else np.asarray(self.tau, dtype=np.float64)).reshape(n, j)


@dataclass
class WrenchStream(Stream):
    """6-axis F/T in the sensor frame: ``force`` (N,3) N and ``torque`` (N,3) N m that the ground
    exerts on the foot, measured at the sensor origin (for TALOS ``leg_*_6_link``)."""

    force: np.ndarray = None
    torque: np.ndarray = None
    frame_id: str = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        self.force = np.asarray(self.force, dtype=np.float64).reshape(-1, 3)
        self.torque = np.asarray(self.torque, dtype=np.float64).reshape(-1, 3)


@dataclass
class PoseStream(Stream):
    """Base pose in the world: ``p_wb`` (N,3) m and ``quat_wb`` (N,4) (x, y, z, w)."""

    p_wb: np.ndarray = None
    quat_wb: np.ndarray = None
    frame_id: str = "world"

    def __post_init__(self) -> None:
        super().__post_init__()
        self.p_wb = np.asarray(self.p_wb, dtype=np.float64).reshape(-1, 3)
        self.quat_wb = np.asarray(self.quat_wb, dtype=np.float64).reshape(-1, 4)


@dataclass
class BaseStateStream(PoseStream):
    """Ground-truth base state: pose as :class:`PoseStream`, plus ``v_wb`` (N,3) m/s the base
    linear velocity in the world frame and ``omega_b`` (N,3) rad/s the angular velocity in the base frame."""

    v_wb: np.ndarray = None
    omega_b: np.ndarray = None

    def __post_init__(self) -> None:
        super().__post_init__()
        n = len(self.t_ns)
        self.v_wb = (np.zeros((n, 3)) if self.v_wb is None else np.asarray(self.v_wb, dtype=np.float64)).reshape(n, 3)
        self.omega_b = (np.zeros((n, 3)) if self.omega_b is None else np.asarray(self.omega_b, dtype=np.float64)).reshape(n, 3)


@dataclass
class LabelStream(Stream):
    """Per-foot ground-truth contact: ``label`` (N,) int8 (0 stable, 1 no contact, 2 slip),
    ``mu`` (N,) friction coefficient of the floor under the foot (NaN when unknown),
    ``f_normal`` (N,) N the normal contact force on the foot."""

    label: np.ndarray = None
    mu: np.ndarray = None
    f_normal: np.ndarray = None

    def __post_init__(self) -> None:
        super().__post_init__()
        n = len(self.t_ns)
        self.label = np.asarray(self.label, dtype=np.int8).reshape(n)
        self.mu = (np.full(n, np.nan) if self.mu is None else np.asarray(self.mu, dtype=np.float64)).reshape(n)
        self.f_normal = (np.full(n, np.nan) if self.f_normal is None else np.asarray(self.f_normal, dtype=np.float64)).reshape(n)

    def shares(self) -> dict:
        """Share of each label, e.g. ``{"stable": 0.6, "no_contact": 0.3, "slip": 0.1}``."""
        n = max(len(self), 1)
        return {name: float(np.count_nonzero(self.label == k)) / n for k, name in LABEL_NAMES.items()}


@dataclass
class Log:
    """A TALOS-style log. Required: ``base_imu``, ``joints`` and ``ft`` (one wrench stream per foot).
    Optional: ``foot_imu`` (per foot), ``mocap``, ``ground_truth``, ``labels`` (per foot).
    ``meta`` holds free-form metadata (robot, scenario, seed, label thresholds...), JSON-serialisable."""

    base_imu: ImuStream
    joints: JointStream
    ft: dict = field(default_factory=dict)
    foot_imu: dict = field(default_factory=dict)
    mocap: Optional[PoseStream] = None
    ground_truth: Optional[BaseStateStream] = None
    labels: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def feet(self) -> list[str]:
        return list(self.ft.keys())

    def streams(self) -> dict:
        """All streams by role name: ``base_imu``, ``joints``, ``ft/left``, ``foot_imu/left``, ``mocap``,
        ``ground_truth``, ``labels/left``..."""
        out = {"base_imu": self.base_imu, "joints": self.joints}
        for k, s in self.ft.items():
            out[f"ft/{k}"] = s
        for k, s in self.foot_imu.items():
            out[f"foot_imu/{k}"] = s
        if self.mocap is not None:
            out["mocap"] = self.mocap
        if self.ground_truth is not None:
            out["ground_truth"] = self.ground_truth
        for k, s in self.labels.items():
            out[f"labels/{k}"] = s
        return out

    def time_span_ns(self) -> tuple[int, int]:
        starts = [int(s.t_ns[0]) for s in self.streams().values() if len(s)]
        ends = [int(s.t_ns[-1]) for s in self.streams().values() if len(s)]
        return min(starts), max(ends)

    @property
    def duration_s(self) -> float:
        t0, t1 = self.time_span_ns()
        return (t1 - t0) * 1e-9

    def between(self, t0_ns: int, t1_ns: int) -> "Log":
        """The part of the log with ``t0_ns <= t < t1_ns``."""
        return Log(
            base_imu=self.base_imu.between(t0_ns, t1_ns),
            joints=self.joints.between(t0_ns, t1_ns),
            ft={k: s.between(t0_ns, t1_ns) for k, s in self.ft.items()},
            foot_imu={k: s.between(t0_ns, t1_ns) for k, s in self.foot_imu.items()},
            mocap=None if self.mocap is None else self.mocap.between(t0_ns, t1_ns),
            ground_truth=None if self.ground_truth is None else self.ground_truth.between(t0_ns, t1_ns),
            labels={k: s.between(t0_ns, t1_ns) for k, s in self.labels.items()},
            meta=dict(self.meta),
        )

    def equals(self, other: "Log", rtol: float = 0.0, atol: float = 0.0) -> bool:
        a, b = self.streams(), other.streams()
        if a.keys() != b.keys():
            return False
        return all(a[k].equals(b[k], rtol=rtol, atol=atol) for k in a)


def all_finite(a: np.ndarray) -> bool:
    """``np.isfinite(a).all()``, in one summing pass: a sum is finite only when every term is (a sum that
    overflows, or a non-finite one, is decided by the exact test)."""
    a = np.asarray(a)
    if a.size == 0:
        return True
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.add.reduce(a, axis=None)  # any memory layout, no copy
    return bool(np.isfinite(total)) or bool(np.isfinite(a).all())


_FEW_COLUMNS = 5  # up to this many columns np.interp one by one is faster than the shared search and gathers


def interp_columns(xd: np.ndarray, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``np.interp(xd, x, v[:, j])`` for every column j of ``v`` (N, D) at once, bit for bit: one search of
    ``xd`` (M,) in the increasing ``x`` (N,) and the same arithmetic as numpy's (``slope * (xd - x[j]) +
    v[j]``, held at the ends), shared by every column. A few columns, and non-finite or unsorted input, go
    column by column through ``np.interp`` itself."""
    v = np.asarray(v, dtype=np.float64)
    n = len(x)
    if v.shape[1] <= _FEW_COLUMNS or n < 2 or len(xd) == 0 or not (
            all_finite(x) and all_finite(xd) and all_finite(v) and (np.diff(x) >= 0).all()):
        return np.stack([np.interp(xd, x, v[:, j]) for j in range(v.shape[1])], axis=1)
    j = np.clip(np.searchsorted(x, xd, side="right") - 1, 0, n - 2)
    v0, v1 = v[j], v[j + 1]  # row gathers: faster than np.take(axis=0) on a strided view (a log's columns)
    with np.errstate(divide="ignore", invalid="ignore"):  # repeated stamps at the ends: overwritten below
        out = np.subtract(v1, v0, out=v1)
        out /= (x[j + 1] - x[j])[:, None]
        out *= (xd - x[j])[:, None]
    out += v0
    out[xd < x[0]] = v[0]
    out[xd >= x[-1]] = v[-1]
    return out


def interp_to(t_ns_src: np.ndarray, values: np.ndarray, t_ns_dst: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` (N, ...) sampled at ``t_ns_src`` onto ``t_ns_dst`` (held at the ends)."""
    x = (t_ns_src - t_ns_src[0]).astype(np.float64)
    xd = (t_ns_dst - t_ns_src[0]).astype(np.float64)
    out = interp_columns(xd, x, values.reshape(len(t_ns_src), -1))
    return out.reshape((len(t_ns_dst),) + values.shape[1:])


# stream names accepted by shift_stamps: the Log's role names plus the config's topic keys
_STREAM_ALIASES = {"joint_states": "joints", "imu": "base_imu"}


def stream_roles(log: Log, name: str) -> list[str]:
    """The role names of :meth:`Log.streams` that ``name`` designates: a role (``base_imu``, ``joints``,
    ``ft/left``, ``mocap``...), a robot-config topic key (``joint_states``) or a group (``ft``, ``foot_imu``,
    ``labels``: every foot's stream). Raises ``ValueError`` naming the known streams when none matches."""
    role = _STREAM_ALIASES.get(name, name)
    roles = list(log.streams())
    hit = [r for r in roles if r == role or r.startswith(role + "/")]
    if not hit:
        raise ValueError(f"no stream '{name}' in the log (known: joint_states, {', '.join(roles)})")
    return hit


def shift_stamps(log: Log, offsets_ns: dict) -> Log:
    """A copy of ``log`` whose streams have their stamps moved: ``offsets_ns`` {stream name: int ns} adds
    that many nanoseconds to every stamp of the stream (names as :func:`stream_roles`). The arrays are shared
    with ``log`` except the moved stamps; the order inside a stream is kept."""
    moved = {}
    for name, dt in offsets_ns.items():
        for role in stream_roles(log, name):
            moved[role] = moved.get(role, 0) + int(dt)
    streams = log.streams()
    return with_streams(log, {role: dataclasses.replace(streams[role], t_ns=streams[role].t_ns + np.int64(dt))
                              for role, dt in moved.items() if dt})


def with_streams(log: Log, new: dict) -> Log:
    """A copy of ``log`` with the streams named in ``new`` {role name of :meth:`Log.streams`: stream}
    replaced (the other streams shared)."""
    def get(role, s):
        return new.get(role, s)

    return Log(base_imu=get("base_imu", log.base_imu), joints=get("joints", log.joints),
               ft={k: get(f"ft/{k}", s) for k, s in log.ft.items()},
               foot_imu={k: get(f"foot_imu/{k}", s) for k, s in log.foot_imu.items()},
               mocap=get("mocap", log.mocap), ground_truth=get("ground_truth", log.ground_truth),
               labels={k: get(f"labels/{k}", s) for k, s in log.labels.items()}, meta=dict(log.meta))
