"""Walking pattern and whole-body control: placo's walk pattern generator (footstep plan, LIPM CoM via a
jerk-planned ZMP trajectory, swing-foot splines) and kinematics solver, with DCM feedback from the measured
state, tracked in MuJoCo by stiff joint PD plus bias compensation (:class:`JointPD`).

Units: SI; frames: world z up. The placo model is the same URDF as MuJoCo's and Pinocchio's.
"""
from __future__ import annotations

import math
import os
import sys
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from ..geometry import so3
from ..geometry.frames import GRAVITY_M_S2
from ..robot import Robot
from .model import prepared_urdf


@contextmanager
def _quiet_stderr():
    """placo prints warnings about frames it does not need (head, trunk spacing) to C stderr; hide them."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, ValueError, OSError):
        yield
        return
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        sys.stderr.flush()
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


@dataclass
class GaitParams:
    """Walking parameters (s, m, rad)."""

    step_duration_s: float = 0.8          # single + double support of one step
    double_support_ratio: float = 0.25    # share of the step in double support
    com_height_m: float = 0.86            # CoM height above the soles while walking
    feet_spacing_m: float = 0.17
    foot_height_m: float = 0.05           # swing-foot apex
    foot_rise_ratio: float = 0.4          # share of the swing spent rising / descending vertically (placo)
    max_dx_forward_m: float = 0.26        # per step
    max_dx_backward_m: float = 0.12
    max_dy_m: float = 0.08
    max_dtheta_rad: float = 0.25
    zmp_margin_m: float = 0.02
    dcm_gain: float = 1.0                 # CoM target correction per metre of DCM error (against the error)
    dcm_max_m: float = 0.08               # clip of the correction
    dcm_filter_s: float = 0.03            # first-order low-pass time constant of the correction
    reanchor: bool = True                 # match the IK's foot placement to the measured one at touchdown
    reanchor_max_m: float = 0.15
    reanchor_blend_s: float = 0.04        # a new anchor offset is blended in over this time (no torque step)
    startend_double_support_ratio: float = 2.0
    planned_steps: int = 4
    swing_feedback_gain: float = 1.0      # swing-foot target shift per metre of measured relative-placement error
    swing_feedback_start: float = 0.4     # ... from this share of the swing on (0 to 1), ramped in
    swing_feedback_max_m: float = 0.05
    flat_landing: bool = True             # swing sole kept flat in the world despite the measured trunk tilt
    flat_landing_blend_s: float = 0.1     # ramp of that correction after lift-off
    flat_landing_gain: float = 15.0       # 1/s: integral feedback of the measured swing-sole tilt on top of it
    ankle_kp_low: float = 1500.0          # ankle stiffness (N m/rad) of a foot that does not carry the robot alone
    ankle_load_soft: float = 0.55         # share of the weight on a foot below which its ankle is soft ...
    ankle_load_full: float = 0.85         # ... and from which it is fully stiff (single support)
    load_feedforward: float = 1.0         # share of the planned contact wrench fed forward into the stance-leg torques
    replan_interval_s: float = 0.4       # at most one replan per interval (the jerk-planner QP is the costly part)


@dataclass
class Command:
    """A walking command: base velocity in the robot's heading frame (m/s, m/s, rad/s)."""

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0


LEG_PREFIX = ("leg_",)


class Walker:
    """placo walk pattern generator plus kinematics solver, stepped every control tick ``dt_s``.

    ``step(t, measured)`` returns the joint position and velocity targets (robot.joint_names order).
    ``measured`` carries the measured CoM, CoM velocity and sole positions (world frame) for DCM feedback.
    """

    def __init__(self, robot: Robot, gait: GaitParams, dt_s: float = 0.001):
        import placo

        self.placo = placo
        self.gait = gait
        self.dt = dt_s
        self.names = list(robot.joint_names)
        with _quiet_stderr():
            self.pr = placo.HumanoidRobot(str(prepared_urdf(robot.config.source or robot.config.name)))
        pr = self.pr
        q_ref = robot.reference_joints()
        for n, v in zip(self.names, q_ref):
            pr.set_joint(n, float(v))
        pr.update_kinematics()
        p = placo.HumanoidParameters()
        step = gait.step_duration_s
        p.single_support_duration = step * (1.0 - gait.double_support_ratio)
        p.single_support_timesteps = 10
        p.double_support_ratio = gait.double_support_ratio / (1.0 - gait.double_support_ratio)
        p.startend_double_support_ratio = gait.startend_double_support_ratio
        p.planned_timesteps = 10 * 2 * gait.planned_steps
        p.walk_com_height = gait.com_height_m
        p.walk_foot_height = gait.foot_height_m
        p.walk_trunk_pitch = 0.0
        p.walk_foot_rise_ratio = gait.foot_rise_ratio
        p.foot_length = float(robot.config.feet["left"].length_m)
        p.foot_width = float(robot.config.feet["left"].width_m)
        p.feet_spacing = gait.feet_spacing_m
        p.zmp_margin = gait.zmp_margin_m
        p.foot_zmp_target_x = 0.0
        p.foot_zmp_target_y = 0.0
        p.walk_max_dtheta = gait.max_dtheta_rad
        p.walk_max_dy = gait.max_dy_m
        p.walk_max_dx_forward = gait.max_dx_forward_m
        p.walk_max_dx_backward = gait.max_dx_backward_m
        self.params = p
        self.omega = math.sqrt(GRAVITY_M_S2 / gait.com_height_m)
        solver = placo.KinematicsSolver(pr)
        solver.enable_velocity_limits(True)
        solver.dt = dt_s
        tasks = placo.WalkTasks()
        tasks.initialize_tasks(solver, pr)
        upper = {n: float(v) for n, v in zip(self.names, q_ref) if not n.startswith(LEG_PREFIX)}
        jt = solver.add_joints_task()
        jt.set_joints(upper)
        jt.configure("upper_body_posture", "soft", 1.0)
        solver.add_regularization_task(1e-6)
        self.solver, self.tasks = solver, tasks
        with _quiet_stderr():
            tasks.reach_initial_pose(np.eye(4), gait.feet_spacing_m, gait.com_height_m, 0.0)
        self.planner = placo.FootstepsPlannerRepetitive(p)
        self.wpg = placo.WalkPatternGenerator(pr, p)
        self.command = Command()
        self._configure_planner()
        T_l = placo.flatten_on_floor(pr.get_T_world_left())
        T_r = placo.flatten_on_floor(pr.get_T_world_right())
        steps = self.planner.plan(placo.HumanoidRobot_Side.left, T_l, T_r)
        supports = placo.FootstepsPlanner.make_supports(steps, 0.0, True, p.has_double_support(), True)
        self.traj = self.wpg.plan(supports, pr.com_world(), 0.0)
        self.last_replan = 0.0
        self.t = 0.0
        self.q_idx = np.array([pr.get_joint_offset(n) for n in self.names])
        self.v_idx = np.array([pr.get_joint_v_offset(n) for n in self.names])
        self.dcm_correction = np.zeros(2)
        # foot re-anchoring: planar offsets (dx, dy, dyaw) of each foot's IK target from the plan
        self._offset = {"left": np.zeros(3), "right": np.zeros(3)}
        self._fade = {"left": None, "right": None}   # (t_liftoff, duration) while an offset fades out in swing
        self._blend = {"left": None, "right": None}  # time a new offset started blending in
        self._reanchor_pending = None                # (landed, stance, t) between planned and measured touchdown
        self._phase = "both"
        self._stance_offset = np.zeros(2)
        self._tilt_phase = "both"
        self._swing_shift_foot = None                # swing foot steered by _swing_feedback, and its shift (m)
        self._swing_shift = np.zeros(2)
        self._swing_shift_fade = {"left": None, "right": None}
        self._t_lift = {"left": None, "right": None}   # lift-off time of the foot in swing
        self._t_land = {"left": None, "right": None}   # touchdown time while the landed foot's correction fades
        self._tilt_rv = {"left": np.zeros(3), "right": np.zeros(3)}   # swing-foot tilt correction (rotation vector)
        self._pending_land = None   # foot whose planned landing has come but that carries no weight yet
        self._tilt_int = {"left": np.zeros(3), "right": np.zeros(3)}  # integral of the measured swing-sole tilt

    # ----- initial posture
    def initial_state(self):
        """Base pose (p_wb, quat xyzw) and joint positions of the kinematic model's starting posture."""
        T = self.pr.get_T_world_fbase()
        q = self.pr.state.q
        return T[:3, 3].copy(), so3.R_to_quat_xyzw(T[:3, :3]), q[self.q_idx].copy()

    def set_command(self, cmd: Command) -> None:
        self.command = cmd

    def _configure_planner(self) -> None:
        g, c = self.gait, self.command
        T = g.step_duration_s
        dx = float(np.clip(c.vx * T, -g.max_dx_backward_m, g.max_dx_forward_m))
        dy = float(np.clip(c.vy * T, -g.max_dy_m, g.max_dy_m))
        dth = float(np.clip(c.wz * T, -g.max_dtheta_rad, g.max_dtheta_rad))
        self.planner.configure(dx, dy, dth, g.planned_steps)

    def upcoming_supports(self):
        """The planned supports of the current trajectory (placo objects)."""
        return self.traj.get_supports()

    def step(self, measured: dict | None = None):
        """Advance one tick: replan if possible, apply DCM feedback, solve the IK.
        Returns ``(q_des, v_des)`` in robot.joint_names order."""
        t = self.t + self.dt
        tr = self.traj
        if t - self.last_replan > self.gait.replan_interval_s and self.wpg.can_replan_supports(tr, t):
            self._configure_planner()
            supports = self.wpg.replan_supports(self.planner, tr, t, self.last_replan)
            self.traj = self.wpg.replan(supports, tr, t)
            self.last_replan = t
            tr = self.traj
        self.tasks.update_tasks_from_trajectory(tr, t)
        if measured is not None and self.gait.reanchor:
            self._reanchor(tr, t, measured)
        if measured is not None and self.gait.swing_feedback_gain > 0:
            self._swing_feedback(tr, t, measured)
        if measured is not None and self.gait.flat_landing and "R_base" in measured:
            self._flat_landing(tr, t, measured["R_base"], measured.get("R_sole"), measured.get("fz_sole"))
        if measured is not None and self.gait.dcm_gain > 0:
            raw = self._dcm_correction(tr, t, measured)
            a = min(1.0, self.dt / self.gait.dcm_filter_s) if self.gait.dcm_filter_s > 0 else 1.0
            self.dcm_correction = self.dcm_correction + a * (raw - self.dcm_correction)
            tgt = np.array(self.tasks.com_task.target_world)
            tgt[:2] += self.dcm_correction + self._stance_offset
            self.tasks.com_task.target_world = tgt
        self.pr.update_kinematics()
        self.solver.solve(True)
        if not tr.support_is_both(t):
            self.pr.update_support_side(str(tr.support_side(t)))
            self.pr.ensure_on_floor()
        self.t = t
        return self.pr.state.q[self.q_idx].copy(), self.pr.state.qd[self.v_idx].copy()

    def _swing_feedback(self, tr, t, measured) -> None:
        """Steer the swing foot by its measured placement relative to the stance foot.

        The IK places the swing foot relative to its own (kinematic) trunk; the simulated trunk moves a little
        differently (stance-leg compliance, DCM corrections), so the real swing foot drifted relative to the
        stance foot and touched down still moving at about 0.1 m/s, a skid. In the second part of the swing the
        swing foot's IK target is shifted by ``swing_feedback_gain`` times the error between the planned and
        the measured swing-sole position relative to the stance sole (in the stance sole's heading frame),
        ramped in from ``swing_feedback_start`` of the swing; the shift is held at touchdown and fades out
        while the re-anchoring offset blends in."""
        both = tr.support_is_both(t)
        for foot in ("left", "right"):
            if self._swing_shift_fade[foot] is not None:
                t0, sh = self._swing_shift_fade[foot]
                a = 1.0 - (t - t0) / max(self.gait.reanchor_blend_s, 1e-6)
                if a <= 0.0:
                    self._swing_shift_fade[foot] = None
                else:
                    task = self.tasks.left_foot_task if foot == "left" else self.tasks.right_foot_task
                    M = np.array(task.T_world_frame)
                    M[:2, 3] += a * sh
                    task.T_world_frame = M
        if both:
            sw = self._swing_shift_foot
            if sw is not None:
                # touchdown planned: keep the shift until the foot carries weight, then fade it out
                fz = measured.get("fz_sole", {}).get(sw, 1e9)
                task = self.tasks.left_foot_task if sw == "left" else self.tasks.right_foot_task
                if fz > 20.0 or self._reanchor_pending is None:
                    self._swing_shift_fade[sw] = (t, self._swing_shift.copy())
                    self._swing_shift_foot = None
                    M = np.array(task.T_world_frame)
                    M[:2, 3] += self._swing_shift
                    task.T_world_frame = M
                else:
                    M = np.array(task.T_world_frame)
                    M[:2, 3] += self._swing_shift
                    task.T_world_frame = M
            return
        stance = "left" if str(tr.support_side(t)) == "left" else "right"
        swing = "right" if stance == "left" else "left"
        t0, t1 = tr.get_part_t_start(t), tr.get_part_t_end(t)
        u = (t - t0) / max(t1 - t0, 1e-6)
        g = self.gait
        w = _clip((u - g.swing_feedback_start) / 0.1, 0.0, 1.0)
        task_sw = self.tasks.left_foot_task if swing == "left" else self.tasks.right_foot_task
        task_st = self.tasks.left_foot_task if stance == "left" else self.tasks.right_foot_task
        if self._swing_shift_foot != swing:
            self._swing_shift_foot = swing
            self._swing_shift = np.zeros(2)
        if w <= 0.0:
            return
        M_sw, M_st = np.array(task_sw.T_world_frame), np.array(task_st.T_world_frame)
        y_p = _yaw(M_st[:3, :3])
        r_p = _rz(-y_p)[:2, :2] @ (M_sw[:2, 3] - M_st[:2, 3])
        Rm = measured["R_sole"][stance]
        y_m = _yaw(Rm)
        r_m = _rz(-y_m)[:2, :2] @ (measured["p_sole"][swing][:2] - measured["p_sole"][stance][:2])
        sh = _rz(y_p)[:2, :2] @ (w * g.swing_feedback_gain * (r_p - r_m))
        n = float(np.linalg.norm(sh))
        if n > g.swing_feedback_max_m:
            sh *= g.swing_feedback_max_m / n
        self._swing_shift = sh
        M_sw[:2, 3] += sh
        task_sw.T_world_frame = M_sw

    def _flat_landing(self, tr, t, R_wb_meas, R_sole_meas=None, fz_meas=None) -> None:
        """Keep the swing sole flat in the simulator's world.

        The IK computes the swing leg for its own trunk orientation; the simulated trunk leans by a degree or
        two from it (stance-leg compliance), which tilts the swing foot by as much and made it land on the heel
        edge. The swing foot's IK target is rotated by the trunk tilt error (IK tilt times measured tilt
        inverse, yaw removed), ramped in after lift-off; after touchdown the correction fades out over the
        double support (the foot is then held by the floor; a foot that lands late keeps its swing correction
        until it carries more than 20 N). The remaining tilt of the swing sole (measured in
        the simulator) is integrated into the correction (``flat_landing_gain``, clipped at 3 degrees)."""
        both = tr.support_is_both(t)
        phase = "both" if both else str(tr.support_side(t))
        if phase != self._tilt_phase:
            if not both:
                swing = "right" if phase == "left" else "left"
                self._t_lift[swing], self._t_land[swing] = t, None
                self._tilt_int[swing] = np.zeros(3)
            elif self._tilt_phase in ("left", "right"):
                self._pending_land = "right" if self._tilt_phase == "left" else "left"
            self._tilt_phase = phase
        landed = self._pending_land
        if landed is not None and (not both or t - self._t_lift[landed] > self.gait.step_duration_s
                                   or float(fz_meas.get(landed, 1e9) if fz_meas else 1e9) > 20.0):
            # the planned landing is over when the foot actually carries weight (it may touch down late)
            self._t_lift[landed], self._t_land[landed] = None, t
            self._pending_land = None
        R_ik = np.asarray(self.pr.get_T_world_fbase())[:3, :3]
        y1 = _yaw(R_ik)
        T1 = _rz(-y1) @ R_ik
        T2 = _rz(-_yaw(R_wb_meas)) @ R_wb_meas
        C = _rz(y1) @ T1 @ T2.T @ _rz(-y1)
        rv = so3.log(C)
        ds = max(float(self.params.double_support_duration()), 1e-3)
        for foot, task in (("left", self.tasks.left_foot_task), ("right", self.tasks.right_foot_task)):
            if self._t_lift[foot] is not None:          # swing: follow the current tilt error
                w = min(1.0, (t - self._t_lift[foot]) / max(self.gait.flat_landing_blend_s, 1e-3))
                if R_sole_meas is not None and self.gait.flat_landing_gain > 0:
                    Rm = R_sole_meas[foot]
                    ym = _yaw(Rm)
                    e = so3.log(_rz(ym) @ (_rz(-ym) @ Rm).T @ _rz(-ym))     # rotation that flattens the sole
                    e = _rz(y1 - _yaw(R_wb_meas)) @ e                       # simulator axes -> IK axes
                    e[2] = 0.0
                    ti = self._tilt_int[foot] + w * self.gait.flat_landing_gain * self.dt * e
                    n = float(np.linalg.norm(ti))
                    self._tilt_int[foot] = ti if n <= 0.05 else ti * (0.05 / n)
                self._tilt_rv[foot] = w * rv + self._tilt_int[foot]
                C_f = so3.exp(self._tilt_rv[foot])
            elif self._t_land[foot] is not None:        # landed: fade the correction held at touchdown
                w = max(0.0, 1.0 - (t - self._t_land[foot]) / ds)
                if w == 0.0:
                    self._t_land[foot] = None
                    self._tilt_rv[foot] = np.zeros(3)
                    continue
                C_f = so3.exp(w * self._tilt_rv[foot])
            else:
                continue
            M = np.array(task.T_world_frame)
            M[:3, :3] = C_f @ M[:3, :3]
            task.T_world_frame = M

    def planned_loads(self, mass_kg: float, half_length_m: float, half_width_m: float) -> dict:
        """The contact wrench the plan expects on each foot now, in that sole's frame (flat foot).

        The total force is ``m (g + c_ddot)`` of the planned CoM acceleration, applied at the planned ZMP: in
        single support on the stance foot (centre of pressure = the ZMP in the sole frame, clipped 1 cm inside
        the sole), in double support split between the soles by the position of the ZMP along the segment
        joining them. Returns ``{foot: (f_sole (3,) N, tau_sole (3,) N m about the sole origin)}`` for the
        loaded feet."""
        tr, t = self.traj, self.t
        a = np.asarray(tr.get_a_world_CoM(t), dtype=float)
        f_w = mass_kg * np.array([a[0], a[1], GRAVITY_M_S2 + a[2]])
        zmp = np.asarray(tr.get_p_world_ZMP(t, self.omega), dtype=float)
        T = {"left": tr.get_T_world_left(t), "right": tr.get_T_world_right(t)}
        if tr.support_is_both(t):
            pl, pr = T["left"][:2, 3], T["right"][:2, 3]
            seg = pr - pl
            s = _clip(np.dot(zmp - pl, seg) / max(float(np.dot(seg, seg)), 1e-9), 0.0, 1.0)
            shares = {"left": (1.0 - s, None), "right": (s, None)}
        else:
            side = "left" if str(tr.support_side(t)) == "left" else "right"
            shares = {side: (1.0, zmp)}
        out = {}
        for foot, (alpha, z) in shares.items():
            if alpha <= 0.0:
                continue
            R = T[foot][:3, :3]
            f_s = R.T @ (alpha * f_w)
            if z is None:
                out[foot] = (f_s, np.zeros(3))
                continue
            rx, ry = R.T[:2, :2] @ (z - T[foot][:2, 3])
            lx, ly = half_length_m - 0.01, half_width_m - 0.01
            rx, ry = min(max(float(rx), -lx), lx), min(max(float(ry), -ly), ly)
            # moment of the force at the CoP (rx, ry, 0) about the sole origin: r x f
            out[foot] = (f_s, np.array([ry * f_s[2], -rx * f_s[2], rx * f_s[1] - ry * f_s[0]]))
        return out

    def _reanchor(self, tr, t, measured) -> None:
        """Keep the IK's relative foot placement equal to the measured one while both feet are down.

        At each touchdown the landed foot's IK target is moved (in x, y, yaw) so that its pose relative to the
        other foot's target equals the measured relative pose of the two soles; otherwise a landing error or a
        slip makes the stiff legs fight in double support and drag a foot across the floor. The offset is
        kept while the foot is down and fades out during its next swing, so it lands where the plan says."""
        both = tr.support_is_both(t)
        phase = "both" if both else str(tr.support_side(t))
        prev = self._phase
        if phase != prev:
            if both and prev in ("left", "right"):
                self._reanchor_pending = ("right" if prev == "left" else "left", prev, t)
            elif not both:
                swing = "right" if phase == "left" else "left"
                self._fade[swing] = (t, max(self.params.single_support_duration, 1e-3))
                self._reanchor_pending = None
            self._phase = phase
        pend = self._reanchor_pending
        if pend is not None:
            landed, stance, t_plan = pend
            fz = measured.get("fz_sole", {}).get(landed, 1e9)
            if fz > 20.0 or t - t_plan > 0.5 * float(self.params.double_support_duration()):
                # the foot carries weight: anchor its target where it is, blended in over reanchor_blend_s
                self._set_offset(tr, t, landed, stance, measured)
                self._fade[landed] = None
                self._blend[landed] = t
                self._reanchor_pending = None
        for foot, task in (("left", self.tasks.left_foot_task), ("right", self.tasks.right_foot_task)):
            off = self._offset[foot]
            if self._blend[foot] is not None:
                b = (t - self._blend[foot]) / max(self.gait.reanchor_blend_s, 1e-6)
                if b >= 1.0:
                    self._blend[foot] = None
                else:
                    off = off * b
            if self._fade[foot] is not None:
                t0, T = self._fade[foot]
                a = max(0.0, 1.0 - (t - t0) / T)
                off = off * a
                if a == 0.0:
                    self._offset[foot] = np.zeros(3)
                    self._fade[foot] = None
            if not (off[0] or off[1] or off[2]):
                continue
            M = np.array(task.T_world_frame)
            M[:2, 3] += off[:2]
            M[:3, :3] = _rz(off[2]) @ M[:3, :3]
            task.T_world_frame = M
        if both:
            self._stance_offset = 0.5 * (self._eff_offset("left") + self._eff_offset("right"))[:2]
        else:
            self._stance_offset = self._eff_offset(phase)[:2]

    def _eff_offset(self, foot) -> np.ndarray:
        return np.zeros(3) if self._fade[foot] is not None else self._offset[foot]

    def _set_offset(self, tr, t, landed, stance, measured) -> None:
        T_st = tr.get_T_world_left(t) if stance == "left" else tr.get_T_world_right(t)
        T_ld = tr.get_T_world_left(t) if landed == "left" else tr.get_T_world_right(t)
        o_st = self._eff_offset(stance)
        p_st = T_st[:2, 3] + o_st[:2]
        yaw_st = _yaw(T_st[:3, :3]) + o_st[2]
        pm_st, pm_ld = measured["p_sole"][stance][:2], measured["p_sole"][landed][:2]
        ym_st, ym_ld = _yaw(measured["R_sole"][stance]), _yaw(measured["R_sole"][landed])
        r = _rz(-ym_st)[:2, :2] @ (pm_ld - pm_st)
        p_des = p_st + _rz(yaw_st)[:2, :2] @ r
        yaw_des = yaw_st + _wrap(ym_ld - ym_st)
        off = np.array([p_des[0] - T_ld[0, 3], p_des[1] - T_ld[1, 3], _wrap(yaw_des - _yaw(T_ld[:3, :3]))])
        lim = self.gait.reanchor_max_m
        n = np.linalg.norm(off[:2])
        if n > lim:
            off[:2] *= lim / n
        off[2] = float(np.clip(off[2], -0.2, 0.2))
        self._offset[landed] = off

    def _support_ref_and_meas(self, tr, t, measured):
        T_l, T_r = tr.get_T_world_left(t), tr.get_T_world_right(t)
        if tr.support_is_both(t):
            p_ref = 0.5 * (T_l[:3, 3] + T_r[:3, 3])
            yaw_ref = _yaw(T_l[:3, :3] @ _rz(0.5 * _wrap(_yaw(T_r[:3, :3]) - _yaw(T_l[:3, :3]))))
            p_m = 0.5 * (measured["p_sole"]["left"] + measured["p_sole"]["right"])
            yaw_m = _yaw(measured["R_sole"]["left"] @ _rz(0.5 * _wrap(_yaw(measured["R_sole"]["right"]) - _yaw(measured["R_sole"]["left"]))))
        else:
            side = "left" if str(tr.support_side(t)) == "left" else "right"
            T = T_l if side == "left" else T_r
            p_ref, yaw_ref = T[:3, 3], _yaw(T[:3, :3])
            p_m, yaw_m = measured["p_sole"][side], _yaw(measured["R_sole"][side])
        return p_ref, yaw_ref, p_m, yaw_m

    def _dcm_correction(self, tr, t, measured) -> np.ndarray:
        """DCM error measured from the support foot, mapped into the plan's frame; returns the CoM-target shift."""
        w = self.omega
        xi_ref = tr.get_p_world_CoM(t)[:2] + tr.get_v_world_CoM(t)[:2] / w
        xi_m = measured["com"][:2] + measured["com_vel"][:2] / w
        p_ref, yaw_ref, p_m, yaw_m = self._support_ref_and_meas(tr, t, measured)
        R = _rz(yaw_ref - yaw_m)[:2, :2]
        e = R @ (xi_m - p_m[:2]) - (xi_ref - p_ref[:2])
        corr = -self.gait.dcm_gain * e
        n = np.linalg.norm(corr)
        if n > self.gait.dcm_max_m:
            corr *= self.gait.dcm_max_m / n
        return corr


def _clip(x, lo: float, hi: float) -> float:
    """``float(np.clip(x, lo, hi))`` of a scalar, without numpy's call overhead (the same value)."""
    return float(min(max(x, lo), hi))


def _yaw(R) -> float:
    return math.atan2(R[1, 0], R[0, 0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class JointPD:
    """Stiff joint PD plus MuJoCo's bias forces (gravity, Coriolis: ``qfrc_bias``) plus an optional torque
    feedforward, clipped to the URDF effort limits. Gains in N m/rad and N m s/rad.

    The ankle joints (pitch and roll, ``leg_*_5/6``) of each foot have a variable stiffness
    (:meth:`set_ankle_stiffness`): between ``kp_ankle_low`` and ``kp_legs``, damping scaled with the square
    root of the stiffness."""

    def __init__(self, robot: Robot, kp_legs: float = 5000.0, kd_legs: float = 100.0,
                 kp_upper: float = 2000.0, kd_upper: float = 20.0, kp_ankle_low: float | None = None):
        names = robot.joint_names
        legs = np.array([n.startswith(LEG_PREFIX) for n in names])
        self.kp = np.where(legs, kp_legs, kp_upper)
        self.kd = np.where(legs, kd_legs, kd_upper)
        self.kp_legs, self.kd_legs = kp_legs, kd_legs
        self.kp_ankle_low = kp_legs if kp_ankle_low is None else float(kp_ankle_low)
        self.ankles = {}
        self._ankle_s = {}
        for foot in ("left", "right"):
            idx = [i for i, n in enumerate(names) if n in (f"leg_{foot}_5_joint", f"leg_{foot}_6_joint")]
            if idx:
                self.ankles[foot] = np.array(idx)
        lim = np.asarray(robot.model.effortLimit[6:], dtype=float)
        self.tau_max = np.where(lim > 0, lim, np.inf)
        self._tau_min = -self.tau_max

    def set_ankle_stiffness(self, foot: str, s: float) -> None:
        """Ankle stiffness of ``foot``: ``s`` = 0 gives ``kp_ankle_low``, 1 the full leg stiffness."""
        idx = self.ankles.get(foot)
        if idx is None:
            return
        s = min(max(float(s), 0.0), 1.0)
        if self._ankle_s.get(foot) == s:
            return
        self._ankle_s[foot] = s
        kp = self.kp_ankle_low + s * (self.kp_legs - self.kp_ankle_low)
        self.kp[idx] = kp
        self.kd[idx] = self.kd_legs * math.sqrt(kp / self.kp_legs)

    def torques(self, q, v, q_des, v_des, bias, tau_ff=None) -> np.ndarray:
        tau = self.kp * (q_des - q) + self.kd * (v_des - v) + bias
        if tau_ff is not None:
            tau = tau + tau_ff
        return np.minimum(np.maximum(tau, self._tau_min), self.tau_max)   # np.clip, without its overhead
