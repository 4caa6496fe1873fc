"""kill -9 at random points of ``serow-lcd run`` and ``serow-lcd simulate`` over an earlier output: is what is
left the old output, the new one, or a mix?

    PYTHONPATH=. python bench/kill_test.py [--tries 20] [--seed 0] [--commands run,simulate-bag,simulate-dir]
                                           [--old REV] [--crop 2] [--log LOG] [--json]

For each command there is an earlier output A (run: ``--contact threshold --kin-update-hz 50``; simulate:
seed 1) and the output B the killed process writes (run: ``--contact truth``; simulate: seed 2), each made once
by an uninterrupted process. Every try puts A back at the output path, starts the command writing B there and
sends SIGKILL: in even tries at a uniform random time over the whole command, in odd tries during its write
phase (once the first file appears beside or inside the output, after a uniform random delay up to the write
phase's length: first to last change seen in one uninterrupted run, plus a fifth). The output is then classed:
old intact (A byte for byte), new complete (B's files, the deterministic ones byte for byte, the JSON ones
strict JSON of the new run), or mixed/partial (anything else, no output at all included); files inside the
output that belong to neither A nor B are stray. After the tries one uninterrupted run writes over the output;
anything still beside it then is counted as left. Leftovers of a try stay for the next tries (the next run must
clean them). ``--old REV`` runs the same tries with the code of git revision REV (unpacked with ``git
archive``) in the same table, old beside new, with the same kill times. The log of ``run`` is ``--crop`` seconds
of the bundled log from ``--crop-start``. Prints the machine's load average.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import serow_lcd
from serow_lcd.io import read_log, write_log

NEW_ROOT = Path(serow_lcd.__file__).resolve().parents[1]
BUNDLED = NEW_ROOT / "data" / "talos_mixed_friction_20s.bag"
RUN_DETERMINISTIC = ("trajectory.tum", "trajectory.bag", "covariance.csv")
RUN_JSON = ("run.json", "metrics.json")


def _argv(command: str, variant: str, out: Path, log: Path, sim_s: float) -> list:
    if command == "run":
        other = ["--contact", "threshold", "--kin-update-hz", "50"] if variant == "A" else ["--contact", "truth"]
        return ["run", str(log), *other, "--out", str(out)]
    return ["simulate", "--scenario", "flat", "--duration", str(sim_s), "--seed", "1" if variant == "A" else "2",
            "--out", str(out), "--no-progress"]


def _out_name(command: str) -> str:
    return {"run": "out", "simulate-bag": "walk.bag", "simulate-dir": "walk"}[command]


def _spawn(code: Path, argv: list) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(code))  # and cwd: ``python -m`` puts the working folder first
    return subprocess.Popen([sys.executable, "-m", "serow_lcd", *argv], env=env, cwd=code, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def _state(p: Path) -> dict | None:
    """{relative path: bytes} of an output (a file: key ''), None when there is nothing at ``p``."""
    if p.is_file():
        return {"": p.read_bytes()}
    if not p.is_dir():
        return None
    return {str(f.relative_to(p)): f.read_bytes() for f in sorted(p.rglob("*")) if f.is_file()}


def _place(src: dict, p: Path) -> None:
    """Put an output state back at ``p`` (whatever is there goes; the siblings stay)."""
    if p.is_dir():
        shutil.rmtree(p)
    elif p.exists():
        p.unlink()
    if "" in src:
        p.write_bytes(src[""])
        return
    for rel, data in src.items():
        (p / rel).parent.mkdir(parents=True, exist_ok=True)
        (p / rel).write_bytes(data)


def _signature(p: Path) -> tuple:
    """What changes when a process starts writing at ``p``: names added beside it (write probes aside) and
    the entries (name, size, mtime) inside or of it."""
    beside = frozenset(e.name for e in os.scandir(p.parent) if e.name != p.name and "-probe-" not in e.name)
    try:
        if p.is_dir():
            inside = frozenset((e.name, e.stat().st_size, e.stat().st_mtime_ns) for e in os.scandir(p))
        else:
            st = p.stat()
            inside = frozenset([(st.st_ino, st.st_size, st.st_mtime_ns)])
    except OSError:
        inside = frozenset()
    return beside, inside


def _changed(base: tuple, now: tuple) -> bool:
    return bool(now[0] - base[0]) or now[1] != base[1]


def _watch(proc: subprocess.Popen, out: Path, kill_at_s: float | None, write_delay_s: float | None) -> dict:
    """Poll until the process ends or is killed: at ``kill_at_s`` after the start, or ``write_delay_s`` after
    the first change at the output. Returns times (s since start) and whether it was killed, in the write phase."""
    t0 = time.perf_counter()
    base = last = _signature(out)
    t_write = t_last = None
    deadline = kill_at_s
    while proc.poll() is None:
        now = time.perf_counter() - t0
        sig = _signature(out)
        if t_write is None and _changed(base, sig):
            t_write = now
            if write_delay_s is not None:
                deadline = now + write_delay_s
        if sig != last:
            last, t_last = sig, now
        if deadline is not None and now >= deadline:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            return {"killed": True, "in_write": t_write is not None, "t_s": now, "t_write_s": t_write}
        time.sleep(0.001)
    return {"killed": False, "in_write": False, "t_s": time.perf_counter() - t0, "t_write_s": t_write,
            "t_last_change_s": t_last}


def _strict(data: bytes):
    def bad(name):
        raise ValueError(name)

    return json.loads(data.decode(), parse_constant=bad)


def _classify(command: str, st: dict | None, A: dict, B: dict) -> tuple[str, int]:
    """('old' | 'new' | 'mixed', number of stray files inside the output)."""
    if st is None:
        return "mixed", 0
    stray = len(set(st) - set(A) - set(B))
    if st == A:
        return "old", stray
    if command != "run":
        return ("new" if st == B else "mixed"), stray
    if set(st) != set(B) or any(st[k] != B[k] for k in RUN_DETERMINISTIC):
        return "mixed", stray
    try:
        ok = all(_strict(st[k]).get("contact") == "truth" for k in RUN_JSON if k in st)
    except ValueError:
        ok = False
    return ("new" if ok else "mixed"), stray


def bench_command(command: str, code_name: str, code: Path, work: Path, log: Path, tries: int,
                  rng: np.random.Generator, sim_s: float) -> dict:
    d = work / code_name / command
    refs = d / "refs"
    refs.mkdir(parents=True)
    states = {}
    for variant in ("A", "B"):
        p = refs / variant / _out_name(command)
        p.parent.mkdir()
        proc = _spawn(code, _argv(command, variant, p, log, sim_s))
        if proc.wait(timeout=1800) != 0:
            raise SystemExit(f"{code_name} {command}: the reference run {variant} failed")
        states[variant] = _state(p)
    A, B = states["A"], states["B"]
    if A == B or (command == "run" and any(A.get(k) == B.get(k) for k in RUN_DETERMINISTIC)):
        raise SystemExit(f"{command}: the outputs A and B share a file: a try could not tell them apart")
    box = d / "box"  # the output's folder: it holds nothing but the output (and what runs leave beside it)
    box.mkdir()
    out = box / _out_name(command)
    _place(A, out)
    timing = _watch(_spawn(code, _argv(command, "B", out, log, sim_s)), out, None, None)
    t_total = timing["t_s"]
    if timing["t_write_s"] is None:
        raise SystemExit(f"{code_name} {command}: saw no write at the output")
    t_write = 1.2 * (timing["t_last_change_s"] - timing["t_write_s"]) + 0.01  # first to last change, a margin
    row = {"command": command, "code": code_name, "tries": tries, "killed": 0, "killed_in_write": 0, "old": 0,
           "new": 0, "mixed": 0, "stray": 0, "left": 0, "t_total_s": round(t_total, 2),
           "t_write_s": round(t_write, 3)}
    for i in range(tries):
        _place(A, out)
        anywhere = i % 2 == 0
        delay = float(rng.uniform(0.0, t_total if anywhere else t_write))
        w = _watch(_spawn(code, _argv(command, "B", out, log, sim_s)), out, delay if anywhere else None,
                   None if anywhere else delay)
        row["killed"] += w["killed"]
        row["killed_in_write"] += w["killed"] and w["in_write"]
        st = _state(out)
        kind, stray = _classify(command, st, A, B)
        origin = {k: "A" if st.get(k) == A.get(k) else "B" if st.get(k) == B.get(k) else "?" for k in st} if st else None
        row.setdefault("detail", []).append({**w, "delay_s": delay, "class": kind, "stray": stray, "files": origin})
        row[kind] += 1
        row["stray"] += stray > 0
    proc = _spawn(code, _argv(command, "B", out, log, sim_s))
    proc.wait(timeout=1800)
    row["left"] = sum(1 for e in box.iterdir() if e.name != out.name)
    row["final_complete"] = _classify(command, _state(out), A, B)[0] == "new"
    return row


def _old_code(rev: str, work: Path) -> Path:
    dest = work / f"code-{rev}"
    dest.mkdir()
    arch = subprocess.run(["git", "-C", str(NEW_ROOT), "archive", rev, "serow_lcd"], check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch.stdout, check=True)
    return dest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tries", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--commands", default="run,simulate-bag,simulate-dir")
    ap.add_argument("--old", default=None, metavar="REV", help="also run the tries with the code of this revision")
    ap.add_argument("--crop", type=float, default=2.0, help="seconds of the bundled log for run")
    ap.add_argument("--crop-start", type=float, default=4.0, help="where the crop starts, s into the log")
    ap.add_argument("--log", type=Path, default=None, help="the log for run instead of the crop")
    ap.add_argument("--sim-duration", type=float, default=0.5, help="simulated seconds for simulate")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    commands = [c.strip() for c in args.commands.split(",") if c.strip()]
    with tempfile.TemporaryDirectory(prefix="kill_test_") as w:
        work = Path(w)
        log = args.log or work / "crop.bag"
        if "run" in commands and args.log is None:
            full = read_log(BUNDLED)
            t0 = full.time_span_ns()[0] + int(args.crop_start * 1e9)
            write_log(full.between(t0, t0 + int(args.crop * 1e9)), log)
        codes = {"new": NEW_ROOT}
        if args.old:
            codes = {args.old: _old_code(args.old, work), **codes}
        rows = []
        for command in commands:
            for name, code in codes.items():
                rng = np.random.default_rng([args.seed, commands.index(command)])  # the same kill times for each code
                rows.append(bench_command(command, name, code, work, log, args.tries, rng, args.sim_duration))
    load = os.getloadavg()
    if args.json:
        print(json.dumps({"rows": rows, "load_average": load}))
        return
    cols = [("command", "command"), ("code", "code"), ("tries", "tries"), ("killed", "killed"),
            ("killed_in_write", "killed in write"), ("old", "old intact"), ("new", "new complete"),
            ("mixed", "mixed/partial"), ("stray", "stray in output"), ("left", "left beside after next run"),
            ("t_total_s", "run [s]"), ("t_write_s", "write [s]")]
    print(f"kill -9 over an earlier output, seed {args.seed}; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print("| " + " | ".join(label for _k, label in cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k, _l in cols) + " |")


if __name__ == "__main__":
    main()
