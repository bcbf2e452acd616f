"""Checks on rendered matplotlib figures: overlapping text, labelled axes, legend entries.

Used by ``tests/test_figures.py``; kept apart so a developer can run them on any figure.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg


def all_axes(fig) -> list:
    """The figure's axes and their inset axes (``ax.inset_axes``: not in ``fig.axes``)."""
    out = []
    for ax in fig.axes:
        out += [ax, *getattr(ax, "child_axes", [])]
    return out


def _axis_objects(ax):
    names = ("xaxis", "yaxis", "zaxis")
    return [getattr(ax, n) for n in names if hasattr(ax, n)]


def _tick_labels(ax):
    out = []
    for axis in _axis_objects(ax):
        lo, hi = sorted(axis.get_view_interval())
        span = hi - lo
        for tick in axis.get_major_ticks():
            loc = tick.get_loc()
            if loc is None or not (lo - 1e-9 * span <= loc <= hi + 1e-9 * span):
                continue
            for lab in (tick.label1, tick.label2):
                if lab.get_visible() and lab.get_text().strip():
                    out.append(lab)
    return out


def texts(fig):
    """``[(owner, kind, Text), ...]`` of every visible, non-empty text of ``fig`` after a draw.

    ``kind`` is ``"label"`` (titles, axis labels, legend text) or ``"tick"``.
    """
    FigureCanvasAgg(fig).draw()
    out = []
    if fig._suptitle is not None and fig._suptitle.get_text():
        out.append(("figure", "label", fig._suptitle))
    for i, leg in enumerate(fig.legends):
        out += [(f"figlegend{i}", "label", t) for t in leg.get_texts()]
        if leg.get_title().get_text():
            out.append((f"figlegend{i}", "label", leg.get_title()))
    for ax in all_axes(fig):
        key = f"axes{id(ax)}"
        labels = [ax.title] + [a.label for a in _axis_objects(ax)]
        out += [(key, "label", t) for t in labels if t.get_visible() and t.get_text().strip()]
        leg = ax.get_legend()
        if leg is not None:
            out += [(key + "legend", "label", t) for t in leg.get_texts()]
        out += [(key, "tick", t) for t in _tick_labels(ax)]
    return out


def text_polygon(text, renderer) -> np.ndarray:
    """Corners (4, 2) [pixels] of the rotated rectangle a text occupies.

    The axis-aligned window extent of a slanted label (as on 3-D axes) is much larger than the
    text; the rectangle is centred on that extent (matplotlib aligns the rotated text by it)."""
    box = text.get_window_extent(renderer)
    angle = np.deg2rad(text.get_rotation())
    c, s = abs(np.cos(angle)), abs(np.sin(angle))
    # Solve the extent for the unrotated size: W = w c + h s, H = w s + h c.
    det = c * c - s * s
    if abs(det) > 0.2:
        w = (box.width * c - box.height * s) / det
        h = (box.height * c - box.width * s) / det
    else:  # near 45 degrees: take the text's own size
        w, h, _ = renderer.get_text_width_height_descent(
            text.get_text(), text.get_fontproperties(), ismath=False
        )
    w, h = max(w, 1.0), max(h, 1.0)
    cx, cy = (box.x0 + box.x1) / 2, (box.y0 + box.y1) / 2
    u = np.array([np.cos(angle), np.sin(angle)])
    v = np.array([-np.sin(angle), np.cos(angle)])
    return np.array(
        [[cx, cy] + a * w / 2 * u + b * h / 2 * v for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    )


def _overlap_px(p: np.ndarray, q: np.ndarray) -> float:
    """Smallest overlap [pixels] of two convex polygons along their edge normals (separating
    axis test): zero or less when they do not overlap."""
    best = np.inf
    for poly in (p, q):
        for i in range(len(poly)):
            edge = poly[(i + 1) % len(poly)] - poly[i]
            n = np.array([-edge[1], edge[0]])
            n /= np.linalg.norm(n) or 1.0
            a, b = p @ n, q @ n
            best = min(best, min(a.max(), b.max()) - max(a.min(), b.min()))
    return float(best)


def overlapping_texts(fig, pad_px: float = 1.0) -> list[str]:
    """Pairs of texts whose rectangles overlap by more than ``pad_px`` [pixels].

    Texts of different owners (an axes, its legend, the figure) must never overlap; within one
    axes a label (title or axis label) must not overlap another label or a tick label. Tick
    labels of one axes among themselves are not checked.
    """
    items = texts(fig)
    renderer = fig.canvas.get_renderer()
    polys = [(o, k, t, text_polygon(t, renderer)) for o, k, t in items]
    bad = []
    for (o1, k1, t1, p1), (o2, k2, t2, p2) in combinations(polys, 2):
        if o1 == o2 and (k1 == "tick" and k2 == "tick"):
            continue
        if _overlap_px(p1, p2) > pad_px:
            bad.append(f"{t1.get_text()!r} ({k1}) overlaps {t2.get_text()!r} ({k2})")
    return bad


def crowded_3d_texts(fig, gap_px: float = 4.0) -> list[str]:
    """Texts of a 3-D axes that belong to different edges (x, y, z: each edge's label and
    tick labels) and come closer than ``gap_px`` [pixels].

    On a 3-D box two edges meet at every corner; their ticks and labels are placed by
    matplotlib without regard to each other, and a label that touches the next edge's reads
    as one word ("y north [m]" against "z up [m]", tick "20" on tick "0").
    :func:`overlapping_texts` skips tick labels of one axes among themselves, and a 3-pixel
    tolerance let those through."""
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    bad = []
    for ax in all_axes(fig):
        if ax.name != "3d":
            continue
        groups = []
        for axis in _axis_objects(ax):
            own = [axis.label] if axis.label.get_text().strip() else []
            lo, hi = sorted(axis.get_view_interval())
            for tick in axis.get_major_ticks():
                loc = tick.get_loc()
                if loc is not None and lo <= loc <= hi and tick.label1.get_visible():
                    if tick.label1.get_text().strip():
                        own.append(tick.label1)
            groups.append([(t, text_polygon(t, renderer)) for t in own])
        for g1, g2 in combinations(groups, 2):
            for t1, p1 in g1:
                for t2, p2 in g2:
                    if _overlap_px(p1, p2) > -gap_px:
                        bad.append(f"{t1.get_text()!r} too close to {t2.get_text()!r}")
    return bad


def lines_under_legends(fig) -> list[str]:
    """Data lines of an axes with samples inside that axes' own legend box (after a draw):
    ``["<axes title>: <line label> (<n> samples)", ...]``. A legend that hides a line is a
    bug (fig9's "x, y, z" legend sat on the x trace's plateau)."""
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    bad = []
    for ax in all_axes(fig):
        leg = ax.get_legend()
        if leg is None or ax.name == "3d":
            continue
        box = leg.get_window_extent(renderer)
        for line in ax.get_lines():
            xy = line.get_xydata()
            if not len(xy) or line.get_transform() is not ax.transData:
                continue
            px = ax.transData.transform(xy[np.isfinite(xy).all(axis=1)])
            inside = (
                (px[:, 0] > box.x0)
                & (px[:, 0] < box.x1)
                & (px[:, 1] > box.y0)
                & (px[:, 1] < box.y1)
            )
            if inside.any():
                bad.append(
                    f"{ax.get_title()!r}: {line.get_label()!r} ({int(inside.sum())} samples)"
                )
    return bad


def unlabelled_axes(fig) -> list[str]:
    """Axes (with visible ticks) whose x, y (or z) label is empty or has no unit in brackets
    and no quantity before it."""
    bad = []
    for ax in all_axes(fig):
        if not ax.get_visible() or not ax.axison:
            continue
        for axis in _axis_objects(ax):
            text = axis.label.get_text().strip()
            if not text or text.startswith("["):
                bad.append(f"{ax.get_title()!r}: {axis.axis_name} label {text!r}")
    return bad


def legend_labels(fig) -> list[str]:
    """Every legend entry of the figure (axes legends and figure legends)."""
    out = []
    for leg in [ax.get_legend() for ax in all_axes(fig)] + list(fig.legends):
        if leg is not None:
            out += [t.get_text() for t in leg.get_texts()]
    return out


def fake_campaign(escape_times_s):
    """Campaign results without flying: three outage lengths x 2 seeds of fig9-multimode,
    deviations 1..30 m, ``escape_times_s`` (6,) with NaN for "never escaped"."""
    from quadnav.campaigns.report import CampaignResults
    from quadnav.campaigns.spec import campaign_from_dict

    campaign = campaign_from_dict(
        {
            "name": "fake",
            "scenario": "fig9-multimode",
            "seeds_per_point": 2,
            "metrics": ["max_deviation_denial_m", "escape_time_s"],
            "escape_thresholds_m": [5.0],
            "grid": {"gps": {"denial": {"duration_s": [5.0, 10.0, 20.0]}}},
        }
    )
    n = campaign.n_runs
    columns = {
        "index": np.arange(n),
        "point": np.arange(n) // 2,
        "end_reason": np.array(["completed"] * n, dtype=object),
        "max_deviation_denial_m": np.linspace(1.0, 30.0, n),
        "escape_time_5m_s": np.asarray(escape_times_s, dtype=float),
    }
    return CampaignResults(campaign, columns, complete=True)
