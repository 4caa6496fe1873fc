"""SO(3) maths for the estimators: hat/vee, exponential and logarithm, right Jacobians, quaternions.

Conventions: ``exp(phi)`` maps a rotation vector phi (3,) rad to a rotation matrix; a *right* perturbation
``R ⊕ d = R @ exp(d)`` expresses the error in the body frame; ``R1 ⊖ R2 = log(R2.T @ R1)`` so that
``(R ⊕ d) ⊖ R == d``. Quaternions are (x, y, z, w), as on disk. Scalar code uses ``math`` for speed: these
functions are called several times per IMU sample.
"""
from __future__ import annotations

import math

import numpy as np

_EPS = 1e-8
_I3 = np.eye(3)  # never written


def skew(v) -> np.ndarray:
    """The matrix [v]x with ``skew(a) @ b == cross(a, b)``."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (much cheaper than ``np.cross`` for single vectors)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def vee(S: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` (antisymmetric part)."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def exp(phi) -> np.ndarray:
    """Rotation matrix of the rotation vector ``phi`` (3,) rad (Rodrigues)."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    t2 = x * x + y * y + z * z
    if t2 < _EPS * _EPS:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    return np.array([
        [1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y],
        [b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x],
        [b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)],
    ])


def log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) rad of the rotation matrix ``R``, angle in [0, pi]."""
    c = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if c > 1.0 - 1e-10:  # small angle: log ~ vee(R - R.T) / 2 (1 + theta^2/6)
        s2 = 0.25 * float(w @ w)
        return 0.5 * w * (1.0 + s2 / 6.0)
    t = math.acos(c)
    if c < -0.999:  # near pi: axis from the symmetric part, (R + R^T)/2 = c I + (1 - c) a a^T
        B = (0.5 * (R + R.T) - c * np.eye(3)) / (1.0 - c)
        k = int(np.argmax(np.diag(B)))
        axis = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
        if float(axis @ w) < 0:
            axis = -axis
        return t * axis / np.linalg.norm(axis)
    return (0.5 * t / math.sin(t)) * w


def right_jacobian(phi) -> np.ndarray:
    """Right Jacobian Jr(phi): ``exp(phi + d) ~= exp(phi) @ exp(Jr(phi) @ d)`` for small d."""
    phi = np.asarray(phi, dtype=np.float64)  # np.float64, not float: numba compiles this function too
    t2 = float(phi @ phi)
    K = skew(phi)
    if t2 < 1e-10:
        return _I3 - 0.5 * K + K @ K / 6.0
    t = math.sqrt(t2)
    return _I3 - (1.0 - math.cos(t)) / t2 * K + (t - math.sin(t)) / (t2 * t) * (K @ K)


def right_jacobian_inv(phi) -> np.ndarray:
    """Inverse of :func:`right_jacobian`: ``log(exp(phi) @ exp(d)) ~= phi + Jr^-1(phi) @ d``."""
    phi = np.asarray(phi, dtype=float)
    t2 = float(phi @ phi)
    K = skew(phi)
    if t2 < 1e-10:
        return np.eye(3) + 0.5 * K + K @ K / 12.0
    t = math.sqrt(t2)
    return np.eye(3) + 0.5 * K + (1.0 / t2 - (1.0 + math.cos(t)) / (2.0 * t * math.sin(t))) * (K @ K)


def plus(R: np.ndarray, d) -> np.ndarray:
    """Right perturbation ``R @ exp(d)``."""
    return R @ exp(d)


def minus(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """``log(R2.T @ R1)``, so that ``minus(plus(R, d), R) == d``."""
    return log(R2.T @ R1)


def normalize(R: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD), to remove round-off drift."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return U @ D @ Vt


def quat_xyzw_to_R(q) -> np.ndarray:
    """Rotation matrix of the quaternion (x, y, z, w) (normalised first)."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0 or not math.isfinite(n):
        raise ValueError(f"quaternion {tuple(q)} has no rotation (norm {n})")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def R_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) with w >= 0 of the rotation matrix ``R``."""
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def quats_xyzw_to_Rs(q: np.ndarray) -> np.ndarray:
    """Vectorised :func:`quat_xyzw_to_R`: (N,4) xyzw -> (N,3,3). Each product of two components once, on
    (N,) arrays, each entry written once: the numbers of the entry-by-entry formula, bit for bit."""
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    x, y, z, w = q.T.copy()  # contiguous components (a log's quaternions are a strided view)
    n = np.sqrt(x * x + y * y + z * z + w * w)  # np.linalg.norm(q, axis=1): the row's squares summed in order
    x /= n
    y /= n
    z /= n
    w /= n
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, xw, yw, zw = x * y, x * z, y * z, x * w, y * w, z * w
    R = np.empty((len(q), 3, 3))
    for k, s in enumerate((yy + zz, xx + zz, xx + yy)):  # 1 - 2 (b^2 + c^2) on the diagonal
        s *= 2
        np.subtract(1, s, out=R[:, k, k])
    for (a, b), s in zip(((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)),
                         (xy - zw, xz + yw, xy + zw, yz - xw, xz - yw, yz + xw)):
        np.multiply(s, 2, out=R[:, a, b])
    return R


def rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of ``R = Rz(yaw) Ry(pitch) Rx(roll)``; works on (3,3) or (N,3,3)."""
    R = np.asarray(R)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def rotation_angles(R: np.ndarray) -> np.ndarray:
    """Rotation angle (rad, in [0, pi]) of each matrix of ``R`` (N,3,3): ``atan2(|vee(R - R^T)|, tr R - 1)``,
    accurate for small and large angles alike."""
    R = np.asarray(R, dtype=float)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return np.arctan2(np.linalg.norm(w, axis=-1), R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)


def Rs_to_quats_xyzw(R: np.ndarray) -> np.ndarray:
    """Vectorised :func:`R_to_quat_xyzw`: (N,3,3) -> (N,4) xyzw with w >= 0."""
    R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    # the four candidate magnitudes 4q_i^2, take the largest per row for conditioning
    c = np.stack([1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22], axis=1)
    k = np.argmax(c, axis=1)
    q = np.empty((len(R), 4))
    s = 2.0 * np.sqrt(np.maximum(c[np.arange(len(R)), k], 1e-300))
    r21, r12 = R[:, 2, 1], R[:, 1, 2]
    r02, r20 = R[:, 0, 2], R[:, 2, 0]
    r10, r01 = R[:, 1, 0], R[:, 0, 1]
    for kk, (x, y, z, w) in enumerate([
        (lambda s: 0.25 * s, lambda s: (r01 + r10) / s, lambda s: (r02 + r20) / s, lambda s: (r21 - r12) / s),
        (lambda s: (r01 + r10) / s, lambda s: 0.25 * s, lambda s: (r12 + r21) / s, lambda s: (r02 - r20) / s),
        (lambda s: (r02 + r20) / s, lambda s: (r12 + r21) / s, lambda s: 0.25 * s, lambda s: (r10 - r01) / s),
        (lambda s: (r21 - r12) / s, lambda s: (r02 - r20) / s, lambda s: (r10 - r01) / s, lambda s: 0.25 * s),
    ]):
        m = k == kk
        if np.any(m):
            sm = s
            q[m, 0], q[m, 1], q[m, 2], q[m, 3] = x(sm)[m], y(sm)[m], z(sm)[m], w(sm)[m]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q


def skews(v: np.ndarray) -> np.ndarray:
    """Vectorised :func:`skew`: (N,3) -> (N,3,3)."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def exps(phi: np.ndarray) -> np.ndarray:
    """Vectorised :func:`exp`: rotation vectors (N,3) rad -> rotation matrices (N,3,3) (Rodrigues)."""
    phi = np.asarray(phi, dtype=float)
    t2 = np.einsum("ni,ni->n", phi, phi)
    t = np.sqrt(t2)
    small = t2 < _EPS * _EPS
    ts = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(ts)) / np.where(small, 1.0, t2))
    K = skews(phi)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def rotate_by_quats_xyzw(q_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (N,3) by unit quaternions ``q_xyzw`` (N,4): ``R(q) v`` row by row."""
    u, w = q_xyzw[:, :3], q_xyzw[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def logs(R: np.ndarray) -> np.ndarray:
    """Vectorised :func:`log`: rotation matrices (N,3,3) -> rotation vectors (N,3) rad (angles below pi; near pi
    the axis comes from the symmetric part, as in :func:`log`)."""
    R = np.asarray(R, dtype=float)
    c = np.clip(0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    t = np.arccos(c)
    small = c > 1.0 - 1e-10
    s = np.where(small, 1.0, np.sin(t))
    k = np.where(small, 0.5 * (1.0 + 0.25 * np.einsum("ni,ni->n", w, w) / 6.0), 0.5 * t / s)
    out = k[:, None] * w
    for i in np.flatnonzero(c < -0.999):  # near pi: the scalar path's symmetric-part axis
        out[i] = log(R[i])
    return out


def rpy_to_R(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The rotation ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (rad; the URDF convention, inverse of :func:`rpy`)."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])
