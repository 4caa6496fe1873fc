"""Size and write time of ``serow-lcd view``'s Rerun recording of a run output, per robot frame rate.

    PYTHONPATH=. python bench/bench_view.py [--log data/talos_mixed_friction_20s.bag] [--rates 25,50,100]

Runs ``serow_lcd.pipeline.run.run`` (ekf, lcd) on the log once into a temporary folder, then
``serow_lcd.pipeline.view.view`` on it at each rate (the default 50 Hz marked), and prints a table: robot
frames, entities, file size, wall and CPU seconds of the whole view call (reading the log and the contact
source included) and of the recording alone (the view call minus ``load_plot_data``, timed beside it).
Deterministic (no randomness); the machine is shared, so the load average is printed.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=str(ROOT / "data" / "talos_mixed_friction_20s.bag"))
    ap.add_argument("--rates", default="25,50,100")
    args = ap.parse_args()
    from serow_lcd.pipeline.common import load_robot
    from serow_lcd.pipeline.plots import load_plot_data
    from serow_lcd.pipeline.run import run
    from serow_lcd.pipeline.view import RATE_HZ, import_rerun, source_manifest, view

    import_rerun()
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "run"
        res = run(args.log, estimator="ekf", contact="lcd", out=out)
        man, _ = source_manifest(out)
        w0, c0 = time.perf_counter(), time.process_time()
        load_plot_data(man, man["logs"][0], robot=load_robot(man["robot"]))
        load_w, load_c = time.perf_counter() - w0, time.process_time() - c0
        print(f"log {args.log}: {res.duration_s:.1f} s, ekf / lcd; load average {os.getloadavg()[0]:.1f} "
              f"on {os.cpu_count()} cores; reading the data for the view (load_plot_data): {load_w:.1f} s wall, "
              f"{load_c:.1f} s CPU")
        print("| robot rate [Hz] | frames | entities | size [MB] | view wall [s] | view CPU [s] | recording alone CPU [s] |")
        print("|---:|---:|---:|---:|---:|---:|---:|")
        for rate in [float(r) for r in args.rates.split(",")]:
            c0 = time.process_time()
            v = view(out, out=Path(d) / f"v{rate:g}.rrd", open_viewer=False, rate_hz=rate)
            cpu = time.process_time() - c0
            frames = sum(x["frames"] for x in v.logs.values())
            mark = " (default)" if rate == RATE_HZ else ""
            print(f"| {rate:g}{mark} | {frames} | {len(v.entities)} | {v.size_bytes / 1e6:.2f} | {v.seconds:.1f} | "
                  f"{cpu:.1f} | {max(cpu - load_c, 0.0):.1f} |")


if __name__ == "__main__":
    main()
