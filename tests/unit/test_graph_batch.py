"""The batch factor graph (``--estimator graph``) on short synthetic logs: it recovers the trajectory, the
contact probability changes the estimate, and the robust kernel down-weights a slip the contact source
misses."""
import numpy as np
import pytest

from serow_lcd.errors import ConfigError
from serow_lcd.estimation.base import get_estimator, initial_state, prepare_inputs
from serow_lcd.estimation.graph import (
    BatchGraph,
    FixedLagGraph,
    kinematic_covariance_gtsam,
)
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.geometry import so3

gtsam = pytest.importorskip("gtsam")


@pytest.fixture(scope="module")
def sway(robot):
    return synthetic_log(robot, "sway", duration_s=2.0, seed=0)


@pytest.fixture(scope="module")
def slip(robot):
    return synthetic_log(robot, "slip", duration_s=3.0, seed=0)


def pos_err(traj, log):
    gt = log.ground_truth
    i = np.searchsorted(gt.t_ns, traj.t_ns)
    assert np.array_equal(gt.t_ns[i], traj.t_ns)  # keyframes sit on joint (= ground-truth) stamps
    return traj.p_wb - gt.p_wb[i], i


def test_registry_resolves_graph_back_ends():
    assert get_estimator("graph") is BatchGraph
    assert get_estimator("graph-fixed-lag") is FixedLagGraph


def test_batch_recovers_sway(robot, sway):
    inp = prepare_inputs(sway, robot, None)
    traj = BatchGraph(robot).run(inp)
    assert len(traj) == 101  # 2 s of keyframes at 50 Hz, both ends
    assert np.allclose(np.diff(traj.t_ns), 20_000_000)
    e, i = pos_err(traj, sway)
    rmse = np.sqrt((e ** 2).mean(axis=0))
    assert np.all(rmse < 2.5e-3), rmse
    gt = sway.ground_truth
    R_e, R_g = traj.R_wb(), so3.quats_xyzw_to_Rs(gt.quat_wb[i])
    ang = np.degrees([np.linalg.norm(so3.log(a.T @ b)) for a, b in zip(R_g, R_e)])
    assert ang.max() < 0.3
    assert np.sqrt(((traj.v_wb - gt.v_wb[i]) ** 2).mean()) < 0.02
    # the covariance diagonal (per-keyframe marginals) is positive
    assert traj.cov_diag.shape == (101, 15) and np.all(traj.cov_diag > 0)
    assert traj.info["lm_iterations"] >= 1 and traj.info["error_final"] <= traj.info["error_seed"]


def test_keyframe_rate_option(robot, sway):
    inp = prepare_inputs(sway, robot, None)
    traj = BatchGraph(robot, rate_hz=25.0, covariance=False).run(inp)
    assert len(traj) == 51 and np.allclose(np.diff(traj.t_ns), 40_000_000)
    with pytest.raises(ConfigError):
        BatchGraph(robot, rate_hz=0.0).run(inp)


def test_kinematic_covariance_matches_pose3_local_coordinates():
    rng = np.random.default_rng(3)
    R = so3.exp(rng.normal(size=3))
    p = rng.normal(size=3)
    T = gtsam.Pose3(gtsam.Rot3(R), p)
    # the linear map from the models' [dp; theta] to gtsam's Pose3 local coordinates, by finite differences
    h = 1e-6
    A = np.empty((6, 6))
    for j in range(6):
        d = np.zeros(6)
        d[j] = h
        T2 = gtsam.Pose3(gtsam.Rot3(R @ so3.exp(d[3:])), p + d[:3])
        A[:, j] = T.localCoordinates(T2) / h
    L = rng.normal(size=(6, 6))
    Sigma = L @ L.T + np.eye(6) * 1e-3
    assert np.allclose(kinematic_covariance_gtsam(Sigma, R), A @ Sigma @ A.T, atol=1e-5 * np.abs(Sigma).max())


def test_kinematic_factors_built_from_all_keyframes_at_once(robot, sway):
    """The per-keyframe arrays of the kinematic factors match the per-frame model: the covariance stacked over
    keyframes and feet equals the one of each frame, and the square-root information whitens like gtsam's own
    ``Gaussian.Covariance`` of it."""
    est = FixedLagGraph(robot)
    m = est.model
    inputs = prepare_inputs(sway, robot, None)
    m.prepare(inputs, initial_state(inputs, robot))
    K = len(m.kf.t_ns)
    rng = np.random.default_rng(1)
    for k in (0, K // 2, K - 1):
        for i, f in enumerate(m.feet):
            meas = m.frame(k).feet[f]
            assert np.allclose(m.kin_R_if[k, i], meas.R_if) and np.allclose(m.kin_p_if[k, i], meas.p_if)
            cov = kinematic_covariance_gtsam(meas.Sigma, meas.R_if)
            ref = gtsam.noiseModel.Gaussian.Covariance(cov)
            ours = gtsam.noiseModel.Gaussian.SqrtInformation(m.kin_sqrt_info[k, i], False)
            e = rng.normal(size=6)
            assert np.allclose(ours.whiten(e), ref.whiten(e), rtol=1e-9, atol=0)
            assert np.allclose(m.kin_sqrt_info[k, i].T @ m.kin_sqrt_info[k, i], np.linalg.inv(cov), rtol=1e-9)


def test_probability_scaling_changes_the_estimate(robot, slip):
    moving = robot.feet[-1]
    base = prepare_inputs(slip, robot, None)  # every p = 1: the slip goes unnoticed
    est = BatchGraph(robot, robust="none", covariance=False)
    e_blind, _ = pos_err(est.run(base), slip)
    # the truth of the slip window (label 2) as P(stable) = 0 on the sliding foot
    lab = slip.labels[moving].label
    told = prepare_inputs(slip, robot, None)
    told.p_stable[moving] = np.where(lab == 0, 1.0, 0.0)
    traj_told = est.run(told)
    e_told, _ = pos_err(traj_told, slip)
    assert np.abs(e_told[:, 0]).max() < 0.5 * np.abs(e_blind[:, 0]).max()
    # every probability scaled by 0.03 (the SEROW test): the estimate must change
    scaled = prepare_inputs(slip, robot, None)
    scaled.p_stable = {f: 0.03 * v for f, v in told.p_stable.items()}
    traj_scaled = est.run(scaled)
    assert np.abs(traj_scaled.p_wb - traj_told.p_wb).max() > 1e-4
    # a middling probability on the slipping foot: prob weighting (w = 0.3) and binary (w = p_min) differ
    mid = prepare_inputs(slip, robot, None)
    mid.p_stable[moving] = np.where(lab == 0, 1.0, 0.3)
    t_prob = BatchGraph(robot, weighting="prob", robust="none", covariance=False).run(mid)
    t_bin = BatchGraph(robot, weighting="binary", robust="none", covariance=False).run(mid)
    assert np.abs(t_prob.p_wb - t_bin.p_wb).max() > 1e-3


def test_robust_kernel_downweights_an_unnoticed_slip(robot, slip):
    inp = prepare_inputs(slip, robot, None)  # p = 1 throughout, the foot slides 6 cm
    final = {}
    for kernel, k in (("none", None), ("huber", None), ("cauchy", 1.0)):
        traj = BatchGraph(robot, robust=kernel, robust_k=k, covariance=False).run(inp)
        e, _ = pos_err(traj, slip)
        final[kernel] = float(np.abs(e[-1, 0]))
    assert final["none"] > 0.015  # without a kernel the slip drags the base by centimetres
    assert final["huber"] < 0.9 * final["none"]
    assert final["cauchy"] < 0.5 * final["none"]


def test_bad_options(robot):
    with pytest.raises(ConfigError):
        BatchGraph(robot, robust="tukey")
    with pytest.raises(ConfigError):
        BatchGraph(robot, weighting="soft")
    with pytest.raises(ConfigError):
        BatchGraph(robot, robust="huber", robust_k=-1.0)


def test_interval_weights_and_swing_cut(robot, slip):
    from serow_lcd.estimation.base import initial_state
    from serow_lcd.estimation.preintegration import select_keyframes

    moving = robot.feet[-1]
    inp = prepare_inputs(slip, robot, None)
    p = np.ones(len(inp.t_kin_ns))
    p[12] = 0.0           # one sample at p = 0 inside the interval (10, 20]
    p[41:51] = 0.0        # a whole interval (40, 50] at p = 0
    inp.p_stable[moving] = p
    t0 = int(inp.t_kin_ns[0])
    kf = select_keyframes(inp, t0, 50.0, "prob", 1e-3)
    assert list(kf.kin_idx[:6]) == [0, 10, 20, 30, 40, 50]
    w = kf.weight[moving]
    # the interval's random walk sums the per-sample ones: harmonic mean of the weights
    assert w[2] == pytest.approx(10.0 / (9.0 + 1000.0))
    assert w[1] == 1.0 and w[5] == pytest.approx(1e-3)
    assert np.all(kf.weight[robot.feet[0]] == 1.0)
    kb = select_keyframes(inp, t0, 50.0, "binary", 1e-3)
    assert kb.weight[moving][2] == pytest.approx(10.0 / (9.0 + 1000.0))
    # an interval entirely at the weight floor (foot lifted or sliding) gets no contact factor at all
    est = BatchGraph(robot, covariance=False)
    m = est.model
    m.prepare(inp, initial_state(inp, robot))
    _, _, nav, bias = m.initial_factors()
    n_contact = []
    for k in (2, 5):
        g, _ = m.step_factors(k, nav, bias)
        n_contact.append(sum(type(g.at(i)).__name__ == "BetweenFactorPose3" for i in range(g.size())))
    # kinematic factors (one per foot) plus contact factors (one per foot unless cut)
    assert n_contact == [4, 3]


def test_seed_with_several_keyframes_per_update_reaches_the_same_solution(robot, slip):
    """The batch's seed pass updated every 5 keyframes (default) and every keyframe: LM ends at the same
    optimum; the covariance is computed every ``covariance_every`` keyframes and held in between."""
    inp = prepare_inputs(slip, robot, None)
    fast = BatchGraph(robot, lm_relative_tol=1e-8).run(inp)
    slow = BatchGraph(robot, lm_relative_tol=1e-8, seed_update_every=1, covariance_every=1).run(inp)
    assert fast.info["lm_converged"] and slow.info["lm_converged"]
    assert np.abs(fast.p_wb - slow.p_wb).max() < 1e-4
    assert abs(fast.info["error_final"] - slow.info["error_final"]) < 1e-3 * slow.info["error_final"]
    # marginals from one factorisation: at the computed keyframes the same, held over the next four (the
    # bias columns as they are; the base pose and velocity through each keyframe's IMU mount)
    K = len(fast)
    done = np.r_[np.arange(0, K, 5), K - 1]
    assert np.allclose(fast.cov_diag[done], slow.cov_diag[done], rtol=1e-3)
    assert np.array_equal(fast.cov_diag[1:5, 9:], np.repeat(fast.cov_diag[:1, 9:], 4, axis=0))
    assert not np.allclose(slow.cov_diag[1, 9:], slow.cov_diag[0, 9:], rtol=1e-4, atol=0)
    assert {"seed_cpu_s", "lm_cpu_s", "marginals_cpu_s"} <= set(fast.info)
    for bad in (dict(seed_update_every=0), dict(covariance_every=2.5)):
        with pytest.raises(ConfigError, match="positive integer"):
            BatchGraph(robot, **bad)
