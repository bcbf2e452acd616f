"""``compare.html``: the strategies of ``quadnav compare`` side by side, one offline page.

Per run (strategy x seed) it keeps only what it draws (:class:`RunTrace`, a few arrays), so a
comparison does not hold every flight in memory. The page draws, on one shared time axis (zoom
one panel, all follow; a spike line and a unified hover in each): every run's distance from the
path and position estimation error together in the top row, each strategy its own colour and
marker (the markers of two strategies at different times, so that both show where their lines
coincide), each seed its own dash; then a row per run, with that run's own
GPS outages (a red span) and accelerometer mode (a ribbon): the outages depend on where each
vehicle flew, since buildings block the sky. Then a per-run table (end reason and metrics) and
the strategies' table.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .metrics import distance_to_polyline
from .style import BANDS, OUTAGE_ALPHA, RIBBON_ALPHA, RIBBON_HEIGHT, band_intervals
from .timeline import MAX_POINTS, _stride
from .webpage import figure_div, write_page

STRATEGY_COLORS = ("#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#17becf")
SEED_DASHES = ("solid", "dash", "dot", "dashdot", "longdash")
STRATEGY_MARKERS = ("circle", "square", "triangle-up", "diamond", "x")
#: Markers drawn per line (enough to tell the strategies apart, few enough not to hide it).
MARKERS_PER_LINE = 24
#: Element id of the figure (the browser test looks it up).
COMPARE_DIV = "qn-compare"
#: Height [px] of the top row and of each run's row.
TOP_PX = 260
RUN_PX = 120
#: Metrics in the per-run table, in order.
RUN_METRICS = (
    "rms_horizontal_tracking_error_m",
    "max_path_deviation_m",
    "position_error_end_of_outage_m",
    "time_in_accelerometer_mode_s",
)


@dataclass(frozen=True)
class RunTrace:
    """What the comparison draws of one run: times [s], distance from the path [m], position
    estimation error [m], band intervals, end reason and a few metrics."""

    strategy: str
    seed: int
    time_s: np.ndarray
    path_distance_m: np.ndarray
    estimation_error_m: np.ndarray
    bands: dict[str, list[tuple[float, float]]]
    end_reason: str
    metrics: dict[str, Any]

    @classmethod
    def of(cls, strategy: str, seed: int, res) -> RunTrace:
        k = _stride(len(res.time), MAX_POINTS // 2)
        pos = np.ascontiguousarray(res.state[::k, :3])
        m = res.metrics()
        return cls(
            strategy=strategy,
            seed=int(seed),
            time_s=res.time[::k].copy(),
            path_distance_m=distance_to_polyline(pos, res.scenario.trajectory.knots()[1]),
            estimation_error_m=np.linalg.norm(pos - res.estimate[::k, :3], axis=1),
            bands=band_intervals(res),
            end_reason=res.end_reason,
            metrics={key: m[key] for key in RUN_METRICS},
        )


def _style(strategies: list[str], seeds: list[int], t: RunTrace) -> dict:
    """Colour and marker by strategy, dash by seed. The markers sit at different times for
    each strategy, so two strategies whose lines coincide still show both."""
    i, j = strategies.index(t.strategy), seeds.index(t.seed)
    n = t.time_s.size
    size = np.zeros(n, dtype=np.uint8)
    step = max(1, n // MARKERS_PER_LINE)
    size[(i * step) // max(len(strategies), 1) :: step] = 7
    return {
        "line": {
            "color": STRATEGY_COLORS[i % len(STRATEGY_COLORS)],
            "dash": SEED_DASHES[j % len(SEED_DASHES)],
            "width": 1.3,
        },
        "marker": {"symbol": STRATEGY_MARKERS[i % len(STRATEGY_MARKERS)], "size": size},
    }


def run_label(t: RunTrace) -> str:
    """``"fused-ekf, seed 3"`` (and how it ended, when not completed)."""
    end = "" if t.end_reason == "completed" else f" ({t.end_reason})"
    return f"{t.strategy}, seed {t.seed}{end}"


def _run_bands(t: RunTrace, row: int, first: set, refs) -> list[dict]:
    """The outage spans and accelerometer-mode ribbons of run ``t`` on its row's panels."""
    shapes = []
    for key in ("outage", "accel", "failsafe"):
        y0, op = (0.0, OUTAGE_ALPHA) if key == "outage" else (1 - RIBBON_HEIGHT, RIBBON_ALPHA)
        for start, end in t.bands.get(key, []):
            for xref, yref in refs:
                shapes.append(
                    dict(
                        type="rect", x0=start, x1=end, y0=y0, y1=1.0, xref=xref,
                        yref=f"{yref} domain", layer="below", fillcolor=BANDS[key][1],
                        opacity=op, line_width=0, name=BANDS[key][0] + " (each run its own)",
                        legendgroup=key, showlegend=key not in first,
                    )
                )  # fmt: skip
                first.add(key)
    return shapes


def compare_figure(traces: list[RunTrace]):
    """The top row (every run's distance from the path and estimation error) and a row per
    run with its own bands, all on one time axis."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    n = len(traces)
    titles = ["all runs: distance from the path [m]", "all runs: position estimation error [m]"]
    for t in traces:
        titles += [f"{run_label(t)}: distance from the path", "estimation error"]
    height = TOP_PX + RUN_PX * n + 60 * (n + 1) + 60
    fig = make_subplots(
        rows=n + 1, cols=2, shared_xaxes="all", horizontal_spacing=0.07,
        vertical_spacing=min(0.08, 60 / height), row_heights=[TOP_PX / RUN_PX] + [1.0] * n,
        subplot_titles=titles,
    )  # fmt: skip
    strategies = list(dict.fromkeys(t.strategy for t in traces))
    seeds = list(dict.fromkeys(t.seed for t in traces))
    shapes: list[dict] = []
    first: set = set()
    for i, t in enumerate(traces):
        style, name = _style(strategies, seeds, t), run_label(t)
        for col, y in ((1, t.path_distance_m), (2, t.estimation_error_m)):
            common = dict(x=t.time_s.astype(np.float32), y=np.asarray(y, dtype=np.float32),
                          name=name, legendgroup=name, **style)  # fmt: skip
            fig.add_trace(go.Scatter(mode="lines+markers", showlegend=col == 1, **common), 1, col)
            row = {**common, "marker": None}
            fig.add_trace(go.Scatter(mode="lines", showlegend=False, **row), i + 2, col)
        refs = [
            (sub.xaxis.plotly_name.replace("axis", ""), sub.yaxis.plotly_name.replace("axis", ""))
            for sub in (fig.get_subplot(i + 2, 1), fig.get_subplot(i + 2, 2))
        ]
        shapes += _run_bands(t, i + 2, first, refs)
    fig.update_layout(shapes=shapes)
    fig.update_yaxes(rangemode="tozero", title_font={"size": 11}, tickfont={"size": 10})
    fig.update_yaxes(title_text="distance [m]", row=1, col=1)
    fig.update_yaxes(title_text="error [m]", row=1, col=2)
    for r in range(2, n + 2):
        fig.update_yaxes(title_text="[m]", row=r, col=1)
    fig.update_xaxes(showspikes=True, spikemode="across", spikesnap="cursor", spikethickness=1,
                     spikecolor="#555", spikedash="dot", showticklabels=True,
                     tickfont={"size": 10})  # fmt: skip
    for col in (1, 2):
        fig.update_xaxes(title_text="time [s]", row=n + 1, col=col)
    for a in fig.layout.annotations:
        a.update(font={"size": 12})
    fig.update_layout(
        height=height, template="plotly_white", hovermode="x unified",
        margin={"l": 60, "r": 250, "t": 40, "b": 40},
        legend={"x": 1.01, "y": 1.0, "yref": "paper", "yanchor": "top", "font": {"size": 10},
                "groupclick": "togglegroup", "title": {"text": "colour and marker: strategy;"
                "<br>dash: seed", "font": {"size": 10}}},
    )  # fmt: skip
    return fig


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.3g}"
    return str(v)


def _runs_table(traces: list[RunTrace]) -> str:
    head = ["strategy", "seed", "end", *RUN_METRICS]
    rows = "".join(
        "<tr>"
        + "".join(
            f"<td>{html.escape(_fmt(c))}</td>"
            for c in (t.strategy, t.seed, t.end_reason, *(t.metrics[m] for m in RUN_METRICS))
        )
        + "</tr>"
        for t in traces
    )
    return "<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + f"</tr>{rows}</table>"


def _rows_table(rows: list[dict[str, Any]], columns) -> str:
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(r[c]))}</td>" for c in columns) + "</tr>"
        for r in rows
    )
    return "<table><tr>" + "".join(f"<th>{c}</th>" for c in columns) + f"</tr>{body}</table>"


def write_compare_html(scenario_name: str, traces: list[RunTrace], rows, columns,
                       path: str | Path, plotly_dir: str | Path | None = None) -> Path:  # fmt: skip
    """Write the comparison page to ``path`` (needs Plotly), loading the folder's one copy of
    plotly.js (:func:`quadnav.analysis.webpage.write_page`)."""
    fig = compare_figure(traces)
    seeds = sorted({t.seed for t in traces})
    title = f"quadnav compare: {scenario_name}"
    body = (
        f"<h1>{html.escape(title)}</h1><p class='meta'>strategies on the same seeds "
        f"({', '.join(map(str, seeds))}): the same sensor noise, sky and wind. Each strategy "
        "has its own colour and marker, each seed its own dash. Top row: every run; below, "
        "a row per run with that run's own GPS outages and accelerometer mode (they depend "
        "on where it flew). "
        "Zoom one panel and all follow; click a legend entry to hide that run everywhere.</p>"
        f"{figure_div(fig, COMPARE_DIV)}"
        f"<h2>Runs</h2>{_runs_table(traces)}"
        f"<h2>Strategies (means over the seeds; max_path_deviation_m the worst)</h2>"
        f"{_rows_table(rows, columns)}"
    )
    return write_page(path, title, body, plotly_dir=plotly_dir)
