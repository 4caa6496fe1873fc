"""Evaluation of contact sources on labelled LCD CSVs or logs (one data set per CSV, one per foot of a log;
see :mod:`serow_lcd.contact.datasets`): LCD against the threshold, Schmitt-trigger and FCM
baselines, in the layout of the paper's table "LCD evaluation on variable friction datasets".

Protocol (issue 4): models train only on ATLAS_21k_02ground; every other file is test only; every row of a
test file is evaluated (3-sigma outliers are removed from training data only).

Two scalings:

* ``model`` (default, leak-free): channels in robot-independent units (forces / weight, torques / (weight x
  foot length), IMU in SI) divided by the model's own training scale. Thresholds (T, ST) are weight
  fractions tuned on the model's training files (best balanced accuracy); FCM uses fixed natural units.
* ``calibration`` (leak-free, per robot): like ``per-dataset`` but the per-channel max comes from a
  calibration walk of the same robot -- another recording, labels unused (``--calibration FILES``, matched
  to test files by robot name prefix) -- so no test data is looked at. T/ST as under ``model``.
* ``per-dataset`` (the paper's protocol): every data set is divided by its own per-channel max (over its
  3-sigma inliers), and T/ST thresholds are tuned on each test set ("finely tuned for each dataset"), FCM
  uses the same per-dataset scaling. This peeks at the test data; it reproduces the published numbers.

For every method the result also has ``at_sc95``: the operating point with SC recall >= 95 % and the best
UC recall, chosen on the evaluated data itself (an oracle, the same for every method: LCD's probability
threshold, T's force threshold, ST's pair of thresholds, FCM's membership threshold). This is the fair
"equal SC recall" comparison.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SerowError
from ..results import Result
from .datasets import PROJECT_ROOT
from .fcm import NATURAL_SCALE, FcmSource
from .features import (
    RobotUnits,
    fit_scale,
    inlier_mask,
    per_dataset_scale,
    scale_features,
)
from .metrics import contact_metrics, operating_point
from .model import DEFAULT_MODEL, LcdModel, load_model, sha256_file
from .thresholds import schmitt_segments, tune_schmitt, tune_threshold

SCALINGS = ("model", "per-dataset", "calibration")
METRIC_KEYS = ("sc_recall", "uc_recall", "slip_recall", "accuracy", "f1", "roc_auc")
DATA_DIR = PROJECT_ROOT / "data" / "lcd"

# the paper's table "LCD evaluation on variable friction datasets" (SC %, UC %), rows these files cover
PAPER_EVAL = {
    "ATLAS single friction (15k)": {"lcd": (97, 96), "threshold": (97, 93), "schmitt": (96, 92)},
    "ATLAS mixed frictions (50k)": {"lcd": (96, 84), "threshold": (95, 79), "schmitt": (94, 81)},
    "NAO mixed frictions (15k)": {"lcd": (96, 80), "threshold": (94, 73), "schmitt": (89, 75)},
    "TALOS mixed frictions (50k)": {"lcd": (92, 70), "threshold": (98, 64), "schmitt": (99, 65)},
}
PAPER_ROW_OF = {"ATLAS_7k_04ground": "ATLAS single friction (15k)",
                "ATLAS_10k_05ground": "ATLAS single friction (15k)",
                "NAO_13k_mixedFriction": "NAO mixed frictions (15k)"}
# the paper's table "LCD performance with reduced features"
PAPER_REDUCED = {"ATLAS_10k_05ground": (91, 98), "ATLAS_7k_04ground": (92, 99)}


def paper_figures(stem: str) -> dict:
    """{method: {"sc_recall": %, "uc_recall": %}} from the paper for a file stem (may be empty)."""
    out = {}
    row = PAPER_ROW_OF.get(stem)
    if row is None and stem.lower().startswith("talos") and "mixed" in stem.lower():
        row = "TALOS mixed frictions (50k)"
    if row:
        out = {m: {"sc_recall": sc, "uc_recall": uc, "row": row} for m, (sc, uc) in PAPER_EVAL[row].items()}
    if stem in PAPER_REDUCED:
        sc, uc = PAPER_REDUCED[stem]
        out["lcd-reduced"] = {"sc_recall": sc, "uc_recall": uc, "row": "reduced features"}
    return out


@dataclass
class ContactEvalResult(Result):
    """``datasets``: stem -> method -> metrics (``sc_recall``, ``uc_recall``, ``slip_recall``, ``accuracy``,
    ``f1``, ``roc_auc``, ``rows``, ``at_sc95``); ``paper``: stem -> method -> the paper's SC/UC (%);
    ``settings``: stem -> method -> the thresholds/scales used."""

    model: str
    scaling: str
    datasets: dict
    paper: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    tuned_on: list = field(default_factory=list)
    calibration: list = field(default_factory=list)

    def summary(self) -> str:
        lines = [f"contact evaluation: model {self.model}, scaling {self.scaling}"
                 + (f" (calibration walks: {', '.join(self.calibration)})" if self.calibration else "")
                 + (f", thresholds tuned on {', '.join(self.tuned_on)}" if self.tuned_on else ""),
                 ("values in %; 'paper' = the paper's figure for the row this file covers; "
                  "@SC95 = oracle operating point with SC recall >= 95 %")]
        hdr = (f"{'dataset':<32}{'method':<13}{'SC':>6}{'UC':>6}{'slip':>6}{'acc':>6}{'F1':>6}{'AUC':>6}"
               f"{'paperSC':>8}{'paperUC':>8}{'UC@SC95':>8}{'slip@SC95':>10}")
        lines += [hdr, "-" * len(hdr)]
        for stem, methods in self.datasets.items():
            for name, m in methods.items():
                pp = self.paper.get(stem, {}).get(name, {})
                def f(v):
                    return "   n/a" if np.isnan(v) else f"{100 * v:6.1f}"
                ps = f"{pp['sc_recall']:8d}{pp['uc_recall']:8d}" if pp else f"{'':>8}{'':>8}"
                a = m.get("at_sc95", {})
                lines.append(f"{stem[:31]:<32}{name:<13}{f(m['sc_recall'])}{f(m['uc_recall'])}{f(m['slip_recall'])}"
                             f"{f(m['accuracy'])}{f(m['f1'])}{f(m['roc_auc'])}{ps}"
                             f"{100 * a.get('uc_recall', float('nan')):8.1f}{100 * a.get('slip_recall', float('nan')):10.1f}")
        return "\n".join(lines)


def find_training_files(model: LcdModel, search=(DATA_DIR,)) -> list[Path]:
    """The model's training files (by name and sha256 from its metadata) in ``search`` directories or at
    the path recorded at training time."""
    out = []
    for f in model.meta.get("training", {}).get("files", []):
        cands = [Path(d) / f["name"] for d in search] + ([PROJECT_ROOT / f["path"]] if f.get("path") else [])
        for p in cands:
            if p.is_file() and sha256_file(p) == f.get("sha256"):
                out.append(p)
                break
    return out


def _streams(path, robot=None, foot_imu: str = "auto"):
    from .datasets import load_streams

    return load_streams(path, robot, foot_imu=foot_imu)


def reference_code_rows(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The public LCD code's test preprocessing (github.com/mrsp/lcd ContactDataSet; a diagnostic, not our
    protocol): drop 3-sigma outliers of the features ``X`` (N, d), max-scale the rest and take |x|, drop
    3-sigma outliers of that. Returns (mask of the kept rows of X, their scaled inputs)."""
    k1 = inlier_mask(X)
    Z1 = scale_features(X[k1], fit_scale(X[k1]))
    k2 = inlier_mask(Z1)
    keep = np.zeros(len(X), bool)
    keep[np.flatnonzero(k1)[k2]] = True
    return keep, Z1[k2]


def tune_baselines(files, robot=None) -> dict:
    """Threshold and Schmitt weight fractions (best balanced accuracy) on labelled files, and the files."""
    fz, lab = [], []
    for f in files:
        for st in _streams(f, robot):
            fz.append(st.X_units[:, 2])
            lab.append(st.y)
    fz, lab = np.concatenate(fz), np.concatenate(lab)
    lo, hi = tune_schmitt(fz, lab, 1.0)
    return {"threshold_weight_fraction": tune_threshold(fz, lab, 1.0), "schmitt_low_weight_fraction": lo,
            "schmitt_high_weight_fraction": hi}


def default_baselines() -> dict:
    """The threshold and Schmitt weight fractions of the robot-config defaults (no tuning)."""
    from .thresholds import DEFAULT_SCHMITT_FRACTIONS, DEFAULT_THRESHOLD_FRACTION

    return {"threshold_weight_fraction": DEFAULT_THRESHOLD_FRACTION,
            "schmitt_low_weight_fraction": DEFAULT_SCHMITT_FRACTIONS[0],
            "schmitt_high_weight_fraction": DEFAULT_SCHMITT_FRACTIONS[1]}


def evaluate_methods(streams, scaling: str, models: dict, tuned: dict | None, min_sc: float = 0.95,
                     X_cal: np.ndarray | None = None) -> tuple[dict, dict]:
    """All methods on one data set: ``streams``, a list of (channels in robot units (N,12), labels (N,)),
    e.g. the feet of a log; stateful methods run per stream and the metrics pool every row.
    ``models``: method name -> LcdModel; ``tuned``: weight fractions for T/ST (None: tune on this data set,
    the paper's practice); ``X_cal``: the calibration walk's channels for ``scaling="calibration"``."""
    res, settings = {}, {}
    Xall = np.vstack([X for X, _ in streams])
    y = np.concatenate([lab for _, lab in streams])
    seg = [len(lab) for _, lab in streams]
    fz = Xall[:, 2]
    ref = {"per-dataset": Xall, "calibration": X_cal}.get(scaling)
    if scaling == "calibration" and X_cal is None:
        raise SerowError("scaling 'calibration' needs calibration data of the same robot")
    for name, model in models.items():
        scale = None if ref is None else per_dataset_scale(model.feature_values(ref))
        p = np.concatenate([model.predict_units(X, scale=scale) for X, _ in streams])
        res[name] = {**contact_metrics(p, y), "at_sc95": operating_point(p, y, min_sc)}
        settings[name] = {"model": model.name, "scale": (model.scale if scale is None else scale).tolist()}
    # vertical-force baselines (fz in weight fractions)
    if tuned is None:
        lo, hi = tune_schmitt(fz, y, 1.0, segments=seg)
        t = {"threshold_weight_fraction": tune_threshold(fz, y, 1.0), "schmitt_low_weight_fraction": lo,
             "schmitt_high_weight_fraction": hi, "tuned_on": "this data set"}
    else:
        t = dict(tuned)
    p = (fz >= t["threshold_weight_fraction"]).astype(float)
    res["threshold"] = {**contact_metrics(p, y), "at_sc95": operating_point(fz, y, min_sc)}
    settings["threshold"] = {"threshold_weight_fraction": t["threshold_weight_fraction"]}
    p = schmitt_segments(fz, t["schmitt_low_weight_fraction"], t["schmitt_high_weight_fraction"], seg)
    lo95, hi95 = tune_schmitt(fz, y, 1.0, min_sc_recall=min_sc, segments=seg)
    m95 = contact_metrics(schmitt_segments(fz, lo95, hi95, seg), y)
    res["schmitt"] = {**contact_metrics(p, y), "at_sc95": {"low": lo95, "high": hi95, "sc_recall": m95["sc_recall"],
                                                           "uc_recall": m95["uc_recall"],
                                                           "slip_recall": m95["slip_recall"]}}
    settings["schmitt"] = {"low_weight_fraction": t["schmitt_low_weight_fraction"],
                           "high_weight_fraction": t["schmitt_high_weight_fraction"]}
    # fuzzy c-means (unsupervised; the IMU channels are already debiased)
    fscale = NATURAL_SCALE if ref is None else per_dataset_scale(ref)
    fcm = FcmSource(None, scale=fscale, debias_imu=False, units=_UNIT)
    p = np.concatenate([fcm.predict_channels(X, f"stream{i}") for i, (X, _) in enumerate(streams)])
    res["fcm"] = {**contact_metrics(p, y), "at_sc95": operating_point(p, y, min_sc)}
    settings["fcm"] = {"scale": np.asarray(fscale).tolist(), "fuzziness": fcm.m, "batch": fcm.batch_size}
    return res, settings


# the channels are already in robot units
_UNIT = RobotUnits(weight_n=1.0, foot_length_m=1.0)


def contact_eval(data, model: str | None = None, scaling: str = "model", reduced_model: str | None = "lcd-atlas-reduced",
                 tune_on=None, robot=None, min_sc_recall: float = 0.95, calibration=None,
                 per_stream: bool = False, foot_imu: str = "auto") -> ContactEvalResult:
    """Evaluate ``model`` (a shipped name or path; ``lcd-atlas`` by default) and the baselines on labelled
    LCD CSV files ``data``. ``reduced_model`` adds the 7-input model as ``lcd-reduced`` (None: leave it out).
    ``tune_on``: files for the T/ST thresholds under ``model`` scaling (default: the model's training files,
    found in data/lcd/ by name and checksum; the robot config's fractions if they are not found).
    ``calibration``: calibration walks for ``scaling="calibration"`` (robot = name prefix; labels unused).
    One data set per file (a log's feet pooled), or per foot stream with ``per_stream``. ``foot_imu``: the
    foot IMU of the test logs (``auto``, ``real`` or ``virtual``; :mod:`serow_lcd.contact.virtual_imu`)."""
    if scaling not in SCALINGS:
        raise ConfigError(f"unknown scaling '{scaling}' (known: {', '.join(SCALINGS)})")
    if not data:
        raise SerowError("contact-eval: no data files given")
    lcd = load_model(model or DEFAULT_MODEL)
    models = {"lcd": lcd}
    if reduced_model:
        red = load_model(reduced_model)
        if red.path != lcd.path:
            models["lcd-reduced"] = red
    tuned, tuned_on = None, []
    cal = {}
    if scaling == "calibration":
        if not calibration:
            raise SerowError("scaling 'calibration' needs --calibration FILES (a walk of each test robot)")
        for f in calibration:
            for st in _streams(f, robot):
                cal.setdefault(st.robot, []).append(st.X_units)
        cal = {k: np.vstack(v) for k, v in cal.items()}
    if scaling in ("model", "calibration"):
        files = [Path(f) for f in tune_on] if tune_on else find_training_files(lcd)
        if files:
            tuned, tuned_on = tune_baselines(files, robot), [f.name for f in files]
        else:
            tuned = default_baselines()
            tuned_on = ["defaults (training files not found)"]
    datasets, paper, settings = {}, {}, {}
    for f in data:
        streams = _streams(f, robot, foot_imu)
        groups = [(st.name, [st]) for st in streams] if per_stream else [(Path(f).stem, streams)]
        for name, group in groups:
            X_cal = None
            if scaling == "calibration":
                rb = group[0].robot
                if rb not in cal:
                    raise SerowError(f"{f}: no calibration file for robot '{rb}' (calibration robots: {', '.join(cal)})")
                X_cal = cal[rb]
            datasets[name], settings[name] = evaluate_methods([(st.X_units, st.y) for st in group], scaling,
                                                              models, tuned, min_sc_recall, X_cal)
            paper[name] = paper_figures(name)
    return ContactEvalResult(model=lcd.name, scaling=scaling, datasets=datasets, paper=paper, settings=settings,
                             tuned_on=tuned_on, calibration=[Path(f).name for f in (calibration or [])])
