"""Training: the recipe learns, is reproducible with a seed, and removes outliers from training data only."""
import numpy as np
import pytest

from serow_lcd.contact.features import FEATURES, inlier_mask, per_dataset_scale
from serow_lcd.contact.train import fit_lcd
from serow_lcd.errors import SerowError


def _data(n=1200, seed=0):
    rng = np.random.default_rng(seed)
    y = (rng.random(n) < 0.4).astype(np.int8)           # 40 % unstable
    X = rng.normal(0, 0.05, (n, 12))
    X[:, 2] += np.where(y == 0, 0.8, 0.05)               # fz / weight
    X[:, 9:12] += np.where(y == 0, 0.0, 0.5)[:, None]    # the foot turns when not in stable contact
    X[0, 2] = 50.0                                       # an outlier row
    return X, y


def test_fit_learns_and_is_seeded():
    X, y = _data()
    m1, f1 = fit_lcd(X, y, FEATURES, seed=3, epochs=3)
    m2, _ = fit_lcd(X, y, FEATURES, seed=3, epochs=3)
    m3, _ = fit_lcd(X, y, FEATURES, seed=4, epochs=3)
    p = m1.predict_units(X)
    assert np.mean((p >= 0.5) == (y == 0)) > 0.95
    np.testing.assert_array_equal(m1.W[0], m2.W[0])
    assert not np.array_equal(m1.W[0], m3.W[0])
    assert f1["rows_used"] < f1["rows_total"]                # the outlier row was dropped
    assert m1.scale[2] < 5.0                                 # ...and does not set the fz scale
    assert len(f1["loss_per_epoch"]) == 3 and f1["loss_per_epoch"][-1] < f1["loss_per_epoch"][0]


def test_fit_reduced_features():
    X, y = _data()
    m, _ = fit_lcd(X, y, ("fz", "wx", "wy", "wz"), seed=0, epochs=2)
    assert m.W[0].shape == (4, 128) and m.features == ("fz", "wx", "wy", "wz")


def test_fit_rejects_bad_input():
    X, y = _data(100)
    with pytest.raises(SerowError, match="both stable and unstable"):
        fit_lcd(X, np.zeros(100, np.int8), FEATURES, epochs=1)
    with pytest.raises(SerowError, match=r"\(N,12\)"):
        fit_lcd(X[:, :5], y, FEATURES, epochs=1)


def test_scaling_helpers():
    X, _ = _data()
    m = inlier_mask(X)
    assert not m[0] and m[1:].mean() > 0.95
    s = per_dataset_scale(X)
    assert s[2] < 2.0                                        # the outlier does not set the max


def test_model_metadata_records_no_machine_paths(tmp_path):
    import json
    from pathlib import Path

    from serow_lcd.contact.datasets import PROJECT_ROOT, recorded_path

    inside = PROJECT_ROOT / "data" / "lcd" / "ATLAS_21k_02ground.csv"
    assert recorded_path(inside) == "data/lcd/ATLAS_21k_02ground.csv"
    assert recorded_path(tmp_path / "walk.bag") is None
    for meta in (PROJECT_ROOT / "models").glob("*.json"):
        for f in json.loads(meta.read_text())["training"]["files"]:
            assert f["path"] is None or not Path(f["path"]).is_absolute(), (meta.name, f["path"])


def test_robot_override_must_not_relabel_a_named_csv(tmp_path):
    """``--robot talos`` with an ATLAS CSV would put the ATLAS rows in TALOS units: refused, one line."""
    from serow_lcd.contact.train import load_training_files
    from serow_lcd.io.lcd_csv import write_lcd_csv

    X, y = _data(50)
    f = tmp_path / "ATLAS_tiny.csv"
    write_lcd_csv(f, X * 1000.0, y)
    with pytest.raises(SerowError, match="file name says robot 'atlas' but robot 'talos'"):
        load_training_files([f], robot="talos")
    Xa, _, info, _ = load_training_files([f], robot="atlas")     # the same robot is fine
    assert info[0]["robot"] == "atlas" and Xa.shape == (50, 12)
