"""Contact-label rule, scenario files, friction map, command schedule, noise conversion, determinism."""
import numpy as np
import pytest

from serow_lcd.errors import ConfigError
from serow_lcd.log import LABEL_NO_CONTACT, LABEL_SLIP, LABEL_STABLE
from serow_lcd.sim.labels import contact_labels
from serow_lcd.sim.scenario import (
    FrictionMap,
    Patch,
    command_schedule,
    list_scenarios,
    load_scenario,
    parse_scenario,
)
from serow_lcd.sim.sensors import NoiseSpec, corrupt, noise_specs, quantize

HL, HW = 0.105, 0.065


def _lab(f, tau=(0, 0, 0), v=(0, 0, 0), w=(0, 0, 0), mu=1.0, th=None):
    return int(contact_labels(np.array([f]), np.array([tau]), np.array([v]), np.array([w]), np.array([mu]), HL, HW, th)[0])


def test_label_rule_cases():
    assert _lab((0, 0, 800)) == LABEL_STABLE
    assert _lab((0, 0, 5)) == LABEL_NO_CONTACT                       # unloaded
    assert _lab((0, 0, 800), v=(0.1, 0, 0)) == LABEL_SLIP            # loaded and sliding
    assert _lab((0, 0, 800), w=(0, 0, 1.0)) == LABEL_SLIP            # loaded and spinning about the normal
    assert _lab((300, 0, 800), mu=0.2) == LABEL_SLIP                 # outside the friction cone
    assert _lab((100, 0, 800), mu=0.2) == LABEL_STABLE               # inside it
    # CoP at the heel edge, foot rolling (tilting, not sliding): unstable, recorded as no contact
    assert _lab((0, 0, 800), tau=(0, 0.104 * 800, 0), w=(0, 0.5, 0)) == LABEL_NO_CONTACT
    # a slow rotation and a slow sole speed below the thresholds stay stable
    assert _lab((0, 0, 800), v=(0.01, 0, 0.01), w=(0.1, 0.1, 0.05)) == LABEL_STABLE


def test_shipped_scenarios_parse():
    names = list_scenarios()
    for n in ("flat", "single-friction", "mixed-friction", "ice"):
        assert n in names
        sc = load_scenario(n)
        assert 0.6 <= sc.step_duration_s[0] <= sc.step_duration_s[1] <= 1.0
    assert load_scenario("single-friction").default_mu == pytest.approx(0.2)
    g = load_scenario("mixed-friction").grid
    assert min(g.mu_values) == pytest.approx(0.05) and max(g.mu_values) == pytest.approx(1.2)
    assert all(m <= 0.1 for m in load_scenario("ice").footstep_patches.mu)


def test_user_scenario_file(tmp_path):
    p = tmp_path / "strip.yaml"
    p.write_text("name: strip\nfloor:\n  default_mu: 0.9\n  patches:\n    - {x: [1.0, 2.0], y: [-1, 1], mu: 0.1}\n"
                 "gait:\n  step_duration_s: 0.8\n  commands:\n    - {duration_s: 5, vx: 0.2}\n")
    sc = load_scenario(str(p))
    fm = FrictionMap(sc, np.random.default_rng(0))
    assert fm.mu_at(1.5, 0.0) == pytest.approx(0.1)
    assert fm.mu_at(0.5, 0.0) == pytest.approx(0.9)
    sched = command_schedule(sc, 12.0, np.random.default_rng(0))
    assert sched[0][1].vx == 0.0 and sched[1][0] == pytest.approx(2.0) and sched[1][1].vx == pytest.approx(0.2)


@pytest.mark.parametrize("raw, msg", [
    ({"floor": {"default_mu": -1}}, "floor.default_mu"),
    ({"flor": {}}, "unknown field 'flor'"),
    ({"gait": {"step_duration_s": 2.0}}, "gait.step_duration_s"),
    ({"gait": {"commands": [{"duration_s": 3, "vx": 2.0}]}}, "gait.commands[0].vx"),
    ({"floor": {"grid": {"mu_values": []}}}, "mu_values"),
])
def test_bad_scenarios_name_the_field(raw, msg):
    with pytest.raises(ConfigError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        parse_scenario(raw, "bad.yaml")


def test_unknown_scenario_lists_known():
    with pytest.raises(ConfigError, match="mixed-friction"):
        load_scenario("no-such-floor")


def test_friction_map_grid_is_seeded_and_bounded():
    sc = load_scenario("mixed-friction")
    a = FrictionMap(sc, np.random.default_rng(5))
    b = FrictionMap(sc, np.random.default_rng(5))
    c = FrictionMap(sc, np.random.default_rng(6))
    pts = [(x, y) for x in np.arange(-5, 5, 0.8) for y in np.arange(-5, 5, 0.8)]
    ma = [a.mu_at(x, y) for x, y in pts]
    assert ma == [b.mu_at(x, y) for x, y in pts]
    assert ma != [c.mu_at(x, y) for x, y in pts]
    assert set(ma) <= set(sc.grid.mu_values) | {sc.default_mu}
    assert len(set(ma)) >= 5
    assert a.mu_at(0.0, -0.085) == sc.default_mu                     # the start is clear
    a.add_patch(Patch(cx=3.0, cy=3.0, hx=0.2, hy=0.1, mu=0.03, yaw=np.pi / 2))
    assert a.mu_at(3.0, 3.15) == pytest.approx(0.03)                  # rotated: long axis along y
    assert a.mu_at(3.15, 3.0) != pytest.approx(0.03)


def test_noise_specs_reproduce_the_papers_discrete_column():
    from serow_lcd.robot import RobotConfig

    ns = noise_specs(RobotConfig.load("talos").noise, 100.0, 100.0)
    assert ns["accel"].white == pytest.approx(0.008)
    assert ns["gyro"].white == pytest.approx(0.005)
    assert ns["force"].white == pytest.approx(0.7)
    assert ns["torque"].white == pytest.approx(0.03)
    # bias random walk: 0.001 m/s^3 discrete at 100 Hz <-> 1e-4 /sqrt(Hz) continuous; per-sample step sigma/sqrt(f)
    assert ns["accel"].bias_step * 100 == pytest.approx(0.001)


def test_corrupt_statistics():
    rng = np.random.default_rng(0)
    clean = np.zeros((20000, 3))
    meas, bias = corrupt(clean, NoiseSpec(white=0.5, bias_step=0.01), rng)
    assert np.std(meas - bias) == pytest.approx(0.5, rel=0.03)
    assert np.std(bias[-1]) < 0.01 * np.sqrt(20000) * 3
    assert np.std(np.diff(bias, axis=0)) == pytest.approx(0.01, rel=0.03)


def test_quantize_is_exact_and_fine():
    x = np.random.default_rng(1).normal(size=1000)
    q = quantize(x, 2.0 ** -10)
    assert np.abs(q - x).max() <= 2.0 ** -11
    assert np.all(q * 2 ** 10 == np.round(q * 2 ** 10))


def test_cop_on_the_sole_edge_is_inside_and_rolling_is_not_stable():
    """The paper's CoP condition is inclusive: a foot pivoting still on its heel edge (CoP on the edge, a few um
    beyond it as MuJoCo's box contact gives) is stable; the same foot rolling (omega above the threshold) is not."""
    edge = (0, (HL + 1e-5) * 800, 0)  # tau_y = -cop_x f_z: CoP 10 um behind the heel edge
    assert _lab((0, 0, 800), tau=edge, w=(0, 0.05, 0)) == LABEL_STABLE
    assert _lab((0, 0, 800), tau=edge, w=(0, 0.5, 0)) == LABEL_NO_CONTACT
    assert _lab((0, 0, 800), tau=(0, (HL + 0.003) * 800, 0)) == LABEL_NO_CONTACT  # CoP 3 mm outside: not


def test_label_hysteresis_and_minimum_dwell():
    from serow_lcd.sim.labels import LabelThresholds, min_dwell

    n = 40
    f = np.tile([0.0, 0.0, 800.0], (n, 1))
    v = np.zeros((n, 3))
    v[10:30, 0] = 0.06    # above v_max (0.05) but below 1.5 v_max: a stable foot stays stable ...
    v[20, 0] = 0.2        # ... until it really slides; then it must come back below v_max to be stable again
    lab = contact_labels(f, np.zeros((n, 3)), v, np.zeros((n, 3)), np.ones(n), HL, HW, LabelThresholds(min_run_samples=1))
    assert list(lab[:20]) == [LABEL_STABLE] * 20 and lab[20] == LABEL_SLIP
    assert set(lab[21:30]) == {LABEL_SLIP} and set(lab[30:]) == {LABEL_STABLE}
    plain = contact_labels(f, np.zeros((n, 3)), v, np.zeros((n, 3)), np.ones(n), HL, HW,
                           LabelThresholds(hysteresis=1.0, min_run_samples=1))
    assert set(plain[10:30]) == {LABEL_SLIP}
    # dwell: runs shorter than 3 between two runs of one label take it; longer runs and the ends are kept
    seq = np.array([0, 0, 1, 0, 0, 2, 2, 0, 0, 1, 1, 1, 0, 1], dtype=np.int8)
    assert list(min_dwell(seq, 3)) == [0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1]
    assert list(min_dwell(seq, 1)) == list(seq)


def test_sensors_section_parses_and_applies(make_log):
    from serow_lcd.sim.sensors import RealSensorEffects

    sc = parse_scenario({"name": "x", "sensors": {"foot_imu_gyro_noise_rad_s": 0.05, "stamp_jitter_s": 0.0003,
                                                   "ft_force_offset_n": 10.0, "ft_scale_std": 0.02}})
    assert sc.sensors == RealSensorEffects(foot_imu_gyro_noise_rad_s=0.05, stamp_jitter_s=0.0003,
                                           ft_force_offset_n=10.0, ft_scale_std=0.02)
    with pytest.raises(ConfigError, match="sensors: unknown key.*gyro_noise"):
        parse_scenario({"name": "x", "sensors": {"gyro_noise": 1.0}})
    with pytest.raises(ConfigError, match="sensors.stamp_jitter_s"):
        parse_scenario({"name": "x", "sensors": {"stamp_jitter_s": -1.0}})
    assert parse_scenario({"name": "x"}).sensors is None
    log = make_log(duration_s=2.0)
    streams = dict(base_imu=log.base_imu, joints=log.joints, ft=log.ft, foot_imu=log.foot_imu)
    out = sc.sensors.apply(streams, np.random.default_rng(0))
    d_gyro = out["foot_imu"]["left"].omega - log.foot_imu["left"].omega
    assert 0.045 < d_gyro.std() < 0.055
    d_f = out["ft"]["left"].force - log.ft["left"].force
    assert np.ptp(d_f - d_f.mean(axis=0), axis=0).max() > 0  # gain error: not a pure offset
    for s0, s1 in ((log.base_imu, out["base_imu"]), (log.joints, out["joints"])):
        dt = (s1.t_ns - s0.t_ns) * 1e-9
        assert np.all(dt >= 0) and 0.00018 < dt.mean() < 0.0003 and np.all(np.diff(s1.t_ns) > 0)  # mean 0.8 std
    assert np.array_equal(out["base_imu"].omega, log.base_imu.omega) and np.array_equal(out["joints"].q, log.joints.q)
