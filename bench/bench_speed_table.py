"""Issue #15's speed table, every row, before against now in one run: CPU and wall time, and the load average.

    python bench/bench_speed_table.py [--before 4b57587] [--log /tmp/walk60.bag] [--rows stream,batch,...]
                                      [--long-minutes 10] [--repeat N]

"Before" is a git revision of this repository (default ``4b57587``, the code the issue measured), exported with
``git archive`` into a temporary folder; "now" is this checkout. Every row runs in a fresh Python process per
version (``PYTHONPATH`` set to that version's tree, one thread for BLAS), the two versions of a row one after
the other, so both see the same machine load. The probes only call public functions, and detect which version
of the API they run against (the EKF streaming loop of the old tree is its own ``bench/bench_ekf.py``).

Rows (the log is a 60 s simulated walk, ``--log``; make it with
``serow-lcd simulate --scenario mixed-friction --duration 60 --seed 11 --out /tmp/walk60.bag``):

* ``stream``: the streaming EKF with the LCD contact source, CPU and wall us per 500 Hz IMU sample, with the
  kinematic update at every joint sample and at 100 Hz (``pipeline.stream.stream_log``), P(stable) computed at
  every F/T sample (``StreamingEstimator.foot``: ``contact_on_demand=False``), the work the issue's code and
  the batch run do; and ``stream/100Hz on demand``, the same with the F/T samples through ``observe_foot``
  (P(stable) computed only when a kinematic update reads it, ``stream_log``'s default; the same trajectory).
  A tree without that option computes P(stable) at every sample in every row;
* ``batch``: ``serow_lcd.run`` with the LCD contact source, the whole call per IMU sample, both rates;
* ``lcd``: ``LcdSource.step`` alone, us per call (one foot's F/T and foot IMU sample);
* ``graph`` / ``fixed-lag``: ``run(..., estimator="graph" | "graph-fixed-lag")``, real-time factor = log
  duration / CPU time of the whole call;
* ``simulate``: ``sim.api.simulate`` of a 20 s mixed-friction walk (seed 1, every sensor and label) written to
  a ROS1 bag, as ``serow-lcd simulate --out X.bag`` runs it (the figure that command prints), real-time factor;
* ``read``: ``io.read_log`` of a ``--long-minutes`` 500 Hz log with every stream (ROS1 bag, written once by
  ``bench_io.make_log`` into the system temp dir), seconds and the reading process's peak RSS.

Before each timed call the probe runs the same call once on the bundled 20 s log (outside the timing), so a
compiled back end's cache load and Python's imports are not counted. Every row also prints the largest
position difference between the two versions' trajectories where both produce one on the same log.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BUNDLED = REPO / "data" / "talos_mixed_friction_20s.bag"
ROWS = ("stream", "batch", "lcd", "graph", "fixed-lag", "simulate", "read")
# the "target" column
TARGETS = {"stream/every": "<= 60 us", "stream/100Hz": "<= 30 us",
           "stream/100Hz on demand": "(P(stable) only when read)", "batch/every": "<= streaming",
           "batch/100Hz": "<= streaming", "lcd": "<= 5 us", "graph": ">= 10x", "fixed-lag": ">= 20x",
           "simulate": ">= 5x", "read": "<= 15 s, <= 1 GB"}


# ----------------------------------------------------------------------------------------------- probes
# These run in the child process, against whichever tree PYTHONPATH names.

def _clock():
    return time.perf_counter(), time.process_time()


def _since(t0):
    w, c = _clock()
    return w - t0[0], c - t0[1]


def _has(module: str) -> bool:
    """Whether the tree being measured holds ``module`` (by file: this venv's editable install of the current
    checkout would otherwise answer for modules an old tree lacks)."""
    import serow_lcd

    base = Path(serow_lcd.__file__).parent.joinpath(*module.split(".")[1:])
    return base.with_suffix(".py").exists() or (base / "__init__.py").exists()


def _robot_and_log(path):
    if _has("serow_lcd.pipeline.common"):
        from serow_lcd.pipeline.common import load_robot
    else:  # the old tree
        from serow_lcd.robot import Robot as load_robot
    from serow_lcd.io import read_log

    robot = load_robot("talos")
    return robot, read_log(Path(path), config=robot.config)


def _run_fn():
    import serow_lcd

    if hasattr(serow_lcd, "run"):
        return serow_lcd.run
    from serow_lcd.estimation.api import run  # the old tree

    return run


def _p_wb(traj):
    import numpy as np

    return np.asarray(traj.p_wb).tolist()


def probe_stream(log_path, hz, tree, on_demand=False):
    robot, log = _robot_and_log(log_path)
    _, warm = _robot_and_log(BUNDLED)
    if _has("serow_lcd.pipeline.stream"):
        import inspect

        from serow_lcd.pipeline.stream import stream_log

        opts = {"kin_update_hz": hz}
        if "contact_on_demand" in inspect.signature(stream_log).parameters:
            opts["contact_on_demand"] = on_demand
        stream_log(warm, contact="lcd", **opts)
        r = stream_log(log, contact="lcd", **opts)
        return {"n": r.n_imu, "wall_s": r.timings_s["wall_s"], "cpu_s": r.timings_s["cpu_s"],
                "p_wb": _p_wb(r.trajectory)}
    import importlib.util

    spec = importlib.util.spec_from_file_location("old_bench_ekf", Path(tree) / "bench" / "bench_ekf.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.streaming(warm, robot, "lcd", kin_update_hz=hz)
    wall, cpu, n, _ekf = mod.streaming(log, robot, "lcd", kin_update_hz=hz)
    return {"n": n, "wall_s": wall, "cpu_s": cpu}


def probe_batch(log_path, hz, estimator="ekf"):
    _, log = _robot_and_log(log_path)
    _, warm = _robot_and_log(BUNDLED)
    run = _run_fn()
    opts = {"kin_update_hz": hz} if estimator == "ekf" else None
    run(warm, estimator=estimator, contact="lcd", estimator_options=opts)
    t0 = _clock()
    r = run(log, estimator=estimator, contact="lcd", estimator_options=opts)
    wall, cpu = _since(t0)
    dur = (log.base_imu.t_ns[-1] - log.base_imu.t_ns[0]) * 1e-9
    return {"n": len(log.base_imu), "wall_s": wall, "cpu_s": cpu, "duration_s": dur,
            "p_wb": _p_wb(r.trajectory), "t_ns": [int(t) for t in r.trajectory.t_ns]}


def probe_lcd(log_path, n_max=4000):
    from serow_lcd.contact import get_source
    from serow_lcd.contact.base import foot_samples

    robot, log = _robot_and_log(log_path)
    src = get_source("lcd", robot)
    calls = []
    for f in robot.feet:
        s = foot_samples(log, f, need_imu=True) if "need_imu" in foot_samples.__code__.co_varnames else foot_samples(log, f)
        calls += [(f, int(s.t_ns[i]), s.f_ft[i], s.tau_ft[i], s.accel_foot[i], s.omega_foot[i])
                  for i in range(min(n_max, len(s.t_ns)))]
    for c in calls[:50]:  # warm-up (a compiled back end loads here)
        src.step(*c)
    src.reset()
    step = src.step
    t0 = _clock()
    for c in calls:
        step(*c)
    wall, cpu = _since(t0)
    return {"n": len(calls), "wall_s": wall, "cpu_s": cpu}


def probe_simulate(duration_s=20.0, seed=1):
    from serow_lcd.sim.api import simulate

    with tempfile.TemporaryDirectory() as d:
        simulate("mixed-friction", 0.5, seed, out=str(Path(d) / "warm.bag"), progress=False)  # imports, model load
        t0 = _clock()
        res = simulate("mixed-friction", duration_s, seed, out=str(Path(d) / "walk.bag"), progress=False)
        wall, cpu = _since(t0)
    return {"duration_s": duration_s, "wall_s": wall, "cpu_s": cpu, "n": len(res.log.base_imu)}


def probe_read(path):
    import resource

    from serow_lcd.io import read_log

    t0 = _clock()
    log = read_log(Path(path))
    wall, cpu = _since(t0)
    return {"n": len(log.base_imu), "wall_s": wall, "cpu_s": cpu,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _probe_main(argv) -> int:
    kind, tree, arg = argv[0], argv[1], argv[2:]
    hz = None if (len(arg) > 1 and arg[1] == "every") else 100.0
    if kind == "stream":
        out = probe_stream(arg[0], hz, tree, on_demand=len(arg) > 2 and arg[2] == "on-demand")
    elif kind == "batch":
        out = probe_batch(arg[0], hz)
    elif kind in ("graph", "fixed-lag"):
        out = probe_batch(arg[0], None, "graph" if kind == "graph" else "graph-fixed-lag")
    elif kind == "lcd":
        out = probe_lcd(arg[0])
    elif kind == "simulate":
        out = probe_simulate()
    elif kind == "read":
        out = probe_read(arg[0])
    else:
        raise SystemExit(f"unknown probe {kind}")
    print("PROBE " + json.dumps(out))
    return 0


# ----------------------------------------------------------------------------------------------- driver

def _export(rev: str, dest: Path) -> Path:
    tar = dest / "src.tar"
    with open(tar, "wb") as fh:
        subprocess.run(["git", "-C", str(REPO), "archive", rev], stdout=fh, check=True)
    tree = dest / rev
    tree.mkdir()
    with tarfile.open(tar) as t:
        t.extractall(tree, filter="data")
    return tree


def _probe(tree: Path, kind: str, *args) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--probe", kind, str(tree), *map(str, args)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tempfile.gettempdir())
    for line in p.stdout.splitlines():
        if line.startswith("PROBE "):
            return json.loads(line[6:])
    err = (p.stderr.strip().splitlines() or ["no output"])[-1]
    return {"error": err[:200]}


def _long_log(minutes: float) -> Path:
    d = Path(os.environ.get("SEROW_LCD_BENCH_LOGS", Path(tempfile.gettempdir()) / "serow-lcd-bench-logs"))
    path = d / f"synthetic_{minutes:g}min.bag"
    if not path.exists():
        from bench_io import make_log  # this folder's bench: a random log with every stream

        from serow_lcd.io import write_log

        d.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part.bag")
        write_log(make_log(minutes), tmp)
        tmp.replace(path)
    return path


def _best(old: dict | None, new: dict) -> dict:
    if old is None or "error" in old:
        return new
    return new if "error" not in new and new["cpu_s"] < old["cpu_s"] else old


def _maxdiff(a: dict, b: dict):
    import numpy as np

    if "p_wb" not in a or "p_wb" not in b:
        return None
    pa, pb = np.asarray(a["p_wb"]), np.asarray(b["p_wb"])
    if pa.shape != pb.shape:
        return f"rows {len(pa)} vs {len(pb)}"
    return float(np.abs(pa - pb).max())


def _cells(kind: str, r: dict) -> tuple[str, str]:
    if "error" in r:
        return "failed", r["error"]
    if kind in ("graph", "fixed-lag", "simulate"):
        d = r["duration_s"]
        return f"{d / r['cpu_s']:.1f}x", f"{d / r['wall_s']:.1f}x"
    if kind == "read":
        return f"{r['cpu_s']:.1f} s, {r['peak_rss_mb'] / 1024:.2f} GB", f"{r['wall_s']:.1f} s"
    return f"{r['cpu_s'] / r['n'] * 1e6:.1f} us", f"{r['wall_s'] / r['n'] * 1e6:.1f} us"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--probe"]:
        return _probe_main(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", default="4b57587", help="git revision of the 'before' column")
    ap.add_argument("--log", default=str(Path(tempfile.gettempdir()) / "walk60.bag"), help="a 60 s walk")
    ap.add_argument("--rows", default=",".join(ROWS), help="a subset of " + ",".join(ROWS))
    ap.add_argument("--long-minutes", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=1, help="rounds per row and version; the round with the least CPU counts")
    args = ap.parse_args(argv)
    rows = args.rows.split(",")
    for r in rows:
        if r not in ROWS:
            ap.error(f"--rows: unknown row {r!r} (known: {', '.join(ROWS)})")
    if not Path(args.log).exists():
        ap.error(f"--log {args.log}: no such log (make it with serow-lcd simulate ... --duration 60)")
    plan = []
    for r in rows:
        if r in ("stream", "batch"):
            plan += [(f"{r}/every", r, (args.log, "every")), (f"{r}/100Hz", r, (args.log, "100"))]
            if r == "stream":
                plan.append(("stream/100Hz on demand", r, (args.log, "100", "on-demand")))
        elif r == "read":
            plan.append((r, r, (_long_log(args.long_minutes),)))
        elif r == "simulate":
            plan.append((r, r, ()))
        else:
            plan.append((r, r, (args.log,)))
    load0 = os.getloadavg()
    print(f"load average at start: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}; before = {args.before}, "
          f"now = this checkout; log {args.log}")
    out = []
    with tempfile.TemporaryDirectory(prefix="serow-speed-table-") as d:
        before = _export(args.before, Path(d))
        for name, kind, a in plan:
            rb = rn = None
            for _ in range(max(1, args.repeat)):  # alternate the versions, keep each one's fastest round
                rb = _best(rb, _probe(before, kind, *a))
                rn = _best(rn, _probe(REPO, kind, *a))
            out.append((name, kind, rb, rn))
            print(f"  {name}: before {_cells(kind, rb)[0]}, now {_cells(kind, rn)[0]}", flush=True)
    load1 = os.getloadavg()
    print()
    print("| path | before CPU | now CPU | before wall | now wall | CPU ratio | target | max \\|dp\\| before-now (m) |")
    print("|---|---:|---:|---:|---:|---:|---|---:|")
    for name, kind, rb, rn in out:
        cb, wb = _cells(kind, rb)
        cn, wn = _cells(kind, rn)
        ratio = ""
        if "error" not in rb and "error" not in rn:
            ratio = f"{rb['cpu_s'] / rn['cpu_s']:.2f}x"
        dp = _maxdiff(rb, rn)
        dps = "" if dp is None else (dp if isinstance(dp, str) else f"{dp:.1e}")
        print(f"| {name} | {cb} | {cn} | {wb} | {wn} | {ratio} | {TARGETS[name]} | {dps} |")
    print(f"\nload average at end: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} (2 cores; CPU time is the figure "
          f"to read on a shared machine). Per-sample rows: us per 500 Hz IMU sample; graph/fixed-lag/simulate: "
          f"simulated or logged seconds per CPU (wall) second.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
