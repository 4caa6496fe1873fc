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
