"""CPU time of the input checks (``check_log``) and of the scoring (``evaluate``) per base-IMU sample, an old
revision against the checkout, in one run; and whether the findings and the metrics are the same.

    python bench/bench_checks_speed.py --old-rev 2535a0c \\
        --logs data/talos_mixed_friction_20s.bag,/tmp/walk60.bag,../shared/datasets/icub-real/com_sinusoid.bag:icub_genova04

Each version runs in a fresh process (the old one from ``git archive REV`` in a temporary folder, with
PYTHONPATH set to it), one after the other, with one BLAS thread; ``--rounds N`` alternates them N times
and keeps each figure's smallest. Per log (``PATH[:ROBOT]``, robot ``talos``
by default): the smallest process CPU time over ``--repeat`` calls of ``check_log`` and of ``evaluate``
(the estimate of one ``serow_lcd.run`` call, ``contact="lcd"``, against the log's reference), and of
everything that ``run`` call does besides the contact source and the estimator (its CPU time minus that of
``contact_probabilities`` + ``estimate`` on the same log, each the smallest over the repeats). "findings identical": every finding's id, level and message,
on the log and on the known faults of ``bench/bench_checks.py`` and a few more (on talos logs), the same in
both versions; "metrics identical": the run's metrics (timings and the real-time factor left out) equal to
1e-12 relative, with the largest relative difference. A second table times the changed pieces on fixed-seed
inputs (the steadiest figure on a loaded machine).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cases():
    import numpy as np

    from serow_lcd import faults as F

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_checks import CASES

    more = [("IMU gap 0.2 s at 0.3 s", lambda log: F.drop(log, "base_imu", 0.2, 0.3)),
            ("F/T gap", lambda log: F.drop(log, "ft", 0.0, 0.1)),
            ("joint stamps 50 s late", lambda log: F.delay(log, "joints", 50.0)),
            ("F/T spikes", lambda log: F.spikes(log, "ft/left", 5, force_n=500.0, seed=1)),
            ("frozen encoder", lambda log: F.freeze_joint(log, "leg_left_4_joint", 0.5, 0.2)),
            ("IMU clipped", lambda log: F.clip_imu(log, accel_limit_m_s2=1.5)),
            ("IMU mount rotvec (0.3, -0.2, 0.1)", lambda log: F.imu_mount(log, np.array([0.3, -0.2, 0.1])))]
    return [(c[0], c[1]) for c in CASES] + more


def _cpu(fn, repeat: int) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t)
    return best, out


def _findings(rep) -> list:
    return [[f.id, f.level, f.message] for f in rep.findings]


def _strip(m):
    if isinstance(m, dict):
        return {k: _strip(v) for k, v in m.items() if k not in ("realtime_factor", "timings_s")}
    return m


def micro(repeat: int) -> dict:
    """CPU ms per call of the pieces that changed, on fixed-seed inputs of a 60 s walk's grid (12000 samples
    at 200 Hz; joints 30000 x 32 at 500 Hz)."""
    import numpy as np

    from serow_lcd.diagnostics import signals as S
    from serow_lcd.geometry import so3
    from serow_lcd.log import interp_to

    rng = np.random.default_rng(0)
    n = 12000
    base = S.box(S.box(rng.normal(size=(n + 100, 3)), 15), 15)
    x, y = base[50:50 + n], base[47:47 + n]
    m = np.ones(n, dtype=bool)
    m[100:300] = False
    t_src = np.cumsum(rng.integers(1_900_000, 2_100_000, size=30000))
    q = rng.normal(size=(30000, 32))
    q_log = rng.normal(size=(30000, 96))[:, 32:64]  # a log's joint columns: a strided view
    quat = rng.normal(size=(30000, 13))[:, 3:7]  # a log's quaternions: a strided view
    t_dst = np.arange(t_src[0], t_src[-1], 5_000_000)
    R = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    cases = {"xcorr_peak 3-D, 400 lags": lambda: S.xcorr_peak(x, m, y, m, 400, min_sep=20),
             "xcorr_peak 3-D, 20 lags": lambda: S.xcorr_peak(x, m, y, m, 20, min_sep=20),
             "interp_to 32 columns": lambda: interp_to(t_src, q, t_dst),
             "interp_to 32 strided columns": lambda: interp_to(t_src, q_log, t_dst),
             "quats_xyzw_to_Rs (30000, 4) strided": lambda: so3.quats_xyzw_to_Rs(quat),
             "box (12000, 32), 41": lambda: S.box(q[:n], 41),
             "body_rates (12000, 3, 3)": lambda: S.body_rates(R, 0.005, 10)}
    return {k: 1e3 * _cpu(f, 5 * repeat)[0] for k, f in cases.items()}


def worker(logs: list, repeat: int, faults: bool) -> dict:
    import serow_lcd
    from serow_lcd.diagnostics import check_log
    from serow_lcd.evaluation.metrics import evaluate
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.run import contact_probabilities, estimate
    from serow_lcd.robot import Robot

    out = {}
    for spec in logs:
        path, _, robot = spec.partition(":")
        rob = Robot(robot or "talos")
        log = read_log(path, config=rob.config)
        n = len(log.base_imu)
        check_log(log, rob)  # compiled kernels, caches
        t_check, rep = _cpu(lambda: check_log(log, rob), repeat)
        serow_lcd.run(log, contact="lcd", robot=rob)
        t_run, res = _cpu(lambda: serow_lcd.run(log, contact="lcd", robot=rob), repeat)
        t_ce, _ = _cpu(lambda: estimate(log, rob, contact_probabilities(log, rob, "lcd")), repeat)
        t_rest = t_run - t_ce
        ref = log.mocap if log.mocap is not None and len(log.mocap) else log.ground_truth
        t_eval = math.nan
        if ref is not None and res.metrics is not None:
            t_eval, _ = _cpu(lambda: evaluate(res.trajectory, ref), repeat)
        found = {"log": _findings(rep)}
        if faults and (robot or "talos") == "talos":
            for name, fault in _cases():
                found[name] = _findings(check_log(fault(log), rob, source=name))
        out[spec] = {"n_imu": n, "check_us": t_check / n * 1e6, "eval_us": t_eval / n * 1e6,
                     "rest_us": t_rest / n * 1e6, "findings": found, "metrics": _strip(res.metrics)}
    return out


def _rel_diff(a, b) -> float:
    """The largest relative difference between two metrics dicts (inf when their structure differs)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return max((_rel_diff(a[k], b[k]) for k in a), default=0.0) if a.keys() == b.keys() else math.inf
    if isinstance(a, list) and isinstance(b, list):
        return max((_rel_diff(x, y) for x, y in zip(a, b)), default=0.0) if len(a) == len(b) else math.inf
    if isinstance(a, float) and isinstance(b, float):
        if a == b or (math.isnan(a) and math.isnan(b)):
            return 0.0
        return abs(a - b) / max(abs(a), abs(b))
    return 0.0 if a == b else math.inf


def _run_version(src: Path, args) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--logs", args.logs,
           "--repeat", str(args.repeat)] + ([] if args.faults else ["--no-faults"])
    res = subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _fastest(a: dict, b: dict) -> dict:
    """``a`` with each timing the smaller of ``a``'s and ``b``'s (two runs of one version)."""
    out = {k: dict(v) for k, v in a.items()}
    for spec, v in b.items():
        for key in (v if spec == "micro" else ("check_us", "eval_us", "rest_us")):
            if isinstance(v[key], float) and not math.isnan(v[key]):
                out[spec][key] = min(out[spec][key], v[key]) if not math.isnan(out[spec][key]) else v[key]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old-rev", default="2535a0c")
    ap.add_argument("--logs", default=str(ROOT / "data/talos_mixed_friction_20s.bag"))
    ap.add_argument("--old-dir", help="an unpacked old tree to use instead of archiving --old-rev (keeps its "
                    "numba cache between runs)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-faults", dest="faults", action="store_false")
    ap.add_argument("--rounds", type=int, default=1, help="old and new run alternately this many times (the "
                    "findings from the first round), each figure the smallest over the rounds: steadier when "
                    "the machine's load changes")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.logs = ",".join(str(Path(s.partition(":")[0]).resolve()) + (":" + s.partition(":")[2] if ":" in s else "")
                         for s in args.logs.split(","))
    if args.worker:
        out = worker(args.logs.split(","), args.repeat, args.faults)
        out["micro"] = micro(args.repeat)
        print(json.dumps(out))
        return
    print(f"load average at the start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as tmp:
        old_dir = Path(args.old_dir) if args.old_dir else Path(tmp) / "old"
        if not args.old_dir:
            old_dir.mkdir()
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.old_rev], capture_output=True,
                                     check=True)
            subprocess.run(["tar", "-x", "-C", str(old_dir)], input=archive.stdout, check=True)
        old, new = _run_version(old_dir, args), _run_version(ROOT, args)
        quick = argparse.Namespace(**{**vars(args), "faults": False})
        for _ in range(args.rounds - 1):
            old, new = _fastest(old, _run_version(old_dir, quick)), _fastest(new, _run_version(ROOT, quick))
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    print(f"| log | IMU samples | check_log {args.old_rev} | check_log now | ratio | evaluate {args.old_rev} | "
          "evaluate now | ratio | run() besides contact + estimator, old | now | findings identical | metrics identical |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|")
    for spec in args.logs.split(","):
        o, n = old[spec], new[spec]
        same = o["findings"] == n["findings"]
        diff = [k for k in o["findings"] if o["findings"][k] != n["findings"].get(k)]
        print(f"| {Path(spec.partition(':')[0]).name} | {n['n_imu']} | {o['check_us']:.2f} us | {n['check_us']:.2f} us"
              f" | {o['check_us'] / n['check_us']:.2f}x | {o['eval_us']:.2f} us | {n['eval_us']:.2f} us | "
              f"{o['eval_us'] / n['eval_us']:.2f}x | {o['rest_us']:.2f} us | {n['rest_us']:.2f} us | "
              f"{'yes' if same else 'no: ' + ', '.join(diff)} ({len(o['findings'])} variants) | "
              f"{'yes' if (d := _rel_diff(o['metrics'], n['metrics'])) <= 1e-12 else 'no'} (max rel. diff {d:.1e}) |")
        for k in diff:
            for a, b in zip(o["findings"][k], n["findings"][k]):
                if a != b:
                    print(f"    {k}: {a}\n    {' ' * len(k)}  {b}")
    print(f"\n| piece (fixed-seed inputs) | {args.old_rev} CPU [ms] | now CPU [ms] | ratio |\n|---|---:|---:|---:|")
    for k, v in old["micro"].items():
        print(f"| {k} | {v:.2f} | {new['micro'][k]:.2f} | {v / new['micro'][k]:.2f}x |")


if __name__ == "__main__":
    main()
