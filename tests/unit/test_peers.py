"""gtsam's legged estimators as peers (``gtsam-inekf``, ``gtsam-fls``): they run on our inputs and move with
the robot (with two feet and the full-contact initialiser off)."""
import numpy as np
import pytest
from conftest import truth_inputs

from serow_lcd.errors import ConfigError
from serow_lcd.estimation.base import get_estimator, prepare_inputs
from serow_lcd.estimation.peers import GtsamFixedLagSmoother, GtsamInvariantEKF
from serow_lcd.estimation.synthetic import synthetic_log

gtsam = pytest.importorskip("gtsam")


@pytest.fixture(scope="module")
def step(robot):
    log = synthetic_log(robot, "step", duration_s=2.0, seed=2)
    return log, truth_inputs(robot, log)


@pytest.mark.parametrize("name", ["gtsam-inekf", "gtsam-fls"])
def test_peer_runs_and_moves(robot, step, name):
    log, inp = step
    cls = get_estimator(name)
    assert cls is {"gtsam-inekf": GtsamInvariantEKF, "gtsam-fls": GtsamFixedLagSmoother}[name]
    traj = cls(robot).run(inp)
    gt = log.ground_truth
    i = np.searchsorted(gt.t_ns, traj.t_ns)
    moved_gt = gt.p_wb[i[-1]] - gt.p_wb[i[0]]
    moved = traj.p_wb[-1] - traj.p_wb[0]
    assert np.linalg.norm(moved_gt) > 0.01
    assert np.linalg.norm(moved - moved_gt) < 0.25 * np.linalg.norm(moved_gt)
    e = traj.p_wb - gt.p_wb[i]
    assert np.sqrt((e ** 2).mean()) < 5e-3
    # both feet touch down at the start, the stepping foot once more after its swing
    assert traj.info["touchdowns"] == 3
    if name == "gtsam-inekf":
        assert len(traj) == len(inp.t_kin_ns)  # a contact update at every joint sample
        assert traj.cov_diag.shape[1] == 9 and np.all(traj.cov_diag > 0)
    else:
        assert abs(len(traj) - 101) <= 1  # updates at 50 Hz
        assert traj.cov_diag.shape[1] == 0  # gtsam exposes no covariance for it


def test_peer_contact_gating_matters(robot, step):
    # the stepping foot claimed in contact throughout its swing: the estimate must change (and get worse)
    log, inp = step
    good = GtsamInvariantEKF(robot).run(inp)
    lied = prepare_inputs(log, robot, None)
    bad = GtsamInvariantEKF(robot).run(lied)
    gt = log.ground_truth
    i = np.searchsorted(gt.t_ns, good.t_ns)
    err_good = np.abs(good.p_wb - gt.p_wb[i]).max()
    err_bad = np.abs(bad.p_wb - gt.p_wb[i]).max()
    assert err_bad > 2 * err_good


def test_fls_bad_lag(robot):
    with pytest.raises(ConfigError):
        GtsamFixedLagSmoother(robot, lag_s=-1.0)
