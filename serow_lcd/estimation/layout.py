"""The EKF's packed state vector ``S`` (float64), shared by the numpy reference and the compiled kernels.

``R_wi`` (9, row-major), ``p_wi`` m, ``v_wi`` m/s, ``b_g`` rad/s, ``b_a`` m/s^2, ``omega_i`` rad/s (the
bias-free angular rate), ``dp_ib/dt`` m/s (3 each), the error-state covariance ``P`` (n*n, row-major), then
per foot its contact position ``p_wf`` m (3) and orientation ``R_wf`` (9, flat feet; unused for point feet).
The layout vector ``L`` (int64): ``[n, n_feet, off_P, off_pf, off_Rf, off_foot_0.., flat_0..]`` with each
foot's offset in the error state and 1 for a flat foot.
"""
from __future__ import annotations

import numpy as np

O_R, O_P, O_V, O_BG, O_BA, O_OM, O_PIBD, O_COV = 0, 9, 12, 15, 18, 21, 24, 27


def layout(n: int, off: list, flat: list) -> tuple[np.ndarray, int]:
    """(L, size of S) for an error state of size ``n`` and feet with error-state offsets ``off`` and flags
    ``flat``."""
    nf = len(off)
    o_pf = O_COV + n * n
    o_rf = o_pf + 3 * nf
    L = np.array([n, nf, O_COV, o_pf, o_rf] + list(off) + [1 if f else 0 for f in flat], dtype=np.int64)
    return L, o_rf + 9 * nf
