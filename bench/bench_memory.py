"""Peak memory and CPU of ``serow-lcd run`` on a long log and of ``serow-lcd compare`` over many logs, old
tree against new, each command in a fresh process.

    python bench/bench_memory.py --old DIR [--minutes 10] [--walks BAG...] [--n-logs 10] [--window 20]

``--old DIR``: a source tree of the version to compare with (``git archive REV | tar -x -C DIR``); the new
one is the tree this script lives in. Each command runs with ``PYTHONPATH`` set to its tree, from a scratch
directory, in a fresh interpreter that reports its own peak RSS (``VmHWM``) and CPU time.

* ``run``: the bundled 20 s simulated TALOS walk repeated to ``--minutes`` (each copy shifted in time, and in
  position by the walk's displacement so the path goes on; the joints jump back at each seam, so the input
  checks are off: ``--no-checks``), ``--estimator ekf --contact lcd``.
* ``compare``: ``--n-logs`` windows of ``--window`` seconds cut from the simulated walks ``--walks`` (default:
  the bundled log; windows are reused when the walks are too short for as many distinct ones),
  ``--estimators ekf --contacts lcd,threshold --jobs 1`` (and ``--no-cache`` where the tree has the run store: every
  run computed).

Both trees first run the bundled log once, so numba's compile (cached on disk) is not in the figures. The
run outputs of the two trees are compared byte for byte (``metrics.json`` without its timings).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from serow_lcd.io import read_log, write_log
from serow_lcd.log import Log

NEW = Path(__file__).resolve().parents[1]
BUNDLED = NEW / "data" / "talos_mixed_friction_20s.bag"

# each measured command: the CLI run inside a fresh interpreter (compare with --jobs 1 runs in process too),
# then its peak RSS (VmHWM: Linux carries ru_maxrss over fork and exec, so a child would report this
# bench's own peak) and CPU written as JSON to argv[1]
WRAP = """
import json, resource, runpy, sys
out, sys.argv = sys.argv[1], ["serow-lcd", *sys.argv[2:]]
rc = 0
try:
    runpy.run_module("serow_lcd", run_name="__main__", alter_sys=True)
except SystemExit as e:
    rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
hwm = int(next(l for l in open("/proc/self/status") if l.startswith("VmHWM")).split()[1]) / 1024
u = resource.getrusage(resource.RUSAGE_SELF)
with open(out, "w") as f:
    json.dump({"rc": rc, "peak_rss_mb": hwm, "cpu_s": u.ru_utime + u.ru_stime}, f)
"""


def _shifted(st, dt_ns: int, dp: np.ndarray | None):
    kw = {"t_ns": st.t_ns + dt_ns}
    if dp is not None and hasattr(st, "p_wb"):
        kw["p_wb"] = st.p_wb + dp
    return dataclasses.replace(st, **kw)


def _concat(streams):
    first = streams[0]
    kw = {f.name: np.concatenate([getattr(s, f.name) for s in streams])
          for f in dataclasses.fields(first) if isinstance(getattr(first, f.name), np.ndarray)}
    return dataclasses.replace(first, **kw)


def tile(log: Log, minutes: float) -> Log:
    """``log`` repeated to ``minutes`` (see the module docstring)."""
    t0, t1 = log.time_span_ns()
    period = int(t1 - t0) + int(np.median(np.diff(log.base_imu.t_ns)))
    ref = log.ground_truth if log.ground_truth is not None else log.mocap
    step = ref.p_wb[-1] - ref.p_wb[0] if ref is not None else np.zeros(3)
    step[2] = 0.0
    k = max(1, int(np.ceil(minutes * 60e9 / period)))
    s = log.streams()
    out = {role: _concat([_shifted(st, i * period, i * step) for i in range(k)]) for role, st in s.items()}
    feet = log.feet
    return Log(base_imu=out["base_imu"], joints=out["joints"], ft={f: out[f"ft/{f}"] for f in feet},
               foot_imu={f: out[f"foot_imu/{f}"] for f in feet if f"foot_imu/{f}" in out},
               mocap=out.get("mocap"), ground_truth=out.get("ground_truth"),
               labels={f: out[f"labels/{f}"] for f in feet if f"labels/{f}" in out}, meta=dict(log.meta))


def windows(walks: list[str], n: int, seconds: float, out: Path) -> tuple[list[Path], int]:
    """``n`` bags of ``seconds``-long windows of the walks (reused round-robin if there are fewer), and how
    many of them are distinct."""
    cuts = []
    for w in walks:
        log = read_log(w)
        t0, t1 = log.time_span_ns()
        span = int(seconds * 1e9)
        slack = span // 100  # a "60 s" walk may end a sample short of three 20 s windows
        cuts += [(log, a, a + span) for a in range(int(t0), int(t1) + slack - span + 1, span)] or [(log, int(t0), int(t1) + 1)]
    paths = []
    for i in range(n):
        log, a, b = cuts[i % len(cuts)]
        p = out / f"walk_{i:02d}.bag"
        write_log(log.between(a, b), p)
        paths.append(p)
    return paths, min(n, len(cuts))


SAME_FILES = ("trajectory.tum", "trajectory.bag", "covariance.csv")


def _metrics(path: Path) -> dict:
    """metrics.json without what depends on the machine's speed."""
    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in ("timings_s", "realtime_factor")}
        return x

    return strip(json.loads(path.read_text()))


def measure(tree: Path, args: list[str], cwd: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    res = cwd / "measure.json"
    out = subprocess.run([sys.executable, "-c", WRAP, str(res), *args], capture_output=True, text=True, env=env,
                         cwd=cwd)
    r = json.loads(res.read_text()) if res.exists() else {"rc": out.returncode}
    res.unlink(missing_ok=True)
    if r["rc"]:
        sys.exit(f"{tree}: serow-lcd {' '.join(args)} failed: {out.stderr.strip().splitlines()[-1:]}")
    return r


def _no_cache(tree: Path, command: str) -> list:
    """``["--no-cache"]`` for a ``compare`` of a tree that keeps finished runs in a store (a warm store would run
    nothing), else ``[]``."""
    cli = tree / "serow_lcd" / "cli"
    text = "".join(p.read_text() for p in cli.glob("*.py")) if cli.is_dir() else ""
    return ["--no-cache"] if command == "compare" and '"--no-cache"' in text else []


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, type=Path, help="source tree of the old version")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--walks", nargs="+", default=[str(BUNDLED)])
    ap.add_argument("--n-logs", type=int, default=10)
    ap.add_argument("--window", type=float, default=20.0)
    args = ap.parse_args()
    trees = {"old": args.old.resolve(), "new": NEW}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        long = write_log(tile(read_log(BUNDLED), args.minutes), d / "long.bag")
        logs, distinct = windows(args.walks, args.n_logs, args.window, d)
        for name, tree in trees.items():  # warm numba's cache of each tree
            measure(tree, ["run", str(BUNDLED), "--out", str(d / f"warm_{name}")], d)
        rows = []
        jobs = [("run", ["run", str(long), "--no-checks", "--estimator", "ekf", "--contact", "lcd"]),
                ("compare", ["compare", *map(str, logs), "--estimators", "ekf", "--contacts", "lcd,threshold",
                             "--jobs", "1"])]
        for label, cmd in jobs:
            r = {name: measure(tree, [*cmd, *_no_cache(tree, label), "--out", str(d / f"{label}_{name}")], d)
                 for name, tree in trees.items()}
            rows.append((label, r))
        same = {f: (d / "run_old" / f).read_bytes() == (d / "run_new" / f).read_bytes() for f in SAME_FILES}
        m_old, m_new = (_metrics(d / f"run_{name}" / "metrics.json") for name in trees)
    load = os.getloadavg()
    print(f"peak RSS and CPU per command, fresh process each; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"run: the bundled walk tiled to {args.minutes:g} min ({len(read_log(BUNDLED).base_imu)} IMU samples "
          f"per copy); compare: {args.n_logs} logs of {args.window:g} s ({distinct} distinct windows)")
    print("| command | old peak RSS MB | new peak RSS MB | old CPU s | new CPU s |")
    print("|---|---:|---:|---:|---:|")
    for label, r in rows:
        print(f"| {label} | {r['old']['peak_rss_mb']:.0f} | {r['new']['peak_rss_mb']:.0f} | "
              f"{r['old']['cpu_s']:.1f} | {r['new']['cpu_s']:.1f} |")
    print("run outputs of old and new byte for byte: " + ", ".join(f"{f} {'same' if v else 'DIFFERENT'}"
                                                                 for f, v in same.items())
          + f"; metrics.json without timings {'same' if m_old == m_new else 'DIFFERENT'}")


if __name__ == "__main__":
    main()
