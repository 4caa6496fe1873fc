"""compare and plot end to end on short synthetic logs, through the CLI; the figures checked as matplotlib
objects (axes, legends, shaded spans, windows), never as pixels."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.cli import main
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.io import write_log
from serow_lcd.pipeline.common import load_robot


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """Two different logs with the same file name in two folders, and the first given twice."""
    d = tmp_path_factory.mktemp("cmp")
    robot = load_robot("talos")
    logs = []
    for folder, sc in (("a", "slip"), ("b", "step")):
        (d / folder).mkdir()
        logs.append(str(write_log(synthetic_log(robot, sc, duration_s=2.0), d / folder / "walk.bag")))
    out = d / "out"
    rc = main(["compare", *logs, logs[0], "--estimators", "ekf", "--contacts", "truth,threshold", "--jobs", "1",
               "--out", str(out)])
    assert rc == 0
    return out, logs


def test_compare_tables(compared, capsys):
    out, logs = compared
    res = json.loads((out / "compare.json").read_text())
    # the repeated log ran once; the two walk.bag files are two entries with distinct names and folders
    assert res["logs"] == logs and len(res["skipped"]) == 1 and res["skipped"][0]["why"] == "same file"
    assert len(res["rows"]) == 4 and all(r["error"] is None for r in res["rows"])
    assert {r["log_stem"] for r in res["rows"]} == {"a-walk", "b-walk"}
    assert len({r["dir"] for r in res["rows"]}) == 4
    for a in res["summary_rows"]:
        assert a["n_logs"] == 2 and np.isfinite(a["ate_initial_m_mean"]) and a["ate_initial_m_std"] >= 0
        assert a["ate_initial_m_min"] <= a["ate_initial_m_mean"] <= a["ate_initial_m_max"]
    md = (out / "compare.md").read_text()
    assert md.startswith("Mean ± std (min–max) over 2 logs")
    assert "| ekf | truth |" in md and "ATE initial [m]" in md and "GT ATE initial [m]" in md and " ± " in md
    csv_lines = (out / "compare.csv").read_text().splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith("log,estimator,contact,ate_initial_m")
    # truth labels beat a force threshold that cannot see the loaded slip, against mocap and ground truth
    slip = {r["contact"]: r for r in res["rows"] if r["log_stem"] == "a-walk"}
    assert slip["truth"]["ate_initial_m"] < slip["threshold"]["ate_initial_m"]
    assert slip["truth"]["gt_ate_initial_m"] < slip["threshold"]["gt_ate_initial_m"]


@pytest.fixture(scope="module")
def compared_one(compared, tmp_path_factory):
    """One log and a byte copy of it under another name: one log compared."""
    from serow_lcd.pipeline.compare import compare

    _out, logs = compared
    d = tmp_path_factory.mktemp("one")
    copy = d / "copy.bag"
    shutil.copy(logs[1], copy)
    res = compare([logs[1], str(copy)], contacts=("truth",), jobs=1, out=d / "out", progress=False)
    return res, logs[1], copy


def test_compare_one_log_and_content_duplicates(compared_one):
    res, log, copy = compared_one
    printed = res.summary()
    assert res.logs == [log] and f"skipped {copy}: same content as {log}" in printed
    assert (f"wrote compare.md, compare.csv, compare.json and runs/ (one folder per log and combination) in "
            f"{res.out}") in printed
    md = (Path(res.out) / "compare.md").read_text()
    # one log: no spread, no "mean"
    assert md.startswith(f"{log}: against mocap") and "±" not in md and "Mean" not in md
    assert md.count("| ekf | truth |") == 1


@pytest.fixture(scope="module")
def plot_data(compared):
    from serow_lcd.pipeline.compare import load_manifest
    from serow_lcd.pipeline.plots import load_plot_data

    out, logs = compared
    return load_plot_data(load_manifest(out), logs[0])


def _legend_texts(fig):
    return [t.get_text() for leg in fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
            for t in leg.get_texts()]


def _spans(ax, gid):
    """The (start, end) of the shaded spans with this gid on ``ax``."""
    out = []
    for c in ax.collections:
        if c.get_gid() == gid:
            for path in c.get_paths():
                x = path.vertices[:, 0]
                out.append((float(x.min()), float(x.max())))
    return out


def test_base_error_figure(plot_data):
    import matplotlib.pyplot as plt

    from serow_lcd.pipeline.plots import fig_base_error, worst_slip_window

    data = plot_data
    assert data.name == "a-walk" and len(data.runs) == 2
    fig = fig_base_error(data)
    axes = fig.axes
    assert len(axes) == 6
    title = fig._suptitle.get_text()
    assert "against mocap" in title and "position + yaw over the first 1 s" in title and "100 ms means" in title
    assert [ax.get_ylabel() for ax in axes] == ["x error [mm]", "y error [mm]", "z error [mm]", "roll error [deg]",
                                                "pitch error [deg]", "yaw error [deg]"]
    styles = set()
    for ax in axes:
        lines = [ln for ln in ax.get_lines() if ln.get_label() in ("ekf / truth", "ekf / threshold")]
        assert len(lines) == 2  # one per run, plus the zero line
        styles |= {(ln.get_color(), ln.get_linestyle()) for ln in lines}
        # display means: 100 ms bins over 2 s
        assert all(len(ln.get_xdata()) <= 21 for ln in lines)
        # the synthetic slip (right foot, 0.9 to 1.4 s) is shaded on every axes, and in the right foot's strip
        slip = _spans(ax, "span:slip")
        assert len(slip) == 1 and slip[0][0] == pytest.approx(0.9, abs=0.02) and slip[0][1] == pytest.approx(1.4, abs=0.02)
        assert _spans(ax, "strip:right:slip") and not _spans(ax, "strip:left:slip")
        assert ax.get_xlim() == pytest.approx((0.0, data.duration_s))
    assert len(styles) == 2
    texts = _legend_texts(fig)
    assert {"ekf / truth", "ekf / threshold", "no contact"} <= set(texts) and any("slip" in t for t in texts)
    plt.close(fig)
    # the zoom sits on the slip, and the figure shows exactly its window
    zoom = worst_slip_window(data, 1.0)
    assert zoom[1] - zoom[0] == pytest.approx(1.0) and zoom[0] <= 0.9 + 0.01 and zoom[1] >= 1.4 - 0.01
    fig = fig_base_error(data, zoom, zoom="most slip")
    assert fig.axes[0].get_xlim() == pytest.approx(zoom) and "zoom (most slip)" in fig._suptitle.get_text()
    assert "20 ms means" in fig._suptitle.get_text()
    plt.close(fig)
    # without labels (a real log): no spans, and the zoom falls on the largest growth of the error
    import copy

    bare = copy.copy(data)
    bare.log = copy.copy(data.log)
    bare.log.labels = {}
    zoom = worst_slip_window(bare, 1.0)
    assert zoom is not None and zoom[1] - zoom[0] == pytest.approx(1.0)
    fig = fig_base_error(bare, zoom, zoom="most growth of the error")
    assert not any(c.get_gid() for ax in fig.axes for c in ax.collections)
    assert "no contact" not in _legend_texts(fig)
    plt.close(fig)


def test_contact_and_topview_figures(plot_data):
    import matplotlib.pyplot as plt

    from serow_lcd.pipeline.plots import fig_contact, fig_topview

    data = plot_data
    fig = fig_contact(data, (0.5, 1.5))
    assert len(fig.axes) == 4  # P(stable) and F_z per foot
    texts = _legend_texts(fig)
    assert {"stable", "no contact", "slip", "P(stable) threshold", "vertical ankle force F_z"} <= set(texts)
    right_p = fig.axes[2]
    assert right_p.get_ylabel() == "P(stable)" and right_p.get_xlim() == pytest.approx((0.5, 1.5))
    slip = _spans(right_p, "span:slip")
    assert slip and min(a for a, _ in slip) == pytest.approx(0.9, abs=0.01)
    assert all(a >= 0.5 and b <= 1.5 for a, b in _spans(right_p, "span:stable"))
    # the probability is drawn over the spans
    line = next(ln for ln in right_p.get_lines() if ln.get_label() == "P(stable) threshold")
    assert all(line.get_zorder() > c.get_zorder() for c in right_p.collections)
    plt.close(fig)
    fig = fig_topview(data)
    ax = fig.axes[0]
    xy = data.reference.p_wb[:, :2]
    for k, lim in enumerate((ax.get_xlim(), ax.get_ylim())):
        extent = xy[:, k].max() - xy[:, k].min()
        assert lim[0] <= xy[:, k].min() and lim[1] >= xy[:, k].max()
        assert lim[1] - lim[0] <= extent + 0.2 * max(np.ptp(xy, axis=0))  # fitted to the path
    assert "mocap (reference)" in _legend_texts(fig) and "no alignment" in ax.get_title()
    # beside it, the end of the path magnified around the reference's last position
    end_ax = fig.axes[1]
    x_end, y_end = xy[-1]
    assert end_ax.get_title().startswith("end of the path")
    assert end_ax.get_xlim()[0] < x_end < end_ax.get_xlim()[1] and end_ax.get_ylim()[0] < y_end < end_ax.get_ylim()[1]
    assert np.diff(end_ax.get_xlim())[0] < np.diff(ax.get_xlim())[0]
    plt.close(fig)


def test_plot_command_writes_every_format(compared_one, tmp_path, capsys):
    res, _log, _copy = compared_one
    out = res.out
    figs = tmp_path / "figs"
    assert main(["plot", str(out), "--out", str(figs), "--format", "png,pdf,svg", "--zoom", "0",
                 "--window", "0.2:"]) == 0
    printed = capsys.readouterr().out
    assert f"in {figs}" in printed and "walk: 0.2–2.0 s, no zoom" in printed
    for stem in ("walk",):
        assert not list(figs.glob("*_zoom.*"))  # --zoom 0: none
        for kind in ("base_error", "contact", "topview"):
            name = f"{kind}_{stem}"
            for fmt, magic in (("png", b"\x89PNG"), ("pdf", b"%PDF"), ("svg", b"<?xml")):
                p = figs / f"{name}.{fmt}"
                assert p.read_bytes()[:len(magic)] == magic, p
            assert (figs / f"{name}.png").stat().st_size < 300_000
    for bad, msg in ((["--window", "3:1"], "--window"), (["--format", "jpg"], "--format"), (["--zoom", "-1"], "--zoom")):
        assert main(["plot", str(out), "--out", str(figs), *bad]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and msg in err and len(err.strip().splitlines()) == 1


def test_display_helpers():
    from serow_lcd.pipeline.plots import bin_means, envelope, label_spans

    t = np.arange(1000) / 500.0
    y = np.zeros_like(t)
    y[537] = 5.0
    te, ye = envelope(t, y, 50)
    assert len(te) <= 100 and ye.max() == 5.0 and te[np.argmax(ye)] == t[537]
    tm, ym = bin_means(t, np.stack([t, -t], axis=1), 0.1)
    assert len(tm) == 20 and np.allclose(ym[:, 0], tm) and np.allclose(ym[:, 1], -tm)
    # chatter: a slip run with single stable samples inside is one slip span at 20 ms bins, many raw
    lab = np.zeros(1000, dtype=np.int8)
    lab[500:600] = 2
    lab[510:600:7] = 0
    assert len(label_spans(t, lab, 0.02)["slip"]) == 1 and len(label_spans(t, lab, 0.0)["slip"]) > 5
    (a, b), = label_spans(t, lab, 0.02)["slip"]
    assert a == pytest.approx(1.0) and b == pytest.approx(1.2)
    # a short slip stays visible in a coarse bin when a third of the bin slips, not below
    lab = np.zeros(1000, dtype=np.int8)
    lab[100:104] = 2   # 4 of the 10 samples of the bin 0.2-0.22 s
    lab[300:302] = 2   # 2 of 10
    assert label_spans(t, lab, 0.02)["slip"] == [(pytest.approx(0.2), pytest.approx(0.22))]


def test_compare_bad_input(tmp_path, capsys):
    assert main(["compare", str(tmp_path / "none.bag"), "--out", str(tmp_path / "o")]) == 2
    assert "no such log" in capsys.readouterr().err
    assert main(["plot", str(tmp_path)]) == 2
    assert "not a compare output directory" in capsys.readouterr().err
