"""Issue #13: malformed robot configs and model files give one-line errors naming the file and the field,
through the CLI: exit code 2, one line on stderr starting with ``error:``, no traceback (stderr is captured at
the file-descriptor level, so the C++ URDF parser's own messages would show)."""
import copy
import hashlib
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from serow_lcd.cli import main
from serow_lcd.contact.model import models_dir
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.io import write_log
from serow_lcd.pipeline.common import load_robot
from serow_lcd.robot import CONFIG_DIR

TALOS = yaml.safe_load((CONFIG_DIR / "talos.yaml").read_text())
NOT_XML = "this is not xml"
BAD_JOINT = ("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='revolute'>"
             "<parent link='a'/><child link='b'/></joint></robot>")


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "short.bag"
    return write_log(synthetic_log(load_robot("talos"), "sway", duration_s=0.5), path)


def _error(capfd, argv) -> str:
    rc = main(argv)
    out, err = capfd.readouterr()
    assert rc == 2, (out, err)
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def _set(*keys, value=None, delete=False):
    def edit(d):
        for k in keys[:-1]:
            d = d[k]
        if delete:
            del d[keys[-1]]
        else:
            d[keys[-1]] = value
    return edit


CASES = {
    "feet-as-list": (_set("feet", value=[{"name": "left", **TALOS["feet"]["left"]}]),
                     "field 'feet' must be a mapping of foot name to its settings"),
    "unknown-foot-key": (_set("feet", "left", "sole_frmae", value="x"),
                         "unknown field 'feet.left.sole_frmae' in robot config (did you mean 'sole_frame'?"),
    "no-topics-ft": (_set("topics", "ft", delete=True), "robot config lacks the field 'topics.ft'"),
    "no-ft-of-a-foot": (_set("topics", "ft", "right", delete=True), "lacks the field 'topics.ft.right'"),
    "no-imu-frame": (_set("imu", "frame", delete=True), "field 'imu' needs exactly one of 'frame', 'sensor' or 'parent'"),
    "noise-high": (_set("noise", "gyro_noise_rad_s_sqrt_hz", value="high"),
                   "field 'noise.gyro_noise_rad_s_sqrt_hz' must be a number, got a string ('high')"),
    "noise-1e-3": (_set("noise", "gyro_noise_rad_s_sqrt_hz", value="1e-3"), "write 1.0e-3"),
    "noise-negative": (_set("noise", "gyro_noise_rad_s_sqrt_hz", value=-1.0), "finite non-negative number"),
    "missing-name": (_set("name", delete=True), "robot config lacks the field 'name'"),
    "missing-foot-frame": (_set("feet", "left", "ft_frame", delete=True), "foot 'left' lacks the field 'ft_frame'"),
    "topics-as-string": (_set("topics", value="/base_imu"), "field 'topics' must be a mapping, got a string"),
    "base-frame-number": (_set("base_frame", value=7), "field 'base_frame' must be a non-empty string, got an integer"),
    "imu-rotation-text": (_set("imu", "R_frame_imu", value=[[1, 0, 0], [0, 1, 0], [0, 0, "one"]]),
                          "field 'imu.R_frame_imu[2][2]' must be a number"),
    "foot-length-text": (_set("feet", "right", "length_m", value="long"), "field 'feet.right.length_m' must be a number"),
    "foot-contact-kind": (_set("feet", "right", "contact", value="round"), "'feet.right.contact' must be one of flat, point"),
    "labels-of-unknown-foot": (_set("topics", "labels", "middle", value="/x"),
                               "field 'topics.labels.middle' names a foot that is not in 'feet'"),
    "unknown-top-level-key": (_set("noize", value={}), "unknown field 'noize' in robot config (did you mean 'noise'?"),
    "urdf-missing": (_set("urdf", value="/nonexistent/robot.urdf"), "field 'urdf': no such file /nonexistent/robot.urdf"),
    "urdf-not-xml": (_set("urdf", value="NOT_XML"), "not a valid URDF model"),
    "urdf-bad-joint": (_set("urdf", value="BAD_JOINT"),
                       "not a valid URDF model: Joint [j] is of type REVOLUTE but it does not specify limits"),
    "srdf-missing": (_set("srdf", value="/nonexistent/robot.srdf"), "field 'srdf': no such file"),
}


def _bad_config(tmp_path: Path, edit) -> Path:
    raw = copy.deepcopy(TALOS)
    edit(raw)
    for name, text in (("NOT_XML", NOT_XML), ("BAD_JOINT", BAD_JOINT)):
        if raw.get("urdf") == name:
            (tmp_path / f"{name}.urdf").write_text(text)
            raw["urdf"] = str(tmp_path / f"{name}.urdf")
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


@pytest.mark.parametrize("case", list(CASES))
def test_malformed_robot_config_is_a_one_line_error(case, bag, tmp_path, capfd):
    edit, expected = CASES[case]
    cfg = _bad_config(tmp_path, edit)
    err = _error(capfd, ["run", str(bag), "--robot", str(cfg)])
    assert err.startswith(f"error: {cfg}: ") and expected in err, err


def test_good_config_copy_runs(bag, tmp_path, capfd):
    """The same path with the config unchanged runs: the errors above come from the edits."""
    cfg = _bad_config(tmp_path, lambda d: None)
    assert main(["run", str(bag), "--robot", str(cfg), "--contact", "truth"]) == 0
    capfd.readouterr()


def test_console_script_prints_no_urdf_parser_noise(bag, tmp_path):
    cfg = _bad_config(tmp_path, _set("urdf", value="BAD_JOINT"))
    r = subprocess.run([sys.executable, "-m", "serow_lcd", "run", str(bag), "--robot", str(cfg)],
                       capture_output=True, text=True, timeout=120,
                       check=False)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and r.stderr.startswith(f"error: {cfg}: field 'urdf'")


# ------------------------------------------------------------------ model files
def _model(tmp_path: Path, weights: bytes | None = None, meta_text: str | None = None) -> Path:
    """A copy of lcd-atlas with other weight bytes (hash recorded to match) or other metadata text."""
    meta = json.loads((models_dir() / "lcd-atlas.json").read_text())
    data = (models_dir() / "lcd-atlas.npz").read_bytes() if weights is None else weights
    (tmp_path / "m.npz").write_bytes(data)
    meta.update(weights_file="m.npz", weights_sha256=hashlib.sha256(data).hexdigest())
    (tmp_path / "m.json").write_text(json.dumps(meta) if meta_text is None else meta_text)
    return tmp_path / "m.json"


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _flipped() -> bytes:
    data = bytearray((models_dir() / "lcd-atlas.npz").read_bytes())
    data[len(data) // 3: len(data) // 3 + 64] = bytes(64)
    return bytes(data)


MODEL_CASES = {
    "npz-garbage": ({"weights": b"not an archive " * 40}, "cannot read weights m.npz: not a numpy .npz archive"),
    "npz-truncated": ({"weights": (models_dir() / "lcd-atlas.npz").read_bytes()[:5000]}, "cannot read weights m.npz"),
    "npz-corrupt-bytes": ({"weights": _flipped()}, "cannot read weights m.npz"),
    "npz-text-arrays": ({"weights": _npz(**{f"W{i}": np.array(["a"]) for i in range(5)},
                                         **{f"b{i}": np.zeros(1) for i in range(5)})},
                        "weights m.npz: array 'W0' is not real numbers"),
    "npz-missing-layer": ({"weights": _npz(W0=np.zeros((12, 128)))}, "cannot read weights m.npz"),
    "json-not-json": ({"meta_text": "{ this is not json"}, "corrupt metadata (not valid JSON"),
    "json-not-a-model": ({"meta_text": "[1, 2, 3]"}, "not a serow-lcd model file"),
}


@pytest.mark.parametrize("case", list(MODEL_CASES))
def test_malformed_model_is_a_one_line_error(case, bag, tmp_path, capfd):
    kwargs, expected = MODEL_CASES[case]
    model = _model(tmp_path, **kwargs)
    err = _error(capfd, ["run", str(bag), "--contact", "lcd", "--model", str(model)])
    assert f"model {model}" in err and expected in err, err
