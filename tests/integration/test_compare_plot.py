"""compare and plot end to end on short synthetic logs, through the CLI."""
import json

import numpy as np
import pytest
from PIL import Image

from serow_lcd.cli import main
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.io import write_log
from serow_lcd.robot import Robot


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    d = tmp_path_factory.mktemp("cmp")
    robot = Robot("talos")
    logs = []
    for sc in ("slip", "step"):
        logs.append(str(write_log(synthetic_log(robot, sc, duration_s=2.0), d / f"{sc}.bag")))
    out = d / "out"
    rc = main(["compare", *logs, "--estimators", "ekf", "--contacts", "truth,threshold", "--jobs", "1",
               "--out", str(out), "--json"])
    assert rc == 0
    return out, logs


def test_compare_tables(compared, capsys):
    out, logs = compared
    res = json.loads((out / "compare.json").read_text())
    assert len(res["rows"]) == 4 and all(r["error"] is None for r in res["rows"])
    assert {(a["estimator"], a["contact"]) for a in res["summary_rows"]} == {("ekf", "truth"), ("ekf", "threshold")}
    for a in res["summary_rows"]:
        assert a["n_logs"] == 2 and np.isfinite(a["pos_rmse_m_mean"]) and a["pos_rmse_m_std"] >= 0
    md = (out / "compare.md").read_text()
    assert "| ekf | truth |" in md and "pos RMSE [m]" in md
    csv_lines = (out / "compare.csv").read_text().splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith("log,estimator,contact,pos_rmse_m")
    # truth labels beat a force threshold that cannot see the loaded slip
    slip = {r["contact"]: r for r in res["rows"] if r["log_stem"] == "slip"}
    assert slip["truth"]["pos_rmse_m"] < slip["threshold"]["pos_rmse_m"]


def test_plot_figures(compared, capsys):
    out, _ = compared
    assert main(["plot", str(out)]) == 0
    for stem in ("slip", "step"):
        for kind, size in (("base_error", (1400, 900)), ("contact", (1400, 700)), ("topview", (800, 800))):
            p = out / f"{kind}_{stem}.png"
            img = Image.open(p)
            assert img.size == size, p
            a = np.asarray(img.convert("L"), dtype=float)
            assert a.std() > 5.0  # not a blank canvas
    from serow_lcd.pipeline.plots import plot
    res = plot(out)
    for fig, counts in res.lines_per_axes.items():
        assert sum(counts) > 0, fig
        if "base_error" in fig:
            assert counts == [2] * 6  # one line per combination on each of the six error axes


def test_compare_bad_input(tmp_path, capsys):
    assert main(["compare", str(tmp_path / "none.bag"), "--out", str(tmp_path / "o")]) == 2
    assert "no such log" in capsys.readouterr().err
    assert main(["plot", str(tmp_path)]) == 2
    assert "not a compare output directory" in capsys.readouterr().err
