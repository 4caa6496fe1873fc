"""The MuJoCo world: TALOS (from :mod:`serow_lcd.sim.model`) with box soles on an infinite floor.

Friction patches. The floor is one plane; each sole is a box geom with a higher contact ``priority``, so the
sole's friction coefficient is the one MuJoCo uses for every sole-floor contact. Before each physics step
the physics loop (``sim.api._run``) writes into each sole geom the friction coefficient of the floor patch
under the sole centre (``FrictionMap.mu_at``). This gives unbounded patch layouts (grids, explicit rectangles,
patches under planned footsteps) without thousands of floor geoms; a foot straddling two patches gets the
coefficient under its centre, which is also the ``mu`` its label records.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..geometry.frames import GRAVITY_W
from ..robot import Robot
from .model import prepared_urdf

SOLE_HALF_THICKNESS_M = 0.01
CONTACT_SOLREF = (0.005, 1.0)       # stiffer than MuJoCo's default: feet rock less in stance
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
TORSIONAL_FRICTION_M = 0.005
JOINT_ARMATURE_KG_M2 = 0.1            # reflected rotor inertia of each geared joint (not in the URDF)          # condim 4: torsional friction length scale (m)


_NO_CONTACTS = (np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 9)), np.zeros((0, 6)),
                np.zeros((0, 5)), np.zeros(0, dtype=np.int64))


@dataclass
class FootGeom:
    name: str           # "left", "right"
    geom_id: int
    sole_body: int      # MuJoCo body of the sole frame (left_sole_link...)
    ft_body: int        # MuJoCo body of the F/T frame (leg_left_6_link...)
    sole_site: int
    half_size: np.ndarray  # (3,) m


class World:
    """A compiled MuJoCo model of the robot and the floor, with name lookups and contact read-out."""

    def __init__(self, robot: Robot, timestep_s: float = 0.001):
        cfg = robot.config
        spec = mujoco.MjSpec.from_file(str(prepared_urdf(cfg.source or cfg.name)))
        spec.option.timestep = timestep_s
        spec.option.gravity = GRAVITY_W.tolist()
        spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        spec.body(cfg.base_frame).add_freejoint()
        floor = spec.worldbody.add_geom()
        floor.name = "floor"
        floor.type = mujoco.mjtGeom.mjGEOM_PLANE
        floor.size = [0.0, 0.0, 1.0]
        floor.friction = [1.0, TORSIONAL_FRICTION_M, 0.0001]
        floor.priority = 0
        floor.condim = 4
        floor.solref = list(CONTACT_SOLREF)
        floor.solimp = list(CONTACT_SOLIMP)
        self.feet_cfg = cfg.feet
        for k, f in cfg.feet.items():
            b = spec.body(f.sole_frame)
            g = b.add_geom()
            g.name = f"{k}_sole_box"
            g.type = mujoco.mjtGeom.mjGEOM_BOX
            g.size = [f.length_m / 2, f.width_m / 2, SOLE_HALF_THICKNESS_M]
            g.pos = [0.0, 0.0, SOLE_HALF_THICKNESS_M]   # bottom face on the URDF sole plane
            g.mass = 0.0
            g.friction = [1.0, TORSIONAL_FRICTION_M, 0.0001]
            g.priority = 1
            g.condim = 4
            g.solref = list(CONTACT_SOLREF)
            g.solimp = list(CONTACT_SOLIMP)
            s = b.add_site()
            s.name = f"{k}_sole_site"
            if f.imu_frame and f.imu_frame != f.sole_frame:
                spec.body(f.imu_frame).add_site().name = f"{k}_foot_imu_site"
        spec.body(cfg.imu_frame).add_site().name = "base_imu_site"
        # sensors: MuJoCo's gyro/accelerometer at the IMU sites (accelerometer = specific force, gravity included)
        for name, site in [("base_imu", "base_imu_site")] + [
                (f"{k}_foot_imu", f"{k}_foot_imu_site" if (f.imu_frame and f.imu_frame != f.sole_frame)
                 else f"{k}_sole_site") for k, f in cfg.feet.items()]:
            for typ, suffix in ((mujoco.mjtSensor.mjSENS_GYRO, "gyro"), (mujoco.mjtSensor.mjSENS_ACCELEROMETER, "acc")):
                sn = spec.add_sensor()
                sn.name = f"{name}_{suffix}"
                sn.type = typ
                sn.objtype = mujoco.mjtObj.mjOBJ_SITE
                sn.objname = site
        for j in spec.joints:
            if j.type == mujoco.mjtJoint.mjJNT_HINGE:
                j.armature = JOINT_ARMATURE_KG_M2
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.robot = robot
        # joint maps: robot.joint_names order <-> MuJoCo qpos/dof addresses
        self.joint_names = list(robot.joint_names)
        self.qadr = np.array([m.joint(n).qposadr[0] for n in self.joint_names])
        self.vadr = np.array([m.joint(n).dofadr[0] for n in self.joint_names])
        self.base_body = m.body(cfg.base_frame).id
        self.feet = {}
        for k, f in cfg.feet.items():
            self.feet[k] = FootGeom(name=k, geom_id=m.geom(f"{k}_sole_box").id, sole_body=m.body(f.sole_frame).id,
                                    ft_body=m.body(f.ft_frame).id, sole_site=m.site(f"{k}_sole_site").id,
                                    half_size=np.array([f.length_m / 2, f.width_m / 2, SOLE_HALF_THICKNESS_M]))
        self._geom_foot = np.full(m.ngeom, -1, dtype=np.int64)   # geom id -> index of its foot (-1: no sole)
        for i, fg in enumerate(self.feet.values()):
            self._geom_foot[fg.geom_id] = i
        self._elliptic = m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
        # the usual case: only the soles collide (with the floor), all with one condim: no sorting of contacts
        collide = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        dims = set(m.geom_condim[collide].tolist())
        floor = m.geom("floor").id
        self._all_soles = len(dims) == 1 and all(self._geom_foot[g] >= 0 or g == floor for g in np.flatnonzero(collide))
        self._dim = dims.pop() if len(dims) == 1 else -1
        self._efc_cols = np.arange(self._dim if self._elliptic else 2 * max(self._dim - 1, 1))
        self.imu_site = m.site("base_imu_site").id
        self._sensor_adr = {m.sensor(i).name: (m.sensor_adr[i], m.sensor_dim[i]) for i in range(m.nsensor)}
        self.mass_kg = float(np.sum(m.body_mass))

    # ----- state
    def set_state(self, p_wb, quat_wb_xyzw, q_j, v_wb=None, omega_b=None, v_j=None) -> None:
        d = self.data
        d.qpos[:3] = p_wb
        x, y, z, w = quat_wb_xyzw
        d.qpos[3:7] = (w, x, y, z)
        d.qpos[self.qadr] = q_j
        d.qvel[:] = 0.0
        if v_wb is not None:
            d.qvel[:3] = v_wb
        if omega_b is not None:
            d.qvel[3:6] = omega_b
        if v_j is not None:
            d.qvel[self.vadr] = v_j
        mujoco.mj_forward(self.model, d)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q_j, v_j) in ``robot.joint_names`` order."""
        return self.data.qpos[self.qadr].copy(), self.data.qvel[self.vadr].copy()

    def base_state(self):
        """Ground truth (p_wb, quat_wb xyzw, v_wb world, omega_b base frame) of the free joint."""
        d = self.data
        w, x, y, z = d.qpos[3:7]
        R_wb = d.xmat[self.base_body].reshape(3, 3)
        # free joint: qvel[:3] world linear velocity of the base origin, qvel[3:6] angular velocity in the base frame
        return d.qpos[:3].copy(), np.array([x, y, z, w]), d.qvel[:3].copy(), d.qvel[3:6].copy(), R_wb.copy()

    def sensor_slices(self) -> dict:
        """Each sensor's slice of ``data.sensordata``, by name."""
        return {k: slice(a, a + n) for k, (a, n) in self._sensor_adr.items()}

    # ----- contacts
    def contact_raw(self) -> tuple:
        """Copies of what the sole contacts' forces are computed from, now (MuJoCo's contact order): ``(foot (n,)
        index into the feet, sign (n,) +-1, pos (n, 3) m, frame (n, 9), efc (n, w) the contact's constraint
        forces, mu (n, 5), dim (n,) with 0 for an excluded contact)``; :meth:`decode_contacts` turns any
        concatenation of them into forces."""
        d = self.data
        n = d.ncon
        if n == 0:
            return _NO_CONTACTS
        con = d.contact
        f1 = self._geom_foot[con.geom1]
        on1 = f1 >= 0                   # a sole-sole contact counts for geom1's foot
        foot = np.where(on1, f1, self._geom_foot[con.geom2])
        sign = np.where(on1, -1.0, 1.0)
        adr, dim = con.efc_address, con.dim
        if self._all_soles and dim.min() == self._dim and adr.min() >= 0:   # the usual case, in fewer steps
            return foot, sign, con.pos.copy(), con.frame.copy(), d.efc_force[adr[:, None] + self._efc_cols], \
                con.friction.copy(), dim.copy()
        rows = np.flatnonzero(foot >= 0)
        adr, dim = adr[rows], np.where(adr[rows] >= 0, dim[rows], 0)
        width = int(dim.max()) if self._elliptic else 2 * max(int(dim.max()) - 1, 1)
        efc = d.efc_force[np.clip(adr[:, None] + np.arange(width), 0, max(d.nefc - 1, 0))] if d.nefc else \
            np.zeros((len(rows), width))
        return foot[rows], sign[rows], con.pos[rows], con.frame[rows], efc, con.friction[rows], dim

    def decode_contacts(self, raw: tuple, torsional: bool = True):
        """``(foot (n,), f_w (n, 3) N, tau_w (n, 3) N m or None, pos (n, 3) m)`` of :meth:`contact_raw`'s
        contacts: the force and the torsional moment the floor applies to the sole (world frame) at each contact
        point. The contact-frame forces are decoded as ``mj_contactForce`` does (pyramid edges: normal = their
        sum in order, tangent i = (edge 2i - edge 2i+1) mu_i; elliptic: as stored), for all contacts at once
        (``tests/unit/test_sim_world.py`` checks it bit for bit against ``mj_contactForce``)."""
        foot, sign, pos, frame, efc, mu, dim = raw
        n = len(foot)
        f6 = np.zeros((n, 6))
        nf = 3 + 3 * torsional
        dms = (int(dim[0]),) if n and (dim == dim[0]).all() else np.unique(dim).tolist()
        for dm in dms:
            if dm == 0:
                continue
            sel = slice(None) if len(dms) == 1 else np.flatnonzero(dim == dm)
            if self._elliptic or dm == 1:
                f6[sel, :dm] = efc[sel, :dm]
                continue
            pyr = efc[sel]
            fn = pyr[:, 0] + pyr[:, 1]
            for i in range(2, 2 * (dm - 1)):     # summed in MuJoCo's order
                fn = fn + pyr[:, i]
            f6[sel, 0] = fn
            k = min(dm - 1, nf - 1)
            f6[sel, 1:1 + k] = (pyr[:, 0:2 * k:2] - pyr[:, 1:2 * k:2]) * mu[sel, :k]
        frame_T = frame.reshape(-1, 3, 3).transpose(0, 2, 1)   # contact frame rows: normal, tangents
        s = sign[:, None]
        f_w = s * np.matmul(frame_T, f6[:, :3, None])[:, :, 0]
        tau_w = s * np.matmul(frame_T, f6[:, 3:, None])[:, :, 0] if torsional else None  # about the normal (condim 4)
        return foot, f_w, tau_w, pos

    def contact_forces(self, torsional: bool = True):
        """:meth:`decode_contacts` of the contacts now."""
        return self.decode_contacts(self.contact_raw(), torsional)

    def foot_contact_wrenches(self) -> dict:
        """Per foot: ``(P (n, 3) contact points m, F (n, 3) contact forces N, T (3,) summed torsional moments
        N m)`` the floor applies to the sole, world frame (for moments about any point: :meth:`wrench_about`)."""
        foot, f_w, tau_w, pos = self.contact_forces()
        res = {}
        for i, k in enumerate(self.feet):
            sel = foot == i
            if sel.any():
                res[k] = (pos[sel], f_w[sel], np.sum(tau_w[sel], axis=0))
            else:
                res[k] = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
        return res

    @staticmethod
    def wrench_about(P: np.ndarray, F: np.ndarray, T_free: np.ndarray, p_w: np.ndarray):
        """Total force and moment (world frame) of contact forces F (n,3) at points P (n,3) plus the free torque
        T_free (3,), about the point p_w (3,)."""
        if len(F) == 0:
            return np.zeros(3), T_free.copy()
        r = P - p_w
        m = r[:, [1, 2, 0]] * F[:, [2, 0, 1]] - r[:, [2, 0, 1]] * F[:, [1, 2, 0]]
        return F.sum(axis=0), m.sum(axis=0) + T_free
