"""The HTML flight review: its figures, the command that writes it, and a real browser opening it.

The browser test starts the distribution's headless Chromium (``chromium`` or
``chromium-browser`` on the PATH) on the written file through ``file://``, with no server and no
network, dumps the DOM after a virtual-time budget and takes a screenshot. It skips, saying so,
where no Chromium is installed; ``.ci/run`` installs it.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import quadnav

pytest.importorskip("plotly", reason="the report needs Plotly: pip install 'quadnav[report]'")

from quadnav.analysis import report  # noqa: E402

#: The urban route, cut short once it has passed the street canyon and the first bridge.
URBAN_SHORT = {"physics.duration_s": 75.0}
FIG9_SHORT = {"physics.duration_s": 40.0, "gps.denial.start_s": 25.0, "gps.denial.duration_s": 4.0}


@pytest.fixture(scope="module")
def urban():
    return quadnav.simulate(quadnav.load_scenario("urban-delivery", URBAN_SHORT))


@pytest.fixture(scope="module")
def fig9():
    return quadnav.simulate(quadnav.load_scenario("fig9-multimode", FIG9_SHORT))


def _legend_names(fig) -> set[str]:
    names = {t.name for t in fig.data if t.showlegend is not False and t.name}
    names |= {s.name for s in fig.layout.shapes if s.showlegend}
    return names


@pytest.mark.slow
def test_timeline_draws_a_gnss_threat_and_its_flag_along_the_bottom(fig9):
    """The spoofer's window and the fused EKF's flag as ribbons at the bottom of every panel, in
    the legend and in the page's one-line summary; a run with neither (fig9) has no such entry."""
    over = {"physics.duration_s": 50.0, "estimator.strategy": "fused-ekf"}
    res = quadnav.simulate(quadnav.load_scenario("threat-spoofing", over))
    fig = report.timeline_figure(res)
    names = _legend_names(fig)
    for key in ("threat", "flagged"):
        assert any(n.startswith(report.GNSS_BANDS[key][0]) for n in names), key
        ribbons = [s for s in fig.layout.shapes if s.legendgroup == key and s.x1 > s.x0]
        assert len(ribbons) >= len(report.TIMELINE_PANELS)
        assert all(s.y1 <= 2 * report.RIBBON_HEIGHT + 1e-12 for s in ribbons)
    assert "GNSS threat acting: 40.0-50.0 s" in report.report_html(res)
    plain = _legend_names(report.timeline_figure(fig9))
    assert not any(n.startswith(report.GNSS_BANDS["threat"][0]) for n in plain)


def test_path_figure_draws_each_obstacle_in_3d_top_and_side(urban):
    fig = report.path_figure(urban)
    n_obstacles = len(urban.scenario.world.buildings) + len(urban.scenario.world.bridges)
    assert n_obstacles == 4
    assert sum(t.type == "mesh3d" for t in fig.data) == n_obstacles
    filled = [t for t in fig.data if t.type == "scatter" and t.fill == "toself"]
    assert len(filled) == 2 * n_obstacles  # top and side view
    assert {"buildings", "bridges"} <= _legend_names(fig)
    assert fig.layout.scene.aspectmode == "data"
    assert fig.layout.scene.zaxis.title.text == "z up [m]"


def test_timeline_has_a_legend_entry_per_band_and_shared_time_axis(fig9):
    fig = report.timeline_figure(fig9)
    names = _legend_names(fig)
    for key in ("outage", "accel", "failsafe"):
        assert any(n.startswith(report.BANDS[key][0]) for n in names), key
    # The fig9 denial is an outage and a spell of accelerometer mode, no failsafe.
    shapes = [s for s in fig.layout.shapes if s.type == "rect" and s.x1 > s.x0]
    assert {s.legendgroup for s in shapes} == {"outage", "accel"}
    axes = [a for a in fig.layout if a.startswith("xaxis")]
    assert len(axes) == len(report.TIMELINE_PANELS)
    free = [a for a in axes if fig.layout[a].matches is None]
    assert len(free) == 1  # the bottom one; every other time axis follows it
    assert all(fig.layout[a].matches == free[0].replace("axis", "") for a in axes if a != free[0])
    assert fig.layout[free[0]].title.text == "time [s]"
    # Each band on each panel, referenced to that panel's own axes.
    outage = [s for s in fig.layout.shapes if s.legendgroup == "outage"]
    assert sorted(s.yref for s in outage) == sorted(
        f"{report._axis_refs(fig, r)[1]} domain" for r in range(1, len(axes) + 1)
    )
    assert any(t.name and t.name.startswith("95 % \u03c7\u00b2") for t in fig.data)
    events = [t for t in fig.data if t.name and t.name.startswith("event: ")]
    assert [t.name for t in events] == ["event: mode_switch"] and len(events[0].x) == 2


def test_report_is_one_self_contained_page(fig9, tmp_path):
    path = report.write_report(fig9, tmp_path / "report.html")
    text = path.read_text(encoding="utf-8")
    assert "<script src=" not in text.replace('<script src="data:', "")  # no CDN, no file
    assert len(text) > 3_000_000  # plotly.js is inside
    assert f'id="{report.PATH_DIV}"' in text and f'id="{report.TIMELINE_DIV}"' in text
    assert "[gps.denial]" in text  # the scenario as run


@pytest.mark.slow
def test_run_writes_report_and_reproduce_style_index(tmp_path, capsys):
    from quadnav.cli.main import main

    f = tmp_path / "short.toml"
    f.write_text('name = "short"\n[physics]\nduration_s = 20.0\n')
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out)]) == 0
    assert (out / "report.html").stat().st_size > 3_000_000
    assert "report.html" in capsys.readouterr().out
    assert main(["run", str(f), "--out", str(tmp_path / "bare"), "--no-report"]) == 0
    assert not (tmp_path / "bare" / "report.html").exists()


def test_missing_plotly_is_one_line_and_the_rest_is_written(tmp_path, capsys, monkeypatch):
    from quadnav.cli.main import main

    def unavailable(*args, **kwargs):
        raise report.ReportUnavailable("report.html needs Plotly")

    monkeypatch.setattr(report, "write_report", unavailable)
    f = tmp_path / "short.toml"
    f.write_text('name = "short"\n[physics]\nduration_s = 20.0\n')
    assert main(["run", str(f), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'quadnav[report]'" in err[0]
    assert (tmp_path / "o" / "metrics.json").exists()


# ------------------------------------------------------------------------------ in a browser
def chromium() -> str | None:
    """The distribution's Chromium, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    return None


def run_chromium(url: str, profile: Path, *extra: str, timeout_s: float = 120.0):
    """Headless Chromium on ``url``; returns the finished process (stdout: the DOM dump)."""
    exe = chromium()
    args = [
        exe,
        "--headless",
        "--no-sandbox",  # CI runs as root
        "--disable-gpu",
        "--enable-unsafe-swiftshader",  # WebGL (the 3-D scene) in software
        "--no-first-run",
        "--disable-extensions",
        "--hide-scrollbars",
        f"--user-data-dir={profile}",
        "--enable-logging=stderr",
        "--v=0",
        "--virtual-time-budget=20000",
        *extra,
        url,
    ]
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout_s)


def js_errors(stderr: str) -> list[str]:
    """Uncaught exceptions Chromium logged for the page (``console.error`` calls are caught by
    the page itself, in ``#qn-errors``)."""
    return [line for line in stderr.splitlines() if "CONSOLE" in line and "Uncaught" in line]


@pytest.mark.slow
@pytest.mark.skipif(chromium() is None, reason="no Chromium on the PATH (apt-get install chromium)")
def test_report_renders_in_headless_chromium(urban, tmp_path):
    from PIL import Image

    page = report.write_report(urban, tmp_path / "report.html")
    url = page.resolve().as_uri()
    proc = run_chromium(url, tmp_path / "profile", "--dump-dom")
    assert proc.returncode == 0, proc.stderr[-2000:]
    dom = proc.stdout
    assert js_errors(proc.stderr) == [], js_errors(proc.stderr)
    # The page's own trap (window.onerror) wrote nothing.
    assert re.search(r'<div id="qn-errors"></div>', dom), dom[:2000]
    # Both figures rendered: Plotly adds its containers and a legend with each entry.
    for div in (report.PATH_DIV, report.TIMELINE_DIV):
        m = re.search(rf'<div id="{div}" class="[^"]*js-plotly-plot', dom)
        assert m, f"{div} not rendered by Plotly"
    assert 'class="gl-container"' in dom  # the 3-D scene
    legend = set(re.findall(r'class="legendtext"[^>]*data-unformatted="([^"]*)"', dom))
    for key in ("outage", "accel", "failsafe"):
        assert any(t.startswith(report.BANDS[key][0]) for t in legend), (key, legend)
    for name in ("buildings", "bridges", "desired", "horizontal tracking error", "motor 1"):
        assert name in legend, (name, legend)
    assert len(re.findall(r'class="trace scatter', dom)) >= 20
    assert len(re.findall(r'class="subplot x', dom)) >= 2 + len(report.TIMELINE_PANELS)

    shot = tmp_path / "report.png"
    proc = run_chromium(
        url, tmp_path / "profile2", f"--screenshot={shot}", "--window-size=1400,2400"
    )
    assert proc.returncode == 0 and shot.exists(), proc.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("L"), dtype=np.float64)
    assert img.shape == (2400, 1400)
    assert img.std() > 10.0  # not blank
    assert (img < 128).mean() > 0.005  # some ink: lines, text


@pytest.mark.slow
@pytest.mark.skipif(chromium() is None, reason="no Chromium on the PATH (apt-get install chromium)")
def test_campaign_page_renders_in_headless_chromium(tmp_path):
    from figure_checks import fake_campaign

    from quadnav.campaigns.html import write_campaign_html
    from quadnav.campaigns.report import _markdown, summarize

    res = fake_campaign([np.nan, np.nan, np.nan, 4.0, 2.0, 3.0])
    md = _markdown(res, summarize(res), 5.0)
    page = write_campaign_html(res, md, tmp_path / "report.html", "max_deviation_denial_m")
    proc = run_chromium(page.resolve().as_uri(), tmp_path / "profile", "--dump-dom")
    assert proc.returncode == 0 and js_errors(proc.stderr) == [], proc.stderr[-2000:]
    dom = proc.stdout
    assert re.search(r'<div id="qn-errors"></div>', dom)
    assert re.search(r'<div id="qn-campaign" class="[^"]*js-plotly-plot', dom)
    legend = set(re.findall(r'class="legendtext"[^>]*data-unformatted="([^"]*)"', dom))
    assert "all (median)" in legend, legend
    assert "GPS outage duration [s]" in dom


@pytest.mark.slow
def test_compare_writes_a_page_with_every_run(tmp_path, capsys):
    from quadnav.cli.main import main

    f = tmp_path / "short.toml"
    f.write_text(
        'name = "short"\n[physics]\nduration_s = 30.0\n[gps.denial]\nstart_s = 22.0\n'
        "duration_s = 3.0\n"
    )
    out = tmp_path / "cmp"
    argv = ["compare", str(f), "--seeds", "2", "--strategies", "paper-switching", "--out", str(out)]
    assert main(argv) == 0
    assert "compare.html" in capsys.readouterr().out
    page = out / "compare.html"
    text = page.read_text(encoding="utf-8")
    assert "paper-switching, seed 0" in text and "paper-switching, seed 1" in text
    if chromium() is None:
        pytest.skip("no Chromium on the PATH (apt-get install chromium): page not opened")
    proc = run_chromium(page.resolve().as_uri(), tmp_path / "profile", "--dump-dom")
    assert proc.returncode == 0 and js_errors(proc.stderr) == [], proc.stderr[-2000:]
    dom = proc.stdout
    assert re.search(r'<div id="qn-errors"></div>', dom)
    legend = set(re.findall(r'class="legendtext"[^>]*data-unformatted="([^"]*)"', dom))
    assert {"paper-switching, seed 0", "paper-switching, seed 1"} <= legend, legend
    assert any(t.startswith("GPS outage") for t in legend), legend
