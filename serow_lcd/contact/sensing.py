"""What a log's or a CSV's sensors give a contact model, and the model that fits.

* **Normal force only**: a foot whose F/T stream has Fx, Fy and all three torques exactly zero over the whole
  log (a load cell or a pressure-sole sum written as a wrench, e.g. the iCub log of ``docs/contact.md``).
* **Foot IMU**: real (the log's foot IMU topics) or virtual (:mod:`serow_lcd.contact.virtual_imu`); a log
  always has one of the two (base IMU and joints are required), a CSV has the IMU columns or not.

:func:`model_for` returns the default model for the channels at hand (the 12-input default for 6-axis F/T
and a foot IMU, the normal-force default (``fz`` + foot IMU) without Fx, Fy or torques, the ``fz``-only
default without IMU) or, for a model the user named, checks that the channels it reads are there and else
raises a one-line error naming the model that fits.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..log import Log
from .features import FEATURES
from .model import DEFAULT_FZ_MODEL, DEFAULT_MODEL, DEFAULT_REDUCED_MODEL

IMU_CHANNELS = ("ax", "ay", "az", "wx", "wy", "wz")
# a derived ratio reads these raw channels
_DERIVED_NEEDS = {"mu_util": ("fx", "fy", "fz"), "cop_x": ("ty", "fz"), "cop_y": ("tx", "fz"), "torsion": ("tz", "fz")}


def normal_force_only(log: Log, foot: str) -> bool:
    """True if the F/T of ``foot`` has Fx, Fy and every torque exactly zero at every sample (and some samples)."""
    ft = log.ft.get(foot)
    if ft is None or len(ft) == 0:
        return False
    return bool(not np.any(ft.force[:, :2]) and not np.any(ft.torque))


def normal_force_feet(log: Log) -> list[str]:
    """The feet whose F/T carry the normal force only."""
    return [f for f in log.ft if normal_force_only(log, f)]


def log_channels(log: Log) -> tuple[tuple, str]:
    """(the channels every foot of ``log`` gives, with a real or virtual foot IMU; why some are missing)."""
    normal = normal_force_feet(log)
    if normal:
        return ("fz",) + IMU_CHANNELS, (f"the F/T of foot '{normal[0]}' carry the normal force only (Fx, Fy and "
                                        f"torques all exactly zero)")
    return FEATURES, ""


def needed_channels(features) -> list[str]:
    need = []
    for f in features:
        for c in _DERIVED_NEEDS.get(f, (f,)):
            if c not in need:
                need.append(c)
    return need


def default_model_for(channels) -> str | None:
    ch = set(channels)
    if ch >= set(FEATURES):
        return DEFAULT_MODEL
    if ch >= {"fz", *IMU_CHANNELS}:
        return DEFAULT_REDUCED_MODEL
    if "fz" in ch:
        return DEFAULT_FZ_MODEL
    return None


def model_for(channels, model=None, why: str = "", where: str = "") -> str:
    """The model to run on data with ``channels``: ``model`` (an :class:`LcdModel`, a name the user gave) after
    checking that the data has every channel it reads, else the default that fits (:func:`default_model_for`).
    ``why`` says why channels are missing and ``where`` names the data, for the error message."""
    fit = default_model_for(channels)
    if model is None:
        if fit is None:
            raise ConfigError(f"{where or 'data'}: no normal force (Fz); every contact model needs it")
        return fit
    lacking = [c for c in needed_channels(model.features) if c not in channels]
    if lacking:
        raise ConfigError(f"{where + ': ' if where else ''}model '{model.name}' reads {', '.join(lacking)} but "
                          f"{why or 'the data lacks them'}: use --model {fit}, or leave --model out")
    return model.name
