"""Factor-graph back ends: preintegrated IMU between keyframes, leg kinematics and probability-weighted contacts.

Variables (gtsam keys), per keyframe k (keyframes at joint stamps, ``rate_hz`` apart, default 50 Hz):

* ``x_k`` Pose3: the IMU frame in the world (``R_wi``, ``p_wi``), as in the EKF (the strapdown equations hold
  in the IMU frame; the base pose comes through the IMU mount from the robot model, torso joints included).
* ``v_k`` (3,) m/s: the IMU frame's velocity in the world; ``b_k`` ConstantBias (accel m/s^2, gyro rad/s).
* per foot, ``<c>_k`` Pose3: the sole's pose in the world (``c`` = f, g, h, ... by the foot's index in the robot
  config). Flat feet use the whole pose; for point feet only the position of the contact factor binds.

Factors:

* ``CombinedImuFactor(x_k, v_k, x_k+1, v_k+1, b_k, b_k+1)``: the base IMU preintegrated between keyframes
  (readings interpolated to each sub-interval's middle, as the EKF does), with bias random walk. IMU noise
  densities from :class:`~serow_lcd.estimation.models.NoiseParams` (the same as the EKF).
* kinematic factor ``BetweenFactorPose3(x_k, foot_k, T_if)``: the sole pose in the IMU frame from forward
  kinematics of the joint encoders at the keyframe (:class:`~serow_lcd.estimation.models.LegKinematics`), its
  covariance the encoder noise through the leg (and torso) Jacobian plus the model floor, converted from the
  models' ``[p_if; theta_if]`` ordering to gtsam's Pose3 tangent ``[theta; R_if^T dp]``.
* contact factor ``BetweenFactorPose3(foot_k, foot_k+1, identity)``: the sole does not move between keyframes,
  up to the contact random walk ``Q_contact_stable dt`` divided by the foot's weight
  ``w`` the harmonic mean over the interval's joint samples of ``contact_scale(p)`` (the EKF's formula,
  information proportional to P(stable), and its random walk summed over the interval); an interval whose
  every sample sits at the weight floor (p ~ 0: lifted or sliding) gets no contact factor, so the foot's old
  pose stops pulling on it (a chain of weak factors across a swing would act as a spring dragging the base
  back at every step; cutting it is the graph form of the EKF's re-anchoring at touchdown), wrapped in a robust
  kernel (Huber by default, or Cauchy, or none) so that a slip
  the contact source misses (p stays high) is down-weighted instead of dragging the base.
* priors on ``x_0``, ``v_0``, ``b_0`` from :func:`~serow_lcd.estimation.base.initial_state` (the EKF's
  initial standard deviations and bias guesses).

Back ends:

* ``graph-fixed-lag`` (:class:`FixedLagGraph`): ``gtsam.IncrementalFixedLagSmoother`` (iSAM2 with QR, lag 2 s
  by default, keys leaving in 1 s chunks, relinearisation checked every 10 updates). One update per keyframe, using only the data up to it; the
  trajectory row of keyframe k is the *online* estimate right after that update (not the later, smoothed
  value).
* ``graph`` (:class:`BatchGraph`): the same factors over the whole log, optimised together by
  Levenberg-Marquardt with the keys eliminated in time order, initialised from a fixed-lag pass updated every
  5 keyframes (a 60 s walk is far beyond what dead reckoning can initialise). The best offline estimate.

Degraded inputs (:mod:`serow_lcd.estimation.degraded`, option ``faults``): a keyframe interval with a blind
part (base IMU silent) is preintegrated with the constant-velocity readings and loose densities, one with
saturated samples with raised ones; an interval across a joint gap has no contact factor; while the IMU is
silent and no foot is trusted, the lowest sole is taken as the stance foot.

Both output one row per keyframe: the base pose through the IMU mount at that keyframe, the base velocity
with the lever-arm terms (``ekf.base_outputs``, shared with the EKF), the biases, and the covariance
diagonal from the per-key marginals (cross-covariances between keys are not carried into the base
conversion; see docs/estimation-graph.md).
"""
from __future__ import annotations

import dataclasses
import math
import time
import warnings

import gtsam
import numpy as np

from ..errors import ConfigError, SerowWarning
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
from .degraded import FaultParams, blind_readings, saturated_samples, support_foot
from .models import (
    NB,
    LegKinematics,
    NoiseParams,
    base_outputs,
    contact_random_walk_var,
    initial_imu_state,
)
from .preintegration import (
    ImuSegments,
    gtsam_error_text,
    preintegration_params,
    select_keyframes,
)

ROBUST_KERNELS = ("huber", "cauchy", "none")
# default thresholds of the kernels, in whitened units (the usual 95 %-efficiency constants)
DEFAULT_ROBUST_K = {"huber": 1.345, "cauchy": 2.3849, "none": 0.0}
FOOT_KEY_CHARS = "fghjklmnopqrstuw"  # one symbol character per foot (x, v, b are the base keys)


def X(k: int) -> int:
    return gtsam.symbol("x", k)


def V(k: int) -> int:
    return gtsam.symbol("v", k)


def B(k: int) -> int:
    return gtsam.symbol("b", k)


def _pose3(R: np.ndarray, p: np.ndarray) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(np.asarray(R, dtype=float)), np.asarray(p, dtype=float))


def kinematic_covariance_gtsam(Sigma_model: np.ndarray, R_if: np.ndarray) -> np.ndarray:
    """A foot's kinematic covariance in gtsam's Pose3 tangent ``[theta (3); R_if^T dp (3)]`` from the models'
    ``[dp_if (3); theta_if (3)]`` (both with theta a right perturbation of R_if): ``A Sigma A^T`` with
    ``A = [[0, I], [R_if^T, 0]]``. Broadcasts over leading axes (``Sigma_model`` (..., 6, 6), ``R_if`` (..., 3, 3))."""
    R_fi = np.swapaxes(R_if, -1, -2)
    S = np.empty(np.broadcast_shapes(Sigma_model.shape, R_if.shape[:-2] + (6, 6)))
    S[..., 0:3, 0:3] = Sigma_model[..., 3:6, 3:6]
    S[..., 0:3, 3:6] = Sigma_model[..., 3:6, 0:3] @ R_if
    S[..., 3:6, 0:3] = R_fi @ Sigma_model[..., 0:3, 3:6]
    S[..., 3:6, 3:6] = R_fi @ Sigma_model[..., 0:3, 0:3] @ R_if
    return 0.5 * (S + np.swapaxes(S, -1, -2))


class _GraphModel:
    """Builds the factors and initial values of the contact graph for one log (shared by both back ends)."""

    def __init__(self, robot, weighting: str, noise: NoiseParams, rate_hz: float, robust: str, robust_k,
                 sigma_bg0: float, sigma_ba0: float, integration_sigma: float = 1e-4, faults=None):
        if robust not in ROBUST_KERNELS:
            raise ConfigError(f"unknown robust kernel '{robust}' (known: {', '.join(ROBUST_KERNELS)})")
        self.robot = robot
        self.weighting = weighting
        self.noise = noise
        self.kin = LegKinematics(robot, noise)
        self.feet = list(robot.feet)
        if len(self.feet) > len(FOOT_KEY_CHARS):
            raise ConfigError(f"graph: at most {len(FOOT_KEY_CHARS)} feet supported")
        self.fchar = {f: FOOT_KEY_CHARS[i] for i, f in enumerate(self.feet)}
        self.flat = dict(self.kin.flat)
        self.rate_hz = float(rate_hz)
        self.robust = robust
        self.robust_k = float(DEFAULT_ROBUST_K[robust] if robust_k is None else robust_k)
        if robust != "none" and not self.robust_k > 0:
            raise ConfigError(f"graph: robust kernel threshold must be positive, got {robust_k}")
        self.sigma_bg0, self.sigma_ba0 = sigma_bg0, sigma_ba0
        self._m_estimator = None if robust == "none" else (  # one kernel object shared by the contact factors
            gtsam.noiseModel.mEstimator.Huber.Create(self.robust_k) if robust == "huber"
            else gtsam.noiseModel.mEstimator.Cauchy.Create(self.robust_k))
        # an interval whose every joint sample is at the weight floor (p ~ 0: the foot is lifted or sliding)
        # gets no contact factor: the foot's previous pose then no longer pulls on it (the EKF's re-anchoring)
        self.cut_below = 1.05 * noise.p_min
        self.interval_weight = "harmonic"
        self.integration_sigma = integration_sigma
        self.pim_params = preintegration_params(noise, integration_sigma, combined=True)
        self.faults = FaultParams.make(faults)
        self._degraded_params = {}

    def F(self, foot: str, k: int) -> int:
        return gtsam.symbol(self.fchar[foot], k)

    # ----- per-log preparation
    def prepare(self, inputs: EstimatorInputs, init: InitialState):
        self.inputs = inputs
        self.init = init
        self.kin.set_encoder_steps(inputs.encoder_step_rad)
        self.kf = select_keyframes(inputs, int(init.t_ns), self.rate_hz, self.weighting, self.noise.p_min,
                                   self.interval_weight)
        fp = self.faults
        self.saturation = None
        if fp.saturation:
            cfg = self.robot.config
            self.saturation = saturated_samples(inputs.imu, cfg.accel_range_m_s2, cfg.gyro_range_rad_s,
                                                fp.min_repeats)
        gap_ns = int(fp.imu_gap_s * 1e9) if fp.imu_gap_s is not None else 0
        self.seg = ImuSegments(inputs, self.kf.t_ns, gap_ns, self.saturation)
        self.t_s = (self.kf.t_ns - self.kf.t_ns[0]).astype(np.float64) * 1e-9
        self.frames = [None] * len(self.kf.t_ns)
        self._kin_arrays()
        # keyframe intervals across a joint gap: no contact factor (the returning kinematics are a new anchor)
        self.kin_gap = np.zeros(len(self.kf.t_ns), dtype=bool)
        if fp.kin_gap_s is not None:
            gap_after = np.concatenate([[0], np.cumsum(np.diff(inputs.t_kin_ns) > fp.kin_gap_s * 1e9)])
            self.kin_gap[1:] = gap_after[self.kf.kin_idx[1:]] > gap_after[self.kf.kin_idx[:-1]]
        self._support = None
        self.degraded_counts = {"imu_blind_intervals": 0, "imu_saturated_intervals": 0,
                                "kin_gap_intervals": int(np.count_nonzero(self.kin_gap)),
                                "imu_saturated": self.saturation.count if self.saturation is not None else 0}

    def _kin_arrays(self) -> None:
        """Every keyframe's kinematic measurements as arrays, computed before the factors are built (numpy over
        all keyframes instead of per factor): ``kin_R_if`` (K, n_feet, 3, 3), ``kin_p_if`` (K, n_feet, 3) m,
        and ``kin_sqrt_info`` (K, n_feet, 6, 6) the upper-triangular square-root information ``R`` of the
        covariance in gtsam's Pose3 tangent (:func:`kinematic_covariance_gtsam`; ``R^T R = cov^-1``, the factor
        gtsam's ``Gaussian.Covariance`` computes)."""
        K, nf = len(self.kf.t_ns), len(self.feet)
        P = np.stack([self.frame(k).packed_feet(self.feet) for k in range(K)]).reshape(K, nf, 48)
        self.kin_p_if = np.ascontiguousarray(P[..., 0:3])
        self.kin_R_if = np.ascontiguousarray(P[..., 3:12]).reshape(K, nf, 3, 3)
        cov = kinematic_covariance_gtsam(P[..., 12:48].reshape(K, nf, 6, 6), self.kin_R_if)
        try:
            L = np.linalg.cholesky(np.linalg.inv(cov))
        except np.linalg.LinAlgError:
            raise EstimationError("graph: a kinematic covariance is not positive definite (check the robot "
                                  "config's encoder and kinematic noise)") from None
        self.kin_sqrt_info = np.ascontiguousarray(np.swapaxes(L, -1, -2))

    def T_if(self, k: int, i: int) -> gtsam.Pose3:
        """The kinematic measurement of foot ``i`` (index in ``feet``) at keyframe ``k``: the sole in the IMU frame."""
        return _pose3(self.kin_R_if[k, i], self.kin_p_if[k, i])

    def frame(self, k: int):
        fr = self.frames[k]
        if fr is None:
            fr = self.kin.measure(self.inputs.q_j[self.kf.kin_idx[k]])
            self.frames[k] = fr
        return fr

    def _contact_noise(self, dt: float, w: float, flat: bool):
        var_p, var_r = contact_random_walk_var(self.noise, dt, w)
        s_p = math.sqrt(var_p)
        # point feet: the sole may rotate freely about its contact point
        s_r = math.sqrt(var_r) if flat else 1e2
        base = gtsam.noiseModel.Diagonal.Sigmas(np.array([s_r, s_r, s_r, s_p, s_p, s_p]))
        if self.robust == "none":
            return base
        return gtsam.noiseModel.Robust.Create(self._m_estimator, base)

    # ----- factors
    def initial_factors(self):
        """Priors on the first keyframe and its kinematic factors; with its initial values."""
        init, fr = self.init, self.frame(0)
        R_wi, p_wi, v_wi = initial_imu_state(init.R_wb, init.p_wb, init.v_wb, fr.R_bi, fr.p_bi,
                                             init.omega_i - init.b_g)
        bias = gtsam.imuBias.ConstantBias(np.zeros(3), np.asarray(init.b_g, dtype=float))
        g = gtsam.NonlinearFactorGraph()
        vals = gtsam.Values()
        x0 = _pose3(R_wi, p_wi)
        g.add(gtsam.PriorFactorPose3(X(0), x0, gtsam.noiseModel.Diagonal.Sigmas(
            np.array([init.sigma_theta_rad] * 3 + [init.sigma_p_m] * 3))))
        g.add(gtsam.PriorFactorVector(V(0), v_wi, gtsam.noiseModel.Isotropic.Sigma(3, init.sigma_v_m_s)))
        g.add(gtsam.PriorFactorConstantBias(B(0), bias, gtsam.noiseModel.Diagonal.Sigmas(
            np.array([self.sigma_ba0] * 3 + [self.sigma_bg0] * 3))))
        vals.insert(X(0), x0)
        vals.insert(V(0), v_wi)
        vals.insert(B(0), bias)
        self._kin_factors(g, vals, 0, x0)
        return g, vals, gtsam.NavState(x0, v_wi), bias

    def _kin_factors(self, g, vals, k: int, x_k: gtsam.Pose3) -> None:
        sqrt_info, x = self.kin_sqrt_info[k], X(k)
        for i, f in enumerate(self.feet):
            T_if, key = self.T_if(k, i), self.F(f, k)
            g.add(gtsam.BetweenFactorPose3(x, key, T_if, gtsam.noiseModel.Gaussian.SqrtInformation(sqrt_info[i],
                                                                                                  False)))
            if vals is not None:
                vals.insert(key, pose3=x_k.compose(T_if))

    def step_factors(self, k: int, nav_prev: gtsam.NavState, bias_prev):
        """The factors joining keyframe k-1 to k (IMU, contacts) and keyframe k's kinematics; initial values of
        keyframe k predicted from ``nav_prev``/``bias_prev`` (the previous keyframe's current estimate)."""
        params, blind = self._interval_params(k)
        reading = None
        if blind:  # the constant-velocity readings over the IMU's silence, with loose noise (degraded.py)
            reading = blind_readings(nav_prev.pose().rotation().matrix(), bias_prev.gyroscope(),
                                     bias_prev.accelerometer())
        pim = gtsam.PreintegratedCombinedMeasurements(params, bias_prev)
        self.seg.integrate(pim, k, reading)
        g = gtsam.NonlinearFactorGraph()
        g.add(gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), B(k), pim))
        dt = self.t_s[k] - self.t_s[k - 1]
        weights = {f: float(self.kf.weight[f][k]) for f in self.feet}
        fp = self.faults
        if blind and fp.blind_support_weight and max(weights.values()) < 0.5:
            # no IMU and no trusted foot: the robot is carried by its stance foot (walking has no flight phase)
            f = self._support = support_foot(nav_prev.pose().rotation().matrix(), self.frame(k), self._support,
                                             fp.blind_support_switch_m)
            weights[f] = max(weights[f], fp.blind_support_weight)
        else:
            self._support = None
        for f in self.feet:
            w = weights[f]
            if w < self.cut_below or self.kin_gap[k]:
                continue
            g.add(gtsam.BetweenFactorPose3(self.F(f, k - 1), self.F(f, k), gtsam.Pose3(),
                                           self._contact_noise(dt, w, self.flat[f])))
        pred = pim.predict(nav_prev, bias_prev)
        vals = gtsam.Values()
        x_k = pred.pose()
        # the values by keyword: gtsam's Python binding of Values.insert then skips the overloads of other
        # types at once instead of trying to convert (2-3 times faster, the bias's overload is the 44th of 46)
        vals.insert(X(k), pose3=x_k)
        vals.insert(V(k), pred.velocity())
        vals.insert(B(k), constant_bias=bias_prev)
        self._kin_factors(g, vals, k, x_k)
        return g, vals

    def _interval_params(self, k: int):
        """The preintegration parameters of the interval ending at keyframe k, and whether it has a blind
        part: the defaults, or white-noise densities raised by the blind model's densities over its blind time
        and by a held error of the clipping level over each saturated segment (degraded.py), spread over the
        interval (the preintegrated covariance of the interval then matches)."""
        blind_s, sat_a, sat_g, T = self.seg.degraded(k)
        if not (blind_s > 0 or sat_a > 0 or sat_g > 0) or T <= 0:
            return self.pim_params, False
        fp, nz, sat = self.faults, self.noise, self.saturation
        qa = fp.blind_accel_m_s2_sqrt_hz ** 2 * blind_s
        qg = fp.blind_gyro_rad_s_sqrt_hz ** 2 * blind_s
        if sat is not None:
            qa += (fp.saturation_ratio * sat.accel_level_m_s2) ** 2 * sat_a
            qg += (fp.saturation_ratio * sat.gyro_level_rad_s) ** 2 * sat_g
        qa = nz.accel_noise_m_s2_sqrt_hz ** 2 + qa / T
        qg = nz.gyro_noise_rad_s_sqrt_hz ** 2 + qg / T
        self.degraded_counts["imu_blind_intervals" if blind_s > 0 else "imu_saturated_intervals"] += 1
        key = (qa, qg)
        if key not in self._degraded_params:
            noisy = dataclasses.replace(nz, accel_noise_m_s2_sqrt_hz=math.sqrt(qa), gyro_noise_rad_s_sqrt_hz=math.sqrt(qg))
            self._degraded_params[key] = preintegration_params(noisy, self.integration_sigma, combined=True)
        return self._degraded_params[key], blind_s > 0

    def keys_of(self, k: int) -> list:
        return [X(k), V(k), B(k)] + [self.F(f, k) for f in self.feet]

    def chronological_ordering(self, K: int) -> gtsam.Ordering:
        """The elimination ordering of keyframes 0..K-1's keys in time order. The graph is a chain in time
        (every factor joins one keyframe or two consecutive ones), so this ordering has no fill beyond the
        band of two keyframes: one LM step costs about 2/3 of one with COLAMD's ordering, and LM takes half the
        iterations from the same seed (6 against 3 on a 60 s walk)."""
        order = gtsam.Ordering()
        for k in range(K):
            for key in self.keys_of(k):
                order.push_back(key)
        return order

    # ----- outputs
    def trajectory(self, poses, vels, biases, covs, info: dict) -> Trajectory:
        """Base trajectory from per-keyframe IMU states (lists of Pose3, (3,), ConstantBias, (15,15) or None)."""
        K = len(poses)
        R_wi = np.array([p.rotation().matrix() for p in poses])
        p_wi = np.array([p.translation() for p in poses])
        v_wi = np.array(vels, dtype=float).reshape(K, 3)
        ba = np.array([b.accelerometer() for b in biases]).reshape(K, 3)
        bg = np.array([b.gyroscope() for b in biases]).reshape(K, 3)
        R_bi = np.array([self.frame(k).R_bi for k in range(K)])
        p_bi = np.array([self.frame(k).p_bi for k in range(K)])
        omega_i = self.seg.omega_at_kf[:K] - bg
        p_ib = -np.einsum("nji,nj->ni", R_bi, p_bi)
        p_ib_dot = np.zeros((K, 3))
        if K > 1:
            p_ib_dot[1:] = np.diff(p_ib, axis=0) / np.diff(self.t_s[:K])[:, None]
        P15 = np.array([c if c is not None else np.zeros((NB, NB)) for c in covs]).reshape(K, NB, NB)
        R_wb, p_wb, v_wb, cov = base_outputs(R_wi, p_wi, v_wi, omega_i, R_bi, p_bi, p_ib_dot, P15)
        traj = Trajectory(t_ns=self.kf.t_ns[:K], p_wb=p_wb, quat_wb=so3.Rs_to_quats_xyzw(R_wb), v_wb=v_wb,
                          cov_diag=cov, b_g=bg, b_a=ba, info=info)
        traj.check_finite()
        return traj


def _p15(R_wi: np.ndarray, cov_x: np.ndarray, cov_v: np.ndarray, cov_b: np.ndarray) -> np.ndarray:
    """The EKF-ordered 15x15 covariance ``[theta, p_wi (world), v_wi, b_g, b_a]`` from gtsam per-key marginals
    (Pose3 ``[theta, R_wi^T dp]``, velocity, ConstantBias ``[acc, gyro]``); cross-key blocks left zero."""
    P = np.zeros((NB, NB))
    T = np.eye(6)
    T[3:6, 3:6] = R_wi
    P[0:6, 0:6] = T @ cov_x @ T.T
    P[6:9, 6:9] = cov_v
    P[9:12, 9:12] = cov_b[3:6, 3:6]
    P[12:15, 12:15] = cov_b[0:3, 0:3]
    P[9:12, 12:15] = cov_b[3:6, 0:3]
    P[12:15, 9:12] = cov_b[0:3, 3:6]
    return 0.5 * (P + P.T)


def _positive_int(estimator: str, option: str, value) -> int:
    """``value`` if it is a positive integer, else a one-line :class:`ConfigError` naming the option."""
    if not (isinstance(value, int) and value >= 1):
        raise ConfigError(f"{estimator}: {option} must be a positive integer, got {value!r}")
    return value


class _GraphEstimator(Estimator):
    """Options shared by both graph back ends (keyword arguments):

    ``rate_hz`` keyframe rate (default 50), ``robust`` kernel of the contact factors (``huber``, ``cauchy``,
    ``none``; default huber), ``robust_k`` its threshold in whitened units (default 1.345 Huber, 2.385 Cauchy),
    ``factorization`` of iSAM2 (``QR`` default, ``CHOLESKY`` faster but it meets numerically indeterminate
    systems: then the window restarts with QR for a while), ``marginalize_every_s`` (default 1.0: keys leave
    the window in chunks of that length, see :meth:`_stamp`), ``relinearize_threshold`` / ``relinearize_skip``
    (iSAM2, 0.01 / 10: relinearisation is checked every 10th update), ``integration_sigma`` (preintegration, 1e-4),
    ``noise`` a :class:`NoiseParams` (default from the robot config, as the EKF), ``use_mocap_init``,
    ``sigma_bg0_rad_s`` / ``sigma_ba0_m_s2`` the bias prior std (as the EKF), ``covariance`` (default True:
    per-keyframe marginals for ``cov_diag``; False leaves it zero, faster)."""

    def __init__(self, robot, weighting: str = "prob", rate_hz: float = 50.0, robust: str = "huber",
                 robust_k: float | None = None, noise: NoiseParams | None = None, use_mocap_init: bool = True,
                 sigma_bg0_rad_s: float = 0.005, sigma_ba0_m_s2: float = 0.05, covariance: bool = True,
                 relinearize_threshold: float = 0.01, factorization: str = "QR",
                 integration_sigma: float = 1e-4, relinearize_skip: int = 10, marginalize_every_s: float = 1.0,
                 faults=None, **options):
        super().__init__(robot, weighting, **options)
        self.noise = noise or NoiseParams.from_robot(robot)
        self.use_mocap_init = use_mocap_init
        self.covariance = bool(covariance)
        self.relinearize_threshold = float(relinearize_threshold)
        self.relinearize_skip = int(relinearize_skip)
        self.marginalize_every_s = float(marginalize_every_s)
        if not (self.marginalize_every_s >= 0 and math.isfinite(self.marginalize_every_s)):
            raise ConfigError(f"graph: marginalize_every_s must be >= 0, got {marginalize_every_s}")
        if factorization not in ("QR", "CHOLESKY"):
            raise ConfigError(f"graph: factorization must be QR or CHOLESKY, got {factorization!r}")
        self.factorization = factorization
        self.model = _GraphModel(robot, weighting, self.noise, rate_hz, robust, robust_k, sigma_bg0_rad_s,
                                 sigma_ba0_m_s2, integration_sigma=float(integration_sigma), faults=faults)

    def _fixed_lag_pass(self, inputs: EstimatorInputs, init: InitialState, lag_s: float, collect: bool,
                        update_every: int = 1):
        """Run the fixed-lag smoother over every keyframe. Returns the online per-keyframe states (and, when
        ``collect``, the whole factor graph and the online values of every key, to seed the batch).

        ``update_every`` > 1 (the batch's seed): the smoother is updated with the factors of that many keyframes
        at once; a keyframe in between has its IMU prediction from the latest estimate as its state. A failed
        update then raises the ``RuntimeError`` (no restart: the caller runs the pass again with 1)."""
        if not (lag_s > 0 and math.isfinite(lag_s)):
            raise ConfigError(f"graph-fixed-lag: lag must be a positive number of seconds, got {lag_s}")
        m = self.model
        m.prepare(inputs, init)
        K = len(m.kf.t_ns)
        smoother = self._new_smoother(lag_s)
        full = gtsam.NonlinearFactorGraph() if collect else None
        seed = gtsam.Values() if collect else None
        g, vals, nav, bias = m.initial_factors()
        poses, vels, biases, covs = [], [], [], []
        restarts = 0
        back_to_default = None  # keyframe at which to return to the default factorisation after a fallback
        self._factorization_now = self.factorization
        self._update_s = []  # wall time of every smoother update (for the benchmark)
        wall = time.perf_counter()
        pending = None  # (factors, values, stamps) of the keyframes since the last update (update_every > 1)
        for k in range(K):
            if k > 0:
                g, vals = m.step_factors(k, nav, bias)
            stamps = dict.fromkeys(m.keys_of(k), self._stamp(m.t_s[k]))
            if update_every > 1:
                if collect:
                    full.push_back(g)
                if pending is None:
                    pending = (gtsam.NonlinearFactorGraph(), gtsam.Values(), {})
                pending[0].push_back(g)
                pending[1].insert(vals)
                pending[2].update(stamps)
                if k % update_every and k != K - 1:  # no update here: the IMU prediction stands for the state
                    x, v = vals.atPose3(X(k)), np.asarray(vals.atVector(V(k)), dtype=float)
                    nav = gtsam.NavState(x, v)
                    poses.append(x)
                    vels.append(v)
                    biases.append(bias)
                    covs.append(None)
                    if collect:
                        seed.insert(vals)
                    continue
                g, vals, stamps = pending
                pending = None
            if back_to_default is not None and k >= back_to_default:
                # the window no longer holds the keyframes that failed: return to the default (faster)
                # factorisation, restarting from the previous keyframe's estimate and marginals
                back_to_default = None
                self._factorization_now = self.factorization
                try:
                    smoother = self._restart(smoother, lag_s, k - 1, poses[-1], vels[-1], biases[-1], g, vals,
                                             stamps)
                except EstimationError:  # still indeterminate: another lag with QR
                    restarts += 1
                    self._factorization_now = "QR"
                    smoother = self._restart(smoother, lag_s, k - 1, poses[-1], vels[-1], biases[-1], g, vals,
                                             stamps)
                    back_to_default = k + math.ceil(1.5 * lag_s * m.rate_hz)
            else:
                try:
                    tu = time.perf_counter()
                    smoother.update(g, vals, stamps)
                    self._update_s.append(time.perf_counter() - tu)
                except RuntimeError as e:
                    if update_every > 1:
                        raise
                    # Cholesky meets an (almost) indeterminate system, typically in the first keyframes while
                    # the accelerometer bias is barely observable next to the tight bias random walk: restart
                    # the window from the previous keyframe's estimate and marginals with QR, for one lag
                    if k == 0 or restarts >= self.max_restarts:
                        raise EstimationError(f"{self.name}: the smoother failed at keyframe {k} (t = "
                                              f"{int(m.kf.t_ns[k])} ns): {gtsam_error_text(e)}") from None
                    restarts += 1
                    self._factorization_now = "QR"
                    smoother = self._restart(smoother, lag_s, k - 1, poses[-1], vels[-1], biases[-1], g, vals,
                                             stamps)
                    if self.factorization != "QR":
                        back_to_default = k + math.ceil(1.5 * lag_s * m.rate_hz)
            if collect and update_every == 1:
                full.push_back(g)
            x = smoother.calculateEstimatePose3(X(k))
            v = np.asarray(smoother.calculateEstimateVector(V(k)), dtype=float)
            bias = smoother.calculateEstimateConstantBias(B(k))
            nav = gtsam.NavState(x, v)
            poses.append(x)
            vels.append(v)
            biases.append(bias)
            if self.covariance and (k % self.covariance_every == 0 or k == K - 1):
                try:
                    covs.append(_p15(x.rotation().matrix(), smoother.marginalCovariance(X(k)),
                                     smoother.marginalCovariance(V(k)), smoother.marginalCovariance(B(k))))
                except RuntimeError as e:
                    if not covs:
                        raise EstimationError(f"{self.name}: marginal covariance failed at the first keyframe "
                                              f"({gtsam_error_text(e)}); run with covariance=False") from None
                    covs.append(covs[-1])  # held from the latest keyframe where it could be computed
                    self._cov_failures = getattr(self, "_cov_failures", 0) + 1
            else:  # held from the latest keyframe with marginals
                covs.append(covs[-1] if (self.covariance and covs) else None)
            if collect:  # the seed of the batch: the online base state, each sole placed by its kinematics
                seed.insert(X(k), x)
                seed.insert(V(k), v)
                seed.insert(B(k), bias)
                for i, f in enumerate(m.feet):
                    seed.insert(m.F(f, k), x.compose(m.T_if(k, i)))
                if update_every > 1 and self._stamp(m.t_s[min(k + update_every, K - 1)]) > self._stamp(m.t_s[k]):
                    # keys leave the window at the next update: the window's smoothed values replace the online ones
                    seed.update(smoother.calculateEstimate())
        wall = time.perf_counter() - wall
        self._restarts = restarts
        return poses, vels, biases, covs, full, seed, wall

    max_restarts = 20
    covariance_every = 1

    def _stamp(self, t_s: float) -> float:
        """The smoother timestamp of a keyframe's keys: its time floored to ``marginalize_every_s``. Keys then
        leave the window in chunks: each marginalisation re-eliminates the whole window in iSAM2 (the leaving
        keys must become leaves), so doing it once per chunk instead of at every keyframe keeps the update cost
        flat. The window spans between ``lag_s`` and ``lag_s + marginalize_every_s``."""
        c = self.marginalize_every_s
        return float(math.floor(t_s / c + 1e-9) * c) if c > 0 else float(t_s)

    def _new_smoother(self, lag_s: float):
        prm = gtsam.ISAM2Params()
        prm.setRelinearizeThreshold(self.relinearize_threshold)
        prm.relinearizeSkip = self.relinearize_skip
        prm.setFactorization(getattr(self, "_factorization_now", self.factorization))
        return gtsam.IncrementalFixedLagSmoother(lag_s, prm)

    def _restart(self, old, lag_s: float, j: int, x, v, bias, g, vals, stamps):
        """A new smoother holding keyframe ``j``'s estimate as priors (its marginals when the old smoother
        still gives them, else the initial standard deviations), then keyframe j+1's factors ``g``."""
        m, init = self.model, self.model.init
        keys = m.keys_of(j)
        defaults = {X(j): np.diag([init.sigma_theta_rad ** 2] * 3 + [init.sigma_p_m ** 2] * 3),
                    V(j): np.eye(3) * init.sigma_v_m_s ** 2,
                    B(j): np.diag([m.sigma_ba0 ** 2] * 3 + [m.sigma_bg0 ** 2] * 3)}
        feet = {}
        for f in m.feet:
            key = m.F(f, j)
            try:
                feet[key] = old.calculateEstimatePose3(key)
            except (RuntimeError, IndexError):
                feet[key] = x.compose(_pose3(m.frame(j).feet[f].R_if, m.frame(j).feet[f].p_if))
            defaults[key] = np.diag([0.01 ** 2] * 3 + [0.005 ** 2] * 3)
        cov = {}
        for key in keys:
            try:
                c = np.asarray(old.marginalCovariance(key), dtype=float)
                np.linalg.cholesky(c)
                cov[key] = c
            except (RuntimeError, IndexError, np.linalg.LinAlgError):
                cov[key] = defaults[key]
        pg = gtsam.NonlinearFactorGraph()
        pv = gtsam.Values()
        Gc = gtsam.noiseModel.Gaussian.Covariance
        pg.add(gtsam.PriorFactorPose3(X(j), x, Gc(cov[X(j)])))
        pg.add(gtsam.PriorFactorVector(V(j), v, Gc(cov[V(j)])))
        pg.add(gtsam.PriorFactorConstantBias(B(j), bias, Gc(cov[B(j)])))
        pv.insert(X(j), x)
        pv.insert(V(j), v)
        pv.insert(B(j), bias)
        for key, pose in feet.items():
            pg.add(gtsam.PriorFactorPose3(key, pose, Gc(cov[key])))
            pv.insert(key, pose)
        pg.push_back(g)
        pv.insert(vals)
        st = {key: self._stamp(m.t_s[j]) for key in keys}
        st.update(stamps)
        smoother = self._new_smoother(lag_s)
        try:
            smoother.update(pg, pv, st)
        except RuntimeError as e:
            raise EstimationError(f"{self.name}: the smoother failed again after a restart at keyframe {j + 1} "
                                  f"(t = {int(m.kf.t_ns[j + 1])} ns): {gtsam_error_text(e)}") from None
        return smoother

    def _info(self, inputs, init, **extra) -> dict:
        m = self.model
        return dict(init=init.source, weighting=self.weighting, contact_source=inputs.contact_source,
                    keyframes=len(m.kf.t_ns), keyframe_rate_hz=m.rate_hz, robust=m.robust,
                    robust_k=m.robust_k, smoother_restarts=int(getattr(self, "_restarts", 0)),
                    **m.degraded_counts, **extra)


@register_estimator("graph-fixed-lag")
class FixedLagGraph(_GraphEstimator):
    """The contact graph in an ``IncrementalFixedLagSmoother`` (``lag_s`` seconds, default 2): the online
    estimate at every keyframe. Options: ``lag_s``, ``covariance_every`` (the marginals, costly in iSAM2, are
    computed every that many keyframes, default 5 = 10 Hz, and held in between) plus those of the graph back
    ends (see the module docstring)."""

    name = "graph-fixed-lag"

    def __init__(self, robot, weighting: str = "prob", lag_s: float = 2.0, covariance_every: int = 5, **options):
        super().__init__(robot, weighting, **options)
        self.lag_s = float(lag_s)
        self.covariance_every = _positive_int(self.name, "covariance_every", covariance_every)

    def run(self, inputs: EstimatorInputs, init: InitialState | None = None) -> Trajectory:
        if init is None:
            init = initial_state(inputs, self.robot, use_mocap=self.use_mocap_init)
        poses, vels, biases, covs, _, _, wall = self._fixed_lag_pass(inputs, init, self.lag_s, collect=False)
        return self.model.trajectory(poses, vels, biases, covs,
                                     self._info(inputs, init, lag_s=self.lag_s, smoother_wall_s=wall))


@register_estimator("graph")
class BatchGraph(_GraphEstimator):
    """The contact graph over the whole log, optimised by Levenberg-Marquardt (seeded by a fixed-lag pass
    with ``seed_lag_s``, default 2 s, updated with ``seed_update_every`` keyframes at once, default 5; the
    keys eliminated in time order). Options: ``max_iterations`` (default 30), ``seed_lag_s``,
    ``seed_update_every``, ``lm_relative_tol`` (default 1e-5), plus those of the graph back ends (see module
    docstring).

    Convergence: LM has converged when its last iteration met the tolerances (``lm_relative_tol``, absolute
    1e-9) or it stopped before ``max_iterations``. If not, it goes on from where it stopped for up to
    ``retry_iterations`` more (default 100; 0: none); still unconverged, the trajectory is the fixed-lag
    seed's (online) solution rather than a half-optimised one (``unconverged="fixed-lag"``, the default;
    ``"keep"``: the last LM iterate), with a :class:`~serow_lcd.errors.SerowWarning` either way.
    ``info`` records ``lm_converged``, ``lm_fallback`` (None or ``"fixed-lag"``) and ``warnings``."""

    name = "graph"

    def __init__(self, robot, weighting: str = "prob", max_iterations: int = 30, seed_lag_s: float = 2.0,
                 lag_s: float | None = None, lm_relative_tol: float = 1e-5, retry_iterations: int = 100,
                 unconverged: str = "fixed-lag", seed_update_every: int = 5, covariance_every: int = 5, **options):
        super().__init__(robot, weighting, **options)
        self.covariance_every = _positive_int(self.name, "covariance_every", covariance_every)
        self.seed_update_every = _positive_int(self.name, "seed_update_every", seed_update_every)
        self.lm_relative_tol = float(lm_relative_tol)
        self.max_iterations = int(max_iterations)
        self.retry_iterations = int(retry_iterations)
        if self.max_iterations < 1 or self.retry_iterations < 0:
            raise ConfigError(f"graph: max_iterations must be >= 1 and retry_iterations >= 0, got "
                              f"{max_iterations} and {retry_iterations}")
        if unconverged not in ("fixed-lag", "keep"):
            raise ConfigError(f"graph: unconverged must be 'fixed-lag' or 'keep', got {unconverged!r}")
        self.unconverged = unconverged
        self.seed_lag_s = float(seed_lag_s if lag_s is None else lag_s)

    def _optimize(self, full, start, max_iterations: int):
        """Levenberg-Marquardt from ``start`` with the keys eliminated in time order
        (:meth:`_GraphModel.chronological_ordering`): ``(result, iterations, converged)`` (class docstring)."""
        prm = gtsam.LevenbergMarquardtParams()
        prm.setOrdering(self.model.chronological_ordering(len(self.model.kf.t_ns)))
        prm.setMaxIterations(max_iterations)
        prm.setRelativeErrorTol(self.lm_relative_tol)
        prm.setAbsoluteErrorTol(1e-9)
        steps = []  # (error before, error after) of every iteration
        prm.iterationHook = lambda i, before, after: steps.append((before, after))
        try:
            opt = gtsam.LevenbergMarquardtOptimizer(full, start, prm)
            result = opt.optimize()
        except RuntimeError:
            # Cholesky met an (almost) indeterminate system even with LM damping: solve with QR instead
            prm.setLinearSolverType("MULTIFRONTAL_QR")
            steps.clear()
            opt = gtsam.LevenbergMarquardtOptimizer(full, start, prm)
            try:
                result = opt.optimize()
            except RuntimeError as e:
                raise EstimationError(f"graph: Levenberg-Marquardt failed: {gtsam_error_text(e)}") from None
        n = int(opt.iterations())
        converged = n < max_iterations or (bool(steps) and gtsam.checkConvergence(
            prm.getRelativeErrorTol(), prm.getAbsoluteErrorTol(), prm.getErrorTol(), *steps[-1]))
        return result, n, bool(converged)

    def run(self, inputs: EstimatorInputs, init: InitialState | None = None) -> Trajectory:
        if init is None:
            init = initial_state(inputs, self.robot, use_mocap=self.use_mocap_init)
        cov_flag = self.covariance
        self.covariance = False  # the seed pass needs no marginals
        cpu = time.process_time()
        try:
            try:
                _, _, _, _, full, seed, wall_seed = self._fixed_lag_pass(inputs, init, self.seed_lag_s, collect=True,
                                                                         update_every=self.seed_update_every)
            except RuntimeError:  # an update of several keyframes failed: one keyframe per update, with restarts
                _, _, _, _, full, seed, wall_seed = self._fixed_lag_pass(inputs, init, self.seed_lag_s, collect=True)
        finally:
            self.covariance = cov_flag
        m = self.model
        K = len(m.kf.t_ns)
        t, cpu_seed = time.perf_counter(), time.process_time() - cpu
        cpu = time.process_time()
        err0 = full.error(seed)
        result, iterations, converged = self._optimize(full, seed, self.max_iterations)
        if not converged and self.retry_iterations:
            result, more, converged = self._optimize(full, result, self.retry_iterations)
            iterations += more
        notes, fallback = [], None
        if not converged:
            what = "the last iterate"
            if self.unconverged == "fixed-lag":
                fallback, what = "fixed-lag", "the fixed-lag seed's online solution"
            notes.append(f"graph: Levenberg-Marquardt did not converge in {iterations} iterations (error "
                         f"{full.error(result):.6g}); the trajectory is {what}")
            if fallback:
                result = seed
                if self.seed_update_every > 1:  # the seed had several keyframes per update: the online pass
                    result = self._fixed_lag_pass(inputs, init, self.seed_lag_s, collect=True)[5]
        for note in notes:
            warnings.warn(note, SerowWarning, stacklevel=2)
        err1 = full.error(result)
        wall_lm, cpu_lm = time.perf_counter() - t, time.process_time() - cpu
        poses = [result.atPose3(X(k)) for k in range(K)]
        vels = [np.asarray(result.atVector(V(k)), dtype=float) for k in range(K)]
        biases = [result.atConstantBias(B(k)) for k in range(K)]
        covs = [None] * K
        wall_cov = cpu_cov = 0.0
        if self.covariance:
            t, cpu = time.perf_counter(), time.process_time()
            # one QR factorisation of the whole graph at the solution (Cholesky meets a numerically
            # indeterminate system on the walks: the accelerometer bias next to its tight random walk), then
            # every covariance_every-th keyframe's marginals (and the last one's), held in between
            prm_q = gtsam.ISAM2Params()
            prm_q.setFactorization("QR")
            prm_q.enableRelinearization = False
            isam = gtsam.ISAM2(prm_q)
            try:
                isam.update(full, result)
                for k in range(K):
                    if k % self.covariance_every and k != K - 1:
                        covs[k] = covs[k - 1]
                        continue
                    covs[k] = _p15(poses[k].rotation().matrix(), isam.marginalCovariance(X(k)),
                                   isam.marginalCovariance(V(k)), isam.marginalCovariance(B(k)))
            except RuntimeError as e:
                raise EstimationError(f"graph: the marginal covariances failed ({gtsam_error_text(e)}); "
                                      f"run with covariance=False") from None
            wall_cov, cpu_cov = time.perf_counter() - t, time.process_time() - cpu
        info = self._info(inputs, init, seed_lag_s=self.seed_lag_s, lm_iterations=iterations,
                          lm_converged=converged, lm_fallback=fallback, warnings=notes,
                          error_seed=float(err0), error_final=float(err1), seed_wall_s=wall_seed,
                          lm_wall_s=wall_lm, marginals_wall_s=wall_cov, seed_cpu_s=cpu_seed, lm_cpu_s=cpu_lm,
                          marginals_cpu_s=cpu_cov)
        return m.trajectory(poses, vels, biases, covs, info)
