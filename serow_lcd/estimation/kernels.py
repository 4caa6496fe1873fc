"""Compiled (numba) kernels of the EKF's inner maths and of the leg-kinematics measurement model.

The ``numba`` back end of :class:`serow_lcd.estimation.ekf.ContactEKF` and
:class:`serow_lcd.estimation.models.LegKinematics` (see :mod:`serow_lcd.jit`). Each kernel computes what
the numpy reference computes, on the filter's packed state vector and preallocated work arrays, with the
structure of the matrices written out instead of generic products:

* :func:`predict`: the strapdown step of the nominal state and ``P <- F P F^T + Q`` over ``nsub`` substeps,
  F applied through its nonzero blocks (identity outside the base rows, see ``ContactEKF.transition``);
* :func:`update`: the kinematic update of every foot (residuals, sparse H, gain by Cholesky), the Joseph
  form evaluated in measurement space, the injection on SO(3) with the reset Jacobian, and the Cholesky
  positive-definiteness check;
* :func:`estimate`: the base pose, velocity and covariance diagonal (``base_outputs`` for one row);
* :func:`leg_kinematics`: the feet relative to the IMU frame and their covariances from Pinocchio's frame
  poses and Jacobians (``LegKinematics.measure``).

The SO(3) maps are geometry.so3's own functions, compiled as they are (one home per formula).

The packed state ``S`` and its layout ``L``: :mod:`serow_lcd.estimation.layout`.
"""
from __future__ import annotations

import math

import numpy as np

from ..geometry import so3
from ..geometry.frames import GRAVITY_W
from ..jit import njit, njit_functions
from .layout import O_BA, O_BG, O_OM, O_P, O_PIBD, O_R, O_V

_so3 = njit_functions(so3, ["skew", "cross", "exp", "log", "right_jacobian"])
_exp, _log, _skew, _rjac, _cross = (_so3[k] for k in ("exp", "log", "skew", "right_jacobian", "cross"))

_G = np.asarray(GRAVITY_W, dtype=np.float64)

STATUS_OK, STATUS_NONFINITE, STATUS_NOT_SPD, STATUS_S_NOT_SPD = 0, 1, 2, 3


def work_size(n: int, nf: int) -> int:
    m = 6 * nf
    return 15 * 15 + 15 + m * n + m + m * m * 3 + 3 * n * m + n + m + n * n


@njit
def _cholesky_ok(A, n, Lw) -> bool:
    """Cholesky of the symmetric (n,n) ``A`` into ``Lw`` (lower); False if A is not positive definite."""
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= Lw[j, k] * Lw[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        Lw[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= Lw[i, k] * Lw[j, k]
            Lw[i, j] = s / d
    return True


@njit
def _f_apply(F, y, dt):
    """z = F y for the base error-state transition (15,) in place (F's nonzero pattern: see predict)."""
    z0 = np.empty(15)
    for i in range(3):
        z0[i] = (F[i, 0] * y[0] + F[i, 1] * y[1] + F[i, 2] * y[2]
                 + F[i, 9] * y[9] + F[i, 10] * y[10] + F[i, 11] * y[11])
        j = 3 + i
        z0[j] = (y[j] + dt * y[6 + i] + F[j, 0] * y[0] + F[j, 1] * y[1] + F[j, 2] * y[2]
                 + F[j, 12] * y[12] + F[j, 13] * y[13] + F[j, 14] * y[14])
        j = 6 + i
        z0[j] = (y[j] + F[j, 0] * y[0] + F[j, 1] * y[1] + F[j, 2] * y[2]
                 + F[j, 12] * y[12] + F[j, 13] * y[13] + F[j, 14] * y[14])
    for i in range(9):
        y[i] = z0[i]


@njit
def predict(S, L, qd, nsub, dt, w_m, a_m):
    """``nsub`` prediction substeps of ``dt`` s with the readings ``w_m`` rad/s, ``a_m`` m/s^2 held; ``qd``
    (n,) the process-noise variances added to P's diagonal per substep."""
    n = L[0]
    R = S[O_R:O_R + 9].reshape(3, 3)
    P = S[L[2]:L[2] + n * n].reshape(n, n)
    F = np.zeros((15, 15))
    y = np.empty(15)
    w = np.empty(3)
    a = np.empty(3)
    hdt2 = -0.5 * dt * dt
    for _ in range(nsub):
        for k in range(3):
            w[k] = w_m[k] - S[O_BG + k]
            a[k] = a_m[k] - S[O_BA + k]
        phi = w * dt
        E = _exp(phi)
        Jr = _rjac(phi)
        Ra = R @ _skew(a)
        # F (ContactEKF.transition): TH rows [E^T, 0, 0, -dt Jr, 0]; P rows [hdt2 Ra, I, dt I, 0, hdt2 R];
        # V rows [-dt Ra, 0, I, 0, -dt R]; bias rows identity
        for i in range(3):
            for k in range(3):
                F[i, k] = E[k, i]
                F[i, 9 + k] = -dt * Jr[i, k]
                F[3 + i, k] = hdt2 * Ra[i, k]
                F[3 + i, 12 + k] = hdt2 * R[i, k]
                F[6 + i, k] = -dt * Ra[i, k]
                F[6 + i, 12 + k] = -dt * R[i, k]
        # nominal strapdown step (ContactEKF.nominal_step)
        acc = R @ a + _G
        for k in range(3):
            S[O_P + k] += S[O_V + k] * dt + 0.5 * dt * dt * acc[k]
            S[O_V + k] += acc[k] * dt
        Rn = R @ E
        R[:, :] = Rn
        # P <- F P F^T (rows, then columns), + Q, symmetrised
        for j in range(n):
            for k in range(15):
                y[k] = P[k, j]
            _f_apply(F, y, dt)
            for k in range(9):
                P[k, j] = y[k]
        for i in range(n):
            for k in range(15):
                y[k] = P[i, k]
            _f_apply(F, y, dt)
            for k in range(9):
                P[i, k] = y[k]
        for i in range(n):
            P[i, i] += qd[i]
        for i in range(n):
            for j in range(i + 1, n):
                s = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = s
                P[j, i] = s


@njit
def update(S, L, M, scale, Wk, check_spd):
    """Kinematic update of every foot. ``M`` (n_feet, 48): per foot ``p_if`` (3), ``R_if`` (9) and the
    covariance ``Sigma`` (36) of ``[p_if; theta_if]``; ``scale`` (n_feet,) multiplies each foot's Sigma
    (1/w(p), or 1e6 for a gated foot); ``Wk`` a work array (:func:`work_size`). Returns a status:
    0 ok, 1 non-finite correction (nothing changed), 2 P not positive definite after the update, 3 the
    innovation covariance not positive definite (nothing changed)."""
    n, nf, op, opf, orf = L[0], L[1], L[2], L[3], L[4]
    R = S[O_R:O_R + 9].reshape(3, 3)
    P = S[op:op + n * n].reshape(n, n)
    m = 0
    for i in range(nf):
        m += 6 if L[5 + nf + i] else 3
    # work arrays
    q = 0
    H = Wk[q:q + m * n].reshape(m, n)
    q += m * n
    r = Wk[q:q + m]
    q += m
    Rn = Wk[q:q + m * m].reshape(m, m)
    q += m * m
    Sm = Wk[q:q + m * m].reshape(m, m)
    q += m * m
    Lc = Wk[q:q + m * m].reshape(m, m)
    q += m * m
    U = Wk[q:q + n * m].reshape(n, m)
    q += n * m
    K = Wk[q:q + n * m].reshape(n, m)
    q += n * m
    E = Wk[q:q + n * m].reshape(n, m)
    q += n * m
    dx = Wk[q:q + n]
    q += n
    H[:, :] = 0.0
    Rn[:, :] = 0.0
    RT = R.T.copy()
    # sparse columns of H: rows of foot i touch columns 0..5 (theta, p) and the foot's own block
    cstart = np.empty(m, dtype=np.int64)
    clen = np.empty(m, dtype=np.int64)
    r0 = 0
    for i in range(nf):
        o = L[5 + i]
        flat = L[5 + nf + i]
        mf = 6 if flat else 3
        pf = S[opf + 3 * i:opf + 3 * i + 3]
        h_p = RT @ (pf - S[O_P:O_P + 3])
        Sk = _skew(h_p)
        for a in range(3):
            for b in range(3):
                H[r0 + a, b] = Sk[a, b]
                H[r0 + a, 3 + b] = -RT[a, b]
                H[r0 + a, o + b] = RT[a, b]
            r[r0 + a] = M[i, a] - h_p[a]
        if flat:
            Rf = S[orf + 9 * i:orf + 9 * i + 9].reshape(3, 3)
            h_R = RT @ Rf
            R_if = np.empty((3, 3))
            for a in range(3):
                for b in range(3):
                    R_if[a, b] = M[i, 3 + 3 * a + b]
            e = _log(h_R.T @ R_if)
            for a in range(3):
                for b in range(3):
                    H[r0 + 3 + a, b] = -h_R[b, a]
                H[r0 + 3 + a, o + 3 + a] = 1.0
                r[r0 + 3 + a] = e[a]
        for a in range(mf):
            for b in range(mf):
                Rn[r0 + a, r0 + b] = M[i, 12 + 6 * a + b] * scale[i]
        for a in range(mf):
            cstart[r0 + a] = o
            clen[r0 + a] = mf
        r0 += mf
    # U = P H^T (H's nonzeros: columns 0..5 and the foot's own block)
    for a in range(n):
        for k in range(m):
            s = 0.0
            for c in range(6):
                s += P[a, c] * H[k, c]
            o = cstart[k]
            for c in range(o, o + clen[k]):
                s += P[a, c] * H[k, c]
            U[a, k] = s
    # S = H U + Rn (symmetric: the lower triangle, mirrored)
    for k1 in range(m):
        o = cstart[k1]
        for k2 in range(k1 + 1):
            s = 0.0
            for c in range(6):
                s += H[k1, c] * U[c, k2]
            for c in range(o, o + clen[k1]):
                s += H[k1, c] * U[c, k2]
            s += Rn[k1, k2]
            Sm[k1, k2] = s
            Sm[k2, k1] = s
    if not _cholesky_ok(Sm, m, Lc):
        return STATUS_S_NOT_SPD
    # K = U S^-1: solve S K^T = U^T row by row of U (forward, then backward substitution)
    for a in range(n):
        for k in range(m):
            s = U[a, k]
            for j in range(k):
                s -= Lc[k, j] * K[a, j]
            K[a, k] = s / Lc[k, k]
        for k in range(m - 1, -1, -1):
            s = K[a, k]
            for j in range(k + 1, m):
                s -= Lc[j, k] * K[a, j]
            K[a, k] = s / Lc[k, k]
    for a in range(n):
        s = 0.0
        for k in range(m):
            s += K[a, k] * r[k]
        dx[a] = s
        if not math.isfinite(s):
            return STATUS_NONFINITE
    # Joseph form (I - K H) P (I - K H)^T + K Rn K^T = P - K U^T - U K^T + K S K^T
    #   = P - K U^T - (U - K S) K^T, symmetric for any gain K (U = P H^T, H P = U^T as P is symmetric)
    for a in range(n):
        for k in range(m):
            s = U[a, k]
            for j in range(m):
                s -= K[a, j] * Sm[j, k]
            E[a, k] = s
    for a in range(n):
        for b in range(a, n):
            s = P[a, b]
            for k in range(m):
                s -= K[a, k] * U[b, k] + E[a, k] * K[b, k]
            P[a, b] = s
    for a in range(n):
        for b in range(a + 1, n):
            P[b, a] = P[a, b]
    # injection x <- x (+) dx, then the reset of the right-perturbed SO(3) blocks, P <- G P G^T with
    # G = I - [dtheta_k/2]x on each orientation block (skipped below 1e-7, as in the numpy path)
    R[:, :] = R @ _exp(dx[0:3])
    for k in range(3):
        S[O_P + k] += dx[3 + k]
        S[O_V + k] += dx[6 + k]
        S[O_BG + k] += dx[9 + k]
        S[O_BA + k] += dx[12 + k]
    _reset_block(P, n, dx, 0)
    for i in range(nf):
        o = L[5 + i]
        for k in range(3):
            S[opf + 3 * i + k] += dx[o + k]
        if L[5 + nf + i]:
            Rf = S[orf + 9 * i:orf + 9 * i + 9].reshape(3, 3)
            Rf[:, :] = Rf @ _exp(dx[o + 3:o + 6])
            _reset_block(P, n, dx, o + 3)
    for a in range(n):
        for b in range(a + 1, n):
            s = 0.5 * (P[a, b] + P[b, a])
            P[a, b] = s
            P[b, a] = s
    if check_spd:
        Lw = Wk[q:q + n * n].reshape(n, n)
        if not _cholesky_ok(P, n, Lw):
            return STATUS_NOT_SPD
    return STATUS_OK


@njit
def _reset_block(P, n, dx, o):
    d0, d1, d2 = dx[o], dx[o + 1], dx[o + 2]
    if abs(d0) + abs(d1) + abs(d2) < 1e-7:
        return
    G = np.eye(3) - 0.5 * _skew(dx[o:o + 3])
    tmp = np.empty(3)
    for j in range(n):
        for a in range(3):
            tmp[a] = G[a, 0] * P[o, j] + G[a, 1] * P[o + 1, j] + G[a, 2] * P[o + 2, j]
        for a in range(3):
            P[o + a, j] = tmp[a]
    for i in range(n):
        for a in range(3):
            tmp[a] = P[i, o] * G[a, 0] + P[i, o + 1] * G[a, 1] + P[i, o + 2] * G[a, 2]
        for a in range(3):
            P[i, o + a] = tmp[a]


@njit
def estimate(S, L, R_bi, p_bi, out, row):
    """The base estimate into ``out[row]`` (36,): ``R_wb`` (9), ``p_wb``, ``v_wb`` (3 each), the covariance
    diagonal (15, columns base.COV_COLUMNS), ``b_g``, ``b_a`` (3 each)."""
    n = L[0]
    R = S[O_R:O_R + 9].reshape(3, 3)
    P = S[L[2]:L[2] + n * n].reshape(n, n)
    o = out[row]
    R_ib = R_bi.T
    p_ib = -(R_ib @ p_bi)
    R_wb = R @ R_ib
    lever = _cross(S[O_OM:O_OM + 3], p_ib) + S[O_PIBD:O_PIBD + 3]
    Rl = R @ lever
    for a in range(3):
        for b in range(3):
            o[3 * a + b] = R_wb[a, b]
    for a in range(3):
        o[9 + a] = S[O_P + a] + (R[a, 0] * p_ib[0] + R[a, 1] * p_ib[1] + R[a, 2] * p_ib[2])
        o[12 + a] = S[O_V + a] + Rl[a]
    # T: the base-state error from the IMU-state error (models.base_error_jacobian)
    T = np.eye(15)
    Sp = R @ _skew(p_ib)
    Sl = R @ _skew(lever)
    for a in range(3):
        for b in range(3):
            T[a, b] = R_bi[a, b]
            T[3 + a, b] = -Sp[a, b]
            T[6 + a, b] = -Sl[a, b]
            T[6 + a, 9 + b] = Sp[a, b]
    for i in range(15):
        s = 0.0
        for j in range(15):
            tij = T[i, j]
            if tij != 0.0:
                t = 0.0
                for k in range(15):
                    t += P[j, k] * T[i, k]
                s += tij * t
        o[15 + i] = s
    for a in range(3):
        o[30 + a] = S[O_BG + a]
        o[33 + a] = S[O_BA + a]


def kin_out_size(n_feet: int, nj: int) -> int:
    """Size of :func:`leg_kinematics`' output: the mount (12), per foot 48 (``p_if``, ``R_if``, ``Sigma``),
    then per foot ``J_q`` (6 nj)."""
    return 12 + n_feet * (48 + 6 * nj)


@njit
def leg_kinematics(HM, JJ, cols, nj, R_frame_imu, var_q, floor, out):
    """Every foot relative to the IMU frame from Pinocchio's frame poses ``HM`` (1 + n_feet, 4, 4) and
    LOCAL_WORLD_ALIGNED Jacobians ``JJ`` (1 + n_feet, 6, nr) in the reduced model's joints (frame 0 the
    IMU frame, then the soles; all in the base frame, the model's root). ``cols`` maps the reduced joints
    to ``q_j``. Writes ``out`` (:func:`kin_out_size`): ``R_bi`` (9, the mounting rotation applied) and
    ``p_bi`` (3); per foot ``p_if`` (3), ``R_if`` (9), ``Sigma`` (36); per foot ``J_q`` (6, nj)."""
    nf = HM.shape[0] - 1
    nr = JJ.shape[2]
    R_bi = HM[0, :3, :3].copy() @ R_frame_imu
    p_bi = HM[0, :3, 3].copy()
    for a in range(3):
        for b in range(3):
            out[3 * a + b] = R_bi[a, b]
        out[9 + a] = p_bi[a]
    R_ib = R_bi.T.copy()
    Ji = JJ[0]
    J = np.empty((6, nr))
    for f in range(nf):
        o = 12 + 48 * f
        R_bf = HM[f + 1, :3, :3].copy()
        d = HM[f + 1, :3, 3] - p_bi
        p_if = R_ib @ d
        R_if = R_ib @ R_bf
        Jf = JJ[f + 1]
        # J[:3] = R_ib (J_f,lin - J_i,lin + [d]x J_i,ang);  J[3:] = R_bf^T (J_f,ang - J_i,ang)
        J[:3] = R_ib @ (Jf[:3] - Ji[:3] + _skew(d) @ Ji[3:])
        J[3:] = R_bf.T @ (Jf[3:] - Ji[3:])
        for a in range(3):
            out[o + a] = p_if[a]
            for b in range(3):
                out[o + 3 + 3 * a + b] = R_if[a, b]
        for a in range(6):
            for b in range(6):
                s = 0.0
                for c in range(nr):
                    s += J[a, c] * J[b, c]
                out[o + 12 + 6 * a + b] = var_q * s + floor[a, b]
        oj = 12 + 48 * nf + 6 * nj * f
        out[oj:oj + 6 * nj] = 0.0
        for a in range(6):
            for c in range(nr):
                out[oj + a * nj + cols[c]] = J[a, c]
