"""The HTML flight review: its figures, the command that writes it, and a real browser opening it.

The browser test starts the distribution's headless Chromium (``chromium`` or
``chromium-browser`` on the PATH) on the written file through ``file://``, with no server and no
network, dumps the DOM after a virtual-time budget and takes a screenshot. It skips, saying so,
where no Chromium is installed; ``.ci/run`` installs it.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import quadnav

pytest.importorskip("plotly", reason="the report needs Plotly: pip install 'quadnav[report]'")

from quadnav.analysis import findings, report, timeline, webpage  # noqa: E402
from quadnav.sim.results import Event  # noqa: E402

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
        assert len(ribbons) >= len(timeline.GNSS_PANELS)
        assert all(s.y1 <= 2 * report.RIBBON_HEIGHT + 1e-12 for s in ribbons)
    rows = {f.label: f for f in findings.findings(res)}
    threat = rows["GNSS threat acting (scenario's [faults])"]
    assert threat.spells == ((40.0, 50.0, 1),) and threat.total_s == pytest.approx(10.0)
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


def test_path_3d_view_reads_level_and_to_scale(urban):
    """The 3-D axes: z's title a level label (Plotly turned the axis title a quarter, read as
    "[m] dn z") inside the box (outside its ranges Plotly hides it); the box to scale, seen
    orthographically; the z range padded, so the ground's tick is off the corner where the y
    ticks end."""
    scene = report.path_figure(urban).layout.scene
    assert not scene.zaxis.title.text
    (label,) = scene.annotations
    assert label.text == report.Z_TITLE == "z up [m]" and label.showarrow is False
    for a in "xyz":
        lo, hi = scene[f"{a}axis"].range
        assert lo < label[a] < hi
    spans = [scene[f"{a}axis"].range[1] - scene[f"{a}axis"].range[0] for a in "xyz"]
    ratio = [scene.aspectratio[a] for a in "xyz"]
    assert scene.aspectmode == "manual"
    assert ratio[0] / ratio[1] == pytest.approx(spans[0] / spans[1])  # to scale
    assert ratio[2] / ratio[0] == pytest.approx(spans[2] / spans[0])
    assert scene.camera.projection.type == "orthographic"
    z_lo, z_hi = scene.zaxis.range
    assert z_lo < -0.05 * (z_hi - z_lo) < 0.0 <= min(urban.state[:, 2])  # ground above the floor


def test_path_views_have_room_and_truth_is_drawn_over_the_estimate(fig9):
    """The 3-D view across the figure, the top and side views side by side under it, each
    near half the width; in every view the truth drawn after (over) the translucent estimate,
    so that it shows where the two coincide (fig10-no-ukf: the raw measurement hid it), and
    the set-point last, dashed. Without the estimator, the legend says what the line is."""
    import dataclasses

    fig = report.path_figure(fig9)
    lay = fig.layout
    assert list(lay.scene.domain.x) == [0.0, 1.0]
    assert lay.scene.domain.y[0] > lay.yaxis.domain[1] == lay.yaxis2.domain[1]
    for ax in (lay.xaxis, lay.xaxis2):
        assert ax.domain[1] - ax.domain[0] > 0.45
    assert lay.height >= 1000
    for view in ({"scene": "scene"}, {"xaxis": "x"}, {"xaxis": "x2"}):
        key, ref = next(iter(view.items()))
        order = [t.name for t in fig.data if getattr(t, key, None) == ref and t.meta is None]
        assert order.index("actual (truth)") > order.index("estimate")
        assert order.index("desired") > order.index("actual (truth)")
        est = next(t for t in fig.data if getattr(t, key, None) == ref and t.name == "estimate")
        assert est.opacity < 1
    ranked = sorted(
        (t.legendrank, t.name) for t in fig.data if t.type == "scatter3d" and t.legendrank
    )
    assert [name for _, name in ranked][:3] == ["desired", "actual (truth)", "estimate"]
    off = fig9.scenario.with_overrides({"estimator.enabled": False})
    names = {t.name for t in report.path_figure(dataclasses.replace(fig9, scenario=off)).data}
    assert "estimate: the raw measurement (estimator off)" in names


def test_a_jump_in_the_reference_leaves_the_velocity_range_to_the_flight(fig9):
    """A reference that jumps (re-planned after a failsafe) has a slope of thousands of m/s
    there: it no longer sets the velocity panel's range (the flight's velocity was a flat line
    at its bottom), and the panel's title says the slope leaves the axis. The events' top row
    sits below the mode ribbon along the panel's top."""
    import dataclasses

    ref = fig9.reference.copy()
    ref[len(ref) // 2 :, 0] += 40.0  # 40 m in one log step
    fig = report.timeline_figure(dataclasses.replace(fig9, reference=ref))
    keys = timeline.timeline_panels(fig9)
    vx = fig.get_subplot(1 + keys.index("vx"), 1).yaxis
    assert vx.range[1] < 5.0  # the vehicle's velocity, not the slope's 4,000 m/s
    titles = [a.text for a in fig.layout.annotations]
    assert "leaves the axis" in titles[keys.index("vx")]
    plain = report.timeline_figure(fig9)
    assert not any("leaves the axis" in a.text for a in plain.layout.annotations)
    kinds = {e.kind for e in fig9.events}
    events = plain.get_subplot(1 + keys.index("events"), 1).yaxis
    assert events.range[1] - (len(kinds) - 1) > report.RIBBON_HEIGHT * (events.range[1] + 0.6)


def test_spectrum_legends_sit_above_their_panels(fig9):
    """Each spectrum's legend a row above its panel, under the panel's title: inside the
    plot, it covered the f_z trace."""
    fig = timeline.imu_spectrum_figure(fig9)
    titles = sorted(a.x for a in fig.layout.annotations)
    for name, ax in (("legend", fig.layout.xaxis), ("legend2", fig.layout.xaxis2)):
        legend = fig.layout[name]
        assert legend.orientation == "h" and legend.y >= 1.0 and legend.yanchor == "bottom"
        assert ax.domain[0] <= legend.x < ax.domain[1]
    assert all(a.yshift >= 20 for a in fig.layout.annotations) and len(titles) == 2
    assert fig.layout.margin.t >= 70


def test_reproduce_index_links_every_file_a_reader_opens(tmp_path):
    """index.html links each report, each experiment's data, and the top-level files that are
    there (summary, figures, Table 2), not the missing ones nor plotly.min.js."""
    from quadnav.cli.report import READER_FILES, write_reproduce_index

    for name in ("fig7-gps", "fig8-denied-no-fallback"):
        (tmp_path / name).mkdir()
        for f in ("report.html", "metrics.json", "scenario.toml", "timeseries.parquet"):
            (tmp_path / name / f).touch()
    present = ["summary.json", "fig7.png", "table2.md", "table2.json", "table2.png"]
    for f in [*present, "notes.csv", webpage.PLOTLY_JS, ".quadnav-output.json"]:
        (tmp_path / f).touch()
    page = write_reproduce_index(
        tmp_path, {"fig7-gps": "Fig. 7", "fig8-denied-no-fallback": "Fig. 8"}, ["fig7.png"]
    )
    hrefs = re.findall(r"<a href='([^']*)'", page.read_text())
    for f in [*present, "notes.csv"]:
        assert hrefs.count(f) == 1, f
    for name in ("fig7-gps", "fig8-denied-no-fallback"):
        for f in ("report.html", "metrics.json", "scenario.toml", "timeseries.parquet"):
            assert f"{name}/{f}" in hrefs
    missing = set(READER_FILES) - set(present)
    assert missing and not missing & set(hrefs)  # fig8.png ... not written: not linked
    assert webpage.PLOTLY_JS not in hrefs and ".quadnav-output.json" not in hrefs
    assert "<img src='fig7.png'" in page.read_text()
    # reproduce --only table2: no experiment, the Table 2 files linked and its figure shown
    only = tmp_path / "only-table2"
    only.mkdir()
    for f in ("table2.md", "table2.json", "table2.png"):
        (only / f).touch()
    page = write_reproduce_index(only, {}, ["table2.png"])
    hrefs = re.findall(r"<a href='([^']*)'", page.read_text())
    assert sorted(hrefs) == ["table2.json", "table2.md", "table2.png"]
    assert "<img src='table2.png'" in page.read_text()


def test_timeline_has_a_legend_entry_per_band_and_shared_time_axis(fig9):
    fig = report.timeline_figure(fig9)
    names = _legend_names(fig)
    for key in ("outage", "accel", "failsafe"):
        assert any(n.startswith(report.BANDS[key][0]) for n in names), key
    # The fig9 denial is an outage and a spell of accelerometer mode, no failsafe.
    shapes = [s for s in fig.layout.shapes if s.type == "rect" and s.x1 > s.x0]
    assert {s.legendgroup for s in shapes} == {"outage", "accel"}
    axes = [a for a in fig.layout if a.startswith("xaxis")]
    assert len(axes) == len(timeline.timeline_panels(fig9))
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


@pytest.mark.slow  # three whole review pages: ~11 s of the quick subset
def test_report_loads_the_folders_one_plotly_js(fig9, tmp_path):
    """Pages of one folder share one plotly.min.js beside them, by a relative script src;
    reproduce's pages in sub-folders load the one in the folder above."""
    a = report.write_report(fig9, tmp_path / "report.html")
    b = report.write_report(fig9, tmp_path / "again.html", title="again")
    c = report.write_report(fig9, tmp_path / "fig9" / "report.html", plotly_dir=tmp_path)
    assert sorted(p.name for p in tmp_path.rglob("*.js")) == [webpage.PLOTLY_JS]
    js = (tmp_path / webpage.PLOTLY_JS).read_text(encoding="utf-8")
    assert js == webpage.plotly_js_text() and len(js) > 3_000_000
    for page, src in ((a, "plotly.min.js"), (b, "plotly.min.js"), (c, "../plotly.min.js")):
        text = page.read_text(encoding="utf-8")
        assert re.findall(r"<script src='([^']*)'", text) == [src]
        assert "plotly.js v" not in text and len(text) < 3_500_000  # plotly.js is not inside
        assert f'id="{report.PATH_DIV}"' in text and f'id="{report.TIMELINE_DIV}"' in text
        assert "[gps.denial]" in text  # the scenario as run
    with pytest.raises(ValueError, match="one above it"):
        report.write_report(fig9, tmp_path / "x.html", plotly_dir=tmp_path / "fig9")
    alone = report.report_html(fig9)  # the string API still stands alone
    assert "<script src=" not in alone and alone.count("plotly.js v") == 1


def test_the_page_writes_each_figures_dict_as_the_figure_would_be_written(fig9):
    """The page writes the figures' dicts without making Plotly figures of them (that
    validated every property: seconds of the review); the JSON is the validated figure's."""
    import json

    import plotly.io as pio

    from quadnav.analysis import panels

    specs = (timeline.timeline_spec(fig9), report.path_spec(fig9), timeline.imu_spectrum_spec(fig9))
    for spec in specs:
        fast = json.loads(pio.to_json(webpage.plotly_json(spec), validate=False))
        assert fast == json.loads(panels.figure_of(spec).to_json())
        assert fast["layout"]["template"]["layout"]  # the template itself, not its name
    div = webpage.figure_div(specs[0], "qn-x")
    assert 'id="qn-x"' in div and '"bdata"' in div  # typed arrays, as Plotly writes them


def test_findings_merge_intervals_and_count_them():
    """Occurrences less than MERGE_GAP_S apart are one spell; each row counts them all."""
    merged = findings.merge_intervals([(10.0, 11.0), (0.0, 1.0), (11.5, 12.0), (30.0, 30.0)])
    assert merged == [(0.0, 1.0, 1), (10.0, 12.0, 2), (30.0, 30.0, 1)]
    assert findings.merge_intervals([(0.0, 5.0), (1.0, 2.0)], gap_s=0.0) == [(0.0, 5.0, 2)]
    flagged = [(50.0 + 0.5 * i, 50.2 + 0.5 * i) for i in range(40)]  # 40 flags in 20 s
    events = [
        Event(3.0, "mode_switch", 1.0),
        *(Event(60.0 + 0.3 * i, "raim_alarm", 0.0) for i in range(5)),
        Event(90.0, "raim_alarm", 0.0),
        Event(70.0, "barometer_rejected", 4.2),
        Event(71.0, "barometer_resumed", 12.0),
        Event(95.0, "barometer_rejected", 3.0),  # never resumed: runs to the end
        Event(99.0, "collision", 2.0),
    ]
    spans = {"outage": [(20.0, 25.0), (26.0, 27.0)], "flagged": flagged, "failsafe": []}
    rows = findings.findings_from(events, spans, t_end=99.0, end_reason="collision")
    by = {f.label: f for f in rows}
    assert rows[0].label == "run ended early: collision with an obstacle"
    assert rows[0].severity == "bad" and rows[0].spells == ((99.0, 99.0, 1),)
    out = by["GNSS outage (fewer satellites than modes.min_satellites)"]
    assert out.count == 2 and out.spells == ((20.0, 27.0, 2),) and out.total_s == 6.0
    flag = by["fixes flagged by the filter's NIS test"]
    assert flag.count == 40 and len(flag.spells) == 1 and flag.spells[0][2] == 40
    assert flag.total_s == pytest.approx(40 * 0.2)
    raim = by["RAIM alarm"]
    assert raim.count == 6 and [s[2] for s in raim.spells] == [5, 1]
    baro = by["barometer samples rejected by the innovation gate"]
    assert baro.count == 2 and baro.spells == ((70.0, 71.0, 1), (95.0, 99.0, 1))
    assert not any("failsafe" in f.label for f in rows)  # an empty span list is no row
    assert not any("mode_switch" in f.label for f in rows)
    page = findings.findings_html(rows)
    assert page.count("<tr class=") == len(rows) and "id='qn-findings'" in page
    assert "Nothing went wrong" in findings.findings_html([])


def test_findings_of_a_flight_that_left_the_path():
    """fig8: the outage, and the vehicle more than 2 m from the path after it."""
    over = {"physics.duration_s": 100.0}
    res = quadnav.simulate(quadnav.load_scenario("fig8-denied-no-fallback", over))
    rows = findings.findings(res)
    assert rows[0].severity == "bad" and rows[0].label.startswith("more than 2 m from the path")
    assert any(f.label.startswith("GNSS outage") and f.count == 1 for f in rows)


def test_timeline_has_the_tracking_panels_and_one_legend_per_family(urban):
    keys = timeline.timeline_panels(urban)
    for key in ("x", "y", "z", "vx", "roll", "yaw", "p", "imu_xy", "sats", "nees", "nis"):
        assert key in keys
    fig = report.timeline_figure(urban)
    motors = [k for k in keys if k in ("m1", "m2", "m3", "m4")]
    assert len(motors) == 4  # one panel each, on [0, 1]
    for k in motors:
        ax = fig.get_subplot(1 + keys.index(k), 1).yaxis
        assert ax.range[0] < 0.0 and 1.0 < ax.range[1] < 1.2
    legends = {t.legend for t in fig.data}
    families = {timeline.PANELS[k][3] for k in keys}
    assert len(legends) == len(families)
    # The set-point, the estimate and the truth on each attitude panel; shown once per family.
    roll = fig.get_subplot(1 + keys.index("roll"), 1)
    on_roll = [t for t in fig.data if t.yaxis == roll.yaxis.plotly_name.replace("axis", "")]
    assert {t.name for t in on_roll} == {"set-point", "estimate", "truth"}
    shown = [t.name for t in fig.data if t.legend == on_roll[0].legend and t.showlegend]
    assert sorted(shown) == ["estimate", "set-point", "truth"]
    assert fig.layout.hovermode == "x unified" and fig.layout.xaxis.showspikes


def test_hdop_axis_stops_short_of_a_spike_and_says_so(urban):
    import dataclasses

    hdop = urban.hdop.copy()
    hdop[1000:1010] = 1579.0
    fig = report.timeline_figure(dataclasses.replace(urban, hdop=hdop))
    keys = timeline.timeline_panels(urban)
    right = [a for a in fig.layout if a.startswith("yaxis") and fig.layout[a].side == "right"]
    assert len(right) == 1
    ax = fig.layout[right[0]]
    assert ax.range[1] < 100.0 and "max 1,579" in ax.title.text
    assert "sats" in keys


def test_path_views_are_padded(fig9):
    fig = report.path_figure(fig9)
    x = fig9.state[:, 0]
    lo, hi = fig.layout.xaxis.range
    assert lo < x.min() and hi > x.max()  # the path is not on the frame
    cursor = [t for t in fig.data if t.meta == "qn-cursor"]
    assert len(cursor) == 3  # a marker in each view for the timeline's cursor
    # the views' titles clear of Plotly's mode bar (about 30 px at the top right); the lower
    # views' titles on their top edge
    titles = {a.text: a.y for a in fig.layout.annotations}
    assert fig.layout.margin.t >= 60 and titles["3-D path"] == 1.0
    top = fig.layout.yaxis.domain[1]
    assert titles["top view (x-y)"] == titles["side view (x-z)"] == top < 1.0


@pytest.mark.slow
def test_run_writes_report_and_reproduce_style_index(tmp_path, capsys):
    from quadnav.cli.main import main

    f = tmp_path / "short.toml"
    f.write_text('name = "short"\n[physics]\nduration_s = 20.0\n')
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out)]) == 0
    assert (out / "report.html").stat().st_size > 100_000
    assert (out / webpage.PLOTLY_JS).stat().st_size > 3_000_000
    assert "report.html, plotly.min.js" in capsys.readouterr().out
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
    """Two pages in sub-folders share the folder's plotly.min.js, as reproduce writes them;
    moved with their folder, they open from disk with no JavaScript error and every part
    drawn: the list of what went wrong, the path with its cursor marker, every timeline
    panel with its family's legend, the spectrum, and the cursor line."""
    import shutil as sh

    from PIL import Image

    first = tmp_path / "out"
    report.write_report(urban, first / "urban" / "report.html", plotly_dir=first)
    report.write_report(urban, first / "again" / "report.html", plotly_dir=first)
    moved = tmp_path / "elsewhere" / "copy"
    moved.parent.mkdir()
    sh.move(first, moved)
    assert sorted(p.name for p in moved.rglob("*.js")) == [webpage.PLOTLY_JS]
    page = moved / "urban" / "report.html"
    # As a hover at t = 40 s would: the cursor line shows, and the path's marker moves there.
    poke = (
        "window.addEventListener('load',function(){setTimeout(function(){qnCursorAt(40);"
        "setTimeout(function(){var p=document.getElementById('qn-path').data.filter("
        "function(d){return d.meta==='qn-cursor';});"
        "document.body.dataset.cursor=p.map(function(d){return d.x[0];}).join(',');},300);"
        "},500);});"
    )
    page.write_text(page.read_text().replace("</body>", f"<script>{poke}</script></body>"))
    url = page.resolve().as_uri()
    proc = run_chromium(url, tmp_path / "profile", "--dump-dom")
    assert proc.returncode == 0, proc.stderr[-2000:]
    dom = proc.stdout
    assert js_errors(proc.stderr) == [], js_errors(proc.stderr)
    # The page's own trap (window.onerror) wrote nothing.
    assert re.search(r'<div id="qn-errors"></div>', dom), dom[:2000]
    for div in (report.PATH_DIV, report.TIMELINE_DIV, report.SPECTRUM_DIV):
        m = re.search(rf'<div id="{div}" class="[^"]*js-plotly-plot', dom)
        assert m, f"{div} not rendered by Plotly"
    assert 'class="gl-container"' in dom  # the 3-D scene
    assert 'id="qn-findings"' in dom and "GNSS outage" in dom
    cursor = re.search(r'<div id="qn-cursor" style="([^"]*)"', dom)
    assert cursor and "display: block" in cursor.group(1), dom[-3000:]
    assert re.search(r"left: [1-9]\d*(\.\d+)?px", cursor.group(1))
    marker = re.search(r'data-cursor="([^"]*)"', dom)
    x40 = float(urban.state[np.searchsorted(urban.time, 40.0), 0])
    assert marker and [float(v) for v in marker.group(1).split(",")] == pytest.approx(
        [x40] * 3, abs=0.5
    )  # in each view, the marker is where the vehicle was at 40 s
    found = re.findall(r'class="legend(\d*)text"[^>]*data-unformatted="([^"]*)"', dom)
    legend = {name for _, name in found}
    keys = timeline.timeline_panels(urban)
    assert len({n for n, _ in found}) >= len({timeline.PANELS[k][3] for k in keys})
    for key in ("outage", "accel", "failsafe"):
        assert any(t.startswith(report.BANDS[key][0]) for t in legend), (key, legend)
    for name in ("buildings", "bridges", "desired", "horizontal tracking error", "motor 1",
                 "set-point", "reference's slope", "f_x (body)", "HDOP (right axis)"):  # fmt: skip
        assert name in legend, (name, legend)
    assert len(re.findall(r'class="subplot x', dom)) >= 3 + len(keys)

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


def test_compare_figure_has_a_row_per_run_with_its_own_outages():
    """The top row overlays every run, each strategy its own colour, dash and marker; below,
    one row per run with that run's own outage spans."""
    from quadnav.analysis.compare_report import RunTrace, compare_figure, run_label

    t = np.linspace(0.0, 30.0, 301)

    def run(strategy, seed, outage):
        bands = {"outage": [outage], "accel": [outage], "failsafe": []}
        return RunTrace(strategy, seed, t, 0.1 * t, 0.05 * t, bands, "completed", {})

    traces = [
        run("paper-switching", 0, (10.0, 12.0)),
        run("fused-ekf", 0, (11.0, 14.0)),
        run("paper-switching", 1, (20.0, 21.0)),
    ]
    fig = compare_figure(traces)
    rows = len(traces) + 1
    assert len([a for a in fig.layout if a.startswith("xaxis")]) == 2 * rows
    top = [tr for tr in fig.data if tr.xaxis == "x" or tr.xaxis == "x2"]
    assert len(top) == 2 * len(traces) and all(tr.mode == "lines+markers" for tr in top)
    style = {tr.name: (tr.line.color, tr.line.dash, tr.marker.symbol) for tr in top}
    assert style[run_label(traces[0])] != style[run_label(traces[1])]
    assert len({s[0] for s in style.values()}) == 2 and len({s[2] for s in style.values()}) == 2
    assert style[run_label(traces[0])][1] != style[run_label(traces[2])][1]  # seeds: dash
    for i, tr in enumerate(traces):
        sub = fig.get_subplot(i + 2, 1)
        xref = sub.xaxis.plotly_name.replace("axis", "")
        spans = [s for s in fig.layout.shapes if s.xref == xref and s.legendgroup == "outage"]
        assert [(s.x0, s.x1) for s in spans] == [tr.bands["outage"][0]]
    assert run_label(traces[2]) in [a.text.split(":")[0] for a in fig.layout.annotations]


# ------------------------------------------------- empty panels, log ticks, wraps, legends
def _panel_of(fig, keys, key):
    sub = fig.get_subplot(1 + keys.index(key), 1)
    return sub.xaxis.plotly_name.replace("axis", ""), sub.yaxis.plotly_name.replace("axis", "")


def _empty_notes(fig) -> dict[str, str]:
    """``{yref: text}`` of the notes written across empty panels."""
    return {
        a.yref.split()[0]: a.text
        for a in fig.layout.annotations
        if a.yref and a.yref.endswith(" domain")
    }


def test_log_ticks_are_written_in_full():
    """No bare "2" and "5" after 10 (Plotly's own labels of 20 and 50): 1-2-5 in full over a
    short span, decades only over a long one."""
    from quadnav.analysis.panels import log_ticks

    short = log_ticks(0.1, 50.0, full_decades=3.0)
    labels = dict(zip(short["tickvals"], short["ticktext"], strict=True))
    assert labels[20.0] == "20" and labels[50.0] == "50" and labels[0.2] == "0.2"
    assert labels[1000.0] == "1,000"
    long = log_ticks(1e-3, 1e3)
    assert all(math.isclose(math.log10(v), round(math.log10(v))) for v in long["tickvals"])
    assert "10<sup>\u22124</sup>" in long["ticktext"]


def test_consistency_panels_of_a_run_without_a_filter_say_so(fig9):
    """Estimator off: the NEES and NIS panels say why they are empty, with no ticks (no log
    axis of 1 to 10 with stray "5" and "2" labels) and no chi-square lines; with the filter
    on, no such note and log ticks in full."""
    import dataclasses

    sc = fig9.scenario
    off = dataclasses.replace(
        fig9,
        scenario=dataclasses.replace(
            sc, estimator=dataclasses.replace(sc.estimator, enabled=False)
        ),
        nees=np.full_like(fig9.nees, np.nan),
        nis=np.full_like(fig9.nis, np.nan),
    )
    keys = timeline.timeline_panels(off)
    fig = report.timeline_figure(off)
    notes = _empty_notes(fig)
    for key in ("nees", "nis"):
        x, y = _panel_of(fig, keys, key)
        assert notes[y] == "no filter in this run: estimator.enabled = false"
        ax = fig.layout["yaxis" + y[1:]]
        assert ax.showticklabels is False and ax.type == "linear"
        assert not [t for t in fig.data if t.yaxis == y]  # not even the chi-square bounds
    assert len(notes) == 2  # the other panels have data
    on = report.timeline_figure(fig9)
    assert not _empty_notes(on)
    y = _panel_of(on, keys, "nees")[1]
    ax = on.layout["yaxis" + y[1:]]
    assert ax.type == "log" and ax.tickmode == "array" and "2" not in ax.ticktext[3:]


def test_spectrum_frequency_axis_reads_in_full(fig9):
    """The log frequency axes label 20 and 50 Hz as "20" and "50", not "2" and "5"."""
    fig = timeline.imu_spectrum_figure(fig9)
    for ax in (fig.layout.xaxis, fig.layout.xaxis2):
        labels = dict(zip(ax.tickvals, ax.ticktext, strict=True))
        assert ax.type == "log" and labels[20.0] == "20" and labels[10.0] == "10"


def test_every_angle_breaks_at_its_wraps(fig9):
    """A roll and a yaw turning through +-180 deg: NaN at each wrap, no line across the panel
    from +180 to -180."""
    import dataclasses

    state = fig9.state.copy()
    ramp = np.linspace(0.0, 6.0 * np.pi, state.shape[0])
    state[:, 3], state[:, 5] = ramp, -ramp  # roll and yaw, truth
    res = dataclasses.replace(fig9, state=state)
    keys = timeline.timeline_panels(res)
    fig = report.timeline_figure(res)
    for key in ("roll", "yaw"):
        y = _panel_of(fig, keys, key)[1]
        truth = next(t for t in fig.data if t.yaxis == y and t.name == "truth")
        v = np.asarray(truth.y, dtype=float)
        assert np.isnan(v).sum() >= 2 and np.nanmax(np.abs(v)) <= 180.0
        finite = np.isfinite(v[1:]) & np.isfinite(v[:-1])
        assert np.abs(np.diff(v)[finite]).max() < 180.0


def test_each_timeline_legend_lists_only_its_own_panel(urban):
    """A legend sits beside one panel and lists only what that panel draws (beside f_x, f_y
    it listed f_z, and beside motor 1 the other motors, drawn in panels further down); the
    bands' entries (shapes over every panel) aside."""
    keys = timeline.timeline_panels(urban)
    fig = report.timeline_figure(urban)
    top_of = {}
    for key in keys:
        y = _panel_of(fig, keys, key)[1]
        refs = {y} | ({f"y{int(y[1:] or 1) + 1}"} if key == "sats" else set())  # HDOP: right
        top_of[fig.layout["yaxis" + y[1:]].domain[1]] = {
            t.name for t in fig.data if t.yaxis in refs
        }
    for t in fig.data:
        if t.showlegend is not False and t.name:
            legend = fig.layout[t.legend or "legend"]
            assert t.name in top_of[legend.y], (t.name, t.legend)
    for key in ("imu_z", "m2"):
        y = _panel_of(fig, keys, key)[1]
        shown = {t.name for t in fig.data if t.yaxis == y and t.showlegend is not False}
        assert shown  # its lines in its own legend
    imu_xy = _panel_of(fig, keys, "imu_xy")[1]
    legend = next(t.legend for t in fig.data if t.yaxis == imu_xy)
    assert "f_z (body)" not in {t.name for t in fig.data if t.legend == legend and t.showlegend}


def test_a_reproduced_report_links_back_to_its_index(fig9, tmp_path):
    """write_run_report(..., index_href=...) (what reproduce passes): the page links back to
    the index above it; without it, no link."""
    from quadnav.cli.report import write_run_report

    page = write_run_report(fig9, tmp_path / "fig9" / "report.html", plotly_dir=tmp_path,
                            index_href="../index.html")  # fmt: skip
    assert "<a id='qn-index-link' href='../index.html'>" in page.read_text()
    plain = write_run_report(fig9, tmp_path / "plain" / "report.html", plotly_dir=tmp_path)
    assert "qn-index-link" not in plain.read_text()
    assert not (tmp_path / "fig9" / "plotly.min.js").exists()  # the one above the pages


# ------------------------------------------------------------------ the replay's review
@pytest.fixture(scope="module")
def replay_circle():
    """A replay of the synthetic circle (its yaw wraps every lap) with a 10 s denial."""
    from replay_helpers import make_circle_log

    from quadnav.playback.result import replay

    log = make_circle_log(seed=0, duration_s=60, rate_hz=50)
    return replay(log, ("fused-ekf", "paper-switching"), deny=[(30, 10)])


@pytest.mark.slow
def test_replay_bias_sigmas_are_lines_in_the_axis_colour(replay_circle):
    """Each axis's +-1 sigma as two dotted lines in that axis's colour (three translucent
    bands overlapped into one brown); no fill on the bias panels, no strategy dotted."""
    from quadnav.playback import report

    fig = report.timeline_figure(replay_circle)
    keys = [k for k, _, _ in report.PANELS]
    for key in ("accel_bias", "gyro_bias"):
        y = _panel_of(fig, keys, key)[1]
        on = [t for t in fig.data if t.yaxis == y]
        assert not [t for t in on if t.fill]
        sigma = [t for t in on if "\u00b11\u03c3" in t.name]
        assert sigma and all(t.line.dash == "dot" for t in sigma)
        lines = [t for t in on if t not in sigma]
        assert all(t.line.dash != "dot" for t in lines)
        colours = {t.line.color for t in sigma if t.visible is not False}
        assert colours == set(report.AXIS_COLORS)


@pytest.mark.slow
def test_replay_yaw_breaks_at_wraps_on_the_whole_circle(replay_circle):
    """The circle's yaw wraps each lap: NaN there (no line from +180 to -180), drawn on the
    whole circle so a wrap reads as one."""
    from quadnav.playback import report

    fig = report.timeline_figure(replay_circle)
    keys = [k for k, _, _ in report.PANELS]
    y = _panel_of(fig, keys, "yaw")[1]
    ax = fig.layout["yaxis" + y[1:]]
    assert list(ax.range) == [-185.0, 185.0] and "wraps" in ax.title.text
    for t in (t for t in fig.data if t.yaxis == y):
        v = np.asarray(t.y, dtype=float)
        ok = np.isfinite(v[1:]) & np.isfinite(v[:-1])
        assert np.isnan(v).any() and np.abs(np.diff(v)[ok]).max() < 180.0, t.name


@pytest.mark.slow
def test_replay_empty_panels_say_why(replay_circle):
    """Paper-switching alone: the NIS and gyro-bias panels are empty and say why, without
    ticks; the full replay has no such note."""
    import dataclasses

    from quadnav.playback import report

    keys = [k for k, _, _ in report.PANELS]
    assert not _empty_notes(report.timeline_figure(replay_circle))
    alone = dataclasses.replace(
        replay_circle, tracks={"paper-switching": replay_circle.tracks["paper-switching"]}
    )
    fig = report.timeline_figure(alone)
    notes = _empty_notes(fig)
    y = _panel_of(fig, keys, "nis")[1]
    assert "no fused strategy" in notes[y]
    assert fig.layout["yaxis" + y[1:]].showticklabels is False
    assert fig.layout["yaxis" + y[1:]].type == "linear"
    for key in keys:  # a note only where nothing is drawn
        yk = _panel_of(fig, keys, key)[1]
        drawn = any(np.isfinite(np.asarray(t.y, dtype=float)).any() for t in fig.data
                    if t.yaxis == yk)  # fmt: skip
        assert drawn != (yk in notes), key
