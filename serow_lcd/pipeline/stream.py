"""Streaming contact estimation and EKF, sample by sample: what a robot's online loop calls.

    from serow_lcd.pipeline.stream import StreamingEstimator
    est = StreamingEstimator("talos", contact="lcd")
    est.initialize(init)                          # an estimation.base.InitialState (pose, velocity, joints)
    # then, as the samples arrive (stamps int64 ns, SI units, each sensor in its own frame):
    est.imu(t_ns, omega_i, accel_i)               # base IMU: the prediction
    est.foot("left", t_ns, f_ft, tau_ft, accel_foot, omega_foot)   # one foot's F/T + foot IMU: P(stable)
    #   or est.observe_foot(...): the same without the return value; P(stable) computed when an update reads it
    est.joints(t_ns, q_j)                         # joint encoders: the kinematic update, latest P(stable)
    x = est.estimate()                            # BaseEstimate: R_wb, p_wb, v_wb, cov_diag, b_g, b_a

Every call goes straight to the contact source's ``step`` and the EKF's ``imu`` / ``joints`` (what its
``step`` does with a sample): nothing is buffered or reordered, so samples must come in time order per
stream, and a joint sample uses the probabilities of the F/T samples fed before it (a foot not yet seen
counts as stable, p = 1). ``foot`` computes P(stable) at every F/T sample; ``observe_foot`` takes the sample
into the contact source's state (the LCD's debiasing and window) and leaves the probability to the next
joint sample that runs a kinematic update (``ContactEKF.kin_update_due``): the same probabilities reach the
EKF, so the same trajectory, without the forward passes nobody reads (at a 100 Hz update rate on 500 Hz
F/T, four in five). A decimated joint sample gets the probabilities last computed (it does not use them).

:func:`stream_log` feeds a :class:`~serow_lcd.log.Log` through these calls in time order (at one stamp:
IMU, then the feet's F/T (``observe_foot``: the driver keeps no per-sample probability), then joints; a
foot's IMU interpolated onto its F/T stamps, as the batch contact sources read it, and the log prepared as
they prepare it: the LCD's virtual foot IMU for a foot without one, computed from the whole log as the batch
computes it) and returns the trajectory with one row per base-IMU stamp, the same rows as
:func:`serow_lcd.pipeline.run.run` (tests/unit/test_stream.py), and the loop's wall and CPU time.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..estimation.base import (
    InitialState,
    Trajectory,
    prepare_inputs,
)
from ..log import Log
from ..results import Result
from .common import load_robot


class StreamingEstimator:
    """A contact source and the contact-aware EKF fed one sample at a time (see the module docstring).

    ``robot``: a config name, path or Robot; ``contact``: a contact-source name (not ``truth``, which has
    no labels online); ``model``: the LCD model; ``backend``: ``numpy`` | ``numba`` for both the contact
    source and the EKF (default :func:`serow_lcd.jit.resolve_backend`); ``ekf_options``: ContactEKF
    options (``kin_update_hz``, ``gate``...)."""

    def __init__(self, robot="talos", contact: str = "lcd", model: str | None = None, weighting: str = "prob",
                 backend: str | None = None, contact_options: dict | None = None, **ekf_options):
        from ..contact import get_source
        from ..estimation.ekf import ContactEKF

        self.robot = load_robot(robot)
        copts = dict(contact_options or {})
        if contact in ("lcd", "lcd-reduced"):
            copts.setdefault("backend", backend)
        self.source = get_source(contact, self.robot, model=model, **copts)
        self.ekf = ContactEKF(self.robot, weighting=weighting, backend=backend, **ekf_options)
        self.p_stable = {f: 1.0 for f in self.robot.feet}
        self._unread: set = set()  # feet observed since their probability was last computed
        self._ekf_joints, self._source_step = self.ekf.joints, self.source.step  # bound once
        self._source_observe, self._source_latest, self._due = self.source.observe, self.source.latest, \
            self.ekf.kin_update_due
        self.imu = self.ekf.imu  # imu() is the EKF's own (same signature): no wrapper in the loop

    def initialize(self, init: InitialState) -> None:
        """Start at ``init`` (``init.omega_i``, the gyro reading then, gives the IMU's lever-arm velocity)."""
        self.source.reset()
        self.p_stable.clear()
        self.p_stable.update({f: 1.0 for f in self.robot.feet})
        self._unread.clear()
        self.ekf.initialize(init)

    def imu(self, t_ns: int, omega_i, accel_i, accel_saturated: bool = False, gyro_saturated: bool = False) -> None:
        """One base-IMU sample: ``omega_i`` (3,) rad/s, ``accel_i`` (3,) m/s^2 specific force, IMU frame;
        ``accel_saturated`` / ``gyro_saturated``: the reading is clipped (extra process noise). (Each
        instance binds this name straight to its EKF's :meth:`ContactEKF.imu`, which this calls.)"""
        self.ekf.imu(t_ns, omega_i, accel_i, accel_saturated, gyro_saturated)

    def foot(self, foot: str, t_ns: int, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> float:
        """One F/T sample of ``foot`` (``f_ft`` N, ``tau_ft`` N m) with its foot IMU (``accel_foot`` m/s^2,
        ``omega_foot`` rad/s; the latest reading when it runs on its own clock): returns P(stable)."""
        p = self._source_step(foot, t_ns, f_ft, tau_ft, accel_foot, omega_foot)
        self.p_stable[foot] = p
        self._unread.discard(foot)
        return p

    def observe_foot(self, foot: str, t_ns: int, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> None:
        """:meth:`foot` without its return value: the sample goes into the contact source's state, and its
        P(stable) is computed when the next kinematic update reads it (module docstring)."""
        self._source_observe(foot, t_ns, f_ft, tau_ft, accel_foot, omega_foot)
        self._unread.add(foot)

    def joints(self, t_ns: int, q_j) -> None:
        """One joint-encoder sample ``q_j`` (nj,) rad in ``robot.joint_names`` order."""
        unread = self._unread
        if unread and self._due(t_ns):  # the probabilities of the feet observed since, now that they are read
            latest, p = self._source_latest, self.p_stable
            for f in unread:
                p[f] = latest(f)
            unread.clear()
        self._ekf_joints(t_ns, q_j, self.p_stable)  # (the EKF reads the probabilities, never keeps them)

    def estimate(self):
        """The current base estimate (:class:`serow_lcd.estimation.ekf.BaseEstimate`)."""
        return self.ekf.estimate()


@dataclass
class StreamResult(Result):
    """The outcome of :func:`stream_log`: sizes and the streaming loop's ``timings_s`` (``wall_s``,
    ``cpu_s``: process CPU time); the trajectory is ``result.trajectory`` (not serialised)."""

    log: str
    contact: str
    backend: str
    duration_s: float
    n_imu: int
    timings_s: dict
    info: dict = field(default_factory=dict)
    _trajectory: Trajectory | None = None

    @property
    def trajectory(self) -> Trajectory | None:
        return self._trajectory

    def us_per_imu_sample(self, clock: str = "cpu") -> float:
        return self.timings_s[f"{clock}_s"] / max(self.n_imu, 1) * 1e6


def stream_log(log, robot="talos", contact: str = "lcd", model: str | None = None, weighting: str = "prob",
               backend: str | None = None, init: InitialState | None = None, contact_on_demand: bool = True,
               **ekf_options) -> StreamResult:
    """Feed ``log`` (a :class:`~serow_lcd.log.Log` or a log path) through a :class:`StreamingEstimator`
    sample by sample (see the module docstring): the F/T samples through ``observe_foot`` when the kinematic
    update rate is limited (``kin_update_hz``), else, or with ``contact_on_demand=False``, through ``foot``
    (P(stable) at every F/T sample; the same trajectory)."""
    from ..contact.base import foot_samples

    est = StreamingEstimator(robot, contact=contact, model=model, weighting=weighting, backend=backend,
                             **ekf_options)
    rob, ekf = est.robot, est.ekf
    if not isinstance(log, Log):
        from ..io import read_log

        if not Path(log).exists():
            raise LogError(f"{log}: no such log")
        log = read_log(Path(log), config=rob.config)
    inputs = prepare_inputs(log, rob, None)
    log = est.source.prepare(log)  # as the source's batch reads it (LCD: virtual foot IMUs, the model that fits)
    feet = rob.feet
    fs = [foot_samples(log, f, need_imu=est.source.needs_imu) for f in feet]
    jf = [0] * len(feet)
    t_imu, om, ac = inputs.imu.t_ns, inputs.imu.omega, inputs.imu.accel
    t_kin, q = inputs.t_kin_ns, inputs.q_j
    init = ekf.start(inputs, init)
    sat = ekf.saturation  # the clipped samples found in the log (as run() flags them)
    sat_a = np.zeros(len(t_imu), dtype=bool) if sat is None else np.asarray(sat.accel, dtype=bool)
    sat_g = np.zeros(len(t_imu), dtype=bool) if sat is None else np.asarray(sat.gyro, dtype=bool)
    est.source.reset()
    t0 = int(init.t_ns)
    ni, nk = len(t_imu), len(t_kin)
    rows = ekf.row_buffer(inputs, t0)  # the rows est.estimate() gives, written in place
    # the online calls, bound once; with an update at every joint sample every probability is read anyway
    # (F/T and joints at one rate): foot() then, one compiled call per sample instead of observe + latest
    on_demand = contact_on_demand and ekf.kin_update_hz is not None
    imu, foot, joints, add_row = est.imu, est.observe_foot if on_demand else est.foot, est.joints, rows.add
    pending = None
    i = k = 0
    t0w, t0c = time.perf_counter(), time.process_time()
    t_imu_l, t_kin_l, sat_a, sat_g = t_imu.tolist(), t_kin.tolist(), sat_a.tolist(), sat_g.tolist()
    # per foot: its name, F/T force and torque, foot IMU accel and rate (None without one), stamps, count
    feeds = [(f, s.f_ft, s.tau_ft, s.accel_foot, s.omega_foot, s.t_ns.tolist(), len(s.t_ns)) for f, s in zip(feet, fs)]
    nfeet = range(len(feet))
    while i < ni or k < nk:
        imu_next = k >= nk or (i < ni and t_imu_l[i] <= t_kin_l[k])
        t = t_imu_l[i] if imu_next else t_kin_l[k]
        if pending is not None and t > pending:
            add_row(ekf)
            pending = None
        if imu_next:
            imu(t, om[i], ac[i], sat_a[i], sat_g[i])
            i += 1
            if t >= t0:
                pending = t
        else:
            for n in nfeet:  # every F/T sample of this foot up to the joint stamp
                f, F, T, A, W, ts, nts = feeds[n]
                j = jf[n]
                while j < nts and ts[j] <= t:
                    foot(f, ts[j], F[j], T[j], None if A is None else A[j], None if W is None else W[j])
                    j += 1
                jf[n] = j
            joints(t, q[k])
            k += 1
            if ekf._blind and ekf.t == t:
                add_row(ekf)  # the IMU is silent: a row per kinematic update (as run())
    if pending is not None:
        add_row(ekf)
    wall, cpu = time.perf_counter() - t0w, time.process_time() - t0c
    traj = ekf.rows_trajectory(rows, init, est.source.name)
    return StreamResult(log=str(log.meta.get("source", "<log>")), contact=contact, backend=ekf.backend,
                        duration_s=inputs.duration_s, n_imu=ni, timings_s={"wall_s": wall, "cpu_s": cpu},
                        info=dict(traj.info), _trajectory=traj)
