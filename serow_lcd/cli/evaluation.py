"""``serow-lcd compare`` and ``serow-lcd plot``."""
from __future__ import annotations

from ..errors import ConfigError


def _csv(s: str) -> list:
    return [x.strip() for x in s.split(",") if x.strip()]


def register(sub) -> None:
    p = sub.add_parser("compare", help="run every estimator x contact source on every log and tabulate the metrics")
    p.add_argument("logs", nargs="+", metavar="LOG")
    p.add_argument("--estimators", default="ekf", help="comma-separated (default: ekf)")
    p.add_argument("--contacts", default="lcd,schmitt,threshold,truth", help="comma-separated contact sources")
    p.add_argument("--weighting", default="prob", choices=["prob", "binary"])
    p.add_argument("--model", default=None, help="LCD model name or path (default: the contact source's, lcd-robust)")
    p.add_argument("--robot", default="talos")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--params", default=None, metavar="FILE",
                   help="parameter overlay for every estimator (noise values, options; e.g. from serow-lcd tune)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--cache", default=None, metavar="DIR",
                   help="the store of finished runs, kept between calls (default: $SEROW_LCD_CACHE, else "
                        "$XDG_CACHE_HOME/serow-lcd/runs, else ~/.cache/serow-lcd/runs)")
    p.add_argument("--no-cache", action="store_true", help="run everything in a temporary store, keep nothing")
    p.add_argument("--force", action="store_true", help="run every combination again (and refresh the cache)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_compare)

    q = sub.add_parser("plot", help="figures (base error, contact probability, top view) of a compare directory")
    q.add_argument("dir", help="a directory written by serow-lcd compare")
    q.add_argument("--out", default=None, help="where to write the figures (default: DIR)")
    q.add_argument("--format", default="png", help="comma-separated: png, pdf, svg (default: png)")
    q.add_argument("--window", default=None, metavar="T0:T1",
                   help="only the seconds T0 to T1 from the start of each log (e.g. 10:20, 10: to the end)")
    q.add_argument("--zoom", type=float, default=4.0, metavar="SECONDS",
                   help="length of the extra *_zoom figures on the seconds with the most slip (default 4; 0: none)")
    q.add_argument("--reference", default="auto", choices=["auto", "mocap", "ground_truth"],
                   help="what the base error is measured against (default: mocap, else ground truth)")
    q.set_defaults(func=_plot)


def _compare(args) -> int:
    from ..errors import print_warnings
    from ..pipeline.compare import compare

    if args.no_cache and args.cache:
        raise ConfigError("--cache and --no-cache exclude each other")
    res = compare(args.logs, estimators=_csv(args.estimators), contacts=_csv(args.contacts), out=args.out,
                  weighting=args.weighting, robot=args.robot, model=args.model, jobs=args.jobs,
                  params=args.params, cache=False if args.no_cache else args.cache, force=args.force)
    print_warnings(w for r in res.rows for w in r.get("warnings", ()))
    print(res.to_json() if args.json else res.summary())
    return 0


def _plot(args) -> int:
    from ..pipeline.plots import plot

    if args.zoom < 0:
        raise ConfigError(f"--zoom must be >= 0 seconds (0: no zoom figures), got {args.zoom:g}")
    res = plot(args.dir, out=args.out, formats=args.format, window=args.window, zoom_s=args.zoom,
               reference=args.reference)
    print(res.summary())
    return 0
