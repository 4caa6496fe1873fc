"""Accuracy of the EKF per contact source and weighting on 60 s simulated walks (fixed seeds).

    python bench/eval_estimators.py [--dir $SEROW_LCD_BENCH_LOGS] [--seeds 1,2,3] [--scenarios mixed-friction,ice]
                                    [--duration 60] [--estimator ekf] [--jobs 1]

Logs are ``DIR/{scenario}_{duration}s_seed{seed}.bag``, simulated first (``serow-lcd simulate``) when
missing. For every log: ``--contact`` lcd, schmitt, threshold, truth with ``--weighting prob``, plus lcd and
fcm (soft memberships) with ``binary`` (the 0/1 sources give identical results under both weightings, checked on one log), plus the
SEROW experiment: every probability scaled by 0.03 (``p_scale``), which a probability-aware estimator must
feel, plus lcd, schmitt and threshold with the EKF's slip gate off (``gate=None``: the filter before the gate,
side by side with it). Prints one Markdown table per log and the mean over logs per setting.
"""
from __future__ import annotations

import os
import tempfile

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy loads its BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

SETTINGS = [  # (contact, weighting, p_scale[, EKF options]); the last rows are the comparisons (old vs new)
    ("lcd", "prob", 1.0), ("lcd", "binary", 1.0), ("schmitt", "prob", 1.0), ("threshold", "prob", 1.0),
    ("truth", "prob", 1.0), ("truth", "prob", 0.03), ("lcd", "prob", 0.03), ("fcm", "prob", 1.0),
    ("fcm", "binary", 1.0),
    ("lcd", "prob", 1.0, {"gate": None}), ("schmitt", "prob", 1.0, {"gate": None}),
    ("threshold", "prob", 1.0, {"gate": None}),
]


def _simulate(path: Path, scenario: str, duration: float, seed: int) -> None:
    if path.exists():
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "serow_lcd", "simulate", "--scenario", scenario, "--duration",
                    str(duration), "--seed", str(seed), "--out", str(path), "--no-progress"], check=True)


def _eval_log(job):
    path, estimator, settings, opts = job
    import torch

    torch.set_num_threads(1)
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.run import run

    log = read_log(path)
    rows = []
    for contact, weighting, p_scale, *extra in settings:
        o = dict(opts or {}, **(extra[0] if extra else {}))
        if estimator != "ekf":
            o.pop("gate", None)
            if extra:
                continue
        res = run(log, estimator=estimator, contact=contact, weighting=weighting, p_scale=p_scale,
                  estimator_options=o or None)
        m = res.metrics
        pos = m["position_rmse_m"]
        pos_norm = float(np.sqrt(sum(v ** 2 for v in pos.values())))
        rows.append({"log": Path(path).stem, "contact": contact, "weighting": weighting, "p_scale": p_scale,
                     "gate": "off" if extra and extra[0].get("gate", 0.999) is None else "on",
                     "pos_rmse_m": pos_norm, "pos_rmse_pct": 100 * pos_norm / m["distance_m"],
                     "roll_deg": m["orientation_rmse_deg"]["roll"], "pitch_deg": m["orientation_rmse_deg"]["pitch"],
                     "yaw_deg": m["orientation_rmse_deg"]["yaw"], "ate_se3_m": m["ate_m"]["se3"],
                     "rpe_1s_m": m["rpe_1s_m"], "distance_m": m["distance_m"], "drift_pct": m["drift_pct"],
                     "rtf": res.realtime_factor})
        print(f"  {Path(path).stem} {_label(rows[-1])}: pos RMSE {pos_norm:.4f} m "
              f"({rows[-1]['pos_rmse_pct']:.2f} %)", file=sys.stderr, flush=True)
    return rows


def _label(r) -> str:
    s = f"{r['contact']} / {r['weighting']}"
    s += f" / p x{r['p_scale']:g}" if r["p_scale"] != 1.0 else ""
    return s + (" / no slip gate" if r.get("gate") == "off" else "")


HEAD = ("| setting | position RMSE [m] | % of distance | roll RMSE [deg] | pitch RMSE [deg] | yaw RMSE [deg] | "
        "ATE SE(3) [m] | RPE 1 s [m] | drift [%] | real-time factor |")
SEP = "|---|---|---|---|---|---|---|---|---|---|"


def _row(label, r) -> str:
    return (f"| {label} | {r['pos_rmse_m']:.4f} | {r['pos_rmse_pct']:.2f} | {r['roll_deg']:.3f} | {r['pitch_deg']:.3f} | "
            f"{r['yaw_deg']:.3f} | {r['ate_se3_m']:.4f} | {r['rpe_1s_m']:.4f} | {r['drift_pct']:.2f} | {r['rtf']:.1f}x |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dir", default=os.environ.get("SEROW_LCD_BENCH_LOGS", os.path.join(tempfile.gettempdir(), "serow-lcd-bench-logs")))
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--scenarios", default="mixed-friction,ice")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--estimator", default="ekf")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--kin-update-hz", type=float, default=None,
                    help="ekf: kinematic update rate in Hz (default: the EKF's, 100; 0: every joint sample)")
    ap.add_argument("--settings", default=None,
                    help="subset, e.g. lcd/prob,lcd/binary (default: all, with the p x0.03 rows)")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    paths = []
    for seed in seeds:
        for sc in args.scenarios.split(","):
            p = Path(args.dir) / f"{sc}_{args.duration:g}s_seed{seed}.bag"
            _simulate(p, sc, args.duration, seed)
            paths.append(p)
    settings = SETTINGS
    if args.settings:
        want = set(args.settings.split(","))
        settings = [x for x in SETTINGS if f"{x[0]}/{x[1]}" in want and x[2] == 1.0 and len(x) == 3]
    opts = {} if args.kin_update_hz is None else {"kin_update_hz": args.kin_update_hz or None}
    jobs = [(str(p), args.estimator, settings, opts) for p in paths]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            results = list(ex.map(_eval_log, jobs))
    else:
        results = [_eval_log(j) for j in jobs]
    print(f"# {args.estimator} on {len(paths)} simulated walks of {args.duration:g} s "
          f"(scenarios {args.scenarios}, seeds {args.seeds}; options {opts or 'default'})\n")
    for rows in results:
        print(f"## {rows[0]['log']} (distance {rows[0]['distance_m']:.2f} m)\n")
        print(HEAD)
        print(SEP)
        for r in rows:
            print(_row(_label(r), r))
        print()
    for sc in args.scenarios.split(","):
        sel = [rows for rows in results if rows[0]["log"].startswith(sc)]
        print(f"## mean over {sc} seeds {args.seeds}\n")
        print(HEAD)
        print(SEP)
        for k in range(len(sel[0]) if sel else 0):
            rs = [rows[k] for rows in sel]
            mean = {key: float(np.mean([r[key] for r in rs])) for key in rs[0] if isinstance(rs[0][key], float)}
            print(_row(_label(rs[0]), mean))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
