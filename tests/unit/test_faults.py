"""Fault injection (serow_lcd.faults), stamp shifting, saturation detection, the IMU range config keys and
the pipeline's time-offset compensation."""
import json

import numpy as np
import pytest

from serow_lcd import faults as F
from serow_lcd.errors import ConfigError
from serow_lcd.estimation.degraded import FaultParams, saturated_samples
from serow_lcd.log import ImuStream, shift_stamps, stream_roles
from serow_lcd.robot import CONFIG_DIR, RobotConfig


def test_faults_transform_a_log_into_a_new_log(make_log):
    log = make_log(duration_s=1.0, seed=3)
    t0 = int(log.base_imu.t_ns[0])
    before = {k: (s.t_ns.copy(), len(s)) for k, s in log.streams().items()}

    gap = F.drop(log, "base_imu", 0.2, 0.3)
    kept = (gap.base_imu.t_ns - t0) * 1e-9
    assert len(gap.base_imu) == len(log.base_imu) - 150 and not np.any((kept >= 0.2) & (kept < 0.5 - 1e-9))
    assert len(gap.joints) == len(log.joints)  # the other streams untouched

    both = F.drop(log, "ft", 0.0, 0.1)  # a group: every foot's F/T
    assert all(len(s) == len(log.ft[k]) - 50 for k, s in both.ft.items())

    late = F.delay(log, "joint_states", 0.03)
    assert np.array_equal(late.joints.t_ns, log.joints.t_ns + 30_000_000)
    assert np.array_equal(late.base_imu.t_ns, log.base_imu.t_ns)

    clipped = F.clip_imu(log, accel_limit_m_s2=1.5)
    assert np.abs(clipped.base_imu.accel).max() == 1.5
    n = F.clipped_count(log, 1.5)
    assert 0 < n == int(np.count_nonzero((clipped.base_imu.accel != log.base_imu.accel).any(axis=1)))
    assert np.array_equal(clipped.base_imu.omega, log.base_imu.omega)

    spiky = F.spikes(log, "ft/left", 5, force_n=500.0, seed=1)
    d = np.linalg.norm(spiky.ft["left"].force - log.ft["left"].force, axis=1)
    assert np.count_nonzero(d) == 5 and np.allclose(d[d > 0], 500.0)
    assert np.array_equal(spiky.ft["right"].force, log.ft["right"].force)

    name = log.joints.names[1]
    frozen = F.freeze_joint(log, name, 0.5, 0.2)
    tj = (log.joints.t_ns - t0) * 1e-9
    m = (tj >= 0.5) & (tj < 0.7 - 1e-9)
    j = log.joints.names.index(name)
    assert np.all(frozen.joints.q[m, j] == log.joints.q[np.argmax(m) - 1, j])
    assert np.array_equal(frozen.joints.q[~m], log.joints.q[~m])
    # the input log is never modified
    assert all(np.array_equal(before[k][0], s.t_ns) and before[k][1] == len(s) for k, s in log.streams().items())


def test_stream_names_and_shift_stamps(make_log):
    log = make_log(duration_s=0.2)
    assert stream_roles(log, "joint_states") == ["joints"]
    assert stream_roles(log, "ft") == ["ft/left", "ft/right"]
    assert stream_roles(log, "ft/right") == ["ft/right"]
    with pytest.raises(ValueError, match="no stream 'odometry'"):
        stream_roles(log, "odometry")
    moved = shift_stamps(log, {"foot_imu": -5, "mocap": 7})
    assert np.array_equal(moved.foot_imu["left"].t_ns, log.foot_imu["left"].t_ns - 5)
    assert np.array_equal(moved.mocap.t_ns, log.mocap.t_ns + 7)
    assert moved.base_imu is log.base_imu


def _imu(accel, omega=None):
    n = len(accel)
    return ImuStream(t_ns=np.arange(n) * 2_000_000, accel=accel, omega=np.zeros((n, 3)) if omega is None else omega)


def test_saturated_samples_flat_tops_and_configured_range():
    rng = np.random.default_rng(0)
    n = 2000
    t = np.arange(n) * 0.002
    acc = np.zeros((n, 3))
    acc[:, 2] = 9.81 + 0.02 * rng.normal(size=n)
    acc[:, 2] += 25.0 * np.exp(-(((t % 0.9) - 0.45) / 0.004) ** 2)  # an impact peak every 0.9 s (~35 m/s^2)
    acc[:, 0] = 3.0 * np.sin(2 * np.pi * t)
    omega = np.zeros((n, 3))
    omega[:, 1] = 0.4 * np.sin(2 * np.pi * 0.7 * t)
    wide = {"accel_range_m_s2": 160.0, "gyro_range_rad_s": 35.0}

    clean = saturated_samples(_imu(acc, omega), **wide)
    assert clean.count == 0  # a real signal peaks once: nothing flat-topped

    clipped = np.clip(acc, -19.62, 19.62)
    truth = (np.abs(acc) > 19.62).any(axis=1)
    assert np.count_nonzero(truth) >= 3
    s = saturated_samples(_imu(clipped, omega), **wide)
    assert np.array_equal(s.accel, truth) and not s.gyro.any() and s.accel_level_m_s2 == pytest.approx(19.62)

    # a configured range flags the readings at it, even a single one
    s = saturated_samples(_imu(acc, omega), accel_range_m_s2=30.0, gyro_range_rad_s=0.4)
    assert np.array_equal(s.accel, (np.abs(acc) >= 30.0 * 0.999).any(axis=1)) and s.accel.any()
    assert np.array_equal(s.gyro, np.abs(omega[:, 1]) >= 0.4 * 0.999)

    # a quantised standing robot repeats its extreme reading, below the floor: not saturation
    still = np.zeros((n, 3))
    still[:, 2] = np.round((9.81 + 0.02 * rng.normal(size=n)) / 0.05) * 0.05
    assert saturated_samples(_imu(still), **wide).count == 0


def test_fault_params_validate_and_switch_off():
    off = FaultParams.make("off")
    assert off.imu_gap_s is None and off.kin_gap_s is None and not off.saturation
    assert FaultParams.make({"imu_gap_s": 0.05}).imu_gap_s == 0.05
    with pytest.raises(ConfigError, match="unknown option"):
        FaultParams.make({"imu_gap": 0.05})
    with pytest.raises(ConfigError, match="imu_gap_s"):
        FaultParams(imu_gap_s=-1.0)


def test_robot_config_imu_ranges(tmp_path):
    cfg = RobotConfig.load("talos")
    assert cfg.accel_range_m_s2 == pytest.approx(156.96) and cfg.gyro_range_rad_s == pytest.approx(34.907)
    text = (CONFIG_DIR / "talos.yaml").read_text()
    assert "accel_range_m_s2: 156.96" in text
    for value, ok in (("40.0", True), ("-1", False), ("fast", False)):
        p = tmp_path / f"r{len(value)}.yaml"
        p.write_text(text.replace("accel_range_m_s2: 156.96", f"accel_range_m_s2: {value}"))
        if ok:
            assert RobotConfig.load(p).accel_range_m_s2 == 40.0
        else:
            with pytest.raises(ConfigError, match="imu.accel_range_m_s2 must be a positive number"):
                RobotConfig.load(p)
    p = tmp_path / "default.yaml"
    p.write_text(text.replace("accel_range_m_s2: 156.96", "").replace("gyro_range_rad_s: 34.907", ""))
    assert RobotConfig.load(p).accel_range_m_s2 == pytest.approx(16 * 9.81)


def test_run_compensates_a_time_offset_and_records_it(robot, tmp_path):
    from serow_lcd.estimation.synthetic import synthetic_log
    from serow_lcd.pipeline.run import run

    log = synthetic_log(robot, "step", duration_s=1.5, seed=2)
    late = F.delay(log, "joint_states", 0.03)
    clean = run(log, estimator="ekf", contact="truth", robot=robot)
    raw = run(late, estimator="ekf", contact="truth", robot=robot, checks=False)  # the check refuses it
    fixed = run(late, estimator="ekf", contact="truth", robot=robot, time_offsets_s={"joint_states": 0.03},
                out=tmp_path / "o")
    assert raw.metrics["ate_m"]["initial"] > 1.5 * clean.metrics["ate_m"]["initial"]
    assert np.allclose(fixed.trajectory.p_wb, clean.trajectory.p_wb, atol=1e-9, rtol=0)
    assert json.loads((tmp_path / "o" / "run.json").read_text())["time_offsets_s"] == {"joint_states": 0.03}
    assert "time offsets compensated: joint_states +30.0 ms" in fixed.summary()
    auto = run(late, estimator="ekf", contact="truth", robot=robot, time_offsets_s="auto")  # measured by the check
    assert abs(auto.time_offsets_s["joint_states"] - 0.03) < 0.004
    assert auto.metrics["ate_m"]["initial"] < 1.3 * clean.metrics["ate_m"]["initial"]
    with pytest.raises(ConfigError, match="no stream 'joint'"):
        run(late, estimator="ekf", contact="truth", robot=robot, time_offsets_s={"joint": 0.03})
    with pytest.raises(ConfigError, match="time offset of 'joint_states'"):
        run(late, estimator="ekf", contact="truth", robot=robot, time_offsets_s={"joint_states": "soon"})
