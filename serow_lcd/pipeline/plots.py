"""``serow-lcd plot DIR``: figures of a compare output directory.

Per log (``<log>`` its name in the compare), each in every format asked for (``png``, ``pdf``, ``svg``):

- ``base_error_<log>``: base position error x, y, z (mm) and orientation error roll, pitch, yaw (deg)
  against the reference over time, one line per estimator x contact combination (colour by contact source,
  line style by estimator), after the initial alignment of the metrics (position + yaw over the first 1 s);
- ``contact_<log>``: per foot, each contact source's P(stable) drawn over the label spans (stable, no
  contact, slip), and the vertical ankle force F_z (N) below it;
- ``base_error_<log>_zoom``, ``contact_<log>_zoom``: the same over the ``zoom_s`` seconds with the most slip
  (the most growth of the base error when the log has no labels): the scale of a step;
- ``topview_<log>``: the reference path (line) and each estimate seen from above, axes fitted to the path.

Every time plot shades the slip spans (red) and carries a strip per foot at its foot (no contact grey, slip
red). What is drawn is for the eye only; every number stays computed on the raw data: error curves are means
over bins (``DISPLAY_BIN_S``, ``ZOOM_BIN_S``), labels the majority label per bin (slip when a third of the bin
slips), probabilities and forces the minimum and maximum per bin (no spike lost). ``window``: ``(t0_s, t1_s)``
from the start of the log. The figure functions return matplotlib ``Figure`` objects; :func:`plot` writes them,
with ``plot.json`` (this result). The output folder is one unit (:func:`serow_lcd.results.output_dir`): plotting
into the compare folder itself swaps in a copy of it with the new figures (the earlier figures dropped).
"""
from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LogError
from ..log import LABEL_NAMES, PoseStream
from ..results import Result, atomic_write_bytes, check_output, output_dir, write_json
from .compare import COMPARE_MARKER, load_manifest

PLOT_MARKER = "plot.json"
FIGURE_PREFIXES = ("base_error_", "contact_", "topview_")

FORMATS = ("png", "pdf", "svg")
FIG_DPI = 100
SIZE_ERRORS = (14, 8.5)     # inches at FIG_DPI
SIZE_CONTACT = (14, 8)
DISPLAY_BIN_S = 0.1         # error curves of the whole log: 0.1 s means
ZOOM_BIN_S = 0.02           # error curves of a zoom: 20 ms means
BINS_PER_FIGURE = 1000      # labels, probabilities, forces: at most this many bins across a figure
ZOOM_S = 4.0                # a zoom spans about four steps
SLIP_SHARE = 1 / 3          # a display bin is drawn as slip when this share of its label samples slip
STRIP = 0.04                # height of each foot's contact strip, in axes fraction
LABEL_COLORS = {"stable": "tab:green", "no_contact": "0.55", "slip": "tab:red"}
LABEL_TEXT = {"stable": "stable", "no_contact": "no contact", "slip": "slip"}
SOURCE_COLORS = {"lcd": "tab:blue", "lcd-reduced": "tab:cyan", "schmitt": "tab:orange", "threshold": "tab:green",
                 "fcm": "tab:purple", "truth": "black"}
ESTIMATOR_STYLES = {"ekf": "-", "graph": "--", "graph-fixed-lag": "-.", "gtsam-inekf": ":", "gtsam-fls": (0, (5, 1, 1, 1))}
_MORE_COLORS = ("tab:brown", "tab:pink", "tab:olive", "tab:gray")
_RC = {"font.size": 10, "axes.titlesize": 10, "legend.fontsize": 9, "svg.fonttype": "none",
       "svg.hashsalt": "serow-lcd", "path.simplify": True}


@dataclass
class PlotResult(Result):
    out: str
    figures: list = field(default_factory=list)       # every file written
    windows: dict = field(default_factory=dict)       # log -> {"window": [t0, t1], "zoom": [t0, t1] or None}
    lines_per_axes: dict = field(default_factory=dict)  # figure file -> number of data lines on each axes

    def summary(self) -> str:
        lines = []
        for name, w in self.windows.items():
            z = w["zoom"]
            lines.append(f"{name}: {w['window'][0]:.1f}–{w['window'][1]:.1f} s"
                         + (f", zoom on {z[0]:.1f}–{z[1]:.1f} s ({w['zoom_reason']})" if z else ", no zoom"))
        return "\n".join(lines + [f"wrote {len(self.figures)} figures in {self.out}:"] + [f"  {f}" for f in self.figures])


@dataclass
class Run:
    """One estimator x contact combination of a log: its label and its estimated trajectory."""

    estimator: str
    contact: str
    trajectory: PoseStream

    @property
    def label(self) -> str:
        return f"{self.estimator} / {self.contact}"


@dataclass
class PlotData:
    """What the figures of one log need, times in s from the log's start (``t0_ns``)."""

    name: str
    log: object
    t0_ns: int
    duration_s: float
    reference: PoseStream | None
    reference_name: str
    runs: list
    probabilities: dict   # contact source -> ContactProbabilities

    def seconds(self, t_ns) -> np.ndarray:
        return (np.asarray(t_ns, dtype=np.int64) - self.t0_ns) * 1e-9


def parse_window(text: str | None):
    """``'T0:T1'`` (s from the start of the log; either side may be empty) -> ``(t0, t1)``; None passes."""
    if text is None or isinstance(text, tuple):
        return text
    m = re.fullmatch(r"\s*([-+0-9.eE]*)\s*:\s*([-+0-9.eE]*)\s*", str(text))
    try:
        t0 = float(m.group(1)) if m and m.group(1) else 0.0
        t1 = float(m.group(2)) if m and m.group(2) else math.inf
    except ValueError:
        m = None
    if not m or not t1 > t0 or t0 < 0:
        raise ConfigError(f"--window '{text}': give T0:T1 in seconds from the start of the log, T0 < T1 "
                          f"(e.g. 10:20, or 10: to the end)")
    return (t0, t1)


def parse_formats(text) -> tuple:
    fmts = tuple(dict.fromkeys(f.strip().lower() for f in (text.split(",") if isinstance(text, str) else text)
                               if f.strip()))
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        raise ConfigError(f"--format '{text}': give one or more of {', '.join(FORMATS)}, comma-separated")
    return fmts


# ---------------------------------------------------------------- display helpers (drawing only)

def bin_means(t: np.ndarray, y: np.ndarray, bin_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Means of ``y`` (N,) or (N,K) over consecutive ``bin_s`` bins of ``t`` (s), at the bins' mean times;
    empty bins are dropped (a gap stays a gap only visually through the line)."""
    if len(t) == 0 or bin_s <= 0:
        return t, y
    k = np.floor((t - t[0]) / bin_s).astype(np.int64)
    edges = np.r_[0, np.flatnonzero(np.diff(k)) + 1]
    counts = np.diff(np.r_[edges, len(t)])
    tm = np.add.reduceat(t, edges) / counts
    ym = np.add.reduceat(y, edges, axis=0) / (counts[:, None] if y.ndim == 2 else counts)
    return tm, ym


def envelope(t: np.ndarray, y: np.ndarray, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``2 n_bins`` points of ``(t, y)``: per bin its minimum and maximum in time order, so that a
    decimated curve keeps every spike; short curves pass unchanged."""
    if len(t) <= 2 * n_bins:
        return t, y
    k = np.minimum(((t - t[0]) / (t[-1] - t[0]) * n_bins).astype(np.int64), n_bins - 1)
    edges = np.r_[0, np.flatnonzero(np.diff(k)) + 1]
    idx = []
    for a, b in zip(edges, np.r_[edges[1:], len(t)]):
        seg = y[a:b]
        i, j = a + int(np.argmin(seg)), a + int(np.argmax(seg))
        idx += [min(i, j), max(i, j)]
    idx = np.unique(idx)
    return t[idx], y[idx]


def label_spans(t_s: np.ndarray, label: np.ndarray, bin_s: float, t_end: float | None = None) -> dict:
    """``{label name: [(a, b), ...]}`` in s: the runs of the label of consecutive ``bin_s`` bins, slip when at
    least ``SLIP_SHARE`` of a bin's samples slip (a rare, short slip must stay visible), else the majority
    label (``bin_s`` at most one sample period: the raw runs, each sample held until the next)."""
    out = {name: [] for name in LABEL_NAMES.values()}
    if len(t_s) == 0:
        return out
    dt = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
    t_end = float(t_s[-1] + dt) if t_end is None else float(t_end)
    bin_s = max(bin_s, dt, 1e-9)
    nb = max(1, math.ceil((t_end - t_s[0]) / bin_s))
    k = np.minimum(((t_s - t_s[0]) / bin_s).astype(np.int64), nb - 1)
    counts = np.zeros((nb, len(LABEL_NAMES)), dtype=np.int64)
    np.add.at(counts, (k, label.astype(np.int64)), 1)
    n = counts.sum(axis=1)
    mode = np.where(n > 0, np.argmax(counts, axis=1), -1)
    mode[(n > 0) & (counts[:, 2] >= SLIP_SHARE * n)] = 2
    edges = t_s[0] + bin_s * np.arange(nb + 1)
    edges[-1] = min(edges[-1], t_end) if nb > 1 else t_end
    for code, name in LABEL_NAMES.items():
        m = np.r_[False, mode == code, False].astype(np.int8)
        d = np.diff(m)
        out[name] = [(float(edges[s]), float(edges[e])) for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]
    return out


def _clip(spans, window) -> list:
    a, b = window
    return [(max(s, a), min(e, b)) for s, e in spans if e > a and s < b]


def foot_spans(data: PlotData, bin_s: float) -> dict:
    """Per foot with labels: :func:`label_spans` on the log's time axis."""
    return {foot: label_spans(data.seconds(lab.t_ns), lab.label, bin_s) for foot, lab in data.log.labels.items()}


def _union(span_lists) -> list:
    spans = sorted(s for lst in span_lists for s in lst)
    out = []
    for a, b in spans:
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def shade_contacts(ax, spans: dict, window, full: tuple = ("slip",), strip: bool = True) -> None:
    """Shade ``spans`` (:func:`foot_spans`) on a time axes: the ``full`` label kinds over the whole height
    (any foot), and per foot a strip at the bottom (no contact, slip), first foot lowest."""
    if not spans:
        return
    alpha = {"stable": 0.10, "no_contact": 0.22, "slip": 0.22}
    for kind in full:
        ranges = [(a, b - a) for a, b in _clip(_union([s[kind] for s in spans.values()]), window)]
        if ranges:
            ax.broken_barh(ranges, (0, 1), transform=ax.get_xaxis_transform(), color=LABEL_COLORS[kind],
                           alpha=alpha[kind], lw=0, zorder=0, gid=f"span:{kind}")
    if strip:
        for k, (foot, s) in enumerate(spans.items()):
            for kind in ("no_contact", "slip"):
                ranges = [(a, b - a) for a, b in _clip(s[kind], window)]
                if ranges:
                    ax.broken_barh(ranges, (k * STRIP, STRIP), transform=ax.get_xaxis_transform(),
                                   color=LABEL_COLORS[kind], alpha=0.8, lw=0, zorder=1, gid=f"strip:{foot}:{kind}")


def _style(run: Run, k: int) -> dict:
    color = SOURCE_COLORS.get(run.contact, _MORE_COLORS[k % len(_MORE_COLORS)])
    return {"color": color, "ls": ESTIMATOR_STYLES.get(run.estimator, ":"), "lw": 1.3, "alpha": 0.9}


def _label_handles(spans: dict, kinds=("no_contact", "slip")) -> list:
    from matplotlib.patches import Patch

    if not spans:
        return []
    return [Patch(color=LABEL_COLORS[k], alpha=0.5, label=LABEL_TEXT[k]) for k in kinds]


# ---------------------------------------------------------------- data

def load_plot_data(manifest: dict, log_path: str, reference: str = "auto", robot=None) -> PlotData | None:
    """The log, its reference, the trajectories and the contact probabilities of one log of a compare
    manifest (None when no run of that log is in the manifest)."""
    from ..contact import get_source
    from ..io import read_log
    from ..io.trajectory import read_tum
    from .common import load_robot

    rows = [r for r in manifest["rows"] if r["log"] == log_path]
    if not rows:
        return None
    robot = robot or load_robot(manifest.get("robot", "talos"))
    log = read_log(log_path, config=robot.config)
    refs = {"mocap": log.mocap, "ground_truth": log.ground_truth}
    if reference == "auto":
        reference = next((k for k, s in refs.items() if s is not None and len(s)), "mocap")
    if reference not in refs:
        raise ConfigError(f"--reference '{reference}': give mocap, ground_truth or auto")
    ref = refs[reference]
    if ref is not None and not len(ref):
        ref = None
    runs = []
    for r in rows:
        tum = Path(r["dir"]) / "trajectory.tum"
        if r["error"] is None and tum.is_file():
            t, p, q = read_tum(tum)
            runs.append(Run(r["estimator"], r["contact"], PoseStream(t_ns=t, p_wb=p, quat_wb=q)))
    probs = {}
    for c in dict.fromkeys(r["contact"] for r in rows):
        if c == "truth":
            continue  # the label spans are the truth
        probs[c] = get_source(c, robot, model=manifest.get("model")).batch(log)
    t0, t1 = log.time_span_ns()
    return PlotData(name=rows[0]["log_stem"], log=log, t0_ns=t0, duration_s=(t1 - t0) * 1e-9, reference=ref,
                    reference_name=reference, runs=runs, probabilities=probs)


def _window(data: PlotData, window) -> tuple:
    a, b = window or (0.0, math.inf)
    b = min(b, data.duration_s)
    if not a < b:
        raise ConfigError(f"--window {a:g}:{window[1]:g} s lies outside the log {data.name} "
                          f"({data.duration_s:.1f} s long)")
    return (a, b)


def error_curves(data: PlotData) -> list:
    """Per run: ``(run, t_s, e_p (N,3) m, e_rpy_deg (N,3))`` against the reference, after the metrics'
    initial alignment."""
    from ..evaluation.metrics import error_series

    out = []
    if data.reference is None:
        return out
    for run in data.runs:
        es = error_series(run.trajectory, data.reference)
        out.append((run, data.seconds(es["t_ns"]), es["e_p"], es["e_rpy_deg"]))
    return out


def worst_slip_window(data: PlotData, width_s: float = ZOOM_S, within=None, curves=None):
    """The ``width_s`` window (inside ``within``) with the most foot-slip time over all feet; without labels
    or slip, the one over which the mean base position error grows most; None when neither exists."""
    a, b = _window(data, within)
    width_s = min(width_s, b - a)
    grid = np.arange(a, b, 0.01)
    if len(grid) < 2:
        return None
    score = np.zeros(len(grid))
    for lab in data.log.labels.values():
        ts = data.seconds(lab.t_ns)
        idx = np.clip(np.searchsorted(ts, grid, side="right") - 1, 0, len(ts) - 1)
        score += (lab.label[idx] == 2) & (grid >= ts[0])
    n = max(1, round(width_s / 0.01))
    if score.sum() > 0:
        c = np.r_[0.0, np.cumsum(score)]
        k = int(np.argmax(c[n:] - c[:-n])) if len(grid) > n else 0
        return (float(grid[k]), float(min(grid[k] + width_s, b)))
    curves = error_curves(data) if curves is None else curves
    if not curves:
        return None
    norms = [np.interp(grid, t, np.linalg.norm(e, axis=1)) for _r, t, e, _o in curves if len(t) > 1]
    if not norms or len(grid) <= n:
        return None
    m = np.mean(norms, axis=0)
    k = int(np.argmax(m[n:] - m[:-n]))
    return (float(grid[k]), float(grid[k] + width_s))


# ---------------------------------------------------------------- figures

def _what(window, zoom) -> str:
    """The title's name for the span drawn: a zoom (with why it was chosen), a window or the whole log."""
    if zoom:
        return f"zoom ({zoom})" if isinstance(zoom, str) else "zoom"
    return "whole log" if window is None else "window"


def fig_base_error(data: PlotData, window=None, zoom=False, curves=None):
    """Base position (mm) and orientation (deg) error over time, one line per run, contact spans shaded.
    ``zoom``: a zoom figure (finer display bins); a string says why the window was chosen."""
    import matplotlib.pyplot as plt

    win = _window(data, window)
    bin_s = ZOOM_BIN_S if zoom else DISPLAY_BIN_S
    curves = error_curves(data) if curves is None else curves
    spans = foot_spans(data, (win[1] - win[0]) / BINS_PER_FIGURE)
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(2, 3, figsize=SIZE_ERRORS, sharex=True)
        for k, (run, t, e_p, e_o) in enumerate(curves):
            sel = (t >= win[0] - bin_s) & (t <= win[1] + bin_s)
            tm, pm = bin_means(t[sel], e_p[sel] * 1e3, bin_s)
            _tm, om = bin_means(t[sel], e_o[sel], bin_s)
            st = _style(run, k)
            for j in range(3):
                axes[0, j].plot(tm, pm[:, j], label=run.label, **st)
                axes[1, j].plot(tm, om[:, j], label=run.label, **st)
        for j, name in enumerate("xyz"):
            axes[0, j].set_title(f"position error {name}")
            axes[0, j].set_ylabel(f"{name} error [mm]")
        for j, name in enumerate(("roll", "pitch", "yaw")):
            axes[1, j].set_title(f"orientation error {name}")
            axes[1, j].set_ylabel(f"{name} error [deg]")
            axes[1, j].set_xlabel("time since log start [s]")
        for ax in axes.flat:
            ax.axhline(0.0, color="0.3", lw=0.6, zorder=1)
            if spans:  # room below the curves for the feet's strips
                lo, hi = ax.get_ylim()
                f = len(spans) * STRIP + 0.015
                ax.set_ylim(lo - (hi - lo) * f / (1 - f), hi)
            shade_contacts(ax, spans, win)
            ax.set_xlim(*win)
            ax.grid(True, alpha=0.3)
        ref = data.reference_name.replace("_", " ")
        what = _what(window, zoom)
        fig.suptitle(f"{data.name}: base error against {ref}, {what} {win[0]:.1f}–{win[1]:.1f} s\n"
                     f"alignment: position + yaw over the first 1 s (as ATE initial); curves: {bin_s * 1e3:.0f} ms "
                     f"means for display (metrics on the raw pairs)", fontsize=10)
        handles, labels = axes[0, 0].get_legend_handles_labels()
        extra = _label_handles(spans)
        if extra:
            extra[-1].set_label("slip (shaded: any foot)")
        feet = " / ".join(spans) if spans else ""
        leg = fig.legend(handles + extra, labels + [h.get_label() for h in extra], loc="lower center",
                         ncol=min(len(handles) + len(extra), 6), frameon=False,
                         title=f"strips at the foot of each plot: {feet} foot (lowest first)" if spans else None)
        leg.set_gid("legend")
        fig.tight_layout(rect=(0, 0.09 if len(handles) + len(extra) > 6 else 0.06, 1, 1))
    return fig


def fig_contact(data: PlotData, window=None, zoom=False):
    """Per foot: P(stable) of each contact source over the label spans, and F_z (N) below."""
    import matplotlib.pyplot as plt

    win = _window(data, window)
    spans = foot_spans(data, (win[1] - win[0]) / BINS_PER_FIGURE)
    feet = data.log.feet
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(2 * len(feet), 1, figsize=SIZE_CONTACT, sharex=True, squeeze=False,
                                 gridspec_kw={"height_ratios": [3, 1.2] * len(feet)})
        for f, foot in enumerate(feet):
            ax_p, ax_f = axes[2 * f, 0], axes[2 * f + 1, 0]
            mine = {foot: spans[foot]} if foot in spans else {}
            for ax in (ax_p, ax_f):
                shade_contacts(ax, mine, win, full=("stable", "no_contact", "slip"), strip=False)
                ax.set_xlim(*win)
                ax.grid(True, alpha=0.3)
            for k, (c, pr) in enumerate(data.probabilities.items()):
                t = data.seconds(pr.t_ns[foot])
                sel = (t >= win[0]) & (t <= win[1])
                te, pe = envelope(t[sel], pr.p_stable[foot][sel], BINS_PER_FIGURE)
                ax_p.plot(te, pe, color=SOURCE_COLORS.get(c, _MORE_COLORS[k % 4]), lw=1.2, zorder=3,
                          ls=("-", "--", "-.", ":")[k % 4], label=f"P(stable) {c}")
            ax_p.set_ylim(-0.03, 1.03)
            ax_p.set_ylabel("P(stable)")
            ax_p.set_title(f"{foot} foot: P(stable contact) over the labels"
                           + ("" if foot in spans else " (the log has no labels)"))
            ft = data.log.ft[foot]
            t = data.seconds(ft.t_ns)
            sel = (t >= win[0]) & (t <= win[1])
            te, fe = envelope(t[sel], ft.force[sel, 2], BINS_PER_FIGURE)
            ax_f.plot(te, fe, color="0.2", lw=0.9, zorder=3, label="vertical ankle force F_z")
            ax_f.set_ylabel("F_z [N]")
        axes[-1, 0].set_xlabel("time since log start [s]")
        h, lab = axes[0, 0].get_legend_handles_labels()
        h2, lab2 = axes[1, 0].get_legend_handles_labels()
        extra = _label_handles(spans, ("stable", "no_contact", "slip"))
        handles = h + h2 + extra
        leg = fig.legend(handles, lab + lab2 + [e.get_label() for e in extra], loc="lower center",
                         ncol=min(len(handles), 7), frameon=False)
        leg.set_gid("legend")
        what = _what(window, zoom)
        fig.suptitle(f"{data.name}: contact probability, {what} {win[0]:.1f}–{win[1]:.1f} s (labels: majority "
                     f"per {1e3 * (win[1] - win[0]) / BINS_PER_FIGURE:.0f} ms bin, slip from a third)", fontsize=10)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def _draw_paths(ax, data: PlotData, win, ref_xy, ref_t, slip, markers: bool = True) -> None:
    """The reference (thick grey, red while a foot slips), start and end marks, and every run's path."""
    if ref_xy is not None:
        ax.plot(ref_xy[:, 0], ref_xy[:, 1], color="0.55", lw=4.0, alpha=0.6, solid_capstyle="round", zorder=1,
                label=f"{data.reference_name.replace('_', ' ')} (reference)")
        for k, (a, b) in enumerate(slip):
            m = (ref_t >= a) & (ref_t <= b)
            if np.count_nonzero(m) > 1:
                ax.plot(ref_xy[m, 0], ref_xy[m, 1], color=LABEL_COLORS["slip"], lw=6.0, alpha=0.35, zorder=0,
                        label="reference while a foot slips" if k == 0 else None, gid="slip")
        if markers:
            ax.plot(*ref_xy[0], "o", color="0.2", ms=6, zorder=4, label="start")
        ax.plot(*ref_xy[-1], "s", color="0.2", ms=6, zorder=4, label="end")
    for k, run in enumerate(data.runs):
        t = data.seconds(run.trajectory.t_ns)
        sel = (t >= win[0]) & (t <= win[1])
        ax.plot(run.trajectory.p_wb[sel, 0], run.trajectory.p_wb[sel, 1], label=run.label, zorder=3,
                **dict(_style(run, k), lw=1.2))
    ax.grid(True, alpha=0.3)


def _ends(data: PlotData, win) -> np.ndarray:
    """Each run's last position (x, y) within the window."""
    out = []
    for run in data.runs:
        t = data.seconds(run.trajectory.t_ns)
        p = run.trajectory.p_wb[(t >= win[0]) & (t <= win[1]), :2]
        if len(p):
            out.append(p[-1])
    return np.array(out).reshape(-1, 2)


def fig_topview(data: PlotData, window=None):
    """The reference path and each estimate from above (x, y in m), axes fitted to the path (the short
    axis stretched, and saying so, when the path is much longer than wide), and beside it the end of the
    path magnified, where the estimates have drifted most."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    win = _window(data, window)
    ref = data.reference
    ref_xy = ref_t = None
    slip = []
    if ref is not None:
        t = data.seconds(ref.t_ns)
        sel = (t >= win[0]) & (t <= win[1])
        ref_xy, ref_t = ref.p_wb[sel, :2], t[sel]
        spans = foot_spans(data, (win[1] - win[0]) / BINS_PER_FIGURE)
        slip = _clip(_union([s["slip"] for s in spans.values()]), win)
    xy = ref_xy if ref_xy is not None and len(ref_xy) else np.vstack([r.trajectory.p_wb[:, :2] for r in data.runs])
    if not len(xy):
        raise ConfigError(f"{data.name}: no reference or estimate pose in {win[0]:g}–{win[1]:g} s")
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    # estimates widen the view by at most a quarter of the path's size; farther, they leave the frame
    reach = 0.25 * float(np.max(hi - lo))
    for run in data.runs:
        t_e = data.seconds(run.trajectory.t_ns)
        p = run.trajectory.p_wb[(t_e >= win[0]) & (t_e <= win[1]), :2]
        if len(p):
            lo = np.minimum(lo, np.maximum(p.min(axis=0), lo - reach))
            hi = np.maximum(hi, np.minimum(p.max(axis=0), hi + reach))
    ext = np.maximum(hi - lo, 1e-3)
    short = int(np.argmin(ext))
    stretch = float(f"{max(1.0, ext.max() / ext.min() / 4.0):.2g}")  # at most 4:1 on the page
    margin = 0.04 * ext.max()
    box = ext + 2 * margin
    box[short] *= stretch
    r = box[1] / box[0]
    w_ax, h_ax = (8.0, max(8.0 * r, 2.6)) if r <= 1 else (max(7.0 / r, 2.6), 7.0)
    z_in = float(np.clip(h_ax, 2.6, 4.0))
    # the end of the path: a square around the reference's end holding every estimate's end
    end = xy[-1]
    ends = _ends(data, win)
    half = float(np.clip(1.3 * np.max(np.abs(ends - end)) if len(ends) else 0.0, 0.02, 0.5 * ext.max()))
    with plt.rc_context(_RC):
        fig = plt.figure(figsize=(w_ax + z_in + 3.4, h_ax + 1.3))
        gs = fig.add_gridspec(1, 3, width_ratios=[w_ax, z_in, 2.4])
        ax, axz = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1])
        _draw_paths(ax, data, win, ref_xy, ref_t, slip)
        _draw_paths(axz, data, win, ref_xy, ref_t, slip, markers=False)
        ax.set_xlim(lo[0] - margin, hi[0] + margin)
        ax.set_ylim(lo[1] - margin, hi[1] + margin)
        ax.set_aspect(stretch if short == 1 else 1.0 / stretch, adjustable="box")
        ax.set_xlabel("x [m]" + (f" (stretched ×{stretch:g})" if stretch > 1 and short == 0 else ""))
        ax.set_ylabel("y [m]" + (f" (stretched ×{stretch:g})" if stretch > 1 and short == 1 else ""))
        ax.add_patch(Rectangle(end - half, 2 * half, 2 * half, fill=False, ec="0.2", lw=0.8, ls=":", zorder=5,
                               gid="end_zoom"))
        note = f", {'xy'[short]} axis stretched ×{stretch:g}" if stretch > 1 else ", equal axes"
        ax.set_title(f"{data.name}: base path from above, {win[0]:.1f}–{win[1]:.1f} s (no alignment{note})")
        axz.set_xlim(end[0] - half, end[0] + half)
        axz.set_ylim(end[1] - half, end[1] + half)
        axz.set_aspect(1.0, adjustable="box")
        axz.set_xlabel("x [m]")
        axz.set_title(f"end of the path (dotted square), ±{half * 100:.0f} cm")
        axl = fig.add_subplot(gs[0, 2])
        axl.axis("off")
        leg = axl.legend(*ax.get_legend_handles_labels(), loc="upper left", fontsize=8, frameon=False)
        leg.set_gid("legend")
        fig.tight_layout()
    return fig


# ---------------------------------------------------------------- files

def save_figure(fig, stem: Path, formats=("png",), record: dict | None = None, tight: bool = False,
                final_dir: Path | None = None) -> list:
    """Write ``fig`` as ``stem.<format>`` for each format (atomically); returns the paths, under ``final_dir``
    when given (``stem`` in a staging folder that will become ``final_dir``). ``tight``: crop to the drawn
    content (a legend outside the axes)."""
    import matplotlib.pyplot as plt

    paths = []
    for fmt in formats:
        path = stem.with_name(f"{stem.name}.{fmt}")
        buf = io.BytesIO()
        meta = {"Date": None} if fmt == "svg" else {"CreationDate": None} if fmt == "pdf" else {}
        with plt.rc_context(_RC):
            fig.savefig(buf, format=fmt, dpi=FIG_DPI, metadata=meta, bbox_inches="tight" if tight else None,
                        pad_inches=0.1)
        data = buf.getvalue()
        if fmt == "png":  # a 256-colour palette: the same picture in about a third of the bytes
            from PIL import Image

            img = Image.open(io.BytesIO(data)).convert("RGB").quantize(colors=256, method=Image.Quantize.MAXCOVERAGE, kmeans=1)
            buf = io.BytesIO()
            img.save(buf, format="png", optimize=True)
            data = buf.getvalue()
        atomic_write_bytes(path, data)
        final = Path(final_dir) / path.name if final_dir is not None else path
        if record is not None:
            record[str(final)] = [len(ax.get_lines()) for ax in fig.get_axes()]
        paths.append(str(final))
    return paths


def plot(directory, out=None, formats=("png",), window=None, zoom_s: float = ZOOM_S, reference: str = "auto"
         ) -> PlotResult:
    """Write the figures of a ``serow-lcd compare`` output ``directory`` (into ``out``, default the same):
    module docstring. ``window``: ``'T0:T1'`` or ``(t0, t1)`` s; ``zoom_s`` 0: no zoom figures;
    ``reference``: ``auto`` (mocap, else ground truth), ``mocap`` or ``ground_truth``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    formats, window = parse_formats(formats), parse_window(window)
    man = load_manifest(directory)
    out = Path(out or directory)
    in_place = out.resolve() == Path(directory).resolve()
    marker = COMPARE_MARKER if in_place else PLOT_MARKER
    check_output(out, marker=marker, inputs=[] if in_place else [directory])
    res = PlotResult(out=str(out))
    with output_dir(out, marker=marker, clone=in_place) as stage:
        for old in stage.iterdir():
            if old.name.startswith(FIGURE_PREFIXES) and old.suffix.lstrip(".") in FORMATS:
                old.unlink()  # an earlier plot's figures (a log may have left the comparison)
        for log_path in man["logs"]:
            data = load_plot_data(man, log_path, reference)
            if data is None:
                continue
            win = _window(data, window)
            curves = error_curves(data)
            zoom = worst_slip_window(data, zoom_s, win, curves) if zoom_s > 0 else None
            slips = zoom and any(np.any((lab.label == 2) & (data.seconds(lab.t_ns) >= win[0])
                                        & (data.seconds(lab.t_ns) <= win[1])) for lab in data.log.labels.values())
            why = "most slip" if slips else "most growth of the error"
            figs = []
            if curves:
                figs.append((f"base_error_{data.name}", fig_base_error(data, window, curves=curves)))
                if zoom:
                    figs.append((f"base_error_{data.name}_zoom", fig_base_error(data, zoom, zoom=why, curves=curves)))
            figs.append((f"contact_{data.name}", fig_contact(data, window)))
            if zoom:
                figs.append((f"contact_{data.name}_zoom", fig_contact(data, zoom, zoom=why)))
            if data.runs:
                figs.append((f"topview_{data.name}", fig_topview(data, window)))
            for name, fig in figs:
                res.figures += save_figure(fig, stage / name, formats, res.lines_per_axes,
                                           tight=name.startswith("topview"), final_dir=out)
                plt.close(fig)
            res.windows[data.name] = {"window": list(win), "zoom": list(zoom) if zoom else None,
                                      "zoom_reason": why if zoom else None}
        if not res.figures:
            raise LogError(f"{directory}: nothing to plot (no successful runs)")
        write_json(stage / PLOT_MARKER, res.to_dict())
    return res
