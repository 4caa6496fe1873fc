"""``tune`` on simulated walks (fit on three, test on three others) and, when its robot config is there, on the
real iCub log (fit on one half, test on the other); the tuned figures against the robot config's values.

    PYTHONPATH=. python bench/bench_tune.py [--out DIR] [--logs-dir DIR] [--trials 40] [--duration 10]
                                            [--estimator ekf] [--contact lcd] [--seed 0] [--icub BAG]
                                            [--icub-only]

Walks: mixed friction, seeds 1..6, ``--duration`` s (simulated into ``--logs-dir`` when missing; the default
reuses bench_sweep.py's). Fit on seeds 1-3, test on 4-6. The iCub log (``icub_genova04``, contact source
``threshold``): cut at the middle of its span into two bags; fit on the first, test on the second
(``--icub-only``: this section alone). Prints Markdown tables and the load average.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from serow_lcd.errors import SerowError
from serow_lcd.pipeline.tune import tables_markdown, tune

ICUB_CONFIG = "icub_genova04"


def _walks(d: Path, duration: float) -> list:
    from serow_lcd.sim.api import simulate

    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in range(1, 7):
        p = d / f"mixed-friction-seed{seed}-{duration:g}s.bag"
        if not p.exists():
            simulate("mixed-friction", duration, seed, out=p, progress=False)
        paths.append(str(p))
    return paths


def _halves(bag: str, robot: str, d: Path) -> tuple:
    from serow_lcd.io import write_log
    from serow_lcd.pipeline.common import load_robot
    from serow_lcd.pipeline.run import load_log

    log, _ = load_log(bag, robot)
    t0, t1 = log.time_span_ns()
    mid = (t0 + t1) // 2
    a, b = d / "first_half.bag", d / "second_half.bag"
    cfg = load_robot(robot).config
    write_log(log.between(t0, mid), a, config=cfg)
    write_log(log.between(mid, t1 + 1), b, config=cfg)
    print(f"{bag}: {(t1 - t0) * 1e-9:.1f} s, cut at {(mid - t0) * 1e-9:.1f} s into {a.name} and {b.name}\n")
    return str(a), str(b)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench_tune")
    ap.add_argument("--logs-dir", default="out/bench_sweep/local/sims")
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--estimator", default="ekf")
    ap.add_argument("--contact", default="lcd")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--icub", default=str(Path(__file__).resolve().parents[2] / "shared" / "datasets" / "icub-real" / "com_sinusoid.bag"))
    ap.add_argument("--icub-only", action="store_true", help="only the real iCub section (no simulated walks)")
    args = ap.parse_args()
    out = Path(args.out)
    print(f"load average at start (1/5/15 min): {' / '.join(f'{x:.1f}' for x in os.getloadavg())}\n")
    if not args.icub_only:
        _simulated(args, out)
    _icub(args, out)
    print(f"\nload average at the end (1/5/15 min): {' / '.join(f'{x:.1f}' for x in os.getloadavg())}")


def _simulated(args, out: Path) -> None:
    walks = _walks(Path(args.logs_dir), args.duration)
    t = time.perf_counter()
    res = tune(walks[:3], estimator=args.estimator, contact=args.contact, trials=args.trials, test=walks[3:],
               seed=args.seed, out=out / "sim", progress=False)
    wall = time.perf_counter() - t
    print(f"## Simulated walks: fit on seeds 1-3, test on seeds 4-6 ({args.duration:g} s each), {args.estimator} / "
          f"{args.contact}, {res.trials} trials (seed {args.seed}), {wall:.0f} s\n")
    print(tables_markdown(res))
    print("\nPer held-out log (position RMSE [m], orientation RMSE [deg]):\n")
    print("| log | baseline pos | tuned pos | baseline rot | tuned rot |\n|---|---:|---:|---:|---:|")
    rows = [r for r in res.per_log if r["split"] == "test"]
    for log in dict.fromkeys(r["log"] for r in rows):
        b = next(r for r in rows if r["log"] == log and r["params"] == "baseline")
        u = next(r for r in rows if r["log"] == log and r["params"] == "tuned")
        print(f"| {Path(log).stem} | {b['pos_rmse_m']:.4f} | {u['pos_rmse_m']:.4f} | {b['rot_rmse_deg']:.3f} | "
              f"{u['rot_rmse_deg']:.3f} |")


def _icub(args, out: Path) -> None:
    print("\n## Real iCub log, fit on the first half, test on the second\n")
    from serow_lcd.robot import CONFIG_DIR

    if not (CONFIG_DIR / f"{ICUB_CONFIG}.yaml").is_file():
        print(f"skipped: no robot config '{ICUB_CONFIG}' in this checkout (the real-robot work has not landed)")
    elif not Path(args.icub).exists():
        print(f"skipped: {args.icub} is not here")
    else:
        try:
            a, b = _halves(args.icub, ICUB_CONFIG, out)
            t = time.process_time()
            r = tune([a], estimator=args.estimator, contact="threshold", trials=args.trials, test=[b],
                     seed=args.seed, robot=ICUB_CONFIG, out=out / "icub", progress=False)
            print(f"{args.estimator} / threshold, {r.trials} trials (seed {args.seed}), "
                  f"{time.process_time() - t:.0f} s CPU\n")
            print(tables_markdown(r))
        except SerowError as e:
            print(f"skipped: {e}")


if __name__ == "__main__":
    main()
