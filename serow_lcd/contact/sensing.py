"""What a log's sensors give a contact model, and the model that fits.

* **Normal force only**: a foot whose F/T stream has Fx, Fy and all three torques exactly zero over the whole
  log (a load cell or a pressure-sole sum written as a wrench, e.g. the iCub log of ``docs/contact.md``).
* **Foot IMU**: real (the log's foot IMU topics) or virtual (:mod:`serow_lcd.contact.virtual_imu`); mode
  ``auto`` uses the virtual one for the feet without a real one.

:func:`choose_model` returns the default model for a log (the 12-input default for 6-axis F/T, the
normal-force default, features ``fz`` + foot IMU, otherwise) or, for a model the user named, checks that the
log has the channels the model reads and else raises a one-line error naming the model that fits.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..log import Log
from .model import DEFAULT_MODEL, DEFAULT_REDUCED_MODEL

# what a normal-force-only F/T and a foot IMU give (every other feature needs Fx, Fy or a torque)
NORMAL_FORCE_FEATURES = ("fz", "ax", "ay", "az", "wx", "wy", "wz")


def normal_force_only(log: Log, foot: str) -> bool:
    """True if the F/T of ``foot`` has Fx, Fy and every torque exactly zero at every sample (and some samples)."""
    ft = log.ft.get(foot)
    if ft is None or len(ft) == 0:
        return False
    return bool(not np.any(ft.force[:, :2]) and not np.any(ft.torque))


def normal_force_feet(log: Log) -> list[str]:
    """The feet whose F/T carry the normal force only."""
    return [f for f in log.ft if normal_force_only(log, f)]


def choose_model(log: Log, model, given: bool) -> str:
    """The name of the model to run on ``log``: ``model`` (an :class:`LcdModel`) itself when ``given`` (after
    checking that the log has its channels), else the default that fits the log's F/T."""
    normal = normal_force_feet(log)
    if not given:
        return DEFAULT_REDUCED_MODEL if normal else DEFAULT_MODEL
    need = [f for f in model.features if f not in NORMAL_FORCE_FEATURES]
    if normal and need:
        raise ConfigError(f"model '{model.name}' reads {', '.join(need)} but the F/T of foot '{normal[0]}' carry the "
                          f"normal force only (Fx, Fy and torques all exactly zero): use a model with the features "
                          f"fz + foot IMU, e.g. --model {DEFAULT_REDUCED_MODEL}, or leave --model out")
    return model.name
