"""``serow-lcd info``: what a log holds, and whether the estimator can use it."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..log import Log, Stream
from ..results import Result
from .bag import open_reader, read_bag, role_topics, storage_of

GAP_FACTOR = 5.0  # a gap: a stream silent for more than GAP_FACTOR times its median period


@dataclass
class Gap(Result):
    topic: str
    start_s: float      # seconds after the start of the log
    duration_s: float


@dataclass
class InfoResult(Result):
    path: str
    storage: str
    duration_s: float
    topics: dict        # topic -> {"type", "count", "rate_hz", "role"}
    joints: list
    gaps: list
    optional_streams: dict      # role -> present?
    contact_labels: dict        # foot -> {"stable", "no_contact", "slip"} (shares), when labelled
    meta: dict = field(default_factory=dict)
    ignored_joints: list = field(default_factory=list)  # log joints the robot model lacks (ignored)
    held_joints: list = field(default_factory=list)     # model joints the log lacks (reference posture)
    stamp_bursts: dict = field(default_factory=dict)    # role -> stamps.StreamStamps (as a dict)

    def summary(self) -> str:
        lines = [f"{self.path} ({self.storage}), {self.duration_s:.3f} s"]
        w = max([len(t) for t in self.topics] + [5])
        lines.append(f"  {'topic':<{w}}  {'type':<32} {'count':>8} {'rate_hz':>9}  role")
        for t, d in self.topics.items():
            lines.append(f"  {t:<{w}}  {d['type']:<32} {d['count']:>8} {d['rate_hz']:>9.2f}  {d.get('role') or '-'}")
        lines.append(f"  joints ({len(self.joints)}): {', '.join(self.joints)}")
        if self.ignored_joints:
            lines.append(f"  joints the robot model lacks (ignored) ({len(self.ignored_joints)}): "
                         f"{', '.join(self.ignored_joints)}")
        if self.held_joints:
            lines.append(f"  model joints the log lacks (held at the reference posture) ({len(self.held_joints)}): "
                         f"{', '.join(self.held_joints)}")
        for role, b in self.stamp_bursts.items():
            lines.append(f"  stamps {role}: {b['moved']} samples in {b['bursts']} bursts after gaps (run re-times "
                         f"them, largest shift {b['max_shift_s'] * 1e3:.1f} ms"
                         f"{'; ' + str(b['left']) + ' burst intervals left' if b['left'] else ''})"
                         f"{', ' + str(b['dropped']) + ' repeated readings (run drops them)' if b['dropped'] else ''}")
        opt = ", ".join(f"{k}: {'yes' if v else 'no'}" for k, v in self.optional_streams.items())
        lines.append(f"  optional streams: {opt}")
        if self.gaps:
            lines.append(f"  gaps ({len(self.gaps)}):")
            for g in self.gaps[:20]:
                lines.append(f"    {g['topic']} at {g['start_s']:.3f} s for {g['duration_s']:.3f} s")
            if len(self.gaps) > 20:
                lines.append(f"    ... {len(self.gaps) - 20} more")
        else:
            lines.append("  gaps: none")
        for foot, sh in self.contact_labels.items():
            lines.append(f"  contact labels {foot}: stable {sh['stable']:.1%}, no contact {sh['no_contact']:.1%}, "
                         f"slip {sh['slip']:.1%}")
        return "\n".join(lines)


def find_gaps(stream: Stream, topic: str, t0_ns: int, factor: float = GAP_FACTOR) -> list[Gap]:
    """Intervals where ``stream`` is silent for more than ``factor`` times its median period."""
    if len(stream) < 3:
        return []
    d = np.diff(stream.t_ns)
    period = float(np.median(d))
    idx = np.flatnonzero(d > factor * period)
    return [Gap(topic=topic, start_s=(int(stream.t_ns[i]) - t0_ns) * 1e-9, duration_s=float(d[i]) * 1e-9)
            for i in idx]


def info(path, config="talos") -> InfoResult:
    """Describe a log and check that the estimator can use it (raises LogError otherwise)."""
    from ..robot import Robot

    path = Path(path)
    robot = Robot(config)
    log: Log = read_bag(path, robot=robot)  # checks the joints the leg kinematics need
    match = robot.match_joints(log.joints.names)
    roles = role_topics(robot.config.topics, log.feet)
    streams = log.streams()
    # a topic of a type its role does not read, or without messages, is listed but not read
    topic_role = {t: r if r in streams else f"{r} (not read)" for r, (t, _m, _q) in roles.items()}
    t0 = log.time_span_ns()[0]
    reader = open_reader(path)
    try:
        topics = {}
        for conn in sorted(reader.connections, key=lambda c: c.topic):
            d = topics.setdefault(conn.topic, {"type": conn.msgtype, "count": 0, "rate_hz": 0.0,
                                               "role": topic_role.get(conn.topic)})
            d["count"] += int(conn.msgcount)
        span = (reader.end_time - reader.start_time) * 1e-9 if reader.connections else 0.0
    finally:
        reader.close()
    gaps = []
    for t, d in topics.items():
        role = d["role"]
        if role in streams:
            d["rate_hz"] = streams[role].rate_hz()
            gaps += find_gaps(streams[role], t, t0)
        elif span > 0 and d["count"] > 1:
            d["rate_hz"] = (d["count"] - 1) / span
    optional = {"foot_imu": bool(log.foot_imu), "mocap": log.mocap is not None,
                "ground_truth": log.ground_truth is not None, "contact_labels": bool(log.labels)}
    return InfoResult(path=str(path), storage={"ros1": "ROS1 bag", "mcap": "ROS2 MCAP", "sqlite3": "ROS2 sqlite3"}[storage_of(path)],
        duration_s=log.duration_s, topics=topics, joints=list(log.joints.names),
        gaps=[g.to_dict() for g in gaps], optional_streams=optional,
        contact_labels={f: s.shares() for f, s in log.labels.items()},
        meta={k: v for k, v in log.meta.items() if k != "source"},
        ignored_joints=list(match.ignored), held_joints=list(match.held),
        stamp_bursts=_burst_report(log))


def _burst_report(log: Log) -> dict:
    """Per stream role with bursts of stamps: what ``run`` re-times (serow_lcd.io.stamps)."""
    from .stamps import repair_log_stamps

    _, rep = repair_log_stamps(log)
    return {role: r.to_dict() for role, r in rep.streams.items() if r.moved or r.left or r.dropped}
