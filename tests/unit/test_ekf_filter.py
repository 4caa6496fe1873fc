"""Behaviour of the contact-aware EKF on short kinematically consistent synthetic logs."""
import dataclasses

import numpy as np
import pytest

from serow_lcd.contact import get_source
from serow_lcd.contact.base import ContactProbabilities
from serow_lcd.errors import LogError, SerowError
from serow_lcd.estimation.base import (
    ImuSample,
    KinematicsSample,
    get_estimator,
    initial_state,
    iter_samples,
    prepare_inputs,
)
from serow_lcd.estimation.ekf import ContactEKF
from serow_lcd.estimation.models import contact_scale
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.evaluation import evaluate
from serow_lcd.geometry import so3
from serow_lcd.robot import Robot


@pytest.fixture(scope="module")
def logs(robot):
    return {sc: synthetic_log(robot, sc, duration_s=2.5, seed=1) for sc in ("step", "slip")}


def _truth(robot, log):
    return get_source("truth", robot).batch(log)


def _ate(traj, log):
    return evaluate(traj, log.ground_truth, reference_name="ground_truth").ate_m["initial"]


def test_registry_finds_ekf():
    assert get_estimator("ekf") is ContactEKF
    with pytest.raises(SerowError, match="unknown estimator"):
        get_estimator("kalman-9000")


def test_streaming_equals_batch(robot, logs):
    log = logs["step"]
    inputs = prepare_inputs(log, robot, _truth(robot, log))
    traj = ContactEKF(robot).run(inputs)
    ekf = ContactEKF(robot)
    init = ekf.start(inputs)  # as run() starts: initial_state and the gyro reading then (lever arm)
    rows, pending = [], None
    for s in iter_samples(inputs):
        if pending is not None and s.t_ns > pending:
            rows.append(ekf.estimate())
            pending = None
        ekf.step(s)
        if isinstance(s, ImuSample) and s.t_ns >= init.t_ns:
            pending = s.t_ns
    rows.append(ekf.estimate())
    assert len(rows) == len(traj)
    assert np.array_equal([r.t_ns for r in rows], traj.t_ns)
    assert np.allclose([r.p_wb for r in rows], traj.p_wb, atol=1e-12, rtol=0)
    assert np.allclose([so3.R_to_quat_xyzw(r.R_wb) for r in rows], traj.quat_wb, atol=1e-12, rtol=0)
    assert np.allclose([r.v_wb for r in rows], traj.v_wb, atol=1e-12, rtol=0)
    assert np.allclose([r.cov_diag for r in rows], traj.cov_diag, rtol=1e-9, atol=1e-18)


def test_covariance_spd_at_every_step(robot, logs):
    log = logs["slip"]
    inputs = prepare_inputs(log, robot, _truth(robot, log))
    ekf = ContactEKF(robot, check_spd=False)  # check here, independently of the filter's own check
    ekf.initialize(initial_state(inputs, robot))
    n = 0
    for s in iter_samples(inputs):
        ekf.step(s)
        P = ekf.Pc
        assert np.array_equal(P, P.T)
        np.linalg.cholesky(P)
        n += 1
    assert n > 2000 and ekf.counters["reanchors"] == 1


def test_accurate_with_true_contacts_and_contacts_matter(robot, logs):
    """With the true contact state the base error stays at the millimetre level; taking every foot as stable
    (p = 1) with the slip gate off lets the stepping or sliding foot drag the base by centimetres."""
    for sc, log in logs.items():
        good = ContactEKF(robot).run(prepare_inputs(log, robot, _truth(robot, log)))
        blind = ContactEKF(robot, gate=None).run(prepare_inputs(log, robot, None))
        e_good, e_blind = _ate(good, log), _ate(blind, log)
        assert e_good < 0.003, (sc, e_good)
        assert e_blind > 5 * e_good, (sc, e_good, e_blind)
        m = evaluate(good, log.ground_truth)
        assert max(m.orientation_rmse_deg["roll"], m.orientation_rmse_deg["pitch"]) < 0.3


def test_slip_gate_catches_a_foot_the_source_calls_stable(robot, logs):
    """Every p = 1 (the source misses the swing or the slip): the slip gate sees the foot move in the world,
    re-anchors it, and keeps the base within a fraction of the ungated error; with true contacts it stays
    quiet (no re-anchor of a foot that does not move)."""
    for sc, log in logs.items():
        blind = prepare_inputs(log, robot, None)
        off = ContactEKF(robot, gate=None)
        on = ContactEKF(robot)
        e_off, e_on = _ate(off.run(blind), log), _ate(on.run(blind), log)
        assert on.counters["gated"] > 5 and off.counters["gated"] == 0, sc
        assert e_on < 0.5 * e_off, (sc, e_on, e_off)
        quiet = ContactEKF(robot)
        quiet.run(prepare_inputs(log, robot, _truth(robot, log)))
        assert quiet.counters["gated"] <= 2, (sc, quiet.counters)


def test_biases_are_estimated(robot, logs):
    log = logs["step"]
    traj = ContactEKF(robot).run(prepare_inputs(log, robot, _truth(robot, log)))
    b_true = np.array([0.002, -0.001, 0.0015])  # synthetic_log's gyro bias
    # roll and pitch rates are observable through gravity and the feet: their bias error shrinks
    assert np.linalg.norm(traj.b_g[-1, :2] - b_true[:2]) < 0.5 * np.linalg.norm(b_true[:2])


def test_probability_scale_changes_the_estimate(robot, logs):
    """Unlike a velocity average of the feet (SEROW), scaling every p from 1 to 0.03 changes the estimate:
    the feet's information is proportional to p."""
    log = logs["slip"]
    p = _truth(robot, log)
    low = ContactProbabilities(dict(p.t_ns), {k: np.maximum(v * 0.03, 0.0) for k, v in p.p_stable.items()}, "x")
    a = ContactEKF(robot).run(prepare_inputs(log, robot, p))
    b = ContactEKF(robot).run(prepare_inputs(log, robot, low))
    assert np.abs(a.p_wb - b.p_wb).max() > 5e-4
    assert b.cov_diag[-1, 3:6].sum() > 2 * a.cov_diag[-1, 3:6].sum()


def test_binary_equals_prob_for_hard_probabilities_and_differs_for_soft(robot, logs):
    log = logs["slip"]
    p = _truth(robot, log)
    inp = prepare_inputs(log, robot, p)
    a = ContactEKF(robot, weighting="prob").run(inp)
    b = ContactEKF(robot, weighting="binary").run(inp)
    assert np.allclose(a.p_wb, b.p_wb, atol=1e-12)
    soft = ContactProbabilities(dict(p.t_ns), {k: 0.2 + 0.6 * v for k, v in p.p_stable.items()}, "soft")
    inp = prepare_inputs(log, robot, soft)
    a = ContactEKF(robot, weighting="prob").run(inp)
    b = ContactEKF(robot, weighting="binary").run(inp)
    assert np.abs(a.p_wb - b.p_wb).max() > 1e-4
    assert contact_scale(0.3, "binary") == 1e-3 and contact_scale(0.3, "prob") == 0.3
    assert contact_scale(0.6, "binary") == 1.0 and contact_scale(0.0, "prob") == 1e-3


def test_rejects_non_finite_inputs(robot, logs):
    log = logs["step"]
    inputs = prepare_inputs(log, robot, _truth(robot, log))
    ekf = ContactEKF(robot)
    ekf.initialize(initial_state(inputs, robot))
    samples = iter_samples(inputs)
    for _ in range(20):
        ekf.step(next(samples))
    before = ekf.nominal(), ekf.covariance
    t = ekf.t + 2_000_000
    with pytest.raises(LogError, match="base_imu sample .* not finite"):
        ekf.step(ImuSample(t, np.array([0.0, np.nan, 0.0]), np.array([0.0, 0.0, 9.81])))
    q = inputs.q_j[0].copy()
    q[3] = np.inf
    with pytest.raises(LogError, match="joints sample .* not finite"):
        ekf.step(KinematicsSample(t, q, {"left": 1.0, "right": 1.0}))
    with pytest.raises(LogError, match="contact probability of foot 'left'"):
        ekf.step(KinematicsSample(t, inputs.q_j[0], {"left": float("nan"), "right": 1.0}))
    after = ekf.nominal(), ekf.covariance
    assert np.array_equal(before[1], after[1])
    for k in ("R", "p", "v", "bg", "ba"):
        assert np.array_equal(before[0][k], after[0][k])
    # batch: the log is checked before anything runs, naming the stream, field and first bad sample
    imu = dataclasses.replace(log.base_imu, accel=log.base_imu.accel.copy())
    imu.accel[100, 2] = np.nan
    bad = dataclasses.replace(log, base_imu=imu)
    with pytest.raises(LogError, match=r"base_imu field 'accel' has non-finite values \(first at sample 100"):
        prepare_inputs(bad, robot, None)
    js = dataclasses.replace(log.joints, q=log.joints.q.copy())
    js.q[7, 0] = np.inf
    with pytest.raises(LogError, match="joints field 'q'"):
        prepare_inputs(dataclasses.replace(log, joints=js), robot, None)


def test_standing_start_without_mocap(robot):
    log = synthetic_log(robot, "sway", duration_s=1.5, seed=2)
    log.mocap = None
    inputs = prepare_inputs(log, robot, _truth(robot, log))
    init = initial_state(inputs, robot)
    assert init.source == "standing"
    traj = ContactEKF(robot).run(inputs)
    assert traj.info["init"] == "standing"
    gt_R = so3.quat_xyzw_to_R(log.ground_truth.quat_wb[0])
    d = so3.rpy(traj.R_wb()[0]) - so3.rpy(gt_R)
    assert np.all(np.abs(np.degrees(d[:2])) < 0.5)  # roll and pitch from gravity
    m = evaluate(traj, log.ground_truth)  # evaluated after the shared initial pose
    assert m.ate_m["initial"] < 0.005


def test_second_robot_icub():
    icub = Robot("icub")
    log = synthetic_log(icub, "step", duration_s=2.0, seed=3)
    traj = ContactEKF(icub).run(prepare_inputs(log, icub, _truth(icub, log)))
    blind = ContactEKF(icub, gate=None).run(prepare_inputs(log, icub, None))
    assert _ate(traj, log) < 0.003 and _ate(blind, log) > 3 * _ate(traj, log)
    assert traj.info["reanchors"] == 1


def test_kinematic_update_rate_option(robot, logs):
    log = logs["step"]
    inputs = prepare_inputs(log, robot, _truth(robot, log))
    traj = ContactEKF(robot, kin_update_hz=100.0).run(inputs)
    n = traj.info["kin_updates"]
    assert abs(n - 100 * log.duration_s) <= 2 and traj.info["kin_skipped"] > 3 * n
    assert _ate(traj, log) < 0.004
    with pytest.raises(SerowError, match="kin_update_hz must be positive"):
        ContactEKF(robot, kin_update_hz=0.0)


@pytest.mark.parametrize("name,opts", [("ekf", {"slip_gaet": 0.5}), ("graph", {"lagg": 2.0}),
                                       ("graph-fixed-lag", {"rate": 50.0}), ("gtsam-inekf", {"gate": 0.9})])
def test_estimators_reject_unknown_options(robot, name, opts):
    from serow_lcd.errors import ConfigError

    with pytest.raises(ConfigError, match=f"unknown option.*{next(iter(opts))}.*known: "):
        get_estimator(name)(robot, **opts)


def test_contact_sources_reject_unknown_options(robot):
    from serow_lcd.contact import get_source
    from serow_lcd.errors import ConfigError

    for name, opts in (("schmitt", {"lo_n": 3.0}), ("threshold", {"treshold_n": 1.0}), ("lcd", {"debias": False}),
                       ("fcm", {"fuzzyness": 1.5}), ("truth", {"x": 1})):
        with pytest.raises(ConfigError, match=f"'{name}': unknown option"):
            get_source(name, robot, **opts)


def test_process_noise_is_the_contact_random_walk_bit_for_bit(robot):
    """The process-noise diagonal (cached on dt and the weights, the feet's rows as the stable walk over w):
    every foot's rows are exactly contact_random_walk_var at its weight, the base rows the IMU densities."""
    from serow_lcd.estimation.models import contact_random_walk_var

    ekf = ContactEKF(robot)
    nz, rng = ekf.noise, np.random.default_rng(3)
    for dt in rng.uniform(1e-4, 1e-2, 50):
        for _ in range(3):  # new weights, then the same weights again (cached)
            ekf.w = {f: float(w) for f, w in zip(ekf.feet, rng.uniform(1e-3, 1.0, len(ekf.feet)))}
            for _ in range(2):
                qd = ekf._process_noise(dt)
                assert np.array_equal(qd[0:3], np.full(3, nz.gyro_noise_rad_s_sqrt_hz ** 2 * dt))
                assert np.array_equal(qd[12:15], np.full(3, nz.accel_bias_rw_m_s3_sqrt_hz ** 2 * dt))
                for f in ekf.feet:
                    o = ekf.off[f]
                    var_p, var_r = contact_random_walk_var(nz, dt, ekf.w[f])
                    assert np.array_equal(qd[o:o + 3], np.full(3, var_p))
                    if ekf.flat[f]:
                        assert np.array_equal(qd[o + 3:o + 6], np.full(3, var_r))
