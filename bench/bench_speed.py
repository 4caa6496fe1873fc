"""Speed of the full-rate EKF with the LCD contact source, before (numpy reference back end) and now (numba
back end), side by side in one run, on one core.

    PYTHONPATH=. python bench/bench_speed.py [--logs data/talos_mixed_friction_20s.bag,/tmp/walk60.bag]
                                             [--contact lcd] [--first-call]

Rows per log (CPU = process time; wall-clock beside it; the machine is shared, so the load average is
printed at the start and the end):

* streaming (``serow_lcd.pipeline.stream.stream_log``: per F/T sample the contact source's ``step``, per
  IMU and joint sample ``ContactEKF.step``, the estimate after every IMU stamp), kinematic update at every
  joint sample and at 100 Hz;
* batch (``serow_lcd.pipeline.run.run``: the vectorised contact batch, then the same EKF loop), both rates;
* ``LcdSource.step`` alone (per call, one foot's F/T and foot IMU sample) and ``LegKinematics.measure``
  alone (per joint sample: Pinocchio FK, both sole Jacobians, the IMU mount, the covariances);
* with ``--first-call``: the cost of the numba back end in a fresh process, with its on-disk cache warm
  (import and cache load) and cold (compilation into an empty ``NUMBA_CACHE_DIR``).

Every row also checks that both back ends give the same trajectory (max position difference). A 60 s
walk: ``serow-lcd simulate --scenario mixed-friction --duration 60 --seed 11 --out /tmp/walk60.bag``.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: before numpy loads its BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import subprocess
import sys
import tempfile
import time

import numpy as np

BACKENDS = ("numpy", "numba")


def _timed(fn):
    t0w, t0c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0w, time.process_time() - t0c


def _stream_rows(log, contact, model, hz):
    from serow_lcd.pipeline.stream import stream_log

    res = {be: stream_log(log, contact=contact, model=model, backend=be, kin_update_hz=hz) for be in BACKENDS}
    n = res["numpy"].n_imu
    dp = float(np.abs(res["numpy"].trajectory.p_wb - res["numba"].trajectory.p_wb).max())
    return {be: (r.timings_s["cpu_s"] / n * 1e6, r.timings_s["wall_s"] / n * 1e6) for be, r in res.items()}, dp


def _batch_rows(log, contact, model, hz):
    from serow_lcd.pipeline.run import run

    out, traj = {}, {}
    for be in BACKENDS:
        opts = {"backend": be, "kin_update_hz": hz}
        r, wall, cpu = _timed(lambda o=opts: run(log, contact=contact, model=model, estimator_options=o))
        n = len(log.base_imu)  # the whole run: contact batch (the same numpy code for both), EKF loop
        out[be] = (cpu / n * 1e6, wall / n * 1e6)
        traj[be] = r.trajectory
    return out, float(np.abs(traj["numpy"].p_wb - traj["numba"].p_wb).max())


def _lcd_step_rows(log, robot, model, n_max=4000):
    from serow_lcd.contact import get_source
    from serow_lcd.contact.base import foot_samples

    out, p = {}, {}
    for be in BACKENDS:
        src = get_source("lcd", robot, model=model, backend=be)
        samples = [foot_samples(log, f, need_imu=True) for f in robot.feet]
        calls = [(f, s, i) for f, s in zip(robot.feet, samples) for i in range(min(n_max, len(s.t_ns)))]
        src.step(*_args(*calls[0]))  # first call (numba: cache load) outside the timing
        src.reset()
        vals = np.empty(len(calls))

        def loop(src=src, calls=calls, vals=vals):
            for c, (f, s, i) in enumerate(calls):
                vals[c] = src.step(f, int(s.t_ns[i]), s.f_ft[i], s.tau_ft[i], s.accel_foot[i], s.omega_foot[i])

        _, wall, cpu = _timed(loop)
        out[be] = (cpu / len(calls) * 1e6, wall / len(calls) * 1e6)
        p[be] = vals.copy()
    return out, float(np.abs(p["numpy"] - p["numba"]).max())


def _args(f, s, i):
    return f, int(s.t_ns[i]), s.f_ft[i], s.tau_ft[i], s.accel_foot[i], s.omega_foot[i]


def _kin_rows(log, robot, n_max=4000):
    from serow_lcd.estimation.base import prepare_inputs
    from serow_lcd.estimation.models import LegKinematics

    q = prepare_inputs(log, robot, None).q_j[:n_max]
    out, frames = {}, {}
    for be in BACKENDS:
        kin = LegKinematics(robot, backend=be)
        kin.measure(q[0])
        res, wall, cpu = _timed(lambda kin=kin: [kin.measure(x) for x in q])
        out[be] = (cpu / len(q) * 1e6, wall / len(q) * 1e6)
        frames[be] = res
    d = max(float(np.abs(a.feet[f].Sigma - b.feet[f].Sigma).max() / np.abs(a.feet[f].Sigma).max())
            for a, b in zip(frames["numpy"], frames["numba"]) for f in robot.feet)
    return out, d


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


def _first_call(be: str, cache_dir: str | None) -> tuple[float, float]:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL.format(be=be)], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", default="data/talos_mixed_friction_20s.bag",
                    help="comma-separated logs (default: the bundled 20 s log)")
    ap.add_argument("--contact", default="lcd")
    ap.add_argument("--model", default=None)
    ap.add_argument("--first-call", action="store_true", help="also time the numba back end's first call")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.common import load_robot

    robot = load_robot("talos")
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (2 cores, shared)")
    print("us per IMU sample (streaming, batch) or per call (LCD step, kinematics); CPU = process time\n")
    print("| log | path | before: numpy CPU [us] | now: numba CPU [us] | speed-up (CPU) | before wall [us] | "
          "now wall [us] | now x real time (CPU) | max difference |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for path in [p for p in args.logs.split(",") if p]:  # --logs "": only the first-call table
        log = read_log(path, config=robot.config)
        name = os.path.basename(path)
        rate = len(log.base_imu) / log.duration_s
        rows = []
        for hz, label in ((None, "every joint sample"), (100.0, "100 Hz")):
            t, dp = _stream_rows(log, args.contact, args.model, hz)
            rows.append((f"EKF streaming, {args.contact}, kinematics at {label}", t, f"{dp:.1e} m"))
        for hz, label in ((100.0, "100 Hz"), (None, "every joint sample")):
            t, dp = _batch_rows(log, args.contact, args.model, hz)
            rows.append((f"EKF batch (run), {args.contact}, kinematics at {label}", t, f"{dp:.1e} m"))
        t, dp = _lcd_step_rows(log, robot, args.model)
        rows.append(("LCD step() per call", t, f"{dp:.1e} (P)"))
        t, d = _kin_rows(log, robot)
        rows.append(("leg kinematics (LegKinematics.measure) per joint sample", t, f"{d:.1e} (Sigma, rel.)"))
        for label, t, diff in rows:
            a, b = t["numpy"], t["numba"]
            rt = 1e6 / (b[0] * rate) if label.startswith("EKF") else float("nan")
            rts = f"{rt:.1f}x" if np.isfinite(rt) else ""
            print(f"| {name} | {label} | {a[0]:.1f} | {b[0]:.1f} | {a[0] / b[0]:.1f}x | {a[1]:.1f} | {b[1]:.1f} | "
                  f"{rts} | {diff} |", flush=True)
    if args.first_call:
        print("\nfirst call in a fresh process (import of the package and robot model; then constructing the "
              "EKF and LCD source and three IMU + joint + F/T samples):")
        print("| back end | numba cache | import + robot [s] | construct + first samples [s] |")
        print("|---|---|---:|---:|")
        for be, cache in (("numpy", None), ("numba", None)):
            a, b = _first_call(be, cache)
            print(f"| {be} | {'warm' if be == 'numba' else '-'} | {a:.2f} | {b:.2f} |")
        with tempfile.TemporaryDirectory() as tmp:
            a, b = _first_call("numba", tmp)
            print(f"| numba | cold (empty NUMBA_CACHE_DIR: compiles) | {a:.2f} | {b:.2f} |")
    print(f"\nload average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
