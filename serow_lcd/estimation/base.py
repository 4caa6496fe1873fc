"""The estimator interface shared by every back end.

* :class:`Trajectory`: what a back end returns, the base state over time (``t_ns``, ``p_wb``, ``quat_wb``
  xyzw, ``v_wb``, ``cov_diag`` and optionally the IMU biases).
* :class:`EstimatorInputs` and :func:`prepare_inputs`: a log's base IMU, joint encoders (in the robot's
  joint order) and per-foot stable-contact probabilities held onto the joint stamps, checked for
  non-finite values once; plus the mocap stream used for initialisation.
* :class:`ImuSample` / :class:`KinematicsSample` and :func:`iter_samples`: the same inputs as one
  time-ordered stream (IMU first when stamps tie), the streaming form every online back end consumes.
* :func:`initial_state`: the shared initialisation (first mocap pose, else standing still).
* :class:`Estimator` and the registry: ``register_estimator(name)`` as a class decorator,
  ``get_estimator(name)``; ``--estimator NAME`` resolves through it. Back ends that live in other modules
  are listed in :data:`ESTIMATOR_MODULES` and imported on first use.

The measurement models (leg kinematics, IMU mount, contact probability -> covariance) live in
:mod:`serow_lcd.estimation.models` and are re-exported here.
"""
from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, LogError, SerowError
from ..geometry import so3
from ..log import ImuStream, Log, PoseStream
from ..options import reject_unknown_options
from .models import WEIGHTINGS


class EstimationError(SerowError):
    """The estimator cannot go on (non-finite input, covariance no longer positive definite...)."""


# columns of Trajectory.cov_diag: base orientation error (base frame, rad^2), position (m^2), velocity
# ((m/s)^2), gyro bias ((rad/s)^2), accel bias ((m/s^2)^2)
COV_COLUMNS = ("theta_x", "theta_y", "theta_z", "p_x", "p_y", "p_z", "v_x", "v_y", "v_z",
               "bg_x", "bg_y", "bg_z", "ba_x", "ba_y", "ba_z")


@dataclass
class Trajectory:
    """Estimated base state over time.

    ``t_ns`` (N,) int64; ``p_wb`` (N,3) m; ``quat_wb`` (N,4) xyzw; ``v_wb`` (N,3) m/s in the world frame;
    ``cov_diag`` (N,K) the covariance diagonal, columns :data:`COV_COLUMNS` (the first K of them);
    ``b_g`` (N,3) rad/s and ``b_a`` (N,3) m/s^2 the IMU biases in the IMU frame (None when a back end has
    none); ``info``: back-end specific counters (JSON-serialisable)."""

    t_ns: np.ndarray
    p_wb: np.ndarray
    quat_wb: np.ndarray
    v_wb: np.ndarray
    cov_diag: np.ndarray
    b_g: np.ndarray | None = None
    b_a: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64).reshape(-1)
        n = len(self.t_ns)
        self.p_wb = np.asarray(self.p_wb, dtype=float).reshape(n, 3)
        self.quat_wb = np.asarray(self.quat_wb, dtype=float).reshape(n, 4)
        self.v_wb = np.asarray(self.v_wb, dtype=float).reshape(n, 3)
        self.cov_diag = np.asarray(self.cov_diag, dtype=float).reshape(n, -1)
        for name in ("b_g", "b_a"):
            v = getattr(self, name)
            if v is not None:
                setattr(self, name, np.asarray(v, dtype=float).reshape(n, 3))

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def t_s(self) -> np.ndarray:
        return self.t_ns.astype(np.float64) * 1e-9

    def R_wb(self) -> np.ndarray:
        """Base orientations (N,3,3)."""
        return so3.quats_xyzw_to_Rs(self.quat_wb)

    def as_pose_stream(self) -> PoseStream:
        return PoseStream(t_ns=self.t_ns, p_wb=self.p_wb, quat_wb=self.quat_wb)

    def check_finite(self) -> None:
        for name in ("p_wb", "quat_wb", "v_wb", "cov_diag"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise EstimationError(f"trajectory field '{name}' has non-finite values")


# ----- inputs
@dataclass
class ImuSample:
    """One base-IMU sample in the IMU sensor frame: ``omega_i`` (3,) rad/s, ``accel_i`` (3,) m/s^2 specific
    force (gravity included); ``accel_saturated`` / ``gyro_saturated``: the reading is clipped
    (:func:`serow_lcd.estimation.degraded.saturated_samples`)."""

    t_ns: int
    omega_i: np.ndarray
    accel_i: np.ndarray
    accel_saturated: bool = False
    gyro_saturated: bool = False


@dataclass
class KinematicsSample:
    """One joint-encoder sample: ``q_j`` (nj,) rad in the robot's joint order, and each foot's stable-contact
    probability ``p_stable`` {foot: float in [0, 1]} at that time (from any contact source)."""

    t_ns: int
    q_j: np.ndarray
    p_stable: dict


@dataclass
class EstimatorInputs:
    """A log's estimator inputs, validated: ``imu`` (the base IMU stream), ``t_kin_ns`` (M,) joint stamps,
    ``q_j`` (M,nj) joint positions in ``robot.joint_names`` order, ``p_stable`` {foot: (M,)} contact
    probabilities held (latest at or before) onto the joint stamps, ``mocap`` (or None), ``contact_source``
    its name, ``duration_s``, ``encoder_step_rad`` the encoders' quantisation steps found in the log
    (:mod:`serow_lcd.estimation.encoders`)."""

    imu: ImuStream
    t_kin_ns: np.ndarray
    q_j: np.ndarray
    p_stable: dict
    mocap: PoseStream | None = None
    contact_source: str = ""
    feet: list = field(default_factory=list)
    encoder_step_rad: np.ndarray | None = None  # (nj,) quantisation step per joint found in the log (0: none)

    @property
    def duration_s(self) -> float:
        t0 = min(int(self.imu.t_ns[0]), int(self.t_kin_ns[0]))
        t1 = max(int(self.imu.t_ns[-1]), int(self.t_kin_ns[-1]))
        return (t1 - t0) * 1e-9

    def between(self, t0_ns: int, t1_ns: int) -> EstimatorInputs:
        m = (self.t_kin_ns >= t0_ns) & (self.t_kin_ns < t1_ns)
        return EstimatorInputs(imu=self.imu.between(t0_ns, t1_ns), t_kin_ns=self.t_kin_ns[m], q_j=self.q_j[m],
                               p_stable={k: v[m] for k, v in self.p_stable.items()},
                               mocap=None if self.mocap is None else self.mocap.between(t0_ns, t1_ns),
                               contact_source=self.contact_source, feet=list(self.feet),
                               encoder_step_rad=self.encoder_step_rad)


def _check_finite(arr: np.ndarray, what: str, t_ns: np.ndarray) -> None:
    ok = np.isfinite(arr).reshape(len(arr), -1).all(axis=1)
    if not ok.all():
        i = int(np.argmin(ok))
        raise LogError(f"{what} has non-finite values (first at sample {i}, t = {int(t_ns[i])} ns); "
                       f"the estimator does not propagate NaN/inf")


def prepare_inputs(log: Log, robot, contact=None) -> EstimatorInputs:
    """Validate and synchronise a log's estimator inputs.

    ``contact`` is a ``ContactProbabilities`` (``t_ns``/``p_stable`` per foot) or None (then every foot is
    taken as stable, p = 1). Raises :class:`LogError` naming the stream and field on empty streams,
    non-finite values, missing joints or missing feet."""
    imu, js = log.base_imu, log.joints
    if imu is None or len(imu) < 2:
        raise LogError("log: base_imu stream has fewer than 2 samples")
    if js is None or len(js) < 1:
        raise LogError("log: joints stream is empty")
    for name in ("omega", "accel"):
        _check_finite(getattr(imu, name), f"base_imu field '{name}'", imu.t_ns)
    if np.any(np.diff(imu.t_ns) <= 0):
        raise LogError("base_imu stamps are not strictly increasing")
    if np.any(np.diff(js.t_ns) <= 0):
        raise LogError("joints stamps are not strictly increasing")
    where = f"{log.meta.get('source', 'log')}: topic {robot.config.topics.get('joint_states', 'joint_states')}"
    if js.t_ns[0] > imu.t_ns[-1] or js.t_ns[-1] < imu.t_ns[0]:
        raise LogError(f"{where} spans {js.t_ns[0] * 1e-9:.3f} to {js.t_ns[-1] * 1e-9:.3f} s, the base IMU "
                       f"{imu.t_ns[0] * 1e-9:.3f} to {imu.t_ns[-1] * 1e-9:.3f} s: no overlap (another clock?)")
    # log joints the model lacks are ignored; model joints the log lacks are held at the reference posture,
    # unless the kinematics need them (the chains from the base to the soles and the IMU)
    try:
        match = robot.check_joints(js.names, where=f"{where}: field 'name'")
    except ConfigError as e:
        raise LogError(str(e)) from None
    q_j = np.empty((len(js), robot.nj))
    if len(match.model_idx) == robot.nj:  # every model joint logged: one gather of the log's columns
        cols = np.empty(robot.nj, dtype=np.intp)
        cols[match.model_idx] = match.log_cols
        if js.q.dtype == np.float64:
            np.take(js.q, cols, axis=1, out=q_j)
        else:
            q_j[:] = np.take(js.q, cols, axis=1)
    else:
        q_j[:] = robot.reference_joints()
        q_j[:, match.model_idx] = np.take(js.q, match.log_cols, axis=1)
    _check_finite(q_j, "joints field 'q'", js.t_ns)
    feet = list(robot.feet)
    p = {}
    for foot in feet:
        if contact is None:
            p[foot] = np.ones(len(js))
            continue
        if foot not in contact.p_stable:
            raise LogError(f"contact probabilities from '{getattr(contact, 'source', '')}' lack foot '{foot}'")
        ts, ps = np.asarray(contact.t_ns[foot], dtype=np.int64), np.asarray(contact.p_stable[foot], dtype=float)
        if len(ts) == 0:
            raise LogError(f"contact probabilities of foot '{foot}' are empty")
        _check_finite(ps, f"contact probability of foot '{foot}'", ts)
        i = np.clip(np.searchsorted(ts, js.t_ns, side="right") - 1, 0, len(ts) - 1)
        p[foot] = np.clip(ps[i], 0.0, 1.0)
    mocap = log.mocap if (log.mocap is not None and len(log.mocap) > 0) else None
    if mocap is not None:
        _check_finite(mocap.p_wb, "mocap field 'p_wb'", mocap.t_ns)
        _check_finite(mocap.quat_wb, "mocap field 'quat_wb'", mocap.t_ns)
    from .encoders import encoder_steps

    steps = np.zeros(robot.nj)
    steps[match.model_idx] = encoder_steps(js.q[:, match.log_cols])
    return EstimatorInputs(imu=imu, t_kin_ns=js.t_ns.copy(), q_j=q_j, p_stable=p, mocap=mocap,
                           contact_source=getattr(contact, "source", "") if contact is not None else "none",
                           feet=feet, encoder_step_rad=steps)


def iter_samples(inputs: EstimatorInputs, t_start_ns: int | None = None, saturation=None) -> Iterator:
    """The inputs as one time-ordered stream of :class:`ImuSample` and :class:`KinematicsSample` (an IMU
    sample before a joint sample of the same stamp), from ``t_start_ns`` on; ``saturation`` (a
    :class:`~serow_lcd.estimation.degraded.Saturation` of ``inputs.imu``) flags the clipped IMU samples."""
    ti, tk = inputs.imu.t_ns, inputs.t_kin_ns
    i = 0 if t_start_ns is None else int(np.searchsorted(ti, t_start_ns))
    k = 0 if t_start_ns is None else int(np.searchsorted(tk, t_start_ns))
    om, ac, q = inputs.imu.omega, inputs.imu.accel, inputs.q_j
    feet = list(inputs.p_stable)
    P = np.stack([inputs.p_stable[f] for f in feet], axis=1) if feet else np.zeros((len(tk), 0))
    ni, nk = len(ti), len(tk)
    sat_a = sat_g = np.zeros(ni, dtype=bool)
    if saturation is not None:
        sat_a, sat_g = saturation.accel, saturation.gyro
    # Python ints, bools and floats once (vectorised), not a conversion per sample
    ti, tk, sat_a, sat_g, P = ti.tolist(), tk.tolist(), np.asarray(sat_a).tolist(), np.asarray(sat_g).tolist(), P.tolist()
    while i < ni or k < nk:
        if k >= nk or (i < ni and ti[i] <= tk[k]):
            yield ImuSample(ti[i], om[i], ac[i], sat_a[i], sat_g[i])
            i += 1
        else:
            yield KinematicsSample(tk[k], q[k], dict(zip(feet, P[k])))
            k += 1


# ----- initialisation
@dataclass
class InitialState:
    """The shared initial base state: ``t_ns``, ``R_wb``, ``p_wb`` m, ``v_wb`` m/s (world), the gyro bias
    guess ``b_g`` rad/s (IMU frame), ``q_j`` the joint positions at ``t_ns``, ``source`` ("mocap" or
    "standing"), ``omega_i`` the base gyro reading interpolated at ``t_ns`` (for the IMU's lever-arm
    velocity, :func:`serow_lcd.estimation.models.initial_imu_state`), and prior standard deviations."""

    t_ns: int
    R_wb: np.ndarray
    p_wb: np.ndarray
    v_wb: np.ndarray
    b_g: np.ndarray
    q_j: np.ndarray
    source: str
    omega_i: np.ndarray = field(default_factory=lambda: np.zeros(3))  # gyro reading at t_ns, rad/s (IMU frame)
    sigma_theta_rad: float = 0.01
    sigma_p_m: float = 0.005
    sigma_v_m_s: float = 0.05


def _gyro_at(imu: ImuStream, t_ns: int) -> np.ndarray:
    """The gyro reading (rad/s, IMU frame) linearly interpolated at ``t_ns`` (held beyond the ends)."""
    t = imu.t_ns.astype(np.float64)
    return np.array([np.interp(float(t_ns), t, imu.omega[:, j]) for j in range(3)])


def initial_state(inputs: EstimatorInputs, robot, use_mocap: bool = True, still_window_s: float = 0.25) -> InitialState:
    """Initial base state: from the first mocap pose at or after the first IMU and joint samples (velocity
    from a straight-line fit over the next 0.1 s of mocap) when the log has mocap and ``use_mocap``;
    otherwise standing still: roll and pitch from the mean specific force of the first ``still_window_s``,
    yaw 0, position 0, velocity 0, gyro bias the mean angular rate of that window."""
    t_first = max(int(inputs.imu.t_ns[0]), int(inputs.t_kin_ns[0]))
    mocap = inputs.mocap
    if use_mocap and mocap is not None and len(mocap) and mocap.t_ns[-1] >= t_first:
        j = int(np.searchsorted(mocap.t_ns, t_first))
        t0 = int(mocap.t_ns[j])
        R_wb = so3.quat_xyzw_to_R(mocap.quat_wb[j])
        win = (mocap.t_ns >= t0) & (mocap.t_ns <= t0 + 100_000_000)
        v = np.zeros(3)
        if np.count_nonzero(win) >= 3:
            ts = (mocap.t_ns[win] - t0) * 1e-9
            A = np.stack([np.ones_like(ts), ts], axis=1)
            coef, *_ = np.linalg.lstsq(A, mocap.p_wb[win], rcond=None)
            v = coef[1]
        kin = int(np.clip(np.searchsorted(inputs.t_kin_ns, t0, side="right") - 1, 0, len(inputs.t_kin_ns) - 1))
        return InitialState(t_ns=t0, R_wb=R_wb, p_wb=mocap.p_wb[j].copy(), v_wb=v, b_g=np.zeros(3),
                            q_j=inputs.q_j[kin].copy(), source="mocap", omega_i=_gyro_at(inputs.imu, t0))
    imu = inputs.imu
    t0 = t_first
    i0 = int(np.searchsorted(imu.t_ns, t0))
    win = (imu.t_ns >= t0) & (imu.t_ns <= t0 + int(still_window_s * 1e9))
    if np.count_nonzero(win) < 1:
        win = slice(i0, i0 + 1)
    a = imu.accel[win].mean(axis=0)
    bg = imu.omega[win].mean(axis=0)
    if not np.linalg.norm(a) > 1.0:
        raise EstimationError("cannot initialise standing still: the base IMU's specific force is near zero "
                              "(no gravity) at the start of the log")
    # R_wi^T e_z = a/|a|: the smallest rotation taking the IMU's up vector to world z, yaw then removed
    up_i = a / np.linalg.norm(a)
    ez = np.array([0.0, 0.0, 1.0])
    axis = np.cross(up_i, ez)
    s, c = np.linalg.norm(axis), float(up_i @ ez)
    R_wi = so3.exp(axis / s * np.arctan2(s, c)) if s > 1e-9 else (np.eye(3) if c > 0 else so3.exp([np.pi, 0, 0]))
    kin = int(np.clip(np.searchsorted(inputs.t_kin_ns, t0, side="right") - 1, 0, len(inputs.t_kin_ns) - 1))
    q0 = inputs.q_j[kin].copy()
    R_bi, _ = robot.imu_pose(q0)
    R_wb = R_wi @ R_bi.T
    yaw = so3.rpy(R_wb)[2]
    R_wb = so3.exp([0, 0, -yaw]) @ R_wb
    return InitialState(t_ns=t0, R_wb=R_wb, p_wb=np.zeros(3), v_wb=np.zeros(3), b_g=bg, q_j=q0,
                        source="standing", omega_i=_gyro_at(imu, t0), sigma_theta_rad=0.02, sigma_p_m=0.001, sigma_v_m_s=0.02)


# ----- interface and registry
class Estimator:
    """A back end: built with ``(robot, weighting=..., **options)``, run on :class:`EstimatorInputs`.
    Subclasses set ``name`` and implement :meth:`run`; online back ends also offer ``step(sample)``."""

    name: str = ""

    def __init__(self, robot, weighting: str = "prob", **options):
        if weighting not in WEIGHTINGS:
            raise ConfigError(f"unknown weighting '{weighting}' (known: {', '.join(WEIGHTINGS)})")
        # what no constructor along the class's MRO took: a typo must not run with the default
        reject_unknown_options(self.name or type(self).__name__, options, type(self))
        self.robot = robot
        self.weighting = weighting

    def run(self, inputs: EstimatorInputs) -> Trajectory:  # pragma: no cover - interface
        raise NotImplementedError


_REGISTRY: dict = {}

# back ends implemented in other modules: imported when first asked for
ESTIMATOR_MODULES = {
    "ekf": "serow_lcd.estimation.ekf",
    "graph": "serow_lcd.estimation.graph",
    "graph-fixed-lag": "serow_lcd.estimation.graph",
    "gtsam-inekf": "serow_lcd.estimation.peers",
    "gtsam-fls": "serow_lcd.estimation.peers",
    "leg-odometry": "serow_lcd.estimation.legodom",
}


def register_estimator(name: str):
    """Class decorator: make a back end available as ``--estimator name``."""

    def deco(cls):
        _REGISTRY[name] = cls
        if not getattr(cls, "name", ""):
            cls.name = name
        return cls

    return deco


def get_estimator(name: str):
    """The back-end class registered as ``name`` (importing its module on first use)."""
    if name not in _REGISTRY and name in ESTIMATOR_MODULES:
        mod = ESTIMATOR_MODULES[name]
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name != mod:
                raise
            raise ConfigError(f"estimator '{name}' is not available: module {mod} is not installed") from None
    if name not in _REGISTRY:
        raise ConfigError(f"unknown estimator '{name}' (known: {', '.join(available_estimators())})")
    return _REGISTRY[name]


def available_estimators() -> list:
    """Names of the back ends whose modules are present."""
    out = set(_REGISTRY)
    for name, mod in ESTIMATOR_MODULES.items():
        try:
            if importlib.util.find_spec(mod) is not None:
                out.add(name)
        except (ImportError, ValueError):
            pass
    return sorted(out)
