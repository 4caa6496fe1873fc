"""Which foot stands when, on the grid, from the F/T load (sign-agnostic: the force magnitude) and the IMU
(still periods); and the world vertical in the IMU frame that the kinematics predict from it."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import limits as L
from .grid import Grid
from .signals import box, moving_rel_std, row_norm

E_Z = np.array([0.0, 0.0, 1.0])


@dataclass
class Stance:
    feet: list
    force_n: dict            # foot -> (M,) |f| N
    standing_n: float        # median total |f| over the run: the measured standing force
    foot: np.ndarray         # (M,) index into feet of a foot that carries >= STANCE_LOAD_FRACTION of the
                             # standing force (the same one while it does), else -1
    single: np.ndarray       # (M,) one foot carries >= SINGLE_SUPPORT_SHARE of the total
    still: np.ndarray        # (M,) the IMU is still (accelerometer std small over STILL_WINDOW_S)

    def swap(self) -> Stance:
        """The same with the two feet's F/T exchanged (for a log whose F/T topics are swapped)."""
        if len(self.feet) != 2:
            return self
        a, b = self.feet
        f = np.where(self.foot >= 0, 1 - self.foot, -1)
        return Stance(self.feet, {a: self.force_n[b], b: self.force_n[a]}, self.standing_n, f, self.single,
                      self.still)


def stance(g: Grid, feet: list, f_scale: dict | None = None) -> Stance:
    """The stance of each grid sample (see :class:`Stance`)."""
    norms = {f: np.where(g.valid_ft[f], row_norm(g.force[f]), 0.0) for f in feet}
    F = np.stack([norms[f] for f in feet], axis=1)
    total = F.sum(axis=1)
    ok = np.all(np.stack([g.valid_ft[f] for f in feet], axis=1), axis=1)
    standing = float(np.median(total[ok])) if ok.any() else 0.0
    each = (F >= L.STANCE_LOAD_FRACTION * standing) & ok[:, None] & (standing > 0)
    foot = _sticky(each, np.argmax(F, axis=1))
    loaded = foot >= 0
    single = loaded & (F.max(axis=1) >= L.SINGLE_SUPPORT_SHARE * np.maximum(total, 1e-12))
    still = (moving_rel_std(g.accel, g.n(L.STILL_WINDOW_S)) < L.STILL_ACCEL_REL_STD) & g.valid_imu
    return Stance(feet=list(feet), force_n=norms, standing_n=standing, foot=foot, single=single, still=still)


def _sticky(each: np.ndarray, best: np.ndarray) -> np.ndarray:
    """The standing foot per sample: the previous one while it stays loaded (double support does not flip
    between feet on noise), else the most loaded loaded foot, else -1."""
    out = np.full(len(each), -1, dtype=int)
    cur = -1
    for k in range(len(each)):
        if cur < 0 or not each[k, cur]:
            cur = int(best[k]) if each[k, best[k]] else -1
        out[k] = cur
    return out


def pick(per_foot: dict, st: Stance) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample values of the stance foot from ``{foot: (M,...)}``, and the mask where a foot stands."""
    first = per_foot[st.feet[0]]
    out = np.full_like(first, np.nan)
    for k, f in enumerate(st.feet):
        m = st.foot == k
        out[m] = per_foot[f][m]
    return out, st.foot >= 0


def steady(st: Stance, n: int) -> np.ndarray:
    """(M,) the same foot stands over the whole centred window of ``n`` samples."""
    onehot = (st.foot[:, None] == np.arange(len(st.feet))[None, :]).astype(float)
    b = box(onehot, n)
    return np.maximum.reduce([b[:, k] for k in range(b.shape[1])]) > 0.999  # = b.max(axis=1), column-wise


def up_in_imu_flat(g: Grid, st: Stance) -> tuple[np.ndarray, np.ndarray]:
    """World up in the (config's) IMU frame if the stance sole is flat on level ground: the sole's z axis,
    ``R_bi^T R_bf e_z``; and the mask where a foot stands."""
    z_b, m = pick({f: g.R_bf[f][:, :, 2] for f in st.feet}, st)
    return np.einsum("nji,nj->ni", g.R_bi, np.nan_to_num(z_b)), m & g.valid_q


def up_in_imu_mocap(g: Grid) -> tuple[np.ndarray, np.ndarray] | None:
    """World up in the IMU frame from the mocap base orientation: ``R_bi^T R_wb^T e_z``."""
    if g.R_wb is None:
        return None
    z_b = g.R_wb[:, 2, :]  # R_wb^T e_z = third row of R_wb
    return np.einsum("nji,nj->ni", g.R_bi, z_b), g.valid_mocap & g.valid_q


def gravity_samples(g: Grid, st: Stance) -> tuple[np.ndarray, np.ndarray, str]:
    """The measured specific-force directions (M,3) to compare with gravity, their mask, and where they come
    from: the still periods when there are STILL_MIN_S of them, else the whole run box-filtered over
    STILL_WINDOW_S (dynamic accelerations then average out only partly)."""
    a = box(g.accel, g.n(L.STILL_WINDOW_S))
    u = a / np.maximum(row_norm(a), 1e-12)[:, None]
    if st.still.sum() * g.dt_s >= L.STILL_MIN_S:
        return u, st.still.copy(), f"{st.still.sum() * g.dt_s:.1f} s still"
    return u, g.valid_imu.copy(), "the whole run (no still period)"
