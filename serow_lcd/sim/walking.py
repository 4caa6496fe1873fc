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
    startend_double_support_ratio: float = 2.0
    planned_steps: int = 4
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
        self.omega = math.sqrt(9.81 / gait.com_height_m)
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
        self._phase = "both"
        self._stance_offset = np.zeros(2)

    # ----- initial posture
    def initial_state(self):
        """Base pose (p_wb, quat xyzw) and joint positions of the kinematic model's starting posture."""
        T = self.pr.get_T_world_fbase()
        from scipy.spatial.transform import Rotation

        q = self.pr.state.q
        return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_quat(), q[self.q_idx].copy()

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
                landed = "right" if prev == "left" else "left"
                self._set_offset(tr, t, landed, prev, measured)
                self._fade[landed] = None
            elif not both:
                swing = "right" if phase == "left" else "left"
                self._fade[swing] = (t, max(self.params.single_support_duration, 1e-3))
            self._phase = phase
        for foot, task in (("left", self.tasks.left_foot_task), ("right", self.tasks.right_foot_task)):
            off = self._offset[foot]
            if self._fade[foot] is not None:
                t0, T = self._fade[foot]
                a = max(0.0, 1.0 - (t - t0) / T)
                off = off * a
                if a == 0.0:
                    self._offset[foot] = np.zeros(3)
                    self._fade[foot] = None
            if not np.any(off):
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


def _yaw(R) -> float:
    return math.atan2(R[1, 0], R[0, 0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class JointPD:
    """Stiff joint PD plus MuJoCo's bias forces (gravity, Coriolis: ``qfrc_bias``), clipped to the URDF
    effort limits. Gains in N m/rad and N m s/rad."""

    def __init__(self, robot: Robot, kp_legs: float = 5000.0, kd_legs: float = 100.0,
                 kp_upper: float = 2000.0, kd_upper: float = 20.0):
        names = robot.joint_names
        legs = np.array([n.startswith(LEG_PREFIX) for n in names])
        self.kp = np.where(legs, kp_legs, kp_upper)
        self.kd = np.where(legs, kd_legs, kd_upper)
        lim = np.asarray(robot.model.effortLimit[6:], dtype=float)
        self.tau_max = np.where(lim > 0, lim, np.inf)

    def torques(self, q, v, q_des, v_des, bias) -> np.ndarray:
        tau = self.kp * (q_des - q) + self.kd * (v_des - v) + bias
        return np.clip(tau, -self.tau_max, self.tau_max)
