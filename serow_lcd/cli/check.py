"""``serow-lcd check LOG --robot CFG``: the input checks of a log against a robot config."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("check", help="what a log and a robot config say about each other: streams, clocks, "
                                     "IMU mount and units, F/T sign, feet and weight, joints, mocap units")
    p.add_argument("log", help="a .bag (ROS1), .mcap, or ROS2 sqlite3 bag directory")
    p.add_argument("--robot", default="talos", help="robot name or config file (default: talos)")
    p.add_argument("--strict", action="store_true", help="warnings fail the check too")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_check)


def _check(args) -> int:
    from ..diagnostics.api import check

    rep = check(args.log, robot=args.robot)
    print(rep.to_json() if args.json else rep.summary())
    return 1 if rep.failed(args.strict) else 0
