"""The matplotlib figures, checked as a reader would: nothing overlaps at the default size, every
axis says what it shows and in what unit, each band has a legend entry and a colour no data line
uses, the 3-D view is to scale, and the world's obstacles are drawn."""

from __future__ import annotations

import numpy as np
import pytest
from figure_checks import (
    crowded_3d_texts,
    fake_campaign,
    legend_labels,
    overlapping_texts,
    unlabelled_axes,
)
from matplotlib.collections import PolyCollection
from matplotlib.colors import to_hex
from matplotlib.patches import Rectangle

import quadnav
from quadnav.analysis.plots import (
    ACCEL_PATH_GID,
    RAIM_GID,
    plot_run,
    plot_side_top,
    plot_ukf_comparison,
)
from quadnav.analysis.style import BANDS, GNSS_BANDS, gnss_band_intervals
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
        assert len(ticks) >= 1
        assert all(lo + CORNER_FREE * span <= t <= hi - CORNER_FREE * span for t in ticks) or (
            len(ticks) == 1
        ), (name, axis.axis_name, ticks)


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
    assert {to_hex(c) for _, c in GNSS_BANDS.values()} <= drawn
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


# ------------------------------------------------------------------------------ campaigns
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
