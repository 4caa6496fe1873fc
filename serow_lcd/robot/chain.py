"""Compiled forward kinematics of a fixed-base tree of 1-DoF joints: the frame poses and LOCAL_WORLD_ALIGNED
Jacobians that Pinocchio's ``computeJointJacobians`` + ``updateFramePlacement`` + ``getFrameJacobian`` give,
in one numba call on preallocated arrays (the hot path of :class:`serow_lcd.estimation.models.LegKinematics`
with the ``numba`` back end).

:class:`Chain` reads the tree once from a Pinocchio model (the reduced fixed-base model of
:meth:`serow_lcd.robot.Robot.kinematic_model`): per joint its parent, its placement in the parent
(``R_pj`` (3,3), ``p_pj`` (3,) m), its kind (revolute or prismatic) and unit axis (joint frame); per frame
its parent joint and placement. The kernel :func:`frames_and_jacobians` then evaluates, per joint ``i`` with
parent ``p``, Pinocchio's own recursion and association order

    R_wi = R_wp (R_pj R_q),   p_wi = p_wp + R_wp (p_pj + R_pj t_q)

(``R_q``, ``t_q`` the joint's motion: a rotation about the axis, or a translation along it), the frame poses
``R_wf = R_wi R_if``, ``p_wf = p_wi + R_wi p_if``, and each Jacobian column of a joint ``j`` on the frame's
support: a revolute joint ``[p_wj x w_j - p_wf x w_j; w_j]`` with ``w_j = R_wj a_j`` the axis in the root frame,
a prismatic joint ``[R_wj a_j; 0]`` (zero for the joints off the support). The results equal Pinocchio's to
round-off (tests/unit/test_robot_chain.py checks 1e-12 on TALOS, iCub and a tree with every joint type): on
TALOS bit for bit (its joint placements are axis-aligned), on iCub within an ulp (Eigen's 3x3 products round
differently from these sums where a placement rotates).

Only models whose joints all have one configuration variable and one velocity (revolute ``JointModelR{X,Y,Z}``
and ``JointModelRevoluteUnaligned``, prismatic ``JointModelP{X,Y,Z}`` and ``JointModelPrismaticUnaligned``) are
handled: :meth:`Chain.from_model` returns None for any other (continuous joints, spherical, free flyers...),
and the caller keeps Pinocchio.
"""
from __future__ import annotations

import math

import numpy as np

from ..jit import njit

REVOLUTE, PRISMATIC, REVOLUTE_X = 0, 1, 2  # REVOLUTE_X + k: revolute about the joint frame's axis k (RX/RY/RZ)
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


class Chain:
    """The joint tree of a fixed-base Pinocchio model packed for :func:`fk` (see the module docstring): ``ints``
    ``[n_joints, n_frames, parents (n_joints), kinds (n_joints), frame_joint (n_frames)]`` and ``floats``
    ``[axes (3 n_joints), R_pj (9 n_joints), p_pj (3 n_joints), R_jf (9 n_frames), p_jf (3 n_frames)]``, joint 0
    the root (the model's universe, identity pose). Two flat arrays, so a compiled caller passes them in two
    arguments."""

    def __init__(self, parents, kinds, axes, R_pj, p_pj, frame_joint, R_jf, p_jf):
        n, nf = len(parents), len(frame_joint)
        self.ints = np.concatenate([[n, nf], parents, kinds, frame_joint]).astype(np.int64)
        self.floats = np.concatenate([np.ravel(axes), np.ravel(R_pj), np.ravel(p_pj), np.ravel(R_jf),
                                      np.ravel(p_jf)]).astype(np.float64)
        self.nv, self.n_frames = n - 1, nf
        self.work_size = 12 * n  # per joint R_wi (9), p_wi (3)
        self._work = np.empty(self.work_size)

    @classmethod
    def from_model(cls, model, frame_ids) -> "Chain | None":
        """The chain of a Pinocchio ``model`` for the frames ``frame_ids``; None when a joint is not a 1-DoF
        revolute or prismatic joint, or the velocity and configuration indices are not the joint order."""
        n = model.njoints
        parents, kinds = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
        axes, R_pj, p_pj = np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3))
        for i in range(1, n):
            j = model.joints[i]
            name = j.shortname()
            if j.nq != 1 or j.nv != 1 or j.idx_q != i - 1 or j.idx_v != i - 1:
                return None
            if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
                axis = np.asarray(j.extract().axis, dtype=float)
                kind = REVOLUTE if "Revolute" in name else PRISMATIC
            elif len(name) == len("JointModelRX") and name[:-2] == "JointModel" and name[-2] in "RP" \
                    and name[-1] in _AXES:
                axis = np.asarray(_AXES[name[-1]])
                kind = REVOLUTE_X + "XYZ".index(name[-1]) if name[-2] == "R" else PRISMATIC
            else:
                return None
            if not abs(float(np.linalg.norm(axis)) - 1.0) < 1e-12:
                return None
            parents[i], kinds[i], axes[i] = model.parents[i], kind, axis
            M = model.jointPlacements[i]
            R_pj[i], p_pj[i] = M.rotation, M.translation
        fj = [model.frames[f].parentJoint for f in frame_ids]
        R_jf = np.stack([model.frames[f].placement.rotation for f in frame_ids])
        p_jf = np.stack([model.frames[f].placement.translation for f in frame_ids])
        return cls(parents, kinds, axes, R_pj, p_pj, fj, R_jf, p_jf)

    def compute(self, q: np.ndarray, H_out: np.ndarray | None = None, J_out: np.ndarray | None = None):
        """Frame poses ``H`` (n_frames, 4, 4) and Jacobians ``J`` (n_frames, 6, nv) for the joint positions
        ``q`` (nv,) rad or m (into ``H_out`` / ``J_out`` when given): ``(H, J)``."""
        H = np.empty((self.n_frames, 4, 4)) if H_out is None else H_out
        J = np.empty((self.n_frames, 6, self.nv)) if J_out is None else J_out
        fk(np.ascontiguousarray(q, dtype=np.float64), self.ints, self.floats, self._work, H, J, True)
        return H, J

    def poses(self, Q: np.ndarray, cols: np.ndarray, H_out: np.ndarray) -> None:
        """Frame poses only, for every row of ``Q`` (M, nq_full): the chain's joints are the columns ``cols``
        of ``Q``; into ``H_out`` (M, n_frames, 4, 4)."""
        fk_poses(np.ascontiguousarray(Q, dtype=np.float64), np.ascontiguousarray(cols, dtype=np.int64), self.ints,
                 self.floats, self._work, H_out)


@njit
def _joint_motion(kind, a, q, R):
    """The joint's own rotation into ``R`` (9,) row-major: ``q`` rad about the unit axis ``a``,
    ``(1 - c) a a^T + c I + s [a]x`` (as Pinocchio evaluates it, term for term), with the exact unit entry of a
    joint about a coordinate axis (RX/RY/RZ); a prismatic joint's rotation is the identity."""
    if kind != PRISMATIC:
        s, c = math.sin(q), math.cos(q)
        t = 1.0 - c
        R[0] = c + t * a[0] * a[0]
        R[4] = c + t * a[1] * a[1]
        R[8] = c + t * a[2] * a[2]
        R[1] = t * a[0] * a[1] - s * a[2]
        R[3] = t * a[0] * a[1] + s * a[2]
        R[2] = t * a[0] * a[2] + s * a[1]
        R[6] = t * a[0] * a[2] - s * a[1]
        R[5] = t * a[1] * a[2] - s * a[0]
        R[7] = t * a[1] * a[2] + s * a[0]
        if kind >= REVOLUTE_X:
            R[4 * (kind - REVOLUTE_X)] = 1.0
    else:
        for k in range(9):
            R[k] = 1.0 if k % 4 == 0 else 0.0


@njit
def fk_poses(Q, cols, ints, floats, W, H_out):
    """The kernel of :meth:`Chain.poses`."""
    q = np.empty(len(cols))
    J = np.empty((ints[1], 6, 0))
    for r in range(Q.shape[0]):
        for c in range(len(cols)):
            q[c] = Q[r, cols[c]]
        fk(q, ints, floats, W, H_out[r], J, False)


@njit
def fk(q, ints, floats, W, H_out, J_out, jacobians):
    """The kernel of :meth:`Chain.compute` (see the module docstring): ``ints`` / ``floats`` the packed
    chain, ``W`` (12 n_joints,) scratch, ``H_out`` (n_frames, 4, 4), ``J_out`` (n_frames, 6, nv) (not
    written unless ``jacobians``)."""
    n, nf = ints[0], ints[1]
    parents, kinds, frame_joint = ints[2:2 + n], ints[2 + n:2 + 2 * n], ints[2 + 2 * n:2 + 2 * n + nf]
    o_R, o_p = 3 * n, 12 * n
    o_Rf, o_pf = 15 * n, 15 * n + 9 * nf
    W[0:12] = 0.0
    W[0] = W[4] = W[8] = 1.0
    Rq = np.empty(9)
    L = np.empty(9)
    lp = np.empty(3)
    for i in range(1, n):
        pa = parents[i]
        a = floats[3 * i:3 * i + 3]
        _joint_motion(kinds[i], a, q[i - 1], Rq)
        P = floats[o_R + 9 * i:o_R + 9 * i + 9]
        for r in range(3):  # the joint in its parent: R_pj R_q, p_pj + R_pj t_q
            for k in range(3):
                L[3 * r + k] = P[3 * r] * Rq[k] + P[3 * r + 1] * Rq[3 + k] + P[3 * r + 2] * Rq[6 + k]
            lp[r] = floats[o_p + 3 * i + r]
            if kinds[i] == PRISMATIC:  # the translation q a, then into the parent
                qi = q[i - 1]
                lp[r] += P[3 * r] * (a[0] * qi) + P[3 * r + 1] * (a[1] * qi) + P[3 * r + 2] * (a[2] * qi)
        b, c = 12 * pa, 12 * i
        for r in range(3):
            for k in range(3):
                W[c + 3 * r + k] = W[b + 3 * r] * L[k] + W[b + 3 * r + 1] * L[3 + k] + W[b + 3 * r + 2] * L[6 + k]
            W[c + 9 + r] = W[b + 9 + r] + (W[b + 3 * r] * lp[0] + W[b + 3 * r + 1] * lp[1] + W[b + 3 * r + 2] * lp[2])
    for f in range(nf):
        j = frame_joint[f]
        b, Rf, pf = 12 * j, floats[o_Rf + 9 * f:o_Rf + 9 * f + 9], floats[o_pf + 3 * f:o_pf + 3 * f + 3]
        H = H_out[f]
        for r in range(3):
            for k in range(3):
                H[r, k] = W[b + 3 * r] * Rf[k] + W[b + 3 * r + 1] * Rf[3 + k] + W[b + 3 * r + 2] * Rf[6 + k]
            H[r, 3] = W[b + 9 + r] + (W[b + 3 * r] * pf[0] + W[b + 3 * r + 1] * pf[1] + W[b + 3 * r + 2] * pf[2])
            H[3, r] = 0.0
        H[3, 3] = 1.0
        if not jacobians:
            continue
        J = J_out[f]
        J[:, :] = 0.0
        x, y, z = H[0, 3], H[1, 3], H[2, 3]
        while j > 0:  # the joints on the frame's support, from its parent joint to the root
            b, c = 12 * j, j - 1
            a0, a1, a2 = floats[3 * j], floats[3 * j + 1], floats[3 * j + 2]
            u0 = W[b] * a0 + W[b + 1] * a1 + W[b + 2] * a2  # the axis in the root frame
            u1 = W[b + 3] * a0 + W[b + 4] * a1 + W[b + 5] * a2
            u2 = W[b + 6] * a0 + W[b + 7] * a1 + W[b + 8] * a2
            if kinds[j] != PRISMATIC:
                px, py, pz = W[b + 9], W[b + 10], W[b + 11]
                J[0, c] = (py * u2 - pz * u1) - (y * u2 - z * u1)
                J[1, c] = (pz * u0 - px * u2) - (z * u0 - x * u2)
                J[2, c] = (px * u1 - py * u0) - (x * u1 - y * u0)
                J[3, c], J[4, c], J[5, c] = u0, u1, u2
            else:
                J[0, c], J[1, c], J[2, c] = u0, u1, u2
            j = parents[j]
