"""The virtual foot IMU against the simulator's real foot IMUs (bundled log), causality, and the automatic use
of it by the lcd source on a log without foot IMUs."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.contact import get_source
from serow_lcd.contact.robustness import loaded_stance_mask
from serow_lcd.contact.virtual_imu import virtual_foot_imu, with_foot_imu
from serow_lcd.errors import SerowError
from serow_lcd.io import read_log
from serow_lcd.log import ImuStream, JointStream

BUNDLED = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"


@pytest.fixture(scope="module")
def bundled(robot):
    log = read_log(BUNDLED, config="talos")
    return log, virtual_foot_imu(log, robot)


def _rms(x):
    return np.sqrt(np.mean(x ** 2, axis=0))


def test_virtual_gyro_matches_the_real_foot_gyro(bundled, robot):
    # Bound from the noise budget: the real foot gyro has white noise 0.011 rad/s (simulator, 500 Hz); the
    # virtual one the base gyro's 0.011 plus the joint-velocity noise (0.01 rad/s per joint) through the
    # ~7-joint chain from the torso to the sole, ~0.02-0.025; together sqrt(0.011^2 + 0.011^2 + 0.025^2) ~ 0.03.
    # Measured in loaded stance 0.021-0.026 rad/s per axis; over every sample (swing, touchdown impacts that
    # the 500 Hz joint encoders only partly see) 0.02-0.06.
    log, virt = bundled
    for foot in log.feet:
        real, v = log.foot_imu[foot], virt[foot]
        assert np.array_equal(v.t_ns, real.t_ns)
        m = loaded_stance_mask(log, foot, real.t_ns, robot.weight_n)
        assert m.sum() > 2000
        d = v.omega - real.omega
        assert np.all(_rms(d[m]) < 0.035), _rms(d[m])
        assert np.all(_rms(d) < 0.08), _rms(d)
        # and it carries the motion: it explains > 80 % of the real gyro's energy (measured 88 %)
        assert 1.0 - np.sum(d ** 2) / np.sum(real.omega ** 2) > 0.8


def test_virtual_accel_gravity_and_slow_part(bundled, robot):
    # loaded stance: gravity along the sole's z axis, as the real accelerometer measures it: the means agree to
    # 0.3 m/s^2 (measured 0.04-0.19; z is the largest: the derivative filter's ~40 ms delay carries some of the
    # touchdown deceleration into early stance; the contact sources remove the stance mean anyway). The 2 Hz
    # part of the specific force agrees within 1 m/s^2 RMS per axis (measured 0.14-0.84; impacts are not
    # reproduced: the joint encoders only partly see them)
    from serow_lcd.contact.virtual_imu import _lowpass1

    log, virt = bundled
    tau = 1.0 / (2 * np.pi * 2.0)
    for foot in log.feet:
        real, v = log.foot_imu[foot], virt[foot]
        m = loaded_stance_mask(log, foot, real.t_ns, robot.weight_n)
        assert np.all(np.abs(v.accel[m].mean(0) - real.accel[m].mean(0)) < 0.3)
        t = real.t_s
        slow = _lowpass1(t, _lowpass1(t, v.accel - real.accel, tau), tau)
        assert np.all(_rms(slow) < 1.0), _rms(slow)


def test_virtual_imu_is_causal(bundled, robot):
    log, _ = bundled
    short = log.between(0, 1_000_000_000)
    a = virtual_foot_imu(short, robot)
    js = short.joints
    v = js.v.copy()
    v[300:] += 1.0                     # change the future
    b = virtual_foot_imu(replace(short, joints=JointStream(js.t_ns, js.names, js.q, v, js.tau)), robot)
    for foot in a:
        np.testing.assert_array_equal(a[foot].omega[:300], b[foot].omega[:300])
        np.testing.assert_array_equal(a[foot].accel[:300], b[foot].accel[:300])
        assert not np.allclose(a[foot].omega[300:], b[foot].omega[300:])


def test_lcd_uses_the_virtual_imu_when_the_log_has_none(bundled, robot):
    log, _ = bundled
    short = log.between(0, 4_000_000_000)
    no_imu = replace(short, foot_imu={})
    p_auto = get_source("lcd", robot).batch(no_imu)
    forced = with_foot_imu(short, robot, "virtual")
    assert forced.meta["foot_imu_source"] == {"left": "virtual", "right": "virtual"}
    p_virtual = get_source("lcd", robot, foot_imu="virtual").batch(short)
    for foot in p_auto.feet:
        np.testing.assert_allclose(p_auto.p_stable[foot], p_virtual.p_stable[foot])
    with pytest.raises(SerowError, match="foot IMU mode is 'real'"):
        get_source("lcd", robot, foot_imu="real").batch(no_imu)
    with pytest.raises(SerowError, match="foot IMU mode 'sometimes' is unknown"):
        get_source("lcd", robot, foot_imu="sometimes")


def test_virtual_imu_errors(bundled, robot):
    log, _ = bundled
    short = log.between(0, 100_000_000)
    bad = short.base_imu.omega.copy()
    bad[3, 1] = np.nan
    with pytest.raises(SerowError, match="base_imu field 'omega' has non-finite values"):
        virtual_foot_imu(replace(short, base_imu=ImuStream(short.base_imu.t_ns, bad, short.base_imu.accel)), robot)
    js = short.joints
    keep = [i for i, n in enumerate(js.names) if n != "leg_left_4_joint"]
    cut = JointStream(js.t_ns, [js.names[i] for i in keep], js.q[:, keep], js.v[:, keep], js.tau[:, keep])
    with pytest.raises(SerowError, match="lacks joint\\(s\\) the leg kinematics need: leg_left_4_joint"):
        virtual_foot_imu(replace(short, joints=cut), robot)
