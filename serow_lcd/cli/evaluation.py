"""``serow-lcd compare`` and ``serow-lcd plot``."""
from __future__ import annotations


def _csv(s: str) -> list:
    return [x.strip() for x in s.split(",") if x.strip()]


def register(sub) -> None:
    p = sub.add_parser("compare", help="run every estimator x contact source on every log and tabulate the metrics")
    p.add_argument("logs", nargs="+", metavar="LOG")
    p.add_argument("--estimators", default="ekf", help="comma-separated (default: ekf)")
    p.add_argument("--contacts", default="lcd,schmitt,threshold,truth", help="comma-separated contact sources")
    p.add_argument("--weighting", default="prob", choices=["prob", "binary"])
    p.add_argument("--model", default=None, help="LCD model name or path (default: lcd-atlas)")
    p.add_argument("--robot", default="talos")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (default: one per core)")
    p.add_argument("--params", default=None, metavar="FILE",
                   help="parameter overlay for every estimator (noise values, options; e.g. from serow-lcd tune)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_compare)

    q = sub.add_parser("plot", help="PNG figures (base error, contact probability, top view) of a compare directory")
    q.add_argument("dir", help="a directory written by serow-lcd compare")
    q.add_argument("--out", default=None, help="where to write the PNGs (default: DIR)")
    q.set_defaults(func=_plot)


def _compare(args) -> int:
    from ..errors import print_warnings
    from ..pipeline.compare import compare

    res = compare(args.logs, estimators=_csv(args.estimators), contacts=_csv(args.contacts), out=args.out,
                  weighting=args.weighting, robot=args.robot, model=args.model, jobs=args.jobs,
                  params=args.params)
    print_warnings(w for r in res.rows for w in r.get("warnings", ()))
    print(res.to_json() if args.json else res.summary())
    failed = [r for r in res.rows if r["error"]]
    return 1 if failed and len(failed) == len(res.rows) else 0


def _plot(args) -> int:
    from ..pipeline.plots import plot

    res = plot(args.dir, out=args.out)
    print(res.summary())
    return 0
