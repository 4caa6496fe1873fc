"""Compiled (numba) kernels of the EKF's inner maths and of the leg-kinematics measurement model.

The ``numba`` back end of :class:`serow_lcd.estimation.ekf.ContactEKF` and
:class:`serow_lcd.estimation.models.LegKinematics` (see :mod:`serow_lcd.jit`). Each kernel computes what
the numpy reference computes, on the filter's packed state vector and preallocated work arrays, with the
structure of the matrices written out instead of generic products:

* :func:`predict`: the strapdown step of the nominal state and ``P <- F P F^T + Q`` over ``nsub`` substeps,
  F applied through its nonzero blocks (identity outside the base rows, see ``ContactEKF.transition``);
* :func:`update`: the kinematic update of every foot (residuals, sparse H, gain by Cholesky), the Joseph
  form evaluated in measurement space (``S K^T`` and ``K U^T + E K^T`` as BLAS products), the injection on
  SO(3) with the reset Jacobian, and the Cholesky positive-definiteness check;
* :func:`estimate`: the base pose, velocity and covariance diagonal (``base_outputs`` for one row);
* :func:`kin_step`: the weights, the slip gate's tests, :func:`measure`, its ratios and :func:`kin_update` in
  one call (the usual kinematic update: no touchdown, no gap, no foot failing the gate);
* :func:`run_events`: the batch run's loop over IMU and joint samples, for as long as each event is a plain one
  (an IMU sample, a decimated joint sample, a usual kinematic update);
* :func:`imu_rows`: a stretch of a log's plain IMU samples, each row's estimate and :func:`imu_step` in one
  call (the batch ``ContactEKF.run`` between kinematic updates);
* :func:`leg_kinematics`: the feet relative to the IMU frame and their covariances from Pinocchio's frame
  poses and Jacobians (``LegKinematics.measure``); :func:`measure` the same from the compiled forward
  kinematics (:mod:`serow_lcd.robot.chain`), in one call.

The SO(3) maps are geometry.so3's own functions, compiled as they are (one home per formula).

The packed state ``S`` and its layout ``L``: :mod:`serow_lcd.estimation.layout`.
"""
from __future__ import annotations

import math

import numpy as np

from ..geometry import so3
from ..geometry.frames import GRAVITY_W
from ..jit import njit, njit_functions
from ..robot.chain import fk as _fk
from .layout import O_BA, O_BG, O_OM, O_P, O_PIBD, O_R, O_V

_so3 = njit_functions(so3, ["skew", "cross", "exp", "log", "right_jacobian"])
_exp, _log, _skew, _rjac, _cross = (_so3[k] for k in ("exp", "log", "skew", "right_jacobian", "cross"))

_G = np.asarray(GRAVITY_W, dtype=np.float64)

STATUS_OK, STATUS_NONFINITE, STATUS_NOT_SPD, STATUS_S_NOT_SPD = 0, 1, 2, 3


def work_size(n: int, nf: int) -> int:
    m = 6 * nf
    return m * n + m + 3 * m * m + 3 * m * n + n + n * n + n


@njit
def _mm(A, B):
    """A @ B for (3,3) matrices, written out (no BLAS call for a 3x3)."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return C


@njit
def _mtm(A, B):
    """A^T @ B for (3,3) matrices."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]
    return C


@njit
def _mv(A, x):
    """A @ x for a (3,3) matrix and a 3-vector."""
    y = np.empty(3)
    for i in range(3):
        y[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]
    return y


@njit(fastmath={"reassoc", "contract"})
def _cholesky_ok(A, n, Lw, dinv) -> bool:
    """Cholesky of the symmetric (n,n) ``A`` into ``Lw`` (lower, row-major inner products) and the inverses of
    its diagonal into ``dinv`` (n,); False if A is not positive definite (a NaN fails too). The off-diagonal
    entries are multiplied by the diagonal's inverse, not divided by the diagonal (one division per row)."""
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= Lw[i, k] * Lw[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                d = math.sqrt(s)
                Lw[i, i] = d
                dinv[i] = 1.0 / d
            else:
                Lw[i, j] = s * dinv[j]
    return True


@njit
def _f_rows(F, P, n):
    """Rows 0..8 of ``P`` <- rows 0..8 of F P, F the base transition (identity outside rows 0..8), column by
    column in place, each entry the sum over F's nonzeros in that row in column order (theta rows: the
    theta and bias-g columns; p rows: theta, p, v, bias-a; v rows: theta, v, bias-a; see :func:`predict`)."""
    for j in range(n):
        x0, x1, x2 = P[0, j], P[1, j], P[2, j]
        for c in range(3):
            P[c, j] = F[c, 0] * x0 + F[c, 1] * x1 + F[c, 2] * x2 + F[c, 9] * P[9, j] + F[c, 10] * P[10, j] + (
                F[c, 11] * P[11, j])
        for c in range(3):
            i = 3 + c
            P[i, j] = F[i, 0] * x0 + F[i, 1] * x1 + F[i, 2] * x2 + P[i, j] + F[i, 6 + c] * P[6 + c, j] + (
                F[i, 12] * P[12, j]) + F[i, 13] * P[13, j] + F[i, 14] * P[14, j]
        for c in range(3):
            i = 6 + c
            P[i, j] = F[i, 0] * x0 + F[i, 1] * x1 + F[i, 2] * x2 + P[i, j] + F[i, 12] * P[12, j] + (
                F[i, 13] * P[13, j]) + F[i, 14] * P[14, j]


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
    for i in range(15):
        F[i, i] = 1.0
    for i in range(3):
        F[3 + i, 6 + i] = dt
    for _ in range(nsub):
        for k in range(3):
            w[k] = w_m[k] - S[O_BG + k]
            a[k] = a_m[k] - S[O_BA + k]
        phi = w * dt
        E = _exp(phi)
        Jr = _rjac(phi)
        Ra = _mm(R, _skew(a))
        # F (ContactEKF.transition): theta rows [E^T, 0, 0, -dt Jr, 0]; p rows [hdt2 Ra, I, dt I, 0, hdt2 R];
        # v rows [-dt Ra, 0, I, 0, -dt R]; bias rows identity
        for i in range(3):
            for k in range(3):
                F[i, k] = E[k, i]
                F[i, 9 + k] = -dt * Jr[i, k]
                F[3 + i, k] = hdt2 * Ra[i, k]
                F[3 + i, 12 + k] = hdt2 * R[i, k]
                F[6 + i, k] = -dt * Ra[i, k]
                F[6 + i, 12 + k] = -dt * R[i, k]
        # nominal strapdown step (ContactEKF.nominal_step)
        acc = _mv(R, a) + _G
        for k in range(3):
            S[O_P + k] += S[O_V + k] * dt + 0.5 * dt * dt * acc[k]
            S[O_V + k] += acc[k] * dt
        R[:, :] = _mm(R, E)
        # P <- sym(F P F^T + Q): rows 0..8 of F P as axpys, then each row's first 15 entries times F^T
        _f_rows(F, P, n)
        for i in range(n):
            for k in range(15):
                y[k] = P[i, k]
            t0, t1, t2 = y[0], y[1], y[2]
            for c in range(3):  # F's nonzeros in its rows 0..8 (see the F block comment above)
                P[i, c] = F[c, 0] * t0 + F[c, 1] * t1 + F[c, 2] * t2 + (F[c, 9] * y[9] + F[c, 10] * y[10]
                                                                       + F[c, 11] * y[11])
                j = 3 + c
                P[i, j] = y[j] + dt * y[6 + c] + F[j, 0] * t0 + F[j, 1] * t1 + F[j, 2] * t2 + (
                    F[j, 12] * y[12] + F[j, 13] * y[13] + F[j, 14] * y[14])
                j = 6 + c
                P[i, j] = y[j] + F[j, 0] * t0 + F[j, 1] * t1 + F[j, 2] * t2 + (
                    F[j, 12] * y[12] + F[j, 13] * y[13] + F[j, 14] * y[14])
        for i in range(n):
            P[i, i] += qd[i]
            for j in range(i + 1, n):
                v = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = v
                P[j, i] = v


@njit(inline="always")
def _minus_rows(acc, base, coef, rows, i0, i1, n):
    """``acc = base - sum_{i0 <= i < i1} coef[i] rows[i]`` over the first ``n`` columns, row by row in that
    order (the triangular solves and the gain's error term of :func:`update`; inlined, so the compiler sees
    that ``acc`` is the caller's own array and vectorises the axpys)."""
    acc[:] = base
    for i in range(i0, i1):
        c = coef[i]
        row = rows[i]
        for j in range(n):
            acc[j] -= c * row[j]


@njit
def update(S, L, M, scale, Wk, check_spd):
    """Kinematic update of every foot. ``M`` (n_feet, 48): per foot ``p_if`` (3), ``R_if`` (9) and the
    covariance ``Sigma`` (36) of ``[p_if; theta_if]``; ``scale`` (n_feet,) multiplies each foot's Sigma
    (1/w(p), or 1e6 for a gated foot); ``Wk`` a work array (:func:`work_size`). Returns a status:
    0 ok, 1 non-finite correction (nothing changed), 2 P not positive definite after the update, 3 the
    innovation covariance not positive definite (nothing changed). Products are written as axpys over
    contiguous rows (P is symmetric, so its columns are its rows); U^T = H P, K^T = S^-1 U^T."""
    n, nf, op, opf, orf = L[0], L[1], L[2], L[3], L[4]
    R = S[O_R:O_R + 9].reshape(3, 3)
    P = S[op:op + n * n].reshape(n, n)
    m = 0
    for i in range(nf):
        m += 6 if L[5 + nf + i] else 3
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
    UKE = Wk[q:q + 3 * m * n].reshape(3 * m, n)  # [U^T; K^T; E^T], adjacent for the Joseph product
    UT, KT, ET = UKE[0:m], UKE[m:2 * m], UKE[2 * m:3 * m]
    q += 3 * m * n
    dx = Wk[q:q + n]
    q += n
    H[:, :] = 0.0
    Rn[:, :] = 0.0
    cstart = np.empty(m, dtype=np.int64)
    clen = np.empty(m, dtype=np.int64)
    pd = np.empty(3)
    r0 = 0
    for i in range(nf):
        o = L[5 + i]
        flat = L[5 + nf + i]
        mf = 6 if flat else 3
        for k in range(3):
            pd[k] = S[opf + 3 * i + k] - S[O_P + k]
        h_p = np.empty(3)
        for a in range(3):
            h_p[a] = R[0, a] * pd[0] + R[1, a] * pd[1] + R[2, a] * pd[2]
        Sk = _skew(h_p)
        for a in range(3):
            for b in range(3):
                H[r0 + a, b] = Sk[a, b]
                H[r0 + a, 3 + b] = -R[b, a]
                H[r0 + a, o + b] = R[b, a]
            r[r0 + a] = M[i, a] - h_p[a]
        if flat:
            h_R = _mtm(R, S[orf + 9 * i:orf + 9 * i + 9].reshape(3, 3))
            R_if = np.empty((3, 3))
            for a in range(3):
                for b in range(3):
                    R_if[a, b] = M[i, 3 + 3 * a + b]
            e = _log(_mtm(h_R, R_if))
            for a in range(3):
                for b in range(3):
                    H[r0 + 3 + a, b] = -h_R[b, a]
                H[r0 + 3 + a, o + 3 + a] = 1.0
                r[r0 + 3 + a] = e[a]
        for a in range(mf):
            for b in range(mf):
                Rn[r0 + a, r0 + b] = M[i, 12 + 6 * a + b] * scale[i]
            cstart[r0 + a] = o
            clen[r0 + a] = mf
        r0 += mf
    # U^T = H P: row k is a combination of P's rows (H's nonzeros: columns 0..5 and the foot's block).
    # Rows are accumulated in an array of this function's own (provably not aliasing the inputs: the axpys
    # vectorise)
    acc = np.empty(n)
    for k in range(m):
        acc[:] = 0.0
        o = cstart[k]
        for c in range(o + clen[k]):
            if c >= 6 and c < o:
                continue
            h = H[k, c]
            if h != 0.0:
                row = P[c]
                for j in range(n):
                    acc[j] += h * row[j]
        UT[k, :] = acc
    # S = H U + Rn, symmetric: the lower triangle, mirrored
    for k1 in range(m):
        o = cstart[k1]
        h = H[k1]
        for k2 in range(k1 + 1):
            s = Rn[k1, k2]
            u = UT[k2]
            for c in range(6):
                s += h[c] * u[c]
            for c in range(o, o + clen[k1]):
                s += h[c] * u[c]
            Sm[k1, k2] = s
            Sm[k2, k1] = s
    dinv = Wk[q + n * n:q + n * n + n]  # past P's factor (used only at the end)
    if not _cholesky_ok(Sm, m, Lc, dinv):
        return STATUS_S_NOT_SPD
    # K^T = S^-1 U^T (S = Lc Lc^T): forward then backward substitution, on rows of length n
    for k in range(m):
        _minus_rows(acc, UT[k], Lc[k], KT, 0, k, n)
        d = dinv[k]
        for j in range(n):
            KT[k, j] = acc[j] * d
    for k in range(m - 1, -1, -1):
        _minus_rows(acc, KT[k], Lc[:, k], KT, k + 1, m, n)
        d = dinv[k]
        for j in range(n):
            KT[k, j] = acc[j] * d
    for j in range(n):
        dx[j] = 0.0
    for k in range(m):
        rk = r[k]
        for j in range(n):
            dx[j] += rk * KT[k, j]
    for j in range(n):
        if not math.isfinite(dx[j]):
            return STATUS_NONFINITE
    # Joseph form (I - K H) P (I - K H)^T + K Rn K^T = P - K U^T - U K^T + K S K^T
    #   = P - K U^T - E K^T with E = U - K S (~ 0: the gain's own error), for any gain K
    np.dot(Sm, KT, ET)  # S K^T (one BLAS product), then E^T = U^T - S K^T
    for k in range(m):
        for j in range(n):
            ET[k, j] = UT[k, j] - ET[k, j]
    X = np.dot(UKE[m:3 * m].T, UKE[0:2 * m])  # [K E] [U K]^T = K U^T + E K^T, one BLAS product
    for a in range(n):  # the result is symmetric: the upper triangle, mirrored (one pass)
        P[a, a] -= X[a, a]
        for b in range(a + 1, n):
            v = P[a, b] - X[a, b]
            P[a, b] = v
            P[b, a] = v
    # injection x <- x (+) dx, then the reset of the right-perturbed SO(3) blocks, P <- G P G^T with
    # G = I - [dtheta_k/2]x on each orientation block (skipped below 1e-7, as in the numpy path)
    R[:, :] = _mm(R, _exp(dx[0:3]))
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
            Rf[:, :] = _mm(Rf, _exp(dx[o + 3:o + 6]))
            _reset_block(P, n, dx, o + 3)
    # P <- (P + P^T) / 2. P is exactly symmetric here but in the rows and columns a reset changed (an entry
    # equal to its mirror stays as it is: (x + x) / 2 == x), so only those are averaged, to the same values
    _sym_rows(P, n, dx, 0)
    for i in range(nf):
        if L[5 + nf + i]:
            _sym_rows(P, n, dx, L[5 + i] + 3)
    if check_spd:
        Lw = Wk[q:q + n * n].reshape(n, n)
        if not _cholesky_ok(P, n, Lw, dinv):
            return STATUS_NOT_SPD
    return STATUS_OK


@njit
def _reset_applies(dx, o) -> bool:
    """Whether :func:`_reset_block` changes the block at ``o`` (its rotation is at least 1e-7 rad)."""
    return not abs(dx[o]) + abs(dx[o + 1]) + abs(dx[o + 2]) < 1e-7


@njit
def _sym_rows(P, n, dx, o):
    """Rows and columns ``o..o+2`` of ``P`` averaged with their mirror images, if :func:`_reset_block` at
    ``o`` changed them."""
    if not _reset_applies(dx, o):
        return
    for a in range(o, o + 3):
        for b in range(n):
            if b != a:
                s = 0.5 * (P[a, b] + P[b, a])
                P[a, b] = s
                P[b, a] = s


@njit
def _reset_block(P, n, dx, o):
    """``P <- G P G^T`` on the rows and columns ``o..o+2``, ``G = I - [dx[o:o+3]/2]x`` (written out, in place)."""
    if not _reset_applies(dx, o):
        return
    hx, hy, hz = 0.5 * dx[o], 0.5 * dx[o + 1], 0.5 * dx[o + 2]
    # G = I - [h]x: rows (1, hz, -hy), (-hz, 1, hx), (hy, -hx, 1)
    g00, g01, g02 = 1.0, 0.0 - -hz, 0.0 - hy
    g10, g11, g12 = 0.0 - hz, 1.0, 0.0 - -hx
    g20, g21, g22 = 0.0 - -hy, 0.0 - hx, 1.0
    for j in range(n):
        x0, x1, x2 = P[o, j], P[o + 1, j], P[o + 2, j]
        P[o, j] = g00 * x0 + g01 * x1 + g02 * x2
        P[o + 1, j] = g10 * x0 + g11 * x1 + g12 * x2
        P[o + 2, j] = g20 * x0 + g21 * x1 + g22 * x2
    for i in range(n):
        x0, x1, x2 = P[i, o], P[i, o + 1], P[i, o + 2]
        P[i, o] = x0 * g00 + x1 * g01 + x2 * g02
        P[i, o + 1] = x0 * g10 + x1 * g11 + x2 * g12
        P[i, o + 2] = x0 * g20 + x1 * g21 + x2 * g22


@njit
def _quad_row(P, cols, c, m) -> float:
    """``t P t^T`` for the row ``t`` with the values ``c[:m]`` at the (ascending) columns ``cols[:m]`` and zeros
    elsewhere: sum over j of ``c_j (sum over k of P[j, k] c_k)`` in column order, a zero ``c_j`` skipped."""
    s = 0.0
    for jj in range(m):
        cj = c[jj]
        if cj != 0.0:
            j = cols[jj]
            t = 0.0
            for kk in range(m):
                t += P[j, cols[kk]] * c[kk]
            s += cj * t
    return s


@njit
def estimate(S, L, mount, out, row):
    """The base estimate into ``out[row]`` (36,): ``R_wb`` (9), ``p_wb``, ``v_wb`` (3 each), the covariance
    diagonal (15, columns base.COV_COLUMNS), ``b_g``, ``b_a`` (3 each); ``mount`` (12,) the IMU mount ``R_bi``
    (row-major) and ``p_bi`` m (:attr:`serow_lcd.estimation.models.CompiledFrame.mount`)."""
    R_bi = mount[0:9].reshape(3, 3)
    p_bi = mount[9:12]
    n = L[0]
    R = S[O_R:O_R + 9].reshape(3, 3)
    P = S[L[2]:L[2] + n * n].reshape(n, n)
    o = out[row]
    p_ib = np.empty(3)
    for a in range(3):
        p_ib[a] = -(R_bi[0, a] * p_bi[0] + R_bi[1, a] * p_bi[1] + R_bi[2, a] * p_bi[2])
    lever = _cross(S[O_OM:O_OM + 3], p_ib) + S[O_PIBD:O_PIBD + 3]
    Rl = _mv(R, lever)
    Rp = _mv(R, p_ib)
    for a in range(3):
        for b in range(3):
            o[3 * a + b] = R[a, 0] * R_bi[b, 0] + R[a, 1] * R_bi[b, 1] + R[a, 2] * R_bi[b, 2]
        o[9 + a] = S[O_P + a] + Rp[a]
        o[12 + a] = S[O_V + a] + Rl[a]
    # T: the base-state error from the IMU-state error (models.base_error_jacobian); diag(T P15 T^T) row by
    # row over each row's nonzero columns in column order: theta rows R_bi (columns 0..2); p rows -[R p_ib]x,
    # then 1; v rows -[R lever]x, 1, then [R p_ib]x on the gyro-bias columns; bias rows 1
    Sp = _mm(R, _skew(p_ib))
    Sl = _mm(R, _skew(lever))
    cols = np.empty(7, dtype=np.int64)
    c = np.empty(7)
    for a in range(3):
        for b in range(3):
            cols[b] = b
            c[b] = R_bi[a, b]
        o[15 + a] = _quad_row(P, cols, c, 3)
        for b in range(3):
            c[b] = -Sp[a, b]
        cols[3], c[3] = 3 + a, 1.0
        o[18 + a] = _quad_row(P, cols, c, 4)
        for b in range(3):
            c[b] = -Sl[a, b]
            cols[4 + b], c[4 + b] = 9 + b, Sp[a, b]
        cols[3] = 6 + a
        o[21 + a] = _quad_row(P, cols, c, 7)
    cols[0], c[0] = 0, 1.0
    for i in range(9, 15):
        cols[0] = i
        o[15 + i] = _quad_row(P, cols, c, 1)
    for a in range(3):
        o[30 + a] = S[O_BG + a]
        o[33 + a] = S[O_BA + a]


def kin_out_size(n_feet: int, nj: int) -> int:
    """Size of :func:`leg_kinematics`' output: the mount (12), per foot 48 (``p_if``, ``R_if``, ``Sigma``),
    then per foot ``J_q`` (6 nj)."""
    return 12 + n_feet * (48 + 6 * nj)


@njit
def leg_kinematics(HM, JJ, cols, nj, R_frame_imu, var_q, var_r, floor, out):
    """Every foot relative to the IMU frame from Pinocchio's frame poses ``HM`` (1 + n_feet arrays (4, 4))
    and LOCAL_WORLD_ALIGNED Jacobians ``JJ`` (1 + n_feet arrays (6, nr)) in the reduced model's joints
    (frame 0 the IMU frame, then the soles; all in the base frame, the model's root). ``cols`` maps the reduced joints
    to ``q_j``. Writes ``out`` (:func:`kin_out_size`): ``R_bi`` (9, the mounting rotation applied) and
    ``p_bi`` (3); per foot ``p_if`` (3), ``R_if`` (9), ``Sigma`` (36); per foot ``J_q`` (6, nj). The encoder
    variance: ``var_q`` rad^2 for every joint, or, when ``var_q < 0``, per reduced joint ``var_r`` (nr,)
    (``Sigma = J diag(var) J^T + floor``, :meth:`LegKinematics.set_encoder_steps`)."""
    nf = len(HM) - 1
    nr = JJ[0].shape[1]
    R_bi = _mm(HM[0][:3, :3], R_frame_imu)
    p_bi = HM[0][:3, 3].copy()
    for a in range(3):
        for b in range(3):
            out[3 * a + b] = R_bi[a, b]
        out[9 + a] = p_bi[a]
    Ji = JJ[0]
    J = np.empty((6, nr))
    for f in range(nf):
        o = 12 + 48 * f
        R_bf = HM[f + 1][:3, :3]
        d = HM[f + 1][:3, 3] - p_bi
        p_if = np.empty(3)
        for a in range(3):
            p_if[a] = R_bi[0, a] * d[0] + R_bi[1, a] * d[1] + R_bi[2, a] * d[2]
        R_if = _mtm(R_bi, R_bf)
        Jf = JJ[f + 1]
        # J[:3] = R_ib (J_f,lin - J_i,lin + [d]x J_i,ang);  J[3:] = R_bf^T (J_f,ang - J_i,ang)
        for c in range(nr):
            wx, wy, wz = Ji[3, c], Ji[4, c], Ji[5, c]
            l0 = Jf[0, c] - Ji[0, c] + (d[1] * wz - d[2] * wy)
            l1 = Jf[1, c] - Ji[1, c] + (d[2] * wx - d[0] * wz)
            l2 = Jf[2, c] - Ji[2, c] + (d[0] * wy - d[1] * wx)
            g0, g1, g2 = Jf[3, c] - wx, Jf[4, c] - wy, Jf[5, c] - wz
            for a in range(3):
                J[a, c] = R_bi[0, a] * l0 + R_bi[1, a] * l1 + R_bi[2, a] * l2
                J[3 + a, c] = R_bf[0, a] * g0 + R_bf[1, a] * g1 + R_bf[2, a] * g2
        for a in range(3):
            out[o + a] = p_if[a]
            for b in range(3):
                out[o + 3 + 3 * a + b] = R_if[a, b]
        for a in range(6):
            for b in range(6):
                s = 0.0
                if var_q >= 0.0:
                    for c in range(nr):
                        s += J[a, c] * J[b, c]
                    s *= var_q
                else:
                    for c in range(nr):
                        s += J[a, c] * var_r[c] * J[b, c]
                out[o + 12 + 6 * a + b] = s + floor[a, b]
        oj = 12 + 48 * nf + 6 * nj * f
        out[oj:oj + 6 * nj] = 0.0
        for a in range(6):
            for c in range(nr):
                out[oj + a * nj + cols[c]] = J[a, c]


@njit
def gate_ratios(S, L, K, nj, var_q, post, test, dt, floor2, gyro_var, limits, ratio):
    """The slip gate's test ratios ``d2 / limit`` (``ContactEKF._gate``) of the feet with ``test[i]``, into
    ``ratio``: each foot's world velocity over the ``dt`` s since the posterior ``post`` (``ContactEKF``'s
    post layout: ``p_wi``, ``R_wi``, ``P_vv``, per foot ``p_if``) against zero, with the covariance from the
    encoder noise through ``J_q``'s position rows (``K``: :func:`leg_kinematics`' output), the velocity
    floor ``floor2`` m^2/s^2, the gyro noise ``gyro_var`` rad^2/s and bias error, and ``P_vv``."""
    n, nf = L[0], L[1]
    R = S[O_R:O_R + 9].reshape(3, 3)
    P = S[L[2]:L[2] + n * n].reshape(n, n)
    pR = post[3:12].reshape(3, 3)
    Si = np.empty((3, 3))
    Sw = np.empty((3, 3))
    v = np.empty(3)
    c2 = 2.0 / dt ** 2
    for i in range(nf):
        if not test[i]:
            continue
        o = 12 + 48 * i
        Rp = _mv(R, K[o:o + 3])
        pRp = _mv(pR, post[21 + 3 * i:24 + 3 * i])
        for a in range(3):
            v[a] = ((S[O_P + a] + Rp[a]) - (post[a] + pRp[a])) / dt
        oj = 12 + 48 * nf + 6 * nj * i
        J = K[oj:oj + 3 * nj].reshape(3, nj)
        for a in range(3):
            for b in range(3):
                s = 0.0
                for c in range(nj):
                    s += J[a, c] * var_q[c] * J[b, c]
                Si[a, b] = c2 * s
                Sw[a, b] = P[9 + a, 9 + b]
            Si[a, a] += floor2
            Sw[a, a] += gyro_var / dt
        A = _mm(_skew(Rp), R)
        RSi = _mm(_mm(R, Si), R.T.copy())
        ASw = _mm(_mm(A, Sw), A.T.copy())
        Sm = np.empty((3, 3))
        for a in range(3):
            for b in range(3):
                Sm[a, b] = post[12 + 3 * a + b] + RSi[a, b] + ASw[a, b]
        ratio[i] = _quad_inv3(Sm, v) / limits[i]


@njit
def _quad_inv3(A, v) -> float:
    """``v^T A^-1 v`` for a nonsingular (3,3) ``A``: the solve by the adjugate, written out."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    c10 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c20 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c21 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    # x = adj(A) v / det, adj(A)[i, j] = c_ji
    x0 = (c00 * v[0] + c10 * v[1] + c20 * v[2]) / det
    x1 = (c01 * v[0] + c11 * v[1] + c21 * v[2]) / det
    x2 = (c02 * v[0] + c12 * v[1] + c22 * v[2]) / det
    return v[0] * x0 + v[1] * x1 + v[2] * x2


@njit
def kin_update(S, L, K, scale, Wk, check_spd, post, pib, pib_dt):
    """The kinematic update (:func:`update`) with the feet of ``K`` (:func:`leg_kinematics`' output), then
    the IMU mount's velocity ``dp_ib/dt`` from ``pib`` (the previous ``p_ib``, ``pib_dt`` s ago; 0: none),
    ``pib`` <- this ``p_ib``, and the posterior the next slip gate starts from into ``post``. Returns
    :func:`update`'s status."""
    n, nf = L[0], L[1]
    p_ib = np.empty(3)
    for a in range(3):
        p_ib[a] = -(K[a] * K[9] + K[3 + a] * K[10] + K[6 + a] * K[11])
    if pib_dt > 0.0:
        for a in range(3):
            S[O_PIBD + a] = (p_ib[a] - pib[a]) / pib_dt
    for a in range(3):
        pib[a] = p_ib[a]
    status = update(S, L, K[12:12 + 48 * nf].reshape(nf, 48), scale, Wk, check_spd)
    if status:
        return status
    P = S[L[2]:L[2] + n * n].reshape(n, n)
    for a in range(3):
        post[a] = S[O_P + a]
        for b in range(3):
            post[3 + 3 * a + b] = S[O_R + 3 * a + b]
            post[12 + 3 * a + b] = P[6 + a, 6 + b]
    for i in range(nf):
        for a in range(3):
            post[21 + 3 * i + a] = K[12 + 48 * i + a]
    return STATUS_OK


STATUS_GATE = 4  # kin_step: a tested foot fails the slip gate (nothing changed: the EKF decides in Python)
STATUS_TOUCHDOWN = 5  # kin_step: a foot's weight crosses 0.5 upwards (nothing changed: re-anchoring, in Python)
# kin_step's scalars: ``fa`` (float64) and ``ia`` (int64)
FA_VAR_U, FA_GATE_DT, FA_FLOOR2, FA_GYRO_VAR, FA_PIB_DT, FA_PMIN, FA_GATE_D2, FA_RELEASE_D2, FA_SIZE = range(9)
IA_SPD, IA_BINARY, IA_GATE, IA_USABLE, IA_QD, IA_TRUSTED, IA_CHANGED, IA_SIZE = range(8)


@njit
def kin_step(q_j, chain_i, chain_f, cols, leg_f, mwork, K, S, L, Wk, post, pib, pv, w, trust, slip, test, limits,
             ratio, scale, var_q, qd, qunit, qfoot, fa, ia):
    """One kinematic update in one call, for the usual case of ``ContactEKF.joints`` (the IMU alive, no joint
    gap): the feet's weights from their P(stable) ``pv`` (nf,) (``models.contact_scale``: ``ia[IA_BINARY]``
    binary, else prob with the floor ``fa[FA_PMIN]``); the slip gate's tests (``ContactEKF._gate_tests``, ``ia[IA_GATE]`` on, the
    posterior ``ia[IA_USABLE]``, ``trust``, ``slip``); :func:`measure` of ``q_j`` into ``K``;
    :func:`gate_ratios` of the tested feet into ``ratio``; then, when none fails (every ratio at most 1), the
    weights into ``w`` (``ia[IA_CHANGED]`` whether one changed; then, with ``ia[IA_QD]``, the feet's process noise
    ``qd[NB:] = qunit / w[qfoot]``), :func:`kin_update` with the covariance ``scale = 1 / w``, and ``trust``
    the feet trusted now. Returns :func:`kin_update`'s status; ``STATUS_TOUCHDOWN`` when a weight crosses 0.5
    upwards (before anything is done: re-anchoring is the Python path's), ``STATUS_GATE`` when a tested foot
    fails (the filter unchanged; ``K``, ``ratio``, ``test`` written, the number of trusted feet in
    ``ia[IA_TRUSTED]``): the same arithmetic as ``joints``' steps one after the other."""
    nf = L[1]
    wn = np.empty(nf)
    for f in range(nf):
        p = pv[f]
        if ia[IA_BINARY]:
            wn[f] = 1.0 if p >= 0.5 else fa[FA_PMIN]
        else:
            wn[f] = fa[FA_PMIN] if fa[FA_PMIN] > p else p
        if wn[f] >= 0.5 > w[f]:
            return STATUS_TOUCHDOWN
    tested = False
    trusted = 0
    for f in range(nf):
        test[f] = False
        if not ia[IA_GATE]:
            continue
        if wn[f] < 0.5:
            slip[f] = False
            continue
        trusted += 1
        if ia[IA_USABLE] and trust[f]:
            test[f] = True
            tested = True
            limits[f] = fa[FA_RELEASE_D2] if slip[f] else fa[FA_GATE_D2]
    ia[IA_TRUSTED] = trusted
    measure(q_j, chain_i, chain_f, cols, leg_f, fa[FA_VAR_U], mwork, K)
    if tested:
        gate_ratios(S, L, K, len(q_j), var_q, post, test, fa[FA_GATE_DT], fa[FA_FLOOR2], fa[FA_GYRO_VAR], limits,
                    ratio)
        for f in range(nf):
            if test[f] and ratio[f] > 1.0:
                return STATUS_GATE
    changed = False
    for f in range(nf):
        if wn[f] != w[f]:
            changed = True
        w[f] = wn[f]
        scale[f] = 1.0 / wn[f]
        if test[f]:
            slip[f] = False
    ia[IA_CHANGED] = changed
    if changed and ia[IA_QD]:
        nb = len(qd) - len(qunit)
        for r in range(len(qunit)):
            qd[nb + r] = qunit[r] / w[qfoot[r]]
    status = kin_update(S, L, K, scale, Wk, ia[IA_SPD] != 0, post, pib, fa[FA_PIB_DT])
    if status:
        return status
    for f in range(nf):
        trust[f] = w[f] >= 0.5
    return STATUS_OK


@njit
def imu_step(S, L, qd, nsub, dt, w0, a0, w1, a1, alpha):
    """One base-IMU sample: the readings interpolated ``w0 + alpha (w1 - w0)`` (and ``a``), :func:`predict`
    over ``nsub`` substeps of ``dt`` s, then the bias-free rate ``omega_i = w1 - b_g``. Returns 1 (nothing
    changed) when a reading is not finite, else 0."""
    for k in range(3):
        if not (math.isfinite(w1[k]) and math.isfinite(a1[k])):
            return STATUS_NONFINITE
    wm = np.empty(3)
    am = np.empty(3)
    for k in range(3):
        wm[k] = w0[k] + alpha * (w1[k] - w0[k])
        am[k] = a0[k] + alpha * (a1[k] - a0[k])
    predict(S, L, qd, nsub, dt, wm, am)
    for k in range(3):
        S[O_OM + k] = w1[k] - S[O_BG + k]
    return STATUS_OK


@njit
def imu_rows(S, L, qd, nsub, dt, ti, om, ac, r0, r1, mount, t_out, out, row):
    """The base-IMU samples ``r0..r1-1`` of a log (stamps ``ti`` (N,) int64 ns, readings ``om`` rad/s and ``ac``
    m/s^2 (N,3)) with the filter at ``ti[r0-1]``: per sample the current estimate into ``out[row]``
    (:func:`estimate`; the rows of samples ``r0-1..r1-2``) and its stamp into ``t_out[row]``, ``row += 1``, then :func:`imu_step` from the
    previous reading, every interval ``nsub`` substeps of ``dt`` s with the process noise ``qd``. The same
    arithmetic as :func:`imu_step` called per sample. Returns the first sample whose reading is not finite
    (nothing changed from it on), else ``r1``."""
    for r in range(r0, r1):
        estimate(S, L, mount, out, row)
        t_out[row] = ti[r - 1]
        row += 1
        t_prev = ti[r - 1]
        t = ti[r]
        alpha = (0.5 * (t_prev + t) - t_prev) / (t - t_prev)
        if imu_step(S, L, qd, nsub, dt, om[r - 1], ac[r - 1], om[r], ac[r], alpha):
            return r
    return r1


# run_events' loop state ``E`` (int64): where it is, the filter's clock, the scheduler, the counters
(E_I, E_K, E_T, E_PEND, E_HAS_PEND, E_DUE, E_HAS_DUE, E_LAST, E_HAS_LAST, E_PIBT, E_HAS_PIBT, E_POSTT, E_HAS_POSTT,
 E_ROW, E_NIMU, E_NUPD, E_NSKIP, E_STATUS, E_T0, E_SPAN, E_PERIOD, E_HALF, E_KGAP, E_KPERIOD, E_NSUB,
 E_SIZE) = range(26)


@njit
def run_events(E, dt, S, L, qd, qunit, qfoot, ti, om, ac, tk, q, Pst, valid, plain, chain_i, chain_f, cols, leg_f,
               mwork, K, Kl, Wk, post, pib, w, trust, slip, test, limits, ratio, scale, var_q, fa, ia, t_out, out):
    """The batch ``ContactEKF.run`` loop in one call, over the base-IMU samples (``ti``, ``om``, ``ac``) and the
    joint samples (``tk``, ``q``, their feet's P(stable) ``Pst`` (nk, nf)) in time order (an IMU sample before
    a joint sample of the same stamp), from ``E[E_I]``, ``E[E_K]`` (the filter at IMU sample ``i - 1``), for
    as long as every event is one the compiled code does exactly as ``imu`` and ``joints`` would:

    * an IMU sample with ``plain[i]`` (``ContactEKF._plain_imu_rows``), ``E_SPAN`` ns after the previous one,
      the filter at the previous one: :func:`imu_step` with the process noise ``qd`` over ``E_NSUB`` substeps
      of ``dt`` s;
    * a joint sample that passed the whole-log check (``valid[k]``): decimated by the rate scheduler (its
      due time ``E_DUE``, ``E_PERIOD``, ``E_HALF``), or a kinematic update at the filter's time with no
      joint gap: :func:`kin_step` (``fa``, ``ia``, ``w``, ``trust``, ``slip``... as there, the slip gate's
      posterior usable per ``E_POSTT``), then the frame copied into ``Kl`` (the latest frame: its IMU mount,
      ``Kl[0:12]``, is what the rows read);
    * each trajectory row (:func:`estimate` into ``out[E_ROW]``, its stamp into ``t_out``) when the next event
      is later than the pending row's stamp.

    Stops before the first event it does not do (``E_I``, ``E_K`` at it; nothing of it done but its pending
    row: the Python loop takes it), among them a touchdown or a foot failing the slip gate (:func:`kin_step`'s
    returns), or at the end; ``E_STATUS`` a :func:`kin_update` failure. The state in ``E`` goes in and comes
    out (``ContactEKF._run_compiled`` copies it from and back to the filter)."""
    ni, nk = len(ti), len(tk)
    i, k, t = E[E_I], E[E_K], E[E_T]
    span, nsub = E[E_SPAN], E[E_NSUB]
    ia[IA_QD] = 1  # qd holds the entries of this dt: kin_step updates the feet's when a weight changes
    while i < ni or k < nk:
        imu_next = k >= nk or (i < ni and ti[i] <= tk[k])
        te = ti[i] if imu_next else tk[k]
        trigger = False
        if imu_next:
            if not (plain[i] and ti[i] - ti[i - 1] == span and t == ti[i - 1]):
                break
        else:
            if not valid[k]:
                break
            if te >= t:
                if E[E_KGAP] > 0 and E[E_HAS_LAST] != 0 and te - E[E_LAST] > E[E_KGAP]:
                    break  # a joint gap: the Python path
                # the scheduler (schedule.RateScheduler.would_trigger)
                trigger = True
                if E[E_PERIOD] > 0:
                    due = te if (E[E_HAS_DUE] == 0 or E[E_DUE] < te - E[E_HALF]) else E[E_DUE]
                    trigger = te >= due - E[E_HALF]
                if trigger and te > t:
                    break  # the update would first predict to the joint stamp: the Python path
        # the pending row, when this event is later (as the Python loop writes it)
        if E[E_HAS_PEND] and te > E[E_PEND]:
            row = E[E_ROW]
            estimate(S, L, Kl[0:12], out, row)
            t_out[row] = t
            E[E_ROW] = row + 1
            E[E_HAS_PEND] = 0
        if imu_next:
            alpha = (0.5 * (t + te) - ti[i - 1]) / (te - ti[i - 1])
            if imu_step(S, L, qd, nsub, dt, om[i - 1], ac[i - 1], om[i], ac[i], alpha):
                break  # not reached: plain readings are finite
            t = te
            E[E_NIMU] += 1
            if te >= E[E_T0]:
                E[E_PEND] = te
                E[E_HAS_PEND] = 1
            i += 1
            continue
        if te < t:  # before the initial time: joints() ignores it
            k += 1
            continue
        if not trigger:  # decimated (schedule.RateScheduler.ready: counted; a decimated sample never moves the due time)
            E[E_LAST], E[E_HAS_LAST] = te, 1
            E[E_NSKIP] += 1
            k += 1
            continue
        # a kinematic update: kin_step, which returns before doing anything at a touchdown or a failing foot
        usable = (ia[IA_GATE] != 0 and E[E_HAS_POSTT] != 0
                  and E[E_POSTT] < t <= E[E_POSTT] + 3 * max(E[E_KPERIOD], 2_000_000))
        ia[IA_USABLE] = usable
        fa[FA_GATE_DT] = (t - E[E_POSTT]) * 1e-9 if usable else 1.0
        fa[FA_PIB_DT] = (te - E[E_PIBT]) * 1e-9 if E[E_HAS_PIBT] != 0 and te > E[E_PIBT] else 0.0
        status = kin_step(q[k], chain_i, chain_f, cols, leg_f, mwork, K, S, L, Wk, post, pib, Pst[k], w, trust, slip,
                          test, limits, ratio, scale, var_q, qd, qunit, qfoot, fa, ia)
        if status == STATUS_TOUCHDOWN or status == STATUS_GATE:
            break  # the Python path (this sample from the start)
        if E[E_PERIOD] > 0:  # the scheduler's update (RateScheduler.ready)
            if E[E_HAS_DUE] == 0 or E[E_DUE] < te - E[E_HALF]:
                E[E_DUE] = te
            E[E_DUE] += E[E_PERIOD]
            E[E_HAS_DUE] = 1
        E[E_LAST], E[E_HAS_LAST] = te, 1
        E[E_PIBT], E[E_HAS_PIBT] = te, 1
        if status:
            E[E_STATUS] = status
            break
        Kl[:] = K
        E[E_NUPD] += 1
        E[E_POSTT], E[E_HAS_POSTT] = t, 1
        k += 1
    E[E_I], E[E_K], E[E_T] = i, k, t


def measure_work_size(n_joints: int, n_frames: int, nr: int) -> int:
    """Scratch size of :func:`measure`: the chain's (:attr:`serow_lcd.robot.chain.Chain.work_size`), the
    reduced joint positions, the frame poses and Jacobians."""
    return 12 * n_joints + nr + n_frames * (16 + 6 * nr)


@njit
def measure(q_j, chain_i, chain_f, cols, leg_f, var_q, Wk, out):
    """:func:`leg_kinematics` with the frames from the compiled forward kinematics
    (:func:`serow_lcd.robot.chain.fk`) instead of Pinocchio, in one call: ``q_j`` (nj,) rad, ``chain_i`` /
    ``chain_f`` the packed chain (IMU frame first, then the soles), ``cols`` the reduced joints' indices into
    ``q_j``, ``leg_f`` ``[R_frame_imu (9), floor (36), var_r (nr)]``, ``var_q`` as in :func:`leg_kinematics`,
    ``Wk`` scratch (:func:`measure_work_size`), ``out`` (:func:`kin_out_size`)."""
    n, nf = chain_i[0], chain_i[1]
    nr = len(cols)
    o = 12 * n
    qr = Wk[o:o + nr]
    for c in range(nr):
        qr[c] = q_j[cols[c]]
    o += nr
    H = Wk[o:o + 16 * nf].reshape(nf, 4, 4)
    o += 16 * nf
    J = Wk[o:o + 6 * nr * nf].reshape(nf, 6, nr)
    _fk(qr, chain_i, chain_f, Wk[0:12 * n], H, J, True)
    leg_kinematics(H, J, cols, len(q_j), leg_f[0:9].reshape(3, 3), var_q, leg_f[45:45 + nr],
                   leg_f[9:45].reshape(6, 6), out)
