"""Every CLI output on the bundled log, this checkout against an earlier revision, file by file.

    python bench/output_diff.py --before REV [--log data/talos_mixed_friction_20s.bag] [--keep DIR]

Checks out REV into a temporary git worktree, runs the same commands with each version of the package (the
earlier one through PYTHONPATH, in a fresh process per command), and compares every file they write: identical,
or the largest numeric difference (text files compared number by number, JSON key by key; PNG and bag files by
bytes). Prints a Markdown table; a difference is a row to explain, not a failure.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# (name, arguments after `serow-lcd`); {log} and {out} are filled in
COMMANDS = [
    ("info", ["info", "{log}", "--json"]),
    ("run-ekf", ["run", "{log}", "--out", "{out}"]),
    ("run-ekf-schmitt", ["run", "{log}", "--contact", "schmitt", "--out", "{out}"]),
    ("run-graph", ["run", "{log}", "--estimator", "graph", "--out", "{out}"]),
    ("run-gtsam-inekf", ["run", "{log}", "--estimator", "gtsam-inekf", "--out", "{out}"]),
    ("export-lcd", ["export-lcd", "{log}", "--out", "{out}"]),
    ("contact-eval", ["contact-eval", "--model", "lcd-atlas", "--data", str(ROOT / "data" / "lcd" / "NAO_05ground.csv"),
                      "--json"]),
]
_NUM = re.compile(r"-?\d+\.?\d*(?:[eE][-+]?\d+)?")
# what differs run by run on the same code: wall-clock timings
_TIMING_KEYS = re.compile(r"timings_s|realtime_factor|wall_s|elapsed|rtf")
_TIMING_LINE = re.compile(r"real-time factor|real time|realtime|wall")


def _run(pythonpath: Path, args: list, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(pythonpath), MPLBACKEND="Agg")
    # cwd: the output folder, so that `python -m` finds the package through PYTHONPATH, not the current folder
    r = subprocess.run([sys.executable, "-m", "serow_lcd", *args], capture_output=True, text=True, env=env, cwd=out)
    # the terminal output, without machine paths and timings that differ run by run
    text = r.stdout.replace(str(out), "OUT").replace(str(ROOT), "ROOT") + (f"\n[exit {r.returncode}] " + r.stderr[-300:]
                                                                           if r.returncode else "")
    text = "\n".join(line for line in text.splitlines() if not _TIMING_LINE.search(line))
    (out / "stdout.txt").write_text(text)


def _numbers(text: str) -> list:
    return [float(x) for x in _NUM.findall(text)]


def _compare(a: Path, b: Path) -> str:
    if not a.exists() or not b.exists():
        return "only before" if a.exists() else "only after"
    ba, bb = a.read_bytes(), b.read_bytes()
    if ba == bb:
        return "identical"
    if a.suffix in (".bag", ".png", ".npz", ".pdf", ".svg"):
        return f"bytes differ ({len(ba)} / {len(bb)} bytes)"
    try:
        ta, tb = ba.decode(), bb.decode()
    except UnicodeDecodeError:
        return "bytes differ"
    if a.suffix == ".json":
        try:
            fa, fb = _flat(json.loads(ta)), _flat(json.loads(tb))
        except json.JSONDecodeError:
            fa = fb = None
        if fa is not None:
            fa = {k: v for k, v in fa.items() if not _TIMING_KEYS.search(k)}
            fb = {k: v for k, v in fb.items() if not _TIMING_KEYS.search(k)}
            if set(fa) != set(fb):
                return f"keys differ: -{sorted(set(fa) - set(fb))[:4]} +{sorted(set(fb) - set(fa))[:4]}"
            if fa == fb:
                return "identical but for timings"
            ta, tb = json.dumps(fa, sort_keys=True), json.dumps(fb, sort_keys=True)
    na, nb = _numbers(ta), _numbers(tb)
    if len(na) != len(nb):
        return f"text differs ({len(na)} / {len(nb)} numbers)"
    d = max((abs(x - y) for x, y in zip(na, nb)), default=0.0)
    return f"numbers differ, max |diff| {d:.3g}" if d > 0 else "same numbers, text differs"


def _flat(x, pre="") -> dict:
    if isinstance(x, dict):
        out = {}
        for k, v in x.items():
            out.update(_flat(v, f"{pre}{k}."))
        return out
    return {pre.rstrip("."): x}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", required=True, help="the earlier git revision")
    ap.add_argument("--log", default=str(ROOT / "data" / "talos_mixed_friction_20s.bag"))
    ap.add_argument("--keep", default=None, help="keep the outputs in this folder")
    args = ap.parse_args(argv)
    work = Path(args.keep or tempfile.mkdtemp(prefix="serow-lcd-diff-"))
    tree = work / "before-tree"
    if not tree.exists():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), args.before], check=True,
                       capture_output=True)
    rows = []
    try:
        for name, cmd in COMMANDS:
            outs = {}
            for side, pp in (("before", tree), ("after", ROOT)):
                out = work / side / name
                _run(pp, [c.format(log=args.log, out=out) for c in cmd], out)
                outs[side] = out
            files = sorted({p.relative_to(outs[s]) for s in outs for p in outs[s].rglob("*") if p.is_file()})
            for f in files:
                rows.append((name, str(f), _compare(outs["before"] / f, outs["after"] / f)))
    finally:
        if args.keep is None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    print(f"outputs of `serow-lcd` on {Path(args.log).name}: {args.before} (before) against this checkout (after)\n")
    print("| command | file | comparison |\n|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
