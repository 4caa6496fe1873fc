"""Same seed, same content; another seed, another log."""
import pytest

from serow_lcd.errors import ConfigError
from serow_lcd.sim.api import simulate


def _simulate_in_fresh_process(tmp_path, seed, name):
    # each `serow-lcd simulate` is its own process; placo's solver is reproducible per process but not across
    # repeated runs inside one process (1e-15 differences in its initial state), so compare fresh processes
    import subprocess
    import sys

    out = tmp_path / name
    r = subprocess.run([sys.executable, "-m", "serow_lcd", "simulate", "--scenario", "mixed-friction",
                        "--duration", "1.0", "--seed", str(seed), "--out", str(out), "--no-progress"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    from serow_lcd.io import read_log
    return read_log(out)


def test_same_seed_same_log_other_seed_differs(tmp_path):
    a = _simulate_in_fresh_process(tmp_path, 11, "a.bag")
    b = _simulate_in_fresh_process(tmp_path, 11, "b.bag")
    c = _simulate_in_fresh_process(tmp_path, 12, "c.bag")
    assert a.equals(b)
    assert a.meta["floor"] == b.meta["floor"]
    assert not a.equals(c)


def test_bad_arguments():
    with pytest.raises(ConfigError, match="duration"):
        simulate("flat", -1.0, seed=1, progress=False)
    with pytest.raises(ConfigError, match="seed"):
        simulate("flat", 1.0, seed=-3, progress=False)
    with pytest.raises(ConfigError, match="no such scenario"):
        simulate("moon", 1.0, seed=1, progress=False)
    for rate in (300.0, 0.0, 20.0, "fast"):   # not a divisor of the 1 kHz physics, or below 50 Hz
        with pytest.raises(ConfigError, match="control rate"):
            simulate("flat", 1.0, seed=1, progress=False, control_rate_hz=rate)
