"""The estimators through sensor faults (serow_lcd.estimation.degraded) on 7 s of the bundled TALOS walk:
IMU gaps bridged by the legs, feet re-anchored after a joint gap, saturated samples down-weighted, LM
non-convergence reported and handled, and nothing changed on a clean log."""
from pathlib import Path

import numpy as np
import pytest

from serow_lcd import faults as F
from serow_lcd.contact import get_source
from serow_lcd.errors import SerowWarning
from serow_lcd.estimation.base import prepare_inputs
from serow_lcd.estimation.ekf import ContactEKF
from serow_lcd.estimation.graph import BatchGraph, FixedLagGraph
from serow_lcd.evaluation.metrics import evaluate

BAG = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"


@pytest.fixture(scope="module")
def walk(robot):
    """4 s to 11 s of the bundled walk (walking from 2 s on); faults go in at 4 s into it."""
    from serow_lcd.io import read_log

    return read_log(BAG, config=robot.config).between(4_000_000_000, 11_000_000_000)


def inputs(robot, log, contact="truth"):
    return prepare_inputs(log, robot, get_source(contact, robot).batch(log))


def ate(traj, log):
    return evaluate(traj, log.mocap).ate_m["initial"]


def test_ekf_clean_log_is_unchanged_by_the_fault_handling(robot, walk):
    inp = inputs(robot, walk)
    new, old = ContactEKF(robot).run(inp), ContactEKF(robot, faults="off").run(inp)
    assert np.array_equal(new.t_ns, old.t_ns)
    assert np.array_equal(new.p_wb, old.p_wb) and np.array_equal(new.cov_diag, old.cov_diag)
    assert new.info["imu_gaps"] == new.info["kin_gaps"] == new.info["imu_saturated"] == 0


def test_ekf_imu_gap_is_bridged_by_the_legs(robot, walk):
    clean = ate(ContactEKF(robot).run(inputs(robot, walk)), walk)
    gap = F.drop(walk, "base_imu", 4.0, 2.0)
    inp = inputs(robot, gap)
    new = ContactEKF(robot).run(inp)
    old = ContactEKF(robot, faults="off").run(inp)
    assert old.info["imu_gaps"] == 0 and ate(old, gap) > 0.1  # the held reading dead-reckons away
    assert ate(new, gap) < max(2.0 * clean, 0.01)
    assert new.info["imu_gaps"] == 1 and new.info["imu_blind_s"] == pytest.approx(2.0 - 0.025, abs=0.01)
    # the estimate lives through the gap: a row per kinematic update (100 Hz), no jump
    t = (new.t_ns - walk.base_imu.t_ns[0]) * 1e-9
    inside = (t > 4.05) & (t < 5.95)
    assert np.count_nonzero(inside) > 150
    assert np.max(np.linalg.norm(np.diff(new.p_wb, axis=0), axis=1)) < 0.02
    # the velocity covariance widened while blind, and shrinks again once the IMU is back
    sd_v = np.sqrt(new.cov_diag[:, 6])
    assert sd_v[inside].max() > 5 * sd_v[t < 3.9].max() and sd_v[t > 6.5].max() < 0.5 * sd_v[inside].max()


def test_ekf_reanchors_the_feet_after_a_joint_gap(robot, walk):
    gap = F.drop(walk, "joint_states", 4.0, 2.0)
    inp = inputs(robot, gap, contact="lcd")
    new = ContactEKF(robot).run(inp)
    old = ContactEKF(robot, faults="off").run(inp)
    t = (new.t_ns - walk.base_imu.t_ns[0]) * 1e-9
    after = (t > 5.99) & (t < 6.2)

    def jump(traj):
        return np.max(np.linalg.norm(np.diff(traj.p_wb[after], axis=0), axis=1))

    assert jump(old) > 0.1  # stale anchors measured: the base is yanked back
    # new anchors: no jump; the velocity and, through their correlation, the dead-reckoned position are
    # corrected over the next updates (1.4 cm in the largest 10 ms step here)
    assert jump(new) < 0.03 and new.info["kin_gaps"] == 1
    assert ate(new, gap) < 0.5 * ate(old, gap)


def test_ekf_saturated_samples_get_process_noise(robot, walk):
    clipped = F.clip_imu(walk, 2 * 9.81)
    n = F.clipped_count(walk, 2 * 9.81)
    assert n >= 5
    inp = inputs(robot, clipped)
    new = ContactEKF(robot).run(inp)
    old = ContactEKF(robot, faults="off").run(inp)
    assert new.info["imu_saturated"] == n
    hit = np.isin(new.t_ns, clipped.base_imu.t_ns[(np.abs(clipped.base_imu.accel) >= 2 * 9.81).any(axis=1)])
    assert np.count_nonzero(hit) == n
    # the velocity variance at every clipped sample is widened against the unflagged run
    assert np.all(new.cov_diag[hit, 6:9].sum(axis=1) > 2 * old.cov_diag[hit, 6:9].sum(axis=1))


def test_graph_imu_gap_gets_a_loose_factor_and_converges(robot, walk):
    gap = F.drop(walk, "base_imu", 4.0, 2.0)
    traj = BatchGraph(robot, covariance=False).run(inputs(robot, gap))
    assert traj.info["lm_converged"] and traj.info["lm_fallback"] is None
    assert traj.info["imu_blind_intervals"] > 90  # 2 s at 50 Hz keyframes, less the held 25 ms
    assert ate(traj, gap) < 0.015


def test_graph_unconverged_lm_is_reported_and_falls_back_to_fixed_lag(robot, walk):
    short = walk.between(walk.base_imu.t_ns[0], walk.base_imu.t_ns[0] + 2_000_000_000)
    inp = inputs(robot, short)
    with pytest.warns(SerowWarning, match="did not converge in 1 iterations"):
        fell = BatchGraph(robot, max_iterations=1, retry_iterations=0, covariance=False).run(inp)
    assert fell.info["lm_converged"] is False and fell.info["lm_fallback"] == "fixed-lag"
    assert len(fell.info["warnings"]) == 1
    online = FixedLagGraph(robot, lag_s=2.0, covariance=False).run(inp)
    assert np.allclose(fell.p_wb, online.p_wb, atol=1e-9)
    with pytest.warns(SerowWarning):
        kept = BatchGraph(robot, max_iterations=1, retry_iterations=0, unconverged="keep", covariance=False).run(inp)
    assert kept.info["lm_fallback"] is None and not np.allclose(kept.p_wb, online.p_wb, atol=1e-6)
    retried = BatchGraph(robot, max_iterations=1, covariance=False).run(inp)  # 100 more iterations
    assert retried.info["lm_converged"] and retried.info["lm_iterations"] > 1 and not retried.info["warnings"]


def test_ekf_keeps_still_feet_anchored_through_a_stall_of_every_stream(robot):
    """Logger stalls: IMU and joints silent together (4 x 0.4 s) while the robot sways on still feet. The feet
    did not move: the EKF keeps their anchors (re-anchoring them left the base dead-reckoning on nothing: 4.7x
    the clean error here, metres on the real iCub log with its stamps as written)."""
    from serow_lcd import faults as F
    from serow_lcd.estimation.synthetic import synthetic_log
    from serow_lcd.pipeline.run import run

    log = synthetic_log(robot, "sway", duration_s=6.0, seed=4)
    stalled = log
    for t0 in (1.0, 2.0, 3.0, 4.0):
        stalled = F.drop(F.drop(stalled, "base_imu", t0, 0.4), "joint_states", t0, 0.4)
    clean = run(log, estimator="ekf", contact="truth", robot=robot, checks=False)
    res = run(stalled, estimator="ekf", contact="truth", robot=robot, checks=False)
    assert res.info["imu_gaps"] == 4 and res.info["kin_gaps"] == 4
    assert res.metrics["ate_m"]["initial"] < 1.5 * clean.metrics["ate_m"]["initial"]
