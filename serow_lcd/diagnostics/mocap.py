"""Mocap checks: position units (the base's motion against the kinematic base motion over stance, and
heights and speeds no humanoid has), and its vertical against the flat-sole kinematics."""
from __future__ import annotations

import numpy as np

from . import limits as L
from .grid import Grid
from .report import ERROR, INFO, WARNING, CheckReport
from .signals import advance, finite_rows
from .stance import Stance, pick, steady

_UNITS = ((500.0, 2000.0, "millimetres"), (50.0, 200.0, "centimetres"))


def _velocity(p: np.ndarray, dt_s: float, span: int) -> np.ndarray:
    h = max(1, span // 2)
    v = np.full_like(p, np.nan)
    if len(p) > 2 * h:
        v[h:-h] = (p[2 * h:] - p[:-2 * h]) / (2 * h * dt_s)
    return v


def check_mocap_units(rep: CheckReport, g: Grid, st: Stance, name: str, lag_n: int = 0) -> float:
    """Fits ``v_mocap ~ s v_kin`` where, with the stance sole fixed in the world, the base moves as
    ``p_wb = p_wf - R_wb p_bf`` (R_wb from the mocap, unit-free). Returns the factor to metres (1/s when
    the fit says millimetres or centimetres, else 1). ``lag_n``: mocap delay in grid samples."""
    span = max(2, g.n(L.MOCAP_VEL_SPAN_S))
    p_m, ok_m = advance(g.p_wb, g.valid_mocap, lag_n)  # the mocap sample that matches grid sample k: k + lag_n
    v_m = _velocity(np.where(ok_m[:, None], p_m, np.nan), g.dt_s, span)
    v_k, m = pick({f: _velocity(-np.einsum("nij,nj->ni", g.R_wb, g.p_bf[f]), g.dt_s, span) for f in st.feet}, st)
    m = m & steady(st, 2 * (span // 2) + 1) & g.valid_q & finite_rows(v_m) & finite_rows(v_k)
    z = np.abs(np.median(g.p_wb[g.valid_mocap, 2])) if g.valid_mocap.any() else 0.0
    speed = np.linalg.norm(v_m[:, :2], axis=1)
    v95 = float(np.percentile(speed[np.isfinite(speed)], 95)) if np.isfinite(speed).any() else 0.0
    if m.sum() > 10 and np.sqrt(np.mean(np.sum(v_k[m] ** 2, axis=1))) >= L.MOCAP_MIN_MOTION_M_S:
        a, b = v_k[m], v_m[m]
        s = float(np.sum(a * b) / np.sum(a * a))
        r = float(np.sum(a * b) / np.sqrt(np.sum(a * a) * np.sum(b * b)))
        vals = {"scale": s, "correlation": r, "base_height": float(z), "speed_p95": v95}
        for lo, hi, unit in _UNITS:
            if lo <= s <= hi:
                rep.add("mocap.units", ERROR, "mocap",
                        f"{name}: the base moves {s:.0f} times as far as the leg kinematics say: positions in "
                        f"{unit}, not metres", **vals)
                return 1.0 / s
        if abs(s - 1.0) > L.MOCAP_SCALE_WARN:
            level = WARNING
            what = (f"the base moves {s:.2f} times as far as the leg kinematics say (correlation {r:.2f}): units, "
                    "another body than the base, or feet that slide")
        else:
            level, what = INFO, f"base motion matches the leg kinematics (scale {s:.3f}, correlation {r:.2f})"
        rep.add("mocap.units", level, "mocap", f"{name}: {what}", **vals)
        return 1.0
    vals = {"base_height": float(z), "speed_p95": v95}
    if z > L.MOCAP_MAX_HEIGHT_M or v95 > L.MOCAP_MAX_SPEED_M_S:
        level = ERROR
        what = f"base height {z:.1f} and speed {v95:.1f} per second: no humanoid; positions are not in metres"
    else:
        level = INFO
        what = (f"too little base motion to compare with the kinematics; height {z:.2f} m and speed {v95:.2f} m/s "
                "are plausible")
    rep.add("mocap.units", level, "mocap", f"{name}: {what}", **vals)
    return 1.0


def check_vertical(rep: CheckReport, up_mocap: np.ndarray, up_flat: np.ndarray, m: np.ndarray, name: str) -> None:
    """World up in the IMU frame from the mocap orientation against the one from flat stance soles (both
    (M,3), compared where ``m``): their median angle."""
    if m.sum() < 10:
        return
    c = np.einsum("ni,ni->n", up_mocap[m], up_flat[m]) / np.maximum(
        np.linalg.norm(up_mocap[m], axis=1) * np.linalg.norm(up_flat[m], axis=1), 1e-12)
    ang = float(np.degrees(np.median(np.arccos(np.clip(c, -1.0, 1.0)))))
    if ang > L.MOCAP_VERTICAL_WARN_DEG:
        rep.add("mocap.vertical", WARNING, "mocap",
                f"{name}: the mocap's vertical and the flat-sole kinematics' differ by {ang:.1f} deg: the mocap "
                "body frame is not the base frame, its world z is not up, or the floor is not level",
                angle_deg=ang)
    else:
        rep.add("mocap.vertical", INFO, "mocap", f"{name}: mocap vertical agrees with flat soles within {ang:.1f} deg",
                angle_deg=ang)
