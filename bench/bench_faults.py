"""Estimators through sensor faults (issue #13): base position RMSE against mocap on a log, clean and with each
fault injected once, with the fault handling off ("old": the estimators as they were before it) and on
("new"), side by side in one run.

    PYTHONPATH=. python bench/bench_faults.py [--log data/talos_mixed_friction_20s.bag] [--estimators ekf,graph]
                                              [--contact lcd] [--at 8] [--faults imu_gap,joint_gap,...]
                                              [--seed 0] [--json OUT]

Faults (``serow_lcd.faults``), injected at ``--at`` seconds from the log's start (several values: one row
per placement): ``imu_gap`` base IMU silent for 2 s; ``joint_gap`` joint_states silent for 2 s; ``joint_delay``
joint stamps 30 ms late (new: compensated with ``run(..., time_offsets_s={"joint_states": 0.03})``, the
injected offset; ``joint_delay_25ms`` compensated with 25 ms: how much a 5 ms error in a measured offset costs);
``imu_clip`` base accelerometer clipped at +-2 g; ``ft_dropout`` left F/T silent for 0.5 s; ``ft_spikes`` 20
single-sample spikes of 500 N / 50 N m on each F/T (``--seed``); ``knee_frozen`` the left knee encoder frozen
for 3 s. Old: estimator options ``faults="off"`` (and, for the graph, no extra LM iterations and no fallback:
``retry_iterations=0, unconverged="keep"``), no time-offset compensation. Every run is
``serow_lcd.pipeline.run.run`` on the faulted Log; RMSE is ``ate_m.initial`` (the README's "pos RMSE"). The
ratio is faulted / clean of the same column; targets from issue #13. Last column: the graph's LM iterations
(and whether it converged), or the EKF's slip-gated foot updates (``info["gated"]``). The clean rows must agree old vs new
(the handling must not change a clean log): their largest position difference is printed.
"""
from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from serow_lcd import faults as F
from serow_lcd.geometry.frames import GRAVITY_M_S2
from serow_lcd.io import read_log
from serow_lcd.pipeline.common import load_robot
from serow_lcd.pipeline.run import run

DEFAULT_LOG = "data/talos_mixed_friction_20s.bag"
OLD_OPTIONS = {"ekf": {"faults": "off"}, "graph-fixed-lag": {"faults": "off"},
               "graph": {"faults": "off", "retry_iterations": 0, "unconverged": "keep"}}
CLIP_M_S2 = 2.0 * GRAVITY_M_S2


def faults_table(seed: int) -> dict:
    """name -> (description, inject(log, at_s) -> Log, new-column time offsets, target ratio or None)."""
    return {
        "imu_gap": ("IMU silent for 2 s", lambda lg, at: F.drop(lg, "base_imu", at, 2.0), None, 2.0),
        "joint_gap": ("joint_states silent for 2 s", lambda lg, at: F.drop(lg, "joint_states", at, 2.0), None, 1.5),
        "joint_delay": ("joints 30 ms late (compensated 30 ms)", lambda lg, at: F.delay(lg, "joint_states", 0.03),
                        {"joint_states": 0.03}, 1.3),
        "joint_delay_25ms": ("joints 30 ms late (compensated 25 ms: sensitivity)",
                             lambda lg, at: F.delay(lg, "joint_states", 0.03), {"joint_states": 0.025}, None),
        "imu_clip": ("IMU accel clipped at 2 g", lambda lg, at: F.clip_imu(lg, CLIP_M_S2), None, 1.3),
        "ft_dropout": ("left F/T silent for 0.5 s", lambda lg, at: F.drop(lg, "ft/left", at, 0.5), None, None),
        "ft_spikes": ("20 F/T spikes per foot", lambda lg, at: F.spikes(lg, "ft", 20, seed=seed), None, None),
        "knee_frozen": ("left knee encoder frozen 3 s",
                        lambda lg, at: F.freeze_joint(lg, "leg_left_4_joint", at, 3.0), None, None),
    }


PLACED = ("imu_gap", "joint_gap", "ft_dropout", "knee_frozen")  # the faults --at moves


def one(log, estimator: str, contact: str, options: dict | None, offsets: dict | None) -> dict:
    t = time.perf_counter()
    res = run(log, estimator=estimator, contact=contact, estimator_options=options, time_offsets_s=offsets)
    tr = res.trajectory
    return {"rmse_m": float(res.metrics["ate_m"]["initial"]), "wall_s": time.perf_counter() - t,
            "p_wb": tr.p_wb, "t_ns": tr.t_ns, "lm_converged": tr.info.get("lm_converged"),
            "lm_iterations": tr.info.get("lm_iterations"), "lm_fallback": tr.info.get("lm_fallback"),
            "gated": tr.info.get("gated")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--log", default=DEFAULT_LOG)
    ap.add_argument("--estimators", default="ekf,graph")
    ap.add_argument("--contact", default="lcd")
    ap.add_argument("--at", type=float, nargs="+", default=[8.0], help="fault start(s), s from the log start")
    ap.add_argument("--faults", default=None, help="comma-separated subset (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    robot = load_robot("talos")
    log = read_log(args.log, config=robot.config)
    table = faults_table(args.seed)
    names = args.faults.split(",") if args.faults else list(table)
    unknown = sorted(set(names) - set(table))
    if unknown:
        ap.error(f"unknown fault(s) {', '.join(unknown)} (known: {', '.join(table)})")
    print(f"log {args.log} ({log.duration_s:.1f} s), contact {args.contact}, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"imu_clip: {F.clipped_count(log, CLIP_M_S2)} base-IMU samples beyond +-{CLIP_M_S2:.2f} m/s^2")
    rows, out = [], []
    for est in args.estimators.split(","):
        if est not in OLD_OPTIONS:
            ap.error(f"--estimators: {est} has no fault handling to switch off (known: {', '.join(OLD_OPTIONS)})")
        old_opt = OLD_OPTIONS[est]
        clean_old = one(log, est, args.contact, old_opt, None)
        clean_new = one(log, est, args.contact, None, None)
        same = clean_old["p_wb"].shape == clean_new["p_wb"].shape and np.array_equal(clean_old["t_ns"], clean_new["t_ns"])
        diff = float(np.max(np.abs(clean_old["p_wb"] - clean_new["p_wb"]))) if same else float("nan")
        print(f"{est}: clean log old vs new, largest position difference {diff:.2e} m")
        rows.append((est, "clean", "", clean_old, clean_new, None, clean_old, clean_new))
        for name in names:
            desc, inject, offsets, target = table[name]
            for at in (args.at if name in PLACED else args.at[:1]):
                faulted = inject(log, at)
                r_old = one(faulted, est, args.contact, old_opt, None)
                r_new = one(faulted, est, args.contact, None, offsets)
                where = f"{at:g} s" if name in PLACED else ""
                rows.append((est, name, where, r_old, r_new, target, clean_old, clean_new))
                print(f"  {est} {name} {where}: old {r_old['rmse_m']:.4f} m, new {r_new['rmse_m']:.4f} m", flush=True)
    print()
    print("| estimator | fault | at | clean old [m] | faulted old [m] | ratio old | clean new [m] | faulted new [m] "
          "| ratio new | target | LM (graph) or slip-gated updates (EKF), old / new |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for est, name, where, r_old, r_new, target, c_old, c_new in rows:
        ro, rn = r_old["rmse_m"] / c_old["rmse_m"], r_new["rmse_m"] / c_new["rmse_m"]
        lm = ""
        if r_old["lm_converged"] is not None:
            def lm_text(r):
                s = f"{r['lm_iterations']} it" + ("" if r["lm_converged"] else " unconverged")
                return s + (f", {r['lm_fallback']}" if r["lm_fallback"] else "")
            lm = f"{lm_text(r_old)} / {lm_text(r_new)}"
        elif r_old["gated"] is not None:
            lm = f"gated {r_old['gated']} / {r_new['gated']}"
        ok = "" if target is None else (f"<= {target:g}" + (" ok" if rn <= target else " MISSED"))
        desc = "clean" if name == "clean" else table[name][0]
        print(f"| {est} | {desc} | {where} | {c_old['rmse_m']:.4f} | {r_old['rmse_m']:.4f} | {ro:.2f} | "
              f"{c_new['rmse_m']:.4f} | {r_new['rmse_m']:.4f} | {rn:.2f} | {ok} | {lm} |")
        out.append({"estimator": est, "fault": name, "at": where, "clean_old_m": c_old["rmse_m"],
                    "old_m": r_old["rmse_m"], "clean_new_m": c_new["rmse_m"], "new_m": r_new["rmse_m"],
                    "ratio_old": ro, "ratio_new": rn, "target": target, "lm_old": r_old["lm_converged"],
                    "lm_new": r_new["lm_converged"]})
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"log": args.log, "contact": args.contact, "seed": args.seed, "rows": out}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
