"""``serow-lcd info``."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("info", help="topics, rates, duration, joints, gaps and contact-label shares of a log")
    p.add_argument("log", help="a .bag (ROS1), .mcap, or ROS2 sqlite3 bag directory")
    p.add_argument("--robot", default="talos", help="robot name or config file (default: talos)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_info)


def _info(args) -> int:
    from ..errors import print_warnings
    from ..io.info import info

    res = info(args.log, config=args.robot)
    print_warnings(res.meta.get("warnings"))
    print(res.to_json() if args.json else res.summary())
    return 0
