"""Survival metrics: does the vehicle stay near its route, and how does the flight end?

For failsafe studies (``docs/failsafes.md``) and campaigns (``corridor_width_m``):

* **corridor**: the horizontal band of width ``w`` [m] centred on the planned path (the
  trajectory's knots in x-y, straight segments between them). The vehicle is outside when its
  true horizontal distance to that polyline exceeds ``w / 2``. ``corridor_exit_time_s`` is the
  time from the start of the first GNSS outage (satellites below ``modes.min_satellites``, as
  ``escape_time_s`` uses) to the first sample outside, NaN if it never leaves after that (or
  there is no outage); ``stayed_in_corridor`` is True when no sample of the flight is outside;
* **outcome** of the run, from its end: ``landed`` (a failsafe touched down, slower than
  ``safety.crash_speed_mps``), ``crashed``, ``collided``, ``completed`` (flew to the end of
  the run airborne), or ``lost`` (diverged, loss of control, non-finite state, estimator
  divergence, interrupted);
* ``dead_reckoning_distance_m``: the true horizontal distance flown while the estimator had no
  GNSS source (navigation mode not GPS: the paper's accelerometer mode, a fused filter without
  a fix or past its time-out), summed over the logged steps that start in such a mode;
* the failsafe that fired first (``failsafe_trigger``, ``""`` for none), when
  (``failsafe_time_s``), and where the vehicle ended (``final_x_m``, ``final_y_m``).

Pure functions on arrays (:func:`corridor_exit_time`, :func:`dead_reckoning_distance`,
:func:`outcome_of`) under :func:`survival_row`, which reads a
:class:`~quadnav.sim.results.SimulationResult`. Campaign summaries and the figure are at the
end (:func:`survival_summary`, :func:`plot_survival`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..navigation.modes import MODE_GPS
from .metrics import distance_to_polyline, outage_windows
from .style import plain

#: Per-run survival columns of a campaign row, with their types.
SURVIVAL_COLUMNS: dict[str, type] = {
    "outcome": str,
    "stayed_in_corridor": bool,
    "corridor_exit_time_s": float,
    "dead_reckoning_distance_m": float,
    "failsafe_trigger": str,
    "failsafe_time_s": float,
    "final_x_m": float,
    "final_y_m": float,
}
#: Values of ``outcome``, in the order the report stacks them.
OUTCOMES = ("completed", "landed", "crashed", "collided", "lost")
_OUTCOME_OF_END = {"completed": "completed", "landed": "landed", "crash": "crashed"}
_OUTCOME_OF_END["collision"] = "collided"


def outcome_of(end_reason: str) -> str:
    """The outcome (:data:`OUTCOMES`) of a run that ended with ``end_reason``."""
    return _OUTCOME_OF_END.get(end_reason, "lost")


def path_distance_h(pos_xy: np.ndarray, path_xy: np.ndarray) -> np.ndarray:
    """Horizontal distance [m] of each of ``pos_xy`` (N, 2) to the polyline ``path_xy`` (K, 2)."""
    return distance_to_polyline(np.ascontiguousarray(pos_xy, dtype=np.float64), path_xy.copy())


def corridor_exit_time(
    time_s: np.ndarray, distance_m: np.ndarray, width_m: float, start_s: float
) -> float:
    """Seconds from ``start_s`` to the first sample at or after it whose ``distance_m`` from
    the path exceeds ``width_m / 2``; NaN if none does."""
    out = np.flatnonzero((time_s >= start_s) & (distance_m > 0.5 * width_m))
    return float(time_s[out[0]] - start_s) if out.size else math.nan


def dead_reckoning_distance(pos_xy: np.ndarray, mode: np.ndarray) -> float:
    """Horizontal path length [m] of the steps ``i -> i + 1`` with ``mode[i]`` not GPS."""
    if pos_xy.shape[0] < 2:
        return 0.0
    step = np.linalg.norm(np.diff(pos_xy, axis=0), axis=1)
    return float(np.sum(step[mode[:-1] != MODE_GPS]))


def first_failsafe(events) -> tuple[str, float]:
    """``(trigger name, time [s])`` of the first ``failsafe`` event, ``("", nan)`` if none."""
    from ..sim.failsafe import TRIGGER_NAMES

    for e in events:
        if e.kind == "failsafe":
            return TRIGGER_NAMES.get(int(e.value), "unknown"), float(e.time_s)
    return "", math.nan


def survival_row(res, corridor_width_m: float) -> dict[str, Any]:
    """The :data:`SURVIVAL_COLUMNS` of one run for a corridor ``corridor_width_m`` [m] wide."""
    sc = res.scenario
    _, knot_p = sc.trajectory.knots()
    pos_xy = res.state[:, 0:2]
    dist = path_distance_h(pos_xy, knot_p[:, 0:2])
    windows = outage_windows(res.time, res.satellites, sc.modes.min_satellites)
    exit_s = (
        corridor_exit_time(res.time, dist, corridor_width_m, windows[0][0]) if windows else math.nan
    )
    trigger, t_fs = first_failsafe(res.events)
    return {
        "outcome": outcome_of(res.end_reason),
        "stayed_in_corridor": bool(not np.any(dist > 0.5 * corridor_width_m)),
        "corridor_exit_time_s": exit_s,
        "dead_reckoning_distance_m": dead_reckoning_distance(pos_xy, res.mode),
        "failsafe_trigger": trigger,
        "failsafe_time_s": t_fs,
        "final_x_m": float(pos_xy[-1, 0]) if pos_xy.size else math.nan,
        "final_y_m": float(pos_xy[-1, 1]) if pos_xy.size else math.nan,
    }


def failsafe_metrics(res) -> dict[str, Any]:
    """The failsafe fields of ``metrics.json`` (only for scenarios with a ``[failsafe]``)."""
    from ..sim.failsafe import ACTION_NAMES

    trigger, t_fs = first_failsafe(res.events)
    actions = [
        ACTION_NAMES.get(int(e.value), "?") for e in res.events if e.kind == "failsafe_action"
    ]
    landed = [e for e in res.events if e.kind == "landed"]
    pos = res.state[-1, 0:3] if res.state.size else np.full(3, math.nan)
    return {
        "failsafe_trigger": trigger,
        "failsafe_time_s": t_fs,
        "failsafe_actions": ",".join(actions),
        "failsafes_fired": res.count("failsafe"),
        "landed": bool(landed),
        "touchdown_speed_mps": landed[0].value if landed else math.nan,
        "final_x_m": float(pos[0]),
        "final_y_m": float(pos[1]),
        "final_z_m": float(pos[2]),
        "dead_reckoning_distance_m": dead_reckoning_distance(res.state[:, 0:2], res.mode),
    }


# --------------------------------------------------------------------------------------------
# campaigns

#: Numeric survival columns summarised by percentiles in ``campaign-report``.
SURVIVAL_NUMERIC = ("corridor_exit_time_s", "dead_reckoning_distance_m", "failsafe_time_s")


def survival_summary(columns: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, float]:
    """Shares of a grid point's runs (rows ``idx``): inside the corridor, and per outcome."""
    n = idx.size
    out = {"stayed_in_corridor_fraction": math.nan}
    if n == 0:
        return out | {f"{o}_fraction": math.nan for o in OUTCOMES}
    out["stayed_in_corridor_fraction"] = float(np.mean(columns["stayed_in_corridor"][idx]))
    outcomes = [str(v) for v in columns["outcome"][idx]]
    for o in OUTCOMES:
        out[f"{o}_fraction"] = outcomes.count(o) / n
    return out


def plot_survival(labels: list[str], rows: list[dict[str, Any]]):
    """Outcome shares per grid point (stacked bars, with the share inside the corridor as a
    marker) beside the dead-reckoning distance (median and 5th-95th percentile); returns the
    figure."""
    import matplotlib.pyplot as plt

    n = len(rows)
    fig, (ax0, ax1) = plt.subplots(
        1, 2, figsize=(max(9.0, 1.2 * n + 5.0), 5.2), layout="constrained"
    )
    x = np.arange(n)
    colors = {"completed": "#4c78a8", "landed": "#54a24b", "crashed": "#e45756"}
    colors |= {"collided": "#b279a2", "lost": "#9d755d"}
    bottom = np.zeros(n)
    for o in OUTCOMES:
        share = np.array([r[f"{o}_fraction"] for r in rows], dtype=float)
        ax0.bar(x, 100 * share, bottom=100 * bottom, color=colors[o], label=o, width=0.7)
        bottom += np.nan_to_num(share)
    inside = [100 * r["stayed_in_corridor_fraction"] for r in rows]
    ax0.plot(x, inside, "kD", ms=6, label="stayed in corridor", clip_on=False, zorder=3)
    ax0.set_ylabel("share of runs [%]")
    ax0.set_ylim(0, 100)
    labels = [plain(label) for label in labels]  # case labels and override values
    ax0.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    ax0.set_title("How the runs ended")
    ax0.set_xlabel("grid point")  # the tick labels name each; the axis had no label
    ax0.set_xlim(-0.6, n - 0.4)
    fig.legend(loc="outside lower center", ncol=6, fontsize=8)
    med = np.array([r["dead_reckoning_distance_m_median"] for r in rows], dtype=float)
    lo = np.array([r["dead_reckoning_distance_m_p5"] for r in rows], dtype=float)
    hi = np.array([r["dead_reckoning_distance_m_p95"] for r in rows], dtype=float)
    ax1.errorbar(x, med, yerr=[med - lo, hi - med], fmt="o", capsize=4, color="#4c78a8")
    ax1.set_ylabel("distance flown without GNSS [m]")
    ax1.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    ax1.set_title("Distance without GNSS (median, 5th-95th pct.)")
    ax1.set_xlabel("grid point")
    ax1.set_xlim(-0.6, n - 0.4)
    ax1.set_ylim(bottom=0)
    return fig
