"""The bad-input corpus (issue #13): every command, given broken files, wrong options or an output it cannot
write, answers with one line and leaves no files behind.

Each case runs :func:`serow_lcd.cli.main` in-process on a 1.5 s crop of the bundled log (or on files made
from it) and expects
* ``error``: exit 2, stderr exactly one line, starting with ``error:``, naming what the case names (the file,
  the topic or field, the option);
* ``warning``: exit 0 and one ``warning:`` line naming the file and the topic;
* ``elsewhere``: a malformed robot config or model weights file, whose precise message is another change's
  (``serow_lcd/robot/schema.py``): here only one line, a non-zero exit and no traceback.
Nothing may be written: the case's folder and the shared inputs' folder hold the same files afterwards.
The few cases that need a real process (a closed stdout, a read-only file system) run the CLI as one.
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.cli import main

ROOT = Path(__file__).resolve().parents[2]
ATLAS_CSV = ROOT / "data" / "lcd" / "ATLAS_21k_02ground.csv"
CROP_S = 1.5


def _shifted(stream, dt_ns: int):
    return dataclasses.replace(stream, t_ns=stream.t_ns + dt_ns)


def _with(stream, **arrays):
    return dataclasses.replace(stream, **arrays)


def _poke(a: np.ndarray, index, value) -> np.ndarray:
    a = a.copy()
    a[index] = value
    return a


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, bundled_log):
    """``{name: path}`` of every input the cases use (``D`` the folder holding them)."""
    from serow_lcd.io import write_log
    from serow_lcd.robot import RobotConfig

    d = tmp_path_factory.mktemp("corpus")
    full = bundled_log
    t0 = full.time_span_ns()[0]
    log = full.between(t0, t0 + int(CROP_S * 1e9))
    cfg = RobotConfig.load("talos")
    paths = {"D": d}

    def bag(name, lg, config=cfg):
        paths[name] = write_log(lg, d / f"{name}.bag", config=config)

    bag("good", log)
    bag("short", full.between(t0, t0 + 300_000_000))
    bag("no_mocap", dataclasses.replace(log, mocap=None, ground_truth=None))
    bag("mocap_clock", dataclasses.replace(log, mocap=_shifted(log.mocap, 1000 * 10**9), ground_truth=None))
    late = 1000 * 10**9  # everything but the mocap 1000 s later: the mocap ends before the IMU starts
    bag("mocap_before", dataclasses.replace(
        log, base_imu=_shifted(log.base_imu, late), joints=_shifted(log.joints, late), ground_truth=None,
        **{k: {f: _shifted(s, late) for f, s in getattr(log, k).items()} for k in ("ft", "foot_imu", "labels")}))
    bag("mocap_clock_gt", dataclasses.replace(log, mocap=_shifted(log.mocap, 1000 * 10**9)))
    bag("no_labels", dataclasses.replace(log, labels={}))
    bag("no_foot_imu", dataclasses.replace(log, foot_imu={}))
    imu, js = log.base_imu, log.joints
    bag("nan_imu", dataclasses.replace(log, base_imu=_with(imu, accel=_poke(imu.accel, (100, 2), np.nan))))
    bag("nan_joints", dataclasses.replace(log, joints=_with(js, q=_poke(js.q, (50, 3), np.inf))))
    ft = log.ft["left"]
    bag("nan_ft", dataclasses.replace(log, ft={**log.ft, "left": _with(ft, force=_poke(ft.force, (7, 2), np.nan))}))
    t_dup = js.t_ns.copy()
    t_dup[201] = t_dup[200]
    bag("dup_stamp", dataclasses.replace(log, joints=_with(js, t_ns=t_dup)))
    names = list(js.names)
    names[names.index("leg_left_4_joint")] = "knee_left"
    bag("renamed_joint", dataclasses.replace(log, joints=_with(js, names=tuple(names))))
    keep = [i for i, n in enumerate(js.names) if n != "leg_right_3_joint"]
    bag("missing_joint", dataclasses.replace(log, joints=_with(
        js, names=tuple(js.names[i] for i in keep), q=js.q[:, keep], v=js.v[:, keep], tau=js.tau[:, keep])))
    bag("zero_accel", dataclasses.replace(log, mocap=None, ground_truth=None,
                                          base_imu=_with(imu, accel=np.zeros_like(imu.accel))))
    # topics moved or retyped: the joints or an F/T on another topic, a pose stream on the base IMU's topic
    moved = dict(cfg.topics, joint_states="/elsewhere/joint_states")
    bag("no_joints", log, dataclasses.replace(cfg, topics=moved))
    moved = dict(cfg.topics, ft={"left": "/elsewhere/left_ft", "right": cfg.topics["ft"]["right"]})
    bag("no_ft", log, dataclasses.replace(cfg, topics=moved))
    moved = dict(cfg.topics, base_imu="/elsewhere/imu", mocap=cfg.topics["base_imu"])
    bag("wrong_type", log, dataclasses.replace(cfg, topics=moved))
    # bytes: empty, truncated, corrupt header, text
    raw = paths["good"].read_bytes()
    for name, data in (("empty", b""), ("truncated", raw[: len(raw) * 6 // 10]), ("truncated_head", raw[:100]),
                       ("flipped", raw[:13] + bytes(b ^ 0xFF for b in raw[13:45]) + raw[45:]),
                       ("text", b"this is not a bag\n" * 20)):
        paths[name] = d / f"{name}.bag"
        paths[name].write_bytes(data)
    paths["garbage_mcap"] = d / "garbage.mcap"
    paths["garbage_mcap"].write_bytes(os.urandom(2000))
    paths["empty_dir"] = d / "empty_dir"
    paths["empty_dir"].mkdir()
    paths["notes"] = d / "notes.txt"
    paths["notes"].write_text("a note\n")
    paths["a_file"] = d / "a_file"
    paths["a_file"].write_text("not a folder\n")
    paths["unrelated"] = d / "unrelated"
    paths["unrelated"].mkdir()
    (paths["unrelated"] / "thesis.tex").write_text("keep me\n")
    paths["dir_bag"] = d / "dir.bag"
    paths["dir_bag"].mkdir()
    (d / "mdir.json").mkdir()
    paths["held"] = d / "held"  # an earlier run's folder the user has put a log into
    paths["held"].mkdir()
    (paths["held"] / "run.json").write_text("{}")
    paths["held_log"] = paths["held"] / "walk.bag"
    shutil.copy(paths["good"], paths["held_log"])
    # LCD CSVs (robot from the ATLAS_ name prefix)
    rows = ATLAS_CSV.read_text().splitlines()[:400]
    paths["csv"] = d / "ATLAS_ok.csv"
    paths["csv"].write_text("\n".join(rows) + "\n")
    for name, text in (
            ("csv_empty", ""),
            ("csv_12", "\n".join(r.rsplit(",", 1)[0] for r in rows) + "\n"),
            ("csv_text", "\n".join(rows[:10] + ["a,b,c,d,e,f,g,h,i,j,k,l,0"] + rows[10:]) + "\n"),
            ("csv_nan", "\n".join(rows[:10] + [",".join(["nan"] * 12 + ["0"])] + rows[10:]) + "\n"),
            ("csv_label", "\n".join(r.rsplit(",", 1)[0] + ",7" for r in rows) + "\n"),
            ("csv_one_class", "\n".join(r.rsplit(",", 1)[0] + ",0" for r in rows) + "\n"),
            ("csv_few", "\n".join(rows[:3]) + "\n")):
        paths[name] = d / f"ATLAS_{name}.csv"
        paths[name].write_text(text)
    # models: corrupt metadata, weights that do not match it, weights that are not an npz (sha matching)
    from serow_lcd.contact.model import load_model

    model = load_model("lcd-atlas")
    jpath = model.save(d / "m_ok")
    meta = json.loads(jpath.read_text())
    paths["model_ok"] = jpath
    paths["model_text"] = d / "m_text.json"
    paths["model_text"].write_text("{not json")
    paths["model_sha"] = d / "m_sha.json"
    (d / "m_sha.npz").write_bytes((d / "m_ok.npz").read_bytes()[:-10] + b"0123456789")
    paths["model_sha"].write_text(json.dumps(dict(meta, weights_file="m_sha.npz")))
    import hashlib

    junk = b"PK\x03\x04 not really a zip archive"
    (d / "m_zip.npz").write_bytes(junk)
    paths["model_zip"] = d / "m_zip.json"
    paths["model_zip"].write_text(json.dumps(dict(meta, weights_file="m_zip.npz",
                                                  weights_sha256=hashlib.sha256(junk).hexdigest())))
    # scenarios
    for name, text in (("sc_syntax", "floor: [unclosed\n"), ("sc_list", "- 1\n- 2\n"),
                       ("sc_key", "name: x\nflor: {}\n"),
                       ("sc_mu", "name: x\nfloor: {default_mu: -0.5}\n"),
                       ("sc_step", "name: x\ngait: {step_duration_s: [1.0, 0.5]}\n"),
                       ("sc_cmds", "name: x\ngait: {commands: []}\n")):
        paths[name] = d / f"{name}.yaml"
        paths[name].write_text(text)
    # robot config missing keys (its message is robot_schema.py's)
    paths["robot_bad"] = d / "robot_bad.yaml"
    paths["robot_bad"].write_text("name: broken\nurdf: nowhere.urdf\n")
    # compare manifests for plot: corrupt, wrong shape, a row without 'dir', a log that is gone
    for name, text in (("cmp_corrupt", "{"), ("cmp_shape", json.dumps({"logs": "x", "rows": []})),
                       ("cmp_row", json.dumps({"logs": [str(paths["good"])], "rows": [{"log": str(paths["good"])}]})),
                       ("cmp_gone", json.dumps({"logs": [str(d / "gone.bag")], "rows": [
                           {"log": str(d / "gone.bag"), "log_stem": "gone", "estimator": "ekf", "contact": "truth",
                            "dir": str(d / "gone"), "error": None}]}))):
        paths[name] = d / name
        paths[name].mkdir()
        (paths[name] / "compare.json").write_text(text)
    return paths


@dataclasses.dataclass
class Case:
    id: str
    argv: str                 # {name} -> a corpus path, {T} -> this case's empty folder
    expect: str = "error"     # error | warning | elsewhere
    names: tuple = ()         # what the one line must name ({...} substituted)

    def fill(self, text: str, corpus: dict, tmp: Path) -> str:
        return text.format(T=tmp, **{k: str(v) for k, v in corpus.items()})


def C(id, argv, *names, expect="error"):
    return pytest.param(Case(id, argv, expect, names), id=id)


CASES = [
    # ---- paths and files as logs
    C("info-missing", "info {D}/missing.bag", "missing.bag"),
    C("info-empty", "info {empty}", "{empty}", "empty"),
    C("info-truncated", "info {truncated_head}", "{truncated_head}"),
    C("info-flipped", "info {flipped}", "{flipped}"),
    C("info-text", "info {text}", "{text}"),
    C("info-garbage-mcap", "info {garbage_mcap}", "{garbage_mcap}"),
    C("info-empty-dir", "info {empty_dir}", "{empty_dir}"),
    C("info-txt-file", "info {notes}", "{notes}"),
    C("info-bad-robot", "info {good} --robot nosuch", "nosuch"),
    C("info-bad-robot-config", "info {good} --robot {robot_bad}", "robot_bad", expect="elsewhere"),
    C("info-no-log", "info", "log"),
    C("no-command", "", "command"),
    C("unknown-command", "frobnicate {good}", "frobnicate"),
    C("run-missing", "run {D}/missing.bag --out {T}/o", "missing.bag"),
    C("run-empty", "run {empty} --out {T}/o", "{empty}"),
    C("run-truncated", "run {truncated} --out {T}/o", "{truncated}"),
    C("run-truncated-head", "run {truncated_head} --out {T}/o", "{truncated_head}"),
    C("run-flipped", "run {flipped} --out {T}/o", "{flipped}"),
    C("run-text", "run {text} --out {T}/o", "{text}"),
    C("run-garbage-mcap", "run {garbage_mcap} --out {T}/o", "{garbage_mcap}"),
    C("run-empty-dir", "run {empty_dir} --out {T}/o", "{empty_dir}"),
    C("run-dir-bag", "run {dir_bag} --out {T}/o", "{dir_bag}"),
    # ---- wrong topics, missing streams, NaNs, stamps
    C("run-no-joints", "run {no_joints} --out {T}/o", "{no_joints}", "/joint_states"),
    C("run-no-ft", "run {no_ft} --out {T}/o", "{no_ft}", "/left_ankle_ft"),
    C("run-wrong-type", "run {wrong_type} --out {T}/o", "{wrong_type}", "/base_imu", "PoseStamped"),
    C("run-nan-imu", "run {nan_imu} --out {T}/o", "{nan_imu}", "/base_imu", "accel"),
    C("run-inf-joints", "run {nan_joints} --out {T}/o", "{nan_joints}", "/joint_states"),
    C("run-nan-ft", "run {nan_ft} --out {T}/o", "{nan_ft}", "/left_ankle_ft"),
    C("run-dup-stamp", "run {dup_stamp} --out {T}/o", "{dup_stamp}", "/joint_states", "duplicate"),
    C("run-renamed-joint", "run {renamed_joint} --out {T}/o", "{renamed_joint}", "/joint_states", "knee_left"),
    C("run-missing-joint", "run {missing_joint} --out {T}/o", "{missing_joint}", "/joint_states",
      "leg_right_3_joint"),
    C("run-zero-accel", "run {zero_accel} --contact threshold --out {T}/o", "{zero_accel}", "gravity"),
    C("run-truth-no-labels", "run {no_labels} --contact truth --out {T}/o", "{no_labels}", "label"),
    C("run-reduced-no-foot-imu", "run {no_foot_imu} --contact lcd-reduced --foot-imu real --out {T}/o", "{no_foot_imu}",
      "foot IMU"),
    C("info-no-joints", "info {no_joints}", "{no_joints}", "/joint_states"),
    C("info-nan-imu", "info {nan_imu}", "{nan_imu}", "/base_imu"),
    # ---- mocap (or ground truth) on another clock: the run goes on, one warning, no metrics
    C("run-mocap-clock", "run {mocap_clock} --contact threshold --out {T}/o", "{mocap_clock}", "/mocap/base_pose",
      expect="warning"),
    C("run-mocap-before", "run {mocap_before} --contact threshold --out {T}/o", "{mocap_before}",
      "/mocap/base_pose", expect="warning"),
    C("run-mocap-clock-gt", "run {mocap_clock_gt} --contact threshold --out {T}/o", "{mocap_clock_gt}",
      "/mocap/base_pose", expect="warning"),
    C("compare-mocap-clock", "compare {mocap_clock} --contacts threshold --jobs 1 --out {T}/o", "{mocap_clock}",
      "/mocap/base_pose"),
    C("compare-no-mocap", "compare {no_mocap} --contacts threshold --jobs 1 --out {T}/o", "{no_mocap}", "mocap"),
    # ---- run options
    C("run-no-log", "run", "log"),
    C("run-estimator", "run {good} --estimator bogus", "--estimator", "bogus"),
    C("run-contact", "run {good} --contact bogus", "--contact", "bogus"),
    C("run-weighting", "run {good} --weighting bogus", "--weighting", "bogus"),
    C("run-unknown-flag", "run {good} --speed 2", "--speed"),
    C("run-kin-negative", "run {good} --kin-update-hz -1", "--kin-update-hz"),
    C("run-kin-nan", "run {good} --kin-update-hz nan", "--kin-update-hz"),
    C("run-kin-text", "run {good} --kin-update-hz fast", "--kin-update-hz", "fast"),
    C("run-kin-graph", "run {good} --estimator graph --kin-update-hz 10", "--kin-update-hz", "graph"),
    C("run-gate-range", "run {good} --slip-gate 1.5", "--slip-gate", "1.5"),
    C("run-gate-text", "run {good} --slip-gate high", "--slip-gate", "high"),
    C("run-gate-graph", "run {good} --estimator graph --slip-gate 0.99", "--slip-gate", "graph"),
    C("run-keyframe-zero", "run {good} --estimator graph --keyframe-rate 0", "--keyframe-rate"),
    C("run-keyframe-inf", "run {good} --estimator graph --keyframe-rate inf", "--keyframe-rate"),
    C("run-keyframe-ekf", "run {good} --keyframe-rate 50", "--keyframe-rate", "ekf"),
    C("run-lag-negative", "run {good} --estimator graph-fixed-lag --lag -1", "--lag"),
    C("run-lag-graph", "run {good} --estimator graph --lag 2", "--lag", "graph"),
    C("run-robust", "run {good} --estimator graph --robust bogus", "--robust", "bogus"),
    C("run-robust-k-zero", "run {good} --estimator graph --robust-k 0", "--robust-k"),
    C("run-robust-k-nan", "run {good} --estimator graph --robust-k nan", "--robust-k"),
    C("run-model-missing", "run {good} --model {D}/nomodel.json --out {T}/o", "nomodel"),
    C("run-model-unknown", "run {good} --model lcd-nowhere --out {T}/o", "lcd-nowhere"),
    C("run-model-text", "run {good} --model {model_text} --out {T}/o", "m_text.json", "JSON"),
    C("run-model-sha", "run {good} --model {model_sha} --out {T}/o", "m_sha", "sha256"),
    C("run-model-zip", "run {good} --model {model_zip} --out {T}/o", "m_zip", expect="elsewhere"),
    C("run-robot-unknown", "run {good} --robot nosuch --out {T}/o", "nosuch"),
    C("run-robot-config", "run {good} --robot {robot_bad} --out {T}/o", "robot_bad", expect="elsewhere"),
    # ---- bad --out targets: checked before any work
    C("run-out-file", "run {good} --out {a_file}", "{a_file}", "not a directory"),
    C("run-out-under-file", "run {good} --out {a_file}/o", "{a_file}"),
    C("run-out-unrelated", "run {good} --out {unrelated}", "{unrelated}", "run.json"),
    C("run-out-root", "run {good} --out /", "--out"),
    C("run-out-holds-log", "run {held_log} --out {held}", "{held}", "holds the input"),
    C("compare-out-holds-log", "compare {held_log} --out {held}", "{held}", "holds the input"),
    C("export-out-holds-log", "export-lcd {held_log} --out {held}", "{held}", "holds the input"),
    C("compare-out-file", "compare {good} --out {a_file}", "{a_file}"),
    C("compare-out-unrelated", "compare {good} --out {unrelated}", "{unrelated}", "compare.json"),
    C("plot-out-file", "plot {cmp_gone} --out {a_file}", "{a_file}"),
    C("export-out-file", "export-lcd {good} --out {a_file}", "{a_file}"),
    C("export-out-unrelated", "export-lcd {good} --out {unrelated}", "{unrelated}", "manifest.json"),
    C("train-out-dir", "train --data {csv} --out {D}/mdir --epochs 1", "mdir.json", "directory"),
    C("train-out-under-file", "train --data {csv} --out {a_file}/m --epochs 1", "{a_file}"),
    C("sim-out-txt", "simulate --scenario flat --duration 0.2 --seed 1 --out {T}/walk.txt", "walk.txt", ".txt"),
    C("sim-out-dir-bag", "simulate --scenario flat --duration 0.2 --seed 1 --out {dir_bag}", "{dir_bag}"),
    C("sim-out-under-file", "simulate --scenario flat --duration 0.2 --seed 1 --out {a_file}/w.bag", "{a_file}"),
    C("sim-out-unrelated", "simulate --scenario flat --duration 0.2 --seed 1 --out {unrelated}", "{unrelated}"),
    # ---- compare and plot
    C("compare-missing", "compare {D}/missing.bag --out {T}/o", "missing.bag"),
    C("compare-estimator", "compare {good} --estimators ekf,bogus --out {T}/o", "bogus"),
    C("compare-contact", "compare {good} --contacts lcd,bogus --out {T}/o", "bogus"),
    C("compare-empty-list", "compare {good} --estimators , --out {T}/o", "--estimators"),
    C("compare-jobs", "compare {good} --jobs 0 --out {T}/o", "--jobs"),
    C("compare-weighting", "compare {good} --weighting bogus --out {T}/o", "--weighting"),
    C("compare-no-out", "compare {good}", "--out"),
    C("compare-model", "compare {good} --contacts lcd --model {D}/nomodel.json --jobs 1 --out {T}/o", "nomodel"),
    C("plot-missing", "plot {D}/nowhere", "nowhere"),
    C("plot-not-compare", "plot {empty_dir}", "{empty_dir}", "compare.json"),
    C("plot-corrupt", "plot {cmp_corrupt}", "cmp_corrupt", "JSON"),
    C("plot-shape", "plot {cmp_shape}", "cmp_shape", "logs"),
    C("plot-row", "plot {cmp_row}", "cmp_row", "rows[0]"),
    C("plot-log-gone", "plot {cmp_gone} --out {T}/figs", "gone.bag"),
    # ---- simulate
    C("sim-scenario-name", "simulate --scenario nowhere --duration 1 --seed 1 --out {T}/w.bag", "nowhere"),
    C("sim-scenario-syntax", "simulate --scenario {sc_syntax} --duration 1 --seed 1 --out {T}/w.bag", "sc_syntax"),
    C("sim-scenario-list", "simulate --scenario {sc_list} --duration 1 --seed 1 --out {T}/w.bag", "sc_list"),
    C("sim-scenario-key", "simulate --scenario {sc_key} --duration 1 --seed 1 --out {T}/w.bag", "sc_key", "flor"),
    C("sim-scenario-mu", "simulate --scenario {sc_mu} --duration 1 --seed 1 --out {T}/w.bag", "sc_mu", "default_mu"),
    C("sim-scenario-step", "simulate --scenario {sc_step} --duration 1 --seed 1 --out {T}/w.bag", "sc_step",
      "step_duration_s"),
    C("sim-scenario-cmds", "simulate --scenario {sc_cmds} --duration 1 --seed 1 --out {T}/w.bag", "sc_cmds",
      "commands"),
    C("sim-duration-zero", "simulate --scenario flat --duration 0 --seed 1 --out {T}/w.bag", "duration"),
    C("sim-duration-negative", "simulate --scenario flat --duration -1 --seed 1 --out {T}/w.bag", "duration"),
    C("sim-duration-nan", "simulate --scenario flat --duration nan --seed 1 --out {T}/w.bag", "duration"),
    C("sim-duration-text", "simulate --scenario flat --duration long --seed 1 --out {T}/w.bag", "--duration"),
    C("sim-seed-negative", "simulate --scenario flat --duration 1 --seed -1 --out {T}/w.bag", "seed"),
    C("sim-seed-text", "simulate --scenario flat --duration 1 --seed one --out {T}/w.bag", "--seed"),
    C("sim-compression", "simulate --scenario flat --duration 1 --seed 1 --out {T}/w.bag --compression zip",
      "--compression"),
    C("sim-no-seed", "simulate --scenario flat --duration 1 --out {T}/w.bag", "--seed"),
    C("sim-robot", "simulate --scenario flat --duration 1 --seed 1 --robot nosuch --out {T}/w.bag", "nosuch"),
    # ---- export-lcd
    C("export-missing", "export-lcd {D}/missing.bag --out {T}/o", "missing.bag"),
    C("export-no-labels", "export-lcd {no_labels} --out {T}/o", "{no_labels}", "labels"),
    C("export-no-foot-imu", "export-lcd {no_foot_imu} --out {T}/o", "{no_foot_imu}", "foot_imu"),
    C("export-no-truth", "export-lcd {no_mocap} --out {T}/o", "{no_mocap}", "ground-truth"),
    C("export-same-stem", "export-lcd {good} {D}/good.bag --out {T}/o", "good"),
    C("export-gravity", "export-lcd {good} --gravity maybe --out {T}/o", "--gravity"),
    C("export-truncated", "export-lcd {truncated} --out {T}/o", "{truncated}"),
    # ---- train
    C("train-missing", "train --data {D}/ATLAS_missing.csv --out {T}/m --epochs 1", "ATLAS_missing.csv"),
    C("train-empty", "train --data {csv_empty} --out {T}/m --epochs 1", "{csv_empty}"),
    C("train-12-columns", "train --data {csv_12} --out {T}/m --epochs 1", "{csv_12}", "13"),
    C("train-text", "train --data {csv_text} --out {T}/m --epochs 1", "{csv_text}"),
    C("train-nan", "train --data {csv_nan} --out {T}/m --epochs 1", "{csv_nan}"),
    C("train-label", "train --data {csv_label} --out {T}/m --epochs 1", "{csv_label}", "label"),
    C("train-one-class", "train --data {csv_one_class} --out {T}/m --epochs 1", "unstable"),
    C("train-few-rows", "train --data {csv_few} --out {T}/m --epochs 1", "rows"),
    C("train-features", "train --data {csv} --out {T}/m --features fz,bogus --epochs 1", "bogus"),
    C("train-epochs", "train --data {csv} --out {T}/m --epochs 0", "epochs"),
    C("train-lr-negative", "train --data {csv} --out {T}/m --lr -1 --epochs 1", "learning rate"),
    C("train-lr-nan", "train --data {csv} --out {T}/m --lr nan --epochs 1", "learning rate"),
    C("train-window", "train --data {csv} --out {T}/m --window 0 --epochs 1", "window"),
    C("train-seed", "train --data {csv} --out {T}/m --seed -1 --epochs 1", "seed"),
    C("train-init", "train --data {csv} --out {T}/m --init {D}/nomodel.json", "nomodel"),
    C("train-outliers", "train --data {csv} --out {T}/m --outliers-on rows", "--outliers-on"),
    C("train-log-no-labels", "train --data {no_labels} --out {T}/m --epochs 1", "{no_labels}", "labels"),
    # ---- contact-eval
    C("eval-missing", "contact-eval --data {D}/ATLAS_missing.csv", "ATLAS_missing.csv"),
    C("eval-text", "contact-eval --data {csv_text}", "{csv_text}"),
    C("eval-nan", "contact-eval --data {csv_nan}", "{csv_nan}"),
    C("eval-model", "contact-eval --data {csv} --model {D}/nomodel.json", "nomodel"),
    C("eval-model-sha", "contact-eval --data {csv} --model {model_sha}", "m_sha"),
    C("eval-reduced-model", "contact-eval --data {csv} --reduced-model lcd-nowhere", "lcd-nowhere"),
    C("eval-calibration", "contact-eval --data {csv} --scaling calibration", "--calibration"),
    C("eval-tune-on", "contact-eval --data {csv} --tune-on {D}/ATLAS_gone.csv", "ATLAS_gone.csv"),
    C("eval-scaling", "contact-eval --data {csv} --scaling sometimes", "--scaling"),
    C("eval-robot", "contact-eval --data {csv} --robot nosuch", "nosuch"),
]


def _snapshot(*dirs) -> dict:
    return {d: sorted(p.name for p in Path(d).iterdir()) for d in dirs}


@pytest.mark.parametrize("case", CASES)
def test_bad_input(case: Case, corpus, tmp_path, capsys):
    (tmp_path / "cases").mkdir()
    T = tmp_path / "cases"
    argv = case.fill(case.argv, corpus, T).split()
    before = _snapshot(T, corpus["D"], corpus["unrelated"], corpus["dir_bag"])
    rc = main(argv)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert "Traceback" not in err and "Traceback" not in out
    names = [case.fill(n, corpus, T) for n in case.names]
    if case.expect == "warning":
        assert rc == 0, err
        warn = [s for s in lines if s.startswith("warning:")]
        assert len(warn) == 1 and not [s for s in lines if s.startswith("error")], err
        for n in names:
            assert n in warn[0], (n, warn[0])
        return
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    if case.expect == "elsewhere":
        assert rc != 0
    else:
        assert rc == 2 and "internal error" not in lines[0], err
        for n in names:
            assert n in lines[0], (n, lines[0])
    assert _snapshot(T, corpus["D"], corpus["unrelated"], corpus["dir_bag"]) == before


def test_mocap_on_another_clock_runs_without_metrics(corpus, tmp_path, capsys):
    """The estimate starts standing still, run.json records the warning, no metrics.json."""
    out = tmp_path / "o"
    assert main(["run", str(corpus["mocap_clock"]), "--contact", "threshold", "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["metrics"] is None and len(res["warnings"]) == 1 and "another clock" in res["warnings"][0]
    assert res["info"].get("init_source", "standing") == "standing"
    assert sorted(p.name for p in out.iterdir()) == ["covariance.csv", "run.json", "trajectory.bag", "trajectory.tum"]
    # with ground truth on the log's clock the metrics are against it
    out2 = tmp_path / "o2"
    assert main(["run", str(corpus["mocap_clock_gt"]), "--contact", "threshold", "--out", str(out2), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["metrics"]["reference"] == "ground_truth"


def _strict_json(path: Path):
    def no_constant(name):
        raise AssertionError(f"{path}: bare {name} in JSON")

    return json.loads(path.read_text(), parse_constant=no_constant)


def test_reused_out_holds_only_the_new_run_and_strict_json(corpus, tmp_path, capsys):
    """A second run into the same --out (a log without mocap) leaves no metrics.json of the first; a run too
    short for the 1 s RPE writes null, not NaN."""
    out = tmp_path / "o"
    assert main(["run", str(corpus["short"]), "--contact", "threshold", "--out", str(out)]) == 0
    m = _strict_json(out / "metrics.json")
    assert m["rpe_1s_m"] is None and m["position_rmse_m"]["x"] is not None
    _strict_json(out / "run.json")
    assert main(["run", str(corpus["no_mocap"]), "--contact", "threshold", "--out", str(out)]) == 0
    capsys.readouterr()
    assert not (out / "metrics.json").exists()
    assert _strict_json(out / "run.json")["log"] == str(corpus["no_mocap"])
    assert [p.name for p in tmp_path.iterdir()] == ["o"]  # no staging or backup left beside it


def _package_root() -> str:
    import serow_lcd

    return str(Path(serow_lcd.__file__).resolve().parents[1])


def _cli(*args, **kw):
    env = dict(os.environ, PYTHONPATH=_package_root())
    return subprocess.Popen([sys.executable, "-m", "serow_lcd", *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def test_closed_stdout_is_quiet(corpus):
    """``serow-lcd info LOG | head -1``: the reader is gone before the output is written."""
    p = _cli("info", corpus["good"])
    p.stdout.close()  # no reader: every write to stdout fails with EPIPE
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141
    assert err == "", err


def _ro_mount_works() -> bool:
    if not shutil.which("unshare"):
        return False
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run(["unshare", "-rm", "sh", "-c", 'mount -t tmpfs -o ro none "$1"', "sh", d],
                           check=False, capture_output=True)
    return r.returncode == 0


@pytest.mark.skipif(not _ro_mount_works(), reason="needs unshare -rm (a private read-only tmpfs mount)")
def test_read_only_file_system(corpus, tmp_path):
    """--out on a read-only file system: one line at once, for run, compare and simulate."""
    ro = tmp_path / "ro"
    ro.mkdir()
    script = 'mount -t tmpfs -o ro none "$1" && shift && exec "$@"'
    for args in (["run", corpus["good"], "--out", ro / "o"], ["compare", corpus["good"], "--out", ro / "o"],
                 ["simulate", "--scenario", "flat", "--duration", "0.2", "--seed", "1", "--out", ro / "w.bag"]):
        r = subprocess.run(["unshare", "-rm", "sh", "-c", script, "sh", str(ro), sys.executable, "-m", "serow_lcd",
                            *map(str, args)], check=False, capture_output=True, text=True, timeout=300,
                           env=dict(os.environ, PYTHONPATH=_package_root()))
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert lines[0].startswith("error: --out") and "Read-only file system" in lines[0], lines[0]
    assert list(ro.iterdir()) == []


def test_internal_error_is_one_line_and_debug_shows_the_traceback(corpus, capsys):
    """An unexpected exception (here: a model weights file that is not a zip archive, whose own message is
    another change's) is one line naming the command; --debug prints the traceback too."""
    argv = ["run", str(corpus["good"]), "--model", str(corpus["model_zip"])]
    rc = main(argv)
    err = capsys.readouterr().err
    if "internal error" not in err:
        pytest.skip("the weights error has its own one-line message now")
    assert rc == 1 and len(err.strip().splitlines()) == 1 and "'serow-lcd run'" in err and "--debug" in err
    assert main([*argv, "--debug"]) == 1
    assert "Traceback" in capsys.readouterr().err


@pytest.mark.parametrize("sig, code", [(2, 130), (15, 143)], ids=["SIGINT", "SIGTERM"])
def test_interrupt_while_writing_keeps_the_old_output(corpus, tmp_path, sig, code):
    """Ctrl-C (or SIGTERM) once the new output is being staged: exit 130 (143), one line, the earlier output as
    it was, nothing left beside it."""
    import signal
    import time

    out = tmp_path / "o"
    assert main(["run", str(corpus["short"]), "--contact", "threshold", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    p = _cli("run", corpus["good"], "--contact", "truth", "--out", out)
    while p.poll() is None and not [e for e in tmp_path.iterdir() if ".serow-tmp-" in e.name and "probe" not in e.name]:
        time.sleep(0.0005)
    p.send_signal(signal.Signals(sig))
    rc, err = p.wait(timeout=120), p.stderr.read().decode()
    if rc == 0:
        pytest.skip("the run finished before the signal arrived")
    assert rc == code and "Traceback" not in err, err
    assert {q.name: q.read_bytes() for q in out.iterdir()} == before
    assert [q.name for q in tmp_path.iterdir()] == ["o"]


def test_staged_outputs_record_their_final_paths(corpus, tmp_path, capsys):
    """compare stages its folder: compare.json and every run.json in it name the final paths; plot into the
    compare folder adds its figures and plot.json to it as one unit."""
    out = tmp_path / "c"
    assert main(["compare", str(corpus["good"]), "--contacts", "threshold", "--jobs", "1", "--out", str(out)]) == 0
    (row,) = _strict_json(out / "compare.json")["rows"]
    assert row["dir"] == str(out / "runs" / "good" / "ekf__threshold")
    run = _strict_json(Path(row["dir"]) / "run.json")
    assert all(Path(f).parent == Path(row["dir"]) for f in run["files"].values()), run["files"]
    assert main(["plot", str(out)]) == 0
    capsys.readouterr()
    names = {p.name for p in out.iterdir()}
    assert {"compare.json", "plot.json", "runs", "contact_good.png"} <= names
    assert all(Path(f).parent == out for f in _strict_json(out / "plot.json")["figures"])
    assert [p.name for p in tmp_path.iterdir()] == ["c"]
