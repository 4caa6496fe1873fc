"""The simulated TALOS: one URDF (example-robot-data's ``talos_reduced.urdf``) prepared for MuJoCo and placo.

The same file the estimator's Pinocchio model reads (:func:`serow_lcd.robot.model_dir`) is rewritten once per
process into a temporary directory with: visual and collision geometry removed (only the feet collide, with
box soles added in MuJoCo), fixed frames ``left_foot``/``right_foot`` (at the soles) and ``trunk`` (at
``base_link``) that placo's ``HumanoidRobot`` looks for, and a ``<mujoco>`` compiler block keeping every
link as a body (``fusestatic="false"``) so ``imu_link`` and the sole links exist in MuJoCo too.
Inertias and joint axes are untouched, so MuJoCo's and Pinocchio's mass (90.272 kg) and kinematics agree.
"""
from __future__ import annotations

import atexit
import shutil
import tempfile
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

from ..errors import ConfigError
from ..robot import RobotConfig

PLACO_FRAMES = {"left_foot": "left_sole_link", "right_foot": "right_sole_link", "trunk": "base_link"}


@lru_cache(maxsize=4)
def prepared_urdf(robot_config: str = "talos") -> Path:
    """Path of the rewritten URDF (cached for the process, deleted at exit)."""
    cfg = RobotConfig.load(robot_config)
    src = cfg.resolve(cfg.urdf)
    if not src.is_file():
        raise ConfigError(f"{cfg.source}: URDF not found: {src}")
    tree = ET.parse(src)
    root = tree.getroot()
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    for tag in ("transmission", "gazebo"):
        for e in root.findall(tag):
            root.remove(e)
    links = {link.get("name") for link in root.findall("link")}
    for name, parent in PLACO_FRAMES.items():
        if name in links:
            continue
        if parent not in links:
            raise ConfigError(f"{src}: link '{parent}' needed by the simulator is missing")
        ET.SubElement(root, "link", name=name)
        j = ET.SubElement(root, "joint", name=f"{name}_sim_fixed_joint", type="fixed")
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=name)
        ET.SubElement(j, "origin", xyz="0 0 0", rpy="0 0 0")
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", fusestatic="false", discardvisual="true", strippath="false")
    tmp = Path(tempfile.mkdtemp(prefix="serow_lcd_sim_"))
    atexit.register(shutil.rmtree, tmp, True)
    out = tmp / f"{cfg.name}_sim.urdf"
    tree.write(out)
    return out
