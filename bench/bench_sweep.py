"""Sweep throughput, caching, resuming and back ends, on simulated TALOS walks (issue #16).

    PYTHONPATH=. python bench/bench_sweep.py [--out DIR] [--logs 6] [--duration 10] [--workers 2]
                                             [--before 63306b6] [--no-ray] [--repeat N] [--skip-full]
                                             [--skip-scaling]

1. A sweep spec simulates ``--logs`` walks (mixed friction, seeds 1..N, ``--duration`` s) and runs
   logs x {ekf, graph} x {lcd, schmitt, threshold, truth} x 3 parameter settings on the local back end. It is
   killed (SIGKILL, the sweep and its workers) when half the runs are recorded, then resumed: the records made
   before the kill must come back untouched, and the resumed sweep must run only the rest.
2. The same grid on Ray (started here, loopback only): the same tasks, and the same metrics as the local table
   (the EKF bit for bit; the graph smoother differs from run to run in the last bits by itself, so the bench
   prints that spread too; the measured real-time factor aside).
3. Today's ``compare`` (``--before``, exported with ``git archive``) against the new one on the same grid
   (logs x estimators x contacts, default settings), the new one with an empty store (``--cache``, cold) and
   then the same call again (warm), each in a fresh process with ``--jobs`` workers; wall and CPU time.
4. Scaling from 1 to ``--workers`` workers, local and Ray, on the compare grid (default settings).

Every command runs in its own process (``python -m serow_lcd``), so start-up costs count alike. Prints Markdown
tables and the load average (the machine may be shared: compare rows of the same run only).
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
ESTIMATORS = ["ekf", "graph"]
CONTACTS = ["lcd", "schmitt", "threshold", "truth"]
SETTINGS = [{"name": "default"}, {"name": "stiff", "contact_position_rw_m_sqrt_s": 0.002},
            {"name": "loose", "contact_position_rw_m_sqrt_s": 0.008, "p_min": 0.01}]
METRICS = ["ate_initial_m", "x_rmse_m", "y_rmse_m", "z_rmse_m", "roll_rmse_deg", "pitch_rmse_deg", "yaw_rmse_deg",
           "ate_se3_m", "rpe_1s_m", "drift_pct", "distance_m"]


def _cli(args, pythonpath=ROOT, **kw):
    env = dict(os.environ, PYTHONPATH=str(pythonpath), MPLBACKEND="Agg")
    # run from the tree itself: ``python -m`` puts the working directory first on sys.path
    return subprocess.Popen([sys.executable, "-m", "serow_lcd", *map(str, args)], env=env, cwd=str(pythonpath), **kw)


def _subreaper() -> bool:
    """Make this process the reaper of its orphaned descendants (Linux ``PR_SET_CHILD_SUBREAPER``), so that
    the CPU of every process a command starts (a forkserver and its workers, Ray's) reaches this process's
    ``RUSAGE_CHILDREN`` once they end; False where that is not available."""
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _reap(timeout_s: float = 30.0) -> None:
    """Wait for the orphaned descendants of the last command (they end when its main process has ended)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            if time.monotonic() > deadline:
                return
            time.sleep(0.05)


def _timed_cpu(args, pythonpath=ROOT) -> tuple:
    """``(wall s, CPU s)`` of one command: the CPU (user + system) of its process and of every process it
    started, once all have ended (see :func:`_subreaper`)."""
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = _cli(args, pythonpath, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _, err = p.communicate()
    if p.returncode:
        raise SystemExit(f"failed ({p.returncode}): serow-lcd {' '.join(map(str, args))}\n{err[-2000:]}")
    wall = time.perf_counter() - t
    _reap()
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)


def _timed(args, pythonpath=ROOT) -> float:
    return _timed_cpu(args, pythonpath)[0]


def _records(out: Path, kind="run") -> dict:
    recs = {}
    for p in (out / "store").glob("*.json"):
        if p.name.startswith("_"):
            continue
        try:
            text = p.read_text()
            if json.loads(text).get("kind") == kind:
                recs[p.name] = text
        except (OSError, ValueError):
            pass
    return recs


def _table(out: Path) -> list:
    with open(out / "sweep.csv") as f:
        return list(csv.DictReader(f))


def _spec(path: Path, **fields) -> Path:
    doc = {"estimators": ESTIMATORS, "contacts": CONTACTS, "params": {"list": SETTINGS}}
    doc.update(fields)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _agreement(a: list, b: list) -> str:
    """Rows of two tables (in the same order) bit-identical per estimator, and the largest relative difference
    of any metric: ``ekf 72/72, graph 66/72 | 8.8e-13``."""
    exact = {e: sum(1 for ra, rb in zip(a, b) if ra["estimator"] == e and [ra[k] for k in METRICS] == [rb[k] for k in METRICS])
             for e in ESTIMATORS}
    rel = max(abs(float(ra[k]) - float(rb[k])) / max(abs(float(ra[k])), 1e-300) for ra, rb in zip(a, b) for k in METRICS)
    return ", ".join(f"{e} {exact[e]}/{sum(r['estimator'] == e for r in a)}" for e in ESTIMATORS) + f" | {rel:.1e}"


def _graph_noise(log_path) -> str:
    """The graph smoother's own run-to-run spread (the same log and settings three times in one process)."""
    from serow_lcd.pipeline.run import load_log, run

    log, _ = load_log(log_path, "talos")
    xs = [run(log, estimator="graph", contact="threshold", params={"contact_position_rw_m_sqrt_s": 0.002})
          .metrics["position_rmse_m"]["x"] for _ in range(5)]
    return f"x RMSE {', '.join(repr(x) for x in xs)} (max relative spread {(max(xs) - min(xs)) / max(xs):.1e})"


def _load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench_sweep")
    ap.add_argument("--logs", type=int, default=6)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--before", default="63306b6", help="the revision whose compare is 'today's'")
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--repeat", type=int, default=1, help="rounds of sections 3 and 4 (alternating the order)")
    ap.add_argument("--skip-full", action="store_true",
                    help="skip sections 1 and 2 (the logs of an earlier run in --out are used)")
    ap.add_argument("--skip-scaling", action="store_true", help="skip section 4 (the scaling)")
    args = ap.parse_args()
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    W = args.workers
    print(f"load average at start (1/5/15 min): {_load()}; {os.cpu_count()} CPUs; workers {W}\n")
    cpu_ok = _subreaper()
    if not cpu_ok:
        print("note: no PR_SET_CHILD_SUBREAPER here: the CPU columns miss the worker processes\n")

    local = out / "local"
    if args.skip_full:
        sims = sorted((local / "sims").glob("*.bag"))
        if not sims:
            raise SystemExit(f"--skip-full: no simulated logs in {local / 'sims'}")
    else:
        # ---- 1. the full sweep, local, killed half way and resumed
        spec = _spec(out / "full.yaml", name="full",
                     simulate={"scenarios": ["mixed-friction"], "seeds": list(range(1, args.logs + 1)),
                               "duration_s": args.duration})
        n_runs = args.logs * len(ESTIMATORS) * len(CONTACTS) * len(SETTINGS)
        t0 = time.perf_counter()
        proc = _cli(["sweep", spec, "--out", local, "--workers", W, "--no-progress"], start_new_session=True,
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while proc.poll() is None and len(_records(local)) < n_runs // 2:
            time.sleep(0.2)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        t_first = time.perf_counter() - t0
        before = _records(local)
        sims = sorted((local / "sims").glob("*.bag"))
        t_resume = _timed(["sweep", spec, "--out", local, "--workers", W, "--no-progress"])
        after = _records(local)
        untouched = all(after.get(k) == v for k, v in before.items())
        res_rows = _table(local)
        rerun = len(after) - len(before)
        print("## Full sweep, local back end, killed half way and resumed\n")
        print("| grid | runs | recorded before the kill | run by the resume | records untouched | first part [s] | "
              "resume [s] | resume tasks/min |")
        print("|---|---:|---:|---:|---|---:|---:|---:|")
        print(f"| {len(sims)} logs x {len(ESTIMATORS)} est x {len(CONTACTS)} contacts x {len(SETTINGS)} settings | "
              f"{len(res_rows)} | {len(before)} | {rerun} | {'yes' if untouched else 'NO'} | {t_first:.0f} | "
              f"{t_resume:.0f} | {60 * rerun / t_resume:.1f} |\n")

        # ---- 2. the same grid on Ray
        if not args.no_ray:
            ray_out = out / "ray"
            spec_ray = _spec(out / "full_ray.yaml", name="full", logs=[str(p) for p in sims])
            t_ray = _timed(["sweep", spec_ray, "--out", ray_out, "--backend", "ray", "--workers", W, "--no-progress"])
            a, b = _table(local), _table(ray_out)
            same_keys = len(a) == len(b) and all(ra["key"] == rb["key"] for ra, rb in zip(a, b))
            print("## The same grid on Ray (local cluster)\n")
            print("| back end | runs | wall [s] | tasks/min | same tasks | rows bit-identical to local | "
                  "max relative difference |")
            print("|---|---:|---:|---:|---|---|---:|")
            print(f"| ray | {len(b)} | {t_ray:.0f} | {60 * len(b) / t_ray:.1f} | {'yes' if same_keys else 'NO'} | "
                  f"{_agreement(a, b)} |\n")
            print(f"graph run-to-run noise, one process, the same inputs, 5 runs: {_graph_noise(sims[0])}\n")


    # ---- 3. today's compare against the new one
    old = Path(tempfile.mkdtemp(prefix="serow-before-"))
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", args.before], capture_output=True,
                          check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(arch)) as tf:
        tf.extractall(old, filter="data")
    for tree, name in ((old, "old"), (ROOT, "new")):  # numba compiles each tree's kernels once: not in the rounds
        shutil.rmtree(out / f"warmup_{name}", ignore_errors=True)
        _timed(["run", sims[0], "--estimator", "ekf", "--contact", "lcd", "--out", out / f"warmup_{name}"], tree)
    cmp_args = [*sims, "--estimators", ",".join(ESTIMATORS), "--contacts", ",".join(CONTACTS), "--jobs", W]
    n_cmp = len(sims) * len(ESTIMATORS) * len(CONTACTS)
    rounds = []
    for r in range(args.repeat):  # alternating which goes first, each into a fresh directory (and store)
        order = ["old", "new"] if r % 2 == 0 else ["new", "old"]
        t = {}
        for k in order:
            shutil.rmtree(out / f"cmp_{k}_{r}", ignore_errors=True)
            shutil.rmtree(out / f"cache_{r}", ignore_errors=True)  # cold: the new compare's store is empty
            extra = [] if k == "old" else ["--cache", out / f"cache_{r}"]
            t[k] = _timed_cpu(["compare", *cmp_args, *extra, "--out", out / f"cmp_{k}_{r}"],
                              pythonpath=old if k == "old" else ROOT)
        rounds.append((t["old"], t["new"], _load()))
    warm = _timed_cpu(["compare", *cmp_args, "--cache", out / "cache_0", "--out", out / "cmp_new_0"])
    with open(out / "cmp_old_0" / "compare.csv") as f1, open(out / "cmp_new_0" / "compare.csv") as f2:
        ra, rb = list(csv.DictReader(f1)), list(csv.DictReader(f2))
    print(f"## compare, today's ({args.before}) against the new one ({n_cmp} runs, --jobs {W})\n")
    print("CPU: of the command and every process it started (user + system), the figure to read on a loaded "
          "machine.\n")
    print(f"| round | {args.before} wall [s] | CPU [s] | tasks/min (wall) | new, cold store, wall [s] | CPU [s] | "
          "tasks/min (wall) | speed-up, wall | speed-up, CPU | load 1 min |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r, ((w_old, c_old), (w_new, c_new), load) in enumerate(rounds):
        print(f"| {r + 1} | {w_old:.0f} | {c_old:.0f} | {60 * n_cmp / w_old:.1f} | {w_new:.0f} | {c_new:.0f} | "
              f"{60 * n_cmp / w_new:.1f} | {w_old / w_new:.2f} | {c_old / c_new:.2f} | {load.split(' / ')[0]} |")
    print(f"\nnew, warm store (the same call again, nothing runs): {warm[0]:.1f} s wall, {warm[1]:.1f} s CPU, "
          f"{60 * n_cmp / warm[0]:.0f} tasks/min")
    print("\n| compare.csv, old against new | rows bit-identical | max relative difference |\n|---|---|---:|")
    print(f"| {len(ra)} / {len(rb)} rows | {_agreement(ra, rb)} |\n")

    # ---- 4. scaling
    if args.skip_scaling:
        print(f"load average at the end (1/5/15 min): {_load()}")
        return
    spec_s = _spec(out / "scaling.yaml", name="scaling", logs=[str(p) for p in sims], params=None)
    n_s = len(sims) * len(ESTIMATORS) * len(CONTACTS)
    print(f"## Scaling, {n_s} runs ({len(sims)} logs x {len(ESTIMATORS)} estimators x {len(CONTACTS)} contacts)\n")
    print("CPU: local only (Ray's worker processes are not counted).\n")
    print("| round | back end | workers | wall [s] | CPU [s] | tasks/min (wall) | speed-up over 1 worker | load 1 min |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in range(args.repeat):
        for backend in ["local"] + ([] if args.no_ray else ["ray"]):
            t = {}
            for w in ((1, W) if r % 2 == 0 else (W, 1)):
                t[w] = _timed_cpu(["sweep", spec_s, "--out", out / f"scale_{backend}_{w}", "--backend", backend,
                                   "--workers", w, "--no-progress", "--force"])
            for w in (1, W):
                cpu = f"{t[w][1]:.0f}" if backend == "local" else "-"  # Ray's worker processes escape the count
                print(f"| {r + 1} | {backend} | {w} | {t[w][0]:.0f} | {cpu} | {60 * n_s / t[w][0]:.1f} | "
                      f"{t[1][0] / t[w][0]:.2f} | {_load().split(' / ')[0]} |")
    print(f"\nload average at the end (1/5/15 min): {_load()}")


if __name__ == "__main__":
    main()
