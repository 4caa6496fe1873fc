"""IMU checks: accelerometer units, the IMU's angular rates as the kinematics predict them, the mount rotation
(gravity at rest and gyro against kinematics) and the gyro's scale.

The mount: ``R_err`` maps the measured IMU axes onto the config's (``v_config ~ R_err v_measured``); the
IMU frame is then ``R_frame_imu @ R_err`` in the config's ``imu.frame``, which is what the finding says to
put in the config."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import so3
from ..log import ImuStream
from . import limits as L
from .grid import Grid
from .report import ERROR, INFO, WARNING, CheckReport
from .signals import axis_angle_deg, body_rates, box, finite_rows, moving_rel_std, quarters, row_dot, row_norm, t_products, wahba
from .stance import Stance, pick, steady


def check_accel_units(rep: CheckReport, imu: ImuStream, name: str) -> float:
    """|a| at rest against 1 g; returns the factor to m/s^2 (9.81 when the accelerometer is in g, else 1)."""
    if len(imu) < 10 or not np.isfinite(imu.accel).all():
        return 1.0
    d = np.diff(imu.t_ns)
    period = float(np.median(d[d > 0])) * 1e-9 if (d > 0).any() else 0.01
    n = max(1, round(L.STILL_WINDOW_S / period))
    still = moving_rel_std(imu.accel, n) < L.STILL_ACCEL_REL_STD
    if still.sum() * period >= L.STILL_MIN_S:
        a, src = float(np.median(np.linalg.norm(imu.accel[still], axis=1))), f"{still.sum() * period:.1f} s still"
    else:
        long = box(imu.accel, max(1, round(4 * L.STILL_WINDOW_S / period)))
        a, src = float(np.median(np.linalg.norm(long, axis=1))), "the whole run (no still period)"
    ratio = a / L.GRAVITY_M_S2
    vals = {"accel_norm": a, "ratio_to_g": ratio, "source": src}
    if L.ACCEL_IN_G_RANGE[0] <= a <= L.ACCEL_IN_G_RANGE[1]:
        rep.add("imu.accel_units", ERROR, "base_imu",
                f"{name}: field 'linear_acceleration' is {a:.3f} in norm at rest ({src}): in g, not m/s^2 "
                f"(the later checks multiply it by {L.GRAVITY_M_S2})", **vals)
        return L.GRAVITY_M_S2
    if abs(ratio - 1.0) > L.ACCEL_SCALE_WARN:
        level = ERROR if not (0.5 <= ratio <= 2.0) else WARNING
        rep.add("imu.accel_units", level, "base_imu",
                f"{name}: field 'linear_acceleration' is {a:.2f} m/s^2 in norm at rest ({src}), "
                f"{ratio:.2f} g: not gravity's 9.81 m/s^2 (scale, units or a bias)", **vals)
    else:
        rep.add("imu.accel_units", INFO, "base_imu", f"{name}: |linear_acceleration| at rest {a:.2f} m/s^2 "
                f"({src})", **vals)
    return 1.0


def kinematic_rates(g: Grid, st: Stance, span: int) -> tuple[np.ndarray, np.ndarray]:
    """The IMU's body rates (M,3) rad/s (config IMU frame) the kinematics predict while a foot stands fixed:
    with the sole f fixed in the world, ``R_wi = R_wf R_fi`` and ``R_fi = R_bf^T R_bi``, so the IMU rotates
    as ``R_fi`` does. Central differences over ``span`` grid samples; returns (rates, mask)."""
    def rates(f):  # the same for every stance hypothesis (the F/T as logged or exchanged): computed once
        R_fi = g.memo(("R_fi", f), lambda: t_products(g.R_bf[f], g.R_bi))
        return g.memo(("w_fi", f, span), lambda: body_rates(R_fi, g.dt_s, span))

    w, m = pick({f: rates(f) for f in st.feet}, st)
    h = max(1, span // 2)
    okq = g.memo(("valid_q", 2 * h + 1), lambda: box(g.valid_q.astype(float), 2 * h + 1) > 0.999)
    return w, m & steady(st, 2 * max(h, g.n(L.STANCE_SETTLE_S)) + 1) & okq & finite_rows(w)


def mocap_rates(g: Grid, span: int) -> tuple[np.ndarray, np.ndarray]:
    """The base's body rates (M,3) rad/s from the mocap orientation ``R_wb`` (the mocap's clock only)."""
    h = max(1, span // 2)
    w = body_rates(g.R_wb, g.dt_s, span)
    ok = box(g.valid_mocap.astype(float), 2 * h + 1) > 0.999
    return w, ok & finite_rows(w)


def gyro_in_base(g: Grid, span: int, R_bi: np.ndarray, R_err: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The base's body rates (M,3) rad/s from the gyro: ``R_bi (R_err w_gyro - w_bi)``, where ``w_bi`` is the
    IMU's rate relative to the base from the torso kinematics (``R_bi`` put on the IMU's clock). Without
    removing it, a torso that counter-rotates the base mixes the joints' clock into the comparison."""
    gy, ok = filtered_gyro(g, span)
    w_bi = body_rates(R_bi, g.dt_s, span)
    y = np.einsum("nij,nj->ni", R_bi, gy @ R_err.T - np.nan_to_num(w_bi))
    return y, ok & finite_rows(w_bi) & (box(g.valid_q.astype(float), 2 * (span // 2) + 1) > 0.999)


def filtered_gyro(g: Grid, span: int) -> tuple[np.ndarray, np.ndarray]:
    """The gyro box-filtered like :func:`body_rates` over ``span`` samples (same delay: none)."""
    n = 2 * (max(2, span) // 2) + 1
    return g.memo(("gyro", n), lambda: (box(g.gyro, n), box(g.valid_imu.astype(float), n) > 0.999))


@dataclass
class Mount:
    R_err: np.ndarray        # v_config ~ R_err v_measured
    angle_deg: float
    axis: np.ndarray
    tilt_deg: float          # the part gravity sees: angle between predicted and corrected measured gravity
    gyro_used: bool
    source: str
    sigma_deg: float = float("nan")  # standard error (spread over the run's quarters); NaN when unknown


def gravity_rotation(up_pred: np.ndarray, up_meas: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The smallest rotation that maps the measured gravity directions onto the predicted ones."""
    return wahba(up_pred[m], up_meas[m], np.full(int(m.sum()), 1.0 / max(int(m.sum()), 1)), prior=1e-3)


def gravity_fit(up_pred, up_meas, m_up) -> tuple[np.ndarray, np.ndarray, float]:
    """The gravity part of :func:`estimate_mount`: ``(R, v, tilt_deg)``, the smallest rotation that maps the
    measured gravity directions onto the predicted ones, the mean predicted vertical ``v`` (unit) and the
    angle between the mean directions (deg). Several mounts fitted on the same samples share it."""
    R = gravity_rotation(up_pred, up_meas, m_up)
    v = _unit(np.mean(up_pred[m_up], axis=0))
    tilt = float(np.degrees(np.arccos(np.clip(v @ _unit(up_meas[m_up].mean(0)), -1, 1))))
    return R, v, tilt


def estimate_mount(up_pred, up_meas, m_up, w_pred=None, w_meas=None, m_w=None, source: str = "",
                   gravity: tuple | None = None) -> Mount:
    """The tilt from gravity (unit vectors: predicted ~ R measured, the smallest such rotation), then the
    rotation about the vertical, which gravity cannot see, from the horizontal components of time-aligned
    gyro pairs (rad/s) with Cauchy weights. The vertical gyro component is left out: a stance foot that
    spins on a slippery floor corrupts it, while roll and pitch rates need the foot to lift. ``gravity``:
    :func:`gravity_fit` of the same ``up_pred, up_meas, m_up`` when the caller has it."""
    R, v, tilt = gravity if gravity is not None else gravity_fit(up_pred, up_meas, m_up)
    used = False
    if w_pred is not None and m_w is not None and m_w.sum() > 10:
        a, b = w_pred[m_w], w_meas[m_w] @ R.T
        a_h, b_h = a - np.outer(a @ v, v), b - np.outer(b @ v, v)
        if np.sqrt(np.mean(row_dot(a_h, a_h))) >= L.MIN_RATE_RMS_RAD_S:
            wt = np.ones(len(a))
            sin_v, cos_v = np.cross(b_h, a_h) @ v, row_dot(a_h, b_h)  # the same in every iteration
            for _ in range(5):
                psi = float(np.arctan2(np.sum(wt * sin_v), np.sum(wt * cos_v)))
                Rv = so3.exp(psi * v)
                res = row_norm(a_h - b_h @ Rv.T)
                scale = max(1.4826 * float(np.median(res)), 1e-6)
                wt = 1.0 / (1.0 + (res / (2.0 * scale)) ** 2)
            R = Rv @ R
            used = True
    axis, ang = axis_angle_deg(R)
    return Mount(R_err=R, angle_deg=ang, axis=axis, tilt_deg=tilt, gyro_used=used, source=source)


def mount_sigma(mt: Mount, up_pred, up_meas, m_up, w_pred=None, w_meas=None, m_w=None) -> float:
    """Standard error (deg) of a mount: the spread of the mounts measured on each quarter of the run."""
    both = m_up | (m_w if m_w is not None else False)
    vecs = []
    for part in quarters(both):
        if (m_up & part).sum() < 10:
            continue
        q = estimate_mount(up_pred, up_meas, m_up & part, w_pred, w_meas, None if m_w is None else m_w & part)
        vecs.append(so3.log(mt.R_err.T @ q.R_err))
    if len(vecs) < 2:
        return float("nan")
    return float(np.degrees(np.linalg.norm(np.std(vecs, axis=0, ddof=1)) / np.sqrt(len(vecs))))


def _unit(v):
    return v / max(float(np.linalg.norm(v)), 1e-12)


def report_mount(rep: CheckReport, mt: Mount, cfg, name: str) -> None:
    R_new = np.asarray(cfg.R_frame_imu, dtype=float) @ mt.R_err
    R_txt = "[" + ", ".join("[" + ", ".join(f"{x:.4f}" for x in row) + "]" for row in R_new) + "]"
    vals = {"angle_deg": mt.angle_deg, "axis": mt.axis.tolist(), "gravity_tilt_deg": mt.tilt_deg,
                "R_err": mt.R_err.tolist(), "R_frame_imu_measured": R_new.tolist(), "gyro_used": mt.gyro_used,
                "source": mt.source, "sigma_deg": mt.sigma_deg}
    how = "gravity and gyro against kinematics" if mt.gyro_used else \
        "gravity only (too little roll/pitch rate to see a rotation about the vertical)"
    sig = mt.sigma_deg if np.isfinite(mt.sigma_deg) else 0.0
    pm = f" +- {mt.sigma_deg:.1f}" if np.isfinite(mt.sigma_deg) else ""
    low = mt.angle_deg - 2.0 * sig  # level by the lower bound: only a rotation the data are sure of fails
    if low > L.MOUNT_WARN_DEG:
        level = ERROR if low > L.MOUNT_ERROR_DEG else WARNING
        ax = ", ".join(f"{x:+.2f}" for x in mt.axis)
        rep.add("imu.mount", level, "base_imu",
                f"{name}: the IMU is rotated {mt.angle_deg:.1f}{pm} deg about ({ax}) from the config's mount "
                f"({how}, {mt.source}); set imu.R_frame_imu: {R_txt}", **vals)
    else:
        rep.add("imu.mount", INFO, "base_imu",
                f"{name}: the mount agrees with the config: {mt.angle_deg:.1f}{pm} deg apart ({how}, {mt.source})",
                **vals)


def check_gyro_scale(rep: CheckReport, w_pred, w_meas, m, R_err, name: str) -> float:
    """The gyro against the kinematic rates (time-aligned): ``w_meas ~ k R_err^T w_pred``; returns k."""
    if m.sum() < 10:
        return 1.0
    a, b = w_pred[m], w_meas[m] @ R_err.T
    den = float(np.sum(a * a))
    if np.sqrt(den / len(a)) < L.MIN_RATE_RMS_RAD_S:
        return 1.0
    k = float(np.sum(a * b) / den)
    r = float(np.sum(a * b) / np.sqrt(den * np.sum(b * b)))
    vals = {"scale": k, "correlation": r}
    if L.DEG_SCALE_RANGE[0] <= k <= L.DEG_SCALE_RANGE[1]:
        level, what = ERROR, f"is {k:.1f} times the kinematic rates: in deg/s, not rad/s"
    elif abs(k - 1.0) > L.GYRO_SCALE_WARN:
        level = WARNING
        what = f"is {k:.2f} times the kinematic rates (correlation {r:.2f}): scale, units or a foot that slides"
    else:
        level, what = INFO, f"matches the kinematic rates (scale {k:.3f}, correlation {r:.2f})"
    rep.add("imu.gyro_units", level, "base_imu", f"{name}: field 'angular_velocity' {what}", **vals)
    return k
