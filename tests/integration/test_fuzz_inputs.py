"""Property: whatever is done to a valid bag or config, the CLI never answers with a traceback.

Hypothesis mutates a valid 0.6 s bag (truncate, flip or zero bytes; drop topics; shift one stream's stamps)
and valid configs (a robot config or a scenario with a key dropped or its value altered), a bounded number
of examples each, derandomised (the same examples every run, no example database). Each run must end with
exit 0 and complete outputs, or exit 2 and one ``error:`` line (not an internal error); with nothing left
behind on an error. Robot configs may still give a one-line internal error: their checks are another
change's (``serow_lcd/robot/schema.py``).
"""
from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from serow_lcd.cli import main

SETTINGS = {"deadline": None, "derandomize": True, "database": None,
            "suppress_health_check": [HealthCheck.function_scoped_fixture, HealthCheck.too_slow]}
RUN_FILES = {"trajectory.tum", "trajectory.bag", "covariance.csv", "run.json"}


@pytest.fixture(scope="module")
def base(tmp_path_factory, bundled_log):
    from serow_lcd.io import write_log

    d = tmp_path_factory.mktemp("fuzz")
    t0 = bundled_log.time_span_ns()[0]
    log = bundled_log.between(t0, t0 + 600_000_000)
    path = write_log(log, d / "base.bag")
    return {"log": log, "bytes": path.read_bytes()}


def _check(argv, capsys, work: Path, out: Path | None, internal_ok: bool = False) -> int:
    rc = main([str(a) for a in argv])
    o, err = capsys.readouterr()
    assert "Traceback" not in err + o, err
    lines = err.strip().splitlines()
    if rc == 0:
        if out is not None and out.suffix == "":
            assert RUN_FILES <= {p.name for p in out.iterdir()}, err
        return rc
    errors = [s for s in lines if s.startswith("error:")]
    assert len(errors) == 1 and all(s.startswith(("error:", "warning:")) for s in lines), err
    if not internal_ok:
        assert rc == 2 and "internal error" not in lines[0], lines[0]
    assert out is None or not out.exists()
    assert not [p for p in work.iterdir() if p.name.startswith(".")], list(work.iterdir())
    return rc


_byte_ops = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0.0, 1.0)),
    st.tuples(st.just("flip"), st.floats(0.0, 1.0), st.integers(1, 64)),
    st.tuples(st.just("zero"), st.floats(0.0, 1.0), st.integers(1, 4096)),
)


@settings(max_examples=30, **SETTINGS)
@given(ops=st.lists(_byte_ops, min_size=1, max_size=3), command=st.sampled_from(["run", "info"]))
def test_mutated_bag_bytes(base, capsys, ops, command):
    data = bytearray(base["bytes"])
    for op in ops:
        at = int(op[1] * len(data))
        if op[0] == "truncate":
            del data[at:]
        elif op[0] == "flip":
            for i in range(at, min(at + op[2], len(data))):
                data[i] ^= 0xFF
        else:
            data[at:at + op[2]] = bytes(len(data[at:at + op[2]]))
    with tempfile.TemporaryDirectory() as w:
        work = Path(w)
        bag = work / "m.bag"
        bag.write_bytes(bytes(data))
        out = work / "o"
        argv = ["info", bag] if command == "info" else ["run", bag, "--contact", "threshold", "--out", out]
        _check(argv, capsys, work, out if command == "run" else None)


OPTIONAL = ("mocap", "ground_truth", "labels", "foot_imu")
STREAMS = ("base_imu", "joints", "ft", "mocap", "ground_truth")


@settings(max_examples=15, **SETTINGS)
@given(drop=st.sets(st.sampled_from(OPTIONAL + ("joints", "ft/left", "base_imu"))),
       shift=st.one_of(st.none(), st.tuples(st.sampled_from(STREAMS),
                                            st.sampled_from([-0.3, 0.05, 0.3, 2.0, 1e4]))),
       contact=st.sampled_from(["threshold", "truth", "lcd"]))
def test_dropped_topics_and_shifted_stamps(base, capsys, drop, shift, contact):
    from serow_lcd.io import write_log
    from serow_lcd.robot import RobotConfig

    log, cfg = base["log"], RobotConfig.load("talos")
    topics = dict(cfg.topics)
    for name in drop:  # a dropped topic is written under another name, so the bag lacks it
        if name in ("mocap", "ground_truth"):
            log = dataclasses.replace(log, **{name: None})
        elif name in ("labels", "foot_imu"):
            log = dataclasses.replace(log, **{name: {}})
        elif name == "ft/left":
            topics["ft"] = dict(topics["ft"], left="/dropped/left_ft")
        else:
            topics[{"joints": "joint_states"}.get(name, name)] = f"/dropped/{name}"
    if shift is not None:
        name, dt_s = shift
        dt = int(dt_s * 1e9)
        if name == "ft":
            log = dataclasses.replace(log, ft={k: dataclasses.replace(s, t_ns=s.t_ns + dt) for k, s in log.ft.items()})
        elif getattr(log, name) is not None and min(getattr(log, name).t_ns) + dt >= 0:
            s = getattr(log, name)
            log = dataclasses.replace(log, **{name: dataclasses.replace(s, t_ns=s.t_ns + dt)})
    with tempfile.TemporaryDirectory() as w:
        work = Path(w)
        bag = write_log(log, work / "m.bag", config=dataclasses.replace(cfg, topics=topics))
        out = work / "o"
        _check(["run", bag, "--contact", contact, "--out", out], capsys, work, out)


def _mutate(tree, path: list, value):
    """``tree`` (plain YAML data) with the key at ``path`` removed (value ``...``) or set to ``value``."""
    node = tree
    for k in path[:-1]:
        node = node[k]
    if value is ...:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return tree


def _key_paths(tree, prefix=()):
    out = []
    if isinstance(tree, dict):
        for k, v in tree.items():
            out.append([*prefix, k])
            out += _key_paths(v, (*prefix, k))
    return out


_values = st.sampled_from([..., None, -1, 0, 1e9, float("nan"), "x", [], {}, [1, 2, 3], {"a": 1}])


def _altered_config(kind: str, name: str, data, value, work: Path) -> Path:
    """A shipped robot config or scenario with one key (drawn from ``data``) dropped or set to ``value``."""
    from serow_lcd.robot import CONFIG_DIR

    root = CONFIG_DIR if kind == "robot" else CONFIG_DIR.parent / "scenarios"
    tree = yaml.safe_load((root / f"{name}.yaml").read_text())
    path = data.draw(st.sampled_from(_key_paths(tree)))
    out = work / f"{kind}.yaml"
    out.write_text(yaml.safe_dump(_mutate(tree, path, value)))
    return out


@settings(max_examples=10, **SETTINGS)
@given(data=st.data(), value=_values)
def test_altered_robot_config(base, capsys, data, value):
    with tempfile.TemporaryDirectory() as w:
        work = Path(w)
        cfg = _altered_config("robot", "talos", data, value, work)
        bag = work / "b.bag"
        bag.write_bytes(base["bytes"])
        out = work / "o"
        _check(["run", bag, "--robot", cfg, "--contact", "threshold", "--out", out], capsys, work, out,
               internal_ok=True)


@settings(max_examples=10, **SETTINGS)
@given(data=st.data(), value=_values, name=st.sampled_from(["mixed-friction", "flat", "ice"]))
def test_altered_scenario(capsys, data, value, name):
    with tempfile.TemporaryDirectory() as w:
        work = Path(w)
        sc = _altered_config("scenario", name, data, value, work)
        out = work / "w.bag"
        rc = _check(["simulate", "--scenario", sc, "--duration", "0.1", "--seed", "1", "--out", out,
                     "--no-progress"], capsys, work, None)
        assert rc == 2 or out.is_file()
