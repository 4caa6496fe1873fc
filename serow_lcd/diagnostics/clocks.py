"""Clock offsets between streams, from angular rates two streams both measure: the gyro against the rates
the joint kinematics predict for the IMU while a foot stands, and against the mocap's.

Sign: an offset ``d`` > 0 means the other stream's stamps are late against the IMU's: its sample stamped t
was taken at t - d on the IMU's clock (shift its stamps by -d to align them)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import limits as L
from .signals import quarters, xcorr_peak


@dataclass
class Offset:
    offset_s: float        # the other stream's stamps minus the IMU's, for the same instant
    corr: float            # peak normalised correlation
    measured: bool         # enough motion and a clear enough peak
    why: str = ""          # when not measured
    sigma_s: float = float("nan")  # standard error (spread over the run's quarters); NaN when unknown
    span: int = 0          # the difference span (grid samples) the rates were compared at


def _centred_norm(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(np.nan_to_num(x), axis=1)
    out = np.zeros(len(x))
    if m.any():
        out[m] = n[m] - n[m].mean()
    return out


def measure_offset(pred: np.ndarray, pred_ok: np.ndarray, gyro: np.ndarray, gyro_ok: np.ndarray, dt_s: float,
                   max_lag_s: float, R: np.ndarray | None = None) -> Offset:
    """The offset of the stream behind ``pred`` (M,3) rad/s, the IMU's rates that stream predicts, against
    the ``gyro`` (M,3), both on one grid of step ``dt_s`` and filtered alike. Without ``R`` the rate
    magnitudes are correlated (independent of the IMU mount); with ``R`` (pred ~ R gyro) the vectors."""
    ok_p = pred_ok & np.isfinite(pred).all(axis=1)
    ok_g = gyro_ok & np.isfinite(gyro).all(axis=1)
    if ok_p.sum() < 10 or ok_g.sum() < 10:
        return Offset(0.0, 0.0, False, "too few samples")
    rms = float(np.sqrt(np.mean(np.sum(pred[ok_p] ** 2, axis=1))))
    if rms < L.MIN_RATE_RMS_RAD_S:
        return Offset(0.0, 0.0, False, f"too little rotation (RMS {rms:.3f} rad/s)")
    if R is None:
        x, y = _centred_norm(pred, ok_p), _centred_norm(gyro, ok_g)
    else:
        x, y = np.nan_to_num(pred), np.nan_to_num(gyro) @ R.T
    lag, c = xcorr_peak(x, ok_p, y, ok_g, int(round(max_lag_s / dt_s)))
    if c < L.MIN_XCORR:
        return Offset(-lag * dt_s, c, False, f"no clear correlation (peak {c:.2f})")
    return Offset(-lag * dt_s, c, True)


def shift(t_s: np.ndarray, x: np.ndarray, ok: np.ndarray, d_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``x`` (M,3) on the grid ``t_s`` delayed by ``d_s``: the value at t is x(t - d_s) (and its mask)."""
    out = np.stack([np.interp(t_s - d_s, t_s, x[:, j]) for j in range(x.shape[1])], axis=1)
    m = np.interp(t_s - d_s, t_s, ok.astype(float)) > 0.999
    return out, m & (t_s - d_s >= t_s[0]) & (t_s - d_s <= t_s[-1])


def best_span(rates_for_span, gyro_for_span, spans: list[int], dt_s: float, max_lag_s: float):
    """Among difference spans (grid samples), the one whose rates correlate best with the gyro (noisy
    encoders want a longer span, fast gaits a shorter one; the filters are symmetric, so no span biases
    the offset). ``rates_for_span(span) -> (pred, ok)``, ``gyro_for_span(span) -> (gyro, ok)``.
    Returns ``(Offset, pred, ok, gyro, ok_gyro)`` of the best (the magnitude correlation)."""
    best = None
    for span in sorted(set(spans)):
        pred, ok = rates_for_span(span)
        gy, ok_g = gyro_for_span(span)
        off = measure_offset(pred, ok, gy, ok_g, dt_s, max_lag_s)
        off.span = span
        if best is None or off.corr > best[0].corr:
            best = (off, pred, ok, gy, ok_g)
    return best


def uncertainty(pred, ok_p, gyro, ok_g, t_s: np.ndarray, dt_s: float, offset_s: float, R=None,
                parts: int = 4) -> float:
    """Standard error of an offset: the offsets left on each of ``parts`` quarters of the run after removing
    ``offset_s`` (their std / sqrt(n)); NaN when fewer than two quarters can be measured."""
    gy, m = shift(t_s, gyro, ok_g, offset_s)
    ok = ok_p & np.isfinite(pred).all(axis=1)
    rest = []
    for part in quarters(ok, parts):
        o = measure_offset(pred, part & ok, gy, m, dt_s, L.OFFSET_CHUNK_SEARCH_S, R)
        if o.measured:
            rest.append(o.offset_s)
    if len(rest) < 2:
        return float("nan")
    return float(np.std(rest, ddof=1) / np.sqrt(len(rest)))
