"""The simulator's vectorised contact read-out against MuJoCo's own per-contact API, and the recorder's
per-sample wrench sums against the one-sample formula, bit for bit."""
import mujoco
import numpy as np
import pytest

from serow_lcd.sim.api import _wrenches_about
from serow_lcd.sim.walking import GaitParams, JointPD, Walker
from serow_lcd.sim.world import World


@pytest.fixture(scope="module")
def standing(robot):
    """TALOS standing on the floor under joint PD, pushed sideways so the soles carry tangential forces."""
    world = World(robot, 0.001)
    walker = Walker(robot, GaitParams(), 0.002)
    p0, quat0, qj0 = walker.initial_state()
    world.set_state(p0, quat0, qj0)
    return world, JointPD(robot), qj0


def _reference(world):
    """Per sole contact, with mj_contactForce: (foot index, f_w, tau_w, point), as the simulator computed them
    before."""
    m, d = world.model, world.data
    geom_foot = {fg.geom_id: i for i, fg in enumerate(world.feet.values())}
    f6, out = np.zeros(6), []
    for i in range(d.ncon):
        c = d.contact[i]
        if c.geom1 in geom_foot:
            foot, sign = geom_foot[c.geom1], -1.0
        elif c.geom2 in geom_foot:
            foot, sign = geom_foot[c.geom2], 1.0
        else:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        frame = c.frame.reshape(3, 3)
        out.append((foot, sign * (frame.T @ f6[:3]), sign * (frame.T @ f6[3:]), c.pos.copy()))
    return out


def test_contact_forces_equal_mj_contact_force_bit_for_bit(standing):
    world, pd, qj0 = standing
    m, d = world.model, world.data
    checked = tangential = 0
    for tick in range(400):
        d.xfrc_applied[world.base_body, :3] = (0.0, 150.0 * np.sin(tick / 40.0), 0.0)   # sway: shear at the soles
        qj, vj = d.qpos[world.qadr], d.qvel[world.vadr]
        d.qfrc_applied[world.vadr] = pd.torques(qj, vj, qj0, np.zeros_like(qj0), d.qfrc_bias[world.vadr])
        mujoco.mj_step(m, d)
        if tick % 20 != 19:   # (the first ticks may have no contact yet: the kinematic placement touches lightly)
            continue
        ref = _reference(world)
        for general in (False, True):   # the usual case (only soles collide) and the general one
            world._all_soles = not general
            foot, f_w, tau_w, pos = world.contact_forces()
            assert len(foot) == len(ref) > 0
            np.testing.assert_array_equal(foot, [r[0] for r in ref])
            np.testing.assert_array_equal(f_w, np.array([r[1] for r in ref]))
            np.testing.assert_array_equal(tau_w, np.array([r[2] for r in ref]))
            np.testing.assert_array_equal(pos, np.array([r[3] for r in ref]))
        world._all_soles = True
        checked += 1
        tangential += int(np.any(np.abs(f_w[:, :2]) > 1.0))
    assert checked == 20 and tangential > 10


def test_wrenches_about_sum_each_samples_contacts_as_one_sample_does():
    rng = np.random.default_rng(4)
    n_s = 60
    counts = rng.integers(0, 9, n_s)                      # 0 to 8 contacts per sample
    sample = np.repeat(np.arange(n_s), counts)
    P, F, T = (rng.normal(size=(len(sample), 3)) * s for s in (0.1, 300.0, 0.5))
    p_w = rng.normal(size=(n_s, 3))
    f_sum, m_sum = _wrenches_about(sample, P, F, T, p_w, n_s)
    for j in range(n_s):
        sel = sample == j
        Tf = np.sum(T[sel], axis=0) if sel.any() else np.zeros(3)
        f_ref, m_ref = World.wrench_about(P[sel], F[sel], Tf, p_w[j])
        np.testing.assert_array_equal(f_sum[j], f_ref)
        np.testing.assert_array_equal(m_sum[j], m_ref)
