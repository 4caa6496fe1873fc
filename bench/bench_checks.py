"""What ``serow-lcd check`` says about known faults injected into a log, and what a joint clock offset costs
the EKF (the reason for ``OFFSET_WARN_S`` / ``OFFSET_ERROR_S``).

    python bench/bench_checks.py [--log data/talos_mixed_friction_20s.bag] [--robot talos] [--no-ekf]

Deterministic (no random numbers). Prints two tables: fault -> the finding that names it, its level and the
measured value; joint delay -> the measured offset and the EKF's position RMSE (contact source ``truth``,
so that only the kinematic timing changes).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from serow_lcd import faults as F
from serow_lcd.diagnostics import check_log
from serow_lcd.io import read_log
from serow_lcd.robot import Robot

CASES = [  # (name, fault, finding id, value key, unit)
    ("none", lambda log: log, None, None, ""),
    ("IMU mount rotated 90 deg about x", lambda log: F.imu_mount(log, (np.pi / 2, 0, 0)), "imu.mount",
     "angle_deg", "deg"),
    ("IMU mount rotated 90 deg about the vertical", lambda log: F.imu_mount(log, (0, 0, np.pi / 2)), "imu.mount",
     "angle_deg", "deg"),
    ("IMU mount rotated 5 deg about y", lambda log: F.imu_mount(log, (0, np.radians(5), 0)), "imu.mount",
     "angle_deg", "deg"),
    ("left F/T sign flipped", F.ft_sign, "ft.sign", "angle_from_sole_z_deg", "deg"),
    ("F/T feet swapped", F.ft_swap, "ft.feet", "agreement", ""),
    ("F/T forces x1.2 (mass 20 % off)", F.ft_scale, "ft.mass", "ratio", ""),
    ("leg_left_4_joint missing", F.drop_joint, "joints.missing", None, ""),
    ("joint stamps 30 ms late", lambda log: F.delay(log, "joints", 0.03), "clock.joints_imu", "offset_s", "s"),
    ("joint stamps 12 ms early", lambda log: F.delay(log, "joints", -0.012), "clock.joints_imu", "offset_s", "s"),
    ("joint stamps 1 s late", lambda log: F.delay(log, "joints", 1.0), "clock.joints_imu", "offset_s", "s"),
    ("mocap stamps 20 ms late", lambda log: F.delay(log, "mocap", 0.02), "clock.mocap_imu", "offset_s", "s"),
    ("IMU at 10 Hz", F.decimate_imu, "streams.rate", "rate_hz", "Hz"),
    ("IMU stops at 5 s", F.stop, "streams.coverage", "end_s", "s"),
    ("mocap in mm", F.mocap_scale, "mocap.units", "scale", ""),
    ("joints in degrees", F.joints_in_degrees, "joints.degrees", "max_abs", ""),
    ("accelerometer in g", F.accel_in_g, "imu.accel_units", "accel_norm", ""),
    ("gyro in deg/s", F.gyro_in_degrees, "imu.gyro_units", "scale", ""),
]


def fault_table(log, robot) -> None:
    print("| fault | finding | level | measured | other errors | check time [s] |")
    print("|---|---|---|---:|---|---:|")
    for name, fault, fid, key, unit in CASES:
        t = time.perf_counter()
        rep = check_log(fault(log), robot, source=name)
        dt = time.perf_counter() - t
        hit = rep.find(fid) if fid else []
        level = hit[0].level if hit else "-"
        value = hit[0].values.get(key) if (hit and key) else None
        shown = "-" if value is None else (f"{value * 1e3:.1f} ms" if unit == "s" and "offset" in key else
                                           f"{value:.3g} {unit}".strip())
        sig = hit[0].values.get("sigma_s") if hit else None
        if sig is not None and np.isfinite(sig):
            shown += f" +- {sig * 1e3:.1f} ms"
        others = sorted({f.id for f in rep.errors if f.id != fid})
        if fid is None:
            level, shown = f"{len(rep.errors)} errors, {len(rep.warnings)} warnings", "-"
        print(f"| {name} | {fid or '-'} | {level} | {shown} | {', '.join(others) or '-'} | {dt:.2f} |")


def ekf_table(log, robot) -> None:
    from serow_lcd.pipeline.run import run

    print("\n| joint delay [ms] | measured [ms] | level | EKF position RMSE [m] (truth contacts) |")
    print("|---:|---:|---|---:|")
    for ms in (0, 5, 10, 20, 30, 50):
        bad = F.delay(log, "joints", ms * 1e-3)
        res = run(bad, estimator="ekf", contact="truth", robot=robot, checks=False)
        f = next(x for x in res.checks["findings"] if x["id"] == "clock.joints_imu")
        v = f["values"]
        p = res.metrics["position_rmse_m"]
        rmse = float(np.sqrt(p["x"] ** 2 + p["y"] ** 2 + p["z"] ** 2))
        print(f"| {ms} | {v['offset_s'] * 1e3:.1f} +- {v['sigma_s'] * 1e3:.1f} | {f['level']} | {rmse:.4f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default="data/talos_mixed_friction_20s.bag")
    ap.add_argument("--robot", default="talos")
    ap.add_argument("--no-ekf", action="store_true", help="only the fault table")
    args = ap.parse_args()
    robot = Robot(args.robot)
    log = read_log(args.log, config=robot.config)
    fault_table(log, robot)
    if not args.no_ekf:
        ekf_table(log, robot)


if __name__ == "__main__":
    main()
