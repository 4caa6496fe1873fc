"""serow_lcd.evaluation.metrics against evo and against cases with known answers."""
import numpy as np
import pytest

from serow_lcd.errors import SerowError
from serow_lcd.geometry import so3
from serow_lcd.evaluation import associate, evaluate, umeyama_se3
from serow_lcd.log import PoseStream


def _ref(n=600, rate=100.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    p = np.stack([0.4 * t, 0.1 * np.sin(2 * t), 0.9 + 0.02 * np.cos(5 * t)], axis=1)
    R = [so3.exp([0.05 * np.sin(3 * ti), 0.04 * np.cos(2 * ti), 0.3 * ti]) for ti in t]
    q = np.array([so3.R_to_quat_xyzw(r) for r in R])
    return PoseStream(t_ns=(1_000_000_000 + t * 1e9).astype(np.int64), p_wb=p, quat_wb=q), rng


def _perturbed(ref, rng, offset=True):
    """An estimate: the reference drifting and noisy, seen from another initial pose."""
    n = len(ref)
    t = ref.t_s - ref.t_s[0]
    R_ref = so3.quats_xyzw_to_Rs(ref.quat_wb)
    drift_p = np.stack([0.01 * t, -0.005 * t ** 1.5, 0.002 * t], axis=1) + rng.normal(0, 0.002, (n, 3))
    drift_R = [so3.exp([0.002 * ti, -0.003 * ti, 0.01 * ti] + rng.normal(0, 0.001, 3)) for ti in t]
    R_e = np.array([r @ d for r, d in zip(R_ref, drift_R)])
    p_e = ref.p_wb + drift_p
    if offset:
        Ro, to = so3.exp([0.1, -0.2, 0.7]), np.array([1.0, -2.0, 0.5])
        R_e = Ro[None] @ R_e
        p_e = p_e @ Ro.T + to
    return PoseStream(t_ns=ref.t_ns.copy(), p_wb=p_e, quat_wb=so3.Rs_to_quats_xyzw(R_e))


def _evo(s):
    from evo.core.trajectory import PoseTrajectory3D

    return PoseTrajectory3D(positions_xyz=s.p_wb.copy(), orientations_quat_wxyz=s.quat_wb[:, [3, 0, 1, 2]].copy(),
                            timestamps=s.t_s.copy())


def test_metrics_match_evo():
    import copy

    from evo.core import metrics as em

    ref, rng = _ref()
    est = _perturbed(ref, rng)
    m = evaluate(est, ref, realtime_factor=12.5)
    r_evo, e_evo = _evo(ref), _evo(est)
    # ATE after the initial-pose alignment (evo: align_origin)
    e0 = copy.deepcopy(e_evo)
    e0.align_origin(r_evo)
    ape = em.APE(em.PoseRelation.translation_part)
    ape.process_data((r_evo, e0))
    assert m.ate_m["initial"] == pytest.approx(ape.get_statistic(em.StatisticsType.rmse), rel=1e-9)
    # per-axis RMSE from the same aligned positions
    err = e0.positions_xyz - r_evo.positions_xyz
    for k, ax in enumerate("xyz"):
        assert m.position_rmse_m[ax] == pytest.approx(np.sqrt(np.mean(err[:, k] ** 2)), rel=1e-9)
    # ATE after SE(3) Umeyama alignment
    e1 = copy.deepcopy(e_evo)
    e1.align(r_evo, correct_scale=False)
    ape = em.APE(em.PoseRelation.translation_part)
    ape.process_data((r_evo, e1))
    assert m.ate_m["se3"] == pytest.approx(ape.get_statistic(em.StatisticsType.rmse), rel=1e-6)
    # RPE over 1 s = 100 frames, all pairs
    rpe = em.RPE(em.PoseRelation.translation_part, delta=100, delta_unit=em.Unit.frames, all_pairs=True)
    rpe.process_data((r_evo, e_evo))
    assert m.rpe_1s_m == pytest.approx(rpe.get_statistic(em.StatisticsType.rmse), rel=1e-9)
    # distance: evo's path length of the reference taken every 0.1 s
    sub = _evo(PoseStream(t_ns=ref.t_ns[::10], p_wb=ref.p_wb[::10], quat_wb=ref.quat_wb[::10]))
    last = ref.p_wb[-1] - ref.p_wb[::10][-1]
    assert m.distance_m == pytest.approx(sub.path_length + np.linalg.norm(last), rel=1e-9)
    assert m.drift_pct == pytest.approx(100 * np.linalg.norm(err[-1]) / m.distance_m, rel=1e-9)
    assert m.realtime_factor == 12.5
    # orientation: the rotation-angle APE bounds the per-angle errors
    ape = em.APE(em.PoseRelation.rotation_angle_deg)
    ape.process_data((r_evo, e0))
    rmse_angle = ape.get_statistic(em.StatisticsType.rmse)
    o = m.orientation_rmse_deg
    assert max(o.values()) <= rmse_angle * 1.01 and np.sqrt(sum(v ** 2 for v in o.values())) >= 0.5 * rmse_angle


def test_known_answers():
    ref, _ = _ref(seed=1)
    # identical trajectory seen from another frame: every error is zero after the initial alignment
    Ro, to = so3.exp([0.3, 0.2, -1.0]), np.array([5.0, 1.0, -1.0])
    R = Ro[None] @ so3.quats_xyzw_to_Rs(ref.quat_wb)
    same = PoseStream(t_ns=ref.t_ns, p_wb=ref.p_wb @ Ro.T + to, quat_wb=so3.Rs_to_quats_xyzw(R))
    m = evaluate(same, ref)
    assert m.ate_m["initial"] < 1e-9 and m.ate_m["se3"] < 1e-9 and m.rpe_1s_m < 1e-9
    assert max(m.orientation_rmse_deg.values()) < 1e-6
    # a constant yaw error of 2 degrees after the first pose
    R_ref = so3.quats_xyzw_to_Rs(ref.quat_wb)
    R_e = R_ref.copy()
    R_e[1:] = so3.exp([0, 0, np.radians(2.0)])[None] @ R_ref[1:]
    m = evaluate(PoseStream(t_ns=ref.t_ns, p_wb=ref.p_wb, quat_wb=so3.Rs_to_quats_xyzw(R_e)), ref)
    assert m.orientation_rmse_deg["yaw"] == pytest.approx(2.0 * np.sqrt((len(ref) - 1) / len(ref)), rel=1e-6)
    assert m.orientation_rmse_deg["roll"] < 1e-6
    # a constant position offset after the first pose: 3 cm in z
    p = ref.p_wb.copy()
    p[1:, 2] += 0.03
    m = evaluate(PoseStream(t_ns=ref.t_ns, p_wb=p, quat_wb=ref.quat_wb), ref)
    assert m.position_rmse_m["z"] == pytest.approx(0.03 * np.sqrt((len(ref) - 1) / len(ref)))
    assert m.position_rmse_m["x"] == 0.0 and m.ate_m["se3"] < 0.002


def test_umeyama_recovers_a_rigid_motion():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(50, 3))
    R, t = so3.exp([0.4, -1.0, 2.0]), np.array([1.0, 2.0, 3.0])
    R2, t2 = umeyama_se3(src, src @ R.T + t)
    assert np.allclose(R2, R) and np.allclose(t2, t)


def test_association_and_errors():
    te = np.array([0, 2, 4, 6, 8, 10]) * 1_000_000
    tr = np.array([1, 4, 9, 30]) * 1_000_000
    ie, ir = associate(te, tr, max_dt_s=0.0015)
    assert ie.tolist() == [0, 2, 4] and ir.tolist() == [0, 1, 2]
    ref, _ = _ref(n=10)
    far = PoseStream(t_ns=ref.t_ns + 10**9, p_wb=ref.p_wb, quat_wb=ref.quat_wb)
    with pytest.raises(SerowError, match="fewer than 2 estimate poses"):
        evaluate(far, ref)
    bad = PoseStream(t_ns=ref.t_ns, p_wb=ref.p_wb.copy(), quat_wb=ref.quat_wb)
    bad.p_wb[3, 0] = np.nan
    with pytest.raises(SerowError, match="estimate position has non-finite"):
        evaluate(bad, ref)
