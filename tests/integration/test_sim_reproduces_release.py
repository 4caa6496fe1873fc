"""At the release's 500 Hz control rate the simulator writes the logs of release 63306b6 bit for bit: the faster
recorder and physics loop changed bookkeeping only (the 200 Hz default is the one intended change of physics,
checked by bench/bench_sim.py --before 63306b6)."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

RELEASE = "63306b6"
ROOT = Path(__file__).resolve().parents[2]


def test_a_3_s_walk_at_500_hz_is_bit_identical_to_the_release():
    git = shutil.which("git")
    if git is None or subprocess.run([git, "-C", str(ROOT), "cat-file", "-e", f"{RELEASE}^{{commit}}"],
                                     capture_output=True).returncode:
        pytest.skip(f"needs the repository's history (commit {RELEASE})")
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "bench_sim.py"), "--before", RELEASE, "--identical", "3",
                        "--control-rate", "500"], capture_output=True, text=True, cwd=str(ROOT))
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    n, same = map(int, re.search(r"(\d+) arrays, (\d+) bit-identical", r.stdout).groups())
    assert n == same >= 30, r.stdout
