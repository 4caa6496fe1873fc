"""Memory and time to load a long log: a 10-minute, 500 Hz TALOS-style log (every stream) per storage.

    python bench/bench_io.py [--minutes 10] [--storages bag,mcap]

Writes the log to a temporary directory, then reads it back in a fresh process and prints a table of the
file size, write time, read time and the reader's peak resident memory (target: within ~1 GB).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from serow_lcd.io import write_log
from serow_lcd.log import BaseStateStream, ImuStream, JointStream, LabelStream, Log, PoseStream, WrenchStream
from serow_lcd.robot import Robot


def make_log(minutes: float, rate_hz: float = 500.0, seed: int = 0) -> Log:
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 * rate_hz)
    t = 1_000_000_000 + (np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    names = Robot("talos").joint_names
    j = len(names)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    tm = t[::int(rate_hz // 200) or 1]
    return Log(
        base_imu=ImuStream(t_ns=t, omega=rng.normal(size=(n, 3)), accel=rng.normal(size=(n, 3)), frame_id="imu_link"),
        joints=JointStream(t_ns=t, names=names, q=rng.normal(size=(n, j)), v=rng.normal(size=(n, j)), tau=rng.normal(size=(n, j))),
        ft={f: WrenchStream(t_ns=t, force=rng.normal(size=(n, 3)), torque=rng.normal(size=(n, 3))) for f in ("left", "right")},
        foot_imu={f: ImuStream(t_ns=t, omega=rng.normal(size=(n, 3)), accel=rng.normal(size=(n, 3))) for f in ("left", "right")},
        mocap=PoseStream(t_ns=tm, p_wb=rng.normal(size=(len(tm), 3)), quat_wb=q[: len(tm)]),
        ground_truth=BaseStateStream(t_ns=t, p_wb=rng.normal(size=(n, 3)), quat_wb=q, v_wb=rng.normal(size=(n, 3))),
        labels={f: LabelStream(t_ns=t, label=rng.integers(0, 3, n)) for f in ("left", "right")},
    )


READER = """
import json, resource, sys, time
t = time.perf_counter()
from serow_lcd.io import read_log
log = read_log(sys.argv[1])
dt = time.perf_counter() - t
print(json.dumps({"read_s": dt, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "samples": len(log.base_imu)}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--storages", default="bag,mcap")
    args = ap.parse_args()
    log = make_log(args.minutes)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for st in args.storages.split(","):
            path = Path(d) / f"long.{st}"
            t = time.perf_counter()
            write_log(log, path)
            w = time.perf_counter() - t
            out = subprocess.run([sys.executable, "-c", READER, str(path)], capture_output=True, text=True)
            if out.returncode:
                sys.exit(f"reading {path} failed: {out.stderr.strip().splitlines()[-1]}")
            r = json.loads(out.stdout)
            rows.append((st, path.stat().st_size / 2**20, w, r["read_s"], r["peak_rss_mb"], r["samples"]))
            path.unlink()
    print(f"{args.minutes:g}-minute log at 500 Hz, every stream")
    print("| storage | file MB | write s | read s | reader peak RSS MB | IMU samples |")
    print("|---|---:|---:|---:|---:|---:|")
    for st, mb, w, r, rss, n in rows:
        print(f"| {st} | {mb:.0f} | {w:.1f} | {r:.1f} | {rss:.0f} | {n} |")


if __name__ == "__main__":
    main()
