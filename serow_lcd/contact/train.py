"""Training the LCD MLP in PyTorch (the paper's recipe) and writing a model with its metadata.

Recipe: labels 0 -> stable (target (1, 0)), 1 and 2 -> unstable (target (0, 1)); the chosen features in
robot-independent units (:mod:`serow_lcd.contact.features`); 3-sigma outlier rows removed from the
training data only; per-feature scale = max |x| over the remaining rows; inputs |x| / scale; network
d-128-128-dropout(0.3)-64-128-2 with ReLU and sigmoid outputs; binary cross-entropy; Adam (lr 1e-3);
30 epochs; batch 16; ``torch.set_num_threads(1)``; a fixed seed for the initial weights and the shuffles.

Fine-tuning (per-robot calibration, ``init=``): start from a trained model's weights and keep its features,
window and scale (so the model still reads robot-independent units and the leak-free ``model`` scaling),
then train a few epochs at a small learning rate (defaults 5 and 1e-4) on one short labelled walk of the
target robot. The metadata records the model it started from (name, weights sha256, training files).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path

import numpy as np

from ..errors import SerowError
from ..results import Result, check_output
from .features import (
    FEATURES,
    check_features,
    feature_matrix,
    fit_scale,
    inlier_mask,
    is_raw,
    lagged,
    scale_features,
)
from .metrics import contact_metrics
from .model import HIDDEN, LcdModel

DROPOUT = 0.3


def build_torch_mlp(n_in: int, sigmoid: bool = True):
    """The paper's network as a torch module: sigmoid outputs, or logits with ``sigmoid=False`` (training
    uses the logits with ``BCEWithLogitsLoss``, which is sigmoid + binary cross-entropy in one stable op)."""
    from torch import nn

    h1, h2, h3, h4 = HIDDEN
    layers = [nn.Linear(n_in, h1), nn.ReLU(), nn.Linear(h1, h2), nn.ReLU(), nn.Dropout(DROPOUT),
              nn.Linear(h2, h3), nn.ReLU(), nn.Linear(h3, h4), nn.ReLU(), nn.Linear(h4, 2)]
    if sigmoid:
        layers.append(nn.Sigmoid())
    return nn.Sequential(*layers)


def torch_from_model(model: LcdModel):
    """A torch module holding a model's weights (to check the numpy forward pass against torch)."""

    net = build_torch_mlp(model.W[0].shape[0])
    _load_weights(net, model)
    return net.eval()


FINE_TUNE_EPOCHS = 5
FINE_TUNE_LR = 1e-4


def fit_lcd(X_units: np.ndarray, y: np.ndarray, features=None, seed: int = 0, epochs: int | None = None,
            batch_size: int = 16, lr: float | None = None, outlier_sigma: float | None = 3.0, window: int | None = None,
            segments=None, outliers_on: str | None = None, init: LcdModel | None = None,
            augment=None, progress=None) -> tuple[LcdModel, dict]:
    """Train on (N,12) channels in robot units and labels (N,). Returns the model (metadata: features,
    scaling, recipe) and a dict of training facts (rows used, time). ``window`` > 1 trains a temporal
    variant whose input stacks the current and the previous window-1 samples; ``segments`` (row counts of
    the concatenated files) keeps windows inside each file. ``outliers_on``: ``"features"`` (3-sigma test
    on the model's feature columns; the default for raw-channel features, the paper's recipe) or
    ``"channels"`` (on the 12 raw channels; the default for derived ratios, which are bounded by
    construction, so a 3-sigma test on them would only drop the rare unstable rows, not sensor outliers).
    ``features`` defaults to the 12 channels and ``window`` to 1. ``init``: fine-tune this model (its
    features, window, scale and outlier rule are kept; ``features``, ``window`` and ``outliers_on`` must
    match it or be left out); ``epochs`` / ``lr`` default to 5 / 1e-4 then, otherwise to the paper's 30 / 1e-3.
    ``augment``: an :class:`serow_lcd.contact.augment.Augmentation` redrawn every epoch on the training rows
    (outlier rows and the scale are found on the clean data).
    ``progress``: called after each epoch as ``progress(epoch, epochs, mean_loss, seconds_so_far)``."""
    import torch

    torch.set_num_threads(1)
    X_units = np.asarray(X_units, dtype=np.float64)
    y = np.asarray(y)
    if X_units.ndim != 2 or X_units.shape[1] != 12 or y.shape != (X_units.shape[0],):
        raise SerowError(f"training data must be (N,12) channels and (N,) labels, got {X_units.shape}, {y.shape}")
    if init is not None:
        features, window, outliers_on = _init_settings(init, features, window, outliers_on)
    features = check_features(FEATURES if features is None else features)
    window = 1 if window is None else int(window)
    epochs = (FINE_TUNE_EPOCHS if init is not None else 30) if epochs is None else int(epochs)
    lr = (FINE_TUNE_LR if init is not None else 1e-3) if lr is None else float(lr)
    if epochs < 1 or not (np.isfinite(lr) and lr > 0):
        raise SerowError(f"training needs epochs >= 1 and a positive learning rate, got {epochs} and {lr}")
    if window < 1:
        raise SerowError(f"training needs a window >= 1 sample, got {window}")
    if int(seed) != seed or seed < 0:
        raise SerowError(f"training needs a seed >= 0 (an integer), got {seed}")
    Xall = feature_matrix(X_units, features)
    outliers_on = outliers_on or ("features" if is_raw(features) else "channels")
    if outliers_on not in ("features", "channels"):
        raise SerowError(f"outliers_on must be 'features' or 'channels', got {outliers_on!r}")
    keep = (inlier_mask(Xall if outliers_on == "features" else X_units, outlier_sigma) if outlier_sigma
            else np.ones(len(Xall), bool))
    Xf, yk = Xall[keep], y[keep]
    if len(Xf) < batch_size or len(np.unique(yk == 0)) < 2:
        raise SerowError(f"training data has {len(Xf)} usable rows and needs both stable and unstable labels")
    scale = fit_scale(Xf) if init is None else init.scale
    segments = [len(Xall)] if segments is None else list(segments)
    if sum(segments) != len(Xall):
        raise SerowError(f"training segments cover {sum(segments)} rows, the data has {len(Xall)}")
    bounds = np.cumsum([0] + segments)
    def inputs(X):
        return np.vstack([lagged(scale_features(X[a:b], scale), window) for a, b in pairwise(bounds)])[keep]

    Z = inputs(Xall).astype(np.float32)
    rng_aug = np.random.default_rng([seed, 1])
    T = np.column_stack([(yk == 0), (yk != 0)]).astype(np.float32)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = build_torch_mlp(len(features) * window, sigmoid=False)
    if init is not None:
        _load_weights(net, init)
    opt = torch.optim.Adam(net.parameters(), lr=lr, fused=True)
    loss_fn = torch.nn.BCEWithLogitsLoss()
    Zt, Tt = torch.from_numpy(Z), torch.from_numpy(T)
    t0 = time.perf_counter()
    losses = []
    net.train()
    for epoch in range(epochs):
        if augment is not None:
            Zt = torch.from_numpy(inputs(feature_matrix(augment.apply(X_units, segments, rng_aug), features))
                                  .astype(np.float32))
        perm = torch.from_numpy(rng.permutation(len(Z)))
        total = torch.zeros(())
        for k in range(0, len(Z), batch_size):
            bi = perm[k:k + batch_size]
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(net(Zt[bi]), Tt[bi])
            loss.backward()
            opt.step()
            total += loss.detach() * len(bi)
        losses.append(float(total) / len(Z))
        if progress is not None:
            progress(epoch + 1, epochs, losses[-1], time.perf_counter() - t0)
    train_s = time.perf_counter() - t0
    net.eval()
    W, b = torch_weights(net)
    meta = {
        "features": list(features),
        "scaling": ({**init.meta["scaling"], "kept_from": init.name} if init is not None else
                    {"units": "robot", "scale": [float(s) for s in scale],
                    "description": "inputs = |x| / scale with x in robot units (forces / weight_n, torques / "
                                   "(weight_n * foot_length_m), foot IMU in SI with gravity and bias removed); "
                                   "scale = per-feature max |x| over the training rows after 3-sigma outlier removal"}),
        "window": int(window),
        "architecture": {"layers": [len(features) * window, *HIDDEN, 2], "activation": "relu", "output": "sigmoid",
                         "dropout": {"after_hidden_layer": 2, "p": DROPOUT}, "p_stable": "sigmoid(output 0)"},
        "recipe": {"loss": "binary cross-entropy on the sigmoid outputs", "optimizer": "adam (fused)", "lr": lr, "epochs": epochs,
                   "batch_size": batch_size, "outlier_sigma": outlier_sigma,
                   **({} if is_raw(features) and outliers_on == "features" else {"outliers_on": outliers_on}), "seed": seed,
                   "torch": torch.__version__, "torch_threads": 1,
                   **({"augmentation": augment.to_meta()} if augment is not None else {})},
        "seed": seed,
    }
    if init is not None:
        meta["recipe"]["fine_tuned_from"] = {
            "name": init.name, "weights_sha256": init.meta.get("weights_sha256"),
            "training_files": [f.get("name") for f in init.meta.get("training", {}).get("files", [])]}
    facts = {"rows_total": len(X_units), "rows_used": len(Xf), "train_time_s": round(train_s, 2),
             "loss_per_epoch": [round(v, 5) for v in losses]}
    return LcdModel(W, b, meta), facts


def _init_settings(init: LcdModel, features, window: int | None, outliers_on):
    """Features, window and outlier rule of a fine-tuning run: the initial model's. A caller's explicit
    other value is an error (the weights only fit the model's own inputs)."""
    if features is not None and tuple(features) != init.features:
        raise SerowError(f"fine-tuning model {init.name}: its features are {','.join(init.features)}; "
                         f"--features {','.join(features)} does not match (leave --features out)")
    if window is not None and window != init.window:
        raise SerowError(f"fine-tuning model {init.name}: its window is {init.window}, not {window} (leave --window out)")
    own = init.meta.get("recipe", {}).get("outliers_on") or ("features" if is_raw(init.features) else "channels")
    if outliers_on not in (None, own):
        raise SerowError(f"fine-tuning model {init.name}: it finds outliers on {own}, not {outliers_on}")
    return init.features, init.window, own


def torch_weights(net) -> tuple[list, list]:
    """The Linear layers of a torch module as the model format's float64 ``W`` (in, out) and ``b`` lists."""
    import torch

    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    return ([m.weight.detach().numpy().T.astype(np.float64) for m in lin],
            [m.bias.detach().numpy().astype(np.float64) for m in lin])


def _load_weights(net, model: LcdModel) -> None:
    """Copy a model's weights into the Linear layers of a torch module of the same shape."""
    import torch

    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for m, W, b in zip(lin, model.W, model.b):
            m.weight.copy_(torch.from_numpy(W.T.copy()))
            m.bias.copy_(torch.from_numpy(b.copy()))


@dataclass
class TrainResult(Result):
    model_path: str
    features: list
    files: list
    rows_total: int
    rows_used: int
    train_time_s: float
    seed: int
    metrics: dict = field(default_factory=dict)   # "train": training-set figures; "held_out": on the held-out rows
    fine_tuned_from: str | None = None
    holdout: dict = field(default_factory=dict)   # fraction, split, rows

    def summary(self) -> str:
        ft = f"  fine-tuned from: {self.fine_tuned_from}\n" if self.fine_tuned_from else ""
        lines = [f"model written: {self.model_path}\n{ft}  features: {' '.join(self.features)}",
                 (f"  training rows: {self.rows_used} of {self.rows_total} (held-out rows and 3-sigma outliers left "
                  f"out), seed {self.seed}, {self.train_time_s:.1f} s"),
                 f"  training-set recalls (rows it was trained on): {_recalls(self.metrics.get('train', {}))}"]
        h = self.metrics.get("held_out")
        if h:
            lines.append(f"  held-out recalls ({self.holdout['split']}, {self.holdout['rows']} rows, not trained on): "
                         f"{_recalls(h)}")
        else:
            lines.append("  no held-out rows (--holdout 0): training-set figures only, which flatter the model")
        return "\n".join(lines)


def _recalls(m: dict) -> str:
    def f(k):
        v = m.get(k)
        return "n/a" if v is None or not np.isfinite(v) else f"{v:.3f}"
    return f"SC {f('sc_recall')}, UC {f('uc_recall')}, slip {f('slip_recall')}"


HOLDOUT = 0.2


def holdout_split(segments, fraction: float) -> tuple[np.ndarray, list, list]:
    """Rows of concatenated streams (``segments``: row counts) to train on: the first ``1 - fraction`` of
    each stream (a file, or a foot of a log), the rest held out (contiguous, so that the held-out rows are not
    neighbours of training rows). Returns ``(train mask, train segments, held-out segments)``."""
    if not (0.0 <= fraction <= 0.5):
        raise SerowError(f"--holdout must be in [0, 0.5] (a fraction of each file), got {fraction:g}")
    mask, tr, ho = [], [], []
    for n in segments:
        k = n - round(fraction * n)
        mask.append(np.arange(n) < k)
        tr.append(k)
        ho.append(n - k)
    return np.concatenate(mask) if mask else np.zeros(0, bool), tr, ho


def load_training_files(files, robot=None, foot_imu: str = "auto") -> tuple[np.ndarray, np.ndarray, list, list]:
    """Concatenate labelled files (LCD CSVs or logs; :mod:`serow_lcd.contact.datasets`; ``foot_imu`` the logs'
    foot IMU mode, or ``both``: each log's streams with its real foot IMU and again with the virtual one) in
    robot units. Returns ``(X_units, y, file infos (name, sha256, rows, robot, units), stream lengths)``."""
    from .datasets import file_info, is_log, load_streams
    from .profiles import FIXED_UNITS, robot_of_file

    if not files:
        raise SerowError("no training files given")
    if isinstance(robot, str):
        for f in files:
            named = robot_of_file(f)
            if not is_log(f) and named in FIXED_UNITS and named != robot.lower():
                raise SerowError(f"{f}: the file name says robot '{named}' but robot '{robot}' was given for "
                                 f"every file; leave --robot out (logs default to talos, CSVs use their name prefix)")
    Xs, ys, info, seg = [], [], [], []
    for f in files:
        if foot_imu == "both" and is_log(f):     # every log twice: its real foot IMU and the virtual one
            streams = load_streams(f, robot, foot_imu="real") + load_streams(f, robot, foot_imu="virtual")
        else:
            streams = load_streams(f, robot, foot_imu="auto" if foot_imu == "both" else foot_imu)
        for s in streams:
            Xs.append(s.X_units)
            ys.append(s.y)
            seg.append(len(s.y))
        info.append(file_info(f, streams))
        if foot_imu == "both" and is_log(f):
            info[-1]["foot_imu"] = "real and virtual (each foot stream twice)"
    return np.vstack(Xs), np.concatenate(ys), info, seg


def train_lcd(files, out, features=None, seed: int = 0, epochs: int | None = None, batch_size: int = 16,
              lr: float | None = None, robot=None, name: str | None = None, description: str = "",
              window: int | None = None, outliers_on: str | None = None, init=None, holdout: float = HOLDOUT,
              progress=None, foot_imu: str = "auto", augment=None) -> TrainResult:
    """Train on labelled files (LCD CSVs, logs) and write ``out`` (``.json`` + ``.npz``). ``robot`` overrides
    the robot of every file (a name with fixed constants or a :class:`Robot`); by default it comes from the
    file name. ``init`` (a model name, path or :class:`LcdModel`) fine-tunes that model instead of training
    from scratch (per-robot calibration from a short labelled walk). ``holdout``: the fraction of each stream
    (its last rows: :func:`holdout_split`) kept out of training, on which ``metrics["held_out"]`` is measured
    (0: train on everything; ``metrics["train"]`` is always on the training rows). ``progress``: per epoch,
    see :func:`fit_lcd`."""
    from .augment import augmentation_preset
    from .model import load_model, model_files

    for p in model_files(out):
        check_output(p, kind="file")
    if isinstance(augment, str):
        augment = augmentation_preset(augment)
    init_model = init if isinstance(init, LcdModel) or init is None else load_model(init)
    X, y, info, segments = load_training_files(files, robot, foot_imu)
    fit_rows, fit_seg, held_seg = holdout_split(segments, holdout)
    model, facts = fit_lcd(X[fit_rows], y[fit_rows], features, seed=seed, epochs=epochs, batch_size=batch_size,
                           lr=lr, window=window, segments=fit_seg, outliers_on=outliers_on, init=init_model,
                           augment=augment, progress=progress)
    facts["rows_total"] = len(X)  # every row read; rows_used: trained on (no held-out rows, no outliers)

    def predict(rows, seg):
        Xs, bounds = X[rows], np.cumsum([0] + seg)
        return np.concatenate([model.predict_units(Xs[a:b]) for a, b in pairwise(bounds) if b > a] or [np.zeros(0)])

    metrics = {"train": contact_metrics(predict(fit_rows, fit_seg), y[fit_rows])}
    held = {"fraction": holdout, "split": f"the last {holdout * 100:.0f} % of each file (each foot of a log)",
            "rows": int(np.count_nonzero(~fit_rows))}
    if held["rows"]:
        metrics["held_out"] = contact_metrics(predict(~fit_rows, held_seg), y[~fit_rows])
    model.meta.update(name=name or Path(out).with_suffix("").name, description=description,
                      training={"files": info, **facts, "held_out": held}, metrics=metrics)
    path = model.save(out)
    return TrainResult(model_path=str(path), features=list(model.features), files=info, rows_total=facts["rows_total"],
                       rows_used=facts["rows_used"], train_time_s=facts["train_time_s"], seed=seed, metrics=metrics,
                       fine_tuned_from=init_model.name if init_model is not None else None, holdout=held)
