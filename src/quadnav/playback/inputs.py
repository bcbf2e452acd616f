"""A log's sensors as the filters take them: IMU means on a fixed grid, GNSS fixes at the
instant they were valid, with covariances from what the receiver reported.

**IMU.** The fused filters predict over fixed periods ``dt`` with the *mean* specific force and
rate over each period. A logged stream is turned into those means by integrating it exactly
as it was sampled: a ``"sample"`` stream (readings of a filtered signal, ArduPilot) as the
piecewise-linear signal through its samples (trapezoids), a ``"mean"`` stream (PX4's
``sensor_combined``: each sample the mean over the interval it closes) as piecewise constant.
The mean over period ``k`` is ``(I(t_k) - I(t_{k-1})) / dt`` with ``I`` the signal's running
integral, evaluated exactly at the period's edges (:func:`imu_period_means`). Across a gap in
the log the signal is interpolated, and the gap is listed with the log's (``FlightLog.gaps``).

**GNSS.** A fix stamped at ``t`` was valid at ``t - delay`` (the log's own figure, e.g.
ArduPilot's ``EKF_POS_DELAY``, PX4's ``EKF2_GPS_DELAY``). Its covariance, per axis:

* ``"reported"``: the receiver's own accuracy, ``sigma_h = eph`` on each horizontal axis and
  ``sigma_v = epv`` (as PX4's EKF2 takes ``eph``/``epv``, ``EKF/gps_checks.cpp``), velocity
  ``sigma = speed accuracy``; each at least the floor of :class:`GnssNoise`;
* ``"dop"`` (or where the log reports no accuracy): ``sigma_h = HDOP * uere``,
  ``sigma_v = VDOP * uere`` (``VDOP = 1.5 HDOP`` where it is not logged), velocity
  ``velocity_std_mps``.

The summary names which was used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..logs.flightlog import FIX_3D, FlightLog, ImuSamples, LogError
from ..validation import ScenarioError, check_choice, check_positive, check_range

GNSS_NOISE_SOURCES = ("reported", "dop")


@dataclass(frozen=True)
class GnssNoise:
    """How a fix's covariance is made (module docstring).

    ``uere_m``: user-equivalent range error for the DOP model [m] (a single-frequency
    receiver's ~1.5-3 m; Kaplan and Hegarty, *Understanding GPS/GNSS*, 3rd ed., table 11.3
    gives a 1-sigma UERE of about 3 m for L1 C/A with broadcast ephemerides, 1.5 m here for a
    u-blox receiver with SBAS; ASSUMED). ``min_pos_std_m`` and ``min_vel_std_mps`` are
    floors on the reported figures (PX4's ``EKF2_GPS_P_NOISE`` = 0.5 m and
    ``EKF2_GPS_V_NOISE`` = 0.3 m/s are the minima it applies).
    """

    source: str = "reported"
    uere_m: float = 1.5
    velocity_std_mps: float = 0.3
    min_pos_std_m: float = 0.5
    min_vel_std_mps: float = 0.3

    def __post_init__(self):
        check_choice("gnss_noise", self.source, GNSS_NOISE_SOURCES)
        check_range("uere_m", self.uere_m, 0.01, 100.0)
        check_range("velocity_std_mps", self.velocity_std_mps, 0.001, 100.0)
        check_range("min_pos_std_m", self.min_pos_std_m, 0.0, 100.0)
        check_range("min_vel_std_mps", self.min_vel_std_mps, 0.0, 100.0)


@dataclass(frozen=True, eq=False)
class FilterInputs:
    """What a replay's filters read, on the grid ``time_s`` (the end of each period)."""

    t0_s: float  # start of the first period [s, log clock]
    dt_s: float
    time_s: np.ndarray  # (N,) end of each period
    f_body: np.ndarray  # (N, 3) mean specific force [m/s^2], FLU
    omega_body: np.ndarray  # (N, 3) mean rate [rad/s], FLU
    # fixes (M,), sorted by valid time, inside the grid
    fix_time_s: np.ndarray  # valid time [s]
    fix_period: np.ndarray  # int64: the period they fall in
    fix_offset: np.ndarray  # [s] from that period's start
    fix_pos: np.ndarray  # (M, 3)
    fix_pcov: np.ndarray  # (M, 3, 3)
    fix_vel: np.ndarray  # (M, 3), NaN where none
    fix_vcov: np.ndarray  # (M, 3, 3)
    fix_sats: np.ndarray  # (M,) int64
    fix_has_vel: np.ndarray  # (M,) bool
    fix_usable: np.ndarray  # (M,) bool: a 3D fix with finite values
    gnss_noise_used: str  # "reported" or "dop" (what the covariances came from)
    synthetic: bool  # fixes drawn from a reference track (no receiver in the log)


def imu_period_means(imu: ImuSamples, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean specific force and rate over each interval ``[edges[k], edges[k+1]]`` (N, 3):
    the exact integral of the piecewise-linear (``"sample"``) or piecewise-constant
    (``"mean"``) signal through the samples, divided by the interval. Before the first and
    after the last sample the signal is held."""
    t = np.asarray(imu.time_s, dtype=float)
    out = []
    for sig in (imu.accel_body_mps2, imu.gyro_body_radps):
        if imu.kind == "mean":
            # sample i is the mean over (t[i-1], t[i]]: a step function; the first sample
            # covers one median period before it
            d = np.diff(t, prepend=t[0] - float(np.median(np.diff(t))))
            tc = np.concatenate([[t[0] - d[0]], t])
            cum = np.concatenate([np.zeros((1, 3)), np.cumsum(sig * d[:, None], axis=0)])
            at = _integral_step(tc, cum, sig, edges)
        else:
            at = _integral_linear(t, sig, edges)
        out.append(np.diff(at, axis=0) / np.diff(edges)[:, None])
    return out[0], out[1]


def _integral_linear(t: np.ndarray, sig: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``int_{t_0}^{x} s`` of the piecewise-linear ``s`` through ``(t, sig)`` at each ``x``
    (held constant outside the samples): the trapezoids before ``x``'s interval plus the
    exact quadratic part within it."""
    dt = np.diff(t)
    cum = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (sig[1:] + sig[:-1]) * dt[:, None], axis=0)]
    )
    i = np.clip(np.searchsorted(t, x, side="right") - 1, 0, t.size - 2)
    h = np.clip(x - t[i], 0.0, dt[i])[:, None]
    slope = (sig[i + 1] - sig[i]) / dt[i][:, None]
    inside = cum[i] + sig[i] * h + 0.5 * slope * h * h
    before = (x - t[0])[:, None] * sig[0]
    after = cum[-1] + (x - t[-1])[:, None] * sig[-1]
    return np.where((x < t[0])[:, None], before, np.where((x > t[-1])[:, None], after, inside))


def _integral_step(tc: np.ndarray, cum: np.ndarray, sig: np.ndarray, x: np.ndarray):
    """The running integral of a step function (value ``sig[i]`` on ``(tc[i], tc[i+1]]``),
    exact at any ``x``: linear between the step edges; held outside."""
    at = np.stack([np.interp(x, tc, cum[:, j]) for j in range(3)], axis=1)
    at += np.where((x < tc[0])[:, None], (x - tc[0])[:, None] * sig[0], 0.0)
    at += np.where((x > tc[-1])[:, None], (x - tc[-1])[:, None] * sig[-1], 0.0)
    return at


def fix_covariances(log: FlightLog, noise: GnssNoise) -> tuple[np.ndarray, np.ndarray, str]:
    """Per-fix position and velocity covariances (M, 3, 3) [m^2, m^2/s^2] and what they came
    from (``"reported"`` or ``"dop"``)."""
    g = log.gnss
    m = g.time_s.size
    reported = noise.source == "reported" and bool(np.isfinite(g.eph_m).any())
    if reported:
        sh = np.where(np.isfinite(g.eph_m), g.eph_m, g.hdop * noise.uere_m)
        sv = np.where(np.isfinite(g.epv_m), g.epv_m, 1.5 * sh)
        ss = np.where(
            np.isfinite(g.speed_accuracy_mps), g.speed_accuracy_mps, noise.velocity_std_mps
        )
        used = "reported"
    else:
        vdop = np.where(np.isfinite(g.vdop), g.vdop, 1.5 * g.hdop)
        sh, sv = g.hdop * noise.uere_m, vdop * noise.uere_m
        ss = np.full(m, noise.velocity_std_mps)
        used = "dop"
    sh = np.maximum(sh, noise.min_pos_std_m)
    sv = np.maximum(sv, noise.min_pos_std_m)
    ss = np.maximum(ss, noise.min_vel_std_mps)
    pc = np.zeros((m, 3, 3))
    vc = np.zeros((m, 3, 3))
    for i, s in enumerate((sh, sh, sv)):
        pc[:, i, i] = s * s
    for i in range(3):
        vc[:, i, i] = ss * ss
    return pc, vc, used


def build_inputs(
    log: FlightLog,
    t0_s: float,
    t1_s: float,
    rate_hz: float,
    noise: GnssNoise,
    imu_index: int = 0,
) -> FilterInputs:
    """The filter inputs of ``log`` on the grid from ``t0_s`` to ``t1_s`` at ``rate_hz``."""
    check_positive("rate_hz", rate_hz)
    dt = 1.0 / rate_hz
    n = int(math.floor((t1_s - t0_s) / dt + 1e-9))
    if n < 2:
        raise LogError(f"log {log.path!r}: nothing to replay between {t0_s:g} and {t1_s:g} s")
    edges = t0_s + dt * np.arange(n + 1)
    f, w = imu_period_means(log.imu[imu_index], edges)
    g = log.gnss
    if g is None:
        raise ScenarioError("", f"log {log.path!r} has no GNSS fixes and no reference track")
    pc, vc, used = fix_covariances(log, noise)
    tv = g.time_s - log.gnss_delay_s
    inside = (tv > edges[0]) & (tv <= edges[-1])
    idx = np.flatnonzero(inside)
    tv = tv[idx]
    period = np.minimum(np.floor((tv - t0_s) / dt).astype(np.int64), n - 1)
    offset = tv - edges[period]
    pos = g.pos_world_m[idx]
    vel = g.vel_world_mps[idx]
    has_vel = np.isfinite(vel).all(axis=1)
    usable = (g.fix_type[idx] >= FIX_3D) & np.isfinite(pos).all(axis=1)
    return FilterInputs(
        t0_s=float(t0_s),
        dt_s=dt,
        time_s=edges[1:],
        f_body=np.ascontiguousarray(f),
        omega_body=np.ascontiguousarray(w),
        fix_time_s=tv,
        fix_period=np.ascontiguousarray(period),
        fix_offset=np.ascontiguousarray(offset),
        fix_pos=np.ascontiguousarray(pos),
        fix_pcov=np.ascontiguousarray(pc[idx]),
        fix_vel=np.ascontiguousarray(np.where(has_vel[:, None], vel, 0.0)),
        fix_vcov=np.ascontiguousarray(vc[idx]),
        fix_sats=np.nan_to_num(g.num_sats[idx], nan=0).astype(np.int64),
        fix_has_vel=has_vel,
        fix_usable=usable,
        gnss_noise_used=used,
        synthetic=bool(log.metadata.get("gnss_synthetic", False)),
    )
