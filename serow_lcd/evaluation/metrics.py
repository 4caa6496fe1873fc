"""Accuracy metrics of an estimated base trajectory against a reference (mocap or ground truth).

Pure functions on trajectories: they know nothing about how the estimate was made. Poses are
``(t_ns, p_wb (N,3) m, quat_wb (N,4) xyzw)``; any object with those attributes works (``PoseStream``,
``Trajectory``). The definitions, with the evo command each one matches, are in ``docs/metrics.md``:

* Association: each reference sample is paired with the estimate sample nearest in time, kept when within
  ``max_dt_s`` (default 5 ms). Every figure is computed on these raw pairs.
* Alignments (the rigid motion ``T = (R, t)`` applied to the estimate, ``p' = R p + t``, ``R_wb' = R R_wb``):
  ``initial`` position and yaw (4 DoF) fitted over the first ``align_window_s`` (default 1 s) of pairs:
  the yaw maximises ``sum tr(Rz^T R_ref,i R_est,i^T)``, the translation maps the mean estimate position onto
  the mean reference position. Roll and pitch are observable from gravity, so they are never fitted away;
  the window average keeps one noisy mocap sample from tilting or shifting the whole run.
  ``4dof``: yaw and translation fitted to all positions by least squares (Umeyama restricted to a rotation
  about the world z axis). ``se3``: rotation and translation fitted to all positions (Umeyama without
  scale, evo's ``--align``).
* ``ate_m[a]`` (APE of the translation part, evo ``evo_ape``): RMSE of ``|p'_est - p_ref|`` after alignment
  ``a``; ``ape_rot_deg[a]``: RMSE of the angle of ``R_ref^T R'_est``.
* ``position_rmse_m`` per world axis and ``orientation_rmse_deg`` per Euler angle (``R = Rz(yaw) Ry(pitch)
  Rx(roll)``, differences wrapped to [-180, 180) degrees): after the ``initial`` alignment. Their norm over
  the axes is ``ate_m["initial"]``.
* RPE (evo ``evo_rpe``, translation part, all pairs): RMSE of the translation of
  ``(T_ref,i^-1 T_ref,j)^-1 (T_est,i^-1 T_est,j)`` over the pairs (i, j) ``delta`` apart: in seconds (``1s``:
  j the sample nearest ``t_i + delta``, within half a sample period; on evenly spaced stamps evo's
  ``--delta_unit f`` with delta / period frames), or in metres travelled along the reference (``1m``: j the
  sample whose distance along the reference is nearest ``d_i + delta``, within 10 % of delta, as evo's
  ``--delta_unit m --all_pairs`` with pairs from the reference). ``rpe_m`` holds every delta asked for; ``rpe_1s_m`` and
  ``rpe_1m_m`` are always there.
* ``distance_m``: path length of the reference positions (all of them, between the first and the last paired
  stamp) smoothed by a ``distance_step_s`` (0.1 s) moving average and taken every ``distance_step_s`` (mocap
  noise would otherwise add length); the RPE's distances along the reference come from the same path.
* ``drift_pct``: 100 x |mean position error over the last ``align_window_s``| (``initial`` alignment) /
  ``distance_m`` (None when the reference moved less than 1 mm; an RPE with no pair that far apart is None too).
* ``realtime_factor``: log duration / wall time of the estimation, passed in by the caller.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, SerowError
from ..geometry.so3 import exp as so3_exp
from ..geometry.so3 import quats_xyzw_to_Rs, rpy
from ..log import all_finite
from ..results import Result

ALIGN_WINDOW_S = 1.0          # the initial alignment averages the pairs of the first second
DEFAULT_DELTAS = ("1s", "1m")  # RPE deltas always reported
RPE_REL_TOL = 0.1             # a pair is kept when its spacing is within 10 % of delta (evo's rel_delta_tol)
ALIGNMENTS = ("initial", "4dof", "se3")


@dataclass(frozen=True)
class Delta:
    """An RPE spacing: ``value`` in ``unit`` (``s`` time, ``m`` distance along the reference)."""

    value: float
    unit: str

    @property
    def key(self) -> str:
        return f"{self.value:g}{self.unit}"


def delta_label(key: str) -> str:
    """``'1s'`` -> ``'1 s'`` (the key of ``rpe_m`` as printed)."""
    d = parse_delta(key)
    return f"{d.value:g} {d.unit}"


def parse_delta(text) -> Delta:
    """``'1s'``, ``'0.5 m'``... -> :class:`Delta`; a one-line :class:`ConfigError` otherwise."""
    if isinstance(text, Delta):
        return text
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(s|m)\s*", str(text))
    if not m or not float(m.group(1)) > 0:
        raise ConfigError(f"RPE delta '{text}': give a positive number and a unit, s or m (e.g. 1s, 0.5m)")
    return Delta(float(m.group(1)), m.group(2))


@dataclass
class Alignment:
    """A rigid motion applied to the estimate: ``p' = R p + t``, ``R_wb' = R R_wb``; ``n_poses`` the pairs
    it was fitted on."""

    kind: str
    R: np.ndarray
    t: np.ndarray
    n_poses: int

    def apply(self, p: np.ndarray, Rs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.move(p), self.rotate(Rs)

    def move(self, p: np.ndarray) -> np.ndarray:
        """Positions (N,3) m: ``R p + t``."""
        return p @ self.R.T + self.t

    def rotate(self, Rs: np.ndarray) -> np.ndarray:
        """Orientations (N,3,3): ``R R_wb``."""
        return self.R[None] @ Rs

    def to_dict(self) -> dict:
        r, pch, y = np.degrees(rpy(self.R))
        return {"dof": "position+yaw" if self.kind != "se3" else "SE(3)", "n_poses": int(self.n_poses),
                "yaw_deg": float(y), "roll_deg": float(r), "pitch_deg": float(pch),
                "t_m": [float(v) for v in self.t]}


@dataclass
class Metrics(Result):
    """The accuracy of one run against one reference (module docstring; ``docs/metrics.md``)."""

    position_rmse_m: dict
    orientation_rmse_deg: dict
    ate_m: dict
    ape_rot_deg: dict
    rpe_1s_m: float | None     # None: no pair of poses that far apart
    rpe_1m_m: float | None
    rpe_m: dict
    distance_m: float
    drift_pct: float | None    # None: the reference did not move
    realtime_factor: float
    n_poses: int = 0            # pairs scored (reference samples with an estimate within max_dt_s)
    reference_rate_hz: float = float("nan")
    duration_s: float = 0.0
    reference: str = "mocap"
    alignment: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def summary(self) -> str:
        return "\n".join(summary_lines([self.to_dict()], [self.reference]))


def summary_lines(metrics: list, names: list) -> list:
    """Rows ``name  value(ref 1)  value(ref 2)...`` of metrics dicts (``Metrics.to_dict()``) side by side,
    with the names used in metrics.json, the compare tables and docs/metrics.md."""
    w_s = metrics[0].get("alignment", {}).get("window_s", ALIGN_WINDOW_S)

    def f(v, d):
        return "-" if v is None or not math.isfinite(v) else f"{v:.{d}f}"

    rows = [("", names)]
    rows.append((f"ATE initial [m] (position + yaw over the first {w_s:g} s)",
                 [f(m["ate_m"]["initial"], 4) for m in metrics]))
    rows.append(("  x / y / z RMSE [m]", [" / ".join(f(m["position_rmse_m"][a], 4) for a in "xyz") for m in metrics]))
    rows.append(("  roll / pitch / yaw RMSE [deg]",
                 [" / ".join(f(m["orientation_rmse_deg"][a], 3) for a in ("roll", "pitch", "yaw")) for m in metrics]))
    rows.append(("ATE 4-DoF / SE(3) [m] (least-squares alignment)",
                 [f"{f(m['ate_m']['4dof'], 4)} / {f(m['ate_m']['se3'], 4)}" for m in metrics]))
    rows.append(("APE rotation initial [deg]", [f(m["ape_rot_deg"]["initial"], 3) for m in metrics]))
    keys = list(metrics[0]["rpe_m"])
    rows.append((f"RPE {' / '.join(delta_label(k) for k in keys)} [m]",
                 [" / ".join(f(m["rpe_m"].get(k), 4) for k in keys) for m in metrics]))
    rows.append(("distance walked [m]", [f(m["distance_m"], 3) for m in metrics]))
    rows.append(("drift [% of distance]", [f(m["drift_pct"], 3) for m in metrics]))
    w0 = max(len(a) for a, _ in rows)
    w1 = [max(len(r[1][k]) for r in rows) for k in range(len(metrics))]
    return [f"  {a:<{w0}}  " + "  ".join(f"{v:<{w1[k]}}" for k, v in enumerate(vals)).rstrip()
            for a, vals in rows]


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


def umeyama_4dof(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaw rotation ``Rz`` and translation ``t`` minimising sum |Rz src_i + t - dst_i|^2 (closed form:
    the yaw maximises sum dst_i . Rz src_i over the centred points)."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    s, d = src - mu_s, dst - mu_d
    yaw = math.atan2(float(np.sum(s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0])),
                     float(np.sum(s[:, 0] * d[:, 0] + s[:, 1] * d[:, 1])))
    R = so3_exp([0.0, 0.0, yaw])
    return R, mu_d - R @ mu_s


def initial_alignment(t_s: np.ndarray, p_e: np.ndarray, R_e: np.ndarray, p_r: np.ndarray, R_r: np.ndarray,
                      window_s: float = ALIGN_WINDOW_S) -> Alignment:
    """Position + yaw alignment from the pairs within ``window_s`` of the first (at least one pair): the yaw
    of the mean relative orientation (maximising ``sum tr(Rz^T R_r,i R_e,i^T)``), then the translation that
    maps the window's mean estimate position onto its mean reference position."""
    w = (t_s - t_s[0]) <= window_s
    M = np.einsum("nij,nkj->ik", R_r[w], R_e[w])
    R = so3_exp([0.0, 0.0, math.atan2(M[1, 0] - M[0, 1], M[0, 0] + M[1, 1])])
    return Alignment("initial", R, p_r[w].mean(axis=0) - R @ p_e[w].mean(axis=0), int(np.count_nonzero(w)))


def path_distances(t_s: np.ndarray, p: np.ndarray, step_s: float = 0.1) -> np.ndarray:
    """Distance travelled (m) along the path ``p`` (N,3) up to each sample: the path smoothed by a centred
    moving average about ``step_s`` long (the ends extended by point reflection, so that a straight line
    stays exact), taken every ``step_s`` and interpolated back onto the samples (``step_s`` 0: the raw
    polyline, evo's ``accumulated_distances``)."""
    n = len(p)
    if n < 2:
        return np.zeros(n)
    dt = float(np.median(np.diff(t_s)))
    m = max(1, round(step_s / dt)) if step_s > 0 and dt > 0 else 1
    h = min(m // 2, n - 1)
    if h > 0:
        ext = np.vstack([2 * p[0] - p[h:0:-1], p, 2 * p[-1] - p[-2:-h - 2:-1]])
        c = np.vstack([np.zeros((1, 3)), np.cumsum(ext, axis=0)])
        p = (c[2 * h + 1:] - c[:-2 * h - 1]) / (2 * h + 1)
    idx = np.unique(np.r_[np.arange(0, n, m), n - 1])
    d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p[idx], axis=0), axis=1))]
    return np.interp(np.arange(n), idx, d)


def rpe_pairs(delta: Delta, t_s: np.ndarray, dist_m: np.ndarray | None, rel_tol: float = RPE_REL_TOL) -> tuple:
    """Index pairs ``(i, j)``, j > i, ``delta`` apart in time (``t_s``) or in distance along the reference
    (``dist_m``): for each i the j whose spacing is nearest delta (the first on ties, as argmin), kept when
    within half the median sample period (time) or ``rel_tol * delta`` (distance, evo's tolerance)."""
    x = t_s if delta.unit == "s" else dist_m
    n = len(x)
    if n < 2:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    tol = 0.5 * float(np.median(np.diff(t_s))) + 1e-9 if delta.unit == "s" else rel_tol * delta.value
    i = np.arange(n - 1)
    target = x[i] + delta.value
    j = np.clip(np.searchsorted(x, target, side="left"), i + 1, n - 1)
    jm = np.maximum(j - 1, i + 1)  # the candidate before, still after i
    j = np.where(np.abs(x[jm] - target) <= np.abs(x[j] - target), jm, j)
    # on a plateau (no motion) the first index at the nearest value
    j = np.maximum(np.searchsorted(x, x[j], side="left"), i + 1)
    ok = np.abs(x[j] - target) <= tol
    return i[ok], j[ok]


def _norms(d: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(d, axis=1)`` of vectors d (N,3), the same numbers, without a reduction along rows of 3."""
    return np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])


def _rows(idx: np.ndarray):
    """``idx`` as a slice when its indices are consecutive (a view instead of a copy when indexing), else
    itself."""
    if len(idx) and int(idx[-1]) - int(idx[0]) + 1 == len(idx) and (np.diff(idx) == 1).all():
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


def rpe_translation(i: np.ndarray, j: np.ndarray, p_e, R_e, p_r, R_r) -> np.ndarray:
    """|translation of (T_r,i^-1 T_r,j)^-1 (T_e,i^-1 T_e,j)| per pair (m): that translation is
    ``dR_r^T (dp_e - dp_r)`` with ``dp = R_i^T (p_j - p_i)``, and the rotation ``dR_r^T`` keeps the norm."""
    i, j = _rows(i), _rows(j)
    dp_r = np.einsum("nji,nj->ni", R_r[i], p_r[j] - p_r[i])
    dp_e = np.einsum("nji,nj->ni", R_e[i], p_e[j] - p_e[i])
    return _norms(dp_e - dp_r)


def _angles_after(R_al: np.ndarray, K: np.ndarray) -> np.ndarray:
    """The rotation angles (rad) of ``R_r,n^T R_al R_e,n`` from ``K = R_e R_r^T`` (N,3,3): the same angles as
    those of its conjugate ``R_al K_n`` (the formula of :func:`serow_lcd.geometry.so3.rotation_angles`: ``atan2(|vee(M - M^T)|, tr M - 1)``),
    whose four needed terms are linear in K's nine: one (N,9) x (9,4) product per alignment."""
    C = np.zeros((3, 3, 4))  # (R_al K)[a, c] = sum_b R_al[a, b] K[b, c]
    for col, (a, c, sign) in enumerate([(2, 1, 1), (1, 2, -1), (0, 2, 1), (2, 0, -1), (1, 0, 1), (0, 1, -1)]):
        C[:, c, col // 2] += sign * R_al[a, :]
    for a in range(3):
        C[:, a, 3] += R_al[a, :]
    v = K.reshape(len(K), 9) @ C.reshape(9, 4)
    return np.arctan2(_norms(v[:, :3]), v[:, 3] - 1.0)


def _rmse(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def _wrap_deg(d_rad: np.ndarray) -> np.ndarray:
    return np.degrees((d_rad + np.pi) % (2 * np.pi) - np.pi)


def _pairs(estimate, reference, max_dt_s: float, reference_name: str, need: int = 2) -> tuple:
    ie, ir = associate(estimate.t_ns, reference.t_ns, max_dt_s)
    if len(ie) < need:
        raise SerowError(f"cannot evaluate: fewer than {need} estimate poses within {max_dt_s * 1e3:.1f} ms of a "
                         f"{reference_name} pose (estimate {len(estimate.t_ns)} poses, {reference_name} "
                         f"{len(reference.t_ns)})")
    t_ns = np.asarray(reference.t_ns, dtype=np.int64)[ir]
    ie, ir = _rows(ie), _rows(ir)  # the arrays below are only read
    p_e = np.asarray(estimate.p_wb, dtype=float)[ie]
    p_r = np.asarray(reference.p_wb, dtype=float)[ir]
    q_e = np.asarray(estimate.quat_wb, dtype=float)[ie]
    q_r = np.asarray(reference.quat_wb, dtype=float)[ir]
    for name, a in (("estimate position", p_e), ("estimate orientation", q_e), (f"{reference_name} position", p_r),
                    (f"{reference_name} orientation", q_r)):
        if not all_finite(a):
            raise SerowError(f"cannot evaluate: {name} has non-finite values")
    return t_ns, p_e, quats_xyzw_to_Rs(q_e), p_r, quats_xyzw_to_Rs(q_r)


def fit_alignment(kind: str, t_s, p_e, R_e, p_r, R_r, window_s: float = ALIGN_WINDOW_S) -> Alignment:
    """The :class:`Alignment` ``kind`` (``initial``, ``4dof``, ``se3``; module docstring) of the pairs."""
    if kind == "initial":
        return initial_alignment(t_s, p_e, R_e, p_r, R_r, window_s)
    if kind not in ALIGNMENTS:
        raise ConfigError(f"unknown alignment '{kind}' (known: {', '.join(ALIGNMENTS)})")
    R, t = (umeyama_4dof if kind == "4dof" else umeyama_se3)(p_e, p_r)
    return Alignment(kind, R, t, len(p_e))


def evaluate(estimate, reference, realtime_factor: float = float("nan"), max_dt_s: float = 0.005,
             deltas=DEFAULT_DELTAS, align_window_s: float = ALIGN_WINDOW_S, distance_step_s: float = 0.1,
             reference_name: str = "mocap") -> Metrics:
    """The :class:`Metrics` of ``estimate`` against ``reference`` (module docstring)."""
    deltas = list(dict.fromkeys([parse_delta(d) for d in (*DEFAULT_DELTAS, *deltas)]))
    t_ns, p_e, R_e, p_r, R_r = _pairs(estimate, reference, max_dt_s, reference_name)
    t_s = (t_ns - t_ns[0]) * 1e-9
    al = {k: fit_alignment(k, t_s, p_e, R_e, p_r, R_r, align_window_s) for k in ALIGNMENTS}
    ate, ape_rot = {}, {}
    K = R_e @ np.swapaxes(R_r, 1, 2)  # shared by the alignments' orientation errors
    e_init = None  # the initial alignment's position errors, for the per-axis errors below
    for kind, a in al.items():
        e = a.move(p_e) - p_r
        if kind == "initial":
            e_init = e
        ate[kind] = _rmse(_norms(e))
        ape_rot[kind] = _rmse(np.degrees(_angles_after(a.R, K)))
    del K
    R_a = al["initial"].rotate(R_e)
    d_deg = _wrap_deg(rpy(R_a) - rpy(R_r))
    # distances along the whole reference (not only the paired samples: the same for every estimate rate)
    p_ref = np.asarray(reference.p_wb, dtype=float)
    ok = np.isfinite(p_ref[:, 0]) & np.isfinite(p_ref[:, 1]) & np.isfinite(p_ref[:, 2])  # per column: fast
    t_ref = (np.asarray(reference.t_ns, dtype=np.int64)[ok] - t_ns[0]) * 1e-9
    dist = np.interp(t_s, t_ref, path_distances(t_ref, p_ref[ok], distance_step_s))
    dist -= dist[0]
    rpe = {}
    for d in deltas:
        i, j = rpe_pairs(d, t_s, dist)
        v = _rmse(rpe_translation(i, j, p_e, R_e, p_r, R_r))
        rpe[d.key] = v if math.isfinite(v) else None  # no pair that far apart (JSON null, printed "-")
    distance = float(dist[-1])
    final = e_init[t_s >= t_s[-1] - align_window_s].mean(axis=0)
    drift = 100.0 * float(np.linalg.norm(final)) / distance if distance > 1e-3 else None  # moved 1 mm or more
    alignment = {k: a.to_dict() for k, a in al.items()}
    alignment["window_s"] = float(align_window_s)
    return Metrics(
        position_rmse_m={a: _rmse(e_init[:, k]) for k, a in enumerate("xyz")},
        orientation_rmse_deg={a: _rmse(d_deg[:, k]) for k, a in enumerate(("roll", "pitch", "yaw"))},
        ate_m=ate, ape_rot_deg=ape_rot, rpe_1s_m=rpe["1s"], rpe_1m_m=rpe["1m"], rpe_m=rpe,
        distance_m=distance, drift_pct=drift, realtime_factor=float(realtime_factor), n_poses=len(t_ns),
        reference_rate_hz=float(1.0 / np.median(np.diff(t_s))) if len(t_s) > 1 else float("nan"),
        duration_s=float(t_s[-1]), reference=reference_name, alignment=alignment,
    )


def error_series(estimate, reference, max_dt_s: float = 0.005, align: str = "initial",
                 align_window_s: float = ALIGN_WINDOW_S) -> dict:
    """Per-pair errors for figures, after alignment ``align`` (``initial``, ``4dof``, ``se3``): ``t_ns``,
    ``e_p`` (N,3) m (``p_est - p_ref`` in the world frame), ``e_rpy_deg`` (N,3) (roll, pitch, yaw of the
    estimate minus those of the reference, wrapped)."""
    t_ns, p_e, R_e, p_r, R_r = _pairs(estimate, reference, max_dt_s, "reference", need=0)
    if len(t_ns) == 0:
        return {"t_ns": t_ns, "e_p": np.zeros((0, 3)), "e_rpy_deg": np.zeros((0, 3))}
    t_s = (t_ns - t_ns[0]) * 1e-9
    p_a, R_a = fit_alignment(align, t_s, p_e, R_e, p_r, R_r, align_window_s).apply(p_e, R_e)
    return {"t_ns": t_ns, "e_p": p_a - p_r, "e_rpy_deg": _wrap_deg(rpy(R_a) - rpy(R_r))}
