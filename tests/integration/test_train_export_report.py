"""train's progress and held-out recalls; export-lcd records the robot so that contact-eval and train read its
CSVs without --robot (issue #17)."""
import json
import shutil
from pathlib import Path

import pytest

from serow_lcd.cli import main
from serow_lcd.contact.model import load_model

BUNDLED = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """export-lcd of the bundled log under a name that says nothing about the robot (walk.bag)."""
    d = tmp_path_factory.mktemp("export")
    (d / "walk.bag").symlink_to(BUNDLED)
    assert main(["export-lcd", str(d / "walk.bag"), "--out", str(d / "csv")]) == 0
    return d / "csv"


def _eval(capsys, *args) -> dict:
    capsys.readouterr()
    assert main(["contact-eval", "--reduced-model", "none", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)["datasets"]


def test_contact_eval_reads_the_recorded_robot(exported, capsys, tmp_path):
    man = json.loads((exported / "manifest.json").read_text())
    assert man["robot"] == "talos"
    assert {(f["foot"], f["robot"]) for f in man["files"]} == {("left", "talos"), ("right", "talos")}
    assert all(f["weight_n"] > 500 and 0.1 < f["foot_length_m"] < 0.4 for f in man["files"])
    csvs = [str(exported / "walk_left.csv"), str(exported / "walk_right.csv")]
    recorded = _eval(capsys, "--data", *csvs)
    explicit = _eval(capsys, "--data", *csvs, "--robot", "talos")
    assert set(recorded) == {"walk_left", "walk_right"}
    # the TALOS figures without --robot (the model's own units; --robot would also apply to the ATLAS tuning
    # file of the force baselines, so those are compared on the model-based methods only)
    for name in recorded:
        assert recorded[name]["lcd"] == explicit[name]["lcd"] and recorded[name]["fcm"] == explicit[name]["fcm"]
    assert recorded["walk_left"]["lcd"]["accuracy"] > 0.8
    # the same CSV away from its manifest: the name 'walk' names no robot
    shutil.copy(csvs[0], tmp_path / "walk_left.csv")
    assert main(["contact-eval", "--reduced-model", "none", "--data", str(tmp_path / "walk_left.csv")]) == 2
    assert "no robot constants for 'walk'" in capsys.readouterr().err


def test_bad_recorded_robot_is_one_line(exported, capsys, tmp_path):
    d = tmp_path / "csv"
    shutil.copytree(exported, d)
    man = json.loads((d / "manifest.json").read_text())
    man["files"][0]["weight_n"] = "heavy"
    (d / "manifest.json").write_text(json.dumps(man))
    assert main(["contact-eval", "--reduced-model", "none", "--data", str(d / "walk_left.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "manifest.json: files[0] field 'weight_n' must be a positive number" in err


def test_train_progress_and_held_out_recalls(exported, capsys, tmp_path):
    csvs = [str(exported / "walk_left.csv"), str(exported / "walk_right.csv")]
    out = tmp_path / "m"
    assert main(["train", "--data", *csvs, "--out", str(out), "--epochs", "2"]) == 0
    cap = capsys.readouterr()
    assert [ln.split(":")[0] for ln in cap.err.splitlines()] == ["epoch 1/2", "epoch 2/2"]
    assert "training-set recalls (rows it was trained on): SC " in cap.out
    assert "held-out recalls (the last 20 % of each file (each foot of a log), 800 rows, not trained on): SC " in cap.out
    m = load_model(out)
    assert [f["robot"] for f in m.meta["training"]["files"]] == ["talos", "talos"]   # no --robot needed
    assert m.meta["training"]["held_out"]["rows"] == 800 and m.meta["training"]["rows_total"] == 4000
    assert m.meta["training"]["rows_used"] <= 3200
    assert m.meta["metrics"]["held_out"]["rows"] == 800 and m.meta["metrics"]["train"]["rows"] == 3200
    # --no-progress: nothing on stderr; --holdout 0: every row trained on, no held-out figures
    assert main(["train", "--data", *csvs, "--out", str(tmp_path / "m0"), "--epochs", "1", "--no-progress",
                 "--holdout", "0", "--json"]) == 0
    cap = capsys.readouterr()
    res = json.loads(cap.out)
    assert cap.err == "" and "held_out" not in res["metrics"] and res["metrics"]["train"]["rows"] == 4000
    assert main(["train", "--data", *csvs, "--out", str(tmp_path / "m1"), "--holdout", "0.9"]) == 2
    assert "--holdout must be in [0, 0.5]" in capsys.readouterr().err
