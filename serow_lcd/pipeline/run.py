"""``run``: one estimator over one log with one contact source, its outputs and its metrics.

The function behind ``serow-lcd run LOG --estimator ekf --contact SOURCE [--weighting prob|binary] --out DIR``.
Writes into ``out`` (every file atomically): ``trajectory.tum`` (TUM text), ``trajectory.bag`` (ROS1 bag,
``/estimate/base_odom`` nav_msgs/Odometry), ``covariance.csv`` (the covariance diagonal per step, columns
``t_ns`` and the variances :func:`covariance_columns`, e.g. ``var_theta_x_rad2``), ``metrics.json`` (the
:class:`Metrics` against the log's mocap, else its ground truth, with an ``against_ground_truth`` block when
the log has both; plus the run's settings and timings) and ``run.json`` (this result).
``out`` is one unit (:func:`serow_lcd.results.output_dir`): checked before any work, written into a hidden
staging folder and swapped in whole, so it never mixes files of two runs.

A reference (mocap, else ground truth) that does not overlap the base IMU and joint streams (another clock)
is left out with one warning: the estimate starts standing still and there are no metrics. With
``require_metrics=True`` (``compare``) that is a one-line error before any estimation instead.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..contact import get_source
from ..diagnostics import check_log, preflight
from ..errors import ConfigError, LogError, SerowError
from ..estimation.base import COV_COLUMNS, Trajectory, get_estimator, prepare_inputs
from ..evaluation.metrics import evaluate, parse_delta, summary_lines
from ..io import read_log
from ..io.stamps import repair_log_stamps
from ..io.trajectory import write_trajectory_bag, write_tum
from ..log import Log, shift_stamps
from ..results import Result, atomic_write_text, check_output, output_dir, write_json
from .common import load_robot

RUN_MARKER = "run.json"  # the file that makes a folder a run output (an existing --out must hold it)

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
    checks: dict | None = None  # the input checks' report (serow_lcd.diagnostics.CheckReport.to_dict())
    time_offsets_s: dict = field(default_factory=dict)
    _trajectory: Trajectory | None = None

    @property
    def trajectory(self) -> Trajectory | None:
        return self._trajectory

    def summary(self) -> str:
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
        c = (self.checks or {}).get("counts") or {}
        if c.get("warning") or c.get("error"):
            lines.append(f"input checks: {c.get('error', 0)} error(s), {c.get('warning', 0)} warning(s) "
                         f"(serow-lcd check {self.log} --robot {self.robot} lists them)")
        if self.time_offsets_s:
            lines.append("time offsets compensated: " + ", ".join(f"{k} {v * 1e3:+.1f} ms"
                                                                  for k, v in self.time_offsets_s.items()))
        faults = {k: self.info[k] for k in _FAULT_COUNTERS if self.info.get(k)}
        if faults:
            lines.append("degraded inputs: " + ", ".join(
                f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in faults.items()))
        if self.files:
            lines.append("wrote " + ", ".join(sorted(Path(v).name for v in self.files.values())) +
                         f" in {Path(next(iter(self.files.values()))).parent}")
        return "\n".join(lines)


# covariance.csv: one variance column per state, its unit in the name (rad2 = rad^2, m2_per_s2 = (m/s)^2...)
_VAR_UNITS = {"theta": "rad2", "p": "m2", "v": "m2_per_s2", "bg": "rad2_per_s2", "ba": "m2_per_s4"}


def covariance_columns(k: int) -> list:
    """Column names of ``covariance.csv`` after ``t_ns``: ``var_<state>_<unit>``, e.g. ``var_theta_x_rad2``."""
    return [f"var_{c}_{_VAR_UNITS[c.rsplit('_', 1)[0]]}" for c in COV_COLUMNS[:k]]


# Trajectory.info counters of the estimators' fault handling (serow_lcd.estimation.degraded), summarised
_FAULT_COUNTERS = ("imu_gaps", "imu_blind_s", "imu_blind_intervals", "kin_gaps", "kin_gap_intervals",
                   "imu_saturated")


def measured_time_offsets(log: Log, robot) -> dict:
    """The clock offsets the input checks measure and are sure of (their warning or error level: the offset's
    lower bound beyond 5 ms), as ``{stream: dt s}`` for :func:`compensate_time_offsets`: today the joints
    against the IMU (``clock.joints_imu``, from the gyro against the stance-leg kinematics)."""
    out = {}
    for f in check_log(log, load_robot(robot)).find("clock.joints_imu"):
        if f.level in ("warning", "error") and f.values.get("measured"):
            out["joint_states"] = float(f.values["offset_s"])
    return out


def compensate_time_offsets(log: Log, time_offsets_s: dict | None) -> tuple[Log, dict]:
    """``log`` with each stream of ``time_offsets_s`` {stream: dt s} moved ``dt`` seconds earlier: a stream
    whose stamps run ``dt`` late against the others (its data was measured ``dt`` before its stamp; a
    negative dt: early). Stream names as :func:`serow_lcd.log.stream_roles` (``joint_states``, ``base_imu``,
    ``ft``, ``ft/left``, ``mocap``...). Returns the log and the offsets applied, as floats."""
    if not time_offsets_s:
        return log, {}
    offsets = {}
    for name, dt in time_offsets_s.items():
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            dt = float("nan")
        if not (np.isfinite(dt) and abs(dt) < 10.0):
            raise ConfigError(f"time offset of '{name}' must be a number of seconds below 10 in magnitude, got "
                              f"{time_offsets_s[name]!r}")
        offsets[str(name)] = dt
    try:
        log = shift_stamps(log, {k: -round(v * 1e9) for k, v in offsets.items()})
    except ValueError as e:
        raise ConfigError(f"time offset: {e}") from None
    return log, offsets


def _covariance_csv(traj: Trajectory, block: int = 20000) -> str:
    """The text of ``covariance.csv``, formatted ``block`` rows at a time (a 10-minute 500 Hz trajectory's
    rows at once took a few hundred MB of intermediate strings)."""
    k = traj.cov_diag.shape[1]
    parts = ["t_ns," + ",".join(covariance_columns(k)) + "\n"]
    for i in range(0, len(traj.t_ns), block):
        buf = io.StringIO()
        np.savetxt(buf, traj.cov_diag[i:i + block], delimiter=",", fmt="%.6e")
        rows = buf.getvalue().splitlines()
        parts.append("".join(f"{int(t)},{row}\n" for t, row in zip(traj.t_ns[i:i + block], rows)))
    return "".join(parts)


@contextlib.contextmanager
def _about(log_name: str):
    """Errors about the log's content (contact source, inputs, estimator) name the log file."""
    try:
        yield
    except SerowError as e:
        if log_name not in str(e):
            e.args = (f"{log_name}: {e}",)
        raise


def _reference(log: Log, rob, log_name: str, require: bool, notes: list):
    """``(log, reference, name)``: the stream to score against (mocap, else ground truth) when it overlaps the
    span of the base IMU and joints. One that does not (another clock) is dropped from the log (mocap also
    sets the initial pose) with a warning in ``notes``; no reference at all is a LogError when ``require``."""
    a = max(int(log.base_imu.t_ns[0]), int(log.joints.t_ns[0])) if len(log.base_imu) and len(log.joints) else 0
    b = min(int(log.base_imu.t_ns[-1]), int(log.joints.t_ns[-1])) if len(log.base_imu) and len(log.joints) else -1
    dropped, ref, ref_name = [], None, ""
    for name in ("mocap", "ground_truth"):
        s = getattr(log, name)
        if s is None or not len(s):
            continue
        if np.count_nonzero((s.t_ns >= a) & (s.t_ns <= b)) >= 2:
            ref, ref_name = s, name
            break
        dropped.append(f"topic {rob.config.topics.get(name) or name} ({name}) spans {s.t_ns[0] * 1e-9:.3f} to "
                       f"{s.t_ns[-1] * 1e-9:.3f} s")
        log = dataclasses.replace(log, **{name: None})
    why = (f"{log_name}: {'; '.join(dropped)}, outside the base IMU and joints ({a * 1e-9:.3f} to "
           f"{b * 1e-9:.3f} s): another clock?" if dropped else f"{log_name}: no mocap or ground truth")
    if ref is None and require:
        raise LogError(f"{why} Nothing to score against")
    if dropped:
        notes.append(f"{why} Running without it: the estimate starts standing still, "
                     + (f"the metrics are against the {ref_name}" if ref is not None else "no metrics"))
    return log, ref, ref_name


def load_log(log, robot) -> tuple[Log, str]:
    """The :class:`Log` and its name from a path (read with the robot's topic map) or a Log (passed through)."""
    if isinstance(log, Log):
        return log, str(log.meta.get("source", "<log>"))
    path = Path(log)
    if not path.exists():
        raise LogError(f"{path}: no such log")
    rob = load_robot(robot)
    return read_log(path, config=rob.config, robot=rob), str(log)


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


STAMP_MODES = ("repair", "keep")


def run(log, estimator: str = "ekf", contact: str = "lcd", weighting: str = "prob", out=None, robot="talos",
        model: str | None = None, p_scale: float = 1.0, estimator_options: dict | None = None,
        strict: bool = False, checks: bool = True, require_metrics: bool = False, record_out=None,
        deltas=("1s", "1m"),
        time_offsets_s: dict | str | None = None, stamps: str = "repair", contact_options: dict | None = None,
        params=None) -> RunResult:
    """Run ``estimator`` on ``log`` (a path or a :class:`Log`) with the contact source ``contact``:
    :func:`load_log`, the input checks, :func:`contact_probabilities`, the estimator, the metrics,
    :func:`write_outputs`.

    ``weighting``: ``prob`` (the probability scales the contact covariances) or ``binary`` (it only gates at
    0.5). ``model``: the LCD model for ``lcd``/``lcd-reduced``. ``p_scale`` multiplies every probability
    (an experiment: a probability-aware estimator must react to it). ``out``: a directory for the outputs
    (module docstring), or None to write nothing. The log's input checks (``serow-lcd check``) run first:
    a failed one (an error; with ``strict`` a warning too) stops the run unless ``checks=False``; the report
    is kept in ``result.checks`` and run.json either way. ``require_metrics``: a log with no reference to score
    against is an error (before any work) instead of a warning. ``deltas``: the RPE spacings (``1s``,
    ``0.5m``...; 1 s and 1 m always). Metrics are against the log's mocap, else its ground truth; with both,
    the ground-truth figures are in ``metrics["against_ground_truth"]``. ``record_out``: the folder to name in
    ``run.json`` and ``result.files`` instead of ``out`` (for a caller that stages ``out`` itself, as compare).
    ``time_offsets_s`` {stream: dt s} (or ``"auto"``: :func:`measured_time_offsets`): streams stamped ``dt`` late against the base IMU, moved back before
    anything else (:func:`compensate_time_offsets`; e.g. ``{"joint_states": 0.03}``); recorded in the result
    (run.json). ``stamps``: ``repair`` (default) re-times the samples of bursts of stamps after gaps and drops
    repeated (stale) IMU readings (:mod:`serow_lcd.io.stamps`; regular logs are left as they are), ``keep``
    uses the log as written; ``info["stamps_repaired"]`` counts both. ``contact_options``: options of the contact
    source (e.g. ``{"foot_imu": "virtual"}`` for ``lcd``). Warnings (optional topics skipped, a reference on another clock, an estimator's fallback) are in
    ``result.warnings``; the CLI prints each once. ``params``: a parameter overlay (a file path or a mapping,
    :mod:`serow_lcd.pipeline.params`) under ``estimator_options``."""
    deltas = [parse_delta(d) for d in deltas]  # a bad delta fails before any work
    if out is not None:
        check_output(out, marker=RUN_MARKER, inputs=[] if isinstance(log, Log) else [log])
    rob = load_robot(robot)
    if params is not None:
        from .params import effective_params, load_params, validate_params
        from .params import estimator_options as overlay_options

        params = validate_params(params, "params") if isinstance(params, dict) else load_params(params)
        estimator_options = {**overlay_options(params, rob, estimator), **(estimator_options or {})}
        params = effective_params(params, estimator)
    log, log_name = load_log(log, rob)
    est = make_estimator(rob, estimator, weighting, estimator_options)  # bad settings fail before any work
    if not (0.0 < p_scale <= 1.0):
        raise ConfigError(f"p_scale must be in (0, 1], got {p_scale}")
    if stamps not in STAMP_MODES:
        raise ConfigError(f"stamps must be one of {', '.join(STAMP_MODES)}, got '{stamps}'")
    repaired = {}
    if stamps == "repair":
        log, rep = repair_log_stamps(log)
        repaired = {role: {"retimed": r.moved, "dropped": r.dropped} for role, r in rep.streams.items()
                    if r.moved or r.dropped}
    if time_offsets_s == "auto":
        time_offsets_s = measured_time_offsets(log, rob)
    log, offsets = compensate_time_offsets(log, time_offsets_s)
    notes = list(log.meta.get("warnings", []))
    log, ref, ref_name = _reference(log, rob, log_name, require_metrics, notes)
    report = preflight(log, rob, strict=strict, enforce=checks, source=log_name)
    t_start = time.perf_counter()
    with _about(log_name):
        probs = contact_probabilities(log, rob, contact, model=model, p_scale=p_scale, **(contact_options or {}))
    t_contact = time.perf_counter()
    with _about(log_name):
        inputs = prepare_inputs(log, rob, probs)
        traj = est.run(inputs)
    t_end = time.perf_counter()
    timings = {"contact_s": t_contact - t_start, "estimate_s": t_end - t_contact, "total_s": t_end - t_start}
    duration = inputs.duration_s
    del inputs, probs  # the estimator's inputs are as large as the log: not held while scoring and writing
    rtf = duration / timings["total_s"] if timings["total_s"] > 0 else float("inf")
    metrics = None
    if ref is not None:
        refs = [(ref, ref_name)] + ([(log.ground_truth, "ground_truth")] if ref_name == "mocap" and
                                    log.ground_truth is not None and len(log.ground_truth) else [])
        try:
            scored = [evaluate(traj, s, realtime_factor=rtf, deltas=deltas, reference_name=name).to_dict()
                      for s, name in refs]
            metrics = scored[0]
            if len(scored) > 1:
                metrics["against_ground_truth"] = scored[1]
        except SerowError as e:
            if require_metrics:
                raise LogError(f"{log_name}: {e}") from None
            notes.append(f"{log_name}: {e}; no metrics")
    del log  # nor the log itself (the caller's own Log, if it passed one, stays)
    res = RunResult(log=log_name, estimator=estimator, contact=contact, weighting=weighting, robot=rob.config.name,
                    model=model, duration_s=duration, n_poses=len(traj), timings_s=timings, realtime_factor=rtf,
                    metrics=metrics, info=dict(traj.info, p_scale=p_scale, stamps_repaired=repaired,
                                               **({"params": params} if params else {})),
                    checks=report.to_dict(),
                    time_offsets_s=offsets, warnings=notes + list(traj.info.get("warnings") or []),
                    _trajectory=traj)
    if out is not None:
        res.files = write_outputs(res, traj, Path(out), record_out=record_out)
    return res


def write_outputs(res: RunResult, traj: Trajectory, out: Path, record_out=None) -> dict:
    """Write the run's files into ``out`` as one unit (see the module docstring); returns ``{kind: path}``
    (under ``record_out`` when given)."""
    names = {"tum": "trajectory.tum", "bag": "trajectory.bag", "covariance": "covariance.csv", "run": "run.json"}
    if res.metrics is not None:
        names["metrics"] = "metrics.json"
    files = {k: str(Path(record_out or out) / n) for k, n in names.items()}
    with output_dir(out, marker=RUN_MARKER) as stage:
        write_tum(stage / names["tum"], traj.t_ns, traj.p_wb, traj.quat_wb)
        write_trajectory_bag(stage / names["bag"], traj.t_ns, traj.p_wb, traj.quat_wb, traj.v_wb, traj.cov_diag)
        atomic_write_text(stage / names["covariance"], _covariance_csv(traj))
        if res.metrics is not None:
            m = dict(res.metrics)
            m.update({"estimator": res.estimator, "contact": res.contact, "weighting": res.weighting,
                      "robot": res.robot, "model": res.model, "log": res.log, "timings_s": res.timings_s})
            write_json(stage / names["metrics"], m)
        res.files = files
        write_json(stage / names["run"], res.to_dict())
    return files
