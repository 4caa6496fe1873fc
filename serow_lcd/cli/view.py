"""``serow-lcd view``: a Rerun recording of a run or compare output folder (needs ``serow-lcd[view]``)."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("view", help="write (and open) a Rerun recording of a run or compare output folder: the robot "
                                    "moving, the paths in 3D, feet coloured by P(stable), errors over time")
    p.add_argument("dir", help="a folder written by serow-lcd run or serow-lcd compare")
    p.add_argument("--out", default=None, metavar="FILE.rrd", help="the recording to write (default: DIR/view.rrd)")
    p.add_argument("--no-open", action="store_true",
                   help="never open the viewer (default: open it when there is a display and a terminal)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="robot frames per second of log (default 50)")
    p.add_argument("--base", default="auto",
                   help="what places the robot: auto (the reference, else the first estimate), reference, or "
                        "ESTIMATOR__CONTACT (e.g. ekf__lcd)")
    p.add_argument("--contact", default=None,
                   help="contact source whose P(stable) colours the feet (default: the first run's)")
    p.add_argument("--reference", default="auto", choices=["auto", "mocap", "ground_truth"],
                   help="what the base error is measured against (default: mocap, else ground truth)")
    p.add_argument("--robot", default=None, help="robot config name or path (default: the one the folder records)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_view)


def _view(args) -> int:
    from ..pipeline.view import view

    res = view(args.dir, out=args.out, open_viewer=False if args.no_open else None, rate_hz=args.rate,
               base=args.base, contact=args.contact, reference=args.reference, robot=args.robot)
    print(res.to_json() if args.json else res.summary())
    return 0
