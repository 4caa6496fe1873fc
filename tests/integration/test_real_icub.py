"""The real iCub log (6 s of com_sinusoid.bag: both feet still, CoM sway, bursty stamps) with the shipped
icub_genova04 config: under 1 cm of position error per axis against the Vicon, EKF and graph."""
import json
from pathlib import Path

import pytest

from serow_lcd.cli import main

EXCERPT = Path(__file__).resolve().parents[2] / "data" / "icub_com_sinusoid_6s.bag"


def _run(capsys, *args):
    assert main(["run", str(EXCERPT), "--robot", "icub_genova04", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("estimator,contact", [("ekf", "threshold"), ("graph", "schmitt"),
                                               ("leg-odometry", "threshold")])
def test_icub_excerpt_under_a_centimetre(capsys, estimator, contact):
    res = _run(capsys, "--estimator", estimator, "--contact", contact)
    m = res["metrics"]
    assert max(m["position_rmse_m"].values()) < 0.01, m["position_rmse_m"]
    assert max(m["orientation_rmse_deg"].values()) < 1.0, m["orientation_rmse_deg"]
    assert res["info"]["stamps_repaired"]["joints"]["retimed"] > 300
    if estimator == "ekf":
        assert res["info"]["gated"] == 0  # both feet stand still the whole time


def test_bursty_stamps_as_written_cost_centimetres(capsys):
    res = _run(capsys, "--estimator", "graph", "--contact", "threshold", "--stamps", "keep")
    assert res["metrics"]["position_rmse_m"]["y"] > 0.015 and res["info"]["stamps_repaired"] == {}
