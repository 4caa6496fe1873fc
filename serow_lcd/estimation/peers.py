"""GTSAM's own legged estimators as peers on the same inputs: ``gtsam-inekf`` and ``gtsam-fls``.

* ``gtsam-inekf``: ``gtsam.LeggedInvariantEKF``, the contact-aided invariant EKF on ExtendedPose3 (orientation,
  position, velocity, one foothold per foot), with a fixed IMU bias (the initial guess: gyro bias from
  :func:`~serow_lcd.estimation.base.initial_state`, accel bias zero). Predicted at every IMU sample,
  corrected at every joint sample.
* ``gtsam-fls``: ``gtsam.LeggedFixedLagSmoother``, a BatchFixedLagSmoother over base states created at contact
  updates (``rate_hz``, default 50 Hz, like our graph's keyframes), linked by ImuFactor2 with a single
  shared bias, and one foothold landmark per contact episode; its output is the dead-reckoned state from the
  latest optimised update.

How they are fed (the same for both):

* The estimator's "body" frame is our IMU frame (``body_P_imu`` = identity): its state is the IMU frame's
  pose and velocity in the world, as in our EKF and graph, and the base pose comes through the IMU mount
  (torso joints included) at the output, with ``ekf.base_outputs``.
* Point contacts at the sole centres: each foot's ``bodyPoint`` is the sole frame origin in the IMU frame
  from forward kinematics (:class:`~serow_lcd.estimation.models.LegKinematics`).
* Binary contact from the chosen source: a foot is active when its P(stable) >= 0.5; ``touchdown`` when it
  becomes active. (These estimators take no probabilities: ``--weighting`` does not apply.)
* ``useFullContactInitialization = False`` (the full-contact initialiser needs at least 3 feet: with two it
  never fires and the estimator silently never moves). Initial state from ``initial_state`` as ours.
* Noise: the same IMU densities as ours (:class:`~serow_lcd.estimation.models.NoiseParams`); the foothold
  random walk ``contact_position_rw_m_sqrt_s``; the contact covariance the position block of our kinematic
  covariance at the first joint sample (mean over the feet), held constant (these estimators take one).
"""
from __future__ import annotations

import math
import time

import gtsam
import numpy as np

from ..errors import ConfigError
from ..geometry import so3
from .base import (
    EstimationError,
    Estimator,
    EstimatorInputs,
    InitialState,
    Trajectory,
    initial_state,
    register_estimator,
)
from .models import NB, LegKinematics, NoiseParams, base_outputs, initial_imu_state
from .preintegration import (
    ImuSegments,
    gtsam_error_text,
    preintegration_params,
    select_keyframes,
)

P_ACTIVE = 0.5  # binary contact threshold on P(stable)


class _GtsamLeggedPeer(Estimator):
    """Shared driver of the gtsam legged estimators. Options (keyword arguments): ``noise``,
    ``use_mocap_init``, ``rate_hz`` (contact-update rate; None = every joint sample), ``foothold_init_sigma_m``
    (default 0.5, gtsam's), ``integration_sigma`` (default 1e-4)."""

    default_rate_hz = None

    def __init__(self, robot, weighting: str = "prob", noise: NoiseParams | None = None, use_mocap_init: bool = True,
                 rate_hz: float | None = "default", foothold_init_sigma_m: float = 0.5,
                 integration_sigma: float = 1e-4, **options):
        super().__init__(robot, weighting, **options)
        self.noise = noise or NoiseParams.from_robot(robot)
        self.kin = LegKinematics(robot, self.noise)
        self.feet = list(robot.feet)
        self.use_mocap_init = use_mocap_init
        self.rate_hz = self.default_rate_hz if rate_hz == "default" else rate_hz
        self.foothold_init_sigma = float(foothold_init_sigma_m)
        self.integration_sigma = float(integration_sigma)

    # ----- parameters and state
    def _params(self, b_g: np.ndarray, contact_cov: np.ndarray) -> gtsam.LeggedEstimatorParams:
        n = self.noise
        prm = gtsam.LeggedEstimatorParams()
        prm.preintegrationParams = preintegration_params(n, self.integration_sigma, combined=False)
        prm.body_P_imu = gtsam.Pose3()
        prm.footholdProcessSigma = n.contact_position_rw_m_sqrt_s
        prm.footholdInitSigma = self.foothold_init_sigma
        prm.contactCovariance = contact_cov
        prm.useRobustContactNoise = False
        prm.imuBias = gtsam.imuBias.ConstantBias(np.zeros(3), np.asarray(b_g, dtype=float))
        prm.biasAccRandomWalkSigma = max(n.accel_bias_rw_m_s3_sqrt_hz, 1e-9)
        prm.biasOmegaRandomWalkSigma = max(n.gyro_bias_rw_rad_s2_sqrt_hz, 1e-9)
        prm.useFullContactInitialization = False
        prm.marginalizeLeavingFoot = True
        return prm

    def _make(self, nav0: gtsam.NavState, footholds0: np.ndarray, base_cov0: np.ndarray, params):
        raise NotImplementedError

    def _gyro_offset(self, b_g: np.ndarray) -> np.ndarray:
        """What to subtract from the gyro readings before feeding (the estimator removes the rest itself)."""
        return np.zeros(3)

    # ----- batch run
    def run(self, inputs: EstimatorInputs, init: InitialState | None = None) -> Trajectory:
        if init is None:
            init = initial_state(inputs, self.robot, use_mocap=self.use_mocap_init)
        rate = self.rate_hz
        if rate is None:
            dt_kin = float(np.median(np.diff(inputs.t_kin_ns))) if len(inputs.t_kin_ns) > 1 else 0.002e9
            rate = 1e9 / dt_kin * 1.001
        kf = select_keyframes(inputs, int(init.t_ns), rate, "binary", self.noise.p_min)
        self.kin.set_encoder_steps(inputs.encoder_step_rad)
        seg = ImuSegments(inputs, kf.t_ns)
        K = len(kf.t_ns)
        frame0 = self.kin.measure(inputs.q_j[kf.kin_idx[0]])
        R_wi, p_wi, v_wi = initial_imu_state(init.R_wb, init.p_wb, init.v_wb, frame0.R_bi, frame0.p_bi,
                                             init.omega_i - init.b_g)
        nav0 = gtsam.NavState(gtsam.Rot3(R_wi), p_wi, v_wi)
        footholds0 = np.stack([p_wi + R_wi @ frame0.feet[f].p_if for f in self.feet], axis=1)
        cov_c = np.mean([frame0.feet[f].Sigma[:3, :3] for f in self.feet], axis=0)
        cov_c = 0.5 * (cov_c + cov_c.T)
        base_cov0 = np.diag([init.sigma_theta_rad ** 2] * 3 + [init.sigma_p_m ** 2] * 3 + [init.sigma_v_m_s ** 2] * 3)
        est = self._make(nav0, footholds0, base_cov0, self._params(init.b_g, cov_c))
        goff = self._gyro_offset(init.b_g)
        p_act = {f: np.asarray(inputs.p_stable[f]) >= P_ACTIVE for f in self.feet}
        active_prev = {f: False for f in self.feet}
        R_wi_l, p_wi_l, v_wi_l, R_bi_l, p_bi_l, P_l = [], [], [], [], [], []
        counters = {"updates": 0, "touchdowns": 0, "contact_measurements": 0}
        wall = time.perf_counter()
        for k in range(K):
            if k > 0:
                a, b = seg.start[k - 1], seg.stop[k - 1]
                for j in range(a, b):
                    est.predict(seg.omega[j] - goff, seg.accel[j], seg.dt[j])
            ik = kf.kin_idx[k]
            fr = self.kin.measure(inputs.q_j[ik])
            contacts = []
            for i, f in enumerate(self.feet):
                on = bool(p_act[f][ik])
                if on:
                    c = gtsam.ContactMeasurement()
                    c.foot = i
                    c.bodyPoint = fr.feet[f].p_if
                    c.touchdown = not active_prev[f]
                    counters["touchdowns"] += int(c.touchdown)
                    contacts.append(c)
                active_prev[f] = on
            try:
                est.processContacts(contacts)
            except RuntimeError as e:
                raise EstimationError(f"{self.name}: gtsam failed at t = {int(kf.t_ns[k])} ns (update {k}): "
                                      f"{gtsam_error_text(e)}") from None
            counters["updates"] += 1
            counters["contact_measurements"] += len(contacts)
            e = est.estimate()
            R = e.rotation().matrix()
            R_wi_l.append(R)
            p_wi_l.append(np.asarray(e.x(0), dtype=float))
            v_wi_l.append(np.asarray(e.x(1), dtype=float))
            R_bi_l.append(fr.R_bi)
            p_bi_l.append(fr.p_bi)
            P_l.append(self._p15(est, R))
        wall = time.perf_counter() - wall
        bias = est.estimateBias()
        bg = np.asarray(bias.gyroscope(), dtype=float) + goff
        ba = np.asarray(bias.accelerometer(), dtype=float)
        R_wi, p_wi, v_wi = np.array(R_wi_l), np.array(p_wi_l), np.array(v_wi_l)
        R_bi, p_bi = np.array(R_bi_l), np.array(p_bi_l)
        omega_i = seg.omega_at_kf[:K] - bg
        p_ib = -np.einsum("nji,nj->ni", R_bi, p_bi)
        t_s = (kf.t_ns - kf.t_ns[0]) * 1e-9
        p_ib_dot = np.zeros((K, 3))
        p_ib_dot[1:] = np.diff(p_ib, axis=0) / np.diff(t_s)[:, None]
        has_cov = P_l[0] is not None
        P15 = np.array([p if p is not None else np.zeros((NB, NB)) for p in P_l])
        R_wb, p_wb, v_wb, cov = base_outputs(R_wi, p_wi, v_wi, omega_i, R_bi, p_bi, p_ib_dot, P15)
        cov = cov[:, :9] if has_cov else np.zeros((K, 0))
        if not (np.all(np.isfinite(p_wb)) and np.all(np.isfinite(R_wb))):
            raise EstimationError(f"{self.name}: the gtsam estimator diverged (non-finite state)")
        traj = Trajectory(t_ns=kf.t_ns, p_wb=p_wb, quat_wb=so3.Rs_to_quats_xyzw(R_wb), v_wb=v_wb, cov_diag=cov,
                          b_g=np.tile(bg, (K, 1)), b_a=np.tile(ba, (K, 1)),
                          info=dict(counters, init=init.source, contact_source=inputs.contact_source,
                                    contact="binary p >= 0.5 (weighting does not apply)",
                                    update_rate_hz=float(rate), wall_s=wall))
        traj.check_finite()
        return traj

    def _p15(self, est, R_wi: np.ndarray):
        return None


@register_estimator("gtsam-inekf")
class GtsamInvariantEKF(_GtsamLeggedPeer):
    """gtsam's ``LeggedInvariantEKF`` (see the module docstring); contact updates at every joint sample."""

    name = "gtsam-inekf"
    default_rate_hz = None

    def _make(self, nav0, footholds0, base_cov0, params):
        nf = footholds0.shape[1]
        P0 = np.zeros((9 + 3 * nf, 9 + 3 * nf))
        P0[:9, :9] = base_cov0
        P0[9:, 9:] = np.eye(3 * nf) * self.foothold_init_sigma ** 2
        return gtsam.LeggedInvariantEKF(nav0, footholds0, P0, params, list(self.feet))

    def _p15(self, est, R_wi):
        # ExtendedPose3 tangent [theta, R^T dp, R^T dv, feet...] (right perturbation): to the EKF's ordering
        C = np.asarray(est.covariance(), dtype=float)[:9, :9]
        T = np.eye(9)
        T[3:6, 3:6] = R_wi
        T[6:9, 6:9] = R_wi
        P = np.zeros((NB, NB))
        P[:9, :9] = T @ C @ T.T
        return P


@register_estimator("gtsam-fls")
class GtsamFixedLagSmoother(_GtsamLeggedPeer):
    """gtsam's ``LeggedFixedLagSmoother`` (see the module docstring); contact updates at ``rate_hz`` (default
    50 Hz), lag ``lag_s`` (default 2 s, as our fixed-lag graph). No covariance is exposed (``cov_diag`` has
    no columns)."""

    name = "gtsam-fls"
    default_rate_hz = 50.0

    def __init__(self, robot, weighting: str = "prob", lag_s: float = 2.0, **options):
        super().__init__(robot, weighting, **options)
        if not (lag_s > 0 and math.isfinite(lag_s)):
            raise ConfigError(f"gtsam-fls: lag must be a positive number of seconds, got {lag_s}")
        self.lag_s = float(lag_s)

    def _make(self, nav0, footholds0, base_cov0, params):
        return gtsam.LeggedFixedLagSmoother(nav0, footholds0, base_cov0, params, self.lag_s, list(self.feet))

    def _gyro_offset(self, b_g):
        # its single bias variable has a tight prior at zero: remove the initial gyro-bias guess beforehand
        return np.asarray(b_g, dtype=float)
