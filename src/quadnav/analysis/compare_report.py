"""``compare.html``: the strategies of ``quadnav compare`` side by side, one offline page.

Per run (strategy x seed) it keeps only what it draws (:class:`RunTrace`, a few arrays), so a
comparison does not hold every flight in memory. The page has the distance from the path and the
position estimation error of every run on one shared time axis (zoom one panel, both follow),
colour per strategy and dash per seed, the outages and accelerometer mode of the longest run of
the first seed as bands, a per-run table (end reason and metrics), and the strategies' table.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .metrics import distance_to_polyline
from .report import MAX_POINTS, _stride, page
from .style import BANDS, OUTAGE_ALPHA, RIBBON_ALPHA, RIBBON_HEIGHT, band_intervals

STRATEGY_COLORS = ("#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#17becf")
SEED_DASHES = ("solid", "dash", "dot", "dashdot", "longdash")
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


def compare_figure(traces: list[RunTrace]):
    """Two panels on one time axis: distance from the path, position estimation error."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    fig = make_subplots(
        rows=2,
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.07,
        subplot_titles=("distance from the path [m]", "position estimation error [m]"),
    )
    strategies = list(dict.fromkeys(t.strategy for t in traces))
    seeds = list(dict.fromkeys(t.seed for t in traces))
    for t in traces:
        color = STRATEGY_COLORS[strategies.index(t.strategy) % len(STRATEGY_COLORS)]
        dash = SEED_DASHES[seeds.index(t.seed) % len(SEED_DASHES)]
        name = f"{t.strategy}, seed {t.seed}" + (
            "" if t.end_reason == "completed" else f" ({t.end_reason})"
        )
        for row, y in ((1, t.path_distance_m), (2, t.estimation_error_m)):
            fig.add_trace(
                go.Scatter(
                    x=t.time_s,
                    y=y,
                    mode="lines",
                    name=name,
                    legendgroup=name,
                    showlegend=row == 1,
                    line={"color": color, "dash": dash, "width": 1.2},
                ),
                row=row,
                col=1,
            )
    # Outages depend on where each vehicle flew (buildings block the sky): the bands are those
    # of the longest run of the first seed, and their legend entry says which run that is.
    first_seed = [t for t in traces if t.seed == seeds[0]]
    first = {seeds[0]: max(first_seed, key=lambda t: t.time_s[-1])}
    shown = set()
    for t in first.values():
        for key in ("outage", "accel"):
            for start, end in t.bands[key]:
                for row, yref in ((1, "y domain"), (2, "y2 domain")):
                    y0, op = (
                        (0.0, OUTAGE_ALPHA)
                        if key == "outage"
                        else (1 - RIBBON_HEIGHT, RIBBON_ALPHA)
                    )
                    fig.add_shape(
                        type="rect",
                        x0=start,
                        x1=end,
                        y0=y0,
                        y1=1.0,
                        xref="x" if row == 1 else "x2",
                        yref=yref,
                        layer="below",
                        fillcolor=BANDS[key][1],
                        opacity=op,
                        line_width=0,
                        name=BANDS[key][0] + f" (seed {t.seed}, {t.strategy})",
                        legendgroup=key,
                        showlegend=key not in shown,
                    )
                    shown.add(key)
    fig.update_yaxes(title_text="distance [m]", rangemode="tozero", row=1, col=1)
    fig.update_yaxes(title_text="error [m]", rangemode="tozero", row=2, col=1)
    fig.update_xaxes(title_text="time [s]", row=2, col=1)
    fig.update_layout(height=720, margin={"l": 10, "r": 10, "t": 40, "b": 10}, hovermode="x")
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
                       path: str | Path) -> Path:  # fmt: skip
    """Write the comparison page to ``path`` (needs Plotly)."""
    fig = compare_figure(traces)
    plot = fig.to_html(
        full_html=False, include_plotlyjs=True, div_id="qn-compare", config={"displaylogo": False}
    )
    seeds = sorted({t.seed for t in traces})
    title = f"quadnav compare: {scenario_name}"
    body = (
        f"<h1>{html.escape(title)}</h1><p class='meta'>strategies on the same seeds "
        f"({', '.join(map(str, seeds))}): the same sensor noise, sky and wind. Colour: strategy;"
        f" dash: seed. Zoom one panel, both follow.</p>{plot}"
        f"<h2>Runs</h2>{_runs_table(traces)}"
        f"<h2>Strategies (means over the seeds; max_path_deviation_m the worst)</h2>"
        f"{_rows_table(rows, columns)}"
    )
    path = Path(path)
    path.write_text(page(title, body), encoding="utf-8")
    return path
