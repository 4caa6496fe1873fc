"""Sensor frames a URDF does not give as links: URDF ``<sensor>`` elements and fixed poses from the config.

A robot config names frames (base, IMU, soles, F/T sensors, foot IMUs). Each name must end up as a frame of
the Pinocchio model; it can be

* a link or joint of the URDF (Pinocchio makes a frame of each);
* a URDF ``<sensor name="...">`` element, as iDynTree-style URDFs (iCub) declare their IMUs and F/T
  sensors: its frame is ``<origin xyz rpy>`` (default identity) on its ``<parent link="..."/>`` (or on the
  frame of its ``<parent joint="..."/>``). Only the ``<sensor>`` children of ``<robot>`` count, not those
  inside ``<gazebo>`` blocks;
* a frame the config defines with a parent frame and a fixed pose: ``{parent: NAME, xyz: [x, y, z] (m),
  rpy: [roll, pitch, yaw] (rad)}``, with the URDF's convention ``R = Rz(yaw) Ry(pitch) Rx(roll)``
  (the frame's axes in its parent's). The parent may itself be a sensor or another config frame.

:func:`add_frames` adds the frames that are not yet in a model, as operational frames.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import ConfigError
from ..geometry import so3


@dataclass
class FrameSpec:
    """A frame fixed on ``parent``: ``R_pf`` (3,3) and ``p_pf`` (3,) m, the frame's pose in its parent;
    ``origin`` says where it was declared (for error messages)."""

    name: str
    parent: str
    R_pf: np.ndarray
    p_pf: np.ndarray
    origin: str = ""


def _floats(text: str | None, n: int, what: str) -> np.ndarray:
    if text is None:
        return np.zeros(n)
    try:
        v = np.array([float(x) for x in text.split()], dtype=float)
    except ValueError:
        v = np.zeros(0)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ConfigError(f"{what}: expected {n} finite numbers, got '{text}'")
    return v


def urdf_sensors(urdf: str | Path) -> dict:
    """The ``<sensor>`` elements of a URDF (direct children of ``<robot>``): ``{name: FrameSpec}``, with
    ``parent`` the parent link's (or joint's) name. Sensors without a parent are skipped."""
    path = Path(urdf)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        raise ConfigError(f"{path}: cannot parse the URDF: {str(e).splitlines()[0]}") from None
    out = {}
    for el in root.findall("sensor"):
        name = el.get("name")
        par = el.find("parent")
        if not name or par is None:
            continue
        parent = par.get("link") or par.get("joint")
        if not parent:
            continue
        org = el.find("origin")
        where = f"{path.name}: <sensor name=\"{name}\"> <origin>"
        xyz = _floats(org.get("xyz") if org is not None else None, 3, where)
        rpy = _floats(org.get("rpy") if org is not None else None, 3, where)
        out[name] = FrameSpec(name=name, parent=parent, R_pf=so3.rpy_to_R(*rpy), p_pf=xyz,
                              origin=f"{path.name} <sensor>")
    return out


def config_frame(name: str, spec, source: str) -> FrameSpec:
    """A :class:`FrameSpec` from a config mapping ``{parent, xyz, rpy}`` (a one-line ConfigError otherwise)."""
    where = f"{source}: frame '{name}'"
    if not isinstance(spec, dict) or "parent" not in spec:
        raise ConfigError(f"{where} must be a mapping with 'parent' (and 'xyz' m, 'rpy' rad)")
    unknown = set(spec) - {"parent", "xyz", "rpy", "name"}
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {', '.join(sorted(unknown))} (known: parent, xyz, rpy)")
    vals = {}
    for key in ("xyz", "rpy"):
        v = spec.get(key, [0.0, 0.0, 0.0])
        try:
            a = np.asarray(v, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            a = np.zeros(0)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}: '{key}' must be 3 finite numbers, got {v!r}")
        vals[key] = a
    return FrameSpec(name=name, parent=str(spec["parent"]), R_pf=so3.rpy_to_R(*vals["rpy"]),
                     p_pf=vals["xyz"], origin=source)


def add_frames(model: pin.Model, names, config_frames: dict, urdf: str | Path) -> list:
    """Add to ``model`` each frame of ``names`` it lacks, from ``config_frames`` ({name: FrameSpec}, first)
    or the URDF's ``<sensor>`` elements; parents are resolved the same way (recursively). Frames that are
    neither stay missing (the caller reports them). Returns the names added."""
    sensors = None
    added = []

    def ensure(name: str, depth: int = 0) -> bool:
        nonlocal sensors
        if model.existFrame(name):
            return True
        if depth > 16:
            raise ConfigError(f"frame '{name}': parent chain too deep (a cycle?)")
        spec = config_frames.get(name)
        if spec is None:
            if sensors is None:
                sensors = urdf_sensors(urdf)
            spec = sensors.get(name)
        if spec is None:
            return False
        if not ensure(spec.parent, depth + 1):
            raise ConfigError(f"frame '{name}' ({spec.origin}): parent '{spec.parent}' is not a link, joint, "
                              f"sensor or config frame of {Path(urdf).name}")
        pid = model.getFrameId(spec.parent)
        pf = model.frames[pid]
        placement = pf.placement * pin.SE3(np.asarray(spec.R_pf, dtype=float), np.asarray(spec.p_pf, dtype=float))
        model.addFrame(pin.Frame(name, pf.parentJoint, pid, placement, pin.FrameType.OP_FRAME))
        added.append(name)
        return True

    for n in names:
        if n:
            ensure(n)
    return added
