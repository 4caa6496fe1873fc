"""Clock offsets between streams, from angular rates two streams both measure: the gyro against the rates
the joint kinematics predict for the IMU while a foot stands, and against the mocap's.

Sign: an offset ``d`` > 0 means the other stream's stamps are late against the IMU's: its sample stamped t
was taken at t - d on the IMU's clock (shift its stamps by -d to align them)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import limits as L
from .signals import finite_rows, quarters, row_dot, row_norm, xcorr_peak


@dataclass
class Offset:
    offset_s: float        # the other stream's stamps minus the IMU's, for the same instant
    corr: float            # peak normalised correlation
    measured: bool         # enough motion and a clear enough peak
    why: str = ""          # when not measured
    sigma_s: float = float("nan")  # standard error (spread over the run's quarters); NaN when unknown
    span: int = 0          # the difference span (grid samples) the rates were compared at
    candidates: list = field(default_factory=list)  # offsets (s) the peak and a close rival point at


def _centred_norm(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    n = row_norm(np.nan_to_num(x))
    out = np.zeros(len(x))
    if m.any():
        out[m] = n[m] - n[m].mean()
    return out


def measure_offset(pred: np.ndarray, pred_ok: np.ndarray, gyro: np.ndarray, gyro_ok: np.ndarray, dt_s: float,
                   max_lag_s: float, R: np.ndarray | None = None, center_s: float = 0.0,
                   rows: slice | None = None) -> Offset:
    """The offset of the stream behind ``pred`` (M,3) rad/s, the IMU's rates that stream predicts, against
    the ``gyro`` (M,3), both on one uniform grid of step ``dt_s`` and filtered alike, searched within
    ``center_s +- max_lag_s``. Without ``R`` the rate magnitudes are correlated (independent of the IMU
    mount); with ``R`` (pred ~ R gyro) the vectors. ``rows``: the grid rows to correlate over (all of them
    by default; a stretch that holds every sample of ``pred_ok`` and ``max_lag_s`` beyond it gives the same
    sums, faster)."""
    if center_s:
        t_s = np.arange(len(gyro)) * dt_s
        gyro, gyro_ok = shift(t_s, gyro, gyro_ok, center_s)
    ok_p = pred_ok & finite_rows(pred)
    ok_g = gyro_ok & finite_rows(gyro)
    if np.count_nonzero(ok_p) < 10 or np.count_nonzero(ok_g) < 10:
        return Offset(0.0, 0.0, False, "too few samples")
    p_ok = pred[ok_p]
    rms = float(np.sqrt(np.mean(row_dot(p_ok, p_ok))))
    if rms < L.MIN_RATE_RMS_RAD_S:
        return Offset(0.0, 0.0, False, f"too little rotation (RMS {rms:.3f} rad/s)")
    if R is None:
        x, y = _centred_norm(pred, ok_p), _centred_norm(gyro, ok_g)
    else:
        x, y = np.nan_to_num(pred), np.nan_to_num(gyro) @ R.T
    if rows is not None:
        x, ok_p, y, ok_g = x[rows], ok_p[rows], y[rows], ok_g[rows]
    lag, c, lag2, c2 = xcorr_peak(x, ok_p, y, ok_g, round(max_lag_s / dt_s),
                                  min_sep=max(1, round(L.XCORR_RIVAL_SEP_S / dt_s)))
    d, d2 = center_s - lag * dt_s, center_s - lag2 * dt_s
    cands = [d] + ([d2] if c2 > c - L.XCORR_PLAUSIBLE else [])
    if c < L.MIN_XCORR:
        return Offset(d, c, False, f"no clear correlation (peak {c:.2f})")
    if c2 > c - L.XCORR_TIE:
        return Offset(d, c, False, f"ambiguous: peaks at {d * 1e3:+.0f} ms ({c:.2f}) and {d2 * 1e3:+.0f} ms "
                      f"({c2:.2f}), a periodic motion", candidates=cands)
    return Offset(d, c, True, candidates=cands)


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


def resolve(norm: Offset, pred, ok, gy, ok_g, dt_s: float, mount_for) -> tuple[Offset, np.ndarray | None]:
    """The magnitude stage's candidates tested with the vectors: for each, the mount that its alignment
    gives (``mount_for(offset_s) -> R``), then the vector offset near it; the best-correlated wins, twice
    (mount and offset once more), unless another candidate correlates as well (ambiguous)."""
    if not norm.candidates:
        return norm, None
    tried = []
    for c in norm.candidates:
        R = mount_for(c)
        tried.append((measure_offset(pred, ok, gy, ok_g, dt_s, L.OFFSET_CHUNK_SEARCH_S, R, c), R))
    tried.sort(key=lambda x: -x[0].corr)
    best, R = tried[0]
    if len(tried) > 1 and tried[1][0].corr > best.corr - L.XCORR_TIE and \
            abs(tried[1][0].offset_s - best.offset_s) >= L.XCORR_RIVAL_SEP_S:
        o2 = tried[1][0]
        return Offset(best.offset_s, best.corr, False, f"ambiguous: {best.offset_s * 1e3:+.0f} ms ({best.corr:.2f}) "
                      f"or {o2.offset_s * 1e3:+.0f} ms ({o2.corr:.2f}), a periodic motion", span=norm.span,
                      candidates=[best.offset_s, o2.offset_s]), R
    if best.measured:
        R = mount_for(best.offset_s)
        again = measure_offset(pred, ok, gy, ok_g, dt_s, L.OFFSET_CHUNK_SEARCH_S, R, best.offset_s)
        best = again if again.measured else best
    best.span, best.candidates = norm.span, [best.offset_s]
    return best, R


def uncertainty(pred, ok_p, gyro, ok_g, dt_s: float, offset_s: float, R=None, parts: int = 4) -> float:
    """Standard error of an offset: the offsets measured near ``offset_s`` on each of ``parts`` quarters of
    the run (their std / sqrt(n)); NaN when fewer than two quarters can be measured."""
    ok = ok_p & finite_rows(pred)
    # each quarter correlated on its own stretch of the grid: the samples it pairs with at the searched lags
    pad = int(np.ceil(L.OFFSET_CHUNK_SEARCH_S / dt_s)) + 1
    rest = []
    for part in quarters(ok, parts):
        idx = np.flatnonzero(part)
        rows = slice(max(0, idx[0] - pad), idx[-1] + 1 + pad) if len(idx) else None
        o = measure_offset(pred, part & ok, gyro, ok_g, dt_s, L.OFFSET_CHUNK_SEARCH_S, R, offset_s, rows)
        if o.measured:
            rest.append(o.offset_s)
    if len(rest) < 2:
        return float("nan")
    return float(np.std(rest, ddof=1) / np.sqrt(len(rest)))
