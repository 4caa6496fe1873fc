"""Header stamps that arrive in bursts: detect them and spread the late samples back over the gap; IMU
readings handed out twice: drop them.

Real robots often stamp a message when the logger receives it, not when the sensor sampled it. A transport
hiccup then shows in a fixed-rate stream as a *gap* (nothing for several periods) followed by a *burst*
(the samples of the gap, stamped a fraction of a millisecond apart when they finally arrive). The real iCub
log of ``docs/robot-config.md`` has gaps of 60 to 160 ms followed by 5 to 16 samples within 5 ms. An
estimator that believes those stamps integrates the IMU over the gap with one held reading and then
squeezes the motion of the gap into the burst, so IMU and leg kinematics disagree about the motion of the
gap (docs/real-logs.md).

The model (:func:`repair_bursts`): a stamp is the sample time plus a delay that is never negative, and the
stream was sampled at a fixed period ``P`` (:func:`nominal_period_ns`: the median interval, burst intervals
left out). A backward pass gives each sample
the latest time consistent with its successors, ``tau_k = min(t_k, tau_{k+1} - 0.9 P)``: a sample followed
too closely by the next one must have been taken earlier than it was stamped. Each run of consecutive
moved samples is then spread evenly between the unmoved samples around it (a run that opens the stream,
one period apart before the first unmoved sample). A run is repaired only when it
holds a real burst (an interval shorter than ``P / 4``) and fits its room at a spacing of at least ``P / 2``;
anything else (a change of rate, a stream without bursts) is left as it was. Regular streams are returned
unchanged, bit for bit.

The same transport stalls make IMU drivers hand out their latest reading again: in the iCub log half the
IMU samples of the bursty stretch repeat the previous one exactly in all six values. Such a repeat is not a
measurement; :func:`repair_log_stamps` drops it, so the estimators interpolate between the real readings.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..log import ImuStream, Log
from ..results import Result

MIN_SPACING = 0.9     # backward pass: a sample is late when its successor follows within 0.9 P
BURST_INTERVAL = 0.25  # a run is a burst only if some interval in it is shorter than P / 4
FIT_SPACING = 0.5      # ... and its samples fit their room at a spacing of at least P / 2


@dataclass
class StreamStamps(Result):
    """What :func:`repair_bursts` did to one stream: ``period_s`` the nominal period, ``bursts`` runs
    repaired, ``moved`` samples re-timed, ``max_shift_s`` the largest change, ``left`` burst intervals
    (shorter than P / 4) not repaired; ``dropped`` repeated IMU readings removed (:func:`repair_log_stamps`)."""

    period_s: float
    bursts: int = 0
    moved: int = 0
    max_shift_s: float = 0.0
    left: int = 0
    dropped: int = 0


@dataclass
class StampReport(Result):
    """Per stream role (``base_imu``, ``joints``, ``ft/left``...): a :class:`StreamStamps`."""

    streams: dict = field(default_factory=dict)

    @property
    def moved(self) -> int:
        return sum(s.moved for s in self.streams.values())

    def summary(self) -> str:
        rows = [f"{role}: {s.moved} samples in {s.bursts} bursts re-timed (largest shift {s.max_shift_s * 1e3:.1f} ms"
                f"{f', {s.left} burst intervals left' if s.left else ''}), {s.dropped} repeated readings dropped"
                for role, s in self.streams.items() if s.moved or s.left or s.dropped]
        return "\n".join(rows) if rows else "no bursts of stamps, no repeated readings"


def nominal_period_ns(t_ns: np.ndarray) -> float:
    """The sampling period of a stream whose stamps may come in bursts: the median of the intervals longer
    than a quarter of the mean interval (in a bursty stretch most intervals are burst intervals, so the
    plain median would be one of them)."""
    t = np.asarray(t_ns, dtype=np.int64)
    if len(t) < 2:
        return 0.0
    d = np.diff(t)
    mean = (int(t[-1]) - int(t[0])) / (len(t) - 1)
    normal = d[d > BURST_INTERVAL * mean]
    return float(np.median(normal)) if len(normal) else float(mean)


def repair_bursts(t_ns: np.ndarray) -> tuple[np.ndarray, StreamStamps]:
    """Re-time the late samples of bursts in one stream's stamps ``t_ns`` (N,) int64 (module docstring).
    Returns the new stamps (strictly increasing; the input itself when nothing is repaired) and a report."""
    t = np.asarray(t_ns, dtype=np.int64)
    n = len(t)
    if n < 4:
        return t, StreamStamps(period_s=0.0)
    d = np.diff(t)
    period = nominal_period_ns(t)
    rep = StreamStamps(period_s=period * 1e-9)
    if not period > 0:
        return t, rep
    burst = d < BURST_INTERVAL * period
    if not burst.any():
        return t, rep
    # backward pass, in float ns: the latest sample times consistent with a minimum spacing of 0.9 P
    # (tau_k = min over j >= k of t_j - (j - k) 0.9 P: a reverse running minimum)
    # in ns from the first stamp: float64 is exact there (absolute ns since 1970 are not)
    rel = (t - t[0]).astype(np.float64)
    j = np.arange(n, dtype=np.float64) * (MIN_SPACING * period)
    tau = np.minimum.accumulate((rel - j)[::-1])[::-1] + j
    moved = tau < rel - 0.5
    out = t.copy()
    k = 0
    while k < n:
        if not moved[k]:
            k += 1
            continue
        a = k
        while k < n and moved[k]:
            k += 1
        b = k - 1  # samples a..b moved; sample b + 1 (if any) did not
        hi = int(t[b + 1])  # the last sample is never moved
        n_burst = int(burst[a:b + 1].sum())  # interval k joins samples k and k + 1
        if a > 0:
            lo = int(t[a - 1])
            spacing = (hi - lo) / (b - a + 2)
        else:  # a burst that opens the stream: nothing bounds it before, so one period apart
            spacing = period
            lo = hi - spacing * (b + 2)
        if n_burst == 0 or spacing < FIT_SPACING * period:
            rep.left += n_burst
            continue
        new = np.round(lo + spacing * np.arange(1, b - a + 2)).astype(np.int64)
        rep.max_shift_s = max(rep.max_shift_s, float(np.max(np.abs(new - t[a:b + 1]))) * 1e-9)
        out[a:b + 1] = new
        rep.bursts += 1
        rep.moved += b - a + 1
    if rep.moved == 0:
        return t, rep
    return out, rep


def repeated_readings(imu: ImuStream) -> np.ndarray:
    """Mask (N,) of IMU samples that repeat the previous sample exactly in all six values: a stale reading
    the driver handed out again (no real sensor's noise repeats in all six axes), not a measurement."""
    rep = np.zeros(len(imu), dtype=bool)
    if len(imu) > 1:
        rep[1:] = np.all(np.diff(imu.omega, axis=0) == 0, axis=1) & np.all(np.diff(imu.accel, axis=0) == 0, axis=1)
    return rep


def repair_log_stamps(log: Log) -> tuple[Log, StampReport]:
    """Every stream of a :class:`Log` through :func:`repair_bursts` (each on its own stamps), and the
    repeated (stale) readings of the IMU streams dropped (:func:`repeated_readings`; the estimators then
    interpolate across them). Returns the log (the same object when nothing changed) and the report."""
    report = StampReport()
    new = {}
    for role, s in log.streams().items():
        t, r = repair_bursts(s.t_ns)
        report.streams[role] = r
        if r.moved:
            s = new[role] = dataclasses.replace(s, t_ns=t)
        if isinstance(s, ImuStream):
            stale = repeated_readings(s)
            if stale.any() and len(s) - int(stale.sum()) >= 2:
                r.dropped = int(stale.sum())
                new[role] = s.take(~stale)
    if not new:
        return log, report

    def pick(role, s):
        return new.get(role, s)

    out = Log(base_imu=pick("base_imu", log.base_imu), joints=pick("joints", log.joints),
              ft={k: pick(f"ft/{k}", s) for k, s in log.ft.items()},
              foot_imu={k: pick(f"foot_imu/{k}", s) for k, s in log.foot_imu.items()},
              mocap=None if log.mocap is None else pick("mocap", log.mocap),
              ground_truth=None if log.ground_truth is None else pick("ground_truth", log.ground_truth),
              labels={k: pick(f"labels/{k}", s) for k, s in log.labels.items()},
              meta=dict(log.meta, stamps_repaired=report.moved))
    return out, report
