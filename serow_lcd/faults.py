"""Faults injected into a copy of a log, for benches and tests: each function takes a :class:`~serow_lcd.log.Log`
and returns a new one (the input is not modified). One home for both kinds:

* sensor faults the estimators must live through (``bench/bench_faults.py``, ``docs/faults.md``):
  :func:`drop` (a stream silent over an interval: an IMU or joint_states gap, an F/T dropout), :func:`delay`
  (a stream's stamps run late), :func:`clip_imu` (the base IMU saturates per axis), :func:`spikes` (wrench
  outliers), :func:`freeze_joint` (an encoder holds its value);
* configuration and unit faults ``serow-lcd check`` must catch (``bench/bench_checks.py``, ``docs/checks.md``):
  :func:`imu_mount`, :func:`ft_sign`, :func:`ft_swap`, :func:`ft_scale`, :func:`drop_joint`,
  :func:`decimate_imu`, :func:`stop`, :func:`mocap_scale`, :func:`joints_in_degrees`, :func:`accel_in_g`,
  :func:`gyro_in_degrees`.

Times are seconds from the log's first stamp; stream names as :func:`serow_lcd.log.stream_roles`
(``base_imu``, ``joint_states`` or ``joints``, ``ft/left``, ``ft`` for every foot, ``mocap``...).
"""
from __future__ import annotations

import copy
import dataclasses

import numpy as np

from .geometry import so3
from .geometry.frames import GRAVITY_M_S2
from .log import JointStream, Log, shift_stamps, stream_roles, with_streams


def _t_abs(log: Log, t_s: float) -> int:
    return int(log.time_span_ns()[0] + round(t_s * 1e9))


def drop(log: Log, stream: str, t0_s: float, duration_s: float) -> Log:
    """``stream`` silent over ``[t0_s, t0_s + duration_s)``: its samples there are removed."""
    a, b = _t_abs(log, t0_s), _t_abs(log, t0_s + duration_s)
    streams = log.streams()
    new = {}
    for role in stream_roles(log, stream):
        s = streams[role]
        new[role] = s.take((s.t_ns < a) | (s.t_ns >= b))
    return with_streams(log, new)


def delay(log: Log, stream: str, dt_s: float) -> Log:
    """``stream`` stamped ``dt_s`` seconds late (its stamps moved by +dt_s; a negative value: early). A deep copy:
    no array is shared with ``log``."""
    return shift_stamps(copy.deepcopy(log), {stream: round(dt_s * 1e9)})


def clip_imu(log: Log, accel_limit_m_s2: float | None = None, gyro_limit_rad_s: float | None = None,
             stream: str = "base_imu") -> Log:
    """The IMU ``stream`` saturating per axis at ``+-accel_limit_m_s2`` (specific force) and
    ``+-gyro_limit_rad_s`` (None: that sensor unclipped)."""
    new = {}
    streams = log.streams()
    for role in stream_roles(log, stream):
        s = streams[role]
        acc, om = s.accel, s.omega
        if accel_limit_m_s2 is not None:
            acc = np.clip(acc, -accel_limit_m_s2, accel_limit_m_s2)
        if gyro_limit_rad_s is not None:
            om = np.clip(om, -gyro_limit_rad_s, gyro_limit_rad_s)
        new[role] = dataclasses.replace(s, accel=acc, omega=om)
    return with_streams(log, new)


def clipped_count(log: Log, accel_limit_m_s2: float | None = None, gyro_limit_rad_s: float | None = None,
                  stream: str = "base_imu") -> int:
    """How many samples of ``stream`` :func:`clip_imu` with these limits changes."""
    s = log.streams()[stream_roles(log, stream)[0]]
    hit = np.zeros(len(s), dtype=bool)
    if accel_limit_m_s2 is not None:
        hit |= (np.abs(s.accel) > accel_limit_m_s2).any(axis=1)
    if gyro_limit_rad_s is not None:
        hit |= (np.abs(s.omega) > gyro_limit_rad_s).any(axis=1)
    return int(np.count_nonzero(hit))


def spikes(log: Log, stream: str, n: int, force_n: float = 500.0, torque_nm: float = 50.0, seed: int = 0) -> Log:
    """``n`` single-sample outliers on each wrench stream of ``stream`` (e.g. ``ft``): a random direction
    of ``force_n`` N added to the force and of ``torque_nm`` N m to the torque, at random samples (``seed``)."""
    rng = np.random.default_rng(seed)
    streams = log.streams()
    new = {}
    for role in stream_roles(log, stream):
        s = streams[role]
        idx = rng.choice(len(s), size=min(int(n), len(s)), replace=False)
        f, tq = s.force.copy(), s.torque.copy()
        for arr, mag in ((f, force_n), (tq, torque_nm)):
            d = rng.normal(size=(len(idx), 3))
            arr[idx] += mag * d / np.linalg.norm(d, axis=1, keepdims=True)
        new[role] = dataclasses.replace(s, force=f, torque=tq)
    return with_streams(log, new)


def freeze_joint(log: Log, joint: str, t0_s: float, duration_s: float) -> Log:
    """The encoder of ``joint`` (a name of ``log.joints.names``) holds its last reading before ``t0_s`` over
    ``[t0_s, t0_s + duration_s)``; its velocity reads 0 there."""
    js = log.joints
    if joint not in js.names:
        raise ValueError(f"no joint '{joint}' in the log's joints stream")
    j = js.names.index(joint)
    a, b = _t_abs(log, t0_s), _t_abs(log, t0_s + duration_s)
    m = (js.t_ns >= a) & (js.t_ns < b)
    q, v = js.q.copy(), js.v.copy()
    if m.any():
        i0 = int(np.argmax(m))
        q[m, j] = q[max(i0 - 1, 0), j]
        v[m, j] = 0.0
    return with_streams(log, {"joints": dataclasses.replace(js, q=q, v=v)})


def imu_mount(log: Log, rotvec_rad=(np.pi / 2, 0.0, 0.0)) -> Log:
    """The IMU mounted rotated by ``R = exp(rotvec)`` from the config's mount: the sensor frame is
    ``i' = i R``, so it measures ``R^T v`` for every vector v the configured frame would."""
    out = copy.deepcopy(log)
    R = so3.exp(np.asarray(rotvec_rad, dtype=float))
    out.base_imu.omega = log.base_imu.omega @ R
    out.base_imu.accel = log.base_imu.accel @ R
    return out


def ft_sign(log: Log, foot: str = "left") -> Log:
    """One F/T giving the wrench the foot applies to the ground (the sign flipped)."""
    out = copy.deepcopy(log)
    out.ft[foot].force = -log.ft[foot].force
    out.ft[foot].torque = -log.ft[foot].torque
    return out


def ft_swap(log: Log) -> Log:
    """The two feet's F/T topics exchanged."""
    out = copy.deepcopy(log)
    a, b = list(log.ft)
    out.ft = {a: copy.deepcopy(log.ft[b]), b: copy.deepcopy(log.ft[a])}
    return out


def ft_scale(log: Log, factor: float = 1.2) -> Log:
    """Every F/T force scaled (a model whose mass is off by the inverse factor reads the same)."""
    out = copy.deepcopy(log)
    for f in out.ft.values():
        f.force = f.force * factor
    return out


def drop_joint(log: Log, name: str = "leg_left_4_joint") -> Log:
    """A joint missing from the joint stream."""
    out = copy.deepcopy(log)
    js = log.joints
    keep = [i for i, n in enumerate(js.names) if n != name]
    out.joints = JointStream(t_ns=js.t_ns.copy(), names=[js.names[i] for i in keep], q=js.q[:, keep],
                             v=js.v[:, keep], tau=js.tau[:, keep])
    return out


def decimate_imu(log: Log, rate_hz: float = 10.0) -> Log:
    """The base IMU at a lower rate (every k-th sample)."""
    out = copy.deepcopy(log)
    k = max(1, round(log.base_imu.rate_hz() / rate_hz))
    out.base_imu = log.base_imu.take(slice(None, None, k))
    return out


def stop(log: Log, role: str = "base_imu", after_s: float = 5.0) -> Log:
    """A stream that stops ``after_s`` seconds into the log."""
    out = copy.deepcopy(log)
    t0 = log.time_span_ns()[0]
    s = log.streams()[role]
    cut = s.between(int(s.t_ns[0]), t0 + int(after_s * 1e9))
    if role == "base_imu":
        out.base_imu = cut
    elif role == "joints":
        out.joints = cut
    elif role == "mocap":
        out.mocap = cut
    else:
        kind, foot = role.split("/")
        getattr(out, kind)[foot] = cut
    return out


def mocap_scale(log: Log, factor: float = 1000.0) -> Log:
    """Mocap positions in other units (x1000: millimetres)."""
    out = copy.deepcopy(log)
    out.mocap.p_wb = log.mocap.p_wb * factor
    return out


def joints_in_degrees(log: Log) -> Log:
    """Joint positions and velocities in degrees."""
    out = copy.deepcopy(log)
    out.joints.q = np.degrees(log.joints.q)
    out.joints.v = np.degrees(log.joints.v)
    return out


def accel_in_g(log: Log) -> Log:
    """The accelerometer in g."""
    out = copy.deepcopy(log)
    out.base_imu.accel = log.base_imu.accel / GRAVITY_M_S2
    return out


def gyro_in_degrees(log: Log) -> Log:
    """The gyro in deg/s."""
    out = copy.deepcopy(log)
    out.base_imu.omega = np.degrees(log.base_imu.omega)
    return out
