"""``--contact lcd`` on a real iCub log with no foot IMU and F/T that carry the normal force only
(the real log of ../shared/datasets/icub-real, 6 s of it bundled as data/icub_com_sinusoid_6s.bag): the virtual foot IMU and the normal-force model are
chosen automatically. With the shipped ``icub_genova04`` config on the bundled 6 s of that log."""
import json
from pathlib import Path

import numpy as np

from serow_lcd.cli import main
from serow_lcd.contact.model import DEFAULT_REDUCED_MODEL

ROOT = Path(__file__).resolve().parents[2]
LOG = ROOT / "data" / "icub_com_sinusoid_6s.bag"  # 6 s of the real iCub log (data/README.md), no foot IMU


def test_contact_lcd_runs_on_the_real_icub_log(tmp_path, capsys):
    log, config = str(LOG), "icub_genova04"  # the shipped config
    out = tmp_path / "run"
    assert main(["run", log, "--robot", config, "--estimator", "ekf", "--contact", "lcd", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["contact"] == "lcd" and np.isfinite(m["position_rmse_m"]["y"])
    # both feet stand still for the whole log: the normal-force model on the virtual foot IMU calls them stable
    probs = tmp_path / "p.csv"
    assert main(["contact", log, "--robot", config, "--out", str(probs)]) == 0
    printed = capsys.readouterr().out
    assert f"model {DEFAULT_REDUCED_MODEL}" in printed and "left virtual, right virtual" in printed
    p = np.array([float(r.split(",")[3]) for r in probs.read_text().splitlines()[1:]])
    assert len(p) > 2 * 500 and np.mean(p >= 0.5) > 0.98
    # the 12-input model is refused with the model that fits
    assert main(["run", log, "--robot", config, "--contact", "lcd", "--model", "lcd-atlas"]) == 2
    err = capsys.readouterr().err
    assert "carry the normal force only" in err and f"--model {DEFAULT_REDUCED_MODEL}" in err
