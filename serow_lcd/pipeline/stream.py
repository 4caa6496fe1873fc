"""Streaming contact estimation and EKF, sample by sample: what a robot's online loop calls.

    from serow_lcd.pipeline.stream import StreamingEstimator
    est = StreamingEstimator("talos", contact="lcd")
    est.initialize(init)                          # an estimation.base.InitialState (pose, velocity, joints)
    # then, as the samples arrive (stamps int64 ns, SI units, each sensor in its own frame):
    est.imu(t_ns, omega_i, accel_i)               # base IMU: the prediction
    est.foot("left", t_ns, f_ft, tau_ft, accel_foot, omega_foot)   # one foot's F/T + foot IMU: P(stable)
    est.joints(t_ns, q_j)                         # joint encoders: the kinematic update, latest P(stable)
    x = est.estimate()                            # BaseEstimate: R_wb, p_wb, v_wb, cov_diag, b_g, b_a

Every call goes straight to the contact source's ``step`` and the EKF's ``step``: nothing is buffered or
reordered, so samples must come in time order per stream, and a joint sample uses the probabilities of
the F/T samples fed before it (a foot not yet seen counts as stable, p = 1).

:func:`stream_log` feeds a :class:`~serow_lcd.log.Log` through these calls in time order (at one stamp:
IMU, then the feet's F/T, then joints; a foot's IMU interpolated onto its F/T stamps, as the batch
contact sources read it) and returns the trajectory with one row per base-IMU stamp, the same rows as
:func:`serow_lcd.pipeline.run.run` (tests/unit/test_stream.py), and the loop's wall and CPU time.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..estimation.base import (
    ImuSample,
    InitialState,
    KinematicsSample,
    Trajectory,
    prepare_inputs,
)
from ..geometry import so3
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

    def initialize(self, init: InitialState) -> None:
        """Start at ``init`` (``init.omega_i``, the gyro reading then, gives the IMU's lever-arm velocity)."""
        self.source.reset()
        self.p_stable = {f: 1.0 for f in self.robot.feet}
        self.ekf.initialize(init)

    def imu(self, t_ns: int, omega_i, accel_i, accel_saturated: bool = False, gyro_saturated: bool = False) -> None:
        """One base-IMU sample: ``omega_i`` (3,) rad/s, ``accel_i`` (3,) m/s^2 specific force, IMU frame;
        ``accel_saturated`` / ``gyro_saturated``: the reading is clipped (extra process noise)."""
        self.ekf.step(ImuSample(t_ns, omega_i, accel_i, accel_saturated, gyro_saturated))

    def foot(self, foot: str, t_ns: int, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> float:
        """One F/T sample of ``foot`` (``f_ft`` N, ``tau_ft`` N m) with its foot IMU (``accel_foot`` m/s^2,
        ``omega_foot`` rad/s; the latest reading when it runs on its own clock): returns P(stable)."""
        p = self.source.step(foot, t_ns, f_ft, tau_ft, accel_foot, omega_foot)
        self.p_stable[foot] = p
        return p

    def joints(self, t_ns: int, q_j) -> None:
        """One joint-encoder sample ``q_j`` (nj,) rad in ``robot.joint_names`` order."""
        self.ekf.step(KinematicsSample(t_ns, q_j, dict(self.p_stable)))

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
               backend: str | None = None, init: InitialState | None = None, **ekf_options) -> StreamResult:
    """Feed ``log`` (a :class:`~serow_lcd.log.Log` or a log path) through a :class:`StreamingEstimator`
    sample by sample (see the module docstring)."""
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
    feet = rob.feet
    fs = [foot_samples(log, f, need_imu=est.source.needs_imu) for f in feet]
    fts = [s.t_ns for s in fs]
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
    rows = []
    pending = None
    i = k = 0
    t0w, t0c = time.perf_counter(), time.process_time()
    while i < ni or k < nk:
        imu_next = k >= nk or (i < ni and t_imu[i] <= t_kin[k])
        t = int(t_imu[i]) if imu_next else int(t_kin[k])
        if pending is not None and t > pending:
            rows.append(est.estimate())
            pending = None
        if imu_next:
            est.imu(t, om[i], ac[i], bool(sat_a[i]), bool(sat_g[i]))
            i += 1
            if t >= t0:
                pending = t
        else:
            for n, f in enumerate(feet):  # every F/T sample of this foot up to the joint stamp
                s, ts, j = fs[n], fts[n], jf[n]
                while j < len(ts) and ts[j] <= t:
                    est.foot(f, int(ts[j]), s.f_ft[j], s.tau_ft[j],
                             None if s.accel_foot is None else s.accel_foot[j],
                             None if s.omega_foot is None else s.omega_foot[j])
                    j += 1
                jf[n] = j
            est.joints(t, q[k])
            k += 1
            if ekf._blind and ekf.t == t:
                rows.append(est.estimate())  # the IMU is silent: a row per kinematic update (as run())
    if pending is not None:
        rows.append(est.estimate())
    wall, cpu = time.perf_counter() - t0w, time.process_time() - t0c
    traj = Trajectory(t_ns=[r.t_ns for r in rows], p_wb=[r.p_wb for r in rows],
                      quat_wb=so3.Rs_to_quats_xyzw(np.array([r.R_wb for r in rows])),
                      v_wb=[r.v_wb for r in rows], cov_diag=[r.cov_diag for r in rows],
                      b_g=[r.b_g for r in rows], b_a=[r.b_a for r in rows],
                      info=dict(ekf.counters, init=init.source, weighting=weighting, contact_source=est.source.name))
    traj.check_finite()
    return StreamResult(log=str(log.meta.get("source", "<log>")), contact=contact, backend=ekf.backend,
                        duration_s=inputs.duration_s, n_imu=ni, timings_s={"wall_s": wall, "cpu_s": cpu},
                        info=dict(traj.info), _trajectory=traj)
