"""Known input faults, injected into a copy of a log: what ``serow-lcd check`` must catch (used by the tests
and ``bench/bench_checks.py``; also handy to see what a check says about a fault you suspect).

Each function returns a new :class:`Log`; the input is not modified."""
from __future__ import annotations

import copy

import numpy as np

from ..geometry import so3
from ..geometry.frames import GRAVITY_M_S2
from ..log import JointStream, Log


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


def delay(log: Log, role: str = "joints", seconds: float = 0.03) -> Log:
    """A stream's stamps late by ``seconds`` (a sample stamped t was taken at t - seconds)."""
    out = copy.deepcopy(log)
    s = out.streams()[role]
    s.t_ns = s.t_ns + round(seconds * 1e9)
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
