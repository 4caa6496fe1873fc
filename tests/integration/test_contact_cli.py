"""`serow-lcd train` and `serow-lcd contact-eval` end to end on small slices of the LCD data."""
import json
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.cli import main
from serow_lcd.contact.model import load_model, sha256_file
from serow_lcd.io.lcd_csv import read_lcd_csv, write_lcd_csv
from serow_lcd.pipeline.common import load_robot

DATA = Path(__file__).resolve().parents[2] / "data" / "lcd"


@pytest.fixture(scope="module")
def slices(tmp_path_factory):
    d = tmp_path_factory.mktemp("lcd")
    X, y = read_lcd_csv(DATA / "ATLAS_21k_02ground.csv")
    write_lcd_csv(d / "ATLAS_small.csv", X[:2000], y[:2000])
    write_lcd_csv(d / "ATLAS_test.csv", X[-1500:], y[-1500:])
    Xn, yn = read_lcd_csv(DATA / "NAO_05ground.csv")
    write_lcd_csv(d / "NAO_test.csv", Xn[:1500], yn[:1500])
    return d


def test_train_then_eval(slices, capsys):
    out = slices / "model"
    rc = main(["train", "--data", str(slices / "ATLAS_small.csv"), "--out", str(out), "--epochs", "2",
               "--seed", "1", "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["rows_total"] == 2000 and res["seed"] == 1
    m = load_model(out)
    assert m.meta["training"]["files"][0]["sha256"] == sha256_file(slices / "ATLAS_small.csv")
    assert m.meta["training"]["files"][0]["robot"] == "atlas"
    rc = main(["contact-eval", "--model", str(out) + ".json", "--data", str(slices / "ATLAS_test.csv"),
               str(slices / "NAO_test.csv"), "--tune-on", str(slices / "ATLAS_small.csv"), "--json"])
    assert rc == 0
    ev = json.loads(capsys.readouterr().out)
    assert set(ev["datasets"]) == {"ATLAS_test", "NAO_test"}
    for stem in ev["datasets"]:
        methods = ev["datasets"][stem]
        assert {"lcd", "lcd-reduced", "threshold", "schmitt", "fcm"} <= set(methods)
        for m in methods.values():
            for k in ("sc_recall", "uc_recall", "slip_recall", "accuracy", "f1", "roc_auc"):
                assert 0.0 <= m[k] <= 1.0 or np.isnan(m[k])
    assert ev["datasets"]["ATLAS_test"]["lcd"]["accuracy"] > 0.8


def test_eval_per_dataset_table(slices, capsys):
    rc = main(["contact-eval", "--data", str(slices / "ATLAS_test.csv"), "--scaling", "per-dataset",
               "--reduced-model", "none"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "scaling per-dataset" in text and "ATLAS_test" in text and "lcd-reduced" not in text
    assert "threshold" in text and "schmitt" in text and "fcm" in text


def test_errors_are_one_line(slices, capsys, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,3\n")
    assert main(["contact-eval", "--data", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "expected 13" in err and err.count("\n") == 1
    assert main(["contact-eval", "--model", "nope", "--data", str(slices / "ATLAS_test.csv")]) == 2
    assert "no such model" in capsys.readouterr().err
    assert main(["train", "--data", str(slices / "ATLAS_small.csv"), "--out", str(tmp_path / "m"),
                 "--features", "fz,bogus"]) == 2
    assert "unknown LCD feature" in capsys.readouterr().err


def _bag_from_rows(path, X, y):
    """A short two-foot TALOS log (100 Hz) replaying LCD rows scaled to TALOS's weight, gravity added back
    to the foot IMU, written as a ROS1 bag."""
    from serow_lcd.io import write_log
    from serow_lcd.log import ImuStream, JointStream, LabelStream, Log, WrenchStream

    robot = load_robot("talos")
    k = robot.weight_n / (175.0 * 9.81)           # ATLAS rows -> TALOS forces
    n = len(y)
    t = (np.arange(n) * 10_000_000).astype(np.int64)
    ft, imu, lab = {}, {}, {}
    for foot, sh in (("left", 0), ("right", n // 2)):
        Xs, ys = np.roll(X, sh, axis=0), np.roll(y, sh)
        ft[foot] = WrenchStream(t, force=Xs[:, :3] * k, torque=Xs[:, 3:6] * k)
        imu[foot] = ImuStream(t, accel=Xs[:, 6:9] + [0, 0, 9.81], omega=Xs[:, 9:12])
        lab[foot] = LabelStream(t, label=ys)
    log = Log(base_imu=ImuStream(t, omega=np.zeros((n, 3)), accel=np.tile([0, 0, -9.81], (n, 1))),
              joints=JointStream(t, names=tuple(robot.joint_names), q=np.tile(robot.reference_joints(), (n, 1))),
              ft=ft, foot_imu=imu, labels=lab)
    write_log(log, path)
    return path


def test_log_through_train_and_eval(slices, tmp_path, capsys):
    X, y = read_lcd_csv(DATA / "ATLAS_21k_02ground.csv")
    bag = _bag_from_rows(tmp_path / "walk.bag", X[3000:4500], y[3000:4500])
    out = tmp_path / "talos-model"
    assert main(["train", "--data", str(bag), "--out", str(out), "--epochs", "2", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["files"][0]["streams"] == ["walk_left", "walk_right"] and res["files"][0]["robot"] == "talos"
    assert res["rows_total"] == 3000
    assert main(["contact-eval", "--data", str(bag), "--json", "--reduced-model", "none"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert set(ev["datasets"]) == {"walk"}
    # the shipped ATLAS model on ATLAS rows replayed through a TALOS log (weight-scaled forces, gravity added
    # to the IMU): the Log path (robot units + causal IMU debias) keeps it accurate
    assert ev["datasets"]["walk"]["lcd"]["accuracy"] > 0.85


def test_log_per_foot(tmp_path, capsys):
    X, y = read_lcd_csv(DATA / "ATLAS_21k_02ground.csv")
    bag = _bag_from_rows(tmp_path / "walk.bag", X[6000:6800], y[6000:6800])
    assert main(["contact-eval", "--data", str(bag), "--per-foot", "--json", "--reduced-model", "none"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert set(ev["datasets"]) == {"walk_left", "walk_right"}
    assert ev["datasets"]["walk_left"]["lcd"]["rows"] == 800
