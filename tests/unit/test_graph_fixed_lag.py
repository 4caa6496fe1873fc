"""The fixed-lag graph (``--estimator graph-fixed-lag``): online estimates that track the truth, and, with a
lag longer than the log, the same solution as the batch graph at the last keyframe."""
import numpy as np
import pytest
from conftest import truth_inputs

from serow_lcd.errors import ConfigError
from serow_lcd.estimation.graph import BatchGraph, FixedLagGraph
from serow_lcd.estimation.synthetic import synthetic_log

pytest.importorskip("gtsam")


@pytest.fixture(scope="module")
def step_inputs(robot):
    log = synthetic_log(robot, "step", duration_s=2.0, seed=1)
    return log, truth_inputs(robot, log)


def test_fixed_lag_tracks_truth_and_matches_batch(robot, step_inputs):
    log, inp = step_inputs
    gt = log.ground_truth
    online = FixedLagGraph(robot, lag_s=0.5, covariance=False).run(inp)
    i = np.searchsorted(gt.t_ns, online.t_ns)
    e = online.p_wb - gt.p_wb[i]
    assert np.all(np.sqrt((e ** 2).mean(axis=0)) < 3e-3)
    assert online.info["lag_s"] == 0.5
    # lag beyond the log: iSAM2 holds every factor, so its estimate at the last keyframe is the batch optimum
    full = FixedLagGraph(robot, lag_s=10.0, covariance=False).run(inp)
    batch = BatchGraph(robot, covariance=False).run(inp)
    assert np.array_equal(full.t_ns, batch.t_ns)
    assert np.linalg.norm(full.p_wb[-1] - batch.p_wb[-1]) < 2e-4
    assert np.abs(full.v_wb[-1] - batch.v_wb[-1]).max() < 2e-3
    # earlier rows are online (filtered) estimates, not the smoothed ones: close to the batch, not equal
    d = np.linalg.norm(full.p_wb - batch.p_wb, axis=1)
    assert d.max() < 3e-3 and d.max() > 1e-6


def test_fixed_lag_covariance_and_bad_lag(robot, step_inputs):
    _, inp = step_inputs
    short = inp.between(int(inp.t_kin_ns[0]), int(inp.t_kin_ns[0]) + 400_000_000)
    traj = FixedLagGraph(robot, lag_s=0.2).run(short)
    assert traj.cov_diag.shape[1] == 15 and np.all(traj.cov_diag > 0)
    # position variance grows once the first keyframe's prior has left the window
    assert traj.cov_diag[-1, 3] > traj.cov_diag[0, 3]
    with pytest.raises(ConfigError):
        FixedLagGraph(robot, lag_s=0.0).run(short)
