"""The campaign report as one interactive HTML page (``report/report.html``), with Plotly.

The same content as the PNGs and ``summary.md`` of :mod:`quadnav.campaigns.report`: the
deviation against the swept parameter (median and 5-95 % band per curve, the 5 m threshold,
the free-inertial drift envelopes; its y axis logarithmic where the PNG's is),
the probability of escaping, and the summary table. Hover a point for its values; the page
loads the one copy of plotly.js written beside it (``plotly.min.js``) and opens offline.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from ..analysis.metrics import ESCAPE_THRESHOLD_M
from ..analysis.webpage import figure_div, write_page


def campaign_figure(res, metric: str, threshold_m: float = ESCAPE_THRESHOLD_M):
    """Two panels sharing the x axis: ``metric`` against the swept parameter, and the share of
    runs that escaped beyond ``threshold_m``. None without a numeric sweep."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from .report import _axis_label, _colors, _envelopes, log_y_axis, metric_curves

    x_path, groups = res.series()
    if x_path is None or metric not in res.columns:
        return None
    col = res.escape_column(threshold_m)
    fig = make_subplots(
        rows=1,
        cols=2,
        subplot_titles=(f"{_axis_label(metric)}: median and 5-95 %", "probability of escaping"),
        horizontal_spacing=0.1,
    )
    colors = _colors(len(groups))
    for (label, xs, med, lo, hi), rgba in zip(metric_curves(res, metric, x_path), colors,
                                              strict=False):  # fmt: skip
        color = "rgb({:.0f},{:.0f},{:.0f})".format(*(255 * np.asarray(rgba[:3])))
        band = color.replace("rgb", "rgba").replace(")", ",0.2)")
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=hi,
                mode="lines",
                line={"width": 0},
                legendgroup=label,
                showlegend=False,
                hoverinfo="skip",
            ),
            row=1,
            col=1,
        )
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=lo,
                mode="lines",
                line={"width": 0},
                fill="tonexty",
                fillcolor=band,
                legendgroup=label,
                name=f"{label} (5-95 %)",
            ),
            row=1,
            col=1,
        )
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=med,
                mode="lines+markers",
                line={"color": color},
                legendgroup=label,
                name=f"{label} (median)",
            ),
            row=1,
            col=1,
        )
        ps = []
        c = res.campaign
        for p in groups[label]:
            t = res.columns[col][res.point_rows(p)].astype(float)
            ps.append(
                (c.point_values(c.points[p])[x_path], np.isfinite(t).mean() if t.size else math.nan)
            )
        ps.sort(key=lambda r: r[0])
        fig.add_trace(
            go.Scatter(
                x=[a for a, _ in ps],
                y=[b for _, b in ps],
                mode="lines+markers",
                line={"color": color, "dash": "dot"},
                legendgroup=label,
                name=f"{label}: P(escape)",
                showlegend=False,
            ),
            row=1,
            col=2,
        )
    _drift_traces(fig, _envelopes(res, metric, x_path))
    # the PNG's scale (campaigns.report.log_y_axis): the same rule, the same data
    log = log_y_axis(res, metric, x_path)
    fig.add_hline(y=threshold_m, line={"color": "#666", "dash": "dash"}, row=1, col=1)
    # An annotation on a log axis takes log10 of the value (given 5, Plotly put it at 1e5 and
    # stretched the axis to a hundred kilometres).
    fig.add_annotation(
        text=f"{threshold_m:g} m escape threshold",
        x=1.0,
        xref="x domain",
        xanchor="right",
        y=math.log10(threshold_m) if log else threshold_m,
        yref="y",
        yanchor="bottom",
        showarrow=False,
        font={"size": 11},
    )
    fig.update_xaxes(title_text=_axis_label(x_path))
    scale = {"type": "linear"}
    if log:  # labelled at 1, 2 and 5 of each decade in plain numbers, as the PNG
        ticks = [m * 10.0**k for k in range(-4, 7) for m in (1, 2, 5)]
        scale = {"type": "log", "tickvals": ticks, "ticktext": [f"{v:g}" for v in ticks]}
    fig.update_yaxes(title_text=_axis_label(metric), **scale, row=1, col=1)
    fig.update_yaxes(
        title_text=f"P(deviation > {threshold_m:g} m)", range=[-0.02, 1.02], row=1, col=2
    )
    fig.update_layout(height=520, margin={"l": 10, "r": 10, "t": 40, "b": 10})
    return fig


def _drift_traces(fig, envelopes) -> None:
    """The free-inertial drift envelopes (1 sigma dashed, 3 sigma solid) of the PNG."""
    import plotly.graph_objects as go
    from matplotlib.colors import to_hex

    from ..analysis.plots import drift_label
    from .report import DRIFT_COLORS

    for i, (name, t, sigma) in enumerate(envelopes):
        color = to_hex(DRIFT_COLORS[i % len(DRIFT_COLORS)])
        for n_sigma, dash in ((1, "dash"), (3, "solid")):
            fig.add_trace(
                go.Scatter(
                    x=t,
                    y=n_sigma * sigma,
                    mode="lines",
                    line={"color": color, "dash": dash},
                    name=drift_label(name, n_sigma),
                ),
                row=1,
                col=1,
            )


def _markdown_table_html(md: str) -> str:
    """The first Markdown table of ``md`` as an HTML table (cells escaped)."""
    rows = [ln for ln in md.splitlines() if ln.startswith("|")]
    if len(rows) < 2:
        return ""
    cells = [[html.escape(c.strip()) for c in r.strip("|").split("|")] for r in rows]
    head = "".join(f"<th>{c}</th>" for c in cells[0])
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in cells[2:])
    return f"<table><tr>{head}</tr>{body}</table>"


def write_campaign_html(res, summary_md: str, path: str | Path, metric: str,
                        threshold_m: float = ESCAPE_THRESHOLD_M) -> Path:  # fmt: skip
    """Write the campaign's interactive page to ``path``; needs Plotly."""
    fig = campaign_figure(res, metric, threshold_m)
    c = res.campaign
    state = "complete" if res.complete else f"PARTIAL: {res.n_rows} of {c.n_runs} runs"
    plot = (
        figure_div(fig, "qn-campaign")
        if fig is not None
        else "<p>No numeric parameter varies: no curve to draw.</p>"
    )
    main_table = summary_md.split("\n## ")[0]
    body = (
        f"<h1>Campaign {html.escape(c.name)}</h1><p class='meta'>{html.escape(c.description)}</p>"
        f"<p class='meta'>{res.n_rows} runs ({html.escape(state)}); {c.n_points} grid points x "
        f"{c.seeds_per_point} seeds; campaign seed {c.seed}.</p>{plot}"
        f"<h2>Summary</h2><p class='meta'>median [5th, 95th percentile] (n = runs with a value)"
        f"</p>{_markdown_table_html(main_table)}"
    )
    return write_page(path, f"Campaign {c.name}", body, plotly=fig is not None)
