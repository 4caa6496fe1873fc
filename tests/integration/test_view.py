"""serow-lcd view: the Rerun recording of a run and of a compare folder, read back with rerun-sdk (no display)."""
import json

import pytest

from serow_lcd.cli import main

rr = pytest.importorskip("rerun", reason="rerun-sdk (serow-lcd[view]) is not installed")

CROP_S = 3.0


@pytest.fixture(scope="module")
def outputs(bundled_log, tmp_path_factory):
    """A run folder and a compare folder of the bundled log cropped to 3 s."""
    from serow_lcd.io import write_log
    from serow_lcd.pipeline.compare import compare

    d = tmp_path_factory.mktemp("view")
    t0 = bundled_log.time_span_ns()[0]
    log = write_log(bundled_log.between(t0, t0 + int(CROP_S * 1e9)), d / "walk3s.bag")
    assert main(["run", str(log), "--contact", "lcd", "--out", str(d / "run")]) == 0
    compare([str(log)], estimators=("ekf",), contacts=("lcd", "truth"), jobs=1, out=d / "cmp", progress=False)
    return d


def _entities(path) -> dict:
    """{entity path: (temporal rows, components)} of a recording, read back from the file."""
    out = {}
    for c in rr.chunk.RrdReader(str(path)).stream():
        rows, comps = out.get(c.entity_path, (0, set()))
        names = {n for n in c.to_record_batch().schema.names if ":" in n}
        out[c.entity_path] = (rows + (0 if c.is_static else c.num_rows), comps | names)
    return out


def test_view_run_folder(outputs, capsys, monkeypatch):
    monkeypatch.setenv("DISPLAY", ":0")  # --no-open wins over a display
    rc = main(["view", str(outputs / "run"), "--no-open", "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    path = outputs / "run" / "view.rrd"
    assert res["out"] == str(path) and res["opened"] is False and res["source"] == "run"
    assert res["size_bytes"] == path.stat().st_size > 0
    ents = _entities(path)
    L = "/walk3s"
    frames = res["logs"]["walk3s"]["frames"]
    assert abs(frames - 50 * CROP_S) <= 2 and res["logs"]["walk3s"]["base"] == "mocap"
    # the paths in 3D, the robot moving on the mocap base pose, each sole a box coloured by P(stable)
    assert "LineStrips3D:strips" in ents[f"{L}/world/mocap"][1]
    assert "LineStrips3D:strips" in ents[f"{L}/world/estimates/ekf__lcd"][1]
    assert ents[f"{L}/world/robot"][0] == frames and "Transform3D:translation" in ents[f"{L}/world/robot"][1]
    assert ents[f"{L}/world/robot/links"][0] == frames and ents[f"{L}/world/robot/joints"][0] == frames
    for foot in ("left", "right"):
        rows, comps = ents[f"{L}/world/robot/feet/{foot}"]
        assert rows == frames and {"Boxes3D:centers", "Boxes3D:colors", "Boxes3D:quaternions"} <= comps
        # time series on the same timeline: P(stable), labels, force
        assert ents[f"{L}/p_stable/{foot}/lcd"][0] > 100
        assert ents[f"{L}/label/{foot}"][0] > 100 and ents[f"{L}/force/{foot}/fz_N"][0] > 100
    assert ents[f"{L}/error/ekf__lcd/position_mm"][0] > 100
    assert ents[f"{L}/error/ekf__lcd/orientation_deg"][0] > 100
    assert res["entities"] == {k: v[0] for k, v in ents.items() if k != "/__properties"}


def test_view_feet_colours_follow_p_stable(outputs):
    """The sole boxes are green when the source says stable and red when it says not, frame by frame."""
    from serow_lcd.pipeline.view import p_color, view

    res = view(outputs / "cmp", out=outputs / "cmp.rrd", open_viewer=False, contact="truth", base="ekf__lcd")
    assert res.logs["walk3s"]["contact"] == "truth" and res.logs["walk3s"]["base"] == "estimate ekf / lcd"
    ents = _entities(res.out)
    assert {"/walk3s/world/estimates/ekf__lcd", "/walk3s/world/estimates/ekf__truth",
            "/walk3s/p_stable/left/lcd"} <= set(ents)
    colors = []
    for c in rr.chunk.RrdReader(res.out).stream():
        if c.entity_path == "/walk3s/world/robot/feet/left" and not c.is_static:
            b = c.to_record_batch()
            colors += [row[0] for row in b.column(b.schema.names.index("Boxes3D:colors")).to_pylist()]
    packed = {int.from_bytes(bytes(list(p_color([v])[0]) + [255]), "big") for v in (0.0, 1.0)}
    assert set(colors) == packed  # truth: only fully stable (green) and not stable (red)


def test_view_errors(outputs, tmp_path, capsys):
    assert main(["view", str(tmp_path), "--no-open"]) == 2
    assert "not a run or compare output folder" in capsys.readouterr().err
    assert main(["view", str(outputs / "run"), "--no-open", "--out", str(tmp_path / "x.txt")]) == 2
    assert "must end in .rrd" in capsys.readouterr().err
    assert main(["view", str(outputs / "run"), "--no-open", "--base", "graph__lcd",
                 "--out", str(tmp_path / "x.rrd")]) == 2
    assert "give auto, reference or one of ekf__lcd" in capsys.readouterr().err
    assert not (tmp_path / "x.rrd").exists()
    # a run folder whose run.json is corrupt, or whose log has moved
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "run.json").write_text("{not json")
    assert main(["view", str(bad), "--no-open"]) == 2
    assert "run.json: corrupt JSON" in capsys.readouterr().err
    run = json.loads((outputs / "run" / "run.json").read_text())
    (bad / "run.json").write_text(json.dumps(dict(run, log=str(tmp_path / "gone.bag"))))
    assert main(["view", str(bad), "--no-open"]) == 2
    err = capsys.readouterr().err
    assert "gone.bag: no such log" in err and err.count("\n") == 1


def test_missing_rerun_names_the_extra(monkeypatch):
    import sys

    from serow_lcd.errors import ConfigError
    from serow_lcd.pipeline.view import import_rerun

    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(ConfigError, match=r"pip install 'serow-lcd\[view\]'"):
        import_rerun()


def test_no_viewer_without_display(monkeypatch):
    import sys

    from serow_lcd.pipeline.view import has_display

    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform.startswith("linux"):
        assert has_display() is False  # no graphical display
    monkeypatch.setenv("CI", "true")
    monkeypatch.setenv("DISPLAY", ":0")
    assert has_display() is False
