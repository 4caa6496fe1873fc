"""The whole-body control rate against what the sensors see: for each rate, one walk (noise-free signals kept)
and the RMS of the content above 40 Hz of the base and foot accelerometers, the F/T force and the joint torques,
with the frequency of the strongest line above 40 Hz in the base accelerometer, plus the walk's figures.

    python bench/sim_control_rate.py [--rates 500 250 200 100] [--duration 10] [--seed 1] [--scenario mixed-friction]

A control update changes the joint targets' slope and steps the held feedforward torques, so each rate leaves
its own ripple in the measurements; 500 Hz is the rate of the releases before 200 Hz became the default.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from serow_lcd.sim.api import SENSOR_RATE_HZ, simulate


def _above(x: np.ndarray, f0_hz: float = 40.0):
    """RMS per column of the content of ``x`` above ``f0_hz``, and the frequency of its strongest line there."""
    X = np.fft.rfft(x - x.mean(axis=0), axis=0)
    f = np.fft.rfftfreq(len(x), 1.0 / SENSOR_RATE_HZ)
    X[f < f0_hz] = 0.0
    peak = float(f[np.argmax(np.abs(X).sum(axis=1))])
    return np.sqrt(np.mean(np.fft.irfft(X, n=len(x), axis=0) ** 2, axis=0)), peak


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", nargs="+", type=float, default=[500.0, 250.0, 200.0, 100.0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenario", default="mixed-friction")
    a = ap.parse_args(argv)
    print(f"{a.scenario}, seed {a.seed}, {a.duration:g} s; RMS above 40 Hz (noise-free); load {os.getloadavg()[0]:.1f}")
    print(f"{'rate_hz':>8}{'base_acc m/s2 (x y z)':>24}{'peak_hz':>9}{'foot_acc m/s2':>22}{'F/T force N':>22}"
          f"{'tau_max Nm':>11}{'path_m':>8}{'fell':>6}{'slip%':>7}")
    for rate in a.rates:
        r = simulate(a.scenario, a.duration, a.seed, progress=False, keep_truth=True, control_rate_hz=rate)
        tr = r.truth
        base, peak = _above(tr["base_imu_accel"])
        foot, _ = _above(tr["left_foot_imu_accel"])
        ft, _ = _above(tr["left_ft_force"])
        tau, _ = _above(tr["tau"])
        fmt = lambda v, d: " ".join(f"{x:.{d}f}" for x in v)  # noqa: E731
        print(f"{rate:>8g}{fmt(base, 3):>24}{peak:>9.0f}{fmt(foot, 2):>22}{fmt(ft, 1):>22}{tau.max():>11.2f}"
              f"{r.distance_m:>8.2f}{r.fell!s:>6}{100 * r.label_shares['all']['slip']:>6.1f}%", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
