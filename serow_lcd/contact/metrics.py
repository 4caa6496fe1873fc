"""Contact classification metrics against labels (0 stable, 1 no contact, 2 slip; UC = 1 or 2).

``sc_recall``: share of stable rows classified stable; ``uc_recall``: share of unstable rows classified
unstable; ``slip_recall``: share of slip rows classified unstable; ``accuracy``; ``f1`` of the stable
class; ``roc_auc`` of P(stable) for stable vs unstable (rank statistic, ties counted half). A row is
classified stable when P(stable) >= ``threshold`` (0.5).
"""
from __future__ import annotations

import numpy as np
from scipy.stats import rankdata


def roc_auc(p: np.ndarray, positive: np.ndarray) -> float:
    pos = np.asarray(positive, bool)
    n1, n0 = int(pos.sum()), int((~pos).sum())
    if n1 == 0 or n0 == 0:
        return float("nan")
    r = rankdata(np.asarray(p, dtype=np.float64))
    return float((r[pos].sum() - n1 * (n1 + 1) / 2.0) / (n1 * n0))


def _mean(x) -> float:
    return float(np.mean(x)) if np.size(x) else float("nan")


def contact_metrics(p_stable, labels, threshold: float = 0.5) -> dict:
    p = np.asarray(p_stable, dtype=np.float64)
    y = np.asarray(labels)
    pred = p >= threshold
    sc, uc, slip = y == 0, y != 0, y == 2
    tp = int(np.sum(pred & sc))
    fp = int(np.sum(pred & uc))
    fn = int(np.sum(~pred & sc))
    f1 = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else float("nan")
    return {"sc_recall": _mean(pred[sc]), "uc_recall": _mean(~pred[uc]), "slip_recall": _mean(~pred[slip]),
            "accuracy": _mean(pred == sc), "f1": float(f1), "roc_auc": roc_auc(p, sc), "rows": len(y)}


def operating_point(p_stable, labels, min_sc_recall: float = 0.95) -> dict:
    """The threshold on P(stable) with SC recall >= ``min_sc_recall`` and the highest UC recall (an oracle
    operating point on the evaluated data, the same for every method): {threshold, sc_recall, uc_recall,
    slip_recall}."""
    p = np.asarray(p_stable, dtype=np.float64)
    y = np.asarray(labels)
    sc = y == 0
    ps = np.sort(p[sc])
    if ps.size == 0:
        return {"threshold": float("nan"), "sc_recall": float("nan"), "uc_recall": float("nan"),
                "slip_recall": float("nan")}
    # largest threshold t with mean(p[sc] >= t) >= min_sc_recall
    k = int(np.floor((1.0 - min_sc_recall) * ps.size + 1e-9))
    t = ps[min(k, ps.size - 1)]
    m = contact_metrics(p, y, threshold=t)
    return {"threshold": float(t), "sc_recall": m["sc_recall"], "uc_recall": m["uc_recall"],
            "slip_recall": m["slip_recall"]}
