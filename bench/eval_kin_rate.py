"""Accuracy and CPU time of the EKF against the rate of its kinematic update (every joint sample or at most
N Hz), on logs with mocap, per contact source; the default rate is chosen from this table.

    PYTHONPATH=. python bench/eval_kin_rate.py --logs A.bag,B.bag,... [--rates 0,100] [--contacts lcd,truth]
                                               [--backend numba]

Rate 0 means every joint sample. Prints one row per log, contact source and rate (position RMSE, yaw RMSE,
ATE after SE(3) alignment, RPE over 1 s, drift, CPU microseconds per IMU sample of the whole run) and the
mean over the logs. Logs: ``serow-lcd simulate --scenario S --duration 60 --seed K --out X.bag``.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", required=True, help="comma-separated logs with mocap")
    ap.add_argument("--rates", default="0,100", help="kinematic update rates in Hz, 0 = every joint sample")
    ap.add_argument("--contacts", default="lcd,truth")
    ap.add_argument("--backend", default=None, help="numpy | numba (default: SEROW_LCD_BACKEND, else numba)")
    args = ap.parse_args(argv)
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.common import load_robot
    from serow_lcd.pipeline.run import run

    robot = load_robot("talos")
    rates = [float(r) for r in args.rates.split(",")]
    contacts = args.contacts.split(",")
    cols = ("pos RMSE [m]", "yaw RMSE [deg]", "ATE SE3 [m]", "RPE 1 s [m]", "drift [%]", "CPU us / IMU sample")
    print(f"load average at start: {os.getloadavg()[0]:.2f}")
    print("| log | contact | kinematic update | " + " | ".join(cols) + " |")
    print("|---|---|---|" + "---:|" * len(cols))
    acc: dict = {}
    for path in args.logs.split(","):
        log = read_log(path, config=robot.config)
        for contact in contacts:
            for hz in rates:
                opts = {"kin_update_hz": hz or None}
                if args.backend:
                    opts["backend"] = args.backend
                t0 = time.process_time()
                m = run(log, contact=contact, estimator_options=opts).metrics
                cpu = (time.process_time() - t0) / len(log.base_imu) * 1e6
                p = m["position_rmse_m"]
                vals = (float(np.sqrt(p["x"] ** 2 + p["y"] ** 2 + p["z"] ** 2)), m["orientation_rmse_deg"]["yaw"],
                        m["ate_m"]["se3"], m["rpe_1s_m"], m["drift_pct"], cpu)
                label = "every joint sample" if not hz else f"{hz:g} Hz"
                acc.setdefault((contact, label), []).append(vals)
                print(f"| {os.path.basename(path)} | {contact} | {label} | " +
                      " | ".join(f"{v:.4f}" if i < 5 else f"{v:.0f}" for i, v in enumerate(vals)) + " |", flush=True)
    print("\nmean over the logs:")
    print("| contact | kinematic update | " + " | ".join(cols) + " |")
    print("|---|---|" + "---:|" * len(cols))
    for (contact, label), rows in acc.items():
        mean = np.mean(np.array(rows), axis=0)
        print(f"| {contact} | {label} | " + " | ".join(f"{v:.4f}" if i < 5 else f"{v:.0f}" for i, v in enumerate(mean))
              + " |")
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
