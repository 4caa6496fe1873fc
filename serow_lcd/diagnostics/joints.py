"""Joint checks: the model's joints against the log's names, angles in degrees, URDF limits, velocity units."""
from __future__ import annotations

import numpy as np

from ..log import Log, all_finite
from . import limits as L
from .report import ERROR, INFO, WARNING, CheckReport
from .signals import box, resample, take_columns


def _list(names, n: int = 8) -> str:
    names = list(names)
    return ", ".join(names[:n]) + (f" and {len(names) - n} more" if len(names) > n else "")


def check_joints(rep: CheckReport, log: Log, robot, topic: str) -> float:
    """Add the joint findings; returns the factor that turns the log's revolute angles into radians
    (1, or pi/180 when they are in degrees), so that the later checks use the corrected angles."""
    js = log.joints
    have = set(js.names)
    need = robot.required_joints()
    missing = [n for n in need if n not in have]
    if missing:
        rep.add("joints.missing", ERROR, "joints",
                f"{topic}: joints the leg and IMU kinematics need are missing: {_list(missing, 20)}",
                joints=missing)
    other = [n for n in robot.joint_names if n not in have and n not in need]
    if other:
        rep.add("joints.unused_missing", INFO, "joints",
                f"{topic}: {len(other)} model joint(s) not in the log (held at the reference posture; no leg "
                f"or IMU chain needs them): {_list(other)}", joints=other)
    extra = [n for n in js.names if n not in set(robot.joint_names)]
    if extra:
        rep.add("joints.unknown", INFO, "joints",
                f"{topic}: {len(extra)} log joint(s) the model '{robot.config.name}' does not have (add them to "
                f"joint_map, or `run` refuses the log): {_list(extra)}", joints=extra)
    if not missing and not extra:
        rep.add("joints.names", INFO, "joints", f"{topic}: all {len(need)} joints of the leg and IMU chains present",
                required=len(need), logged=len(js.names))
    if len(js) == 0 or not all_finite(js.q):
        return 1.0
    lookup = {n: i for i, n in enumerate(robot.joint_names)}
    known = [(k, lookup[n]) for k, n in enumerate(js.names) if n in lookup]
    revolute = [(k, i) for k, i in known if robot.model.joints[i + 2].shortname().startswith("JointModelR")]
    rev = [k for k, _ in revolute]
    q_rev = take_columns(js.q, rev)  # every column at once (a view when all are revolute, in order)
    hi_q, lo_q = (q_rev.max(axis=0), q_rev.min(axis=0)) if len(js) and rev else (np.zeros(0), np.zeros(0))
    peak = {js.names[k]: float(max(hi_q[c], -lo_q[c])) for c, k in enumerate(rev)}  # max |q|, exactly
    deg = [n for n, v in peak.items() if v > L.JOINT_DEG_RAD]
    scale = 1.0
    if deg:
        worst = max(deg, key=peak.get)
        rep.add("joints.degrees", ERROR, "joints",
                f"{topic}: field 'position' of {len(deg)} revolute joint(s) goes beyond 2 pi ({worst} reaches "
                f"{peak[worst]:.1f}): angles in degrees, not radians ({_list(deg, 5)})", joints=deg,
                max_abs=peak[worst])
        scale = np.pi / 180.0
    _limits(rep, js, robot, revolute, scale, topic, lo_q, hi_q)
    _velocity(rep, js, [k for k, _ in known], scale, topic)
    return scale


def _limits(rep, js, robot, revolute, scale, topic, q_min, q_max) -> None:
    """``q_min``, ``q_max``: each revolute joint's extremes in the log's units (scaling by ``scale`` > 0 keeps
    them the extremes)."""
    lo, hi = robot.model.lowerPositionLimit[7:], robot.model.upperPositionLimit[7:]
    beyond = {}
    for c, (k, i) in enumerate(revolute):
        if not (np.isfinite(lo[i]) and np.isfinite(hi[i]) and hi[i] > lo[i]):
            continue
        out = float(max(lo[i] - q_min[c] * scale, q_max[c] * scale - hi[i]))
        if out > L.JOINT_LIMIT_MARGIN_RAD:
            beyond[js.names[k]] = out
    if beyond:
        worst = max(beyond, key=beyond.get)
        rep.add("joints.limits", WARNING, "joints",
                f"{topic}: {len(beyond)} joint(s) beyond their URDF limits by more than "
                f"{L.JOINT_LIMIT_MARGIN_RAD:g} rad ({worst} by {beyond[worst]:.2f} rad): a joint offset, sign or "
                f"another model ({_list(beyond, 5)})", joints=beyond)


def _velocity(rep, js, cols, scale, topic) -> None:
    v = take_columns(js.v, cols)  # views when the log holds only model joints, in order: no copies
    if not np.any(v):
        rep.add("joints.velocity", INFO, "joints", f"{topic}: field 'velocity' is all zero (not recorded; the "
                "estimators differentiate the positions)", recorded=False)
        return
    if len(js) < 5 or not all_finite(v):
        return
    # on a uniform grid with differences over MOCAP_VEL_SPAN_S: jittery stamps would swamp a derivative
    d = np.diff(js.t_ns)
    if not (d > 0).all():
        return
    dt = max(float(np.median(d)) * 1e-9, 1.0 / L.GRID_MAX_RATE_HZ)
    t = np.arange(int(js.t_ns[0]), int(js.t_ns[-1]), int(dt * 1e9), dtype=np.int64)
    h = max(1, round(0.5 * L.MOCAP_VEL_SPAN_S / dt))
    if len(t) <= 2 * h + 1:
        return
    q_log = take_columns(js.q, cols)
    q, ok = resample(js.t_ns, q_log * scale if scale != 1.0 else q_log, t, L.GAP_FACTOR)
    vg, _ = resample(js.t_ns, v, t, L.GAP_FACTOR)
    dq = (q[2 * h:] - q[:-2 * h]) / (2 * h * dt)
    vb = box(vg, 2 * h + 1)[h:-h]
    m = box(ok.astype(float), 2 * h + 1)[h:-h] > 0.999
    if not m.all():  # (all rows kept: the same contiguous rows, without copying them)
        dq, vb = dq[m], vb[m]
    den = float(np.sum(dq * dq))
    if dq.size == 0 or den / dq.size < 1e-4:  # RMS joint speed below 0.01 rad/s: nothing to compare
        return
    s = float(np.sum(vb * dq) / den)
    if abs(s - 1.0) > L.VELOCITY_SCALE_WARN:
        unit = " (in deg/s?)" if L.DEG_SCALE_RANGE[0] <= s <= L.DEG_SCALE_RANGE[1] else ""
        rep.add("joints.velocity", WARNING, "joints",
                f"{topic}: field 'velocity' is {s:.2f} times the derivative of 'position'{unit}; the "
                f"estimators use the positions only", scale=s)
