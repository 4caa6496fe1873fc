"""Contact metrics and operating points."""
import numpy as np
import pytest

from serow_lcd.contact.metrics import contact_metrics, operating_point, roc_auc


def test_metrics_by_hand():
    y = np.array([0, 0, 0, 0, 1, 1, 2, 2])
    p = np.array([.9, .8, .7, .2, .1, .6, .3, .95])
    m = contact_metrics(p, y)
    assert m["sc_recall"] == pytest.approx(3 / 4)
    assert m["uc_recall"] == pytest.approx(2 / 4)
    assert m["slip_recall"] == pytest.approx(1 / 2)
    assert m["accuracy"] == pytest.approx(5 / 8)
    tp, fp, fn = 3, 2, 1
    assert m["f1"] == pytest.approx(2 * tp / (2 * tp + fp + fn))


def test_auc_brute_force():
    rng = np.random.default_rng(0)
    p = np.round(rng.random(200), 1)            # ties on purpose
    pos = rng.random(200) < 0.4
    pairs = [(1.0 if a > b else 0.5 if a == b else 0.0) for a in p[pos] for b in p[~pos]]
    assert roc_auc(p, pos) == pytest.approx(np.mean(pairs))


def test_operating_point_reaches_sc_target():
    rng = np.random.default_rng(1)
    y = (rng.random(1000) < 0.5).astype(int)
    p = np.where(y == 0, rng.beta(5, 2, 1000), rng.beta(2, 5, 1000))
    op = operating_point(p, y, 0.95)
    assert op["sc_recall"] >= 0.95
    # a higher threshold would break the SC target
    assert np.mean(p[y == 0] >= np.nextafter(op["threshold"], 2)) < 0.95
    assert 0.2 < op["uc_recall"] < 1.0
