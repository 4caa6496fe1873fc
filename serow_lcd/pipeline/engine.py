"""The execution engine of ``sweep``, ``compare`` and ``tune``: tasks keyed by their content, a result store
that is the cache, and two back ends (a local process pool, Ray).

A :class:`Task` is one run (a log x estimator x contact source x model x weighting x parameter set, through
:func:`serow_lcd.pipeline.run.run`) or one simulation (scenario x seed x duration, through
:func:`serow_lcd.sim.api.simulate`). Its key is the SHA-256 of what decides its outcome: the content of the log
file (``run``) or of the scenario file (``simulate``), the robot config with the URDF and SRDF it names, the
LCD model files (contact sources ``lcd``, ``lcd-reduced``), the parameters the estimator uses, the seed, and
the package version. Each finished task leaves a record ``DIR/store/<key>.json`` (written atomically, after
its outputs): a task whose record says ``done`` and whose outputs are still there is never run again; a
``failed`` record keeps its one-line error (re-run with ``retry_failed``). A sweep killed half way therefore
resumes where it stopped, and an edited log, config, model or parameter makes a new key.

Back ends (the same task function, so the same numbers):

* ``local``: worker processes (``forkserver``, one compute thread each); the tasks of one log go to the same worker in chunks, and each
  worker keeps the last parsed log, so a log is read once per worker (once in all when there are at least as
  many logs as workers);
* ``ray``: ``ray.init()`` on this machine (every Ray server on the loopback interface only, no dashboard) or
  an existing cluster (``address``); each log is read once, on the driver's node, ``ray.put`` into the
  object store and shared by the runs on every node; outputs come back to the driver as bytes, so the nodes
  need no shared file system (they need serow-lcd installed).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import ConfigError, SerowError
from ..results import atomic_write_bytes, atomic_write_text

STORE = "store"
TASK_FILE = "task.json"   # in a run's output directory: its key (the check that the outputs are its own)
BACKENDS = ("local", "ray")
CACHE_ENV = "SEROW_LCD_CACHE"  # compare's store (cache_dir)


def cache_dir() -> Path:
    """The persistent store of ``compare`` (its records and run folders): ``$SEROW_LCD_CACHE``, else
    ``$XDG_CACHE_HOME/serow-lcd/runs``, else ``~/.cache/serow-lcd/runs``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path("~/.cache").expanduser())
    return Path(base).expanduser() / "serow-lcd" / "runs"


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("serow-lcd")
    except PackageNotFoundError:
        return "unknown"


def one_line(e: BaseException) -> str:
    """An exception as the one-line error a record keeps."""
    if isinstance(e, SerowError):
        return str(e)
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0] if text else 'no message'}"


def _canonical(obj) -> str:
    def norm(x):
        if isinstance(x, float) and math.isfinite(x) and x == int(x) and abs(x) < 2 ** 53:
            return int(x)  # 3 and 3.0 are the same parameter value
        if isinstance(x, dict):
            return {str(k): norm(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [norm(v) for v in x]
        return x

    return json.dumps(norm(obj), sort_keys=True, separators=(",", ":"), default=str)


def task_key(parts: dict) -> str:
    """The SHA-256 (hex) of ``parts`` (a JSON-able mapping) in canonical form, with the package version."""
    return hashlib.sha256(_canonical(dict(parts, version=package_version())).encode()).hexdigest()


class Digests:
    """SHA-256 of file contents, remembered in ``DIR/store/_digests.json`` by (path, size, mtime) so that
    a sweep over hours of logs hashes each file once."""

    def __init__(self, root=None):
        self.path = None if root is None else Path(root) / STORE / "_digests.json"
        self.memo = {}
        if self.path is not None and self.path.is_file():
            try:
                self.memo = json.loads(self.path.read_text())
            except ValueError:
                self.memo = {}
        self._dirty = False
        self._robots = {}

    def file(self, path) -> str:
        p = Path(path).resolve()
        if p.is_dir():  # a ROS2 bag directory: every file in it, by relative name
            h = hashlib.sha256()
            for f in sorted(x for x in p.rglob("*") if x.is_file()):
                h.update(str(f.relative_to(p)).encode() + b"\0" + self.file(f).encode())
            return h.hexdigest()
        try:
            st = p.stat()
        except OSError as e:
            raise ConfigError(f"{path}: cannot read: {e.strerror}") from None
        stamp = [st.st_size, st.st_mtime_ns]
        hit = self.memo.get(str(p))
        if hit and hit[:2] == stamp:
            return hit[2]
        h = hashlib.sha256()
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        self.memo[str(p)] = stamp + [h.hexdigest()]
        self._dirty = True
        return h.hexdigest()

    def robot(self, robot) -> str:
        """The robot config file with the URDF and SRDF it names."""
        from ..robot import RobotConfig

        cfg = RobotConfig.load(robot) if not hasattr(robot, "source") else robot
        files = [cfg.source, cfg.resolve(cfg.urdf)] + ([cfg.resolve(cfg.srdf)] if cfg.srdf else [])
        return hashlib.sha256("".join(self.file(f) for f in files).encode()).hexdigest()

    def robot_cached(self, robot) -> str:
        """:meth:`robot` of a config name or path, parsed once per Digests."""
        key = str(robot)
        if key not in self._robots:
            self._robots[key] = self.robot(robot)
        return self._robots[key]

    def contact_model(self, contact: str, model) -> str | None:
        """The LCD model files (metadata and weights) of ``lcd`` / ``lcd-reduced``; None for other sources."""
        if contact not in ("lcd", "lcd-reduced"):
            return None
        from ..contact.lcd import DEFAULT_REDUCED_MODEL
        from ..contact.model import DEFAULT_MODEL, resolve_model_path

        meta = resolve_model_path(model or (DEFAULT_REDUCED_MODEL if contact == "lcd-reduced" else DEFAULT_MODEL))
        files = [meta] + ([meta.with_suffix(".npz")] if meta.with_suffix(".npz").is_file() else [])
        return hashlib.sha256("".join(self.file(f) for f in files).encode()).hexdigest()

    def scenario(self, scenario) -> str:
        from ..sim.scenario import SCENARIO_DIR

        p = Path(str(scenario))
        if p.suffix not in (".yaml", ".yml"):
            p = SCENARIO_DIR / f"{scenario}.yaml"
        return self.file(p)

    def save(self) -> None:
        if self.path is not None and self._dirty:
            atomic_write_text(self.path, json.dumps(self.memo) + "\n")
            self._dirty = False


@dataclass
class Task:
    """One unit of work. ``kind`` ``run``: ``spec`` has ``log`` (path), ``robot``, ``estimator``, ``contact``,
    ``model``, ``weighting``, ``params`` (the values the estimator uses) and ``dir`` is its output directory;
    ``simulate``: ``spec`` has ``scenario``, ``duration_s``, ``seed``, ``robot`` and ``dir`` is the bag path.
    ``group``: tasks on the same log share it (the log is read once per worker or node)."""

    key: str
    kind: str
    spec: dict
    dir: str
    label: str
    group: str = ""


def keyed(t: Task, digests: Digests) -> Task:
    """``t`` with its key (from :meth:`Digests` of its inputs) and group set."""
    s = t.spec
    if t.kind == "run":
        log_digest = digests.file(s["log"])
        t.group = log_digest
        t.key = task_key({"kind": "run", "log": log_digest, "robot": digests.robot_cached(s["robot"]),
                          "estimator": s["estimator"], "contact": s["contact"], "weighting": s["weighting"],
                          "model": digests.contact_model(s["contact"], s.get("model")),
                          "params": s.get("params") or {}})
    elif t.kind == "simulate":
        t.group = ""
        from ..sim.api import CONTROL_RATE_HZ

        t.key = task_key({"kind": "simulate", "scenario": digests.scenario(s["scenario"]),
                          "duration_s": float(s["duration_s"]), "seed": int(s["seed"]),
                          "robot": digests.robot_cached(s["robot"]), "control_rate_hz": CONTROL_RATE_HZ})
    else:
        raise ValueError(f"unknown task kind {t.kind!r}")
    return t


# ---------------------------------------------------------------- the task function (runs in a worker)

def execute(task: dict, log=None, out_dir=None) -> dict:
    """Run one task (a :class:`Task` as a dict) and return its record: ``status`` (``done`` or ``failed``),
    ``error`` (one line), ``metrics``, ``warnings``, ``info``, ``elapsed_s``. Outputs go to ``out_dir``
    (default the task's ``dir``). Never raises for a failure of the task itself."""
    t0 = time.perf_counter()
    rec = {"key": task["key"], "kind": task["kind"], "label": task["label"], "status": "failed", "error": None,
           "metrics": None, "warnings": [], "info": {}}
    s = task["spec"]
    try:
        if task["kind"] == "run":
            from .run import load_log, run

            out = Path(out_dir or task["dir"])
            if log is None:
                log = load_log(s["log"], s["robot"])[0]
            # require_metrics: a log with nothing to score against fails before any estimation, naming why
            res = run(log, estimator=s["estimator"], contact=s["contact"], weighting=s["weighting"], out=out,
                      robot=s["robot"], model=s.get("model"), params=s.get("params") or None,
                      require_metrics=True)
            rec["warnings"] = list(res.warnings)
            rec["info"] = {"duration_s": res.duration_s, "n_poses": res.n_poses, "timings_s": res.timings_s}
            if res.metrics is None:
                rec["error"] = f"{s['log']}: no mocap or ground truth to score against"
            else:
                rec["metrics"] = res.metrics
                rec["status"] = "done"
            atomic_write_text(out / TASK_FILE, json.dumps({"key": task["key"], "spec": s}, indent=1) + "\n")
        else:
            from ..sim.api import simulate

            res = simulate(s["scenario"], float(s["duration_s"]), int(s["seed"]), out=out_dir or task["dir"],
                           progress=False, robot=s["robot"])
            rec["info"] = {"duration_s": res.duration_s, "distance_m": res.distance_m, "fell": res.fell,
                           "fell_at_s": res.fell_at_s, "label_shares": res.label_shares}
            if res.fell:
                rec["warnings"].append(f"{task['label']}: the robot fell at {res.fell_at_s:.2f} s; the log ends there")
            rec["status"] = "done"
    except Exception as e:  # noqa: BLE001 - a failed task is recorded, the others go on
        rec["error"] = one_line(e)
    rec["elapsed_s"] = time.perf_counter() - t0
    return rec


def _files_bytes(d: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()} if d.is_dir() else {}


def execute_detached(task: dict, log=None) -> dict:
    """:func:`execute` into a temporary directory; the record carries the outputs as ``files`` {name: bytes}
    (for nodes that do not share the driver's file system)."""
    tmp = Path(tempfile.mkdtemp(prefix="serow-task-"))
    try:
        if task["kind"] == "run":
            rec = execute(task, log=log, out_dir=tmp)
            rec["files"] = _files_bytes(tmp)
        else:
            bag = tmp / Path(task["dir"]).name
            rec = execute(task, out_dir=bag)
            rec["files"] = _files_bytes(bag) if bag.is_dir() else ({bag.name: bag.read_bytes()} if bag.is_file() else {})
        return rec
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ---------------------------------------------------------------- the store

class Store:
    """Records of finished tasks in ``DIR/store/<key>.json``."""

    def __init__(self, root):
        self.root = Path(root)
        self.dir = self.root / STORE

    def get(self, key: str) -> dict | None:
        p = self.dir / f"{key}.json"
        try:
            return json.loads(p.read_text())
        except (OSError, ValueError):
            return None

    def put(self, rec: dict) -> None:
        atomic_write_text(self.dir / f"{rec['key']}.json", json.dumps(rec, indent=1, default=str) + "\n")

    def usable(self, task: Task, retry_failed: bool = False) -> dict | None:
        """The record of ``task`` if it counts as finished: ``done`` with its outputs present (and their
        ``task.json`` naming this key), or ``failed`` unless ``retry_failed``."""
        rec = self.get(task.key)
        if rec is None:
            return None
        if rec.get("status") == "failed":
            return None if retry_failed else rec
        if task.kind == "run":
            try:
                mark = json.loads((Path(task.dir) / TASK_FILE).read_text())
            except (OSError, ValueError):
                return None
            return rec if mark.get("key") == task.key and (Path(task.dir) / "trajectory.tum").is_file() else None
        return rec if Path(task.dir).exists() else None


def write_files(dest, files: dict, kind: str) -> None:
    """Outputs that came back as bytes: into the run directory ``dest`` (``task.json`` last), or the bag
    ``dest`` of a simulation (a file, or a ROS2 directory)."""
    dest = Path(dest)
    if kind == "run":
        for name in sorted(files, key=lambda n: n == TASK_FILE):
            atomic_write_bytes(dest / name, files[name])
    elif len(files) == 1 and dest.name in files:
        atomic_write_bytes(dest, files[dest.name])
    else:
        for name, data in files.items():
            atomic_write_bytes(dest / name, data)


# ---------------------------------------------------------------- progress

class Progress:
    """One bar for a sweep: done, running, failed, cached; a line per failure."""

    def __init__(self, total: int, desc: str, enabled: bool):
        from tqdm import tqdm

        self.enabled = enabled
        self.bar = tqdm(total=total, desc=desc, unit="task", disable=not enabled, dynamic_ncols=True)
        self.n = {"done": 0, "running": 0, "failed": 0, "cached": 0}
        self._show()

    def _show(self) -> None:
        self.bar.set_postfix_str(", ".join(f"{k} {v}" for k, v in self.n.items()), refresh=True)

    def cached(self, k: int) -> None:
        if k:
            self.n["cached"] += k
            self.bar.update(k)
            self._show()

    def start(self) -> None:
        self.n["running"] += 1
        self._show()

    def finish(self, rec: dict, was_running: bool = True) -> None:
        if was_running:
            self.n["running"] = max(0, self.n["running"] - 1)
        self.n["failed" if rec["status"] == "failed" else "done"] += 1
        if rec["status"] == "failed":
            self.bar.write(f"failed: {rec['label']}: {rec['error']}")
        self.bar.update(1)
        self._show()

    def close(self) -> None:
        self.bar.close()


# ---------------------------------------------------------------- back ends

def _chunks(tasks: list, workers: int) -> list:
    """The tasks in chunks of one log each: a log's runs stay together (one read), but no chunk holds more
    than half a worker's share, so that the workers finish together."""
    groups = {}
    for t in tasks:
        groups.setdefault(t.group or t.key, []).append(t)
    cap = max(1, math.ceil(len(tasks) / (2 * workers)))
    out = []
    for g in sorted(groups.values(), key=len, reverse=True):
        size = math.ceil(len(g) / math.ceil(len(g) / cap))
        out += [g[i:i + size] for i in range(0, len(g), size)]
    return out


_QUEUE = None
_LOG_CACHE: dict = {}
_PRELOAD = ["serow_lcd.pipeline.run", "serow_lcd.estimation.ekf", "serow_lcd.estimation.graph"]
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _init_worker(queue) -> None:
    global _QUEUE
    _QUEUE = queue
    _one_thread()


def _one_thread() -> None:
    """One compute thread in a worker (torch only where something imported it: the runs do not need it)."""
    import sys

    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _worker_log(task: dict):
    """The task's log from this worker's cache (the last one read), or None to let the task read it."""
    if task["kind"] != "run":
        return None
    g = task["group"]
    if g not in _LOG_CACHE:
        from .run import load_log

        _LOG_CACHE.clear()
        try:
            _LOG_CACHE[g] = load_log(task["spec"]["log"], task["spec"]["robot"])[0]
        except Exception:  # noqa: BLE001 - each task then records the read error itself
            return None
    return _LOG_CACHE[g]


def _run_chunk(tasks: list) -> list:
    out = []
    for task in tasks:
        if _QUEUE is not None:
            _QUEUE.put(("start", task["key"]))
        rec = execute(task, log=_worker_log(task))
        if _QUEUE is not None:
            _QUEUE.put(("done", task["key"], rec))
        out.append(rec)
    return out


class LocalBackend:
    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = max(1, int(workers or os.cpu_count() or 1))

    def run(self, tasks: list, on_start, on_done) -> None:
        """Run ``tasks``; ``on_start(key)`` when one starts, ``on_done(key, record)`` when it ends."""
        if self.workers == 1 or len(tasks) == 1:
            try:
                for t in tasks:
                    on_start(t.key)
                    d = asdict(t)
                    on_done(t.key, execute(d, log=_worker_log(d)))
            finally:
                _LOG_CACHE.clear()
            return
        import multiprocessing as mp

        # forkserver: workers fork from a clean server that has imported the pipeline once (no threads of
        # this process inherited, no import per worker); spawn where there is no fork
        method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(method)
        if method == "forkserver":
            ctx.set_forkserver_preload(_PRELOAD)
        remaining = {t.key: t for t in tasks}
        # one thread per worker (BLAS, OpenMP): workers x threads must not oversubscribe the cores
        saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        for k in _THREAD_VARS:
            os.environ.setdefault(k, "1")
        try:
            self._rounds(ctx, remaining, on_start, on_done)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def _rounds(self, ctx, remaining: dict, on_start, on_done) -> None:
        import queue as queue_mod
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures.process import BrokenProcessPool

        while remaining:
            started = set()
            q = ctx.Queue()
            chunks = _chunks(list(remaining.values()), self.workers)
            broken = None

            def handle(ev, started=started):
                if ev[0] == "start" and ev[1] in remaining:
                    started.add(ev[1])
                    on_start(ev[1])
                elif ev[0] == "done" and ev[1] in remaining:
                    remaining.pop(ev[1])
                    on_done(ev[1], ev[2])

            with ProcessPoolExecutor(max_workers=min(self.workers, len(chunks)), mp_context=ctx,
                                     initializer=_init_worker, initargs=(q,)) as ex:
                futs = [ex.submit(_run_chunk, [asdict(t) for t in c]) for c in chunks]
                try:
                    while True:
                        try:
                            handle(q.get(timeout=0.2))
                            continue
                        except queue_mod.Empty:
                            pass
                        if all(f.done() for f in futs):
                            break
                except BaseException:
                    for f in futs:
                        f.cancel()
                    raise
                for f in futs:  # the authoritative results (a queue message may still be in flight)
                    try:
                        for rec in f.result():
                            if rec["key"] in remaining:
                                if rec["key"] not in started:
                                    on_start(rec["key"])
                                handle(("done", rec["key"], rec))
                    except BrokenProcessPool as e:
                        broken = e
            if broken is not None:
                # a worker died (a crash in native code): the tasks it was running fail, the rest go on
                for key in [k for k in started if k in remaining]:
                    t = remaining.pop(key)
                    on_done(key, {"key": key, "kind": t.kind, "label": t.label, "status": "failed",
                                  "error": f"worker process died ({broken})", "metrics": None, "warnings": [],
                                  "info": {}})
            elif remaining:
                raise RuntimeError(f"{len(remaining)} task(s) neither finished nor failed")

    def close(self) -> None:
        pass


def make_backend(name: str = "local", workers: int | None = None, address: str | None = None):
    if name == "local":
        if address:
            raise ConfigError("--address applies to --backend ray")
        return LocalBackend(workers)
    if name == "ray":
        from .ray_backend import RayBackend

        return RayBackend(workers, address)
    raise ConfigError(f"unknown backend '{name}' (known: {', '.join(BACKENDS)})")


# ---------------------------------------------------------------- the loop

@dataclass
class Outcome:
    """Records by key of every task asked for, and which came from the store."""

    records: dict = field(default_factory=dict)
    cached: set = field(default_factory=set)
    ran: list = field(default_factory=list)


def run_tasks(tasks: list, root, backend=None, progress: bool = True, desc: str = "sweep",
              retry_failed: bool = False, force: bool = False) -> Outcome:
    """Run the ``tasks`` (keys set, see :func:`keyed`) that the store in ``root`` does not hold yet, on
    ``backend`` (default: local, one worker per core), recording each as it ends. Tasks with the same key
    run once. ``force``: ignore the store."""
    store = Store(root)
    backend = backend or LocalBackend()
    out = Outcome()
    todo, seen = [], set()
    for t in tasks:
        if t.key in seen:
            continue
        seen.add(t.key)
        rec = None if force else store.usable(t, retry_failed)
        if rec is not None:
            out.records[t.key] = rec
            out.cached.add(t.key)
        else:
            todo.append(t)
    bar = Progress(len(seen), desc, progress)
    bar.cached(len(out.cached))
    by_key = {t.key: t for t in todo}
    running = set()

    def on_start(key):
        running.add(key)
        bar.start()

    def on_done(key, rec):
        files = rec.pop("files", None)
        t = by_key[key]
        if files:
            write_files(t.dir, files, t.kind)
        rec = dict(rec, dir=t.dir, spec=t.spec, version=package_version(),
                   finished_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        store.put(rec)
        out.records[key] = rec
        out.ran.append(key)
        bar.finish(rec, key in running)
        running.discard(key)

    try:
        if todo:
            backend.run(todo, on_start, on_done)
    finally:
        bar.close()
    return out
