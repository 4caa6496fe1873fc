"""``serow-lcd check``: what a log and a robot config say about each other, before any estimate.

:func:`check_log` measures (streams, joints, IMU units and mount, F/T sign, feet and weight, clock offsets,
mocap units) and returns a :class:`CheckReport`; :func:`check` does the same from a file; :func:`preflight`
is what every log-reading command calls: it runs the checks and raises a one-line :class:`CheckError` when
one fails. The checks and their thresholds: ``docs/checks.md`` and :mod:`serow_lcd.diagnostics.limits`.
"""
from __future__ import annotations

import traceback
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..io.bag import role_topics
from ..log import Log
from . import limits as L
from .clocks import best_span, resolve, shift, uncertainty
from .ft import check_ft_sign, check_mass, check_swap, up_in_base
from .grid import build_grid, shift_rotations
from .imu import (
    check_accel_units,
    check_gyro_scale,
    estimate_mount,
    filtered_gyro,
    gravity_fit,
    gravity_rotation,
    gyro_in_base,
    kinematic_rates,
    mocap_rates,
    mount_sigma,
    report_mount,
)
from .joints import check_joints
from .mocap import check_mocap_units, check_vertical
from .report import ERROR, INFO, WARNING, CheckError, CheckReport
from .stance import gravity_samples, stance, up_in_imu_flat, up_in_imu_mocap
from .streams import REQUIRED, check_streams, kind, label

# stream findings after which the consistency checks cannot run on a required stream
_BLOCKING = ("streams.samples", "streams.finite", "streams.monotonic", "streams.clock", "joints.missing")


def _robot(robot):
    from ..robot import Robot

    return robot if isinstance(robot, Robot) else Robot(robot)


def _guard(rep: CheckReport, group: str, fn, *args, default=None):
    """Run one group of checks; a failure inside it becomes a warning finding instead of stopping the rest."""
    try:
        return fn(*args)
    except Exception as e:  # noqa: BLE001 - a check must never hide the others
        where = traceback.extract_tb(e.__traceback__)[-1]
        rep.add(f"{group}.internal", WARNING, group,
                f"the {group} checks could not run: {type(e).__name__}: {e} ({Path(where.filename).name}:"
                f"{where.lineno}); please report it", exception=f"{type(e).__name__}: {e}")
        return default


def check_log(log: Log, robot="talos", source: str | None = None) -> CheckReport:
    """Check ``log`` against ``robot`` (a :class:`serow_lcd.robot.Robot` or a config name/path)."""
    rob = _robot(robot)
    cfg = rob.config
    topics = {r: t for r, (t, _m, _q) in role_topics(cfg.topics, list(cfg.feet)).items()}
    rep = CheckReport(log=source or str(log.meta.get("source", "<log>")), robot=cfg.name,
                      duration_s=log.duration_s if log.streams() else 0.0)
    _guard(rep, "streams", check_streams, rep, log, cfg)
    q_scale = _guard(rep, "joints", check_joints, rep, log, rob, label("joints", topics), default=1.0)
    a_scale = _guard(rep, "imu", check_accel_units, rep, log.base_imu, label("base_imu", topics), default=1.0)
    blocked = [f for f in rep.findings if f.id in _BLOCKING and f.level == ERROR and kind(f.subject) in REQUIRED]
    if blocked:
        rep.add("consistency.skipped", INFO, "log", "kinematic consistency checks (mount, clocks, F/T, mocap) "
                f"skipped: {blocked[0].subject} cannot be used ({blocked[0].id})")
        return rep
    _guard(rep, "consistency", _consistency, rep, log, rob, topics, q_scale, a_scale)
    return rep


def _consistency(rep: CheckReport, log: Log, rob, topics: dict, q_scale: float, a_scale: float) -> None:
    g = build_grid(log, rob, q_scale=q_scale, accel_scale=a_scale)
    if g is None:
        return
    feet = list(rob.feet)
    st = stance(g, feet)
    grav = _gravity(rep, g, st, label("mocap", topics))
    if grav is None:
        rep.add("imu.mount", INFO, "base_imu", f"{label('base_imu', topics)}: mount, clocks and F/T not checked: "
                "too few samples with a standing foot")
        return
    off, mt = _joints_clock(rep, g, st, grav, rob.config, topics)
    # F/T: feet (the F/T on the joints' clock, or on the IMU's: the candidate joint offsets), sign, weight
    up_b, up_ok, _how = up_in_base(g, grav["R"])
    lags = [0] + [round(d / g.dt_s) for d in off.candidates]
    if check_swap(rep, g, st, up_b, up_ok, topics, lags):
        a, b = feet
        g.force[a], g.force[b] = g.force[b], g.force[a]
        g.valid_ft[a], g.valid_ft[b] = g.valid_ft[b], g.valid_ft[a]
        st = st.swap()
    f_sole = check_ft_sign(rep, g, st, rob, topics)
    check_mass(rep, g, st, f_sole, up_b, up_ok, rob)
    if g.R_wb is not None:
        _mocap(rep, g, st, off, mt, label("mocap", topics))


def _gravity(rep: CheckReport, g, st, mocap_name: str) -> dict | None:
    """The measured specific force at rest against the vertical the kinematics predict (the mocap's when
    there is one, else flat stance soles): the samples and the smallest rotation between them."""
    u_meas, m_meas, g_src = gravity_samples(g, st)
    up_flat, m_flat = up_in_imu_flat(g, st)
    up_pred, m_up, v_src = up_flat, m_meas & m_flat, "flat stance soles"
    moc = up_in_imu_mocap(g)
    if moc is not None and (moc[1] & m_meas).sum() > 10:
        check_vertical(rep, moc[0], up_flat, moc[1] & m_flat & m_meas, mocap_name)
        up_pred, m_up, v_src = moc[0], moc[1] & m_meas, "mocap orientation"
    if m_up.sum() < 10:
        return None
    return {"pred": up_pred, "meas": u_meas, "m": m_up, "R": gravity_rotation(up_pred, u_meas, m_up),
            "source": f"{g_src}, vertical from {v_src}"}


def _joints_clock(rep: CheckReport, g, st, grav: dict, cfg, topics: dict):
    """Joints against the IMU (gyro against the stance kinematics), then the mount from gravity and the
    aligned gyro, the gyro's scale; returns (Offset, Mount)."""
    imu_name = label("base_imu", topics)
    t_s = (g.t_ns - g.t_ns[0]) * 1e-9
    max_lag = min(L.MAX_OFFSET_S, 0.25 * t_s[-1])
    up = (grav["pred"], grav["meas"], grav["m"])
    fit = gravity_fit(*up)  # the same samples in every full-run mount below
    mt = estimate_mount(*up, source=grav["source"], gravity=fit)
    # the stance from the F/T as logged, and with the feet's F/T exchanged: the one whose stance legs
    # predict the gyro better wins (the feet check below says whether the topics are swapped)
    spans = [g.n(s) for s in L.DIFF_SPANS_S]
    tried = [best_span(lambda n, h=h: kinematic_rates(g, h, n), lambda n: filtered_gyro(g, n), spans, g.dt_s,
                       max_lag) for h in (st, st.swap())]
    off, w_k, m_k, gy, m_gy = max(tried, key=lambda r: r[0].corr)
    g.forget("R_fi", "w_fi", "valid_q")  # the per-foot rates of every span, shared by the two hypotheses

    def mount_for(d_s: float):
        gy_al, m_al = shift(t_s, gy, m_gy, d_s)
        return estimate_mount(*up, w_k, gy_al, m_k & m_al, source=grav["source"], gravity=fit).R_err

    off, _R = resolve(off, w_k, m_k, gy, m_gy, g.dt_s, mount_for)
    if off.measured:
        gy_al, m_al = shift(t_s, gy, m_gy, off.offset_s)
        mt = estimate_mount(*up, w_k, gy_al, m_k & m_al, source=grav["source"], gravity=fit)
        off.sigma_s = uncertainty(w_k, m_k, gy, m_gy, g.dt_s, off.offset_s, mt.R_err)
        mt.sigma_deg = mount_sigma(mt, *up, w_k, gy_al, m_k & m_al)
        if _clock_ok(off):
            check_gyro_scale(rep, w_k, gy_al, m_k & m_al, mt.R_err, imu_name)
    else:
        mt.sigma_deg = mount_sigma(mt, *up)
    report_mount(rep, mt, cfg, imu_name)
    _report_offset(rep, "clock.joints_imu", "joints", label("joints", topics), off,
                   "gyro against the stance-leg kinematics")
    return off, mt


def _mocap(rep: CheckReport, g, st, off, mt, name: str) -> None:
    """Mocap against the IMU (its rates with the torso kinematics put on the IMU's clock), and its units."""
    t_s = (g.t_ns - g.t_ns[0]) * 1e-9
    max_lag = min(L.MAX_OFFSET_S, 0.25 * t_s[-1])
    R_bi = shift_rotations(g.t_ns, g.R_bi, -off.offset_s) if off.measured else g.R_bi
    off_m, w_m, ok_m, gy_m, m_gym = best_span(lambda n: mocap_rates(g, n),
                                              lambda n: gyro_in_base(g, n, R_bi, mt.R_err),
                                              [g.n(s) for s in L.MOCAP_DIFF_SPANS_S], g.dt_s, max_lag)
    eye = np.eye(3)
    off_m, _R = resolve(off_m, w_m, ok_m, gy_m, m_gym, g.dt_s, lambda _d: eye)
    if off_m.measured:
        off_m.sigma_s = uncertainty(w_m, ok_m, gy_m, m_gym, g.dt_s, off_m.offset_s, eye)
    _report_offset(rep, "clock.mocap_imu", "mocap", name, off_m, "gyro against the mocap's rates")
    lag_n = round((off_m.offset_s - off.offset_s) / g.dt_s) if off_m.measured and off.measured else 0
    if _clock_ok(off):
        check_mocap_units(rep, g, st, name, lag_n)
    else:
        rep.add("mocap.units", INFO, "mocap", f"{name}: units not compared with the kinematics: the joints' clock "
                "is off (clock.joints_imu)")


def _clock_ok(off) -> bool:
    """False when the joints' clock is surely off by more than OFFSET_ERROR_S: the checks that put the
    kinematics beside the F/T stance would then report the offset again, not their own fault."""
    return not (off.measured and abs(off.offset_s) - 2 * np.nan_to_num(off.sigma_s) > L.OFFSET_ERROR_S)


def _report_offset(rep: CheckReport, id: str, subject: str, name: str, off, how: str) -> None:
    """Level by the offset's lower bound ``|d| - 2 sigma``: only an offset the data are sure of fails."""
    ms, sig = off.offset_s * 1e3, off.sigma_s * 1e3
    vals = {"offset_s": off.offset_s, "sigma_s": off.sigma_s, "correlation": off.corr, "measured": off.measured}
    if not off.measured:
        rep.add(id, INFO, subject, f"{name}: clock offset against the IMU not measured ({how}): {off.why}", **vals)
        return
    pm = f" +- {sig:.1f}" if np.isfinite(sig) else ""
    low = abs(off.offset_s) - 2 * (off.sigma_s if np.isfinite(off.sigma_s) else 0.0)
    level = INFO
    if low > L.OFFSET_WARN_S:
        level = ERROR if (low > L.OFFSET_ERROR_S and np.isfinite(off.sigma_s)) else WARNING
    if level == INFO:
        rep.add(id, INFO, subject, f"{name}: clock offset against the IMU {ms:+.1f}{pm} ms ({how}, correlation "
                f"{off.corr:.2f})", **vals)
        return
    late = "late" if ms > 0 else "early"
    rep.add(id, level, subject,
            f"{name}: stamps are {abs(ms):.1f}{pm} ms {late} against the IMU's ({how}, correlation "
            f"{off.corr:.2f}): a sample stamped t was taken at t {'-' if ms > 0 else '+'} {abs(ms):.1f} ms on "
            "the IMU's clock", **vals)


def check(path, robot="talos") -> CheckReport:
    """Read a log file (without refusing joints the model lacks: the checks list them) and check it."""
    from ..io import read_log

    rob = _robot(robot)
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such log")
    log = read_log(path, config=rob.config)
    return check_log(log, rob, source=str(path))


def preflight(log: Log, robot, strict: bool = False, enforce: bool = True, source: str | None = None) -> CheckReport:
    """The input checks every log-reading command runs. Raises :class:`CheckError` (one line, the first
    failed check) when a check fails: an error, or with ``strict`` also a warning. ``enforce=False`` goes on
    despite failed checks (the report still says what failed)."""
    rep = check_log(log, robot, source=source)
    failed = rep.failed(strict)
    if failed and enforce:
        f = failed[0]
        more = f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""
        raise CheckError(f"{rep.log}: check {f.id} failed: {f.message}{more}; `serow-lcd check` lists every "
                         f"finding, --no-checks goes on anyway")
    return rep
