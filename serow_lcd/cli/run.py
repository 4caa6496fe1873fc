"""``serow-lcd run``: one estimator over one log (thin wrapper over :func:`serow_lcd.pipeline.run.run`)."""
from __future__ import annotations

import math
import warnings

from ..errors import ConfigError, SerowWarning, print_warnings
from ..estimation.base import ESTIMATOR_MODULES
from ..estimation.models import WEIGHTINGS

CONTACTS = ("lcd", "lcd-reduced", "threshold", "schmitt", "fcm", "truth")


def register(sub) -> None:
    p = sub.add_parser("run", help="estimate the base state of a log and score it against its mocap")
    p.add_argument("log", help="a .bag (ROS1), .mcap, or ROS2 sqlite3 bag directory")
    p.add_argument("--estimator", default="ekf", choices=sorted(ESTIMATOR_MODULES),
                   help="back end (default: ekf)")
    p.add_argument("--contact", default="lcd", choices=CONTACTS, help="contact source (default: lcd)")
    p.add_argument("--weighting", default="prob", choices=WEIGHTINGS,
                   help="prob: P(stable) scales the contact covariances (default); binary: it gates at 0.5")
    p.add_argument("--model", default=None, help="LCD model name or file for --contact lcd/lcd-reduced")
    p.add_argument("--foot-imu", choices=("auto", "real", "virtual"), default="auto",
                   help="--contact lcd/lcd-reduced: foot IMU real, virtual (base IMU + leg kinematics) or auto "
                        "(real where the log has one; the default)")
    p.add_argument("--robot", default="talos", help="robot name or config file (default: talos)")
    p.add_argument("--out", default=None, help="output directory (trajectory.tum/.bag, covariance.csv, metrics.json)")
    p.add_argument("--kin-update-hz", type=float, default=None,
                   help="ekf: run the kinematic update at most at this rate in Hz (default 100; 0: every joint sample)")
    p.add_argument("--slip-gate", default=None, metavar="LEVEL|off",
                   help="ekf: chi-square level of the slip gate on the world velocity of feet the contact source "
                        "calls stable (default 0.999; off: no gate)")
    p.add_argument("--keyframe-rate", type=float, default=None, metavar="HZ",
                   help="graph, graph-fixed-lag: keyframe rate in Hz (default 50)")
    p.add_argument("--lag", type=float, default=None, metavar="SECONDS",
                   help="graph-fixed-lag: smoother lag in seconds (default 2)")
    p.add_argument("--robust", default=None, choices=["huber", "cauchy", "none"],
                   help="graph, graph-fixed-lag: robust kernel of the contact factors (default huber)")
    p.add_argument("--robust-k", type=float, default=None, help="graph, graph-fixed-lag: robust kernel width")
    p.add_argument("--strict", action="store_true", help="input check warnings stop the run too")
    p.add_argument("--no-checks", action="store_true",
                   help="go on despite failed input checks (the report is still kept in run.json)")
    p.add_argument("--delta", default="", metavar="D[,D...]",
                   help="more RPE spacings, a number and a unit, s or m (e.g. 2s,0.5m); 1s and 1m are always reported")
    p.add_argument("--time-offset", action="append", default=None, metavar="STREAM=SECONDS",
                   help="auto: measure the joints' clock offset against the IMU (as `serow-lcd check`) and compensate it; "
                        "or a stream stamped SECONDS late against the base IMU (negative: early), moved back before "
                        "estimation, e.g. joint_states=0.03 (repeatable; streams: joint_states, ft, ft/left, "
                        "foot_imu, mocap...)")
    p.add_argument("--stamps", default="repair", choices=["repair", "keep"],
                   help="repair (default): re-time samples that arrive in bursts after gaps; keep: use the "
                        "stamps as written")
    p.add_argument("--params", default=None, metavar="FILE",
                   help="parameter overlay (noise values, estimator options; e.g. written by serow-lcd tune); "
                        "the flags above override it")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_run)


def _time_offsets(items) -> dict | str | None:
    """``--time-offset STREAM=SECONDS`` (repeatable) -> {stream: seconds}; ``--time-offset auto`` -> "auto"."""
    if not items:
        return None
    if [i.strip() for i in items] == ["auto"]:
        return "auto"
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise ConfigError(f"--time-offset must be STREAM=SECONDS (e.g. joint_states=0.03), got '{item}'")
    return out


# CLI flag -> (estimator option, back ends that take it)
_GRAPHS = ("graph", "graph-fixed-lag")
_BACKEND_FLAGS = {"keyframe_rate": ("rate_hz", _GRAPHS), "lag": ("lag_s", ("graph-fixed-lag",)),
                  "robust": ("robust", _GRAPHS), "robust_k": ("robust_k", _GRAPHS)}


def _slip_gate_level(text: str) -> float | None:
    """``--slip-gate``: 'off' -> None, else a chi-square level in (0, 1)."""
    if text == "off":
        return None
    try:
        level = float(text)
    except ValueError:
        level = float("nan")
    if not 0.0 < level < 1.0:
        raise ConfigError(f"--slip-gate must be a level in (0, 1) or 'off', got '{text}'")
    return level


def _run(args) -> int:
    from ..pipeline.run import run

    opts = None
    if args.kin_update_hz is not None:
        if not (args.kin_update_hz >= 0 and math.isfinite(args.kin_update_hz)):
            raise ConfigError(f"--kin-update-hz must be a rate >= 0 (0: every joint sample), got {args.kin_update_hz:g}")
        opts = {"kin_update_hz": args.kin_update_hz if args.kin_update_hz > 0 else None}
        if args.estimator != "ekf":
            raise ConfigError(f"--kin-update-hz applies to --estimator ekf, not {args.estimator}")
    if args.slip_gate is not None:
        if args.estimator != "ekf":
            raise ConfigError(f"--slip-gate applies to --estimator ekf, not {args.estimator}")
        opts = dict(opts or {}, gate=_slip_gate_level(args.slip_gate))
    for flag, (option, backends) in _BACKEND_FLAGS.items():
        value = getattr(args, flag)
        if value is None:
            continue
        if args.estimator not in backends:
            raise ConfigError(f"--{flag.replace('_', '-')} applies to --estimator {' or '.join(backends)}, "
                              f"not {args.estimator}")
        if isinstance(value, float) and not (value > 0 and math.isfinite(value)):
            raise ConfigError(f"--{flag.replace('_', '-')} must be a positive number, got {value:g}")
        opts = dict(opts or {}, **{option: value})
    offsets = _time_offsets(args.time_offset)
    with warnings.catch_warnings():  # printed below as one line each, from the result
        warnings.simplefilter("ignore", SerowWarning)
        res = run(args.log, estimator=args.estimator, contact=args.contact, weighting=args.weighting, out=args.out,
                  robot=args.robot, model=args.model, estimator_options=opts, strict=args.strict,
                  checks=not args.no_checks, time_offsets_s=offsets, stamps=args.stamps,
                  deltas=["1s", "1m", *[d.strip() for d in args.delta.split(",") if d.strip()]],
                  contact_options={"foot_imu": args.foot_imu} if args.foot_imu != "auto" else None,
                  params=args.params)
    print_warnings(res.warnings)
    print(res.to_json() if args.json else res.summary())
    return 0
