"""The LCD dataset CSV layout (the paper's public ATLAS/NAO files).

No header; 13 columns ``Fx Fy Fz Tx Ty Tz ax ay az wx wy wz label``: one foot's F/T (N, N m) and foot
IMU (linear acceleration m/s^2, angular velocity rad/s) in the foot frame, 100 Hz, label 0 stable,
1 no contact, 2 slip.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..results import atomic_write_text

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
