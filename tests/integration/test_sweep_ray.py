"""The Ray back end gives the local back end's table (issue #16): the same spec on both, Ray started on this
machine (loopback only, no dashboard); the EKF bit for bit, the graph within its own run-to-run noise. Skipped
when Ray is not installed (``pip install -e '.[ray]'``)."""
from pathlib import Path

import pytest
import yaml

from serow_lcd.io import read_log, write_log
from serow_lcd.pipeline.engine import make_backend
from serow_lcd.pipeline.sweep import sweep

pytest.importorskip("ray")
BUNDLED = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"
METRICS = ["ate_initial_m", "x_rmse_m", "y_rmse_m", "z_rmse_m", "roll_rmse_deg", "pitch_rmse_deg", "yaw_rmse_deg",
           "ate_se3_m", "rpe_1s_m", "drift_pct", "distance_m"]


def _listening_not_loopback() -> set:
    """(address, port) of the TCP sockets listening on this machine beyond the loopback interface."""
    out = set()
    # 127.0.0.1; ::1 and ::ffff:127.0.0.1 (as /proc/net prints them)
    loopback = {"0100007F", "00000000000000000000000001000000", "0000000000000000FFFF00000100007F"}
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, port = local.split(":")
            if state == "0A" and addr not in loopback:
                out.add((addr, int(port, 16)))
    return out


def test_ray_gives_the_local_table(tmp_path):
    log = read_log(BUNDLED)
    t0, _ = log.time_span_ns()
    write_log(log.between(t0 + int(5e9), t0 + int(7e9)), tmp_path / "walk.bag")
    spec = tmp_path / "both.yaml"
    spec.write_text(yaml.safe_dump({"logs": ["walk.bag"], "estimators": ["ekf", "graph"], "contacts": ["truth"],
                                    "params": {"grid": {"contact_position_rw_m_sqrt_s": [0.002, 0.004]}}}))
    local = sweep(spec, tmp_path / "local", workers=1, progress=False)
    before = _listening_not_loopback()
    backend = make_backend("ray", workers=2)
    try:
        # Ray started here opens no port beyond the loopback interface
        assert _listening_not_loopback() - before == set()
        ray = sweep(spec, tmp_path / "ray", backend=backend, progress=False)
    finally:
        backend.close()
    assert local.n_ran == ray.n_ran == 4 and all(r["status"] == "done" for r in local.rows + ray.rows)
    for a, b in zip(local.rows, ray.rows):
        assert (a["key"], a["estimator"], a["setting"]) == (b["key"], b["estimator"], b["setting"])
        if a["estimator"] == "ekf":  # deterministic: bit for bit
            assert [a[k] for k in METRICS] == [b[k] for k in METRICS]
            for name in ("trajectory.tum", "covariance.csv"):
                assert (Path(a["dir"]) / name).read_bytes() == (Path(b["dir"]) / name).read_bytes()
        else:  # GTSAM's smoother varies in the last bits from run to run, in one process too
            assert [a[k] for k in METRICS] == pytest.approx([b[k] for k in METRICS], rel=1e-9, abs=1e-15)
    assert (tmp_path / "ray" / "sweep.parquet").is_file()
