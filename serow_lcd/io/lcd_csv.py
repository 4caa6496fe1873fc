"""The LCD dataset CSV layout (the paper's public ATLAS/NAO files).

No header; 13 columns ``Fx Fy Fz Tx Ty Tz ax ay az wx wy wz label``: one foot's F/T (N, N m) and foot
IMU (linear acceleration m/s^2, angular velocity rad/s) in the foot frame, 100 Hz, label 0 stable,
1 no contact, 2 slip.

A folder written by ``serow-lcd export-lcd`` also holds ``manifest.json``: per CSV (``files[*].file``) its
``robot`` (config name) and the robot units its forces and torques were recorded with (``weight_n`` N,
``foot_length_m`` m); :func:`recorded_robot` reads them, so a CSV beside its manifest needs no ``--robot``.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..results import atomic_write_text

MANIFEST = "manifest.json"  # the sidecar of an export-lcd folder

COLUMNS = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz", "ax", "ay", "az", "wx", "wy", "wz", "label")


def read_lcd_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """Read an LCD CSV: ``X`` (N,12) float64 features and ``y`` (N,) int8 labels."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise LogError(f"{path}: cannot read as text: {e}") from None
    if not text.strip():
        raise LogError(f"{path}: empty file")
    a = parse_rows(path, text.splitlines(), COLUMNS)
    lab = a[:, 12]
    wrong = (lab != np.round(lab)) | (lab < 0) | (lab > 2)
    if wrong.any():
        i = int(np.argmax(wrong))
        raise LogError(f"{path}: line {i + 1}: column label must be 0, 1 or 2, found {lab[i]}")
    return a[:, :12].copy(), lab.astype(np.int8)


def parse_rows(path, lines, columns, first_line: int = 1) -> np.ndarray:
    """Comma-separated numeric ``lines`` (blank ones skipped; ``first_line`` is the file line number of the
    first) with one value per name in ``columns`` -> (N, len(columns)) float64, every value finite; else a
    one-line LogError naming the line and column."""
    rows, where = [], []
    for i, line in enumerate(lines, start=first_line):
        if not line.strip():
            continue
        parts = line.split(",")
        if len(parts) != len(columns):
            raise LogError(f"{path}: line {i}: expected {len(columns)} comma-separated columns "
                           f"({' '.join(columns)}), found {len(parts)}")
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            raise LogError(f"{path}: line {i}: a value is not a number") from None
        where.append(i)
    a = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(columns))
    bad = ~np.isfinite(a)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise LogError(f"{path}: line {where[i]}: column {columns[j]} is not finite")
    return a


def write_lcd_csv(path, X: np.ndarray, y: np.ndarray) -> Path:
    """Write features ``X`` (N,12) and labels ``y`` (N,) in the LCD layout, atomically."""
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y)
    if X.ndim != 2 or X.shape[1] != 12 or y.shape != (X.shape[0],):
        raise ValueError(f"write_lcd_csv: X must be (N,12) and y (N,), got {X.shape} and {y.shape}")
    if not np.isfinite(X).all():
        raise ValueError("write_lcd_csv: X holds non-finite values")
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack([X, y.astype(np.float64)]), delimiter=",",
               fmt=["%.17g"] * 12 + ["%d"])
    atomic_write_text(path, buf.getvalue())
    return Path(path)


def recorded_robot(path) -> dict | None:
    """The robot an LCD CSV was exported from, from the ``manifest.json`` beside it (module docstring):
    ``{"robot": name, "weight_n": N, "foot_length_m": m}``, or None when there is no export manifest there
    or it does not list the file (then the robot comes from ``--robot`` or the file name). A listed file
    with a bad robot field is a one-line error naming the manifest and the field."""
    import json

    path = Path(path)
    man_path = path.parent / MANIFEST
    if not man_path.is_file():
        return None
    try:
        man = json.loads(man_path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None  # not an export manifest (another tool's file): the name decides
    if not isinstance(man, dict) or not isinstance(man.get("files"), list) or man.get("columns") != list(COLUMNS):
        return None
    for i, f in enumerate(man["files"]):
        if not isinstance(f, dict) or Path(str(f.get("file", ""))).name != path.name:
            continue
        if "robot" not in f:
            return None  # written before robots were recorded
        out = {"robot": f.get("robot"), "weight_n": f.get("weight_n"), "foot_length_m": f.get("foot_length_m")}
        if not isinstance(out["robot"], str) or not out["robot"]:
            raise LogError(f"{man_path}: files[{i}] field 'robot' must be a robot name, got {out['robot']!r}")
        for key in ("weight_n", "foot_length_m"):
            v = out[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and v < float("inf")):
                raise LogError(f"{man_path}: files[{i}] field '{key}' must be a positive number, got {v!r}")
        return out
    return None
