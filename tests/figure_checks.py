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


def _axis_tick_labels(axis) -> list:
    """The visible, non-empty first labels of ``axis``'s major ticks inside its view (a 3-D
    edge's column of tick labels)."""
    lo, hi = sorted(axis.get_view_interval())
    return [
        t.label1
        for t in axis.get_major_ticks()
        if t.get_loc() is not None and lo <= t.get_loc() <= hi
        and t.label1.get_visible() and t.label1.get_text().strip()
    ]  # fmt: skip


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
            own += _axis_tick_labels(axis)
            groups.append([(t, text_polygon(t, renderer)) for t in own])
        for g1, g2 in combinations(groups, 2):
            for t1, p1 in g1:
                for t2, p2 in g2:
                    if _overlap_px(p1, p2) > -gap_px:
                        bad.append(f"{t1.get_text()!r} too close to {t2.get_text()!r}")
    return bad


def stacked_3d_ticks(fig, gap_labels: float = 1.5) -> list[str]:
    """Tick labels of one 3-D edge stacked in line with another edge's column of tick labels:
    Fig. 10's x ticks "22", "20" sat directly above the z ticks "15.0", "12.5" (the x edge
    seen end-on) and read as z values. A label is stacked when it overlaps the other column
    horizontally and is closer above or below it than ``gap_labels`` times the column's own
    spacing (or label height): where a further tick of that column could stand."""
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    bad = []
    for ax in all_axes(fig):
        if ax.name != "3d":
            continue
        cols = []
        for axis in _axis_objects(ax):
            labs = _axis_tick_labels(axis)
            cols.append([(t.get_text(), t.get_window_extent(renderer)) for t in labs])
        for i, j in ((i, j) for i in range(3) for j in range(3) if i != j):
            if not cols[j]:
                continue
            x0 = min(b.x0 for _, b in cols[j])
            x1 = max(b.x1 for _, b in cols[j])
            y0 = min(b.y0 for _, b in cols[j])
            y1 = max(b.y1 for _, b in cols[j])
            ys = sorted(0.5 * (b.y0 + b.y1) for _, b in cols[j])
            spacing = max([b.height for _, b in cols[j]] + list(np.diff(ys)))
            for text, b in cols[i]:
                shared = min(b.x1, x1) - max(b.x0, x0)
                gap = max(y0 - b.y1, b.y0 - y1)
                if shared > 0 and gap < gap_labels * spacing:
                    bad.append(f"{text!r} stacked on the column of {cols[j][0][0]!r}")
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


#: ``gid`` of the artists that are a time panel's background, not data: a legend may lie on
#: them (an outage longer than half the panel leaves no place that is off it).
BACKGROUND_GIDS = ("gnss-outage",)


def _grid(box, step_px: float = 1.5) -> np.ndarray:
    """Points every ``step_px`` [pixels] inside a box, 1 px in from its edge (fine enough to
    meet a spike one sample wide: the 3 sigma's at t = 0)."""
    xs = np.arange(box.x0 + 1.0, box.x1 - 1.0, step_px)
    ys = np.arange(box.y0 + 1.0, box.y1 - 1.0, step_px)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def _dense(line, ax, step_px: float = 1.0) -> np.ndarray:
    """The display points [pixels] of a line, its segments filled in every ``step_px``: an
    ``axhline`` is two vertices at the panel's edges."""
    xy = line.get_xydata()
    xy = xy[np.isfinite(xy).all(axis=1)]
    if not len(xy):
        return np.empty((0, 2))
    px = line.get_transform().transform(xy)
    out = [px[:1]]
    for a, b in zip(px[:-1], px[1:], strict=True):
        n = max(1, int(np.hypot(*(b - a)) / step_px))
        out.append(a + (b - a) * np.linspace(0.0, 1.0, n + 1)[1:, None])
    return np.vstack(out)


def data_under_legends(fig) -> list[str]:
    """Filled data under an axes' own legend (after a draw), beyond the lines that
    :func:`lines_under_legends` finds: a ribbon (the filter's 3 sigma, the satellites' range,
    a mode ribbon along the top), any filled patch or collection but the outage background
    (:data:`BACKGROUND_GIDS`), and an inset axes. ``["<axes title>: <what>", ...]``. fig7's
    legend covered the 3 sigma's spike at t = 0; fig10's covered the ends of the ribbons."""
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Patch

    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    bad = []
    for ax in all_axes(fig):
        leg = ax.get_legend()
        if leg is None or ax.name == "3d":
            continue
        box = leg.get_window_extent(renderer)
        grid = _grid(box)
        filled = [p for p in ax.patches if isinstance(p, Patch) and p.get_fill()]
        filled += [c for c in ax.collections if isinstance(c, PolyCollection)]
        for art in filled:
            if art.get_gid() in BACKGROUND_GIDS or not art.get_visible():
                continue
            paths = art.get_paths() if hasattr(art, "get_paths") else [art.get_path()]
            tr = art.get_transform()
            # a point of the legend inside the area, or a vertex of the area inside the legend
            # (a spike narrower than the grid)
            corners = [tr.transform(path.vertices) for path in paths]
            if any(path.contains_points(grid, transform=tr).any() for path in paths) or any(
                box.contains(x, y) for c in corners for x, y in c if np.isfinite([x, y]).all()
            ):
                bad.append(f"{ax.get_title()!r}: {art.get_label() or type(art).__name__!r}")
        for child in getattr(ax, "child_axes", []):
            if child.get_window_extent(renderer).overlaps(box):
                bad.append(f"{ax.get_title()!r}: inset {child.get_gid()!r}")
    return bad


def connectors_crossing_texts(fig, pad_px: float = 0.5) -> list[str]:
    """Connection lines (an inset's zoom connectors, ``ConnectionPatch``) that cross a text of
    the figure (after a draw): fig9's ran through its inset's x-axis label."""
    from matplotlib.patches import ConnectionPatch

    items = texts(fig)
    renderer = fig.canvas.get_renderer()
    polys = [(t, text_polygon(t, renderer)) for _, _, t in items]
    cons = []
    for art in [c for ax in all_axes(fig) for c in ax.get_children()] + list(fig.artists):
        if isinstance(art, ConnectionPatch):
            cons.append(art)
        # matplotlib >= 3.10: indicate_inset_zoom's InsetIndicator holds its connectors
        cons += [c for c in getattr(art, "connectors", None) or () if c.get_visible()]
    bad = []
    for con in cons:
        paths = con._get_path_in_displaycoord()[0]  # one path, or a list (the arrow's parts)
        verts = np.vstack([q.vertices for q in np.atleast_1d(paths)])
        for a, b in zip(verts[:-1], verts[1:], strict=True):
            # the segment as a strip 2 px wide: a polygon of two points has no area to overlap
            d = (b - a) / (np.hypot(*(b - a)) or 1.0)
            n = np.array([-d[1], d[0]])
            seg = np.array([a - n, b - n, b + n, a + n])
            for t, poly in polys:
                if _overlap_px(seg, poly) > pad_px:
                    bad.append(f"a connector crosses {t.get_text()!r}")
    return bad


def lines_under_top_ribbons(fig) -> list[str]:
    """Data lines that run into a ribbon along the top of their panel (a filled patch in the
    top tenth of the axes: the accelerometer-mode or failsafe ribbon), after a draw. Where a
    figure keeps headroom for its lines, none may: fig9-formulations' 3 sigma peak and its
    chi-square bound lay under the accelerometer-mode ribbon."""
    FigureCanvasAgg(fig).draw()
    bad = []
    for ax in all_axes(fig):
        if ax.name == "3d":
            continue
        to_axes = ax.transAxes.inverted()
        ribbons = []
        for p in ax.patches:
            if not p.get_fill() or not p.get_visible():
                continue
            ext = p.get_window_extent()
            (_, y0), (_, y1) = to_axes.transform([(ext.x0, ext.y0), (ext.x1, ext.y1)])
            if y0 >= 0.9 - 1e-6 and y1 <= 1.0 + 1e-6 and y1 > y0:
                ribbons.append(ext)
        for line in ax.get_lines():
            if line.get_label().startswith("_child") or not line.get_visible():
                continue
            pts = _dense(line, ax)
            for ext in ribbons:
                inside = (
                    (pts[:, 0] > ext.x0)
                    & (pts[:, 0] < ext.x1)
                    & (pts[:, 1] > ext.y0)
                    & (pts[:, 1] < ext.y1)
                )
                if inside.any():
                    title = ax.get_title() or ax.get_title(loc="left")
                    bad.append(f"{title!r}: {line.get_label()!r} under a ribbon")
                    break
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
