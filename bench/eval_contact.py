"""Reproducible LCD evaluation: the paper-layout table (paper protocol vs leak-free), the equal-SC-recall
comparison with the tuned baselines, and the cross-robot matrix (ATLAS, NAO, simulated TALOS).

    python bench/eval_contact.py --data-dir PATH/TO/lcd-datasets \\
        --talos-test mixed_s11.bag mixed_s12.bag mixed_s13.bag   # serow-lcd simulate --scenario mixed-friction --seed 11/12/13

(the TALOS test walks: ``serow-lcd simulate --scenario mixed-friction --duration 30 --seed 11 --out
talos_mixed_s11.bag``, the same with seed 12, and ``--duration 40 --seed 13``)

Models: the shipped lcd-atlas / lcd-atlas-reduced / lcd-talos (if present) and, for the matrix's NAO row, a
model trained here on NAO_05ground with the same recipe (seed 0, cached in --work). Protocol: models train
only on their training walks; every other file is test only; every row is evaluated. Values in %.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ATLAS_TEST = ["ATLAS_7k_04ground.csv", "ATLAS_10k_05ground.csv"]
NAO_TEST = ["NAO_13k_mixedFriction.csv"]


def _pct(v):
    return "  n/a" if np.isnan(v) else f"{100 * v:5.1f}"


def paper_table(res_by_scaling: dict) -> str:
    """One line per data set: LCD / T / ST SC and UC for each scaling, the paper's beside them."""
    from serow_lcd.contact.evaluate import paper_figures

    scalings = list(res_by_scaling)
    first = res_by_scaling[scalings[0]]
    head = f"{'dataset':<30}{'method':<12}" + "".join(f"{s + ' SC':>16}{'UC':>6}{'slip':>6}" for s in scalings) \
        + f"{'paper SC':>10}{'UC':>5}"
    lines = [head, "-" * len(head)]
    for stem in first.datasets:
        pap = paper_figures(stem)
        for m in ("lcd", "lcd-reduced", "threshold", "schmitt", "fcm"):
            if m not in first.datasets[stem]:
                continue
            row = f"{stem[:29]:<30}{m:<12}"
            for s in scalings:
                r = res_by_scaling[s].datasets[stem][m]
                row += f"{_pct(r['sc_recall']):>16}{_pct(r['uc_recall']):>6}{_pct(r['slip_recall']):>6}"
            p = pap.get(m)
            row += f"{p['sc_recall']:>10d}{p['uc_recall']:>5d}" if p else ""
            lines.append(row)
    return "\n".join(lines)


def sc95_table(res, stems) -> str:
    head = f"{'dataset':<30}{'method':<12}{'SC':>7}{'UC':>7}{'slip':>7}"
    lines = [head, "-" * len(head)]
    for stem in stems:
        if stem not in res.datasets:
            continue
        for m, r in res.datasets[stem].items():
            a = r["at_sc95"]
            lines.append(f"{stem[:29]:<30}{m:<12}{_pct(a['sc_recall']):>7}{_pct(a['uc_recall']):>7}{_pct(a['slip_recall']):>7}")
    return "\n".join(lines)


def pooled(res, stems, method) -> dict:
    """Row-weighted mean of the metrics of a method over several data sets."""
    rows = [res.datasets[s][method] for s in stems if s in res.datasets]
    n = np.array([r["rows"] for r in rows], dtype=float)
    out = {k: float(np.sum([r[k] * w for r, w in zip(rows, n)]) / n.sum()) for k in ("sc_recall", "uc_recall", "slip_recall")}
    out["uc_at_sc95"] = float(np.sum([r["at_sc95"]["uc_recall"] * w for r, w in zip(rows, n)]) / n.sum())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", default=os.environ.get("SEROW_LCD_DATA", "data/lcd"),
                    help="directory of the LCD CSVs (ATLAS_*, NAO_*)")
    ap.add_argument("--talos-test", nargs="*", default=[], help="held-out simulated TALOS logs (labelled)")
    ap.add_argument("--work", default="/tmp/serow_lcd_eval", help="cache for models trained here (NAO row)")
    ap.add_argument("--no-matrix", action="store_true", help="skip the cross-robot matrix")
    args = ap.parse_args()

    from serow_lcd.contact.evaluate import contact_eval
    from serow_lcd.contact.model import load_model, shipped_models
    from serow_lcd.contact.train import train_lcd

    d = Path(args.data_dir)
    csvs = [d / f for f in ATLAS_TEST + ["NAO_05ground.csv"] + NAO_TEST]
    data = [str(p) for p in csvs] + list(args.talos_test)
    cal = [str(ROOT / "data" / "lcd" / "ATLAS_21k_02ground.csv"), str(ROOT / "data" / "lcd" / "NAO_05ground.csv")]

    print("== LCD evaluation on variable friction datasets (model lcd-atlas, trained on ATLAS_21k_02ground only)")
    print("   per-dataset = the paper's protocol (each test set scaled by its own max; T/ST tuned per test set)")
    print("   model       = leak-free (robot units + the model's training scale; T/ST tuned on the training set)\n")
    res = {s: contact_eval(data, model="lcd-atlas", scaling=s) for s in ("per-dataset", "model")}
    print(paper_table(res))

    csv_only = [str(p) for p in csvs if "NAO_05" not in p.name]
    print("\n== calibration scaling (leak-free, per robot: scale = max of another walk of the same robot; "
          "ATLAS: ATLAS_21k_02ground, NAO: NAO_05ground)\n")
    rc = contact_eval(csv_only, model="lcd-atlas", scaling="calibration", calibration=cal)
    print(paper_table({"calibration": rc}))

    mixed = [k for k in res["model"].datasets if "mixed" in k.lower()]
    for s in ("per-dataset", "model"):
        print(f"\n== equal SC recall (>= 95 %, oracle operating point per method), mixed friction, scaling {s}\n")
        print(sc95_table(res[s], mixed))
    print("\n== equal SC recall, calibration scaling\n")
    print(sc95_table(rc, ["NAO_13k_mixedFriction"]))

    if args.no_matrix:
        return
    # cross-robot matrix
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    nao_model = work / "lcd-nao"
    if not nao_model.with_suffix(".json").is_file():
        train_lcd([ROOT / "data" / "lcd" / "NAO_05ground.csv"], nao_model, seed=0, name="lcd-nao")
    models = {"ATLAS (lcd-atlas)": "lcd-atlas", "NAO (NAO_05ground)": str(nao_model) + ".json"}
    if "lcd-talos" in shipped_models():
        models["TALOS sim (lcd-talos)"] = "lcd-talos"
    if "lcd-talos-atlas" in shipped_models():
        models["TALOS sim + ATLAS"] = "lcd-talos-atlas"
    tests = {"ATLAS": [str(d / f) for f in ATLAS_TEST], "NAO mixed": [str(d / f) for f in NAO_TEST]}
    if args.talos_test:
        tests["TALOS sim mixed"] = list(args.talos_test)
    for s in ("model", "per-dataset"):
        print(f"\n== cross-robot matrix, scaling {s}: SC / UC at p >= 0.5, and UC at SC >= 95 % (rows: training "
              f"robot, columns: test robot)\n")
        head = f"{'trained on':<24}" + "".join(f"{t:>24}" for t in tests)
        print(head)
        print("-" * len(head))
        for mname, mpath in models.items():
            load_model(mpath)
            row = f"{mname:<24}"
            for files in tests.values():
                r = contact_eval(files, model=mpath, scaling=s, reduced_model=None)
                stems = list(r.datasets)
                p = pooled(r, stems, "lcd")
                row += f"{_pct(p['sc_recall']):>10}/{_pct(p['uc_recall'])} ({_pct(p['uc_at_sc95'])})"
            print(row)


if __name__ == "__main__":
    main()
