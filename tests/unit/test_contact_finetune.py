"""Per-robot calibration by fine-tuning (`serow-lcd train --init MODEL`): the model's inputs are kept, the
weights start from it, the metadata says so, mismatches are refused, and the shipped NAO-calibrated model
is what its metadata claims. (Its accuracy on the held-out NAO_13k_mixedFriction, which is not bundled, is
measured by bench/eval_calibration.py.)"""
import numpy as np
import pytest

from serow_lcd.cli import main
from serow_lcd.contact.datasets import PROJECT_ROOT, load_streams
from serow_lcd.contact.features import REDUCED_FEATURES
from serow_lcd.contact.model import load_model
from serow_lcd.contact.train import FINE_TUNE_EPOCHS, FINE_TUNE_LR, fit_lcd, train_lcd
from serow_lcd.errors import SerowError

NAO05 = PROJECT_ROOT / "data" / "lcd" / "NAO_05ground.csv"


def _nao05(n: int | None = 1500):
    s = load_streams(NAO05)[0]
    return s.X_units[:n], s.y[:n]


def test_fine_tune_keeps_inputs_and_starts_from_the_weights():
    base = load_model("lcd-atlas")
    X, y = _nao05()
    m, facts = fit_lcd(X, y, seed=0, epochs=1, init=base)
    assert m.features == base.features and m.window == base.window
    np.testing.assert_array_equal(m.scale, base.scale)          # the leak-free robot-unit scale is kept
    assert m.meta["recipe"]["lr"] == FINE_TUNE_LR and m.meta["recipe"]["epochs"] == 1
    assert m.meta["recipe"]["fine_tuned_from"]["weights_sha256"] == base.meta["weights_sha256"]
    assert m.meta["scaling"]["kept_from"] == "lcd-atlas"
    # one epoch at a small rate moves the weights, but stays near the start (not a fresh random init)
    d_ft = np.linalg.norm(m.W[0] - base.W[0]) / np.linalg.norm(base.W[0])
    scratch, _ = fit_lcd(X, y, seed=0, epochs=1)
    d_scratch = np.linalg.norm(scratch.W[0] - base.W[0]) / np.linalg.norm(base.W[0])
    assert 0 < d_ft < 0.5 < d_scratch
    # and it fits the NAO rows better than the model it started from
    assert _bce(m, X, y) < 0.8 * _bce(base, X, y)
    assert facts["rows_used"] <= len(y)


def _bce(model, X, y):
    p = np.clip(model.predict_units(X), 1e-7, 1 - 1e-7)
    t = (y == 0).astype(float)
    return float(-np.mean(t * np.log(p) + (1 - t) * np.log(1 - p)))


def test_fine_tune_refuses_other_inputs():
    base = load_model("lcd-atlas")
    X, y = _nao05(300)
    with pytest.raises(SerowError, match="features are fx,fy"):
        fit_lcd(X, y, REDUCED_FEATURES, epochs=1, init=base)
    with pytest.raises(SerowError, match="window is 1, not 3"):
        fit_lcd(X, y, window=3, epochs=1, init=base)
    with pytest.raises(SerowError, match="outliers on features, not channels"):
        fit_lcd(X, y, epochs=1, init=base, outliers_on="channels")
    with pytest.raises(SerowError, match="positive learning rate"):
        fit_lcd(X, y, epochs=1, lr=0.0, init=base)


def test_cli_fine_tune_and_defaults(tmp_path, capsys):
    out = tmp_path / "cal"
    rc = main(["train", "--init", "lcd-atlas-reduced", "--data", str(NAO05), "--out", str(out), "--epochs", "1"])
    assert rc == 0
    assert "fine-tuned from: lcd-atlas-reduced" in capsys.readouterr().out
    m = load_model(out)
    assert m.features == REDUCED_FEATURES                        # the base model's features, not the default 12
    assert m.meta["training"]["files"][0]["name"] == "NAO_05ground.csv"
    assert main(["train", "--init", "lcd-atlas", "--features", "reduced", "--data", str(NAO05),
                 "--out", str(tmp_path / "x")]) == 2
    assert "does not match" in capsys.readouterr().err


def test_shipped_nao_calibrated_model():
    m = load_model("lcd-atlas-nao05")
    base = load_model("lcd-atlas")
    rec = m.meta["recipe"]
    assert rec["fine_tuned_from"] == {"name": "lcd-atlas", "weights_sha256": base.meta["weights_sha256"],
                                      "training_files": ["ATLAS_21k_02ground.csv"]}
    assert rec["epochs"] == FINE_TUNE_EPOCHS and rec["lr"] == FINE_TUNE_LR
    assert [f["name"] for f in m.meta["training"]["files"]] == ["NAO_05ground.csv"]   # never the mixed file
    np.testing.assert_array_equal(m.scale, base.scale)


def test_train_lcd_accepts_a_model_object(tmp_path):
    base = load_model("lcd-atlas")
    res = train_lcd([NAO05], tmp_path / "m", epochs=1, init=base)
    assert res.fine_tuned_from == "lcd-atlas"


def test_shipped_nao_calibrated_model_is_reproduced_by_its_command(tmp_path):
    """The documented command (docs/contact.md, "Retraining the shipped models") gives the shipped weights."""
    res = train_lcd([NAO05], tmp_path / "lcd-atlas-nao05", seed=0, init="lcd-atlas", name="lcd-atlas-nao05",
                    holdout=0.0)  # the command says --holdout 0
    # the same model, not the same bytes: float32 training differs in its last bits across CPUs and BLAS builds
    mine, shipped = load_model(res.model_path), load_model("lcd-atlas-nao05")
    for a, b in zip(mine.W + mine.b, shipped.W + shipped.b):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-4)
    X, _ = _nao05(n=None)
    p, q = mine.predict_units(X), shipped.predict_units(X)
    assert np.max(np.abs(p - q)) < 1e-3 and np.mean((p >= 0.5) == (q >= 0.5)) > 0.999
