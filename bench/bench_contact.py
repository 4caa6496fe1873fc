"""Contact-source timings: LCD inference (streaming and batched, numpy), the baselines, and LCD training.

    python bench/bench_contact.py            # inference timings + one training run of the shipped recipe
    python bench/bench_contact.py --no-train # inference only

Fixed seed; OpenBLAS limited to one thread (set before numpy is imported), as on the estimator's core.
Prints a table: us per sample (median of 5 repeats). Targets (issue 4): streaming <= 20 us, batched <= 2 us,
training <= 60 s.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time
from pathlib import Path

import numpy as np

from serow_lcd.geometry.frames import GRAVITY_W

ROOT = Path(__file__).resolve().parents[1]


def _median_us(fn, n_items: int, repeats: int = 5) -> tuple[float, float]:
    """(wall, CPU) microseconds per item, medians over ``repeats`` runs. On a shared machine the CPU time
    (time.process_time) is the figure that does not count time spent waiting for the core."""
    ts, cs = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    return float(np.median(ts)) / n_items * 1e6, float(np.median(cs)) / n_items * 1e6


def _log(n: int, seed: int = 0):
    from serow_lcd.io.lcd_csv import read_lcd_csv
    from serow_lcd.log import ImuStream, JointStream, Log, WrenchStream

    X, _ = read_lcd_csv(ROOT / "data" / "lcd" / "ATLAS_21k_02ground.csv")
    X = X[:n]
    t = (np.arange(len(X)) * 10_000_000).astype(np.int64)
    g = -GRAVITY_W
    ft = {f: WrenchStream(t, force=X[:, :3], torque=X[:, 3:6]) for f in ("left", "right")}
    imu = {f: ImuStream(t, accel=X[:, 6:9] + g, omega=X[:, 9:12]) for f in ("left", "right")}
    return Log(base_imu=ImuStream(t, omega=np.zeros((len(t), 3)), accel=np.zeros((len(t), 3))),
               joints=JointStream(t, names=("j",), q=np.zeros((len(t), 1))), ft=ft, foot_imu=imu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-train", action="store_true", help="skip the training run")
    ap.add_argument("--samples", type=int, default=10000, help="samples per foot for the batched timings")
    args = ap.parse_args()

    import torch

    from serow_lcd.contact import foot_samples, get_source
    from serow_lcd.contact.model import load_model
    from serow_lcd.contact.train import torch_from_model
    from serow_lcd.robot import Robot

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    robot = Robot("talos")
    print(f"load average at start: {os.getloadavg()[0]:.2f}")
    rows = []
    for name in ("lcd-atlas", "lcd-atlas-reduced"):
        m = load_model(name)
        Z = np.abs(rng.normal(0, 0.3, (args.samples, len(m.features))))
        z1 = Z[:2000]
        rows.append((f"{name}: numpy forward, one sample", _median_us(lambda m=m, z1=z1: [m.predict_one_scaled(z) for z in z1], len(z1))))
        rows.append((f"{name}: numpy forward, batch of {len(Z)} (float32)", _median_us(lambda m=m, Z=Z: m.predict_scaled(Z), len(Z))))
        rows.append((f"{name}: numpy forward, batch of {len(Z)} (float64)", _median_us(lambda m=m, Z=Z: m.predict_scaled(Z, exact=True), len(Z))))
        net = torch_from_model(m)
        Zt = torch.from_numpy(Z.astype(np.float32))
        with torch.no_grad():
            rows.append((f"{name}: torch forward, batch (reference)", _median_us(lambda net=net, Zt=Zt: net(Zt), len(Z))))
            zt1 = [torch.from_numpy(z.astype(np.float32))[None] for z in z1[:500]]
            rows.append((f"{name}: torch forward, one sample (reference)", _median_us(lambda net=net, zt1=zt1: [net(z) for z in zt1], len(zt1))))

    log = _log(args.samples)
    s = foot_samples(log, "left")
    k = 2000
    for src_name in ("lcd", "lcd-reduced", "threshold", "schmitt", "fcm"):
        src = get_source(src_name, robot)

        def stream(src=src):
            src.reset()
            for i in range(k):
                src.step("left", int(s.t_ns[i]), s.f_ft[i], s.tau_ft[i], s.accel_foot[i], s.omega_foot[i])
        rows.append((f"source {src_name}: step() per sample (incl. features, IMU debias)", _median_us(stream, k)))
        rows.append((f"source {src_name}: batch(log) per sample (2 feet)", _median_us(lambda src=src: src.batch(log), 2 * len(s.t_ns))))

    print(f"load average after the timings: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'what':<70}{'wall us/sample':>15}{'CPU us/sample':>15}")
    print("-" * 100)
    for what, (us, cpu) in rows:
        print(f"{what:<70}{us:15.2f}{cpu:15.2f}")

    if not args.no_train:
        from serow_lcd.contact.features import FEATURES
        from serow_lcd.contact.train import fit_lcd, load_training_files

        X, y, _, _ = load_training_files([ROOT / "data" / "lcd" / "ATLAS_21k_02ground.csv"])
        t0, c0 = time.perf_counter(), time.process_time()
        _, facts = fit_lcd(X, y, FEATURES, seed=0)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(f"\ntraining lcd-atlas recipe (ATLAS_21k_02ground, {facts['rows_used']} rows, 30 epochs, batch 16, "
              f"1 torch thread): {total:.1f} s wall ({facts['train_time_s']:.1f} s in the epoch loop), "
              f"{cpu:.1f} s CPU; load average now {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
