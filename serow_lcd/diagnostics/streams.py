"""Stream checks: sample counts, non-finite values, stamp order, rates, jitter, gaps, coverage of the run,
streams on other clocks, and header frame ids against the robot config."""
from __future__ import annotations

import numpy as np

from ..io.bag import role_topics
from ..log import LabelStream, Log, all_finite
from . import limits as L
from .report import ERROR, INFO, WARNING, CheckReport

REQUIRED = ("base_imu", "joints", "ft")  # role kinds the estimators cannot run without


def kind(role: str) -> str:
    """``ft/left`` -> ``ft``."""
    return role.split("/")[0]


def label(role: str, topics: dict) -> str:
    """``base_imu (/base_imu)``: a role with its topic, for messages."""
    t = topics.get(role)
    return f"{role} ({t})" if t else role


def period_stats(t_ns: np.ndarray) -> dict:
    """Median period, rate from it, jitter (std of the periods that are not gaps, over the median), gaps."""
    d = np.diff(t_ns).astype(np.float64) * 1e-9
    d = d[d > 0]
    if len(d) == 0:
        return {"period_s": float("nan"), "rate_hz": 0.0, "jitter": 0.0, "gaps": []}
    med = float(np.median(d))
    ok = d <= L.GAP_FACTOR * med
    jit = float(np.std(d[ok]) / med) if ok.sum() > 1 else 0.0
    return {"period_s": med, "rate_hz": 1.0 / med, "jitter": jit}


def find_gaps(t_ns: np.ndarray, t0_ns: int) -> list[tuple[float, float]]:
    """``[(start_s, duration_s)]`` of the intervals longer than GAP_FACTOR median periods (as `info` lists)."""
    from ..io.info import find_gaps as _find
    from ..log import Stream

    return [(g.start_s, g.duration_s) for g in _find(Stream(t_ns=t_ns), "", t0_ns, L.GAP_FACTOR)]


def _finite_fields(stream) -> list[str]:
    if isinstance(stream, LabelStream):
        return ["label"]  # mu and f_normal are NaN when unknown
    return [f for f in stream.array_fields() if f != "t_ns"]


def check_streams(rep: CheckReport, log: Log, cfg) -> dict:
    """Add the stream findings to ``rep``; returns ``{role: stats}`` for the later checks."""
    roles = role_topics(cfg.topics, list(cfg.feet))
    topics = {r: t for r, (t, _m, _q) in roles.items()}
    streams = log.streams()
    req = {r: s for r, s in streams.items() if kind(r) in REQUIRED}
    usable = {r: s for r, s in streams.items() if len(s) >= 2}
    t0 = min(int(s.t_ns[0]) for s in usable.values()) if usable else 0
    stats = {}
    for role, s in streams.items():
        name = label(role, topics)
        bad = ERROR if (kind(role) in REQUIRED or role in ("mocap", "ground_truth")) else WARNING
        if len(s) < 2:
            rep.add("streams.samples", ERROR if kind(role) in REQUIRED else WARNING, role,
                    f"{name} has {len(s)} sample(s): nothing to estimate from", samples=len(s))
            continue
        for fld in _finite_fields(s):
            v = np.asarray(getattr(s, fld), dtype=float)
            if all_finite(v):  # the common case, without a per-sample reduction
                continue
            nf = ~np.isfinite(v.reshape(len(s), -1)).all(axis=1)
            if nf.any():
                i = int(np.argmax(nf))
                rep.add("streams.finite", bad, role,
                        f"{name}: field '{fld}' is not finite in {int(nf.sum())} sample(s), first at "
                        f"{(int(s.t_ns[i]) - t0) * 1e-9:.3f} s", field=fld, samples=int(nf.sum()),
                        first_s=(int(s.t_ns[i]) - t0) * 1e-9)
        d = np.diff(s.t_ns)
        if (d <= 0).any():
            i = int(np.argmax(d <= 0)) + 1
            rep.add("streams.monotonic", bad, role,
                    f"{name}: header stamps go backwards or repeat {int((d <= 0).sum())} time(s), first at "
                    f"sample {i} ({(int(s.t_ns[i - 1]) - t0) * 1e-9:.6f} s -> {(int(s.t_ns[i]) - t0) * 1e-9:.6f} s)",
                    count=int((d <= 0).sum()), first_sample=i)
        t_sorted = s.t_ns if not (d < 0).any() else np.sort(s.t_ns)
        st = period_stats(t_sorted)
        st.update(start_s=(int(s.t_ns[0]) - t0) * 1e-9, end_s=(int(s.t_ns[-1]) - t0) * 1e-9, samples=len(s))
        st["gaps"] = find_gaps(t_sorted, t0)
        stats[role] = st
    groups = _same_stamps({r: streams[r] for r in stats})
    for group in groups:
        _timing(rep, group, stats[group[0]], topics)
    _coverage(rep, {r: stats[r] for r in req if r in stats}, {r: v for r, v in stats.items() if r not in req},
              topics)
    _relative_rates(rep, stats, topics)
    _frames(rep, log, cfg, topics)
    for group in groups:
        st = stats[group[0]]
        rep.add("streams.summary", INFO, group[0],
                f"{_names(group, topics)}: {st['samples']} samples, {st['rate_hz']:.1f} Hz, jitter "
                f"{st['jitter']:.0%}, {len(st['gaps'])} gap(s), {st['start_s']:.2f} - {st['end_s']:.2f} s",
                streams=group, rate_hz=st["rate_hz"], jitter=st["jitter"], gaps=len(st["gaps"]),
                start_s=st["start_s"], end_s=st["end_s"], samples=st["samples"])
    return stats


def _same_stamps(streams: dict) -> list[list[str]]:
    """Roles grouped by identical stamps (one clock, one recorder: their timing findings are one finding)."""
    groups: dict = {}
    for role, s in streams.items():
        groups.setdefault(hash(s.t_ns.tobytes()), []).append(role)
    return list(groups.values())


def _names(group: list, topics: dict) -> str:
    return label(group[0], topics) if len(group) == 1 else ", ".join(group) + " (same stamps)"


def _timing(rep, group: list, st: dict, topics: dict) -> None:
    """Rate, jitter and gaps of streams that share their stamps."""
    name, role = _names(group, topics), group[0]
    required = any(kind(r) in REQUIRED for r in group)
    need = max([L.MIN_RATE_HZ[kind(r)] for r in group if kind(r) in L.MIN_RATE_HZ] + [0.0])
    if st["rate_hz"] < need * (1.0 - L.RATE_TOLERANCE):
        rep.add("streams.rate", ERROR if required else WARNING, role,
                f"{name} runs at {st['rate_hz']:.1f} Hz (median period {st['period_s'] * 1e3:.1f} ms); "
                f"the estimators need at least {need:g} Hz", streams=group, rate_hz=st["rate_hz"], min_rate_hz=need)
    if st["jitter"] > L.JITTER_WARN:
        rep.add("streams.jitter", WARNING, role,
                f"{name}: sample period jitters by {st['jitter']:.0%} of its median "
                f"{st['period_s'] * 1e3:.2f} ms (std {st['jitter'] * st['period_s'] * 1e3:.2f} ms)",
                streams=group, jitter=st["jitter"], period_s=st["period_s"])
    if st["gaps"]:
        longest = max(g[1] for g in st["gaps"])
        level = ERROR if (required and longest > L.GAP_ERROR_S) else WARNING
        listed = ", ".join(f"{a:.2f} s for {b * 1e3:.0f} ms" for a, b in st["gaps"][:5])
        more = f" and {len(st['gaps']) - 5} more" if len(st["gaps"]) > 5 else ""
        rep.add("streams.gaps", level, role,
                f"{name}: {len(st['gaps'])} gap(s) longer than {L.GAP_FACTOR:g} periods, longest "
                f"{longest:.3f} s: at {listed}{more}", streams=group, gaps=[list(g) for g in st["gaps"]],
                longest_s=longest)


def _coverage(rep, req: dict, opt: dict, topics: dict) -> None:
    """Each stream spans the run: starts and ends within COVERAGE_TOL_S of the required streams' median."""
    if not req:
        return
    start = float(np.median([s["start_s"] for s in req.values()]))
    end = float(np.median([s["end_s"] for s in req.values()]))
    for group, level in ((req, ERROR), (opt, WARNING)):
        for role, s in group.items():
            name = label(role, topics)
            overlap = min(end, s["end_s"]) - max(start, s["start_s"])
            if overlap < min(L.OVERLAP_MIN_S, 0.5 * (end - start)):
                rep.add("streams.clock", level, role,
                        f"{name} spans {s['start_s']:.2f} - {s['end_s']:.2f} s and the required streams "
                        f"{start:.2f} - {end:.2f} s: no common time, the stream is on another clock",
                        start_s=s["start_s"], end_s=s["end_s"], run_start_s=start, run_end_s=end)
                continue
            late, early = s["start_s"] - start, end - s["end_s"]
            parts = []
            if late > L.COVERAGE_TOL_S:
                parts.append(f"starts at {s['start_s']:.2f} s")
            if early > L.COVERAGE_TOL_S:
                parts.append(f"stops at {s['end_s']:.2f} s")
            if parts:
                rep.add("streams.coverage", level, role,
                        f"{name} {' and '.join(parts)} of a run from {start:.2f} to {end:.2f} s: it does not "
                        f"span the run", start_s=s["start_s"], end_s=s["end_s"], run_start_s=start,
                        run_end_s=end)


def _relative_rates(rep, stats: dict, topics: dict) -> None:
    j = stats.get("joints")
    if not j or not j["rate_hz"]:
        return
    for role, st in stats.items():
        if kind(role) in ("base_imu", "ft") and st["rate_hz"] < L.RATE_RATIO_WARN * j["rate_hz"]:
            rep.add("streams.relative_rate", WARNING, role,
                    f"{label(role, topics)} runs at {st['rate_hz']:.1f} Hz, below "
                    f"{L.RATE_RATIO_WARN:.0%} of the joints' {j['rate_hz']:.1f} Hz: the estimator holds its "
                    f"samples over several joint updates", rate_hz=st["rate_hz"], joints_rate_hz=j["rate_hz"])


def _frames(rep, log: Log, cfg, topics: dict) -> None:
    """Header frame ids against the config's frames."""
    want = {"base_imu": cfg.imu_frame}
    for foot, fc in cfg.feet.items():
        want[f"ft/{foot}"] = fc.ft_frame
        if fc.imu_frame:
            want[f"foot_imu/{foot}"] = fc.imu_frame
    streams = log.streams()
    for role, frame in want.items():
        s = streams.get(role)
        have = getattr(s, "frame_id", None) if s is not None else None
        if have is None:
            continue
        if not have:
            rep.add("frames.id", INFO, role, f"{label(role, topics)}: header frame_id is empty (config: '{frame}')",
                    frame_id=have, config_frame=frame)
        elif have != frame:
            rep.add("frames.id", WARNING, role,
                    f"{label(role, topics)}: header frame_id is '{have}', the config says '{frame}': the "
                    f"estimators use the config's frame", frame_id=have, config_frame=frame)
