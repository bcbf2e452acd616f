"""Figures. Every function returns a :class:`matplotlib.figure.Figure` and never shows it.

The figures follow the paper's Figures 7-10 and share one layout: a top row with the 3-D path
(equal aspect), its top (x-y) and side (x-z) views, the world's buildings and bridge decks drawn
in all three; a bottom row of panels over time. GPS outages are a light red span over a time
panel's height, accelerometer mode and failsafe a ribbon along its top (colours in
:mod:`quadnav.analysis.style`, used by no data line); a run with a GNSS threat or a filter's
alarm also gets two ribbons along the bottom (the threat acting, the fixes flagged) and a
marker at each RAIM alarm. One legend under the figure names the bands.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullFormatter

from ..navigation.modes import MODE_ACCEL
from .metrics import distance_to_polyline, outage_windows
from .style import (
    BANDS,
    ERROR_COLORS,
    GNSS_BANDS,
    GNSS_RIBBON_ALPHA,
    OBSTACLE_COLORS,
    OUTAGE_ALPHA,
    OUTAGE_COLOR,
    OUTAGE_GID,
    POSITION_COLORS,
    RAIM_COLOR,
    RIBBON_ALPHA,
    RIBBON_HEIGHT,
    SATELLITE_BAND_ALPHA,
    SATELLITE_COLOR,
    band_intervals,
    band_label,
    gnss_band_intervals,
    gnss_band_label,
    obstacles,
    over_white,
    plain,
    raim_alarm_times,
    satellite_bins,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import SimulationResult

TRUE_STYLE = {"color": "tab:blue", "lw": 1.2}
REF_STYLE = {"color": "k", "lw": 1.0, "ls": "--"}
#: ``gid`` of the path lines drawn in accelerometer mode (in the band's colour, on purpose).
ACCEL_PATH_GID = "accelerometer-mode-path"
#: ``gid`` of the RAIM alarm markers.
RAIM_GID = "raim-alarm"
#: Default size [in] of the four-panel flight figures (fig7-fig10, flight.png).
FIGSIZE = (13.0, 8.5)
#: Drawing order in a time panel: the outage span at the back, the opaque fills (satellite
#: range, GNSS ribbons at the bottom, mode ribbons at the top) in front of it, so that no fill
#: mixes with the outage's red into another band's colour; data lines (zorder 2) over all.
Z_OUTAGE, Z_FILL, Z_RIBBON = 0.3, 0.6, 0.8
#: Opacity the filter's 3 sigma area would have on white (it is drawn opaque in that colour).
SIGMA_ALPHA = 0.3


#: ``gid`` of the mode ribbons along the top of a time panel and of the GNSS ribbons along
#: its bottom (for tests and callers that look them up).
RIBBON_GID = "band-ribbon"


def _shade(ax, res: SimulationResult) -> None:
    """Outages as a light red span over the panel's height, accelerometer mode and failsafe as
    a ribbon along its top (labelled ``_nolegend_``: :func:`_figure_legend` names them once).
    The ribbons are opaque, in the colour they have on white, in front of the outage: the
    same colour inside an outage as outside it."""
    _shade_gnss(ax, res)
    for key, spans in band_intervals(res).items():
        for start, end in spans:
            if key == "outage":
                ax.axvspan(start, end, color=OUTAGE_COLOR, alpha=OUTAGE_ALPHA, lw=0,
                           label="_nolegend_", gid=OUTAGE_GID, zorder=Z_OUTAGE)  # fmt: skip
            else:
                ax.axvspan(
                    start,
                    end,
                    ymin=1.0 - RIBBON_HEIGHT,
                    ymax=1.0,
                    color=over_white(BANDS[key][1], RIBBON_ALPHA),
                    lw=0,
                    zorder=Z_RIBBON,
                    label="_nolegend_",
                    gid=RIBBON_GID,
                )


def _shade_gnss(ax, res: SimulationResult) -> None:
    """The GNSS ribbons along the bottom of the panel, under the data lines: the threat at the
    very bottom, the filter's flags above it, and a marker at each RAIM alarm's onset."""
    for i, (key, spans) in enumerate(gnss_band_intervals(res).items()):
        for start, end in spans:
            ax.axvspan(
                start,
                end,
                ymin=i * RIBBON_HEIGHT,
                ymax=(i + 1) * RIBBON_HEIGHT,
                color=over_white(GNSS_BANDS[key][1], GNSS_RIBBON_ALPHA),
                lw=0,
                zorder=Z_RIBBON,
                label="_nolegend_",
                gid=RIBBON_GID,
            )
    times = raim_alarm_times(res)
    if times:
        ax.plot(
            times,
            [2.5 * RIBBON_HEIGHT] * len(times),
            "v",
            color=RAIM_COLOR,
            ms=5,
            transform=ax.get_xaxis_transform(),
            label="_nolegend_",
            gid=RAIM_GID,
        )


def band_handles(*runs: SimulationResult) -> list:
    """Legend handles of the three bands over ``runs`` (label says "none" when absent), then
    of the GNSS ribbons and RAIM markers for a single run that has them."""
    spans: dict[str, list] = {k: [] for k in BANDS}
    for r in runs:
        for key, v in band_intervals(r).items():
            spans[key] += v
    handles = [
        Patch(facecolor=OUTAGE_COLOR, alpha=OUTAGE_ALPHA * 2.5, label=band_label(key, v))
        if key == "outage"
        else Patch(
            facecolor=over_white(BANDS[key][1], RIBBON_ALPHA),  # as the ribbon is drawn
            label=band_label(key, v) + (" (ribbon at the top)" if v else ""),
        )
        for key, v in spans.items()
    ]
    if len(runs) == 1 and gnss_band_intervals(runs[0]):
        res = runs[0]
        handles += [
            Patch(
                facecolor=over_white(GNSS_BANDS[key][1], GNSS_RIBBON_ALPHA),
                label=gnss_band_label(key, res) + " (ribbon at the bottom)",
            )
            for key in GNSS_BANDS
        ]
        n = len(raim_alarm_times(res))
        if n:
            handles.append(
                Line2D([], [], ls="", marker="v", ms=5, color=RAIM_COLOR,
                       label=f"RAIM alarm ({n}, first at {raim_alarm_times(res)[0]:.1f} s)")
            )  # fmt: skip
    return handles


def _figure_legend(fig: Figure, path_axes, *runs: SimulationResult) -> None:
    """One legend under the figure: the path row's lines and obstacles (from ``path_axes``,
    the 3-D and top views) and the outage, accelerometer-mode and failsafe bands.

    The path drawn in accelerometer mode and the mode's ribbon are one entry, both symbols
    side by side: two entries that both began "accelerometer mode" read as two things."""
    handles, labels = [], []
    accel_line = None
    for ax in path_axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if getattr(h, "get_gid", lambda: None)() == ACCEL_PATH_GID:
                accel_line = accel_line or h
            elif lab not in labels:
                handles.append(h)
                labels.append(lab)
    bands = band_handles(*runs)
    band_labels = [b.get_label() for b in bands]
    if accel_line is not None:
        i = next(i for i, b in enumerate(bands) if b.get_label().startswith(BANDS["accel"][0]))
        bands[i] = (accel_line, bands[i])
        band_labels[i] = accel_legend_label(runs[0])
    _fitting_legend(fig, handles + bands, labels + band_labels)


def legend_columns(n: int) -> list[int]:
    """Column counts to try for a legend of ``n`` entries, fewest rows first, each the fewest
    columns that give that many rows: in 4 columns, 5 entries put one alone on a second
    row ("actual (truth)" under "desired", as if wrapped); in 3 they fill two rows evenly."""
    cols = []
    for rows in range(1, n + 1):
        c = -(-n // rows)
        if c not in cols:
            cols.append(c)
    return cols


def _fitting_legend(fig: Figure, handles: list, labels: list[str]) -> None:
    """The figure's legend under the axes in as few rows as fit its width, the entries spread
    evenly over them (:func:`legend_columns`): the long labels (the GNSS ribbons',
    accelerometer mode's) were cut off at both edges."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = FigureCanvasAgg(fig).get_renderer()
    for ncols in legend_columns(len(handles)):
        leg = fig.legend(
            handles=handles,
            labels=labels,
            loc="outside lower center",
            ncols=ncols,
            fontsize=8,
            frameon=False,
            handler_map={tuple: HandlerTuple(ndivide=None, pad=0.4)},
        )
        if ncols == 1 or leg.get_window_extent(renderer).width <= 0.995 * fig.bbox.width:
            return
        leg.remove()


#: Style of the free-inertial drift envelope, per multiple of sigma.
DRIFT_STYLE = {1: {"ls": "--", "lw": 1.0}, 3: {"ls": "-", "lw": 1.2}}
#: Dark teal: its former purple was the alarm colour's (the flagged fixes, RAIM).
DRIFT_COLOR = "#01665e"


def drift_label(spec_name: str, n_sigma: int) -> str:
    """Legend label of a free-inertial drift envelope line (tests look figures up by it)."""
    return f"free-inertial drift {n_sigma}\N{GREEK SMALL LETTER SIGMA} ({spec_name})"


def _drift_envelope(ax, res: SimulationResult) -> bool:
    """Expected open-loop drift of the scenario's IMU from the start of each outage.

    Drawn over each outage (when dead reckoning has nothing else to go on): the horizontal RMS
    error ``sigma_h = sqrt(sigma_x^2 + sigma_y^2)`` of
    :func:`quadnav.sensors.imu.free_inertial_drift` ("1 sigma") and ``3 sigma_h``, with the
    scenario's gyro calibration and gravity. Each legend entry gives the value at the end of
    the longest outage. On a linear axis the y limits are kept, so that an envelope that
    outgrows the measured errors leaves the panel rather than squash them. Returns whether
    anything was drawn.
    """
    sc = res.scenario
    if not sc.imu.enabled:
        return False
    windows = outage_windows(res.time, res.satellites, sc.modes.min_satellites)
    if not windows:
        return False
    from ..sensors.imu import free_inertial_drift

    spec = sc.imu.spec()

    def sigma_h(dt_s):
        return free_inertial_drift(
            spec,
            dt_s,
            sc.vehicle.gravity_mps2,
            gyro_turn_on_calibrated=sc.imu.gyro_turn_on_calibrated,
        ).horizontal_rms_m

    longest_s = max(end - start for start, end in windows)
    at_longest = float(sigma_h(longest_s)[0])
    ylim = ax.get_ylim()
    linear = ax.get_yscale() == "linear"
    for n_sigma, style in DRIFT_STYLE.items():
        off = linear and n_sigma * at_longest > ylim[1]
        label = (
            f"{drift_label(spec.name, n_sigma)}: {n_sigma * at_longest:.3g} m after "
            f"{longest_s:.3g} s" + (", off scale" if off else "")
        )
        for i, (start, end) in enumerate(windows):
            t = np.linspace(start, end, 200)
            ax.plot(
                t,
                n_sigma * sigma_h(t - start),
                color=DRIFT_COLOR,
                **style,
                label=label if i == 0 else "_nolegend_",
            )
    if linear:
        ax.set_ylim(ylim)
    return True


def _oracle(res: SimulationResult) -> bool:
    """Whether ``res`` flies accelerometer mode on the paper's oracle accelerometer."""
    from ..sim.tuning import accelerometer_mode_source

    return not res.scenario.fused and accelerometer_mode_source(res.scenario) == "oracle"


def accel_mode_label(res: SimulationResult) -> str:
    """ "accelerometer mode", saying so when it runs on the paper's oracle accelerometer."""
    if _oracle(res):
        return "accelerometer mode (oracle: eq. 15 on the true thrust)"
    return "accelerometer mode"


def accel_legend_label(res: SimulationResult) -> str:
    """The one legend entry of accelerometer mode in a figure that also draws the path flown
    in it (a thick line in the band's colour, beside the ribbon's patch)."""
    oracle = ", oracle accelerometer (eq. 15)" if _oracle(res) else ""
    return BANDS["accel"][0] + f"{oracle}: thick path, ribbon at the top"


def _label(res: SimulationResult) -> str:
    return plain(res.scenario.name) + ("" if res.completed else f" ({res.end_reason})")


#: Shortest side of the 3-D box, as a share of its longest: a flight along one street (70 m
#: long, 1 m wide, 10 m high) drew a sliver whose short edges had no room for their labels and
#: ticks (they ran into each other at the corners). Equal aspect is kept: the limits widen.
MIN_BOX_SIDE = 0.3


def _equal_3d(ax, points: np.ndarray, zoom: float = 0.9) -> None:
    """Equal scale on the three axes of a 3-D ``ax`` around ``points`` (M, 3) [m] (NaN ignored).

    Each axis spans its data, at least 1 m and :data:`MIN_BOX_SIDE` of the longest, and the
    box's sides are in proportion, so one metre is as long along z as along x; ``zoom`` < 1
    leaves room for the axis labels.
    """
    p = points[np.all(np.isfinite(points), axis=1)]
    if p.size == 0:
        return
    lo, hi = p.min(axis=0), p.max(axis=0)
    span = np.maximum(hi - lo, max(1.0, MIN_BOX_SIDE * float(np.max(hi - lo))))
    mid = 0.5 * (lo + hi)
    ax.set_xlim(mid[0] - span[0] / 2, mid[0] + span[0] / 2)
    ax.set_ylim(mid[1] - span[1] / 2, mid[1] + span[1] / 2)
    ax.set_zlim(mid[2] - span[2] / 2, mid[2] + span[2] / 2)
    # A box much taller than wide (a climb-away, a long descent) reaches the panel's top, where
    # its x-axis label would run into the title: shrink it by as much as it is too tall.
    tall = float(span[2] / max(span[0], span[1]))
    ax.quadnav_zoom = zoom * min(1.0, 1.3 / tall)  # read by _clear_3d_title
    ax.set_box_aspect(tuple(span), zoom=ax.quadnav_zoom)


def _box_corners_px(ax, renderer) -> np.ndarray:
    """The 3-D box's eight corners (8, 2) in display pixels, as last drawn."""
    from mpl_toolkits.mplot3d import proj3d

    c = np.array([[x, y, z] for x in ax.get_xlim() for y in ax.get_ylim() for z in ax.get_zlim()])
    xs, ys, _ = proj3d.proj_transform(c[:, 0], c[:, 1], c[:, 2], ax.get_proj())
    return ax.transData.transform(np.column_stack([xs, ys]))


def _3d_texts(ax) -> list[list]:
    """Per axis (x, y, z) of a drawn 3-D ``ax``, its label and the tick labels it drew (those
    of ticks in view: ``get_ticklabels`` also returns unplaced ones, far off the figure)."""
    out = []
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        lo, hi = sorted(axis.get_view_interval())
        own = [axis.label] if axis.label.get_text().strip() else []
        for tick in axis.get_major_ticks():
            loc = tick.get_loc()
            if loc is not None and lo <= loc <= hi and tick.label1.get_visible():
                own += [tick.label1] if tick.label1.get_text().strip() else []
        out.append(own)
    return out


def _3d_misfit(fig: Figure, ax, renderer) -> bool:
    """Whether the drawn 3-D ``ax`` needs shrinking: a corner of its box outside its panel
    (Fig. 8's box was cut off at the right edge), its x axis' text on the panel's title, or
    any of its axis or tick labels outside the figure or on another panel."""
    inside = ax.bbox.padded(1.0)
    if not all(inside.contains(x, y) for x, y in _box_corners_px(ax, renderer)):
        return True
    title = ax.title.get_window_extent(renderer).padded(3.0)
    per_axis = _3d_texts(ax)
    if any(t.get_window_extent(renderer).overlaps(title) for t in per_axis[0]):
        return True
    axes_texts = [t for texts in per_axis for t in texts]
    others = [a.get_tightbbox(renderer) for a in fig.axes if a is not ax and a.get_visible()]
    for t in axes_texts:
        box = t.get_window_extent(renderer)
        if not fig.bbox.contains(box.x0, box.y0) or not fig.bbox.contains(box.x1, box.y1):
            return True
        if any(o is not None and box.overlaps(o) for o in others):
            return True
    return False


def _clear_3d_title(fig: Figure, shrink: float = 0.88, tries: int = 6) -> None:
    """Shrink each 3-D box of the finished ``fig`` until it fits its panel
    (:func:`_3d_misfit`): its whole box inside, its x axis' label and tick labels clear of the
    title, its texts on no other panel. Where the box's corners and back edge land depends on
    its proportions and the view, so the figure is drawn and measured (a draw, about 0.1 s,
    for each try)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    for ax in (a for a in fig.axes if a.name == "3d"):
        for _ in range(tries):
            canvas.draw()
            if not _3d_misfit(fig, ax, canvas.get_renderer()):
                break
            ax.quadnav_zoom = getattr(ax, "quadnav_zoom", 1.0) * shrink
            ax.set_box_aspect(ax.get_box_aspect(), zoom=ax.quadnav_zoom)


#: View azimuth [deg] of a 3-D box more than 1.5 times longer along y than along x: its long
#: side across the panel, but no nearer end-on to x than 40 deg (at -155 deg Fig. 10's x
#: edge was seen nearly end-on, its two ticks stacked on the z ticks, read as z values).
AZIM_NORTH_LONG = -140.0


#: View azimuth [deg] of a 3-D box more than 1.5 times longer along x than along y (Fig. 8,
#: a street): its short y edge at 45 deg rather than 30 deg from end-on, long enough for its
#: ticks not to run together nor into the z axis' column above them.
AZIM_EAST_LONG = -135.0


def _azimuth(x_span: float, y_span: float) -> float:
    """The 3-D view's azimuth [deg] for a box ``x_span`` by ``y_span`` [m]: from the south-west,
    no horizontal edge nearer end-on than 40 deg (:data:`AZIM_NORTH_LONG`,
    :data:`AZIM_EAST_LONG`), -120 deg for a box about as long as wide."""
    if y_span > 1.5 * x_span:
        return AZIM_NORTH_LONG
    if x_span > 1.5 * y_span:
        return AZIM_EAST_LONG
    return -120.0


#: Share of each 3-D edge at either end where no tick is put: two edges meet at every corner
#: of the box, and ticks at both ends of the corner (y's last, z's first) overprinted.
CORNER_FREE = 0.12


#: Share of the z edge at its foot where no tick is put (see :func:`_inner_ticks_3d`).
Z_FOOT_FREE = 0.3


def inner_ticks(lo: float, hi: float, n: int, low_free: float = CORNER_FREE) -> list[float]:
    """About ``n`` (2 at least) nice tick values inside ``[lo, hi]`` away from its ends
    (:data:`CORNER_FREE`): a single tick on an edge (Fig. 8's y north) gave its scale no
    second point to read it by. Finer steps are tried until two fit. ``low_free``: the share
    kept free at the low end instead."""
    span = hi - lo
    a, b = lo + low_free * span, hi - CORNER_FREE * span
    inner = []
    for bins in range(max(2, n) + 1, 12):
        ticks = MaxNLocator(bins, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
        inner = [float(t) for t in ticks if a <= t <= b]
        if len(inner) >= 2:
            break
    if len(inner) < 2:
        return [a, b]
    # no more than asked for: a short edge seen at an angle had three ticks run together
    return inner[:: -(-len(inner) // max(2, n))] if len(inner) > max(2, n) else inner


def _inner_ticks_3d(ax3) -> None:
    """Ticks on the 3-D box's edges away from its corners (:data:`CORNER_FREE`), fewer on a
    short edge (four on the longest, two at least), so that no tick label meets another
    edge's."""
    lims = (ax3.get_xlim(), ax3.get_ylim(), ax3.get_zlim())
    spans = np.array([hi - lo for lo, hi in lims])
    for axis, (lo, hi), span in zip((ax3.xaxis, ax3.yaxis, ax3.zaxis), lims, spans, strict=True):
        n = max(2, round(4 * span / spans.max()))
        # z's foot is where the y edge starts: its low ticks sat in line over y's (a street)
        low = Z_FOOT_FREE if axis is ax3.zaxis else CORNER_FREE
        axis.set_major_locator(FixedLocator(inner_ticks(lo, hi, n, low)))


def _box_faces(x0, x1, y0, y1, z0, z1) -> list[np.ndarray]:
    """The six faces (4, 3) of an axis-aligned box [m]."""
    c = np.array([[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)])
    idx = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
    return [c[list(f)] for f in idx]


def _draw_obstacles(ax3, top, side, res: SimulationResult) -> list[np.ndarray]:
    """Buildings and bridge decks of ``scenario.world`` in the 3-D, top and side views.

    Labels ``buildings`` / ``bridges`` on the first of each (for the legend). Returns the boxes'
    corners, so the 3-D limits can include them.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    corners = []
    seen = set()
    for kind, (x0, x1, y0, y1, z0, z1) in obstacles(res):
        color = OBSTACLE_COLORS[kind]
        label = f"{kind}s" if kind not in seen else "_nolegend_"
        seen.add(kind)
        faces = _box_faces(x0, x1, y0, y1, z0, z1)
        ax3.add_collection3d(
            Poly3DCollection(faces, facecolor=color, edgecolor="0.35", lw=0.3, alpha=0.18)
        )
        top.add_patch(
            Rectangle((x0, y0), x1 - x0, y1 - y0, fc=color, ec="0.3", lw=0.5, alpha=0.35,
                      label=label, zorder=0)
        )  # fmt: skip
        side.add_patch(
            Rectangle((x0, z0), x1 - x0, z1 - z0, fc=color, ec="0.3", lw=0.5, alpha=0.35,
                      label="_nolegend_", zorder=0)
        )  # fmt: skip
        corners.append(np.array(faces).reshape(-1, 3))
    return corners


def _path_row(fig: Figure, gs_row, runs, res_world: SimulationResult, desired: np.ndarray,
              titles=("3-D path", "top view (x-y)", "side view (x-z)")):  # fmt: skip
    """The top row: 3-D path, top and side views of ``runs`` = ``[(points (N, 3), style), ...]``
    (each style a dict of line properties with a ``label``), the desired path ``desired``
    (N, 3) [m] and the obstacles of ``res_world``. No legend here: :func:`_figure_legend`
    collects the labels of the 3-D and top views. Returns the three axes."""
    ax3 = fig.add_subplot(gs_row[0], projection="3d")
    top = fig.add_subplot(gs_row[1])
    side = fig.add_subplot(gs_row[2])
    ax3.plot(*desired.T, **REF_STYLE, label="desired")
    top.plot(desired[:, 0], desired[:, 1], **REF_STYLE)
    side.plot(desired[:, 0], desired[:, 2], **REF_STYLE)
    for p, style in runs:
        ax3.plot(*p.T, **style)
        kw = {k: v for k, v in style.items() if k != "label"}
        top.plot(p[:, 0], p[:, 1], **kw)
        side.plot(p[:, 0], p[:, 2], **kw)
    corners = _draw_obstacles(ax3, top, side, res_world)
    everything = np.vstack([desired, *(p for p, _ in runs), *corners])
    _equal_3d(ax3, everything)
    # Seen from the south-west: the z axis and its label on the left, away from the top view.
    # A box much longer north than east (Fig. 10's 12 m by 2 m) from the west-south-west, so
    # that its long side runs across the panel: from the south-west it stood on end, tall
    # and thin, and had to be drawn small to fit the panel's height.
    (x0, x1), (y0, y1) = ax3.get_xlim(), ax3.get_ylim()
    ax3.view_init(elev=35, azim=_azimuth(x1 - x0, y1 - y0))
    _inner_ticks_3d(ax3)
    # x along the back edge when the box is long east (Fig. 8: on the front edge its label
    # fell on its own tick labels); along the front when it is long north, where x's back
    # edge is a short stub on top of the z axis, its ticks above z's and read as z values.
    x_edge = "upper" if x1 - x0 >= y1 - y0 else "lower"
    ax3.xaxis.set_ticks_position(x_edge)
    ax3.xaxis.set_label_position(x_edge)
    ax3.set_xlabel("x east [m]", labelpad=10)
    ax3.set_ylabel("y north [m]", labelpad=10)
    ax3.zaxis.set_rotate_label(False)  # upright, read from the left
    ax3.set_zlabel("z up [m]", rotation=90, labelpad=10)
    ax3.tick_params(labelsize=7)
    top.set_xlabel("x east [m]")
    top.set_ylabel("y north [m]")
    top.set_aspect("equal", adjustable="datalim")
    side.set_xlabel("x east [m]")
    side.set_ylabel("z up [m]")
    # The 3-D title higher: the x label on the box's back edge can reach the panel's top.
    for ax, t, pad in zip((ax3, top, side), titles, (16.0, 6.0, 6.0), strict=True):
        ax.set_title(t, fontsize=10, pad=pad)
    return ax3, top, side


def _accel_overlay(res: SimulationResult) -> np.ndarray:
    """True position (N, 3) [m] where the run is in accelerometer mode, NaN elsewhere."""
    return np.where((res.mode == MODE_ACCEL)[:, None], res.state[:, :3], np.nan)


def _flight_path_row(fig: Figure, gs_row, res: SimulationResult):
    """Path row of one flight: desired, actual, and accelerometer mode highlighted."""
    runs = [(res.state[:, :3], {**TRUE_STYLE, "label": "actual (truth)"})]
    if (res.mode == MODE_ACCEL).any():
        style = {
            "color": BANDS["accel"][1],
            "lw": 2.5,
            "label": accel_mode_label(res),
            "gid": ACCEL_PATH_GID,
        }
        runs.append((_accel_overlay(res), style))
    return _path_row(fig, gs_row, runs, res, res.reference[:, :3])


def _satellite_panel(ax, res: SimulationResult) -> None:
    """Satellites as a step line of the fewest in each bin, their range as a band.

    Bins of 1 s, or 1/80 of the flight rounded to whole seconds when longer (3 s for 220 s):
    the simple GPS model's count changes at random every epoch."""
    bin_s = max(1.0, round(float(res.time[-1] - res.time[0]) / 80.0))
    edges, lo, hi = satellite_bins(res.time, res.satellites, bin_s)
    x = edges
    # Opaque, in front of the outage span: translucent, its cyan and the outage's red mixed
    # into the grey of a failsafe ribbon.
    ax.stairs(hi, x, baseline=lo, fill=True, lw=0, zorder=Z_FILL,
              color=over_white(SATELLITE_COLOR, SATELLITE_BAND_ALPHA),
              label=f"range in each {bin_s:g} s")  # fmt: skip
    ax.stairs(
        lo, x, baseline=None, color=SATELLITE_COLOR, lw=1.3, label=f"fewest in each {bin_s:g} s"
    )
    n_min = res.scenario.modes.min_satellites
    ax.axhline(n_min, color="k", ls=":", lw=1, label=f"minimum for a fix ({n_min})")
    _shade(ax, res)
    # Headroom over the counts for the legend: in a fixed corner it hid the drop to 0-3
    # satellites of an outage early in the flight (fig9, lower left); Matplotlib's "best"
    # place, in the headroom, keeps off the lines, the band and the outage ribbons.
    ax.set_ylim(bottom=0, top=max(float(np.nanmax(hi)) / 0.68, n_min + 2))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("satellites in view [count]")
    ax.set_title("satellites", fontsize=10)
    ax.legend(fontsize=7, loc="best")


def _error_panel(err, res: SimulationResult) -> None:
    """Tracking, path and estimation errors [m] with the filter's 3 sigma and the bands."""
    t = res.time
    pos, ref = res.state[:, :3], res.reference[:, :3]
    err.plot(
        t,
        np.linalg.norm(pos[:, :2] - ref[:, :2], axis=1),
        color=ERROR_COLORS["tracking"],
        lw=1,
        label="horizontal tracking error",
    )
    err.plot(
        t,
        distance_to_polyline(pos, res.scenario.trajectory.knots()[1]),
        color=ERROR_COLORS["path"],
        lw=1,
        label="distance from the path",
    )
    err.plot(
        t,
        np.linalg.norm(pos - res.estimate[:, :3], axis=1),
        color=ERROR_COLORS["estimation"],
        lw=0.8,
        label="position estimation error",
    )
    # What the filter claims about that error: 3 sigma of the 3-D error, sqrt(trace P_pos).
    three_sigma = 3.0 * np.sqrt(np.sum(res.covariance_diag[:, 0:3], axis=1))
    if np.isfinite(three_sigma).any():
        # An area, opaque, outside the outages; inside one, its edge alone. Translucent over
        # the outage its grey and the outage's red mixed into a dark mauve that read as the
        # failsafe ribbon; opaque it hid the outage in the panel.
        out = np.zeros(t.size, dtype=bool)
        for a, b in outage_windows(t, res.satellites, res.scenario.modes.min_satellites):
            out |= (t >= a) & (t <= b)
        err.fill_between(
            t,
            0.0,
            three_sigma,
            where=~out,
            color=over_white(ERROR_COLORS["sigma"], SIGMA_ALPHA),
            lw=0,
            zorder=Z_FILL,
            label="filter's 3\N{GREEK SMALL LETTER SIGMA} of that error (\N{SQUARE ROOT}trace P"
            + ("; its edge alone where no fix)" if out.any() else ")"),
        )
        if out.any():
            err.plot(t, np.where(out, three_sigma, np.nan), color=ERROR_COLORS["sigma"],
                     lw=1.0, zorder=Z_FILL, label="_nolegend_")  # fmt: skip
    _shade(err, res)
    err.set_xlabel("time [s]")
    err.set_ylabel("position error, distance [m]")
    peak = max(np.nanmax(line.get_ydata()) for line in err.get_lines())
    if peak > 10.0:
        # A vehicle that flies away: keep the metre-level part readable next to the large one.
        _symlog_axis(err, peak)
    err.set_title("errors", fontsize=10)
    drift = _drift_envelope(err, res)
    # Below the panel, where it can hide nothing: inside, in the upper left, it covered the
    # 3 sigma's spike at t = 0 (the filter's initial covariance), and no corner of a flight
    # that drifts off is free of data.
    err.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16),
               ncols=2 if drift else 4)  # fmt: skip


def _symlog_axis(ax, peak: float) -> None:
    """A symlog y axis (linear up to 1 m, logarithmic above), said in its label, with ticks
    at 0, 0.5 and 1-2-5 up to past ``peak`` [m] in plain numbers: its default ticks (0,
    10^0, 10^1) left a 50 m peak unreadable and the switch from linear unsaid."""
    ax.set_yscale("symlog", linthresh=1.0)
    ticks = [0.0, 0.5]
    decade = 1.0
    while not ticks or ticks[-1] < peak:
        ticks += [decade, 2 * decade, 5 * decade]
        decade *= 10
    ticks = [t for t in ticks if t <= 2.5 * peak]
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_ylabel(ax.get_ylabel() + "\n(symlog: linear below 1 m, log above)")


#: Farthest a drawn position may be from the origin [m] (beyond any flight's
#: ``safety.max_distance_m``): a diverged flight's 1e300 m made the 3-D projection singular
#: (``LinAlgError``); such samples are left out of the figure, as a non-finite one is.
DISPLAY_LIMIT_M = 1e9


def displayable(res: SimulationResult) -> SimulationResult:
    """``res`` with the samples of its positions and estimates beyond :data:`DISPLAY_LIMIT_M`
    (or non-finite) set to NaN, so that a figure of a diverged flight shows it up to there."""
    import dataclasses

    arrays = {}
    for name in ("state", "estimate", "reference", "covariance_diag"):
        a = getattr(res, name)
        with np.errstate(invalid="ignore"):
            bad = ~(np.abs(a) <= DISPLAY_LIMIT_M)
        if bad.any():
            arrays[name] = np.where(bad, np.nan, a)
    return dataclasses.replace(res, **arrays) if arrays else res


def plot_run(res: SimulationResult, title: str | None = None) -> Figure:
    """Overview of one flight: 3-D path, top and side views; errors and satellites over time."""
    res = displayable(res)
    fig = Figure(figsize=FIGSIZE, layout="constrained")
    gs = fig.add_gridspec(2, 3, height_ratios=(1.1, 1.0))
    ax3, top, _ = _flight_path_row(fig, [gs[0, 0], gs[0, 1], gs[0, 2]], res)
    _error_panel(fig.add_subplot(gs[1, 0:2]), res)
    _satellite_panel(fig.add_subplot(gs[1, 2]), res)
    _figure_legend(fig, (ax3, top), res)
    fig.suptitle(plain(title) if title else _label(res))
    _clear_3d_title(fig)
    return fig


def plot_side_top(res: SimulationResult, title: str) -> Figure:
    """The paper's Figure 9 in the layout of the others: the path row (3-D, top and side
    views), then (a) positions over time, (b) the distance from the path and the satellites."""
    res = displayable(res)
    fig = Figure(figsize=FIGSIZE, layout="constrained")
    gs = fig.add_gridspec(2, 3, height_ratios=(1.1, 1.0))
    ax3, top, _ = _flight_path_row(fig, [gs[0, 0], gs[0, 1], gs[0, 2]], res)
    pos, ref = res.state[:, :3], res.reference[:, :3]
    t = res.time
    a = fig.add_subplot(gs[1, 0])
    for j, (name, color) in enumerate(
        zip(("x east", "y north", "z up"), POSITION_COLORS, strict=True)
    ):
        a.plot(t, ref[:, j], **{**REF_STYLE, "lw": 0.8})
        a.plot(t, pos[:, j], color=color, lw=1.1, label=name)
    _shade(a, res)
    a.set_xlabel("time [s]")
    a.set_ylabel("position [m]")
    a.set_title("(a) positions over time (dashed: desired)", fontsize=10)
    # Where it covers the fewest samples: "center right" sat on the x trace's plateau.
    a.legend(fontsize=7, loc="best")
    c = fig.add_subplot(gs[1, 1])
    dist = distance_to_polyline(pos, res.scenario.trajectory.knots()[1])
    c.plot(t, dist, color=ERROR_COLORS["path"], lw=1, label="distance from the path")
    _shade(c, res)
    c.set_ylim(bottom=0.0)
    c.set_xlabel("time [s]")
    c.set_ylabel("distance from the path [m]")
    c.set_title("(b) deviation from the path", fontsize=10)
    _denial_inset(c, res, dist)
    _satellite_panel(fig.add_subplot(gs[1, 2]), res)
    _figure_legend(fig, (ax3, top), res)
    fig.suptitle(plain(title))
    _clear_3d_title(fig)
    return fig


#: ``gid`` of the zoomed inset of a short GPS outage (:func:`_denial_inset`).
INSET_GID = "denial-inset"
#: The inset shows the outage from this long before it [s] to the end of the metrics' window
#: after it (``POST_DENIAL_WINDOW_S``, over which ``max_deviation_denial_m`` is taken).
INSET_BEFORE_S = 5.0


def _denial_inset(ax, res: SimulationResult, dist: np.ndarray):
    """A zoomed inset of ``dist`` [m] (the distance from the path) around the run's first GPS
    outage, when it is short beside the flight (Fig. 9's 5 s in 220 s is a sliver): from
    :data:`INSET_BEFORE_S` before it to ``POST_DENIAL_WINDOW_S`` after it, the window of
    ``max_deviation_denial_m``, whose value it marks. The panel's y range is more than
    doubled so that the inset sits above the curve instead of on it. Returns the inset (None:
    no outage, or one too long to need it)."""
    from .metrics import POST_DENIAL_WINDOW_S

    windows = band_intervals(res)["outage"]
    if not windows:
        return None
    t = res.time
    start, end = windows[0]
    lo, hi = max(start - INSET_BEFORE_S, float(t[0])), min(end + POST_DENIAL_WINDOW_S, float(t[-1]))
    if hi - lo > 0.3 * float(t[-1] - t[0]):
        return None
    top = float(np.nanmax(dist)) if np.isfinite(dist).any() else 1.0
    ax.set_ylim(0.0, 2.3 * top)
    # The inset's x axis on its top, its y axis on its right: its bottom edge carries no text,
    # so that the connectors from the zoomed box below it cross none (to its lower corners
    # they crossed its x label). Under the top ribbon, whose mode may span the inset's width.
    ins = ax.inset_axes((0.26, 0.47, 0.62, 0.31))
    ins.set_gid(INSET_GID)
    m = (t >= lo) & (t <= hi)
    ins.plot(t[m], dist[m], color=ERROR_COLORS["path"], lw=1.1)
    w = (t >= start) & (t <= end + POST_DENIAL_WINDOW_S) & np.isfinite(dist)
    note = ""
    if w.any():
        i = np.flatnonzero(w)[np.argmax(dist[w])]
        ins.plot(t[i], dist[i], "v", color="k", ms=5)
        # in the axis label, where it can cover no curve
        note = f" (\N{BLACK DOWN-POINTING TRIANGLE} largest, outage + {POST_DENIAL_WINDOW_S:g} s: "
        note += f"{dist[i]:.2f} m)"
    _shade(ins, res)
    ins.set_xlim(lo, hi)
    ins.set_ylim(0.0, 1.3 * float(np.nanmax(dist[m])) if m.any() else 1.0)
    ins.xaxis.set_major_locator(MaxNLocator(5, steps=[1, 2, 5, 10]))
    ins.yaxis.set_major_locator(MaxNLocator(3))
    ins.tick_params(labelsize=7, top=True, labeltop=True, bottom=False, labelbottom=False,
                    right=True, labelright=True, left=False, labelleft=False)  # fmt: skip
    ins.xaxis.set_label_position("top")
    ins.yaxis.set_label_position("right")
    ins.set_xlabel("time [s]" + note, fontsize=7, labelpad=2)
    ins.set_ylabel("distance [m]", fontsize=7, labelpad=2)
    _zoom_box(ax, ins)
    return ins


#: ``gid`` of the zoomed box and of its two connectors (:func:`_zoom_box`).
ZOOM_GID = "inset-zoom"


def _zoom_box(ax, ins) -> None:
    """The box ``ins`` zooms into, drawn on ``ax``, and a straight connector from each of its
    top corners to the inset's lower corners (an inset above its box: the connectors cross
    only the space between them; matplotlib's own indicator picks corners by itself)."""
    from matplotlib.patches import ConnectionPatch

    (x0, x1), (y0, y1) = ins.get_xlim(), ins.get_ylim()
    style = {"edgecolor": "0.4", "lw": 0.8, "gid": ZOOM_GID}
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, zorder=4.5, **style))
    for x, corner in ((x0, (0.0, 0.0)), (x1, (1.0, 0.0))):
        con = ConnectionPatch(xyA=(x, y1), coordsA=ax.transData, xyB=corner,
                              coordsB=ins.transAxes, zorder=4.5, clip_on=False,
                              **style)  # fmt: skip
        con.set_in_layout(False)
        ax.add_artist(con)


def _headroom(ax, free: float) -> None:
    """Raise ``ax``'s upper y limit so that its lines (every sample within the x limits, an
    ``axhline`` too) stay below the top ``free`` share of the panel (in decades on a log
    axis): the mode ribbon along the top (:data:`RIBBON_HEIGHT`) hid the peak under it."""
    (x0, x1), (lo, hi) = ax.get_xlim(), ax.get_ylim()
    log = ax.get_yscale() == "log"
    ys = []
    for line in ax.get_lines():
        xy = line.get_xydata()
        if line.get_transform() is not ax.transData:  # axhline: x in axes coordinates
            ys.append(xy[:, 1])
            continue
        ys.append(xy[(xy[:, 0] >= x0) & (xy[:, 0] <= x1), 1])
    y = np.concatenate(ys) if ys else np.array([])
    y = y[np.isfinite(y) & ((y > 0) if log else True)]
    if not y.size:
        return
    f = np.log10 if log else (lambda v: v)
    top = f(lo) + (f(float(y.max())) - f(lo)) / (1.0 - free)
    top = 10.0**top if log else top
    if top > hi:
        ax.set_ylim(lo, top)


def _accel_window(*runs: SimulationResult) -> tuple[float, float] | None:
    """First and last time [s] any of ``runs`` spent in accelerometer mode."""
    times = [r.time[r.mode == MODE_ACCEL] for r in runs]
    times = [t for t in times if t.size]
    if not times:
        return None
    return min(float(t[0]) for t in times), max(float(t[-1]) for t in times)


#: Widths of Fig. 10's 3-D, top and side views.
TOP_ROW_RATIOS_FIG10 = (1.35, 0.75, 1.0)


def plot_ukf_comparison(
    with_ukf: SimulationResult, without_ukf: SimulationResult, title: str
) -> Figure:
    """The paper's Figure 10: the same flight in accelerometer mode with and without the UKF.

    (a)-(c) the path in accelerometer mode (3-D, top, side); (d) the drift, the horizontal
    distance from the desired path around the accelerometer-mode window, with each run's
    ``rms_path_distance_accel_m``; (e) the fluctuation, the distance from the 2 s moving average
    inside accelerometer mode, with each run's ``fluctuation_m`` (the samples that metric
    averages). The paper claims the UKF "reduces fluctuation and keeps the response close to
    the desired path": (e) and (d).
    """
    from .metrics import FLUCTUATION_WINDOW_S, fluctuation_series

    fig = Figure(figsize=FIGSIZE, layout="constrained")
    # A taller path row than the other figures': a 3-D panel is square, so its height is
    # what sizes the box; the time panels below show two curves and need less.
    gs = fig.add_gridspec(2, 6, height_ratios=(1.45, 1.0))
    runs = ((without_ukf, "without UKF", "tab:blue"), (with_ukf, "with UKF", "tab:green"))
    accel_any = [r.mode == MODE_ACCEL for r, _, _ in runs]
    mask = accel_any[0] | accel_any[1]
    rr = np.where(mask[:, None], with_ukf.reference[:, :3], np.nan)
    paths = [
        (np.where(acc[:, None], r.state[:, :3], np.nan), {"color": c, "lw": 1.2, "label": lab})
        for (r, lab, c), acc in zip(runs, accel_any, strict=True)
    ]
    # The 3-D view wide, the top view narrow: 30 s of accelerometer mode is a path some 12 m
    # long and 2 m wide, whose top view at equal aspect needs little width; in equal thirds
    # the 3-D box shrank to a quarter of its panel.
    row = gs[0, :].subgridspec(1, 3, width_ratios=TOP_ROW_RATIOS_FIG10)
    ax3, top, _ = _path_row(
        fig,
        [row[0, 0], row[0, 1], row[0, 2]],
        paths,
        with_ukf,
        rr,
        ("(a) 3-D, accelerometer mode only", "(b) top view (x-y)", "(c) side view (x-z)"),
    )

    window = _accel_window(with_ukf, without_ukf)
    drift = fig.add_subplot(gs[1, 0:3])
    fluct = fig.add_subplot(gs[1, 3:6])
    knots_xy = with_ukf.scenario.trajectory.knots()[1][:, :2].copy()
    for r, label, color in runs:
        m = r.metrics()
        dist = distance_to_polyline(np.ascontiguousarray(r.state[:, :2]), knots_xy)
        drift.plot(
            r.time,
            dist,
            color=color,
            lw=1,
            label=f"{label}: RMS {m['rms_path_distance_accel_m']:.2f} m in accelerometer mode",
        )
        n = round(FLUCTUATION_WINDOW_S * r.scenario.log.rate_hz)
        after = r.time >= r.scenario.trajectory.takeoff_end_s
        dev = fluctuation_series(r.state[:, :3], (r.mode == MODE_ACCEL) & after, n)
        fluct.plot(
            r.time,
            dev * 100.0,
            color=color,
            lw=0.9,
            label=f"{label}: fluctuation {m['fluctuation_m'] * 100:.1f} cm",
        )
    for ax in (drift, fluct):
        _shade(ax, with_ukf)
        ax.set_xlabel("time [s]")
        if window is not None:
            # Around the accelerometer-mode window, where the two runs differ.
            pad = 0.25 * (window[1] - window[0]) + 2.0
            ax.set_xlim(window[0] - pad, window[1] + pad)
    drift.set_ylim(bottom=0.0, top=1.3 * drift.get_ylim()[1])  # room for the legend
    # Log: the entry transient (centimetres) and the steady jitter (millimetres) both readable.
    # Below 0.5 mm the curve only dips where the distance passes through zero: left out.
    fluct.set_yscale("log")
    fluct.set_ylim(bottom=0.05, top=fluct.get_ylim()[1] * 4)
    drift.set_ylabel("horizontal distance from path [m]")
    drift.set_title("(d) drift: distance from the desired path", fontsize=10)
    fluct.set_ylabel("distance from 2 s moving average [cm]")
    fluct.set_title("(e) fluctuation about the smoothed path, accelerometer mode", fontsize=10)
    # In the headroom, just under the mode ribbon: in the corners they covered its ends.
    below_ribbon = 1.0 - RIBBON_HEIGHT - 0.01
    drift.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, below_ribbon))
    fluct.legend(fontsize=7, loc="upper right", bbox_to_anchor=(1.0, below_ribbon))
    _figure_legend(fig, (ax3, top), with_ukf, without_ukf)
    oracle = accel_mode_label(with_ukf) != "accelerometer mode"
    fig.suptitle(plain(title) + ("\n" + accel_mode_label(with_ukf) if oracle else ""))
    _clear_3d_title(fig)
    return fig


#: Line colours of the two accelerometer-mode formulations (no band colour among them).
FORMULATION_COLORS = {"inertial": "#1f77b4", "paper": "#9467bd"}


def plot_accel_formulations(
    inertial: SimulationResult, paper: SimulationResult, title: str, margin_s: float = 3.0
) -> Figure:
    """One flight, the paper UKF's two accelerometer-mode formulations side by side.

    ``inertial`` (the shipped default): the accelerometer drives the translational prediction
    and the covariance grows with the inertial error. ``paper`` (eq. 33 as written): the
    dead-reckoned position, the filter's own estimate carried forward, is fused as an
    independent fix every step, so the covariance shrinks while the error grows. (a) the
    position estimation error |truth - estimate| [m] and the filter's 3-sigma sqrt(trace P_pos)
    [m] of each; (b) the position NEES (3 dof) with the single-run 95 % chi-square bounds,
    around the accelerometer-mode window +- ``margin_s`` [s].
    """
    from ..navigation.consistency import chi2_bounds

    fig = Figure(figsize=(12.0, 6.5), layout="constrained")
    ax_err, ax_nees = fig.subplots(2, 1, sharex=True)
    window = _accel_window(inertial, paper)
    lo, hi = (window[0] - margin_s, window[1] + margin_s) if window else (0.0, inertial.time[-1])
    for key, res in (("inertial", inertial), ("paper", paper)):
        m = (res.time >= lo) & (res.time <= hi)
        t, color = res.time[m], FORMULATION_COLORS[key]
        name = f'"{key}"' + (" (default)" if key == "inertial" else " (literal eq. 33)")
        err = np.linalg.norm(res.estimate[m, 0:3] - res.state[m, 0:3], axis=1)
        sigma3 = 3.0 * np.sqrt(res.covariance_diag[m, 0:3].sum(axis=1))
        # Up to the mode switch the two flights are the same: "inertial" wider and under
        # "paper", so that both show where they coincide instead of one hiding the other.
        w = 2.0 if key == "inertial" else 1.0
        ax_err.plot(t, err, color=color, lw=w + 0.2, label=f"{name}: estimation error")
        ax_err.plot(t, sigma3, color=color, lw=w, ls="--", label=f"{name}: filter's 3σ")
        ax_nees.plot(t, res.nees[m, 0], color=color, lw=w, label=name)
    for ax in (ax_err, ax_nees):
        _shade(ax, inertial)
    b_lo, b_hi = chi2_bounds(3, 1)
    ax_nees.axhline(b_lo, color="k", ls=":", lw=0.9, label="95 % χ² bounds, 3 dof, one run")
    ax_nees.axhline(b_hi, color="k", ls=":", lw=0.9, label="_nolegend_")
    ax_nees.set_yscale("log")
    for ax in (ax_err, ax_nees):
        ax.set_xlim(lo, hi)
        # the 3 sigma's peak at the end of the mode and the upper chi-square bound under the
        # mode ribbon, with a margin: the ribbon hid both
        _headroom(ax, RIBBON_HEIGHT + 0.06)
    ax_err.set_ylabel("position error, distance [m]")
    ax_nees.set_ylabel("position NEES (3 dof)")
    for ax in (ax_err, ax_nees):
        ax.set_xlabel("time [s]")
        ax.tick_params(labelbottom=True)
    ax_err.set_title("(a) error and what the filter claims about it", loc="left")
    ax_nees.set_title("(b) normalised estimation error squared", loc="left")
    outside = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 8}
    ax_err.legend(**outside)
    ax_nees.legend(handles=ax_nees.get_legend_handles_labels()[0] + band_handles(inertial),
                   **outside)  # fmt: skip
    fig.suptitle(f"{plain(title)}\n{accel_mode_label(inertial)}", fontsize=11)
    return fig
