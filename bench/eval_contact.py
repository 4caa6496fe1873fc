"""Reproducible LCD evaluation: the paper-layout table (paper protocol vs leak-free), the equal-SC-recall
comparison with the tuned baselines, and the cross-robot matrix (ATLAS, NAO, simulated TALOS).

    python bench/eval_contact.py --data-dir PATH/TO/lcd-datasets \\
        --talos-test mixed_s11.bag mixed_s12.bag mixed_s13.bag   # serow-lcd simulate --scenario mixed-friction --seed 11/12/13

(the TALOS test walks: ``serow-lcd simulate --scenario mixed-friction --duration 30 --seed 11 --out
talos_mixed_s11.bag``, the same with seed 12, and ``--duration 40 --seed 13``)

Models: every shipped model (the tables "every shipped model on every data set" and "loaded stance called
stable" under foot IMU noise, the latter with --talos-test) and, for the matrix's NAO row, a
model trained here on NAO_05ground with the same recipe (seed 0, cached in --work). Protocol: models train
only on their training walks; every other file is test only; every row is evaluated. Values in %.

Seed spread of the lcd-atlas recipe (trains one model per seed with ``train_lcd``, cached in --work; with
``torch.set_num_threads(1)`` about 40-50 s per seed on a free core; run it alone on a shared machine):

    python bench/eval_contact.py --data-dir PATH/TO/lcd-datasets --seeds 0,1,2,3,4

prints, per test file and scaling, SC/UC/slip recall at p = 0.5, ROC-AUC and UC/slip at SC >= 95 % as
mean +- std (population std over the seeds) and min-max.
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


SPREAD_KEYS = (("SC", "sc_recall"), ("UC", "uc_recall"), ("slip", "slip_recall"), ("AUC", "roc_auc"),
               ("UC@SC95", ("at_sc95", "uc_recall")), ("slip@SC95", ("at_sc95", "slip_recall")))
ATLAS_TRAIN = ROOT / "data" / "lcd" / "ATLAS_21k_02ground.csv"


def _recipe_key() -> str:
    """A fingerprint of the training recipe (the source of the functions that turn the training file into
    weights) and of the training data: cached per-seed models are reused only while it holds."""
    import hashlib
    import inspect

    from serow_lcd.contact import features, model, train
    from serow_lcd.contact.model import sha256_file

    h = hashlib.sha256()
    for fn in (train.fit_lcd, train.build_torch_mlp, train.load_training_files, features.inlier_mask,
               features.fit_scale, features.scale_features, features.lagged, features.to_robot_units):
        h.update(inspect.getsource(fn).encode())
    h.update(repr((model.HIDDEN, train.DROPOUT)).encode())
    h.update(sha256_file(ATLAS_TRAIN).encode())
    return h.hexdigest()[:10]


def seed_model(seed: int, work: Path) -> Path:
    """The lcd-atlas recipe (``serow-lcd train --holdout 0 --data data/lcd/ATLAS_21k_02ground.csv --seed SEED``) trained
    with ``seed``, cached in ``work``; returns the model's metadata path."""
    from serow_lcd.contact.train import train_lcd

    out = work / f"lcd-atlas-s{seed}-{_recipe_key()}"
    if not out.with_suffix(".json").is_file():
        work.mkdir(parents=True, exist_ok=True)
        res = train_lcd([ATLAS_TRAIN], out, seed=seed, name=f"lcd-atlas-s{seed}", holdout=0.0)
        print(f"  trained seed {seed}: {res.train_time_s:.1f} s", flush=True)
    return out.with_suffix(".json")


def _get(r: dict, key):
    return r[key[0]][key[1]] if isinstance(key, tuple) else r[key]


def spread_stats(values) -> dict:
    """mean, population std, min and max of a list of metric values (fractions)."""
    v = np.asarray(values, dtype=np.float64)
    return {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()), "max": float(v.max()), "n": len(v)}


def _paper_sc(stem: str) -> float | None:
    from serow_lcd.contact.evaluate import paper_figures

    f = paper_figures(stem).get("lcd")
    return f["sc_recall"] / 100.0 if f else None


def _extra_metrics(model_path, files, scaling: str) -> dict:
    """Per file: UC recall at the paper's SC recall for that row (the oracle operating point with SC >= the
    paper's SC) and, under per-dataset scaling, SC/UC at p = 0.5 on the test rows the reference code keeps
    (its ContactDataSet drops 3-sigma outliers of the raw channels, then of the scaled |x|, from the test
    file too). Both are diagnostics; our protocol evaluates every row."""
    from serow_lcd.contact.datasets import load_streams
    from serow_lcd.contact.evaluate import reference_code_rows
    from serow_lcd.contact.features import per_dataset_scale, scale_features
    from serow_lcd.contact.metrics import contact_metrics, operating_point
    from serow_lcd.contact.model import load_model

    m = load_model(model_path)
    out = {}
    for f in files:
        st = load_streams(f)[0]
        X, y = m.feature_values(st.X_units), st.y
        scale = per_dataset_scale(X) if scaling == "per-dataset" else m.scale
        p = m.predict_scaled(scale_features(X, scale))
        r = {}
        psc = _paper_sc(st.name)
        if psc is not None:
            r["uc_at_paper_sc"] = operating_point(p, y, psc)["uc_recall"]
        if scaling == "per-dataset":
            keep, Zr = reference_code_rows(X)
            mr = contact_metrics(m.predict_scaled(Zr), y[keep])
            r.update(ref_rows_sc=mr["sc_recall"], ref_rows_uc=mr["uc_recall"], ref_rows_slip=mr["slip_recall"],
                     ref_rows_share=float(keep.mean()))
        out[st.name] = r
    return out


def _cell(values) -> str:
    st = spread_stats(values)
    return f"{100 * st['mean']:.1f}+-{100 * st['std']:.1f} [{100 * st['min']:.1f},{100 * st['max']:.1f}]"


def seed_spread(seeds, data_dir: Path, work: Path, scalings=("per-dataset", "model")) -> str:
    """The lcd-atlas recipe trained with every seed in ``seeds``; per test file (ATLAS 0.4/0.5, NAO 0.5 and
    mixed) and scaling: each metric of ``lcd`` as mean +- std [min, max] over the seeds, in %."""
    import json

    from serow_lcd.contact.evaluate import contact_eval

    files = [str(data_dir / f) for f in ATLAS_TEST + NAO_TEST + ["NAO_05ground.csv"]]
    paths = [seed_model(s, work) for s in seeds]
    shipped = json.loads((ROOT / "models" / "lcd-atlas.json").read_text()).get("weights_sha256")
    same = [s for s, p in zip(seeds, paths) if json.loads(p.read_text()).get("weights_sha256") == shipped]
    lines = [f"== seed spread of the lcd-atlas recipe (trained on ATLAS_21k_02ground only), seeds {seeds}",
             ("   values in %: mean +- std [min, max] over the seeds (population std); SC/UC/slip at p = 0.5; "
              "@SC95 = oracle point with SC >= 95 %;"),
             "   UC@paperSC = the same with SC >= the paper's SC for that row (97 ATLAS, 96 NAO mixed)",
             (f"   the shipped lcd-atlas is seed {same[0] if same else 'none of these'} "
              f"(weights sha256 {'match' if same else 'differ'})")]
    w = 26
    for scaling in scalings:
        per_seed = [contact_eval(files, model=str(p), scaling=scaling, reduced_model=None) for p in paths]
        extra = [_extra_metrics(p, files, scaling) for p in paths]
        cols = [(k, key) for k, key in SPREAD_KEYS] + [("UC@paperSC", "uc_at_paper_sc")]
        lines += ["", f"-- scaling {scaling}", f"{'dataset':<24}" + "".join(f"{k:>{w}}" for k, _ in cols),
                  "-" * (24 + w * len(cols))]
        for stem in per_seed[0].datasets:
            row = f"{stem[:23]:<24}"
            for k, key in cols:
                if k == "UC@paperSC":
                    vals = [e[stem].get(key) for e in extra]
                    row += (_cell(vals) if None not in vals else "-").rjust(w)
                else:
                    row += _cell([_get(r.datasets[stem]["lcd"], key) for r in per_seed]).rjust(w)
            lines.append(row)
        base = per_seed[0]
        lines.append("   baselines (tuned, seed-independent) UC@SC95 / slip@SC95: " + "; ".join(
            f"{stem}: T {100 * base.datasets[stem]['threshold']['at_sc95']['uc_recall']:.1f}/"
            f"{100 * base.datasets[stem]['threshold']['at_sc95']['slip_recall']:.1f}, ST "
            f"{100 * base.datasets[stem]['schmitt']['at_sc95']['uc_recall']:.1f}/"
            f"{100 * base.datasets[stem]['schmitt']['at_sc95']['slip_recall']:.1f}"
            for stem in base.datasets))
        if scaling == "per-dataset":
            lines += ["", ("-- diagnostic: per-dataset, on the test rows the reference code keeps (3-sigma outliers "
                           "dropped from the test file, as github.com/mrsp/lcd ContactDataSet does; not our protocol)"),
                      f"{'dataset':<24}{'rows kept':>12}" + "".join(f"{k:>{w}}" for k in ("SC", "UC", "slip")),
                      "-" * (36 + 3 * w)]
            for stem in per_seed[0].datasets:
                row = f"{stem[:23]:<24}{100 * extra[0][stem]['ref_rows_share']:>11.1f}%"
                for key in ("ref_rows_sc", "ref_rows_uc", "ref_rows_slip"):
                    row += _cell([e[stem][key] for e in extra]).rjust(w)
                lines.append(row)
    return "\n".join(lines)


def _trained_on(model, path) -> bool:
    from serow_lcd.contact.model import sha256_file

    digest = sha256_file(path) if Path(path).is_file() else None
    return any(f.get("sha256") == digest for f in model.meta.get("training", {}).get("files", []))


def _rates_cell(m) -> str:
    return (f"{_pct(m['sc_recall'])}/{_pct(m['uc_recall'])}/{_pct(m['slip_recall'])} "
            f"({_pct(m['at_sc95']['uc_recall'])})")


def shipped_table(csvs, talos_logs) -> str:
    """Rows: shipped models; columns: each LCD CSV, the TALOS test walks pooled with their real foot IMU and
    with the virtual one. Leak-free (model scaling); a data set a model was trained on shows 'train'."""
    from serow_lcd.contact.datasets import load_streams
    from serow_lcd.contact.evaluate import default_baselines, evaluate_methods
    from serow_lcd.contact.model import load_model, shipped_models

    fixed = default_baselines()
    models = {name: load_model(name) for name in shipped_models()}
    cols = [(Path(c).stem[:22], [c], "auto") for c in csvs]
    if talos_logs:
        cols += [("TALOS sim (real IMU)", talos_logs, "real"), ("TALOS sim (virtual IMU)", talos_logs, "virtual")]
    cells = {}
    for label, files, imu in cols:
        streams = [(st.X_units, st.y) for f in files for st in load_streams(f, foot_imu=imu)]
        res, _ = evaluate_methods(streams, "model", models, fixed)
        for name, m in models.items():
            cells[name, label] = "train" if any(_trained_on(m, f) for f in files) else _rates_cell(res[name])
    w = 27
    lines = [f"{'model':<22}" + "".join(f"{c[0]:>{w}}" for c in cols), "-" * (22 + w * len(cols))]
    for name in models:
        lines.append(f"{name:<22}" + "".join(f"{cells[name, c[0]]:>{w}}" for c in cols))
    return "\n".join(lines)


NOISE_LEVELS = (0.0, 0.02, 0.04, 0.08)


def noise_table(talos_logs, seed: int = 0) -> str:
    """Per shipped model: the share of loaded stance samples called stable on the TALOS walks (feet and walks
    pooled) with the foot IMU gyro noise raised to each of NOISE_LEVELS (and the accelerometer's by 5 x that
    in m/s^2), and with the virtual foot IMU (no noise added)."""
    from serow_lcd.contact import get_source
    from serow_lcd.contact.model import shipped_models
    from serow_lcd.contact.robustness import loaded_stance_share, with_foot_imu_noise
    from serow_lcd.contact.virtual_imu import with_foot_imu
    from serow_lcd.io import read_log
    from serow_lcd.robot import Robot

    rb = Robot("talos")
    logs = [read_log(p, config="talos") for p in talos_logs]
    variants = [[with_foot_imu_noise(lg, sd, 5 * sd, seed=seed + k) for k, lg in enumerate(logs)] for sd in NOISE_LEVELS]
    variants.append([with_foot_imu(lg, rb, "virtual") for lg in logs])
    cols = [f"gyro +{s:g}" for s in NOISE_LEVELS] + ["virtual IMU"]
    lines = [f"{'model':<22}" + "".join(f"{c:>14}" for c in cols) + f"{'samples':>10}", "-" * (32 + 14 * len(cols))]
    for name in shipped_models():
        row, n = f"{name:<22}", 0
        for v in variants:
            res = [loaded_stance_share(get_source("lcd", rb, model=name).batch(lg), orig, rb.weight_n)
                   for lg, orig in zip(v, logs)]
            n = sum(k for _, k in res)
            row += f"{100 * sum(s * k for s, k in res) / n:14.1f}"
        lines.append(row + f"{n:>10}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", default=os.environ.get("SEROW_LCD_DATA", "data/lcd"),
                    help="directory of the LCD CSVs (ATLAS_*, NAO_*)")
    ap.add_argument("--talos-test", nargs="*", default=[], help="held-out simulated TALOS logs (labelled)")
    ap.add_argument("--work", default="/tmp/serow_lcd_eval", help="cache for models trained here (NAO row)")
    ap.add_argument("--no-matrix", action="store_true", help="skip the cross-robot matrix")
    ap.add_argument("--seeds", default=None,
                    help="comma list of training seeds: only print the seed spread of the lcd-atlas recipe "
                         "(one model trained per seed, cached in --work)")
    ap.add_argument("--scalings", default="per-dataset,model",
                    help="scalings of the --seeds table (default per-dataset,model)")
    args = ap.parse_args()
    if args.seeds is not None:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
        scalings = [s.strip() for s in args.scalings.split(",") if s.strip()]
        print(seed_spread(seeds, Path(args.data_dir), Path(args.work), scalings))
        return

    from serow_lcd.contact.evaluate import contact_eval
    from serow_lcd.contact.model import (
        DEFAULT_MODEL,
        DEFAULT_REDUCED_MODEL,
        load_model,
        shipped_models,
    )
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

    if DEFAULT_MODEL != "lcd-atlas":
        print(f"\n== the same table for the default model {DEFAULT_MODEL} (trained on "
              + ", ".join(f["name"] for f in load_model(DEFAULT_MODEL).meta["training"]["files"]) + ")\n")
        print(paper_table({s: contact_eval(data, model=DEFAULT_MODEL, scaling=s, reduced_model=DEFAULT_REDUCED_MODEL)
                           for s in ("per-dataset", "model")}))

    print("\n== every shipped model on every data set, leak-free (model scaling): SC / UC / slip at p >= 0.5 "
          "(UC @SC95); 'train' = the model was trained on it\n")
    print(shipped_table([str(d / f) for f in ["ATLAS_21k_02ground.csv"] + ATLAS_TEST + ["NAO_05ground.csv"] + NAO_TEST],
                        list(args.talos_test)))
    if args.talos_test:
        print("\n== loaded stance called stable (stable label, Fz >= W/2, p >= 0.5; every 500 Hz sample) on the TALOS "
              "test walks, foot IMU gyro noise raised (white, std rad/s), and with the virtual foot IMU\n")
        print(noise_table(list(args.talos_test)))

    if args.no_matrix:
        return
    # cross-robot matrix
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    nao_model = work / "lcd-nao"
    if not nao_model.with_suffix(".json").is_file():
        train_lcd([ROOT / "data" / "lcd" / "NAO_05ground.csv"], nao_model, seed=0, name="lcd-nao", holdout=0.0)
    models = {"ATLAS (lcd-atlas)": "lcd-atlas", "NAO (NAO_05ground)": str(nao_model) + ".json"}
    models.update({name: name for name in shipped_models() if name != "lcd-atlas"})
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
