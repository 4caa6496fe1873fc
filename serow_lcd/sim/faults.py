"""Sensor faults injected into a log, for benches and tests: each function takes a :class:`~serow_lcd.log.Log`
and returns a new one (the input is not modified).

Times are seconds from the log's first stamp; stream names as :func:`serow_lcd.log.stream_roles`
(``base_imu``, ``joint_states`` or ``joints``, ``ft/left``, ``ft`` for every foot...).

* :func:`drop`: a stream falls silent (samples removed) over an interval, e.g. a 2 s IMU or joint_states gap,
  an F/T dropout;
* :func:`delay`: a stream's stamps run late (its data was measured ``dt_s`` before its stamp);
* :func:`clip_imu`: the base IMU saturates at a range (per axis, as a real MEMS part does);
* :func:`spikes`: isolated outliers on a wrench stream (F/T glitches);
* :func:`freeze_joint`: one encoder holds its last value over an interval.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..log import Log, shift_stamps, stream_roles, with_streams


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
    """``stream`` stamped ``dt_s`` seconds late (its stamps moved by +dt_s; a negative value: early)."""
    return shift_stamps(log, {stream: round(dt_s * 1e9)})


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
