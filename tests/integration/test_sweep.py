"""``sweep``, ``compare`` on the engine and ``tune`` (issue #16), on two 2 s pieces of the bundled log: the
tables, the store as a cache, a failed task recorded while the others go on, resuming after a kill, plot on a
sweep's output, and a 3-trial tune with a held-out log (local and Ray: test_sweep_ray.py)."""
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from serow_lcd.cli import main
from serow_lcd.io import read_log, write_log
from serow_lcd.pipeline.params import load_params
from serow_lcd.pipeline.sweep import sweep

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = ROOT / "data" / "talos_mixed_friction_20s.bag"
SETTINGS = {"list": [{"name": "default"}, {"name": "stiff", "contact_position_rw_m_sqrt_s": 0.002, "gate": 0.99}]}


@pytest.fixture(scope="module")
def crops(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    log = read_log(BUNDLED)
    t0, _ = log.time_span_ns()
    paths = []
    for i, start_s in enumerate((3.0, 11.0)):
        paths.append(write_log(log.between(t0 + int(start_s * 1e9), t0 + int((start_s + 2.0) * 1e9)),
                               d / f"walk{i}.bag"))
    (d / "broken.bag").write_bytes(b"#ROSBAG V2.0\nthis is no bag")
    return d


def _write_spec(d: Path, name: str, **fields) -> Path:
    doc = {"name": name, "logs": ["walk*.bag", "broken.bag"], "estimators": ["ekf", "graph"],
           "contacts": ["truth", "threshold"], "params": SETTINGS}
    doc.update(fields)
    p = d / f"{name}.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def _rows(path: Path) -> list:
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def local(crops, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    res = sweep(_write_spec(crops, "tiny"), out, workers=1, progress=False)
    return res, out


def test_sweep_tables_and_failures(local):
    res, out = local
    assert len(res.rows) == 24 and res.n_tasks == 24 and res.n_ran == 24 and res.n_cached == 0
    bad = [r for r in res.rows if r["log_stem"] == "broken"]
    good = [r for r in res.rows if r["log_stem"] != "broken"]
    # the broken log's 8 tasks failed with a one-line error naming it; the 16 others went on
    assert len(bad) == 8 and all(r["status"] == "failed" and "broken.bag" in r["error"] and "\n" not in r["error"]
                                 for r in bad)
    assert len(good) == 16 and all(r["status"] == "done" and r["error"] is None and r["ate_initial_m"] > 0 for r in good)
    assert res.n_failed == 8
    import pyarrow.parquet as pq

    table = pq.read_table(out / "sweep.parquet").to_pylist()
    assert len(table) == 24 and {r["setting"] for r in table} == {"default", "stiff"}
    assert [r["ate_initial_m"] for r in table if r["status"] == "done"] == [r["ate_initial_m"] for r in good]
    assert len(_rows(out / "sweep.csv")) == 24
    summary = _rows(out / "sweep_summary.csv")
    assert len(summary) == 8 and all(s["n_logs"] == "2" and s["n_failed"] == "1" for s in summary)
    md = (out / "sweep.md").read_text()
    assert "| ekf | truth (1 failed) | - | prob | stiff |" in md and "error: " in md
    # settings reach the estimator: the stiffer contact random walk changes the EKF's estimate
    by = {(r["log_stem"], r["estimator"], r["contact"], r["setting"]): r for r in good}
    assert by[("walk0", "ekf", "truth", "stiff")]["ate_initial_m"] != by[("walk0", "ekf", "truth", "default")]["ate_initial_m"]
    assert json.loads(by[("walk0", "graph", "truth", "stiff")]["params"]) == {"contact_position_rw_m_sqrt_s": 0.002}
    man = json.loads((out / "compare.json").read_text())
    assert [Path(p).name for p in man["logs"]] == ["walk0.bag", "walk1.bag"] and len(man["rows"]) == 24


def test_sweep_again_runs_nothing(local, crops):
    res, out = local
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "store").glob("*.json")}
    again = sweep(_write_spec(crops, "tiny"), out, workers=1, progress=False)
    assert again.n_ran == 0 and again.n_cached == 24
    assert [r["ate_initial_m"] for r in again.rows if r["error"] is None] == \
        [r["ate_initial_m"] for r in res.rows if r["error"] is None]
    assert {p.name: p.stat().st_mtime_ns for p in (out / "store").glob("*.json")} == stamps
    # --retry-failed runs only the failed ones again
    retried = sweep(_write_spec(crops, "tiny"), out, workers=1, progress=False, retry_failed=True)
    assert retried.n_ran == 8 and retried.n_cached == 16


def test_plot_reads_a_sweep(local, capsys):
    _res, out = local
    assert main(["plot", str(out)]) == 0
    for stem in ("walk0", "walk1"):
        for kind in ("base_error", "contact", "topview"):
            assert (out / f"{kind}_{stem}.png").stat().st_size > 10_000
    assert not list(out.glob("*broken*.png"))


def test_resume_after_a_kill(crops, tmp_path):
    spec = _write_spec(crops, "resume", logs=["walk0.bag"], estimators=["ekf"])
    out = tmp_path / "resume"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    proc = subprocess.Popen([sys.executable, "-m", "serow_lcd", "sweep", str(spec), "--out", str(out), "--workers", "2",
                             "--no-progress"], env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if len([p for p in (out / "store").glob("*.json") if p.name != "_digests.json"]) >= 1:
                break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, half way
        proc.wait()
    before = {p.name: p.read_text() for p in (out / "store").glob("*.json") if p.name != "_digests.json"}
    assert 1 <= len(before) < 4, "the sweep was not interrupted half way"
    res = sweep(spec, out, workers=1, progress=False)
    assert res.n_cached == len(before) and res.n_ran == 4 - len(before)
    assert all(r["status"] == "done" for r in res.rows) and len(res.rows) == 4
    for name, text in before.items():  # what was done was not run again
        assert (out / "store" / name).read_text() == text


def test_tune_three_trials_with_a_held_out_log(crops, tmp_path, capsys):
    out = tmp_path / "tune"
    fit, held = str(crops / "walk0.bag"), str(crops / "walk1.bag")
    args = ["tune", fit, "--test", held, "--estimator", "ekf", "--contact", "truth", "--trials", "3", "--seed", "1",
            "--out", str(out), "--no-progress", "--json"]
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out)
    fig = {(f["split"], f["params"]): f for f in res["figures"]}
    assert set(fig) == {("fit", "baseline"), ("fit", "tuned"), ("test", "baseline"), ("test", "tuned")}
    assert fig[("fit", "tuned")]["objective"] <= fig[("fit", "baseline")]["objective"] + 1e-12
    tuned = load_params(out / "tuned.yaml")
    assert set(tuned) == set(res["tuned"]) and "p_min" in tuned
    assert main(["run", held, "--contact", "truth", "--params", str(out / "tuned.yaml")]) == 0
    # resumable: one more trial on the same study; the held-out log never entered it
    assert main(args[:9] + ["4"] + args[10:]) == 0
    import optuna

    study = optuna.load_study(study_name=res["tuned"] and yaml.safe_load((out / "tuned.yaml").read_text())["meta"]["study"],
                              storage=f"sqlite:///{out / 'tune.db'}")
    assert len(study.trials) == 4
    assert {s["log"] for t in study.trials for s in t.user_attrs.get("per_log", [])} == {fit}
