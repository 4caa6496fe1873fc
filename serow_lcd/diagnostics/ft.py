"""F/T checks: the sign and frame of the stance force, feet swapped between topics, the standing force
against the model's weight.

Convention (docs/log-format.md): the F/T gives the wrench the ground applies to the foot, in the F/T frame.
In stance the ground pushes the foot up, so the force expressed in the sole frame (z normal, up) has a
positive z component."""
from __future__ import annotations

import numpy as np

from ..geometry.frames import GRAVITY_M_S2
from . import limits as L
from .grid import Grid
from .report import ERROR, INFO, WARNING, CheckReport
from .signals import advance, box, row_norm
from .stance import Stance

_MAX_FK = 200  # F/T-to-sole rotations evaluated at most at this many samples when they depend on joints


def sole_from_ft(g: Grid, robot, foot: str) -> np.ndarray:
    """``R_sole_ft`` (M,3,3) on the grid: constant when both frames sit on the same joint, else evaluated at
    up to _MAX_FK evenly spread samples and held between them."""
    fc = robot.config.feet[foot]
    model = robot.model
    parent = [model.frames[model.getFrameId(f)].parentJoint for f in (fc.sole_frame, fc.ft_frame)]
    same = parent[0] == parent[1]
    idx = np.array([0]) if same else np.unique(np.linspace(0, len(g) - 1, min(_MAX_FK, len(g))).astype(int))
    Rs = []
    for k in idx:
        q = robot.full_q(g.q[k])
        Rs.append(robot.frame_pose_world(fc.sole_frame, q).rotation.T @ robot.frame_pose_world(fc.ft_frame, q).rotation)
    Rs = np.asarray(Rs)
    if same:
        return np.broadcast_to(Rs[0], (len(g), 3, 3))
    near = np.clip(np.searchsorted(idx, np.arange(len(g))), 0, len(idx) - 1)
    return Rs[near]


def check_ft_sign(rep: CheckReport, g: Grid, st: Stance, robot, topics: dict) -> dict:
    """Mean stance force direction in the sole frame against +z; returns ``{foot: (M,3) force in the sole
    frame, sign-corrected when the check found the sign flipped}``."""
    out = {}
    for k, foot in enumerate(st.feet):
        name = f"ft/{foot} ({topics.get(f'ft/{foot}', '')})"
        f_sole = np.einsum("nij,nj->ni", sole_from_ft(g, robot, foot), g.force[foot])
        out[foot] = f_sole
        m = (st.force_n[foot] >= L.STANCE_LOAD_FRACTION * st.standing_n) & g.valid_ft[foot]
        if m.sum() < 10:
            rep.add("ft.sign", WARNING, f"ft/{foot}", f"{name}: never loaded with {L.STANCE_LOAD_FRACTION:.0%} of "
                    f"the standing force ({st.standing_n:.0f} N): a dead sensor or a foot that never stands",
                    loaded_samples=int(m.sum()))
            continue
        mean = f_sole[m].mean(axis=0)
        u = mean / max(np.linalg.norm(mean), 1e-12)
        ang = float(np.degrees(np.arccos(np.clip(u[2], -1.0, 1.0))))
        vals = {"angle_from_sole_z_deg": ang, "mean_force_sole_n": mean.tolist(), "loaded_s": float(m.sum() * g.dt_s)}
        direction = f"({u[0]:+.2f}, {u[1]:+.2f}, {u[2]:+.2f})"
        if ang > 180.0 - L.FT_FRAME_ERROR_DEG:
            rep.add("ft.sign", ERROR, f"ft/{foot}",
                    f"{name}: in stance the force points {ang:.0f} deg from the sole's +z (direction {direction} "
                    f"in {robot.config.feet[foot].sole_frame}): the sign is flipped, it must be the force the "
                    f"ground applies to the foot", **vals)
            out[foot] = -f_sole
        elif ang > L.FT_FRAME_ERROR_DEG:
            rep.add("ft.frame", ERROR, f"ft/{foot}",
                    f"{name}: in stance the force points {ang:.0f} deg from the sole's +z (direction {direction}): "
                    f"the data are not in ft_frame '{robot.config.feet[foot].ft_frame}'", **vals)
        elif ang > L.FT_FRAME_WARN_DEG:
            rep.add("ft.frame", WARNING, f"ft/{foot}",
                    f"{name}: in stance the force points {ang:.0f} deg from the sole's +z (direction {direction}): "
                    f"check ft_frame '{robot.config.feet[foot].ft_frame}' or a slope", **vals)
        else:
            rep.add("ft.sign", INFO, f"ft/{foot}", f"{name}: stance force along the sole's +z within {ang:.0f} deg",
                    **vals)
    return out


def up_in_base(g: Grid, R_err_gravity: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """World up in the base frame: from the mocap orientation if any, else from the accelerometer filtered
    over 4 STILL_WINDOW_S and the IMU mount (config corrected by the gravity-measured ``R_err``)."""
    if g.R_wb is not None and g.valid_mocap.mean() > 0.5:
        return g.R_wb[:, 2, :].copy(), g.valid_mocap, "mocap"
    a = box(g.accel, g.n(4 * L.STILL_WINDOW_S)) @ R_err_gravity.T
    u = np.einsum("nij,nj->ni", g.R_bi, a)
    return u / np.maximum(row_norm(u), 1e-12)[:, None], g.valid_imu, "accelerometer"


def check_swap(rep: CheckReport, g: Grid, st: Stance, up_b: np.ndarray, up_ok: np.ndarray, topics: dict,
               lags: list[int] = (0,)) -> bool:
    """Single support: is the loaded F/T's foot the kinematically lower one? ``lags`` (grid samples): the
    F/T clock's candidate offsets against the kinematics (0: the joints' clock; the joints-IMU offset: the
    IMU's); the best agreement counts. Returns True when swapped."""
    if len(st.feet) != 2:
        return False
    h = np.stack([np.einsum("ni,ni->n", up_b, g.p_bf[f]) for f in st.feet], axis=1)
    ok = (np.abs(h[:, 0] - h[:, 1]) > L.SWING_HEIGHT_M) & up_ok & g.valid_q
    lower = np.argmin(h, axis=1)
    a, b = st.feet
    best = None
    for k in lags:
        lo, okk = advance(lower, ok, k)  # kinematics at t + k against F/T at t
        m = st.single & okk
        dur = float(m.sum() * g.dt_s)
        if dur >= L.MIN_SWING_S:
            agree = float(np.mean(st.foot[m] == lo[m]))
            if best is None or agree > best[0]:
                best = (agree, dur, k)
    if best is None:
        rep.add("ft.feet", INFO, "ft", f"less than {L.MIN_SWING_S:g} s of single support with a foot "
                f"{L.SWING_HEIGHT_M * 100:.0f} cm up: feet swap not checked")
        return False
    agree, dur, k = best
    vals = {"agreement": agree, "single_support_s": dur, "ft_lag_s": k * g.dt_s}
    if agree < L.FT_SWAP_AGREE_ERROR:
        rep.add("ft.feet", ERROR, "ft",
                f"ft/{a} ({topics.get(f'ft/{a}', '')}) carries the load while the {a} foot is the higher (swing) "
                f"foot in {1 - agree:.0%} of {dur:.1f} s of single support: the {a} and {b} F/T topics are "
                f"swapped", **vals)
        return True
    on = f" (F/T on the IMU's clock, {k * g.dt_s * 1e3:+.0f} ms from the joints')" if k else ""
    level, tail = (WARNING, " (uneven ground, stairs, or F/T and feet mismatched)") \
        if agree < L.FT_SWAP_AGREE_WARN else (INFO, "")
    rep.add("ft.feet", level, "ft", f"the loaded F/T is the kinematically lower foot in {agree:.0%} of {dur:.1f} s "
            f"of single support{on}{tail}", **vals)
    return False


def check_mass(rep: CheckReport, g: Grid, st: Stance, f_sole: dict, up_b: np.ndarray, up_ok: np.ndarray,
               robot) -> None:
    """The vertical ground force (still periods, else the whole-run mean: the mean vertical force over a
    run equals the weight) against the model's ``m g``."""
    up_in_sole = {f: np.einsum("nji,nj->ni", g.R_bf[f], up_b) for f in st.feet}
    F = sum(np.einsum("ni,ni->n", up_in_sole[f], f_sole[f]) for f in st.feet)
    ok = up_ok & g.valid_q & np.all(np.stack([g.valid_ft[f] for f in st.feet], axis=1), axis=1)
    use, src = (st.still & ok, f"{(st.still & ok).sum() * g.dt_s:.1f} s still") \
        if (st.still & ok).sum() * g.dt_s >= L.STILL_MIN_S else (ok, "the whole-run mean")
    if use.sum() < 10:
        return
    meas = float(np.mean(F[use]))
    ratio = meas / robot.weight_n
    vals = {"force_n": meas, "model_weight_n": robot.weight_n, "model_mass_kg": robot.mass_kg,
                "measured_mass_kg": meas / GRAVITY_M_S2, "ratio": ratio, "source": src}
    off = ratio - 1.0
    msg = (f"vertical F/T force {meas:.0f} N ({src}) is {meas / GRAVITY_M_S2:.1f} kg against the model's "
           f"{robot.mass_kg:.1f} kg ({off:+.0%})")
    if abs(off) > L.MASS_ERROR_FRACTION:
        rep.add("ft.mass", ERROR, "ft", msg + ": a dead or mis-scaled F/T, or another robot's model", **vals)
    elif abs(off) > L.MASS_WARN_FRACTION:
        rep.add("ft.mass", WARNING, "ft", msg + ": the model's mass (payload, another robot) or the F/T calibration "
                "(offset, scale) is off; contact thresholds are fractions of the model's weight", **vals)
    else:
        rep.add("ft.mass", INFO, "ft", msg, **vals)
