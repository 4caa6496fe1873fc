"""``serow-lcd sweep SPEC.yaml --out DIR``: logs x estimators x contact sources x models x weightings x
parameter settings, on the engine (:mod:`serow_lcd.pipeline.engine`: cached, resumable, local or Ray).

The spec (YAML; docs/sweeps.md; ``serow_lcd/configs/sweeps/example.yaml``, run by name as ``example``)::

    name: friction-walks            # default: the file's stem
    robot: talos                    # robot config name or path (one robot per spec)
    logs: [logs/*.bag]              # paths or globs, relative to the spec file
    simulate:                       # optional: simulated logs that join the logs above
      scenarios: [mixed-friction]
      seeds: [1, 2, 3]
      duration_s: 10
    estimators: [ekf, graph]
    contacts: [lcd, schmitt, threshold, truth]
    models: [lcd-atlas]             # LCD models, for the contacts lcd / lcd-reduced (default: the source's)
    weightings: [prob]
    params:                         # parameter settings (keys: pipeline/params.py); default: one, the defaults
      base: tuned.yaml              # optional overlay (file or mapping) under every setting
      grid: {contact_position_rw_m_sqrt_s: [0.002, 0.004], gate: [0.99, 0.999]}
      list: [{name: default}, {name: loose, p_min: 0.01}]

Outputs in ``DIR``: ``sweep.parquet`` (one row per run: settings, key, status, error, the metrics of
:data:`serow_lcd.pipeline.compare.COLUMNS`), ``sweep.csv`` (the same rows), ``sweep_summary.csv`` (mean and
std over logs per estimator x contact x model x weighting x setting), ``sweep.md`` (both, as Markdown),
``compare.json`` (the manifest ``serow-lcd plot`` reads), ``runs/<key>/`` (each run's outputs),
``sims/`` (simulated logs), ``store/`` (the records: the cache).
"""
from __future__ import annotations

import csv
import difflib
import glob
import io
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..errors import ConfigError
from ..results import Result, atomic_write_bytes, atomic_write_text
from .compare import COLUMNS, _aggregate, _fmt, _unique_stems
from .engine import Digests, Outcome, Task, keyed, make_backend, run_tasks
from .params import effective_params, load_params, validate_params

SWEEP_DIR = Path(__file__).resolve().parent.parent / "configs" / "sweeps"
SPEC_FIELDS = ("name", "robot", "logs", "simulate", "estimators", "contacts", "models", "weightings", "params")
SIM_FIELDS = ("scenarios", "seeds", "duration_s")
PARAM_FIELDS = ("base", "grid", "list")
ROW_KEYS = ["log", "log_stem", "estimator", "contact", "model", "weighting", "setting", "params", "key", "status",
            "error", "cached"] + [k for k, _l, _g, _d in COLUMNS] + ["distance_m"]
GROUP_KEYS = ("estimator", "contact", "model", "weighting", "setting")


@dataclass
class SweepSpec:
    """A parsed, validated spec (module docstring). ``settings``: ``[(name, params)]``; ``simulate``:
    ``[{scenario, seed, duration_s}]``; ``logs``: the resolved paths."""

    path: str
    name: str
    robot: str
    logs: list
    simulate: list
    estimators: list
    contacts: list
    models: list
    weightings: list
    settings: list


def _unknown(where: str, keys, known) -> None:
    for k in keys:
        if k not in known:
            close = difflib.get_close_matches(str(k), known, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (known: {', '.join(known)})"
            raise ConfigError(f"{where}: unknown field '{k}'{hint}")


def _str_list(src: str, name: str, value, default=None, allow_none=False) -> list:
    if value is None:
        if default is None:
            raise ConfigError(f"{src}: {name}: missing (a list)")
        return list(default)
    if isinstance(value, (str, int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{src}: {name}: must be a non-empty list, got {value!r}")
    for i, v in enumerate(value):
        if not (isinstance(v, str) or (allow_none and v is None)):
            raise ConfigError(f"{src}: {name}[{i}]: must be a string, got {v!r}")
    if len(set(value)) != len(value):
        raise ConfigError(f"{src}: {name}: listed twice: {sorted({v for v in value if value.count(v) > 1}, key=str)}")
    return list(value)


def _resolve_logs(src: str, patterns: list, base: Path) -> list:
    out = []
    for i, pat in enumerate(patterns):
        p = str(Path(pat).expanduser())
        full = p if Path(p).is_absolute() else str(base / p)
        hits = sorted(glob.glob(full, recursive=True)) if glob.has_magic(full) else ([full] if Path(full).exists() else [])
        if not hits:
            raise ConfigError(f"{src}: logs[{i}]: no log matches '{pat}'")
        out += [h for h in hits if h not in out]
    return out


def _simulate(src: str, raw) -> list:
    from ..sim.scenario import load_scenario

    if raw is None:
        return []
    entries = raw if isinstance(raw, list) else [raw]
    jobs = []
    for n, e in enumerate(entries):
        where = f"{src}: simulate" + (f"[{n}]" if isinstance(raw, list) else "")
        if not isinstance(e, dict):
            raise ConfigError(f"{where}: must be a mapping with {', '.join(SIM_FIELDS)}")
        _unknown(where, e, SIM_FIELDS)
        scen = _str_list(where, "scenarios", e.get("scenarios"))
        for i, s in enumerate(scen):
            try:
                load_scenario(s)
            except ConfigError as err:
                raise ConfigError(f"{where}.scenarios[{i}]: {err}") from None
        seeds = e.get("seeds")
        seeds = [seeds] if isinstance(seeds, int) and not isinstance(seeds, bool) else seeds
        if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool)
                                                              and s >= 0 for s in seeds):
            raise ConfigError(f"{where}.seeds: must be a non-empty list of integers >= 0, got {e.get('seeds')!r}")
        dur = e.get("duration_s")
        if isinstance(dur, bool) or not isinstance(dur, (int, float)) or not (math.isfinite(dur) and dur > 0):
            raise ConfigError(f"{where}.duration_s: must be a positive number of seconds, got {dur!r}")
        jobs += [{"scenario": s, "seed": int(seed), "duration_s": float(dur)} for s in scen for seed in seeds]
    return jobs


def _setting_name(params: dict) -> str:
    return ",".join(f"{k}={v}" for k, v in sorted(params.items())) or "default"


def _settings(src: str, raw, base_dir: Path, estimators: list) -> list:
    if raw is None:
        return [("default", {})]
    where = f"{src}: params"
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: must be a mapping with {', '.join(PARAM_FIELDS)}")
    _unknown(where, raw, PARAM_FIELDS)
    base = raw.get("base") or {}
    if isinstance(base, str):
        p = Path(base).expanduser()
        base = load_params(p if p.is_absolute() else base_dir / p)
    base = validate_params(base, f"{where}.base", estimators)
    out = []
    grid = raw.get("grid")
    if grid is not None:
        if not isinstance(grid, dict) or not grid:
            raise ConfigError(f"{where}.grid: must be a mapping of parameter: [values]")
        for k, vals in grid.items():
            if not isinstance(vals, list) or not vals:
                raise ConfigError(f"{where}.grid.{k}: must be a non-empty list of values, got {vals!r}")
        keys = list(grid)
        for combo in itertools.product(*(grid[k] for k in keys)):
            point = validate_params(dict(zip(keys, combo)), f"{where}.grid", estimators)
            out.append((_setting_name(point), {**base, **point}))
    items = raw.get("list")
    if items is not None:
        if not isinstance(items, list) or not items:
            raise ConfigError(f"{where}.list: must be a non-empty list of mappings")
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise ConfigError(f"{where}.list[{i}]: must be a mapping, got {item!r}")
            item = dict(item)
            name = item.pop("name", None)
            point = validate_params(item, f"{where}.list[{i}]", estimators)
            out.append((str(name) if name is not None else _setting_name(point), {**base, **point}))
    if not out:
        out = [("default", base)]
    names = [n for n, _ in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{where}: setting name(s) used twice: {', '.join(dup)}")
    return out


def _checked(src: str, name: str, values: list, check) -> list:
    """``values`` after ``check(value)`` on each (None skipped); its ConfigError gains ``src: name[i]:``."""
    for i, v in enumerate(values):
        if v is not None:
            try:
                check(v)
            except ConfigError as err:
                raise ConfigError(f"{src}: {name}[{i}]: {err}") from None
    return values


def _model_path(m, base_dir: Path):
    """A model as the spec names it: a shipped name as it is, a file path relative to the spec's folder."""
    if m is None or not (Path(m).suffix or "/" in m):
        return m
    p = Path(m).expanduser()
    return str(p if p.is_absolute() else base_dir / p)


def _contact_source(c: str) -> None:
    from ..contact import CONTACT_SOURCES

    if c not in CONTACT_SOURCES:
        raise ConfigError(f"unknown contact source '{c}' (known: {', '.join(CONTACT_SOURCES)})")


def _weighting(w: str) -> None:
    from ..estimation.models import WEIGHTINGS

    if w not in WEIGHTINGS:
        raise ConfigError(f"unknown weighting '{w}' (known: {', '.join(WEIGHTINGS)})")


def load_spec(path) -> SweepSpec:
    """Read and validate a sweep spec: every problem is a one-line error naming the file and the field."""
    from ..contact.model import resolve_model_path
    from ..estimation.base import get_estimator
    from ..robot import RobotConfig

    p = Path(path)
    if not p.is_file() and not p.suffix and (SWEEP_DIR / f"{path}.yaml").is_file():
        p = SWEEP_DIR / f"{path}.yaml"  # a shipped spec by name (``example``)
    if not p.is_file():
        shipped = ", ".join(sorted(x.stem for x in SWEEP_DIR.glob("*.yaml")))
        raise ConfigError(f"{p}: no such sweep spec (shipped: {shipped})")
    try:
        raw = yaml.safe_load(p.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise ConfigError(f"{p}: cannot parse sweep spec: {str(e).splitlines()[0]}") from None
    src = str(p)
    if not isinstance(raw, dict):
        raise ConfigError(f"{src}: a sweep spec must be a mapping with the fields {', '.join(SPEC_FIELDS)}")
    _unknown(src, raw, SPEC_FIELDS)
    base_dir = p.resolve().parent
    robot = raw.get("robot", "talos")
    if not isinstance(robot, str):
        raise ConfigError(f"{src}: robot: must be a config name or path, got {robot!r}")
    if Path(robot).suffix and not Path(robot).is_absolute():
        robot = str(base_dir / robot)
    try:
        RobotConfig.load(robot)
    except ConfigError as e:
        raise ConfigError(f"{src}: robot: {e}") from None
    sims = _simulate(src, raw.get("simulate"))
    logs = [] if raw.get("logs") is None and sims else _resolve_logs(src, _str_list(src, "logs", raw.get("logs")),
                                                                       base_dir)
    estimators = _checked(src, "estimators", _str_list(src, "estimators", raw.get("estimators"), ["ekf"]), get_estimator)
    contacts = _checked(src, "contacts", _str_list(src, "contacts", raw.get("contacts"), ["lcd"]), _contact_source)
    models = [_model_path(m, base_dir) for m in _str_list(src, "models", raw.get("models"), [None], allow_none=True)]
    _checked(src, "models", models, resolve_model_path)
    weightings = _checked(src, "weightings", _str_list(src, "weightings", raw.get("weightings"), ["prob"]), _weighting)
    settings = _settings(src, raw.get("params"), base_dir, estimators)
    from .common import load_robot
    from .params import estimator_options

    rob = load_robot(robot)
    for sname, params in settings:  # values an estimator rejects (gate: 2) fail here, not in every task
        for e in estimators:
            estimator_options(params, rob, e, where=f"{src}: params: setting '{sname}'")
    name = raw.get("name", p.stem)
    return SweepSpec(path=src, name=str(name), robot=robot, logs=logs, simulate=sims, estimators=estimators,
                     contacts=contacts, models=models, weightings=weightings, settings=settings)


# ---------------------------------------------------------------- expansion and tables

@dataclass
class SweepResult(Result):
    spec: str
    name: str
    out: str
    backend: str
    logs: list
    robot: str
    n_tasks: int = 0
    n_ran: int = 0
    n_cached: int = 0
    n_failed: int = 0
    sims: list = field(default_factory=list)       # per simulation job: scenario, seed, path, status, error
    rows: list = field(default_factory=list)       # one per log x estimator x contact x model x weighting x setting
    summary_rows: list = field(default_factory=list)
    files: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    def summary(self) -> str:
        head = (f"sweep {self.name}: {len(self.rows)} runs on {len(self.logs)} log(s), {self.n_tasks} distinct "
                f"task(s): {self.n_ran} ran, {self.n_cached} from the store, {self.n_failed} failed "
                f"({self.backend} backend)")
        return "\n".join([head, "", summary_markdown(self), ""] + [f"note: {n}" for n in self.notes] + ["wrote " + ", ".join(sorted(
            Path(v).name for v in self.files.values())) + f" in {self.out}"])


def run_grid(spec: SweepSpec, out: Path, logs: list, backend, digests: Digests, progress=True,
             retry_failed=False, force=False) -> tuple[list, Outcome]:
    """Every combination of the spec on ``logs``, run (or taken from the store); returns the rows."""
    combos = []
    for log in logs:
        for e in spec.estimators:
            for c in spec.contacts:
                for m in (spec.models if c in ("lcd", "lcd-reduced") else [None]):
                    for w in spec.weightings:
                        for sname, params in spec.settings:
                            t = keyed(Task(key="", kind="run", spec={
                                "log": log, "robot": spec.robot, "estimator": e, "contact": c, "model": m,
                                "weighting": w, "params": effective_params(params, e)}, dir="",
                                label=f"{Path(log).stem} {e}/{c}/{w}/{sname}"), digests)
                            t.dir = str(out / "runs" / t.key[:20])
                            combos.append((log, sname, t))
    digests.save()
    outcome = run_tasks([t for _l, _s, t in combos], out, backend, progress=progress, desc=spec.name,
                        retry_failed=retry_failed, force=force)
    stems = _unique_stems(logs)
    rows = []
    for log, sname, t in combos:
        rec = outcome.records[t.key]
        s = t.spec
        row = {"log": log, "log_stem": stems[log], "estimator": s["estimator"], "contact": s["contact"],
               "model": s["model"], "weighting": s["weighting"], "setting": sname,
               "params": json.dumps(s["params"], sort_keys=True), "key": t.key, "dir": rec.get("dir", t.dir),
               "status": rec["status"], "error": rec.get("error"), "cached": t.key in outcome.cached,
               "warnings": rec.get("warnings", [])}
        m = rec.get("metrics")
        for key, _label, get, _d in COLUMNS:
            v = get(m) if m else None
            row[key] = float(v) if v is not None else float("nan")
        row["distance_m"] = float(m["distance_m"]) if m else float("nan")
        rows.append(row)
    return rows, outcome


def aggregate(rows: list) -> list:
    """Mean and std over logs of every metric (compare's aggregation), per estimator x contact x model x
    weighting x setting, in the order of the rows."""
    groups = {}
    for r in rows:
        groups.setdefault((r["model"], r["weighting"], r["setting"]), []).append(r)
    out = []
    for (model, weighting, setting), rs in groups.items():
        estimators = list(dict.fromkeys(r["estimator"] for r in rs))
        contacts = list(dict.fromkeys(r["contact"] for r in rs))
        out += [dict(a, model=model, weighting=weighting, setting=setting) for a in _aggregate(rs, estimators, contacts)
                if any(r["estimator"] == a["estimator"] and r["contact"] == a["contact"] for r in rs)]
    order = {k: i for i, k in enumerate(dict.fromkeys(tuple(r[k] for k in GROUP_KEYS) for r in rows))}
    return sorted(out, key=lambda a: order[tuple(a[k] for k in GROUP_KEYS)])


def summary_markdown(res: SweepResult) -> str:
    keys = [k for k, _l, _g, _d in COLUMNS]
    lines = [f"Mean ± std over {len(res.logs)} log(s)", "",
             "| estimator | contact | model | weighting | setting | " + " | ".join(lab for _k, lab, _g, _d in COLUMNS) + " |",
             "|---|---|---|---|---|" + "---:|" * len(keys)]
    for a in res.summary_rows:
        cells = [_fmt(a[f"{k}_mean"], k) if a["n_logs"] < 2 else f"{_fmt(a[f'{k}_mean'], k)} ± {_fmt(a[f'{k}_std'], k)}"
                 for k in keys]
        fail = f" ({a['n_failed']} failed)" if a["n_failed"] else ""
        lines.append(f"| {a['estimator']} | {a['contact']}{fail} | {a['model'] or '-'} | {a['weighting']} | "
                     f"{a['setting']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _rows_markdown(rows: list) -> str:
    keys = [k for k, _l, _g, _d in COLUMNS]
    lines = ["| log | estimator | contact | model | weighting | setting | " + " | ".join(lab for _k, lab, _g, _d in COLUMNS)
             + " |", "|---|---|---|---|---|---|" + "---:|" * len(keys)]
    for r in rows:
        head = f"| {r['log_stem']} | {r['estimator']} | {r['contact']} | {r['model'] or '-'} | {r['weighting']} | {r['setting']} | "
        lines.append(head + (f"error: {r['error']} |" if r["error"] else " | ".join(_fmt(r[k], k) for k in keys) + " |"))
    return "\n".join(lines)


def _csv_text(rows: list, keys: list) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    return buf.getvalue()


def write_parquet(rows: list, keys: list, path) -> bool:
    """``rows`` as a Parquet table at ``path`` (atomically); False when pyarrow is not installed."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ModuleNotFoundError:
        return False
    def kind(k):
        v = next((r[k] for r in rows if r.get(k) is not None), None)
        return pa.bool_() if isinstance(v, bool) else pa.float64() if isinstance(v, float) else pa.string()

    schema = pa.schema([(k, kind(k)) for k in keys])
    table = pa.table({k: [r.get(k) for r in rows] for k in keys}, schema=schema)
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    atomic_write_bytes(path, buf.getvalue().to_pybytes())
    return True


def write_sweep_tables(res: SweepResult, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    files = {"markdown": str(out / "sweep.md"), "csv": str(out / "sweep.csv"),
             "summary_csv": str(out / "sweep_summary.csv"), "json": str(out / "compare.json")}
    if write_parquet(res.rows, ROW_KEYS, out / "sweep.parquet"):
        files["parquet"] = str(out / "sweep.parquet")
    else:
        res.notes.append("pyarrow is not installed: no sweep.parquet (pip install pyarrow); sweep.csv has the same rows")
    atomic_write_text(files["csv"], _csv_text(res.rows, ROW_KEYS))
    skeys = list(GROUP_KEYS) + ["n_logs", "n_failed"] + [f"{k}_{s}" for k, _l, _g, _d in COLUMNS for s in ("mean", "std")]
    atomic_write_text(files["summary_csv"], _csv_text(res.summary_rows, skeys))
    atomic_write_text(files["markdown"], f"# sweep {res.name}\n\n" + summary_markdown(res) + "\n\nPer log:\n\n"
                      + _rows_markdown(res.rows) + "\n")
    res.files = files
    # the manifest serow-lcd plot reads (the fields of a compare.json)
    # (listing only the logs with a finished run: plot reads each listed log)
    ok_logs = [p for p in res.logs if any(r["log"] == p and r["error"] is None for r in res.rows)]
    manifest = dict(res.to_dict(), logs=ok_logs, estimators=sorted({r["estimator"] for r in res.rows}),
                    contacts=sorted({r["contact"] for r in res.rows}),
                    weighting=res.rows[0]["weighting"] if res.rows else "prob",
                    model=next((r["model"] for r in res.rows if r["model"]), None), kind="sweep")
    atomic_write_text(files["json"], json.dumps(manifest, indent=2, default=str) + "\n")
    return files


def sweep(spec, out, backend: str = "local", address: str | None = None, workers: int | None = None,
          progress: bool = True, retry_failed: bool = False, force: bool = False) -> SweepResult:
    """Run a sweep spec (a path or a :class:`SweepSpec`) into ``out``: first its simulation jobs, then every
    run, each taken from the store in ``out`` when it is there (module docstring). ``backend``: ``local``,
    ``ray``, or a back-end object (:func:`serow_lcd.pipeline.engine.make_backend`; left open)."""
    spec = spec if isinstance(spec, SweepSpec) else load_spec(spec)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    digests = Digests(out)
    be = make_backend(backend, workers, address) if isinstance(backend, str) else backend
    try:
        sims = []
        logs = list(spec.logs)
        if spec.simulate:
            tasks = []
            for j in spec.simulate:
                stem = f"{Path(j['scenario']).stem}-seed{j['seed']}-{j['duration_s']:g}s"
                tasks.append(keyed(Task(key="", kind="simulate", spec=dict(j, robot=spec.robot),
                                        dir=str(out / "sims" / f"{stem}.bag"), label=f"simulate {stem}"), digests))
            done = run_tasks(tasks, out, be, progress=progress, desc=f"{spec.name}: simulate",
                             retry_failed=retry_failed, force=force)
            for t in tasks:
                rec = done.records[t.key]
                sims.append(dict(t.spec, path=t.dir, status=rec["status"], error=rec.get("error"),
                                 warnings=rec.get("warnings", []), cached=t.key in done.cached))
                if rec["status"] == "done" and t.dir not in logs:
                    logs.append(t.dir)
        if not logs:
            raise ConfigError(f"{spec.path}: no log to run on (every simulation failed)")
        rows, outcome = run_grid(spec, out, logs, be, digests, progress, retry_failed, force)
    finally:
        if be is not backend:
            be.close()
    res = SweepResult(spec=spec.path, name=spec.name, out=str(out), backend=be.name, logs=logs, robot=spec.robot,
                      n_tasks=len(outcome.records), n_ran=len(outcome.ran), n_cached=len(outcome.cached),
                      n_failed=sum(1 for r in outcome.records.values() if r["status"] == "failed"), sims=sims,
                      rows=rows, summary_rows=aggregate(rows))
    res.files = write_sweep_tables(res, out)
    return res
