"""The leg-odometry baseline on short synthetic logs."""
import numpy as np

from serow_lcd.contact import get_source
from serow_lcd.estimation.base import get_estimator, prepare_inputs
from serow_lcd.estimation.legodom import LegOdometry
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.evaluation import evaluate
from serow_lcd.robot import Robot, RobotConfig


def _inputs(robot, log):
    return prepare_inputs(log, robot, get_source("truth", robot).batch(log))


def test_leg_odometry_follows_a_step(robot):
    log = synthetic_log(robot, "step", duration_s=2.5, seed=1)
    assert get_estimator("leg-odometry") is LegOdometry
    traj = LegOdometry(robot).run(_inputs(robot, log))
    m = evaluate(traj, log.ground_truth, reference_name="ground_truth")
    assert m.ate_m["initial"] < 0.003 and max(m.orientation_rmse_deg.values()) < 0.3
    assert traj.info["touchdowns"] == 1 and traj.cov_diag.shape == (len(traj), 0)
    # taking the stepping foot as stable all along drags the base with it
    blind = LegOdometry(robot).run(prepare_inputs(log, robot, None))
    assert evaluate(blind, log.ground_truth).ate_m["initial"] > 5 * m.ate_m["initial"]


def test_point_feet_take_the_orientation_from_the_gyro():
    cfg = RobotConfig.load("talos")
    for f in cfg.feet.values():
        f.contact = "point"
    robot = Robot(cfg)
    log = synthetic_log(robot, "sway", duration_s=2.0, seed=2)
    traj = LegOdometry(robot).run(_inputs(robot, log))
    m = evaluate(traj, log.ground_truth, reference_name="ground_truth")
    assert traj.info["gyro_orientation"] > 0.9 * len(traj)
    assert m.ate_m["initial"] < 0.005 and max(m.orientation_rmse_deg.values()) < 0.5
    assert np.all(np.isfinite(traj.v_wb))
