"""Contact sources: per-foot probability of stable contact (see :mod:`serow_lcd.contact.base`).

``get_source(name, robot, model=None, **options)`` builds one of :data:`CONTACT_SOURCES`:

* ``lcd`` / ``lcd-reduced``: the LCD MLP (12 / 7 inputs); ``model`` is a shipped model name
  (``lcd-robust`` default, ``lcd-robust-reduced``, ``lcd-atlas``, ...) or a model file path; a log without foot
  IMUs gets the virtual foot IMU (``foot_imu="auto"``), a log with normal-force-only F/T the normal-force model;
* ``threshold`` / ``schmitt``: vertical-force baselines, thresholds from the options or the robot config;
* ``fcm``: fuzzy c-means over F/T and foot IMU (unsupervised, fuzziness 1.2, batches of 20);
* ``truth``: the log's labels (batch only, or ``step(..., label=L)``).
"""
from __future__ import annotations

from ..errors import ConfigError
from ..options import reject_unknown_options
from .base import (
    ContactProbabilities,
    ContactSource,
    FootSamples,
    TruthSource,
    foot_samples,
    nearest_labels,
)

CONTACT_SOURCES = ("lcd", "lcd-reduced", "threshold", "schmitt", "fcm", "truth")


def get_source(name: str, robot=None, model: str | None = None, **options) -> ContactSource:
    """A new contact source by name (one object per log run). ``robot`` is a :class:`serow_lcd.robot.Robot`
    (its weight scales forces and thresholds); ``model`` names the LCD model for ``lcd``/``lcd-reduced``."""
    cls = _source_class(name)
    reject_unknown_options(f"contact source '{name}'", options, cls)
    if name in ("lcd", "lcd-reduced"):
        return cls(robot, model=model, reduced=(name == "lcd-reduced"), **options)
    return cls(robot, **options)  # ``model`` only applies to the LCD sources


def _source_class(name: str):
    if name == "truth":
        return TruthSource
    if name == "threshold":
        from .thresholds import ThresholdSource
        return ThresholdSource
    if name == "schmitt":
        from .thresholds import SchmittSource
        return SchmittSource
    if name == "fcm":
        from .fcm import FcmSource
        return FcmSource
    if name in ("lcd", "lcd-reduced"):
        from .lcd import LcdSource
        return LcdSource
    raise ConfigError(f"unknown contact source '{name}' (known: {', '.join(CONTACT_SOURCES)})")


__all__ = ["CONTACT_SOURCES", "ContactProbabilities", "ContactSource", "FootSamples", "TruthSource",
           "foot_samples", "get_source", "nearest_labels"]
