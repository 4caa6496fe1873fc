"""Scale-free ratio features (``--features ratio``): values on known wrenches, robot-unit invariance, and a
ratio model trained, saved, loaded and run (batch == streaming)."""
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.cli.contact import _features
from serow_lcd.contact import foot_samples
from serow_lcd.contact.features import (
    RATIO_FEATURES,
    RobotUnits,
    check_features,
    feature_matrix,
    inlier_mask,
    to_robot_units,
)
from serow_lcd.contact.lcd import LcdSource
from serow_lcd.contact.model import load_model
from serow_lcd.contact.train import fit_lcd
from serow_lcd.errors import SerowError
from serow_lcd.io.lcd_csv import read_lcd_csv
from serow_lcd.log import ImuStream, JointStream, LabelStream, Log, WrenchStream

DATA = Path(__file__).resolve().parents[2] / "data" / "lcd"
UNITS = RobotUnits(weight_n=100.0, foot_length_m=0.2)


def _row(f, tau, a=(0.1, -0.2, 0.3), w=(0.01, 0.02, -0.03)):
    return np.r_[f, tau, a, w].astype(float)


def test_ratio_values_on_known_wrenches():
    X = np.vstack([
        _row((3, 4, 50), (-1, 2, 0.5)),        # |F_t| = 5 N on 50 N; CoP 2/(50*0.2) = 0.2, -1/10 = -0.1
        _row((-6, 8, 100), (0, -4, -1)),       # mu 0.1; cop_x -0.2; torsion 1/(100*0.2) = 0.05
        _row((1, 1, 1.5), (0.3, 0.3, 0.3)),    # 1.5 N < 2 % of 100 N: ratios 0
        _row((30, 0, 10), (0, 5, 0)),          # mu 3 -> clipped to 1; cop_x 2.5 -> 1
        _row((0, 0, -20), (1, 1, 1)),          # pulling (Fz < 0): no load, ratios 0
    ])
    F = feature_matrix(to_robot_units(X, UNITS), RATIO_FEATURES)
    assert F.shape == (5, 11)
    col = {n: F[:, i] for i, n in enumerate(RATIO_FEATURES)}
    np.testing.assert_allclose(col["fz"], [0.5, 1.0, 0.015, 0.1, -0.2])          # load share Fz / (m g)
    np.testing.assert_allclose(col["mu_util"], [0.1, 0.1, 0, 1.0, 0], atol=1e-12)
    np.testing.assert_allclose(col["cop_x"], [0.2, -0.2, 0, 1.0, 0], atol=1e-12)
    np.testing.assert_allclose(col["cop_y"], [-0.1, 0, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(col["torsion"], [0.05, 0.05, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(F[:, 5:], X[:, 6:])                                # foot IMU in SI


def test_ratios_do_not_depend_on_the_robot_constants():
    X, _ = read_lcd_csv(DATA / "ATLAS_21k_02ground.csv")
    X = X[:2000]
    a = feature_matrix(to_robot_units(X, RobotUnits(1700.0, 0.26)), RATIO_FEATURES)
    b = feature_matrix(to_robot_units(X * [3, 3, 3, 3, 3, 3, 1, 1, 1, 1, 1, 1], RobotUnits(5100.0, 0.26)),
                       RATIO_FEATURES)
    np.testing.assert_allclose(a, b, atol=1e-12)       # a 3x heavier robot with 3x the forces: same inputs
    c = feature_matrix(to_robot_units(X, RobotUnits(1700.0, 0.52)), RATIO_FEATURES)
    np.testing.assert_allclose(c[:, 1], a[:, 1])       # friction utilisation does not use the foot length
    np.testing.assert_allclose(c[:, 2:5], np.clip(a[:, 2:5] / 2, -1, 1), atol=1e-12)   # CoP in foot lengths
    assert np.all(np.isfinite(a)) and np.all(np.abs(a[:, 1:5]) <= 1.0)


def test_feature_names():
    assert _features("ratio") == RATIO_FEATURES
    assert check_features(["fz", "mu_util"]) == ("fz", "mu_util")
    with pytest.raises(SerowError, match="unknown LCD feature"):
        check_features(["fz", "friction"])


def _log(X, y):
    n = len(y)
    t = (np.arange(n) * 10_000_000).astype(np.int64)
    ft, imu, lab = {}, {}, {}
    for foot, sh in (("left", 0), ("right", n // 2)):
        Xs, ys = np.roll(X, sh, axis=0), np.roll(y, sh)
        ft[foot] = WrenchStream(t, force=Xs[:, 0:3], torque=Xs[:, 3:6])
        imu[foot] = ImuStream(t, accel=Xs[:, 6:9] + [0, 0, 9.81], omega=Xs[:, 9:12])
        lab[foot] = LabelStream(t, label=ys)
    return Log(base_imu=ImuStream(t, omega=np.zeros((n, 3)), accel=np.zeros((n, 3))),
               joints=JointStream(t, names=("j",), q=np.zeros((n, 1))), ft=ft, foot_imu=imu, labels=lab)


def test_ratio_model_trains_loads_and_predicts(tmp_path):
    X, y = read_lcd_csv(DATA / "ATLAS_21k_02ground.csv")
    X, y = X[::4], y[::4]
    units = RobotUnits(175.0 * 9.81, 0.26)
    model, _ = fit_lcd(to_robot_units(X, units), y, RATIO_FEATURES, seed=0, epochs=2)
    assert model.meta["architecture"]["layers"][0] == 11 and len(model.scale) == 11
    path = model.save(tmp_path / "ratio")
    m = load_model(path, expect_features=RATIO_FEATURES)
    p = m.predict_raw(X, units)
    assert np.mean((p >= 0.5) == (y == 0)) > 0.85      # learns the ATLAS rows in 2 epochs
    # batch == streaming through the contact source (foot IMU debiased the same way in both)
    log = _log(X[:400], y[:400])
    src = LcdSource(None, model=m, units=units)
    res = src.batch(log)
    src.reset()
    for foot in log.feet:
        s = foot_samples(log, foot)
        ps = [src.step(foot, int(t), f, tq, a, w)
              for t, f, tq, a, w in zip(s.t_ns, s.f_ft, s.tau_ft, s.accel_foot, s.omega_foot)]
        np.testing.assert_allclose(res.p_stable[foot], ps, rtol=0, atol=2e-5)
    # calibration scaling is computed on the ratio features
    cal = LcdSource(None, model=m, units=units, calibration=[log])
    assert cal.scale.shape == (11,) and np.all(cal.scale[1:5] <= 1.0)


def test_outlier_rows_of_ratio_models():
    X, y = read_lcd_csv(DATA / "ATLAS_21k_02ground.csv")
    Xu = to_robot_units(X[::10], RobotUnits(175.0 * 9.81, 0.26))
    y = y[::10]
    _, on_ch = fit_lcd(Xu, y, RATIO_FEATURES, epochs=1)            # default for derived features: channels
    m, on_ft = fit_lcd(Xu, y, RATIO_FEATURES, epochs=1, outliers_on="features")
    assert on_ch["rows_used"] == inlier_mask(Xu).sum()
    assert on_ft["rows_used"] == inlier_mask(feature_matrix(Xu, RATIO_FEATURES)).sum() != on_ch["rows_used"]
    assert m.meta["recipe"]["outliers_on"] == "features"
    raw, facts = fit_lcd(Xu, y, ("fz", "ax"), epochs=1)            # raw channels: the paper's rule, unchanged
    assert facts["rows_used"] == inlier_mask(Xu[:, [2, 6]]).sum() and "outliers_on" not in raw.meta["recipe"]
    with pytest.raises(SerowError, match="outliers_on"):
        fit_lcd(Xu, y, RATIO_FEATURES, epochs=1, outliers_on="rows")
