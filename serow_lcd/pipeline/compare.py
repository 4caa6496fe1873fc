"""``serow-lcd compare``: every estimator x contact-source combination on every log, in one table.

Each combination runs through :func:`serow_lcd.pipeline.run.run` (the same function ``serow-lcd run``
calls) into ``DIR/runs/<log stem>/<estimator>__<contact>/``. The table (Markdown, CSV and JSON) holds the
metrics per combination and log, then the mean and spread (standard deviation) over logs.
``DIR/compare.json`` is also the manifest ``serow-lcd plot`` reads. ``DIR`` is one unit
(:func:`serow_lcd.results.output_dir`): checked before any work, written into a staging folder, swapped in whole.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LogError, SerowError, SerowWarning
from ..results import Result, atomic_write_text, check_output, output_dir, write_json

COMPARE_MARKER = "compare.json"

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


def _run_one(task: dict) -> dict:
    """One combination in a worker process: returns a row (metrics or the one-line error)."""
    import torch

    torch.set_num_threads(1)
    from .run import run

    row = {"log": task["log"], "log_stem": task["stem"], "estimator": task["estimator"], "contact": task["contact"],
           "dir": task["dir"], "error": None}
    try:
        res = run(task["log"], estimator=task["estimator"], contact=task["contact"], weighting=task["weighting"],
                  out=task["stage_dir"], robot=task["robot"], model=task["model"], require_metrics=True,
                  record_out=task["dir"])
        row["warnings"] = res.warnings
        m = res.metrics
        for key, _label, get in COLUMNS:
            row[key] = float(get(m))
        row["distance_m"] = float(m["distance_m"])
    except SerowError as e:
        row["error"] = str(e)
    return row


def compare(logs, estimators=("ekf",), contacts=("lcd", "schmitt", "threshold", "truth"), out="compare",
            weighting: str = "prob", robot: str = "talos", model=None, jobs: int | None = None,
            progress: bool = True) -> CompareResult:
    """Run every combination of ``estimators`` x ``contacts`` on every log and tabulate the metrics."""
    from ..contact import CONTACT_SOURCES
    from ..estimation.base import get_estimator

    logs = [str(Path(p)) for p in logs]
    if not logs:
        raise ConfigError("compare: give at least one log")
    if not estimators or not contacts:
        raise ConfigError("compare: give at least one estimator (--estimators) and one contact source (--contacts)")
    if jobs is not None and jobs < 1:
        raise ConfigError(f"compare: --jobs must be at least 1, got {jobs}")
    check_output(out, marker=COMPARE_MARKER, inputs=logs)
    for p in logs:
        if not Path(p).exists():
            raise LogError(f"{p}: no such log")
    for e in estimators:
        get_estimator(e)  # a clear error for an unknown or unavailable estimator, before any work
    for c in contacts:
        if c not in CONTACT_SOURCES:
            raise ConfigError(f"unknown contact source '{c}' (known: {', '.join(CONTACT_SOURCES)})")
    stems = _unique_stems(logs)
    out = Path(out)
    tasks = [{"log": p, "stem": stems[p], "estimator": e, "contact": c, "weighting": weighting, "robot": robot,
              "model": model, "dir": str(out / "runs" / stems[p] / f"{e}__{c}")}
             for p in logs for e in estimators for c in contacts]
    with output_dir(out, marker=COMPARE_MARKER) as stage:
        for t in tasks:  # each run writes into the staging folder and records its final folder
            t["stage_dir"] = str(stage / Path(t["dir"]).relative_to(out))
        rows = _run_tasks(tasks, jobs or min(len(tasks), os.cpu_count() or 1), progress)
        failed = [r for r in rows if r["error"]]
        if failed and len(failed) == len(rows):
            raise LogError(f"compare: all {len(rows)} runs failed; the first: {failed[0]['error']}")
        if failed:
            warnings.warn(f"compare: {len(failed)} of {len(rows)} runs failed (their errors are in the table); "
                          f"the first: {failed[0]['error']}", SerowWarning, stacklevel=2)
        res = CompareResult(out=str(out), logs=logs, estimators=list(estimators), contacts=list(contacts),
                            weighting=weighting, robot=robot, model=model, rows=rows,
                            summary_rows=_aggregate(rows, estimators, contacts))
        res.files = write_tables(res, stage, final=out)
    return res


def _run_tasks(tasks: list, jobs: int, progress: bool) -> list:
    rows = []
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), desc="compare", unit="run", disable=None if progress else True)  # None: no bar off a terminal
    if jobs <= 1:
        for t in tasks:
            rows.append(_run_one(t))
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            for row in ex.map(_run_one, tasks):
                rows.append(row)
                bar.update()
    bar.close()
    return rows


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


def write_tables(res: CompareResult, out: Path, final: Path | None = None) -> dict:
    """Write the tables into ``out``; the paths returned (and recorded) are under ``final`` (default ``out``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = {"markdown": "compare.md", "csv": "compare.csv", "json": COMPARE_MARKER}
    files = {k: str(Path(final if final is not None else out) / n) for k, n in names.items()}
    atomic_write_text(out / names["markdown"], markdown_table(res) + "\n")
    buf = io.StringIO()
    keys = ["log", "estimator", "contact"] + [k for k, _l, _g in COLUMNS] + ["distance_m", "error"]
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
    w.writeheader()
    for r in res.rows:
        w.writerow(r)
    atomic_write_text(out / names["csv"], buf.getvalue())
    res.files = files
    write_json(out / names["json"], res.to_dict())
    return files


def load_manifest(directory) -> dict:
    """The ``compare.json`` of a compare output directory (for ``serow-lcd plot``)."""
    p = Path(directory) / COMPARE_MARKER
    if not p.is_file():
        raise LogError(f"{directory}: not a compare output directory (no compare.json); run serow-lcd compare first")
    try:
        man = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise LogError(f"{p}: corrupt JSON: {_first_line(e)}") from None
    if not isinstance(man, dict):
        raise LogError(f"{p}: not a compare manifest (a JSON object with 'logs' and 'rows')")
    if not isinstance(man.get("logs"), list) or not all(isinstance(x, str) for x in man["logs"]):
        raise LogError(f"{p}: field 'logs' must be a list of log paths")
    if not isinstance(man.get("rows"), list):
        raise LogError(f"{p}: field 'rows' must be a list")
    for i, r in enumerate(man["rows"]):
        if not isinstance(r, dict):
            raise LogError(f"{p}: rows[{i}] is not an object")
        for key in ("log", "log_stem", "estimator", "contact", "dir"):
            if not isinstance(r.get(key), str):
                raise LogError(f"{p}: rows[{i}] field '{key}' is missing or not a string")
        if r.get("error") is not None and not isinstance(r["error"], str):
            raise LogError(f"{p}: rows[{i}] field 'error' must be null or a string")
    for key in ("robot", "model"):
        if man.get(key) is not None and not isinstance(man[key], str):
            raise LogError(f"{p}: field '{key}' must be a string")
    return man


def _first_line(e) -> str:
    return (str(e).splitlines() or [type(e).__name__])[0]
