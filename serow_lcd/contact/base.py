"""The contact-source interface: per-foot probability of stable contact from a foot's F/T and IMU.

A :class:`ContactSource` is one object per log run. It offers

* ``step(foot, t_ns, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> float``: P(stable) for one sample
  (the streaming path used inside an estimator loop; sources with memory keep it per foot);
* ``batch(log) -> ContactProbabilities``: P(stable) at every F/T stamp of every foot of a :class:`Log`.
  The default ``batch`` is the streaming path in a loop; sources that vectorise it are checked against
  the loop in ``tests/unit/test_contact_*.py``;
* ``reset()``: forget the per-foot state (hysteresis, filters, FCM batches).

Inputs (all in the foot's sensor frames, SI units):
``f_ft`` (3,) N and ``tau_ft`` (3,) N m the wrench the ground applies to the foot, at the F/T sensor;
``accel_foot`` (3,) m/s^2 the foot IMU specific force (gravity included, as a Log stores it) and
``omega_foot`` (3,) rad/s the foot IMU angular velocity. Sources that do not use the IMU ignore it.

For a :class:`Log`, the foot IMU of a foot is linearly interpolated onto that foot's F/T stamps
(:func:`foot_samples`). Labels follow the project's convention: 0 stable, 1 no contact, 2 slip; a source
returns P(label == 0).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, LogError, SerowError
from ..log import LABEL_STABLE, Log, interp_to
from ..results import Result


@dataclass
class ContactProbabilities(Result):
    """Per-foot stable-contact probabilities of a whole log.

    ``t_ns``: foot -> (N,) int64 stamps (the foot's F/T stamps);
    ``p_stable``: foot -> (N,) float64 in [0, 1], P(stable contact) at those stamps;
    ``source``: the name of the contact source that produced them."""

    t_ns: dict
    p_stable: dict
    source: str = ""

    def __post_init__(self) -> None:
        for foot in self.p_stable:
            if foot not in self.t_ns:
                raise SerowError(f"contact probabilities: foot '{foot}' has probabilities but no stamps")
            self.t_ns[foot] = np.asarray(self.t_ns[foot], dtype=np.int64).reshape(-1)
            p = np.asarray(self.p_stable[foot], dtype=np.float64).reshape(-1)
            if p.shape != self.t_ns[foot].shape:
                raise SerowError(f"contact probabilities: foot '{foot}' has {p.size} probabilities "
                                 f"for {self.t_ns[foot].size} stamps")
            if p.size and (not np.all(np.isfinite(p)) or p.min() < 0.0 or p.max() > 1.0):
                raise SerowError(f"contact probabilities from '{self.source}': foot '{foot}' has values "
                                 f"outside [0, 1] or non-finite")
            self.p_stable[foot] = p

    @property
    def feet(self) -> list[str]:
        return list(self.p_stable.keys())

    def at(self, foot: str, t_ns) -> np.ndarray:
        """P(stable) of ``foot`` at stamps ``t_ns`` (the latest sample at or before each stamp; the first
        sample before the stream starts)."""
        ts = self.t_ns[foot]
        i = np.searchsorted(ts, np.asarray(t_ns, dtype=np.int64), side="right") - 1
        return self.p_stable[foot][np.clip(i, 0, len(ts) - 1)]

    def summary(self) -> str:
        lines = [f"contact source {self.source}"]
        for foot in self.feet:
            p = self.p_stable[foot]
            share = float(np.mean(p >= 0.5)) if p.size else float("nan")
            lines.append(f"  {foot}: {p.size} samples, P(stable) mean {p.mean() if p.size else float('nan'):.3f}, "
                         f"share >= 0.5: {share:.3f}")
        return "\n".join(lines)


@dataclass
class FootSamples:
    """One foot's inputs at its F/T stamps: ``t_ns`` (N,), ``f_ft`` (N,3) N, ``tau_ft`` (N,3) N m,
    ``accel_foot`` (N,3) m/s^2 and ``omega_foot`` (N,3) rad/s (None when the log has no foot IMU)."""

    t_ns: np.ndarray
    f_ft: np.ndarray
    tau_ft: np.ndarray
    accel_foot: np.ndarray | None = None
    omega_foot: np.ndarray | None = None


def foot_samples(log: Log, foot: str, need_imu: bool = False) -> FootSamples:
    """The F/T of ``foot`` and its foot IMU linearly interpolated onto the F/T stamps."""
    if foot not in log.ft:
        raise LogError(f"log has no F/T stream for foot '{foot}' (feet with F/T: {', '.join(log.ft) or 'none'})")
    ft = log.ft[foot]
    if len(ft) == 0:
        raise LogError(f"F/T stream of foot '{foot}' is empty")
    for name, arr in (("force", ft.force), ("torque", ft.torque)):
        if not np.all(np.isfinite(arr)):
            raise LogError(f"F/T stream of foot '{foot}': field '{name}' has non-finite values")
    acc = om = None
    imu = log.foot_imu.get(foot)
    if imu is not None and len(imu) > 0:
        if not (np.all(np.isfinite(imu.accel)) and np.all(np.isfinite(imu.omega))):
            raise LogError(f"foot IMU stream of foot '{foot}' has non-finite values")
        if len(imu) == 1:
            acc = np.repeat(imu.accel, len(ft), axis=0)
            om = np.repeat(imu.omega, len(ft), axis=0)
        else:
            acc = interp_to(imu.t_ns, imu.accel, ft.t_ns)
            om = interp_to(imu.t_ns, imu.omega, ft.t_ns)
    elif need_imu:
        raise LogError(f"log has no foot IMU stream for foot '{foot}': this contact source needs it")
    return FootSamples(ft.t_ns.copy(), ft.force, ft.torque, acc, om)


class ContactSource:
    """Base class of the contact sources; see the module docstring. Subclasses set ``name``, implement
    ``step`` (and ``reset`` when they keep state) and may override ``batch`` with a vectorised form."""

    name: str = ""
    needs_imu: bool = False

    def __init__(self, robot=None):
        self.robot = robot
        self._p_latest: dict = {}

    def reset(self) -> None:
        """Forget all per-foot state (subclasses that keep more call this too)."""
        self._p_latest = {}

    def step(self, foot: str, t_ns: int, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> float:
        raise NotImplementedError

    def prepare(self, log: Log) -> Log:
        """The log as this source reads it (the LCD source adds virtual foot IMUs where the log has none); here
        the log itself."""
        return log

    def observe(self, foot: str, t_ns: int, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> None:
        """One sample into the source's state, P(stable) left to :meth:`latest` (for when it is read less
        often than the samples come). Here the step itself, its result kept: sources whose step costs little
        need no more; the LCD source overrides both and leaves out the forward pass."""
        self._p_latest[foot] = self.step(foot, t_ns, f_ft, tau_ft, accel_foot, omega_foot)

    def latest(self, foot: str) -> float:
        """P(stable) of the latest sample of ``foot`` given to :meth:`observe` (1.0 before any)."""
        return self._p_latest.get(foot, 1.0)

    def feet(self, log: Log) -> list[str]:
        return list(log.ft.keys())

    def batch(self, log: Log) -> ContactProbabilities:
        """P(stable) at every F/T stamp of every foot: the streaming path in a loop (after ``reset``)."""
        self.reset()
        t_out, p_out = {}, {}
        for foot in self.feet(log):
            s = foot_samples(log, foot, need_imu=self.needs_imu)
            p = np.empty(len(s.t_ns))
            for i in range(len(s.t_ns)):
                p[i] = self.step(foot, int(s.t_ns[i]), s.f_ft[i], s.tau_ft[i],
                                 None if s.accel_foot is None else s.accel_foot[i],
                                 None if s.omega_foot is None else s.omega_foot[i])
            t_out[foot], p_out[foot] = s.t_ns, p
        return ContactProbabilities(t_out, p_out, source=self.name)


def nearest_labels(log: Log, foot: str, t_ns: np.ndarray) -> np.ndarray:
    """The ground-truth label of ``foot`` nearest in time to each stamp of ``t_ns`` (int8)."""
    lab = log.labels.get(foot)
    if lab is None or len(lab) == 0:
        raise LogError(f"log has no ground-truth contact labels for foot '{foot}' "
                       f"(feet with labels: {', '.join(log.labels) or 'none'})")
    tl = lab.t_ns
    j = np.clip(np.searchsorted(tl, t_ns), 1, max(len(tl) - 1, 1))
    if len(tl) == 1:
        return np.repeat(lab.label, len(t_ns))
    left_closer = (t_ns - tl[j - 1]) <= (tl[j] - t_ns)
    return lab.label[np.where(left_closer, j - 1, j)]


class TruthSource(ContactSource):
    """The log's ground-truth labels as probabilities: p = 1 where the label is 0 (stable), else 0.

    ``batch(log)`` maps each F/T stamp to the nearest label sample of that foot. Streaming needs the label:
    ``step(..., label=L)`` returns ``1.0 if L == 0 else 0.0``; without ``label`` it raises a SerowError
    (a live robot has no ground truth)."""

    name = "truth"

    def step(self, foot, t_ns, f_ft, tau_ft, accel_foot=None, omega_foot=None, label=None) -> float:
        if label is None:
            raise SerowError("contact source 'truth' works on a whole log (batch) or with step(..., label=L): "
                             "it has no ground-truth label for a streamed sample")
        return 1.0 if int(label) == LABEL_STABLE else 0.0

    def batch(self, log: Log) -> ContactProbabilities:
        t_out, p_out = {}, {}
        for foot in self.feet(log):
            t = log.ft[foot].t_ns.copy() if foot in log.ft else None
            if t is None:
                raise LogError(f"log has no F/T stream for foot '{foot}'")
            lab = nearest_labels(log, foot, t)
            t_out[foot], p_out[foot] = t, (lab == LABEL_STABLE).astype(np.float64)
        return ContactProbabilities(t_out, p_out, source=self.name)


def robot_weight_n(robot) -> float:
    w = getattr(robot, "weight_n", None)
    if w is None or not np.isfinite(w) or w <= 0:
        raise ConfigError("contact source needs a robot with a positive weight (robot.weight_n)")
    return float(w)


def robot_contact_config(robot) -> dict:
    cfg = getattr(getattr(robot, "config", None), "contact", None)
    return dict(cfg or {})
