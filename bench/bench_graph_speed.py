"""Speed and accuracy of the factor-graph back ends, a former version against this one, on simulated walks (issue #15).

    PYTHONPATH=. python bench/bench_graph_speed.py [--before 63306b6] [--scenarios mixed-friction ice]
                                                   [--seeds 1 2 3] [--seconds 60] [--backends graph graph-fixed-lag]
                                                   [--contact lcd] [--logs PATH ...] [--new TREE] [--json OUT]

The former version (``--before``, a commit of this repository exported with ``git archive``) and this tree each
run in their own process (``PYTHONPATH`` set to the tree), one log at a time, alternating which version goes
first from log to log. Each process reads the log, computes the contact probabilities (``--contact``, default
``lcd``) and runs every back end with its default options, as ``serow-lcd run LOG --estimator NAME`` does
(marginal covariances included), through the pipeline's public functions (``load_log``,
``contact_probabilities``, ``make_estimator``, ``score``). Before timing, each back end runs once on a 2 s
synthetic log (seed 0), so that compiled kernels are loaded in both versions alike.

Printed per log and back end, old and new side by side: CPU and wall seconds of the estimator alone (contact
inference excluded), the real-time factor (log duration / CPU seconds), position RMSE x / y / z and its norm
(mm, after the initial-pose alignment of ``serow_lcd.evaluation.metrics``) and roll / pitch / yaw RMSE (deg),
against the log's mocap; then the means over the logs and the load average before and after. The logs are
``$SEROW_LCD_BENCH_LOGS/<scenario>_<seconds>s_seed<seed>.bag`` (default a folder in the system temp dir; the
walks of docs/estimation-graph.md), simulated when missing. Fixed seeds; the back ends are deterministic.
The machine may be shared: compare the old and new rows of one run only, and read the CPU times.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np
from bench_graph import _logs  # the same walks (simulated when missing); this script's folder is on sys.path

ROOT = Path(__file__).resolve().parents[1]

# run inside the process of one version (its tree first on sys.path, through PYTHONPATH and the working directory)
_WORKER = r"""
import json, os, sys, time
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np
from serow_lcd.estimation.base import prepare_inputs
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.pipeline.common import load_robot
from serow_lcd.pipeline.run import contact_probabilities, load_log, make_estimator, score

path, contact, backends = sys.argv[1], sys.argv[2], sys.argv[3].split(",")
robot = load_robot("talos")
warm = synthetic_log(robot, "sway", duration_s=2.0, seed=0)
for name in backends:
    make_estimator(robot, name).run(prepare_inputs(warm, robot, None))
log, _ = load_log(path, robot)
inputs = prepare_inputs(log, robot, contact_probabilities(log, robot, contact))
for name in backends:
    est = make_estimator(robot, name)
    w0, c0 = time.perf_counter(), time.process_time()
    traj = est.run(inputs)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    m = score(traj, log, realtime_factor=inputs.duration_s / cpu)
    info = {k: v for k, v in traj.info.items() if k.endswith(("_s", "iterations")) and isinstance(v, (int, float))}
    print("ROW " + json.dumps(dict(backend=name, duration_s=inputs.duration_s, cpu_s=cpu, wall_s=wall,
                                   position_rmse_m=m["position_rmse_m"], orientation_rmse_deg=m["orientation_rmse_deg"],
                                   drift_pct=m["drift_pct"], info=info)), flush=True)
"""


def _tree(rev: str) -> Path:
    """This repository at ``rev``, exported into a fresh temporary folder."""
    out = Path(tempfile.mkdtemp(prefix=f"bench-graph-speed-{rev}-"))
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev], capture_output=True,
                          check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(arch)) as tf:
        tf.extractall(out, filter="data")
    return out


def _run(tree: Path, log: Path, contact: str, backends) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    p = subprocess.run([sys.executable, "-c", _WORKER, str(log), contact, ",".join(backends)], env=env,
                       cwd=str(tree), capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(f"{tree}: failed on {log} ({p.returncode}):\n{p.stderr[-3000:]}")
    return [json.loads(line[4:]) for line in p.stdout.splitlines() if line.startswith("ROW ")]


def _norm(r) -> float:
    p = r["position_rmse_m"]
    return float(np.sqrt(p["x"] ** 2 + p["y"] ** 2 + p["z"] ** 2))


def _row(log: str, version: str, r: dict) -> str:
    p, o = r["position_rmse_m"], r["orientation_rmse_deg"]
    return (f"| {log} | {r['backend']} | {version} | {r['cpu_s']:.2f} | {r['wall_s']:.2f} | "
            f"{r['duration_s'] / r['cpu_s']:.1f} | {p['x'] * 1e3:.1f} | {p['y'] * 1e3:.1f} | {p['z'] * 1e3:.1f} | "
            f"{_norm(r) * 1e3:.1f} | {o['roll']:.3f} | {o['pitch']:.3f} | {o['yaw']:.3f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", default="63306b6", help="the former version: a commit of this repository")
    ap.add_argument("--new", default=str(ROOT), help="the tree of the new version (default: this one)")
    ap.add_argument("--logs", nargs="*", default=None)
    ap.add_argument("--log-dir", default=os.environ.get("SEROW_LCD_BENCH_LOGS",
                                                         os.path.join(tempfile.gettempdir(), "serow-lcd-bench-logs")))
    ap.add_argument("--scenarios", nargs="*", default=["mixed-friction", "ice"])
    ap.add_argument("--seeds", nargs="*", type=int, default=[1, 2, 3])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--backends", nargs="*", default=["graph", "graph-fixed-lag"])
    ap.add_argument("--contact", default="lcd")
    ap.add_argument("--json", default=None, help="write every row as JSON to this file")
    args = ap.parse_args(argv)

    logs = _logs(args)
    old = _tree(args.before)
    trees = {args.before: old, "new": Path(args.new)}
    load0 = os.getloadavg()
    print(f"load average at start: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}\n")
    print("| log | back end | version | CPU [s] | wall [s] | x real time (CPU) | x [mm] | y [mm] | z [mm] | "
          "\\|p\\| [mm] | roll [deg] | pitch [deg] | yaw [deg] |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    rows = []
    for i, log in enumerate(logs):
        order = list(trees) if i % 2 == 0 else list(trees)[::-1]
        got = {v: _run(trees[v], log, args.contact, args.backends) for v in order}
        for b in args.backends:
            for v in trees:
                r = next(r for r in got[v] if r["backend"] == b)
                rows.append(dict(r, log=str(log), version=v))
                print(_row(log.stem, v, r), flush=True)
    load1 = os.getloadavg()
    print("\nMeans over the logs (RTF: mean of the per-log real-time factors):\n")
    print("| back end | version | CPU [s] | x real time (CPU) | \\|p\\| [mm] | yaw [deg] | roll [deg] | pitch [deg] |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for b in args.backends:
        for v in trees:
            rs = [r for r in rows if r["backend"] == b and r["version"] == v]
            o = lambda k: np.mean([r["orientation_rmse_deg"][k] for r in rs])  # noqa: E731
            print(f"| {b} | {v} | {np.mean([r['cpu_s'] for r in rs]):.2f} | "
                  f"{np.mean([r['duration_s'] / r['cpu_s'] for r in rs]):.1f} | "
                  f"{np.mean([_norm(r) for r in rs]) * 1e3:.1f} | {o('yaw'):.3f} | {o('roll'):.3f} | {o('pitch'):.3f} |")
    print(f"\nload average at end: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} (2 cores)")
    if args.json:  # strict JSON (NaN as null), written atomically
        from serow_lcd.results import atomic_write_text, dumps_json

        atomic_write_text(args.json, dumps_json(rows) + "\n")
        print(f"rows written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
