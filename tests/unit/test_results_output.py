"""serow_lcd.results: strict JSON and outputs written as one unit (staging, swap, recovery after a kill)."""
import json
import os
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from serow_lcd.errors import OutputError
from serow_lcd.results import (
    Result,
    check_output,
    dumps_json,
    output_dir,
    output_files,
    output_path,
)


def _no_constants(text):
    def bad(name):
        raise AssertionError(f"bare {name}")

    return json.loads(text, parse_constant=bad)


@dataclass
class _R(Result):
    rmse: float
    arr: np.ndarray
    nested: dict


def test_strict_json_maps_undefined_figures_to_null():
    r = _R(rmse=float("nan"), arr=np.array([1.0, np.inf, -np.inf]), nested={"k": np.float32(np.nan), 3: np.int64(7)})
    d = _no_constants(r.to_json())
    assert d == {"rmse": None, "arr": [1.0, None, None], "nested": {"k": None, "3": 7}}
    assert np.isnan(r.to_dict()["rmse"])  # to_dict keeps NaN for arithmetic; only the text is strict
    assert _no_constants(dumps_json({"x": np.bool_(True), "y": (1, 2.5)})) == {"x": True, "y": [1, 2.5]}
    with pytest.raises(TypeError):
        dumps_json({"o": object()})
    assert _no_constants(dumps_json({"o": object()}, default=lambda o: "obj")) == {"o": "obj"}


def _tree(d):
    return {str(p.relative_to(d)): p.read_text() for p in sorted(d.rglob("*")) if p.is_file()}


def test_output_dir_replaces_the_whole_folder(tmp_path):
    out = tmp_path / "out"
    with output_dir(out, marker="run.json") as stage:
        assert stage.parent.parent == tmp_path and stage.parent.name.startswith(".out.serow-tmp-")
        (stage / "run.json").write_text("1")
        (stage / "metrics.json").write_text("old metrics")
    assert _tree(out) == {"run.json": "1", "metrics.json": "old metrics"}
    with output_dir(out, marker="run.json") as stage:
        (stage / "run.json").write_text("2")
    assert _tree(out) == {"run.json": "2"}  # nothing of the earlier output survives
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_failure_inside_leaves_the_old_output(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.json").write_text("old")
    with pytest.raises(RuntimeError), output_dir(out, marker="run.json") as stage:
        (stage / "run.json").write_text("new")
        raise RuntimeError("estimator failed")
    assert _tree(out) == {"run.json": "old"} and [p.name for p in tmp_path.iterdir()] == ["out"]


def test_bad_targets_fail_before_any_work(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    other = tmp_path / "thesis"
    other.mkdir()
    (other / "chapter.tex").write_text("keep")
    for path, kind, marker, msg in ((f, "dir", None, "not a directory"), (f / "o", "dir", None, "not a directory"),
                                    (other, "dir", "run.json", "not an output of this command"),
                                    (other, "file", None, "is a directory")):
        with pytest.raises(OutputError, match=msg):
            check_output(path, kind=kind, marker=marker)
    with pytest.raises(OutputError, match="holds the input"):
        check_output(other, inputs=[other / "chapter.tex"])
    (tmp_path / "empty").mkdir()
    assert check_output(tmp_path / "empty", marker="run.json") == tmp_path / "empty"  # an empty folder is fine
    assert _tree(other) == {"chapter.tex": "keep"}


def test_a_file_output_and_a_folder_the_writer_creates(tmp_path):
    bag = tmp_path / "walk.bag"
    bag.write_text("old")
    with output_path(bag) as staged:
        assert not staged.exists() and staged.name == "walk.bag"
        staged.write_text("new")
    assert bag.read_text() == "new"
    d = tmp_path / "walk"
    with output_path(d, kind="dir") as staged:
        assert not staged.exists()
        staged.mkdir()
        (staged / "metadata.yaml").write_text("m")
    assert _tree(d) == {"metadata.yaml": "m"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk", "walk.bag"]


def test_files_that_belong_together_are_replaced_together(tmp_path):
    j, n = tmp_path / "m.json", tmp_path / "m.npz"
    with output_files([j, n]) as (sj, sn):
        sj.write_text("j1")
        sn.write_text("n1")
    with output_files([j, n]) as (sj, sn):
        sj.write_text("j2")
        sn.write_text("n2")
    assert (j.read_text(), n.read_text()) == ("j2", "n2")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json", "m.npz"]


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_the_next_write_cleans_what_a_killed_one_left(tmp_path):
    """A staging folder of a dead process goes, a live one's stays; a half-done swap is rolled back to the old
    entries: an old one moved aside comes back, a new one moved in without an old one goes."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.json").write_text("new, moved in")
    dead = tmp_path / f".out.serow-tmp-{_dead_pid()}-abc"
    live = tmp_path / f".out.serow-tmp-{os.getppid()}-abc"
    for s in (dead, live):
        (s / "out").mkdir(parents=True)
    bk = tmp_path / ".out.serow-backup"
    (bk / "out").mkdir(parents=True)
    (bk / "out" / "run.json").write_text("old")
    (bk / ".state.json").write_text(json.dumps({"names": ["out"], "had": ["out"]}))
    check_output(out, marker="run.json")
    assert _tree(out) == {"run.json": "old"}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["out", live.name])
    # a model pair: the old .json was moved aside, the .npz not yet; the new .json is in place
    j, n = tmp_path / "m.json", tmp_path / "m.npz"
    j.write_text("new json")
    n.write_text("old npz")
    bk = tmp_path / ".m.json.serow-backup"
    bk.mkdir()
    (bk / "m.json").write_text("old json")
    (bk / ".state.json").write_text(json.dumps({"names": ["m.json", "m.npz"], "had": ["m.json", "m.npz"]}))
    with output_files([j, n]) as (sj, sn):
        assert (j.read_text(), n.read_text()) == ("old json", "old npz")  # rolled back before the new write
        sj.write_text("j")
        sn.write_text("n")
    assert (j.read_text(), n.read_text()) == ("j", "n")
    # a backup whose state was never written: nothing had moved, it just goes
    (tmp_path / ".out.serow-backup").mkdir()
    check_output(out, marker="run.json")
    assert not (tmp_path / ".out.serow-backup").exists() and _tree(out) == {"run.json": "old"}


def test_clone_adds_to_an_earlier_output(tmp_path):
    out = tmp_path / "cmp"
    (out / "runs").mkdir(parents=True)
    (out / "compare.json").write_text("{}")
    (out / "runs" / "t.tum").write_text("traj")
    with output_dir(out, marker="compare.json", clone=True) as stage:
        assert _tree(stage) == {"compare.json": "{}", "runs/t.tum": "traj"}
        (stage / "fig.png").write_text("png")
    assert _tree(out) == {"compare.json": "{}", "runs/t.tum": "traj", "fig.png": "png"}
