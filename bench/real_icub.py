"""Accuracy on the real iCub log (both feet still, CoM sway, Vicon): every estimator with the force-based
contact sources, the leg-odometry baseline beside them, and what each cause of error costs.

    python bench/real_icub.py [--log ../shared/datasets/icub-real/com_sinusoid.bag] [--robot icub_genova04]

Without the shared log it runs on the bundled 6 s excerpt (data/icub_com_sinusoid_6s.bag). Deterministic
(no random numbers; the estimators are deterministic). Prints two Markdown tables:

1. estimator x contact (lcd: virtual foot IMU and the normal-force model; threshold, schmitt) with the shipped config and the defaults: position RMSE per axis
   (mm) and orientation RMSE per Euler angle (deg) against the Vicon, with the initial-pose alignment only
   (serow_lcd.evaluation.metrics), the EKF's slip-gate count and the real-time factor;
2. the causes (``--contact threshold``), each undone alone: the stamps as written (``--stamps keep``), the
   IMU and encoder noise of the TALOS config instead of the values measured on this robot, the slip gate
   off (EKF).
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy loads its BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import copy
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "icub-real" / "com_sinusoid.bag"
EXCERPT = ROOT / "data" / "icub_com_sinusoid_6s.bag"
ESTIMATORS = ("ekf", "graph", "graph-fixed-lag", "leg-odometry")
NOISE_KEYS = ("accel_noise_m_s2_sqrt_hz", "gyro_noise_rad_s_sqrt_hz", "encoder_noise_rad")


def _row(name: str, contact: str, res) -> str:
    m = res.metrics
    p, o = m["position_rmse_m"], m["orientation_rmse_deg"]
    gated = res.info.get("gated", "-")
    return (f"| {name} | {contact} | {p['x'] * 1e3:.2f} | {p['y'] * 1e3:.2f} | {p['z'] * 1e3:.2f} | "
            f"{o['roll']:.3f} | {o['pitch']:.3f} | {o['yaw']:.3f} | {gated} | {res.realtime_factor:.1f} |")


HEAD = ("| estimator | contact | x [mm] | y [mm] | z [mm] | roll [deg] | pitch [deg] | yaw [deg] | gated | "
        "x real time |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=str(SHARED if SHARED.exists() else EXCERPT))
    ap.add_argument("--robot", default="icub_genova04")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.run import run
    from serow_lcd.robot import Robot, RobotConfig

    robot = Robot(args.robot)
    log = read_log(args.log, config=robot.config)
    print(f"log {args.log} ({log.duration_s:.1f} s), robot config {robot.config.source}\n")
    print(HEAD)
    for est in ESTIMATORS:
        for contact in ("lcd", "threshold", "schmitt"):
            print(_row(est, contact, run(log, estimator=est, contact=contact, robot=robot)), flush=True)

    cfg = copy.deepcopy(robot.config)
    talos = RobotConfig.load("talos").noise
    cfg.noise = dict(cfg.noise, **{k: talos[k] for k in NOISE_KEYS})
    talos_noise = Robot(cfg)
    print("\nCauses, each undone alone (contact threshold):\n")
    print(HEAD.replace("| estimator |", "| estimator, setting |"))
    for est in ("ekf", "graph"):
        cases = [("shipped config, defaults", {}, robot, "repair"),
                 ("stamps as written (--stamps keep)", {}, robot, "keep"),
                 ("TALOS IMU and encoder noise", {}, talos_noise, "repair")]
        if est == "ekf":
            cases.append(("slip gate off", {"gate": None}, robot, "repair"))
        for name, opts, rob, stamps in cases:
            res = run(log, estimator=est, contact="threshold", robot=rob, estimator_options=opts or None,
                      stamps=stamps)
            print(_row(f"{est}: {name}", "threshold", res), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
