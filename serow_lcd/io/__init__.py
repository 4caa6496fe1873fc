"""Files to and from a :class:`serow_lcd.log.Log`: ROS bags (ROS1, MCAP, sqlite3) and LCD CSVs."""
from __future__ import annotations

from pathlib import Path

from .bag import read_bag, storage_of, write_bag
from .lcd_csv import read_lcd_csv, write_lcd_csv


def read_log(path, config="talos", robot=None):
    """Read a log (``.bag`` ROS1, ``.mcap``, or a ROS2 sqlite3 bag directory) into a validated Log."""
    return read_bag(Path(path), config=config, robot=robot)


def write_log(log, path, config="talos", compression=None):
    """Write a Log to a bag; the storage comes from the path (``.bag``, ``.mcap``, else a sqlite3 directory)."""
    return write_bag(log, Path(path), config=config, compression=compression)


__all__ = ["read_log", "write_log", "read_bag", "write_bag", "storage_of", "read_lcd_csv", "write_lcd_csv"]
