"""The interactive flight review: one HTML page per run (``report.html``).

Built with Plotly (``pip install "quadnav[report]"``). The page loads plotly.js from one copy
beside it (``plotly.min.js``, :mod:`quadnav.analysis.webpage`; shared by every page of the
folder), so it opens offline from disk with no server. Its parts, top to bottom:

* **what went wrong**: one row per kind of trouble (outages, alarms, failsafes, rejected
  measurements, collisions, saturated motors) with its count and merged spells
  (:mod:`quadnav.analysis.findings`);
* **the path**: 3-D across the page (with the world's buildings and bridge decks; to scale,
  orthographic), the top (x-y) and side (x-z) views side by side under it, padded so the path
  never lies on the frame; the truth drawn over the estimate; a marker follows the timeline's
  cursor;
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
    ESTIMATE_COLOR,
    MAX_POINTS,
    PANELS,
    SETPOINT_COLOR,
    TRUTH_COLOR,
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
#: The vertical axis's title in the path views (z is up: :mod:`quadnav.frames`).
Z_TITLE = "z up [m]"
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


#: Heights [px] of the 3-D view (full width, on top) and of the top and side views (side by
#: side under it), and the gap between the two rows (the lower views' titles sit in it).
SCENE_PX = 620
FLAT_PX = 440
ROW_GAP_PX = 80
#: The path figure's margins [px]: the views' titles below Plotly's mode bar (its icons, top
#: right, covered "side view (x-z)" with a top margin of 40 px); the legend in the bottom one.
PATH_MARGIN = {"l": 10, "r": 10, "t": 70, "b": 110}
#: The 3-D box's zoom (1: Plotly's), the most it is zoomed, the room it may then take [px]
#: (the width of a 1,000 px figure; the 3-D view's height less its labels), and how many of
#: the scene's height one unit of an orthographic box takes (measured: :func:`_box_ratio`).
SCENE_ZOOM = 1.25
SCENE_FIT_PX = (1000.0, 540.0)
SCENE_PX_PER_UNIT = 0.26
#: The 3-D camera: from the south-west, as the PNGs, 20 degrees above the horizon.
CAMERA_EYE = {"x": -1.3, "y": -1.55, "z": 0.75}
#: Where the camera looks, a little below the box's centre: the box sits a little higher,
#: under the level "z up [m]" label and clear of the lower views' titles.
CAMERA_CENTER = {"x": 0.0, "y": 0.0, "z": -0.12}


def _path_lines(res: SimulationResult, k: int) -> list[tuple]:
    """The path's lines, in the order they are drawn (the last on top), each ``(name, points,
    colour, dash, legend rank, (width, opacity) in 3-D, (width, opacity) in the flat views)``.

    The estimate goes under the truth and translucent: where the two coincide (a good filter,
    or fig10-no-ukf's raw measurement scattered about the truth) the truth stays visible, with
    the estimate as a halo in the flat views, and where they part both show. In 3-D, where
    depth and not the order decides what is in front, the truth is the wider line. The
    accelerometer mode is a band under the truth in the flat views (it is the truth's own
    path); the set-point a thin dashed line on top, so the truth shows through its gaps."""
    with np.errstate(over="ignore"):  # a diverged flight's 1e300 is infinity in float32
        pos = res.state[::k, :3].astype(np.float32)
        ref = res.reference[::k, :3].astype(np.float32)
        est = res.estimate[::k, :3].astype(np.float32)
    accel = np.where((res.mode[::k] == MODE_ACCEL)[:, None], pos, np.nan)
    estimate = "estimate"
    if not res.scenario.estimator.enabled:  # what the controller was fed instead
        estimate = "estimate: the raw measurement (estimator off)"
    return [
        (BANDS["accel"][0], accel, BANDS["accel"][1], "solid", 4, (7.0, 1.0), (7.0, 0.6)),
        (estimate, est, ESTIMATE_COLOR, "solid", 3, (3.0, 0.4), (4.0, 0.4)),
        ("actual (truth)", pos, TRUTH_COLOR, "solid", 2, (4.0, 1.0), (1.8, 1.0)),
        ("desired", ref, SETPOINT_COLOR, "dash", 1, (1.5, 1.0), (1.2, 1.0)),
    ]


def _box_ratio(spans) -> list[float]:
    """The 3-D box's sides for axis ``spans`` [m]: to scale, as Plotly's ``aspectmode="data"``
    draws them (sides whose product is 1), times the largest zoom (at most
    :data:`SCENE_ZOOM`) that keeps the box, seen orthographically from :data:`CAMERA_EYE`,
    within :data:`SCENE_FIT_PX` (width, height). Plotly's orthographic camera draws one unit
    of the box as :data:`SCENE_PX_PER_UNIT` of the scene's height, whatever its width (measured
    on fig7, fig8 and table2-base): at zoom 1 a compact flight (fig7, 20 m a side) left a
    third of the view empty."""
    s = np.maximum(np.asarray(spans, dtype=float), 1e-9)
    ratio = s / np.prod(s) ** (1.0 / 3.0)
    eye = -np.array([CAMERA_EYE[a] for a in "xyz"])
    eye /= np.linalg.norm(eye)
    right = np.cross(eye, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, eye)
    corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * ratio
    unit_px = SCENE_PX_PER_UNIT * SCENE_PX
    width, height = (np.ptp(corners @ v) * unit_px for v in (right, up))
    zoom = min(SCENE_ZOOM, SCENE_FIT_PX[0] / width, SCENE_FIT_PX[1] / height)
    return [float(v) for v in ratio * zoom]


def _scene(extent, domain_y: list[float]) -> dict:
    """The 3-D view's layout over ``extent`` (``[(lo, hi)]`` per axis [m]): to scale, seen
    from the south-west in an orthographic projection.

    Plotly writes a 3-D axis title along its axis: the vertical one came out turned a quarter
    clockwise ("z up [m]" read as "[m] dn z"). The z title is instead a label that stays level,
    over the top of the edge the z ticks are on at the default camera (x lowest, y highest),
    just inside the box (Plotly hides a label outside the axes' ranges). The ranges are padded
    as the flat views' are: the lowest z tick (the ground, 0) no longer sits on the box's
    corner, on the y tick there ("20" over "0"). In perspective, a camera close enough to make
    a compact flight (fig7, 20 m a side) readable cut off the near end of a long one (fig8's
    80 m, table2-base's 500 m); orthographic, one camera frames them all."""
    pads = (0.05, 0.05, 0.1)
    ranges = [padded_range(lo, hi, pad) for (lo, hi), pad in zip(extent, pads, strict=True)]
    inset = [(lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo)) for lo, hi in ranges]
    title = {"font": {"size": 13}}
    return {
        "domain": {"x": [0.0, 1.0], "y": domain_y},
        "aspectmode": "manual",
        "aspectratio": dict(zip("xyz", _box_ratio([hi - lo for lo, hi in ranges]), strict=True)),
        "camera": {
            "eye": CAMERA_EYE,
            "center": CAMERA_CENTER,
            "projection": {"type": "orthographic"},
        },
        # few ticks: a flat scene (fig8: 80 m by 16 m high) packed its z labels into one
        "xaxis": {"nticks": 7, "range": ranges[0], "title": {"text": "x east [m]", **title}},
        "yaxis": {"nticks": 6, "range": ranges[1], "title": {"text": "y north [m]", **title}},
        "zaxis": {"nticks": 5, "range": ranges[2], "title": {"text": ""}},
        "annotations": [
            {
                "x": inset[0][0],
                "y": inset[1][1],
                "z": inset[2][1],
                "text": Z_TITLE,
                "showarrow": False,
                "yanchor": "bottom",
                "yshift": 8,
                "font": {"size": 13},
            }
        ],
    }


def path_spec(res: SimulationResult) -> dict:
    """:func:`path_figure` as the figure's dict (what the page writes): the 3-D view across
    the page, the top (x-y) and side (x-z) views side by side under it."""
    # Half the timeline's samples, as float32: a path needs fewer points than a time series,
    # and these were half of the page (1.47 MB of fig9's 2.75).
    k = _stride(len(res.time), PATH_POINTS)
    lines = _path_lines(res, k)
    t = res.time[::k].astype(np.float32)
    hover = "%{fullData.name}<br>t = %{customdata:.2f} s<extra></extra>"
    data = []
    for name, p, color, dash, rank, (w3, a3), (w2, a2) in lines:
        common = {
            "mode": "lines",
            "name": name,
            "legendgroup": name,
            "legendrank": rank,
            "customdata": t,
            "hovertemplate": hover,
        }
        data.append(
            {"type": "scatter3d", "x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "opacity": a3}
            | {"line": {"color": color, "width": w3, "dash": dash}}
            | common
            | _VIEWS[0]
        )
        for view, (i, j) in ((1, (0, 1)), (2, (0, 2))):
            flat = {"type": "scatter", "x": p[:, i], "y": p[:, j], "showlegend": False}
            flat |= {"opacity": a2, "line": {"color": color, "width": w2, "dash": dash}}
            data.append(flat | common | _VIEWS[view])
    data += _obstacle_traces(res) + _cursor_traces(res.state[0, :3])
    extent = _extent(res, [p for _, p, *_ in lines])
    (x0, x1), (y0, y1), (z0, z1) = extent
    # The rows' heights as fractions of the plotting area (the figure less its margins).
    area = SCENE_PX + ROW_GAP_PX + FLAT_PX
    flat_top = FLAT_PX / area
    x_axis = {"title": {"text": "x east [m]"}, "range": padded_range(x0, x1)}
    c2, c3 = column_domains((1, 1), 0.07)
    layout = {
        "scene": _scene(extent, [(FLAT_PX + ROW_GAP_PX) / area, 1.0]),
        "xaxis": {"anchor": "y", "domain": c2, **x_axis},
        "yaxis": {
            "anchor": "x",
            "domain": [0.0, flat_top],
            "title": {"text": "y north [m]"},
            "range": padded_range(y0, y1),
            "scaleanchor": "x",
            "scaleratio": 1,
            "constrain": "domain",
        },
        "xaxis2": {"anchor": "y2", "domain": c3, **x_axis},
        "yaxis2": {
            "anchor": "x2",
            "domain": [0.0, flat_top],
            "title": {"text": Z_TITLE},
            "range": padded_range(z0, z1),
        },
        "annotations": subplot_titles(("3-D path",), ([0.0, 1.0],))
        + subplot_titles(("top view (x-y)", "side view (x-z)"), (c2, c3), y=flat_top),
        "height": area + PATH_MARGIN["t"] + PATH_MARGIN["b"],
        "margin": PATH_MARGIN,
        # Under the lower views' x titles (about 55 px below their axes), in the margin.
        "legend": {"orientation": "h", "x": 0.0, "y": -62.0 / area, "yanchor": "top"},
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


def report_body(res: SimulationResult, title: str, index_href: str | None = None) -> str:
    """The review's ``<body>`` content (figures as divs; plotly.js is the page's to load);
    with ``index_href`` (e.g. ``"../index.html"``), a link back to the index above it."""
    sc = res.scenario
    k = _stride(len(res.time))
    spectrum = imu_spectrum_spec(res)
    m = res.metrics()
    spectrum_html = (
        "<p>The log is too short for a spectrum.</p>"
        if spectrum is None
        else figure_div(spectrum, SPECTRUM_DIV)
    )
    back = (
        ""
        if index_href is None
        else f"<p class='meta'><a id='qn-index-link' href='{html.escape(index_href)}'>"
        "\u2190 back to the index</a></p>"
    )
    return f"""{back}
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


def report_html(
    res: SimulationResult, title: str | None = None, index_href: str | None = None
) -> str:
    """The flight review of ``res`` as one HTML document that stands alone (plotly.js
    inlined; :func:`write_report` writes it beside the page instead)."""
    title = title or f"quadnav flight review: {res.scenario.name}"
    return page(title, report_body(res, title, index_href), plotly_head())


def write_report(
    res: SimulationResult,
    path: str | Path,
    title: str | None = None,
    plotly_dir: str | Path | None = None,
    index_href: str | None = None,
) -> Path:
    """Write the flight review of ``res`` to ``path``, loading the folder's one copy of
    plotly.js (written into ``plotly_dir``, default the page's folder, if not there yet);
    ``index_href``: a link back to the index the page is listed in (relative to the page).
    Raises :class:`ReportUnavailable` without Plotly."""
    _plotly()
    title = title or f"quadnav flight review: {res.scenario.name}"
    body = report_body(res, title, index_href)
    return write_page(path, title, body, plotly_dir=plotly_dir)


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
