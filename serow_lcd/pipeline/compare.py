"""``serow-lcd compare``: every estimator x contact-source combination on every log, in one table.

Each combination is a task of the engine (:mod:`serow_lcd.pipeline.engine`, keyed as a sweep's tasks are)
that runs :func:`serow_lcd.pipeline.run.run` (the same function ``serow-lcd run`` calls) into a store kept
between calls outside ``DIR`` (:func:`serow_lcd.pipeline.engine.cache_dir`, or ``cache``); a combination
the store holds is not run again. Each run's files are copied into ``DIR/runs/<log name>/<estimator>__<contact>/``
(the log name is its file stem, with its parent folders when two logs share a stem). A log given twice
(same resolved path or same content) runs once. The tables (``compare.md``, ``compare.csv``,
``compare.json``) hold the metrics per combination and log; with several logs, ``compare.md`` leads with
the mean ± std (min–max) over logs. ``DIR/compare.json`` is also the manifest ``serow-lcd plot`` reads.
``DIR`` is one unit (:func:`serow_lcd.results.output_dir`): checked before any work, written into a staging
folder, swapped in whole.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import sys
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LogError, SerowWarning
from ..results import Result, atomic_write_bytes, atomic_write_text, check_output, output_dir, write_json

COMPARE_MARKER = "compare.json"

def _get(*path):
    """A getter of ``metrics.json`` values by key path (None where the path is missing)."""
    def get(m):
        for k in path:
            if not isinstance(m, dict) or m.get(k) is None:
                return None
            m = m[k]
        return m
    return get


_GT = "against_ground_truth"
# (column, label, getter from metrics.json, decimals); labels are the names of run's summary and docs/metrics.md
COLUMNS = [
    ("ate_initial_m", "ATE initial [m]", _get("ate_m", "initial"), 4),
    ("x_rmse_m", "x [m]", _get("position_rmse_m", "x"), 4),
    ("y_rmse_m", "y [m]", _get("position_rmse_m", "y"), 4),
    ("z_rmse_m", "z [m]", _get("position_rmse_m", "z"), 4),
    ("roll_rmse_deg", "roll [deg]", _get("orientation_rmse_deg", "roll"), 3),
    ("pitch_rmse_deg", "pitch [deg]", _get("orientation_rmse_deg", "pitch"), 3),
    ("yaw_rmse_deg", "yaw [deg]", _get("orientation_rmse_deg", "yaw"), 3),
    ("ate_4dof_m", "ATE 4-DoF [m]", _get("ate_m", "4dof"), 4),
    ("ate_se3_m", "ATE SE(3) [m]", _get("ate_m", "se3"), 4),
    ("rpe_1s_m", "RPE 1 s [m]", _get("rpe_1s_m"), 4),
    ("rpe_1m_m", "RPE 1 m [m]", _get("rpe_1m_m"), 4),
    ("drift_pct", "drift [%]", _get("drift_pct"), 2),
    ("gt_ate_initial_m", "GT ATE initial [m]", _get(_GT, "ate_m", "initial"), 4),
    ("gt_ate_se3_m", "GT ATE SE(3) [m]", _get(_GT, "ate_m", "se3"), 4),
    ("gt_roll_rmse_deg", "GT roll [deg]", _get(_GT, "orientation_rmse_deg", "roll"), 3),
    ("gt_pitch_rmse_deg", "GT pitch [deg]", _get(_GT, "orientation_rmse_deg", "pitch"), 3),
    ("gt_yaw_rmse_deg", "GT yaw [deg]", _get(_GT, "orientation_rmse_deg", "yaw"), 3),
    ("realtime_factor", "x real time", _get("realtime_factor"), 1),
]
_DECIMALS = {k: d for k, _l, _g, d in COLUMNS}
CAPTION = ("ATE: APE translation RMSE after the initial alignment (position + yaw over the first 1 s; roll and "
           "pitch never fitted), or after a least-squares 4-DoF (position + yaw) or SE(3) fit of all positions; "
           "x, y, z, roll, pitch, yaw: RMSE per axis after the initial alignment; RPE: translation RMSE over all "
           "pose pairs 1 s or 1 m apart; drift: final position error / distance walked; GT: against the log's "
           "exact ground truth instead of its mocap (simulated logs). Definitions: docs/metrics.md.")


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
    summary_rows: list = field(default_factory=list)  # one per estimator x contact: mean, std, min, max over logs
    skipped: list = field(default_factory=list)    # repeated logs: {"log", "same_as", "why"}
    files: dict = field(default_factory=dict)
    cache: str | None = None  # the store the runs were taken from or put in (None: a temporary one)
    n_ran: int = 0            # distinct runs made by this call
    n_cached: int = 0         # distinct runs taken from the store

    def summary(self) -> str:
        lines = [markdown_table(self), ""]
        lines += [f"skipped {s['log']}: {s['why']} as {s['same_as']}" for s in self.skipped]
        where = f"the cache {self.cache}" if self.cache else "a temporary store (--no-cache)"
        lines.append(f"{self.n_ran + self.n_cached} distinct run(s): {self.n_ran} ran, {self.n_cached} from {where}")
        if self.files:
            d = Path(self.out)
            lines.append(f"wrote {', '.join(Path(f).name for f in self.files.values())} and runs/ "
                         f"(one folder per log and combination) in {d}")
        return "\n".join(lines)


def _relocated(src: Path, dest: Path, final: Path, log: str) -> None:
    """Copy a stored run folder ``src`` into ``dest`` (its final place ``final``): its files as they are,
    ``run.json`` and ``metrics.json`` naming ``log`` and the files under ``final`` (a stored run may come from
    a copy of the log under another name, or from another compare folder); not the store's ``task.json``."""
    from .engine import TASK_FILE
    from .run import RUN_MARKER

    dest.mkdir(parents=True, exist_ok=True)
    for f in sorted(src.iterdir()):
        if not f.is_file() or f.name == TASK_FILE:
            continue
        if f.name in (RUN_MARKER, "metrics.json"):
            doc = read_json_file(f)
            doc["log"] = log
            if isinstance(doc.get("files"), dict):
                doc["files"] = {k: str(final / Path(v).name) for k, v in doc["files"].items()}
            write_json(dest / f.name, doc)
        else:
            atomic_write_bytes(dest / f.name, f.read_bytes())


def _row(task, rec: dict, log: str, stem: str, final: Path) -> dict:
    """A table row from a task's record: the metrics of :data:`COLUMNS` or its one-line error."""
    s = task.spec
    row = {"log": log, "log_stem": stem, "estimator": s["estimator"], "contact": s["contact"], "dir": str(final),
           "key": task.key, "error": None}
    old = (rec.get("spec") or {}).get("log") or s["log"]
    row["warnings"] = [str(w).replace(old, log) for w in rec.get("warnings", [])]  # a hit from a copy: this name
    m = rec.get("metrics")
    if rec.get("status") != "done" or m is None:
        row["error"] = str(rec.get("error") or f"{log}: no mocap or ground truth to score against")
        return row
    for key, _label, get, _d in COLUMNS:
        v = get(m)
        row[key] = None if v is None else float(v)
    row["distance_m"] = float(m["distance_m"])
    row["reference"] = m.get("reference", "mocap")
    return row


def compare(logs, estimators=("ekf",), contacts=("lcd", "schmitt", "threshold", "truth"), out="compare",
            weighting: str = "prob", robot: str = "talos", model=None, jobs: int | None = None,
            progress: bool = True, params=None, cache=None, force: bool = False) -> CompareResult:
    """Run every combination of ``estimators`` x ``contacts`` on every log and tabulate the metrics.
    ``params``: a parameter overlay (file path or mapping, :mod:`serow_lcd.pipeline.params`) for every
    estimator. ``jobs``: worker processes (default: one per core, at most one per run).

    The runs are tasks of the engine (:mod:`serow_lcd.pipeline.engine`), keyed like a sweep's by the log's
    content, the robot config, the LCD model, the parameters and the package version, and kept in a store
    outside ``out``: ``cache`` (a folder; None: :func:`serow_lcd.pipeline.engine.cache_dir`; False: a
    temporary store, removed at the end). A combination the store holds is not run again (``force``: run
    everything again and refresh the store); a failed one is. Each run's files are then copied into
    ``out/runs/``, which is written as one unit as before."""
    from ..contact import CONTACT_SOURCES
    from ..estimation.base import get_estimator
    from .common import load_robot
    from .engine import Digests, LocalBackend, Task, cache_dir, keyed, run_tasks
    from .params import effective_params, estimator_options, load_params, validate_params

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
    if params is not None:  # a bad overlay fails once, before any work (not in every run)
        params = validate_params(params, "params") if isinstance(params, dict) else load_params(params)
        rob = load_robot(robot)
        for e in estimators:
            estimator_options(params, rob, e)
    temp = None
    if cache is False:
        root = temp = Path(tempfile.mkdtemp(prefix="serow-compare-"))
    else:
        root = Path(cache).expanduser() if cache is not None else cache_dir()
    try:
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"{root}: cannot create the compare cache: {e.strerror} (--cache DIR, or --no-cache)") from None
        if not os.access(root, os.W_OK | os.X_OK):
            raise ConfigError(f"{root}: the compare cache is not writable (--cache DIR, or --no-cache)")
        digests = Digests(None if temp else root)
        logs, skipped = dedupe_logs(logs, digest=digests.file)
        stems = _unique_stems(logs)
        out = Path(out)
        tasks = []
        for p in logs:
            for e in estimators:
                for c in contacts:
                    t = keyed(Task(key="", kind="run", spec={
                        "log": p, "robot": robot, "estimator": e, "contact": c,
                        "model": model if c in ("lcd", "lcd-reduced") else None, "weighting": weighting,
                        "params": effective_params(params, e) if params else {}}, dir="",
                        label=f"{stems[p]} {e}/{c}"), digests)
                    t.dir = str(root / "runs" / t.key[:20])
                    tasks.append((p, t))
        digests.save()
        with output_dir(out, marker=COMPARE_MARKER) as stage:
            todo = len({t.key for _p, t in tasks})
            backend = LocalBackend(jobs or min(todo, os.cpu_count() or 1))
            done = run_tasks([t for _p, t in tasks], root, backend, progress=progress and sys.stderr.isatty(),
                             desc="compare", retry_failed=True, force=force)  # no bar off a terminal
            rows = []
            for p, t in tasks:
                final = out / "runs" / stems[p] / f"{t.spec['estimator']}__{t.spec['contact']}"
                row = _row(t, done.records[t.key], p, stems[p], final)
                if row["error"] is None:
                    _relocated(Path(t.dir), stage / final.relative_to(out), final, p)
                rows.append(row)
            failed = [r for r in rows if r["error"]]
            if failed and len(failed) == len(rows):
                raise LogError(f"compare: all {len(rows)} runs failed; the first: {failed[0]['error']}")
            if failed:
                warnings.warn(f"compare: {len(failed)} of {len(rows)} runs failed (their errors are in the table); "
                              f"the first: {failed[0]['error']}", SerowWarning, stacklevel=2)
            res = CompareResult(out=str(out), logs=logs, estimators=list(estimators), contacts=list(contacts),
                                weighting=weighting, robot=robot, model=model, rows=rows,
                                summary_rows=_aggregate(rows, estimators, contacts), skipped=skipped,
                                cache=None if temp else str(root), n_ran=len(done.ran), n_cached=len(done.cached))
            res.files = write_tables(res, stage, final=out)
    finally:
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)
    return res


def dedupe_logs(logs, digest) -> tuple[list, list]:
    """``(kept, skipped)``: each log once, by resolved path and by content (``digest(path)``, e.g.
    :meth:`serow_lcd.pipeline.engine.Digests.file`); ``skipped`` lists ``{"log", "same_as", "why"}`` for the
    repeats."""
    kept, skipped, by_path, by_hash = [], [], {}, {}
    for p in logs:
        rp = Path(p).resolve()
        if rp in by_path:
            skipped.append({"log": p, "same_as": by_path[rp], "why": "same file"})
            continue
        by_path[rp] = p
        h = digest(rp)
        if h in by_hash:
            skipped.append({"log": p, "same_as": by_hash[h], "why": "same content"})
            continue
        by_hash[h] = p
        kept.append(p)
    return kept, skipped


def _unique_stems(logs) -> dict:
    """A distinct short name per log: its file stem, with as many parent folders as it takes to tell two
    logs of the same name apart (``a-walk``, ``b-walk``), else a counter."""
    parts = {p: Path(p).resolve().with_suffix("").parts for p in logs}
    stems = {}
    for p in logs:
        for n in range(1, len(parts[p]) + 1):
            name = "-".join(parts[p][-n:]).lstrip("/").replace("/", "-") or "log"
            if all(parts[q][-n:] != parts[p][-n:] for q in logs if q != p):
                break
        stems[p] = name
    seen = {}
    for p in logs:  # identical paths never reach here (dedupe_logs); a counter is the last resort
        k = seen.get(stems[p], 0)
        seen[stems[p]] = k + 1
        if k:
            stems[p] = f"{stems[p]}-{k}"
    return stems


def _aggregate(rows, estimators, contacts) -> list:
    """Per estimator x contact: the mean, std, min and max over the logs that ran (None where no log has
    the column, e.g. the ground-truth columns of real logs)."""
    out = []
    for e in estimators:
        for c in contacts:
            mine = [r for r in rows if r["estimator"] == e and r["contact"] == c]
            ok = [r for r in mine if r["error"] is None]
            agg = {"estimator": e, "contact": c, "n_logs": len(ok), "n_failed": len(mine) - len(ok)}
            for key, _l, _g, _d in COLUMNS:
                vals = np.array([r[key] for r in ok if r.get(key) is not None], dtype=float)
                vals = vals[np.isfinite(vals)]
                stats = (vals.mean(), vals.std(), vals.min(), vals.max()) if len(vals) else (None,) * 4
                for name, v in zip(("mean", "std", "min", "max"), stats):
                    agg[f"{key}_{name}"] = None if v is None else float(v)
            out.append(agg)
    return out


def _fmt(v, key) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{_DECIMALS.get(key, 4)}f}"


def _columns(rows) -> list:
    """The columns some successful row has a value for (no ground-truth columns for real logs)."""
    return [(k, lab) for k, lab, _g, _d in COLUMNS if any(r.get(k) is not None for r in rows if r["error"] is None)]


def markdown_table(res: CompareResult) -> str:
    """The comparison as Markdown: with one log a single table (the README's headline table takes it as is);
    with several, the mean ± std (min–max) over logs per combination, then one row per log."""
    cols = _columns(res.rows) or [(k, lab) for k, lab, _g, _d in COLUMNS[:1]]
    head = "| estimator | contact | " + " | ".join(lab for _k, lab in cols) + " |"
    rule = "|---|---|" + "---:|" * len(cols)
    n = len(res.logs)
    ref = next((r.get("reference") for r in res.rows if r.get("reference")), "mocap").replace("_", " ")
    if n == 1:
        lines = [f"{res.logs[0]}: against {ref}, weighting {res.weighting}", "", CAPTION, "", head, rule]
        for r in res.rows:
            lines.append(_row_cells(r, cols))
        return "\n".join(lines)
    lines = [f"Mean ± std (min–max) over {n} logs, against {ref}, weighting {res.weighting}", "", CAPTION, "",
             head, rule]
    for a in res.summary_rows:
        cells = []
        for k, _lab in cols:
            m, sd, lo, hi = (a[f"{k}_{s}"] for s in ("mean", "std", "min", "max"))
            cells.append("-" if m is None else f"{_fmt(m, k)} ± {_fmt(sd, k)} ({_fmt(lo, k)}–{_fmt(hi, k)})")
        fail = f" ({a['n_failed']} failed)" if a["n_failed"] else ""
        lines.append(f"| {a['estimator']} | {a['contact']}{fail} | " + " | ".join(cells) + " |")
    lines += ["", "Per log:", "", "| log " + head, "|---" + rule]
    for r in res.rows:
        lines.append(f"| {r['log_stem']} " + _row_cells(r, cols))
    return "\n".join(lines)


def _row_cells(r, cols) -> str:
    if r["error"]:
        return f"| {r['estimator']} | {r['contact']} | error: {r['error']} |"
    return f"| {r['estimator']} | {r['contact']} | " + " | ".join(_fmt(r.get(k), k) for k, _l in cols) + " |"


def write_tables(res: CompareResult, out: Path, final: Path | None = None) -> dict:
    """Write the tables into ``out``; the paths returned (and recorded) are under ``final`` (default ``out``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = {"markdown": "compare.md", "csv": "compare.csv", "json": COMPARE_MARKER}
    files = {k: str(Path(final if final is not None else out) / n) for k, n in names.items()}
    atomic_write_text(out / names["markdown"], markdown_table(res) + "\n")
    buf = io.StringIO()
    keys = ["log", "estimator", "contact"] + [k for k, _l, _g, _d in COLUMNS] + ["distance_m", "error"]
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
    w.writeheader()
    for r in res.rows:
        w.writerow(r)
    atomic_write_text(out / names["csv"], buf.getvalue())
    res.files = files
    write_json(out / names["json"], res.to_dict())
    return files


def read_json_file(p: Path):
    """The JSON value in the file ``p``; unreadable or corrupt JSON is a one-line LogError naming it."""
    try:
        return json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise LogError(f"{p}: corrupt JSON: {_first_line(e)}") from None


def load_manifest(directory) -> dict:
    """The ``compare.json`` of a compare output directory (for ``serow-lcd plot``)."""
    p = Path(directory) / COMPARE_MARKER
    if not p.is_file():
        raise LogError(f"{directory}: not a compare output directory (no compare.json); run serow-lcd compare first")
    man = read_json_file(p)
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
