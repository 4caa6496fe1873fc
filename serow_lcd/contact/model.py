"""A trained LCD model: metadata (features, scaling, training provenance, metrics) plus MLP weights, and
its numpy forward pass (streaming one sample, or batched).

On disk a model is two files side by side: ``<name>.json`` (the metadata) and ``<name>.npz`` (the weights,
``W0..W4`` (in, out) and ``b0..b4``; numpy format, no pickles). The metadata records the weights' sha256,
so a corrupt or swapped weights file is refused. Shipped models live in the repository's ``models/``
directory and are addressed by name (``lcd-robust``, the default, ``lcd-robust-reduced``, ``lcd-robust-fz``,
``lcd-atlas``, ``lcd-atlas-reduced``, ``lcd-atlas-nao05``);
any other argument is a path to a ``.json`` (or its stem).

The network (the paper's): inputs -> 128 -> 128 -> dropout 0.3 -> 64 -> 128 -> 2, ReLU hidden layers and
sigmoid outputs (unit 0: stable contact, unit 1: unstable contact). P(stable) is the sigmoid of unit 0.
"""
from __future__ import annotations

import hashlib
import importlib.resources
import io
import json
import math
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.special import expit as _expit

from ..errors import ConfigError
from ..results import atomic_write_bytes, dumps_json, output_files
from .features import (
    KNOWN_FEATURES,
    RobotUnits,
    feature_index,
    feature_matrix,
    is_raw,
    lagged,
    scale_features,
    to_robot_units,
)

MODEL_FORMAT = "serow-lcd-model"
MODEL_FORMAT_VERSION = 1
DEFAULT_MODEL = "lcd-robust"                    # one model across robots, trained for real sensors
DEFAULT_REDUCED_MODEL = "lcd-robust-reduced"     # the default for F/T that carry the normal force only
DEFAULT_FZ_MODEL = "lcd-robust-fz"              # the default for the normal force alone (CSVs without IMU)
HIDDEN = (128, 128, 64, 128)
N_LAYERS = len(HIDDEN) + 1


def models_dir() -> Path:
    """The shipped models: ``$SEROW_LCD_MODELS`` if set, else the package data ``serow_lcd.models`` (the
    repository's ``models/`` folder, installed into the package; an installed wheel has no checkout beside it)."""
    env = os.environ.get("SEROW_LCD_MODELS")
    return Path(env) if env else Path(str(importlib.resources.files("serow_lcd.models")))


def shipped_models() -> list[str]:
    d = models_dir()
    return sorted(p.stem for p in d.glob("*.json")) if d.is_dir() else []


def resolve_model_path(name_or_path: str | os.PathLike | None) -> Path:
    """A model's metadata path from a shipped name (``lcd-atlas``) or a path (``x.json``, ``x.npz`` or ``x``)."""
    arg = str(name_or_path or DEFAULT_MODEL)
    p = Path(arg)
    if p.suffix in (".json", ".npz"):
        if p.with_suffix(".json").is_file():
            return p.with_suffix(".json")
        raise ConfigError(f"model '{arg}': no such file ({p.with_suffix('.json')})")
    shipped = models_dir() / f"{arg}.json"
    if os.sep not in arg and shipped.is_file():
        return shipped
    if p.with_name(p.name + ".json").is_file():
        return p.with_name(p.name + ".json")
    known = ", ".join(shipped_models()) or "none"
    raise ConfigError(f"model '{arg}': no such model file or shipped model (shipped: {known})")


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class LcdModel:
    """Weights ``W`` (list of (in, out)) and ``b`` (list of (out,)) with ``meta`` (the JSON metadata)."""

    W: list
    b: list
    meta: dict = field(default_factory=dict)
    path: str = ""

    # ----- metadata views
    @property
    def name(self) -> str:
        return str(self.meta.get("name", Path(self.path).stem if self.path else "lcd"))

    @property
    def features(self) -> tuple:
        return tuple(self.meta["features"])

    @property
    def feature_idx(self) -> np.ndarray:
        """Column indices of the features in the 12 channels (raw-channel models only)."""
        return feature_index(self.features)

    @property
    def raw_features(self) -> bool:
        """True if the inputs are a column selection of the 12 channels (no derived ratios)."""
        return is_raw(self.features)

    def feature_values(self, X_units: np.ndarray) -> np.ndarray:
        """(N, 12) channels in robot units -> (N, d) this model's feature values (before |x| / scale)."""
        return feature_matrix(X_units, self.features)

    @property
    def window(self) -> int:
        """Number of consecutive samples (the current one and the previous window-1) in one input."""
        return int(self.meta.get("window", 1))

    @property
    def scale(self) -> np.ndarray:
        """(d,) per-feature divisors in robot units (fitted on the training data)."""
        return np.asarray(self.meta["scaling"]["scale"], dtype=np.float64)

    def __post_init__(self):
        self.W = [np.ascontiguousarray(w, dtype=np.float64) for w in self.W]
        self.b = [np.ascontiguousarray(v, dtype=np.float64) for v in self.b]
        self._check(self.path or self.meta.get("name", "model"))
        self._w_out = np.ascontiguousarray(self.W[-1][:, 0])
        self._b_out = float(self.b[-1][0])
        self._W32 = [w.astype(np.float32) for w in self.W]
        self._b32 = [v.astype(np.float32) for v in self.b]
        self._w_out32 = np.ascontiguousarray(self._W32[-1][:, 0])

    def _check(self, where) -> None:
        if len(self.W) != N_LAYERS or len(self.b) != N_LAYERS:
            raise ConfigError(f"model {where}: expected {N_LAYERS} layers, found {len(self.W)} weights, {len(self.b)} biases")
        for key in ("features", "scaling"):
            if key not in self.meta:
                raise ConfigError(f"model {where}: metadata lacks '{key}'")
        feats = self.meta["features"]
        if not isinstance(feats, list) or not feats:
            raise ConfigError(f"model {where}: metadata 'features' must be a non-empty list")
        bad = [f for f in feats if f not in KNOWN_FEATURES]
        if bad:
            raise ConfigError(f"model {where}: unknown feature(s) {bad} in metadata (known: {' '.join(KNOWN_FEATURES)})")
        scale = self.meta["scaling"].get("scale") if isinstance(self.meta["scaling"], dict) else None
        if not isinstance(scale, list) or len(scale) != len(feats) or not all(
                isinstance(s, (int, float)) and np.isfinite(s) and s > 0 for s in scale):
            raise ConfigError(f"model {where}: scaling.scale must list one positive number per feature "
                              f"({len(feats)} features)")
        win = self.meta.get("window", 1)
        if not isinstance(win, int) or win < 1:
            raise ConfigError(f"model {where}: metadata 'window' must be a positive integer, got {win!r}")
        d = len(feats) * win
        for i, (w, v) in enumerate(zip(self.W, self.b)):
            if w.ndim != 2 or v.ndim != 1 or w.shape[1] != v.shape[0] or w.shape[0] != d:
                raise ConfigError(f"model {where}: layer {i} has weights {w.shape} and bias {v.shape}, "
                                  f"expected ({d}, n) and (n,)")
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(v))):
                raise ConfigError(f"model {where}: layer {i} has non-finite weights")
            d = w.shape[1]
        if d != 2:
            raise ConfigError(f"model {where}: the output layer has {d} units, expected 2")

    # ----- numpy inference
    def forward_logits(self, Z: np.ndarray) -> np.ndarray:
        """(N, d) scaled inputs -> (N, 2) output logits."""
        h = Z
        for i in range(N_LAYERS - 1):
            h = h @ self.W[i]
            h += self.b[i]
            np.maximum(h, 0.0, out=h)
        return h @ self.W[-1] + self.b[-1]

    BLOCK_ROWS = 1 << 15  # rows per block of batched inference (a whole 10-minute 500 Hz log: ~0.5 GB of layers)

    def forward_logit0_f32(self, Z: np.ndarray) -> np.ndarray:
        """(N, d) scaled inputs -> (N,) logit of the stable unit, in float32 (the fast batched path), in blocks
        of :attr:`BLOCK_ROWS` rows (the last one takes the remainder: every block starts at a multiple of it,
        so each row meets the same BLAS kernels as in one product)."""
        Z = np.asarray(Z)
        starts = list(range(0, len(Z), self.BLOCK_ROWS))[:max(1, len(Z) // self.BLOCK_ROWS)] or [0]
        if len(starts) == 1:
            return self._logit0_f32(Z)
        out = np.empty(len(Z))
        for a, b in zip(starts, starts[1:] + [len(Z)]):
            out[a:b] = self._logit0_f32(Z[a:b])
        return out

    def _logit0_f32(self, Z: np.ndarray) -> np.ndarray:
        h = np.asarray(Z, dtype=np.float32)
        for i in range(N_LAYERS - 1):
            h = h @ self._W32[i]
            h += self._b32[i]
            np.maximum(h, 0.0, out=h)
        return (h @ self._w_out32 + self._b_out).astype(np.float64)

    def predict_scaled(self, Z: np.ndarray, exact: bool = False) -> np.ndarray:
        """(N, d) scaled inputs -> (N,) P(stable). Batched inference runs in float32 (3x faster here; the
        logits differ from float64 by ~1e-5); ``exact=True`` uses float64."""
        Z = np.asarray(Z)
        if exact:
            return _expit(self.forward_logits(Z.astype(np.float64))[:, 0])
        return _expit(self.forward_logit0_f32(Z))

    def predict_one_scaled(self, z: np.ndarray) -> float:
        """One scaled input (d,) -> P(stable): the streaming path (no batching overhead)."""
        W, b = self.W, self.b
        h = np.dot(z, W[0]); h += b[0]; np.maximum(h, 0.0, out=h)
        h = np.dot(h, W[1]); h += b[1]; np.maximum(h, 0.0, out=h)
        h = np.dot(h, W[2]); h += b[2]; np.maximum(h, 0.0, out=h)
        h = np.dot(h, W[3]); h += b[3]; np.maximum(h, 0.0, out=h)
        z0 = float(np.dot(h, self._w_out)) + self._b_out
        if z0 < -700.0:
            return 0.0
        return 1.0 / (1.0 + math.exp(-z0))

    def inputs(self, X_units: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
        """(N, 12) channels in robot units of one continuous stream -> (N, window * d) network inputs (this
        model's features, |x| / scale, stacked over the window)."""
        Z = scale_features(self.feature_values(X_units), self.scale if scale is None else scale)
        return lagged(Z, self.window)

    def predict_units(self, X_units: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
        """(N, 12) channels in robot units -> (N,) P(stable). ``scale`` overrides the model's scaling
        (the paper's per-dataset protocol)."""
        return self.predict_scaled(self.inputs(X_units, scale))

    def predict_raw(self, X: np.ndarray, units: RobotUnits) -> np.ndarray:
        """(N, 12) raw SI channels of a robot with ``units`` -> (N,) P(stable)."""
        return self.predict_units(to_robot_units(X, units))

    # ----- persistence
    def weights_bytes(self) -> bytes:
        """The ``.npz`` file content of the weights (what ``weights_sha256`` is the hash of)."""
        buf = io.BytesIO()
        np.savez(buf, **{f"W{i}": w for i, w in enumerate(self.W)}, **{f"b{i}": v for i, v in enumerate(self.b)})
        return buf.getvalue()

    def weights_sha256(self) -> str:
        return hashlib.sha256(self.weights_bytes()).hexdigest()

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``<stem>.npz`` and ``<stem>.json`` as one unit (:func:`serow_lcd.results.output_files`: both
        new or both old, never a mix); returns the metadata path."""
        jpath, wpath = model_files(path)
        data = self.weights_bytes()
        meta = dict(self.meta)
        meta.update(format=MODEL_FORMAT, format_version=MODEL_FORMAT_VERSION, weights_file=wpath.name,
                    weights_sha256=hashlib.sha256(data).hexdigest())
        meta.setdefault("name", jpath.stem)
        with output_files([jpath, wpath]) as (jstage, wstage):
            atomic_write_bytes(wstage, data)
            atomic_write_bytes(jstage, (dumps_json(meta) + "\n").encode())
        self.meta, self.path = meta, str(jpath)
        return jpath


def model_files(path: str | os.PathLike) -> tuple[Path, Path]:
    """``(<stem>.json, <stem>.npz)`` of a model path given as ``<stem>``, ``<stem>.json`` or ``<stem>.npz``."""
    p = Path(path)
    if p.suffix in (".json", ".npz"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".json"), p.with_name(p.name + ".npz")


def load_model(name_or_path: str | os.PathLike | None = None, expect_features=None) -> LcdModel:
    """Load and validate a model (shipped name or path). ``expect_features`` (a tuple of names) makes a
    model with other features an error. Raises ConfigError with a one-line reason on any problem."""
    jpath = resolve_model_path(name_or_path)
    try:
        meta = json.loads(jpath.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ConfigError(f"model {jpath}: corrupt metadata (not valid JSON: {str(e).splitlines()[0]})") from None
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        raise ConfigError(f"model {jpath}: not a serow-lcd model file (format field is not '{MODEL_FORMAT}')")
    if meta.get("format_version") != MODEL_FORMAT_VERSION:
        raise ConfigError(f"model {jpath}: format version {meta.get('format_version')} is not supported "
                          f"(this serow-lcd reads version {MODEL_FORMAT_VERSION})")
    wname = meta.get("weights_file")
    if not isinstance(wname, str) or not wname:
        raise ConfigError(f"model {jpath}: metadata lacks 'weights_file'")
    wpath = jpath.parent / wname
    if not wpath.is_file():
        raise ConfigError(f"model {jpath}: weights file {wpath} is missing")
    digest = sha256_file(wpath)
    if digest != meta.get("weights_sha256"):
        raise ConfigError(f"model {jpath}: weights file {wpath.name} is corrupt or does not belong to this "
                          f"metadata (sha256 {digest[:12]}... != recorded {str(meta.get('weights_sha256'))[:12]}...)")
    try:
        with np.load(wpath, allow_pickle=False) as z:
            W = [z[f"W{i}"] for i in range(N_LAYERS)]
            b = [z[f"b{i}"] for i in range(N_LAYERS)]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        why = (str(e).splitlines() or [type(e).__name__])[0]
        why = "not a numpy .npz archive" if "pickle" in why else why  # what np.load says of any other file
        raise ConfigError(f"model {jpath}: cannot read weights {wpath.name}: {why}") from None
    bad = next((f"{k}{i}" for k, arrs in (("W", W), ("b", b)) for i, a in enumerate(arrs)
                if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating)), None)
    if bad is not None:
        raise ConfigError(f"model {jpath}: weights {wpath.name}: array '{bad}' is not real numbers")
    model = LcdModel(W, b, meta, path=str(jpath))
    if expect_features is not None and tuple(expect_features) != model.features:
        raise ConfigError(f"model {jpath}: its features ({' '.join(model.features)}) do not match the ones "
                          f"required ({' '.join(expect_features)})")
    return model
