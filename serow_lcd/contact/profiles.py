"""Robot constants for robot-independent units of the LCD data sets (weight and foot length).

The paper's CSV files carry no robot description, so the robots they come from have fixed constants here:

* ``atlas``: 175 kg, foot 0.26 m. The mass is the single-support plateau of the vertical force in the
  *training* file ATLAS_21k_02ground (stable rows above their median: ~1720 N = 175 kg x 9.81), so no
  test data is used; the foot length is that of the DRC ATLAS sole (~0.26 m).
* ``nao``: 5.3 kg (the manufacturer's figure for NAO H25, about 5.3 kg), foot 0.16 m (NAO sole length).
* ``talos`` (and any robot with a config): mass from the URDF (``Robot.mass_kg``), foot length from the
  robot config (``feet.<foot>.length_m``).

A file's robot is, unless given explicitly, the one its export manifest records (a CSV written by
``serow-lcd export-lcd``: :func:`serow_lcd.io.lcd_csv.recorded_robot`, with the exact units), else the prefix
of its name before the first ``_`` (``NAO_13k_mixedFriction`` -> ``nao``).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError
from ..geometry.frames import GRAVITY_M_S2 as GRAVITY
from .features import RobotUnits

FIXED_UNITS = {
    "atlas": RobotUnits(weight_n=175.0 * GRAVITY, foot_length_m=0.26),
    "nao": RobotUnits(weight_n=5.3 * GRAVITY, foot_length_m=0.16),
}


def robot_of_file(path) -> str:
    """The robot of a data file: the one its export manifest records, else its name prefix (lower case)."""
    from ..io.lcd_csv import recorded_robot

    rec = recorded_robot(path) if Path(path).suffix == ".csv" else None
    return rec["robot"].lower() if rec else Path(path).stem.split("_")[0].lower()


def units_for_robot(robot) -> RobotUnits:
    """Robot units of a :class:`serow_lcd.robot.Robot` (first foot's length), or of a robot name."""
    if isinstance(robot, str):
        key = robot.lower()
        if key in FIXED_UNITS:
            return FIXED_UNITS[key]
        from ..robot import Robot
        try:
            robot = Robot(key)
        except ConfigError as e:
            raise ConfigError(f"no robot constants for '{robot}' (fixed: {', '.join(FIXED_UNITS)}; "
                              f"or a robot config): {e}") from None
    feet = list(robot.config.feet.values())
    if not feet:
        raise ConfigError(f"robot '{robot.config.name}' has no feet in its config")
    return RobotUnits(weight_n=float(robot.weight_n), foot_length_m=float(feet[0].length_m))


def units_for_file(path, robot=None) -> RobotUnits:
    """Robot units for an LCD CSV: ``robot`` (name or Robot) if given, else those its export manifest
    records, else the file name prefix's."""
    from ..io.lcd_csv import recorded_robot

    rec = recorded_robot(path) if robot is None else None
    if rec:
        return RobotUnits(weight_n=float(rec["weight_n"]), foot_length_m=float(rec["foot_length_m"]))
    return units_for_robot(robot if robot is not None else robot_of_file(path))
