"""LCD-style per-foot datasets from simulated logs: ``export_lcd(logs, out_dir) -> ExportResult``.

For every log and foot, one CSV in the LCD layout (:mod:`serow_lcd.io.lcd_csv`, 13 columns, no header)
at 100 Hz:

* ``Fx Fy Fz Tx Ty Tz``: the foot F/T (the wrench the ground applies to the foot, measured at the F/T
  origin ``leg_*_6_link``) with its axes rotated into the foot (sole) frame -- for TALOS the two frames
  are parallel, so the values are the F/T stream's;
* ``ax ay az wx wy wz``: the foot IMU in the sole frame; with ``gravity="remove"`` (default, as in the
  paper's files) the gravity term is taken out of the accelerometer: ``a - R_sole_world @ (0, 0, 9.81)``, with
  the sole orientation from the ground-truth base orientation and the joint encoders (Pinocchio kinematics);
  ``gravity="keep"`` leaves the specific force as logged. Sensor biases are NOT removed: in simulated logs
  they start at zero and only random-walk (paper table densities), which over a minute stays far below
  the white noise of a 100 Hz sample;
* ``label``: the ground-truth contact label (0 stable, 1 no contact, 2 slip).

Downsampling 500 -> 100 Hz: features are averaged over blocks of ``decimation`` consecutive samples (an
anti-alias box filter); the label and the orientation are those of the block's middle sample.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LogError
from ..geometry.frames import GRAVITY_M_S2
from ..geometry.so3 import quats_xyzw_to_Rs
from ..log import LABEL_NAMES, Log, interp_to
from ..results import Result, check_output, output_dir, write_json
from ..robot import Robot


@dataclass
class ExportResult(Result):
    out_dir: str
    rate_hz: float
    gravity: str
    files: list = field(default_factory=list)     # [{"file", "log", "foot", "rows", "shares", "robot", "weight_n",
    #                                                "foot_length_m"}]: the robot units, so no --robot is needed
    shares: dict = field(default_factory=dict)    # over every exported row

    def summary(self) -> str:
        lines = [f"{'file':<40}{'rows':>8}{'stable':>9}{'no_contact':>12}{'slip':>8}"]
        for f in self.files + [{"file": "all", "rows": sum(x["rows"] for x in self.files), "shares": self.shares}]:
            s = f["shares"]
            lines.append(f"{Path(f['file']).name:<40}{f['rows']:>8}{100 * s.get('stable', 0):>8.1f}%"
                         f"{100 * s.get('no_contact', 0):>11.1f}%{100 * s.get('slip', 0):>7.1f}%")
        lines.append(f"wrote {len(self.files)} files ({self.rate_hz:.0f} Hz, gravity {self.gravity}d) to {self.out_dir}")
        return "\n".join(lines)


def lcd_features(log: Log, foot: str, robot: Robot, decimation: int = 5, gravity: str = "remove",
                 source: str = "log"):
    """``(X (M,12), y (M,))`` for one foot of a log (see the module docstring)."""
    if gravity not in ("remove", "keep"):
        raise ValueError(f"gravity must be 'remove' or 'keep', got {gravity!r}")
    for need, ok in (("ft", foot in log.ft), ("foot_imu", foot in log.foot_imu), ("labels", foot in log.labels)):
        if not ok:
            raise LogError(f"{source}: no {need} stream for foot '{foot}' (simulated logs carry all three)")
    if gravity == "remove" and log.ground_truth is None:
        raise LogError(f"{source}: gravity removal needs the ground-truth base orientation, which this log lacks "
                       "(use gravity='keep')")
    lab = log.labels[foot]
    t = lab.t_ns
    n = (len(t) // decimation) * decimation
    if n == 0:
        raise LogError(f"{source}: labels/{foot} has fewer than {decimation} samples")
    t = t[:n]
    ft, imu = log.ft[foot], log.foot_imu[foot]
    F = interp_to(ft.t_ns, ft.force, t)
    T = interp_to(ft.t_ns, ft.torque, t)
    A = interp_to(imu.t_ns, imu.accel, t)
    W = interp_to(imu.t_ns, imu.omega, t)
    fc = robot.config.feet[foot]
    # fixed rotation F/T frame -> sole frame
    q0 = robot.full_q(robot.reference_joints())
    R_w_s = robot.frame_pose_world(fc.sole_frame, q0).rotation
    R_w_ft = robot.frame_pose_world(fc.ft_frame, q0).rotation
    R_s_ft = R_w_s.T @ R_w_ft
    F, T = F @ R_s_ft.T, T @ R_s_ft.T

    def block(x):
        return x.reshape(n // decimation, decimation, -1).mean(axis=1)

    Fb, Tb, Ab, Wb = block(F), block(T), block(A), block(W)
    mid = np.arange(n // decimation) * decimation + decimation // 2
    y = lab.label[:n][mid].astype(np.int8)
    if gravity == "remove":
        gt = log.ground_truth
        idx = np.clip(np.searchsorted(gt.t_ns, t[mid]), 0, len(gt) - 1)
        R_wb = quats_xyzw_to_Rs(gt.quat_wb[idx])
        jidx = robot.joint_index(log.joints.names)
        Q = interp_to(log.joints.t_ns, log.joints.q, t[mid])
        g_w = np.array([0.0, 0.0, GRAVITY_M_S2])
        for i in range(len(mid)):
            q = np.empty(robot.nj)
            q[jidx] = Q[i]
            R_bs = robot.foot_kinematics(q, jacobians=False)[foot].R_bf
            R_ws = R_wb[i] @ R_bs
            Ab[i] -= R_ws.T @ g_w
    X = np.hstack([Fb, Tb, Ab, Wb])
    if not np.isfinite(X).all():
        raise LogError(f"{source}: foot '{foot}' features hold non-finite values")
    return X, y


def export_lcd(logs, out_dir, robot: str = "talos", gravity: str = "remove", decimation: int = 5) -> ExportResult:
    """Write ``<out_dir>/<log stem>_<foot>.csv`` for every log (paths or Log objects) and foot, plus
    ``manifest.json`` describing the processing. ``out_dir`` is one unit (:func:`serow_lcd.results.output_dir`)."""
    out = Path(out_dir)
    check_output(out, marker=EXPORT_MARKER, inputs=[lg for lg in logs if not isinstance(lg, Log)])
    stems = [f"log{i}" if isinstance(lg, Log) else Path(lg).name.split(".")[0] for i, lg in enumerate(logs)]
    for lg, stem in zip(logs, stems):
        if stems.count(stem) > 1:
            raise ConfigError(f"{lg}: another log has the same name '{stem}', their CSVs would overwrite each other")
    rb = Robot(robot)
    with output_dir(out, marker=EXPORT_MARKER) as stage:
        return _export(logs, stems, out, stage, rb, robot, gravity, decimation)


EXPORT_MARKER = "manifest.json"


def _export(logs, stems, out: Path, stage: Path, rb: Robot, robot, gravity: str, decimation: int) -> ExportResult:
    """:func:`export_lcd`'s files, written into the staging folder ``stage`` (recorded under ``out``)."""
    from ..io import read_log
    from ..io.lcd_csv import write_lcd_csv

    files, all_y = [], []
    for lg, stem in zip(logs, stems):
        log = lg if isinstance(lg, Log) else read_log(lg, config=robot)
        rate = log.labels[next(iter(log.labels))].rate_hz() if log.labels else 0.0
        for foot in rb.feet:
            X, y = lcd_features(log, foot, rb, decimation, gravity, source=str(lg) if not isinstance(lg, Log) else stem)
            path = out / f"{stem}_{foot}.csv"
            write_lcd_csv(stage / path.name, X, y)
            n = max(len(y), 1)
            shares = {name: float(np.count_nonzero(y == k)) / n for k, name in LABEL_NAMES.items()}
            files.append({"file": str(path), "log": stem, "foot": foot, "rows": len(y), "shares": shares,
                          "source_rate_hz": rate, "robot": rb.config.name, "weight_n": float(rb.weight_n),
                          "foot_length_m": float(rb.config.feet[foot].length_m)})
            all_y.append(y)
    y = np.concatenate(all_y) if all_y else np.zeros(0, np.int8)
    n = max(len(y), 1)
    res = ExportResult(out_dir=str(out), rate_hz=(files[0]["source_rate_hz"] / decimation) if files else 0.0,
                       gravity=gravity, files=files,
                       shares={name: float(np.count_nonzero(y == k)) / n for k, name in LABEL_NAMES.items()})
    manifest = res.to_dict()
    manifest["robot"] = rb.config.name
    manifest["columns"] = ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz", "ax", "ay", "az", "wx", "wy", "wz", "label"]
    manifest["processing"] = (__doc__ or "").strip()
    write_json(stage / EXPORT_MARKER, manifest)
    return res
