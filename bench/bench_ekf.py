"""Speed of the contact-aware EKF: time per 500 Hz IMU sample including kinematics and contact inference,
and the real-time factor on a 60 s log, on one core; with a cProfile of the streaming loop.

    PYTHONPATH=. python bench/bench_ekf.py [--log PATH] [--contact lcd] [--seconds 60] [--profile 15]
                                           [--backend numpy|numba]

Without ``--log`` it builds a kinematically consistent synthetic ``step`` log (fixed seed 0) of ``--seconds``.
Two paths are timed:

* streaming: what a robot runs online (``serow_lcd.pipeline.stream.stream_log``). For every joint sample,
  each foot's contact source ``step`` on that foot's F/T and foot IMU, then ``ekf.step`` with the
  kinematics; ``ekf.step`` for every IMU sample; the estimate read after every IMU stamp.
* batch: ``serow_lcd.pipeline.run.run`` (vectorised contact batch, then the same EKF loop).

Wall-clock and CPU (process) times are both printed with the load average: the machine is shared.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: before numpy loads its BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import cProfile
import io
import pstats
import sys
import time


def _log(args, robot):
    if args.log:
        from serow_lcd.io import read_log

        return read_log(args.log, config=robot.config)
    from serow_lcd.estimation.synthetic import synthetic_log

    return synthetic_log(robot, "step", duration_s=args.seconds, seed=0)


def streaming(log, robot, contact: str, model=None, **ekf_options):
    """The online loop, :func:`serow_lcd.pipeline.stream.stream_log`; returns (wall s, cpu s, n IMU samples,
    its result)."""
    from serow_lcd.pipeline.stream import stream_log

    res = stream_log(log, robot=robot, contact=contact, model=model, **ekf_options)
    return res.timings_s["wall_s"], res.timings_s["cpu_s"], res.n_imu, res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", help="a log (.bag/.mcap); default: a synthetic step log")
    ap.add_argument("--seconds", type=float, default=60.0, help="synthetic log length (default 60)")
    ap.add_argument("--contact", default="lcd", help="contact source (default lcd)")
    ap.add_argument("--model", default=None)
    ap.add_argument("--profile", type=int, default=15, help="cProfile entries to print (0: none)")
    ap.add_argument("--backend", default=None, help="numpy | numba (default: $SEROW_LCD_BACKEND, else numba)")
    ap.add_argument("--kin-rates", type=lambda x: [float(v) for v in x.split(",")], default=[100.0, 250.0, 0.0],
                    help="kinematic update rates to time, Hz, 0 = every joint sample (default 100,250,0)")
    args = ap.parse_args(argv)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    from serow_lcd.pipeline.common import load_robot
    from serow_lcd.pipeline.run import run

    robot = load_robot("talos")
    log = _log(args, robot)
    dur = log.duration_s
    print(f"log: {args.log or 'synthetic step, seed 0'}; {dur:.1f} s; base IMU {log.base_imu.rate_hz():.0f} Hz, "
          f"joints {log.joints.rate_hz():.0f} Hz; contact source {args.contact}")
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores, shared)")
    rows = []
    cases = [(hz, True) for hz in args.kin_rates] + [(args.kin_rates[0], False)]  # last: the slip gate off
    for hz, gate in cases:
        opts = {"kin_update_hz": None} if hz == 0 else {"kin_update_hz": hz}
        if args.backend:
            opts["backend"] = args.backend
        rate = "every joint sample" if hz == 0 else f"kinematics at {hz:g} Hz"
        if not gate:
            opts["gate"] = None
            rate += ", slip gate off"
        wall, cpu, n, _ = streaming(log, robot, args.contact, args.model, **opts)
        rows.append((f"streaming, {rate} (contact step, ekf.step, estimate)", wall / n * 1e6, cpu / n * 1e6,
                     dur / wall, dur / cpu))
        t0c = time.process_time()
        res = run(log, contact=args.contact, model=args.model, estimator_options=opts)
        cpu_b = time.process_time() - t0c
        rows.append((f"batch, {rate} (api.run: contact batch + EKF)", res.timings_s["total_s"] / n * 1e6,
                     cpu_b / n * 1e6, res.realtime_factor, dur / cpu_b))
    print()
    print("| path | us / IMU sample (wall) | us / IMU sample (cpu) | real-time factor (wall) | real-time factor (cpu) |")
    print("|---|---|---|---|---|")
    for name, a, b, c, d in rows:
        print(f"| {name} | {a:.0f} | {b:.0f} | {c:.1f}x | {d:.1f}x |")
    print(f"\nlast batch run: contact {res.timings_s['contact_s']:.2f} s, estimator {res.timings_s['estimate_s']:.2f} s "
          f"for {dur:.1f} s of log; load average at the end {os.getloadavg()[0]:.2f}")
    if args.profile:
        pr = cProfile.Profile()
        pr.enable()
        streaming(log.between(log.time_span_ns()[0], log.time_span_ns()[0] + 10_000_000_000), robot,
                  args.contact, args.model, **({"backend": args.backend} if args.backend else {}))
        pr.disable()
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(args.profile)
        print("\ncProfile of the streaming loop over the first 10 s (sorted by own time):")
        print("\n".join(line for line in s.getvalue().splitlines() if line.strip())[:6000])
    return 0


if __name__ == "__main__":
    sys.exit(main())
