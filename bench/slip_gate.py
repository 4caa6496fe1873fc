"""False alarms and detections of the EKF slip gate on walks with and without slips, and on the real iCub log.

    python bench/slip_gate.py [--dir $SEROW_LCD_BENCH_LOGS] [--duration 20] [--seed 3]
                              [--icub ../shared/datasets/icub-real/com_sinusoid.bag]

Logs: simulated TALOS walks ``DIR/{scenario}_{duration}s_seed{seed}.bag`` for ``flat``, ``mixed-friction`` and
``ice`` (simulated first when missing, ~10 s each), the bundled 20 s mixed-friction walk, and the real iCub
log (its feet never move: every gate there is a false alarm; skipped when absent). For every log and contact
source, the EKF with the default gate and with the gate off (``gate=None``): the number of gated feet, how
many of them the labels call stable (false alarms; on the flat walk with ``truth`` every gate is one, since
the truth source trusts only labelled-stable feet), and the base position ATE (initial-pose alignment) with
and without the gate. Deterministic (fixed seeds; the estimators are deterministic).
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy loads its BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ICUB = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "icub-real" / "com_sinusoid.bag"

from eval_estimators import _simulate  # bench/ is on the path when a script runs


def _gate_row(name, log, robot, contact) -> str:
    from serow_lcd.contact import get_source
    from serow_lcd.contact.base import nearest_labels
    from serow_lcd.estimation.base import prepare_inputs
    from serow_lcd.estimation.ekf import ContactEKF
    from serow_lcd.evaluation import evaluate

    inputs = prepare_inputs(log, robot, get_source(contact, robot).batch(log))
    ref = log.mocap if log.mocap is not None else log.ground_truth
    out = {}
    for key, gate in (("on", 0.999), ("off", None)):
        ekf = ContactEKF(robot, gate=gate)
        out[key] = (ekf, evaluate(ekf.run(inputs), ref).ate_m["initial"])
    ekf = out["on"][0]
    if log.labels:
        lab = [int(nearest_labels(log, f, np.array([t]))[0]) for t, f in ekf.gated_at]
        stable = str(sum(v == 0 for v in lab))
    else:
        stable = f"{len(ekf.gated_at)} (feet still)"
    return (f"| {name} | {contact} | {ekf.counters['kin_updates']} | {ekf.counters['gated']} | {stable} | "
            f"{out['on'][1] * 1e3:.1f} | {out['off'][1] * 1e3:.1f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=os.environ.get("SEROW_LCD_BENCH_LOGS") or
                    str(Path(tempfile.gettempdir()) / "serow_lcd_bench"))
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--icub", default=str(ICUB))
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from serow_lcd.io import read_log
    from serow_lcd.io.stamps import repair_log_stamps
    from serow_lcd.robot import Robot

    talos = Robot("talos")
    logs = []
    for sc in ("flat", "mixed-friction", "ice"):
        p = Path(args.dir) / f"{sc}_{args.duration:g}s_seed{args.seed}.bag"
        _simulate(p, sc, args.duration, args.seed)
        logs.append((f"{sc} {args.duration:g} s seed {args.seed}", p, talos, ("truth", "threshold", "schmitt", "lcd")))
    logs.append(("bundled mixed-friction 20 s", ROOT / "data" / "talos_mixed_friction_20s.bag", talos,
                 ("truth", "threshold", "schmitt", "lcd")))
    if Path(args.icub).exists():
        logs.append(("real iCub com_sinusoid", Path(args.icub), Robot("icub_genova04"), ("threshold", "schmitt")))
    print("| log | contact | kinematic updates | gated | of which labelled stable | ATE gate on [mm] | "
          "ATE gate off [mm] |\n|---|---|---:|---:|---:|---:|---:|")
    for name, path, robot, contacts in logs:
        log, _ = repair_log_stamps(read_log(path, config=robot.config))
        for contact in contacts:
            print(_gate_row(name, log, robot, contact), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
