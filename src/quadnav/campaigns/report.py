"""Campaign analysis: percentiles per grid point, the deviation-versus-outage curve, escape time.

Statistics per grid point, over its runs (NaN values, e.g. the escape time of a run that never
left the threshold, are left out and counted): the median and the 5th and 95th percentiles
(``numpy.nanpercentile``, linear interpolation); booleans (``crashed``) as a fraction; the
escape time also as the fraction of runs that escaped at all. Plot functions return a
:class:`matplotlib.figure.Figure` and never show it.
"""

from __future__ import annotations

import csv
import math
import textwrap
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.metrics import ESCAPE_THRESHOLD_M
from ..analysis.style import plain
from ..analysis.survival import OUTCOMES, SURVIVAL_NUMERIC, plot_survival, survival_summary
from ..sim.results import TRUNCATED_EVENT
from .spec import METRICS, Campaign, CampaignError, campaign_from_dict, escape_column
from .storage import CAMPAIGN_FILE, read_runs, row_schema

__all__ = [
    "CampaignResults",
    "load_results",
    "plot_escape_time",
    "plot_metric_vs_parameter",
    "summarize",
    "write_report",
]

PERCENTILES = (5.0, 50.0, 95.0)
#: Sweep parameter preferred for the x axis of the deviation curve.
OUTAGE_PATH = "gps.denial.duration_s"
DEVIATION_METRIC = "max_deviation_denial_m"


class CampaignResults:
    """Rows of a campaign folder as NumPy columns, with the campaign that produced them."""

    def __init__(self, campaign: Campaign, columns: dict[str, np.ndarray], complete: bool):
        self.campaign = campaign
        self.columns = columns
        self.complete = complete

    @property
    def n_rows(self) -> int:
        return len(self.columns["index"])

    def point_rows(self, point: int) -> np.ndarray:
        return np.flatnonzero(self.columns["point"] == point)

    def escape_column(self, threshold_m: float) -> str:
        """Column with the escape time for ``threshold_m``; refuses a threshold not recorded."""
        name = escape_column(threshold_m)
        if name in self.columns:
            return name
        if threshold_m == ESCAPE_THRESHOLD_M and "escape_time_s" in self.columns:
            return "escape_time_s"
        recorded = ", ".join(f"{h:g}" for h in self.campaign.escape_thresholds_m) or "none"
        raise CampaignError(
            "--threshold",
            f"{threshold_m:g} m was not recorded by this campaign; recorded: {recorded} m "
            "(campaign key escape_thresholds_m)",
        )

    def series(self) -> tuple[str | None, dict[str, list[int]]]:
        """The x parameter of sweep plots and the grid points of each curve (by label).

        ``gps.denial.duration_s`` if it varies, else the first numeric parameter that varies;
        the curves are the combinations of the other parameters (and the case).
        """
        c = self.campaign
        values = [c.point_values(p) for p in c.points]
        varying = [p for p in c.override_paths if len({repr(v[p]) for v in values}) > 1]
        numeric = [
            p
            for p in varying
            if all(isinstance(v[p], (int, float)) and not isinstance(v[p], bool) for v in values)
        ]
        x = OUTAGE_PATH if OUTAGE_PATH in numeric else (numeric[0] if numeric else None)
        groups: dict[str, list[int]] = {}
        for point, v in zip(c.points, values, strict=True):
            parts = [point.case] if point.case is not None else []
            parts += [f"{_short(p, varying)}={v[p]}" for p in varying if p != x]
            groups.setdefault(", ".join(parts) or "all", []).append(point.index)
        return x, groups


def load_results(out: str | Path) -> CampaignResults:
    """Read a campaign folder (complete, or the parts written so far)."""
    out = Path(out)
    from ..fileio import MAX_TOML_BYTES, parse_toml, read_text

    where = out / CAMPAIGN_FILE
    if not where.is_file():
        read_runs(out)  # says what the folder is not
    text = read_text(where, "campaign file", CampaignError, MAX_TOML_BYTES)
    data = parse_toml(text, str(where), CampaignError)
    try:
        campaign = campaign_from_dict(data)
    except CampaignError as err:
        raise CampaignError("", f"{where} cannot be used ({err})") from None
    # the rows are checked against the campaign's columns: a part with others is refused
    table, complete = read_runs(out, row_schema(campaign))
    names = [n for n in table.column_names if n != "events"]
    cols = {}
    for n in names:
        col = table.column(n)
        try:
            cols[n] = col.to_numpy()
        except Exception:  # list-valued override columns
            cols[n] = np.array(col.to_pylist(), dtype=object)
    cols[TRUNCATED_EVENT] = _truncated(table.column("events"))
    return CampaignResults(campaign, cols, complete)


def _truncated(events) -> np.ndarray:
    """Per row: True where the run's event list was truncated (its last entry is the
    :data:`~quadnav.sim.results.TRUNCATED_EVENT` marker, quadnav.campaigns.runner.run_row)."""
    out = []
    for chunk in events.chunks:
        offsets = chunk.offsets.to_numpy()
        kinds = chunk.values.field("kind").to_numpy(zero_copy_only=False)
        last = offsets[1:] - 1
        has = offsets[1:] > offsets[:-1]
        out.append(has & (kinds[np.where(has, last, 0)] == TRUNCATED_EVENT) if kinds.size else has)
    return np.concatenate(out) if out else np.zeros(0, dtype=bool)


def _stats(x: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, dtype=np.float64)
    finite = x[np.isfinite(x)]
    if finite.size == 0:
        return {"n": 0, "p5": math.nan, "median": math.nan, "p95": math.nan}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        p5, med, p95 = np.percentile(finite, PERCENTILES)
    return {"n": int(finite.size), "p5": float(p5), "median": float(med), "p95": float(p95)}


def _numeric_metrics(res: CampaignResults) -> list[str]:
    out = [m for m in res.campaign.metrics if METRICS[m] in (int, float)]
    out += [escape_column(h) for h in res.campaign.escape_thresholds_m]
    out += list(SURVIVAL_NUMERIC)  # present with corridor_width_m only
    return [m for m in out if m in res.columns]


def _has_survival(res: CampaignResults) -> bool:
    return "outcome" in res.columns and "stayed_in_corridor" in res.columns


def summarize(res: CampaignResults) -> list[dict[str, Any]]:
    """One dict per grid point: parameters, run counts, and per metric n/median/p5/p95."""
    c = res.campaign
    rows = []
    truncated = res.columns.get(TRUNCATED_EVENT, np.zeros(0, dtype=bool))
    any_truncated = bool(truncated.any())
    for point in c.points:
        idx = res.point_rows(point.index)
        row: dict[str, Any] = {"point": point.index}
        if c.cases:
            row["case"] = point.case
        row.update(c.point_values(point))
        row["runs"] = int(idx.size)
        reasons = Counter(str(r) for r in res.columns["end_reason"][idx])
        row["completed_fraction"] = reasons.get("completed", 0) / idx.size if idx.size else math.nan
        row["end_reasons"] = "; ".join(f"{k} {v}" for k, v in sorted(reasons.items()))
        if any_truncated:  # said only where it happened: runs whose event lists are cut short
            row["runs_with_events_truncated"] = int(np.count_nonzero(truncated[idx]))
        if "crashed" in res.columns:
            row["crashed_fraction"] = float(np.mean(res.columns["crashed"][idx])) if idx.size else 0
        if _has_survival(res):
            row.update(survival_summary(res.columns, idx))
        for m in _numeric_metrics(res):
            values = res.columns[m][idx]
            st = _stats(values)
            if m.startswith("escape_time"):
                row[f"{m}_escaped_fraction"] = st["n"] / idx.size if idx.size else math.nan
            for k in ("n", "median", "p5", "p95"):
                row[f"{m}_{k}"] = st[k]
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# figures


#: Positive values of a curve panel spanning more than this factor get a logarithmic y axis,
#: in the PNG and the interactive page alike (:func:`log_y_axis`): an outage-length sweep
#: runs from centimetres to tens of metres, and a linear axis flattens the short outages.
LOG_AXIS_RATIO = 50.0


def metric_curves(res: CampaignResults, metric: str, x_path: str):
    """``[(label, xs, median, p5, p95), ...]``: one curve per combination of the other swept
    parameters (``res.series()``), each sorted by ``x_path``'s value. The PNG and the
    interactive page draw the same curves."""
    c = res.campaign
    out = []
    for label, points in res.series()[1].items():
        rows = []
        for p in points:
            st = _stats(res.columns[metric][res.point_rows(p)])
            rows.append((c.point_values(c.points[p])[x_path], st["median"], st["p5"], st["p95"]))
        rows.sort(key=lambda r: r[0])
        xs, med, lo, hi = (np.asarray(v, dtype=float) for v in zip(*rows, strict=True))
        out.append((label, xs, med, lo, hi))
    return out


def drift_envelopes(c: Campaign, durations_s) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Free-inertial drift of each IMU among the campaign's grid points against outage length.

    One ``(name, t_s, sigma_h_m)`` per distinct (part, gyro calibration, gravity): the
    horizontal RMS error ``sigma_h = sqrt(sigma_x^2 + sigma_y^2)`` of open-loop dead reckoning
    after an outage of length ``t_s`` (:func:`quadnav.sensors.imu.free_inertial_drift`), over
    the swept durations. It is the deviation to expect if the vehicle followed dead reckoning
    through the whole outage; the metric also counts the 10 s after it. Empty without an IMU.
    """
    from ..sensors.imu import free_inertial_drift

    imus = {}
    for point in c.points:
        sc = point.scenario
        if sc.imu.enabled:
            key = (sc.imu.preset, sc.imu.gyro_turn_on_calibrated, sc.vehicle.gravity_mps2)
            imus.setdefault(key, sc.imu.spec())
    d = np.asarray(durations_s, dtype=float)
    d = d[np.isfinite(d)]
    if not imus or d.size == 0:
        return []
    t = np.linspace(max(d.min(), 0.0), d.max(), 200)
    out = []
    for (_, calibrated, gravity), spec in imus.items():
        sigma = free_inertial_drift(
            spec, t, gravity, gyro_turn_on_calibrated=calibrated
        ).horizontal_rms_m
        out.append((spec.name + ("" if calibrated else ", gyro uncalibrated"), t, sigma))
    return out


def _envelopes(res: CampaignResults, metric: str, x_path: str):
    """The drift envelopes drawn with ``metric`` against ``x_path`` (only the deviation
    against the outage duration has them)."""
    if metric != DEVIATION_METRIC or x_path != OUTAGE_PATH:
        return []
    c = res.campaign
    return drift_envelopes(c, [c.point_values(p)[x_path] for p in c.points])


def log_y_axis(res: CampaignResults, metric: str, x_path: str) -> bool:
    """Whether the curve panel of ``metric`` against ``x_path`` has a logarithmic y axis: its
    positive values (the 5-95 % bands, and the 1 and 3 sigma drift envelopes where drawn)
    span more than :data:`LOG_AXIS_RATIO`. One rule for the PNG and the page."""
    values = [np.concatenate([lo, hi]) for *_, lo, hi in metric_curves(res, metric, x_path)]
    for _, _, sigma in _envelopes(res, metric, x_path):
        values += [sigma, 3.0 * sigma]
    v = np.concatenate(values) if values else np.array([])
    v = v[np.isfinite(v) & (v > 0)]
    return bool(v.size) and float(v.max() / v.min()) > LOG_AXIS_RATIO


def plot_metric_vs_parameter(
    res: CampaignResults, metric: str = DEVIATION_METRIC, x_path: str | None = None
):
    """Median of ``metric`` against a swept parameter, with its 5-95 % band, one curve per
    combination of the other parameters. Returns the figure (or None without a numeric sweep).
    """
    import matplotlib.pyplot as plt

    x_auto, _ = res.series()
    x_path = x_path or x_auto
    if x_path is None or metric not in res.columns:
        return None
    c = res.campaign
    fig, ax = plt.subplots(figsize=(7.5, 4.8), layout="constrained")
    curves = metric_curves(res, metric, x_path)
    for (label, xs, med, lo, hi), color in zip(curves, _colors(len(curves)), strict=False):
        ax.plot(xs, med, "o-", color=color, label=f"{plain(label)} (median)")
        ax.fill_between(xs, lo, hi, color=color, alpha=0.2, label=f"{plain(label)} (5-95 %)")
    if metric == DEVIATION_METRIC:
        ax.axhline(ESCAPE_THRESHOLD_M, color="0.4", ls="--", lw=1, label="5 m escape threshold")
    drift = _draw_drift(ax, _envelopes(res, metric, x_path))
    if log_y_axis(res, metric, x_path):
        _log_axis(ax)
    ax.set_xlabel(_axis_label(x_path))
    ax.set_ylabel(_axis_label(metric))
    n = res.campaign.seeds_per_point
    ax.set_title(f"{plain(c.name)}: median and 5-95 % band, {n} seeds per point", fontsize=10)
    ax.grid(True, alpha=0.3)
    if drift:
        # The envelope adds two entries: beside the axes, where they cannot hide a curve.
        fig.set_figwidth(fig.get_figwidth() + 3.0)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        ax.legend(fontsize=8)
    return fig


def _log_axis(ax) -> None:
    """A logarithmic y axis labelled at 1, 2 and 5 of each decade in plain numbers (0.2, 0.5,
    1, 2, 5, 10, 20): with labels at the decades only, a curve between 0.1 and 1 m had none."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


#: Colours of the drift envelopes of successive IMUs (the first the flight figures').
DRIFT_COLORS = ("tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def _draw_drift(ax, envelopes) -> bool:
    """The 1 and 3 sigma lines of each drift envelope (:func:`drift_envelopes`); whether any."""
    from ..analysis.plots import DRIFT_STYLE, drift_label

    for i, (name, t, sigma) in enumerate(envelopes):
        for n_sigma, style in DRIFT_STYLE.items():
            ax.plot(t, n_sigma * sigma, color=DRIFT_COLORS[i % len(DRIFT_COLORS)], **style,
                    label=drift_label(name, n_sigma))  # fmt: skip
    return bool(envelopes)


def plot_escape_time(res: CampaignResults, threshold_m: float = ESCAPE_THRESHOLD_M):
    """Escape time as a distribution: per grid point the fraction of runs whose deviation has
    exceeded ``threshold_m`` by each time after the outage starts (an empirical CDF that ends
    at the fraction that escaped at all), and that fraction against the swept parameter.
    """
    import matplotlib.pyplot as plt

    col = res.escape_column(threshold_m)
    c = res.campaign
    x_path, groups = res.series()
    ncols = 2 if x_path is not None else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6.0 * ncols + 2.5, 4.8), layout="constrained")
    axes = np.atleast_1d(axes)
    ax = axes[0]
    colors = _colors(len(c.points))
    never = []
    for point, color in zip(c.points, colors, strict=False):
        t = res.columns[col][res.point_rows(point.index)].astype(float)
        if t.size == 0:
            continue
        esc = np.sort(t[np.isfinite(t)])
        frac = esc.size / t.size
        if not esc.size:
            # A curve on y = 0 hides under the others: named once below instead.
            never.append(_point_label(c, point))
            continue
        ys = np.arange(1, esc.size + 1) / t.size
        ax.step(
            np.concatenate([[0.0], esc]),
            np.concatenate([[0.0], ys]),
            where="post",
            color=color,
            label=f"{plain(_point_label(c, point))} ({frac:.0%} escape)",
        )
    if never:
        text = f"no run beyond {threshold_m:g} m: " + "; ".join(never)
        ax.plot([], [], ls="none", label=plain(textwrap.fill(text, 48)))
    ax.set_xlabel("time after the outage starts [s]")
    ax.set_ylabel(f"fraction of runs beyond {threshold_m:g} m")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"escape time (deviation > {threshold_m:g} m)")
    ax.grid(True, alpha=0.3)
    if len(c.points) <= 20:
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    if x_path is not None:
        ax = axes[1]
        for (label, points), color in zip(groups.items(), _colors(len(groups)), strict=False):
            xs, ps = [], []
            for p in points:
                t = res.columns[col][res.point_rows(p)].astype(float)
                xs.append(c.point_values(c.points[p])[x_path])
                ps.append(np.isfinite(t).mean() if t.size else math.nan)
            order = np.argsort(xs)
            ax.plot(
                np.asarray(xs)[order], np.asarray(ps)[order], "o-", color=color, label=plain(label)
            )
        ax.set_xlabel(_axis_label(x_path))
        ax.set_ylabel(f"P(deviation > {threshold_m:g} m)")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title("probability of escaping")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{plain(c.name)}: {c.seeds_per_point} seeds per point")
    return fig


def _short(path: str, paths) -> str:
    """The last part of a dotted path (``model``) unless another path ends the same way."""
    leaf = path.rsplit(".", 1)[-1]
    same = [p for p in paths if p.rsplit(".", 1)[-1] == leaf]
    return leaf if len(same) <= 1 else path


def _point_label(c: Campaign, point) -> str:
    paths = list(point.overrides)
    parts = [point.case] if point.case is not None else []
    parts += [f"{_short(p, paths)}={v}" for p, v in point.overrides.items()]
    return ", ".join(parts) or "base"


def _colors(n: int):
    import matplotlib.pyplot as plt

    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(i % cmap.N) for i in range(max(n, 1))]


#: Axis labels in words for the usual metrics and sweep parameters (unit in brackets).
AXIS_LABELS = {
    "gps.denial.duration_s": "GPS outage duration [s]",
    "gps.denial.start_s": "GPS outage start [s]",
    "max_deviation_denial_m": "largest deviation from the path, outage + 10 s [m]",
    "max_path_deviation_m": "largest deviation from the path [m]",
    "position_error_end_of_outage_m": "position error at the end of the outage [m]",
    "rms_horizontal_tracking_error_m": "RMS horizontal tracking error [m]",
    "max_horizontal_tracking_error_m": "largest horizontal tracking error [m]",
    "rms_estimation_error_m": "RMS position estimation error [m]",
    "max_estimation_error_m": "largest position estimation error [m]",
    "time_in_accelerometer_mode_s": "time in accelerometer mode [s]",
    "escape_time_s": "escape time (deviation > 5 m) [s]",
    "fluctuation_m": "fluctuation about the smoothed path [m]",
    "rms_path_distance_accel_m": "RMS distance from the path in accelerometer mode [m]",
    "motor_saturation_fraction": "share of control steps with a motor on a limit",
    "flight_time_s": "flight time [s]",
    "wind.mean_world_mps": "mean wind [m/s]",
    "wind.wind_speed_20ft_mps": "wind speed at 20 ft [m/s]",
}
_UNITS = (
    ("_mps", "m/s"),
    ("_hz", "Hz"),
    ("_deg", "deg"),
    ("_rad", "rad"),
    ("_s", "s"),
    ("_m", "m"),
)


def _axis_label(name: str) -> str:
    """Words and a unit for a metric or a dotted scenario field: ``gps.denial.duration_s`` ->
    ``GPS outage duration [s]``; otherwise the last part with spaces for underscores and the
    unit suffix turned into ``[unit]`` (``max_speed_radps`` stays as it is, no unit doubled)."""
    if name in AXIS_LABELS:
        return AXIS_LABELS[name]
    if name.startswith("escape_time_") and name.endswith("m_s"):
        return f"escape time (deviation > {name[len('escape_time_') : -3]} m) [s]"
    leaf = name.rsplit(".", 1)[-1]
    for suffix, unit in _UNITS:
        if leaf.endswith(suffix):
            return f"{leaf[: -len(suffix)].replace('_', ' ')} [{unit}]"
    return leaf.replace("_", " ")


# --------------------------------------------------------------------------------------------
# tables and the whole report


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _band(row: dict[str, Any], m: str) -> str:
    """``median [p5, p95] (n=N)``; a single value with ``(n=1)``; ``-`` without values."""
    n = row.get(f"{m}_n", 0)
    if n == 0:
        return "-"
    if n == 1:
        return f"{_fmt(row[m + '_median'])} (n=1)"
    return f"{_fmt(row[m + '_median'])} [{_fmt(row[m + '_p5'])}, {_fmt(row[m + '_p95'])}] (n={n})"


def _markdown(res: CampaignResults, rows: list[dict[str, Any]], threshold_m: float) -> str:
    c = res.campaign
    params = (["case"] if c.cases else []) + list(c.override_paths)
    esc = res.escape_column(threshold_m)
    state = "complete" if res.complete else f"PARTIAL: {res.n_rows} of {c.n_runs} runs"
    lines = [f"# Campaign {c.name}", ""] + ([c.description, ""] if c.description else [])
    lines += [
        f"{res.n_rows} runs ({state}); {c.n_points} grid points x {c.seeds_per_point} seeds; "
        f"campaign seed {c.seed}. Cells: median [5th, 95th percentile] over a point's runs "
        "(n = the runs with a value: an escape time only for runs that escaped; with n = 1 the "
        "value alone).",
        "",
    ]
    head = ["point", *params, "runs", "completed", "crashed"]
    if DEVIATION_METRIC in res.columns:
        head.append(DEVIATION_METRIC)
    head += [f"P(escape {threshold_m:g} m)", f"escape time {threshold_m:g} m [s]"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [str(r["point"]), *(_fmt(r[p]) for p in params), str(r["runs"])]
        cells.append(f"{r['completed_fraction']:.0%}")
        cells.append(f"{r['crashed_fraction']:.0%}" if "crashed_fraction" in r else "-")
        if DEVIATION_METRIC in res.columns:
            cells.append(_band(r, DEVIATION_METRIC))
        frac = r.get(f"{esc}_escaped_fraction", math.nan)
        cells += [_fmt(frac) if math.isnan(frac) else f"{frac:.0%}", _band(r, esc)]
        lines.append("| " + " | ".join(cells) + " |")
    if _has_survival(res):
        lines += _survival_markdown(res, rows, params)
    for m in _numeric_metrics(res):
        lines += ["", f"## {m}", ""]
        head = ["point", *params, "n", "median", "p5", "p95"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in rows:
            cells = [str(r["point"]), *(_fmt(r[p]) for p in params)]
            cells += [str(r[f"{m}_n"]), *(_fmt(r[f"{m}_{k}"]) for k in ("median", "p5", "p95"))]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _survival_markdown(res: CampaignResults, rows: list[dict[str, Any]], params) -> list[str]:
    """The survival table: shares of runs inside the corridor and per outcome, exit time and
    dead-reckoning distance (median [5th, 95th percentile])."""
    w = res.campaign.corridor_width_m
    lines = ["", f"## Survival (corridor {_fmt(w)} m wide)", ""]
    head = ["point", *params, "runs", "stayed inside", *OUTCOMES]
    head += ["corridor exit time [s]", "dead-reckoning distance [m]"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [str(r["point"]), *(_fmt(r[p]) for p in params), str(r["runs"])]
        for key in ["stayed_in_corridor", *OUTCOMES]:
            v = r[f"{key}_fraction"]
            cells.append("-" if math.isnan(v) else f"{v:.0%}")
        cells += [_band(r, "corridor_exit_time_s"), _band(r, "dead_reckoning_distance_m")]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Corridor exit time: from the start of the first GNSS outage, over the runs that left "
        "the corridor after it; dead-reckoning distance: true horizontal distance flown without "
        "a GNSS source (docs/failsafes.md).",
    ]
    return lines


def _survival_figure(res: CampaignResults, rows: list[dict[str, Any]]):
    if not _has_survival(res):
        return None
    c = res.campaign
    labels = [_point_label(c, p) for p in c.points]
    return plot_survival(labels, rows)


def write_report(
    out: str | Path,
    report_dir: str | Path | None = None,
    threshold_m: float = ESCAPE_THRESHOLD_M,
    results: CampaignResults | None = None,
    plots: bool = True,
    page: bool = True,
) -> list[Path]:
    """Write ``summary.csv``, ``summary.md``, ``deviation_vs_outage.png``, ``escape_time.png``,
    ``survival.png`` (campaigns with ``corridor_width_m``) and, with Plotly installed, the
    interactive ``report.html`` (the figures only with ``plots``, the page only with ``page``).

    Into ``report_dir`` (default ``out/report``); a partial campaign is reported as such.
    ``results`` is ``load_results(out)`` when the caller has read it already. Returns the paths
    written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = results if results is not None else load_results(out)
    res.escape_column(threshold_m)  # refuse an unrecorded threshold before writing anything
    dest = Path(report_dir) if report_dir is not None else Path(out) / "report"
    dest.mkdir(parents=True, exist_ok=True)
    rows = summarize(res)
    written = []
    p = dest / "summary.csv"
    with p.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    written.append(p)
    p = dest / "summary.md"
    md = _markdown(res, rows, threshold_m)
    p.write_text(md, encoding="utf-8")
    written.append(p)
    figures = (
        ()
        if not plots
        else (
            ("deviation_vs_outage.png", plot_metric_vs_parameter(res)),
            ("escape_time.png", plot_escape_time(res, threshold_m)),
            ("survival.png", _survival_figure(res, rows)),
        )
    )
    for name, fig in figures:
        if fig is None:
            continue
        p = dest / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    from ..analysis.report import report_available

    if page and report_available():  # the interactive page, when Plotly is installed
        from .html import write_campaign_html

        page_path = write_campaign_html(
            res, md, dest / "report.html", DEVIATION_METRIC, threshold_m
        )
        written += [page_path, *dest.glob("plotly.min.js")]  # the one copy it loads
    return written
