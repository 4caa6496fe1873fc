"""``--contact lcd`` on a real iCub log with no foot IMU and F/T that carry the normal force only
(/work/shared/datasets/icub-real/com_sinusoid.bag): the virtual foot IMU and the normal-force model are
chosen automatically. The robot config is written here: the log's IMU is a URDF ``<sensor>`` on root_link,
which robot.py does not read yet, so the config names the nearest link, root_link."""
import json
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.cli import main
from serow_lcd.contact.model import DEFAULT_REDUCED_MODEL

ICUB = Path("/work/shared/datasets/icub-real")
pytestmark = pytest.mark.skipif(not (ICUB / "com_sinusoid.bag").is_file(), reason="shared iCub data not present")

CONFIG = f"""
name: icub_genova04_test
urdf: {ICUB / 'icub_genova04.urdf'}
base_frame: root_link
imu: {{frame: root_link}}
feet:
  left: {{sole_frame: l_sole, ft_frame: l_sole, contact: flat, length_m: 0.12, width_m: 0.06}}
  right: {{sole_frame: r_sole, ft_frame: r_sole, contact: flat, length_m: 0.12, width_m: 0.06}}
topics:
  base_imu: /base_imu
  joint_states: /joint_states
  ft: {{left: /left_ankle_ft, right: /right_ankle_ft}}
  mocap: /mocap/base_pose
"""


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    p = tmp_path_factory.mktemp("icub") / "icub_genova04.yaml"
    p.write_text(CONFIG)
    return p


def test_contact_lcd_runs_on_the_real_icub_log(config, tmp_path, capsys):
    log = str(ICUB / "com_sinusoid.bag")
    out = tmp_path / "run"
    assert main(["run", log, "--robot", str(config), "--estimator", "ekf", "--contact", "lcd", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["contact"] == "lcd" and np.isfinite(m["position_rmse_m"]["y"])
    # both feet stand still for the whole log: the normal-force model on the virtual foot IMU calls them stable
    probs = tmp_path / "p.csv"
    assert main(["contact", log, "--robot", str(config), "--out", str(probs)]) == 0
    printed = capsys.readouterr().out
    assert f"model {DEFAULT_REDUCED_MODEL}" in printed and "left virtual, right virtual" in printed
    p = np.array([float(r.split(",")[3]) for r in probs.read_text().splitlines()[1:]])
    assert len(p) == 2 * 2004 and np.mean(p >= 0.5) > 0.98
    # the 12-input model is refused with the model that fits
    assert main(["run", log, "--robot", str(config), "--contact", "lcd", "--model", "lcd-atlas"]) == 2
    err = capsys.readouterr().err
    assert "carry the normal force only" in err and f"--model {DEFAULT_REDUCED_MODEL}" in err
