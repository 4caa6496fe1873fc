"""Measurement models shared by every estimator back end (EKF, factor graph).

The estimators track the **IMU frame** i (``R_wi``, ``p_wi``, ``v_wi``): the strapdown equations hold there
exactly, with no lever arm. The base frame b is recovered through the IMU mount ``(R_bi, p_bi)``, which on
TALOS depends on the torso joints (the IMU sits on ``torso_2_link``), from the robot model at every joint
sample (:func:`imu_to_base`).

Leg kinematics (:class:`LegKinematics`): for joint positions ``q_j``, each sole's pose relative to the IMU
frame, ``R_if = R_bi^T R_bf`` and ``p_if = R_bi^T (p_bf - p_bi)``, with its covariance from the encoder
noise through the Jacobian of that relative pose with respect to **all** joints (legs and torso):
``Sigma = J_if diag(sigma_q^2) J_if^T + Sigma_floor``, rows ``[p_if (3); theta_if (3)]`` where ``theta_if`` is a
right perturbation of ``R_if`` (``R_if exp(theta)``, in the sole frame). ``Sigma_floor`` is a small diagonal
floor for what the encoders do not see (sole compliance, model error), which keeps Sigma SPD.

Contact probability to covariance (:func:`contact_scale`): with ``p`` = P(stable contact) of a foot,

    w(p) = max(p, p_min)           (--weighting prob)
    w(p) = 1 if p >= 0.5 else p_min (--weighting binary: p only gates)
    Q_contact(p) = Q_contact_stable / w(p)       (contact-pose random walk, per second)
    R_kin(p)     = Sigma / w(p)                   (kinematic measurement noise)

i.e. the *information* a foot contributes (the inverse covariance of both its contact-pose random walk and its
kinematic measurement) is proportional to the probability that it is in stable contact. At p = 1 the foot
is a fixed anchor up to ``Q_contact_stable``; as p falls its pose is free to move and its kinematics stop
pulling the base; at p = p_min (default 1e-3) it is a thousand times weaker. A foot whose w(p) rises
through 0.5 (touchdown) is re-anchored: its contact pose is reset to the kinematic pose.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import so3
from ..geometry.frames import base_to_imu, imu_to_base  # noqa: F401  (re-exported: the mount maths)
from ..jit import resolve_backend

WEIGHTINGS = ("prob", "binary")
TH, P, V, BG, BA = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
NB = 15  # base error-state size: [theta, p, v, b_g, b_a]


def contact_scale(p: float, weighting: str = "prob", p_min: float = 1e-3) -> float:
    """The weight w(p) in (p_min, 1] of a foot with stable-contact probability ``p``; covariances are
    divided by it (see the module docstring)."""
    if weighting == "prob":
        return max(float(p), p_min)
    if weighting == "binary":
        return 1.0 if p >= 0.5 else p_min
    raise ValueError(f"unknown weighting '{weighting}' (known: {', '.join(WEIGHTINGS)})")


def contact_scales(p: np.ndarray, weighting: str = "prob", p_min: float = 1e-3) -> np.ndarray:
    """:func:`contact_scale` of every element of ``p`` (an array of probabilities)."""
    p = np.asarray(p, dtype=np.float64)
    if weighting == "prob":
        return np.maximum(p, p_min)
    if weighting == "binary":
        return np.where(p >= 0.5, 1.0, p_min)
    raise ValueError(f"unknown weighting '{weighting}' (known: {', '.join(WEIGHTINGS)})")


@dataclass
class NoiseParams:
    """Noise densities and standard deviations used by the estimators (SI units in the names).

    The IMU white-noise densities default to the robot config's ``noise`` section times
    ``imu_noise_inflation`` (the config holds the simulator's sensor noise; a filter also has to absorb
    discretisation and model error); the bias random walks and the encoder noise are the config's."""

    gyro_noise_rad_s_sqrt_hz: float = 0.0005
    accel_noise_m_s2_sqrt_hz: float = 0.0008
    gyro_bias_rw_rad_s2_sqrt_hz: float = 0.0006
    accel_bias_rw_m_s3_sqrt_hz: float = 0.0001
    encoder_noise_rad: float = 0.0001
    kin_floor_position_m: float = 0.0005
    kin_floor_orientation_rad: float = 0.001
    contact_position_rw_m_sqrt_s: float = 0.004
    contact_orientation_rw_rad_sqrt_s: float = 0.003
    p_min: float = 1e-3

    @classmethod
    def from_robot(cls, robot, imu_noise_inflation: float = 3.0, **overrides) -> NoiseParams:
        cfg = dict(getattr(robot.config, "noise", {}) or {})
        kw = {}
        for name in ("gyro_noise_rad_s_sqrt_hz", "accel_noise_m_s2_sqrt_hz"):
            if name in cfg:
                kw[name] = float(cfg[name]) * imu_noise_inflation
        for name in ("gyro_bias_rw_rad_s2_sqrt_hz", "accel_bias_rw_m_s3_sqrt_hz"):
            if name in cfg:
                kw[name] = float(cfg[name])
        if "encoder_noise_rad" in cfg:
            kw["encoder_noise_rad"] = float(cfg["encoder_noise_rad"])
        kw.update({k: float(v) for k, v in overrides.items() if v is not None})
        return cls(**kw)


@dataclass
class FootMeasurement:
    """One foot's kinematic measurement relative to the IMU frame: ``R_if`` (3,3), ``p_if`` (3,) m and the
    covariance ``Sigma`` (6,6) of ``[p_if; theta_if]`` (theta a right perturbation of R_if), before the
    contact-probability scaling. ``flat`` says whether the orientation rows are used (flat foot); ``J_q``
    (6, nj) the Jacobian of ``[p_if; theta_if]`` with respect to the joint positions."""

    R_if: np.ndarray
    p_if: np.ndarray
    Sigma: np.ndarray
    flat: bool = True
    J_q: np.ndarray = None  # (6, nj) d[p_if; theta_if]/dq_j


@dataclass
class KinematicsFrame:
    """Everything the estimators take from one joint sample: the IMU mount ``R_bi``, ``p_bi`` m (IMU sensor
    frame in the base frame) and per foot a :class:`FootMeasurement`. ``packed``: the feet's ``p_if``,
    ``R_if`` and ``Sigma`` as one (n_feet, 48) array (:meth:`packed_feet`; the compiled measurement writes
    it, and the feet's fields are views into it)."""

    R_bi: np.ndarray
    p_bi: np.ndarray
    feet: dict = field(default_factory=dict)
    packed: np.ndarray | None = None

    @property
    def mount(self) -> np.ndarray:
        """(12,): ``R_bi`` row-major then ``p_bi`` (as :attr:`CompiledFrame.mount`; a new array per call)."""
        return np.concatenate([np.ravel(self.R_bi), self.p_bi]).astype(np.float64)

    def packed_feet(self, feet) -> np.ndarray:
        """(n_feet, 48) in the order ``feet``: per foot ``p_if`` (3), ``R_if`` (9, row-major), ``Sigma`` (36)."""
        if self.packed is None:
            self.packed = np.stack([np.concatenate([m.p_if, np.ravel(m.R_if), np.ravel(m.Sigma)])
                                    for m in (self.feet[f] for f in feet)])
        return self.packed


class CompiledFrame:
    """A :class:`KinematicsFrame` as the compiled kinematics write it: everything in one buffer ``buf``
    (:func:`serow_lcd.estimation.kernels.leg_kinematics`: ``R_bi`` (9), ``p_bi`` (3), per foot ``p_if``,
    ``R_if``, ``Sigma`` (48), then per foot ``J_q`` (6 nj)); ``mount`` the first 12 (``R_bi`` row-major,
    ``p_bi``: what the compiled estimate reads); ``R_bi``, ``p_bi``, ``packed`` and the feet's
    :class:`FootMeasurement` fields are views into it, each built on first use (the EKF's hot path reads the
    buffer)."""

    __slots__ = ("buf", "mount", "_R_bi", "_p_bi", "_packed", "_feet", "_kin")

    def __init__(self, buf: np.ndarray, kin: "LegKinematics"):
        self.buf, self.mount, self._kin = buf, buf[0:12], kin
        self._R_bi = self._p_bi = self._packed = self._feet = None

    @property
    def R_bi(self) -> np.ndarray:
        if self._R_bi is None:
            self._R_bi = self.buf[0:9].reshape(3, 3)
        return self._R_bi

    @property
    def p_bi(self) -> np.ndarray:
        if self._p_bi is None:
            self._p_bi = self.buf[9:12]
        return self._p_bi

    @property
    def packed(self) -> np.ndarray:
        if self._packed is None:
            nf = len(self._kin.feet)
            self._packed = self.buf[12:12 + 48 * nf].reshape(nf, 48)
        return self._packed

    @packed.setter
    def packed(self, value) -> None:  # None: the view is built again from the buffer on the next use
        self._packed = value

    @property
    def feet(self) -> dict:
        if self._feet is None:
            kin, buf, pk = self._kin, self.buf, self.packed
            nf, nj = len(kin.feet), kin.robot.nj
            J = buf[12 + 48 * nf:].reshape(nf, 6, nj)
            self._feet = {k: FootMeasurement(pk[i, 3:12].reshape(3, 3), pk[i, 0:3], pk[i, 12:48].reshape(6, 6),
                                             kin.flat[k], J[i]) for i, k in enumerate(kin.feet)}
        return self._feet

    def packed_feet(self, feet) -> np.ndarray:
        """(n_feet, 48), as :meth:`KinematicsFrame.packed_feet` (the buffer's, in the kinematics' feet order)."""
        return self.packed


class LegKinematics:
    """Leg-kinematics measurement model for a :class:`serow_lcd.robot.Robot` (see the module docstring)."""

    def __init__(self, robot, noise: NoiseParams | None = None, backend: str | None = None):
        self.robot = robot
        self.noise = noise or NoiseParams.from_robot(robot)
        self.feet = list(robot.feet)
        self.flat = {k: robot.config.feet[k].contact == "flat" for k in self.feet}
        n = self.noise
        self._floor = np.diag([n.kin_floor_position_m ** 2] * 3 + [n.kin_floor_orientation_rad ** 2] * 3)
        self.backend = resolve_backend(backend)
        self._k = self._chain = None
        km = robot.kinematic_model() if self.backend == "numba" else None
        if km is not None and km.base_fixed and list(km.sole_ids) == self.feet:
            from . import kernels

            self._k, self._km = kernels, km
            self._cols = np.ascontiguousarray(km.cols, dtype=np.int64)
            self._R_frame_imu = np.ascontiguousarray(km.R_frame_imu, dtype=np.float64)
            self._nj = robot.nj
            self._out_size = kernels.kin_out_size(len(self.feet), robot.nj)
            self._frames, self._leg = km.sensor_frames, kernels.leg_kinematics  # bound once (hot path)
            ch = km.chain()  # compiled forward kinematics instead of Pinocchio, when the joints allow it
            if ch is not None and ch.nv == len(self._cols):
                self._chain = ch
                self._meas = kernels.measure
                self._meas_work = np.empty(kernels.measure_work_size(ch.nv + 1, ch.n_frames, ch.nv))
        self.set_encoder_steps(None)

    def set_encoder_steps(self, steps_rad) -> None:
        """The encoders' quantisation steps (nj,) rad found in the log (0: not quantised; None: none known):
        each joint's variance becomes ``max(encoder_noise_rad^2, step^2 / 12)`` (``var_q``, (nj,) rad^2)."""
        from .encoders import encoder_variance

        self.var_q = encoder_variance(self.noise.encoder_noise_rad, steps_rad, self.robot.nj)
        self._var_q = self.var_q if np.ptp(self.var_q) > 0 else float(self.var_q[0]) if len(self.var_q) else 0.0
        if self._k is not None:  # the compiled kinematics: one variance, or per reduced joint (var_q < 0)
            self._var_u = -1.0 if np.ndim(self._var_q) else float(self._var_q)
            self._var_r = np.ascontiguousarray(self.var_q[self._cols], dtype=np.float64)
            if self._chain is not None:  # the leg's constants for kernels.measure, in one array
                self._leg_f = np.concatenate([self._R_frame_imu.ravel(), self._floor.ravel(), self._var_r])

    def measure(self, q_j: np.ndarray) -> KinematicsFrame:
        """The IMU mount and every foot's pose relative to the IMU frame, for joint positions ``q_j`` (nj,)
        rad in ``robot.joint_names`` order."""
        if self._k is not None:
            return self._measure_compiled(q_j)
        feet_k, imu = self.robot.sensor_kinematics(q_j, jacobians=True)
        R_bi, p_bi = imu.R_bf, imu.p_bf
        R_ib = R_bi.T
        Ji_lin, Ji_ang = imu.J_bf[:3], imu.J_bf[3:]
        out = {}
        for k, fk in feet_k.items():
            d = fk.p_bf - p_bi
            p_if = R_ib @ d
            R_if = R_ib @ fk.R_bf
            J = np.empty((6, fk.J_bf.shape[1]))
            J[:3] = R_ib @ (fk.J_bf[:3] - Ji_lin + so3.skew(d) @ Ji_ang)
            J[3:] = fk.R_bf.T @ (fk.J_bf[3:] - Ji_ang)
            Sigma = ((J * self._var_q) @ J.T if np.ndim(self._var_q) else self._var_q * (J @ J.T)) + self._floor
            out[k] = FootMeasurement(R_if=R_if, p_if=p_if, Sigma=Sigma, flat=self.flat[k], J_q=J)
        return KinematicsFrame(R_bi=R_bi, p_bi=p_bi, feet=out)

    def _measure_compiled(self, q_j: np.ndarray) -> "CompiledFrame":
        """:meth:`measure` in compiled code into one buffer: the frame poses and Jacobians from the compiled
        forward kinematics (:mod:`serow_lcd.robot.chain`) and the measurements from them in one kernel
        (:func:`serow_lcd.estimation.kernels.measure`), or, for a model the chain cannot hold, Pinocchio's
        frames turned into the measurements by :func:`serow_lcd.estimation.kernels.leg_kinematics`; the feet's
        :class:`FootMeasurement` views are built only when asked for (:class:`CompiledFrame`)."""
        if q_j.__class__ is not np.ndarray or q_j.dtype != np.float64:
            q_j = np.asarray(q_j, dtype=np.float64)
        if q_j.shape != (self._nj,):
            raise ValueError(f"q_j has shape {q_j.shape}, expected ({self._nj},)")
        out = np.empty(self._out_size)
        ch = self._chain
        if ch is not None:  # the frames from the compiled forward kinematics (robot.chain), one call
            self._meas(q_j, ch.ints, ch.floats, self._cols, self._leg_f, self._var_u, self._meas_work, out)
        else:
            HM, JJ = self._frames(q_j)
            self._leg(HM, JJ, self._cols, self._nj, self._R_frame_imu, self._var_u, self._var_r, self._floor, out)
        return CompiledFrame(out, self)

    @staticmethod
    def relative_pose(robot, q_j: np.ndarray) -> dict:
        """Reference (no Jacobian) computation of every foot's ``(R_if, p_if)``: used by the tests to check
        :meth:`measure`'s Jacobians by finite differences."""
        feet_k, imu = robot.sensor_kinematics(q_j, jacobians=False)
        return {k: (imu.R_bf.T @ f.R_bf, imu.R_bf.T @ (f.p_bf - imu.p_bf)) for k, f in feet_k.items()}


def predict_foot_in_imu(R_wi, p_wi, R_wf, p_wf):
    """The measurement function h(x): the sole pose in the IMU frame from world poses,
    ``(R_wi^T R_wf, R_wi^T (p_wf - p_wi))``."""
    return R_wi.T @ R_wf, R_wi.T @ (p_wf - p_wi)


def foot_from_kinematics(R_wi, p_wi, m: FootMeasurement):
    """A foot's world pose from the IMU pose and its kinematic measurement (used for (re-)anchoring)."""
    return R_wi @ m.R_if, p_wi + R_wi @ m.p_if


def contact_random_walk_var(noise: "NoiseParams", dt: float, w: float) -> tuple[float, float]:
    """Variances (m^2, rad^2) of a foot's contact-pose random walk over ``dt`` s at contact weight ``w``
    (:func:`contact_scale`): ``rw_p^2 dt / w`` for the position, ``rw_theta^2 dt / w`` for the orientation of a
    flat foot. The EKF adds them to its process noise; the graph uses them between keyframes."""
    return (noise.contact_position_rw_m_sqrt_s ** 2 * dt / w, noise.contact_orientation_rw_rad_sqrt_s ** 2 * dt / w)


def initial_imu_state(R_wb: np.ndarray, p_wb: np.ndarray, v_wb: np.ndarray, R_bi: np.ndarray, p_bi: np.ndarray,
                      omega_i: np.ndarray):
    """The IMU-frame state ``(R_wi, p_wi, v_wi)`` of a base state: the pose through the mount
    (:func:`serow_lcd.geometry.frames.base_to_imu`) and ``v_wi = v_wb + R_wi (omega_i x R_bi^T p_bi)``, the
    lever-arm velocity of the IMU at the bias-free angular rate ``omega_i`` rad/s (IMU frame); the mount's own
    rate (torso joints moving) is neglected at the first sample. Every estimator starts from this."""
    R_wi, p_wi = base_to_imu(R_wb, p_wb, R_bi, p_bi)
    v_wi = np.asarray(v_wb, dtype=float) + R_wi @ np.cross(omega_i, R_bi.T @ p_bi)
    return R_wi, p_wi, v_wi


def base_outputs(R_wi, p_wi, v_wi, omega_i, R_bi, p_bi, p_ib_dot, P15):
    """Base pose, velocity and covariance diagonal from the IMU-frame state (vectorised over N rows).

    ``R_wb = R_wi R_bi^T``, ``p_wb = p_wi + R_wi p_ib`` with ``p_ib = -R_bi^T p_bi``, and
    ``v_wb = v_wi + R_wi (omega_i x p_ib + dp_ib/dt)``. The covariance diagonal is ``diag(T P15 T^T)`` with
    T the Jacobian of the base-state error ``[theta_b, p_wb, v_wb, b_g, b_a]`` (theta_b a right perturbation
    of R_wb) with respect to the IMU-state error: ``theta_b = R_bi theta_i``,
    ``dp_wb = dp - R_wi [p_ib]x theta_i``, ``dv_wb = dv - R_wi [lever]x theta_i + R_wi [p_ib]x db_g``."""
    R_ib = np.swapaxes(R_bi, 1, 2)
    p_ib = -np.einsum("nij,nj->ni", R_ib, p_bi)
    R_wb = R_wi @ R_ib
    p_wb = p_wi + np.einsum("nij,nj->ni", R_wi, p_ib)
    lever = _cross_rows(omega_i, p_ib) + p_ib_dot
    v_wb = v_wi + np.einsum("nij,nj->ni", R_wi, lever)
    T = base_error_jacobian(R_wi, R_bi, p_ib, lever)
    cov = np.einsum("nij,njk,nik->ni", T, P15, T)
    return R_wb, p_wb, v_wb, cov


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N,3) arrays (np.cross has a large fixed cost for small N)."""
    return a[:, [1, 2, 0]] * b[:, [2, 0, 1]] - a[:, [2, 0, 1]] * b[:, [1, 2, 0]]


def base_error_jacobian(R_wi, R_bi, p_ib, lever) -> np.ndarray:
    """T (N,15,15): the base-state error from the IMU-state error (see :func:`base_outputs`)."""
    n = len(R_wi)
    T = np.zeros((n, NB, NB))
    T[:, np.arange(NB), np.arange(NB)] = 1.0
    T[:, TH, TH] = R_bi
    Sp = R_wi @ so3.skews(p_ib)
    T[:, P, TH] = -Sp
    T[:, V, TH] = -R_wi @ so3.skews(lever)
    T[:, V, BG] = Sp
    return T


