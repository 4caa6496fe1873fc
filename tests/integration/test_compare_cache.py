"""compare on the engine: a persistent store outside the output folder (a hit runs nothing, a changed
parameter or log reruns), and outputs equal to running each combination with ``run`` (what compare did
before it had a store) on the bundled log."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from serow_lcd.cli import main
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.io import write_log
from serow_lcd.pipeline.common import load_robot
from serow_lcd.pipeline.compare import compare
from serow_lcd.pipeline.run import run

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = ROOT / "data" / "talos_mixed_friction_20s.bag"
TIMING = ("timings_s", "realtime_factor")


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    d = tmp_path_factory.mktemp("cache")
    return str(write_log(synthetic_log(load_robot("talos"), "slip", duration_s=2.0), d / "walk.bag")), d


def _records(cache: Path) -> dict:
    return {p.name: p.read_bytes() for p in (cache / "store").glob("*.json") if not p.name.startswith("_")}


def test_second_call_runs_nothing_and_a_change_reruns(walk):
    log, d = walk
    cache = d / "store-a"
    kw = dict(estimators=("ekf",), contacts=("truth", "threshold"), jobs=1, progress=False, cache=cache)
    first = compare([log], out=d / "one", **kw)
    assert (first.n_ran, first.n_cached) == (2, 0) and first.cache == str(cache)
    recs = _records(cache)
    assert len(recs) == 2 and not (d / "one" / "store").exists()  # the store lives outside the output folder
    second = compare([log], out=d / "two", **kw)
    assert (second.n_ran, second.n_cached) == (0, 2) and _records(cache) == recs  # nothing ran, nothing rewritten
    for r1, r2 in zip(first.rows, second.rows):
        assert {k: v for k, v in r1.items() if k != "dir"} == {k: v for k, v in r2.items() if k != "dir"}
        a, b = Path(r1["dir"]), Path(r2["dir"])
        assert b.parent.parent.parent == d / "two"
        assert (a / "trajectory.tum").read_bytes() == (b / "trajectory.tum").read_bytes()
        assert not (b / "task.json").exists()
        # a stored run copied into another folder names that folder's files
        assert json.loads((b / "run.json").read_text())["files"]["tum"] == str(b / "trajectory.tum")
    # a parameter the EKF takes reruns both runs; one it does not take (the smoother's lag) is the same task
    stiff = compare([log], out=d / "three", params={"contact_position_rw_m_sqrt_s": 0.002}, **kw)
    assert (stiff.n_ran, stiff.n_cached) == (2, 0)
    assert stiff.rows[0]["ate_initial_m"] != first.rows[0]["ate_initial_m"]
    lag = compare([log], out=d / "four", params={"lag_s": 1.0}, **kw)
    assert (lag.n_ran, lag.n_cached) == (0, 2)
    # a copy of the log under another name is the same content: taken from the store, named as given
    copy = d / "copy.bag"
    shutil.copy(log, copy)
    again = compare([str(copy)], out=d / "five", **kw)
    assert (again.n_ran, again.n_cached) == (0, 2)
    assert json.loads((Path(again.rows[0]["dir"]) / "run.json").read_text())["log"] == str(copy)
    # --force runs everything again
    forced = compare([log], out=d / "two", force=True, **kw)
    assert (forced.n_ran, forced.n_cached) == (2, 0)


def test_cli_cache_options(walk, capsys):
    log, d = walk
    common = ["compare", log, "--estimators", "ekf", "--contacts", "truth", "--jobs", "1"]
    cache = d / "store-cli"
    assert main([*common, "--cache", str(cache), "--out", str(d / "c1")]) == 0
    assert "1 ran, 0 from the cache" in capsys.readouterr().out and len(_records(cache)) == 1
    assert main([*common, "--cache", str(cache), "--out", str(d / "c1")]) == 0  # replaces its own output
    assert "0 ran, 1 from the cache" in capsys.readouterr().out
    # --no-cache: a temporary store, nothing kept (the default store, SEROW_LCD_CACHE in the tests, untouched)
    import os

    default = Path(os.environ["SEROW_LCD_CACHE"])
    before = _records(default) if default.is_dir() else {}
    assert main([*common, "--no-cache", "--out", str(d / "c2")]) == 0
    assert "1 ran, 0 from a temporary store" in capsys.readouterr().out
    assert (_records(default) if default.is_dir() else {}) == before
    assert (d / "c2" / "runs").is_dir()
    assert main([*common, "--no-cache", "--cache", str(cache), "--out", str(d / "c3")]) == 2
    assert "--cache and --no-cache exclude each other" in capsys.readouterr().err
    blocker = d / "file"
    blocker.write_text("x")
    assert main([*common, "--cache", str(blocker / "sub"), "--out", str(d / "c4")]) == 2
    assert "cannot create the compare cache" in capsys.readouterr().err


def test_a_killed_compare_keeps_its_old_output_and_resumes(walk, tmp_path):
    """Killed (SIGKILL, with its workers) after its first finished run: the output folder is the earlier
    compare's, untouched; the same call again takes the finished runs from the store and runs only the rest."""
    log, _d = walk
    cache, out = tmp_path / "store", tmp_path / "out"
    kw = dict(estimators=("ekf",), contacts=("truth", "threshold", "schmitt", "fcm"), cache=cache, progress=False)
    compare([log], contacts=("truth",), estimators=("ekf",), jobs=1, out=out, progress=False, cache=tmp_path / "x")
    old = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    proc = subprocess.Popen([sys.executable, "-m", "serow_lcd", "compare", log, "--estimators", "ekf", "--contacts",
                             ",".join(kw["contacts"]), "--jobs", "2", "--cache", str(cache), "--out", str(out)],
                            env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None and not _records(cache):
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = _records(cache)
    assert 1 <= len(before) < 4, "the compare was not interrupted half way"
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == old
    res = compare([log], out=out, jobs=1, **kw)
    assert (res.n_cached, res.n_ran) == (len(before), 4 - len(before))
    assert all(r["error"] is None for r in res.rows) and all(_records(cache)[k] == v for k, v in before.items())


def test_outputs_equal_run_per_combination_on_the_bundled_log(tmp_path):
    """Each combination through ``run`` into the folder compare names, as compare did before its store: the
    same trajectory, covariance and bag bytes, the same metrics and run.json but for the timings."""
    out = tmp_path / "cmp"
    res = compare([str(BUNDLED)], estimators=("ekf",), contacts=("threshold",), jobs=1, progress=False,
                  out=out, cache=tmp_path / "store")
    for row in res.rows:
        final = Path(row["dir"])
        ref = tmp_path / "ref" / final.name
        run(str(BUNDLED), estimator="ekf", contact=row["contact"], out=ref, require_metrics=True, record_out=final)
        assert sorted(p.name for p in final.iterdir()) == sorted(p.name for p in ref.iterdir())
        for name in ("trajectory.tum", "trajectory.bag", "covariance.csv"):
            assert (final / name).read_bytes() == (ref / name).read_bytes(), name
        for name in ("metrics.json", "run.json"):
            a, b = (json.loads((p / name).read_text()) for p in (final, ref))
            assert _untimed(a) == _untimed(b), name
        assert row["ate_initial_m"] == json.loads((ref / "metrics.json").read_text())["ate_m"]["initial"]


def _untimed(x):
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items() if k not in TIMING}
    if isinstance(x, list):
        return [_untimed(v) for v in x]
    return x


def test_cache_dir_order(monkeypatch, tmp_path):
    from serow_lcd.pipeline.engine import cache_dir

    monkeypatch.setenv("SEROW_LCD_CACHE", str(tmp_path / "mine"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "mine"
    monkeypatch.delenv("SEROW_LCD_CACHE")
    assert cache_dir() == tmp_path / "xdg" / "serow-lcd" / "runs"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "serow-lcd" / "runs"
