"""Compiled (numba) streaming step of the LCD contact source: one call per F/T sample does the foot-IMU
debiasing (:class:`serow_lcd.contact.features.StanceDebias`), the robot-unit scaling |x| / scale, the
temporal window and the float64 forward pass of the MLP (``LcdModel.predict_one_scaled``; its products
written as axpys over the weight rows of the nonzero inputs, equal to numpy's gemv to round-off). The same
step split in two, for P(stable) computed only when it is read: :func:`lcd_observe` (the state and the
network input) and :func:`lcd_latest` (the forward pass on the latest input).

The ``numba`` back end of :meth:`serow_lcd.contact.lcd.LcdSource.step` for models on raw channels (see
:mod:`serow_lcd.jit`), and :func:`forward_batch` the same forward pass over a batch of inputs (the
``batch`` of that source: float64, where the numpy back end's batch runs in float32); checked against the
numpy step to 1e-9 in tests/unit/test_backends.py.

Parameters ``Pm`` (float64): the weights and biases of the 5 layers in order, ``W_k`` (in, out) row-major
then ``b_k``; the output layer only its stable unit (column 0). Dims ``I`` (int64): ``[d_in, h1, h2, h3, h4,
window, d, debias, n_idx, idx...]`` (``d`` inputs per sample, ``idx`` the channel of each). Per-foot
state ``st`` (float64): ``[threshold_n, n_stance, sum_a (3), sum_w (3), bias_a (3), bias_w (3), window
filled, div (d), window buffer (window * d: the latest network input(s))]``.
"""
from __future__ import annotations

import math

import numpy as np

from ..jit import njit

ST_THR, ST_N, ST_SA, ST_SW, ST_BA, ST_BW, ST_FILLED, ST_DIV = 0, 1, 2, 5, 8, 11, 14, 15


def pack_model(W: list, b: list) -> np.ndarray:
    """The model's weights as the flat parameter vector of :func:`lcd_step`."""
    parts = []
    for k, (w, v) in enumerate(zip(W, b)):
        if k == len(W) - 1:
            w, v = w[:, :1], v[:1]
        parts += [np.ascontiguousarray(w, dtype=np.float64).ravel(), np.asarray(v, dtype=np.float64)]
    return np.concatenate(parts)


def dims(W: list, window: int, idx, debias: bool) -> np.ndarray:
    idx = list(idx)
    return np.array([W[0].shape[0]] + [w.shape[1] for w in W[:-1]] + [window, len(idx), int(debias), len(idx)]
                    + idx, dtype=np.int64)


def foot_state(threshold_n: float, div: np.ndarray, window: int, gravity_m_s2: float) -> np.ndarray:
    d = len(div)
    st = np.zeros(ST_DIV + d + window * d)
    st[ST_THR] = threshold_n
    st[ST_BA + 2] = gravity_m_s2  # before any stance sample: gravity along the sole's z axis
    st[ST_DIV:ST_DIV + d] = div
    return st


@njit
def _layer(x, nin, Pm, o, nout, h, relu):
    """h = x @ W + b (W (nin, nout) at Pm[o:], b after it); ReLU if ``relu``. Returns the offset after this
    layer. Written as axpys over W's contiguous rows, four rows per pass, for the inputs that are not zero
    (after a ReLU most of them are zero: their rows add exactly nothing), so only the weights that count are
    read; equal to numpy's gemv to round-off."""
    W = Pm[o:o + nin * nout].reshape(nin, nout)
    nz = np.empty(nin, dtype=np.int64)
    k = 0
    for i in range(nin):
        if x[i] != 0.0:
            nz[k] = i
            k += 1
    acc = np.zeros(nout)  # a fresh array: provably not aliasing W, so the compiler vectorises the axpys
    q = 0
    while q + 3 < k:
        x0, x1, x2, x3 = x[nz[q]], x[nz[q + 1]], x[nz[q + 2]], x[nz[q + 3]]
        w0, w1, w2, w3 = W[nz[q]], W[nz[q + 1]], W[nz[q + 2]], W[nz[q + 3]]
        for j in range(nout):
            acc[j] += (x0 * w0[j] + x1 * w1[j]) + (x2 * w2[j] + x3 * w3[j])
        q += 4
    while q < k:
        x0 = x[nz[q]]
        w0 = W[nz[q]]
        for j in range(nout):
            acc[j] += x0 * w0[j]
        q += 1
    ob = o + nin * nout
    for j in range(nout):
        v = acc[j] + Pm[ob + j]
        h[j] = v if (v > 0.0 or not relu) else 0.0
    return ob + nout


@njit
def lcd_observe(f_ft, tau_ft, accel_foot, omega_foot, st, I):  # noqa: E741  (I: the layer-dims array)
    """One F/T sample of one foot into its state ``st``: the debias sums, and the network input of the sample
    (the window, for a temporal model) in the window buffer; the forward pass is :func:`lcd_latest`'s."""
    d = I[6]
    window = I[5]
    x = np.empty(12)
    for k in range(3):
        x[k] = f_ft[k]
        x[3 + k] = tau_ft[k]
    if I[7]:
        if f_ft[2] >= st[ST_THR]:
            st[ST_N] += 1.0
            nst = st[ST_N]
            for k in range(3):
                st[ST_SA + k] += accel_foot[k]
                st[ST_SW + k] += omega_foot[k]
                st[ST_BA + k] = st[ST_SA + k] / nst
                st[ST_BW + k] = st[ST_SW + k] / nst
        for k in range(3):
            x[6 + k] = accel_foot[k] - st[ST_BA + k]
            x[9 + k] = omega_foot[k] - st[ST_BW + k]
    else:
        for k in range(3):
            x[6 + k] = accel_foot[k]
            x[9 + k] = omega_foot[k]
    ob = ST_DIV + d
    if window > 1:
        # temporal model: [z_t, z_t-1, ...]; the first sample fills the whole window
        if st[ST_FILLED] == 0.0:
            for k in range(d):
                v = abs(x[I[9 + k]]) * st[ST_DIV + k]
                for w in range(window):
                    st[ob + w * d + k] = v
            st[ST_FILLED] = 1.0
        else:
            for k in range(window * d - 1, d - 1, -1):
                st[ob + k] = st[ob + k - d]
            for k in range(d):
                st[ob + k] = abs(x[I[9 + k]]) * st[ST_DIV + k]
    else:
        for k in range(d):
            st[ob + k] = abs(x[I[9 + k]]) * st[ST_DIV + k]


@njit
def lcd_latest(st, Pm, I):  # noqa: E741  (I: the layer-dims array)
    """P(stable) of the foot's latest observed sample: the forward pass of the input :func:`lcd_observe` left
    in ``st``."""
    d = I[6]
    ob = ST_DIV + d
    nmax = max(I[1], I[2], I[3], I[4])
    return _forward(st[ob:ob + I[5] * d], Pm, I, np.empty(nmax), np.empty(nmax))


@njit
def lcd_step(f_ft, tau_ft, accel_foot, omega_foot, st, Pm, I):  # noqa: E741  (I: the layer-dims array)
    """P(stable) of one F/T sample of one foot; updates the foot's state ``st`` (debias sums, window):
    :func:`lcd_observe` then :func:`lcd_latest`, in one call."""
    lcd_observe(f_ft, tau_ft, accel_foot, omega_foot, st, I)
    return lcd_latest(st, Pm, I)


@njit
def forward_batch(Z, Pm, I, out):  # noqa: E741  (I: the layer-dims array)
    """P(stable) of every row of ``Z`` (N, d_in), the scaled network inputs, into ``out`` (N,): the batch
    form of the step's forward pass (float64, the same sums)."""
    nmax = max(I[1], I[2], I[3], I[4])
    ha = np.empty(nmax)
    hb = np.empty(nmax)
    for r in range(Z.shape[0]):
        out[r] = _forward(Z[r], Pm, I, ha, hb)


@njit
def _forward(z, Pm, I, ha, hb):  # noqa: E741
    """P(stable) of one scaled input ``z`` (d_in,); ``ha``, ``hb`` scratch of the widest hidden layer."""
    o = _layer(z, I[0], Pm, 0, I[1], ha, True)
    o = _layer(ha, I[1], Pm, o, I[2], hb, True)
    o = _layer(hb, I[2], Pm, o, I[3], ha, True)
    o = _layer(ha, I[3], Pm, o, I[4], hb, True)
    z0 = Pm[o + I[4]]
    for j in range(I[4]):
        z0 += hb[j] * Pm[o + j]
    if z0 < -700.0:
        return 0.0
    return 1.0 / (1.0 + math.exp(-z0))
