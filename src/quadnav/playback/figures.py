"""Figures of a replay (matplotlib, PNG): :func:`overview_figure` and :func:`write_figures`.

* ``replay.png`` (:func:`overview_figure`): on one time axis [s, the log's clock], each
  strategy's horizontal and vertical position error against the reference with its 3 sigma,
  the GNSS innovations' NIS per fix (per degree of freedom) against the chi-square 95 % band,
  and the denial windows shaded;
* ``path.png`` (:func:`path_figure`): the east-north path of each strategy, the reference, the
  autopilot's own estimate where the log has one, the denials highlighted;
* ``drift.png`` (:func:`drift_figure`, when the replay has a sweep): horizontal error at the
  end of a cut against the cut's length;
* ``imu.png`` (:func:`imu_figure`): the primary IMU's raw specific force and rate, and the
  accelerometer's amplitude spectrum in flight (Welch).

Frames: world ENU (x east, y north, z up) [m], body FLU. Errors are taken where the reference
is: at the receiver's fixes (valid time) when the reference is the log's GNSS, on the grid for
an independent track (RTK). A strategy's 3 sigma there is that of its position covariance plus
the reference's own (:mod:`quadnav.playback.metrics`); the horizontal one is
``3 sqrt((C_xx + C_yy) / 2)``, the ``sigma_h_m`` of the metrics.

Every figure is returned, never shown; text from the log (its name) is passed through
:func:`plain` so that a ``$`` in it is never read as mathtext, and TeX is off while the figures
are made and written. The denials are shaded in the GPS-outage colour of
:mod:`quadnav.analysis.style`.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from functools import wraps
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..analysis.style import (  # noqa: F401 -- Limits, ROBUST_PERCENTILES: re-exported
    OUTAGE_ALPHA,
    OUTAGE_COLOR,
    OUTAGE_GID,
    ROBUST_PERCENTILES,
    Limits,
    over_white,
    plain,
    robust_limits,
)
from ..logs.flightlog import after_gap, mask_runs
from .metrics import at_times, chi2_band, reference_at

if TYPE_CHECKING:  # pragma: no cover
    from .result import ReplayResult

#: Colour and legend label of the denial windows (the GPS-outage colour of the style module).
DENIED_COLOR = OUTAGE_COLOR
DENIED_LABEL = "GNSS denied (replay)"
#: Line colours of the strategies (none of them a band colour), the reference and the
#: autopilot's estimate.
STRATEGY_COLORS = {"fused-ekf": "#1f77b4", "fused-ukf": "#2ca02c", "paper-switching": "#9467bd"}
REFERENCE_COLOR = "#000000"
AUTOPILOT_COLOR = "#8c564b"
#: Colours of the body axes x, y, z in the IMU panels.
AXIS_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c")
#: Fix status bits of a rejected fix (:data:`quadnav.navigation.fused.STATUS_BITS`: position
#: or velocity failed the innovation gate).
REJECTED_BITS = 4 | 8
#: Size [in] of the time figures.
FIGSIZE = (12.5, 9.0)
#: Length of the Welch segments of the vibration spectrum [s].
WELCH_SEGMENT_S = 5.0

#: The time axes' label.
TIME_LABEL = "time [s, log clock]"
SIGMA = "\N{GREEK SMALL LETTER SIGMA}"
CHI2 = "\N{GREEK SMALL LETTER CHI}\N{SUPERSCRIPT TWO}"


# ------------------------------------------------------------------------------ text, style
@contextmanager
def no_tex():
    """TeX and mathtext-by-TeX off while figures are made and written."""
    with mpl.rc_context({"text.usetex": False}):
        yield


def _plain_text(fn):
    @wraps(fn)
    def inner(*args, **kwargs):
        with no_tex():
            return fn(*args, **kwargs)

    return inner


#: Colour of the line-style key (solid: the error, dashed: its 3 sigma): black, a colour no
#: strategy has, so that the key reads as "any colour" rather than as one more line.
STYLE_KEY_COLOR = "#000000"
#: Colours of strategies beyond :data:`STRATEGY_COLORS` (a registered estimator's): no grey
#: among them, which would read as the neutral style key, nor black.
SPARE_COLORS = ("#17becf", "#bcbd22", "#ff7f0e")


def strategy_color(name: str, i: int = 0) -> str:
    """The line colour of strategy ``name`` (:data:`STRATEGY_COLORS`, then
    :data:`SPARE_COLORS` by its place ``i``)."""
    return STRATEGY_COLORS.get(name, SPARE_COLORS[i % len(SPARE_COLORS)])


def shade_denials(ax, deny, label: bool = False) -> None:
    """The denial windows ``(start_s, duration_s)`` as spans over ``ax``'s height."""
    for i, (s, d) in enumerate(deny):
        ax.axvspan(
            s,
            s + d,
            color=DENIED_COLOR,
            alpha=OUTAGE_ALPHA,
            lw=0,
            zorder=0,
            label=DENIED_LABEL if label and i == 0 else "_nolegend_",
            gid=OUTAGE_GID,
        )


def denied_handle() -> Patch:
    """Legend handle of the denial shading."""
    return Patch(facecolor=DENIED_COLOR, alpha=OUTAGE_ALPHA * 2.5, label=DENIED_LABEL)


def _set_robust_ylim(ax, values, label: str, log: bool = False, floor: float | None = None):
    """y limits from :func:`robust_limits`, the label saying when they clip; on a log axis
    nothing below ``floor`` is drawn (the label says so when data lie below it)."""
    lim = robust_limits(values, log=log)
    if lim is None:
        ax.set_ylabel(label)
        return
    lo, hi = lim.lo, lim.hi
    floored = floor is not None and lo < floor < hi
    notes = [lim.note(low=not floored)] if lim.note(low=not floored) else []
    if floored:
        v = np.asarray(values, dtype=float)
        if np.any(v[np.isfinite(v)] < floor):
            notes.append(f"none < {floor:g} drawn")
        lo = floor
    ax.set_ylim(lo, hi)
    ax.set_ylabel(label + (f"\n({'; '.join(notes)})" if notes else ""))


def _wants_log(values, decades: float = 2.0) -> bool:
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v) & (v > 0)]
    if v.size < 2:
        return False
    lo, hi = np.percentile(v, [1.0, 100.0])
    return bool(hi > 0 and lo > 0 and math.log10(hi / lo) > decades)


# ------------------------------------------------------------------------------ the data
def reference_samples(result: ReplayResult):
    """Where a strategy's error is measured: ``(time_s (K,), pos (K, 3) [m, ENU], cov
    (K, 3, 3) [m^2], name)``. The log's usable GNSS fixes at their valid times (denied or
    not: they are what the denial hid) when it has no independent reference; else the
    reference track on the grid."""
    pr = result.prepared
    inp = pr.inputs
    if pr.log.reference is None:
        ok = inp.fix_usable
        return inp.fix_time_s[ok], inp.fix_pos[ok], inp.fix_pcov[ok], "GNSS"
    t = inp.time_s
    pos, cov, name = reference_at(pr, t)
    ok = np.isfinite(pos).all(axis=1)
    return t[ok], pos[ok], cov[ok], name


def strategy_errors(result: ReplayResult) -> dict:
    """Per strategy, its position error at :func:`reference_samples`: ``{name: {"time_s",
    "err" (K, 3) [m, ENU, estimate - reference], "cov" (K, 3, 3) (the track's plus the
    reference's), "h", "v" (K,) horizontal and vertical error magnitudes [m], "sigma3_h",
    "sigma3_v" (K,) [m]}}`` (module docstring for the 3 sigma)."""
    t, rp, rc, _ = reference_samples(result)
    grid = result.time_s
    out = {}
    for name, tr in result.tracks.items():
        p = np.stack(
            [np.interp(t, grid, tr.pos[:, j], left=np.nan, right=np.nan) for j in range(3)], axis=1
        )
        C = at_times(grid, tr.pos_cov, t) + rc
        e = p - rp
        out[name] = {
            "time_s": t,
            "err": e,
            "cov": C,
            "h": np.hypot(e[:, 0], e[:, 1]),
            "v": np.abs(e[:, 2]),
            "sigma3_h": 3.0 * np.sqrt(np.maximum(C[:, 0, 0] + C[:, 1, 1], 0.0) / 2.0),
            "sigma3_v": 3.0 * np.sqrt(np.maximum(C[:, 2, 2], 0.0)),
        }
    return out


def nis_per_dof(result: ReplayResult, name: str):
    """The GNSS NIS of strategy ``name`` per fix fused: ``(time_s, nis / dof, dof,
    rejected)`` over the fixes with a NIS (none for ``paper-switching``)."""
    inp = result.prepared.inputs
    tr = result.tracks[name]
    ok = np.isfinite(tr.fix_nis) & (tr.fix_dof > 0)
    dof = tr.fix_dof[ok]
    rejected = (tr.fix_status[ok] & REJECTED_BITS) != 0
    return inp.fix_time_s[ok], tr.fix_nis[ok] / dof, dof, rejected


def chi2_band_per_dof(dof: np.ndarray):
    """Lower and upper two-sided 95 % bounds of one NIS sample per degree of freedom."""
    dof = np.asarray(dof)
    lo, hi = chi2_band(dof)
    return np.asarray(lo) / dof, np.asarray(hi) / dof


def flight_segments(result: ReplayResult) -> tuple[list[tuple[int, int]], bool]:
    """Index ranges ``[i0, i1)`` of the primary IMU in flight: away from the rest segments
    (:func:`quadnav.playback.noise.airborne_mask`) and split at the log's gaps. Returns the
    ranges and whether any flight was found (else the whole record, split at its gaps)."""
    from .noise import airborne_mask, still_segments

    imu = result.log.primary_imu
    t, a, g = imu.time_s, imu.accel_body_mps2, imu.gyro_body_radps
    air = airborne_mask(t, a, g, still_segments(t, a, g))
    found = bool(air.sum() > 10)
    if not found:
        air = np.ones(t.size, dtype=bool)
    return mask_runs(air, after_gap(t)), found


def vibration_spectrum(result: ReplayResult, segment_s: float = WELCH_SEGMENT_S):
    """Amplitude spectral density of the primary accelerometer in flight, per body axis:
    ``(freq_hz (F,), asd (F, 3) [m/s^2/sqrt(Hz)], seconds used, in_flight)``: Welch's
    one-sided PSD (:func:`scipy.signal.welch`, Hann windows of ``segment_s``, half overlap,
    mean removed) of each flight segment at least one window long, averaged weighted by
    length, square-rooted. ``None`` when no segment is long enough."""
    from scipy.signal import welch

    imu = result.log.primary_imu
    rate = imu.rate_hz
    nper = max(16, int(round(segment_s * rate)))
    segs, found = flight_segments(result)
    long = [(i0, i1) for i0, i1 in segs if i1 - i0 >= nper]
    if not long:
        nper = max(16, max((i1 - i0 for i0, i1 in segs), default=0))
        long = [(i0, i1) for i0, i1 in segs if i1 - i0 >= nper]
        if not long or nper < 16:
            return None
    acc, weight = None, 0
    for i0, i1 in long:
        f, p = welch(imu.accel_body_mps2[i0:i1], fs=rate, nperseg=nper, axis=0)
        w = i1 - i0
        acc = p * w if acc is None else acc + p * w
        weight += w
    return f, np.sqrt(acc / weight), weight / rate, found


def _log_title(result: ReplayResult, what: str) -> str:
    log = result.log
    strat = ", ".join(result.tracks)
    return plain(f"{what}: {Path(log.path).name} ({log.format}, {log.duration_s:.0f} s); {strat}")


def _time_axes(fig: Figure, n: int, ratios):
    axes = fig.subplots(n, 1, sharex=True, gridspec_kw={"height_ratios": ratios})
    return list(np.atleast_1d(axes))


def _legend_outside(ax, handles=None, **kw) -> None:
    kw = {
        "loc": "upper left",
        "bbox_to_anchor": (1.01, 1.0),
        "fontsize": 8,
        "borderaxespad": 0.0,
        **kw,
    }
    if handles is None:
        ax.legend(**kw)
    else:
        ax.legend(handles=handles, **kw)


# ------------------------------------------------------------------------------ replay.png
#: Widths of a strategy's error (solid) and 3 sigma (dashed) lines in the error panels.
ERROR_LW, SIGMA_LW = 1.0, 0.9


def _line_key(solid: str, dashed: str) -> list:
    """Two legend entries in :data:`STYLE_KEY_COLOR` saying what every strategy's solid and
    dashed lines are; the strategies' own entries are their colours."""
    return [
        Line2D([], [], color=STYLE_KEY_COLOR, lw=ERROR_LW, label=f"solid: {solid}"),
        Line2D([], [], color=STYLE_KEY_COLOR, lw=SIGMA_LW, ls="--", label=f"dashed: {dashed}"),
    ]


#: Lowest error drawn on a log axis [m]: below a centimetre the reference's own noise rules.
ERROR_FLOOR_M = 0.01


def _error_panel(ax, result: ReplayResult, errs: dict, key: str, what: str) -> None:
    """``key`` = ``"h"`` or ``"v"``: each strategy's error magnitude (solid) and its 3 sigma
    (dashed, same colour); one legend entry per strategy (its solid line itself: the colour
    key is the lines' own colour) and a black key to the line styles."""
    vals, handles = [], []
    for i, (name, e) in enumerate(errs.items()):
        c = strategy_color(name, i)
        (h,) = ax.plot(e["time_s"], e[key], color=c, lw=ERROR_LW, label=plain(name))
        ax.plot(e["time_s"], e[f"sigma3_{key}"], color=c, lw=SIGMA_LW, ls="--",
                label="_nolegend_")  # fmt: skip
        handles.append(h)
        vals += [e[key], e[f"sigma3_{key}"]]
    shade_denials(ax, result.options.deny)
    allv = np.concatenate(vals) if vals else np.array([])
    log = _wants_log(allv)
    if log:
        ax.set_yscale("log")
    floor = ERROR_FLOOR_M if log else None
    _set_robust_ylim(ax, allv, f"{what} error [m]", log=log, floor=floor)
    handles += _line_key("|error| against the reference", f"3{SIGMA}: filter's with reference's")
    if result.options.deny:
        handles.append(denied_handle())
    _legend_outside(ax, handles)


def _nis_panel(ax, result: ReplayResult) -> None:
    """NIS per dof of every fused strategy's fixes, rejected fixes marked, the 95 % band."""
    all_t, all_d, vals = [], [], []
    for i, name in enumerate(result.tracks):
        t, v, dof, rej = nis_per_dof(result, name)
        if t.size == 0:
            continue
        c = strategy_color(name, i)
        ax.plot(
            t[~rej], v[~rej], ls="", marker=".", ms=2.5, color=c, label=plain(f"{name}: NIS / dof")
        )
        if rej.any():
            ax.plot(
                t[rej],
                v[rej],
                ls="",
                marker="x",
                ms=4,
                color=c,
                label=plain(f"{name}: rejected fix ({int(rej.sum())})"),
            )
        all_t.append(t)
        all_d.append(dof)
        vals.append(v)
    if all_t:
        t = np.concatenate(all_t)
        order = np.argsort(t, kind="stable")
        lo, hi = chi2_band_per_dof(np.concatenate(all_d)[order])
        # Opaque, in front of the denial span: translucent, its grey and the denial's red mixed
        # into a third colour inside the denial.
        ax.fill_between(
            t[order],
            lo,
            hi,
            color=over_white("0.5", 0.25),
            lw=0,
            step="mid",
            zorder=0.5,
            label=f"95 % {CHI2} band of one fix (its dof)",
        )
        ax.set_yscale("log")
        _set_robust_ylim(ax, np.concatenate([*vals, lo, hi]), "NIS / dof", log=True)
    else:
        ax.text(
            0.5,
            0.5,
            "no strategy fuses GNSS with a NIS",
            transform=ax.transAxes,
            ha="center",
            va="center",
            color="0.4",
        )
        ax.set_ylabel("NIS / dof")
    shade_denials(ax, result.options.deny)
    if all_t:
        handles = []
        for h in ax.get_legend_handles_labels()[0]:
            if isinstance(h, Line2D):  # a bigger marker in the legend than on the plot
                h = Line2D(
                    [],
                    [],
                    ls="",
                    marker=h.get_marker(),
                    ms=6,
                    color=h.get_color(),
                    label=h.get_label(),
                )
            handles.append(h)
        if result.options.deny:
            handles.append(denied_handle())
        _legend_outside(ax, handles)


@_plain_text
def overview_figure(result: ReplayResult, title: str | None = None, figsize=FIGSIZE) -> Figure:
    """``replay.png``: horizontal and vertical error against the reference per strategy with
    its 3 sigma, the GNSS NIS per fix against the chi-square band, the denials shaded; one
    shared time axis [s]. ``title`` (plain text, never mathtext) replaces the default."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    ax_h, ax_v, ax_n = _time_axes(fig, 3, (1.0, 1.0, 0.9))
    errs = strategy_errors(result)
    ref_name = reference_samples(result)[3]
    _error_panel(ax_h, result, errs, "h", "horizontal")
    _error_panel(ax_v, result, errs, "v", "vertical")
    _nis_panel(ax_n, result)
    at = "at each fix" if ref_name == "GNSS" else "on the replay grid"
    ax_h.set_title(
        plain(
            f"horizontal position error against the reference ({ref_name}, {at}); "
            f"3{SIGMA}: the filter's with the reference's"
        ),
        fontsize=10,
        loc="left",
    )
    ax_v.set_title("vertical position error", fontsize=10, loc="left")
    no_nis = [s for s in result.tracks if not np.isfinite(result.tracks[s].fix_nis).any()]
    note = f" ({', '.join(no_nis)}: no NIS reported)" if no_nis else ""
    ax_n.set_title(
        plain(f"GNSS innovations: normalised innovation squared per degree of freedom{note}"),
        fontsize=10,
        loc="left",
    )
    for ax in (ax_h, ax_v, ax_n):
        ax.set_xlabel(TIME_LABEL, fontsize=8)
        ax.tick_params(labelbottom=True)
    inp = result.prepared.inputs
    ax_n.set_xlim(inp.t0_s, float(inp.time_s[-1]))
    fig.suptitle(plain(title) if title else _log_title(result, "replay"), fontsize=11)
    return fig


# ------------------------------------------------------------------------------ path.png
def _path_limits(ref_xy: np.ndarray, all_xy: np.ndarray):
    """East-north limits: everything, unless a strategy ran more than 5 times the
    reference's extent away (then the reference's box, grown by twice its size); and whether
    that clipped."""

    def box(p):
        p = p[np.isfinite(p).all(axis=1)]
        return (p.min(axis=0), p.max(axis=0)) if p.size else None

    rb, ab = box(ref_xy), box(all_xy)
    if ab is None:
        return None, False
    if rb is None:
        return ab, False
    rspan = max(float(np.max(rb[1] - rb[0])), 10.0)
    aspan = float(np.max(ab[1] - ab[0]))
    if aspan > 5.0 * rspan:
        mid = 0.5 * (rb[0] + rb[1])
        half = 1.5 * rspan
        return (mid - half, mid + half), True
    return ab, False


#: A step between two samples of a track this many times its 99th percentile step, near a
#: denial's end, is the filter's re-acquisition jump (the first fix after the denial).
JUMP_FACTOR = 5.0
#: How long before and after a denial's end [s] its re-acquisition jump is looked for.
JUMP_WINDOW_S = (0.5, 3.0)


def reacquisition_breaks(time_s: np.ndarray, xy: np.ndarray, deny) -> list[int]:
    """The rows of ``xy`` (N, 2) [m] that start a re-acquisition jump after a denial
    ``(start_s, duration_s)``: the largest step within :data:`JUMP_WINDOW_S` of the denial's
    end, when it is :data:`JUMP_FACTOR` times the track's 99th percentile step (for
    :func:`broken_at_reacquisition` and the review's path panel)."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 3 or not deny:
        return []
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    finite = step[np.isfinite(step)]
    if not finite.size:
        return []
    typical = float(np.percentile(finite, 99))
    breaks = []
    for s, d in deny:
        end = s + d
        w = np.flatnonzero(
            (time_s[1:] >= end - JUMP_WINDOW_S[0]) & (time_s[1:] <= end + JUMP_WINDOW_S[1])
        )
        w = w[np.isfinite(step[w])]
        if w.size:
            k = int(w[np.argmax(step[w])])
            if step[k] > JUMP_FACTOR * max(typical, 1e-9):
                breaks.append(k + 1)
    return sorted(set(breaks))


def broken_at_reacquisition(time_s: np.ndarray, xy: np.ndarray, deny) -> np.ndarray:
    """``xy`` (N, 2) [m] with a NaN row inserted before the re-acquisition jump after each
    denial (:func:`reacquisition_breaks`). The estimate does not travel back to the track:
    drawn joined, the jump looked as if it did."""
    xy = np.asarray(xy, dtype=float)
    breaks = reacquisition_breaks(time_s, xy, deny)
    return np.insert(xy, breaks, np.nan, axis=0) if breaks else xy


@_plain_text
def path_figure(result: ReplayResult, title: str | None = None, figsize=(10.0, 8.0)) -> Figure:
    """``path.png``: the east-north path [m] of each strategy, the reference (the GNSS fixes,
    or the reference track), the autopilot's estimate where the log has one; the reference
    inside each denial drawn over in the denial colour, each strategy's position at a
    denial's end marked, each track broken at its re-acquisition jump after a denial
    (:func:`broken_at_reacquisition`). Equal aspect."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    t_ref, rp, _, ref_name = reference_samples(result)
    deny = result.options.deny
    ref_label = "reference: GNSS fixes" if ref_name == "GNSS" else f"reference: {ref_name}"
    # Fixes as dots (their noise would make a joined line a zigzag); a track as a line.
    fixes = ref_name == "GNSS"
    ax.plot(
        rp[:, 0],
        rp[:, 1],
        color=REFERENCE_COLOR,
        lw=0.0 if fixes else 0.9,
        ls="" if fixes else "-",
        marker="." if fixes else "",
        ms=2.5,
        label=plain(ref_label),
        zorder=3,
    )
    pts = [rp[:, :2]]
    est = result.log.estimate
    if est is not None and np.isfinite(est.pos_world_m).any():
        ax.plot(
            est.pos_world_m[:, 0],
            est.pos_world_m[:, 1],
            color=AUTOPILOT_COLOR,
            lw=1.0,
            ls="--",
            label=plain(f"autopilot's estimate ({est.name})"),
            zorder=4,
        )
        pts.append(est.pos_world_m[:, :2])
    grid = result.time_s
    for i, (name, tr) in enumerate(result.tracks.items()):
        xy = broken_at_reacquisition(grid, tr.pos[:, :2], deny)
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            color=strategy_color(name, i),
            lw=1.1,
            label=plain(name),
            zorder=5,
        )
        pts.append(tr.pos[:, :2])
    for k, (s, d) in enumerate(deny):
        inside = (t_ref >= s) & (t_ref <= s + d)
        ax.plot(
            rp[inside, 0],
            rp[inside, 1],
            color=DENIED_COLOR,
            lw=0.0 if fixes else 6.0,
            ls="" if fixes else "-",
            marker="o" if fixes else "",
            ms=6,
            mew=0,
            alpha=0.35,
            solid_capstyle="round",
            zorder=2,
            label=f"reference while {DENIED_LABEL}" if k == 0 else "_nolegend_",
        )
        for i, (name, tr) in enumerate(result.tracks.items()):
            p = at_times(grid, tr.pos, np.array([s + d]))[0]
            ax.plot(
                p[0],
                p[1],
                ls="",
                marker="X",
                ms=8,
                mec="white",
                mew=0.6,
                color=strategy_color(name, i),
                zorder=6,
            )
    if deny:
        ax.plot(
            [],
            [],
            ls="",
            marker="X",
            ms=8,
            color="0.3",
            label="position at a denial's end\n(then a break: the jump back at\n"
            "re-acquisition not drawn)",
        )
    if rp.size:
        ax.plot(
            rp[0, 0],
            rp[0, 1],
            ls="",
            marker="^",
            ms=8,
            color=REFERENCE_COLOR,
            label="start of the replay",
            zorder=7,
        )
    lim, clipped = _path_limits(rp[:, :2], np.vstack(pts))
    if lim is not None:
        # The view is the box of ``lim`` with margins, widened along one axis to equal
        # aspect (the axes keep the size the layout gives them).
        ax.ignore_existing_data_limits = True
        ax.update_datalim(np.array(lim, dtype=float))
    ax.margins(0.06)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]" + (" (clipped: a strategy ran far off)" if clipped else ""))
    ax.set_ylabel("north [m]")
    ax.grid(True, lw=0.4, alpha=0.5)
    _legend_outside(ax)
    fig.suptitle(plain(title) if title else _log_title(result, "path"), fontsize=11)
    return fig


# ------------------------------------------------------------------------------ drift.png
@_plain_text
def drift_figure(result: ReplayResult, title: str | None = None, figsize=(10.0, 6.0)):
    """``drift.png`` (``None`` without a sweep): horizontal error at the end of a cut [m]
    against the cut's length [s], median and 90th percentile per strategy, every cut a faint
    point (spread a little sideways per strategy); log y when the values span more than two
    decades."""
    sw = result.sweep
    if sw is None or not sw.rows:
        return None
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    summ = sw.summary()
    lengths = np.array(sw.lengths_s, dtype=float)
    step = float(np.min(np.diff(lengths))) if lengths.size > 1 else max(lengths[0], 1.0)
    names = list(summ)
    vals = []
    for i, name in enumerate(names):
        c = strategy_color(name, i)
        off = (i - (len(names) - 1) / 2) * 0.06 * step
        rows = [r for r in sw.rows if r["strategy"] == name]
        x = np.array([r["duration_s"] for r in rows]) + off
        y = np.array([r["horizontal_error_m"] for r in rows])
        ax.plot(x, y, ls="", marker="o", ms=3, alpha=0.3, color=c, mew=0)
        med = [summ[name][f"{d:g}"]["horizontal_median_m"] for d in lengths]
        p90 = [summ[name][f"{d:g}"]["horizontal_p90_m"] for d in lengths]
        ax.plot(
            lengths + off, med, color=c, lw=1.6, marker="o", ms=5, label=plain(f"{name}: median")
        )
        ax.plot(
            lengths + off,
            p90,
            color=c,
            lw=1.2,
            ls="--",
            marker="s",
            ms=4,
            label=plain(f"{name}: 90th percentile"),
        )
        vals += [y, med, p90]
    ax.plot(
        [],
        [],
        ls="",
        marker="o",
        ms=4,
        alpha=0.35,
        color="0.3",
        label=f"one cut ({len(sw.starts_s)} starts per length)",
    )
    allv = np.concatenate([np.asarray(v, dtype=float) for v in vals])
    if _wants_log(allv):
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0.0, top=1.08 * float(np.nanmax(allv)))
    ax.set_xticks(lengths)
    ax.set_xlim(lengths[0] - 0.5 * step, lengths[-1] + 0.5 * step)
    ax.set_xlabel("length of the GNSS cut [s]")
    ax.set_ylabel("horizontal error at the end of the cut [m]")
    ax.grid(True, which="major", lw=0.4, alpha=0.5)
    s0, s1 = sw.starts_s[0], sw.starts_s[-1]
    ax.set_title(
        f"drift sweep: {len(lengths)} lengths x {len(sw.starts_s)} starts from {s0:.0f} to "
        f"{s1:.0f} s ({len(sw.rows) // max(len(names), 1)} cuts per strategy)",
        fontsize=10,
        loc="left",
    )
    _legend_outside(ax)
    fig.suptitle(plain(title) if title else _log_title(result, "drift"), fontsize=11)
    return fig


# ------------------------------------------------------------------------------ imu.png
@_plain_text
def imu_figure(result: ReplayResult, title: str | None = None, figsize=FIGSIZE) -> Figure:
    """``imu.png``: the primary IMU's raw specific force [m/s^2] and rate [rad/s] (body
    FLU) over the log, the denials shaded; the accelerometer's amplitude spectral density in
    flight (:func:`vibration_spectrum`) with the white noise the filters are given."""
    imu = result.log.primary_imu
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(3, 1, height_ratios=(1.0, 1.0, 1.1))
    ax_a = fig.add_subplot(gs[0])
    ax_g = fig.add_subplot(gs[1], sharex=ax_a)
    ax_s = fig.add_subplot(gs[2])
    for ax, sig, what in (
        (ax_a, imu.accel_body_mps2, "specific force [m/s²]"),
        (ax_g, imu.gyro_body_radps, "angular rate [rad/s]"),
    ):
        for j, axis in enumerate("xyz"):
            ax.plot(
                imu.time_s,
                sig[:, j],
                color=AXIS_COLORS[j],
                lw=0.5,
                label=f"{axis} ({('forward', 'left', 'up')[j]})",
            )
        shade_denials(ax, result.options.deny)
        _set_robust_ylim(ax, sig, what)
        _legend_outside(
            ax,
            ax.get_legend_handles_labels()[0] + ([denied_handle()] if result.options.deny else []),
        )
    ax_a.set_title(
        plain(f"{imu.name}: raw readings, body frame FLU, {imu.rate_hz:.0f} Hz"),
        fontsize=10,
        loc="left",
    )
    for ax in (ax_a, ax_g):
        ax.set_xlabel(TIME_LABEL, fontsize=8)
    ax_a.set_xlim(float(imu.time_s[0]), float(imu.time_s[-1]))
    spec = vibration_spectrum(result)
    nyq = 0.5 * imu.rate_hz
    if spec is None:
        ax_s.text(
            0.5,
            0.5,
            "too little flight for a spectrum",
            transform=ax_s.transAxes,
            ha="center",
            va="center",
            color="0.4",
        )
    else:
        f, asd, secs, found = spec
        for j, axis in enumerate("xyz"):
            ax_s.plot(f, asd[:, j], color=AXIS_COLORS[j], lw=1.0, label=f"{axis}")
        n = result.prepared.noise
        src = n.sources.get("accel_noise_density", "")
        ax_s.axhline(
            math.sqrt(2.0) * n.accel_noise_density,
            color="k",
            ls="--",
            lw=0.9,
            label=plain(
                f"filters' white noise √2·N\n(N = {n.accel_noise_density:.3g} m/s²/√Hz, {src})"
            ),
        )
        ax_s.set_yscale("log")
        where = (
            f"in flight, {secs:.0f} s" if found else f"whole log ({secs:.0f} s: no flight found)"
        )
        ax_s.set_title(
            f"accelerometer amplitude spectral density ({where}; Welch, "
            f"{WELCH_SEGMENT_S:g} s Hann windows)",
            fontsize=10,
            loc="left",
        )
        _legend_outside(ax_s)
    ax_s.set_xlim(0.0, nyq)
    ax_s.set_xlabel(f"frequency [Hz] (Nyquist {nyq:.0f} Hz: vibration above it is aliased)")
    ax_s.set_ylabel("ASD [m/s²/√Hz]")
    fig.suptitle(plain(title) if title else _log_title(result, "IMU"), fontsize=11)
    return fig


# ------------------------------------------------------------------------------ writing
def write_figures(result: ReplayResult, out_dir: str | Path, dpi: int = 120) -> list[Path]:
    """Write ``replay.png``, ``path.png``, ``drift.png`` (with a sweep) and ``imu.png`` into
    ``out_dir`` (Agg); returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    makers = (
        ("replay.png", overview_figure),
        ("path.png", path_figure),
        ("drift.png", drift_figure),
        ("imu.png", imu_figure),
    )
    paths = []
    with no_tex():
        for name, make in makers:
            fig = make(result)
            if fig is None:
                continue
            p = out / name
            fig.savefig(p, dpi=dpi)
            paths.append(p)
    return paths


def legend_entries(fig: Figure) -> list[str]:
    """Every legend label of ``fig`` (for tests and callers that look lines up)."""
    out = []
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is not None:
            out += [t.get_text() for t in leg.get_texts()]
    return out
