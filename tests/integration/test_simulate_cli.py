"""A short simulation through the CLI, read back, exported as LCD CSVs."""
import json

import numpy as np
import pytest

from serow_lcd.cli import main
from serow_lcd.io import read_log
from serow_lcd.io.lcd_csv import read_lcd_csv


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "short.bag"
    rc = main(["simulate", "--scenario", "single-friction", "--duration", "3", "--seed", "4", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    return out


def test_simulate_writes_a_complete_log(bag):
    log = read_log(bag)
    assert log.duration_s == pytest.approx(3.0, abs=0.01)
    assert log.base_imu.rate_hz() == pytest.approx(500, rel=1e-3)
    assert log.mocap is not None and log.ground_truth is not None
    assert set(log.labels) == {"left", "right"}
    assert np.nanmax(log.labels["left"].mu) == pytest.approx(0.2)
    assert log.meta["seed"] == 4 and log.meta["scenario"] == "single-friction"


def test_export_lcd(bag, tmp_path, capsys):
    out = tmp_path / "lcd"
    assert main(["export-lcd", str(bag), "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert len(res["files"]) == 2
    X, y = read_lcd_csv(out / "short_left.csv")
    assert X.shape == (300, 12) and y.shape == (300,)
    # gravity removed: a foot standing still reads ~0 linear acceleration
    stable = y == 0
    assert stable.any()
    assert np.abs(np.median(X[stable, 6:9], axis=0)).max() < 0.3
    assert (out / "manifest.json").is_file()


def test_bad_scenario_is_a_one_line_error(tmp_path, capsys):
    rc = main(["simulate", "--scenario", "nowhere", "--duration", "1", "--seed", "1", "--out", str(tmp_path / "x.bag"),
               "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "nowhere" in err[0]
