"""Contact sources: truth, threshold, schmitt (streaming vs batch, config thresholds, errors)."""
import numpy as np
import pytest

from serow_lcd.contact import CONTACT_SOURCES, ContactProbabilities, get_source
from serow_lcd.contact.thresholds import schmitt_filter, tune_schmitt, tune_threshold
from serow_lcd.errors import SerowError
from serow_lcd.log import ImuStream, JointStream, LabelStream, Log, WrenchStream
from serow_lcd.pipeline.common import load_robot

_ROBOT = None


def _Robot():
    """The TALOS robot (weight 885.6 N; config contact fractions 0.25 / 0.1 / 0.35)."""
    global _ROBOT
    if _ROBOT is None:
        _ROBOT = load_robot("talos")
    return _ROBOT


def _log(n=400, seed=0):
    rng = np.random.default_rng(seed)
    t = (np.arange(n) * 10_000_000).astype(np.int64)          # 100 Hz
    phase = np.sin(np.arange(n) * 2 * np.pi / 100.0)
    fz = np.clip(phase, 0, None) * 800.0 + rng.normal(0, 20, n)
    lab = np.where(fz > 200, 0, 1).astype(np.int8)
    force = np.column_stack([rng.normal(0, 5, n), rng.normal(0, 5, n), fz])
    torque = rng.normal(0, 1, (n, 3))
    ft = {"left": WrenchStream(t, force=force, torque=torque),
          "right": WrenchStream(t + 3_000_000, force=force[::-1].copy(), torque=torque)}
    imu = {k: ImuStream(t, omega=rng.normal(0, .1, (n, 3)), accel=rng.normal(0, 1, (n, 3)) + [0, 0, 9.81])
           for k in ft}
    labels = {"left": LabelStream(t, label=lab), "right": LabelStream(t + 3_000_000, label=lab[::-1].copy())}
    return Log(base_imu=ImuStream(t, omega=np.zeros((n, 3)), accel=np.zeros((n, 3))),
               joints=JointStream(t, names=("j",), q=np.zeros((n, 1))), ft=ft, foot_imu=imu, labels=labels)


def test_names():
    assert CONTACT_SOURCES == ("lcd", "lcd-reduced", "threshold", "schmitt", "fcm", "truth")
    with pytest.raises(SerowError, match="unknown contact source"):
        get_source("nope", _Robot())


def test_truth_batch_maps_nearest_label():
    log = _log()
    # shift the label stamps by 4 ms: the nearest label of each F/T stamp is still the same index
    log.labels["left"] = LabelStream(log.labels["left"].t_ns + 4_000_000, label=log.labels["left"].label)
    res = get_source("truth", _Robot()).batch(log)
    assert isinstance(res, ContactProbabilities)
    np.testing.assert_array_equal(res.t_ns["left"], log.ft["left"].t_ns)
    np.testing.assert_array_equal(res.p_stable["left"], (log.labels["left"].label == 0).astype(float))
    assert res.p_stable["right"].dtype == np.float64


def test_truth_step_needs_label():
    src = get_source("truth", _Robot())
    with pytest.raises(SerowError, match="batch"):
        src.step("left", 0, np.zeros(3), np.zeros(3))
    assert src.step("left", 0, np.zeros(3), np.zeros(3), label=0) == 1.0
    assert src.step("left", 0, np.zeros(3), np.zeros(3), label=2) == 0.0


def test_truth_without_labels_fails_clearly():
    log = _log()
    log.labels = {}
    with pytest.raises(SerowError, match="no ground-truth contact labels for foot 'left'"):
        get_source("truth", _Robot()).batch(log)


def test_threshold_from_config_and_options():
    w = _Robot().weight_n
    src = get_source("threshold", _Robot())
    assert src.threshold_n == pytest.approx(0.25 * w)
    assert get_source("threshold", _Robot(), threshold_weight_fraction=0.5).threshold_n == pytest.approx(0.5 * w)
    assert get_source("threshold", _Robot(), threshold_n=42.0).threshold_n == 42.0
    assert src.step("left", 0, [0, 0, 0.25 * w + 1], np.zeros(3)) == 1.0
    assert src.step("left", 0, [0, 0, 0.25 * w - 1], np.zeros(3)) == 0.0
    sch = get_source("schmitt", _Robot())
    assert (sch.low_n, sch.high_n) == (pytest.approx(0.1 * w), pytest.approx(0.35 * w))


@pytest.mark.parametrize("name", ["threshold", "schmitt"])
def test_batch_equals_streaming(name):
    log = _log()
    src = get_source(name, _Robot())
    res = src.batch(log)
    for foot in log.feet:
        src.reset()
        ft = log.ft[foot]
        p = [src.step(foot, int(t), f, tq) for t, f, tq in zip(ft.t_ns, ft.force, ft.torque)]
        np.testing.assert_array_equal(res.p_stable[foot], p)
    assert 0.2 < res.p_stable["left"].mean() < 0.8


def test_schmitt_hysteresis():
    fz = np.array([0, 200, 400, 200, 120, 90, 200, 360, 0.0])
    np.testing.assert_array_equal(schmitt_filter(fz, 100, 350), [0, 0, 1, 1, 1, 0, 0, 1, 0])
    with pytest.raises(SerowError, match="low <= high"):
        get_source("schmitt", _Robot(), low_n=300, high_n=100)


def test_tuning_finds_separating_threshold():
    rng = np.random.default_rng(1)
    fz = np.concatenate([rng.uniform(400, 900, 500), rng.uniform(0, 300, 500)])
    lab = np.r_[np.zeros(500), np.ones(500)].astype(np.int8)
    f = tune_threshold(fz, lab, 1000.0)
    assert 0.3 <= f <= 0.4
    lo, hi = tune_schmitt(fz, lab, 1000.0)
    assert lo <= hi
    f95 = tune_threshold(fz, lab, 1000.0, min_sc_recall=0.95)
    assert (fz[:500] >= f95 * 1000).mean() >= 0.95
