"""What the matplotlib figures and the HTML report share: band colours, intervals, binning.

Colours: the bands (GPS outage, accelerometer mode, failsafe) use colours that no data line
uses. The outage is a light red span over the whole height of a time panel; the navigation
modes are a ribbon along the top of the panel, so that an outage and a mode that coincide (the
usual case) stay two colours instead of mixing into one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..navigation.modes import MODE_ACCEL, MODE_FAILSAFE
from .metrics import outage_windows, segments

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import SimulationResult

#: ``key -> (legend label, colour)`` of the shaded bands.
BANDS = {
    "outage": ("GPS outage (fewer satellites than modes.min_satellites)", "#d62728"),
    "accel": ("accelerometer mode (dead reckoning)", "#e6ab02"),
    "failsafe": ("failsafe (position declared invalid)", "#3b3b3b"),
}
#: Opacity of the outage span and of the mode ribbons.
OUTAGE_ALPHA = 0.14
RIBBON_ALPHA = 0.85
#: Share of a panel's height, at its top, taken by the mode ribbon.
RIBBON_HEIGHT = 0.07
#: Data-line colours of the error panels (none of them a band colour).
ERROR_COLORS = {
    "tracking": "#1f77b4",
    "path": "#2ca02c",
    "estimation": "#000000",
    "sigma": "#8c8c8c",
}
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
