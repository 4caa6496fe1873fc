"""Contact-aware error-state EKF on SO(3): base IMU strapdown, leg kinematics, probability-scaled contacts.

State (nominal): the IMU frame's orientation ``R_wi``, position ``p_wi`` m and velocity ``v_wi`` m/s in the
world, the gyro bias ``b_g`` rad/s and accel bias ``b_a`` m/s^2 (IMU frame), and per foot its contact pose
in the world: ``p_wf`` m and, for flat feet, ``R_wf``. The base pose is the IMU pose through the IMU mount
from the robot model (torso joints included), see :mod:`serow_lcd.estimation.models`.

Error state (a vector space): ``[dtheta (3), dp (3), dv (3), db_g (3), db_a (3)]`` and per foot
``[dp_f (3), dtheta_f (3, flat feet only)]``, with right perturbations on SO(3) (``R = R_hat exp(dtheta)``)
and additive errors elsewhere.

* Prediction (every IMU sample, the reading held from its stamp and interpolated to the interval middle
  when the next one is known): ``R <- R exp((w - b_g) dt)``, ``v <- v + (R (a - b_a) + g) dt``,
  ``p <- p + v dt + (R (a - b_a) + g) dt^2/2``; biases and contact poses are random walks, a foot's contact
  random walk scaled by ``1/w(p)`` (models.contact_scale).
* Update (every joint sample): each foot's pose relative to the IMU frame from forward kinematics, its noise
  the encoder noise through the leg (and torso) Jacobian, scaled by ``1/w(p)``. A foot whose weight rises
  through 0.5 (touchdown) is first re-anchored at its kinematic pose, its covariance rebuilt from the base's.
* Joseph-form update; the covariance is symmetrised and checked positive definite (Cholesky) after every
  update, and every input is checked finite before it touches the state.
* Degraded inputs (:mod:`serow_lcd.estimation.degraded`, option ``faults``): past ``imu_gap_s`` without an
  IMU sample the state is propagated by the constant-velocity model with widening covariance (the legs
  carry it; the lowest sole is the stance foot when the source trusts none); after a joint gap every foot
  is re-anchored; intervals propagated with a saturated reading get extra process noise.

Compute back ends (``backend=``, :mod:`serow_lcd.jit`): ``numpy``, the reference written below, and ``numba``,
the same maths in compiled kernels (:mod:`serow_lcd.estimation.kernels`: a clean IMU sample in one call,
the slip gate's tests, the update with injection and checks, the mount velocity and the gate's posterior,
the estimate; in the batch :meth:`ContactEKF.run`, a stretch of plain IMU samples between kinematic updates
with its rows in one call; samples with a fault take the Python path), the two equal to 1e-9
(tests/unit/test_backends.py). Both
keep the nominal state and the covariance in one packed vector; ``R``, ``p``, ``v``, ``bg``, ``ba``,
``Pc`` and the feet's ``pf[f]``, ``Rf[f]`` are views into it (assigning one writes into its view).

filterpy: its KalmanFilter adds the correction to the state (``x <- x + K y``) and has no hook for an SO(3)
injection or reset, so it cannot hold this filter's nominal state. It does fit the *error state*, which is a
vector space with zero prior mean at every step: the covariance propagation (``filterpy.kalman.predict``)
and the Joseph-form measurement update (``filterpy.kalman.update``) run there. The nominal state, the
injection ``x_hat ⊕ dx`` on SO(3), the reset Jacobian and the re-anchoring are done here, where filterpy
does not fit.
"""
from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import update as kf_update

from ..errors import ConfigError, LogError
from ..geometry import so3
from ..geometry.frames import GRAVITY_W
from ..jit import resolve_backend
from .base import (
    EstimationError,
    Estimator,
    EstimatorInputs,
    ImuSample,
    InitialState,
    KinematicsSample,
    Trajectory,
    initial_state,
    register_estimator,
)
from .degraded import (
    FaultParams,
    blind_readings,
    held_error_q,
    saturated_samples,
    support_foot,
    white_noise_q,
)
from .layout import O_BA, O_BG, O_COV, O_OM, O_P, O_PIBD, O_R, O_V, layout
from .models import (
    BA,
    BG,
    NB,
    TH,
    CompiledFrame,
    LegKinematics,
    NoiseParams,
    P,
    V,
    base_outputs,
    contact_random_walk_var,
    contact_scale,
    initial_imu_state,
)
from .schedule import RateScheduler

_I3, _I15 = np.eye(3), np.eye(NB)  # copied, never written
_F64 = np.dtype(np.float64)


def _state_view(name: str, doc: str) -> property:
    """An attribute that is a fixed view into the packed state: reading gives the view, assigning writes
    into it (so the compiled kernels, which work on the packed vector, always see the current value)."""
    attr = "_v_" + name

    def set_(self, value):
        getattr(self, attr)[...] = value

    return property(operator.attrgetter(attr), set_, doc=doc)


class _Views(dict):
    """{foot: fixed view into the packed state}; assigning an item writes into its view."""

    def __setitem__(self, key, value):
        dict.__getitem__(self, key)[...] = value


@dataclass
class BaseEstimate:
    """The current base estimate: ``t_ns``, ``R_wb``, ``p_wb`` m, ``v_wb`` m/s (world), ``cov_diag`` (15,)
    (columns base.COV_COLUMNS), ``b_g`` rad/s, ``b_a`` m/s^2."""

    t_ns: int
    R_wb: np.ndarray
    p_wb: np.ndarray
    v_wb: np.ndarray
    cov_diag: np.ndarray
    b_g: np.ndarray
    b_a: np.ndarray


@register_estimator("ekf")
class ContactEKF(Estimator):
    """The contact-aware error-state EKF (see the module docstring).

    Options (keyword arguments): ``noise`` (a :class:`NoiseParams`, default from the robot config),
    ``use_mocap_init`` (default True), ``sigma_bg0_rad_s`` / ``sigma_ba0_m_s2`` initial bias std,
    ``max_substep_s`` the longest single prediction step (longer gaps are split), ``check_spd`` (default True),
    ``kin_update_hz``: run the kinematic update at most at this rate (default 100 Hz; None: every joint
    sample). On the 60 s simulated walks 100 Hz costs about half the CPU of every 500 Hz joint sample at a
    position accuracy level with it (every sample better on three of four walks, worse on ice; the
    kinematic errors are correlated in time, and 500 "independent" measurements a second make the filter
    over-confident): bench/eval_kin_rate.py, docs/estimation.md.
    ``backend``: ``numpy`` (the reference) or ``numba`` (compiled kernels); default
    :func:`serow_lcd.jit.resolve_backend` (``$SEROW_LCD_BACKEND``, else numba when installed).
    Slip gate (:meth:`_gate`): ``gate`` its chi-square level (default 0.999; None: off), ``gate_release`` the
    level a gated foot must fall below to rejoin (default 0.9), ``slip_speed_floor_m_s`` the velocity-model
    floor (default 0.02 m/s), ``max_all_gated_s`` the longest time the only trusted foot may be gated
    (default 0.1 s).
    Faults (:mod:`serow_lcd.estimation.degraded`): ``faults`` a :class:`FaultParams`, a dict of its fields or
    ``"off"``: IMU gaps are bridged by the constant-velocity model with widening covariance, the feet are
    re-anchored when the kinematics return after a gap, saturated IMU samples get extra process noise.
    """

    name = "ekf"
    R = _state_view("R", "R_wi (3,3), the IMU orientation in the world")
    p = _state_view("p", "p_wi (3,) m")
    v = _state_view("v", "v_wi (3,) m/s (world)")
    bg = _state_view("bg", "gyro bias b_g (3,) rad/s (IMU frame)")
    ba = _state_view("ba", "accel bias b_a (3,) m/s^2 (IMU frame)")
    _omega = _state_view("_omega", "the latest bias-free angular rate omega_i (3,) rad/s (IMU frame)")
    _p_ib_dot = _state_view("_p_ib_dot", "dp_ib/dt (3,) m/s, the IMU mount's velocity in the IMU frame")
    Pc = _state_view("Pc", "the error-state covariance (n,n)")

    def __init__(self, robot, weighting: str = "prob", noise: NoiseParams | None = None, use_mocap_init: bool = True,
                 sigma_bg0_rad_s: float = 0.005, sigma_ba0_m_s2: float = 0.05, max_substep_s: float = 0.005,
                 check_spd: bool = True, kin_update_hz: float | None = 100.0, gate: float | None = 0.999,
                 slip_speed_floor_m_s: float = 0.02, gate_release: float = 0.9,
                 max_all_gated_s: float = 0.1, faults=None, backend: str | None = None, **options):
        if kin_update_hz is not None and not kin_update_hz > 0:
            raise ConfigError(f"ekf: kin_update_hz must be positive, got {kin_update_hz}")
        if gate is not None and not 0.0 < gate < 1.0:
            raise ConfigError(f"ekf: gate must be a probability in (0, 1) or None (off), got {gate}")
        super().__init__(robot, weighting, **options)
        self.noise = noise or NoiseParams.from_robot(robot)
        self.backend = resolve_backend(backend)
        self.kin = LegKinematics(robot, self.noise, backend=self.backend)
        self.use_mocap_init = use_mocap_init
        self.sigma_bg0, self.sigma_ba0 = sigma_bg0_rad_s, sigma_ba0_m_s2
        self.max_substep_s = max_substep_s
        self.check_spd = check_spd
        self.kin_update_hz = kin_update_hz
        self.gate = gate
        self.slip_speed_floor = float(slip_speed_floor_m_s)
        self.max_all_gated_s = float(max_all_gated_s)
        self._kin_period_ns = int(1e9 / kin_update_hz) if kin_update_hz else 0
        self._kin_schedule = RateScheduler(kin_update_hz)
        self.feet = list(robot.feet)
        self.flat = dict(self.kin.flat)
        self.off = {}
        n = NB
        for f in self.feet:
            self.off[f] = n
            n += 6 if self.flat[f] else 3
        self.n = n
        if gate is not None:
            from scipy.stats import chi2

            self._gate_d2, self._release_d2 = float(chi2.ppf(gate, 3)), float(chi2.ppf(gate_release, 3))
        self._I3 = np.eye(3)
        self._diag = np.arange(n)
        self._q_shape = (robot.nj,)
        # the feet's rows of the process-noise diagonal (qd[NB:]): per foot (its position rows, its orientation
        # rows or None), the foot of each row, the variances at weight 1
        self._q_blocks = [(slice(self.off[f] - NB, self.off[f] - NB + 3),
                           slice(self.off[f] - NB + 3, self.off[f] - NB + 6) if self.flat[f] else None)
                          for f in self.feet]
        self._q_foot = np.repeat(np.arange(len(self.feet)), [6 if self.flat[f] else 3 for f in self.feet])
        self._q_unit = np.zeros(n - NB)
        # the process-noise diagonal (n,), written in place (_process_noise; callers never keep it)
        self._q_key, self._qd, self._q_dt, self._q_w = None, np.zeros(n), None, None
        self._q_feet = self._qd[NB:]
        self._H = None
        self._zero_x = np.zeros(n)
        self._sub_span, self._sub = None, None  # (interval ns) -> (substeps, their dt s): imu()'s cache
        self.faults = FaultParams.make(faults)
        fp = self.faults
        self._imu_gap_ns = int(fp.imu_gap_s * 1e9) if fp.imu_gap_s is not None else 0
        self._kin_gap_ns = int(fp.kin_gap_s * 1e9) if fp.kin_gap_s is not None else 0
        # error std of a saturated reading (run() sets it from the clipping level found in the log)
        self._sat_sigma = (fp.saturation_ratio * robot.config.accel_range_m_s2,
                           fp.saturation_ratio * robot.config.gyro_range_rad_s)
        self._init_storage()
        self._initialized = False

    # ----- state storage: one packed vector, named views into it
    def _init_storage(self) -> None:
        nf, n = len(self.feet), self.n
        self._L, size = layout(n, [self.off[f] for f in self.feet], [self.flat[f] for f in self.feet])
        self._S = S = np.zeros(size)
        self._v_R, self._v_p, self._v_v = S[O_R:O_R + 9].reshape(3, 3), S[O_P:O_P + 3], S[O_V:O_V + 3]
        self._v_bg, self._v_ba, self._v__omega = S[O_BG:O_BG + 3], S[O_BA:O_BA + 3], S[O_OM:O_OM + 3]
        self._v__p_ib_dot, self._v_Pc = S[O_PIBD:O_PIBD + 3], S[O_COV:O_COV + n * n].reshape(n, n)
        o_pf, o_rf = int(self._L[3]), int(self._L[4])
        self.pf = _Views({f: S[o_pf + 3 * i:o_pf + 3 * i + 3] for i, f in enumerate(self.feet)})
        self.Rf = _Views({f: S[o_rf + 9 * i:o_rf + 9 * i + 9].reshape(3, 3)
                          for i, f in enumerate(self.feet) if self.flat[f]})
        self._k = None
        if self.backend == "numba":
            from . import kernels as k

            self._k = k
            self._work = np.zeros(k.work_size(self.n, nf))
            self._scale = np.ones(nf)
        # kernels.kin_step: the compiled kinematics with the chain, its scalars in two small arrays
        self._fused = self._k is not None and self.kin._chain is not None
        if self._fused:
            k, nz = self._k, self.noise
            self._fa = fa = np.zeros(k.FA_SIZE)
            fa[k.FA_FLOOR2], fa[k.FA_GYRO_VAR], fa[k.FA_PMIN] = (self.slip_speed_floor ** 2,
                                                                 nz.gyro_noise_rad_s_sqrt_hz ** 2, nz.p_min)
            if self.gate is not None:
                fa[k.FA_GATE_D2], fa[k.FA_RELEASE_D2] = self._gate_d2, self._release_d2
            self._ia = ia = np.zeros(k.IA_SIZE, dtype=np.int64)
            ia[k.IA_SPD], ia[k.IA_BINARY], ia[k.IA_GATE] = self.check_spd, self.weighting == "binary", \
                self.gate is not None
            self._pv, self._wv = np.ones(nf), np.ones(nf)
            self._q_fi = np.ascontiguousarray(self._q_foot, dtype=np.int64)
        # the posterior the slip gate starts from: p_wi (3), R_wi (9), P_vv (9), per foot p_if (3)
        self._post_x = np.zeros(21 + 3 * nf)
        self._pib = np.zeros(3)  # the previous joint sample's p_ib (IMU mount, IMU frame), m
        self._test = np.zeros(nf, dtype=np.bool_)
        self._trust = np.zeros(nf, dtype=np.bool_)
        self._slip = np.zeros(nf, dtype=np.bool_)
        self._ratio = np.zeros(nf)
        self._limits = np.zeros(nf)

    # ----- initialisation
    def initialize(self, init: InitialState, b_a=None) -> None:
        """Start the filter at ``init`` (base pose and velocity, the gyro reading for the IMU's lever-arm
        velocity, joints for the IMU mount and the feet: :func:`serow_lcd.estimation.models.initial_imu_state`)."""
        frame = self.kin.measure(np.asarray(init.q_j, dtype=float))
        self._frame = frame
        self._mount = frame.mount if self._k is not None else None  # R_bi, p_bi for the compiled estimate
        R_bi, p_bi = frame.R_bi, frame.p_bi
        self.t = int(init.t_ns)
        self.bg = np.asarray(init.b_g, dtype=float).copy()
        self.R, self.p, self.v = initial_imu_state(init.R_wb, init.p_wb, init.v_wb, R_bi, p_bi,
                                                   np.asarray(init.omega_i, dtype=float) - self.bg)
        self.ba = np.zeros(3) if b_a is None else np.asarray(b_a, dtype=float).copy()
        self.Pc = np.zeros((self.n, self.n))
        self.Pc[TH, TH] = np.eye(3) * init.sigma_theta_rad ** 2
        self.Pc[P, P] = np.eye(3) * init.sigma_p_m ** 2
        self.Pc[V, V] = np.eye(3) * init.sigma_v_m_s ** 2
        self.Pc[BG, BG] = np.eye(3) * self.sigma_bg0 ** 2
        self.Pc[BA, BA] = np.eye(3) * self.sigma_ba0 ** 2
        self.w = {f: 1.0 for f in self.feet}
        for f in self.feet:
            self._anchor(f, frame.feet[f], 1.0)
        self._imu_prev = None  # (t_ns, omega, accel) of the latest IMU reading
        self._omega = np.zeros(3)
        self._pib_t = None  # stamp of self._pib (None: no previous joint sample to difference)
        self._p_ib_dot = np.zeros(3)
        self.counters = {"imu_samples": 0, "kin_updates": 0, "kin_skipped": 0, "reanchors": 0,
                         "gated": 0, "imu_gaps": 0, "imu_blind_s": 0.0, "kin_gaps": 0, "imu_saturated": 0}
        self._kin_schedule.reset()
        self._last_joint_ns = None  # latest joint sample, processed or decimated
        self._prev_sat = (False, False)
        self._blind = False
        self._support = None  # the stance foot assumed while the IMU is silent and no foot is trusted
        self._post_t = None  # stamp of the posterior in self._post_x (None: none the gate may use)
        self._trust[:] = False  # which feet were trusted then (per foot, in self.feet order)
        self._slip[:] = False  # which feet the gate found slipping (tested against the release level)
        self._all_gated_since = None
        self.gated_at = []  # (t_ns, foot) of every gated foot, for tools (bench/slip_gate.py)
        self._initialized = True

    # ----- streaming
    def step(self, sample) -> None:
        """Process one :class:`ImuSample` or :class:`KinematicsSample` (in time order): :meth:`imu` or
        :meth:`joints`."""
        if sample.__class__ is ImuSample or isinstance(sample, ImuSample):
            self.imu(sample.t_ns, sample.omega_i, sample.accel_i, sample.accel_saturated, sample.gyro_saturated)
        elif isinstance(sample, KinematicsSample):
            self.joints(sample.t_ns, sample.q_j, sample.p_stable)
        else:
            raise TypeError(f"ekf.step: unknown sample type {type(sample).__name__}")

    def imu(self, t_ns: int, omega_i, accel_i, accel_saturated: bool = False, gyro_saturated: bool = False) -> None:
        """One base-IMU sample (what :meth:`step` does with an :class:`ImuSample`): ``omega_i`` (3,) rad/s,
        ``accel_i`` (3,) m/s^2 specific force, IMU frame; the flags: the reading is clipped."""
        if not self._initialized:
            raise EstimationError("ekf: step() before initialize()")
        k = self._k
        if k is not None:  # compiled fast path: a float64 reading after one, no clipping, no gap
            w, a, prev, t = omega_i, accel_i, self._imu_prev, t_ns
            if (prev is not None and t > self.t and w.__class__ is a.__class__ is np.ndarray
                    and w.dtype is a.dtype is _F64 and w.shape == a.shape == (3,)
                    and not (accel_saturated or gyro_saturated or self._prev_sat[0] or self._prev_sat[1])
                    and not (self._imu_gap_ns and t - prev[0] > self._imu_gap_ns)):
                nsub, dt, qd = self._substeps(t - self.t)
                span = t - prev[0]
                alpha = (0.5 * (self.t + t) - prev[0]) / span if span > 0 else 1.0
                if k.imu_step(self._S, self._L, qd, nsub, dt, prev[1], prev[2], w, a, alpha):
                    self._reject_imu(t_ns, omega_i, accel_i)
                self.t = int(t)
                self._imu_prev = (t, w, a)
                self._blind = False
                self.counters["imu_samples"] += 1
                return
        w, a = omega_i, accel_i
        if not (len(w) == 3 and len(a) == 3 and all(math.isfinite(x) for x in w) and all(math.isfinite(x) for x in a)):
            self._reject_imu(t_ns, omega_i, accel_i)
        w, a = np.asarray(w, dtype=float), np.asarray(a, dtype=float)
        prev = self._imu_prev
        if t_ns < self.t:
            if self.counters["imu_samples"] == 0:  # readings from before the initial time: keep the latest
                self._imu_prev = (t_ns, w, a)
                return
            raise EstimationError(f"ekf: IMU sample at t = {t_ns} ns is older than the filter time {self.t} ns")
        sat = (accel_saturated, gyro_saturated)
        if t_ns > self.t:
            if prev is not None and self._imu_gap_ns and t_ns - prev[0] > self._imu_gap_ns:
                self._advance_without_imu(t_ns)  # the IMU returns: no reading bridges the gap
            else:
                if prev is None:
                    wm, am = w, a
                else:
                    tm = 0.5 * (self.t + t_ns)
                    span = t_ns - prev[0]
                    alpha = (tm - prev[0]) / span if span > 0 else 1.0
                    wm = prev[1] + alpha * (w - prev[1])
                    am = prev[2] + alpha * (a - prev[2])
                t_from = self.t
                self._propagate(t_ns, wm, am)
                if sat[0] or sat[1] or self._prev_sat[0] or self._prev_sat[1]:
                    self._saturation_noise((t_ns - t_from) * 1e-9, sat, self._prev_sat)
        if sat[0] or sat[1]:
            self.counters["imu_saturated"] += 1
        self._imu_prev = (t_ns, w, a)
        self._prev_sat = sat
        self._blind = False
        self._omega = w - self.bg
        self.counters["imu_samples"] += 1

    def _substeps(self, span_ns: int):
        """``(nsub, dt, qd)`` of the compiled IMU paths for an interval of ``span_ns``: substeps of at most
        ``max_substep_s`` (cached on the previous interval's length) and their process noise (the cache of
        :meth:`_process_noise` checked here: the usual case, no call)."""
        if span_ns == self._sub_span:
            nsub, dt = self._sub
        else:
            dt_total = span_ns * 1e-9
            nsub = max(1, math.ceil(dt_total / self.max_substep_s - 1e-9))
            dt = dt_total / nsub
            self._sub_span, self._sub = span_ns, (nsub, dt)
        qd = self._qd if dt == self._q_dt and self.w is self._q_w else self._process_noise(dt)
        return nsub, dt, qd

    @staticmethod
    def _reject_imu(t_ns, w, a) -> None:
        raise LogError(f"base_imu sample at t = {t_ns} ns is not finite or not 3-D "
                       f"(omega {list(w)}, accel {list(a)}); rejected")

    # ----- degraded inputs (serow_lcd.estimation.degraded)
    def _advance_without_imu(self, t_ns: int) -> None:
        """Propagate to ``t_ns`` with no new IMU reading: the latest one held for ``imu_gap_s`` after its
        stamp, the constant-velocity model with widening covariance past that (a blind interval)."""
        t_prev, w, a = self._imu_prev
        gap = self._imu_gap_ns
        if not gap or t_ns - t_prev <= gap:
            dt = (t_ns - self.t) * 1e-9
            self._propagate(t_ns, w, a)
            self._saturation_noise(dt, self._prev_sat)
            return
        t_hold = t_prev + gap
        if self.t < t_hold:
            dt = (t_hold - self.t) * 1e-9
            self._propagate(t_hold, w, a)
            self._saturation_noise(dt, self._prev_sat)
        dt = (t_ns - self.t) * 1e-9
        if dt <= 0:
            return
        if not self._blind:
            self._blind = True
            self.counters["imu_gaps"] += 1
        fp = self.faults
        w_m, a_m = blind_readings(self.R, self.bg, self.ba)
        self._propagate(t_ns, w_m, a_m)
        self._add_base_noise(white_noise_q(dt, fp.blind_accel_m_s2_sqrt_hz, fp.blind_gyro_rad_s_sqrt_hz))
        self._omega = np.zeros(3)
        self.counters["imu_blind_s"] += dt

    def _saturation_noise(self, dt: float, *flags) -> None:
        """Extra process noise over ``dt`` s propagated with a reading from a saturated sample (``flags``:
        (accel, gyro) saturated of the samples the reading came from)."""
        acc = any(f[0] for f in flags)
        gyr = any(f[1] for f in flags)
        if (acc or gyr) and dt > 0:
            self._add_base_noise(held_error_q(dt, self._sat_sigma[0] if acc else 0.0,
                                              self._sat_sigma[1] if gyr else 0.0))

    def _add_base_noise(self, Q9: np.ndarray) -> None:
        """Add process noise (9,9) on ``[theta, p, v]`` to the covariance."""
        self.Pc[:9, :9] += Q9

    def _after_kin_gap(self, frame, weights) -> None:
        """The kinematics return after a silence: a foot that may have stepped meanwhile is re-anchored at its
        new kinematic pose (the returning kinematics are a new anchor, not a measurement of the old one). A
        foot trusted before and after the gap whose kinematic position agrees with its anchor (within three
        times the state's position uncertainty plus 1 cm) keeps it: it stood still, and its anchor is what holds
        the base, above all when the IMU fell silent too (a logger stall stops every stream at once)."""
        sig = math.sqrt(max(float(np.trace(self.Pc[P, P])), 0.0))
        for f in self.feet:
            m = frame.feet[f]
            r = float(np.linalg.norm(self.p + self.R @ m.p_if - self.pf[f]))
            if self.w[f] >= 0.5 and weights[f] >= 0.5 and r <= 3.0 * sig + 0.01:
                continue
            self._anchor(f, m, weights[f])
        self._post_t = None  # no slip-gate velocity across the gap
        self.counters["kin_gaps"] += 1

    def joints(self, t_ns: int, q_j, p_stable: dict) -> None:
        """One joint-encoder sample (what :meth:`step` does with a :class:`KinematicsSample`): ``q_j`` (nj,)
        rad in ``robot.joint_names`` order, ``p_stable`` {foot: P(stable)} (a foot missing: 1)."""
        if not self._initialized:
            raise EstimationError("ekf: step() before initialize()")
        q = q_j
        if q.__class__ is not np.ndarray or q.dtype is not _F64:
            q = np.asarray(q, dtype=float)
        # q.q is finite when every joint is (the exact test only when it is not)
        if q.shape != self._q_shape or not (math.isfinite(q.dot(q)) or np.all(np.isfinite(q))):
            raise LogError(f"joints sample at t = {t_ns} ns is not finite or has {q.size} joints "
                           f"(robot has {self.robot.nj}); rejected")
        feet = self.feet
        get = p_stable.get
        ps = [get(f, 1.0) for f in feet]
        for f, pv in zip(feet, ps):
            if not -1e-9 <= pv <= 1.0 + 1e-9:  # NaN fails too
                raise LogError(f"contact probability of foot '{f}' at t = {t_ns} ns is {pv}, not in [0, 1]; rejected")
        t = t_ns
        if t < self.t:
            return  # before the initial time
        kin_gap = self._kin_gap(t)
        if not self._scheduled(t, kin_gap):
            return  # decimated: the kinematic update runs at kin_update_hz (schedule.RateScheduler)
        if t > self.t and self._imu_prev is not None:
            self._advance_without_imu(t)
        if kin_gap:
            self._pib_t = None  # no mount velocity differenced across the gap
        # IMU-mount velocity (torso joints), backward difference between joint samples
        pib_dt = (t - self._pib_t) * 1e-9 if self._pib_t is not None and t > self._pib_t else 0.0
        self._pib_t = t
        if not (self._fused and not (self._blind or kin_gap) and self._kin_step(q, ps, pib_dt)):
            # the step-by-step path (a touchdown, a joint gap, a silent IMU, no compiled kinematics)
            weighting, p_min = self.weighting, self.noise.p_min
            weights = {f: contact_scale(pv, weighting, p_min) for f, pv in zip(feet, ps)}
            self._kin_update_steps(q, weights, self.w, pib_dt, kin_gap)
            self._trust_from(weights)
        self.counters["kin_updates"] += 1
        self._post_t = self.t

    def _kin_step(self, q: np.ndarray, ps: list, pib_dt: float) -> bool:
        """The kinematic update with the IMU alive and no joint gap in one compiled call
        (:func:`kernels.kin_step`: the weights of the probabilities ``ps``, the gate's tests, the measurement,
        the gate's ratios, the update; what :meth:`_kin_update_steps` does then, the same arithmetic), the
        gate's decision in Python when a tested foot fails. False, with nothing done, at a touchdown (a weight
        crossing 0.5 upwards: the re-anchoring is the step-by-step path's)."""
        feet, k, kin, w_prev = self.feet, self._k, self.kin, self.w
        pv, wv, fa, ia = self._pv, self._wv, self._fa, self._ia
        for i, f in enumerate(feet):
            pv[i] = ps[i]
            wv[i] = w_prev[f]
        usable = self.gate is not None and self._post_usable()
        fa[k.FA_VAR_U] = kin._var_u  # (set_encoder_steps may change it)
        fa[k.FA_GATE_DT] = (self.t - self._post_t) * 1e-9 if usable else 1.0
        fa[k.FA_PIB_DT] = pib_dt
        ia[k.IA_USABLE] = usable
        ia[k.IA_QD] = self._q_dt is not None  # the process noise's cache holds a step's entries to update
        ch = kin._chain
        out = np.empty(kin._out_size)
        status = k.kin_step(q, ch.ints, ch.floats, kin._cols, kin._leg_f, kin._meas_work, out, self._S, self._L,
                            self._work, self._post_x, self._pib, pv, wv, self._trust, self._slip, self._test,
                            self._limits, self._ratio, self._scale, kin.var_q, self._qd, self._q_unit, self._q_fi,
                            fa, ia)
        if status == k.STATUS_TOUCHDOWN:
            return False
        self._support = None
        frame = CompiledFrame(out, kin)
        self._frame = frame
        self._mount = frame.mount
        if status == k.STATUS_GATE:  # a tested foot moved: the gate decides (re-anchors), then the update
            weighting, p_min = self.weighting, self.noise.p_min
            weights = {f: contact_scale(pv, weighting, p_min) for f, pv in zip(feet, ps)}
            if weights != w_prev:
                self.w = weights
            test = self._test
            tested = [(i, f) for i, f in enumerate(feet) if test[i]]
            gated = self._gate_decide(frame, tested, int(ia[k.IA_TRUSTED]), self._ratio.tolist())
            self._compiled_update(frame, weights, gated, pib_dt)
            self._trust_from(weights)
            return True
        if ia[k.IA_CHANGED]:  # a new weights object only when a weight changed (the process noise is cached on it)
            self._weights_from_kernel(wv, bool(ia[k.IA_QD]))
        if self.gate is not None:
            self._all_gated_since = None  # every tested foot stood still (the gate's usual case)
        if status:
            self._raise_status(status)
        return True

    def _compiled_update(self, frame, weights: dict, gated, pib_dt: float) -> None:
        """:func:`kernels.kin_update` with the feet of the compiled ``frame`` at their ``weights``, a ``gated``
        foot's rows dropped (covariance x 1e6: it was just re-anchored at this very measurement, it carries no
        information now); a failure raises."""
        sc = self._scale
        for i, f in enumerate(self.feet):
            sc[i] = 1e6 if f in gated else 1.0 / weights[f]
        status = self._k.kin_update(self._S, self._L, frame.buf, sc, self._work, self.check_spd, self._post_x,
                                    self._pib, pib_dt)
        if status:
            self._raise_status(status)

    def _kin_update_steps(self, q: np.ndarray, weights: dict, w_prev: dict, pib_dt: float, kin_gap: bool) -> None:
        """The kinematic update step by step: the measurement, the blind-support foot, the re-anchoring after a
        gap or at a touchdown, the slip gate, the update (compiled or numpy)."""
        feet = self.feet
        frame = self.kin.measure(q)
        self._frame = frame
        if self._k is not None:
            self._mount = frame.mount
        if self._blind and self.faults.blind_support_weight and max(weights.values()) < 0.5:
            # no IMU and no trusted foot: the robot is carried by its stance foot (walking has no flight phase)
            f = self._support = support_foot(self.R, frame, self._support, self.faults.blind_support_switch_m)
            weights[f] = max(weights[f], self.faults.blind_support_weight)
        else:
            self._support = None
        if kin_gap:
            self._after_kin_gap(frame, weights)
        for f in feet:
            if weights[f] >= 0.5 > w_prev[f]:
                self._anchor(f, frame.feet[f], weights[f])
                self.counters["reanchors"] += 1
        # a new weights object only when a weight changed (the process noise is cached on its identity)
        if weights != w_prev:
            self.w = weights
        k = self._k
        if k is not None and frame.__class__ is CompiledFrame:
            # compiled: the gate's tests, the update, the mount velocity and the posterior in two kernels
            gated = self._gate(frame, weights) if self.gate is not None and not self._blind else ()
            self._compiled_update(frame, weights, gated, pib_dt)
        else:
            p_ib = -frame.R_bi.T @ frame.p_bi
            if pib_dt > 0.0:
                self._p_ib_dot = (p_ib - self._pib) / pib_dt
            self._pib[:] = p_ib
            self._update(frame, weights)
            px = self._post_x
            px[0:3], px[3:12], px[12:21] = self.p, self.R.ravel(), self.Pc[V, V].ravel()
            for i, f in enumerate(self.feet):
                px[21 + 3 * i:24 + 3 * i] = frame.feet[f].p_if

    def kin_update_due(self, t_ns: int) -> bool:
        """Whether a valid joint sample at ``t_ns`` would run a kinematic update now (what :meth:`joints` would
        decide: the rate scheduler, or a joint gap; nothing changes). True before :meth:`initialize`."""
        if not self._initialized:
            return True
        if t_ns < self.t:
            return False
        return self._kin_gap(t_ns) or self._kin_schedule.would_trigger(t_ns)

    def _kin_gap(self, t_ns: int) -> bool:
        """Whether a joint sample at ``t_ns`` ends a joint gap (more than ``kin_gap_s`` after the latest one)."""
        last = self._last_joint_ns
        return bool(self._kin_gap_ns and last is not None and t_ns - last > self._kin_gap_ns)

    def _post_usable(self) -> bool:
        """Whether the slip gate may test against the posterior of the previous kinematic update: one exists,
        before the filter time and at most three update periods (or 6 ms) before it."""
        post_t = self._post_t
        return post_t is not None and post_t < self.t <= post_t + 3 * max(self._kin_period_ns, 2_000_000)

    def _trust_from(self, weights: dict) -> None:
        """The feet trusted at this update (weight at least 0.5), for the next update's slip gate."""
        trust = self._trust
        for i, f in enumerate(self.feet):
            trust[i] = weights[f] >= 0.5

    def _weights_from_kernel(self, wv: np.ndarray, qd_written: bool) -> None:
        """Adopt the weights a kernel committed (``wv``, in ``self.feet`` order) when they changed: a new weights
        object, and, when the kernel wrote the feet's process noise for them (``qd_written``), the process
        noise's cache keyed on it."""
        wd = dict(zip(self.feet, wv.tolist()))
        if wd != self.w:
            self.w = wd
            if qd_written:
                self._q_w, self._q_key = wd, tuple(wd.values())

    def _scheduled(self, t_ns: int, kin_gap: bool = False) -> bool:
        """A valid joint sample at ``t_ns`` (not before the filter time) meets the rate scheduler: its stamp
        becomes the latest joint sample's; True when it triggers an update (always after a joint gap), else it
        is counted as skipped (decimated: it changes nothing else)."""
        self._last_joint_ns = t_ns
        if self._kin_schedule.ready(t_ns) or kin_gap:
            return True
        self.counters["kin_skipped"] += 1
        return False

    # ----- prediction
    def _propagate(self, t_ns: int, w_m: np.ndarray, a_m: np.ndarray, q_extra: np.ndarray | None = None) -> None:
        """Predict from the filter time to ``t_ns`` with the readings ``w_m`` rad/s, ``a_m`` m/s^2 held, in
        substeps of at most ``max_substep_s``. ``q_extra`` (n,): extra process-noise variance per second on
        the error-state diagonal (e.g. inflated IMU noise around a saturated reading), added over each
        substep as ``q_extra * dt``."""
        dt_total = (t_ns - self.t) * 1e-9
        nsub = max(1, math.ceil(dt_total / self.max_substep_s - 1e-9))
        dt = dt_total / nsub
        if self._k is not None:
            qd = self._process_noise(dt)
            if q_extra is not None:
                qd = qd + np.asarray(q_extra, dtype=float) * dt
            self._k.predict(self._S, self._L, qd, nsub, dt, w_m, a_m)
        else:
            for _ in range(nsub):
                self._predict(dt, w_m, a_m, q_extra)
        self.t = int(t_ns)

    @staticmethod
    def nominal_step(R, p, v, bg, ba, dt: float, w_m, a_m):
        """One strapdown step of the nominal state (IMU frame): returns ``(R, p, v)`` after ``dt`` s with the
        readings ``w_m`` rad/s and ``a_m`` m/s^2 held."""
        a = a_m - ba
        acc_w = R @ a + GRAVITY_W
        return R @ so3.exp((w_m - bg) * dt), p + v * dt + 0.5 * dt * dt * acc_w, v + acc_w * dt

    def transition(self, dt: float, w_m, a_m) -> np.ndarray:
        """The error-state transition F (15,15) of the base block over one step from the current nominal
        state (the feet's block is the identity)."""
        w = w_m - self.bg
        a = a_m - self.ba
        phi = w * dt
        R0 = self.R
        F = _I15.copy()
        Ra = R0 @ so3.skew(a)
        F[TH, TH] = so3.exp(phi).T
        F[TH, BG] = so3.right_jacobian(phi) * -dt
        hdt2 = -0.5 * dt * dt
        F[P, TH] = hdt2 * Ra
        F[P, V] = _I3 * dt
        F[P, BA] = hdt2 * R0
        F[V, TH] = -dt * Ra
        F[V, BA] = -dt * R0
        return F

    def _process_noise(self, dt: float) -> np.ndarray:
        """The process-noise variances (n,) added to P's diagonal over one step of ``dt`` s at the current
        contact weights (cached while dt and the weights do not change; ``self.w`` is replaced, never
        changed in place, when the weights change)."""
        if dt == self._q_dt and self.w is self._q_w:  # same step and the same weights object: cached
            return self._qd
        nz, qd = self.noise, self._qd
        if dt != self._q_dt:  # the base entries and the feet's at weight 1 depend on dt only
            qd[TH] = nz.gyro_noise_rad_s_sqrt_hz ** 2 * dt
            qd[V] = nz.accel_noise_m_s2_sqrt_hz ** 2 * dt
            qd[BG] = nz.gyro_bias_rw_rad_s2_sqrt_hz ** 2 * dt
            qd[BA] = nz.accel_bias_rw_m_s3_sqrt_hz ** 2 * dt
            # the stable contacts' random walk over dt (models: Q_contact(p) = Q_contact_stable / w(p); x / 1.0
            # is x, so dividing it by w below gives contact_random_walk_var(nz, dt, w) bit for bit)
            var_p, var_r = contact_random_walk_var(nz, dt, 1.0)
            qu = self._q_unit
            for sp, sr in self._q_blocks:
                qu[sp] = var_p
                if sr is not None:
                    qu[sr] = var_r
            self._q_key = None
        self._q_dt, self._q_w = dt, self.w
        key = tuple(self.w.values())
        if key != self._q_key:  # the feet's entries: dt and the weights, each row over its foot's weight
            np.divide(self._q_unit, np.array(key)[self._q_foot], out=self._q_feet)
            self._q_key = key
        return qd

    def _predict(self, dt: float, w_m: np.ndarray, a_m: np.ndarray, q_extra: np.ndarray | None = None) -> None:
        """One prediction step of ``dt`` s (``q_extra``: see :meth:`_propagate`)."""
        qd = self._process_noise(dt)
        if q_extra is not None:
            qd = qd + np.asarray(q_extra, dtype=float) * dt
        if self._k is not None:
            self._k.predict(self._S, self._L, qd, 1, dt, w_m, a_m)
            return
        F = self.transition(dt, w_m, a_m)
        self.R, self.p, self.v = self.nominal_step(self.R, self.p, self.v, self.bg, self.ba, dt, w_m, a_m)
        Pm = self.Pc
        Pm[:NB, :] = F @ Pm[:NB, :]
        Pm[:, :NB] = Pm[:, :NB] @ F.T
        Pm[self._diag, self._diag] += qd
        Pm += Pm.T
        Pm *= 0.5

    # ----- nominal state (for tests and tools)
    def nominal(self) -> dict:
        """A copy of the nominal state: ``R, p, v, bg, ba`` and ``feet`` {foot: (R_wf or None, p_wf)}."""
        return {"R": self.R.copy(), "p": self.p.copy(), "v": self.v.copy(), "bg": self.bg.copy(),
                "ba": self.ba.copy(), "feet": {f: (self.Rf[f].copy() if self.flat[f] else None, self.pf[f].copy())
                                               for f in self.feet}}

    def set_nominal(self, x: dict) -> None:
        self.R, self.p, self.v, self.bg, self.ba = (np.asarray(x[k], dtype=float).copy() for k in ("R", "p", "v", "bg", "ba"))
        for f, (Rf, pf) in x["feet"].items():
            self.pf[f] = np.asarray(pf, dtype=float).copy()
            if self.flat[f]:
                self.Rf[f] = np.asarray(Rf, dtype=float).copy()

    def nominal_plus(self, x: dict, dx: np.ndarray) -> dict:
        """``x ⊕ dx``: right perturbations on the orientations, sums elsewhere."""
        y = {"R": x["R"] @ so3.exp(dx[TH]), "p": x["p"] + dx[P], "v": x["v"] + dx[V], "bg": x["bg"] + dx[BG],
             "ba": x["ba"] + dx[BA], "feet": {}}
        for f in self.feet:
            o = self.off[f]
            Rf, pf = x["feet"][f]
            y["feet"][f] = (Rf @ so3.exp(dx[o + 3:o + 6]) if self.flat[f] else None, pf + dx[o:o + 3])
        return y

    def nominal_minus(self, y: dict, x: dict) -> np.ndarray:
        """``y ⊖ x``, the inverse of :meth:`nominal_plus`."""
        d = np.zeros(self.n)
        d[TH] = so3.log(x["R"].T @ y["R"])
        d[P], d[V], d[BG], d[BA] = y["p"] - x["p"], y["v"] - x["v"], y["bg"] - x["bg"], y["ba"] - x["ba"]
        for f in self.feet:
            o = self.off[f]
            d[o:o + 3] = y["feet"][f][1] - x["feet"][f][1]
            if self.flat[f]:
                d[o + 3:o + 6] = so3.log(x["feet"][f][0].T @ y["feet"][f][0])
        return d

    # ----- update
    def measurement_jacobian(self, foot: str, out: np.ndarray | None = None):
        """Predicted measurement of ``foot`` ``(R_if, p_if)`` and its Jacobian H (6 or 3, n) with respect to
        the error state (rows ``[p_if; theta_if]``, theta a right perturbation of R_if). ``out``: a zeroed
        buffer to write H into (only the nonzero blocks are written, so a buffer can be reused)."""
        R, o = self.R, self.off[foot]
        RT = R.T
        h_p = RT @ (self.pf[foot] - self.p)
        m = 6 if self.flat[foot] else 3
        H = np.zeros((m, self.n)) if out is None else out
        H[0:3, TH] = so3.skew(h_p)
        H[0:3, P] = -RT
        H[0:3, o:o + 3] = RT
        h_R = None
        if self.flat[foot]:
            h_R = RT @ self.Rf[foot]
            H[3:6, TH] = -h_R.T
            H[3:6, o + 3:o + 6] = self._I3
        return h_R, h_p, H

    def _update(self, frame, weights) -> None:
        if self._H is None:
            self._rows = {}
            i = 0
            for f in self.feet:
                k = 6 if self.flat[f] else 3
                self._rows[f] = slice(i, i + k)
                i += k
            self._H, self._Rn, self._r = np.zeros((i, self.n)), np.zeros((i, i)), np.zeros(i)
        H, Rn, r = self._H, self._Rn, self._r
        # no slip gate while the IMU is silent: the velocity it tests then comes from these kinematics
        gated = self._gate(frame, weights) if self.gate is not None and not self._blind else ()
        if self._k is not None:
            sc = self._scale
            for i, f in enumerate(self.feet):
                # a gated foot was just re-anchored at this very measurement: it carries no information now
                sc[i] = 1e6 if f in gated else 1.0 / weights[f]
            status = self._k.update(self._S, self._L, frame.packed_feet(self.feet), sc, self._work, self.check_spd)
            if status:
                self._raise_status(status)
            return
        for f in self.feet:
            m, sl = frame.feet[f], self._rows[f]
            h_R, h_p, _ = self.measurement_jacobian(f, out=H[sl])
            r[sl.start:sl.start + 3] = m.p_if - h_p
            if self.flat[f]:
                r[sl.start + 3:sl.stop] = so3.log(h_R.T @ m.R_if)
            Rn[sl, sl] = m.Sigma if self.flat[f] else m.Sigma[:3, :3]
            # a gated foot was just re-anchored at this very measurement: it carries no information now
            Rn[sl, sl] *= 1e6 if f in gated else 1.0 / weights[f]
        dx, Pn = kf_update(self._zero_x, self.Pc, r, Rn, H)  # Joseph form, additive: error state only
        self._inject(dx, Pn)

    def _gate(self, frame, weights) -> list:
        """Slip gate: a foot the contact source calls stable (w(p) >= 0.5) must not move in the world. Its
        world velocity over the interval since the previous kinematic update ``t'``,

            v_f = ((p_wi + R_wi p_if) - (p_wi' + R_wi' p_if')) / dt

        (the state's prediction now, the posterior at ``t'``: both ends of the interval, so the IMU and the
        kinematics describe the same stretch of time), is tested against zero with the chi-square test at
        the ``gate`` level (3 dof), ``v_f^T S^-1 v_f > chi2.ppf(gate, 3)``, with

            S = P_vv' + R_wi (2 Sigma_enc / dt^2 + sigma_v0^2 I) R_wi^T + A (sigma_g^2 / dt I + P_bg) A^T

        (``Sigma_enc`` the encoder noise through the leg Jacobian, quantisation included (encoders.py);
        ``A = [R_wi p_if]x R_wi`` the lever arm of the gyro noise and bias error on the foot's position).
        A foot is tested only when it was trusted at
        ``t'`` too (the interval of a touchdown holds the end of a swing) and ``dt`` is at most three
        update periods. A foot that fails has slipped or rolled unreported: it is re-anchored at its
        kinematic pose and its rows drop out of this update. When every trusted foot fails at once and there
        are two or more of them, a common error (the base velocity) is likelier than simultaneous slips:
        the most consistent foot stays in at once (re-anchoring every foot would forget the base position).
        A single trusted foot may be gated for at most ``max_all_gated_s`` (0.1 s, longer than a real slip of
        the support foot); past that it stays in, because a gate that may reject every measurement loses
        lock once the velocity is off. Returns the gated feet (docs/estimation.md, "Slip gate")."""
        tested, trusted = self._gate_tests(weights)
        if not tested:
            self._all_gated_since = None
            return ()
        ratio = self._gate_ratios(frame, (self.t - self._post_t) * 1e-9).tolist()
        if not any(ratio[i] > 1.0 for i, _ in tested):  # the usual case: every tested foot stood still
            self._all_gated_since = None
            for i, _ in tested:
                self._slip[i] = False
            return ()
        return self._gate_decide(frame, tested, trusted, ratio)

    def _gate_tests(self, weights) -> tuple[list, int]:
        """The slip gate's first half (:meth:`_gate`): which feet are tested (``self._test``, their limits in
        ``self._limits``), as ``(tested [(index, foot)], the number of trusted feet)``; an untrusted foot is
        no longer slipping."""
        test, limits, slip = self._test, self._limits, self._slip
        trusted = 0
        tested = []  # (index, foot) of the feet tested
        usable = self._post_usable()
        post_trusted = self._trust
        for i, f in enumerate(self.feet):
            test[i] = False
            if weights[f] < 0.5:
                slip[i] = False
                continue
            trusted += 1
            if usable and post_trusted[i]:
                test[i] = True
                tested.append((i, f))
                limits[i] = self._release_d2 if slip[i] else self._gate_d2
        return tested, trusted

    def _gate_decide(self, frame, tested: list, trusted: int, ratio: list) -> list:
        """The slip gate's second half (:meth:`_gate`), when a tested foot's ``ratio`` exceeds 1: which feet
        are gated (re-anchored at ``frame``); returns them."""
        slipping = [f for i, f in tested if ratio[i] > 1.0]
        tests = {f: ratio[i] for i, f in tested}
        if len(slipping) == trusted:
            if trusted >= 2:  # every trusted foot at once: the base velocity, not the feet
                slipping.remove(min(slipping, key=tests.get))
            else:
                # the only support foot fails. A real slip of it lasts tens of ms; past max_all_gated_s the
                # base velocity is the more likely culprit, and the foot stays in (no loss of lock)
                if self._all_gated_since is None:
                    self._all_gated_since = self.t
                if (self.t - self._all_gated_since) * 1e-9 >= self.max_all_gated_s:
                    slipping = []
        else:
            self._all_gated_since = None
        for i, f in tested:
            self._slip[i] = f in slipping
        for f in slipping:
            self._anchor(f, frame.feet[f], 1.0)
            self.gated_at.append((self.t, f))
        self.counters["gated"] += len(slipping)
        return slipping

    def _gate_ratios(self, frame, dt: float) -> np.ndarray:
        """The gate's ``d2 / limit`` (see :meth:`_gate`) of the feet in ``self._test``, over ``dt`` s since the
        posterior ``self._post_x``, into ``self._ratio`` (compiled: :func:`kernels.gate_ratios`)."""
        ratio, nz = self._ratio, self.noise
        if self._k is not None and frame.__class__ is CompiledFrame:
            self._k.gate_ratios(self._S, self._L, frame.buf, self.robot.nj, self.kin.var_q, self._post_x,
                                self._test, dt, self.slip_speed_floor ** 2, nz.gyro_noise_rad_s_sqrt_hz ** 2,
                                self._limits, ratio)
            return ratio
        P, px = self.Pc, self._post_x
        p_post, R_post, Pvv_post = px[0:3], px[3:12].reshape(3, 3), px[12:21].reshape(3, 3)
        for i, f in enumerate(self.feet):
            if not self._test[i]:
                continue
            m = frame.feet[f]
            v_f = ((self.p + self.R @ m.p_if) - (p_post + R_post @ px[21 + 3 * i:24 + 3 * i])) / dt
            J = m.J_q[:3]
            S_i = (2.0 / dt ** 2) * ((J * self.kin.var_q) @ J.T)
            S_i[np.diag_indices(3)] += self.slip_speed_floor ** 2
            A = so3.skew(self.R @ m.p_if) @ self.R
            S_w = P[BG, BG].copy()
            S_w[np.diag_indices(3)] += nz.gyro_noise_rad_s_sqrt_hz ** 2 / dt
            S = Pvv_post + self.R @ S_i @ self.R.T + A @ S_w @ A.T
            ratio[i] = float(v_f @ np.linalg.solve(S, v_f)) / self._limits[i]
        return ratio

    def _inject(self, dx: np.ndarray, Pn: np.ndarray) -> None:
        if not np.all(np.isfinite(dx)):
            raise EstimationError(f"ekf: non-finite correction at t = {self.t} ns")
        self.R = self.R @ so3.exp(dx[TH])
        self.p = self.p + dx[P]
        self.v = self.v + dx[V]
        self.bg = self.bg + dx[BG]
        self.ba = self.ba + dx[BA]
        # reset of the right-perturbed SO(3) blocks: P <- G P G^T with G = I except G_kk = I - [dtheta_k/2]x
        # on each orientation block k (applied block-wise: G is block diagonal)
        blocks = [(0, dx[TH])]
        for f in self.feet:
            o = self.off[f]
            self.pf[f] = self.pf[f] + dx[o:o + 3]
            if self.flat[f]:
                self.Rf[f] = self.Rf[f] @ so3.exp(dx[o + 3:o + 6])
                blocks.append((o + 3, dx[o + 3:o + 6]))
        for o, d in blocks:
            if abs(d[0]) + abs(d[1]) + abs(d[2]) < 1e-7:
                continue  # G - I below 1e-7: no effect on P at double precision that matters
            Gk = self._I3 - 0.5 * so3.skew(d)
            Pn[o:o + 3, :] = Gk @ Pn[o:o + 3, :]
            Pn[:, o:o + 3] = Pn[:, o:o + 3] @ Gk.T
        Pn += Pn.T
        Pn *= 0.5
        self.Pc = Pn
        if self.check_spd:
            self._assert_spd()

    def _raise_status(self, status: int) -> None:
        k = self._k
        if status == k.STATUS_NONFINITE:
            raise EstimationError(f"ekf: non-finite correction at t = {self.t} ns")
        if status == k.STATUS_NOT_SPD:
            raise EstimationError(f"ekf: covariance is not positive definite at t = {self.t} ns")
        raise EstimationError(f"ekf: innovation covariance of the kinematic update is not positive definite "
                              f"at t = {self.t} ns")

    def _assert_spd(self) -> None:
        try:
            np.linalg.cholesky(self.Pc)
        except np.linalg.LinAlgError:
            raise EstimationError(f"ekf: covariance is not positive definite at t = {self.t} ns") from None

    def _anchor(self, foot: str, m, weight: float) -> None:
        """(Re-)anchor ``foot`` at its kinematic pose; its covariance and cross-covariances from the base's."""
        R, o = self.R, self.off[foot]
        self.pf[foot] = self.p + R @ m.p_if
        k = 6 if self.flat[foot] else 3
        G = np.zeros((k, self.n))
        G[0:3, TH] = -R @ so3.skew(m.p_if)
        G[0:3, P] = np.eye(3)
        N = np.zeros((k, k))
        N[0:3, 0:3] = R
        if self.flat[foot]:
            self.Rf[foot] = R @ m.R_if
            G[3:6, TH] = m.R_if.T
            N[3:6, 3:6] = np.eye(3)
        Sig = (m.Sigma if self.flat[foot] else m.Sigma[:3, :3]) / weight
        Pm = self.Pc
        GP = G @ Pm
        Pff = GP @ G.T + N @ Sig @ N.T
        Pm[o:o + k, :] = GP
        Pm[:, o:o + k] = GP.T
        Pm[o:o + k, o:o + k] = 0.5 * (Pff + Pff.T)

    # ----- outputs
    def _raw(self):
        """The quantities the base outputs are computed from (see :func:`base_outputs`)."""
        return (self.R, self.p, self.v, self._omega, self._frame.R_bi, self._frame.p_bi, self._p_ib_dot,
                self.Pc[:NB, :NB])

    def estimate(self) -> BaseEstimate:
        """The current base estimate (pose, velocity, covariance diagonal, biases): :func:`base_outputs` for
        one row, written out for a single sample (the batch rows, computed vectorised, are checked equal to
        it in tests/unit/test_ekf_filter.py)."""
        if self._k is not None:
            out = np.empty((1, 36))
            self._k.estimate(self._S, self._L, self._mount, out, 0)
            o = out[0]
            return BaseEstimate(self.t, o[0:9].reshape(3, 3), o[9:12], o[12:15], o[15:30], o[30:33], o[33:36])
        R_wi, p_wi, v_wi, w, R_bi, p_bi, p_ib_dot, P15 = self._raw()
        R_ib = R_bi.T
        p_ib = -(R_ib @ p_bi)
        R_wb = R_wi @ R_ib
        lever = so3.cross(w, p_ib) + p_ib_dot
        T = _I15.copy()
        T[TH, TH] = R_bi
        Sp = R_wi @ so3.skew(p_ib)
        T[P, TH] = -Sp
        T[V, TH] = -R_wi @ so3.skew(lever)
        T[V, BG] = Sp
        cov = ((T @ P15) * T).sum(axis=1)
        return BaseEstimate(self.t, R_wb, p_wi + R_wi @ p_ib, v_wi + R_wi @ lever, cov, self.bg.copy(), self.ba.copy())

    @property
    def covariance(self) -> np.ndarray:
        """The full error-state covariance (n,n) (a copy)."""
        return self.Pc.copy()

    # ----- batch
    def start(self, inputs: EstimatorInputs, init: InitialState | None = None) -> InitialState:
        """Initialise on a log's inputs: at ``init`` (default :func:`initial_state`, from mocap when
        ``use_mocap_init``; its ``omega_i``, the gyro reading then, gives the lever arm), with the log's
        encoder steps and, when fault handling looks for them, its saturated IMU samples
        (``self.saturation``, for :func:`iter_samples`). Returns ``init``."""
        if init is None:
            init = initial_state(inputs, self.robot, use_mocap=self.use_mocap_init)
        self.kin.set_encoder_steps(inputs.encoder_step_rad)
        self.initialize(init)
        self.saturation = None
        if self.faults.saturation:
            cfg = self.robot.config
            sat = saturated_samples(inputs.imu, cfg.accel_range_m_s2, cfg.gyro_range_rad_s, self.faults.min_repeats)
            r = self.faults.saturation_ratio
            self._sat_sigma = (r * sat.accel_level_m_s2, r * sat.gyro_level_rad_s)
            self.saturation = sat
        return init

    def run(self, inputs: EstimatorInputs, init: InitialState | None = None) -> Trajectory:
        """Batch run over a log's inputs: the streaming :meth:`imu` and :meth:`joints` in time order (an IMU
        sample before a joint sample of the same stamp, as :func:`iter_samples` orders them), one trajectory
        row per IMU stamp (the estimate after every sample with that stamp; :meth:`estimate` gives the same
        row) and, inside IMU gaps, per kinematic update. With the compiled back end and kinematics, the loop runs
        in one kernel (:meth:`_run_compiled`, :func:`kernels.run_events`) for as long as each event is a plain
        one (a clean IMU sample, a decimated joint sample, a kinematic update with no touchdown, gap or slip);
        without the compiled kinematics, a stretch of plain IMU samples between kinematic updates (the joint
        samples in it decimated) is one kernel call (:meth:`_imu_stretch`). Either way the same arithmetic, the
        same rows, the same counters as the per-sample calls (tests/unit/test_stream.py)."""
        init = self.start(inputs, init)
        sat = self.saturation
        t0 = int(init.t_ns)
        buf = self.row_buffer(inputs, t0)
        ti_a, om, ac = inputs.imu.t_ns, inputs.imu.omega, inputs.imu.accel
        q = inputs.q_j
        feet = list(inputs.p_stable)
        P = np.stack([inputs.p_stable[f] for f in feet], axis=1) if feet else np.zeros((len(inputs.t_kin_ns), 0))
        ni, nk = len(ti_a), len(inputs.t_kin_ns)
        sat_a = np.zeros(ni, dtype=bool) if sat is None else np.asarray(sat.accel, dtype=bool)
        sat_g = np.zeros(ni, dtype=bool) if sat is None else np.asarray(sat.gyro, dtype=bool)
        fast = self._plain_imu_rows(ti_a, om, ac, sat_a | sat_g)
        ctx = None
        if fast is not None:  # the joint samples joints() would accept (a decimated one is then only counted)
            valid = np.isfinite(q).all(axis=1) if q.dtype == _F64 and q.shape[1:] == self._q_shape else np.zeros(nk, bool)
            for n, f in enumerate(feet):
                if f in self.off:
                    valid &= (P[:, n] >= -1e-9) & (P[:, n] <= 1.0 + 1e-9)
            ctx = self._events_context(inputs, fast, valid, t0) if self._fused else None
            fast = (fast, valid.tolist())
        # Python ints, bools and floats once (vectorised), not a conversion per sample
        ti, tk, sat_a, sat_g, P = ti_a.tolist(), inputs.t_kin_ns.tolist(), sat_a.tolist(), sat_g.tolist(), P.tolist()
        imu, joints, add_row = self.imu, self.joints, buf.add
        pending = None
        i = k = 0
        plain = None if fast is None else fast[0]
        while i < ni or k < nk:
            imu_next = k >= nk or (i < ni and ti[i] <= tk[k])
            if imu_next and plain is not None and plain[i] and pending is not None and pending == ti[i - 1] == self.t:
                # the filter at the previous IMU sample, its row pending: a compiled stretch from sample i on
                if ctx is not None:  # the whole loop compiled while the events allow (kernels.run_events)
                    i2, k2, p2 = self._run_compiled(i, k, pending, ctx, ti, om, ac, buf)
                else:
                    i2, k2, p2 = self._imu_stretch(i, k, ti_a, ti, tk, om, ac, q, feet, P, fast, buf, pending)
                if i2 > i or k2 > k:
                    i, k, pending = i2, k2, p2
                    continue
            t = ti[i] if imu_next else tk[k]
            if pending is not None and t > pending:
                add_row(self)
                pending = None
            if imu_next:
                imu(t, om[i], ac[i], sat_a[i], sat_g[i])
                i += 1
                if t >= t0:  # samples before t0 only give the first IMU reading
                    pending = t
            else:
                joints(t, q[k], dict(zip(feet, P[k])))
                k += 1
                if self._blind and self.t == t:
                    add_row(self)  # the IMU is silent: a row per kinematic update
        if pending is not None:
            add_row(self)
        return self.rows_trajectory(buf, init, inputs.contact_source)

    def _plain_imu_rows(self, t_ns, omega, accel, clipped) -> np.ndarray | None:
        """Which IMU samples (N,) bool take :meth:`imu`'s compiled path whatever the joints do: a later stamp
        than the previous sample, finite readings, neither it nor the previous one clipped, no IMU gap
        before it. None when the back end or the readings' type rule the stretches out."""
        if self._k is None or t_ns.dtype != np.int64 or not all(
                x.__class__ is np.ndarray and x.dtype is _F64 and x.ndim == 2 and x.shape[1:] == (3,)
                for x in (omega, accel)):
            return None
        ok = np.isfinite(omega).all(axis=1) & np.isfinite(accel).all(axis=1) & ~clipped
        dt = np.diff(t_ns)
        ok[1:] &= (dt > 0) & ~clipped[:-1]
        if self._imu_gap_ns:
            ok[1:] &= dt <= self._imu_gap_ns
        ok[0] = False
        return ok

    def _events_context(self, inputs: EstimatorInputs, plain: np.ndarray, valid: np.ndarray, t0: int) -> dict:
        """The arrays :func:`kernels.run_events` reads over a run (:meth:`_run_compiled`): the log's samples, the
        feet's P(stable) in ``self.feet`` order (1 for a foot the inputs lack, as :meth:`joints` reads it), the
        whole-log checks, the loop state and constants, and the scratch."""
        k, nf, kin = self._k, len(self.feet), self.kin
        nk = len(inputs.t_kin_ns)
        Pk = np.empty((nk, nf))
        for n, f in enumerate(self.feet):
            Pk[:, n] = inputs.p_stable[f] if f in inputs.p_stable else 1.0
        E = np.zeros(k.E_SIZE, dtype=np.int64)
        E[k.E_T0], E[k.E_KGAP], E[k.E_KPERIOD] = t0, self._kin_gap_ns, self._kin_period_ns
        E[k.E_PERIOD], E[k.E_HALF] = self._kin_schedule.period_ns, self._kin_schedule.half_ns
        return {"E": E, "ti": np.ascontiguousarray(inputs.imu.t_ns, dtype=np.int64),
                "tk": np.ascontiguousarray(inputs.t_kin_ns, dtype=np.int64), "q": inputs.q_j, "P": Pk,
                "valid": valid, "plain": plain,
                "K": np.empty(kin._out_size), "Kl": np.empty(kin._out_size)}

    def _run_compiled(self, i, k, pending, ctx, ti, om, ac, buf):
        """:func:`kernels.run_events` from IMU sample ``i`` and joint sample ``k`` (the filter at IMU sample
        ``i - 1``, its row ``pending``): the filter's loop state into the kernel and back, the counters, the
        weights, the latest frame. Returns the next ``(i, k, pending)`` of :meth:`run`'s loop."""
        kk, kin, feet, sched = self._k, self.kin, self.feet, self._kin_schedule
        E, w, Kl = ctx["E"], self._wv, ctx["Kl"]
        span = ti[i] - ti[i - 1]
        nsub, dt, qd = self._substeps(span)
        last, pib_t, post_t = self._last_joint_ns, self._pib_t, self._post_t
        E[kk.E_I], E[kk.E_K], E[kk.E_T], E[kk.E_PEND], E[kk.E_HAS_PEND] = i, k, self.t, pending, 1
        E[kk.E_DUE], E[kk.E_HAS_DUE] = sched.due_ns or 0, sched.due_ns is not None
        E[kk.E_LAST], E[kk.E_HAS_LAST] = last or 0, last is not None
        E[kk.E_PIBT], E[kk.E_HAS_PIBT] = pib_t or 0, pib_t is not None
        E[kk.E_POSTT], E[kk.E_HAS_POSTT] = post_t or 0, post_t is not None
        E[kk.E_ROW], E[kk.E_SPAN], E[kk.E_NSUB] = buf.row, span, nsub
        E[kk.E_NIMU] = E[kk.E_NUPD] = E[kk.E_NSKIP] = E[kk.E_STATUS] = 0
        self._fa[kk.FA_VAR_U] = kin._var_u
        w0 = self.w
        for n, f in enumerate(feet):
            w[n] = w0[f]
        Kl[:] = self._frame.buf
        ch = kin._chain
        kk.run_events(E, dt, self._S, self._L, qd, self._q_unit, self._q_fi, ctx["ti"], om, ac, ctx["tk"], ctx["q"],
                      ctx["P"], ctx["valid"], ctx["plain"], ch.ints, ch.floats, kin._cols, kin._leg_f, kin._meas_work,
                      ctx["K"], Kl, self._work, self._post_x, self._pib, w, self._trust, self._slip, self._test,
                      self._limits, self._ratio, self._scale, kin.var_q, self._fa, self._ia, buf.t, buf.out)
        i2, k2 = int(E[kk.E_I]), int(E[kk.E_K])
        n_imu, n_upd, n_skip = int(E[kk.E_NIMU]), int(E[kk.E_NUPD]), int(E[kk.E_NSKIP])
        c = self.counters
        if n_imu:
            self.t = int(E[kk.E_T])
            self._imu_prev = (ti[i2 - 1], om[i2 - 1], ac[i2 - 1])
            self._blind = False
            c["imu_samples"] += n_imu
        if n_upd or n_skip:
            sched.due_ns = int(E[kk.E_DUE]) if E[kk.E_HAS_DUE] else None
            sched.updates += n_upd
            sched.skipped += n_skip
            self._last_joint_ns = int(E[kk.E_LAST])
            c["kin_skipped"] += n_skip
        if n_upd:
            c["kin_updates"] += n_upd
            self._pib_t, self._post_t = int(E[kk.E_PIBT]), int(E[kk.E_POSTT])
            self._weights_from_kernel(w, True)  # (run_events writes the feet's process noise)
            self._frame = CompiledFrame(Kl.copy(), kin)
            self._mount = self._frame.mount
            self._support = None
            if self.gate is not None:
                self._all_gated_since = None
        buf.row = int(E[kk.E_ROW])
        if E[kk.E_STATUS]:
            self._raise_status(int(E[kk.E_STATUS]))
        return i2, k2, int(E[kk.E_PEND]) if E[kk.E_HAS_PEND] else None

    def _imu_stretch(self, i, k, ti_a, ti, tk, om, ac, q, feet, P, fast, buf, pending):
        """The IMU samples from ``i`` on (the filter at sample ``i - 1``'s stamp, its row ``pending``) up to the
        next kinematic update, in one :func:`kernels.imu_rows` call (the pending row written first): the
        samples of one interval length that take :meth:`imu`'s compiled path anyway (``fast[0]``), the joint
        samples between them taken first as they come, while the scheduler decimates them: they change
        nothing but the counters and the schedule (:meth:`_scheduled`; :meth:`joints` itself for one the
        whole-log check did not pass, ``fast[1]``: it rejects it, or converts a non-float64 ``q_j``). Returns
        the next ``(i, k, pending)`` of :meth:`run`'s loop."""
        ni, nk, sched, gap = len(ti), len(tk), self._kin_schedule, self._kin_gap_ns
        plain, valid = fast
        span = ti[i] - ti[i - 1]
        r = i
        while r < ni and plain[r] and ti[r] - ti[r - 1] == span:
            t = ti[r]
            while k < nk and tk[k] < t:  # the joint samples before IMU sample r, in order
                tj, last = tk[k], self._last_joint_ns
                if sched.would_trigger(tj) or (gap and last is not None and tj - last > gap) or tj < self.t:
                    break  # an update (or a sample before the filter time): the stretch ends before r
                if valid[k]:
                    self._scheduled(tj)
                else:
                    self.joints(tj, q[k], dict(zip(feet, P[k])))  # a bad sample raises here
                k += 1
            else:
                r += 1
                continue
            break
        if r == i:
            return i, k, pending
        nsub, dt, qd = self._substeps(span)
        row = buf.row
        bad = self._k.imu_rows(self._S, self._L, qd, nsub, dt, ti_a, om, ac, i, r, self._mount, buf.t,
                               buf.out, row)
        n = bad - i
        buf.row = row + n
        self.counters["imu_samples"] += n
        if bad < r:  # not reached: fast rows are finite
            self._reject_imu(ti[bad], om[bad], ac[bad])
        last = r - 1
        self.t = ti[last]
        self._imu_prev = (ti[last], om[last], ac[last])
        self._blind = False
        return r, k, ti[last]

    def row_buffer(self, inputs: EstimatorInputs, t0_ns: int):
        """A buffer for the trajectory rows of a run over ``inputs`` from ``t0_ns``: ``buf.add(self)`` stores
        the current estimate (the row :meth:`estimate` gives), :meth:`rows_trajectory` turns it into a
        Trajectory (the batch :meth:`run` and the streaming driver both record their rows this way)."""
        n_rows = int(np.count_nonzero(inputs.imu.t_ns >= t0_ns))
        if self._imu_gap_ns:  # room for the rows of the kinematic updates inside IMU gaps
            ti, tk = inputs.imu.t_ns, inputs.t_kin_ns
            j = np.searchsorted(ti, tk, side="right") - 1
            n_rows += int(np.count_nonzero((j >= 0) & (tk - ti[np.maximum(j, 0)] > self._imu_gap_ns)))
        return _RowBuffer(n_rows) if self._k is None else _KernelRows(n_rows)

    def rows_trajectory(self, buf, init: InitialState, contact_source) -> Trajectory:
        """The Trajectory of the rows in ``buf`` (:meth:`row_buffer`), with the counters in its info."""
        t, R_wb, p_wb, v_wb, cov, bg, ba = buf.finish()
        traj = Trajectory(t_ns=t, p_wb=p_wb, quat_wb=so3.Rs_to_quats_xyzw(R_wb), v_wb=v_wb, cov_diag=cov, b_g=bg, b_a=ba,
                          info=dict(self.counters, init=init.source, weighting=self.weighting,
                                    contact_source=contact_source))
        traj.check_finite()
        return traj


class _KernelRows:
    """The batch rows of the numba back end: the estimate kernel writes each row in place."""

    def __init__(self, n_rows: int):
        self.t = np.empty(n_rows, dtype=np.int64)
        self.out = np.empty((n_rows, 36))
        self.row = 0

    def add(self, ekf: ContactEKF) -> None:
        i = self.row
        self.t[i] = ekf.t
        ekf._k.estimate(ekf._S, ekf._L, ekf._mount, self.out, i)
        self.row = i + 1

    def finish(self):
        o = self.out[:self.row]
        return (self.t[:self.row], o[:, 0:9].reshape(-1, 3, 3), o[:, 9:12], o[:, 12:15], o[:, 15:30],
                o[:, 30:33], o[:, 33:36])


class _RowBuffer:
    """Collects the raw per-row state during a batch run and converts it to base outputs in chunks."""

    CHUNK = 1024

    def __init__(self, n_rows: int):
        self.n = n_rows
        self.t = np.empty(n_rows, dtype=np.int64)
        self.R_wb, self.p_wb, self.v_wb = np.empty((n_rows, 3, 3)), np.empty((n_rows, 3)), np.empty((n_rows, 3))
        self.cov, self.bg, self.ba = np.empty((n_rows, NB)), np.empty((n_rows, 3)), np.empty((n_rows, 3))
        shapes = [(3, 3), (3,), (3,), (3,), (3, 3), (3,), (3,), (NB, NB)]
        self.raw = [np.empty((self.CHUNK,) + sh) for sh in shapes]
        self.k = 0      # rows in the chunk
        self.row = 0    # rows done

    def add(self, ekf: ContactEKF) -> None:
        i = self.row + self.k
        self.t[i] = ekf.t
        self.bg[i] = ekf.bg
        self.ba[i] = ekf.ba
        for buf, x in zip(self.raw, ekf._raw()):
            buf[self.k] = x
        self.k += 1
        if self.k == self.CHUNK:
            self._flush()

    def _flush(self) -> None:
        if self.k == 0:
            return
        out = base_outputs(*(b[:self.k] for b in self.raw))
        sl = slice(self.row, self.row + self.k)
        self.R_wb[sl], self.p_wb[sl], self.v_wb[sl], self.cov[sl] = out
        self.row += self.k
        self.k = 0

    def finish(self):
        self._flush()
        r = self.row
        return self.t[:r], self.R_wb[:r], self.p_wb[:r], self.v_wb[:r], self.cov[:r], self.bg[:r], self.ba[:r]
