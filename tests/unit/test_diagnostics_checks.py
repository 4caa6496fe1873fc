"""serow_lcd.diagnostics.check_log on the bundled simulated walk and on known faults injected into it:
each fault is named by its own finding, at its level, with the measured value, and nothing else fails."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from serow_lcd import faults as F
from serow_lcd.diagnostics import CheckError, check_log, preflight
from serow_lcd.geometry import so3
from serow_lcd.io import read_log

BUNDLED = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"


@pytest.fixture(scope="module")
def log(robot):
    return read_log(BUNDLED, config=robot.config)


def _only_errors(rep, *ids):
    """The report's errors are exactly the findings ``ids`` (no cascade onto other checks)."""
    assert sorted({f.id for f in rep.errors}) == sorted(set(ids)), rep.summary()


def test_bundled_log_passes_with_measured_values(log, robot):
    rep = check_log(log, robot)
    assert rep.ok and not rep.warnings, rep.summary()
    off = rep.find("clock.joints_imu")[0].values
    assert off["measured"] and abs(off["offset_s"]) < 0.002
    assert rep.find("imu.mount")[0].values["angle_deg"] < 1.0
    assert rep.find("ft.mass")[0].values["ratio"] == pytest.approx(1.0, abs=0.02)
    assert rep.find("mocap.units")[0].values["scale"] == pytest.approx(1.0, abs=0.05)
    assert rep.find("clock.mocap_imu")[0].values["measured"]


@pytest.mark.parametrize("rotvec", [(np.pi / 2, 0.0, 0.0), (0.0, 0.0, np.pi / 2)], ids=["about-x", "about-vertical"])
def test_imu_mount_rotated_90_deg_is_measured_with_the_config_fix(log, robot, rotvec):
    rep = check_log(F.imu_mount(log, rotvec), robot)
    _only_errors(rep, "imu.mount")
    f = rep.find("imu.mount")[0]
    R = so3.exp(np.asarray(rotvec))
    assert f.values["angle_deg"] == pytest.approx(90.0, abs=1.0)
    # the R_frame_imu it proposes is the rotation applied (the config's is the identity)
    assert np.allclose(f.values["R_frame_imu_measured"], R, atol=0.02)
    assert "R_frame_imu" in f.message


def test_ft_sign_flipped_is_an_error(log, robot):
    rep = check_log(F.ft_sign(log, "left"), robot)
    _only_errors(rep, "ft.sign")
    f = rep.find("ft.sign", "ft/left")[0]
    assert f.values["angle_from_sole_z_deg"] > 150 and "/left_ankle_ft" in f.message


def test_feet_swapped_is_an_error(log, robot):
    rep = check_log(F.ft_swap(log), robot)
    _only_errors(rep, "ft.feet")
    assert rep.find("ft.feet")[0].values["agreement"] < 0.1


def test_mass_20_percent_off_is_reported(log, robot):
    rep = check_log(F.ft_scale(log, 1.2), robot)
    f = rep.find("ft.mass")[0]
    assert f.level == "warning" and f.values["ratio"] == pytest.approx(1.2, abs=0.03) and rep.ok


def test_missing_leg_joint_is_an_error_naming_it(log, robot):
    rep = check_log(F.drop_joint(log, "leg_left_4_joint"), robot)
    _only_errors(rep, "joints.missing")
    assert "leg_left_4_joint" in rep.errors[0].message


def test_30_ms_joint_offset_is_measured(log, robot):
    rep = check_log(F.delay(log, "joints", 0.030), robot)
    _only_errors(rep, "clock.joints_imu")
    v = rep.find("clock.joints_imu")[0].values
    assert v["offset_s"] == pytest.approx(0.030, abs=0.003) and v["sigma_s"] < 0.002
    assert "late" in rep.errors[0].message
    early = check_log(F.delay(log, "joints", -0.012), robot).find("clock.joints_imu")[0]
    assert early.level == "warning" and early.values["offset_s"] == pytest.approx(-0.012, abs=0.003)


def test_joint_stamps_1_s_off(log, robot):
    rep = check_log(F.delay(log, "joints", 1.0), robot)
    _only_errors(rep, "streams.coverage", "clock.joints_imu")
    assert rep.find("clock.joints_imu")[0].values["offset_s"] == pytest.approx(1.0, abs=0.01)


def test_mocap_offset_is_measured(log, robot):
    f = check_log(F.delay(log, "mocap", 0.02), robot).find("clock.mocap_imu")[0]
    assert f.level == "warning" and f.values["offset_s"] == pytest.approx(0.02, abs=0.003)


def test_imu_at_10_hz_is_an_error(log, robot):
    rep = check_log(F.decimate_imu(log, 10.0), robot)
    _only_errors(rep, "streams.rate")
    assert rep.errors[0].values["rate_hz"] == pytest.approx(10.0, rel=0.01)


def test_imu_stopping_early_is_an_error(log, robot):
    rep = check_log(F.stop(log, "base_imu", 5.0), robot)
    _only_errors(rep, "streams.coverage")
    assert rep.errors[0].subject == "base_imu" and "stops at 5.00 s" in rep.errors[0].message


@pytest.mark.parametrize("fault,fid,key,expected", [
    (F.mocap_scale, "mocap.units", "scale", 1000.0),
    (F.joints_in_degrees, "joints.degrees", "max_abs", None),
    (F.accel_in_g, "imu.accel_units", "ratio_to_g", 1 / 9.81),
    (F.gyro_in_degrees, "imu.gyro_units", "scale", 57.3),
], ids=["mocap-mm", "joints-deg", "accel-g", "gyro-deg"])
def test_units(log, robot, fault, fid, key, expected):
    rep = check_log(fault(log), robot)
    _only_errors(rep, fid)
    if expected is not None:
        assert rep.find(fid)[0].values[key] == pytest.approx(expected, rel=0.03)


def test_non_finite_and_other_clock(log, robot):
    bad = F.delay(log, "joints", 0.0)
    bad.base_imu.accel[100, 1] = np.nan
    rep = check_log(bad, robot)
    _only_errors(rep, "streams.finite")
    assert "'accel'" in rep.errors[0].message and rep.find("consistency.skipped")
    rep = check_log(F.delay(log, "joints", 50.0), robot)
    _only_errors(rep, "streams.clock")


def test_preflight_raises_one_line_and_strict_and_enforce(log, robot):
    bad = F.delay(log, "joints", 0.030)
    with pytest.raises(CheckError) as e:
        preflight(bad, robot, source="walk.bag")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("walk.bag: check clock.joints_imu failed") and "--no-checks" in msg
    assert not preflight(bad, robot, enforce=False).ok
    warn = F.ft_scale(log, 1.2)
    assert preflight(warn, robot).ok
    with pytest.raises(CheckError, match="ft.mass"):
        preflight(warn, robot, strict=True)


def test_short_synthetic_logs_pass(robot):
    from serow_lcd.estimation.synthetic import synthetic_log

    for scenario in ("sway", "step"):
        rep = check_log(synthetic_log(robot, scenario, duration_s=2.0, seed=4), robot)
        assert rep.ok and not rep.warnings, rep.summary()


def test_without_mocap_the_flat_soles_give_the_vertical(log, robot):
    bare = F.delay(log, "joints", 0.0)
    bare.mocap, bare.ground_truth = None, None
    assert check_log(bare, robot).ok
    rep = check_log(F.imu_mount(bare, (np.pi / 2, 0.0, 0.0)), robot)
    _only_errors(rep, "imu.mount")
    assert "flat stance soles" in rep.errors[0].message
    _only_errors(check_log(F.ft_swap(bare), robot), "ft.feet")


def test_resampled_joints_in_the_robots_order_whatever_the_logs(log, robot):
    """The grid's joints: every model joint logged (any order) by one gather, a joint missing by the
    reference posture's column; both the log's columns resampled, bit for bit the column scatter."""
    from serow_lcd.diagnostics.grid import resampled_joints
    from serow_lcd.diagnostics.signals import resample

    t = np.arange(int(log.joints.t_ns[0]), int(log.joints.t_ns[-1]), 5_000_000, dtype=np.int64)
    lookup = {n: i for i, n in enumerate(robot.joint_names)}
    for drop in (None, log.joints.names[3]):
        keep = [k for k, n in enumerate(log.joints.names) if n != drop]
        keep = keep[5:] + keep[:5]  # another order than the log's (a rotation: not its own inverse)
        js = log.joints
        sub = type(js)(t_ns=js.t_ns, names=[js.names[k] for k in keep], q=js.q[:, keep], v=js.v[:, keep],
                       tau=js.tau[:, keep])
        q, ok = resampled_joints(dataclasses.replace(log, joints=sub), robot, t)
        want = np.tile(robot.reference_joints(), (len(t), 1))
        res, ok_want = resample(sub.t_ns, sub.q, t, 5.0)
        want[:, [lookup[n] for n in sub.names]] = res
        assert np.array_equal(q, want) and np.array_equal(ok, ok_want)
        col = lookup[log.joints.names[3]]
        assert (drop is None) == (not np.array_equal(q[:, col], np.full(len(t), robot.reference_joints()[col])))
