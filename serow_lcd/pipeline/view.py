"""``serow-lcd view DIR``: a Rerun recording (``.rrd``) of a ``run`` or a ``compare`` output folder.

Per log (``<log>``: its name in the compare, the log's file stem for a run), on one timeline ``time`` (s since
the log's first sample):

- ``<log>/world/<reference>``: the mocap (or ground-truth) base path as a 3D line strip, and
  ``<log>/world/estimates/<estimator>__<contact>``: each estimated path (as estimated: no alignment), each
  with a ``base`` child moving along it (axes of the base pose);
- ``<log>/world/robot``: the robot's base pose (the reference's, else the first estimate's; ``base=``) at
  ``rate_hz``, and under it, in the base frame, ``links`` (the kinematic tree as line strips, from Pinocchio
  forward kinematics of the joint states; no meshes), ``joints`` (points) and ``feet/<foot>`` (a box per sole,
  coloured by P(stable) of the chosen contact source: red 0 to green 1);
- ``<log>/error/<estimator>__<contact>/position_mm`` (x, y, z) and ``.../orientation_deg`` (roll, pitch,
  yaw): the base error against the reference after the metrics' initial alignment (as ``serow-lcd plot``);
- ``<log>/p_stable/<foot>/<source>``: each contact source's P(stable); ``<log>/label/<foot>`` the log's labels
  (0 stable, 1 no contact, 2 slip); ``<log>/force/<foot>/fz_N`` the vertical ankle force.

The data come from :func:`serow_lcd.pipeline.plots.load_plot_data` (what the figures draw). The file is written
atomically (:func:`serow_lcd.results.output_path`); the viewer opens only when asked and a display is there.
rerun-sdk is the optional extra ``serow-lcd[view]``.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LogError
from ..geometry.so3 import Rs_to_quats_xyzw
from ..log import PoseStream
from ..results import Result, check_output, output_path
from .compare import COMPARE_MARKER, load_manifest, read_json_file
from .plots import SOURCE_COLORS, error_curves, load_plot_data

VIEW_FILE = "view.rrd"
RATE_HZ = 50.0           # robot frames per second of log
TIMELINE = "time"
EXTRA = "view"           # pip install 'serow-lcd[view]'
_MORE_COLORS = ((140, 86, 75), (227, 119, 194), (188, 189, 34), (127, 127, 127))


@dataclass
class ViewResult(Result):
    """What :func:`view` wrote: ``out`` (the .rrd), ``entities`` {entity path: rows}, ``size_bytes``,
    ``seconds`` (wall time of the write), ``logs`` {log name: {"base": what places the robot, "contact": what
    colours the feet, "frames": robot frames}}, ``opened`` (a viewer was started)."""

    out: str
    source: str
    entities: dict = field(default_factory=dict)
    size_bytes: int = 0
    seconds: float = 0.0
    logs: dict = field(default_factory=dict)
    opened: bool = False

    def summary(self) -> str:
        lines = [f"{name}: robot placed by the {v['base']}, feet coloured by P(stable) of {v['contact']}, "
                 f"{v['frames']} frames" for name, v in self.logs.items()]
        lines.append(f"wrote {self.out} ({self.size_bytes / 1e6:.1f} MB, {len(self.entities)} entities, "
                     f"{self.seconds:.1f} s)")
        lines.append("opened the Rerun viewer" if self.opened else f"open it with: rerun {self.out}")
        return "\n".join(lines)


def import_rerun():
    """The ``rerun`` module, or a one-line error naming the extra to install."""
    try:
        import rerun as rr
    except ImportError:
        raise ConfigError(f"serow-lcd view needs rerun-sdk, which is not installed: "
                          f"pip install 'serow-lcd[{EXTRA}]'") from None
    return rr


def has_display() -> bool:
    """Whether a viewer window could open: a graphical display ($DISPLAY, $WAYLAND_DISPLAY, or macOS/Windows)
    and an interactive terminal, and not CI."""
    if os.environ.get("CI"):
        return False
    graphical = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")
    try:
        tty = sys.stdin.isatty() and sys.stdout.isatty()
    except (AttributeError, ValueError):
        tty = False
    return graphical and tty


def source_manifest(directory) -> tuple[dict, str]:
    """A compare manifest for ``directory``: a compare folder's own, or one built from a run folder's
    ``run.json`` (one log, one row); and which kind it was (``compare`` or ``run``)."""
    from .run import RUN_MARKER

    d = Path(directory)
    if (d / COMPARE_MARKER).is_file():
        return load_manifest(d), "compare"
    p = d / RUN_MARKER
    if not p.is_file():
        raise LogError(f"{directory}: not a run or compare output folder (no {RUN_MARKER} or {COMPARE_MARKER})")
    r = read_json_file(p)
    for key in ("log", "estimator", "contact"):
        if not isinstance(r, dict) or not isinstance(r.get(key), str):
            raise LogError(f"{p}: field '{key}' is missing or not a string")
    row = {"log": r["log"], "log_stem": Path(r["log"]).stem, "estimator": r["estimator"], "contact": r["contact"],
           "dir": str(d), "error": None}
    return {"logs": [r["log"]], "rows": [row], "robot": r.get("robot") or "talos", "model": r.get("model")}, "run"


# ---------------------------------------------------------------- colours

def p_color(p) -> np.ndarray:
    """RGB uint8 (N,3) from P(stable) in [0, 1]: red at 0, green at 1 (NaN: grey)."""
    p = np.asarray(p, dtype=float).reshape(-1)
    q = np.clip(np.nan_to_num(p, nan=0.5), 0.0, 1.0)[:, None]
    rgb = (1 - q) * np.array([220.0, 30.0, 30.0]) + q * np.array([30.0, 190.0, 60.0])
    rgb[~np.isfinite(p)] = 150.0
    return rgb.round().astype(np.uint8)


def _run_color(contact: str, k: int, estimator_k: int) -> list:
    from matplotlib.colors import to_rgb

    c = SOURCE_COLORS.get(contact)
    rgb = np.array(to_rgb(c)) * 255 if c else np.array(_MORE_COLORS[k % len(_MORE_COLORS)], dtype=float)
    rgb = rgb * (0.75 ** estimator_k) + 255 * (1 - 0.75 ** estimator_k) * 0.3  # later estimators paler
    return [int(v) for v in np.clip(rgb, 0, 255)]


# ---------------------------------------------------------------- robot kinematics (drawing only)

class _Tree:
    """The robot's kinematic tree in its base frame for joint positions ``q_j``: joint origins (J,3) m, link
    segments parent joint -> child joint (and the soles), sole poses ``{foot: (R_bf, p_bf)}``."""

    def __init__(self, robot):
        import pinocchio as pin

        self.pin, self.robot, self.model = pin, robot, robot.model
        self.data = self.model.createData()
        self.base_id = self.model.getFrameId(robot.config.base_frame)
        self.sole_ids = {f: self.model.getFrameId(c.sole_frame) for f, c in robot.config.feet.items()}
        # segments (a, b) as indices into the stacked points: joints 1.. then the soles
        nj = self.model.njoints
        self.pairs = [(self.model.parents[j] - 1, j - 1) for j in range(2, nj)]
        self.pairs += [(self.model.frames[fid].parentJoint - 1, nj - 1 + k) for k, fid in enumerate(self.sole_ids.values())]

    def __call__(self, q_j: np.ndarray):
        pin, m, d = self.pin, self.model, self.data
        pin.forwardKinematics(m, d, self.robot.full_q(q_j))
        pin.updateFramePlacements(m, d)
        b = d.oMf[self.base_id]
        Rt, pb = b.rotation.T, b.translation
        pts = [d.oMi[j].translation for j in range(1, m.njoints)] + [d.oMf[f].translation for f in self.sole_ids.values()]
        pts = (np.asarray(pts) - pb) @ Rt.T
        soles = {f: (Rt @ d.oMf[fid].rotation, pts[m.njoints - 1 + k]) for k, (f, fid) in enumerate(self.sole_ids.items())}
        return pts, soles


def _hold(t_src: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """Index of the latest sample of ``t_src`` at or before each of ``t_grid`` (the first before it starts)."""
    return np.clip(np.searchsorted(t_src, t_grid, side="right") - 1, 0, len(t_src) - 1)


# ---------------------------------------------------------------- the recording

class _Writer:
    """Logs into one recording stream and counts rows per entity."""

    def __init__(self, rr, rec):
        self.rr, self.rec, self.rows = rr, rec, {}

    def static(self, path: str, *archetypes) -> None:
        for a in archetypes:
            self.rec.log(path, a, static=True)
        self.rows.setdefault("/" + path.lstrip("/"), 0)

    def columns(self, path: str, t_s: np.ndarray, columns) -> None:
        if len(t_s) == 0:
            return
        self.rec.send_columns(path, indexes=[self.rr.TimeColumn(TIMELINE, duration=np.asarray(t_s, dtype=float))],
                              columns=columns)
        key = "/" + path.lstrip("/")
        self.rows[key] = self.rows.get(key, 0) + len(t_s)


def _entity(rr, name: str) -> str:
    return rr.escape_entity_path_part(name)


def _pose_columns(rr, w: _Writer, path: str, data, stream: PoseStream, grid_s: np.ndarray, axis_m: float) -> None:
    """A moving pose under ``path`` (held onto the frames ``grid_s``) with axes of ``axis_m``."""
    t = data.seconds(stream.t_ns)
    g = grid_s[(grid_s >= t[0]) & (grid_s <= t[-1])] if len(t) else grid_s[:0]
    if len(g) == 0:
        return
    i = _hold(t, g)
    w.static(path, rr.TransformAxes3D(axis_length=axis_m))
    w.columns(path, g, rr.Transform3D.columns(translation=stream.p_wb[i], quaternion=stream.quat_wb[i]))


def _log_one(rr, w: _Writer, data, robot, root: str, rate_hz: float, base: str, contact: str | None) -> dict:
    """Everything of one log (:class:`serow_lcd.pipeline.plots.PlotData`) under ``root``."""
    from ..estimation.base import prepare_inputs

    world = f"{root}/world"
    grid = np.arange(0.0, data.duration_s + 1e-9, 1.0 / rate_hz)
    # paths
    if data.reference is not None:
        ref = f"{world}/{data.reference_name}"
        w.static(ref, rr.LineStrips3D([data.reference.p_wb], colors=[[200, 200, 200]], radii=[0.004],
                                      labels=[data.reference_name.replace("_", " ")]))
        _pose_columns(rr, w, f"{ref}/base", data, data.reference, grid, 0.12)
    est_order = list(dict.fromkeys(r.estimator for r in data.runs))
    run_paths = {}
    for k, run in enumerate(data.runs):
        name = f"{run.estimator}__{run.contact}"
        p = f"{world}/estimates/{_entity(rr, name)}"
        run_paths[name] = run
        w.static(p, rr.LineStrips3D([run.trajectory.p_wb], colors=[_run_color(run.contact, k, est_order.index(run.estimator))],
                                    radii=[0.002], labels=[f"{run.estimator} / {run.contact}"]))
        _pose_columns(rr, w, f"{p}/base", data, run.trajectory, grid, 0.08)
    # what places the robot
    if base == "auto":
        base = "reference" if data.reference is not None else (next(iter(run_paths)) if run_paths else "reference")
    if base == "reference":
        if data.reference is None:
            raise ConfigError(f"{data.name}: --base reference, but the log has no mocap or ground truth")
        pose, base_what = data.reference, data.reference_name.replace("_", " ")
    elif base in run_paths:
        pose, base_what = run_paths[base].trajectory, f"estimate {base.replace('__', ' / ')}"
    else:
        raise ConfigError(f"{data.name}: --base '{base}': give auto, reference or one of "
                          f"{', '.join(run_paths) or '(no estimates)'}")
    # what colours the feet
    sources = list(data.probabilities)
    if contact is None:
        first = next(iter(run_paths.values()), None)
        contact = first.contact if first is not None and (first.contact in sources or first.contact == "truth") \
            else (sources[0] if sources else "truth")
    if contact != "truth" and contact not in sources:
        raise ConfigError(f"{data.name}: --contact '{contact}': give one of {', '.join(sources + ['truth'])}")
    # robot frames
    inputs = prepare_inputs(data.log, robot, None)
    tk = data.seconds(inputs.t_kin_ns)
    tp = data.seconds(pose.t_ns)
    g = grid[(grid >= max(tk[0], tp[0])) & (grid <= min(tk[-1], tp[-1]))]
    ik, ip = _hold(tk, g), _hold(tp, g)
    rob = f"{world}/robot"
    w.columns(rob, g, rr.Transform3D.columns(translation=pose.p_wb[ip], quaternion=pose.quat_wb[ip]))
    tree = _Tree(robot)
    feet = robot.feet
    p_feet = {}
    for foot in feet:
        if contact == "truth":
            lab = data.log.labels.get(foot)
            if lab is None or not len(lab):
                raise ConfigError(f"{data.name}: --contact truth, but the log has no labels of foot '{foot}'")
            p_feet[foot] = (lab.label[_hold(data.seconds(lab.t_ns), g)] == 0).astype(float)
        else:
            pr = data.probabilities[contact]
            p_feet[foot] = pr.p_stable[foot][_hold(data.seconds(pr.t_ns[foot]), g)]
    half = {f: [0.5 * c.length_m, 0.5 * c.width_m, 0.005] for f, c in robot.config.feet.items()}
    w.static(f"{rob}/links", rr.LineStrips3D.from_fields(colors=[[90, 110, 160]], radii=[0.008]))  # style only
    w.static(f"{rob}/joints", rr.Points3D.from_fields(colors=[[40, 40, 60]], radii=[0.015]))
    frames = [tree(inputs.q_j[k]) for k in ik]
    if frames:
        pts = np.stack([f[0] for f in frames])                       # (F, P, 3) m, base frame
        a, b = np.asarray(tree.pairs).T
        segs = np.stack([pts[:, a], pts[:, b]], axis=2).reshape(-1, 2, 3)
        w.columns(f"{rob}/links", g, rr.LineStrips3D.columns(strips=segs).partition([len(a)] * len(g)))
        w.columns(f"{rob}/joints", g, rr.Points3D.columns(positions=pts.reshape(-1, 3)).partition([pts.shape[1]] * len(g)))
    for foot in feet:
        if not frames:
            break
        R_bf = np.stack([f[1][foot][0] for f in frames])
        p_bf = np.stack([f[1][foot][1] for f in frames])
        w.columns(f"{rob}/feet/{_entity(rr, foot)}", g,
                  rr.Boxes3D.columns(centers=p_bf, half_sizes=np.tile(half[foot], (len(g), 1)),
                                     quaternions=Rs_to_quats_xyzw(R_bf), colors=p_color(p_feet[foot]),
                                     labels=[f"{foot} P(stable) {v:.2f}" for v in p_feet[foot]]))
    # time series
    for run, t, e_p, e_o in error_curves(data):
        p = f"{root}/error/{_entity(rr, f'{run.estimator}__{run.contact}')}"
        w.static(f"{p}/position_mm", rr.SeriesLines(names=["x", "y", "z"]))
        w.columns(f"{p}/position_mm", t, rr.Scalars.columns(scalars=e_p * 1e3))
        w.static(f"{p}/orientation_deg", rr.SeriesLines(names=["roll", "pitch", "yaw"]))
        w.columns(f"{p}/orientation_deg", t, rr.Scalars.columns(scalars=e_o))
    for k, (c, pr) in enumerate(data.probabilities.items()):
        for foot in feet:
            p = f"{root}/p_stable/{_entity(rr, foot)}/{_entity(rr, c)}"
            w.static(p, rr.SeriesLines(names=[f"P(stable) {c}"], colors=[_run_color(c, k, 0)]))
            w.columns(p, data.seconds(pr.t_ns[foot]), rr.Scalars.columns(scalars=pr.p_stable[foot]))
    for foot, lab in data.log.labels.items():
        p = f"{root}/label/{_entity(rr, foot)}"
        w.static(p, rr.SeriesLines(names=["label (0 stable, 1 no contact, 2 slip)"], colors=[[60, 60, 60]]))
        w.columns(p, data.seconds(lab.t_ns), rr.Scalars.columns(scalars=lab.label.astype(float)))
    for foot, ft in data.log.ft.items():
        p = f"{root}/force/{_entity(rr, foot)}/fz_N"
        w.static(p, rr.SeriesLines(names=["F_z [N]"], colors=[[50, 50, 50]]))
        w.columns(p, data.seconds(ft.t_ns), rr.Scalars.columns(scalars=ft.force[:, 2]))
    return {"base": base_what, "contact": contact, "frames": len(g)}


def _blueprint(rr, roots: dict):
    import rerun.blueprint as rrb

    tabs = []
    for name, root in roots.items():
        tabs.append(rrb.Horizontal(
            rrb.Spatial3DView(origin=f"/{root}/world", name=f"{name}: 3D"),
            rrb.Vertical(rrb.TimeSeriesView(origin=f"/{root}/error", name="base error"),
                         rrb.TimeSeriesView(origin=f"/{root}/p_stable", name="P(stable)"),
                         rrb.TimeSeriesView(origin=f"/{root}/force", name="F_z")),
            column_shares=[3, 2], name=name))
    return rrb.Blueprint(rrb.Tabs(*tabs) if len(tabs) > 1 else tabs[0], collapse_panels=False)


def view(directory, out=None, open_viewer: bool | None = None, rate_hz: float = RATE_HZ, base: str = "auto",
         contact: str | None = None, reference: str = "auto", robot=None) -> ViewResult:
    """Write a Rerun recording of a ``serow-lcd run`` or ``serow-lcd compare`` output ``directory`` into
    ``out`` (default ``DIR/view.rrd``): module docstring. ``open_viewer``: True opens the Rerun viewer on it,
    None (the CLI's default) only when :func:`has_display`, False never. ``rate_hz``: robot frames per second
    of log. ``base``: what places the robot, ``auto`` (the reference, else the first estimate),
    ``reference`` or ``<estimator>__<contact>``. ``contact``: whose P(stable) colours the feet (default: the
    first run's source). ``reference``: ``auto``, ``mocap`` or ``ground_truth`` (as ``serow-lcd plot``).
    ``robot``: the robot config (name or path) when it is not the one the folder names (a run with
    ``--robot PATH`` records only the config's name)."""
    rr = import_rerun()
    if not (0 < rate_hz <= 1000):
        raise ConfigError(f"--rate must be in (0, 1000] frames per second, got {rate_hz:g}")
    man, kind = source_manifest(directory)
    out = Path(out) if out is not None else Path(directory) / VIEW_FILE
    if out.suffix != ".rrd":
        raise ConfigError(f"--out {out}: a Rerun recording must end in .rrd")
    check_output(out, kind="file")
    from .common import load_robot

    robot = load_robot(robot or man.get("robot") or "talos")
    res = ViewResult(out=str(out), source=kind)
    t_start = time.perf_counter()
    with output_path(out) as stage:
        rec = rr.RecordingStream("serow-lcd", recording_id=f"serow-lcd-view:{Path(directory).resolve()}")
        rec.set_log_time_enabled(False)
        w = _Writer(rr, rec)
        roots, datas = {}, []
        for log_path in man["logs"]:
            if not Path(log_path).exists():
                raise LogError(f"{log_path}: no such log (named in {directory}; was it moved?)")
            data = load_plot_data(man, log_path, reference, robot=robot)
            if data is not None and (data.runs or data.reference is not None):
                roots[data.name] = _entity(rr, data.name)
                datas.append(data)
        if not datas:
            raise LogError(f"{directory}: nothing to view (no successful runs)")
        rec.save(str(stage), default_blueprint=_blueprint(rr, roots))
        for data in datas:
            res.logs[data.name] = _log_one(rr, w, data, robot, roots[data.name], rate_hz, base, contact)
        rec.flush()
        rec.disconnect()
        res.entities = dict(sorted(w.rows.items()))
    res.seconds = time.perf_counter() - t_start
    res.size_bytes = out.stat().st_size
    if open_viewer or (open_viewer is None and has_display()):
        subprocess.Popen([sys.executable, "-m", "rerun", str(out)], stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        res.opened = True
    return res


def recording_entities(path) -> dict:
    """``{entity path: rows}`` of the recording in the ``.rrd`` file ``path`` (read back with rerun-sdk)."""
    rr = import_rerun()
    rows = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + (0 if chunk.is_static else chunk.num_rows)
    return rows
