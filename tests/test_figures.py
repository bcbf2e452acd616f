"""The matplotlib figures, checked as a reader would: nothing overlaps at the default size, every
axis says what it shows and in what unit, each band has a legend entry and a colour no data line
uses, the 3-D view is to scale, and the world's obstacles are drawn."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest
from figure_checks import (
    all_axes,
    connectors_crossing_texts,
    crowded_3d_texts,
    data_under_legends,
    fake_campaign,
    legend_labels,
    lines_under_legends,
    lines_under_top_ribbons,
    overlapping_texts,
    stacked_3d_ticks,
    unlabelled_axes,
)
from matplotlib.collections import PolyCollection
from matplotlib.colors import to_hex, to_rgb
from matplotlib.patches import Rectangle

import quadnav
from quadnav.analysis.plots import (
    ACCEL_PATH_GID,
    RAIM_GID,
    plot_run,
    plot_side_top,
    plot_ukf_comparison,
)
from quadnav.analysis.style import (
    BANDS,
    GNSS_BANDS,
    GNSS_RIBBON_ALPHA,
    OUTAGE_COLOR,
    OUTAGE_GID,
    band_intervals,
    gnss_band_intervals,
    over_white,
)
from quadnav.campaigns.report import (
    _markdown,
    plot_escape_time,
    plot_metric_vs_parameter,
    summarize,
)
from quadnav.navigation.modes import MODE_ACCEL

#: Tolerance [pixels] of the overlap test (anti-aliased edges, 3-D label placement).
PAD_PX = 3.0


@pytest.fixture(scope="module")
def urban():
    return quadnav.simulate(quadnav.load_scenario("urban-delivery", {"physics.duration_s": 75.0}))


@pytest.fixture(scope="module")
def spoofed():
    """The shipped spoofer against the fused EKF, which flags it (docs/threats.md)."""
    over = {"physics.duration_s": 60.0, "estimator.strategy": "fused-ekf"}
    return quadnav.simulate(quadnav.load_scenario("threat-spoofing", over))


@pytest.fixture(scope="module")
def street(paper_results):
    """fig7's flight squeezed onto one street, 0.4 m wide: the sliver of a 3-D box that
    failsafe-px4's flight.png drew (70 m by 1 m by 10 m), with no room for y's ticks."""
    import dataclasses

    res = paper_results["fig7-gps"]
    squeeze = np.array([1.0, 0.02, 1.0] + [1.0] * 9)
    return dataclasses.replace(
        res,
        state=res.state * squeeze,
        estimate=res.estimate * squeeze,
        reference=res.reference * squeeze[:4],
    )


@pytest.fixture(scope="module")
def figures(paper_results, urban, spoofed, street):
    r = paper_results
    return {
        "fig7": plot_run(r["fig7-gps"], "Fig. 7 - GPS mode"),
        "fig8": plot_run(r["fig8-denied-no-fallback"], "Fig. 8 - GPS denied, no fallback"),
        "fig9": plot_side_top(r["fig9-multimode"], "Fig. 9 - multimode"),
        "fig10": plot_ukf_comparison(r["fig10-ukf"], r["fig10-no-ukf"], "Fig. 10 - UKF"),
        "urban": plot_run(urban),
        "spoofed": plot_run(spoofed),
        "street": plot_run(street, "one street"),
    }


NAMES = ("fig7", "fig8", "fig9", "fig10", "urban", "spoofed", "street")


@pytest.mark.slow  # draws each figure with a renderer: about 2 s apiece
@pytest.mark.parametrize("name", NAMES)
def test_no_text_overlaps_at_the_default_size(figures, name):
    assert overlapping_texts(figures[name], pad_px=PAD_PX) == []


@pytest.mark.slow  # draws each figure with a renderer
@pytest.mark.parametrize("name", NAMES)
def test_3d_edges_keep_their_labels_and_ticks_apart(figures, name):
    """fig8's "y north [m]" ran into "z up [m]" and its y tick "20" sat on z's "0" at the
    box's corner (issue 26); the street's sliver of a box overprinted all of them."""
    assert crowded_3d_texts(figures[name]) == []


@pytest.mark.parametrize("name", NAMES)
def test_3d_ticks_keep_off_the_corners(figures, name):
    from quadnav.analysis.plots import CORNER_FREE, MIN_BOX_SIDE

    ax = next(a for a in figures[name].axes if a.name == "3d")
    lims = (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())
    spans = np.array([hi - lo for lo, hi in lims])
    assert spans.min() >= MIN_BOX_SIDE * spans.max() * (1 - 1e-9)
    for axis, (lo, hi), span in zip((ax.xaxis, ax.yaxis, ax.zaxis), lims, spans, strict=True):
        ticks = axis.get_ticklocs()
        # two at least: Fig. 8's y north had one, no scale to read (second walkthrough)
        assert len(ticks) >= 2, (name, axis.axis_name, ticks)
        assert all(lo + CORNER_FREE * span <= t <= hi - CORNER_FREE * span for t in ticks), (
            name,
            axis.axis_name,
            ticks,
        )


@pytest.mark.slow  # draws each figure with a renderer
@pytest.mark.parametrize("name", NAMES)
def test_3d_ticks_are_each_edge_s_own_and_the_box_is_whole(figures, name):
    """Fig. 10's x edge, seen end-on, stacked its ticks on the z column (read as z values);
    Fig. 8's box was cut off at its panel's right edge (second walkthrough)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from quadnav.analysis.plots import _box_corners_px

    fig = figures[name]
    assert stacked_3d_ticks(fig) == []
    FigureCanvasAgg(fig).draw()
    ax = next(a for a in fig.axes if a.name == "3d")
    inside = ax.bbox.padded(1.0)
    for x, y in _box_corners_px(ax, fig.canvas.get_renderer()):
        assert inside.contains(x, y), (name, x, y, ax.bbox)


def test_legend_columns_spread_the_entries_evenly():
    from quadnav.analysis.plots import legend_columns

    assert legend_columns(5) == [5, 3, 2, 1]  # never 4: one entry alone on a second row
    assert legend_columns(6) == [6, 3, 2, 1]
    assert legend_columns(1) == [1]


@pytest.mark.parametrize("name", ("fig7", "fig8", "urban", "spoofed", "street"))
def test_figure_legend_rows_are_full_and_error_colours_mean_one_thing(figures, name):
    """The bottom legend put "actual (truth)" alone under "desired" (5 entries in 4
    columns), and the path's blue was also the tracking error's (second walkthrough)."""
    from matplotlib.lines import Line2D

    fig = figures[name]
    leg = fig.legends[0]
    n, cols = len(leg.legend_handles), leg._ncols
    rows = -(-n // cols)
    assert cols == -(-n // rows), (n, cols)  # the fewest columns for its rows: none orphaned
    # A colour and line style in the path row is one meaning (the desired path's dashed
    # black is not the estimation error's solid black); the errors panel uses none of them.
    ax3, top, side, err = fig.axes[:4]
    path = {(to_hex(ln.get_color()), ln.get_linestyle()) for a in (ax3, top, side)
            for ln in a.get_lines()}  # fmt: skip
    errors = {
        (to_hex(ln.get_color()), ln.get_linestyle())
        for ln in err.get_lines()
        if not ln.get_label().startswith("_") and isinstance(ln, Line2D)
    }
    assert errors and not errors & path, (errors, path)


def test_fig8_errors_say_symlog_and_tick_the_peak(figures):
    """fig8's errors panel switched to symlog unsaid, ticked 0, 10^0, 10^1 under a 50 m peak."""
    err = figures["fig8"].axes[3]
    assert err.get_yscale() == "symlog" and "symlog" in err.get_ylabel()
    peak = max(np.nanmax(ln.get_ydata()) for ln in err.get_lines())
    ticks = [t for t in err.get_yticks() if t <= err.get_ylim()[1]]
    assert max(ticks) >= 0.5 * peak and len(ticks) >= 5, (peak, ticks)
    labels = [t.get_text() for t in err.get_yticklabels()]
    assert not any("^" in lab or "$" in lab for lab in labels), labels


@pytest.mark.parametrize("name", NAMES)
def test_every_axis_names_quantity_and_unit(figures, name):
    assert unlabelled_axes(figures[name]) == []


@pytest.mark.parametrize("name", NAMES)
def test_same_layout_path_row_on_top(figures, name):
    fig = figures[name]
    three_d = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(three_d) == 1
    titles = [ax.get_title() for ax in fig.axes]
    assert any("top view" in t for t in titles) and any("side view" in t for t in titles)


@pytest.mark.parametrize("name", NAMES)
def test_each_band_has_a_legend_entry(figures, name):
    labels = legend_labels(figures[name])
    for label, _ in BANDS.values():
        assert any(lab.startswith(label) for lab in labels), label


@pytest.mark.parametrize("name", NAMES)
def test_band_colours_are_used_by_no_data_line(figures, name):
    band_colors = {to_hex(c) for _, c in (*BANDS.values(), *GNSS_BANDS.values())}
    for ax in figures[name].axes:
        for line in ax.get_lines():
            if line.get_gid() in (ACCEL_PATH_GID, RAIM_GID):
                continue  # the accelerometer-mode path, the RAIM alarms: the bands' meaning
            assert to_hex(line.get_color()) not in band_colors, (ax.get_title(), line.get_label())


@pytest.mark.parametrize("name", NAMES)
def test_3d_is_equal_aspect(figures, name):
    ax = next(a for a in figures[name].axes if a.name == "3d")
    spans = np.array([np.ptp(lim) for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())])
    box = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(box / box.max(), spans / spans.max(), rtol=1e-6)


def test_bands_follow_the_run(figures):
    # fig9: 5 s of denial in accelerometer mode; fig7: none of the three.
    assert any(lab.startswith(BANDS["accel"][0]) and "none" not in lab
               for lab in legend_labels(figures["fig9"]))  # fmt: skip
    assert all("none" in lab for lab in legend_labels(figures["fig7"])
               if any(lab.startswith(b) for b, _ in BANDS.values()))  # fmt: skip


def test_gnss_threat_and_its_detection_are_drawn_and_named(figures, spoofed):
    """The spoofer's window and the filter's flag are ribbons of their own, and the legend says
    which threat and how long after its start the filter noticed; a paper figure has neither."""
    spans = gnss_band_intervals(spoofed)
    first_flag = next(e.time_s for e in spoofed.events if e.kind == "gnss_inconsistent")
    assert spans["threat"] == [(40.0, float(spoofed.time[-1]))]
    assert spans["flagged"][0][0] == first_flag > 40.0
    labels = legend_labels(figures["spoofed"])
    assert any(lab.startswith(GNSS_BANDS["threat"][0]) and "gnss_spoofing" in lab for lab in labels)
    delay = f"first {first_flag - 40.0:.1f} s after the threat began"
    assert any(lab.startswith(GNSS_BANDS["flagged"][0]) and delay in lab for lab in labels)
    err = next(ax for ax in figures["spoofed"].axes if ax.get_title() == "errors")
    drawn = {to_hex(p.get_facecolor()) for p in err.patches}
    # opaque, in the colour the ribbon has on white, so that it mixes with no outage
    assert {over_white(c, GNSS_RIBBON_ALPHA) for _, c in GNSS_BANDS.values()} <= drawn
    fig7 = legend_labels(figures["fig7"])
    assert not any(lab.startswith(GNSS_BANDS["threat"][0]) for lab in fig7)


def test_urban_obstacles_in_all_three_views(figures, urban):
    fig = figures["urban"]
    n = len(urban.scenario.world.buildings) + len(urban.scenario.world.bridges)
    by_title = {ax.get_title(): ax for ax in fig.axes}
    for title in ("top view (x-y)", "side view (x-z)"):
        rects = [p for p in by_title[title].patches if isinstance(p, Rectangle)]
        assert len(rects) == n, title
    ax3 = next(a for a in fig.axes if a.name == "3d")
    assert sum(isinstance(c, PolyCollection) for c in ax3.collections) == n
    assert {"buildings", "bridges"} <= set(legend_labels(fig))


def test_satellites_of_the_simple_model_are_a_step_line(figures, paper_results):
    res = paper_results["fig7-gps"]
    assert len(np.unique(res.satellites)) > 2  # the count changes at random every epoch
    ax = next(a for a in figures["fig7"].axes if a.get_title() == "satellites")
    steps = [p for p in ax.patches if p.get_label().startswith("fewest in each")]
    assert len(steps) == 1
    levels = steps[0].get_path().vertices[:, 1]
    changes = np.count_nonzero(np.diff(levels))
    epochs = res.time[-1] * res.scenario.gps.rate_hz
    assert changes < 0.05 * epochs


@pytest.mark.parametrize("name", ["fig9", "urban"])
def test_accelerometer_mode_is_one_legend_entry(figures, name):
    """fig9's legend had "accelerometer mode (oracle: ...)" for the path and "accelerometer
    mode (dead reckoning) (ribbon at the top)" for the band: one entry now, both symbols."""
    (legend,) = figures[name].legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert len(labels) == len(set(labels))
    accel = [lab for lab in labels if lab.startswith("accelerometer mode")]
    assert len(accel) == 1 and accel[0].startswith(BANDS["accel"][0]), accel
    assert "thick path" in accel[0]


@pytest.mark.parametrize("name", NAMES)
def test_legend_entries_are_unique(figures, name):
    for leg in [ax.get_legend() for ax in figures[name].axes] + list(figures[name].legends):
        if leg is not None:
            labels = [t.get_text() for t in leg.get_texts()]
            assert len(labels) == len(set(labels)), labels


@pytest.mark.slow  # draws each figure with a renderer
@pytest.mark.parametrize("name", NAMES)
def test_no_legend_hides_a_line_and_none_is_cut_off(figures, name):
    """fig9's x, y, z legend ("center right") sat on the x trace's plateau; a figure legend
    of long labels in four columns ran off both edges of the figure."""
    fig = figures[name]
    assert lines_under_legends(fig) == []
    renderer = fig.canvas.get_renderer()
    for leg in fig.legends:
        box = leg.get_window_extent(renderer)
        assert box.x0 >= 0 and box.x1 <= fig.bbox.width, (name, box)


@pytest.mark.slow  # draws each figure with a renderer
@pytest.mark.parametrize("name", NAMES)
def test_no_legend_hides_filled_data(figures, name):
    """fig7's errors legend (upper left) covered the 3 sigma's spike at t = 0; fig10's (d)
    and (e) legends covered the ends of the accelerometer-mode ribbon."""
    assert data_under_legends(figures[name]) == []


@pytest.mark.slow  # draws the figure
def test_fig9_inset_connectors_cross_no_text(figures):
    """The zoom connectors ran through the inset's x-axis label and its first tick label: they
    now reach the inset's lower corners, whose edge carries no text (x axis on top, y axis on
    the right)."""
    from matplotlib.patches import ConnectionPatch

    from quadnav.analysis.plots import INSET_GID, ZOOM_GID

    fig = figures["fig9"]
    assert connectors_crossing_texts(fig) == []
    parent = next(a for a in fig.axes if a.get_title().startswith("(b)"))
    connectors = [a for a in parent.patches if isinstance(a, ConnectionPatch)]
    assert len(connectors) == 2 and {a.get_gid() for a in connectors} == {ZOOM_GID}
    (ins,) = [a for a in all_axes(fig) if a.get_gid() == INSET_GID]
    assert ins.xaxis.get_label_position() == "top"
    assert ins.yaxis.get_label_position() == "right"


@pytest.mark.slow  # draws the figure
def test_fig10_3d_panel_has_a_usable_size(figures):
    """Fig. 10's 3-D box (12 m by 2 m of accelerometer mode), stood on end and shrunk clear of
    its title, took 3.8 % of the figure; seen along its length in a taller row, 8 %."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.transforms import Bbox

    fig = figures["fig10"]
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()
    ax = next(a for a in fig.axes if a.name == "3d")
    box = Bbox.union([a.get_tightbbox(r) for a in (ax.xaxis, ax.yaxis, ax.zaxis)])
    assert box.width * box.height > 0.06 * fig.bbox.width * fig.bbox.height


def test_band_colours_are_distinct_as_drawn():
    """Outage, accelerometer mode, failsafe, alarm (flagged fixes, RAIM) and GNSS threat, as
    each is drawn (on white, at its opacity), and the satellites' range that lies over an
    outage are far apart (over 50 of 255, RGB): the threat's pink ribbon was 39 from the
    outage's light red. (The 3 sigma's light grey is never drawn over an outage: its edge
    only.)"""
    from quadnav.analysis.style import (
        OUTAGE_ALPHA,
        RAIM_COLOR,
        RIBBON_ALPHA,
        SATELLITE_BAND_ALPHA,
        SATELLITE_COLOR,
    )

    drawn = {
        "outage": over_white(OUTAGE_COLOR, OUTAGE_ALPHA),
        "outage (legend)": over_white(OUTAGE_COLOR, 2.5 * OUTAGE_ALPHA),
        "accel": over_white(BANDS["accel"][1], RIBBON_ALPHA),
        "failsafe": over_white(BANDS["failsafe"][1], RIBBON_ALPHA),
        "flagged": over_white(GNSS_BANDS["flagged"][1], GNSS_RIBBON_ALPHA),
        "threat": over_white(GNSS_BANDS["threat"][1], GNSS_RIBBON_ALPHA),
        "RAIM": RAIM_COLOR,
        "satellites": over_white(SATELLITE_COLOR, SATELLITE_BAND_ALPHA),
    }
    same_meaning = [{"outage", "outage (legend)"}, {"flagged", "RAIM"}]
    rgb = {k: 255 * np.array(to_rgb(c)) for k, c in drawn.items()}
    for a, b in combinations(rgb, 2):
        if {a, b} not in same_meaning:
            assert np.linalg.norm(rgb[a] - rgb[b]) > 50, (a, b)
    assert RAIM_COLOR == GNSS_BANDS["flagged"][1]  # one alarm colour


def test_fig9_zooms_into_the_denial(figures, paper_results):
    """The 5 s denial of 220 s is a sliver in (b): an inset shows it and the 10 s after, the
    window of max_deviation_denial_m, with the outage shaded and the largest deviation marked."""
    from quadnav.analysis.metrics import POST_DENIAL_WINDOW_S
    from quadnav.analysis.plots import INSET_BEFORE_S, INSET_GID

    res = paper_results["fig9-multimode"]
    (start, end), = band_intervals(res)["outage"]  # fmt: skip
    insets = [a for a in all_axes(figures["fig9"]) if a.get_gid() == INSET_GID]
    assert len(insets) == 1
    ins = insets[0]
    assert ins.get_xlim() == pytest.approx((start - INSET_BEFORE_S, end + POST_DENIAL_WINDOW_S))
    assert [p for p in ins.patches if p.get_gid() == OUTAGE_GID]
    largest = res.metrics()["max_deviation_denial_m"]
    assert f"{largest:.2f} m" in ins.get_xlabel()
    assert ins.get_ylabel() and ins.get_xlabel().startswith("time [s]")
    # and the panel it sits in keeps the curve below it
    parent = next(a for a in figures["fig9"].axes if a.get_title().startswith("(b)"))
    assert max(ln.get_ydata().max() for ln in parent.get_lines()) < 0.5 * parent.get_ylim()[1]
    # no outage, no inset
    assert not [a for a in all_axes(figures["fig7"]) if a.get_gid() == INSET_GID]


@pytest.fixture(scope="module")
def outage_figures(figures, paper_results):
    """Every kind of matplotlib figure that shades an outage: the flight figures, reproduce's
    fig9-formulations, the consistency study's NEES figure and a replay's denial windows."""
    from matplotlib.figure import Figure

    from quadnav.analysis.consistency import consistency_study, plot_nees
    from quadnav.analysis.plots import plot_accel_formulations
    from quadnav.playback.figures import shade_denials

    r = paper_results
    sc = r["fig9-multimode"].scenario
    paper = quadnav.simulate(sc.with_overrides({"estimator.accelerometer_update": "paper"}))
    short = sc.with_overrides({"physics.duration_s": 85.0})
    study = consistency_study(short, n_seeds=2)
    replay = Figure()
    shade_denials(replay.add_subplot(), [(10.0, 5.0)], label=True)
    replay.axes[0].legend()
    out = {k: figures[k] for k in ("fig8", "fig9", "fig10", "urban", "street")}
    out["formulations"] = plot_accel_formulations(r["fig9-multimode"], paper, "formulations")
    out["nees"] = plot_nees(study.strategies[0], short.name, short.trajectory.takeoff_end_s)
    out["replay"] = replay
    return out


@pytest.mark.parametrize("name", ["fig8", "fig9", "fig10", "urban", "formulations"])
def test_fills_over_an_outage_are_opaque_and_in_front_of_it(outage_figures, name):
    """A translucent fill inside an outage mixes with its light red: the satellites' cyan
    range became a grey like the failsafe ribbon's (flight.png), the 3 sigma a dark mauve.
    Every fill of a panel with an outage is opaque and drawn in front of the outage span."""
    fig = outage_figures[name]
    checked = 0
    for ax in all_axes(fig):
        spans = [p for p in ax.patches if p.get_gid() == OUTAGE_GID]
        if not spans:
            continue
        z = max(p.get_zorder() for p in spans)
        fills = [p for p in ax.patches if p.get_fill() and p.get_gid() != OUTAGE_GID]
        fills += [c for c in ax.collections if isinstance(c, PolyCollection)]
        for f in fills:
            faces = np.atleast_2d(f.get_facecolor())
            assert np.all(faces[:, 3] == 1.0) and f.get_alpha() in (None, 1.0), f.get_label()
            assert f.get_zorder() > z, f.get_label()
            checked += 1
    assert checked, name


@pytest.mark.parametrize(
    "name", ["fig8", "fig9", "fig10", "urban", "formulations", "nees", "replay"]
)
def test_one_colour_for_an_outage_in_every_figure(outage_figures, name):
    """The consistency figures shaded outages light orange, the flight figures red: every
    outage span is now style.OUTAGE_COLOR (and tagged OUTAGE_GID), and nothing else is."""
    fig = outage_figures[name]
    spans = [p for ax in all_axes(fig) for p in ax.patches if p.get_gid() == OUTAGE_GID]
    assert spans, name
    assert {to_hex(p.get_facecolor()) for p in spans} == {OUTAGE_COLOR}
    others = [p for ax in all_axes(fig) for p in ax.patches if p.get_gid() != OUTAGE_GID]
    assert not [p for p in others if to_hex(p.get_facecolor()) == OUTAGE_COLOR]
    legends = [ax.get_legend() for ax in fig.axes] + list(fig.legends)
    entries = [
        (h, t.get_text())
        for leg in legends
        if leg is not None
        for h, t in zip(leg.legend_handles, leg.get_texts(), strict=True)
    ]
    named = [h for h, text in entries if "outage" in text.lower() or "denied" in text]
    assert named and {to_hex(h.get_facecolor()) for h in named} == {OUTAGE_COLOR}
    # and no data line takes the outage's colour (the NEES figure's chi-square bounds did)
    lines = [ln for ax in all_axes(fig) for ln in ax.get_lines()]
    assert not [ln.get_label() for ln in lines if to_hex(ln.get_color()) == OUTAGE_COLOR]


# ------------------------------------------------------------------------------ campaigns
def _wide_campaign(deviations):
    res = fake_campaign([np.nan] * 6)
    res.columns["max_deviation_denial_m"] = np.asarray(deviations, dtype=float)
    return res


@pytest.mark.parametrize(
    ("deviations", "log"), [(np.geomspace(0.1, 30.0, 6), True), (np.linspace(1.0, 3.0, 6), False)]
)
def test_campaign_deviation_axis_has_one_scale_in_the_png_and_the_page(deviations, log):
    """The PNG's deviation axis was logarithmic where the interactive page's was linear."""
    from quadnav.campaigns.html import campaign_figure
    from quadnav.campaigns.report import DEVIATION_METRIC, log_y_axis

    res = _wide_campaign(deviations)
    assert log_y_axis(res, DEVIATION_METRIC, "gps.denial.duration_s") is log
    ax = plot_metric_vs_parameter(res).axes[0]
    assert ax.get_yscale() == ("log" if log else "linear")
    page = campaign_figure(res, DEVIATION_METRIC)
    assert page.layout.yaxis.type == ("log" if log else "linear")
    # the threshold's note sits at 5 m (Plotly takes log10 of it on a log axis)
    (note,) = [a for a in page.layout.annotations if "escape threshold" in a.text]
    assert note.y == pytest.approx(np.log10(5.0) if log else 5.0)
    if log:  # labelled at 1, 2, 5 per decade in plain numbers, below 1 m too
        fmt, (lo, hi) = ax.yaxis.get_major_formatter(), ax.get_ylim()
        shown = {fmt(v, 0) for v in ax.yaxis.get_majorticklocs() if lo <= v <= hi}
        assert {"0.2", "0.5", "1", "2", "5", "10", "20"} <= shown, shown


def test_campaign_axes_in_words_without_doubled_units():
    fig = plot_metric_vs_parameter(fake_campaign([np.nan] * 6))
    ax = fig.axes[0]
    for label in (ax.get_xlabel(), ax.get_ylabel()):
        assert "_" not in label and label.count("[") == 1, label
    assert ax.get_xlabel() == "GPS outage duration [s]"
    assert overlapping_texts(fig, pad_px=PAD_PX) == []


@pytest.mark.slow
def test_escape_legend_hides_no_entry_on_zero():
    times = [np.nan, np.nan, np.nan, 4.0, 2.0, 3.0]  # only the 20 s point escapes at all
    fig = plot_escape_time(fake_campaign(times))
    ax = fig.axes[0]
    drawn = [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]
    curves = [ln for ln in drawn if len(ln.get_xdata())]
    assert len(curves) == 2  # the two points that escaped
    (note,) = [ln for ln in drawn if not len(ln.get_xdata())]
    assert note.get_label().startswith("no run beyond 5 m")
    for label in (fig.axes[1].get_xlabel(), fig.axes[1].get_ylabel()):
        assert "_" not in label
    assert overlapping_texts(fig, pad_px=PAD_PX) == []


def test_summary_shows_n_and_no_percentiles_for_one_value():
    res = fake_campaign([np.nan, np.nan, np.nan, 4.0, 2.0, 3.0])
    text = _markdown(res, summarize(res), 5.0)
    assert "(n=2)" in text
    row = next(line for line in text.splitlines() if line.startswith("| 1 |"))
    assert row.rstrip(" |").endswith("4 (n=1)")  # one escaped run: its value, and n


@pytest.mark.slow
def test_accel_formulations_figure_reads_and_shows_the_covariance_claims(paper_results):
    """reproduce's fig9-formulations.png: labelled, nothing overlapping, the bands named, and
    the two formulations' 3-sigma curves diverge in the outage (inertial grows, paper does not)."""
    from quadnav.analysis.plots import plot_accel_formulations

    sc = paper_results["fig9-multimode"].scenario
    paper = quadnav.simulate(
        sc.with_overrides({"estimator.accelerometer_update": "paper"}), seed=sc.seed
    )
    fig = plot_accel_formulations(paper_results["fig9-multimode"], paper, "formulations")
    assert overlapping_texts(fig, pad_px=PAD_PX) == []
    assert unlabelled_axes(fig) == []
    # the mode ribbon hid the 3 sigma's peak at the end of the mode and the chi-square bound
    assert lines_under_top_ribbons(fig) == []
    assert lines_under_legends(fig) == [] and data_under_legends(fig) == []
    labels = legend_labels(fig)
    assert all(any(BANDS[k][0] in lab for lab in labels) for k in BANDS)
    inertial_res = paper_results["fig9-multimode"]
    t_acc = inertial_res.time[inertial_res.mode == MODE_ACCEL]
    growth = {}
    for line in fig.axes[0].get_lines():
        if "3σ" in line.get_label():
            t, y = line.get_xdata(), line.get_ydata()
            start, end = np.searchsorted(t, [t_acc[0], t_acc[-1]])
            growth["inertial" if "inertial" in line.get_label() else "paper"] = y[end] / y[start]
    assert growth["inertial"] > 2.0  # the covariance grows with the inertial error
    # Re-fusing its own estimate, it stays put while the error grows: 0.334 -> 0.317 m when the
    # vertical velocity had the horizontal process noise, 0.299 -> 0.299 m (x 1.001) with its own.
    assert growth["paper"] < 1.05
