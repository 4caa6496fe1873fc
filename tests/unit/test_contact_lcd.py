"""LCD and FCM contact sources on a Log: streaming == batch, IMU debiasing, errors, real data behaviour."""
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.contact import foot_samples, get_source
from serow_lcd.contact.fcm import FcmSource, memberships
from serow_lcd.contact.features import StanceDebias, to_robot_units
from serow_lcd.contact.model import load_model
from serow_lcd.contact.profiles import units_for_file
from serow_lcd.errors import SerowError
from serow_lcd.io.lcd_csv import read_lcd_csv
from serow_lcd.log import ImuStream, JointStream, LabelStream, Log, WrenchStream
from serow_lcd.pipeline.common import load_robot

DATA = Path(__file__).resolve().parents[2] / "data" / "lcd"


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


@pytest.fixture(scope="module")
def atlas_rows():
    X, y = read_lcd_csv(DATA / "ATLAS_21k_02ground.csv")
    return X[:3000], y[:3000]


def _log_from_rows(X, y, imu_rate_factor=1, gravity=True):
    """A two-foot Log whose feet replay LCD rows (the second foot shifted by half the rows); the foot IMU
    gets gravity added back (sole frame, z up) as a real foot IMU would measure it."""
    n = len(y)
    t = (np.arange(n) * 10_000_000).astype(np.int64)
    g = np.array([0, 0, 9.81]) if gravity else np.zeros(3)
    ft, imu, lab = {}, {}, {}
    for foot, sh in (("left", 0), ("right", n // 2)):
        Xs, ys = np.roll(X, sh, axis=0), np.roll(y, sh)
        ft[foot] = WrenchStream(t + 1_000_000, force=Xs[:, 0:3], torque=Xs[:, 3:6])
        ti = t[::imu_rate_factor]
        imu[foot] = ImuStream(ti, accel=Xs[::imu_rate_factor, 6:9] + g + [0.02, -0.01, 0.03],
                              omega=Xs[::imu_rate_factor, 9:12] + [0.001, 0.0, -0.002])
        lab[foot] = LabelStream(t + 1_000_000, label=ys)
    return Log(base_imu=ImuStream(t, omega=np.zeros((n, 3)), accel=np.zeros((n, 3))),
               joints=JointStream(t, names=("j",), q=np.zeros((n, 1))), ft=ft, foot_imu=imu, labels=lab)


def test_stance_debias_batch_equals_loop():
    rng = np.random.default_rng(0)
    fz = np.r_[np.zeros(5), rng.uniform(0, 800, 300)]
    a = rng.normal(0, 1, (305, 3)) + [0, 0, 9.81]
    w = rng.normal(0, 0.1, (305, 3))
    d1, d2 = StanceDebias(800.0), StanceDebias(800.0)
    loop = [d1.step(f, ai, wi) for f, ai, wi in zip(fz, a, w)]
    ab, wb = d2.batch(fz[:100], a[:100], w[:100])
    ab2, wb2 = d2.batch(fz[100:], a[100:], w[100:])       # continues its state
    np.testing.assert_allclose(np.vstack([ab, ab2]), [x[0] for x in loop], atol=1e-12)
    np.testing.assert_allclose(np.vstack([wb, wb2]), [x[1] for x in loop], atol=1e-12)
    # before any stance sample, gravity along z is removed
    np.testing.assert_allclose(ab[0], a[0] - [0, 0, 9.81])
    # the stance mean of the debiased acceleration is ~0
    st = fz >= 0.3 * 800
    assert np.abs(np.vstack([ab, ab2])[st][-100:].mean(axis=0)).max() < 0.2


@pytest.mark.parametrize("name", ["lcd", "lcd-reduced", "fcm"])
def test_streaming_equals_batch(talos, atlas_rows, name):
    X, y = atlas_rows
    log = _log_from_rows(X[:800], y[:800])
    src = get_source(name, talos)
    res = src.batch(log)
    src.reset()
    for foot in log.feet:
        s = foot_samples(log, foot)           # the foot IMU interpolated onto the F/T stamps
        p = [src.step(foot, int(t), f, tq, a, w)
             for t, f, tq, a, w in zip(s.t_ns, s.f_ft, s.tau_ft, s.accel_foot, s.omega_foot)]
        np.testing.assert_allclose(res.p_stable[foot], p, rtol=0, atol=2e-5)
        np.testing.assert_array_equal(res.t_ns[foot], log.ft[foot].t_ns)
    assert res.source == name


def test_lcd_on_log_recovers_labels(atlas_rows):
    """Rows of the training robot replayed as a Log (gravity and IMU biases added back, IMU at half the
    F/T rate) are classified as the model classifies the CSV rows: the Log path undoes the preprocessing."""
    X, y = atlas_rows
    atlas_units = units_for_file("ATLAS_x.csv")
    log = _log_from_rows(X, y, imu_rate_factor=2)
    src = get_source("lcd", None, model="lcd-atlas", units=atlas_units)
    res = src.batch(log)
    direct = load_model("lcd-atlas").predict_units(to_robot_units(X, atlas_units))
    agree = np.mean((res.p_stable["left"] >= 0.5) == (direct >= 0.5))
    assert agree > 0.97
    acc = np.mean((res.p_stable["left"] >= 0.5) == (y == 0))
    assert acc > 0.9


def test_lcd_needs_imu_and_matching_model(talos, atlas_rows):
    X, y = atlas_rows
    log = _log_from_rows(X[:50], y[:50])
    log.foot_imu = {}
    with pytest.raises(SerowError, match="no foot IMU stream for foot 'left'"):
        get_source("lcd", talos, foot_imu="real").batch(log)
    with pytest.raises(SerowError, match="needs the foot IMU"):
        get_source("lcd", talos).step("left", 0, np.zeros(3), np.zeros(3))
    with pytest.raises(SerowError, match="lcd-reduced' needs a model with the features"):
        get_source("lcd-reduced", talos, model="lcd-atlas")
    with pytest.raises(SerowError, match="no foot 'middle'"):
        get_source("lcd", talos).step("middle", 0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))


def test_memberships_sum_to_one_and_prefer_nearest():
    V = np.array([[1.0, 0.0], [0.0, 0.0]])
    Z = np.array([[0.9, 0.0], [0.1, 0.0], [0.5, 0.0]])
    u = memberships(Z, V, 1.2)
    np.testing.assert_allclose(u.sum(axis=1), 1.0)
    assert u[0, 0] > 0.99 and u[1, 1] > 0.99 and abs(u[2, 0] - 0.5) < 1e-9


def test_fcm_separates_stance_from_swing(atlas_rows):
    X, y = atlas_rows
    units = units_for_file("ATLAS_x.csv")
    p = FcmSource(None, debias_imu=False, units=units).predict_channels(X, "foot")
    assert np.mean(p[y == 0] >= 0.5) > 0.8 and np.mean(p[y == 1] < 0.5) > 0.8


def test_calibration_walk_sets_the_scale(talos, atlas_rows):
    X, y = atlas_rows
    walk, test = _log_from_rows(X[:1500], y[:1500]), _log_from_rows(X[1500:], y[1500:])
    plain = get_source("lcd", talos)
    cal = get_source("lcd", talos, calibration=[walk])
    chans = np.vstack([to_robot_units(plain.channels(walk, f)[1], plain.units(f)) for f in walk.feet])
    from serow_lcd.contact.features import per_dataset_scale
    np.testing.assert_allclose(cal.scale, per_dataset_scale(chans[:, cal.model.feature_idx]))
    assert not np.allclose(cal.scale, plain.scale)
    a, b = cal.batch(test), plain.batch(test)
    assert not np.allclose(a.p_stable["left"], b.p_stable["left"])
    # streaming uses the calibrated scale too
    cal.reset()
    s = foot_samples(test, "left")
    p = [cal.step("left", int(t), f, tq, ac, w) for t, f, tq, ac, w in
         zip(s.t_ns[:200], s.f_ft[:200], s.tau_ft[:200], s.accel_foot[:200], s.omega_foot[:200])]
    np.testing.assert_allclose(p, a.p_stable["left"][:200], atol=2e-5)
