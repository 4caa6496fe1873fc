"""Does the simulated base IMU integrate to the ground-truth velocity change? (aliasing check)

    python bench/check_sim_imu.py [DURATION_S]      # default 20 s of mixed-friction, seed 1

Over 0.5 s windows, the world-frame specific force plus gravity, summed, against the change of the imu_link
velocity computed from the ground-truth base pose and the encoders through Pinocchio. Prints RMS and mean
per axis in mm/s.
"""
import sys

import numpy as np

from serow_lcd.geometry.frames import GRAVITY_W
from serow_lcd.geometry.so3 import quat_xyzw_to_R
from serow_lcd.robot import Robot
from serow_lcd.sim.api import simulate

res = simulate("mixed-friction", float(sys.argv[1]) if len(sys.argv) > 1 else 20.0, 1, progress=False)
log = res.log
r = Robot("talos")
gt = log.ground_truth
n = len(gt)
idx = r.joint_index(log.joints.names)
qj = np.zeros((n, r.nj))
qj[:, idx] = log.joints.q
R_wi = np.zeros((n, 3, 3))
p_wi = np.zeros((n, 3))
for k in range(n):
    R_bi, p_bi = r.imu_pose(qj[k])
    R_wb = quat_xyzw_to_R(gt.quat_wb[k])
    R_wi[k] = R_wb @ R_bi
    p_wi[k] = gt.p_wb[k] + R_wb @ p_bi
dt = 0.002
v = np.gradient(p_wi, dt, axis=0)
f_w = np.einsum("nij,nj->ni", R_wi, log.base_imu.accel) + GRAVITY_W
W = 250
errs = []
for s in range(10, n - W - 10, W):
    dv_meas = f_w[s:s + W].sum(0) * dt
    dv_true = v[s + W] - v[s]
    errs.append(dv_meas - dv_true)
e = np.array(errs)
print("windows", len(e), "RMS mm/s", np.sqrt((e ** 2).mean(0)) * 1e3, "mean mm/s", e.mean(0) * 1e3)
