"""Old against new base-error metrics, against mocap and against the exact ground truth, per simulated log.

    PYTHONPATH=. python bench/eval_metrics.py [--logs A.bag,B.bag] [--walks mixed-friction:60:11,ice:60:5151]
                                              [--dir DIR] [--estimators ekf,graph] [--contacts lcd] [--jobs 1]

Every log runs through :func:`serow_lcd.pipeline.run.run` (the function ``serow-lcd run`` calls); walks are
simulated first (``serow_lcd.sim.api.simulate``, as ``serow-lcd simulate``; fixed seeds) into ``DIR/{scenario}_{duration}s_seed{seed}.bag`` when
missing. Per log and estimator x contact, side by side:

* **old**: the figure ``run`` reported before (``ate_m.initial`` up to 45234f4): translation APE after aligning
  all 6 DoF of the first associated estimate pose onto the first (noisy) reference pose, computed here with
  evo's ``align_origin`` (the definition the old tests checked against);
* **new**: ``ate_m.initial`` now (position + yaw fitted over the first 1 s), ``ate_m.4dof`` and ``ate_m.se3``;

each against the log's mocap and against its exact ground truth (``/ground_truth/base_odom``), plus the
ratio of the old mocap figure to the new ground-truth one. Prints Markdown tables.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

DEFAULT_WALKS = "mixed-friction:60:11,ice:60:5151,single-friction:30:7"
BUNDLED = Path(__file__).resolve().parents[1] / "data" / "talos_mixed_friction_20s.bag"


def _simulate(path: Path, scenario: str, duration: float, seed: int) -> None:
    """``serow-lcd simulate`` (its function) unless the log is already there."""
    from serow_lcd.sim.api import simulate

    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        simulate(scenario, duration, seed, out=path, progress=False)


def old_ate(trajectory, reference) -> float:
    """The previous ``ate_m.initial``: evo's APE (translation) after ``align_origin`` on the associated pairs."""
    import copy

    from evo.core import metrics as em
    from evo.core.trajectory import PoseTrajectory3D

    from serow_lcd.evaluation.metrics import associate

    ie, ir = associate(trajectory.t_ns, reference.t_ns)

    def traj(s, i):
        return PoseTrajectory3D(positions_xyz=np.asarray(s.p_wb)[i], orientations_quat_wxyz=np.asarray(s.quat_wb)[i][:, [3, 0, 1, 2]],
                                timestamps=np.asarray(reference.t_ns)[ir] * 1e-9)

    ref, est = traj(reference, ir), traj(trajectory, ie)
    est = copy.deepcopy(est)
    est.align_origin(ref)
    ape = em.APE(em.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(em.StatisticsType.rmse))


def _eval(job) -> dict:
    path, estimator, contact = job
    import torch

    torch.set_num_threads(1)
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.run import run

    log = read_log(path)
    res = run(log, estimator=estimator, contact=contact)
    m, gt = res.metrics, res.metrics.get("against_ground_truth")
    if gt is None:
        raise SystemExit(f"{path}: no ground truth next to the mocap; this bench needs a simulated log")
    row = {"log": Path(path).stem, "estimator": estimator, "contact": contact, "distance_m": m["distance_m"],
           "old_mocap": old_ate(res.trajectory, log.mocap), "old_gt": old_ate(res.trajectory, log.ground_truth)}
    for key, src in (("mocap", m), ("gt", gt)):
        for a in ("initial", "4dof", "se3"):
            row[f"{a}_{key}"] = src["ate_m"][a]
        row[f"roll_{key}"] = src["orientation_rmse_deg"]["roll"]
        row[f"pitch_{key}"] = src["orientation_rmse_deg"]["pitch"]
    print(f"  {row['log']} {estimator}/{contact}: old {row['old_mocap'] * 1e3:.1f} mm, new {row['initial_mocap'] * 1e3:.1f} "
          f"mm (ground truth {row['initial_gt'] * 1e3:.1f} mm)", file=sys.stderr, flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", default=str(BUNDLED), help="comma-separated logs with mocap and ground truth")
    ap.add_argument("--walks", default=DEFAULT_WALKS, help="scenario:duration:seed,... simulated when missing ('' none)")
    ap.add_argument("--dir", default=os.environ.get("SEROW_LCD_BENCH_LOGS",
                                                    os.path.join(tempfile.gettempdir(), "serow-lcd-bench-logs")))
    ap.add_argument("--estimators", default="ekf,graph")
    ap.add_argument("--contacts", default="lcd")
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args(argv)
    paths = [p for p in args.logs.split(",") if p]
    for spec in filter(None, args.walks.split(",")):
        sc, dur, seed = spec.split(":")
        p = Path(args.dir) / f"{sc}_{float(dur):g}s_seed{int(seed)}.bag"
        _simulate(p, sc, float(dur), int(seed))
        paths.append(str(p))
    jobs = [(p, e, c) for p in paths for e in args.estimators.split(",") for c in args.contacts.split(",")]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            rows = list(ex.map(_eval, jobs))
    else:
        rows = [_eval(j) for j in jobs]
    def mm(v):
        return f"{v * 1e3:.1f}"
    print("\n## ATE [mm]: old (6-DoF first-pose alignment) against new, against mocap and against exact ground truth\n")
    print("| log | distance [m] | estimator | contact | old mocap | old GT | initial mocap | initial GT | 4-DoF mocap "
          "| 4-DoF GT | SE(3) mocap | SE(3) GT | old mocap / initial GT |")
    print("|---|---:|---|---|" + "---:|" * 9)
    for r in rows:
        print(f"| {r['log']} | {r['distance_m']:.2f} | {r['estimator']} | {r['contact']} | {mm(r['old_mocap'])} | "
              f"{mm(r['old_gt'])} | {mm(r['initial_mocap'])} | {mm(r['initial_gt'])} | {mm(r['4dof_mocap'])} | "
              f"{mm(r['4dof_gt'])} | {mm(r['se3_mocap'])} | {mm(r['se3_gt'])} | "
              f"{r['old_mocap'] / r['initial_gt']:.2f} |")
    print("\n## roll and pitch RMSE [deg] after the initial alignment: mocap noise against exact ground truth\n")
    print("| log | estimator | contact | roll mocap | roll GT | pitch mocap | pitch GT |")
    print("|---|---|---|" + "---:|" * 4)
    for r in rows:
        print(f"| {r['log']} | {r['estimator']} | {r['contact']} | {r['roll_mocap']:.3f} | {r['roll_gt']:.3f} | "
              f"{r['pitch_mocap']:.3f} | {r['pitch_gt']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
