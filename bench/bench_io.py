"""Memory and time to load a long log: a 10-minute, 500 Hz TALOS-style log (every stream) per storage.

    python bench/bench_io.py [--minutes 10] [--storages bag,mcap,sqlite3] [--old DIR]

Writes the log to a temporary directory, then reads it back in a fresh process and prints a table of the
file size, write time, read time (CPU and wall) and the reader's peak resident memory (target: at most 15 s
within 1 GB). ``--old DIR`` (a source tree of another version, e.g. ``git archive 63306b6 | tar -x -C DIR``)
reads every log with that version too, in its own fresh process, and checks both read the same Log (a
SHA-256 over every array, its dtype and shape, and the meta).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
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
import dataclasses, hashlib, json, sys, time
t, c = time.perf_counter(), time.process_time()
from serow_lcd.io import read_log
log = read_log(sys.argv[1])
dt, dc = time.perf_counter() - t, time.process_time() - c
# VmHWM, not ru_maxrss: Linux carries ru_maxrss over fork and exec, so it would report this bench's own peak
peak = int(next(l for l in open("/proc/self/status") if l.startswith("VmHWM")).split()[1]) / 1024
h = hashlib.sha256(json.dumps(log.meta, sort_keys=True, default=str).encode())
for role, st in sorted(log.streams().items()):
    for f in dataclasses.fields(st):
        v = getattr(st, f.name)
        h.update(f"{role}.{f.name}:{getattr(v, 'dtype', '')}{getattr(v, 'shape', '')}".encode())
        h.update(v.tobytes() if hasattr(v, "tobytes") else repr(v).encode())
print(json.dumps({"read_s": dt, "read_cpu_s": dc, "peak_rss_mb": peak,
                  "samples": len(log.base_imu), "sha256": h.hexdigest()}))
"""


def read_in_fresh_process(path: Path, tree: Path | None) -> dict:
    """Read ``path`` with the package of ``tree`` (None: the one this script imports) in a new process."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    with tempfile.TemporaryDirectory() as cwd:  # python -c puts the working directory first on sys.path
        out = subprocess.run([sys.executable, "-c", READER, str(path)], capture_output=True, text=True, env=env,
                             cwd=cwd)
    if out.returncode:
        sys.exit(f"reading {path} failed: {out.stderr.strip().splitlines()[-1]}")
    return json.loads(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--storages", default="bag,mcap")
    ap.add_argument("--old", type=Path, default=None,
                    help="source tree of an older version to read each log with too (git archive REV | tar -x -C DIR)")
    args = ap.parse_args()
    log = make_log(args.minutes)
    rows = []
    versions = {"new": None, **({"old": args.old.resolve()} if args.old else {})}
    with tempfile.TemporaryDirectory() as d:
        for st in args.storages.split(","):
            path = Path(d) / (f"long.{st}" if st != "sqlite3" else "long")
            t = time.perf_counter()
            write_log(log, path)
            w = time.perf_counter() - t
            size = sum(f.stat().st_size for f in path.rglob("*")) if path.is_dir() else path.stat().st_size
            r = {name: read_in_fresh_process(path, tree) for name, tree in reversed(versions.items())}
            rows.append((st, size / 2**20, w, r))
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    load = os.getloadavg()
    print(f"{args.minutes:g}-minute log at 500 Hz, every stream; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    if args.old:
        print("| storage | file MB | write s | old read CPU s | new read CPU s | old read wall s | new read wall s "
              "| old peak RSS MB | new peak RSS MB | same Log | IMU samples |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|")
        for st, mb, w, r in rows:
            o, n = r["old"], r["new"]
            print(f"| {st} | {mb:.0f} | {w:.1f} | {o['read_cpu_s']:.1f} | {n['read_cpu_s']:.1f} | {o['read_s']:.1f} "
                  f"| {n['read_s']:.1f} | {o['peak_rss_mb']:.0f} | {n['peak_rss_mb']:.0f} "
                  f"| {'yes' if o['sha256'] == n['sha256'] else 'NO'} | {n['samples']} |")
        return
    print("| storage | file MB | write s | read CPU s | read wall s | reader peak RSS MB | IMU samples |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for st, mb, w, r in rows:
        n = r["new"]
        print(f"| {st} | {mb:.0f} | {w:.1f} | {n['read_cpu_s']:.1f} | {n['read_s']:.1f} | {n['peak_rss_mb']:.0f} "
              f"| {n['samples']} |")


if __name__ == "__main__":
    main()
