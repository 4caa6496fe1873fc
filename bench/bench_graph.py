"""Factor-graph back ends against the EKF and gtsam's legged estimators, on simulated walks.

    python bench/bench_graph.py [--logs PATH ...] [--scenarios mixed-friction ice] [--seeds 1 2]
                                [--seconds 60] [--contacts lcd truth] [--configs NAME ...] [--json OUT]
    python bench/bench_graph.py --summarize OUT.json ...   # the Markdown summary of saved runs
    python bench/bench_graph.py --synthetic-slip           # robust kernel vs an unreported 6 cm slip

Without ``--logs`` it uses (or, when missing, simulates with ``serow_lcd.sim.api.simulate``) the 60 s walks
the EKF benchmark uses, ``$SEROW_LCD_BENCH_LOGS/<scenario>_<seconds>s_seed<seed>.bag`` (default: a folder in the system temp dir) (override the directory
with ``--log-dir``; never inside the repository). For every log and contact source the contact probabilities
are computed once, then every configuration runs on the same inputs and is scored with
``serow_lcd.evaluation.metrics.evaluate`` against the log's mocap (as ``serow-lcd run`` does).

Configurations (``--configs``, default all):

* ``ekf`` / ``ekf-binary`` / ``ekf-nogate``: the contact-aware EKF, ``--weighting prob`` / ``binary`` / its slip gate off;
* ``graph`` (batch, Huber kernel), ``graph-binary``, ``graph-nokernel`` (no robust kernel), ``graph-cauchy``,
  ``graph-100hz`` (keyframes at 100 Hz), ``graph-p0.03`` (every probability times 0.03: the SEROW experiment);
* ``graph-fixed-lag`` (lag 2 s, online estimates);
* ``gtsam-inekf``, ``gtsam-fls`` (binary contact p >= 0.5).

Printed per row: position RMSE x/y/z and its norm (mm), roll/pitch RMSE (deg), drift (% of distance),
and the estimator's wall and CPU time with the real-time factor (log duration / CPU time of the estimator
alone, contact inference excluded; the machine is shared, so CPU time is the figure to read). Fixed seeds:
the logs are deterministic given scenario and seed; the estimators are deterministic.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np

CONFIGS = {
    "ekf": ("ekf", "prob", {}),
    "ekf-binary": ("ekf", "binary", {}),
    "ekf-nogate": ("ekf", "prob", {"gate": None}),  # the EKF without its slip gate
    "graph": ("graph", "prob", {}),
    "graph-binary": ("graph", "binary", {}),
    "graph-nokernel": ("graph", "prob", {"robust": "none"}),
    "graph-cauchy": ("graph", "prob", {"robust": "cauchy"}),
    "graph-100hz": ("graph", "prob", {"rate_hz": 100.0}),
    "graph-p0.03": ("graph", "prob", {}),  # every probability scaled by 0.03 (the SEROW experiment)
    "graph-fixed-lag": ("graph-fixed-lag", "prob", {}),
    "gtsam-inekf": ("gtsam-inekf", "prob", {}),
    "gtsam-fls": ("gtsam-fls", "prob", {}),
}


def _logs(args):
    if args.logs:
        return [Path(p) for p in args.logs]
    out = []
    d = Path(args.log_dir)
    d.mkdir(parents=True, exist_ok=True)
    for sc in args.scenarios:
        for seed in args.seeds:
            p = d / f"{sc}_{args.seconds:g}s_seed{seed}.bag"
            if not p.exists():
                from serow_lcd.sim.api import simulate

                print(f"simulating {p} ...", flush=True)
                simulate(sc, float(args.seconds), int(seed), out=str(p), progress=False)
            out.append(p)
    return out


def summarize(rows) -> str:
    """Markdown: per contact source, every configuration's position RMSE norm (mm) per log and the mean over
    logs, and the mean real-time factor."""
    out = []
    for contact in sorted({r["contact"] for r in rows}):
        rs = [r for r in rows if r["contact"] == contact]
        logs = sorted({Path(r["log"]).stem for r in rs})
        configs = [c for c in CONFIGS if any(r["config"] == c for r in rs)]
        out.append(f"\ncontact `{contact}`: position RMSE |p| in mm (drift % in parentheses)\n")
        out.append("| config | " + " | ".join(logs) + " | mean | RTF (CPU) |")
        out.append("|---" * (len(logs) + 3) + "|")
        for c in configs:
            cells, vals, rtfs = [], [], []
            for lg in logs:
                r = next((r for r in rs if r["config"] == c and Path(r["log"]).stem == lg), None)
                if r is None:
                    cells.append("")
                elif "error" in r:
                    cells.append("failed")
                else:
                    vals.append(r["position_rmse_norm_m"] * 1e3)
                    rtfs.append(r["duration_s"] / r["cpu_s"])
                    cells.append(f"{vals[-1]:.1f} ({r['metrics']['drift_pct']:.2f})")
            mean = f"{np.mean(vals):.1f}" if vals and len(vals) == len(logs) else (f"{np.mean(vals):.1f}*" if vals else "")
            rtf = f"{np.mean(rtfs):.1f}x" if rtfs else ""
            out.append(f"| {c} | " + " | ".join(cells) + f" | {mean} | {rtf} |")
    out.append("\n(* mean over the logs where it ran)")
    out.append(_per_scenario(rows))
    return "\n".join(out)


def _scenario(log: str) -> str:
    stem = Path(log).stem
    return stem.split("_")[0] if "_" in stem else stem


def _per_scenario(rows) -> str:
    """Markdown: per contact source and scenario (the log name's prefix), each configuration's mean position
    RMSE (mm and % of the distance walked), drift and the worst roll / pitch RMSE over the logs."""
    out = []
    ok = [r for r in rows if "error" not in r]
    for contact in sorted({r["contact"] for r in ok}):
        out.append(f"\ncontact `{contact}`, per scenario: mean position RMSE, drift; roll / pitch RMSE max over logs\n")
        out.append("| scenario | config | logs | RMSE [mm] | RMSE [% of distance] | drift [%] | roll / pitch [deg] |")
        out.append("|---|---|---|---|---|---|---|")
        for sc in sorted({_scenario(r["log"]) for r in ok}):
            for c in CONFIGS:
                rs = [r for r in ok if r["contact"] == contact and r["config"] == c and _scenario(r["log"]) == sc]
                if not rs:
                    continue
                mm = np.mean([r["position_rmse_norm_m"] * 1e3 for r in rs])
                pct = np.mean([100 * r["position_rmse_norm_m"] / r["metrics"]["distance_m"] for r in rs])
                drift = np.mean([r["metrics"]["drift_pct"] for r in rs])
                roll = max(r["metrics"]["orientation_rmse_deg"]["roll"] for r in rs)
                pitch = max(r["metrics"]["orientation_rmse_deg"]["pitch"] for r in rs)
                out.append(f"| {sc} | {c} | {len(rs)} | {mm:.1f} | {pct:.2f} | {drift:.2f} | {roll:.3f} / {pitch:.3f} |")
    return "\n".join(out)


def synthetic_slip() -> str:
    """The robust kernel against a slip no contact source reports: a 3 s synthetic ``slip`` log (seed 0), the
    last foot sliding 6 cm while loaded, every P(stable) = 1; batch graph position error per kernel."""
    from serow_lcd.estimation.base import prepare_inputs
    from serow_lcd.estimation.graph import BatchGraph
    from serow_lcd.estimation.synthetic import synthetic_log
    from serow_lcd.pipeline.common import load_robot

    robot = load_robot("talos")
    log = synthetic_log(robot, "slip", duration_s=3.0, seed=0)
    inp = prepare_inputs(log, robot, None)
    gt = log.ground_truth
    out = ["| kernel | threshold (whitened) | x RMSE mm | final x error mm |", "|---|---|---|---|"]
    for kernel, k in (("none", None), ("huber", None), ("cauchy", None), ("cauchy", 1.0)):
        tr = BatchGraph(robot, robust=kernel, robust_k=k, covariance=False).run(inp)
        i = np.searchsorted(gt.t_ns, tr.t_ns)
        e = tr.p_wb - gt.p_wb[i]
        out.append(f"| {kernel} | {tr.info['robust_k']:.3f} | {np.sqrt((e[:, 0] ** 2).mean()) * 1e3:.1f} | "
                   f"{abs(e[-1, 0]) * 1e3:.1f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--logs", nargs="*", default=None)
    ap.add_argument("--log-dir", default=os.environ.get("SEROW_LCD_BENCH_LOGS", os.path.join(tempfile.gettempdir(), "serow-lcd-bench-logs")))
    ap.add_argument("--scenarios", nargs="*", default=["mixed-friction", "ice"])
    ap.add_argument("--seeds", nargs="*", type=int, default=[1, 2])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--contacts", nargs="*", default=["lcd", "truth"])
    ap.add_argument("--configs", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--covariance", action="store_true",
                    help="graph back ends also compute per-keyframe marginals (slower; off by default here)")
    ap.add_argument("--json", default=None, help="write every row as JSON to this file")
    ap.add_argument("--summarize", nargs="*", default=None,
                    help="only print the Markdown summary of JSON files written by earlier runs")
    ap.add_argument("--synthetic-slip", action="store_true",
                    help="only the robust-kernel experiment on a synthetic unreported slip")
    args = ap.parse_args(argv)
    if args.synthetic_slip:
        print(synthetic_slip())
        return 0
    if args.summarize:
        rows = [r for f in args.summarize for r in json.loads(Path(f).read_text())]
        print(summarize(rows))
        return 0

    from serow_lcd.estimation.base import prepare_inputs
    from serow_lcd.pipeline.common import load_robot
    from serow_lcd.pipeline.run import contact_probabilities, load_log, make_estimator, score

    robot = load_robot("talos")
    rows = []
    hdr = (f"{'log':<28} {'contact':<8} {'config':<16} {'x':>6} {'y':>6} {'z':>6} {'|p|':>6} "
           f"{'roll':>6} {'pitch':>6} {'drift%':>6} {'wall s':>7} {'cpu s':>7} {'RTF':>6}")
    print(f"load average at start: {os.getloadavg()}")
    print("position RMSE in mm, orientation RMSE in deg; RTF = log duration / estimator CPU time")
    print(hdr)
    print("-" * len(hdr))
    for path in _logs(args):
        log, _ = load_log(path, robot)
        for contact in args.contacts:
            inputs = prepare_inputs(log, robot, contact_probabilities(log, robot, contact))
            dur = inputs.duration_s
            for cname in args.configs:
                run_inputs = inputs
                if cname.endswith("-p0.03"):
                    run_inputs = prepare_inputs(log, robot, contact_probabilities(log, robot, contact, p_scale=0.03))
                est_name, weighting, opts = CONFIGS[cname]
                opts = dict(opts)
                if est_name.startswith("graph") and not args.covariance:
                    opts["covariance"] = False
                est = make_estimator(robot, est_name, weighting, opts)
                w0, c0 = time.perf_counter(), time.process_time()
                try:
                    traj = est.run(run_inputs)
                except Exception as e:  # noqa: BLE001 - a failure is a figure too: print it and go on
                    print(f"{path.stem:<28} {contact:<8} {cname:<16} FAILED: {type(e).__name__}: {e}", flush=True)
                    rows.append(dict(log=str(path), contact=contact, config=cname, error=str(e)))
                    continue
                wall, cpu = time.perf_counter() - w0, time.process_time() - c0
                m = score(traj, log, realtime_factor=dur / cpu)
                p, o = m["position_rmse_m"], m["orientation_rmse_deg"]
                pn = float(np.sqrt(p["x"] ** 2 + p["y"] ** 2 + p["z"] ** 2))
                print(f"{path.stem:<28} {contact:<8} {cname:<16} {p['x'] * 1e3:6.1f} {p['y'] * 1e3:6.1f} "
                      f"{p['z'] * 1e3:6.1f} {pn * 1e3:6.1f} {o['roll']:6.3f} {o['pitch']:6.3f} {m['drift_pct']:6.2f} "
                      f"{wall:7.1f} {cpu:7.1f} {dur / cpu:6.1f}", flush=True)
                info = {k: v for k, v in traj.info.items() if isinstance(v, (int, float, str))}
                rows.append(dict(log=str(path), contact=contact, config=cname, estimator=est_name,
                                 weighting=weighting, options=opts, duration_s=dur, wall_s=wall, cpu_s=cpu,
                                 position_rmse_norm_m=pn, metrics=m, info=info))
    print(summarize(rows))
    if args.json:
        from serow_lcd.results import atomic_write_text

        atomic_write_text(args.json, json.dumps(rows, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
