"""Per-foot contact CSVs with any subset of the LCD channels (input of ``serow-lcd contact``).

Layouts:

* no header, 13 columns: the LCD layout ``Fx Fy Fz Tx Ty Tz ax ay az wx wy wz label`` (:mod:`.lcd_csv`);
* no header, 12 columns: the same without ``label``;
* a header line naming the columns (comma separated, case-insensitive, any order): any subset of
  ``Fx Fy Fz Tx Ty Tz ax ay az wx wy wz`` that holds ``Fz``, optionally ``label`` (0 stable, 1 no contact,
  2 slip) and ``t`` (s) or ``t_ns``. E.g. ``Fz,label`` (normal force only), ``Fx,Fy,Fz`` (forces only),
  ``Fz,ax,ay,az,wx,wy,wz`` (normal force and foot IMU). The IMU channels are gravity- and bias-free (as in
  the LCD files); they come in threes (all of ``ax ay az`` and ``wx wy wz`` or none).

Units SI (N, N m, m/s^2, rad/s). :func:`read_contact_csv` returns the (N, 12) channels with the absent ones
zero, the names of the present ones, the labels (or None) and the stamps (or None).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LogError
from .lcd_csv import COLUMNS, parse_rows

CHANNELS = COLUMNS[:12]
_LOWER = {c.lower(): c for c in CHANNELS}


@dataclass
class ContactCsv:
    """``X`` (N, 12) channels (absent ones 0), ``present`` the channel names the file has, ``labels`` (N,)
    int8 or None, ``t_ns`` (N,) int64 or None."""

    X: np.ndarray
    present: tuple
    labels: np.ndarray | None = None
    t_ns: np.ndarray | None = None


def _is_header(first: str) -> bool:
    try:
        [float(x) for x in first.split(",")]
        return False
    except ValueError:
        return True


def read_contact_csv(path) -> ContactCsv:
    """Read a contact CSV in one of the layouts of the module docstring; one-line LogError naming the line or
    column on any problem."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as e:
        raise LogError(f"{path}: cannot read as text: {e}") from None
    if not lines:
        raise LogError(f"{path}: empty file")
    header = _is_header(lines[0])
    if header:
        names = [c.strip() for c in lines[0].split(",")]
        cols = []
        for c in names:
            key = c.lower()
            if key in _LOWER:
                cols.append(_LOWER[key])
            elif key in ("label", "t", "t_ns"):
                cols.append(key)
            else:
                raise LogError(f"{path}: header column '{c}' is not one of {' '.join(CHANNELS)} label t t_ns")
        if len(set(cols)) != len(cols):
            raise LogError(f"{path}: header names a column twice")
        if "Fz" not in cols:
            raise LogError(f"{path}: header has no Fz column (every contact model needs the normal force)")
        if "t" in cols and "t_ns" in cols:
            raise LogError(f"{path}: header has both t and t_ns")
        for trio in (("ax", "ay", "az"), ("wx", "wy", "wz")):
            have = [c for c in trio if c in cols]
            if have and len(have) != 3:
                raise LogError(f"{path}: header has {' '.join(have)} but not all of {' '.join(trio)}")
        body = lines[1:]
    else:
        n = len(lines[0].split(","))
        if n not in (12, 13):
            raise LogError(f"{path}: line 1: {n} columns without a header; the LCD layout has 12 or 13 "
                           f"({' '.join(COLUMNS)}); other layouts need a header line naming the columns")
        cols = list(COLUMNS[:n])
        body = lines
    if not body:
        raise LogError(f"{path}: no data rows")
    start = 2 if header else 1
    a = parse_rows(path, body, cols, first_line=start)
    X = np.zeros((len(a), 12))
    present = tuple(c for c in CHANNELS if c in cols)
    for c in present:
        X[:, CHANNELS.index(c)] = a[:, cols.index(c)]
    labels = None
    if "label" in cols:
        lab = a[:, cols.index("label")]
        wrong = (lab != np.round(lab)) | (lab < 0) | (lab > 2)
        if wrong.any():
            i = int(np.argmax(wrong))
            raise LogError(f"{path}: line {i + start}: column label must be 0, 1 or 2, found {lab[i]}")
        labels = lab.astype(np.int8)
    t_ns = None
    if "t" in cols or "t_ns" in cols:
        t = a[:, cols.index("t")] * 1e9 if "t" in cols else a[:, cols.index("t_ns")]
        t_ns = np.round(t).astype(np.int64)
        if np.any(np.diff(t_ns) <= 0):
            raise LogError(f"{path}: column {'t' if 't' in cols else 't_ns'} is not strictly increasing")
    return ContactCsv(X, present, labels, t_ns)
