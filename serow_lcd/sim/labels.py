"""Ground-truth contact labels (the paper's stable-contact conditions), from noise-free simulator values.

For one foot and one sample, with the contact wrench the floor applies to the sole (``f_sole`` N,
``tau_sole`` N m, expressed in the sole frame, moment about the sole origin), the sole's linear and angular
velocity (``v_sole`` m/s, ``omega_sole`` rad/s, sole frame) and the floor friction ``mu`` under the sole:

* stable (0) when all hold: normal force ``f_z > f_min_n``; inside the friction cone
  ``|f_xy| <= cone_margin * mu * f_z``; centre of pressure inside the sole rectangle shrunk by ``cop_margin_m``
  (the paper's CoP condition is inclusive: a foot pivoting on its heel or toe edge, with the CoP on that edge,
  satisfies it and is told from a foot that rolls by its angular velocity; MuJoCo puts an edge contact's CoP
  up to ~15 um beyond the box edge, so the default margin of -0.1 mm grows the rectangle by that tolerance);
  ``|v_sole| < v_max_m_s`` and ``|omega_sole| < omega_max_rad_s``;
* slip (2) when not stable, the foot is loaded (``f_z > f_min_n``) and slides: tangential speed
  ``|v_xy| >= v_slip_m_s``, yaw rate ``|omega_z| >= omega_z_slip_rad_s`` or outside the friction cone;
* no contact (1) otherwise: unloaded, or loaded but only rolling on an edge (heel strike, toe-off: the CoP
  at the sole border or the foot tilting) -- partial contact that is neither stable nor sliding.

Two rules make the labels a sequence rather than independent samples (:func:`contact_labels`):

* hysteresis: a stable foot stays stable while its speeds stay below ``hysteresis`` times the thresholds and its
  centre of pressure inside the sole shrunk by ``cop_margin_m / hysteresis`` (entering stable needs the plain
  thresholds), so the contact chatter of a loaded foot does not flip it;
* minimum dwell: a run of one label shorter than ``min_run_samples`` samples between two runs of another
  label takes that label (at 500 Hz, 3 samples = 6 ms: no physical phase of a step is that short).

Without them, 1-2.5 % of the samples of a walk had both feet "no contact" while they carried the robot
(single-sample blips at double-support transitions); see docs/simulation.md.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..log import LABEL_NO_CONTACT, LABEL_SLIP, LABEL_STABLE


@dataclass
class LabelThresholds:
    f_min_n: float = 20.0
    cone_margin: float = 0.95
    cop_margin_m: float = -1e-4     # CoP polygon shrink (m); < 0 grows it: see below
    v_max_m_s: float = 0.05          # stable: |v_sole| below this
    omega_max_rad_s: float = 0.3     # stable: |omega_sole| below this
    v_slip_m_s: float = 0.05         # slip: tangential sole speed at or above this (with load)
    omega_z_slip_rad_s: float = 0.3  # slip: yaw rate of the sole at or above this (with load)
    hysteresis: float = 1.5          # a stable foot stays stable up to this factor on the speed thresholds
    min_run_samples: int = 3         # shorter runs of a label between runs of another label take that label

    def to_dict(self) -> dict:
        return asdict(self)


def contact_conditions(f_sole, tau_sole, v_sole, omega_sole, mu, half_length_m, half_width_m,
                       th: LabelThresholds | None = None) -> dict:
    """Each stable-contact condition of the module docstring, vectorised over N samples: a dict of (N,) arrays
    ``loaded``, ``in_cone``, ``in_poly``, ``v_ok``, ``w_ok``, ``stable``, ``sliding`` (bool) and the centre of
    pressure ``cop_x``, ``cop_y`` m in the sole frame (meaningful where loaded)."""
    th = th or LabelThresholds()
    f = np.asarray(f_sole, dtype=float).reshape(-1, 3)
    tau = np.asarray(tau_sole, dtype=float).reshape(-1, 3)
    v = np.asarray(v_sole, dtype=float).reshape(-1, 3)
    w = np.asarray(omega_sole, dtype=float).reshape(-1, 3)
    mu = np.broadcast_to(np.asarray(mu, dtype=float), (len(f),))
    fz = f[:, 2]
    loaded = fz > th.f_min_n
    fz_safe = np.where(loaded, fz, 1.0)
    in_cone = np.hypot(f[:, 0], f[:, 1]) <= th.cone_margin * mu * fz_safe
    cop_x = -tau[:, 1] / fz_safe
    cop_y = tau[:, 0] / fz_safe
    in_poly = (np.abs(cop_x) <= half_length_m - th.cop_margin_m) & (np.abs(cop_y) <= half_width_m - th.cop_margin_m)
    v_ok = np.linalg.norm(v, axis=1) < th.v_max_m_s
    w_ok = np.linalg.norm(w, axis=1) < th.omega_max_rad_s
    stable = loaded & in_cone & in_poly & v_ok & w_ok
    sliding = loaded & ((np.hypot(v[:, 0], v[:, 1]) >= th.v_slip_m_s) | (np.abs(w[:, 2]) >= th.omega_z_slip_rad_s) | ~in_cone)
    return dict(loaded=loaded, in_cone=in_cone, in_poly=in_poly, v_ok=v_ok, w_ok=w_ok, stable=stable,
                sliding=sliding, cop_x=cop_x, cop_y=cop_y)


def contact_labels(f_sole, tau_sole, v_sole, omega_sole, mu, half_length_m, half_width_m,
                   th: LabelThresholds | None = None) -> np.ndarray:
    """Vectorised labels (N,) int8 for arrays f_sole, tau_sole, v_sole, omega_sole (N, 3) and mu (N,)."""
    th = th or LabelThresholds()
    c = contact_conditions(f_sole, tau_sole, v_sole, omega_sole, mu, half_length_m, half_width_m, th)
    stable = c["stable"]
    if th.hysteresis > 1.0:
        h = th.hysteresis
        relaxed = LabelThresholds(**{**th.to_dict(), "v_max_m_s": th.v_max_m_s * h,
                                     "omega_max_rad_s": th.omega_max_rad_s * h, "cop_margin_m": th.cop_margin_m / h})
        keep = contact_conditions(f_sole, tau_sole, v_sole, omega_sole, mu, half_length_m, half_width_m, relaxed)["stable"]
        stable = _hysteresis(stable, keep)
    out = np.full(len(stable), LABEL_NO_CONTACT, dtype=np.int8)
    out[c["sliding"] & ~stable] = LABEL_SLIP
    out[stable] = LABEL_STABLE
    return min_dwell(out, th.min_run_samples)


def _hysteresis(enter: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """True from a sample where ``enter`` holds for as long as ``keep`` holds (``enter`` implies ``keep``)."""
    out = np.zeros(len(enter), dtype=bool)
    on = False
    for i, (e, k) in enumerate(zip(enter.tolist(), keep.tolist())):
        on = e or (on and k)
        out[i] = on
    return out


def min_dwell(labels: np.ndarray, min_run: int) -> np.ndarray:
    """Runs shorter than ``min_run`` samples whose neighbours on both sides carry one same label take that label
    (runs at the ends of the sequence are kept)."""
    lab = np.asarray(labels).copy()
    if min_run <= 1 or len(lab) < 3:
        return lab
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    ends = np.r_[starts[1:], len(lab)]
    for r in range(1, len(starts) - 1):
        a, b = starts[r], ends[r]
        if b - a < min_run and lab[a - 1] == lab[b]:
            lab[a:b] = lab[a - 1]
    return lab
