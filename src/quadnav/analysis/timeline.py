"""The flight review's timeline: every panel on one linked time axis (:mod:`.report`).

What an autopilot engineer looks at first, top to bottom: position x, y, z (east, north, up:
:mod:`quadnav.frames`) of the truth and the estimate against the reference; the position
errors with the filter's 3 sigma; velocity against the reference's slope; roll, pitch and yaw
against the controller's set-point; the body rates; the specific force an ideal IMU would
measure along the truth; the fused filter's aid states with 1 sigma (when it has any);
satellites and HDOP; NEES against its chi-square bounds; the NIS test ratio per update size;
the four motors' normalised outputs, one small panel each; the events.

What the log does not carry is said on the panel, not invented: the controller has no rate
set-point (the paper's PI-D attitude law puts its D term on the measured rate, eqs. 24-26) and
no velocity set-point (the reference's slope is drawn instead); the IMU's own samples, the
filters' accelerometer and gyro bias states and the per-source innovations are not logged.

Panels of one family (x, y, z; the velocities; the angles; the rates), drawing the same
lines, share one legend beside the family's first panel, and a family's entries toggle
together; f_z and each motor, drawn alone, have their own. Every angle is broken at its wraps
of +-180 deg. A panel with nothing to draw (NEES and NIS without a filter) says why across it,
with no ticks; log axes label their ticks in full (no "2" for 20). The GNSS
outages are a light red span over every panel; accelerometer mode and failsafe a ribbon along
the top of each panel; a GNSS threat and the filter's flags ribbons along the bottom of the
GNSS panels. y ranges are the data's unless a few samples lie far out (an HDOP spike of
1,579): then the range is the 0.5-99.5 percentiles and the axis title says so.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..sim.results import TERMINAL_EVENTS
from .metrics import distance_to_polyline
from .panels import Panels, column_domains, figure_of, log_ticks, stride, subplot_titles
from .panels import f32 as _f32
from .panels import rgba as _rgba
from .panels import wrap_deg as _wrap_deg
from .style import (
    BANDS,
    ERROR_COLORS,
    GNSS_BANDS,
    GNSS_RIBBON_ALPHA,
    OUTAGE_ALPHA,
    RIBBON_ALPHA,
    RIBBON_HEIGHT,
    band_intervals,
    band_label,
    gnss_band_intervals,
    gnss_band_label,
    satellite_bins,
    saturated_samples,
    welch_psd,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import SimulationResult

#: Most samples drawn per time-series trace; longer logs are drawn every k-th sample.
MAX_POINTS = 4000
#: Width [s] of the bins of the satellite panel (:func:`quadnav.analysis.style.satellite_bins`).
SATELLITE_BIN_S = 1.0
#: Colours: the reference, the estimate and the truth; x, y, z (body or world) components.
SETPOINT_COLOR = "#000000"
ESTIMATE_COLOR = "#2ca02c"
TRUTH_COLOR = "#1f77b4"
AXIS_COLORS = ("#1f77b4", "#ff7f0e", "#9467bd")
MOTOR_COLORS = ("#1f77b4", "#2ca02c", "#9467bd", "#8c564b")
EVENT_COLORS = ("#000000", "#9467bd", "#17becf", "#8c564b", "#e377c2", "#1f77b4")
HDOP_COLOR = "#8c564b"
NIS_COLORS = ("#8c564b", "#17becf", "#9467bd", "#7f7f7f", "#bcbd22", "#1f77b4")
_AX = ("x", "y", "z")
_ANGLES = ("roll", "pitch", "yaw")
#: Every panel the timeline can have: ``key -> (title, y-axis title, relative height,
#: family)``. A family shares one legend (beside its first panel).
PANELS = {
    "x": ("x (east): reference, estimate, truth", "x [m]", 1.0, "position"),
    "y": ("y (north)", "y [m]", 1.0, "position"),
    "z": ("z (up): altitude against its set-point", "z [m]", 1.0, "position"),
    "err": ("position errors, the filter's 3\u03c3 (\u221atrace P)", "error [m]", 1.2, "err"),
    "vx": (
        "v_x: the reference's slope (no velocity set-point is logged), estimate, truth",
        "v_x [m/s]",
        1.0,
        "velocity",
    ),
    "vy": ("v_y", "v_y [m/s]", 1.0, "velocity"),
    "vz": ("v_z (climb rate)", "v_z [m/s]", 1.0, "velocity"),
    "roll": ("roll: the controller's set-point, estimate, truth", "roll [deg]", 1.0, "attitude"),
    "pitch": ("pitch", "pitch [deg]", 1.0, "attitude"),
    "yaw": ("yaw (from east, anticlockwise)", "yaw [deg]", 1.0, "attitude"),
    "p": (
        "roll rate: estimate, truth (no rate set-point is logged)",
        "roll rate [deg/s]",
        1.0,
        "rate",
    ),
    "q": ("pitch rate", "pitch rate [deg/s]", 1.0, "rate"),
    "r": ("yaw rate", "yaw rate [deg/s]", 1.0, "rate"),
    "imu_xy": (
        "specific force of an ideal IMU along the truth, body x and y (the IMU's own "
        "samples are not logged)",
        "f_x, f_y [m/s\u00b2]",
        1.0,
        "imu",
    ),
    # f_z its own family: a family's legend lists every panel's lines, and beside f_x, f_y it
    # listed f_z, drawn in the panel below
    "imu_z": ("specific force, body z (thrust axis)", "f_z [m/s\u00b2]", 0.8, "imu_z"),
    "aid": ("the fused filter's aid states \u00b11\u03c3", "aid state", 1.0, "aid"),
    "sats": ("satellites and HDOP", "satellites", 1.0, "sats"),
    "nees": ("NEES per state group, 95 % \u03c7\u00b2 bounds (3 dof)", "NEES", 1.1, "nees"),
    "nis": (
        "NIS test ratio: NIS / its 97.5 % \u03c7\u00b2 bound, per update size",
        "NIS / bound",
        1.0,
        "nis",
    ),
    "m1": (
        "motor 1 output, normalised: (\u03c9 \u2212 \u03c9_min) / (\u03c9_max \u2212 \u03c9_min)",
        "motor 1",
        0.55,
        "motor",
    ),
    "m2": ("motor 2", "motor 2", 0.55, "motor2"),  # (each motor its own legend, as f_z)
    "m3": ("motor 3", "motor 3", 0.55, "motor3"),
    "m4": ("motor 4", "motor 4", 0.55, "motor4"),
    "events": ("events", "", 0.8, "events"),
}
#: Panels drawn on a log y axis, and the panels that carry the GNSS ribbons.
LOG_PANELS = ("nees", "nis")
#: Panels whose y range clips a few far-out samples (the axis title says so).
ROBUST_PANELS = ("nees", "nis", "aid")
GNSS_PANELS = ("err", "sats", "nees", "nis")
#: Height of a panel of relative height 1 [px], and the gap between two panels [px].
PANEL_PX = 150
GAP_PX = 46


def _stride(n: int, max_points: int = MAX_POINTS) -> int:
    """Step between drawn samples so that at most ``max_points`` of ``n`` are drawn."""
    return stride(n, max_points)


def timeline_panels(res: SimulationResult) -> tuple[str, ...]:
    """The keys of :data:`PANELS` this run's timeline has (the aid states only when the
    filter has some)."""
    aid = res.aid_states is not None and np.isfinite(res.aid_states).any()
    return tuple(k for k in PANELS if k != "aid" or aid)


class _Timeline(Panels):
    """The figure under construction (:class:`~quadnav.analysis.panels.Panels`): adds
    traces to a panel with its family's legend."""

    def __init__(self, res: SimulationResult, keys: tuple[str, ...]):
        super().__init__(
            keys,
            [PANELS[k][0] for k in keys],
            [PANELS[k][2] for k in keys],
            PANEL_PX,
            GAP_PX,
            90,
            secondary=("sats",),
        )
        self.res = res
        self.k = _stride(len(res.time))
        self.t = _f32(res.time[:: self.k])
        # On a uniform grid (the log's) a trace gives x0 and dx instead of its times: half
        # the page's data. A run that ended early logs its last sample off the grid (at the
        # physics step it ended); that one sample is left out of those traces.
        t = res.time[:: self.k]
        dt = float(t[1] - t[0]) if t.size > 1 else 1.0
        n = t.size
        uniform = n > 2 and np.allclose(np.diff(t[: n - 1]), dt, rtol=0, atol=1e-6 * dt)
        if uniform and not np.isclose(t[-1] - t[-2], dt, rtol=0, atol=1e-6 * dt):
            n -= 1
        self.grid = {"x0": float(t[0]), "dx": dt} if uniform else None
        self.n_grid = n if uniform else t.size
        families = list(dict.fromkeys(PANELS[key][3] for key in keys))
        self.legends = {f: "legend" if i == 0 else f"legend{i + 1}" for i, f in enumerate(families)}
        self.first_of = {f: next(k for k in keys if PANELS[k][3] == f) for f in families}
        self.notes: dict[str, str] = {}
        self._shown: set[tuple[str, str]] = set()

    def legend_of(self, key: str) -> str:
        return self.legends[PANELS[key][3]]

    def add(self, key: str, y, name: str, x=None, keep: bool = True, **kw) -> None:
        """A line (or ``mode=...``) on panel ``key`` (``x=None``: on the log's grid); an entry
        already in the family's legend is not repeated (same ``legendgroup``: they toggle
        together)."""
        fam = PANELS[key][3]
        kw.setdefault("legendgroup", f"{fam}:{name}")
        if "showlegend" not in kw:
            kw["showlegend"] = (fam, name) not in self._shown
        self.line(key, x, y, name, keep=keep, **kw)

    def line(self, key: str, x, y, name: str, keep: bool = True, **kw) -> None:
        """:meth:`Panels.line`, with ``x=None`` on the log's grid."""
        if kw.get("showlegend", True):
            self._shown.add((PANELS[key][3], name))
        if x is None:
            y = np.asarray(y)[: self.n_grid]
            if self.grid is None:
                x = self.t
            else:
                kw.update(self.grid)
        super().line(key, x, y, name, keep=keep, **kw)

    def fill(self, key: str, lo, hi, name: str, color: str) -> None:
        """A filled band between ``lo`` and ``hi`` on panel ``key`` (one legend entry)."""
        self.band(key, None, lo, hi, name, _rgba(color, 0.25), f"{PANELS[key][3]}:{name}")


# ------------------------------------------------------------------------------ the panels
def _panel_tracking(tl: _Timeline) -> None:
    """Position, velocity, attitude and rates: the set-point, the estimate and the truth."""
    r, k = tl.res, tl.k
    ref_vel = np.gradient(r.reference[:, :3], r.time, axis=0) if len(r.time) > 1 else None
    x, est = r.state[::k], r.estimate[::k]

    def same(v):
        return v

    groups = (  # panels, first state column, set-point (N, 3), its name, units
        (_AX, 0, r.reference[::k, :3], "reference", same),
        (
            ("vx", "vy", "vz"),
            6,
            None if ref_vel is None else ref_vel[::k],
            "reference's slope",
            same,
        ),
        (_ANGLES, 3, r.attitude_desired[::k], "set-point", np.degrees),
        (("p", "q", "r"), 9, None, "", np.degrees),
    )
    for keys, col, setpoint, sp_name, unit in groups:
        for j, key in enumerate(keys):
            # every angle (a roll through 180 deg too): NaN at a wrap, no line across the panel
            conv = _wrap_deg if key in _ANGLES else unit
            if setpoint is not None:
                # The reference's slope does not set a velocity panel's range: where the
                # reference jumps (re-planned after a failsafe) it is a spike of 400 m/s, and
                # the vehicle's own velocity was a flat line at the bottom of the panel.
                slope = col == 6
                tl.add(
                    key,
                    conv(setpoint[:, j]),
                    sp_name,
                    keep=not slope,
                    line={"color": SETPOINT_COLOR, "width": 1.2, "dash": "dash"},
                )
                if slope:
                    _note_off_axis(tl, key, setpoint[:, j], (est[:, col + j], x[:, col + j]))
            tl.add(
                key, conv(est[:, col + j]), "estimate", line={"color": ESTIMATE_COLOR, "width": 1.2}
            )
            tl.add(key, conv(x[:, col + j]), "truth", line={"color": TRUTH_COLOR, "width": 1.2})


def _note_off_axis(tl: _Timeline, key: str, y, within) -> None:
    """Say in panel ``key``'s title when ``y`` (a line that does not set the range) goes well
    outside the range of the ``within`` lines (which do)."""
    with np.errstate(invalid="ignore"):
        v = np.concatenate([np.asarray(w, dtype=float) for w in within])
        v = v[np.isfinite(v)]
        y = np.asarray(y, dtype=float)
        if not v.size or not np.isfinite(y).any():
            return
        pad = 0.5 * max(float(v.max() - v.min()), 1e-3)
        if np.nanmax(y) > v.max() + pad or np.nanmin(y) < v.min() - pad:
            tl.notes[key] = "the reference's slope leaves the axis where the reference jumps"


def _panel_errors(tl: _Timeline) -> None:
    """Tracking, path and estimation errors [m] with the filter's 3-sigma band."""
    r, k = tl.res, tl.k
    pos, ref, est = r.state[::k, :3], r.reference[::k, :3], r.estimate[::k, :3]
    three_sigma = 3.0 * np.sqrt(np.sum(r.covariance_diag[::k, 0:3], axis=1))
    if np.isfinite(three_sigma).any():
        tl.fill(
            "err",
            np.zeros_like(three_sigma),
            three_sigma,
            "filter's 3\u03c3 of the position error",
            "#787878",
        )
        tl.values["err"].append(three_sigma)
    knots = r.scenario.trajectory.knots()[1]
    lines = (
        (
            "horizontal tracking error",
            np.linalg.norm(pos[:, :2] - ref[:, :2], axis=1),
            ERROR_COLORS["tracking"],
        ),
        (
            "distance from the path",
            distance_to_polyline(np.ascontiguousarray(pos), knots),
            ERROR_COLORS["path"],
        ),
        (
            "estimation error |truth \u2212 estimate|",
            np.linalg.norm(pos - est, axis=1),
            ERROR_COLORS["estimation"],
        ),
    )
    for name, y, color in lines:
        tl.add("err", y, name, line={"color": color, "width": 1.3})


def _panel_imu(tl: _Timeline) -> None:
    """Specific force of an ideal IMU along the truth, body x, y, z [m/s^2]."""
    from ..logs.ulog import imu_from_truth

    _, f, _ = imu_from_truth(tl.res)
    for j in range(3):
        key = "imu_z" if j == 2 else "imu_xy"
        tl.add(key, f[:: tl.k, j], f"f_{_AX[j]} (body)", line={"color": AXIS_COLORS[j], "width": 1})


def _panel_aid(tl: _Timeline) -> None:
    """The fused filter's aid states with +-1 sigma (with a barometer, 1 is its offset)."""
    r, k = tl.res, tl.k
    for j in range(r.aid_states.shape[1]):
        v = r.aid_states[::k, j]
        if not np.isfinite(v).any():
            continue
        s = np.sqrt(r.aid_variances[::k, j])
        name = f"aid state {j + 1}"
        color = AXIS_COLORS[j % 3]
        tl.fill("aid", v - s, v + s, f"{name} \u00b11\u03c3", color)
        tl.add("aid", v, name, line={"color": color, "width": 1.2})
        tl.values["aid"] += [v - s, v + s]
    tl.notes["aid"] = "aid 1: barometer offset [m] when flown"


def _panel_satellites(tl: _Timeline) -> None:
    """Satellites (a step line of the fewest per bin, the range as a band) and HDOP."""
    r = tl.res
    edges, lo, hi = satellite_bins(r.time, r.satellites, SATELLITE_BIN_S)
    te = np.append(edges[:-1], edges[-1])
    name = f"satellites: fewest in each {SATELLITE_BIN_S:g} s (band: range)"
    step = {"shape": "hv", "width": 0}
    tl.add(
        "sats",
        np.append(hi, hi[-1]),
        name,
        x=te,
        line=step,
        showlegend=False,
        hoverinfo="skip",
        legendgroup="sats",
    )
    tl.add(
        "sats",
        np.append(lo, lo[-1]),
        name,
        x=te,
        fill="tonexty",
        legendgroup="sats",
        fillcolor="rgba(23,190,207,0.25)",
        line={**step, "color": "#17becf", "width": 1.5},
    )
    n_min = r.scenario.modes.min_satellites
    tl.add(
        "sats",
        [n_min, n_min],
        f"minimum for a fix ({n_min})",
        x=[tl.t[0], tl.t[-1]],
        line={"color": "black", "dash": "dot", "width": 1},
    )
    hdop = r.hdop[:: tl.k]
    if np.isfinite(hdop).any():
        tl.add(
            "sats",
            hdop,
            "HDOP (right axis)",
            keep=False,
            secondary_y=True,
            line={"color": HDOP_COLOR, "width": 1},
        )
    else:
        tl.notes["sats"] = f"no DOP: the {r.scenario.gps.model} GPS model reports none"


def _panel_consistency(tl: _Timeline) -> None:
    """NEES per state group against the 95 % bounds; NIS over its 97.5 % bound per size."""
    from ..navigation.consistency import NEES_GROUPS, chi2_bounds

    r, k, t = tl.res, tl.k, tl.t
    for j, group in enumerate(NEES_GROUPS):
        y = r.nees[::k, j]
        if np.isfinite(y).any():
            tl.add(
                "nees",
                y,
                f"NEES {group}",
                line={"color": AXIS_COLORS[j], "width": 1},
                visible=True if j == 0 else "legendonly",
            )
    lo3, hi3 = chi2_bounds(3, 1, 0.95)
    # bounds without a NEES would set the empty panel's range (:func:`_empty_panels`)
    for b, shown in ((lo3, False), (hi3, True)) if not tl.is_empty("nees") else ():
        tl.add(
            "nees",
            [b, b],
            "95 % \u03c7\u00b2 bounds, 3 dof",
            x=[t[0], t[-1]],
            keep=False,
            showlegend=shown,
            legendgroup="chi2",
            line={"color": "black", "dash": "dash", "width": 1},
        )
    nis, dof = r.nis[::k], r.nis_dof[::k].astype(np.int64)
    hi = _nis_bounds(dof)[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = nis / hi
    # The log holds the latest update's NIS until the next: a sample is an update where the
    # value changed (a run without updates, an outage, draws nothing instead of a flat line).
    fresh = np.isfinite(ratio) & np.r_[True, np.diff(nis) != 0]
    sizes = [int(d) for d in np.unique(dof[fresh]) if d >= 1]
    for i, d in enumerate(sizes):
        sel = (dof == d) & fresh
        tl.add(
            "nis",
            ratio[sel],
            f"updates of {d} row{'s' if d > 1 else ''}",
            x=t[sel],
            mode="markers",
            marker={"size": 3, "color": NIS_COLORS[i % len(NIS_COLORS)]},
        )
    if sizes:
        tl.add(
            "nis",
            [1.0, 1.0],
            "the bound (ratio 1)",
            x=[t[0], t[-1]],
            keep=False,
            line={"color": "black", "dash": "dash", "width": 1},
        )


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


def _panel_motors(tl: _Timeline) -> None:
    """Each motor's output normalised to its speed range, one panel each, and the samples on
    a limit."""
    r, k = tl.res, tl.k
    m = r.scenario.motors
    span = m.max_speed_radps - m.min_speed_radps
    w = (r.motor_speeds[::k] - m.min_speed_radps) / span
    sat = saturated_samples(r.motor_speeds[::k], m.min_speed_radps, m.max_speed_radps, 0.0)
    pct = 100 * r.saturation_fraction
    for j in range(4):
        key = f"m{j + 1}"
        tl.add(
            key, w[:, j], f"motor {j + 1}", keep=False, line={"width": 1, "color": MOTOR_COLORS[j]}
        )
        on = sat & ((w[:, j] >= 1.0 - 1e-6) | (w[:, j] <= 1e-6))
        tl.add(
            key,
            w[on, j],
            f"on a limit ({pct:.2g} % of control steps, any motor)",
            x=tl.t[on],
            keep=False,
            mode="markers",
            legendgroup="motor:limit",
            marker={"symbol": "line-ns-open", "size": 7, "color": "#d62728"},
        )


def _panel_events(tl: _Timeline) -> None:
    """One marker row per event kind."""
    kinds = sorted({e.kind for e in tl.res.events})
    if not kinds:
        tl.notes["events"] = "none in this run"
        tl.yaxis("events")["showticklabels"] = False
    else:  # the top row clear of the mode ribbon along the panel's top (it covered its markers)
        tl.yaxis("events")["range"] = [-0.6, len(kinds) - 0.2]
    for i, kind in enumerate(kinds):
        ev = tl.res.events_of(kind)
        tl.add(
            "events",
            [kind] * len(ev),
            f"event: {kind}",
            x=[e.time_s for e in ev],
            keep=False,
            mode="markers",
            text=[e.describe() for e in ev],
            hoverinfo="text",
            marker={"symbol": "diamond", "size": 9, "color": EVENT_COLORS[i % len(EVENT_COLORS)]},
        )


# ------------------------------------------------------------------------------ the layout
def axis_refs(fig, row: int) -> tuple[str, str]:
    """``("x3", "y4")``: the references of the primary axes of panel ``row`` (1-based)."""
    sub = fig.get_subplot(row, 1)
    return (
        sub.xaxis.plotly_name.replace("axis", ""),
        sub.yaxis.plotly_name.replace("axis", ""),
    )


def _bands(tl: _Timeline) -> None:
    """The outages as one span over every panel; the modes as a ribbon along the top of
    every panel; the GNSS threat and the filter's flags along the bottom of the GNSS panels.
    One legend entry each (also for a band the run never entered: its label says "none"), in
    the first legend."""
    res, keys = tl.res, tl.keys
    top = (1.0 - RIBBON_HEIGHT, 1.0, RIBBON_ALPHA)
    bands = [
        (key, spans, band_label(key, spans), BANDS[key][1])
        + ((0.0, 1.0, OUTAGE_ALPHA) if key == "outage" else top)
        + (keys,)
        for key, spans in band_intervals(res).items()
    ]
    bands += [
        (
            key,
            spans,
            gnss_band_label(key, res),
            GNSS_BANDS[key][1],
            i * RIBBON_HEIGHT,
            (i + 1) * RIBBON_HEIGHT,
            GNSS_RIBBON_ALPHA,
            tuple(p for p in keys if p in GNSS_PANELS),
        )
        for i, (key, spans) in enumerate(gnss_band_intervals(res).items())
    ]
    for key, spans, name, color, y0, y1, opacity, panels in bands:
        first = True
        for panel in panels:
            for start, end in spans or [(0.0, 0.0)]:  # an empty rect keeps the legend entry
                tl.span(
                    panel,
                    start,
                    end,
                    y0,
                    y1,
                    fillcolor=color,
                    opacity=opacity,
                    name=name,
                    legendgroup=key,
                    showlegend=first,
                    legend="legend",
                )
                first = False
    # Mode switches and run-ending events: one dotted line down the whole timeline.
    top_y, bottom_y = tl.domain(keys[0])[1], tl.domain(keys[-1])[0]
    for e in res.events:
        if e.kind == "mode_switch" or e.kind in TERMINAL_EVENTS:
            tl.layout["shapes"].append(
                dict(
                    type="line",
                    x0=e.time_s,
                    x1=e.time_s,
                    y0=bottom_y,
                    y1=top_y,
                    xref="x",
                    yref="paper",
                    line={"color": "#444", "dash": "dot", "width": 1},
                )
            )


def _ranges(tl: _Timeline) -> None:
    """Each panel's y range from its values (robust: a spike is clipped and the title says
    so), padded; decades only on the log axes; the motors on [0, 1]."""

    for key in tl.keys:
        ytitle = PANELS[key][1]
        log = key in LOG_PANELS
        kw: dict = {"type": "log", "exponentformat": "power"} if log else {}
        if key.startswith("m") and key[1:].isdigit():
            kw.update(range=[-0.08, 1.08], tickvals=[0, 0.5, 1])
        # A spike is clipped only where it is an artefact of the signal (an HDOP of 1,579,
        # a NEES of 10^6 as a filter restarts); a flight's own extremes stay in view.
        lim = tl.limits(key, log=log, pct=(0.5, 99.5) if key in ROBUST_PANELS else (0, 100))
        if lim is not None and "range" not in kw:
            lo, hi = lim.lo, lim.hi
            if log:
                kw["range"] = [math.log10(lo), math.log10(hi)]
                kw.update(log_ticks(lo, hi))
            else:
                kw["range"] = [lo, hi]
            note = lim.note()
            if note:
                ytitle += f"<br>({note})"
        axes = [tl.yaxis(key)] + ([tl.yaxis(key, True)] if key == "sats" else [])
        for ax in axes:
            ax.update(title={"font": {"size": 11}, "text": ytitle}, **kw)
    _empty_panels(tl)
    if "sats" in tl.keys and np.isfinite(tl.res.hdop).any():
        hdop = tl.res.hdop
        top, biggest = hdop_ceiling(hdop), float(np.nanmax(hdop))
        title = "HDOP"
        if biggest > top:
            title += f"<br>(axis to {top:.3g}; max {biggest:,.0f})"
        tl.yaxis("sats", True).update(
            title={"font": {"size": 11}, "text": title},
            range=[0, 1.04 * min(top, biggest)],
            tickmode="auto",
        )


def _empty_panels(tl: _Timeline) -> None:
    """Say on each panel that has nothing to draw why (an empty frame with ticks read as a
    plotting bug); the events panel says so in its title (:func:`_panel_events`)."""
    sc = tl.res.scenario
    no_filter = "no filter in this run: estimator.enabled = false"
    why = {
        "nees": no_filter if not sc.estimator.enabled else "no NEES logged in this run",
        "nis": no_filter
        if not sc.estimator.enabled
        else f"no measurement update in this run (the {sc.estimator.strategy} estimator "
        "logged no NIS)",
        "sats": "no satellites logged in this run",
    }
    for key in tl.keys:
        if key != "events" and tl.is_empty(key):
            tl.say_empty(key, why.get(key, "nothing logged for this panel in this run"))


def hdop_ceiling(hdop: np.ndarray) -> float:
    """Top of the HDOP axis: twice the 95th percentile, at least 3. A receiver with three
    satellites in view reports an HDOP of hundreds (1,579 in one run); drawn to that, the
    1-3 that matter are a flat line. Above it the trace leaves the panel, and the axis title
    gives the largest value."""
    v = hdop[np.isfinite(hdop)]
    return max(3.0, 2.0 * float(np.percentile(v, 95))) if v.size else 3.0


def _legends(tl: _Timeline) -> None:
    """One legend per family, beside the top of its first panel."""
    for fam, name in tl.legends.items():
        right_axis = fam == "sats" and np.isfinite(tl.res.hdop).any()
        x = 1.085 if right_axis else 1.02
        tl.legend_beside(name, tl.first_of[fam], x, "rgba(255,255,255,0.85)")


def timeline_figure(res: SimulationResult):
    """The panels of :func:`timeline_panels` on one linked time axis. Returns a Plotly
    figure."""
    return figure_of(timeline_spec(res))


def timeline_spec(res: SimulationResult) -> dict:
    """:func:`timeline_figure` as the figure's dict (what the page writes)."""
    tl = _Timeline(res, timeline_panels(res))
    panels = [
        _panel_tracking,
        _panel_errors,
        _panel_imu,
        _panel_satellites,
        _panel_consistency,
        _panel_motors,
        _panel_events,
    ]
    if "aid" in tl.keys:
        panels.insert(3, _panel_aid)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):  # a diverged flight
        for panel in panels:
            panel(tl)
    _ranges(tl)
    _bands(tl)
    _legends(tl)
    return tl.spec(
        [float(res.time[0]), float(res.time[-1])],
        "time [s]",
        {"l": 70, "r": 290, "t": 30, "b": 40},
        4,
        tl.notes,
        tickfont={"size": 10},
    )


def imu_spectrum_figure(res: SimulationResult):
    """Welch power spectral density of the ideal IMU's specific force and of the true body
    rates [per Hz], log-log. ``None`` for a log too short for a spectrum."""
    spec = imu_spectrum_spec(res)
    return None if spec is None else figure_of(spec)


def imu_spectrum_spec(res: SimulationResult) -> dict | None:
    """:func:`imu_spectrum_figure` as the figure's dict (what the page writes)."""
    from ..logs.ulog import imu_from_truth

    t = res.time
    if t.size < 64:
        return None
    fs = 1.0 / float(np.median(np.diff(t)))
    _, f, _ = imu_from_truth(res)
    w = res.state[:, 9:12]
    columns = column_domains((1, 1), 0.1)
    titles = ("specific force (ideal IMU), body x, y, z", "body rates (truth), roll, pitch, yaw")
    # Each panel's title above its legend, the legend a row above the panel: drawn inside,
    # the legend covered f_z's trace (wherever it sits, some run's spectrum is under it).
    layout = {"annotations": subplot_titles(titles, columns)}
    for a in layout["annotations"]:
        a["yshift"] = 24
    data = []
    nper = int(min(1024, 2 ** int(math.log2(t.size // 4))))
    for col, (series, names, unit) in enumerate(
        (
            (f, [f"f_{a}" for a in _AX], "(m/s\u00b2)\u00b2/Hz"),
            (w, ["roll rate", "pitch rate", "yaw rate"], "(rad/s)\u00b2/Hz"),
        ),
        start=1,
    ):
        x, y = ("x", "y") if col == 1 else (f"x{col}", f"y{col}")
        for j in range(3):
            with np.errstate(invalid="ignore", over="ignore"):  # a diverged flight
                v = np.nan_to_num(series[:, j] - np.nanmean(series[:, j]))
                freq, psd = welch_psd(v, fs, nper)
            data.append(
                {
                    "type": "scatter",
                    "x": _f32(freq[1:]),
                    "y": _f32(psd[1:]),
                    "mode": "lines",
                    "name": names[j],
                    "line": {"color": AXIS_COLORS[j], "width": 1.2},
                    "legend": "legend" if col == 1 else "legend2",
                    "xaxis": x,
                    "yaxis": y,
                }
            )
        # Ticks written in full (Plotly's labels 20 and 50 Hz as "2" and "5" after 10)
        layout["xaxis" + x[1:]] = {
            "anchor": y,
            "domain": columns[col - 1],
            "type": "log",
            "title": {"text": "frequency [Hz]"},
            **log_ticks(float(freq[1]), float(freq[-1]), full_decades=3.0),
        }
        layout["yaxis" + y[1:]] = {
            "anchor": x,
            "domain": [0.0, 1.0],
            "type": "log",
            "exponentformat": "power",
            "dtick": 2,
            "title": {"text": unit},
        }
    layout.update(
        height=400,
        template="plotly_white",
        margin={"l": 70, "r": 20, "t": 80, "b": 50},
        **{
            name: {
                "orientation": "h",
                "x": columns[i][0],
                "y": 1.0,
                "yanchor": "bottom",
                "font": {"size": 10},
            }
            for i, name in enumerate(("legend", "legend2"))
        },
    )
    return {"data": data, "layout": layout}


__all__ = ["MAX_POINTS", "PANELS", "imu_spectrum_figure", "timeline_figure", "timeline_panels"]
