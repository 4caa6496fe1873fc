"""Quantised joint encoders: find the step in a log, so the encoder noise is never below it.

A robot config states ``encoder_noise_rad``; many real robots' encoders are coarser than the value copied
into it. The iCub's 12-bit absolute encoders move in steps of 2 pi / 4096 = 1.53 mrad: every change of a
joint in its log is a whole number of steps. A quantised reading errs by up to half a step, uniformly, so
its standard deviation is ``step / sqrt(12)`` (0.44 mrad), four times the 0.1 mrad of the TALOS config;
filtered as 0.1 mrad, one step of a hip (0.8 mm at the foot in 10 ms) looks like a foot moving at 8 cm/s,
and the EKF's slip gate fires on feet that stand still (``bench/real_icub.py``).

:func:`encoder_steps` finds the step of every joint column of a log (0 where the positions are not
quantised, as in the simulator's logs); the estimators use ``max(encoder_noise_rad^2, step^2 / 12)`` per
joint (:meth:`serow_lcd.estimation.models.LegKinematics.set_encoder_steps`).
"""
from __future__ import annotations

import numpy as np

MIN_CHANGES = 20      # a column needs this many changes to tell its step
MULTIPLE_TOL = 0.02   # a change is a whole multiple of the step within 2 % of a step...
MULTIPLE_SHARE = 0.95  # ...for 95 % of the changes


def encoder_steps(q: np.ndarray) -> np.ndarray:
    """Per column of joint positions ``q`` (N, J) rad: the quantisation step (rad), the smallest change, when
    the column is quantised (95 % of its changes whole multiples of it, within 2 %), else 0."""
    q = np.asarray(q, dtype=float)
    out = np.zeros(q.shape[1] if q.ndim == 2 else 0)
    for j in range(len(out)):
        d = np.abs(np.diff(q[:, j]))
        d = d[d > 1e-12]
        if len(d) < MIN_CHANGES:
            continue
        step = float(d.min())
        r = d / step
        if np.mean(np.abs(r - np.round(r)) < MULTIPLE_TOL) >= MULTIPLE_SHARE:
            out[j] = step
    return out


def encoder_variance(noise_rad: float, steps_rad: np.ndarray | None, nj: int) -> np.ndarray:
    """Per-joint encoder variance (nj,) rad^2: ``max(noise_rad^2, step^2 / 12)``."""
    var = np.full(nj, float(noise_rad) ** 2)
    if steps_rad is not None and len(steps_rad) == nj:
        var = np.maximum(var, np.asarray(steps_rad, dtype=float) ** 2 / 12.0)
    return var
