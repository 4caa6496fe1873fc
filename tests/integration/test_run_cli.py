"""``serow-lcd run`` end to end on a short synthetic log written as a bag."""
import json

import numpy as np
import pytest

from serow_lcd.cli import main
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.io import write_log
from serow_lcd.io.trajectory import read_trajectory_bag, read_tum
from serow_lcd.pipeline.common import load_robot


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    robot = load_robot("talos")
    log = synthetic_log(robot, "slip", duration_s=2.0, seed=4)
    path = tmp_path_factory.mktemp("logs") / "slip.bag"
    write_log(log, path)
    return path


def test_run_writes_every_output_and_metrics_match_evo(bag, tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", str(bag), "--estimator", "ekf", "--contact", "truth", "--out", str(out)])
    printed = capsys.readouterr().out
    assert rc == 0
    assert "ATE initial [m] (position + yaw over the first 1 s)" in printed and "real-time factor" in printed
    assert "x / y / z RMSE [m]" in printed and "RPE 1 s / 1 m [m]" in printed
    assert "against mocap" in printed and "against ground truth" in printed
    for name in ("trajectory.tum", "trajectory.bag", "covariance.csv", "metrics.json", "run.json"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    for key in ("position_rmse_m", "orientation_rmse_deg", "ate_m", "rpe_1s_m", "distance_m", "drift_pct",
                "realtime_factor"):
        assert key in m
    assert set(m["position_rmse_m"]) == {"x", "y", "z"} and set(m["orientation_rmse_deg"]) == {"roll", "pitch", "yaw"}
    assert set(m["ate_m"]) == {"initial", "4dof", "se3"} and m["realtime_factor"] > 0
    assert m["ate_m"]["initial"] < 0.005 and m["contact"] == "truth" and set(m["rpe_m"]) == {"1s", "1m"}
    # scored against the mocap and, beside it, the exact ground truth
    gt = m["against_ground_truth"]
    assert m["reference"] == "mocap" and gt["reference"] == "ground_truth" and gt["n_poses"] > m["n_poses"]
    assert f"{len(read_tum(out / 'trajectory.tum')[0])} estimated poses" in printed
    assert f"scored at {m['n_poses']} mocap poses" in printed
    # the TUM file is what evo reads; evo's APE after SE(3) alignment gives the same ATE against the mocap
    from evo.core import metrics as em
    from evo.core import sync
    from evo.tools import file_interface

    from serow_lcd.io import read_log

    est = file_interface.read_tum_trajectory_file(str(out / "trajectory.tum"))
    log = read_log(bag)
    ref_path = tmp_path / "mocap.tum"
    from serow_lcd.io.trajectory import write_tum

    write_tum(ref_path, log.mocap.t_ns, log.mocap.p_wb, log.mocap.quat_wb)
    ref = file_interface.read_tum_trajectory_file(str(ref_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.001)
    est.align(ref)
    ape = em.APE(em.PoseRelation.translation_part)
    ape.process_data((ref, est))
    assert m["ate_m"]["se3"] == pytest.approx(ape.get_statistic(em.StatisticsType.rmse), rel=1e-3)
    # the bag and the TUM file hold the same trajectory; the covariance has one row per pose
    t, p, q = read_tum(out / "trajectory.tum")
    tb, pb, qb = read_trajectory_bag(out / "trajectory.bag")
    assert np.array_equal(t, tb) and np.allclose(p, pb, atol=1e-8) and np.allclose(q, qb, atol=1e-8)
    header = (out / "covariance.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["t_ns", "var_theta_x_rad2"] and "var_v_z_m2_per_s2" in header
    cov = np.loadtxt(out / "covariance.csv", delimiter=",", skiprows=1)
    assert cov.shape == (len(t), 16) and np.array_equal(cov[:, 0].astype(np.int64), t)
    assert np.all(cov[:, 1:] > 0)


def test_contact_source_and_weighting_change_the_result(bag, tmp_path, capsys):
    res = {}
    for contact, weighting in (("truth", "prob"), ("threshold", "prob"), ("threshold", "binary")):
        out = tmp_path / f"{contact}-{weighting}"
        assert main(["run", str(bag), "--contact", contact, "--weighting", weighting, "--slip-gate", "off",
                     "--out", str(out)]) == 0
        res[contact, weighting] = json.loads((out / "metrics.json").read_text())["ate_m"]["initial"]
    capsys.readouterr()
    # a force threshold cannot see the slip (the foot stays loaded): without the slip gate truth is better
    assert res["truth", "prob"] < res["threshold", "prob"]


def test_bad_input_is_one_line_error(tmp_path, capsys):
    rc = main(["run", str(tmp_path / "missing.bag"), "--contact", "truth"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and "missing.bag" in err and len(err.strip().splitlines()) == 1


def test_slip_gate_flag(bag, tmp_path, capsys):
    """``--slip-gate off`` is the filter without the gate: on the synthetic slip, with a threshold source
    that calls the loaded sliding foot stable, the gate (default) lowers the error; a bad level is a
    one-line error."""
    ate = {}
    for flag in ("0.999", "off"):
        out = tmp_path / flag
        assert main(["run", str(bag), "--contact", "threshold", "--slip-gate", flag, "--out", str(out)]) == 0
        ate[flag] = json.loads((out / "metrics.json").read_text())["ate_m"]["initial"]
    capsys.readouterr()
    assert ate["0.999"] < ate["off"]
    for bad in (["--slip-gate", "1.5"], ["--slip-gate", "x"], ["--slip-gate", "off", "--estimator", "graph"]):
        rc = main(["run", str(bag), "--contact", "truth", *bad])
        err = capsys.readouterr().err
        assert rc == 2 and err.startswith("error: ") and "--slip-gate" in err and len(err.strip().splitlines()) == 1


def test_time_offset_flag(bag, tmp_path, capsys):
    """``--time-offset joint_states=SECONDS`` moves that stream's stamps back before estimation and is recorded in
    run.json; a malformed one or an unknown stream is a one-line error."""
    out = tmp_path / "offset"
    assert main(["run", str(bag), "--contact", "truth", "--time-offset", "joint_states=0.004", "--out", str(out)]) == 0
    assert "time offsets compensated: joint_states +4.0 ms" in capsys.readouterr().out
    assert json.loads((out / "run.json").read_text())["time_offsets_s"] == {"joint_states": 0.004}
    for bad, what in ((["--time-offset", "joint_states:0.03"], "--time-offset"),
                      (["--time-offset", "wheels=0.03"], "no stream 'wheels'")):
        rc = main(["run", str(bag), "--contact", "truth", *bad])
        err = capsys.readouterr().err
        assert rc == 2 and err.startswith("error: ") and what in err and len(err.strip().splitlines()) == 1
