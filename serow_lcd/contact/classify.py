"""``serow-lcd contact LOG|CSV --out probs.csv``: per foot and sample, P(stable) from an LCD model, for any log
or contact CSV, with or without labels.

* a log (``.bag``, ``.mcap``, ROS2 directory; read with the robot config): the ``lcd`` source on every F/T
  sample of every foot, foot IMUs real or virtual (``foot_imu``), the model chosen from what the log has
  (:mod:`serow_lcd.contact.sensing`) unless given;
* a CSV (:mod:`serow_lcd.io.contact_csv`: the 12/13-column LCD layout, or a header naming a subset of the
  channels): the model chosen from the columns present (all 12 -> the default; ``Fz`` + IMU -> the
  normal-force model; no IMU -> the ``fz``-only model) unless given; the IMU columns are taken as free of
  gravity and bias (as in the LCD files). The robot (weight, foot length) is ``robot`` or the file name's
  prefix (``ATLAS_...``, ``NAO_...``).

The output CSV has a header ``foot,sample,t_ns,p_stable,label`` (``t_ns`` only when the input has stamps,
``label`` only when it has labels); for a CSV ``foot`` is the file stem. With labels, the result also holds
the SC / UC / slip recall at p >= 0.5 (feet pooled).
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import SerowError
from ..results import Result, atomic_write_text
from .metrics import contact_metrics


@dataclass
class ContactFileResult(Result):
    """``model``: the model used; ``feet``: foot -> rows; ``metrics``: recalls when the input has labels."""

    input: str
    out: str
    model: str
    foot_imu: dict = field(default_factory=dict)
    feet: dict = field(default_factory=dict)
    metrics: dict | None = None

    def summary(self) -> str:
        lines = [f"P(stable) written: {self.out} (model {self.model}; "
                 + ", ".join(f"{f}: {n} samples" for f, n in self.feet.items()) + ")"]
        if self.foot_imu:
            lines.append("  foot IMU: " + ", ".join(f"{f} {s}" for f, s in self.foot_imu.items()))
        if self.metrics:
            m = self.metrics
            lines.append(f"  against the labels (p >= 0.5): SC recall {100 * m['sc_recall']:.1f} %, UC recall "
                         f"{100 * m['uc_recall']:.1f} %, slip recall {100 * m['slip_recall']:.1f} %")
        return "\n".join(lines)


def _write(out: Path, rows: list) -> None:
    """rows: (foot, t_ns or None, p, labels or None) per foot."""
    has_t = all(t is not None for _, t, _, _ in rows)
    has_y = all(y is not None for _, _, _, y in rows)
    buf = io.StringIO()
    buf.write("foot,sample," + ("t_ns," if has_t else "") + "p_stable" + (",label" if has_y else "") + "\n")
    for foot, t, p, y in rows:
        for i in range(len(p)):
            buf.write(f"{foot},{i}," + (f"{int(t[i])}," if has_t else "") + f"{p[i]:.6f}"
                      + (f",{int(y[i])}" if has_y else "") + "\n")
    atomic_write_text(out, buf.getvalue())


def _from_log(path: Path, model, robot, foot_imu: str):
    from ..io import read_log
    from ..robot import Robot
    from . import get_source
    from .base import nearest_labels

    rb = robot if isinstance(robot, Robot) else Robot(robot or "talos")
    log = read_log(path, config=rb.config.source or rb.config.name)
    src = get_source("lcd", rb, model=model, foot_imu=foot_imu)
    probs = src.batch(log)
    rows = []
    for foot in probs.feet:
        y = nearest_labels(log, foot, probs.t_ns[foot]) if foot in log.labels and len(log.labels[foot]) else None
        rows.append((foot, probs.t_ns[foot], probs.p_stable[foot], y))
    imu = {f: ("real" if log.foot_imu.get(f) is not None and len(log.foot_imu[f]) and foot_imu != "virtual"
               else "virtual") for f in probs.feet}
    return rows, src.model.name, imu


def _from_csv(path: Path, model, robot):
    from ..io.contact_csv import read_contact_csv
    from .features import to_robot_units
    from .model import load_model
    from .profiles import units_for_file
    from .sensing import model_for

    csv = read_contact_csv(path)
    given = load_model(model) if model is not None else None
    names = tuple(c.lower() for c in csv.present)
    lacking = ", ".join(c for c in ("fx", "fy", "fz", "tx", "ty", "tz", "ax", "ay", "az", "wx", "wy", "wz")
                        if c not in names)
    chosen = model_for(names, given, why=f"the CSV has no column(s) {lacking}", where=str(path))
    m = given if given is not None else load_model(chosen)
    units = units_for_file(path, robot)
    p = m.predict_units(to_robot_units(csv.X, units))
    return [(path.stem, csv.t_ns, p, csv.labels)], m.name, {}


def classify_file(path, out, model=None, robot=None, foot_imu: str = "auto") -> ContactFileResult:
    """Write P(stable) per foot and sample of a log or contact CSV ``path`` to ``out`` (module docstring)."""
    from .datasets import is_log

    path, out = Path(path), Path(out)
    if not path.exists():
        raise SerowError(f"{path}: no such file")
    if is_log(path):
        rows, name, imu = _from_log(path, model, robot, foot_imu)
    elif path.suffix.lower() == ".csv":
        rows, name, imu = _from_csv(path, model, robot)
    else:
        raise SerowError(f"{path}: not a log (.bag, .mcap, ROS2 directory) or a contact CSV (.csv)")
    _write(out, rows)
    metrics = None
    if all(y is not None for *_, y in rows):
        metrics = contact_metrics(np.concatenate([p for _, _, p, _ in rows]), np.concatenate([y for *_, y in rows]))
    return ContactFileResult(input=str(path), out=str(out), model=name, foot_imu=imu,
                             feet={f: len(p) for f, _, p, _ in rows}, metrics=metrics)
