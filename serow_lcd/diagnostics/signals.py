"""Signal maths of the checks: resampling with validity masks, box filters, angular rates from rotation
sequences, sub-sample cross-correlation, and Wahba's problem (the rotation that best maps one set of
vectors onto another). Vectorised numpy; no knowledge of logs or robots."""
from __future__ import annotations

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft

from ..log import interp_to


def resample(t_src_ns: np.ndarray, values: np.ndarray, t_dst_ns: np.ndarray,
             gap_factor: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of ``values`` (N, ...) at ``t_src_ns`` onto ``t_dst_ns``, and a mask (M,) that is
    True where a destination stamp lies inside the source span and not inside a gap (an interval longer
    than ``gap_factor`` median periods)."""
    t_src_ns = np.asarray(t_src_ns, dtype=np.int64)
    out = interp_to(t_src_ns, np.asarray(values, dtype=float), t_dst_ns)
    valid = (t_dst_ns >= t_src_ns[0]) & (t_dst_ns <= t_src_ns[-1])
    if len(t_src_ns) > 2:
        d = np.diff(t_src_ns)
        long = d > gap_factor * float(np.median(d))
        if long.any():
            i = np.clip(np.searchsorted(t_src_ns, t_dst_ns, side="right") - 1, 0, len(d) - 1)
            valid &= ~long[i]
    return out, valid


def finite_rows(a: np.ndarray) -> np.ndarray:
    """``np.isfinite(a).all(axis=1)`` for a (N, D), column by column (a reduction along a short row is slow)."""
    a = np.asarray(a)
    ok = np.isfinite(a[:, 0])
    for c in range(1, a.shape[1]):
        ok &= np.isfinite(a[:, c])
    return ok


def row_sum(a: np.ndarray) -> np.ndarray:
    """``a.sum(axis=1)`` for a (N, D), column by column: the same sums in the same order (numpy adds a short
    row left to right), without a reduction along a short row."""
    out = a[:, 0].copy()
    for c in range(1, a.shape[1]):
        out += a[:, c]
    return out


def row_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.sum(a * b, axis=1)`` for a, b (N, D), as :func:`row_sum`."""
    out = a[:, 0] * b[:, 0]
    for c in range(1, a.shape[1]):
        out += a[:, c] * b[:, c]
    return out


def row_norm(a: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(a, axis=1)`` for a (N, D) real, by :func:`row_dot`."""
    return np.sqrt(row_dot(a, a))


def take_columns(a: np.ndarray, cols: list[int]) -> np.ndarray:
    """``a[:, cols]``, as a view (no copy) when ``cols`` are all of a's columns in order (else by ``np.take``
    along the rows: the same copy, several times faster than fancy indexing on a wide array)."""
    return a if list(cols) == list(range(a.shape[1])) else np.take(a, cols, axis=1)


def resample_quats(t_src_ns: np.ndarray, quat: np.ndarray, t_dst_ns: np.ndarray,
                   gap_factor: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`resample` for unit quaternions (N,4) xyzw: hemisphere-continuous, interpolated, renormalised."""
    q = np.array(quat, dtype=float)
    flip = np.cumprod(np.where(row_dot(q[1:], q[:-1]) < 0, -1.0, 1.0))
    q[1:] *= flip[:, None]
    out, valid = resample(t_src_ns, q, t_dst_ns, gap_factor)
    return out / row_norm(out)[:, None], valid


def advance(x: np.ndarray, ok: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``x`` advanced by ``k`` samples (out[t] = x[t + k]) and its mask, False where t + k leaves the data."""
    out, m = np.roll(x, -k, axis=0), np.roll(ok, -k)
    if k > 0:
        m[-k:] = False
    elif k < 0:
        m[:-k] = False
    return out, m


_WIDE_ROWS = 8  # box: columns beyond which the running sums are kept column-major


def box(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` samples (odd; made odd) along axis 0; shorter windows at the ends."""
    x = np.asarray(x, dtype=float)
    n = max(1, int(n) | 1)
    if n == 1 or len(x) == 0:
        return x.copy()
    h = n // 2
    # the running sums column-major when the rows are wide (numpy accumulates a C-ordered (N, D) along axis
    # 0 slowly; the same additions in the same order either way)
    wide = x.ndim == 2 and x.shape[1] > _WIDE_ROWS
    c = np.empty((len(x) + 1,) + x.shape[1:], order="F" if wide else "C")
    c[0] = 0.0
    np.cumsum(x, axis=0, out=c[1:])
    if len(x) <= 2 * h:
        i = np.arange(len(x))
        lo, hi = np.clip(i - h, 0, len(x)), np.clip(i + h + 1, 0, len(x))
        cnt = (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))
        return (c[hi] - c[lo]) / cnt
    out = np.empty_like(x)
    out[h:len(x) - h] = c[n:] - c[:len(c) - n]  # full windows: slices instead of index arrays, same values
    out[h:len(x) - h] /= n
    i = np.r_[np.arange(h), np.arange(len(x) - h, len(x))]  # the shorter windows at the ends
    lo, hi = np.clip(i - h, 0, len(x)), np.clip(i + h + 1, 0, len(x))
    out[i] = (c[hi] - c[lo]) / (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))
    return out


def moving_rel_std(x: np.ndarray, n: int) -> np.ndarray:
    """For vectors x (N,3): the std over a centred window of ``n`` samples (summed over axes) divided by the
    norm of the window mean. Unit-free: the same for m/s^2 and g."""
    m = box(x, n)
    var = box(x * x, n) - m * m
    return np.sqrt(np.maximum(row_sum(var), 0.0)) / np.maximum(row_norm(m), 1e-12)


def logs(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (N,3) rad of rotation matrices (N,3,3) with angles below pi (vectorised SO(3) log)."""
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    c = np.clip(0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    t = np.arccos(c)
    s = np.sin(t)
    k = np.where(s > 1e-9, 0.5 * t / np.maximum(s, 1e-300), 0.5 * (1.0 + t * t / 6.0))
    return w * k[:, None]


def t_products(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A[n]^T B[n]`` for rotation stacks A, B (N,3,3): ``einsum("nji,njk->nik")`` bit for bit (the same sum
    over j in the same order), on component-major copies (3,3,N); the result is a (N,3,3) view of one."""
    a, b = np.ascontiguousarray(A.transpose(1, 2, 0)), np.ascontiguousarray(B.transpose(1, 2, 0))
    out = a[0][:, None, :] * b[0][None, :, :]
    out += a[1][:, None, :] * b[1][None, :, :]
    out += a[2][:, None, :] * b[2][None, :, :]
    return out.transpose(2, 0, 1)


def body_rates(R: np.ndarray, dt_s: float, span: int) -> np.ndarray:
    """Body-frame angular rates (N,3) rad/s of a rotation sequence R (N,3,3) sampled every ``dt_s``:
    ``log(R[k-h]^T R[k+h]) / (2 h dt)`` with ``h = span // 2`` (>= 1); NaN where the window leaves the data.
    Equal to the box average over ``2 h`` samples of the true rate, so compare it with a gyro box-filtered
    over the same span."""
    h = max(1, int(span) // 2)
    out = np.full((len(R), 3), np.nan)
    if len(R) > 2 * h:
        rel = t_products(R[:-2 * h], R[2 * h:])
        out[h:-h] = logs(rel) / (2 * h * dt_s)
    return out


def quarters(mask: np.ndarray, parts: int = 4) -> list[np.ndarray]:
    """``parts`` masks over contiguous time ranges that each hold about the same number of ``mask``'s samples
    (for a standard error from the spread of a measure over parts of the run)."""
    idx = np.flatnonzero(mask)
    out = []
    for chunk in np.array_split(idx, parts):
        m = np.zeros(len(mask), dtype=bool)
        if len(chunk):
            m[chunk[0]:chunk[-1] + 1] = True
        out.append(m)
    return out


def _lagged_sums(rows: np.ndarray, groups: list, size: int, lags: np.ndarray) -> np.ndarray:
    """For each group (a list of row pairs ``(i, j)`` of ``rows`` (R, size), signals zero-padded to ``size``):
    ``sum_t sum_(i,j) rows[i, t] rows[j, t + k]`` at the lags ``lags`` (index k mod ``size``; no wrap-around
    when the padding is at least max |k|). One real FFT of every row, the products of a group summed in the
    frequency domain, one inverse FFT: (G, len(lags))."""
    spec = rfft(rows, axis=1)
    prod = np.empty((len(groups), spec.shape[1]), dtype=complex)
    for k, g in enumerate(groups):
        prod[k] = sum(np.conj(spec[i]) * spec[j] for i, j in g)
    return irfft(prod, size, axis=1)[:, lags]


def xcorr_peak(x: np.ndarray, mx: np.ndarray, y: np.ndarray, my: np.ndarray, max_lag: int,
               min_overlap: float = 0.5, min_sep: int = 1) -> tuple[float, float, float, float]:
    """The lag k (samples; sub-sample by a parabola through the peak) that maximises the normalised
    cross-correlation of ``x[t]`` and ``y[t + k]`` over the samples where both masks hold, for |k| <= max_lag
    with at least ``min_overlap`` of the zero-lag overlap; the peak value in [-1, 1]; and the best rival:
    the lag and value of the highest other local maximum at least ``min_sep`` samples away (value -1 when
    none; a periodic motion, such as a gait, has rivals one period away). ``x``, ``y`` (N,) or (N,D) with
    masks ``mx``, ``my`` (N,)."""
    x = np.asarray(x, dtype=float).reshape(len(x), -1)
    y = np.asarray(y, dtype=float).reshape(len(y), -1)
    n, D = x.shape
    if n < 3 or not mx.any() or not my.any():
        return 0.0, 0.0, 0.0, -1.0
    L = int(min(max_lag, n - 2))
    size = next_fast_len(n + L, real=True)  # the lags up to L need n + L points without wrap-around
    # rows, zero-padded: x's D columns (0 where mx is False), |x|^2, mx; then the same for y. The sums over t
    # of x[t] . y[t + k], of the energies of x and of y over the pairs both masks hold, and their count
    buf = np.zeros((2 * D + 4, size))
    for r, (v, m) in enumerate(((x, mx), (y, my))):
        m = np.asarray(m, dtype=bool)
        o = r * (D + 2)
        for c in range(D):
            np.copyto(buf[o + c, :n], v[:, c], where=m)
            buf[o + D, :n] += buf[o + c, :n] * buf[o + c, :n]
        buf[o + D + 1, :n] = m
    ix, iy = 0, D + 2
    groups = [[(ix + c, iy + c) for c in range(D)], [(ix + D, iy + D + 1)], [(ix + D + 1, iy + D)],
              [(ix + D + 1, iy + D + 1)]]
    num, ex, ey, overlap = _lagged_sums(buf, groups, size, np.arange(-L, L + 1) % size)
    overlap = np.rint(overlap)  # a count of samples
    den = np.sqrt(np.maximum(ex * ey, 1e-300))
    cc = np.where(overlap >= min_overlap * max(overlap[L], 1.0), num / den, -1.0)
    i = int(np.argmax(cc))
    frac = 0.0
    if 0 < i < len(cc) - 1 and cc[i - 1] > -1.0 and cc[i + 1] > -1.0:
        a, b, d = cc[i - 1], cc[i], cc[i + 1]
        den2 = a - 2 * b + d
        if den2 < 0:
            frac = float(np.clip(0.5 * (a - d) / den2, -0.5, 0.5))
    peaks = np.flatnonzero((cc[1:-1] > cc[:-2]) & (cc[1:-1] >= cc[2:])) + 1
    peaks = peaks[np.abs(peaks - i) >= min_sep]
    j = int(peaks[np.argmax(cc[peaks])]) if len(peaks) else -1
    return float(i - L + frac), float(cc[i]), float(j - L) if j >= 0 else 0.0, float(cc[j]) if j >= 0 else -1.0


def wahba(A: np.ndarray, B: np.ndarray, w: np.ndarray | None = None, prior: float = 0.0) -> np.ndarray:
    """The rotation R minimising ``sum_i w_i |a_i - R b_i|^2`` for vectors A, B (N,3) (SVD solution of
    Wahba's problem). ``prior`` > 0 adds ``prior * tr(R)``: among rotations that fit equally (too little
    excitation about some axis), the one nearest the identity."""
    w = np.ones(len(A)) if w is None else np.asarray(w, dtype=float)
    M = (A * w[:, None]).T @ B + prior * np.eye(3)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return U @ D @ Vt


def axis_angle_deg(R: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit axis (3,) and angle (deg, in [0, 180]) of a rotation matrix; the axis is x when the angle is 0."""
    from ..geometry import so3

    phi = so3.log(R)
    ang = float(np.linalg.norm(phi))
    axis = phi / ang if ang > 1e-12 else np.array([1.0, 0.0, 0.0])
    return axis, float(np.degrees(ang))
