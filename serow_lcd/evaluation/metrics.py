"""Accuracy metrics of an estimated base trajectory against a reference (mocap or ground truth).

Knows nothing about how the estimate was made. Poses are ``(t_ns, p_wb (N,3) m, quat_wb (N,4) xyzw)``;
any object with those attributes works (``PoseStream``, ``Trajectory``).

* Association: each reference sample is paired with the estimate sample nearest in time, kept when within
  ``max_dt_s`` (default 5 ms).
* Initial alignment (the only alignment behind the RMSEs, ``ate_m.initial`` and drift): the rigid motion
  that maps the first associated estimate pose onto the first reference pose, ``T = T_ref0 T_est0^-1``
  (the identity when the estimator starts from the first mocap pose), as evo's ``align_origin``.
* ``position_rmse_m``: per world axis, sqrt(mean(e^2)) of ``p_est - p_ref``.
* ``orientation_rmse_deg``: per Euler angle (``R = Rz(yaw) Ry(pitch) Rx(roll)``), sqrt(mean(d^2)) of the angle
  difference ``est - ref`` wrapped to [-180, 180) degrees.
* ``ate_m``: translation RMSE (norm of the 3-D error) after the initial alignment (``initial``) and after the
  least-squares rigid alignment of all associated positions (``se3``, Umeyama without scale).
* ``rpe_1s_m``: RMSE of the translation of ``(T_ref,i^-1 T_ref,i+k)^-1 (T_est,i^-1 T_est,i+k)`` over every i,
  with k the number of reference samples in ``delta_s`` (default 1 s); as evo's RPE with all pairs.
* ``distance_m``: path length of the reference positions taken every 0.1 s (sub-sampling keeps the mocap
  noise from adding length).
* ``drift_pct``: 100 x the final position error (initial alignment) / ``distance_m``.
* ``realtime_factor``: log duration / wall time of the estimation, passed in by the caller.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import SerowError
from ..geometry.so3 import quats_xyzw_to_Rs, rpy
from ..results import Result


@dataclass
class Metrics(Result):
    """The accuracy of one run (see the module docstring for the definitions)."""

    position_rmse_m: dict
    orientation_rmse_deg: dict
    ate_m: dict
    rpe_1s_m: float
    distance_m: float
    drift_pct: float
    realtime_factor: float
    n_poses: int = 0
    duration_s: float = 0.0
    reference: str = "mocap"
    extra: dict = field(default_factory=dict)

    def summary(self) -> str:
        p, o = self.position_rmse_m, self.orientation_rmse_deg
        rows = [
            ("position RMSE x/y/z [m]", f"{p['x']:.4f} / {p['y']:.4f} / {p['z']:.4f}"),
            ("orientation RMSE roll/pitch/yaw [deg]", f"{o['roll']:.3f} / {o['pitch']:.3f} / {o['yaw']:.3f}"),
            ("ATE initial / SE(3) [m]", f"{self.ate_m['initial']:.4f} / {self.ate_m['se3']:.4f}"),
            ("RPE over 1 s [m]", f"{self.rpe_1s_m:.4f}"),
            ("distance [m]", f"{self.distance_m:.3f}"),
            ("drift [% of distance]", f"{self.drift_pct:.3f}"),
            ("real-time factor", f"{self.realtime_factor:.1f}x"),
        ]
        w = max(len(a) for a, _ in rows)
        return "\n".join(f"{a:<{w}}  {b}" for a, b in rows)


def associate(t_est_ns: np.ndarray, t_ref_ns: np.ndarray, max_dt_s: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i_est, i_ref)``: for each reference stamp the nearest estimate stamp within ``max_dt_s``."""
    t_est_ns = np.asarray(t_est_ns, dtype=np.int64)
    t_ref_ns = np.asarray(t_ref_ns, dtype=np.int64)
    if len(t_est_ns) == 0 or len(t_ref_ns) == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    j = np.clip(np.searchsorted(t_est_ns, t_ref_ns), 1, max(len(t_est_ns) - 1, 1))
    if len(t_est_ns) == 1:
        j = np.zeros(len(t_ref_ns), dtype=int)
    else:
        left = np.abs(t_ref_ns - t_est_ns[j - 1]) <= np.abs(t_est_ns[j] - t_ref_ns)
        j = np.where(left, j - 1, j)
    ok = np.abs(t_est_ns[j] - t_ref_ns) <= int(max_dt_s * 1e9)
    return j[ok], np.flatnonzero(ok)


def umeyama_se3(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid motion ``(R, t)`` minimising sum |R src_i + t - dst_i|^2 (Umeyama 1991, no scale)."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    C = (dst - mu_d).T @ (src - mu_s) / len(src)
    U, _, Vt = np.linalg.svd(C)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    return R, mu_d - R @ mu_s


def _rmse(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def evaluate(estimate, reference, realtime_factor: float = float("nan"), max_dt_s: float = 0.005,
             delta_s: float = 1.0, distance_step_s: float = 0.1, reference_name: str = "mocap") -> Metrics:
    """The :class:`Metrics` of ``estimate`` against ``reference`` (module docstring)."""
    ie, ir = associate(estimate.t_ns, reference.t_ns, max_dt_s)
    if len(ie) < 2:
        raise SerowError(f"cannot evaluate: fewer than 2 estimate poses within {max_dt_s * 1e3:.1f} ms of a "
                         f"{reference_name} pose (estimate {len(estimate.t_ns)} poses, {reference_name} "
                         f"{len(reference.t_ns)})")
    t = np.asarray(reference.t_ns, dtype=np.int64)[ir]
    p_e = np.asarray(estimate.p_wb, dtype=float)[ie]
    p_r = np.asarray(reference.p_wb, dtype=float)[ir]
    R_e = quats_xyzw_to_Rs(np.asarray(estimate.quat_wb, dtype=float)[ie])
    R_r = quats_xyzw_to_Rs(np.asarray(reference.quat_wb, dtype=float)[ir])
    for name, a in (("estimate position", p_e), ("estimate orientation", R_e), (f"{reference_name} position", p_r),
                    (f"{reference_name} orientation", R_r)):
        if not np.all(np.isfinite(a)):
            raise SerowError(f"cannot evaluate: {name} has non-finite values")
    # initial alignment: T = T_r0 T_e0^-1
    R_a = R_r[0] @ R_e[0].T
    t_a = p_r[0] - R_a @ p_e[0]
    p_a = p_e @ R_a.T + t_a
    R_ea = R_a[None] @ R_e
    e = p_a - p_r
    d_rpy = rpy(R_ea) - rpy(R_r)
    d_rpy = (d_rpy + np.pi) % (2 * np.pi) - np.pi
    d_deg = np.degrees(d_rpy)
    R_u, t_u = umeyama_se3(p_e, p_r)
    e_u = p_e @ R_u.T + t_u - p_r
    # RPE over delta_s, in reference samples
    dt_med = float(np.median(np.diff(t))) * 1e-9 if len(t) > 1 else float("nan")
    k = max(1, int(round(delta_s / dt_med))) if np.isfinite(dt_med) and dt_med > 0 else 1
    if len(t) > k:
        Ri, Rj, pi_r, pj_r = R_r[:-k], R_r[k:], p_r[:-k], p_r[k:]
        Ei, pi_e, pj_e = R_e[:-k], p_e[:-k], p_e[k:]
        # relative motions in the frame of pose i
        dR_r = np.swapaxes(Ri, 1, 2) @ Rj
        dp_r = np.einsum("nji,nj->ni", Ri, pj_r - pi_r)
        dp_e = np.einsum("nji,nj->ni", Ei, pj_e - pi_e)
        # E = dT_r^-1 dT_e: translation part = dR_r^T (dp_e - dp_r)
        err = np.einsum("nji,nj->ni", dR_r, dp_e - dp_r)
        rpe = _rmse(np.linalg.norm(err, axis=1))
    else:
        rpe = float("nan")
    ks = max(1, int(round(distance_step_s / dt_med))) if np.isfinite(dt_med) and dt_med > 0 else 1
    sub = p_r[::ks]
    if (len(p_r) - 1) % ks:
        sub = np.vstack([sub, p_r[-1:]])
    distance = float(np.sum(np.linalg.norm(np.diff(sub, axis=0), axis=1)))
    drift = 100.0 * float(np.linalg.norm(e[-1])) / distance if distance > 0 else float("nan")
    return Metrics(
        position_rmse_m={"x": _rmse(e[:, 0]), "y": _rmse(e[:, 1]), "z": _rmse(e[:, 2])},
        orientation_rmse_deg={"roll": _rmse(d_deg[:, 0]), "pitch": _rmse(d_deg[:, 1]), "yaw": _rmse(d_deg[:, 2])},
        ate_m={"initial": _rmse(np.linalg.norm(e, axis=1)), "se3": _rmse(np.linalg.norm(e_u, axis=1))},
        rpe_1s_m=rpe, distance_m=distance, drift_pct=drift, realtime_factor=float(realtime_factor),
        n_poses=len(ie), duration_s=float((t[-1] - t[0]) * 1e-9), reference=reference_name,
    )


def error_series(estimate, reference, max_dt_s: float = 0.005) -> dict:
    """Per-sample errors for plots: ``t_ns``, ``e_p`` (N,3) m (initial alignment), ``e_rpy_deg`` (N,3)."""
    ie, ir = associate(estimate.t_ns, reference.t_ns, max_dt_s)
    p_e = np.asarray(estimate.p_wb, dtype=float)[ie]
    p_r = np.asarray(reference.p_wb, dtype=float)[ir]
    R_e = quats_xyzw_to_Rs(np.asarray(estimate.quat_wb, dtype=float)[ie])
    R_r = quats_xyzw_to_Rs(np.asarray(reference.quat_wb, dtype=float)[ir])
    if len(ie) == 0:
        return {"t_ns": np.zeros(0, dtype=np.int64), "e_p": np.zeros((0, 3)), "e_rpy_deg": np.zeros((0, 3))}
    R_a = R_r[0] @ R_e[0].T
    t_a = p_r[0] - R_a @ p_e[0]
    e = p_e @ R_a.T + t_a - p_r
    d = rpy(R_a[None] @ R_e) - rpy(R_r)
    d = np.degrees((d + np.pi) % (2 * np.pi) - np.pi)
    return {"t_ns": np.asarray(reference.t_ns, dtype=np.int64)[ir], "e_p": e, "e_rpy_deg": d}
