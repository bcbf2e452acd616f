"""The flight review of a replay: one self-contained HTML page (``report.html``), with Plotly.

Plotly is optional (``pip install "quadnav[report]"``): without it :func:`write_report`
writes nothing and returns ``None``. The page loads the one copy of plotly.js written beside it
(``plotly.min.js``) and opens offline from disk; it uses the page shell of
:mod:`quadnav.analysis.webpage` (style sheet, and the
JavaScript error trap that shows any error in ``#qn-errors``). Its parts:

* **What happened**, at the top: the log (format, duration, IMU rate, its streams), the
  replay (start, grid, reference, where the fix covariances came from, whether the fixes were
  synthetic), each denial with each strategy's horizontal and vertical error at its end and
  its 3 sigma, the GNSS NIS summary per strategy, the IMU noise figures with their sources,
  the drift sweep's summary;
* **the timeline**: panels on one linked time axis [s, the log's clock] (zooming one zooms
  all; spike lines and a unified hover per panel): east, north and up position of each
  strategy against the reference and the autopilot's estimate; horizontal and vertical
  error with the 3 sigma band (the filter's with the reference's, as in
  :mod:`quadnav.playback.figures`); the NIS per fix against the chi-square 95 % band; roll,
  pitch and yaw of each fused strategy against the autopilot's attitude [deg] (broken at
  each wrap of +-180; a heading that wraps drawn on the whole circle); the estimated
  accelerometer and gyro biases with their 1 sigma as dotted lines in each axis's colour; the
  raw IMU. The denials are shaded in every panel, and every panel has its own legend beside
  it; a panel with nothing to draw says why across it;
* **the path** (east-north, equal aspect) and, with a sweep, **the drift curve**.

Every y range is the data's, except where a few samples (a crash at the end of a log) lie far
beyond the 0.5-99.5 percentiles: it is then clipped to them and the axis title says so. Log
axes label their ticks in full (:func:`quadnav.analysis.panels.log_ticks`). Every
text that comes from the log is escaped (:func:`html.escape`).
"""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..analysis.panels import Panels, figure_of, log_ticks
from ..analysis.panels import f32 as _f32
from ..analysis.panels import rgba as _rgba
from ..analysis.panels import wrap_deg as _wrap_deg
from ..analysis.report import MAX_POINTS, _stride, report_available
from ..analysis.webpage import figure_div, page, plotly_head, write_page
from .figures import (
    AUTOPILOT_COLOR,
    AXIS_COLORS,
    DENIED_COLOR,
    DENIED_LABEL,
    ERROR_FLOOR_M,
    REFERENCE_COLOR,
    chi2_band_per_dof,
    nis_per_dof,
    reacquisition_breaks,
    reference_samples,
    strategy_color,
    strategy_errors,
)

if TYPE_CHECKING:  # pragma: no cover
    from .result import ReplayResult

#: Element ids of the page's figures (a browser test looks them up).
TIMELINE_DIV = "qn-replay-timeline"
PATH_DIV = "qn-replay-path"
DRIFT_DIV = "qn-replay-drift"
#: Timeline panels, top to bottom: ``(key, title, y-axis title)``.
PANELS = (
    ("east", "east position", "east [m]"),
    ("north", "north position", "north [m]"),
    ("up", "up position", "up [m]"),
    ("err_h", "horizontal error against the reference, 3\u03c3 band", "horizontal [m]"),
    ("err_v", "vertical error against the reference, 3\u03c3 band", "vertical [m]"),
    ("nis", "GNSS NIS per fix / dof, 95 % \u03c7\u00b2 band", "NIS / dof"),
    ("roll", "roll", "roll [deg]"),
    ("pitch", "pitch", "pitch [deg]"),
    ("yaw", "yaw (from east, anticlockwise)", "yaw [deg]"),
    ("accel_bias", "estimated accelerometer bias \u00b11\u03c3 (body FLU)", "bias [m/s\u00b2]"),
    ("gyro_bias", "estimated gyro bias \u00b11\u03c3 (body FLU)", "bias [rad/s]"),
    ("imu_accel", "raw specific force (body FLU)", "f [m/s\u00b2]"),
    ("imu_gyro", "raw angular rate (body FLU)", "\u03c9 [rad/s]"),
)
#: Panels drawn on a log y axis, and the angle panels (NaN at each wrap of +-180 deg).
LOG_PANELS = ("err_h", "err_v", "nis")
ANGLE_PANELS = ("roll", "pitch", "yaw")
#: Height of one timeline panel [px], and the gap between two (tick labels, next title).
PANEL_PX = 215
GAP_PX = 52
#: Panels taller than the others (relative height): the biases' legends have up to 12 lines.
TALL_PANELS = {"accel_bias": 1.35, "gyro_bias": 1.15}
#: Dash of each strategy's line where colour tells the axis (biases); "dot" is left for the
#: biases' 1 sigma lines (:func:`_sigma_edges`).
STRATEGY_DASH = ("solid", "dash", "dashdot", "longdash")
#: Fill opacity of the sigma bands.
BAND_OPACITY = 0.13
#: The denial shading's opacity (the outage span of :mod:`quadnav.analysis.style`, a little
#: darker: Plotly draws it under the grid).
DENIED_OPACITY = 0.16


class _Timeline(Panels):
    """The timeline figure under construction (:class:`~quadnav.analysis.panels.Panels`):
    each panel has its own legend; :meth:`add` is :meth:`~Panels.line`."""

    def __init__(self, result: ReplayResult, titles: list[str], heights: list[float]):
        keys = [p[0] for p in PANELS]
        super().__init__(keys, titles, heights, PANEL_PX, GAP_PX, 120)
        self.result = result
        self.k = _stride(result.time_s.size, MAX_POINTS)
        self.t = _f32(result.time_s[:: self.k])

    add = Panels.line


def _band(tl: _Timeline, key: str, x, lo, hi, name: str, color: str, group: str, **kw) -> None:
    """A filled band between ``lo`` and ``hi`` on panel ``key``, toggled with ``group``.
    ``legend`` (default True): its own legend entry; ``edge``: the upper edge drawn dashed in
    ``color``; ``opacity`` of the fill; ``visible`` (True or "legendonly")."""
    line = {"color": color, "width": 1, "dash": "dash"} if kw.get("edge") else {"width": 0}
    fill = _rgba(color, kw.get("opacity", BAND_OPACITY))
    shown, visible = kw.get("legend", True), kw.get("visible", True)
    tl.band(key, x, lo, hi, name, fill, group, line=line, showlegend=shown, visible=visible)


# ------------------------------------------------------------------------------ the panels
def _panel_positions(tl: _Timeline) -> None:
    """East, north, up [m] of each strategy, the reference and the autopilot's estimate."""
    r = tl.result
    t_ref, rp, _, ref_name = reference_samples(r)
    ks = _stride(t_ref.size, MAX_POINTS)
    est = r.log.estimate
    for j, key in enumerate(("east", "north", "up")):
        fixes = ref_name == "GNSS"
        tl.add(
            key,
            t_ref[::ks],
            rp[::ks, j],
            html.escape(f"reference ({ref_name})"),
            mode="markers" if fixes else "lines",
            marker={"size": 3, "color": REFERENCE_COLOR},
            line={"color": REFERENCE_COLOR, "width": 1},
        )
        if est is not None and np.isfinite(est.pos_world_m[:, j]).any():
            ke = _stride(est.time_s.size, MAX_POINTS)
            tl.add(
                key,
                est.time_s[::ke],
                est.pos_world_m[::ke, j],
                html.escape(f"autopilot ({est.name})"),
                line={"color": AUTOPILOT_COLOR, "width": 1.2, "dash": "dash"},
            )
        for i, (name, tr) in enumerate(r.tracks.items()):
            tl.add(
                key,
                tl.t,
                tr.pos[:: tl.k, j],
                name,
                line={"color": strategy_color(name, i), "width": 1.3},
            )


def _panel_errors(tl: _Timeline) -> None:
    """Horizontal and vertical error magnitudes [m] with the 3 sigma band from the floor."""
    for i, (name, e) in enumerate(strategy_errors(tl.result).items()):
        c = strategy_color(name, i)
        ks = _stride(e["time_s"].size, MAX_POINTS)
        t = e["time_s"][::ks]
        for key, part in (("err_h", "h"), ("err_v", "v")):
            s3 = e[f"sigma3_{part}"][::ks]
            floor = np.full(t.size, ERROR_FLOOR_M)
            if np.isfinite(s3).any():  # (an estimator that claims no covariance has none)
                group = f"{key}-{name}-sigma"
                _band(tl, key, t, floor, s3, f"{name}: 3\u03c3", c, group, edge=True,
                      opacity=0.06)  # fmt: skip
                tl.values[key].append(s3)
            tl.add(key, t, e[part][::ks], f"{name}: |error|", line={"color": c, "width": 1.2})


def _panel_nis(tl: _Timeline) -> None:
    """NIS / dof per fix of every fused strategy (rejected fixes as crosses), the band."""
    r = tl.result
    t_all, d_all = [], []
    for i, name in enumerate(r.tracks):
        t, v, dof, rej = nis_per_dof(r, name)
        if t.size == 0:
            continue
        c = strategy_color(name, i)
        tl.add(
            "nis",
            t[~rej],
            v[~rej],
            f"{name}: NIS / dof",
            mode="markers",
            marker={"size": 4, "color": c},
        )
        if rej.any():
            tl.add(
                "nis",
                t[rej],
                v[rej],
                f"{name}: rejected ({int(rej.sum())})",
                mode="markers",
                marker={"size": 7, "color": c, "symbol": "x"},
            )
        t_all.append(t)
        d_all.append(dof)
    if not t_all:
        return
    t = np.concatenate(t_all)
    order = np.argsort(t, kind="stable")
    lo, hi = chi2_band_per_dof(np.concatenate(d_all)[order])
    _band(tl, "nis", t[order], lo, hi, "95 % \u03c7\u00b2 band of one fix", "#7f7f7f", "nis-band")
    tl.values["nis"] += [lo, hi]


def _panel_attitude(tl: _Timeline) -> None:
    """Roll, pitch, yaw [deg] of each fused strategy and the autopilot's attitude."""
    r = tl.result
    att = r.log.attitude
    for j, key in enumerate(("roll", "pitch", "yaw")):
        if att is not None and np.isfinite(att.euler_rad[:, j]).any():
            ka = _stride(att.time_s.size, MAX_POINTS)
            tl.add(
                key,
                att.time_s[::ka],
                _wrap_deg(att.euler_rad[::ka, j]),
                html.escape(f"autopilot ({att.name})"),
                line={"color": AUTOPILOT_COLOR, "width": 1.2, "dash": "dash"},
            )
        for i, (name, tr) in enumerate(r.tracks.items()):
            if name == "paper-switching" or not np.isfinite(tr.euler[:, j]).any():
                continue  # it flies the autopilot's attitude (its AHRS)
            tl.add(
                key,
                tl.t,
                _wrap_deg(tr.euler[:: tl.k, j]),
                name,
                line={"color": strategy_color(name, i), "width": 1.3},
            )


def _panel_biases(tl: _Timeline) -> None:
    """Each strategy's accelerometer and gyro bias per body axis [m/s^2, rad/s]: colour the
    axis, dash the strategy; its 1 sigma bands one legend entry per strategy, shown for the
    first strategy and a click away for the others (overlaid they hide the lines)."""
    r = tl.result
    for key, field in (("accel_bias", "accel_bias"), ("gyro_bias", "gyro_bias")):
        shown = False
        for i, (name, tr) in enumerate(r.tracks.items()):
            b, sd = getattr(tr, field)[:: tl.k], getattr(tr, f"{field}_std")[:: tl.k]
            if not np.isfinite(b).any():
                continue
            dash = STRATEGY_DASH[i % len(STRATEGY_DASH)]
            bands = f"{key}-{name}-bands"
            has_sd = np.isfinite(sd).any()
            for j, axis in enumerate("xyz"):
                c = AXIS_COLORS[j]
                if has_sd:
                    _sigma_edges(tl, key, b[:, j], sd[:, j], name, c, bands, j == 0, shown)
                tl.add(
                    key,
                    tl.t,
                    b[:, j],
                    f"{name} {axis}",
                    line={"color": c, "width": 1.2, "dash": dash},
                )
            shown = shown or has_sd


def _sigma_edges(tl, key, b, sd, name, color, group, legend, hidden) -> None:
    """``b`` +- ``sd`` of one axis as two thin dotted lines in the axis's colour, toggled with
    ``group`` (one legend entry when ``legend``; a click away when ``hidden``). Three axes'
    translucent bands overlapped into one brown where no axis could be told from another."""
    for sign, shown in ((-1.0, False), (1.0, legend)):
        tl.add(
            key,
            tl.t,
            b + sign * sd,
            f"{name}: \u00b11\u03c3 (dotted)",
            keep=False,
            hoverinfo="skip",
            legendgroup=group,
            showlegend=shown,
            visible="legendonly" if hidden else True,
            line={"color": color, "width": 0.8, "dash": "dot"},
        )


def _panel_imu(tl: _Timeline) -> None:
    """The primary IMU's raw readings (every k-th sample)."""
    imu = tl.result.log.primary_imu
    ki = _stride(imu.time_s.size, MAX_POINTS)
    t = imu.time_s[::ki]
    for key, sig in (("imu_accel", imu.accel_body_mps2), ("imu_gyro", imu.gyro_body_radps)):
        for j, axis in enumerate(("x forward", "y left", "z up")):
            tl.add(key, t, sig[::ki, j], axis, line={"color": AXIS_COLORS[j], "width": 0.8})


# ------------------------------------------------------------------------------ the figure
def _shade(tl: _Timeline) -> None:
    """The denials as spans over every panel; one legend entry, in the first panel's
    legend."""
    deny = tl.result.options.deny
    for row, key in enumerate(tl.keys, start=1):
        for i, (s, d) in enumerate(deny):
            tl.span(
                key,
                s,
                s + d,
                0,
                1,
                fillcolor=DENIED_COLOR,
                opacity=DENIED_OPACITY,
                name=DENIED_LABEL,
                legendgroup="denied",
                legend="legend",
                showlegend=row == 1 and i == 0,
            )


def _ranges(tl: _Timeline) -> None:
    """Each panel's y range from its values (:func:`quadnav.playback.figures.robust_limits`),
    the axis title saying when it clips; log axes for errors and NIS."""
    for key, _, ytitle in PANELS:
        log = key in LOG_PANELS
        lim = tl.limits(key, log=log)
        title = ytitle
        kw: dict = {"type": "log"} if log else {}
        if lim is not None:
            lo, hi = lim.lo, lim.hi
            floored = key.startswith("err") and lo < ERROR_FLOOR_M < hi
            if floored:
                lo = ERROR_FLOOR_M
            note = lim.note(low=not floored)
            if note:
                title += f"<br>({note})"
            kw["range"] = [math.log10(lo), math.log10(hi)] if log else [lo, hi]
            if log:  # every label in full: no bare "2" and "5" meaning 20 and 50
                kw.update(log_ticks(lo, hi))
        if key in ANGLE_PANELS and lim is not None and lim.hi - lim.lo > 180.0:
            # a heading that wraps: the whole circle (nothing clipped), so a wrap reads as
            # one, +180 being -180; the line is broken there (``wrap_deg``)
            kw.update(range=[-185.0, 185.0], tickvals=[-180, -90, 0, 90, 180])
            title = ytitle + "<br>(wraps at \u00b1180)"
        tl.yaxis(key).update(title={"text": title}, exponentformat="power", **kw)
    _empty_panels(tl)


def _empty_panels(tl: _Timeline) -> None:
    """Say on each panel that has nothing to draw why (an empty frame with ticks read as a
    plotting bug)."""
    fused = [n for n in tl.result.tracks if n != "paper-switching"]
    none_fused = "no fused strategy in this replay (paper-switching does not fuse GNSS)"
    why = {
        "nis": none_fused if not fused else "no GNSS fix was fused in this replay",
        "accel_bias": "no strategy in this replay estimates IMU biases",
        "gyro_bias": "no strategy in this replay estimates IMU biases",
    }
    for key in ANGLE_PANELS:
        why[key] = "no attitude: the log has none and no fused strategy ran"
    for key in tl.keys:
        if tl.is_empty(key):
            tl.say_empty(key, why.get(key, "nothing in the log for this panel"))


def timeline_figure(result: ReplayResult):
    """The linked-time-axis panels of :data:`PANELS` (module docstring). Returns a Plotly
    figure."""
    return figure_of(timeline_spec(result))


def timeline_spec(result: ReplayResult) -> dict:
    """:func:`timeline_figure` as the figure's dict (what the page writes)."""
    notes = {"roll": "the estimates (paper-switching flies the autopilot's attitude)"}
    titles = [t + (f": {notes[k]}" if k in notes else "") for k, t, _ in PANELS]
    tl = _Timeline(result, titles, [TALL_PANELS.get(k, 1.0) for k, _, _ in PANELS])
    for panel in (
        _panel_positions,
        _panel_errors,
        _panel_nis,
        _panel_attitude,
        _panel_biases,
        _panel_imu,
    ):
        panel(tl)
    _ranges(tl)
    _shade(tl)
    for key in tl.keys:  # one legend per panel, beside its top
        tl.legend_beside(tl.legend_of(key), key, 1.01, "rgba(255,255,255,0.8)")
    inp = result.prepared.inputs
    return tl.spec(
        [inp.t0_s, float(inp.time_s[-1])],
        "time [s, log clock]",
        {"l": 70, "r": 250, "t": 30, "b": 40},
        6,
    )


def _plotly():
    from ..analysis.report import _plotly as load

    return load()


def path_figure(result: ReplayResult):
    """East-north path [m]: each strategy, the reference, the autopilot's estimate, the
    reference inside the denials and each strategy's position at a denial's end; equal
    aspect. Returns a Plotly figure."""
    go, _ = _plotly()
    from .metrics import at_times

    fig = go.Figure()
    t_ref, rp, _, ref_name = reference_samples(result)
    fixes = ref_name == "GNSS"
    ks = _stride(t_ref.size, MAX_POINTS)

    def add(x, y, name, **kw):
        kw.setdefault("mode", "lines")
        fig.add_trace(go.Scatter(x=_f32(x), y=_f32(y), name=name, **kw))

    add(
        rp[::ks, 0],
        rp[::ks, 1],
        html.escape(f"reference ({ref_name})"),
        mode="markers" if fixes else "lines",
        marker={"size": 3, "color": REFERENCE_COLOR},
        line={"color": REFERENCE_COLOR, "width": 1},
    )
    deny = result.options.deny
    for k, (s, d) in enumerate(deny):
        m = (t_ref >= s) & (t_ref <= s + d)
        add(
            rp[m, 0],
            rp[m, 1],
            f"reference while {DENIED_LABEL}",
            mode="markers",
            marker={"size": 9, "color": _rgba(DENIED_COLOR, 0.35)},
            legendgroup="denied",
            showlegend=k == 0,
        )
    est = result.log.estimate
    if est is not None and np.isfinite(est.pos_world_m).any():
        ke = _stride(est.time_s.size, MAX_POINTS)
        add(
            est.pos_world_m[::ke, 0],
            est.pos_world_m[::ke, 1],
            html.escape(f"autopilot ({est.name})"),
            line={"color": AUTOPILOT_COLOR, "width": 1.2, "dash": "dash"},
        )
    grid = result.time_s
    k = _stride(grid.size, MAX_POINTS)
    for i, (name, tr) in enumerate(result.tracks.items()):
        c = strategy_color(name, i)
        # broken at the jump back to the fixes after a denial, as in path.png: joined, it
        # looked as if the estimate travelled back
        t_k, xy = grid[::k], tr.pos[::k, :2]
        cut = reacquisition_breaks(t_k, xy, deny)
        xy, t_k = np.insert(xy, cut, np.nan, axis=0), np.insert(t_k, cut, np.nan)
        add(
            xy[:, 0],
            xy[:, 1],
            name,
            line={"color": c, "width": 1.4},
            legendgroup=name,
            text=["" if v != v else f"{v:.1f} s" for v in t_k],
            hovertemplate="%{text}: %{x:.1f} E, %{y:.1f} N m",
        )
        if deny:
            ends = np.array([s + d for s, d in deny])
            p = at_times(grid, tr.pos, ends)
            add(
                p[:, 0],
                p[:, 1],
                f"{name}: at a denial's end",
                mode="markers",
                marker={
                    "size": 11,
                    "color": c,
                    "symbol": "x",
                    "line": {"width": 1, "color": "white"},
                },
                legendgroup=name,
                text=[f"end of {s:g}+{d:g} s" for s, d in deny],
                hoverinfo="text+x+y",
            )
    fig.update_xaxes(title_text="east [m]")
    fig.update_yaxes(title_text="north [m]", scaleanchor="x", scaleratio=1)
    fig.update_layout(
        height=720,
        template="plotly_white",
        margin={"l": 70, "r": 20, "t": 30, "b": 50},
        legend={"x": 1.01, "xanchor": "left", "y": 1.0},
        hovermode="closest",
    )
    return fig


def drift_figure(result: ReplayResult):
    """The sweep's drift curve (``None`` without one): horizontal error at the end of a cut
    [m] against its length [s], median and 90th percentile per strategy, each cut a faint
    point (hover: its start); log y when the values span more than two decades."""
    sw = result.sweep
    if sw is None or not sw.rows:
        return None
    go, _ = _plotly()
    fig = go.Figure()
    summ = sw.summary()
    lengths = np.array(sw.lengths_s, dtype=float)
    step = float(np.min(np.diff(lengths))) if lengths.size > 1 else max(float(lengths[0]), 1.0)
    allv = []
    for i, name in enumerate(summ):
        c = strategy_color(name, i)
        off = (i - (len(summ) - 1) / 2) * 0.06 * step
        rows = [r for r in sw.rows if r["strategy"] == name]
        y = np.array([r["horizontal_error_m"] for r in rows])
        fig.add_trace(
            go.Scatter(
                x=np.array([r["duration_s"] for r in rows]) + off,
                y=y,
                mode="markers",
                marker={"size": 5, "color": _rgba(c, 0.3)},
                name=f"{name}: one cut",
                legendgroup=name,
                text=[f"start {r['start_s']:.1f} s" for r in rows],
            )
        )
        med = [summ[name][f"{d:g}"]["horizontal_median_m"] for d in lengths]
        p90 = [summ[name][f"{d:g}"]["horizontal_p90_m"] for d in lengths]
        fig.add_trace(
            go.Scatter(
                x=lengths + off,
                y=med,
                name=f"{name}: median",
                mode="lines+markers",
                line={"color": c, "width": 2},
                legendgroup=name,
            )
        )
        fig.add_trace(
            go.Scatter(
                x=lengths + off,
                y=p90,
                name=f"{name}: 90th percentile",
                mode="lines+markers",
                legendgroup=name,
                line={"color": c, "width": 1.5, "dash": "dash"},
            )
        )
        allv += [y, med, p90]
    v = np.concatenate([np.asarray(a, dtype=float) for a in allv])
    v = v[np.isfinite(v) & (v > 0)]
    log = v.size > 1 and float(v.max() / v.min()) > 100.0
    fig.update_yaxes(
        title_text="horizontal error at the end of the cut [m]",
        type="log" if log else "linear",
        rangemode="normal" if log else "tozero",
        exponentformat="power",
        **(log_ticks(float(v.min()), float(v.max())) if log else {}),
    )
    fig.update_xaxes(
        title_text="length of the GNSS cut [s]",
        tickvals=list(lengths),
        range=[lengths[0] - 0.5 * step, lengths[-1] + 0.5 * step],
    )
    fig.update_layout(
        height=480,
        template="plotly_white",
        margin={"l": 70, "r": 20, "t": 30, "b": 50},
        legend={"x": 1.01, "xanchor": "left", "y": 1.0},
    )
    return fig


# ------------------------------------------------------------------------------ the summary
def _n(v, fmt: str = ".3g", unit: str = "") -> str:
    """A number for the page ("n/a" for None or NaN), with its unit."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:{fmt}}" + (f" {unit}" if unit else "")


def _table(head: tuple, rows: list) -> str:
    """An HTML table; every cell escaped."""
    th = "".join(f"<th>{html.escape(str(h))}</th>" for h in head)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows
    )
    return f"<table><tr>{th}</tr>{body}</table>"


#: Units of the IMU noise figures (:meth:`quadnav.playback.noise.NoiseFigures.summary`).
NOISE_UNITS = {
    "accel_noise_density": "m/s\u00b2/\u221aHz",
    "gyro_noise_density": "rad/s/\u221aHz",
    "accel_bias_random_walk": "m/s\u00b2/\u221as",
    "gyro_bias_random_walk": "rad/s/\u221as",
    "initial_accel_bias_std_mps2": "m/s\u00b2",
    "initial_gyro_bias_std_radps": "rad/s",
}


def _log_items(result: ReplayResult, m: dict) -> list[str]:
    """The "what happened" list's lines about the log and the replay (plain text)."""
    log = m["log"]
    # The section of the replay's own figures ("playback" since the package's rename).
    rp = m.get("playback", m.get("replay", {}))
    imu = log["imu"][0]
    streams = [
        f"{k}: {v['name']} ({v['samples']} at {v['rate_hz']:g} Hz)"
        for k in ("gnss", "attitude", "estimate", "reference")
        if (v := log.get(k))
    ]
    gaps = ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in log["gaps"]) or "none"
    items = [
        f"Log {log['path']}: {log['format']}, {log['duration_s']:.1f} s; primary IMU "
        f"{imu['name']} at {imu['rate_hz']:g} Hz ({imu['samples']} samples); gaps: {gaps}.",
        "Streams: " + ("; ".join(streams) or "none besides the IMU") + ".",
        f"Replay from {rp['start_s']:.2f} to {rp['end_s']:.2f} s at {rp['rate_hz']:g} Hz; "
        f"strategies {', '.join(result.tracks)}; errors against the {rp['reference']} "
        f"reference; fix covariances from the receiver's "
        f"{'reported accuracy' if rp['gnss_noise'] == 'reported' else 'DOP'}; GNSS delay "
        f"{rp['gnss_delay_s']:g} s.",
    ]
    if rp["gnss_synthetic"]:
        s = rp.get("synthetic_fixes", {})
        items.append(
            f"GNSS fixes are SYNTHETIC: drawn from the reference track at {s.get('rate_hz')} Hz "
            f"with {s.get('std_h_m')} m horizontal, {s.get('std_v_m')} m vertical white "
            f"errors (seed {s.get('seed')}); the log has no receiver."
        )
    else:
        items.append("GNSS fixes are the log's own receiver fixes (not synthetic).")
    deny = rp["deny"]
    items.append("Denials: " + (", ".join(f"{s:g} s for {d:g} s" for s, d in deny) or "none") + ".")
    return items


def _denial_table(m: dict) -> str:
    rows = []
    for name, sm in m["strategies"].items():
        for d in sm["denials"]:
            rows.append(
                (
                    f"{d['start_s']:g}+{d['duration_s']:g} s",
                    name,
                    _n(d["horizontal_error_m"], ".2f", "m"),
                    _n(3 * d["sigma_h_m"], ".2f", "m"),
                    _n(d["vertical_error_m"], ".2f", "m"),
                    _n(3 * d["sigma_v_m"], ".2f", "m"),
                    _inside(d),
                    _n(d["max_horizontal_error_m"], ".2f", "m"),
                    _n(d["nees_h"], ".2f"),
                )
            )
    if not rows:
        return "<p>No denial was asked for.</p>"
    head = (
        "denial",
        "strategy",
        "horizontal error at its end",
        "3\u03c3 horizontal",
        "vertical error at its end",
        "3\u03c3 vertical",
        "inside 3\u03c3 (h)",
        "largest horizontal error inside",
        "NEES h (2 dof)",
    )
    return _table(head, rows)


def _inside(d: dict) -> str:
    """Whether a denial's error ended inside the filter's 3 sigma: n/a without a claim."""
    sigma = d["sigma_h_m"]
    if sigma is None or not np.isfinite(sigma):
        return "n/a"
    return "yes" if d["within_3sigma_h"] else "NO"


def _nis_table(m: dict) -> str:
    rows = []
    for name, sm in m["strategies"].items():
        g = sm["gnss_nis"]
        if not g.get("fixes"):
            rows.append((name, 0, "no NIS reported", "", "", "", "", ""))
            continue
        rows.append(
            (
                name,
                g["fixes"],
                _n(g["mean_nis_per_dof"], ".3f"),
                _n(g["median_nis_per_dof"], ".3f"),
                _n(100 * g["inside_95_band"], ".1f", "%"),
                _n(100 * g["above_95_band"], ".1f", "%"),
                sm["fixes_rejected"],
                _n(sm["time_position_invalid_s"], ".1f", "s"),
            )
        )
    head = (
        "strategy",
        "fixes fused",
        "mean NIS/dof (1 if consistent)",
        "median NIS/dof",
        "inside the 95 % band",
        "above it",
        "fixes rejected",
        "time with position invalid",
    )
    return _table(head, rows)


def _noise_table(m: dict) -> str:
    rows = [
        (k, _n(v["value"], ".3g", NOISE_UNITS.get(k, "")), v["source"])
        for k, v in m["imu_noise"].items()
        if isinstance(v, dict) and "value" in v
    ]
    return _table(("figure the filters are given", "value", "source"), rows)


def _sweep_table(m: dict) -> str:
    sw = m.get("sweep")
    if not sw:
        return ""
    rows = [
        (
            name,
            f"{length} s",
            c["cuts"],
            _n(c["horizontal_median_m"], ".2f", "m"),
            _n(c["horizontal_p90_m"], ".2f", "m"),
            _n(c["vertical_median_m"], ".2f", "m"),
            _n(100 * c["within_3sigma_h"], ".0f", "%"),
        )
        for name, by_len in sw["summary"].items()
        for length, c in by_len.items()
    ]
    head = (
        "strategy",
        "cut",
        "cuts",
        "horizontal median",
        "horizontal p90",
        "vertical median",
        "inside 3\u03c3 (h)",
    )
    return (
        f"<h2>Drift sweep</h2><p class='meta'>{len(sw['starts_s'])} starts from "
        f"{sw['starts_s'][0]:.1f} to {sw['starts_s'][-1]:.1f} s, "
        f"{_n(sw['runs_per_s'], '.0f')} cuts/s.</p>" + _table(head, rows)
    )


def summary_html(result: ReplayResult, m: dict | None = None) -> str:
    """The "what happened" part of the page (HTML, every log text escaped)."""
    m = result.metrics() if m is None else m
    items = "".join(f"<li>{html.escape(s)}</li>" for s in _log_items(result, m))
    return (
        f"<ul>{items}</ul>"
        "<h2>Denials</h2><p class='meta'>Error at the end of each denial against the "
        "reference (the last fix the denial hid, when the reference is GNSS); 3\u03c3 is the "
        "filter's with the reference's own.</p>"
        + _denial_table(m)
        + "<h2>GNSS innovations</h2>"
        + _nis_table(m)
        + "<h2>IMU noise</h2><p class='meta'>What the filters are told about the IMU, and "
        "where each figure came from (rest: Allan deviation at rest; flight: the vibration "
        "residual in flight; preset: a datasheet).</p>" + _noise_table(m) + _sweep_table(m)
    )


def report_body(result: ReplayResult, title: str) -> str:
    """The review's ``<body>`` content (figures as divs; plotly.js is the page's to load)."""
    figs = [
        (TIMELINE_DIV, "Timeline", timeline_spec(result)),
        (PATH_DIV, "Path", path_figure(result)),
    ]
    drift = drift_figure(result)
    if drift is not None:
        figs.append((DRIFT_DIV, "Drift curve", drift))
    k = _stride(result.time_s.size, MAX_POINTS)
    drawn = "every sample" if k == 1 else f"one sample in {k}"
    intro = {
        TIMELINE_DIV: "All panels share the time axis [s, the log's clock]: zoom one (drag; "
        "double-click resets) and all follow. Each panel has its own legend (click an entry "
        f"to hide it). The denials are shaded. Drawn: {drawn} of the replay grid.",
        PATH_DIV: "East-north, equal scale; hover a strategy's line for its time.",
        DRIFT_DIV: "Each cut is a replay with that one denial; hover a point for its start.",
    }
    parts = [
        f"<h2>{head}</h2><p class='meta'>{html.escape(intro[div])}</p>{figure_div(fig, div)}"
        for div, head, fig in figs
    ]
    return f"<h1>{html.escape(title)}</h1>{summary_html(result)}" + "".join(parts)


def report_html(result: ReplayResult, title: str | None = None) -> str:
    """The whole review page of ``result``, standing alone (plotly.js inlined;
    :func:`write_report` writes it beside the page instead)."""
    title = title or f"quadnav replay: {Path(result.log.path).name}"
    return page(title, report_body(result, title), plotly_head())


def write_report(result: ReplayResult, path: str | Path, title: str | None = None):
    """Write :func:`report_html` of ``result`` to ``path`` and return it; ``None`` (and
    nothing written) when Plotly is not installed."""
    if not report_available():
        return None
    title = title or f"quadnav replay: {Path(result.log.path).name}"
    return write_page(path, title, report_body(result, title))
