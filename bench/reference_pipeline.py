"""The paper's protocol two ways: our recipe (the paper's text) and the public reference code's pipeline.

The paper's table (LCD, "variable friction datasets") was produced with the authors' code, whose pipeline
differs from the paper's text in a few places (read at github.com/mrsp/lcd, HEAD ef679c2; nothing copied):
a second 3-sigma outlier pass on the scaled |x|, dropout after the 64-unit layer, batch 128, lr 1e-4,
10 epochs, and, at test time, the same two outlier passes applied to the test file (which drops 26-31 % of
its rows). This bench trains both pipelines on ATLAS_21k_02ground for each seed and prints SC / UC recall
at p = 0.5 under the paper's per-dataset scaling, on every test row and on the rows the reference code
keeps, beside the paper's figures:

    python bench/reference_pipeline.py --data-dir PATH/TO/lcd-datasets [--seeds 0,1,2,3,4]

Our recipe with seed 0 is the shipped lcd-atlas (checked by weights sha256). Training: ~50 s per seed for
ours, ~3 s for the reference pipeline, on this machine.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from serow_lcd.contact.datasets import load_streams
from serow_lcd.contact.evaluate import paper_figures, reference_code_rows
from serow_lcd.contact.features import (
    FEATURES,
    fit_scale,
    inlier_mask,
    per_dataset_scale,
    scale_features,
)
from serow_lcd.contact.metrics import contact_metrics, operating_point
from serow_lcd.contact.model import LcdModel, load_model
from serow_lcd.contact.thresholds import schmitt_filter, tune_schmitt
from serow_lcd.contact.train import fit_lcd, torch_weights

ROOT = Path(__file__).resolve().parents[1]

TESTS = ("ATLAS_7k_04ground", "ATLAS_10k_05ground", "NAO_13k_mixedFriction")


def train_reference(X: np.ndarray, y: np.ndarray, seed: int) -> LcdModel:
    """The reference code's training pipeline (see the module doc) in PyTorch, as an LcdModel."""
    import torch
    from torch import nn

    torch.set_num_threads(1)
    keep, Z = reference_code_rows(X)
    yk = y[keep]
    T = np.column_stack([(yk == 0), (yk != 0)]).astype(np.float32)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = nn.Sequential(nn.Linear(12, 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, 64),
                        nn.ReLU(), nn.Dropout(0.3), nn.Linear(64, 128), nn.ReLU(), nn.Linear(128, 2))
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    loss_fn = nn.BCEWithLogitsLoss()
    Zt, Tt = torch.from_numpy(Z.astype(np.float32)), torch.from_numpy(T)
    net.train()
    for _ in range(10):
        perm = torch.from_numpy(rng.permutation(len(Zt)))
        for k in range(0, len(Zt), 128):
            bi = perm[k:k + 128]
            opt.zero_grad(set_to_none=True)
            loss_fn(net(Zt[bi]), Tt[bi]).backward()
            opt.step()
    net.eval()
    W, b = torch_weights(net)
    # the scale of the training rows (the metadata needs one; the paper's protocol rescales every test set)
    return LcdModel(W, b, {"features": list(FEATURES), "scaling": {"scale": fit_scale(X[inlier_mask(X)]).tolist()},
                           "window": 1})


def scores(model: LcdModel, X: np.ndarray, y: np.ndarray) -> dict:
    """SC / UC / slip recall at p = 0.5, per-dataset scaling: every row, and the reference code's rows."""
    p_all = model.predict_scaled(scale_features(X, per_dataset_scale(X)))
    keep, Zr = reference_code_rows(X)
    m_all, m_ref = contact_metrics(p_all, y), contact_metrics(model.predict_scaled(Zr), y[keep])
    return {"all": m_all, "ref": m_ref, "ref_share": float(keep.mean())}


def cell(vals) -> str:
    v = 100 * np.asarray(vals)
    return f"{v.mean():.1f}+-{v.std():.1f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-dir", default=str(ROOT / "data" / "lcd"), help="folder with the LCD paper's CSVs")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    args = ap.parse_args()
    d = Path(args.data_dir)
    missing = [f"{s}.csv" for s in TESTS if not (d / f"{s}.csv").is_file()]
    if missing:
        sys.exit(f"reference_pipeline: {', '.join(missing)} not found in {d} (--data-dir: the LCD CSV folder)")
    seeds = [int(s) for s in args.seeds.split(",")]
    tr = load_streams(ROOT / "data" / "lcd" / "ATLAS_21k_02ground.csv")[0]
    tests = {s: load_streams(d / f"{s}.csv")[0] for s in TESTS}
    shipped = load_model("lcd-atlas").meta["weights_sha256"]
    res = {"ours": [], "reference": []}
    t_ours = t_ref = 0.0
    same = None
    for seed in seeds:
        t0 = time.perf_counter()
        ours, _ = fit_lcd(tr.X_units, tr.y, seed=seed)
        t_ours += time.perf_counter() - t0
        if seed == 0:
            same = ours.weights_sha256() == shipped
        t0 = time.perf_counter()
        ref = train_reference(tr.X_units, tr.y, seed)
        t_ref += time.perf_counter() - t0
        res["ours"].append({s: scores(ours, st.X_units, st.y) for s, st in tests.items()})
        res["reference"].append({s: scores(ref, st.X_units, st.y) for s, st in tests.items()})
    print(f"paper's protocol (train ATLAS_21k_02ground, per-dataset scaling), p = 0.5, seeds {args.seeds}; "
          f"SC / UC recall in %, mean +- std over seeds")
    print(f"training: ours {t_ours / len(seeds):.1f} s per seed, reference pipeline {t_ref / len(seeds):.1f} s; "
          f"ours with seed 0 is the shipped lcd-atlas: {'yes' if same else 'no' if same is not None else 'seed 0 not run'}\n")
    head = f"{'dataset':<24}{'paper SC/UC':>12}" + "".join(
        f"{h:>24}" for h in ("ours, every row", "ours, ref rows", "ref pipe, every row", "ref pipe, ref rows"))
    print(head)
    print("-" * len(head))
    for s in TESTS:
        pf = paper_figures(s).get("lcd")
        paper = f"{pf['sc_recall']:.0f}/{pf['uc_recall']:.0f}" if pf else "-"
        line = f"{s:<24}{paper:>12}"
        for name in ("ours", "reference"):
            for rows in ("all", "ref"):
                sc = [r[s][rows]["sc_recall"] for r in res[name]]
                uc = [r[s][rows]["uc_recall"] for r in res[name]]
                line += f"{cell(sc) + ' / ' + cell(uc):>24}"
        print(line)
    print("\nref rows kept: " + ", ".join(f"{s} {100 * res['ours'][0][s]['ref_share']:.0f} %" for s in TESTS))

    # are the files the paper's? the tuned baselines at the paper's own SC recall for them (seed-free)
    print("\nbaselines on every row, tuned on the test file itself (the paper: 'finely tuned for each dataset'): "
          "UC recall in % at SC recall >= the paper's SC for that method, against the paper's UC")
    print(f"{'dataset':<24}{'threshold: paper SC/UC -> ours UC':>38}{'schmitt: paper SC/UC -> ours UC':>36}")
    for s in TESTS:
        pf = paper_figures(s)
        st = tests[s]
        fz, y = st.X_units[:, 2], st.y
        t = pf["threshold"]
        uc_t = operating_point(fz, y, t["sc_recall"] / 100)["uc_recall"]
        h = pf["schmitt"]
        lo, hi = tune_schmitt(fz, y, 1.0, min_sc_recall=h["sc_recall"] / 100)
        pred = schmitt_filter(fz, lo, hi).astype(bool)
        uc_s = float(np.mean(~pred[y != 0]))
        cell_t = "{}/{} -> {:.1f}".format(t["sc_recall"], t["uc_recall"], 100 * uc_t)
        cell_s = "{}/{} -> {:.1f}".format(h["sc_recall"], h["uc_recall"], 100 * uc_s)
        print(f"{s:<24}{cell_t:>38}{cell_s:>36}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
