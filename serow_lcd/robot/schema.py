"""Validation of a robot config (the mapping a YAML/JSON file parses into) before it is used.

Every problem is a one-line :class:`ConfigError` naming the file and the field (``feet.left.sole_frame``,
``noise.accel_noise_m_s2_sqrt_hz``...) and what is wrong. An **unknown key** (at the top level, in ``imu``,
``topics`` or a foot) is an error, not a warning: a misspelt optional key (``noize:``) would otherwise leave
its defaults in force without a word. The schema (required and optional keys) is documented in
``serow_lcd/configs/robots/talos.yaml`` and ``docs/log-format.md``.

Also the two model-file loads of :class:`serow_lcd.robot.Robot` (URDF, SRDF), with pinocchio's failures
(and urdfdom's messages on stderr) turned into one-line ConfigErrors.
"""
from __future__ import annotations

import difflib
import math
import os
import sys
import tempfile
from pathlib import Path

from ..errors import ConfigError

# key -> required?
TOP_KEYS = {"name": True, "urdf": True, "srdf": False, "reference_posture": False, "base_frame": True,
            "imu": True, "feet": True, "topics": True, "joint_map": False, "noise": False, "contact": False,
            "frames": False}
# the IMU is one of: frame (a link, joint or URDF <sensor>), sensor (a URDF <sensor>), parent + xyz/rpy
IMU_KEYS = {"frame": False, "sensor": False, "parent": False, "xyz": False, "rpy": False, "name": False,
            "R_frame_imu": False, "accel_range_m_s2": False, "gyro_range_rad_s": False}
FOOT_KEYS = {"sole_frame": True, "ft_frame": True, "imu_frame": False, "contact": False, "length_m": False,
             "width_m": False}
TOPIC_KEYS = {"base_imu": True, "joint_states": True, "ft": True, "foot_imu": False, "labels": False,
              "mocap": False, "ground_truth": False}
FOOT_CONTACTS = ("flat", "point")


def _kind(v) -> str:
    """A value's type in YAML words."""
    if v is None:
        return "null"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list",
            dict: "a mapping"}.get(type(v), type(v).__name__)


def _keys(path, where: str, d, schema: dict) -> None:
    """``d`` is a mapping with every required key of ``schema`` and no other key."""
    for k in d:
        if k not in schema:
            close = difflib.get_close_matches(str(k), list(schema), n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise ConfigError(f"{path}: unknown field '{where}{k}' in robot config ({hint}known: {', '.join(schema)})")
    for k, required in schema.items():
        if required and k not in d:
            lacks = f"foot '{where.split('.')[1]}' lacks the field '{k}'" if where.startswith("feet.") else \
                f"robot config lacks the field '{where}{k}'"
            raise ConfigError(f"{path}: {lacks}")


def _mapping(path, field: str, v, optional: bool = False) -> dict:
    if optional and v is None:
        return {}
    if not isinstance(v, dict):
        raise ConfigError(f"{path}: field '{field}' must be a mapping, got {_kind(v)}"
                          + (f" ({v!r})" if not isinstance(v, (dict, list)) else ""))
    return v


def _string(path, field: str, v, optional: bool = False) -> None:
    if optional and v is None:
        return
    if not isinstance(v, str) or not v:
        raise ConfigError(f"{path}: field '{field}' must be a non-empty string, got {_kind(v)} ({v!r})")


def _number(path, field: str, v, positive: bool = False) -> None:
    """A finite number (>= 0, or > 0 when ``positive``); a boolean or a string is not a number."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        hint = ""
        if isinstance(v, str):
            try:
                float(v)
                hint = " (YAML reads 1e-3 as text: write 1.0e-3)"
            except ValueError:
                pass
        raise ConfigError(f"{path}: field '{field}' must be a number, got {_kind(v)} ({v!r}){hint}")
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        raise ConfigError(f"{path}: field '{field}' must be a finite {'positive' if positive else 'non-negative'} "
                          f"number, got {v!r}")


def validate_config_dict(raw, path) -> None:
    """Check a parsed robot config; raises ConfigError naming ``path`` and the field on the first problem."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: robot config must be a mapping, got {_kind(raw)}")
    _keys(path, "", raw, TOP_KEYS)
    for k in ("name", "urdf", "base_frame"):
        _string(path, k, raw[k])
    for k in ("srdf", "reference_posture"):
        _string(path, k, raw.get(k), optional=True)

    imu = _mapping(path, "imu", raw["imu"])
    _keys(path, "imu.", imu, IMU_KEYS)
    for key in ("accel_range_m_s2", "gyro_range_rad_s"):  # the sensor's full scale: saturation detection
        v = imu.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v))):
            raise ConfigError(f"{path}: imu.{key} must be a positive number, got {v!r}")
    given = [k for k in ("frame", "sensor", "parent") if imu.get(k) is not None]
    if len(given) != 1:
        raise ConfigError(f"{path}: field 'imu' needs exactly one of 'frame', 'sensor' or 'parent' (with xyz/rpy), "
                          f"got {', '.join(given) or 'none'}")
    _string(path, f"imu.{given[0]}", imu[given[0]])
    if "R_frame_imu" in imu:
        R = imu["R_frame_imu"]
        if not (isinstance(R, list) and len(R) == 3 and all(isinstance(r, list) and len(r) == 3 for r in R)):
            raise ConfigError(f"{path}: field 'imu.R_frame_imu' must be a 3x3 list of lists of numbers")
        for i, r in enumerate(R):
            for j, v in enumerate(r):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"{path}: field 'imu.R_frame_imu[{i}][{j}]' must be a number, got {v!r}")

    feet = raw["feet"]
    if isinstance(feet, list):
        raise ConfigError(f"{path}: field 'feet' must be a mapping of foot name to its settings "
                          f"(e.g. 'left: {{sole_frame: ..., ft_frame: ...}}'), got a list")
    feet = _mapping(path, "feet", feet)
    if not feet:
        raise ConfigError(f"{path}: field 'feet' is empty: a robot needs at least one foot")
    for name, foot in feet.items():
        where = f"feet.{name}"
        foot = _mapping(path, where, foot)
        _keys(path, where + ".", foot, FOOT_KEYS)
        for k in ("sole_frame", "ft_frame"):
            _string(path, f"{where}.{k}", foot[k])
        _string(path, f"{where}.imu_frame", foot.get("imu_frame"), optional=True)
        if foot.get("contact", "flat") not in FOOT_CONTACTS:
            raise ConfigError(f"{path}: field '{where}.contact' must be one of {', '.join(FOOT_CONTACTS)}, "
                              f"got {foot['contact']!r}")
        for k in ("length_m", "width_m"):
            if k in foot:
                _number(path, f"{where}.{k}", foot[k], positive=True)

    topics = _mapping(path, "topics", raw["topics"])
    _keys(path, "topics.", topics, TOPIC_KEYS)
    for k in ("base_imu", "joint_states"):
        _string(path, f"topics.{k}", topics[k])
    for k in ("mocap", "ground_truth"):
        _string(path, f"topics.{k}", topics.get(k), optional=True)
    for k in ("ft", "foot_imu", "labels"):
        per_foot = _mapping(path, f"topics.{k}", topics.get(k), optional=k != "ft")
        for foot, topic in per_foot.items():
            if foot not in feet:
                raise ConfigError(f"{path}: field 'topics.{k}.{foot}' names a foot that is not in 'feet' "
                                  f"(feet: {', '.join(map(str, feet))})")
            _string(path, f"topics.{k}.{foot}", topic, optional=k != "ft")
        if k == "ft":
            for foot in feet:
                if foot not in per_foot:
                    raise ConfigError(f"{path}: robot config lacks the field 'topics.ft.{foot}' "
                                      f"(the F/T topic of foot '{foot}')")

    for k, v in _mapping(path, "joint_map", raw.get("joint_map"), optional=True).items():
        _string(path, f"joint_map.{k}", v)
    for section in ("noise", "contact"):
        for k, v in _mapping(path, section, raw.get(section), optional=True).items():
            _number(path, f"{section}.{k}", v)


# ----- model files
def _quiet_stderr(fn, *args):
    """``fn(*args)`` with the process's stderr (file descriptor 2, where urdfdom prints) captured;
    returns ``(result or None, exception or None, captured text)``."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as cap:
        os.dup2(cap.fileno(), 2)
        try:
            return fn(*args), None, ""
        except (ValueError, RuntimeError) as e:
            err = e
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        cap.seek(0)
        return None, err, cap.read().decode(errors="replace")


def _reason(err: Exception, captured: str) -> str:
    """The most telling line: urdfdom's first ``Error:`` message, else the exception's first line."""
    for line in captured.splitlines():
        if line.strip().startswith("Error:") and line.split("Error:", 1)[1].strip():
            return line.split("Error:", 1)[1].strip()
    return (str(err).splitlines() or [type(err).__name__])[0]


_WHERE = " (a relative path is looked for beside the config file, then in example-robot-data)"


def build_urdf_model(urdf: Path, source: str):
    """Pinocchio model (free-flyer root) of the URDF at ``urdf`` (the config's ``urdf`` field, resolved)."""
    import pinocchio as pin

    if not urdf.is_file():
        raise ConfigError(f"{source}: field 'urdf': no such file {urdf}{_WHERE}")
    model, err, captured = _quiet_stderr(pin.buildModelFromUrdf, str(urdf), pin.JointModelFreeFlyer())
    if err is not None:
        raise ConfigError(f"{source}: field 'urdf': {urdf} is not a valid URDF model: {_reason(err, captured)}")
    return model


def load_reference_postures(model, srdf: Path, source: str) -> None:
    """The SRDF's reference configurations (the config's ``srdf`` field, resolved) into ``model``."""
    import pinocchio as pin

    if not srdf.is_file():
        raise ConfigError(f"{source}: field 'srdf': no such file {srdf}{_WHERE}")
    _, err, captured = _quiet_stderr(pin.loadReferenceConfigurations, model, str(srdf), False)
    if err is not None:
        raise ConfigError(f"{source}: field 'srdf': {srdf} is not a valid SRDF file: {_reason(err, captured)}")
