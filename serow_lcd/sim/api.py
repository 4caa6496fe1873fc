"""``simulate``: TALOS walking in MuJoCo over a scenario's floor, every sensor recorded with noise, plus ground
truth and contact labels, as a :class:`serow_lcd.log.Log` (written with :func:`serow_lcd.io.write_log`).

Timing: physics 1 kHz (``PHYSICS_DT_S``); whole-body control (placo IK with DCM feedback) 200 Hz
(``CONTROL_RATE_HZ``; ``control_rate_hz=`` chooses another divisor of 1 kHz, 500 Hz reproduces the logs of
the releases before it) with the PD target interpolated at 1 kHz and the feedforward torques held; base IMU,
foot IMUs, F/T, joints, ground truth and labels 500 Hz; mocap 200 Hz.
Random streams (floor, gait, sensor noise) are children of one ``numpy.random.SeedSequence(seed)``, so the
same seed and scenario give the same log on this software stack.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from ..errors import ConfigError
from ..geometry.frames import GRAVITY_M_S2
from ..log import (
    LABEL_NAMES,
    LABEL_SLIP,
    BaseStateStream,
    ImuStream,
    JointStream,
    LabelStream,
    Log,
    PoseStream,
    WrenchStream,
)
from ..results import Result, check_output, output_path
from ..robot import Robot
from .labels import LabelThresholds, contact_labels
from .scenario import FrictionMap, Patch, Scenario, command_schedule, load_scenario
from .sensors import RESOLUTION as RES
from .sensors import corrupt, noise_specs, perturb_quaternions, quantize_quat
from .sensors import quantize as qz
from .walking import Command, GaitParams, JointPD, Walker
from .world import _NO_CONTACTS, World

PHYSICS_DT_S = 0.001
CONTROL_RATE_HZ = 200.0     # whole-body control (placo IK) rate; the PD runs at the physics rate
SENSOR_DECIMATION = 2       # 500 Hz
MOCAP_DECIMATION = 5        # 200 Hz
HEADING_GAIN = 0.6          # rad/s per rad of heading error (ground-truth yaw feedback)
HEADING_MAX_RAD_S = 0.25
FALL_HEIGHT_M = 0.55       # base below this height (nominal ~0.99 m) ...
FALL_TILT_RAD = 0.8        # ... or tilted beyond this: the robot fell
LOW_MU, HIGH_MU = 0.3, 0.8
SETTLE_S = 0.2            # the controller runs this long before the log starts (see _run)


@dataclass
class SimulateResult(Result):
    """What one simulation produced. ``log`` (property) is the Log; ``truth`` the noise-free signals."""

    scenario: str
    seed: int
    requested_duration_s: float
    duration_s: float
    out: str | None
    fell: bool
    fell_at_s: float | None
    distance_m: float             # path length of the base (xy), sampled at 10 Hz
    displacement_m: float         # straight-line start-to-end distance (xy)
    wall_s: float
    realtime_factor: float        # simulated seconds per wall second
    step_duration_s: float
    label_shares: dict            # per foot and "all": {"stable", "no_contact", "slip"}
    shares_by_floor: dict         # {"mu<0.3", "0.3<=mu<0.8", "mu>=0.8"}: label shares of foot-samples there
    slip_samples_by_floor: dict   # share of all slip samples on each floor class
    n_patches: int
    _log: Log | None = field(default=None, repr=False)
    _truth: dict | None = field(default=None, repr=False)

    @property
    def log(self) -> Log:
        return self._log

    @property
    def truth(self) -> dict:
        return self._truth

    def summary(self) -> str:
        lines = [(f"scenario {self.scenario}  seed {self.seed}  simulated {self.duration_s:.1f} s in {self.wall_s:.1f} s "
                  f"wall ({self.realtime_factor:.2f}x real time)  step {self.step_duration_s:.2f} s"),
                 f"walked {self.distance_m:.2f} m (path), {self.displacement_m:.2f} m (start to end)"
                 + ("" if not self.fell else f"  FELL at {self.fell_at_s:.2f} s")]
        lines.append(f"{'labels':<14}{'stable':>8}{'no_contact':>12}{'slip':>8}")
        for k, s in list(self.label_shares.items()) + [(f"[{k}]", v) for k, v in self.shares_by_floor.items()]:
            if s:
                lines.append(f"{k:<14}{100 * s['stable']:>7.1f}%{100 * s['no_contact']:>11.1f}%{100 * s['slip']:>7.1f}%")
        if self.slip_samples_by_floor:
            lines.append("slip samples by floor: " + ", ".join(f"{k} {100 * v:.1f}%" for k, v in self.slip_samples_by_floor.items()))
        if self.out:
            lines.append(f"wrote {self.out}")
        return "\n".join(lines)


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    import pinocchio
    import placo  # noqa: F401

    out = {"mujoco": mujoco.__version__, "pinocchio": pinocchio.__version__}
    for pkg in ("placo", "serow-lcd", "example-robot-data-loaders"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:  # pragma: no cover - metadata missing in odd installs
            out[pkg] = "unknown"
    return out


def _yaw_of(R) -> float:
    return math.atan2(R[1, 0], R[0, 0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _shares(labels: np.ndarray) -> dict:
    n = max(len(labels), 1)
    return {name: float(np.count_nonzero(labels == k)) / n for k, name in LABEL_NAMES.items()}


def simulate(scenario, duration_s: float, seed: int, out=None, progress: bool = True, robot: str = "talos",
             compression: str | None = None, thresholds: LabelThresholds | None = None,
             keep_truth: bool = False, control_rate_hz: float | None = None) -> SimulateResult:
    """Simulate ``duration_s`` seconds of the scenario (a name, a YAML path or a :class:`Scenario`) with ``seed``.

    Returns a :class:`SimulateResult` whose ``log`` holds every stream; writes it to ``out`` (``.bag`` ROS1,
    ``.mcap``, or a ROS2 directory) when given. If the robot falls the simulation stops there, the log ends
    at the fall and ``fell`` is true. ``keep_truth`` keeps noise-free sensor signals in ``result.truth``.
    ``control_rate_hz``: the whole-body controller's rate (default ``CONTROL_RATE_HZ``; a divisor of the 1 kHz
    physics rate from 50 Hz up; 500 Hz gives the logs of releases before the 200 Hz default)."""
    t_wall0 = time.perf_counter()
    out_kind = _out_kind(out) if out is not None else None
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    duration_s, seed = _checked_duration(duration_s), _checked_seed(seed)
    decimation = _control_decimation(CONTROL_RATE_HZ if control_rate_hz is None else control_rate_hz)
    if out is not None:
        check_output(out, kind=out_kind, marker=ROS2_BAG_MARKER)
    th = thresholds or LabelThresholds()
    rb = Robot(robot)
    # one child stream each for the floor, the gait, the paper's sensor noise and the real-sensor effects (a
    # scenario without a ``sensors:`` section never draws from the last: its logs are as before it existed)
    rng_floor, rng_gait, rng_noise, rng_real = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))
    fmap = FrictionMap(sc, rng_floor)
    schedule = command_schedule(sc, duration_s, rng_gait)
    step_T = float(rng_gait.uniform(*sc.step_duration_s)) if sc.step_duration_s[1] > sc.step_duration_s[0] \
        else float(sc.step_duration_s[0])
    gait = GaitParams(step_duration_s=step_T, double_support_ratio=sc.double_support_ratio)
    world = World(rb, PHYSICS_DT_S)
    walker = Walker(rb, gait, PHYSICS_DT_S * decimation)
    pd = JointPD(rb, kp_ankle_low=gait.ankle_kp_low)
    p0, quat0, qj0 = walker.initial_state()
    world.set_state(p0, quat0, qj0)

    rec = _Recorder(world, rb.nj, round(duration_s / PHYSICS_DT_S))
    ctrl = _Controller(walker, pd, rb, world, fmap, rng_floor, schedule, sc.footstep_patches, rec, decimation)
    fell_at = _run(world, ctrl, rec, sc.name, duration_s, progress)
    rec.finish()

    labels = _labels(rb, rec, th)
    streams, ns = _measured_streams(rb, rec, rng_noise)
    if sc.sensors is not None:
        streams = sc.sensors.apply(streams, rng_real)
    figures = _label_figures(labels, rec)
    sim_dur = len(rec.t) * PHYSICS_DT_S * SENSOR_DECIMATION
    meta = {
        "robot": rb.config.name, "generator": "serow_lcd.sim", "scenario": sc.name, "scenario_source": Path(sc.source).name,
        "scenario_spec": sc.raw, "seed": seed, "requested_duration_s": duration_s, "duration_s": sim_dur,
        "fell": fell_at is not None, "fell_at_s": fell_at,
        "physics": {"engine": "mujoco", "dt_s": PHYSICS_DT_S, "solref": list(map(float, world.model.geom_solref[0])),
                    "cone": "pyramidal", "condim": int(world.model.geom_condim[0]), "feet": "box soles",
                    "friction": "per-sole coefficient of the patch under the sole centre"},
        "control": {"walk": "placo WalkPatternGenerator + KinematicsSolver, DCM feedback from the support foot, "
                            "swing placement feedback, flat swing sole, re-anchoring at the measured touchdown",
                    "torques": "joint PD + qfrc_bias + planned contact-wrench feedforward (-J^T w), load-dependent ankle stiffness",
                    "kp_ankle_low": float(pd.kp_ankle_low),
                    "rate_hz": 1.0 / (PHYSICS_DT_S * decimation), "pd_rate_hz": 1.0 / PHYSICS_DT_S, "kp_legs": float(pd.kp[0]), "kd_legs": float(pd.kd[0]),
                    "gait": {k: getattr(gait, k) for k in gait.__dataclass_fields__}},
        "log_starts_at_s": SETTLE_S,  # simulation (walker) time of log time 0; command times are simulation times
        "commands": [{"t_s": round(ts, 3), "vx": round(c.vx, 4), "vy": round(c.vy, 4), "wz": round(c.wz, 4)} for ts, c in schedule],
        "label_thresholds": th.to_dict(), "label_rule": "serow_lcd.sim.labels (docs/simulation.md)",
        "floor": fmap.describe(), "patches": fmap.describe()["patches"],
        "noise_discrete": {k: {"white": v.white, "bias_step": v.bias_step} for k, v in ns.items()},
        "real_sensor_effects": sc.sensors.to_dict() if sc.sensors is not None else None,
        "resolution": dict(RES),
        "rates_hz": {"imu": SENSOR_RATE_HZ, "ft": SENSOR_RATE_HZ, "joints": SENSOR_RATE_HZ, "ground_truth": SENSOR_RATE_HZ,
                     "labels": SENSOR_RATE_HZ, "mocap": 1.0 / (PHYSICS_DT_S * MOCAP_DECIMATION)},
        "versions": _versions(),
    }
    log = Log(labels=labels, meta=meta, **streams)
    out_s = None
    if out is not None:
        from ..io import write_log

        with output_path(out, kind=out_kind, marker=ROS2_BAG_MARKER) as staged:
            write_log(log, staged, config=robot, compression=compression)
        out_s = str(out)
    wall = time.perf_counter() - t_wall0
    return SimulateResult(scenario=sc.name, seed=seed, requested_duration_s=duration_s, duration_s=sim_dur, out=out_s,
                          fell=fell_at is not None, fell_at_s=fell_at, wall_s=wall,
                          realtime_factor=sim_dur / wall if wall > 0 else 0.0, step_duration_s=step_T,
                          n_patches=len(fmap.patches), _log=log, _truth=rec.truth() if keep_truth else None, **figures)


SENSOR_RATE_HZ = 1.0 / (PHYSICS_DT_S * SENSOR_DECIMATION)


def _checked_duration(duration_s) -> float:
    try:
        duration_s = float(duration_s)
    except (TypeError, ValueError):
        raise ConfigError(f"duration must be a number of seconds, got {duration_s!r}") from None
    if not (0.1 <= duration_s <= 3600.0):
        raise ConfigError(f"duration {duration_s} s is outside [0.1, 3600] s")
    return duration_s


def _control_decimation(rate_hz) -> int:
    """Physics ticks per control update for a controller at ``rate_hz`` (a divisor of the physics rate)."""
    try:
        rate_hz = float(rate_hz)
    except (TypeError, ValueError):
        raise ConfigError(f"control rate must be a number of Hz, got {rate_hz!r}") from None
    n = round(1.0 / (PHYSICS_DT_S * rate_hz)) if rate_hz > 0 else 0
    if not (1 <= n <= 20) or abs(n * PHYSICS_DT_S * rate_hz - 1.0) > 1e-9:
        raise ConfigError(f"control rate {rate_hz:g} Hz: must divide the {1.0 / PHYSICS_DT_S:g} Hz physics rate "
                          f"and be at least {1.0 / (20 * PHYSICS_DT_S):g} Hz (e.g. 500, 250, 200, 100)")
    return n


def _checked_seed(seed) -> int:
    if int(seed) != seed or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


class _Recorder:
    """The noise-free recordings: 500 Hz sensor samples (IMUs as the boxcar mean over the sensor period) and
    200 Hz mocap, in preallocated arrays cut to length by :meth:`finish`.

    In the loop a sample copies only what MuJoCo holds now (the sensor vector, the state, the sole contacts'
    points and world-frame forces, the F/T and sole frames, the sole velocities) and the sole normal forces the
    controller reads; :meth:`finish` computes the wrenches about the F/T and sole frames for every sample at
    once, with the arithmetic of one sample at a time (the same numbers to the bit)."""

    def __init__(self, world: World, nj: int, n_ticks: int):
        self.world, self.feet = world, list(world.feet)
        n_s, n_m = n_ticks // SENSOR_DECIMATION, n_ticks // MOCAP_DECIMATION
        nf = len(self.feet)
        self.rec: dict = {}
        self.t_ns = np.zeros(n_s, dtype=np.int64)
        self.sens = np.zeros((n_s, world.model.nsensordata))   # every sensor value, summed over the IMU period
        self.q, self.v, self.tau = np.zeros((n_s, nj)), np.zeros((n_s, nj)), np.zeros((n_s, nj))
        self.qpos7, self.qvel6 = np.zeros((n_s, 7)), np.zeros((n_s, 6))   # free joint: base pose and velocity
        self.p_ft, self.R_ft = np.zeros((n_s, nf, 3)), np.zeros((n_s, nf, 3, 3))
        self.p_sole, self.R_sole = np.zeros((n_s, nf, 3)), np.zeros((n_s, nf, 3, 3))
        self.v6_sole = np.zeros((n_s, nf, 6))   # sole-site velocity, sole frame: (omega, v)
        self.mu = np.zeros((n_s, nf))
        self._contacts: list = []               # per sample: World.contact_raw() of the sole contacts
        self.imu_n = np.zeros(n_s)  # physics ticks summed into each IMU sample
        self.mocap_t = np.zeros(n_m, dtype=np.int64)
        self.mocap_p, self.mocap_q = np.zeros((n_m, 3)), np.zeros((n_m, 4))
        self.n_s, self.n_m = n_s, n_m
        self.i_s = self.i_m = 0
        self._v6 = np.zeros(6)
        self._fz_last: dict = {}
        self._fz_of = 0             # samples whose normal forces are in _fz_last
        self._ft_body = np.array([fg.ft_body for fg in world.feet.values()])
        self._sole_body = np.array([fg.sole_body for fg in world.feet.values()])
        self._geom = np.array([fg.geom_id for fg in world.feet.values()])

    @property
    def t(self) -> np.ndarray:
        return self.rec["t"] if "t" in self.rec else self.t_ns[:self.i_s]

    def last_fz(self, foot: str, default: float) -> float:
        """The normal force (N) on the sole at the last sensor tick (``default`` before the first)."""
        if self._fz_of < self.i_s:   # computed when the controller asks (not every sample is followed by an update)
            self._fz_of = j = self.i_s
            foot_c, f_w, _, _ = self.world.decode_contacts(self._contacts[j - 1], torsional=False)
            F = np.zeros((len(self.feet), 3))
            for i in range(len(self.feet)):
                sel = foot_c == i
                if sel.any():
                    F[i] = f_w[sel].sum(axis=0)
            fz = np.matmul(self.R_sole[j - 1].transpose(0, 2, 1), F[:, :, None])[:, 2, 0].tolist()   # as in finish()
            self._fz_last.update(zip(self.feet, fz))
        return self._fz_last.get(foot, default)

    def measure_fz(self) -> None:
        """A sensor tick that is not logged (while settling): only the sole normal forces the controller reads."""
        world, d = self.world, self.world.data
        cw = world.foot_contact_wrenches()
        for k, fg in world.feet.items():
            P, F, Tf = cw[k]
            f_w, _ = world.wrench_about(P, F, Tf, d.xpos[fg.sole_body])
            self._fz_last[k] = float(d.xmat[fg.sole_body].reshape(3, 3)[:, 2] @ f_w)

    def sample(self, t: float, qpos7_pre, qvel6_pre, qj, vj, tau) -> None:
        """Start a sensor sample at time ``t`` (after mj_step: kinematics, contacts and sensors describe the
        state at t; ``qpos7_pre``/``qvel6_pre`` the free joint's state and ``qj``/``vj`` the joints' before the
        step)."""
        world, m, d, j = self.world, self.world.model, self.world.data, self.i_s
        self.t_ns[j] = round(t * 1e9)
        # IMUs: the boxcar mean over the sensor period [t, t + period), as an IMU's anti-aliasing filter and
        # decimation give; instantaneous samples would alias the control ripple
        self.imu_n[j] = 1
        self.sens[j] = d.sensordata
        self.q[j], self.v[j], self.tau[j] = qj, vj, tau
        self.qpos7[j], self.qvel6[j] = qpos7_pre, qvel6_pre
        self.p_ft[j], self.R_ft[j] = d.xpos[self._ft_body], d.xmat[self._ft_body].reshape(-1, 3, 3)
        self.p_sole[j], self.R_sole[j] = d.xpos[self._sole_body], d.xmat[self._sole_body].reshape(-1, 3, 3)
        self.mu[j] = m.geom_friction[self._geom, 0]
        self._contacts.append(world.contact_raw())
        for i, fg in enumerate(world.feet.values()):
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, fg.sole_site, self._v6, 1)
            self.v6_sole[j, i] = self._v6
        self.i_s += 1

    def accumulate_imus(self) -> None:
        """Add this physics tick's IMU readings to the open sample (until it holds a sensor period)."""
        if not (0 < self.i_s and self.imu_n[self.i_s - 1] < SENSOR_DECIMATION):
            return
        j = self.i_s - 1
        self.imu_n[j] += 1
        self.sens[j] += self.world.data.sensordata

    def mocap(self, t: float, qpos_pre) -> None:
        i = self.i_m
        self.mocap_t[i] = round(t * 1e9)
        self.mocap_p[i] = qpos_pre[:3]
        w_, x_, y_, z_ = qpos_pre[3:7]
        self.mocap_q[i] = (x_, y_, z_, w_)
        self.i_m += 1

    def finish(self) -> None:
        """Cut every array to what was recorded; IMU sums to means; the contact wrenches in the F/T and sole
        frames of every sample."""
        n_s, n_m, rec = self.i_s, self.i_m, self.rec
        sens = self.sens[:n_s] / self.imu_n[:n_s, None]
        adr = self.world.sensor_slices()
        rec["t"] = self.t_ns[:n_s]
        rec["imu_w"], rec["imu_a"] = sens[:, adr["base_imu_gyro"]], sens[:, adr["base_imu_acc"]]
        rec["q"], rec["v"], rec["tau"] = self.q[:n_s], self.v[:n_s], self.tau[:n_s]
        rec["p"] = self.qpos7[:n_s, :3]
        rec["quat"] = self.qpos7[:n_s][:, [4, 5, 6, 3]]
        rec["vw"], rec["wb"] = self.qvel6[:n_s, :3], self.qvel6[:n_s, 3:6]
        cs = self._contacts[:n_s]
        sample = np.repeat(np.arange(len(cs)), [len(c[0]) for c in cs])
        w = max([c[4].shape[1] for c in cs], default=0)   # constraint forces per contact (zero-padded)
        cs = [c if c[4].shape[1] == w else c[:4] + (np.pad(c[4], ((0, 0), (0, w - c[4].shape[1]))),) + c[5:]
              for c in cs]
        foot, F, T, P = self.world.decode_contacts(tuple(np.concatenate([c[i] for c in cs]) if cs else z
                                                         for i, z in enumerate(_NO_CONTACTS)))
        for i, k in enumerate(self.feet):
            rec[f"{k}_fimu_w"], rec[f"{k}_fimu_a"] = sens[:, adr[f"{k}_foot_imu_gyro"]], sens[:, adr[f"{k}_foot_imu_acc"]]
            sel = foot == i
            for name, p_w, R_w in (("ft", self.p_ft, self.R_ft), ("sole", self.p_sole, self.R_sole)):
                f_w, tau_w = _wrenches_about(sample[sel], P[sel], F[sel], T[sel], p_w[:n_s, i], n_s)
                R_T = R_w[:n_s, i].transpose(0, 2, 1)
                rec[f"{k}_{name}_f"] = np.matmul(R_T, f_w[:, :, None])[:, :, 0]
                rec[f"{k}_{name}_t"] = np.matmul(R_T, tau_w[:, :, None])[:, :, 0]
            rec[f"{k}_sole_w"], rec[f"{k}_sole_v"] = self.v6_sole[:n_s, i, :3], self.v6_sole[:n_s, i, 3:]
            rec[f"{k}_mu"] = self.mu[:n_s, i]
        self.mocap_t, self.mocap_p, self.mocap_q = self.mocap_t[:n_m], self.mocap_p[:n_m], self.mocap_q[:n_m]

    def truth(self) -> dict:
        """The noise-free signals (``SimulateResult.truth``)."""
        rec = self.rec
        truth = {"t_ns": rec["t"], "q": rec["q"], "v": rec["v"], "tau": rec["tau"],
                 "base_imu_omega": rec["imu_w"], "base_imu_accel": rec["imu_a"],
                 "mocap_p": self.mocap_p, "mocap_quat": self.mocap_q}
        for k in self.feet:
            truth.update({f"{k}_ft_force": rec[f"{k}_ft_f"], f"{k}_ft_torque": rec[f"{k}_ft_t"],
                          f"{k}_foot_imu_omega": rec[f"{k}_fimu_w"], f"{k}_foot_imu_accel": rec[f"{k}_fimu_a"],
                          f"{k}_sole_force": rec[f"{k}_sole_f"], f"{k}_sole_torque": rec[f"{k}_sole_t"],
                          f"{k}_sole_v": rec[f"{k}_sole_v"], f"{k}_sole_omega": rec[f"{k}_sole_w"]})
        return truth


def _wrenches_about(sample, P, F, T_free, p_w, n_s: int):
    """Per sample: the total force and moment (world frame) of the contact forces ``F`` (n, 3) at the points
    ``P`` (n, 3) of that ``sample`` (n,) (in sample order) plus their torsional moments ``T_free`` (n, 3), about
    that sample's point ``p_w`` (n_s, 3); zeros for a sample without contacts. The sums run over each
    sample's contacts in order, as :meth:`World.wrench_about` sums one sample (the same numbers to the bit)."""
    r = P - p_w[sample]
    m = r[:, [1, 2, 0]] * F[:, [2, 0, 1]] - r[:, [2, 0, 1]] * F[:, [1, 2, 0]]
    f_sum, m_sum, t_sum = np.zeros((n_s, 3)), np.zeros((n_s, 3)), np.zeros((n_s, 3))
    if len(sample):
        start = np.flatnonzero(np.r_[True, sample[1:] != sample[:-1]])
        rank = np.arange(len(sample)) - np.repeat(start, np.diff(np.r_[start, len(sample)]))
        for kth in range(int(rank.max()) + 1):   # k-th contact of every sample at once
            sel = rank == kth
            s = sample[sel]
            f_sum[s] += F[sel]
            m_sum[s] += m[sel]
            t_sum[s] += T_free[sel]
        # numpy sums the moments of 8 or more contacts pairwise (World.wrench_about's array is column-major)
        for j in np.unique(sample[rank == 7]).tolist():
            sel = sample == j
            m_sum[j] = World.wrench_about(P[sel], F[sel], np.zeros(3), p_w[j])[1]
    return f_sum, m_sum + t_sum


class _Controller:
    """Whole-body control every ``decimation`` physics ticks (the command schedule with heading feedback, placo
    walk and IK, contact wrench feedforward, load-dependent ankles, footstep patches) and the PD target at every
    physics tick between updates."""

    def __init__(self, walker: Walker, pd: JointPD, rb: Robot, world: World, fmap: FrictionMap, rng_floor, schedule,
                 footstep_patches, rec: _Recorder, decimation: int):
        self.walker, self.pd, self.rb, self.world, self.fmap, self.rng_floor = walker, pd, rb, world, fmap, rng_floor
        self.schedule, self.fp, self.rec, self.decimation = schedule, footstep_patches, rec, decimation
        self.sched_i, self.cmd, self.yaw_des = 0, schedule[0][1], 0.0
        q_prev, _ = world.joint_state()
        self.q_tgt, self.v_tgt = q_prev.copy(), np.zeros(rb.nj)
        self.q_prev = q_prev.copy()
        self.was_both = True
        self.tau_ff = None

    def update(self, t: float) -> None:
        """A control update at time ``t``: new joint targets, feedforward torques and ankle stiffness."""
        d, world, walker = self.world.data, self.world, self.walker
        while self.sched_i + 1 < len(self.schedule) and self.schedule[self.sched_i + 1][0] <= t:
            self.sched_i += 1
            self.cmd = self.schedule[self.sched_i][1]
        cmd = self.cmd
        R_wb = d.xmat[world.base_body].reshape(3, 3)
        self.yaw_des = _wrap(self.yaw_des + cmd.wz * PHYSICS_DT_S * self.decimation)
        wz = cmd.wz + float(min(max(HEADING_GAIN * _wrap(self.yaw_des - _yaw_of(R_wb)), -HEADING_MAX_RAD_S),
                                HEADING_MAX_RAD_S))   # np.clip of a scalar, without its overhead
        walker.set_command(Command(cmd.vx, cmd.vy, wz))
        mujoco.mj_subtreeVel(world.model, d)
        meas = {"R_base": R_wb.copy(), "com": d.subtree_com[world.base_body].copy(),
                "com_vel": d.subtree_linvel[world.base_body].copy(),
                "p_sole": {k: d.xpos[fg.sole_body].copy() for k, fg in world.feet.items()},
                "R_sole": {k: d.xmat[fg.sole_body].reshape(3, 3).copy() for k, fg in world.feet.items()},
                "fz_sole": {k: self.rec.last_fz(k, 0.0) for k in world.feet}}
        self.q_prev = self.q_tgt
        self.q_tgt, self.v_tgt = walker.step(meas)
        self.tau_ff = _load_feedforward(walker, self.rb, world, self.rec)
        _ankle_compliance(walker, self.pd, self.rec, world.mass_kg * GRAVITY_M_S2)
        both = walker.traj.support_is_both(walker.t)
        if self.fp is not None and self.was_both and not both and walker.t >= self.fp.start_after_s:
            _maybe_footstep_patch(walker, world, self.fmap, self.fp, self.rng_floor, meas)
        self.was_both = both

    def target(self, k: int) -> np.ndarray:
        """The PD position target at the ``k``-th physics tick (0 ...) after the last update: the previous
        target moved linearly to the new one over the control period (reached at its last tick)."""
        w = (k + 1) / self.decimation
        return self.q_tgt if w >= 1.0 else (1.0 - w) * self.q_prev + w * self.q_tgt

    def torques(self, q_cmd, qj, vj) -> np.ndarray:
        return self.pd.torques(qj, vj, q_cmd, self.v_tgt, self.world.data.qfrc_bias[self.world.vadr], self.tau_ff)


def _run(world: World, ctrl: _Controller, rec: _Recorder, name: str, duration_s: float, progress: bool):
    """The 1 kHz physics loop: friction under each sole, control, PD torques, mj_step, recording, fall
    detection. Returns the time of a fall (s, log time) or None.

    The initial posture is placed on the floor kinematically, and the first tens of milliseconds are a landing
    transient (the soles sink into the soft contact; the base accelerometer and the normal forces ring). The
    loop therefore runs ``SETTLE_S`` before the log starts: log time 0 is simulation time ``SETTLE_S``, well
    inside the walk's initial double support (about 0.7 s), so every log starts standing still and settled."""
    m, d = world.model, world.data
    sole_bodies = [fg.sole_body for fg in world.feet.values()]
    sole_geoms = [fg.geom_id for fg in world.feet.values()]
    mu_at, base_body, cos_tilt = ctrl.fmap.mu_at, world.base_body, math.cos(FALL_TILT_RAD)
    # MuJoCo's arrays (views that stay valid), looked up once: the loop body runs 1000 times per simulated second
    qpos, qvel, xpos, xmat, qfrc_applied, friction = d.qpos, d.qvel, d.xpos, d.xmat, d.qfrc_applied, m.geom_friction
    qadr, vadr, decimation, step = world.qadr, world.vadr, ctrl.decimation, mujoco.mj_step
    skip = round(SETTLE_S / PHYSICS_DT_S)
    n_ticks = round(duration_s / PHYSICS_DT_S) + skip
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_ticks // 100, file=sys.stderr, desc=f"simulate {name} {duration_s:g} s",
                   bar_format="{l_bar}{bar}| [{elapsed}<{remaining}]", disable=None)  # None: off a terminal, no bar
    try:
        for tick_sim in range(n_ticks):
            t_sim, tick = tick_sim * PHYSICS_DT_S, tick_sim - skip  # walker time; log tick (< 0 while settling)
            t = tick * PHYSICS_DT_S
            # friction under each sole (sole centre from the last step)
            for (x, y), gid in zip(xpos[sole_bodies, :2].tolist(), sole_geoms):
                friction[gid, 0] = mu_at(x, y)
            k_ctrl = tick_sim % decimation
            if k_ctrl == 0:
                ctrl.update(t_sim)
            q_cmd = ctrl.target(k_ctrl)
            qj, vj = qpos[qadr], qvel[vadr]   # copies (the state before the step)
            sample = tick >= 0 and tick % SENSOR_DECIMATION == 0 and rec.i_s < rec.n_s
            mocap = tick >= 0 and tick % MOCAP_DECIMATION == 0 and rec.i_m < rec.n_m
            if sample or mocap:
                base_pre = qpos[:7].copy(), qvel[:6].copy()   # free joint: pose, velocity
            tau = ctrl.torques(q_cmd, qj, vj)
            qfrc_applied[vadr] = tau
            step(m, d)
            if tick < 0:
                if tick % SENSOR_DECIMATION == 0:
                    rec.measure_fz()
            else:
                if sample:
                    rec.sample(t, *base_pre, qj, vj, tau)
                else:
                    rec.accumulate_imus()
                if mocap:
                    rec.mocap(t, base_pre[0])
            if bar is not None and tick_sim % 100 == 99:
                bar.update(1)
            if qpos[2] < FALL_HEIGHT_M or xmat[base_body, 8] < cos_tilt:
                return max(t, 0.0)
    finally:
        if bar is not None:
            bar.close()
    return None


def _labels(rb: Robot, rec: _Recorder, th: LabelThresholds) -> dict:
    """Per-foot contact labels from the noise-free sole wrench and velocity (:mod:`.labels`)."""
    r, labels = rec.rec, {}
    for k in rec.feet:
        fc = rb.config.feet[k]
        lab = contact_labels(r[f"{k}_sole_f"], r[f"{k}_sole_t"], r[f"{k}_sole_v"], r[f"{k}_sole_w"],
                             r[f"{k}_mu"], fc.length_m / 2, fc.width_m / 2, th)
        labels[k] = LabelStream(t_ns=r["t"], label=lab, mu=r[f"{k}_mu"], f_normal=qz(r[f"{k}_sole_f"][:, 2], RES["f_normal"]))
    return labels


def _measured_streams(rb: Robot, rec: _Recorder, rng_noise) -> tuple[dict, dict]:
    """The sensor streams with the config's noise (:mod:`.sensors`) and their resolution: ``Log`` keyword
    arguments (base_imu, foot_imu, ft, joints, mocap, ground_truth), and the discrete noise specs."""
    r, feet = rec.rec, rec.feet
    ns = noise_specs(rb.config.noise, SENSOR_RATE_HZ, SENSOR_RATE_HZ)
    t_ns = r["t"]
    w_meas, _ = corrupt(r["imu_w"], ns["gyro"], rng_noise)
    a_meas, _ = corrupt(r["imu_a"], ns["accel"], rng_noise)
    base_imu = ImuStream(t_ns=t_ns, omega=qz(w_meas, RES["gyro"]), accel=qz(a_meas, RES["accel"]), frame_id=rb.config.imu_frame)
    foot_imu, ft = {}, {}
    for k in feet:
        fc = rb.config.feet[k]
        fw, _ = corrupt(r[f"{k}_fimu_w"], ns["gyro"], rng_noise)
        fa, _ = corrupt(r[f"{k}_fimu_a"], ns["accel"], rng_noise)
        foot_imu[k] = ImuStream(t_ns=t_ns, omega=qz(fw, RES["gyro"]), accel=qz(fa, RES["accel"]),
                                frame_id=fc.imu_frame or fc.sole_frame)
        ff, _ = corrupt(r[f"{k}_ft_f"], ns["force"], rng_noise)
        ftq, _ = corrupt(r[f"{k}_ft_t"], ns["torque"], rng_noise)
        ft[k] = WrenchStream(t_ns=t_ns, force=qz(ff, RES["force"]), torque=qz(ftq, RES["torque"]), frame_id=fc.ft_frame)
    qn, _ = corrupt(r["q"], ns["encoder_q"], rng_noise)
    vn, _ = corrupt(r["v"], ns["encoder_v"], rng_noise)
    taun, _ = corrupt(r["tau"], ns["effort"], rng_noise)
    joints = JointStream(t_ns=t_ns, names=tuple(rb.joint_names), q=qz(qn, RES["encoder_q"]), v=qz(vn, RES["encoder_v"]),
                         tau=qz(taun, RES["effort"]))
    n_m = len(rec.mocap_t)
    mp, _ = corrupt(rec.mocap_p, ns["mocap_p"], rng_noise)
    mq = perturb_quaternions(rec.mocap_q, ns["mocap_R"].white, rng_noise) if n_m else rec.mocap_q
    mocap = PoseStream(t_ns=rec.mocap_t, p_wb=qz(mp, RES["position"]), quat_wb=quantize_quat(mq) if n_m else mq,
                       frame_id="world")
    gt = BaseStateStream(t_ns=t_ns, p_wb=qz(r["p"], RES["position"]),
                         quat_wb=quantize_quat(r["quat"]) if len(t_ns) else r["quat"],
                         v_wb=qz(r["vw"], RES["velocity"]), omega_b=qz(r["wb"], RES["velocity"]), frame_id="world")
    return dict(base_imu=base_imu, joints=joints, ft=ft, foot_imu=foot_imu, mocap=mocap, ground_truth=gt), ns


def _label_figures(labels: dict, rec: _Recorder) -> dict:
    """Label shares (per foot, all, by floor class), where the slips are, distance and displacement walked."""
    feet = list(labels)
    n_s = len(rec.t)
    all_lab = np.concatenate([labels[k].label for k in feet]) if n_s else np.zeros(0, np.int8)
    all_mu = np.concatenate([labels[k].mu for k in feet]) if n_s else np.zeros(0)
    label_shares = {k: _shares(labels[k].label) for k in feet}
    label_shares["all"] = _shares(all_lab)
    classes = {f"mu<{LOW_MU}": all_mu < LOW_MU, f"{LOW_MU}<=mu<{HIGH_MU}": (all_mu >= LOW_MU) & (all_mu < HIGH_MU),
               f"mu>={HIGH_MU}": all_mu >= HIGH_MU}
    shares_by_floor = {k: _shares(all_lab[msk]) for k, msk in classes.items() if np.any(msk)}
    n_slip = int(np.count_nonzero(all_lab == LABEL_SLIP))
    slip_by_floor = {k: float(np.count_nonzero(all_lab[msk] == LABEL_SLIP)) / n_slip
                     for k, msk in classes.items()} if n_slip else {}
    xy = rec.rec["p"][::50, :2]
    dist = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))) if len(xy) > 1 else 0.0
    disp = float(np.linalg.norm(xy[-1] - xy[0])) if len(xy) > 1 else 0.0
    return dict(label_shares=label_shares, shares_by_floor=shares_by_floor, slip_samples_by_floor=slip_by_floor,
                distance_m=dist, displacement_m=disp)



ROS2_BAG_MARKER = "metadata.yaml"  # an existing sqlite3 bag directory --out replaces holds it


def _out_kind(out) -> str:
    """``file`` for a ``.bag`` / ``.mcap`` output, ``dir`` for a ROS2 sqlite3 bag directory (no suffix)."""
    suffix = Path(out).suffix.lower()
    if suffix in (".bag", ".mcap"):
        return "file"
    if suffix:
        raise ConfigError(f"--out {out}: a log is a .bag (ROS1) or .mcap (ROS2) file or a directory name "
                          f"without a suffix (ROS2 sqlite3), not '{suffix}'")
    return "dir"


def _ankle_compliance(walker: Walker, pd: JointPD, rec: _Recorder, weight_n: float) -> None:
    """Soft ankles on a foot that does not carry the robot alone, stiff ones in single support.

    With the legs' stiff PD the centre of pressure of a foot that carries part of the weight follows the
    smallest ankle tracking error (0.1 degree at 5000 N m/rad is 9 N m: 9 cm of CoP shift under 100 N), and in
    double support the two stiff legs form a closed chain whose small kinematic mismatches roll a foot onto an
    edge. The ankle stiffness (pitch and roll) is ``ankle_kp_low`` up to ``ankle_load_soft`` of the weight on
    the foot (the measured normal force of the last recorded sample) and rises linearly to the full leg
    stiffness at ``ankle_load_full``; a foot in the air (< 20 N) has stiff ankles to follow its swing
    trajectory."""
    g = walker.gait
    for foot in ("left", "right"):
        fz = rec.last_fz(foot, weight_n / 2)
        if fz < 20.0:
            s = 1.0
        else:
            s = (fz / weight_n - g.ankle_load_soft) / max(g.ankle_load_full - g.ankle_load_soft, 1e-3)
        pd.set_ankle_stiffness(foot, s)


def _load_feedforward(walker: Walker, rb: Robot, world: World, rec: _Recorder) -> np.ndarray | None:
    """Joint torques ``-J^T w`` that carry the planned contact wrench ``w`` of each stance foot (the body's
    weight and the planned CoM acceleration at the planned ZMP, :meth:`Walker.planned_loads`), so the stiff PD
    does not have to build the support torques from tracking errors (a few degrees in the stance leg, which
    leaned the trunk back and put the swing foot down heel first). ``J`` is MuJoCo's Jacobian of the sole
    site (joint columns). Each foot's share is capped by its measured normal force (the last recorded
    sample), so an unloaded or not yet landed foot gets no support torque."""
    gain = walker.gait.load_feedforward
    if gain <= 0.0:
        return None
    fc = rb.config.feet["left"]
    loads = walker.planned_loads(world.mass_kg, fc.length_m / 2, fc.width_m / 2)
    if not loads:
        return None
    m, d = world.model, world.data
    tau = np.zeros(rb.nj)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for foot, (f_s, m_s) in loads.items():
        fz_meas = rec.last_fz(foot, 0.0)
        scale = gain * min(max(fz_meas / max(float(f_s[2]), 1.0), 0.0), 1.0)
        if scale <= 0.0:
            continue
        fg = world.feet[foot]
        R_ws = d.site_xmat[fg.sole_site].reshape(3, 3)
        mujoco.mj_jacSite(m, d, jacp, jacr, fg.sole_site)
        tau -= scale * (jacp[:, world.vadr].T @ (R_ws @ f_s) + jacr[:, world.vadr].T @ (R_ws @ m_s))
    return tau


def _maybe_footstep_patch(walker: Walker, world: World, fmap: FrictionMap, fp, rng, meas) -> None:
    """At lift-off, with probability ``fp.probability``, lay a low-friction patch where the swing foot will land
    (the plan's landing pose moved into the simulator's world through the support foot)."""
    if rng.random() >= fp.probability:
        return
    mu = float(rng.uniform(*fp.mu))
    tr, t = walker.traj, walker.t
    support = "left" if str(tr.support_side(t)) == "left" else "right"
    swing = "right" if support == "left" else "left"
    t_land = tr.get_part_t_end(t)
    T_land = tr.get_T_world_right(t_land) if swing == "right" else tr.get_T_world_left(t_land)
    T_sup = tr.get_T_world_left(t) if support == "left" else tr.get_T_world_right(t)
    # plan frame -> simulator frame via the measured support sole (yaw and xy only: the floor is flat)
    yaw_off = _yaw_of(meas["R_sole"][support]) - _yaw_of(T_sup[:3, :3])
    c, s = math.cos(yaw_off), math.sin(yaw_off)
    dxy = T_land[:2, 3] - T_sup[:2, 3]
    p = meas["p_sole"][support][:2] + np.array([c * dxy[0] - s * dxy[1], s * dxy[0] + c * dxy[1]])
    yaw = _yaw_of(T_land[:3, :3]) + yaw_off
    fmap.add_patch(Patch(cx=float(p[0]), cy=float(p[1]), hx=fp.size_m[0] / 2, hy=fp.size_m[1] / 2, mu=mu, yaw=yaw,
                         source="footstep"))
