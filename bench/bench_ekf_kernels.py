"""The EKF's compiled events and Python calls, old tree against new: us per call, and max |dp| of the trajectories.

    python bench/bench_ekf_kernels.py --old DIR [--log data/talos_mixed_friction_20s.bag] [--logs A,B]
                                      [--repeat 3] [--calls 3000]

``DIR`` is another checkout of this repository (e.g. ``git archive 2535a0c | tar -x -C DIR``). Each version runs
in a fresh Python process (``PYTHONPATH`` its tree, one BLAS thread), the two one after the other, ``--repeat``
times alternating, so both see the same machine load. Printed: CPU (process) time per call of

* ``kin_update``: :func:`serow_lcd.estimation.kernels.kin_update` on the state after 4 s of ``--log`` (numba
  back end, LCD probabilities, updates at every joint sample), a fresh copy of the packed state per call (the
  copy's cost timed alone and subtracted);
* ``imu_step`` / ``estimate``: those kernels on the same state (one 2 ms interval; one row);
* ``joints`` / ``imu``: :meth:`ContactEKF.joints` and :meth:`ContactEKF.imu` over the log (streaming calls,
  every joint sample), per call;
* ``run/100Hz`` / ``run/every``: :meth:`ContactEKF.run` alone (the batch EKF loop and its rows, LCD
  probabilities given), per IMU sample;

and, for every log of ``--logs`` at both kinematic rates (100 Hz and every joint sample), the largest position
difference between the two versions' trajectories of ``stream_log`` and of ``serow_lcd.run`` (LCD source), and
between ``run`` and ``stream_log`` of the new version (not 0: the LCD batch and the LCD step round
differently; the EKF's batch loop equals its per-sample loop bit for bit, tests/unit/test_stream.py).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BUNDLED = REPO / "data" / "talos_mixed_friction_20s.bag"


def _probe_calls(log_path: str, calls: int) -> dict:
    import numpy as np

    from serow_lcd.contact import get_source
    from serow_lcd.estimation.base import ImuSample, iter_samples, prepare_inputs
    from serow_lcd.estimation.ekf import ContactEKF
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.common import load_robot

    robot = load_robot("talos")
    log = read_log(Path(log_path), config=robot.config)
    inputs = prepare_inputs(log, robot, get_source("lcd", robot).batch(log))
    ekf = ContactEKF(robot, backend="numba", kin_update_hz=None)
    ekf.start(inputs)
    samples = list(iter_samples(inputs))
    # warm-up (compiled code loaded) and the state at 4 s
    t_stop = int(inputs.imu.t_ns[0]) + 4_000_000_000
    for s in samples:
        if s.t_ns > t_stop:
            break
        ekf.step(s)
    k = ekf._k
    frame = ekf.kin.measure(np.asarray(inputs.q_j[len(inputs.q_j) // 5], dtype=float))
    S0, post0, pib0 = ekf._S.copy(), ekf._post_x.copy(), ekf._pib.copy()
    sc = np.ones(len(ekf.feet))
    S, post, pib = S0.copy(), post0.copy(), pib0.copy()
    for _ in range(20):
        S[:] = S0
        k.kin_update(S, ekf._L, frame.buf, sc, ekf._work, True, post, pib, 0.002)
    best_copy = best_kin = float("inf")
    for _ in range(5):
        c0 = time.process_time()
        for _ in range(calls):
            S[:] = S0
        best_copy = min(best_copy, (time.process_time() - c0) / calls)
        c0 = time.process_time()
        for _ in range(calls):
            S[:] = S0
            k.kin_update(S, ekf._L, frame.buf, sc, ekf._work, True, post, pib, 0.002)
        best_kin = min(best_kin, (time.process_time() - c0) / calls)
    om, ac = inputs.imu.omega, inputs.imu.accel
    qd = ekf._process_noise(0.002)
    out = np.empty((1, 36))
    timed = {}
    if k.estimate.py_func.__code__.co_argcount == 5:  # estimate(S, L, mount, out, row): 0.2.1 on
        est_args = (S, ekf._L, np.ascontiguousarray(frame.mount), out, 0)
    else:  # estimate(S, L, R_bi, p_bi, out, row): before
        est_args = (S, ekf._L, frame.R_bi, frame.p_bi, out, 0)
    for name, call in (("imu_step", lambda: k.imu_step(S, ekf._L, qd, 1, 0.002, om[100], ac[100], om[101], ac[101], 0.5)),
                       ("estimate", lambda: k.estimate(*est_args))):
        best = float("inf")
        for _ in range(5):
            c0 = time.process_time()
            for _ in range(calls):
                S[:] = S0
                call()
            best = min(best, (time.process_time() - c0) / calls)
        timed[name] = (best - best_copy) * 1e6
    for name, hz in (("run/100Hz", 100.0), ("run/every", None)):
        best = float("inf")
        for _ in range(2):
            e = ContactEKF(robot, backend="numba", kin_update_hz=hz)
            c0 = time.process_time()
            e.run(inputs)
            best = min(best, (time.process_time() - c0) / len(inputs.imu.t_ns))
        timed[name] = best * 1e6
    # the streaming calls over the whole log, timed per kind
    ekf2 = ContactEKF(robot, backend="numba", kin_update_hz=None)
    ekf2.start(inputs)
    t_imu = t_joint = 0.0
    n_imu = n_joint = 0
    clock = time.process_time
    for s in samples:
        if s.__class__ is ImuSample:
            c0 = clock()
            ekf2.imu(s.t_ns, s.omega_i, s.accel_i, s.accel_saturated, s.gyro_saturated)
            t_imu += clock() - c0
            n_imu += 1
        else:
            c0 = clock()
            ekf2.joints(s.t_ns, s.q_j, s.p_stable)
            t_joint += clock() - c0
            n_joint += 1
    return dict(timed, kin_update=(best_kin - best_copy) * 1e6, joints=t_joint / n_joint * 1e6,
                imu=t_imu / n_imu * 1e6)


def _probe_traj(log_path: str, out: str) -> dict:
    import numpy as np

    from serow_lcd import run
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.common import load_robot
    from serow_lcd.pipeline.stream import stream_log

    robot = load_robot("talos")
    log = read_log(Path(log_path), config=robot.config)
    arrays = {}
    for name, hz in (("100Hz", 100.0), ("every", None)):
        s = stream_log(log, robot=robot, contact="lcd", kin_update_hz=hz).trajectory
        b = run(log, contact="lcd", robot=robot, estimator_options={"kin_update_hz": hz}).trajectory
        arrays[f"stream_{name}"], arrays[f"batch_{name}"] = s.p_wb, b.p_wb
    np.savez(out, **arrays)
    return {}


def _child(argv) -> int:
    kind, log_path, arg = argv
    res = _probe_calls(log_path, int(arg)) if kind == "calls" else _probe_traj(log_path, arg)
    print(json.dumps(res))
    return 0


def _run(tree: Path, *args) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", *args], env=env,
                       capture_output=True, text=True, cwd=tempfile.gettempdir())
    if p.returncode:
        raise SystemExit(f"probe failed in {tree}:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child":
        return _child(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--old", required=True, type=Path, help="the old tree")
    ap.add_argument("--log", default=str(BUNDLED), help="log of the per-call timings (default: the bundled log)")
    ap.add_argument("--logs", default=str(BUNDLED), help="comma-separated logs of the trajectory comparison")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--calls", type=int, default=3000)
    ap.add_argument("--no-traj", action="store_true", help="per-call timings only")
    args = ap.parse_args(argv)
    import numpy as np

    trees = {"old": args.old.resolve(), "new": REPO}
    print(f"load average at the start: {os.getloadavg()}")
    res = {v: [] for v in trees}
    for _ in range(args.repeat):
        for v, tree in trees.items():
            res[v].append(_run(tree, "calls", args.log, str(args.calls)))
    print(f"\nCPU us per call (best of {args.repeat} processes; {Path(args.log).name})")
    print("| call | old | new | ratio |\n|---|---:|---:|---:|")
    for key in ("kin_update", "imu_step", "estimate", "joints", "imu", "run/100Hz", "run/every"):
        o, n = min(r[key] for r in res["old"]), min(r[key] for r in res["new"])
        print(f"| {key} | {o:.2f} | {n:.2f} | {o / n:.2f}x |")
    if not args.no_traj:
        print("\nmax |dp| (m): old vs new, and new batch vs new stream")
        print("| log | rate | stream old-new | batch old-new | new batch-stream |\n|---|---|---:|---:|---:|")
        with tempfile.TemporaryDirectory() as d:
            for log in args.logs.split(","):
                z = {}
                for v, tree in trees.items():
                    f = str(Path(d) / f"{v}.npz")
                    _run(tree, "traj", log, f)
                    z[v] = dict(np.load(f))
                for rate in ("100Hz", "every"):
                    so, sn = z["old"][f"stream_{rate}"], z["new"][f"stream_{rate}"]
                    bo, bn = z["old"][f"batch_{rate}"], z["new"][f"batch_{rate}"]
                    print(f"| {Path(log).name} | {rate} | {np.abs(so - sn).max():.1e} | {np.abs(bo - bn).max():.1e} "
                          f"| {np.abs(bn - sn).max():.1e} |")
    print(f"\nload average at the end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
