"""``serow-lcd plot DIR``: figures from a compare output directory.

Per log:
- ``base_error_<log>.png``: base position error x, y, z (m) and orientation error roll, pitch, yaw (deg)
  over time, one line per estimator x contact combination (initial-pose alignment, as the RMSE);
- ``contact_<log>.png``: per foot, the vertical ankle force (N) with the stable-contact probability of each
  contact source over it, and the ground-truth stable / unstable spans shaded;
- ``topview_<log>.png``: each estimated trajectory against mocap, seen from above (x, y in m);

and ``plot.json`` (this result). The output folder is one unit (:func:`serow_lcd.results.output_dir`): plotting
into the compare folder itself swaps in a copy of it with the new figures (the earlier figures dropped).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..log import PoseStream
from ..results import Result, atomic_write_bytes, check_output, output_dir, write_json
from .compare import COMPARE_MARKER, load_manifest

PLOT_MARKER = "plot.json"
FIGURE_PREFIXES = ("base_error_", "contact_", "topview_")

FIG_DPI = 100
SIZE_ERRORS = (14, 9)     # inches at FIG_DPI: 1400 x 900 px
SIZE_CONTACT = (14, 7)
SIZE_TOPVIEW = (8, 8)


@dataclass
class PlotResult(Result):
    out: str
    figures: list = field(default_factory=list)
    lines_per_axes: dict = field(default_factory=dict)  # figure -> number of data lines on each axes

    def summary(self) -> str:
        return "\n".join(["figures:"] + [f"  {f}" for f in self.figures])


def _save(fig, path: Path, record: dict, stage: Path) -> str:
    """Write the figure into the staging folder ``stage``; returns (and records) its final ``path``."""
    import io

    record[str(path)] = [len(ax.get_lines()) for ax in fig.get_axes()]
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=FIG_DPI)
    atomic_write_bytes(stage / path.name, buf.getvalue())
    return str(path)


def _spans(t: np.ndarray, mask: np.ndarray):
    """``[(t_start, t_end)]`` of the runs where ``mask`` is true."""
    if not len(mask):
        return []
    m = np.concatenate([[False], mask, [False]]).astype(int)
    d = np.diff(m)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return [(t[s], t[e]) for s, e in zip(starts, ends)]


def plot(directory, out=None) -> PlotResult:
    """Write the figures of a ``serow-lcd compare`` output ``directory`` (into ``out``, default the same)."""
    import matplotlib

    matplotlib.use("Agg")

    from .common import load_robot

    man = load_manifest(directory)
    out = Path(out or directory)
    in_place = Path(out).resolve() == Path(directory).resolve()
    marker = COMPARE_MARKER if in_place else PLOT_MARKER
    check_output(out, marker=marker, inputs=[] if in_place else [directory])
    robot = load_robot(man.get("robot") or "talos")
    with output_dir(out, marker=marker, clone=in_place) as stage:
        for old in stage.glob("*.png"):
            if old.name.startswith(FIGURE_PREFIXES):
                old.unlink()  # an earlier plot's figures (a log may have left the comparison)
        figures, lines = _figures(man, out, stage, robot)
        if not figures:
            raise LogError(f"{directory}: nothing to plot (no successful runs)")
        res = PlotResult(out=str(out), figures=figures, lines_per_axes=lines)
        write_json(stage / PLOT_MARKER, res.to_dict())
    return res


def _figures(man: dict, out: Path, stage: Path, robot) -> tuple[list, dict]:
    """Every figure of the manifest ``man``, written into ``stage``; ``(final paths, lines per axes)``."""
    import matplotlib.pyplot as plt

    from ..contact import get_source
    from ..evaluation.metrics import error_series
    from ..io import read_log
    from ..io.trajectory import read_tum

    figures, lines = [], {}
    for log_path in man["logs"]:
        rows = [r for r in man["rows"] if r["log"] == log_path]
        if not rows:
            continue
        stem = rows[0]["log_stem"]
        log = read_log(log_path, config=robot.config)
        ref = log.mocap if log.mocap is not None else log.ground_truth
        t0 = log.time_span_ns()[0]
        ok = [r for r in rows if r["error"] is None and (Path(r["dir"]) / "trajectory.tum").is_file()]

        # ---- base error over time
        if ref is not None and ok:
            fig, axes = plt.subplots(2, 3, figsize=SIZE_ERRORS, sharex=True)
            for r in ok:
                t, p, q = read_tum(Path(r["dir"]) / "trajectory.tum")
                es = error_series(PoseStream(t_ns=t, p_wb=p, quat_wb=q), ref)
                ts = (es["t_ns"] - t0) * 1e-9
                lab = f"{r['estimator']} / {r['contact']}"
                for k in range(3):
                    axes[0, k].plot(ts, es["e_p"][:, k], lw=1, label=lab)
                    axes[1, k].plot(ts, es["e_rpy_deg"][:, k], lw=1, label=lab)
            for k, name in enumerate("xyz"):
                axes[0, k].set_title(f"base position error {name}")
                axes[0, k].set_ylabel(f"{name} error [m]")
            for k, name in enumerate(("roll", "pitch", "yaw")):
                axes[1, k].set_title(f"base orientation error {name}")
                axes[1, k].set_ylabel(f"{name} error [deg]")
                axes[1, k].set_xlabel("time [s]")
            for ax in axes.flat:
                ax.grid(True, alpha=0.3)
            axes[0, 0].legend(fontsize=8, loc="best")
            fig.suptitle(f"{stem}: base error against {'mocap' if log.mocap is not None else 'ground truth'}")
            fig.tight_layout()
            figures.append(_save(fig, out / f"base_error_{stem}.png", lines, stage))
            plt.close(fig)

        # ---- contact probability over the vertical force, ground-truth spans shaded
        contacts = sorted({r["contact"] for r in rows})
        probs = {}
        for c in contacts:
            if c == "truth" and not log.labels:
                continue
            probs[c] = get_source(c, robot, model=man.get("model")).batch(log)
        feet = log.feet
        fig, axes = plt.subplots(len(feet), 1, figsize=SIZE_CONTACT, sharex=True, squeeze=False)
        for ax, foot in zip(axes[:, 0], feet):
            ft = log.ft[foot]
            ts = (ft.t_ns - t0) * 1e-9
            if foot in log.labels:
                lab = log.labels[foot]
                tl = (lab.t_ns - t0) * 1e-9
                for a, b in _spans(tl, lab.label == 0):
                    ax.axvspan(a, b, color="tab:green", alpha=0.12, lw=0)
                for a, b in _spans(tl, lab.label == 2):
                    ax.axvspan(a, b, color="tab:red", alpha=0.25, lw=0)
            ax.plot(ts, ft.force[:, 2], color="0.3", lw=0.8, label="vertical force F_z")
            ax.set_ylabel(f"{foot} F_z [N]")
            ax.grid(True, alpha=0.3)
            ax2 = ax.twinx()
            for c, pr in probs.items():
                ax2.plot((pr.t_ns[foot] - t0) * 1e-9, pr.p_stable[foot], lw=1, label=f"P(stable) {c}")
            ax2.set_ylim(-0.05, 1.05)
            ax2.set_ylabel("P(stable contact)")
            h1, l1 = ax.get_legend_handles_labels()
            h2, l2 = ax2.get_legend_handles_labels()
            from matplotlib.patches import Patch

            extra = [Patch(color="tab:green", alpha=0.3, label="truth: stable"),
                     Patch(color="tab:red", alpha=0.4, label="truth: slip")] if foot in log.labels else []
            legend = (h1 + h2 + extra, l1 + l2 + [e.get_label() for e in extra])
            ax.set_title(f"{foot} foot: contact probability over the vertical ankle force")
        axes[-1, 0].set_xlabel("time [s]")
        # one legend for both feet, below the plots, so that it hides no data
        fig.legend(*legend, loc="lower center", ncol=min(len(legend[0]), 7), fontsize=9, frameon=False)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        figures.append(_save(fig, out / f"contact_{stem}.png", lines, stage))
        plt.close(fig)

        # ---- top view
        if ok:
            fig, ax = plt.subplots(figsize=SIZE_TOPVIEW)
            if ref is not None:
                ax.plot(ref.p_wb[:, 0], ref.p_wb[:, 1], "k-", lw=2.5, alpha=0.5, label="mocap" if log.mocap is not None else "ground truth")
            for r in ok:
                _t, p, _q = read_tum(Path(r["dir"]) / "trajectory.tum")
                ax.plot(p[:, 0], p[:, 1], lw=1, label=f"{r['estimator']} / {r['contact']}")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
            ax.set_title(f"{stem}: base trajectory, top view")
            fig.tight_layout()
            figures.append(_save(fig, out / f"topview_{stem}.png", lines, stage))
            plt.close(fig)
    return figures, lines
