"""``run``: one estimator over one log with one contact source, its outputs and its metrics.

The function behind ``serow-lcd run LOG --estimator ekf --contact SOURCE [--weighting prob|binary] --out DIR``.
Writes into ``out`` (every file atomically): ``trajectory.tum`` (TUM text), ``trajectory.bag`` (ROS1 bag,
``/estimate/base_odom`` nav_msgs/Odometry), ``covariance.csv`` (the covariance diagonal per step, columns
``t_ns`` and :data:`serow_lcd.estimation.base.COV_COLUMNS`), ``metrics.json`` (the :class:`Metrics` against
the log's mocap, else its ground truth, plus the run's settings and timings) and ``run.json`` (this result).
"""
from __future__ import annotations

import io
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LogError
from ..log import Log
from ..results import Result, atomic_write_text
from .base import COV_COLUMNS, Trajectory, get_estimator, prepare_inputs

_ROBOTS: dict = {}


def get_robot(robot="talos"):
    """A (cached) :class:`serow_lcd.robot.Robot` by config name or path; a Robot passes through."""
    from ..robot import Robot

    if isinstance(robot, Robot):
        return robot
    key = str(robot)
    if key not in _ROBOTS:
        _ROBOTS[key] = Robot(key)
    return _ROBOTS[key]


@dataclass
class RunResult(Result):
    """The outcome of :func:`run`: settings, sizes, timings (s), metrics (None without a reference) and the
    files written. The trajectory itself is ``result.trajectory`` (not serialised)."""

    log: str
    estimator: str
    contact: str
    weighting: str
    robot: str
    model: str | None
    duration_s: float
    n_poses: int
    timings_s: dict
    realtime_factor: float
    metrics: dict | None
    files: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    _trajectory: Trajectory | None = None

    @property
    def trajectory(self) -> Trajectory | None:
        return self._trajectory

    def summary(self) -> str:
        head = (f"{self.estimator} | contact {self.contact} | weighting {self.weighting} | robot {self.robot} | "
                f"{self.duration_s:.1f} s, {self.n_poses} poses")
        lines = [head]
        m = self.metrics
        if m is None:
            lines.append(f"no mocap or ground truth in the log: no metrics "
                         f"(real-time factor {self.realtime_factor:.1f}x)")
        else:
            p, o = m["position_rmse_m"], m["orientation_rmse_deg"]
            lines[0] += f" | against {m.get('reference', 'mocap')}"
            rows = [
                ("position RMSE x / y / z [m]", f"{p['x']:.4f} / {p['y']:.4f} / {p['z']:.4f}"),
                ("orientation RMSE roll / pitch / yaw [deg]", f"{o['roll']:.3f} / {o['pitch']:.3f} / {o['yaw']:.3f}"),
                ("ATE initial / SE(3) [m]", f"{m['ate_m']['initial']:.4f} / {m['ate_m']['se3']:.4f}"),
                ("RPE over 1 s [m]", f"{m['rpe_1s_m']:.4f}"),
                ("distance walked [m]", f"{m['distance_m']:.3f}"),
                ("drift [% of distance]", f"{m['drift_pct']:.3f}"),
                ("real-time factor", f"{self.realtime_factor:.1f}x"),
            ]
            w = max(len(a) for a, _ in rows)
            lines += [f"  {a:<{w}}  {b}" for a, b in rows]
        if self.files:
            lines.append("wrote " + ", ".join(sorted(Path(v).name for v in self.files.values())) +
                         f" in {Path(next(iter(self.files.values()))).parent}")
        return "\n".join(lines)


def _covariance_csv(traj: Trajectory) -> str:
    buf = io.StringIO()
    k = traj.cov_diag.shape[1]
    buf.write("t_ns," + ",".join(COV_COLUMNS[:k]) + "\n")
    np.savetxt(buf, traj.cov_diag, delimiter=",", fmt="%.6e")
    body = buf.getvalue().splitlines()
    out = [body[0]] + [f"{int(t)},{row}" for t, row in zip(traj.t_ns, body[1:])]
    return "\n".join(out) + "\n"


def run(log, estimator: str = "ekf", contact: str = "lcd", weighting: str = "prob", out=None, robot="talos",
        model: str | None = None, p_scale: float = 1.0, estimator_options: dict | None = None,
        contact_options: dict | None = None) -> RunResult:
    """Run ``estimator`` on ``log`` (a path or a :class:`Log`) with the contact source ``contact``.

    ``weighting``: ``prob`` (the probability scales the contact covariances) or ``binary`` (it only gates at
    0.5). ``model``: the LCD model for ``lcd``/``lcd-reduced``. ``p_scale`` multiplies every probability
    (an experiment: a probability-aware estimator must react to it). ``out``: a directory for the outputs
    (module docstring), or None to write nothing. ``contact_options``: options of the contact source (e.g.
    ``{"foot_imu": "virtual"}`` for ``lcd``)."""
    from ..contact import get_source
    from ..evaluation.metrics import evaluate

    rob = get_robot(robot)
    log_name = str(log) if not isinstance(log, Log) else str(log.meta.get("source", "<log>"))
    if not isinstance(log, Log):
        from ..io import read_log

        path = Path(log)
        if not path.exists():
            raise LogError(f"{path}: no such log")
        log = read_log(path, config=rob.config)
    if not (0.0 < p_scale <= 1.0):
        raise ConfigError(f"p_scale must be in (0, 1], got {p_scale}")
    cls = get_estimator(estimator)
    t_start = time.perf_counter()
    source = get_source(contact, rob, model=model, **(contact_options or {}))
    probs = source.batch(log)
    if p_scale != 1.0:
        probs.p_stable = {k: v * p_scale for k, v in probs.p_stable.items()}
    t_contact = time.perf_counter()
    inputs = prepare_inputs(log, rob, probs)
    est = cls(rob, weighting=weighting, **(estimator_options or {}))
    traj = est.run(inputs)
    t_end = time.perf_counter()
    timings = {"contact_s": t_contact - t_start, "estimate_s": t_end - t_contact, "total_s": t_end - t_start}
    duration = inputs.duration_s
    rtf = duration / timings["total_s"] if timings["total_s"] > 0 else float("inf")
    ref, ref_name = (log.mocap, "mocap") if log.mocap is not None and len(log.mocap) else \
        ((log.ground_truth, "ground_truth") if log.ground_truth is not None and len(log.ground_truth) else (None, ""))
    metrics = None
    if ref is not None:
        metrics = evaluate(traj, ref, realtime_factor=rtf, reference_name=ref_name).to_dict()
    res = RunResult(log=log_name, estimator=estimator, contact=contact, weighting=weighting, robot=rob.config.name,
                    model=model, duration_s=duration, n_poses=len(traj), timings_s=timings, realtime_factor=rtf,
                    metrics=metrics, info=dict(traj.info, p_scale=p_scale), _trajectory=traj)
    if out is not None:
        res.files = write_outputs(res, traj, Path(out))
    return res


def write_outputs(res: RunResult, traj: Trajectory, out: Path) -> dict:
    """Write the run's files into ``out`` (see the module docstring); returns ``{kind: path}``."""
    from ..io.trajectory import write_trajectory_bag, write_tum

    out.mkdir(parents=True, exist_ok=True)
    if not os.access(out, os.W_OK):
        raise LogError(f"{out}: output directory is not writable")
    files = {"tum": str(out / "trajectory.tum"), "bag": str(out / "trajectory.bag"),
             "covariance": str(out / "covariance.csv"), "run": str(out / "run.json")}
    write_tum(files["tum"], traj.t_ns, traj.p_wb, traj.quat_wb)
    write_trajectory_bag(files["bag"], traj.t_ns, traj.p_wb, traj.quat_wb, traj.v_wb, traj.cov_diag)
    atomic_write_text(files["covariance"], _covariance_csv(traj))
    if res.metrics is not None:
        files["metrics"] = str(out / "metrics.json")
        m = dict(res.metrics)
        m.update({"estimator": res.estimator, "contact": res.contact, "weighting": res.weighting,
                  "robot": res.robot, "model": res.model, "log": res.log, "timings_s": res.timings_s})
        atomic_write_text(files["metrics"], json.dumps(m, indent=2) + "\n")
    res.files = files
    atomic_write_text(files["run"], res.to_json() + "\n")
    return files
