"""The interactive flight review: one HTML page per run (``report.html``).

Built with Plotly (``pip install "quadnav[report]"``). The page loads plotly.js from one copy
beside it (``plotly.min.js``, :mod:`quadnav.analysis.webpage`; shared by every page of the
folder), so it opens offline from disk with no server. Its parts, top to bottom:

* **what went wrong**: one row per kind of trouble (outages, alarms, failsafes, rejected
  measurements, collisions, saturated motors) with its count and merged spells
  (:mod:`quadnav.analysis.findings`);
* **the path**: 3-D (with the world's buildings and bridge decks), top (x-y) and side (x-z)
  views, padded so the path never lies on the frame; a marker follows the timeline's cursor;
* **the timeline** (:mod:`quadnav.analysis.timeline`): position, errors with the filter's 3
  sigma, velocity, attitude and rates against their set-points, the ideal IMU, aid states,
  satellites and HDOP, NEES and the NIS test ratio, each motor's normalised output, events;
  one linked time axis and a cursor line down every panel (hover any panel, or the path);
* **the IMU spectrum** (Welch PSD), the events as a table, the metrics and the scenario as
  run (its resolved TOML).

:func:`write_index` writes an ``index.html`` linking several reports (``quadnav reproduce``).
The page catches JavaScript errors (and ``console.error``) and shows them in a red banner
(``#qn-errors``); the browser test reads that element.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..navigation.modes import MODE_ACCEL
from .findings import findings, findings_html
from .panels import column_domains, figure_of, subplot_titles
from .style import (
    BANDS,
    GNSS_BANDS,
    OBSTACLE_COLORS,
    RIBBON_HEIGHT,
    obstacles,
    padded_range,
)
from .timeline import (
    MAX_POINTS,
    PANELS,
    _stride,
    axis_refs,
    imu_spectrum_spec,
    timeline_figure,
    timeline_panels,
    timeline_spec,
)
from .webpage import figure_div, page, plotly_head, write_page

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import SimulationResult

#: What other modules used from here before the timeline and the page shell moved out.
_axis_refs = axis_refs
__all__ = [
    "BANDS",
    "GNSS_BANDS",
    "MAX_POINTS",
    "RIBBON_HEIGHT",
    "page",
    "path_figure",
    "report_html",
    "timeline_figure",
    "timeline_panels",
    "write_index",
    "write_report",
]

#: Element ids of the report's parts (the browser test looks them up).
PATH_DIV = "qn-path"
TIMELINE_DIV = "qn-timeline"
SPECTRUM_DIV = "qn-spectrum"
FINDINGS_ID = "qn-findings"
#: Most samples drawn per line of the path views.
PATH_POINTS = MAX_POINTS // 2
#: Every timeline panel the review can have (a run has those of
#: :func:`~quadnav.analysis.timeline.timeline_panels`).
TIMELINE_PANELS = tuple(PANELS)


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
def _extent(res: SimulationResult, paths) -> list[tuple[float, float]]:
    """``[(lo, hi)]`` per axis [m] of the drawn paths and the obstacles (NaN ignored)."""
    pts = np.concatenate([np.asarray(p, dtype=float) for p in paths])
    boxes = [b for _, b in obstacles(res)]
    out = []
    for j in range(3):
        v = pts[:, j][np.isfinite(pts[:, j])]
        lo = float(v.min()) if v.size else 0.0
        hi = float(v.max()) if v.size else 1.0
        for b in boxes:
            lo, hi = min(lo, b[2 * j]), max(hi, b[2 * j + 1])
        out.append((lo, hi))
    return out


#: Where each trace of a view goes: the 3-D scene, the top view (x-y), the side view (x-z).
_VIEWS = ({"scene": "scene"}, {"xaxis": "x", "yaxis": "y"}, {"xaxis": "x2", "yaxis": "y2"})


def _obstacle_traces(res: SimulationResult) -> list[dict]:
    """The world's buildings and bridge decks: boxes in 3-D, outlines in the top and side
    views, one legend entry per kind."""
    shown, out = set(), []
    for kind, (x0, x1, y0, y1, z0, z1) in obstacles(res):
        color = OBSTACLE_COLORS[kind]
        v, tri = box_faces(x0, x1, y0, y1, z0, z1)
        out.append(
            {
                "type": "mesh3d",
                "x": v[:, 0],
                "y": v[:, 1],
                "z": v[:, 2],
                "i": tri[:, 0],
                "j": tri[:, 1],
                "k": tri[:, 2],
                "color": color,
                "opacity": 0.35,
                "name": f"{kind}s",
                "legendgroup": kind,
                "showlegend": kind not in shown,
                "flatshading": True,
                "hoverinfo": "name",
                **_VIEWS[0],
            }
        )
        shown.add(kind)
        for view, (a0, a1, b0, b1) in ((1, (x0, x1, y0, y1)), (2, (x0, x1, z0, z1))):
            out.append(
                {
                    "type": "scatter",
                    "x": [a0, a1, a1, a0, a0],
                    "y": [b0, b0, b1, b1, b0],
                    "fill": "toself",
                    "mode": "lines",
                    "line": {"color": color, "width": 1},
                    "opacity": 0.45,
                    "name": f"{kind}s",
                    "legendgroup": kind,
                    "showlegend": False,
                    "hoverinfo": "name",
                    **_VIEWS[view],
                }
            )
    return out


def _cursor_traces(p0) -> list[dict]:
    """The marker that shows where the vehicle was at the timeline's cursor, in each view
    (``meta="qn-cursor"``: the page's script moves them)."""
    marker = {
        "color": "#d62728",
        "size": 7,
        "symbol": "circle",
        "line": {"width": 1, "color": "white"},
    }
    common = {
        "mode": "markers",
        "name": "cursor",
        "meta": "qn-cursor",
        "showlegend": False,
        "hoverinfo": "skip",
    }
    x, y, z = ([v] for v in p0)
    return [
        {
            "type": "scatter3d",
            "x": x,
            "y": y,
            "z": z,
            "marker": {**marker, "size": 4},
            **common,
            **_VIEWS[0],
        },
        {"type": "scatter", "x": x, "y": y, "marker": marker, **common, **_VIEWS[1]},
        {"type": "scatter", "x": x, "y": z, "marker": marker, **common, **_VIEWS[2]},
    ]


def path_figure(res: SimulationResult):
    """3-D path, top and side views, with the world's obstacles. Returns a Plotly figure."""
    return figure_of(path_spec(res))


def path_spec(res: SimulationResult) -> dict:
    """:func:`path_figure` as the figure's dict (what the page writes)."""
    # Half the timeline's samples, as float32: a path needs fewer points than a time series,
    # and these were half of the page (1.47 MB of fig9's 2.75).
    k = _stride(len(res.time), PATH_POINTS)
    with np.errstate(over="ignore"):  # a diverged flight's 1e300 is infinity in float32
        pos = res.state[::k, :3].astype(np.float32)
        ref = res.reference[::k, :3].astype(np.float32)
        est = res.estimate[::k, :3].astype(np.float32)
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
    t = res.time[::k].astype(np.float32)
    hover = "%{fullData.name}<br>t = %{customdata:.2f} s<extra></extra>"
    data = []
    for name, p, line in lines:
        common = {"mode": "lines", "name": name, "legendgroup": name, "customdata": t}
        common["hovertemplate"] = hover
        data.append(
            {"type": "scatter3d", "x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "line": line}
            | common
            | _VIEWS[0]
        )
        for view, (i, j) in ((1, (0, 1)), (2, (0, 2))):
            flat = {"type": "scatter", "x": p[:, i], "y": p[:, j], "showlegend": False}
            flat["line"] = {**line, "width": min(line["width"], 2.5)}
            data.append(flat | common | _VIEWS[view])
    data += _obstacle_traces(res) + _cursor_traces(res.state[0, :3])
    (x0, x1), (y0, y1), (z0, z1) = _extent(res, (pos, ref, est))
    x_axis = {"title": {"text": "x east [m]"}, "range": padded_range(x0, x1)}
    (c1, c2, c3) = column_domains((0.4, 0.3, 0.3), 0.06)
    layout = {
        "scene": {
            "domain": {"x": c1, "y": [0.0, 1.0]},
            "aspectmode": "data",
            # From the south-west, as the PNGs; the centre moved so the z title on the left of
            # the box stays inside the scene (it was clipped at the scene's edge).
            "camera": {
                "eye": {"x": -2.2, "y": -2.2, "z": 1.4},
                "center": {"x": -0.22, "y": 0.22, "z": -0.05},
            },
            # few ticks: a flat scene (fig8: 80 m by 16 m high) packed its z labels into one
            "xaxis": {"nticks": 6, "title": {"text": "x east [m]"}},
            "yaxis": {"nticks": 5, "title": {"text": "y north [m]"}},
            "zaxis": {"nticks": 4, "title": {"text": "z up [m]"}},
        },
        "xaxis": {"anchor": "y", "domain": c2, **x_axis},
        "yaxis": {
            "anchor": "x",
            "domain": [0.0, 1.0],
            "title": {"text": "y north [m]"},
            "range": padded_range(y0, y1),
            "scaleanchor": "x",
            "scaleratio": 1,
            "constrain": "domain",
        },
        "xaxis2": {"anchor": "y2", "domain": c3, **x_axis},
        "yaxis2": {
            "anchor": "x2",
            "domain": [0.0, 1.0],
            "title": {"text": "z up [m]"},
            "range": padded_range(z0, z1),
        },
        "annotations": subplot_titles(
            ("3-D path", "top view (x-y)", "side view (x-z)"), (c1, c2, c3)
        ),
        # The views' titles sit below Plotly's mode bar (its icons, top right, covered "side
        # view (x-z)" with a top margin of 40 px); the views keep their 470 px.
        "height": 550,
        "margin": {"l": 10, "r": 10, "t": 70, "b": 10},
        "legend": {"orientation": "h", "y": -0.12},
    }
    return {"data": data, "layout": layout}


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


_CURSOR_JS = """<script>
(function(){
function init(){
  var tl=document.getElementById('%(timeline)s'), pa=document.getElementById('%(path)s');
  var c=window.qnCursorData;
  if(!window.Plotly||!tl||!tl.on||!c) return;
  var line=document.createElement('div'); line.id='qn-cursor';
  line.style.cssText='position:absolute;width:0;border-left:1px solid rgba(214,39,40,.85);'+
    'pointer-events:none;display:none;z-index:5;left:0;top:0';
  tl.style.position='relative'; tl.appendChild(line);
  var idx=[]; if(pa&&pa.data){for(var i=0;i<pa.data.length;i++){
    if(pa.data[i].meta==='qn-cursor') idx.push(i);}}
  function nearest(a,v){var lo=0,hi=a.length-1;while(hi-lo>1){var m=(lo+hi)>>1;
    if(a[m]<v) lo=m; else hi=m;} return Math.abs(a[hi]-v)<Math.abs(a[lo]-v)?hi:lo;}
  var pending=null;
  function draw(){var t=pending; pending=null; var fl=tl._fullLayout, xa=fl&&fl.xaxis;
    if(!xa||t===null) return; var px=xa._offset+xa.l2p(t);
    if(isFinite(px)){line.style.left=px+'px'; line.style.top=fl._size.t+'px';
      line.style.height=fl._size.h+'px'; line.style.display='block';}
    if(idx.length===3){var i=nearest(c.t,t), x=c.x[i], y=c.y[i], z=c.z[i];
      Plotly.restyle(pa,{x:[[x],[x],[x]],y:[[y],[y],[z]]},idx);
      Plotly.restyle(pa,{z:[[z]]},[idx[0]]);}}
  function at(t){if(typeof t!=='number'||!isFinite(t)) return;
    var first=pending===null; pending=t; if(first) window.requestAnimationFrame(draw);}
  tl.on('plotly_hover',function(ev){at(ev.xvals?ev.xvals[0]:ev.points[0].x);});
  if(pa&&pa.on) pa.on('plotly_hover',function(ev){var p=ev.points[0];
    if(p&&p.customdata!==undefined) at(Number(p.customdata));});
  window.qnCursorAt=function(t){pending=t; draw();};  // at once (hovers wait for a frame)
}
if(document.readyState==='complete') init(); else window.addEventListener('load',init);
})();
</script>"""


def _cursor_data(res: SimulationResult, max_points: int = 2000) -> str:
    """The true path sampled in time, for the path's cursor marker (a ``<script>``)."""
    k = _stride(len(res.time), max_points)
    p = res.state[::k, :3]

    def values(a):  # strict JSON: a diverged flight's NaN and infinity become null
        return [round(float(v), 3) if math.isfinite(v) else None for v in a]

    data = {"t": values(res.time[::k]), **{a: values(p[:, j]) for j, a in enumerate("xyz")}}
    return f"<script>window.qnCursorData={json.dumps(data, allow_nan=False)};</script>"


def _meta_html(res: SimulationResult, k: int) -> str:
    sc = res.scenario
    status = "completed" if res.completed else f"ended early: {res.end_reason}"
    return (
        f"<p class='meta'>scenario <b>{html.escape(sc.name)}</b>, seed {res.seed}, "
        f"{res.time[-1]:.1f} s flown of {sc.physics.duration_s:g} s ({html.escape(status)}), "
        f"estimator {html.escape(sc.estimator.strategy)}, controller "
        f"{html.escape(sc.control.law)}. {html.escape(sc.description)}</p>"
    )


def report_body(res: SimulationResult, title: str) -> str:
    """The review's ``<body>`` content (figures as divs; plotly.js is the page's to load)."""
    sc = res.scenario
    k = _stride(len(res.time))
    spectrum = imu_spectrum_spec(res)
    m = res.metrics()
    spectrum_html = (
        "<p>The log is too short for a spectrum.</p>"
        if spectrum is None
        else figure_div(spectrum, SPECTRUM_DIV)
    )
    return f"""
<h1>{html.escape(title)}</h1>
{_meta_html(res, k)}
<h2>What went wrong</h2>{findings_html(findings(res))}
<h2>Path</h2>
<p class='meta'>Drag the 3-D view to turn it. The red marker is where the vehicle was at the
timeline's cursor; hover a line here to move the cursor there.</p>
{figure_div(path_spec(res), PATH_DIV)}
<h2>Timeline</h2>
<p class='meta'>Zoom on any panel (drag; double-click resets): all panels share the time axis,
and the red cursor line follows the mouse down every panel. Each group of panels has its
own legend beside its first panel: click an entry to hide or show it (greyed entries start
hidden). One logged sample in {k} is drawn ({sc.log.rate_hz / k:.3g} Hz); the events are
exact. Frames: x east, y north, z up; attitude ZYX roll, pitch, yaw.</p>
{figure_div(timeline_spec(res), TIMELINE_DIV)}
<h2>IMU spectrum</h2>
<p class='meta'>Welch power spectral density at the log rate ({sc.log.rate_hz:g} Hz) of the
specific force an ideal IMU would measure along the true motion, and of the true body rates.
The simulated IMU's own samples (its noise, bias and any vibration) are not logged, so this is
the motion's spectrum, not the sensor's.</p>
{spectrum_html}
<h2>Events</h2>{_events_html(res)}
<h2>Metrics</h2>{_table([(key, _fmt(v)) for key, v in m.items()], ("metric", "value"))}
<h2>Scenario as run</h2>
<details><summary>scenario.toml (resolved; loading it gives the same scenario)</summary>
<pre>{html.escape(sc.to_toml())}</pre></details>
{_cursor_data(res)}{_CURSOR_JS % {"timeline": TIMELINE_DIV, "path": PATH_DIV}}
"""


def report_html(res: SimulationResult, title: str | None = None) -> str:
    """The flight review of ``res`` as one HTML document that stands alone (plotly.js
    inlined; :func:`write_report` writes it beside the page instead)."""
    title = title or f"quadnav flight review: {res.scenario.name}"
    return page(title, report_body(res, title), plotly_head())


def write_report(
    res: SimulationResult,
    path: str | Path,
    title: str | None = None,
    plotly_dir: str | Path | None = None,
) -> Path:
    """Write the flight review of ``res`` to ``path``, loading the folder's one copy of
    plotly.js (written into ``plotly_dir``, default the page's folder, if not there yet).
    Raises :class:`ReportUnavailable` without Plotly."""
    _plotly()
    title = title or f"quadnav flight review: {res.scenario.name}"
    return write_page(path, title, report_body(res, title), plotly_dir=plotly_dir)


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
    return write_page(path, title, body, plotly=False)
