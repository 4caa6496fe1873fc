"""Vertical-force baselines: a simple threshold (T) and a Schmitt trigger (ST, hysteresis).

Both read the vertical component ``f_ft[2]`` (N) of the ground reaction force in the F/T sensor frame
(z along the leg, positive when the ground pushes the foot up). Thresholds are expressed as fractions of
the robot's weight so one setting transfers between robots; they come, in this order, from the options
(``threshold_n`` / ``low_n``, ``high_n`` in newtons or ``*_weight_fraction``), or the robot config's
``contact:`` section (``threshold_fz_weight_fraction``, ``schmitt_low_weight_fraction``,
``schmitt_high_weight_fraction``). :func:`tune_threshold` and :func:`tune_schmitt` fit them to labelled data.
The outputs are binary probabilities (1.0 stable, 0.0 unstable).
"""
from __future__ import annotations

from itertools import pairwise

import numpy as np

from ..errors import ConfigError
from ..log import Log
from .base import (
    ContactProbabilities,
    ContactSource,
    foot_samples,
    robot_contact_config,
    robot_weight_n,
)

DEFAULT_THRESHOLD_FRACTION = 0.25
DEFAULT_SCHMITT_FRACTIONS = (0.10, 0.35)


def _option_n(robot, options: dict, key_n: str, key_frac: str, config_key: str, default_frac: float) -> float:
    if options.get(key_n) is not None:
        return float(options[key_n])
    w = robot_weight_n(robot)
    if options.get(key_frac) is not None:
        return float(options[key_frac]) * w
    cfg = robot_contact_config(robot)
    return float(cfg.get(config_key, default_frac)) * w


class ThresholdSource(ContactSource):
    """P(stable) = 1 when ``f_ft[2] >= threshold_n`` else 0."""

    name = "threshold"

    def __init__(self, robot=None, threshold_n=None, threshold_weight_fraction=None):
        super().__init__(robot)
        self.threshold_n = _option_n(robot, {"threshold_n": threshold_n,
                                             "threshold_weight_fraction": threshold_weight_fraction},
                                     "threshold_n", "threshold_weight_fraction",
                                     "threshold_fz_weight_fraction", DEFAULT_THRESHOLD_FRACTION)
        if not np.isfinite(self.threshold_n):
            raise ConfigError(f"threshold contact source: threshold {self.threshold_n} N is not finite")

    def step(self, foot, t_ns, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> float:
        return 1.0 if float(f_ft[2]) >= self.threshold_n else 0.0

    def predict_fz(self, fz: np.ndarray) -> np.ndarray:
        """Vectorised P(stable) for a vertical-force array (N,) N."""
        return (np.asarray(fz, dtype=np.float64) >= self.threshold_n).astype(np.float64)

    def batch(self, log: Log) -> ContactProbabilities:
        t, p = {}, {}
        for foot in self.feet(log):
            s = foot_samples(log, foot)
            t[foot], p[foot] = s.t_ns, self.predict_fz(s.f_ft[:, 2])
        return ContactProbabilities(t, p, source=self.name)


class SchmittSource(ContactSource):
    """Hysteresis on ``f_ft[2]``: the foot becomes stable when the force rises above ``high_n`` and
    unstable when it falls below ``low_n``; in between it keeps its state. A foot's first sample starts
    stable if its force is at least ``high_n``."""

    name = "schmitt"

    def __init__(self, robot=None, low_n=None, high_n=None, low_weight_fraction=None, high_weight_fraction=None):
        super().__init__(robot)
        self.low_n = _option_n(robot, {"low_n": low_n, "low_weight_fraction": low_weight_fraction},
                               "low_n", "low_weight_fraction", "schmitt_low_weight_fraction",
                               DEFAULT_SCHMITT_FRACTIONS[0])
        self.high_n = _option_n(robot, {"high_n": high_n, "high_weight_fraction": high_weight_fraction},
                                "high_n", "high_weight_fraction", "schmitt_high_weight_fraction",
                                DEFAULT_SCHMITT_FRACTIONS[1])
        if not (np.isfinite(self.low_n) and np.isfinite(self.high_n)) or self.low_n > self.high_n:
            raise ConfigError(f"schmitt contact source: need finite thresholds with low <= high, "
                              f"got low {self.low_n} N, high {self.high_n} N")
        self._state: dict = {}

    def reset(self) -> None:
        super().reset()
        self._state = {}

    def step(self, foot, t_ns, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> float:
        fz = float(f_ft[2])
        st = self._state.get(foot, False)
        if st and fz < self.low_n:
            st = False
        elif not st and fz >= self.high_n:
            st = True
        self._state[foot] = st
        return 1.0 if st else 0.0

    def predict_fz(self, fz: np.ndarray, state: bool = False) -> np.ndarray:
        """Vectorised hysteresis over a vertical-force array (N,) N from an initial state."""
        return schmitt_filter(np.asarray(fz, dtype=np.float64), self.low_n, self.high_n, state)

    def batch(self, log: Log) -> ContactProbabilities:
        self.reset()
        t, p = {}, {}
        for foot in self.feet(log):
            s = foot_samples(log, foot)
            t[foot], p[foot] = s.t_ns, self.predict_fz(s.f_ft[:, 2])
            if p[foot].size:
                self._state[foot] = bool(p[foot][-1] > 0.5)
        return ContactProbabilities(t, p, source=self.name)


def schmitt_filter(fz: np.ndarray, low: float, high: float, state: bool = False) -> np.ndarray:
    """Hysteresis without a Python loop: the state at each sample is the last crossing event
    (rise above ``high`` -> 1, fall below ``low`` -> 0), or ``state`` before the first event."""
    ev = np.full(fz.shape, -1, dtype=np.int8)
    ev[fz < low] = 0
    ev[fz >= high] = 1        # with low <= high a sample cannot be both
    idx = np.where(ev >= 0, np.arange(fz.size), -1)
    last = np.maximum.accumulate(idx) if fz.size else idx
    out = np.where(last >= 0, ev[np.maximum(last, 0)], 1 if state else 0)
    return out.astype(np.float64)


# ----- tuning on labelled data

def _rates(pred: np.ndarray, stable: np.ndarray) -> tuple[float, float]:
    sc = float(pred[stable].mean()) if stable.any() else float("nan")
    uc = float((1.0 - pred[~stable]).mean()) if (~stable).any() else float("nan")
    return sc, uc


def _pick(cands, sc_uc, min_sc_recall):
    """Index of the best candidate: balanced accuracy, or with ``min_sc_recall`` the best UC recall among
    candidates with SC recall at least that value (falling back to the highest SC recall)."""
    sc = np.array([a for a, _ in sc_uc])
    uc = np.array([b for _, b in sc_uc])
    if min_sc_recall is None:
        return int(np.argmax(sc + uc))
    ok = sc >= min_sc_recall - 1e-12
    if not ok.any():
        return int(np.argmax(sc))
    score = np.where(ok, uc, -np.inf)
    return int(np.argmax(score))


def tune_threshold(fz: np.ndarray, labels: np.ndarray, weight_n: float, min_sc_recall: float | None = None,
                   n_grid: int = 201) -> float:
    """Fit the threshold (as a fraction of ``weight_n``) on vertical forces ``fz`` (N,) N and labels (N,).
    Maximises balanced accuracy (SC recall + UC recall), or UC recall subject to SC recall >=
    ``min_sc_recall``. Returns the weight fraction."""
    fz = np.asarray(fz, dtype=np.float64)
    stable = np.asarray(labels) == 0
    fracs = np.linspace(0.0, 1.5, n_grid)
    res = [_rates((fz >= f * weight_n).astype(float), stable) for f in fracs]
    return float(fracs[_pick(fracs, res, min_sc_recall)])


def schmitt_segments(fz: np.ndarray, low: float, high: float, segments=None) -> np.ndarray:
    """:func:`schmitt_filter` run separately on consecutive segments (row counts) of ``fz``."""
    if segments is None:
        return schmitt_filter(fz, low, high)
    b = np.cumsum([0, *segments])
    return np.concatenate([schmitt_filter(fz[i:j], low, high) for i, j in pairwise(b)])


def tune_schmitt(fz: np.ndarray, labels: np.ndarray, weight_n: float, min_sc_recall: float | None = None,
                 n_grid: int = 41, min_gap: float = 0.05, segments=None) -> tuple[float, float]:
    """Fit (low, high) weight fractions of a Schmitt trigger on labelled vertical forces, as
    :func:`tune_threshold` (grid of step 0.03 over 0..1.2 with ``high - low >= min_gap``, so the result
    keeps some hysteresis). ``fz`` is one stream in time order, or consecutive streams of ``segments`` rows."""
    fz = np.asarray(fz, dtype=np.float64)
    stable = np.asarray(labels) == 0
    fracs = np.linspace(0.0, 1.2, n_grid)
    cands, res = [], []
    for i, lo in enumerate(fracs):
        for hi in fracs[i:]:
            if hi - lo < min_gap - 1e-12:
                continue
            cands.append((lo, hi))
            res.append(_rates(schmitt_segments(fz, lo * weight_n, hi * weight_n, segments), stable))
    lo, hi = cands[_pick(cands, res, min_sc_recall)]
    return float(lo), float(hi)
