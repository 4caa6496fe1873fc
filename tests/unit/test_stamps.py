"""Repair of bursty stamps (serow_lcd.io.stamps) and the fixed-rate scheduler (estimation.schedule)."""
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.errors import ConfigError
from serow_lcd.estimation.base import prepare_inputs
from serow_lcd.estimation.ekf import ContactEKF
from serow_lcd.estimation.schedule import RateScheduler
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.io import read_log
from serow_lcd.io.stamps import nominal_period_ns, repair_bursts, repair_log_stamps
from serow_lcd.log import ImuStream

ICUB_EXCERPT = Path(__file__).resolve().parents[2] / "data" / "icub_com_sinusoid_6s.bag"
P = 10_000_000  # 100 Hz


def _bursty(n=400, seed=0):
    """True 100 Hz sample times with jitter, and stamps where some stretches arrive late, all at once."""
    rng = np.random.default_rng(seed)
    true = 5 * 10**18 + np.arange(n) * P + rng.integers(-300_000, 300_000, n)
    stamps = true.copy()
    for start, k in ((40, 8), (150, 16), (300, 5)):
        arrive = true[start + k]  # the k samples from start arrive just before sample start + k
        stamps[start:start + k] = arrive - (k - np.arange(k)) * 200_000
    return true, stamps


def test_regular_and_jittery_stamps_are_left_alone():
    t = 10**18 + np.arange(1000, dtype=np.int64) * 2_000_000
    out, rep = repair_bursts(t)
    assert out is t and rep.moved == 0
    jit = t + np.random.default_rng(1).integers(-400_000, 400_000, len(t))
    out, rep = repair_bursts(jit)
    assert out is jit and rep.moved == 0


def test_bursts_are_spread_back_over_their_gap():
    true, stamps = _bursty()
    out, rep = repair_bursts(stamps)
    assert rep.bursts == 3 and rep.moved >= 8 + 16 + 5 and rep.left == 0
    assert np.all(np.diff(out) > 0)
    assert np.abs(stamps - true).max() > 100 * 10**6  # the 16-sample burst was 150 ms late
    assert np.abs(out - true).max() < 0.2 * P          # re-timed within a fifth of a period
    assert nominal_period_ns(stamps) == pytest.approx(P, rel=0.02)


def test_burst_at_the_start_and_a_change_of_rate():
    t = np.arange(200, dtype=np.int64) * P
    s = t.copy()
    s[:6] = t[6] - (6 - np.arange(6)) * 100_000  # the first six arrive together
    out, rep = repair_bursts(s)
    assert rep.moved == 6 and np.abs(out - t).max() < 0.2 * P
    # 100 Hz then 200 Hz: no burst, nothing moved
    t2 = np.concatenate([np.arange(100) * P, 100 * P + np.arange(1, 300) * (P // 2)]).astype(np.int64)
    out, rep = repair_bursts(t2)
    assert out is t2 and rep.moved == 0


def test_repeated_imu_readings_are_dropped(robot):
    log = synthetic_log(robot, "sway", duration_s=0.4, seed=3)
    imu = log.base_imu
    om, ac = imu.omega.copy(), imu.accel.copy()
    om[10:14], ac[10:14] = om[9], ac[9]  # a driver handing out its latest reading four more times
    log.base_imu = ImuStream(t_ns=imu.t_ns, omega=om, accel=ac, frame_id=imu.frame_id)
    out, rep = repair_log_stamps(log)
    assert rep.streams["base_imu"].dropped == 4 and len(out.base_imu) == len(imu) - 4
    assert len(out.joints) == len(log.joints)


def test_icub_excerpt_stamps():
    log = read_log(ICUB_EXCERPT, config="icub_genova04")
    d = np.diff(log.joints.t_ns)
    assert (d < P // 4).sum() > 200  # more than a third of the intervals are burst intervals
    out, rep = repair_log_stamps(log)
    d2 = np.diff(out.joints.t_ns)
    assert rep.streams["joints"].left == 0 and (d2 < P // 4).sum() == 0 and d2.max() < 3 * P
    assert np.array_equal(out.joints.t_ns, out.mocap.t_ns)  # streams that shared stamps still do
    assert rep.streams["base_imu"].dropped > 100


# ----- fixed-rate scheduling
def _schedule(t, rate_hz):
    s = RateScheduler(rate_hz)
    fired = np.array([s.ready(int(x)) for x in t])
    return s, t[fired]


def test_scheduler_keeps_every_sample_of_a_jittery_log_at_its_rate():
    rng = np.random.default_rng(4)
    t = np.arange(1200, dtype=np.int64) * P + rng.integers(-3_000_000, 3_000_000, 1200)
    t.sort()
    s, _ = _schedule(t, 100.0)
    assert s.skipped == 0 and s.updates == len(t)
    old_rule_skips = np.count_nonzero(np.diff(t) < 0.9 * P)  # "0.9 P since the last update" would drop these
    assert old_rule_skips > 100


def test_scheduler_decimates_a_fast_log_evenly_and_never_bursts_after_a_gap():
    t = np.arange(5000, dtype=np.int64) * 2_000_000  # 500 Hz
    t = np.concatenate([t[:2000], t[2100:]])         # a 200 ms gap
    s, fired = _schedule(t, 100.0)
    d = np.diff(fired)
    assert abs(s.updates - (len(t) / 5)) <= 2
    assert d.min() >= P // 2 and np.count_nonzero(d != P) <= 3  # 10 ms apart but at the start and the gap
    with pytest.raises(ConfigError, match="update rate must be positive"):
        RateScheduler(0.0)
    assert _schedule(t[:50], None)[0].updates == 50


def test_ekf_kinematic_updates_do_not_skip_on_jittery_stamps(robot):
    log = synthetic_log(robot, "sway", duration_s=1.5, rate_hz=100.0, mocap_rate_hz=100.0, seed=5)
    rng = np.random.default_rng(5)
    jit = log.joints.t_ns + rng.integers(-2_500_000, 2_500_000, len(log.joints))
    log.joints.t_ns = np.sort(jit)
    log.base_imu.t_ns = log.joints.t_ns.copy()
    assert np.count_nonzero(np.diff(log.joints.t_ns) < 0.9 * P) > 20  # what the old rule skipped
    traj = ContactEKF(robot, kin_update_hz=100.0).run(prepare_inputs(log, robot))
    # every joint sample from the initial time on (the first one may precede the first mocap pose)
    assert traj.info["kin_skipped"] == 0 and traj.info["kin_updates"] >= len(log.joints) - 1


# ----- quantised encoders
def test_encoder_steps_are_found_and_keep_the_gate_quiet(robot):
    """12-bit encoders (steps of 2 pi / 4096) on a synthetic log where both feet stand still, with the TALOS
    config's 0.1 mrad encoder noise: the step is found in the log and the gate stays quiet; with the config's
    noise alone every step of a hip looks like a moving foot."""
    import dataclasses

    from serow_lcd.estimation.encoders import encoder_steps

    rng = np.random.default_rng(0)
    assert np.all(encoder_steps(rng.normal(size=(500, 3))) == 0)
    log = synthetic_log(robot, "sway", duration_s=3.0, rate_hz=100.0, mocap_rate_hz=100.0, seed=4)
    step = 2 * np.pi / 4096
    log.joints.q = np.round(log.joints.q / step) * step
    inputs = prepare_inputs(log, robot)
    legs = [robot.joint_names.index(n) for n in robot.required_joints() if n.startswith("leg")]
    assert np.allclose(inputs.encoder_step_rad[legs], step)
    ekf = ContactEKF(robot)
    ekf.run(inputs)
    blind = ContactEKF(robot)
    blind.run(dataclasses.replace(inputs, encoder_step_rad=None))
    assert ekf.counters["gated"] == 0 and blind.counters["gated"] > 50
