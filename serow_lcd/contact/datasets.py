"""Labelled contact data sets for training and evaluation: LCD CSVs and logs, as per-foot streams.

* an LCD CSV (``.csv``) is one foot's stream: raw SI channels with the IMU already free of gravity and bias;
  its robot comes from the file name prefix (``ATLAS_...``) unless given;
* a log (``.bag``, ``.mcap`` or a ROS2 bag directory, read with the robot's config) gives one stream per foot
  with labels: the channels are exactly what the ``lcd`` contact source computes online (F/T, foot IMU
  interpolated onto the F/T stamps and debiased causally by
  :class:`serow_lcd.contact.features.StanceDebias`), every k-th sample kept (k = round(F/T rate / 100 Hz): 500 Hz -> 100 Hz
  with 5), labels nearest in time.

:func:`load_streams` returns :class:`LabelledStream` objects with channels in robot-independent units.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SerowError
from .base import foot_samples, nearest_labels
from .features import RobotUnits, StanceDebias, to_robot_units
from .model import sha256_file
from .profiles import robot_of_file, units_for_file

LOG_SUFFIXES = (".bag", ".mcap")


@dataclass
class LabelledStream:
    """One foot's labelled stream: ``name`` (file stem, ``_left``/``_right`` for a log's feet), ``X_units``
    (N,12) channels in robot units, ``y`` (N,) labels, ``units``, ``robot`` and the source file."""

    name: str
    X_units: np.ndarray
    y: np.ndarray
    units: RobotUnits
    robot: str
    path: str
    meta: dict | None = None


def is_log(path) -> bool:
    p = Path(path)
    return p.suffix in LOG_SUFFIXES or (p.is_dir() and any(p.glob("*.db3")))


def log_streams(path, robot="talos", decimation: int | None = None,
                stance_weight_fraction: float = 0.3, foot_imu: str = "auto") -> list[LabelledStream]:
    """Per-foot labelled streams of a log (see the module docstring); ``decimation`` None keeps every k-th
    sample with k = round(F/T rate / 100 Hz). ``foot_imu``: ``auto`` (real foot IMUs, virtual ones for feet
    without), ``virtual`` or ``real`` (:func:`serow_lcd.contact.virtual_imu.with_foot_imu`)."""
    from ..io import read_log
    from ..robot import Robot
    from .virtual_imu import with_foot_imu

    rb = robot if not isinstance(robot, str) else Robot(robot)
    log = with_foot_imu(read_log(path, config=rb.config.source or rb.config.name), rb, foot_imu)
    out = []
    for foot in log.feet:
        if foot not in log.labels:
            raise SerowError(f"{path}: log has no ground-truth contact labels for foot '{foot}'")
        s = foot_samples(log, foot, need_imu=True)
        k = decimation or max(1, round(log.ft[foot].rate_hz() / 100.0))
        units = RobotUnits(float(rb.weight_n), float(rb.config.feet[foot].length_m))
        a, w = StanceDebias(units.weight_n, stance_weight_fraction).batch(s.f_ft[:, 2], s.accel_foot, s.omega_foot)
        X = np.column_stack([s.f_ft, s.tau_ft, a, w])[::k]
        y = nearest_labels(log, foot, s.t_ns)[::k]
        meta = {k: log.meta[k] for k in ("scenario", "seed", "duration_s", "generator", "foot_imu_source")
                if k in log.meta}
        out.append(LabelledStream(f"{Path(path).stem}_{foot}", to_robot_units(X, units), y, units,
                                  rb.config.name, str(path), meta))
    return out


def csv_stream(path, robot=None) -> LabelledStream:
    from ..io.lcd_csv import read_lcd_csv

    X, y = read_lcd_csv(path)
    units = units_for_file(path, robot)
    name = robot if isinstance(robot, str) else (robot.config.name if robot is not None else robot_of_file(path))
    return LabelledStream(Path(path).stem, to_robot_units(X, units), y, units, name, str(path))


def load_streams(path, robot=None, decimation: int | None = None, foot_imu: str = "auto") -> list[LabelledStream]:
    """The labelled per-foot streams of a CSV or a log (a log's robot defaults to ``talos``; ``foot_imu`` as in
    :func:`log_streams`, logs only)."""
    if not Path(path).exists():
        raise SerowError(f"{path}: no such file")
    if is_log(path):
        return log_streams(path, robot or "talos", decimation, foot_imu=foot_imu)
    return [csv_stream(path, robot)]


PROJECT_ROOT = Path(__file__).resolve().parents[2]


def recorded_path(path) -> str | None:
    """A training file's path as model metadata records it: relative to the project for files inside it,
    else None (name and sha256 identify the file; a machine's absolute paths do not belong in a shipped model)."""
    try:
        return Path(path).resolve().relative_to(PROJECT_ROOT).as_posix()
    except ValueError:
        return None


def file_info(path, streams: list[LabelledStream]) -> dict:
    p = Path(path)
    digest = sha256_file(p) if p.is_file() else None
    return {"name": p.name, "path": recorded_path(p), "sha256": digest, "rows": int(sum(len(s.y) for s in streams)),
            "streams": [s.name for s in streams], "robot": streams[0].robot if streams else None,
            "weight_n": streams[0].units.weight_n if streams else None,
            "foot_length_m": streams[0].units.foot_length_m if streams else None,
            **({"log_meta": streams[0].meta} if streams and streams[0].meta else {})}
