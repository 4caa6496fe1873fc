"""Per-robot calibration of LCD by fine-tuning: how much one short labelled walk of a new robot buys.

A shipped model (trained on other robots) is fine-tuned on one labelled single-friction walk of the target
robot (`serow-lcd train --init MODEL --data WALK`: the model's features and robot-unit scale are kept, a few
epochs at lr 1e-4) and tested, leak-free (`model` scaling, every row), on a *different* mixed-friction
recording of that robot. Printed, mean +- std over the training seeds:

* Why: per robot and label, how far the stable feet turn and how much friction they use.

* NAO: calibration walk NAO_05ground (friction 0.5, 73 s), test NAO_13k_mixedFriction (0.03 to 1.2).
  Rows: each base model uncalibrated and after 2 / 5 / 10 / 20 epochs; the threshold and Schmitt
  baselines tuned on the same calibration walk; an in-distribution reference (the recipe trained on the
  first 60 % of the test file itself, scored on its last 40 %: how separable the file is, not a protocol).
* The calibrated model on another robot (ATLAS_10k_05ground, when present in --data-dir).
* TALOS (with --talos-cal and --talos-test): lcd-atlas calibrated on one simulated TALOS walk, tested on
  held-out simulated mixed-friction walks, beside lcd-atlas and lcd-robust (the default: trained from scratch on
  4 TALOS walks, ATLAS_21k_02ground and NAO_05ground, with sensor augmentation).

    python bench/eval_calibration.py [--data-dir data/lcd-or-shared] [--seeds 0,1,2]
        [--talos-cal walk.bag --talos-test test1.bag test2.bag ...]

The seed-0, 5-epoch lcd-atlas row is the shipped `lcd-atlas-nao05` (checked: same weights sha256).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from serow_lcd.contact.datasets import load_streams
from serow_lcd.contact.evaluate import evaluate_methods, tune_baselines
from serow_lcd.contact.metrics import contact_metrics, operating_point
from serow_lcd.contact.model import load_model, shipped_models
from serow_lcd.contact.train import fit_lcd

ROOT = Path(__file__).resolve().parents[1]

EPOCHS = (2, 5, 10, 20)
BASES = ("lcd-atlas",)   # lcd-robust already trained on the NAO calibration walk: its row is the uncalibrated one
SEEN_NAO05 = ("lcd-robust",)
KEYS = ("sc", "uc", "slip", "auc", "uc95", "slip95")


def load(files):
    streams = [s for f in files for s in load_streams(f)]
    return streams, np.vstack([s.X_units for s in streams]), np.concatenate([s.y for s in streams])


def predict(model, streams):
    return np.concatenate([model.predict_units(s.X_units) for s in streams])


def scores(p, y) -> dict:
    m, op = contact_metrics(p, y), operating_point(p, y, 0.95)
    return {"sc": m["sc_recall"], "uc": m["uc_recall"], "slip": m["slip_recall"], "auc": m["roc_auc"],
            "uc95": op["uc_recall"], "slip95": op["slip_recall"]}


def row(label, runs) -> str:
    cells = []
    for k in KEYS:
        v = 100 * np.array([r[k] for r in runs])
        cells.append(f"{v.mean():5.1f}" + (f" +- {v.std():3.1f}" if len(v) > 1 else "       "))
    return f"{label:<36}" + "  ".join(f"{c:>12}" for c in cells)


def header(title) -> str:
    h = f"{'model':<36}" + "  ".join(f"{k:>12}" for k in ("SC@0.5", "UC@0.5", "slip@0.5", "AUC", "UC@SC95", "slip@SC95"))
    return f"\n== {title}\n\n{h}\n" + "-" * len(h)


def baselines(cal_file, test_streams) -> list[str]:
    """T / ST tuned on the calibration walk (best balanced accuracy) and applied to the test walk, with
    their oracle equal-SC points on the test walk: contact-eval's own code (``tune_baselines``,
    ``evaluate_methods``)."""
    tuned = tune_baselines([cal_file])
    res, _ = evaluate_methods([(s.X_units, s.y) for s in test_streams], "model", {}, tuned)
    out = []
    for name, label in (("threshold", f"threshold {tuned['threshold_weight_fraction']:.2f} W"),
                        ("schmitt", "schmitt {:.2f}/{:.2f} W".format(tuned["schmitt_low_weight_fraction"],
                                                                     tuned["schmitt_high_weight_fraction"]))):
        m, a = res[name], res[name]["at_sc95"]
        out.append(row(f"{label} (tuned on the walk)",
                       [{"sc": m["sc_recall"], "uc": m["uc_recall"], "slip": m["slip_recall"], "auc": m["roc_auc"],
                         "uc95": a["uc_recall"], "slip95": a["slip_recall"]}]))
    return out


def tolerances(files) -> list[str]:
    """Why a model from other robots misplaces NAO's boundary: per file and label, the foot's angular speed
    |omega| (rad/s) and friction use |F_t| / F_z (rows with F_z > 2 % of the weight), quantiles."""
    lines = [f"{'file':<24}{'rows':<12}{'|omega| q50 / q90 / q99':>26}{'|F_t|/F_z q50 / q90':>22}", "-" * 84]
    for f in files:
        _, X, y = load([f])
        w = np.linalg.norm(X[:, 9:12], axis=1)
        loaded = X[:, 2] > 0.02
        util = np.hypot(X[:, 0], X[:, 1]) / np.where(loaded, X[:, 2], 1.0)
        for name, k in (("stable", y == 0), ("slip", y == 2)):
            k = k & loaded
            if k.sum() < 10:
                continue
            qw, qu = np.quantile(w[k], [0.5, 0.9, 0.99]), np.quantile(util[k], [0.5, 0.9])
            lines.append(f"{Path(f).stem[:23]:<24}{name + ' ' + str(int(k.sum())):<12}"
                         f"{' / '.join(f'{v:.3f}' for v in qw):>26}{' / '.join(f'{v:.2f}' for v in qu):>22}")
    return lines


def calibrated_runs(base, X_cal, y_cal, seg_cal, test_streams, y_test, seeds, epochs=EPOCHS):
    init = load_model(base)
    runs = {e: [] for e in epochs}
    shas = {}
    for seed in seeds:
        for e in epochs:
            model, _ = fit_lcd(X_cal, y_cal, seed=seed, epochs=e, segments=seg_cal, init=init)
            runs[e].append(scores(predict(model, test_streams), y_test))
            shas[(seed, e)] = model.weights_sha256()
    return init, runs, shas


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-dir", default=str(ROOT / "data" / "lcd"),
                    help="folder with NAO_05ground.csv and NAO_13k_mixedFriction.csv")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--talos-cal", default=None, help="one labelled TALOS walk to calibrate lcd-atlas on")
    ap.add_argument("--talos-test", nargs="*", default=[], help="held-out labelled TALOS mixed-friction walks")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    d = Path(args.data_dir)
    cal, test = d / "NAO_05ground.csv", d / "NAO_13k_mixedFriction.csv"
    for f in (cal, test):
        if not f.is_file():
            sys.exit(f"eval_calibration: {f} not found (--data-dir: the folder holding the LCD paper's CSVs)")
    _, X_cal, y_cal = load([cal])
    test_streams, _, y_test = load([test])

    print(f"calibration walk: {cal.name} ({len(y_cal)} rows); test: {test.name} ({len(y_test)} rows, "
          f"{100 * np.mean(y_test == 2):.0f} % slip); leak-free model scaling, every test row; seeds {args.seeds}; "
          f"values in %, mean +- std over seeds")
    print("\n== loaded rows (F_z > 2 % of the weight) by label: how far each robot's stable feet turn and how much "
          "friction they use\n")
    for line in tolerances([ROOT / "data" / "lcd" / "ATLAS_21k_02ground.csv", cal, test]):
        print(line)
    p_base = predict(load_model("lcd-atlas"), test_streams)
    Xs = np.vstack([s_.X_units for s_ in test_streams])
    low = (y_test == 0) & (p_base < np.quantile(p_base[y_test == 0], 0.10))
    q = np.quantile(np.linalg.norm(Xs[low, 9:12], axis=1), [0.1, 0.5, 0.9])
    print(f"the 10 % of {test.stem} stable rows that lcd-atlas rates lowest: |omega| q10 / q50 / q90 "
          f"{q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} rad/s")
    print(header("NAO: shipped models, uncalibrated and fine-tuned on the calibration walk"))
    shipped_sha = None
    for base in BASES:
        if base not in shipped_models():
            continue
        init, runs, shas = calibrated_runs(base, X_cal, y_cal, [len(y_cal)], test_streams, y_test, seeds)
        print(row(f"{base}", [scores(predict(init, test_streams), y_test)]))
        for e in EPOCHS:
            print(row(f"  + calibrated, {e} epochs", runs[e]))
        if base == "lcd-atlas" and (0, 5) in shas:
            shipped_sha = shas[(0, 5)]
    for name in SEEN_NAO05:
        if name in shipped_models():
            print(row(f"{name} (trained with the walk)", [scores(predict(load_model(name), test_streams), y_test)]))
    for line in baselines(cal, test_streams):
        print(line)
    if "lcd-atlas-nao05" in shipped_models() and shipped_sha is not None:
        m = load_model("lcd-atlas-nao05")
        same = m.meta.get("weights_sha256") == shipped_sha
        print(f"\nshipped lcd-atlas-nao05 == lcd-atlas + 5 epochs, seed 0: {'yes' if same else 'NO'} "
              f"(weights sha256 {str(m.meta.get('weights_sha256'))[:12]}...)")

    other = d / "ATLAS_10k_05ground.csv"
    if other.is_file() and "lcd-atlas-nao05" in shipped_models():
        o_streams, _, y_o = load([other])
        print(header(f"the calibrated model on another robot: {other.name} (leak-free)"))
        for name in ("lcd-atlas", "lcd-atlas-nao05"):
            print(row(name, [scores(predict(load_model(name), o_streams), y_o)]))

    # how separable the test file is in-distribution (time split; not the protocol)
    Xt = np.vstack([s.X_units for s in test_streams])
    n = int(0.6 * len(y_test))
    ref = []
    for seed in seeds:
        model, _ = fit_lcd(Xt[:n], y_test[:n], seed=seed)
        ref.append(scores(model.predict_units(Xt[n:]), y_test[n:]))
    tail = []
    nao05 = load_model("lcd-atlas-nao05") if "lcd-atlas-nao05" in shipped_models() else None
    print(header("NAO: in-distribution reference, the last 40 % of the test file (time split)"))
    print(row("recipe trained on its first 60 %", ref))
    if nao05 is not None:
        tail.append(scores(nao05.predict_units(Xt[n:]), y_test[n:]))
        print(row("lcd-atlas-nao05 (calibrated)", tail))
    print(row("lcd-atlas (uncalibrated)", [scores(load_model("lcd-atlas").predict_units(Xt[n:]), y_test[n:])]))

    if args.talos_cal and args.talos_test:
        tc_streams, Xtc, ytc = load([args.talos_cal])
        tt_streams, _, ytt = load(args.talos_test)
        print(f"\nTALOS calibration walk: {Path(args.talos_cal).name} ({len(ytc)} rows at 100 Hz, both feet); "
              f"test: {' '.join(Path(f).name for f in args.talos_test)} ({len(ytt)} rows, "
              f"{100 * np.mean(ytt == 2):.1f} % slip)")
        print(header("TALOS (simulated): lcd-atlas calibrated on one walk, against lcd-robust (4 walks + ATLAS + NAO)"))
        init, runs, _ = calibrated_runs("lcd-atlas", Xtc, ytc, [len(s.y) for s in tc_streams], tt_streams, ytt,
                                        seeds, epochs=(5,))
        print(row("lcd-atlas", [scores(predict(init, tt_streams), ytt)]))
        print(row("  + calibrated, 5 epochs", runs[5]))
        if "lcd-robust" in shipped_models():
            print(row("lcd-robust (from scratch, 4 walks + ATLAS + NAO)",
                      [scores(predict(load_model("lcd-robust"), tt_streams), ytt)]))
        for line in baselines(args.talos_cal, tt_streams):
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
