"""serow_lcd.evaluation.metrics against evo and against cases with known answers."""
import copy

import numpy as np
import pytest

from serow_lcd.errors import ConfigError, SerowError
from serow_lcd.evaluation import associate, evaluate, umeyama_se3
from serow_lcd.evaluation.metrics import (
    Delta,
    error_series,
    initial_alignment,
    parse_delta,
    path_distances,
    rpe_pairs,
    umeyama_4dof,
)
from serow_lcd.geometry import so3
from serow_lcd.log import PoseStream


def _ref(n=600, rate=100.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    p = np.stack([0.4 * t, 0.1 * np.sin(2 * t), 0.9 + 0.02 * np.cos(5 * t)], axis=1)
    R = [so3.exp([0.05 * np.sin(3 * ti), 0.04 * np.cos(2 * ti), 0.3 * ti]) for ti in t]
    q = np.array([so3.R_to_quat_xyzw(r) for r in R])
    return PoseStream(t_ns=(1_000_000_000 + t * 1e9).astype(np.int64), p_wb=p, quat_wb=q), rng


def _moved(s, Ro, to):
    """The trajectory ``s`` seen from another world frame: ``p' = Ro p + to``, ``R' = Ro R``."""
    R = Ro[None] @ so3.quats_xyzw_to_Rs(s.quat_wb)
    return PoseStream(t_ns=s.t_ns.copy(), p_wb=s.p_wb @ Ro.T + to, quat_wb=so3.Rs_to_quats_xyzw(R))


def _perturbed(ref, rng, offset=(0.1, -0.2, 0.7)):
    """An estimate: the reference drifting and noisy (exact at the first pose), seen from another world frame
    (rotation vector ``offset``)."""
    n = len(ref)
    t = ref.t_s - ref.t_s[0]
    R_ref = so3.quats_xyzw_to_Rs(ref.quat_wb)
    drift_p = np.stack([0.01 * t, -0.005 * t ** 1.5, 0.002 * t], axis=1) + rng.normal(0, 0.002, (n, 3)) * (t > 0)[:, None]
    drift_R = [so3.exp([0.002 * ti, -0.003 * ti, 0.01 * ti] + rng.normal(0, 0.001, 3) * (ti > 0)) for ti in t]
    est = PoseStream(t_ns=ref.t_ns.copy(), p_wb=ref.p_wb + drift_p,
                     quat_wb=so3.Rs_to_quats_xyzw(np.array([r @ d for r, d in zip(R_ref, drift_R)])))
    return _moved(est, so3.exp(offset), np.array([1.0, -2.0, 0.5]))


def _evo(s):
    from evo.core.trajectory import PoseTrajectory3D

    return PoseTrajectory3D(positions_xyz=s.p_wb.copy(), orientations_quat_wxyz=s.quat_wb[:, [3, 0, 1, 2]].copy(),
                            timestamps=s.t_s.copy())


def _evo_ape(r_evo, e_evo, relation="translation_part"):
    from evo.core import metrics as em

    ape = em.APE(getattr(em.PoseRelation, relation))
    ape.process_data((r_evo, e_evo))
    return ape.get_statistic(em.StatisticsType.rmse)


def test_ate_and_ape_rotation_match_evo():
    ref, rng = _ref()
    # a pure yaw offset between the frames: the initial alignment over one pose is evo's --align_origin
    est = _perturbed(ref, rng, offset=(0.0, 0.0, 0.7))
    m = evaluate(est, ref, realtime_factor=12.5, align_window_s=0.0)
    r_evo, e_evo = _evo(ref), _evo(est)
    e0 = copy.deepcopy(e_evo)
    e0.align_origin(r_evo)
    assert m.alignment["initial"]["n_poses"] == 1
    assert m.ate_m["initial"] == pytest.approx(_evo_ape(r_evo, e0), rel=1e-9)
    assert m.ape_rot_deg["initial"] == pytest.approx(_evo_ape(r_evo, e0, "rotation_angle_deg"), rel=1e-6)
    err = e0.positions_xyz - r_evo.positions_xyz
    for k, ax in enumerate("xyz"):
        assert m.position_rmse_m[ax] == pytest.approx(np.sqrt(np.mean(err[:, k] ** 2)), rel=1e-9)
    assert np.sqrt(sum(v * v for v in m.position_rmse_m.values())) == pytest.approx(m.ate_m["initial"], rel=1e-12)
    # SE(3) Umeyama: evo's --align
    e1 = copy.deepcopy(e_evo)
    e1.align(r_evo, correct_scale=False)
    assert m.ate_m["se3"] == pytest.approx(_evo_ape(r_evo, e1), rel=1e-6)
    assert m.ape_rot_deg["se3"] == pytest.approx(_evo_ape(r_evo, e1, "rotation_angle_deg"), rel=1e-6)
    assert m.realtime_factor == 12.5
    # the rotation-angle APE bounds the per-Euler-angle errors
    o = m.orientation_rmse_deg
    assert max(o.values()) <= m.ape_rot_deg["initial"] * 1.01
    assert np.sqrt(sum(v ** 2 for v in o.values())) >= 0.5 * m.ape_rot_deg["initial"]


def test_rpe_over_time_and_distance_match_evo():
    from evo.core import metrics as em

    ref, rng = _ref()
    est = _perturbed(ref, rng)
    r_evo, e_evo = _evo(ref), _evo(est)
    m = evaluate(est, ref, deltas=("0.5s", "0.3m"), distance_step_s=0.0)
    # time: on evenly spaced stamps, delta 1 s is 100 frames (evo has no time unit)
    for key, frames in (("1s", 100), ("0.5s", 50)):
        rpe = em.RPE(em.PoseRelation.translation_part, delta=frames, delta_unit=em.Unit.frames, all_pairs=True)
        rpe.process_data((r_evo, e_evo))
        assert m.rpe_m[key] == pytest.approx(rpe.get_statistic(em.StatisticsType.rmse), rel=1e-9)
    assert m.rpe_1s_m == m.rpe_m["1s"]
    # distance along the reference: evo --delta_unit m --all_pairs, pairs taken on the reference
    for key, metres in (("1m", 1.0), ("0.3m", 0.3)):
        rpe = em.RPE(em.PoseRelation.translation_part, delta=metres, delta_unit=em.Unit.meters, all_pairs=True,
                     pairs_from_reference=True)
        rpe.process_data((r_evo, e_evo))
        assert m.rpe_m[key] == pytest.approx(rpe.get_statistic(em.StatisticsType.rmse), rel=1e-9)
    assert m.rpe_1m_m == m.rpe_m["1m"]
    # raw path length is evo's
    assert m.distance_m == pytest.approx(r_evo.path_length, rel=1e-12)


def test_initial_alignment_averages_and_keeps_roll_and_pitch():
    ref, rng = _ref(n=1000, rate=200.0, seed=2)
    t = ref.t_s - ref.t_s[0]
    # the exact trajectory, seen from a frame turned 30 deg in yaw and shifted
    Ro, to = so3.exp([0.0, 0.0, np.radians(30.0)]), np.array([0.3, -0.1, 0.02])
    est = _moved(ref, Ro, to)
    # a noisy "mocap" of the reference: 2 mm, 0.2 deg white noise
    noise_R = so3.exps(rng.normal(0, np.radians(0.2), (len(ref), 3)))
    mocap = PoseStream(t_ns=ref.t_ns, p_wb=ref.p_wb + rng.normal(0, 0.002, (len(ref), 3)),
                       quat_wb=so3.Rs_to_quats_xyzw(so3.quats_xyzw_to_Rs(ref.quat_wb) @ noise_R))
    R_e, R_m = so3.quats_xyzw_to_Rs(est.quat_wb), so3.quats_xyzw_to_Rs(mocap.quat_wb)
    a = initial_alignment(t, est.p_wb, R_e, mocap.p_wb, R_m, window_s=1.0)
    assert a.n_poses == 201
    # the averaged alignment undoes the frame change to well below one sample's noise
    R_true = Ro.T
    t_true = -Ro.T @ to
    assert np.degrees(so3.rotation_angles((a.R.T @ R_true)[None]))[0] < 0.05
    assert np.linalg.norm(a.t - t_true) < 0.001
    one = initial_alignment(t, est.p_wb, R_e, mocap.p_wb, R_m, window_s=0.0)
    assert one.n_poses == 1
    # a constant 1 deg roll error of the estimate survives the alignment: it is observable, never fitted
    tilted = PoseStream(t_ns=ref.t_ns, p_wb=ref.p_wb,
                        quat_wb=so3.Rs_to_quats_xyzw(so3.quats_xyzw_to_Rs(ref.quat_wb)
                                                     @ so3.exp([np.radians(1.0), 0, 0])[None]))
    m = evaluate(tilted, ref)
    assert m.orientation_rmse_deg["roll"] == pytest.approx(1.0, abs=0.01)
    assert m.orientation_rmse_deg["pitch"] < 0.05 and m.ate_m["initial"] < 0.003
    assert m.alignment["initial"]["roll_deg"] == 0.0 and m.alignment["initial"]["pitch_deg"] == 0.0
    # the rotation APE sees it too
    assert m.ape_rot_deg["initial"] == pytest.approx(1.0, abs=0.05)


def test_known_answers():
    ref, _ = _ref(seed=1)
    # identical trajectory seen from another frame (yaw and shift): zero after every alignment
    same = _moved(ref, so3.exp([0.0, 0.0, -1.0]), np.array([5.0, 1.0, -1.0]))
    m = evaluate(same, ref)
    assert max(m.ate_m.values()) < 1e-9 and m.rpe_1s_m < 1e-9 and m.rpe_1m_m < 1e-9
    assert max(m.orientation_rmse_deg.values()) < 1e-6 and max(m.ape_rot_deg.values()) < 1e-6
    # a constant yaw error of 2 degrees after the first second: the initial alignment keeps it
    R_ref = so3.quats_xyzw_to_Rs(ref.quat_wb)
    late = ref.t_s - ref.t_s[0] > 1.0
    R_e = R_ref.copy()
    R_e[late] = so3.exp([0, 0, np.radians(2.0)])[None] @ R_ref[late]
    m = evaluate(PoseStream(t_ns=ref.t_ns, p_wb=ref.p_wb, quat_wb=so3.Rs_to_quats_xyzw(R_e)), ref)
    assert m.orientation_rmse_deg["yaw"] == pytest.approx(2.0 * np.sqrt(late.mean()), rel=1e-6)
    assert m.orientation_rmse_deg["roll"] < 1e-6
    # a 3 cm step in z after the first second
    p = ref.p_wb.copy()
    p[late, 2] += 0.03
    m = evaluate(PoseStream(t_ns=ref.t_ns, p_wb=p, quat_wb=ref.quat_wb), ref)
    assert m.position_rmse_m["z"] == pytest.approx(0.03 * np.sqrt(late.mean()))
    assert m.position_rmse_m["x"] == 0.0 and m.ate_m["se3"] < 0.015
    # drift: the mean error over the last second over the distance
    assert m.drift_pct == pytest.approx(100 * 0.03 / m.distance_m, rel=1e-9)
    # standing still: no distance, so no drift and no RPE over 1 m (null in JSON, "-" when printed)
    still = PoseStream(t_ns=ref.t_ns, p_wb=np.tile(ref.p_wb[:1], (len(ref), 1)), quat_wb=ref.quat_wb)
    m = evaluate(still, still)
    assert m.distance_m < 1e-9 and m.drift_pct is None and m.rpe_1m_m is None and m.rpe_1s_m == 0.0
    assert "drift [% of distance]" in m.summary() and '"rpe_1m_m": null' in m.to_json()


def test_umeyama_fits():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(50, 3))
    R, t = so3.exp([0.4, -1.0, 2.0]), np.array([1.0, 2.0, 3.0])
    R2, t2 = umeyama_se3(src, src @ R.T + t)
    assert np.allclose(R2, R) and np.allclose(t2, t)
    # 4 DoF: recovers a yaw and shift exactly, and is the least-squares optimum for a tilted target
    Rz = so3.exp([0.0, 0.0, 2.5])
    R4, t4 = umeyama_4dof(src, src @ Rz.T + t)
    assert np.allclose(R4, Rz) and np.allclose(t4, t)
    dst = src @ R.T + t + rng.normal(0, 0.05, src.shape)
    R4, t4 = umeyama_4dof(src, dst)
    def cost(yaw):
        return np.sum((src @ so3.exp([0, 0, yaw]).T - dst - (src @ so3.exp([0, 0, yaw]).T - dst).mean(0)) ** 2)
    yaw4 = np.arctan2(R4[1, 0], R4[0, 0])
    grid = np.linspace(-np.pi, np.pi, 20001)
    assert cost(yaw4) <= min(cost(y) for y in grid) + 1e-9
    assert np.allclose(R4[2], [0, 0, 1])


def test_path_distances_and_pairs():
    # a straight line at 1 m/s with 1 mm noise: smoothing keeps the noise from adding length
    rng = np.random.default_rng(5)
    t = np.arange(2000) / 200.0
    p = np.stack([t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    noisy = p + rng.normal(0, 0.001, p.shape)
    assert path_distances(t, p, 0.1)[-1] == pytest.approx(t[-1], rel=1e-9)
    raw, smooth = path_distances(t, noisy, 0.0)[-1], path_distances(t, noisy, 0.1)[-1]
    assert raw > 1.05 * t[-1] and smooth == pytest.approx(t[-1], rel=0.002)
    # pairs: 1 m apart along a path that stands still for a while (first index of a plateau, as argmin)
    d = np.r_[np.linspace(0, 1, 11), np.ones(5), np.linspace(1.1, 2, 10)]
    i, j = rpe_pairs(Delta(1.0, "m"), np.arange(len(d), dtype=float), d)
    assert (i[0], j[0]) == (0, 10) and np.all(np.abs(d[j] - d[i] - 1.0) <= 0.1 + 1e-12) and np.all(j > i)
    i, j = rpe_pairs(Delta(2.0, "s"), np.arange(5, dtype=float) * 0.5, None)
    assert list(zip(i, j)) == [(0, 4)]


def test_parse_delta_and_errors():
    assert parse_delta("1s") == Delta(1.0, "s") and parse_delta(" 0.5 m ") == Delta(0.5, "m")
    assert parse_delta("0.5m").key == "0.5m"
    for bad in ("1", "m", "-1s", "0s", "1 km", "2x"):
        with pytest.raises(ConfigError, match="RPE delta"):
            parse_delta(bad)
    te = np.array([0, 2, 4, 6, 8, 10]) * 1_000_000
    tr = np.array([1, 4, 9, 30]) * 1_000_000
    ie, ir = associate(te, tr, max_dt_s=0.0015)
    assert ie.tolist() == [0, 2, 4] and ir.tolist() == [0, 1, 2]
    ref, _ = _ref(n=10)
    far = PoseStream(t_ns=ref.t_ns + 10**9, p_wb=ref.p_wb, quat_wb=ref.quat_wb)
    with pytest.raises(SerowError, match="fewer than 2 estimate poses"):
        evaluate(far, ref)
    assert len(error_series(far, ref)["t_ns"]) == 0
    bad = PoseStream(t_ns=ref.t_ns, p_wb=ref.p_wb.copy(), quat_wb=ref.quat_wb)
    bad.p_wb[3, 0] = np.nan
    with pytest.raises(SerowError, match="estimate position has non-finite"):
        evaluate(bad, ref)
    with pytest.raises(ConfigError, match="unknown alignment"):
        error_series(ref, ref, align="sim3")


def test_error_series_is_the_metrics_error():
    ref, rng = _ref()
    est = _perturbed(ref, rng, offset=(0.0, 0.0, 0.3))
    m = evaluate(est, ref)
    for align in ("initial", "4dof", "se3"):
        es = error_series(est, ref, align=align)
        assert np.sqrt(np.mean(np.sum(es["e_p"] ** 2, axis=1))) == pytest.approx(m.ate_m[align], rel=1e-9)
    es = error_series(est, ref)
    assert np.sqrt(np.mean(es["e_rpy_deg"][:, 2] ** 2)) == pytest.approx(m.orientation_rmse_deg["yaw"], rel=1e-9)
