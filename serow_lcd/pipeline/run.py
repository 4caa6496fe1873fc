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

from ..contact import get_source
from ..errors import ConfigError, LogError
from ..evaluation.metrics import evaluate
from ..io import read_log
from ..io.trajectory import write_trajectory_bag, write_tum
from ..log import Log
from ..results import Result, atomic_write_text
from ..estimation.base import COV_COLUMNS, Trajectory, get_estimator, prepare_inputs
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
    warnings: list = field(default_factory=list)  # the log's warnings (optional topics skipped...)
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


def load_log(log, robot) -> tuple[Log, str]:
    """The :class:`Log` and its name from a path (read with the robot's topic map) or a Log (passed through)."""
    if isinstance(log, Log):
        return log, str(log.meta.get("source", "<log>"))
    path = Path(log)
    if not path.exists():
        raise LogError(f"{path}: no such log")
    return read_log(path, config=load_robot(robot).config), str(log)


def reference(log: Log) -> tuple:
    """What a log's estimate is scored against: ``(stream, name)``, its mocap, else its ground truth, else
    ``(None, "")``."""
    if log.mocap is not None and len(log.mocap):
        return log.mocap, "mocap"
    if log.ground_truth is not None and len(log.ground_truth):
        return log.ground_truth, "ground_truth"
    return None, ""


def contact_probabilities(log: Log, robot, contact: str = "lcd", model: str | None = None, p_scale: float = 1.0,
                          **options):
    """P(stable) per foot and sample from the contact source ``contact`` (``model``: the LCD model), every
    probability multiplied by ``p_scale`` in (0, 1] (an experiment)."""
    if not (0.0 < p_scale <= 1.0):
        raise ConfigError(f"p_scale must be in (0, 1], got {p_scale}")
    probs = get_source(contact, load_robot(robot), model=model, **options).batch(log)
    if p_scale != 1.0:
        probs.p_stable = {k: v * p_scale for k, v in probs.p_stable.items()}
    return probs


def make_estimator(robot, estimator: str = "ekf", weighting: str = "prob", options: dict | None = None):
    """A new back end ``estimator`` for ``robot``, built with ``weighting`` and ``options`` (unknown options
    are a one-line error)."""
    return get_estimator(estimator)(load_robot(robot), weighting=weighting, **(options or {}))


def estimate(log: Log, robot, probs, estimator: str = "ekf", weighting: str = "prob",
             options: dict | None = None) -> Trajectory:
    """The base trajectory of ``estimator`` (:func:`make_estimator`) on ``log`` with the contact
    probabilities ``probs``."""
    return make_estimator(robot, estimator, weighting, options).run(prepare_inputs(log, load_robot(robot), probs))


def score(traj: Trajectory, log: Log, realtime_factor: float = float("nan")) -> dict | None:
    """The :class:`serow_lcd.evaluation.metrics.Metrics` (as a dict) of ``traj`` against the log's
    :func:`reference`, or None when the log has none."""
    ref, ref_name = reference(log)
    if ref is None:
        return None
    return evaluate(traj, ref, realtime_factor=realtime_factor, reference_name=ref_name).to_dict()


def run(log, estimator: str = "ekf", contact: str = "lcd", weighting: str = "prob", out=None, robot="talos",
        model: str | None = None, p_scale: float = 1.0, estimator_options: dict | None = None,
        params=None) -> RunResult:
    """Run ``estimator`` on ``log`` (a path or a :class:`Log`) with the contact source ``contact``:
    :func:`load_log`, :func:`contact_probabilities`, :func:`estimate`, :func:`score`, :func:`write_outputs`.

    ``weighting``: ``prob`` (the probability scales the contact covariances) or ``binary`` (it only gates at
    0.5). ``model``: the LCD model for ``lcd``/``lcd-reduced``. ``p_scale`` multiplies every probability
    (an experiment: a probability-aware estimator must react to it). ``out``: a directory for the outputs
    (module docstring), or None to write nothing. ``params``: a parameter overlay (a file path or a mapping,
    :mod:`serow_lcd.pipeline.params`) under ``estimator_options``."""
    rob = load_robot(robot)
    if params is not None:
        from .params import effective_params, load_params, validate_params
        from .params import estimator_options as overlay_options

        params = validate_params(params, "params") if isinstance(params, dict) else load_params(params)
        estimator_options = {**overlay_options(params, rob, estimator), **(estimator_options or {})}
        params = effective_params(params, estimator)
    log, log_name = load_log(log, rob)
    est = make_estimator(rob, estimator, weighting, estimator_options)  # bad settings fail before any work
    t_start = time.perf_counter()
    probs = contact_probabilities(log, rob, contact, model=model, p_scale=p_scale)
    t_contact = time.perf_counter()
    inputs = prepare_inputs(log, rob, probs)
    traj = est.run(inputs)
    t_end = time.perf_counter()
    timings = {"contact_s": t_contact - t_start, "estimate_s": t_end - t_contact, "total_s": t_end - t_start}
    duration = inputs.duration_s
    rtf = duration / timings["total_s"] if timings["total_s"] > 0 else float("inf")
    metrics = score(traj, log, realtime_factor=rtf)
    res = RunResult(log=log_name, estimator=estimator, contact=contact, weighting=weighting, robot=rob.config.name,
                    model=model, duration_s=duration, n_poses=len(traj), timings_s=timings, realtime_factor=rtf,
                    metrics=metrics, info=dict(traj.info, p_scale=p_scale, **({"params": params} if params else {})),
                    warnings=list(log.meta.get("warnings", [])), _trajectory=traj)
    if out is not None:
        res.files = write_outputs(res, traj, Path(out))
    return res


def write_outputs(res: RunResult, traj: Trajectory, out: Path) -> dict:
    """Write the run's files into ``out`` (see the module docstring); returns ``{kind: path}``."""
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
