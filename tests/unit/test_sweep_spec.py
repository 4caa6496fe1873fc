"""Sweep specs, parameter overlays and task keys (issue #16): one-line errors naming the file and the field; a
key that changes when the log, the robot config, the LCD model or a parameter changes, and only then."""
import os
import shutil
from pathlib import Path

import pytest
import yaml

from serow_lcd.contact.model import models_dir
from serow_lcd.errors import ConfigError
from serow_lcd.pipeline.engine import Digests, Task, keyed
from serow_lcd.pipeline.params import (
    effective_params,
    estimator_options,
    load_params,
    validate_params,
)
from serow_lcd.pipeline.sweep import load_spec
from serow_lcd.robot import CONFIG_DIR


@pytest.fixture
def logs(tmp_path):
    for name in ("a.bag", "b.bag"):
        (tmp_path / "logs").mkdir(exist_ok=True)
        (tmp_path / "logs" / name).write_bytes(b"not read while parsing a spec " + name.encode())
    return tmp_path


def _spec(tmp_path, **fields):
    doc = {"logs": ["logs/*.bag"], "estimators": ["ekf", "graph"], "contacts": ["truth", "lcd"]}
    doc.update(fields)
    doc = {k: v for k, v in doc.items() if v is not None}
    p = tmp_path / "spec.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def test_a_good_spec(logs):
    s = load_spec(_spec(logs, params={"grid": {"contact_position_rw_m_sqrt_s": [0.002, 0.004], "gate": [0.99, "off"]},
                                      "list": [{"name": "loose", "p_min": 0.01}]},
                        simulate={"scenarios": ["flat"], "seeds": [1, 2], "duration_s": 4}))
    assert [Path(p).name for p in s.logs] == ["a.bag", "b.bag"]
    assert len(s.settings) == 5 and s.settings[-1] == ("loose", {"p_min": 0.01})
    assert ("contact_position_rw_m_sqrt_s=0.002,gate=None", {"contact_position_rw_m_sqrt_s": 0.002, "gate": None}) \
        in s.settings
    assert s.simulate == [{"scenario": "flat", "seed": 1, "duration_s": 4.0},
                          {"scenario": "flat", "seed": 2, "duration_s": 4.0}]
    assert s.models == [None] and s.weightings == ["prob"] and s.name == "spec"


@pytest.mark.parametrize("fields, needle", [
    ({"estimaters": ["ekf"]}, "unknown field 'estimaters' (did you mean 'estimators'?)"),
    ({"estimators": ["ekf", "ekff"]}, "estimators[1]: unknown estimator 'ekff'"),
    ({"contacts": ["truth", "thresh"]}, "contacts[1]: unknown contact source 'thresh'"),
    ({"contacts": "truth,lcd"}, "contacts[0]: unknown contact source 'truth,lcd'"),
    ({"logs": ["logs/*.bag", "missing/*.mcap"]}, "logs[1]: no log matches 'missing/*.mcap'"),
    ({"logs": None}, "logs: missing"),
    ({"weightings": ["soft"]}, "weightings[0]: unknown weighting 'soft'"),
    ({"models": ["no-such-model"]}, "models[0]: model 'no-such-model'"),
    ({"robot": "robby"}, "robot: robby: no such robot config"),
    ({"params": {"grid": {"contact_postion_rw": [1]}}},
     ("params.grid: unknown parameter 'contact_postion_rw' for estimator(s) ekf, graph (did you mean "
     "'contact_position_rw_m_sqrt_s'?)")),
    ({"params": {"grid": {"gate": 0.99}}}, "params.grid.gate: must be a non-empty list of values"),
    ({"params": {"list": [{"p_min": 2}]}}, "params.list[0]: p_min must be in (0, 1)"),
    ({"params": {"list": [{"encoder_noise_rad": -1}]}}, "params.list[0]: encoder_noise_rad must be > 0"),
    ({"params": {"list": [{"name": "a"}, {"name": "a", "p_min": 0.1}]}}, "params: setting name(s) used twice: a"),
    ({"params": {"grid": {"gate": [0.9, 2]}}}, "params: setting 'gate=2': ekf: gate must be a probability in (0, 1)"),
    ({"params": {"grids": {}}}, "params: unknown field 'grids' (did you mean 'grid'?)"),
    ({"simulate": {"scenarios": ["moon"], "seeds": [1], "duration_s": 4}}, "simulate.scenarios[0]: moon: no such scenario"),
    ({"simulate": {"scenarios": ["flat"], "seeds": [1], "duration_s": -4}}, "simulate.duration_s: must be a positive"),
    ({"simulate": {"scenarios": ["flat"], "seeds": ["x"], "duration_s": 4}}, "simulate.seeds: must be a non-empty list"),
])
def test_spec_errors_are_one_line_naming_the_field(logs, fields, needle):
    p = _spec(logs, **fields)
    with pytest.raises(ConfigError) as e:
        load_spec(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(p)) and needle in msg, msg


def test_the_shipped_example_parses():
    s = load_spec("example")
    assert s.logs == [] and len(s.simulate) == 3 and len(s.settings) == 3
    assert len(s.estimators) * len(s.contacts) * len(s.settings) * len(s.simulate) == 72


def test_spec_file_problems(tmp_path):
    with pytest.raises(ConfigError, match="no such sweep spec"):
        load_spec(tmp_path / "none.yaml")
    (tmp_path / "bad.yaml").write_text("logs: [a\n")
    with pytest.raises(ConfigError, match="cannot parse sweep spec"):
        load_spec(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- a\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_spec(tmp_path / "list.yaml")


def test_params_overlay(tmp_path, robot):
    p = tmp_path / "tuned.yaml"
    p.write_text("contact_position_rw_m_sqrt_s: 0.002\nimu_noise_inflation: 5\ngate: off\nrate_hz: 25\n"
                 "meta: {note: anything}\n")
    params = load_params(p)
    assert params == {"contact_position_rw_m_sqrt_s": 0.002, "gate": None, "imu_noise_inflation": 5.0, "rate_hz": 25}
    assert effective_params(params, "graph") == {"contact_position_rw_m_sqrt_s": 0.002, "imu_noise_inflation": 5.0,
                                                 "rate_hz": 25}
    opts = estimator_options(params, robot, "ekf")
    assert opts["gate"] is None and "rate_hz" not in opts
    cfg_gyro = robot.config.noise["gyro_noise_rad_s_sqrt_hz"]
    assert opts["noise"].contact_position_rw_m_sqrt_s == 0.002
    assert opts["noise"].gyro_noise_rad_s_sqrt_hz == pytest.approx(5.0 * cfg_gyro)
    with pytest.raises(ConfigError, match=r"^params: ekf: gate must be a probability"):
        estimator_options({"gate": 1.5}, robot, "ekf", where="params")
    (tmp_path / "typo.yaml").write_text("gatee: 0.9\n")
    with pytest.raises(ConfigError, match=r"typo.yaml: unknown parameter 'gatee' \(did you mean 'gate'\?\)"):
        load_params(tmp_path / "typo.yaml")
    with pytest.raises(ConfigError, match="p_min must be a number"):
        validate_params({"p_min": "small"}, "x")


def _key(log, robot_cfg, contact="lcd", model=None, params=None, root=None):
    t = Task(key="", kind="run", spec={"log": str(log), "robot": str(robot_cfg), "estimator": "ekf",
                                       "contact": contact, "model": model, "weighting": "prob",
                                       "params": params or {}}, dir="", label="x")
    return keyed(t, Digests(root)).key


def test_cache_key_follows_the_content(tmp_path):
    log = tmp_path / "walk.bag"
    log.write_bytes(b"a log's bytes")
    cfg = tmp_path / "robot.yaml"
    shutil.copy(CONFIG_DIR / "talos.yaml", cfg)
    model = tmp_path / "mine.json"
    shutil.copy(models_dir() / "lcd-atlas.json", model)
    shutil.copy(models_dir() / "lcd-atlas.npz", tmp_path / "mine.npz")
    base = _key(log, cfg, model=str(model), params={"p_min": 0.01})
    # nothing changed: same key (also through a fresh digest memo, and after a touch that keeps the content)
    assert _key(log, cfg, model=str(model), params={"p_min": 0.01}) == base
    assert _key(log, cfg, model=str(model), params={"p_min": 0.01}, root=tmp_path) == base
    os.utime(log, ns=(1, 1))
    assert _key(log, cfg, model=str(model), params={"p_min": 0.01}, root=tmp_path) == base
    # each input changed in turn: a new key
    assert _key(log, cfg, model=str(model), params={"p_min": 0.02}) != base
    assert _key(log, cfg, model=str(model)) != base
    log.write_bytes(b"a log's bytes, edited")
    k_log = _key(log, cfg, model=str(model), params={"p_min": 0.01}, root=tmp_path)
    assert k_log != base
    cfg.write_text(cfg.read_text().replace("threshold_fz_weight_fraction: 0.25", "threshold_fz_weight_fraction: 0.3"))
    k_cfg = _key(log, cfg, model=str(model), params={"p_min": 0.01})
    assert k_cfg != k_log
    (tmp_path / "mine.npz").write_bytes((tmp_path / "mine.npz").read_bytes() + b"\0")
    assert _key(log, cfg, model=str(model), params={"p_min": 0.01}) != k_cfg
    # the LCD model is no part of a key for a source that does not use it
    assert _key(log, cfg, contact="truth", model=str(model)) == _key(log, cfg, contact="truth", model=None)
