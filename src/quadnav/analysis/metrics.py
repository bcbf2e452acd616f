"""Metrics of a flight. Each is defined in ``docs/metrics.md``; names carry their units.

All tracking and estimation metrics are taken *after take-off*, from the moment the x-y path
begins (``trajectory.takeoff_end_s``), so the climb's transient does not dominate them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from .._jit import jit
from ..navigation.modes import MODE_ACCEL, MODE_FAILSAFE, MODE_GPS
from ..sim.results import SOURCE_REJECTION_EVENTS

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import SimulationResult

#: Seconds after the end of an outage that still count towards ``max_deviation_denial_m``.
POST_DENIAL_WINDOW_S = 10.0
#: Width of the centred moving average that defines the "smoothed path" of ``fluctuation_m``.
FLUCTUATION_WINDOW_S = 2.0
#: Deviation that defines ``escape_time_s``.
ESCAPE_THRESHOLD_M = 5.0


def distance_to_polyline(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Shortest distance [m] from each of ``points`` (N, d) to the polyline ``vertices`` (K, d)."""
    return _distance_to_polyline(_c_float64(points), _c_float64(vertices))


def _c_float64(a: np.ndarray) -> np.ndarray:
    """``a`` as a writable C-contiguous float64 array (a copy only if it is not one), so that
    :func:`_distance_to_polyline` has one signature: the one a first run's helper compiles
    (:data:`quadnav.sim.compiling.AFTER_THE_LOOP`)."""
    return np.require(a, dtype=np.float64, requirements=("C", "W"))


@jit
def _distance_to_polyline(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    n, dim = points.shape
    out = np.empty(n)
    for i in range(n):
        best = np.inf
        for k in range(vertices.shape[0] - 1):
            len2 = 0.0
            dot = 0.0
            for j in range(dim):
                ab = vertices[k + 1, j] - vertices[k, j]
                len2 += ab * ab
                dot += (points[i, j] - vertices[k, j]) * ab
            s = dot / len2 if len2 > 0.0 else 0.0
            s = min(1.0, max(0.0, s))
            d2 = 0.0
            for j in range(dim):
                c = vertices[k, j] + s * (vertices[k + 1, j] - vertices[k, j])
                d2 += (points[i, j] - c) ** 2
            best = min(best, d2)
        out[i] = np.sqrt(best)
    return out


def outage_windows(time: np.ndarray, satellites: np.ndarray, min_satellites: int):
    """``[(start_s, end_s), ...]`` of the intervals in which the receiver had no fix."""
    no_fix = satellites < min_satellites
    if not no_fix.any():
        return []
    edges = np.flatnonzero(np.diff(no_fix.astype(np.int8)))
    starts = list(edges[no_fix[edges + 1]] + 1)
    ends = list(edges[~no_fix[edges + 1]] + 1)
    if no_fix[0]:
        starts.insert(0, 0)
    if no_fix[-1]:
        ends.append(len(no_fix) - 1)
    return [(float(time[s]), float(time[e])) for s, e in zip(starts, ends, strict=True)]


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average of ``x`` (N, d) over ``n`` samples (edges use shorter windows)."""
    n = max(1, int(n))
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    N = x.shape[0]
    lo = np.clip(np.arange(N) - n // 2, 0, N)
    hi = np.clip(np.arange(N) + (n - n // 2), 0, N)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def segments(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(first, last + 1), ...]`` index ranges of the runs of True in ``mask``."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def _fluctuation(pos: np.ndarray, window: np.ndarray, n_avg: int):
    """Deviation series (NaN where not evaluated) and the mask of evaluated samples."""
    half = n_avg // 2
    out = np.full(pos.shape[0], np.nan)
    covered = np.zeros(pos.shape[0], dtype=bool)
    for a, b in segments(window):
        if b - a <= 2 * half + 1:
            continue
        seg = pos[a:b]
        dev = np.linalg.norm(seg - moving_average(seg, n_avg), axis=1)
        out[a + half : b - half] = dev[half : len(dev) - half]
        covered[a + half : b - half] = True
    return out, covered


def fluctuation_series(pos: np.ndarray, window: np.ndarray, n_avg: int) -> np.ndarray:
    """Per-sample distance [m] of ``pos`` (N, d) from its centred ``n_avg``-sample average.

    The average is taken separately inside each contiguous run of ``window`` (N,) bool; samples
    outside a run, within half an averaging window of a run's ends, or in a run too short for
    that, are NaN. :func:`path_fluctuation` is the RMS of the others.
    """
    return _fluctuation(pos, window, n_avg)[0]


def path_fluctuation(pos: np.ndarray, window: np.ndarray, n_avg: int) -> float:
    """RMS distance [m] of ``pos`` from its own centred ``n_avg``-sample moving average.

    Evaluated separately inside each contiguous run of ``window``, leaving out half an
    averaging window at both ends of a run, so that a jump where the run starts or stops (a mode
    switch, say) does not count as fluctuation. NaN if no run is long enough.
    """
    dev, covered = _fluctuation(pos, window, n_avg)
    return _rms(dev[covered]) if covered.any() else math.nan


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else math.nan


def _max(x: np.ndarray) -> float:
    return float(np.max(x)) if x.size else math.nan


def compute_metrics(res: SimulationResult) -> dict[str, Any]:
    """All metrics of one run as a flat dict of floats, ints, strings (NaN where undefined)."""
    sc = res.scenario
    t = res.time
    dt_log = 1.0 / sc.log.rate_hz
    pos = res.state[:, 0:3]
    ref = res.reference[:, 0:3]
    after = t >= sc.trajectory.takeoff_end_s
    err_h = np.linalg.norm(pos[:, :2] - ref[:, :2], axis=1)
    err_3d = np.linalg.norm(pos - ref, axis=1)
    est_err = np.linalg.norm(pos - res.estimate[:, 0:3], axis=1)

    knot_t, knot_p = sc.trajectory.knots()
    path_dev = distance_to_polyline(pos, knot_p)
    windows = outage_windows(t, res.satellites, sc.modes.min_satellites)
    in_denial = np.zeros(t.shape, dtype=bool)
    for start, end in windows:
        in_denial |= (t >= start) & (t <= end + POST_DENIAL_WINDOW_S)
    end_errors = []
    escape = []
    for start, end in windows:
        # The last sample without a fix: at the next one the fix is already fused.
        i_end = max(min(int(np.searchsorted(t, end)), len(t)) - 1, 0)
        end_errors.append(float(est_err[i_end]))
        w = (t >= start) & (t <= end + POST_DENIAL_WINDOW_S)
        over = np.flatnonzero(w & (path_dev > ESCAPE_THRESHOLD_M))
        escape.append(float(t[over[0]] - start) if over.size else math.nan)

    accel = res.mode == MODE_ACCEL
    fl_window = accel & after if (accel & after).any() else after
    fluctuation = path_fluctuation(pos, fl_window, round(FLUCTUATION_WINDOW_S / dt_log))
    # Fig. 10's other half ("keeps the response close to the desired path"): how far dead
    # reckoning lets the vehicle wander from the path, horizontally, while it has no GPS.
    accel_after = accel & after
    path_dist_h_accel = (
        distance_to_polyline(np.ascontiguousarray(pos[accel_after, :2]), knot_p[:, :2].copy())
        if accel_after.any()
        else np.empty(0)
    )

    consistency = _consistency_means(res, after)
    extra = {}
    if sc.failsafe.enabled:  # only then: a scenario without the table keeps its metrics.json
        from .survival import failsafe_metrics

        extra = failsafe_metrics(res)
    return {
        "end_reason": res.end_reason,
        "crashed": res.end_reason == "crash",
        "flight_time_s": float(t[-1]) if t.size else 0.0,
        "rms_horizontal_tracking_error_m": _rms(err_h[after]),
        "max_horizontal_tracking_error_m": _max(err_h[after]),
        "rms_tracking_error_m": _rms(err_3d[after]),
        "max_tracking_error_m": _max(err_3d[after]),
        "rms_estimation_error_m": _rms(est_err[after]),
        "max_estimation_error_m": _max(est_err[after]),
        "max_deviation_denial_m": _max(path_dev[in_denial]) if windows else math.nan,
        "max_path_deviation_m": _max(path_dev[after]),
        "position_error_end_of_outage_m": max(end_errors) if end_errors else math.nan,
        "escape_time_s": min((e for e in escape if not math.isnan(e)), default=math.nan)
        if windows
        else math.nan,
        "outages": len(windows),
        "outage_time_s": float(sum(e - s for s, e in windows)),
        "time_in_gps_mode_s": float(np.count_nonzero(res.mode == MODE_GPS) * dt_log),
        "time_in_accelerometer_mode_s": float(np.count_nonzero(accel) * dt_log),
        "mode_switches": res.count("mode_switch"),
        "fluctuation_m": fluctuation,
        "rms_path_distance_accel_m": _rms(path_dist_h_accel),
        "covariance_repairs": res.count("covariance_repaired"),
        "source_rejections": sum(res.count(k) for k in SOURCE_REJECTION_EVENTS),
        "motor_saturation_fraction": res.saturation_fraction,
        "final_distance_to_start_m": (
            float(np.linalg.norm(pos[-1, :2] - knot_p[0, :2])) if t.size else math.nan
        ),
        "events_dropped": res.events_dropped,
        **consistency,
        **extra,
        **_threat_metrics(res),
    }


def _threat_metrics(res: SimulationResult) -> dict[str, Any]:
    """The GNSS consistency tests' detections (``docs/threats.md``), for a run with a fused
    filter or a GNSS threat (other runs' metrics keep their keys): counts of the alarms'
    onsets, the first one's time, and the detection delay after the first threat's start
    (the first alarm at or after it; NaN: not detected)."""
    s = res.scenario
    threats = s.faults.threats()
    if not (s.fused or threats):
        return {}
    inc = [e.time_s for e in res.events if e.kind == "gnss_inconsistent"]
    raim = [e.time_s for e in res.events if e.kind == "raim_alarm"]
    start = min((getattr(s.faults, n).start_s for n in threats), default=math.nan)
    after = [t for t in inc + raim if t >= start]
    return {
        "gnss_inconsistent_detections": res.count("gnss_inconsistent"),
        "raim_alarms": res.count("raim_alarm"),
        "first_gnss_inconsistent_s": min(inc) if inc else math.nan,
        "first_threat_s": float(start),
        "threat_detection_delay_s": min(after) - start if after else math.nan,
    }


#: Phases over which the mean NEES and NIS are reported, by navigation mode.
CONSISTENCY_PHASES = {"gps": MODE_GPS, "outage": MODE_ACCEL, "failsafe": MODE_FAILSAFE}


def _consistency_means(res: SimulationResult, after: np.ndarray) -> dict[str, float]:
    """Mean NEES per state group (3 dof each) and mean NIS per degree of freedom, per phase.

    Over the logged rows after take-off in each navigation mode. One run's means are noisy
    (the rows are correlated in time): the Monte Carlo test of ``quadnav consistency`` is the
    judgement; these say where a run stood. NaN where a phase or the filter is absent.
    """
    out = {}
    for phase, mode in CONSISTENCY_PHASES.items():
        rows = after & (res.mode == mode)
        for j, group in enumerate(("position", "velocity", "attitude")):
            v = res.nees[rows, j]
            v = v[np.isfinite(v)]
            out[f"nees_{group}_{phase}"] = float(v.mean()) if v.size else math.nan
        dof = res.nis_dof[rows].astype(float)
        nis = res.nis[rows]
        ok = np.isfinite(nis) & (dof > 0)
        out[f"nis_per_dof_{phase}"] = float(np.mean(nis[ok] / dof[ok])) if ok.any() else math.nan
    return out
