"""kill -9 of ``serow-lcd run`` at random points, over an earlier output, never leaves a mixed output folder
or stray files (a few tries of ``bench/kill_test.py``, which holds the procedure; more tries and simulate
there)."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_killed_runs_leave_the_old_output_or_the_new(bundled_log, tmp_path):
    from serow_lcd.io import write_log

    t0 = bundled_log.time_span_ns()[0] + 4_000_000_000
    log = write_log(bundled_log.between(t0, t0 + 1_500_000_000), tmp_path / "crop.bag")
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "kill_test.py"), "--tries", "3", "--commands", "run",
                        "--log", str(log), "--seed", "3", "--json"], capture_output=True, text=True, timeout=900,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), check=False)
    assert r.returncode == 0, r.stderr
    (row,) = json.loads(r.stdout.strip().splitlines()[-1])["rows"]
    assert row["tries"] == 3 and row["killed"] >= 1, row
    assert row["mixed"] == 0 and row["old"] + row["new"] == 3, row
    assert row["stray"] == 0 and row["left"] == 0 and row["final_complete"], row
