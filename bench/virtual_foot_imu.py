"""The virtual foot IMU against the simulator's real foot IMUs: RMS difference per axis, contact recalls and
the EKF position error with the real and with the virtual foot IMU.

    python bench/virtual_foot_imu.py [LOG ...] [--model NAME] [--cutoffs 4,8,15]

Default logs: the bundled ``data/talos_mixed_friction_20s.bag`` and ``/tmp/serow_lcd_vimu/mixed_s7_20s.bag``
(made here if missing: ``serow-lcd simulate --scenario mixed-friction --duration 20 --seed 7``). Per log and
foot: RMS of (virtual - real) per axis of the gyro (rad/s) and of the accelerometer (m/s^2), over every sample
and over loaded stance (stable label, Fz >= W/2), and after a 5 Hz low-pass of both (the slow part). Then per
log: SC / UC / slip recall of ``lcd`` (feet pooled, every F/T sample, p >= 0.5) and the EKF position RMSE
(``serow-lcd run LOG --contact lcd``) with the real foot IMU and with the log's foot IMU removed (``auto``
then uses the virtual one). ``--cutoffs`` also prints the accelerometer RMS for other derivative cutoffs.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SIM = Path("/tmp/serow_lcd_vimu/mixed_s7_20s.bag")


def _default_logs() -> list[Path]:
    if not SIM.is_file():
        SIM.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "serow_lcd", "simulate", "--scenario", "mixed-friction", "--duration",
                        "20", "--seed", "7", "--out", str(SIM)], check=True, cwd=ROOT, capture_output=True)
    return [ROOT / "data" / "talos_mixed_friction_20s.bag", SIM]


def rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(x) ** 2, axis=0)) if len(x) else np.full(3, np.nan)


def main() -> None:
    from serow_lcd.estimation.api import run

    from serow_lcd.contact import get_source
    from serow_lcd.contact.base import nearest_labels
    from serow_lcd.contact.metrics import contact_metrics
    from serow_lcd.contact.robustness import loaded_stance_mask
    from serow_lcd.contact.virtual_imu import (
        DEFAULT_CUTOFF_HZ,
        _lowpass1,
        virtual_foot_imu,
    )
    from serow_lcd.io import read_log
    from serow_lcd.robot import Robot

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="*", help="simulated TALOS logs with foot IMUs and labels")
    ap.add_argument("--model", default=None, help="LCD model (default: the package default)")
    ap.add_argument("--cutoffs", default="", help="comma list of other accelerometer derivative cutoffs (Hz)")
    args = ap.parse_args()
    logs = [Path(p) for p in args.logs] or _default_logs()
    rb = Robot("talos")
    tau5 = 1.0 / (2 * np.pi * 5.0)
    print(f"== virtual minus real foot IMU, RMS per axis (x y z); derivative cutoff {DEFAULT_CUTOFF_HZ} Hz")
    print(f"{'log':<28}{'foot':<7}{'rows':<14}{'gyro [rad/s]':>24}{'accel [m/s^2]':>24}")
    loaded = {}
    for path in logs:
        log = read_log(path, config="talos")
        virt = virtual_foot_imu(log, rb)
        for foot in log.feet:
            real, v = log.foot_imu[foot], virt[foot]
            m = loaded_stance_mask(log, foot, real.t_ns, rb.weight_n)
            t = real.t_s

            def slow(x, t=t):
                return _lowpass1(t, _lowpass1(t, x, tau5), tau5)
            for rows, sel, dw, da in (
                    ("all", slice(None), v.omega - real.omega, v.accel - real.accel),
                    ("loaded stance", m, v.omega - real.omega, v.accel - real.accel),
                    ("all, 5 Hz", slice(None), slow(v.omega) - slow(real.omega), slow(v.accel) - slow(real.accel))):
                g, a = rms(dw[sel]), rms(da[sel])
                print(f"{path.stem[:27]:<28}{foot:<7}{rows:<14}{' '.join(f'{x:7.4f}' for x in g):>24}"
                      f"{' '.join(f'{x:7.3f}' for x in a):>24}")
            print(f"{'':<28}{foot:<7}{'(real std)':<14}{' '.join(f'{x:7.4f}' for x in real.omega.std(0)):>24}"
                  f"{' '.join(f'{x:7.3f}' for x in real.accel.std(0)):>24}")
            loaded[(path, foot)] = m
        for fc in [float(c) for c in args.cutoffs.split(",") if c.strip()]:
            vc = virtual_foot_imu(log, rb, cutoff_hz=fc)
            a = np.mean([rms(vc[f].accel - log.foot_imu[f].accel) for f in log.feet], axis=0)
            print(f"{path.stem[:27]:<28}{'both':<7}{f'cutoff {fc:g} Hz':<14}{'':>24}{' '.join(f'{x:7.3f}' for x in a):>24}")

    print("\n== contact (lcd, every F/T sample, p >= 0.5) and EKF with the real and the virtual foot IMU")
    print(f"{'log':<28}{'foot IMU':<10}{'SC':>7}{'UC':>7}{'slip':>7}{'loaded SC':>11}{'EKF pos RMSE [m]':>18}"
          f"{'x':>8}{'y':>8}{'z':>8}")
    for path in logs:
        log = read_log(path, config="talos")
        for mode, lg in (("real", log), ("virtual", replace(log, foot_imu={}))):
            src = get_source("lcd", rb, model=args.model)
            probs = src.batch(lg)
            p = np.concatenate([probs.p_stable[f] for f in probs.feet])
            y = np.concatenate([nearest_labels(log, f, probs.t_ns[f]) for f in probs.feet])
            mk = np.concatenate([loaded[(path, f)] for f in probs.feet])
            m = contact_metrics(p, y)
            r = run(lg, estimator="ekf", contact="lcd", model=args.model, robot=rb)
            e = r.metrics["position_rmse_m"]
            tot = float(np.sqrt(sum(v ** 2 for v in e.values())))
            print(f"{path.stem[:27]:<28}{mode:<10}{100 * m['sc_recall']:7.1f}{100 * m['uc_recall']:7.1f}"
                  f"{100 * m['slip_recall']:7.1f}{100 * np.mean(p[mk] >= 0.5):11.1f}{tot:18.4f}"
                  f"{e['x']:8.4f}{e['y']:8.4f}{e['z']:8.4f}")
    print("   (lcd model: " + (args.model or "the package default") + "; 'loaded SC' = share of loaded stance "
          "samples (stable, Fz >= W/2) called stable)")


if __name__ == "__main__":
    main()
