"""``run``: one estimator over one log with one contact source, its outputs and its metrics.

The function behind ``serow-lcd run LOG --estimator ekf --contact SOURCE [--weighting prob|binary] --out DIR``.
Writes into ``out`` (every file atomically): ``trajectory.tum`` (TUM text), ``trajectory.bag`` (ROS1 bag,
``/estimate/base_odom`` nav_msgs/Odometry), ``covariance.csv`` (the covariance diagonal per step, columns
``t_ns`` and the variances :func:`covariance_columns`, e.g. ``var_theta_x_rad2``), ``metrics.json`` (the
:class:`Metrics` against the log's mocap, else its ground truth, with an ``against_ground_truth`` block when
the log has both; plus the run's settings and timings) and ``run.json`` (this result).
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
from ..estimation.base import COV_COLUMNS, Trajectory, get_estimator, prepare_inputs
from ..log import Log
from ..results import Result, atomic_write_text
from .common import load_robot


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
        from ..evaluation.metrics import summary_lines

        rate = (self.n_poses - 1) / self.duration_s if self.duration_s > 0 and self.n_poses > 1 else float("nan")
        head = (f"{self.estimator} | contact {self.contact} | weighting {self.weighting} | robot {self.robot} | "
                f"{self.duration_s:.1f} s, {self.n_poses} estimated poses ({rate:.0f} Hz)")
        lines = [head]
        m = self.metrics
        if m is None:
            lines.append(f"no mocap or ground truth in the log: no metrics "
                         f"(real-time factor {self.realtime_factor:.1f}x)")
        else:
            scored = [m] + ([m["against_ground_truth"]] if m.get("against_ground_truth") else [])
            names = [s["reference"].replace("_", " ") for s in scored]
            lines.append("scored at " + " and ".join(f"{s['n_poses']} {n} poses ({s['reference_rate_hz']:.0f} Hz)"
                                                     for s, n in zip(scored, names)))
            lines += summary_lines(scored, [f"against {n}" for n in names])
            lines.append(f"  real-time factor {self.realtime_factor:.1f}x")
            lines.append("  ATE: APE translation RMSE; RPE: translation RMSE over all pairs delta apart "
                         "(definitions: docs/metrics.md)")
        if self.files:
            lines.append("wrote " + ", ".join(sorted(Path(v).name for v in self.files.values())) +
                         f" in {Path(next(iter(self.files.values()))).parent}")
        return "\n".join(lines)


# covariance.csv: one variance column per state, its unit in the name (rad2 = rad^2, m2_per_s2 = (m/s)^2...)
_VAR_UNITS = {"theta": "rad2", "p": "m2", "v": "m2_per_s2", "bg": "rad2_per_s2", "ba": "m2_per_s4"}


def covariance_columns(k: int) -> list:
    """Column names of ``covariance.csv`` after ``t_ns``: ``var_<state>_<unit>``, e.g. ``var_theta_x_rad2``."""
    return [f"var_{c}_{_VAR_UNITS[c.rsplit('_', 1)[0]]}" for c in COV_COLUMNS[:k]]


def _covariance_csv(traj: Trajectory) -> str:
    buf = io.StringIO()
    k = traj.cov_diag.shape[1]
    buf.write("t_ns," + ",".join(covariance_columns(k)) + "\n")
    np.savetxt(buf, traj.cov_diag, delimiter=",", fmt="%.6e")
    body = buf.getvalue().splitlines()
    out = [body[0]] + [f"{int(t)},{row}" for t, row in zip(traj.t_ns, body[1:])]
    return "\n".join(out) + "\n"


def run(log, estimator: str = "ekf", contact: str = "lcd", weighting: str = "prob", out=None, robot="talos",
        model: str | None = None, p_scale: float = 1.0, estimator_options: dict | None = None,
        deltas=("1s", "1m")) -> RunResult:
    """Run ``estimator`` on ``log`` (a path or a :class:`Log`) with the contact source ``contact``.

    ``weighting``: ``prob`` (the probability scales the contact covariances) or ``binary`` (it only gates at
    0.5). ``model``: the LCD model for ``lcd``/``lcd-reduced``. ``p_scale`` multiplies every probability
    (an experiment: a probability-aware estimator must react to it). ``deltas``: the RPE spacings (``1s``,
    ``0.5m``...; 1 s and 1 m always). ``out``: a directory for the outputs (module docstring), or None to write
    nothing. Metrics are against the log's mocap, else its ground truth; with both, the ground-truth figures
    are in ``metrics["against_ground_truth"]``."""
    from ..contact import get_source
    from ..evaluation.metrics import evaluate, parse_delta

    deltas = [parse_delta(d) for d in deltas]  # a bad delta fails before any work
    rob = load_robot(robot)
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
    source = get_source(contact, rob, model=model)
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
    refs = [(s, name) for s, name in ((log.mocap, "mocap"), (log.ground_truth, "ground_truth"))
            if s is not None and len(s)]
    metrics = None
    if refs:
        scored = [evaluate(traj, s, realtime_factor=rtf, deltas=deltas, reference_name=name).to_dict()
                  for s, name in refs]
        metrics = scored[0]
        if len(scored) > 1:
            metrics["against_ground_truth"] = scored[1]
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
