"""Simulator figures: speed (simulated seconds per wall second, every sensor and label recorded), distance
walked, falls, contact-label shares, and where slips happen. Fixed seeds; prints a table.

    python bench/bench_sim.py                       # 60 s mixed-friction, seeds 1-3, and 60 s ice, seed 1
    python bench/bench_sim.py --scenarios flat single-friction mixed-friction ice --duration 120 --seeds 1
    python bench/bench_sim.py --write out_dir       # also time writing each log (ROS1 bag, bz2)

Columns: slip@mu<0.3 / slip@mu>=0.8 = share of all slip samples that lie on such floor; slip%|mu<0.3 /
slip%|mu>=0.8 = share of the foot-samples on such floor that are slips; slipFz/mg = median normal force of
the slip samples on mu < 0.3, as a fraction of the robot's weight (slips under load).

The machine is shared: x_rt (simulated s per wall s) is what this run got; x_cpu (simulated s per CPU s of
this process) is less sensitive to other processes.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from serow_lcd.sim.api import simulate


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=None)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seeds", nargs="+", type=int, default=None)
    ap.add_argument("--write", default=None, help="directory: also write each log as a bz2 ROS1 bag and time it")
    a = ap.parse_args(argv)
    runs = []
    if a.scenarios is None and a.seeds is None:
        runs = [("mixed-friction", s) for s in (1, 2, 3)] + [("ice", 1)]
    else:
        for sc in a.scenarios or ["mixed-friction"]:
            for s in a.seeds or [1]:
                runs.append((sc, s))
    hdr = (f"{'scenario':<16}{'seed':>5}{'sim_s':>7}{'wall_s':>8}{'x_rt':>6}{'cpu_s':>7}{'x_cpu':>6}{'fell':>6}{'path_m':>8}{'disp_m':>8}"
           f"{'stable':>8}{'no_cont':>8}{'slip':>7}{'slip@mu<0.3':>12}{'slip@mu>=0.8':>13}{'slip%|mu<0.3':>13}"
           f"{'slip%|mu>=0.8':>14}{'slipFz/mg':>10}{'write_s':>8}{'MB':>6}")
    print(f"cpus {os.cpu_count()}  load {os.getloadavg()[0]:.1f}")
    print(hdr)
    for sc, seed in runs:
        c0 = time.process_time()
        r = simulate(sc, a.duration, seed, progress=False)
        cpu = time.process_time() - c0
        w_s, mb = float("nan"), float("nan")
        if a.write:
            from serow_lcd.io import write_log

            out = Path(a.write) / f"{sc}_{seed}_{int(a.duration)}s.bag"
            t0 = time.perf_counter()
            write_log(r.log, out, compression="bz2")
            w_s, mb = time.perf_counter() - t0, out.stat().st_size / 1e6
        s = r.label_shares["all"]
        by = r.slip_samples_by_floor
        fl = r.shares_by_floor
        low = next((v for k, v in fl.items() if k.startswith("mu<")), {}).get("slip", float("nan"))
        high = next((v for k, v in fl.items() if k.startswith("mu>=")), {}).get("slip", float("nan"))
        import numpy as np

        lab = np.concatenate([r.log.labels[k].label for k in r.log.labels])
        fz = np.concatenate([r.log.labels[k].f_normal for k in r.log.labels])
        mu = np.concatenate([r.log.labels[k].mu for k in r.log.labels])
        ice = (lab == 2) & (mu < 0.3)
        from serow_lcd.robot import Robot

        fzw = float(np.median(fz[ice])) / Robot("talos").weight_n if ice.any() else float("nan")
        print(f"{sc:<16}{seed:>5}{r.duration_s:>7.1f}{r.wall_s:>8.1f}{r.realtime_factor:>6.2f}{cpu:>7.1f}{r.duration_s / cpu:>6.2f}{r.fell!s:>6}"
              f"{r.distance_m:>8.2f}{r.displacement_m:>8.2f}{100 * s['stable']:>7.1f}%{100 * s['no_contact']:>7.1f}%"
              f"{100 * s['slip']:>6.1f}%{100 * by.get('mu<0.3', 0):>11.1f}%{100 * by.get('mu>=0.8', 0):>12.1f}%"
              f"{100 * low:>12.1f}%{100 * high:>13.1f}%{fzw:>10.2f}{w_s:>8.1f}{mb:>6.1f}", flush=True)
    print(f"load at end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
