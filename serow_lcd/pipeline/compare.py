"""``serow-lcd compare``: every estimator x contact-source combination on every log, in one table.

Each combination runs through :func:`serow_lcd.pipeline.run.run` (the same function ``serow-lcd run``
calls) into ``DIR/runs/<log stem>/<estimator>__<contact>/``, as a task of the sweep engine
(:mod:`serow_lcd.pipeline.engine`): a combination already in ``DIR/store`` from an earlier call is not run
again, and each worker process reads a log once for all its combinations. The table (Markdown, CSV and JSON) holds the
metrics per combination and log, then the mean and spread (standard deviation) over logs.
``DIR/compare.json`` is also the manifest ``serow-lcd plot`` reads.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LogError
from ..results import Result, atomic_write_text

# (column, label, getter from metrics.json)
COLUMNS = [
    ("pos_rmse_m", "pos RMSE [m]", lambda m: math.sqrt(sum(v * v for v in m["position_rmse_m"].values()))),
    ("x_rmse_m", "x [m]", lambda m: m["position_rmse_m"]["x"]),
    ("y_rmse_m", "y [m]", lambda m: m["position_rmse_m"]["y"]),
    ("z_rmse_m", "z [m]", lambda m: m["position_rmse_m"]["z"]),
    ("roll_rmse_deg", "roll [deg]", lambda m: m["orientation_rmse_deg"]["roll"]),
    ("pitch_rmse_deg", "pitch [deg]", lambda m: m["orientation_rmse_deg"]["pitch"]),
    ("yaw_rmse_deg", "yaw [deg]", lambda m: m["orientation_rmse_deg"]["yaw"]),
    ("ate_se3_m", "ATE SE3 [m]", lambda m: m["ate_m"]["se3"]),
    ("rpe_1s_m", "RPE 1 s [m]", lambda m: m["rpe_1s_m"]),
    ("drift_pct", "drift [%]", lambda m: m["drift_pct"]),
    ("realtime_factor", "x real time", lambda m: m["realtime_factor"]),
]


@dataclass
class CompareResult(Result):
    out: str
    logs: list
    estimators: list
    contacts: list
    weighting: str
    robot: str = "talos"
    model: str | None = None
    rows: list = field(default_factory=list)       # one per log x estimator x contact
    summary_rows: list = field(default_factory=list)  # one per estimator x contact: mean and std over logs
    files: dict = field(default_factory=dict)

    def summary(self) -> str:
        return markdown_table(self)


def compare(logs, estimators=("ekf",), contacts=("lcd", "schmitt", "threshold", "truth"), out="compare",
            weighting: str = "prob", robot: str = "talos", model=None, jobs: int | None = None,
            progress: bool = True, params=None) -> CompareResult:
    """Run every combination of ``estimators`` x ``contacts`` on every log and tabulate the metrics.
    ``params``: a parameter overlay (file path or mapping, :mod:`serow_lcd.pipeline.params`) for every
    estimator."""
    from ..contact import CONTACT_SOURCES
    from ..estimation.base import get_estimator

    logs = [str(Path(p)) for p in logs]
    if not logs:
        raise ConfigError("compare: give at least one log")
    for p in logs:
        if not Path(p).exists():
            raise LogError(f"{p}: no such log")
    for e in estimators:
        get_estimator(e)  # a clear error for an unknown or unavailable estimator, before any work
    for c in contacts:
        if c not in CONTACT_SOURCES:
            raise ConfigError(f"unknown contact source '{c}' (known: {', '.join(CONTACT_SOURCES)})")
    from .engine import Digests, LocalBackend, Task, keyed, run_tasks
    from .params import effective_params, load_params, validate_params

    params = validate_params(params, "params", estimators) if isinstance(params, dict) or params is None \
        else load_params(params)
    stems = _unique_stems(logs)
    out = Path(out)
    digests = Digests(out)
    tasks = [keyed(Task(key="", kind="run", spec={"log": p, "robot": robot, "estimator": e, "contact": c,
                                                  "model": model, "weighting": weighting,
                                                  "params": effective_params(params, e)},
                        dir=str(out / "runs" / stems[p] / f"{e}__{c}"), label=f"{stems[p]} {e}/{c}"), digests)
             for p in logs for e in estimators for c in contacts]
    digests.save()
    done = run_tasks(tasks, out, LocalBackend(jobs or min(len(tasks), os.cpu_count() or 1)), progress=progress,
                     desc="compare")
    rows = []
    for t in tasks:
        rec = done.records[t.key]
        row = {"log": t.spec["log"], "log_stem": stems[t.spec["log"]], "estimator": t.spec["estimator"],
               "contact": t.spec["contact"], "dir": rec.get("dir", t.dir), "error": rec.get("error"),
               "warnings": rec.get("warnings", [])}
        if rec["status"] == "done":
            for key, _label, get in COLUMNS:
                row[key] = float(get(rec["metrics"]))
            row["distance_m"] = float(rec["metrics"]["distance_m"])
        rows.append(row)
    res = CompareResult(out=str(out), logs=logs, estimators=list(estimators), contacts=list(contacts),
                        weighting=weighting, robot=robot, model=model, rows=rows, summary_rows=_aggregate(rows, estimators, contacts))
    res.files = write_tables(res, out)
    return res


def _unique_stems(logs) -> dict:
    stems, seen = {}, {}
    for p in logs:
        s = Path(p).stem or Path(p).name
        k = seen.get(s, 0)
        seen[s] = k + 1
        stems[p] = s if k == 0 else f"{s}-{k}"
    return stems


def _aggregate(rows, estimators, contacts) -> list:
    out = []
    for e in estimators:
        for c in contacts:
            ok = [r for r in rows if r["estimator"] == e and r["contact"] == c and r["error"] is None]
            agg = {"estimator": e, "contact": c, "n_logs": len(ok),
                   "n_failed": sum(1 for r in rows if r["estimator"] == e and r["contact"] == c and r["error"])}
            for key, _l, _g in COLUMNS:
                vals = np.array([r[key] for r in ok], dtype=float)
                agg[f"{key}_mean"] = float(vals.mean()) if len(vals) else float("nan")
                agg[f"{key}_std"] = float(vals.std()) if len(vals) else float("nan")
            out.append(agg)
    return out


def _fmt(v, key) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if key == "realtime_factor":
        return f"{v:.1f}"
    if key.endswith("_deg") or key == "drift_pct":
        return f"{v:.3f}"
    return f"{v:.4f}"


def markdown_table(res: CompareResult) -> str:
    keys = [k for k, _l, _g in COLUMNS]
    labels = [lab for _k, lab, _g in COLUMNS]
    lines = [f"Mean ± std over {len(res.logs)} log(s), weighting {res.weighting}", "",
             "| estimator | contact | " + " | ".join(labels) + " |",
             "|---|---|" + "---:|" * len(keys)]
    for a in res.summary_rows:
        cells = []
        for k in keys:
            m, s = a[f"{k}_mean"], a[f"{k}_std"]
            cells.append(_fmt(m, k) if len(res.logs) == 1 or not math.isfinite(s) else f"{_fmt(m, k)} ± {_fmt(s, k)}")
        fail = f" ({a['n_failed']} failed)" if a["n_failed"] else ""
        lines.append(f"| {a['estimator']} | {a['contact']}{fail} | " + " | ".join(cells) + " |")
    lines += ["", "Per log:", "", "| log | estimator | contact | " + " | ".join(labels) + " |",
              "|---|---|---|" + "---:|" * len(keys)]
    for r in res.rows:
        if r["error"]:
            lines.append(f"| {r['log_stem']} | {r['estimator']} | {r['contact']} | error: {r['error']} |")
        else:
            lines.append(f"| {r['log_stem']} | {r['estimator']} | {r['contact']} | "
                         + " | ".join(_fmt(r[k], k) for k in keys) + " |")
    return "\n".join(lines)


def write_tables(res: CompareResult, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    files = {"markdown": str(out / "compare.md"), "csv": str(out / "compare.csv"), "json": str(out / "compare.json")}
    atomic_write_text(files["markdown"], markdown_table(res) + "\n")
    buf = io.StringIO()
    keys = ["log", "estimator", "contact"] + [k for k, _l, _g in COLUMNS] + ["distance_m", "error"]
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
    w.writeheader()
    for r in res.rows:
        w.writerow(r)
    atomic_write_text(files["csv"], buf.getvalue())
    res.files = files
    atomic_write_text(files["json"], json.dumps(res.to_dict(), indent=2) + "\n")
    return files


def load_manifest(directory) -> dict:
    """The ``compare.json`` of a compare output directory (for ``serow-lcd plot``)."""
    p = Path(directory) / "compare.json"
    if not p.is_file():
        raise LogError(f"{directory}: not a compare output directory (no compare.json); run serow-lcd compare first")
    try:
        return json.loads(p.read_text())
    except ValueError as e:
        raise LogError(f"{p}: corrupt JSON: {e}") from None
