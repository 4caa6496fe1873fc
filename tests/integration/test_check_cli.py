"""``serow-lcd check`` end to end, and the checks that ``serow-lcd run`` runs first: the bundled log passes,
logs with faults (cropped from it, written as bags) fail with the finding named; the real iCub log with a
hand-written config raises no false alarm."""
import json
from pathlib import Path

import pytest

from serow_lcd import faults as F
from serow_lcd.cli import main
from serow_lcd.io import read_log, write_log

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = ROOT / "data" / "talos_mixed_friction_20s.bag"
ICUB = Path(__file__).resolve().parents[3] / "shared" / "datasets" / "icub-real"  # shared/ beside the checkout


@pytest.fixture(scope="module")
def short(robot):
    """The first 8 s of the bundled walk (in memory)."""
    log = read_log(BUNDLED, config=robot.config)
    t0 = log.time_span_ns()[0]
    return log.between(t0, t0 + 8_000_000_000)


def _write(log, tmp_path, name):
    return str(write_log(log, tmp_path / f"{name}.bag"))


def _json(capsys):
    return json.loads(capsys.readouterr().out)


def test_check_passes_on_the_bundled_log(capsys):
    assert main(["check", str(BUNDLED)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"check {BUNDLED} (robot talos, 20.00 s): 0 errors, 0 warnings")
    assert "clock.joints_imu" in out and "imu.mount" in out


def test_check_fails_on_faults_with_json(short, tmp_path, capsys):
    mm = _write(F.mocap_scale(short, 1000.0), tmp_path, "mm")
    assert main(["check", mm, "--json"]) == 1
    rep = _json(capsys)
    assert not rep["ok"] and [f["id"] for f in rep["findings"] if f["level"] == "error"] == ["mocap.units"]
    stop = _write(F.stop(short, "base_imu", 3.0), tmp_path, "stop")
    assert main(["check", stop, "--json"]) == 1
    errs = [f for f in _json(capsys)["findings"] if f["level"] == "error"]
    assert [f["id"] for f in errs] == ["streams.coverage"] and errs[0]["subject"] == "base_imu"


def test_strict_turns_warnings_into_failures(short, tmp_path, capsys):
    heavy = _write(F.ft_scale(short, 1.2), tmp_path, "heavy")
    assert main(["check", heavy]) == 0
    assert "warning  ft.mass" in capsys.readouterr().out
    assert main(["check", heavy, "--strict"]) == 1


def test_run_refuses_a_failed_log_and_no_checks_goes_on(short, tmp_path, capsys):
    late = _write(F.delay(short, "joints", 0.03), tmp_path, "late")
    out = tmp_path / "run"
    assert main(["run", late, "--contact", "truth", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {late}: check clock.joints_imu failed") and "\n" not in err
    assert not out.exists()
    assert main(["run", late, "--contact", "truth", "--out", str(out), "--no-checks"]) == 0
    assert "input checks: 1 error(s)" in capsys.readouterr().out
    checks = json.loads((out / "run.json").read_text())["checks"]
    assert not checks["ok"] and checks["counts"]["error"] == 1


def test_run_records_the_checks_of_a_good_log(short, tmp_path):
    good = _write(short, tmp_path, "good")
    out = tmp_path / "run"
    assert main(["run", good, "--contact", "truth", "--out", str(out), "--strict"]) == 0
    checks = json.loads((out / "run.json").read_text())["checks"]
    assert checks["ok"] and checks["counts"]["warning"] == 0 and checks["robot"] == "talos"


ICUB_CONFIG = """
name: icub_genova04
urdf: {urdf}
base_frame: root_link
imu:
  # the XSens is a URDF <sensor name="root_link_imu_acc"> on root_link, its pose in the sensor's <origin>
  # (rpy -2.0944 0 -1.5708): the nearest link with that rotation as the mount
  frame: root_link
  R_frame_imu: [[0.0, -0.5, 0.866025], [-1.0, 0.0, 0.0], [0.0, -0.866025, -0.5]]
feet:
  left: {{sole_frame: l_sole, ft_frame: l_sole, length_m: 0.12, width_m: 0.06}}
  right: {{sole_frame: r_sole, ft_frame: r_sole, length_m: 0.12, width_m: 0.06}}
topics:
  base_imu: /base_imu
  joint_states: /joint_states
  ft: {{left: /left_ankle_ft, right: /right_ankle_ft}}
  mocap: /mocap/base_pose
"""


@pytest.mark.skipif(not (ICUB / "com_sinusoid.bag").is_file(), reason="shared iCub dataset not present")
def test_real_icub_log_no_false_alarm(tmp_path, capsys):
    cfg = tmp_path / "icub_genova04.yaml"
    cfg.write_text(ICUB_CONFIG.format(urdf=ICUB / "icub_genova04.urdf"))
    assert main(["check", str(ICUB / "com_sinusoid.bag"), "--robot", str(cfg), "--json"]) == 0
    rep = _json(capsys)
    assert rep["ok"]
    warned = sorted({f["id"] for f in rep["findings"] if f["level"] == "warning"})
    # its jitter and gaps are real; the IMU's frame_id names the URDF sensor, not the link the config uses
    assert warned == ["frames.id", "streams.gaps", "streams.jitter"]
    by_id = {f["id"]: f for f in rep["findings"]}
    assert by_id["ft.mass"]["values"]["ratio"] == pytest.approx(1.0, abs=0.1)
    assert by_id["imu.mount"]["values"]["angle_deg"] < 3.0
    assert by_id["mocap.units"]["values"]["scale"] == pytest.approx(1.0, abs=0.1)
