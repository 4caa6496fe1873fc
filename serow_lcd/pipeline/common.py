"""What the pipeline's steps share: the robot model by config name or path, built once per process."""
from __future__ import annotations

from functools import lru_cache

from ..robot import Robot


@lru_cache(maxsize=8)
def _robot_by_name(name: str) -> Robot:
    return Robot(name)


def load_robot(robot="talos") -> Robot:
    """A :class:`serow_lcd.robot.Robot` from a config name (``talos``) or a config path; a Robot passes
    through. Building one loads the URDF and the reduced kinematic model (tens of ms), so the result is kept
    for the process: every run, comparison and figure on the same config shares one model (Robot holds no
    per-log state)."""
    if isinstance(robot, Robot):
        return robot
    return _robot_by_name(str(robot))
