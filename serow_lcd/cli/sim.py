"""``serow-lcd simulate`` and ``serow-lcd export-lcd``: thin wrappers over :mod:`serow_lcd.sim.api` and
:mod:`serow_lcd.sim.export`."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate TALOS walking in MuJoCo and write a log with every sensor, "
                                        "ground truth and contact labels")
    p.add_argument("--scenario", required=True, help="scenario name (flat, single-friction, mixed-friction, ice) or a .yaml file")
    p.add_argument("--duration", required=True, type=float, help="simulated seconds")
    p.add_argument("--seed", required=True, type=int, help="random seed (same seed, same log)")
    p.add_argument("--out", required=True, help="output log: .bag (ROS1), .mcap, or a directory (ROS2 sqlite3)")
    p.add_argument("--compression", choices=["lz4", "bz2"], default=None, help="ROS1 chunk compression")
    p.add_argument("--robot", default="talos", help="robot config (default: talos)")
    p.add_argument("--control-rate", type=float, default=None, metavar="HZ",
                   help="whole-body control rate, a divisor of the 1 kHz physics (default 200; 500 reproduces the "
                        "logs of releases before 200 Hz became the default)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_simulate)

    e = sub.add_parser("export-lcd", help="turn simulated logs into LCD-style per-foot 100 Hz CSV datasets")
    e.add_argument("logs", nargs="+", help="simulated logs (with foot F/T, foot IMU and labels)")
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--gravity", choices=["remove", "keep"], default="remove",
                   help="remove gravity from the foot accelerometer with the ground-truth orientation (default), or keep it")
    e.add_argument("--robot", default="talos", help="robot config (default: talos)")
    e.add_argument("--json", action="store_true", help="print the result as JSON")
    e.set_defaults(func=_export)


def _simulate(args) -> int:
    import sys

    from ..sim.api import simulate

    res = simulate(args.scenario, args.duration, args.seed, out=args.out, progress=not args.no_progress,
                   robot=args.robot, compression=args.compression, control_rate_hz=args.control_rate)
    print(res.to_json() if args.json else res.summary())
    if res.fell:
        print(f"error: the robot fell at {res.fell_at_s:.2f} s; the log ends there", file=sys.stderr)
        return 1
    return 0


def _export(args) -> int:
    from ..sim.export import export_lcd

    res = export_lcd(args.logs, args.out, robot=args.robot, gravity=args.gravity)
    print(res.to_json() if args.json else res.summary())
    return 0
