"""Speed of the full-rate EKF with the LCD contact source: an older version of the package (default: main at
63306b6, before the compiled event paths) against this tree, side by side in one run, each in its own process
on one core, the numba back end (the default) in both.

    PYTHONPATH=. python bench/bench_speed.py [--logs data/talos_mixed_friction_20s.bag,/tmp/walk60.bag]
                                             [--contact lcd] [--old-rev 63306b6 | --old-dir DIR]
                                             [--repeat 1] [--first-call]

The old version is ``git archive REV`` of the repository this script sits in, unpacked into a temporary
folder (or ``--old-dir``, an unpacked tree), run as a subprocess with ``PYTHONPATH`` set to it (from that
folder: ``python`` puts the working directory first on sys.path); the new one the same way from this tree.
Rows per log (CPU = process time of the loop, wall-clock beside it; the machine may be shared, so the load
average is printed at the start and the end; with ``--repeat N`` each figure is the minimum over N rounds
run in alternating order):

* streaming (``serow_lcd.pipeline.stream.stream_log``: per F/T sample the contact source's ``step``, per
  IMU and joint sample ``ContactEKF.step``, the estimate after every IMU stamp), kinematic update at every
  joint sample and at 100 Hz;
* batch (the pipeline's stages ``contact_probabilities``, the vectorised contact batch, and ``estimate``,
  the same EKF loop, of ``serow_lcd.pipeline.run``), both rates, and the whole ``run`` at 100 Hz (the input
  checks and the metrics on top, ~20-30 us per sample, the same code in both versions);
* ``LcdSource.step`` alone (per call, one foot's F/T and foot IMU sample) and ``LegKinematics.measure``
  alone (per joint sample: Pinocchio FK, both sole Jacobians, the IMU mount, the covariances);
* with ``--first-call``: the new tree's cost in a fresh process, numpy and numba back ends, numba's on-disk
  cache warm (import and cache load) and cold (compilation into an empty ``NUMBA_CACHE_DIR``).

The last column is the largest difference between the two versions' outputs (base positions, P(stable),
Sigma relative), which shows the speed-up changed no result. A 60 s walk:
``serow-lcd simulate --scenario mixed-friction --duration 60 --seed 11 --out /tmp/walk60.bag``.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: before numpy loads its BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROWS = [("stream", None, "EKF streaming, {c}, kinematics at every joint sample"),
        ("stream", 100.0, "EKF streaming, {c}, kinematics at 100 Hz"),
        ("batch", 100.0, "EKF batch (contact batch + estimate), {c}, kinematics at 100 Hz"),
        ("batch", None, "EKF batch (contact batch + estimate), {c}, kinematics at every joint sample"),
        ("run", 100.0, "whole run() (input checks, contact, EKF, metrics), {c}, 100 Hz"),
        ("lcd", None, "LCD step() per call"),
        ("kin", None, "leg kinematics (LegKinematics.measure) per joint sample")]


def _timed(fn):
    t0w, t0c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0w, time.process_time() - t0c


def _worker(path: str, contact: str, model: str | None, out_npz: str) -> None:
    """In the version under test (``serow_lcd`` from PYTHONPATH): every row of one log; prints JSON
    {row: [cpu_us, wall_us]} and saves the outputs compared across versions into ``out_npz``."""
    import torch

    torch.set_num_threads(1)
    from serow_lcd.contact import get_source
    from serow_lcd.contact.base import foot_samples
    from serow_lcd.estimation.base import prepare_inputs
    from serow_lcd.estimation.models import LegKinematics
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.common import load_robot
    from serow_lcd.pipeline.run import contact_probabilities, estimate, run
    from serow_lcd.pipeline.stream import stream_log

    robot = load_robot("talos")
    log = read_log(path, config=robot.config)
    n_imu = len(log.base_imu)
    times, arrays = {}, {}
    t0 = int(log.base_imu.t_ns[0])
    stream_log(log.between(t0, t0 + 1_000_000_000), contact=contact, model=model)  # warm: numba cache, model
    for i, (kind, hz, _) in enumerate(ROWS):
        if kind == "stream":
            r = stream_log(log, contact=contact, model=model, kin_update_hz=hz)
            times[i] = (r.timings_s["cpu_s"] / r.n_imu * 1e6, r.timings_s["wall_s"] / r.n_imu * 1e6)
            arrays[f"r{i}"] = r.trajectory.p_wb
        elif kind == "batch":  # the pipeline's stages: the vectorised contact batch, then the EKF loop
            def batch(hz=hz):
                probs = contact_probabilities(log, robot, contact, model=model)
                return estimate(log, robot, probs, "ekf", options={"kin_update_hz": hz})

            traj, wall, cpu = _timed(batch)
            times[i] = (cpu / n_imu * 1e6, wall / n_imu * 1e6)
            arrays[f"r{i}"] = traj.p_wb
        elif kind == "run":  # what `serow-lcd run` does (without writing files)
            res, wall, cpu = _timed(lambda hz=hz: run(log, contact=contact, model=model,
                                                      estimator_options={"kin_update_hz": hz}))
            times[i] = (cpu / n_imu * 1e6, wall / n_imu * 1e6)
            arrays[f"r{i}"] = res.trajectory.p_wb
        elif kind == "lcd":
            src = get_source("lcd", robot, model=model)
            calls = [(f, s, j) for f in robot.feet for s in [foot_samples(log, f, need_imu=True)]
                     for j in range(min(4000, len(s.t_ns)))]
            f, s, j = calls[0]
            src.step(f, int(s.t_ns[j]), s.f_ft[j], s.tau_ft[j], s.accel_foot[j], s.omega_foot[j])
            src.reset()
            vals = np.empty(len(calls))

            def loop(src=src, calls=calls, vals=vals):
                for c, (f, s, j) in enumerate(calls):
                    vals[c] = src.step(f, int(s.t_ns[j]), s.f_ft[j], s.tau_ft[j], s.accel_foot[j], s.omega_foot[j])

            _, wall, cpu = _timed(loop)
            times[i] = (cpu / len(calls) * 1e6, wall / len(calls) * 1e6)
            arrays[f"r{i}"] = vals
        else:
            q = prepare_inputs(log, robot, None).q_j[:4000]
            kin = LegKinematics(robot)
            kin.measure(q[0])

            def loop(kin=kin, q=q):  # each frame dropped at once, as a filter does (no heap of 4000 frames)
                for x in q:
                    kin.measure(x)

            _, wall, cpu = _timed(loop)
            times[i] = (cpu / len(q) * 1e6, wall / len(q) * 1e6)
            arrays[f"r{i}"] = np.array([[kin.measure(x).feet[f].Sigma for f in robot.feet] for x in q[:500]])
    np.savez(out_npz, **arrays)
    print(json.dumps({"times": times, "rate_hz": n_imu / log.duration_s}))


def _run_version(tree: Path, path: str, contact: str, model: str | None, out_npz: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, str(HERE / "bench_speed.py"), "--worker", str(Path(path).resolve()), "--contact", contact,
           "--out-npz", out_npz] + (["--model", model] if model else [])
    out = subprocess.run(cmd, env=env, cwd=str(tree), check=True, capture_output=True, text=True).stdout
    res = json.loads(out.strip().splitlines()[-1])
    res["times"] = {int(k): v for k, v in res["times"].items()}
    return res


def _diff(i: int, a, b) -> str:
    kind = ROWS[i][0]
    if kind == "lcd":
        return f"{np.abs(a - b).max():.1e} (P)"
    if kind == "kin":
        return f"{(np.abs(a - b).max() / np.abs(a).max()):.1e} (Sigma, rel.)"
    return f"{np.abs(a - b).max():.1e} m" if a.shape == b.shape else "rows differ"


_FIRST_CALL = """
import time, numpy as np
t0 = time.perf_counter()
from serow_lcd.pipeline.common import load_robot
from serow_lcd.estimation.ekf import ContactEKF
from serow_lcd.contact import get_source
from serow_lcd.estimation.base import ImuSample, KinematicsSample, InitialState
robot = load_robot("talos")
t1 = time.perf_counter()
ekf = ContactEKF(robot, backend="{be}")
src = get_source("lcd", robot, backend="{be}")
q = robot.reference_joints()
ekf.initialize(InitialState(0, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), q, "standing"))
for k in range(1, 4):
    ekf.step(ImuSample(k * 2_000_000, np.zeros(3), np.array([0, 0, 9.81])))
    p = src.step("left", k * 2_000_000, np.array([0, 0, 800.0]), np.zeros(3), np.array([0, 0, 9.81]), np.zeros(3))
    ekf.step(KinematicsSample(k * 2_000_000, q, {{"left": p, "right": 1.0}}))
    ekf.estimate()
print(t1 - t0, time.perf_counter() - t1)
"""


def _first_call(tree: Path, be: str, cache_dir: str | None) -> tuple[float, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL.format(be=be)], env=env, cwd=str(tree), check=True,
                         capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", default="data/talos_mixed_friction_20s.bag",
                    help="comma-separated logs (default: the bundled 20 s log)")
    ap.add_argument("--contact", default="lcd")
    ap.add_argument("--model", default=None)
    ap.add_argument("--old-rev", default="63306b6", help="git revision of the old version (default 63306b6)")
    ap.add_argument("--old-dir", default=None, help="an unpacked tree of the old version instead of --old-rev")
    ap.add_argument("--repeat", type=int, default=1, help="rounds per version, alternating order; minimum kept")
    ap.add_argument("--first-call", action="store_true", help="also time the numba back end's first call")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out-npz", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        _worker(args.worker, args.contact, args.model, args.out_npz)
        return 0
    new = HERE.parent
    with tempfile.TemporaryDirectory(prefix="bench_speed_") as tmp:
        if args.old_dir:
            old, old_name = Path(args.old_dir).resolve(), args.old_dir
        else:
            old, old_name = Path(tmp) / "old", args.old_rev
            old.mkdir()
            arch = subprocess.run(["git", "-C", str(new), "archive", args.old_rev], check=True,
                                  capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(old)], input=arch, check=True)
        print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} ({os.cpu_count()} cores)")
        print(f"old: {old_name}; new: {new}; numba back end; us per IMU sample (streaming, batch) or per call "
              f"(LCD step, kinematics); CPU = process time; minimum over {args.repeat} round(s)\n")
        print("| log | path | old CPU [us] | new CPU [us] | speed-up (CPU) | old wall [us] | new wall [us] | "
              "new x real time (CPU) | max difference old-new |")
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
        for path in [p for p in args.logs.split(",") if p]:  # --logs "": only the first-call table
            best, npz = {"old": {}, "new": {}}, {}
            for r in range(args.repeat):
                for ver in (("old", "new") if r % 2 == 0 else ("new", "old")):
                    npz[ver] = os.path.join(tmp, f"{ver}.npz")
                    res = _run_version(old if ver == "old" else new, path, args.contact, args.model, npz[ver])
                    rate = res["rate_hz"]
                    for i, t in res["times"].items():
                        b = best[ver].get(i)
                        best[ver][i] = t if b is None else (min(b[0], t[0]), min(b[1], t[1]))
            a_old, a_new = np.load(npz["old"]), np.load(npz["new"])
            name = os.path.basename(path)
            for i, (kind, _, label) in enumerate(ROWS):
                a, b = best["old"][i], best["new"][i]
                rts = f"{1e6 / (b[0] * rate):.1f}x" if kind in ("stream", "batch", "run") else ""
                print(f"| {name} | {label.format(c=args.contact)} | {a[0]:.1f} | {b[0]:.1f} | {a[0] / b[0]:.2f}x | "
                      f"{a[1]:.1f} | {b[1]:.1f} | {rts} | {_diff(i, a_old[f'r{i}'], a_new[f'r{i}'])} |", flush=True)
        if args.first_call:
            print("\nfirst call in a fresh process, new tree (import of the package and robot model; then "
                  "constructing the EKF and LCD source and three IMU + joint + F/T samples):")
            print("| back end | numba cache | import + robot [s] | construct + first samples [s] |")
            print("|---|---|---:|---:|")
            for be in ("numpy", "numba"):
                a, b = _first_call(new, be, None)
                print(f"| {be} | {'warm' if be == 'numba' else '-'} | {a:.2f} | {b:.2f} |")
            with tempfile.TemporaryDirectory() as cache:
                a, b = _first_call(new, "numba", cache)
                print(f"| numba | cold (empty NUMBA_CACHE_DIR: compiles) | {a:.2f} | {b:.2f} |")
    print(f"\nload average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
