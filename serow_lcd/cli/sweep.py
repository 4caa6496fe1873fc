"""``serow-lcd sweep`` and ``serow-lcd tune`` (thin wrappers over pipeline.sweep.sweep and pipeline.tune.tune)."""
from __future__ import annotations

from ..errors import print_warnings


def register(sub) -> None:
    p = sub.add_parser("sweep", help="run a sweep spec (logs x estimators x contacts x models x weightings x "
                                     "parameter settings, plus simulation jobs) with a result store that caches "
                                     "and resumes")
    p.add_argument("spec", metavar="SPEC.yaml", help="the sweep spec (docs/sweeps.md)")
    p.add_argument("--out", required=True, help="output directory (tables, runs, and the store: the cache)")
    p.add_argument("--backend", default="local", choices=["local", "ray"],
                   help="local: worker processes (default); ray: Ray, on this machine or --address")
    p.add_argument("--address", default=None, help="ray: an existing cluster's address (default: start Ray here)")
    p.add_argument("--workers", type=int, default=None, help="parallel tasks (default: one per core)")
    p.add_argument("--retry-failed", action="store_true", help="run again the tasks the store holds as failed")
    p.add_argument("--force", action="store_true", help="ignore the store: run every task again")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_sweep)

    t = sub.add_parser("tune", help="fit an estimator's noise values (and p_min) to the logs' mocap with Optuna; "
                                    "writes a parameter overlay for run/compare --params")
    t.add_argument("logs", nargs="+", metavar="LOG", help="logs to fit on (with mocap or ground truth)")
    t.add_argument("--estimator", default="ekf", help="estimator to tune (default ekf)")
    t.add_argument("--contact", default="lcd", help="contact source (default lcd)")
    t.add_argument("--weighting", default="prob", choices=["prob", "binary"])
    t.add_argument("--model", default=None, help="LCD model for --contact lcd/lcd-reduced")
    t.add_argument("--robot", default="talos", help="robot name or config file (default: talos)")
    t.add_argument("--trials", type=int, required=True, help="total trials (a resumed study runs only the rest)")
    t.add_argument("--out", required=True, help="output directory: tuned.yaml, tune.json, tune.md, tune.db")
    t.add_argument("--test", nargs="+", default=[], metavar="LOG", help="held-out logs, never used for fitting")
    t.add_argument("--seed", type=int, default=0, help="seed of the TPE sampler (default 0)")
    t.add_argument("--rot-weight", type=float, default=None, metavar="M_PER_DEG",
                   help="weight of the orientation RMSE in the objective, metres per degree (default 0.01)")
    t.add_argument("--params", default=None, metavar="FILE",
                   help="start from this overlay (its values are the baseline and the first trial)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--json", action="store_true", help="print the result as JSON")
    t.set_defaults(func=_tune)


def _sweep(args) -> int:
    from ..pipeline.sweep import sweep

    res = sweep(args.spec, args.out, backend=args.backend, address=args.address, workers=args.workers,
                progress=not args.no_progress, retry_failed=args.retry_failed, force=args.force)
    print_warnings([w for s in res.sims for w in s.get("warnings", ())] + [w for r in res.rows for w in r["warnings"]])
    print(res.to_json() if args.json else res.summary())
    return 1 if res.rows and all(r["error"] for r in res.rows) else 0


def _tune(args) -> int:
    from ..pipeline.tune import DEFAULT_ROT_WEIGHT, tune

    res = tune(args.logs, estimator=args.estimator, contact=args.contact, trials=args.trials, out=args.out,
               test=args.test, seed=args.seed, weighting=args.weighting, model=args.model, robot=args.robot,
               rot_weight=DEFAULT_ROT_WEIGHT if args.rot_weight is None else args.rot_weight,
               params=args.params, progress=not args.no_progress)
    print(res.to_json() if args.json else res.summary())
    return 0
