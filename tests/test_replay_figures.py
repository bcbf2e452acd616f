"""Figures and the HTML flight review of a replay (``quadnav.playback.figures``, ``.report``),
on the synthetic circle of ``replay_helpers`` (no file from outside the tests is read)."""

from __future__ import annotations

import html
import math
import re
from dataclasses import replace
from html.parser import HTMLParser

import numpy as np
import pytest
from figure_checks import legend_labels, overlapping_texts, unlabelled_axes
from matplotlib.colors import to_hex
from replay_helpers import GRAVITY_MPS2, circle_truth, make_circle_log

from quadnav.playback import figures
from quadnav.playback.result import replay

# figures and the HTML review draw for seconds: the full suite, not the quick subset
pytestmark = pytest.mark.slow

#: A log name with what mathtext and HTML would read as markup.
LOG_NAME = "circle $x^2$ <b>&amp; log.csv"
STRATEGIES = ("fused-ekf", "paper-switching")


@pytest.fixture(scope="module")
def result():
    log = make_circle_log(seed=0, duration_s=60, rate_hz=50, path=LOG_NAME)
    return replay(
        log, STRATEGIES, deny=[(30, 10)], sweep=(5, 10), sweep_starts=5, sweep_window=(20, 40)
    )


# ------------------------------------------------------------------------------ the helper
@pytest.mark.parametrize("banked", [True, False])
def test_circle_sensors_are_the_motion_seen_from_the_body(banked):
    """Specific force R^T (a - g) and rate R^T R' of the closed-form circle, against finite
    differences of its position and attitude (ENU world, FLU body, quadnav ZYX)."""
    dt = 1e-4
    t = np.arange(0.0, 3.0, dt)
    tr = circle_truth(t, radius_m=20.0, speed_mps=5.0, banked=banked)
    R = tr["R"]
    acc = (tr["pos"][2:] - 2 * tr["pos"][1:-1] + tr["pos"][:-2]) / dt**2
    f = np.einsum("nji,nj->ni", R[1:-1], acc - [0.0, 0.0, -GRAVITY_MPS2])
    assert np.allclose(f, tr["f_body"][1:-1], atol=1e-4)
    W = np.einsum("nji,njk->nik", R[1:-1], (R[2:] - R[:-2]) / (2 * dt))  # R^T R' = [w]x
    w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    assert np.allclose(w, tr["omega_body"][1:-1], atol=1e-6)
    assert np.allclose(tr["vel"], np.gradient(tr["pos"], dt, axis=0), atol=1e-4)
    # The nose along the velocity: yaw is the velocity's heading from east.
    heading = np.arctan2(tr["vel"][:, 1], tr["vel"][:, 0])
    assert np.allclose(np.cos(tr["euler"][:, 2] - heading), 1.0)
    if banked:  # a quadrotor's specific force is along its thrust
        assert np.allclose(f[:, :2], 0.0, atol=1e-4)
        assert tr["euler"][0, 0] < 0.0  # left turn: left side down (FLU roll negative)
    else:
        assert np.allclose(tr["omega_body"], [0.0, 0.0, 0.25])
        assert np.allclose(tr["f_body"][:, 1], 5.0**2 / 20.0)  # centripetal, to the left


def test_fused_replay_of_the_circle_is_consistent(result):
    """With the log's true noise figures the fused filter's innovations are chi-square and
    its error at the end of the denial is inside its 3 sigma."""
    m = result.metrics()["strategies"]["fused-ekf"]
    nis = m["gnss_nis"]
    assert nis["fixes"] > 200
    assert 0.4 < nis["mean_nis_per_dof"] < 1.6, nis
    assert nis["inside_95_band"] > 0.85, nis
    assert m["denials"][0]["within_3sigma_h"]
    assert m["denials"][0]["horizontal_error_m"] < 5.0


# ------------------------------------------------------------------------------ figures
def test_robust_limits_clip_a_spike_and_nothing_else():
    rng = np.random.default_rng(1)
    v = rng.standard_normal(5000)
    lim = figures.robust_limits(v)
    assert not lim.low_clipped and not lim.high_clipped and lim.note() == ""
    assert lim.lo <= v.min() and lim.hi >= v.max()
    spiked = np.concatenate([v, [200.0, 300.0]])
    lim = figures.robust_limits(spiked)
    assert lim.high_clipped and not lim.low_clipped and lim.hi < 10.0
    assert "99.5" in lim.note()
    log = figures.robust_limits(10.0 ** rng.uniform(-1, 2, 1000), log=True)
    assert 0.05 < log.lo < 0.1 and 100.0 < log.hi < 200.0
    assert figures.robust_limits([np.nan]) is None


def test_plain_escapes_mathtext():
    assert figures.plain("a $x$ b") == r"a \$x\$ b"


def _denial_spans(ax) -> list:
    return [
        p for p in ax.patches if to_hex(p.get_facecolor(), keep_alpha=False) == figures.DENIED_COLOR
    ]


@pytest.mark.parametrize("make", ["overview_figure", "path_figure", "drift_figure", "imu_figure"])
def test_figures_are_readable(result, make):
    fig = getattr(figures, make)(result)
    assert fig is not None
    assert overlapping_texts(fig) == []
    assert unlabelled_axes(fig) == []
    title = fig._suptitle.get_text()
    assert r"\$x^2\$" in title  # the log's name, never mathtext
    labels = " ".join(legend_labels(fig))
    for s in STRATEGIES if make != "imu_figure" else ():
        assert s in labels, (s, labels)


def test_overview_panels_share_time_and_shade_the_denial(result):
    fig = figures.overview_figure(result)
    axes = fig.axes
    assert len(axes) == 3
    for ax in axes:
        assert ax.get_shared_x_axes().joined(ax, axes[0])
        spans = _denial_spans(ax)
        assert len(spans) == 1
        x = spans[0].get_x()
        assert math.isclose(x, 30.0) and math.isclose(spans[0].get_width(), 10.0)
    assert axes[0].get_yscale() == "log"  # 3 sigma of the denial and errors of centimetres
    assert "GNSS denied (replay)" in legend_labels(fig)
    # The NIS band: chi-square 95 % of 6 dof over 6, around 1.
    assert any("band" in lab for lab in legend_labels(fig))


def test_overview_style_key_is_neutral_and_colour_key_is_the_lines(result):
    """The key to the line styles ("solid: the error, dashed: its 3 sigma") is black, a colour
    no line has (and no spare strategy colour is grey or black); each strategy's entry has its
    lines' colour, width and style exactly, and its dashed 3 sigma the same colour."""
    from matplotlib.colors import to_rgb

    fig = figures.overview_figure(result)
    assert not {"#7f7f7f", "#000000"} & {to_hex(c) for c in figures.SPARE_COLORS}
    for ax in fig.axes[:2]:
        leg = ax.get_legend()
        entries = dict(
            zip([t.get_text() for t in leg.get_texts()], leg.legend_handles, strict=True)
        )
        lines = ax.get_lines()
        colours = {to_hex(ln.get_color()) for ln in lines}
        for name in STRATEGIES:
            (solid,) = [ln for ln in lines if ln.get_label() == name]
            h = entries[name]
            assert to_hex(h.get_color()) == to_hex(solid.get_color())
            assert (h.get_linestyle(), h.get_linewidth()) == ("-", solid.get_linewidth())
            dashed = [ln for ln in lines if ln.get_linestyle() == "--"
                      and to_hex(ln.get_color()) == to_hex(solid.get_color())]  # fmt: skip
            assert len(dashed) == 1
        keys = {t: h for t, h in entries.items() if t.startswith(("solid:", "dashed:"))}
        assert len(keys) == 2
        for h in keys.values():
            r, g, b = to_rgb(h.get_color())
            assert r == g == b  # neutral
            assert to_hex(h.get_color()) not in colours


def test_nis_band_is_opaque_in_front_of_the_denial(result):
    """Translucent, the chi-square band's grey and the denial's red mixed into a third colour
    inside the denial."""
    from matplotlib.collections import PolyCollection

    ax = figures.overview_figure(result).axes[2]
    (band,) = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert np.all(band.get_facecolor()[:, 3] == 1.0)
    assert band.get_zorder() > max(p.get_zorder() for p in _denial_spans(ax))


def test_write_figures_writes_pngs_that_load(result, tmp_path):
    import matplotlib as mpl
    from PIL import Image

    with mpl.rc_context({"text.usetex": True}):  # a user's TeX setting is not ours
        paths = figures.write_figures(result, tmp_path)
    assert [p.name for p in paths] == ["replay.png", "path.png", "drift.png", "imu.png"]
    for p in paths:
        img = np.asarray(Image.open(p).convert("L"), dtype=float)
        assert img.shape[0] > 400 and img.shape[1] > 600
        assert img.std() > 10.0  # not blank
    no_sweep = replace(result, sweep=None)
    assert figures.drift_figure(no_sweep) is None
    names = [p.name for p in figures.write_figures(no_sweep, tmp_path / "b")]
    assert names == ["replay.png", "path.png", "imu.png"]


def test_vibration_spectrum_finds_the_white_noise(result):
    """The accelerometer's white noise of 0.05 m/s^2 per sample at 50 Hz has a one-sided
    amplitude density of 0.05 sqrt(2 / 50) = 0.01 m/s^2/sqrt(Hz)."""
    f, asd, secs, _ = figures.vibration_spectrum(result)
    assert f[-1] == pytest.approx(25.0)
    assert secs > 50.0
    assert np.median(asd[5:], axis=0) == pytest.approx([0.01] * 3, rel=0.15)


# ------------------------------------------------------------------------------ the page
class _Checker(HTMLParser):
    """Every non-void element closed in order; the ids seen."""

    VOID = {"meta", "br", "hr", "img", "input", "link", "area", "base", "col", "source"}

    def __init__(self):
        super().__init__()
        self.stack, self.ids, self.errors = [], set(), []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:]} ")
        else:
            self.stack.pop()


def test_report_names_strategies_and_denial_and_parses(result, tmp_path):
    pytest.importorskip("plotly")
    from quadnav.playback import report

    page = report.write_report(result, tmp_path / "report.html")
    assert page is not None and page.exists()
    text = page.read_text(encoding="utf-8")
    for s in STRATEGIES:
        assert s in text
    assert "30+10 s" in text and "30 s for 10 s" in text  # the denial, in the summary
    assert "GNSS denied (replay)" in text
    assert "not synthetic" in text
    assert "accel_noise_density" in text and "rest" in text  # noise figures and sources
    assert LOG_NAME not in text and html.escape(LOG_NAME) in text
    checker = _Checker()
    checker.feed(text)
    checker.close()
    assert checker.errors == [] and checker.stack == [], (checker.errors, checker.stack)
    assert {report.TIMELINE_DIV, report.PATH_DIV, report.DRIFT_DIV, "qn-errors"} <= checker.ids
    assert "plotly.js v" not in text  # loaded from the plotly.min.js beside the page
    assert (tmp_path / "plotly.min.js").is_file()
    assert report.report_html(result).count("plotly.js v") == 1  # the string stands alone


def test_timeline_has_a_legend_per_panel_and_linked_time(result):
    pytest.importorskip("plotly")
    from quadnav.playback import report

    fig = report.timeline_figure(result)
    legends = {t.legend or "legend" for t in fig.data}
    assert len(legends) == len(report.PANELS)
    n = len(report.PANELS)
    xs = [fig.layout[f"xaxis{i if i > 1 else ''}"] for i in range(1, n + 1)]
    assert all(x.matches == f"x{n}" for x in xs[:-1])  # every panel zooms with the last
    assert fig.layout.hovermode == "x unified"
    rects = [s for s in fig.layout.shapes if s.type == "rect"]
    assert len(rects) == len(report.PANELS)  # the one denial in every panel
    assert all(s.x0 == 30.0 and s.x1 == 40.0 for s in rects)


def test_report_clips_a_crash_spike_and_says_so(result):
    pytest.importorskip("plotly")
    from quadnav.playback import report

    imu = result.log.primary_imu
    acc = imu.accel_body_mps2.copy()
    acc[-5:] = 150.0  # a crash at the end of the log
    log = replace(result.log, imu=(replace(imu, accel_body_mps2=acc),))
    fig = report.timeline_figure(replace(result, log=log))
    ax = fig.get_subplot(len(report.PANELS) - 1, 1).yaxis
    assert ax.range[1] < 20.0
    assert "clipped" in ax.title.text


def test_no_plotly_no_report(result, tmp_path, monkeypatch):
    from quadnav.playback import report

    monkeypatch.setattr(report, "report_available", lambda: False)
    assert report.write_report(result, tmp_path / "r.html") is None
    assert not (tmp_path / "r.html").exists()


@pytest.mark.slow
def test_report_renders_in_headless_chromium(result, tmp_path):
    """The page in the distribution's Chromium (the helpers of tests/test_report.py): no
    JavaScript error, every figure drawn with its legends, a screenshot with ink on it."""
    browser = pytest.importorskip("test_report")  # skips itself without Plotly
    if browser.chromium() is None:
        pytest.skip("no Chromium on the PATH (apt-get install chromium)")
    from PIL import Image

    from quadnav.playback import report

    page = report.write_report(result, tmp_path / "report.html")
    url = page.resolve().as_uri()
    proc = browser.run_chromium(url, tmp_path / "profile", "--dump-dom")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert browser.js_errors(proc.stderr) == []
    dom = proc.stdout
    assert re.search(r'<div id="qn-errors"></div>', dom), dom[:2000]
    for div in (report.TIMELINE_DIV, report.PATH_DIV, report.DRIFT_DIV):
        assert re.search(rf'<div id="{div}" class="[^"]*js-plotly-plot', dom), div
    # Each panel's own legend: class "legendtext", "legend2text", ...
    found = re.findall(r'class="legend(\d*)text"[^>]*data-unformatted="([^"]*)"', dom)
    legend = {name for _, name in found}
    assert len({n for n, _ in found}) >= len(report.PANELS)
    for name in ("fused-ekf", "paper-switching", "GNSS denied (replay)", "x forward"):
        assert name in legend, (name, legend)
    shot = tmp_path / "report.png"
    proc = browser.run_chromium(
        url, tmp_path / "profile2", f"--screenshot={shot}", "--window-size=1400,3000"
    )
    assert proc.returncode == 0 and shot.exists(), proc.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("L"), dtype=np.float64)
    assert img.shape == (3000, 1400)
    assert img.std() > 10.0 and (img < 128).mean() > 0.005


def test_a_track_is_broken_at_its_re_acquisition_jump():
    """path.png joined the end of a denial (its X) to the re-acquired track by a line, as if
    the estimate travelled back (second walkthrough): the line breaks there, and only there."""
    t = np.arange(0.0, 30.0, 0.02)
    xy = np.column_stack([t, np.zeros_like(t)])
    xy[t >= 20.0, 1] = 0.0
    xy[(t >= 10.0) & (t < 20.0), 1] = 0.3 * (t[(t >= 10.0) & (t < 20.0)] - 10.0)  # drift
    out = figures.broken_at_reacquisition(t, xy, ((10.0, 10.0),))
    assert len(out) == len(xy) + 1
    k = int(np.flatnonzero(np.isnan(out[:, 0]))[0])
    assert out[k - 1, 1] > 2.5 and out[k + 1, 1] == 0.0  # the drifted end, then the track
    # no jump, no break; no denial, no break
    smooth = np.column_stack([t, np.sin(t)])
    assert len(figures.broken_at_reacquisition(t, smooth, ((10.0, 10.0),))) == len(t)
    assert len(figures.broken_at_reacquisition(t, xy, ())) == len(t)


def test_path_figure_draws_no_re_acquisition_jump(result):
    """No drawn step of a strategy's line in path.png is longer than its largest step away
    from a denial's end."""
    fig = figures.path_figure(result)
    ax = fig.axes[0]
    for name in result.tracks:
        line = next(ln for ln in ax.get_lines() if ln.get_label() == name)
        xy = np.asarray(line.get_xydata(), dtype=float)
        step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        tr = result.tracks[name].pos[:, :2]
        raw = np.linalg.norm(np.diff(tr, axis=0), axis=1)
        assert np.nanmax(step) <= figures.JUMP_FACTOR * np.nanpercentile(raw, 99) + 1e-9


def test_review_path_panel_draws_no_re_acquisition_jump(result):
    """The review's path panel breaks each strategy's line at the jump back after a denial,
    as path.png does (the circle's own jump is small: the track is made to drift 30 m east
    during its denial and jump back at its end); the hover text stays aligned."""
    import dataclasses

    pytest.importorskip("plotly")
    from quadnav.playback import report as replay_report

    name = next(iter(result.tracks))
    tr = result.tracks[name]
    ((start, duration),) = result.options.deny
    pos = np.array(tr.pos, dtype=float)
    inside = (result.time_s >= start) & (result.time_s < start + duration)
    pos[inside, 0] += 30.0 * (result.time_s[inside] - start) / duration
    drifted = dataclasses.replace(result, tracks={name: dataclasses.replace(tr, pos=pos)})
    fig = replay_report.path_figure(drifted)
    trace = next(t for t in fig.data if t.name == name)
    x, y = np.asarray(trace.x, dtype=float), np.asarray(trace.y, dtype=float)
    assert len(trace.text) == len(x) and np.isnan(x).sum() == 1
    assert np.nanmax(np.hypot(np.diff(x), np.diff(y))) < 10.0  # the 30 m jump is not drawn
