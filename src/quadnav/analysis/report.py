"""The interactive flight review: one self-contained HTML file per run (``report.html``).

Built with Plotly (``pip install "quadnav[report]"``). The file embeds plotly.js once, so it
opens offline from disk with no server. Its parts:

* the path: 3-D (with the world's buildings and bridge decks), top (x-y) and side (x-z) views;
* the timeline, one figure whose panels share the time axis (zooming one zooms all): position
  errors with the filter's +-3 sigma, satellites and DOP, NEES and NIS against chi-square
  bounds, motor speeds with their limits and saturation, and the events; the GPS outages, the
  accelerometer mode and the failsafe are shaded bands, each with a legend entry, and a GNSS
  threat and the filter's flags on the fixes are ribbons along the bottom (``docs/threats.md``);
* the events as a table, the metrics, and the scenario as run (its resolved TOML).

:func:`write_index` writes an ``index.html`` linking several reports (``quadnav reproduce``).
The page catches JavaScript errors (and ``console.error``) and shows them in a red banner
(``#qn-errors``); the browser test reads that element.
"""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..navigation.modes import MODE_ACCEL
from ..sim.results import TERMINAL_EVENTS
from .metrics import distance_to_polyline
from .style import (
    BANDS,
    ERROR_COLORS,
    GNSS_BANDS,
    GNSS_RIBBON_ALPHA,
    OBSTACLE_COLORS,
    OUTAGE_ALPHA,
    RIBBON_ALPHA,
    RIBBON_HEIGHT,
    band_intervals,
    band_label,
    gnss_band_intervals,
    gnss_band_label,
    obstacles,
    satellite_bins,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import SimulationResult

#: Most samples drawn per time-series trace; longer logs are drawn every k-th sample.
MAX_POINTS = 4000
#: Width [s] of the bins of the satellite panel (:func:`quadnav.analysis.style.satellite_bins`).
SATELLITE_BIN_S = 1.0
#: Line colours of the motors and the event kinds: none of them a band colour.
MOTOR_COLORS = ("#1f77b4", "#2ca02c", "#9467bd", "#8c564b")
EVENT_COLORS = ("#000000", "#9467bd", "#17becf", "#8c564b", "#e377c2", "#1f77b4")
#: Element ids of the report's figures (the browser test looks them up).
PATH_DIV = "qn-path"
TIMELINE_DIV = "qn-timeline"
#: Timeline panels, top to bottom.
TIMELINE_PANELS = (
    "position error [m]",
    "satellites, DOP",
    "NEES, NIS",
    "motor speed [rad/s]",
    "events",
)


class ReportUnavailable(ImportError):
    """Plotly is not installed; the message says how to install it."""


def _plotly():
    try:
        import plotly.graph_objects as go
        from plotly.subplots import make_subplots
    except ImportError as err:
        raise ReportUnavailable("report.html needs Plotly: pip install 'quadnav[report]'") from err
    return go, make_subplots


def report_available() -> bool:
    """True when Plotly can be imported (the report can be written)."""
    try:
        _plotly()
    except ReportUnavailable:
        return False
    return True


# ------------------------------------------------------------------------------ data helpers
def _stride(n: int, max_points: int = MAX_POINTS) -> int:
    """Step between drawn samples so that at most ``max_points`` of ``n`` are drawn."""
    return max(1, math.ceil((n - 1) / max_points))  # 12,001 samples of 120 s: every 3rd


def box_faces(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float):
    """Vertices ``(8, 3)`` and triangles ``(12, 3)`` of an axis-aligned box [m]."""
    v = np.array(
        [[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)], dtype=np.float64
    )
    tri = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],  # bottom
            [4, 5, 7],
            [4, 7, 6],  # top
            [0, 1, 5],
            [0, 5, 4],  # y = y0
            [2, 3, 7],
            [2, 7, 6],  # y = y1
            [0, 2, 6],
            [0, 6, 4],  # x = x0
            [1, 3, 7],
            [1, 7, 5],  # x = x1
        ]
    )
    return v, tri


# ------------------------------------------------------------------------------ the path
def path_figure(res: SimulationResult):
    """3-D path, top and side views, with the world's obstacles. Returns a Plotly figure."""
    go, make_subplots = _plotly()
    fig = make_subplots(
        rows=1,
        cols=3,
        specs=[[{"type": "scene"}, {"type": "xy"}, {"type": "xy"}]],
        subplot_titles=("3-D path", "top view (x-y)", "side view (x-z)"),
        column_widths=(0.4, 0.3, 0.3),
        horizontal_spacing=0.06,
    )
    k = _stride(len(res.time))
    pos, ref = res.state[::k, :3], res.reference[::k, :3]
    est = res.estimate[::k, :3]
    accel = res.mode[::k] == MODE_ACCEL
    lines = (
        ("desired", ref, {"color": "black", "dash": "dash", "width": 2}),
        ("actual (truth)", pos, {"color": "#1f77b4", "width": 3}),
        ("estimate", est, {"color": "#2ca02c", "width": 1.5}),
        (
            BANDS["accel"][0],
            np.where(accel[:, None], pos, np.nan),
            {"color": BANDS["accel"][1], "width": 5},
        ),
    )
    for name, p, line in lines:
        group = name
        fig.add_trace(
            go.Scatter3d(
                x=p[:, 0],
                y=p[:, 1],
                z=p[:, 2],
                mode="lines",
                name=name,
                line=line,
                legendgroup=group,
            ),
            row=1,
            col=1,
        )
        for col, (i, j) in ((2, (0, 1)), (3, (0, 2))):
            fig.add_trace(
                go.Scatter(
                    x=p[:, i],
                    y=p[:, j],
                    mode="lines",
                    name=name,
                    showlegend=False,
                    legendgroup=group,
                    line={**line, "width": min(line["width"], 2.5)},
                ),
                row=1,
                col=col,
            )
    shown = set()
    for kind, (x0, x1, y0, y1, z0, z1) in obstacles(res):
        color = OBSTACLE_COLORS[kind]
        v, tri = box_faces(x0, x1, y0, y1, z0, z1)
        fig.add_trace(
            go.Mesh3d(
                x=v[:, 0],
                y=v[:, 1],
                z=v[:, 2],
                i=tri[:, 0],
                j=tri[:, 1],
                k=tri[:, 2],
                color=color,
                opacity=0.35,
                name=f"{kind}s",
                legendgroup=kind,
                showlegend=kind not in shown,
                flatshading=True,
                hoverinfo="name",
            ),
            row=1,
            col=1,
        )
        shown.add(kind)
        for col, (a0, a1, b0, b1) in ((2, (x0, x1, y0, y1)), (3, (x0, x1, z0, z1))):
            fig.add_trace(
                go.Scatter(
                    x=[a0, a1, a1, a0, a0],
                    y=[b0, b0, b1, b1, b0],
                    fill="toself",
                    mode="lines",
                    line={"color": color, "width": 1},
                    opacity=0.45,
                    name=f"{kind}s",
                    legendgroup=kind,
                    showlegend=False,
                    hoverinfo="name",
                ),
                row=1,
                col=col,
            )
    fig.update_scenes(
        aspectmode="data",
        # From the south-west, as the PNGs; the centre moved so the z title on the left of the
        # box stays inside the scene (it was clipped at the scene's edge).
        camera_eye={"x": -2.0, "y": -2.0, "z": 1.3},
        camera_center={"x": -0.15, "y": 0.15, "z": -0.05},
        xaxis_title="x east [m]",
        yaxis_title="y north [m]",
        zaxis_title="z up [m]",
    )
    fig.update_xaxes(title_text="x east [m]", row=1, col=2)
    fig.update_yaxes(title_text="y north [m]", scaleanchor="x", scaleratio=1, row=1, col=2)
    fig.update_xaxes(title_text="x east [m]", row=1, col=3)
    fig.update_yaxes(title_text="z up [m]", row=1, col=3)
    fig.update_layout(
        height=520,
        margin={"l": 10, "r": 10, "t": 40, "b": 10},
        legend={"orientation": "h", "y": -0.12},
    )
    return fig


# ------------------------------------------------------------------------------ the timeline
def _nis_bounds(dof: np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample two-sided chi-square bounds of one NIS value with ``dof`` degrees of freedom
    (NaN where ``dof`` < 1), from :func:`quadnav.navigation.consistency.chi2_bounds`."""
    from ..navigation.consistency import chi2_bounds

    lo = np.full(dof.shape, np.nan)
    hi = np.full(dof.shape, np.nan)
    for d in np.unique(dof):
        if d >= 1:
            lo[dof == d], hi[dof == d] = chi2_bounds(int(d), 1, confidence)
    return lo, hi


def _axis_refs(fig, row: int) -> tuple[str, str]:
    """``("x3", "y4")``: the references of the primary axes of panel ``row`` (1-based)."""
    sub = fig.get_subplot(row, 1)
    return (
        sub.xaxis.plotly_name.replace("axis", ""),
        sub.yaxis.plotly_name.replace("axis", ""),
    )


def _add_bands(fig, res: SimulationResult, n_rows: int) -> None:
    """Outage spans (full height) and mode ribbons (along the top) on every timeline panel,
    one legend entry each (also for a band the run never entered: its label says "none");
    for a run with a GNSS threat or a filter's alarm, the threat and the flagged fixes as
    ribbons along the bottom (:func:`~quadnav.analysis.style.gnss_band_intervals`)."""
    top = (1.0 - RIBBON_HEIGHT, 1.0, RIBBON_ALPHA)
    bands = [
        (key, spans, band_label(key, spans), BANDS[key][1])
        + ((0.0, 1.0, OUTAGE_ALPHA) if key == "outage" else top)
        for key, spans in band_intervals(res).items()
    ]
    bands += [
        (key, spans, gnss_band_label(key, res), GNSS_BANDS[key][1],
         i * RIBBON_HEIGHT, (i + 1) * RIBBON_HEIGHT, GNSS_RIBBON_ALPHA)
        for i, (key, spans) in enumerate(gnss_band_intervals(res).items())
    ]  # fmt: skip
    refs = [_axis_refs(fig, row) for row in range(1, n_rows + 1)]
    shapes = []
    for key, spans, name, color, y0, y1, opacity in bands:
        first = True
        for xref, yref in refs:
            for start, end in spans or [(0.0, 0.0)]:  # an empty rect keeps the legend entry
                shapes.append(
                    dict(
                        type="rect", x0=start, x1=end, y0=y0, y1=y1, xref=xref,
                        yref=f"{yref} domain", fillcolor=color, opacity=opacity,
                        line_width=0, layer="below", name=name, legendgroup=key,
                        showlegend=first,
                    )
                )  # fmt: skip
                first = False
    # Set at once: Plotly's add_shape validates every shape already there on each call, so a
    # run switching modes a few dozen times took 40 s to draw (295 shapes) one by one.
    fig.update_layout(shapes=list(fig.layout.shapes) + shapes)


def timeline_figure(res: SimulationResult):
    """Errors, satellites and DOP, NEES/NIS, motors and events on one shared time axis."""
    go, make_subplots = _plotly()

    n_rows = len(TIMELINE_PANELS)
    fig = make_subplots(
        rows=n_rows,
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.035,
        row_heights=(0.26, 0.17, 0.2, 0.2, 0.17),
        specs=[[{}], [{"secondary_y": True}], [{}], [{}], [{}]],
        subplot_titles=TIMELINE_PANELS,
    )
    k = _stride(len(res.time))
    t = res.time[::k]
    for panel in (
        _timeline_errors,
        _timeline_satellites,
        _timeline_consistency,
        _timeline_motors,
        _timeline_events,
    ):
        panel(fig, go, res, k, t)
    fig.update_xaxes(title_text="time [s]", row=n_rows, col=1)
    _add_bands(fig, res, n_rows)
    fig.update_layout(
        height=1250,
        margin={"l": 10, "r": 10, "t": 40, "b": 10},
        hovermode="x unified",
        legend={"groupclick": "togglegroup"},
    )
    return fig


def _timeline_errors(fig, go, res: SimulationResult, k: int, t: np.ndarray) -> None:
    """Row 1: tracking, path and estimation errors [m] with the filter's 3-sigma band."""
    pos, ref, est = res.state[::k, :3], res.reference[::k, :3], res.estimate[::k, :3]
    est_err = np.linalg.norm(pos - est, axis=1)
    three_sigma = 3.0 * np.sqrt(np.sum(res.covariance_diag[::k, 0:3], axis=1))
    if np.isfinite(three_sigma).any():
        fig.add_trace(
            go.Scatter(
                x=t,
                y=three_sigma,
                mode="lines",
                line={"width": 0},
                showlegend=False,
                hoverinfo="skip",
                legendgroup="sigma",
            ),
            row=1,
            col=1,
        )
        fig.add_trace(
            go.Scatter(
                x=t,
                y=np.zeros_like(t),
                mode="lines",
                line={"width": 0},
                fill="tonexty",
                fillcolor="rgba(120,120,120,0.3)",
                name="filter's 3\u03c3 of the position error (\u221atrace P)",
                legendgroup="sigma",
                hoverinfo="skip",
            ),
            row=1,
            col=1,
        )
    err_lines = (
        (
            "horizontal tracking error",
            np.linalg.norm(pos[:, :2] - ref[:, :2], axis=1),
            ERROR_COLORS["tracking"],
        ),
        (
            "distance from the path",
            distance_to_polyline(np.ascontiguousarray(pos), res.scenario.trajectory.knots()[1]),
            ERROR_COLORS["path"],
        ),
        ("position estimation error |truth - estimate|", est_err, ERROR_COLORS["estimation"]),
    )
    for name, y, color in err_lines:
        fig.add_trace(
            go.Scatter(x=t, y=y, mode="lines", name=name, line={"color": color, "width": 1.3}),
            row=1,
            col=1,
        )
    fig.update_yaxes(title_text="error [m]", rangemode="tozero", row=1, col=1)


def _timeline_satellites(fig, go, res: SimulationResult, k: int, t: np.ndarray) -> None:
    """Row 2: satellites (a step line of the fewest per bin, the range as a band) and HDOP."""
    edges, lo, hi = satellite_bins(res.time, res.satellites, SATELLITE_BIN_S)
    te = np.append(edges[:-1], edges[-1])
    fig.add_trace(
        go.Scatter(
            x=te,
            y=np.append(hi, hi[-1]),
            mode="lines",
            line={"shape": "hv", "width": 0},
            showlegend=False,
            hoverinfo="skip",
            legendgroup="sats",
        ),
        row=2,
        col=1,
    )
    fig.add_trace(
        go.Scatter(
            x=te,
            y=np.append(lo, lo[-1]),
            mode="lines",
            fill="tonexty",
            fillcolor="rgba(23,190,207,0.25)",
            line={"shape": "hv", "color": "#17becf", "width": 1.5},
            legendgroup="sats",
            name=f"satellites: fewest in each {SATELLITE_BIN_S:g} s (band: range)",
        ),
        row=2,
        col=1,
    )
    fig.add_trace(
        go.Scatter(
            x=[t[0], t[-1]],
            y=[res.scenario.modes.min_satellites] * 2,
            mode="lines",
            line={"color": "black", "dash": "dot", "width": 1},
            name=f"minimum for a fix ({res.scenario.modes.min_satellites})",
        ),
        row=2,
        col=1,
    )
    hdop = res.hdop[::k]
    if np.isfinite(hdop).any():
        fig.add_trace(
            go.Scatter(
                x=t,
                y=hdop,
                mode="lines",
                line={"color": "#9467bd", "width": 1},
                name="HDOP (right axis)",
            ),
            row=2,
            col=1,
            secondary_y=True,
        )
        fig.update_yaxes(title_text="HDOP", rangemode="tozero", row=2, col=1, secondary_y=True)
    fig.update_yaxes(title_text="satellites", rangemode="tozero", row=2, col=1, secondary_y=False)


def _timeline_consistency(fig, go, res: SimulationResult, k: int, t: np.ndarray) -> None:
    """Row 3: NEES per state group and NIS against their 95 % chi-square bounds (one run)."""
    from ..navigation.consistency import NEES_GROUPS, chi2_bounds

    colors = ("#1f77b4", "#2ca02c", "#9467bd")
    for j, group in enumerate(NEES_GROUPS):
        y = res.nees[::k, j]
        if np.isfinite(y).any():
            fig.add_trace(
                go.Scatter(
                    x=t,
                    y=y,
                    mode="lines",
                    line={"color": colors[j], "width": 1},
                    name=f"NEES {group} (3 dof)",
                    visible=True if j == 0 else "legendonly",
                ),
                row=3,
                col=1,
            )
    lo3, hi3 = chi2_bounds(3, 1, 0.95)
    for b, label in ((lo3, "lower"), (hi3, "upper")):
        fig.add_trace(
            go.Scatter(
                x=[t[0], t[-1]],
                y=[b, b],
                mode="lines",
                legendgroup="chi2",
                line={"color": "black", "dash": "dash", "width": 1},
                name="95 % \u03c7\u00b2 bounds, 3 dof",
                showlegend=label == "upper",
            ),
            row=3,
            col=1,
        )
    nis, dof = res.nis[::k], res.nis_dof[::k].astype(np.int64)
    if np.isfinite(nis).any():
        fig.add_trace(
            go.Scatter(
                x=t,
                y=nis,
                mode="markers",
                marker={"size": 3, "color": "#8c564b"},
                name="NIS of the latest update",
                visible="legendonly",
                legendgroup="nis",
            ),
            row=3,
            col=1,
        )
        _, nis_hi = _nis_bounds(dof)
        fig.add_trace(
            go.Scatter(
                x=t,
                y=nis_hi,
                mode="lines",
                visible="legendonly",
                legendgroup="nis",
                line={"color": "#8c564b", "dash": "dot", "width": 1},
                name="NIS 97.5 % \u03c7\u00b2 bound (its dof)",
            ),
            row=3,
            col=1,
        )
    fig.update_yaxes(title_text="NEES, NIS", type="log", row=3, col=1)


def _timeline_motors(fig, go, res: SimulationResult, k: int, t: np.ndarray) -> None:
    """Row 4: the four motor speeds [rad/s], their limits and the samples on a limit."""
    m = res.scenario.motors
    w = res.motor_speeds[::k]
    for j in range(4):
        fig.add_trace(
            go.Scatter(
                x=t,
                y=w[:, j],
                mode="lines",
                line={"width": 1, "color": MOTOR_COLORS[j]},
                name=f"motor {j + 1}",
            ),
            row=4,
            col=1,
        )
    for value, label in ((m.max_speed_radps, "max"), (m.min_speed_radps, "min")):
        fig.add_trace(
            go.Scatter(
                x=[t[0], t[-1]],
                y=[value, value],
                mode="lines",
                legendgroup="mlim",
                line={"color": "black", "dash": "dash", "width": 1},
                name="motor speed limits",
                showlegend=label == "max",
            ),
            row=4,
            col=1,
        )
    sat = _saturated(res.motor_speeds, m.min_speed_radps, m.max_speed_radps)[::k]
    fig.add_trace(
        go.Scatter(
            x=t[sat],
            y=np.full(int(sat.sum()), m.max_speed_radps),
            mode="markers",
            marker={"symbol": "line-ns-open", "size": 8, "color": "#d62728"},
            name=f"a motor on a limit ({100 * res.saturation_fraction:.2g} % of control steps)",
        ),
        row=4,
        col=1,
    )
    fig.update_yaxes(title_text="speed [rad/s]", row=4, col=1)


def _timeline_events(fig, go, res: SimulationResult, k: int, t: np.ndarray) -> None:
    """Row 5: one marker row per event kind; mode switches and run-ending events as lines."""
    kinds = sorted({e.kind for e in res.events})
    for i, kind in enumerate(kinds):
        ev = res.events_of(kind)
        fig.add_trace(
            go.Scatter(
                x=[e.time_s for e in ev],
                y=[kind] * len(ev),
                mode="markers",
                marker={
                    "symbol": "diamond",
                    "size": 9,
                    "color": EVENT_COLORS[i % len(EVENT_COLORS)],
                },
                name=f"event: {kind}",
                text=[e.describe() for e in ev],
                hoverinfo="text",
            ),
            row=5,
            col=1,
        )
    for e in res.events:
        if e.kind == "mode_switch" or e.kind in TERMINAL_EVENTS:
            for row in range(1, len(TIMELINE_PANELS)):
                fig.add_vline(
                    x=e.time_s, line={"color": "#444", "dash": "dot", "width": 1}, row=row, col=1
                )
    fig.update_yaxes(title_text="event", row=5, col=1)


def _saturated(omega_radps: np.ndarray, lo: float, hi: float, tol: float = 1e-6) -> np.ndarray:
    """Samples (N,) at which any motor's logged speed is on a limit [rad/s], within ``tol``
    relative. The loop counts saturation per control step; this is what the log shows."""
    span = tol * max(hi, 1.0)
    return np.any((omega_radps >= hi - span) | (omega_radps <= lo + span), axis=1)


# ------------------------------------------------------------------------------ the page
_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:1.2em auto;
  max-width:1500px;padding:0 1em;color:#222}
h1{font-size:1.5em;margin-bottom:.2em}
h2{font-size:1.15em;border-bottom:1px solid #ddd;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em}
td,th{border:1px solid #ddd;padding:2px 8px;text-align:left}
th{background:#f4f4f4} .meta{color:#555}
pre{background:#f7f7f7;padding:.8em;overflow:auto;max-height:30em;font-size:.8em}
#qn-errors{display:none;background:#fdd;border:1px solid #d62728;padding:.5em;margin:.5em 0}
details summary{cursor:pointer;font-weight:600}
"""

_ERROR_TRAP = """<script>
window.qnErrors=[];
function qnShow(m){window.qnErrors.push(m);var d=document.getElementById('qn-errors');
if(d){d.style.display='block';d.textContent+='JavaScript error: '+m+'\\n';}}
window.addEventListener('error',function(e){qnShow(e.message||String(e));});
window.addEventListener('unhandledrejection',function(e){qnShow(String(e.reason));});
(function(){var ce=console.error;console.error=function(){
qnShow(Array.prototype.join.call(arguments,' '));return ce.apply(console,arguments);};})();
</script>"""


def _table(rows: list[tuple[str, str]], head: tuple[str, str]) -> str:
    body = "".join(f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td></tr>" for a, b in rows)
    return f"<table><tr><th>{head[0]}</th><th>{head[1]}</th></tr>{body}</table>"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _events_html(res: SimulationResult, limit: int = 500) -> str:
    if not res.events:
        return "<p>No events.</p>"
    rows = "".join(
        f"<tr><td>{e.time_s:.2f}</td><td>{html.escape(e.kind)}</td><td>{html.escape(e.describe())}</td></tr>"
        for e in res.events[:limit]
    )
    more = len(res.events) - limit + res.events_dropped
    note = f"<p>{more} more events not listed (see metrics.json).</p>" if more > 0 else ""
    return f"<table><tr><th>t [s]</th><th>kind</th><th>what</th></tr>{rows}</table>{note}"


def page(title: str, body: str) -> str:
    """A whole HTML document around ``body``: the style sheet and the JavaScript error trap."""
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style>{_ERROR_TRAP}</head>"
        f"<body><div id='qn-errors'></div>{body}</body></html>\n"
    )


def report_html(res: SimulationResult, title: str | None = None) -> str:
    """The flight review of ``res`` as one self-contained HTML document (plotly.js inlined)."""
    path = path_figure(res)
    timeline = timeline_figure(res)
    config = {"displaylogo": False, "responsive": True}
    path_div = path.to_html(full_html=False, include_plotlyjs=True, div_id=PATH_DIV, config=config)
    time_div = timeline.to_html(
        full_html=False, include_plotlyjs=False, div_id=TIMELINE_DIV, config=config
    )
    sc = res.scenario
    title = title or f"quadnav flight review: {sc.name}"
    k = _stride(len(res.time))
    m = res.metrics()
    status = "completed" if res.completed else f"ended early: {res.end_reason}"
    names = {key: label.split(" (")[0] for key, (label, _) in {**BANDS, **GNSS_BANDS}.items()}
    spans = "; ".join(
        f"{names[key]}: " + (", ".join(f"{a:.1f}-{b:.1f} s" for a, b in v) if v else "none")
        for key, v in {**band_intervals(res), **gnss_band_intervals(res)}.items()
    )
    body = f"""
<h1>{html.escape(title)}</h1>
<p class='meta'>scenario <b>{html.escape(sc.name)}</b>, seed {res.seed},
{res.time[-1]:.1f} s flown of {sc.physics.duration_s:g} s ({html.escape(status)}),
estimator {html.escape(sc.estimator.strategy)}.
{html.escape(sc.description)}</p>
<p class='meta'>{html.escape(spans)}.</p>
<h2>Path</h2>{path_div}
<h2>Timeline</h2>
<p class='meta'>Zoom on any panel (drag, double-click to reset): all panels share the time axis.
Click a legend entry to hide or show it (greyed entries start hidden). One logged sample in
{k} is drawn ({sc.log.rate_hz / k:.3g} Hz); the events are exact.</p>
{time_div}
<h2>Events</h2>{_events_html(res)}
<h2>Metrics</h2>{_table([(key, _fmt(v)) for key, v in m.items()], ("metric", "value"))}
<h2>Scenario as run</h2>
<details><summary>scenario.toml (resolved; loading it gives the same scenario)</summary>
<pre>{html.escape(sc.to_toml())}</pre></details>
"""
    return page(title, body)


def write_report(res: SimulationResult, path: str | Path, title: str | None = None) -> Path:
    """Write :func:`report_html` of ``res`` to ``path``. Raises :class:`ReportUnavailable`
    without Plotly."""
    path = Path(path)
    path.write_text(report_html(res, title), encoding="utf-8")
    return path


def write_index(
    entries: list[tuple[str, str, str]], path: str | Path, title: str, extra_html: str = ""
) -> Path:
    """An ``index.html`` linking reports: ``entries`` are ``(label, href, description)``,
    ``href`` relative to the index. ``extra_html`` goes below the list (e.g. figures)."""
    items = "".join(
        f"<li><a href='{html.escape(href)}'>{html.escape(label)}</a> {html.escape(desc)}</li>"
        for label, href, desc in entries
    )
    body = f"<h1>{html.escape(title)}</h1><ul>{items}</ul>{extra_html}"
    path = Path(path)
    path.write_text(page(title, body), encoding="utf-8")
    return path
