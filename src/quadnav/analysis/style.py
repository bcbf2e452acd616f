"""What the matplotlib figures and the HTML report share: band colours, intervals, binning.

Colours: the bands (GPS outage, accelerometer mode, failsafe) use colours that no data line
uses. The outage is a light red span over the whole height of a time panel; the navigation
modes are a ribbon along the top of the panel, so that an outage and a mode that coincide (the
usual case) stay two colours instead of mixing into one. One hue per meaning, in every figure:
red an outage, amber accelerometer mode, dark grey failsafe, purple an alarm (the fixes the
filter flagged, RAIM), dark brown a GNSS threat acting. A filled area that can lie inside an
outage (the satellites' range, the ribbons) is drawn opaque in the colour it has on white
(:func:`over_white`), in front of the outage span: translucent, the satellites' cyan and the
outage's red mixed into a grey that read as failsafe. The filter's 3 sigma area is drawn
only outside outages (inside one, its edge).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..navigation.modes import MODE_ACCEL, MODE_FAILSAFE
from .metrics import outage_windows, segments

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import SimulationResult


def plain(text) -> str:
    """``text`` (a scenario's or campaign's name, a case label, a log's file name: anything a
    user wrote) as a figure shows it literally. matplotlib reads ``$...$`` as mathtext, and a
    name such as ``$\\frobnicate{x}$`` made ``savefig`` raise; every ``$`` is escaped. A legend
    leaves out a label that starts with ``_``: such text gets a leading space. The one helper
    for user text in figures (HTML escapes it with :func:`html.escape`)."""
    text = str(text).replace("$", r"\$")
    return " " + text if text.startswith("_") else text


#: The colour of a GNSS outage in every figure and page (matplotlib and Plotly): the flight
#: figures' outage span, the consistency figures' outage phases, a replay's denial windows.
OUTAGE_COLOR = "#d62728"
#: ``gid`` of every matplotlib artist that shades an outage, so that a test can find them all.
OUTAGE_GID = "gnss-outage"

#: ``key -> (legend label, colour)`` of the shaded bands.
BANDS = {
    "outage": ("GPS outage (fewer satellites than modes.min_satellites)", OUTAGE_COLOR),
    "accel": ("accelerometer mode (dead reckoning)", "#e6ab02"),
    "failsafe": ("failsafe (position declared invalid)", "#3b3b3b"),
}
#: ``key -> (legend label, colour)`` of the GNSS-integrity ribbons along the bottom of a time
#: panel: when a scenario's GNSS threat (``[faults]``, ``docs/threats.md``) acts, the truth,
#: and when the fused filter's consistency test flags the fixes, what the filter noticed.
#: Drawn only for a run that has either (:func:`gnss_band_intervals`).
GNSS_BANDS = {
    # dark brown: its former pink, at the ribbon's opacity, read as the outage's light red
    "threat": ("GNSS threat acting", "#543005"),
    "flagged": ("fixes flagged by the filter's NIS test", "#5e3c99"),
}
#: Opacity of the GNSS ribbons: they lie under the data lines at the bottom of a panel.
GNSS_RIBBON_ALPHA = 0.5
#: Colour of the RAIM alarm markers (an alarm's onset: the residual test has no end event):
#: the alarm colour, the flagged fixes' purple.
RAIM_COLOR = GNSS_BANDS["flagged"][1]
#: Opacity of the outage span and of the mode ribbons.
OUTAGE_ALPHA = 0.14
RIBBON_ALPHA = 0.85
#: Share of a panel's height, at its top, taken by the mode ribbon.
RIBBON_HEIGHT = 0.07
#: Data-line colours of the error panels (none of them a band colour, nor the path views'
#: blue of the true path: the tracking error in that blue read as "actual (truth)").
ERROR_COLORS = {
    "tracking": "#e7298a",
    "path": "#2ca02c",
    "estimation": "#000000",
    "sigma": "#8c8c8c",
}
#: Colours of the x, y, z positions over time (Fig. 9 (a)): none the true path's blue, nor
#: the distance from the path's green of the same figure.
POSITION_COLORS = ("#7570b3", "#e7298a", "#a6761d")
#: Colour of the satellite count in the flight figures (a band colour for none of the others).
SATELLITE_COLOR = "#17becf"
#: Opacity of the satellites' range band, as it would look drawn translucent on white.
SATELLITE_BAND_ALPHA = 0.25


def over_white(color, alpha: float) -> str:
    """``color`` drawn with opacity ``alpha`` on white, as an opaque colour (``"#rrggbb"``).

    A translucent fill inside an outage mixes with the outage's light red: the satellites'
    cyan range became a grey like the failsafe's. Drawn opaque in this colour above the outage
    span, it looks as it does elsewhere, and so does the outage around it."""
    from matplotlib.colors import to_hex, to_rgb

    rgb = np.asarray(to_rgb(color))
    return to_hex(alpha * rgb + (1.0 - alpha) * np.ones(3))


#: Obstacles of ``scenario.world`` in the path views.
OBSTACLE_COLORS = {"building": "#8c8c8c", "bridge": "#8c564b"}


def band_intervals(res: SimulationResult) -> dict[str, list[tuple[float, float]]]:
    """``{"outage" | "accel" | "failsafe": [(start_s, end_s), ...]}`` of a run [s]."""
    t = res.time
    out = {"outage": outage_windows(t, res.satellites, res.scenario.modes.min_satellites)}
    for key, mode in (("accel", MODE_ACCEL), ("failsafe", MODE_FAILSAFE)):
        out[key] = [
            (float(t[a]), float(t[min(b, len(t) - 1)])) for a, b in segments(res.mode == mode)
        ]
    return out


def gnss_band_intervals(res: SimulationResult) -> dict[str, list[tuple[float, float]]]:
    """``{"threat": [...], "flagged": [...]}`` [s]: the windows of the scenario's GNSS threats
    (one that lasts ``duration_s = 0`` runs to the end of the log) and the filter's alarms,
    from each ``gnss_inconsistent`` event to the next ``gnss_consistent`` (or the end); ``{}``
    for a run with neither, or without a logged row (stopped before its first tick)."""
    if res.time.size == 0:
        return {}
    t_end = float(res.time[-1])
    faults = res.scenario.faults
    threat = []
    for name in faults.threats():
        f = getattr(faults, name)
        end = t_end if f.duration_s <= 0.0 else min(f.start_s + f.duration_s, t_end)
        threat.append((float(f.start_s), float(end)))
    flagged, start = [], None
    for e in res.events:
        if e.kind == "gnss_inconsistent" and start is None:
            start = e.time_s
        elif e.kind == "gnss_consistent" and start is not None:
            flagged.append((start, e.time_s))
            start = None
    if start is not None:
        flagged.append((start, t_end))
    return {"threat": sorted(threat), "flagged": flagged} if threat or flagged else {}


def gnss_band_label(key: str, res: SimulationResult) -> str:
    """Legend label of GNSS ribbon ``key``: the threats by name; for the flags, how long after
    the first threat began the first came (``threat_detection_delay_s`` of the metrics)."""
    name = GNSS_BANDS[key][0]
    faults = res.scenario.faults
    spans = gnss_band_intervals(res).get(key, [])
    if key == "threat":
        threats = ", ".join(faults.threats())
        return f"{name} ({threats})" if threats else f"{name}: none"
    if not res.scenario.fused:
        return f"{name}: none (paper switching runs no consistency test)"
    if not spans:
        return f"{name}: none"
    starts = [getattr(faults, n).start_s for n in faults.threats()]
    if not starts:
        return f"{name}: first at {spans[0][0]:.1f} s (no threat: false alarm)"
    after = [a for a, _ in spans if a >= min(starts)]
    if not after:
        return f"{name}: none after the threat began"
    return f"{name}: first {after[0] - min(starts):.1f} s after the threat began"


def raim_alarm_times(res: SimulationResult) -> list[float]:
    """Times [s] of the RAIM alarms' onsets (``raim_alarm`` events)."""
    return [e.time_s for e in res.events if e.kind == "raim_alarm"]


def band_label(key: str, spans: list) -> str:
    """The legend label of band ``key``, saying "none" when the run never entered it."""
    return BANDS[key][0] + ("" if spans else ": none")


def satellite_bins(time_s: np.ndarray, satellites: np.ndarray, bin_s: float = 1.0):
    """Fewest and most satellites in each ``bin_s`` [s] of the log.

    The simple GPS model draws a count per epoch at random; drawn sample by sample it fills the
    panel as a solid block. Per bin, the minimum (what decides the fix) reads as a step line
    and the range as a band. Returns ``(edges_s (B+1,), min (B,), max (B,))``.
    """
    t0, t1 = float(time_s[0]), float(time_s[-1])
    n = max(1, int(np.ceil((t1 - t0) / bin_s)))
    edges = t0 + bin_s * np.arange(n + 1)
    idx = np.minimum(((time_s - t0) / bin_s).astype(np.int64), n - 1)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    np.minimum.at(lo, idx, satellites)
    np.maximum.at(hi, idx, satellites)
    empty = ~np.isfinite(lo)
    lo[empty] = np.nan
    hi[empty] = np.nan
    return edges, lo, hi


def obstacles(res: SimulationResult) -> list[tuple[str, tuple[float, ...]]]:
    """``[("building" | "bridge", (x0, x1, y0, y1, z0, z1)), ...]`` of the scenario's world [m]."""
    w = res.scenario.world
    items = [("building", (b[0], b[1], b[2], b[3], 0.0, b[4])) for b in w.buildings]
    items += [("bridge", (b[0], b[1], b[2], b[3], b[4], b[5])) for b in w.bridges]
    return [(k, tuple(float(v) for v in box)) for k, box in items]


def saturated_samples(omega_radps: np.ndarray, lo: float, hi: float, tol: float = 1e-6):
    """Samples (N,) at which any motor's logged speed (N, 4) [rad/s] is on a limit, within
    ``tol`` relative. The loop counts saturation per control step; this is what the log shows."""
    span = tol * max(hi, 1.0)
    return np.any((omega_radps >= hi - span) | (omega_radps <= lo + span), axis=1)


def padded_range(lo: float, hi: float, pad: float = 0.05, min_span: float = 1.0):
    """``[lo, hi]`` widened by ``pad`` of the span on each side (at least ``min_span`` wide in
    all), so that a path on the edge of its box is not drawn on the frame of the plot."""
    span = max(hi - lo, min_span)
    mid = 0.5 * (lo + hi)
    half = 0.5 * span * (1.0 + 2.0 * pad)
    return [mid - half, mid + half]


#: Percentiles a clipped axis keeps (a crash spike at the end of a log is not the range).
ROBUST_PERCENTILES = (0.5, 99.5)


class Limits(NamedTuple):
    """Axis limits and which side of the data they cut off (:func:`robust_limits`)."""

    lo: float
    hi: float
    low_clipped: bool
    high_clipped: bool

    def note(self, pct=ROBUST_PERCENTILES, low: bool = True) -> str:
        """What an axis title says about the clipping ("" for none); ``low=False``: say
        nothing of the low side (a floor of its own is set there)."""
        lo_c = self.low_clipped and low
        if lo_c and self.high_clipped:
            return f"clipped: {pct[0]:g}-{pct[1]:g} %ile"
        if self.high_clipped:
            return f"clipped above {pct[1]:g} %ile"
        if lo_c:
            return f"clipped below {pct[0]:g} %ile"
        return ""


def robust_limits(values, log: bool = False, pct=ROBUST_PERCENTILES, pad: float = 0.06):
    """:class:`Limits` of ``values`` (any shape, NaN ignored): each side at the data's
    extreme, unless that lies more than half the ``pct`` percentiles' span beyond the
    percentile (a spike: then at the percentile); padded by ``pad`` of the span (in decades
    on a log axis, of the positive values). ``None`` when nothing is finite."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if log:
        v = np.log10(v[v > 0])
    if v.size == 0:
        return None
    lo, hi = (float(x) for x in np.percentile(v, pct))
    span = hi - lo
    if span <= 0:
        span = 1.0 if log else max(abs(hi), 1.0) * 0.1
    full_lo, full_hi = float(v.min()), float(v.max())
    low_c, high_c = full_lo < lo - 0.5 * span, full_hi > hi + 0.5 * span
    lo = (lo if low_c else full_lo) - pad * span
    hi = (hi if high_c else full_hi) + pad * span
    if log:
        return Limits(10.0**lo, 10.0**hi, low_c, high_c)
    return Limits(lo, hi, low_c, high_c)


def welch_psd(x: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """One-sided power spectral density of ``x`` by Welch's method: Hann-windowed segments of
    ``nperseg`` samples overlapping by half, each less its mean, their periodograms averaged
    and scaled to a density [unit^2/Hz] (what ``scipy.signal.welch`` computes with its
    defaults: the tests compare the two). Here because importing ``scipy.signal`` takes
    seconds, more than the whole flight review. Returns ``(freq [Hz], psd)``."""
    x = np.asarray(x, dtype=np.float64)
    nperseg = min(int(nperseg), x.size)
    step = nperseg - nperseg // 2  # an overlap of nperseg // 2, as SciPy's default
    starts = np.arange(0, x.size - nperseg + 1, step)
    seg = x[starts[:, None] + np.arange(nperseg)[None, :]]
    seg = seg - seg.mean(axis=1, keepdims=True)
    win = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(nperseg) / nperseg)  # periodic Hann
    psd = (np.abs(np.fft.rfft(seg * win, axis=1)) ** 2).mean(axis=0) / (fs * (win**2).sum())
    # one-sided: every bin but DC (and Nyquist, for an even length) carries both halves
    psd[1 : psd.size - (1 if nperseg % 2 == 0 else 0)] *= 2.0
    return np.fft.rfftfreq(nperseg, 1.0 / fs), psd
