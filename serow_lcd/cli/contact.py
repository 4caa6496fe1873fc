"""``serow-lcd contact``, ``serow-lcd train`` and ``serow-lcd contact-eval`` (thin wrappers over classify_file /
train_lcd / contact_eval)."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("contact", help="per foot and sample P(stable) of a log or contact CSV, written as CSV")
    p.add_argument("input", metavar="LOG|CSV", help="a log (.bag, .mcap, ROS2 directory) or a contact CSV "
                                                    "(LCD layout, or a header naming the columns; docs/contact.md)")
    p.add_argument("--out", required=True, metavar="CSV", help="output: foot,sample[,t_ns],p_stable[,label]")
    p.add_argument("--model", default=None, help="LCD model name or path (default: chosen from what the input has)")
    p.add_argument("--robot", default=None,
                   help="robot config (logs; default talos) or atlas/nao/a config (CSVs; default: the file name prefix)")
    p.add_argument("--foot-imu", choices=("auto", "real", "virtual"), default="auto",
                   help="logs: foot IMU real, virtual (base IMU + leg kinematics) or auto (the default)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_contact)

    p = sub.add_parser("train", help="train an LCD contact model on labelled LCD CSVs and write it with its metadata")
    p.add_argument("--data", nargs="+", required=True, metavar="FILE",
                   help="labelled LCD CSV files (13 columns) and/or labelled logs")
    p.add_argument("--out", required=True, metavar="PATH", help="model path: writes PATH.json and PATH.npz")
    p.add_argument("--features", default=None,
                   help="'full' (12 inputs, the default), 'reduced' (fz + foot IMU, 7 inputs), 'ratio' (scale-free: load share, "
                        "friction utilisation, CoP offsets, torsion + foot IMU, 11 inputs) or a comma list, e.g. fz,ax,ay")
    p.add_argument("--seed", type=int, default=0, help="seed of the weights and shuffles (default 0)")
    p.add_argument("--epochs", type=int, default=None,
                   help="epochs (default 30, the paper's; 5 with --init)")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 1e-3; 1e-4 with --init)")
    p.add_argument("--init", default=None, metavar="MODEL",
                   help="fine-tune this model (name or path) on --data instead of training from scratch: "
                        "per-robot calibration from a short labelled walk; keeps the model's features and scaling")
    p.add_argument("--robot", default=None,
                   help="robot of every file (atlas, nao, or a robot config such as talos); default: the file "
                        "name prefix")
    p.add_argument("--name", default=None, help="model name in the metadata (default: the file stem)")
    p.add_argument("--description", default="", help="free text stored in the metadata (e.g. how the data was made)")
    p.add_argument("--window", type=int, default=None,
                   help="temporal variant: input = the current and the previous WINDOW-1 samples (default 1)")
    p.add_argument("--augment", choices=("none", "robust"), default="none",
                   help="robust: train with foot IMU noise and bias, F/T offset and gain and mass error drawn per "
                        "5 s chunk and epoch (serow_lcd/contact/augment.py; recorded in the metadata)")
    p.add_argument("--outliers-on", choices=("features", "channels"), default=None,
                   help="3-sigma outlier rows found on the model's features or on the 12 raw channels (default: "
                        "features for raw channels, the paper's recipe; channels for derived ratios)")
    p.add_argument("--foot-imu", choices=("auto", "real", "virtual", "both"), default="auto",
                   help="foot IMU of logs: auto (real, or virtual from the base IMU and leg kinematics for feet "
                        "without one; the default), real, virtual for every foot, or both (each log twice)")
    p.add_argument("--holdout", type=float, default=0.2, metavar="FRACTION",
                   help="keep the last FRACTION of each file (each foot of a log) out of training and report the "
                        "held-out recalls on it (default 0.2; 0: train on every row, training-set figures only)")
    p.add_argument("--no-progress", action="store_true", help="no per-epoch line on stderr")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_train)

    p = sub.add_parser("contact-eval", help="evaluate LCD and the baselines (threshold, Schmitt, FCM) on labelled "
                                            "LCD CSVs, in the paper's table layout")
    p.add_argument("--model", default="lcd-atlas", help="shipped model name or model path (default lcd-atlas)")
    p.add_argument("--data", nargs="+", required=True, metavar="FILE", help="labelled LCD CSV files")
    p.add_argument("--scaling", choices=("model", "per-dataset", "calibration"), default="model",
                   help="model: the model's own leak-free scaling (default); per-dataset: each file scaled "
                        "by its own max (the paper's protocol, peeks at the test data); calibration: scaled by "
                        "the max of a calibration walk of the same robot (--calibration)")
    p.add_argument("--calibration", nargs="+", default=None, metavar="FILE",
                   help="calibration walks for --scaling calibration (matched to test files by robot name "
                        "prefix; their labels are not used)")
    p.add_argument("--reduced-model", default="lcd-atlas-reduced",
                   help="also evaluate this 7-input model as lcd-reduced ('none' to skip)")
    p.add_argument("--tune-on", nargs="+", default=None, metavar="FILE",
                   help="labelled files to tune the threshold/Schmitt baselines on under --scaling model "
                        "(default: the model's training files from data/lcd/)")
    p.add_argument("--robot", default=None, help="robot of every file (default: the file name prefix)")
    p.add_argument("--per-foot", action="store_true", help="one data set per foot of a log (default: feet pooled)")
    p.add_argument("--foot-imu", choices=("auto", "real", "virtual"), default="auto",
                   help="foot IMU of logs: auto (real, or virtual from the base IMU and leg kinematics for feet "
                        "without one; the default), real, or virtual for every foot")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_eval)


def _contact(args) -> int:
    from ..contact.classify import classify_file

    res = classify_file(args.input, args.out, model=args.model, robot=args.robot, foot_imu=args.foot_imu)
    print(res.to_json() if args.json else res.summary())
    return 0


def _features(spec: str):
    from ..contact.features import FEATURES, RATIO_FEATURES, REDUCED_FEATURES

    if spec == "full":
        return FEATURES
    if spec == "reduced":
        return REDUCED_FEATURES
    if spec == "ratio":
        return RATIO_FEATURES
    return tuple(s.strip() for s in spec.split(",") if s.strip())


def _train(args) -> int:
    from ..contact.features import check_features
    from ..contact.train import train_lcd

    feats = None if args.features is None else check_features(_features(args.features))  # unknown names: a clear error
    res = train_lcd(args.data, args.out, features=feats, seed=args.seed, epochs=args.epochs, lr=args.lr,
                    robot=args.robot, name=args.name, description=args.description, window=args.window,
                    outliers_on=args.outliers_on, init=args.init, foot_imu=args.foot_imu,
                    augment=args.augment, holdout=args.holdout,
                    progress=None if args.no_progress else _epoch_line)
    print(res.to_json() if args.json else res.summary())
    return 0


def _epoch_line(epoch: int, epochs: int, loss: float, seconds: float) -> None:
    import sys

    print(f"epoch {epoch}/{epochs}: training loss {loss:.4f}, {seconds:.1f} s", file=sys.stderr, flush=True)


def _eval(args) -> int:
    from ..contact.evaluate import contact_eval

    red = None if str(args.reduced_model).lower() == "none" else args.reduced_model
    res = contact_eval(args.data, model=args.model, scaling=args.scaling, reduced_model=red, tune_on=args.tune_on,
                       robot=args.robot, calibration=args.calibration, per_stream=args.per_foot,
                       foot_imu=args.foot_imu)
    print(res.to_json() if args.json else res.summary())
    return 0
