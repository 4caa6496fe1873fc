"""Simulator figures: speed (simulated seconds per CPU second and per wall second, every sensor and label
recorded), distance walked, falls, contact-label shares, and where slips happen. Fixed seeds; prints a table.

    python bench/bench_sim.py                       # 60 s mixed-friction, seeds 1-3, and 60 s ice, seed 1
    python bench/bench_sim.py --scenarios flat single-friction mixed-friction ice --duration 120 --seeds 1
    python bench/bench_sim.py --write out_dir       # also time writing each log (ROS1 bag, bz2)
    python bench/bench_sim.py --before 63306b6 --durations 20 60 --seeds 1 2 3 [--repeat 2]
                                                    # an earlier release (git archive) against this tree
    python bench/bench_sim.py --before 63306b6 --durations 20 --seeds 1 --write DIR
                                                    # ... also writing each log (ROS1 bag): the whole process
    python bench/bench_sim.py --before 63306b6 --identical 3 [--control-rate 500]
                                                    # are the two trees' logs of a 3 s walk bit-identical?

Columns: slip@mu<0.3 / slip@mu>=0.8 = share of all slip samples that lie on such floor; slip%|mu<0.3 /
slip%|mu>=0.8 = share of the foot-samples on such floor that are slips; slipFz/mg = median normal force of
the slip samples on mu < 0.3, as a fraction of the robot's weight (slips under load).

With ``--before REV`` every walk runs in its own process, once with the tree of ``REV`` (``git archive`` of
this repository) and once with this tree (run from the tree's directory, with it on PYTHONPATH), alternating
which goes first; x_cpu is simulated s per CPU s of ``simulate`` in that process (imports excluded), x_rt per
wall s. The machine may be shared: compare rows of one run, read x_cpu rather than x_rt, and mind the load
averages printed before and after each pair.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HDR = (f"{'scenario':<16}{'seed':>5}{'sim_s':>7}{'wall_s':>8}{'x_rt':>6}{'cpu_s':>7}{'x_cpu':>6}{'fell':>6}{'path_m':>8}"
       f"{'disp_m':>8}{'stable':>8}{'no_cont':>8}{'slip':>7}{'slip@mu<0.3':>12}{'slip@mu>=0.8':>13}{'slip%|mu<0.3':>13}"
       f"{'slip%|mu>=0.8':>14}{'slipFz/mg':>10}")


def _figures(sc: str, seed: int, duration: float, control_rate_hz=None) -> dict:
    """One walk with ``simulate`` (this process's serow_lcd), timed, and its figures."""
    from serow_lcd.robot import Robot
    from serow_lcd.sim.api import simulate

    kw = {} if control_rate_hz is None else {"control_rate_hz": control_rate_hz}
    c0, w0 = time.process_time(), time.perf_counter()
    r = simulate(sc, duration, seed, progress=False, **kw)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    fl = r.shares_by_floor
    lab = np.concatenate([r.log.labels[k].label for k in r.log.labels])
    fz = np.concatenate([r.log.labels[k].f_normal for k in r.log.labels])
    mu = np.concatenate([r.log.labels[k].mu for k in r.log.labels])
    ice = (lab == 2) & (mu < 0.3)
    return {"scenario": sc, "seed": seed, "sim_s": r.duration_s, "wall_s": wall, "cpu_s": cpu, "fell": r.fell,
            "path_m": r.distance_m, "disp_m": r.displacement_m, "shares": r.label_shares["all"],
            "slip_by_floor": r.slip_samples_by_floor,
            "slip_low": next((v for k, v in fl.items() if k.startswith("mu<")), {}).get("slip", float("nan")),
            "slip_high": next((v for k, v in fl.items() if k.startswith("mu>=")), {}).get("slip", float("nan")),
            "slip_fz_mg": float(np.median(fz[ice])) / Robot("talos").weight_n if ice.any() else float("nan"),
            "_result": r}


def _row(f: dict, label: str | None = None) -> str:
    s, by = f["shares"], f["slip_by_floor"]
    name = f["scenario"] if label is None else f"{label} {f['scenario']}"
    return (f"{name:<16}{f['seed']:>5}{f['sim_s']:>7.1f}{f['wall_s']:>8.1f}{f['sim_s'] / f['wall_s']:>6.2f}"
            f"{f['cpu_s']:>7.1f}{f['sim_s'] / f['cpu_s']:>6.2f}{f['fell']!s:>6}{f['path_m']:>8.2f}{f['disp_m']:>8.2f}"
            f"{100 * s['stable']:>7.1f}%{100 * s['no_contact']:>7.1f}%{100 * s['slip']:>6.1f}%"
            f"{100 * by.get('mu<0.3', 0):>11.1f}%{100 * by.get('mu>=0.8', 0):>12.1f}%"
            f"{100 * f['slip_low']:>12.1f}%{100 * f['slip_high']:>13.1f}%{f['slip_fz_mg']:>10.2f}")


def _worker(argv) -> int:
    """``--worker SC SEED DURATION [RATE|-] [NPZ|-] [BAG|-]``: one walk in this process, its figures as one JSON
    line; with NPZ also every array of the log (for the bit-identity check); with BAG the log written there as
    a ROS1 bag, timed (``write_cpu_s``), and the process's CPU from its start (``process_cpu_s``: imports, walk,
    write: what ``serow-lcd simulate --out BAG`` costs)."""
    sc, seed, dur = argv[0], int(argv[1]), float(argv[2])
    rate = None if len(argv) < 4 or argv[3] == "-" else float(argv[3])
    f = _figures(sc, seed, dur, rate)
    r = f.pop("_result")
    if len(argv) > 5 and argv[5] != "-":
        from serow_lcd.io import write_log

        c0 = time.process_time()
        write_log(r.log, argv[5])
        f["write_cpu_s"] = time.process_time() - c0
        f["process_cpu_s"] = time.process_time()
    if len(argv) > 4 and argv[4] != "-":
        import dataclasses

        arrays = {}
        for name in ("base_imu", "joints", "ft", "foot_imu", "mocap", "ground_truth", "labels"):
            s = getattr(r.log, name)
            for key, st in (s.items() if isinstance(s, dict) else [("", s)]):
                for fld in dataclasses.fields(st):
                    v = getattr(st, fld.name)
                    if isinstance(v, np.ndarray):
                        arrays[f"{name}.{key}.{fld.name}"] = v
        np.savez(argv[4], **arrays)
    print(json.dumps(f, default=float))
    return 0


def _spawn(tree: Path, args: list) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    # run from the tree itself (the working directory comes first on sys.path)
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", *map(str, args)], env=env,
                       cwd=str(tree), capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(f"worker failed in {tree} ({p.returncode}):\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def _tree(rev: str) -> Path:
    d = Path(tempfile.mkdtemp(prefix=f"serow-{rev}-"))
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev], capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(arch)) as tf:
        tf.extractall(d, filter="data")
    return d


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def _compare(a) -> int:
    old = _tree(a.before)
    try:
        return _compare_trees(a, old)
    finally:
        shutil.rmtree(old, ignore_errors=True)


def _compare_trees(a, old: Path) -> int:
    print(f"cpus {os.cpu_count()}  load {_load()}  old = {a.before} ({old}), new = {ROOT}")
    if a.identical:
        tmp = old / "identical"
        tmp.mkdir()
        sc, seed = (a.scenarios or ["mixed-friction"])[0], (a.seeds or [1])[0]
        fo = _spawn(old, [sc, seed, a.identical, "-", tmp / "old.npz"])
        fn = _spawn(ROOT, [sc, seed, a.identical, a.control_rate or "-", tmp / "new.npz"])
        x, y = np.load(tmp / "old.npz"), np.load(tmp / "new.npz")
        differ = [k for k in x.files if k not in y.files or x[k].shape != y[k].shape or not np.array_equal(x[k], y[k])]
        differ += [k for k in y.files if k not in x.files]
        print(f"{sc} seed {seed}, {a.identical:g} s, new at control rate {a.control_rate or 'default'}: "
              f"{len(x.files)} arrays, {len(x.files) - len(differ)} bit-identical"
              + (f"; differ: {', '.join(differ[:8])}" if differ else ""))
        print(f"cpu {fo['cpu_s']:.2f} s (old), {fn['cpu_s']:.2f} s (new)  load {_load()}")
        return 0 if not differ else 1
    extra = f"{'write_cpu':>10}{'proc_cpu':>9}{'x_proc':>7}" if a.write else ""
    print(f"{'version':<8}{HDR}{extra}{'load':>16}")
    summary = {}
    for rep in range(a.repeat):
        for dur in a.durations:
            for sc in a.scenarios or ["mixed-friction"]:
                for seed in a.seeds or [1]:
                    order = ["old", "new"] if (rep + seed) % 2 else ["new", "old"]
                    res = {}
                    for k in order:
                        bag = Path(a.write) / f"{k}_{sc}_{seed}_{dur:g}s.bag" if a.write else "-"
                        res[k] = _spawn(old if k == "old" else ROOT,
                                        [sc, seed, dur, "-" if k == "old" else a.control_rate or "-", "-", bag])
                        res[k]["load"] = _load()
                    for k in ("old", "new"):
                        f = res[k]
                        x = (f"{f['write_cpu_s']:>10.2f}{f['process_cpu_s']:>9.2f}{f['sim_s'] / f['process_cpu_s']:>7.2f}"
                             if a.write else "")
                        print(f"{k:<8}{_row(f)}{x}{f['load']:>16}", flush=True)
                        s = summary.setdefault((k, dur), [0.0, 0.0, 0.0])
                        s[0] += f["sim_s"]
                        s[1] += f["cpu_s"]
                        s[2] += f["wall_s"]
    print("\nsimulated s per CPU s / per wall s, summed over the walks of each duration")
    print(f"{'duration':>9}{'old x_cpu':>11}{'new x_cpu':>11}{'speed-up':>10}{'old x_rt':>10}{'new x_rt':>10}")
    for dur in a.durations:
        o, n = summary[("old", dur)], summary[("new", dur)]
        print(f"{dur:>8g}s{o[0] / o[1]:>11.2f}{n[0] / n[1]:>11.2f}{(n[0] / n[1]) / (o[0] / o[1]):>9.2f}x"
              f"{o[0] / o[2]:>10.2f}{n[0] / n[2]:>10.2f}")
    print(f"load at end {_load()}")
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        return _worker(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=None)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seeds", nargs="+", type=int, default=None)
    ap.add_argument("--write", default=None, help="directory: also write each log as a bz2 ROS1 bag and time it")
    ap.add_argument("--before", default=None, help="git revision to compare against (each walk in its own process)")
    ap.add_argument("--durations", nargs="+", type=float, default=[20.0, 60.0], help="with --before")
    ap.add_argument("--repeat", type=int, default=1, help="with --before: rounds, alternating the order")
    ap.add_argument("--identical", type=float, default=None, metavar="S",
                    help="with --before: compare the logs of one S-second walk bit for bit")
    ap.add_argument("--control-rate", type=float, default=None, help="this tree's control rate (Hz; default its own)")
    a = ap.parse_args(argv)
    if a.before:
        return _compare(a)
    runs = []
    if a.scenarios is None and a.seeds is None:
        runs = [("mixed-friction", s) for s in (1, 2, 3)] + [("ice", 1)]
    else:
        for sc in a.scenarios or ["mixed-friction"]:
            for s in a.seeds or [1]:
                runs.append((sc, s))
    print(f"cpus {os.cpu_count()}  load {_load()}")
    print(HDR + (f"{'write_s':>8}{'MB':>6}" if a.write else ""))
    for sc, seed in runs:
        f = _figures(sc, seed, a.duration, a.control_rate)
        extra = ""
        if a.write:
            from serow_lcd.io import write_log

            out = Path(a.write) / f"{sc}_{seed}_{int(a.duration)}s.bag"
            t0 = time.perf_counter()
            write_log(f["_result"].log, out, compression="bz2")
            extra = f"{time.perf_counter() - t0:>8.1f}{out.stat().st_size / 1e6:>6.1f}"
        print(_row(f) + extra, flush=True)
    print(f"load at end {_load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
