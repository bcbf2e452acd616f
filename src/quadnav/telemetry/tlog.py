"""A run as a MAVLink telemetry log (``.tlog``), for the tools that open autopilot telemetry
(QGroundControl, Mission Planner, MAVExplorer, pymavlink's own scripts).

A ``.tlog`` is what a ground station records from a telemetry link: every MAVLink message
prefixed by the time it arrived, an unsigned 64-bit big-endian count of microseconds since
the Unix epoch. The messages here are MAVLink 2, from system 1, component 1 (the autopilot),
in the ``ardupilotmega`` dialect (which contains ``common``), packed with pymavlink
(``pip install 'quadnav[mavlink]'``).

What is written (``docs/ecosystem.md`` has the table), at ``rate_hz`` from the run's log:

* ``HEARTBEAT`` (1 Hz): a quadrotor, ``custom_mode`` = navigation mode index (0 GPS,
  1 accelerometer, 2 failsafe), armed once airborne, ``system_status`` CRITICAL after a
  terminal event;
* ``SYSTEM_TIME`` (1 Hz): the Unix time and time since boot;
* ``HOME_POSITION`` (1 Hz, with the heartbeat): *home*, the local frame's origin (latitude,
  longitude [1e-7 deg], altitude AMSL [mm]; local position 0), where a ground station puts
  its home marker and measures the distance from;
* ``GLOBAL_POSITION_INT``: the **navigation estimate** (what an autopilot reports), as
  latitude/longitude [1e-7 deg], altitude AMSL and above home [mm], NED velocity [cm/s],
  heading [cdeg];
* ``ATTITUDE``: the estimated attitude and rates, in MAVLink's north-east-down world and
  forward-right-down body axes [rad, rad/s];
* ``GPS_RAW_INT``: the receiver's status: fix type (3-D fix with at least four satellites,
  else no fix), ``satellites_visible``, ``eph`` = HDOP x 100 (65535 where the GNSS model has
  no geometry), ``epv`` = VDOP x 100: 65535, unknown (the log keeps no VDOP). The MAVLink 2
  extensions ``h_acc`` and ``v_acc`` [mm] carry the receiver's reported accuracies (the run's
  ``eph`` and ``epv`` [m], where it has them and there is a fix; 0, MAVLink's "unknown",
  otherwise); ``vel_acc`` is 0 (the log keeps no speed accuracy). quadnav's log does not keep
  the raw fix itself, so the position fields hold the navigation estimate while there is a
  fix and 0 without one;
* ``EKF_STATUS_REPORT``: flags from the navigation mode (see :func:`ekf_flags`), the
  estimator's variances (not ArduPilot's normalised test ratios): velocity = sum of the
  three velocity variances [m^2/s^2], horizontal position = var x + var y [m^2], vertical =
  var z [m^2], "compass" = yaw variance [rad^2]; NaN without a filter;
* ``STATUSTEXT``: every event of the run at its time (severity by kind);
* ``SIM_STATE`` (with ``truth=True``): the **true** state, as a simulator reports it, so a
  log tool can draw the estimate against the truth.

Timestamps are ``start_time + t``; the default start is fixed (:data:`DEFAULT_START_UNIX_S`)
so the same run always gives the same bytes.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from ..navigation.modes import MODE_ACCEL, MODE_FAILSAFE, MODE_GPS, MODE_NAMES
from .geodesy import (
    Home,
    as_home,
    enu_to_ned,
    euler_enu_flu_to_ned_frd,
    local_to_geodetic,
    quaternion_from_euler,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import SimulationResult

#: Default start of the log: 2026-01-01 00:00:00 UTC [s since the Unix epoch].
DEFAULT_START_UNIX_S = 1_767_225_600.0
#: Default telemetry rate [Hz] (a ground station's usual stream rate; ``None`` writes every
#: logged row).
DEFAULT_RATE_HZ = 10.0

#: Satellites for a 3-D fix in ``GPS_RAW_INT.fix_type``.
MIN_SATS_3D_FIX = 4

_UINT16_UNKNOWN = 65535
#: Largest ``GPS_RAW_INT.h_acc``/``v_acc`` written [mm] (uint32; 0 means unknown).
_UINT32_MAX = 2**32 - 1

#: STATUSTEXT severity per event kind (MAV_SEVERITY: 2 critical, 4 warning, 5 notice, 6 info).
_SEVERITY = {
    "crash": 2,
    "collision": 2,
    "diverged": 2,
    "loss_of_control": 2,
    "nonfinite_state": 2,
    "estimator_diverged": 2,
    "position_invalid": 2,
    "gnss_rejected": 4,
    "covariance_repaired": 4,
    "update_skipped": 4,
    "position_reset": 5,
    "position_valid": 5,
    "mode_switch": 5,
}


def _mavlink():
    try:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(
            "writing a .tlog needs pymavlink: pip install 'quadnav[mavlink]'"
        ) from err
    return mavlink


def ekf_flags(mode: int, glitching: bool = False) -> int:
    """``EKF_STATUS_REPORT.flags`` for a navigation mode.

    GPS mode: attitude, horizontal and vertical velocity, relative and absolute horizontal
    position, absolute vertical position, and their predictions. Accelerometer mode (dead
    reckoning): the same without the absolute horizontal position (no GNSS), which is how
    ArduPilot reports inertial dead reckoning. Failsafe (position declared invalid):
    attitude, vertical velocity and position only. ``glitching``: a fix was rejected by the
    filter's gate in this interval (``EKF_GPS_GLITCHING``).
    """
    m = _mavlink()
    att_vert = m.EKF_ATTITUDE | m.EKF_VELOCITY_VERT | m.EKF_POS_VERT_ABS
    if mode == MODE_GPS:
        flags = (
            att_vert
            | m.EKF_VELOCITY_HORIZ
            | m.EKF_POS_HORIZ_REL
            | m.EKF_POS_HORIZ_ABS
            | m.EKF_PRED_POS_HORIZ_REL
            | m.EKF_PRED_POS_HORIZ_ABS
        )
    elif mode == MODE_ACCEL:
        flags = att_vert | m.EKF_VELOCITY_HORIZ | m.EKF_POS_HORIZ_REL | m.EKF_PRED_POS_HORIZ_REL
    elif mode == MODE_FAILSAFE:
        flags = att_vert
    else:  # pragma: no cover - no other mode exists
        flags = 0
    if glitching:
        flags |= m.EKF_GPS_GLITCHING
    return int(flags)


def event_text(kind: str, value: float) -> str:
    """The STATUSTEXT of an event (at most 50 characters)."""
    if kind == "mode_switch":
        text = f"quadnav: mode -> {MODE_NAMES[int(value)]}"
    else:
        text = f"quadnav: {kind} ({value:.4g})"
    return text[:50]


def _deg_e7(deg: np.ndarray, limit_deg: float = 180.0) -> np.ndarray:
    # clipped: a diverged flight's position (1e300 m, inf, NaN) must still pack as an int32
    return _int_clip(np.asarray(deg) * 1e7, -limit_deg * 1e7, limit_deg * 1e7)


#: Largest float32, what MAVLink's float fields hold: a larger value (a diverged flight's
#: 1e300) cannot be packed (OverflowError) and is written as this, keeping its sign.
_F32_MAX = float(np.finfo(np.float32).max)


def _f(x) -> float:
    """``x`` as a MAVLink float field: NaN and infinities as they are, finite values within
    float32."""
    x = float(x)
    return x if not math.isfinite(x) else max(-_F32_MAX, min(_F32_MAX, x))


def _int_clip(x: np.ndarray, lo: int, hi: int) -> np.ndarray:
    x = np.nan_to_num(np.asarray(x, dtype=np.float64), nan=0.0)
    return np.clip(np.round(x), lo, hi).astype(np.int64)


def _rows(res: SimulationResult, rate_hz: float | None) -> np.ndarray:
    """Indices of the logged rows written, every ``log_rate / rate_hz``-th and the last."""
    n = res.time.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if rate_hz is None:
        stride = 1
    else:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        dt = float(np.median(np.diff(res.time))) if n > 1 else 1.0
        stride = max(1, int(round(1.0 / (rate_hz * dt))))
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def write_tlog(
    res: SimulationResult,
    path: str | Path,
    home=None,
    rate_hz: float | None = DEFAULT_RATE_HZ,
    start_time_s: float = DEFAULT_START_UNIX_S,
    truth: bool = True,
) -> Path:
    """Write ``res`` to ``path`` as a MAVLink 2 telemetry log; returns the path.

    Parameters
    ----------
    res : SimulationResult
        The run.
    path : str or Path
        Output file (conventionally ``*.tlog``).
    home : Home or (lat_deg, lon_deg[, alt_m]), optional
        Geodetic position of the local frame's origin (x east, y north, z up) [deg, deg, m
        AMSL]; default: the scenario's ``[gnss]`` location (``latitude_deg``,
        ``longitude_deg``, ``height_m``), where its satellite sky is computed.
    rate_hz : float or None
        Rate of the position, attitude, GPS and estimator messages [Hz]; ``None``: every
        logged row. HEARTBEAT and SYSTEM_TIME go at 1 Hz, STATUSTEXT at each event.
    start_time_s : float
        Unix time [s] of the run's t = 0, for the tlog's timestamps and SYSTEM_TIME.
    truth : bool
        Also write the true state as SIM_STATE.
    """
    mavlink = _mavlink()
    home = as_home(home, res.scenario)
    path = Path(path)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    idx = _rows(res, rate_hz)
    c = _columns(res, idx, home, truth)
    t, mode, airborne = c.t, c.mode, c.airborne

    events = sorted(res.events, key=lambda e: e.time_s)
    glitch_t = np.array([e.time_s for e in events if e.kind == "gnss_rejected"])
    terminal_t = math.inf if res.completed else res.events[-1].time_s if res.events else math.inf

    start_us = int(round(start_time_s * 1e6))
    out = bytearray()

    def put(t_s: float, msg) -> None:
        out.extend(struct.pack(">Q", start_us + int(round(t_s * 1e6))))
        out.extend(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256

    ie = 0
    next_beat = 0.0
    prev_t = -math.inf
    for r in range(len(idx)):
        ts = float(t[r])
        while ie < len(events) and events[ie].time_s <= ts:
            e = events[ie]
            text = event_text(e.kind, e.value).encode()
            put(e.time_s, mavlink.MAVLink_statustext_message(_SEVERITY.get(e.kind, 6), text))
            ie += 1
        boot_ms = int(round(ts * 1000.0))
        if ts >= next_beat:
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if airborne[r]:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            status = mavlink.MAV_STATE_CRITICAL if ts >= terminal_t else mavlink.MAV_STATE_ACTIVE
            put(ts, mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base,
                int(mode[r]), status, 3,
            ))  # fmt: skip
            put(ts, mavlink.MAVLink_system_time_message(start_us + int(round(ts * 1e6)), boot_ms))
            put(ts, _home_position(mavlink, home, ts))
            next_beat = math.floor(ts) + 1.0
        glitch = bool(np.any((glitch_t > prev_t) & (glitch_t <= ts)))
        _put_row(put, mavlink, c, r, ts, boot_ms, glitch, truth)
        prev_t = ts
    for e in events[ie:]:
        text = event_text(e.kind, e.value).encode()
        put(e.time_s, mavlink.MAVLink_statustext_message(_SEVERITY.get(e.kind, 6), text))
    path.write_bytes(bytes(out))
    return path


def _home_position(mavlink, home: Home, ts: float):
    """``HOME_POSITION``: ``home`` (the local frame's origin, where the run starts from) at
    local position 0, level, with no approach vector; ``time_usec`` since boot."""
    return mavlink.MAVLink_home_position_message(
        int(_deg_e7(home.lat_deg, 90.0)), int(_deg_e7(home.lon_deg)),
        int(_int_clip(home.alt_m * 1000.0, -(2**31), 2**31 - 1)),
        0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(round(ts * 1e6)),
    )  # fmt: skip


def _accuracy_mm(res: SimulationResult, name: str, idx: np.ndarray, fix: np.ndarray):
    """The run's reported accuracy ``name`` (``eph`` or ``epv`` [m]) at rows ``idx`` in mm for
    ``GPS_RAW_INT.h_acc``/``v_acc``: 0 (unknown) without the array, without a fix, or where
    it is not finite."""
    values = getattr(res, name, None)
    if values is None:
        return np.zeros(len(idx), dtype=np.int64)
    m = np.asarray(values, dtype=np.float64)[idx]
    ok = fix & np.isfinite(m)
    return np.where(ok, _int_clip(np.where(ok, m, 0.0) * 1000.0, 1, _UINT32_MAX), 0)


def _columns(res: SimulationResult, idx: np.ndarray, home, truth: bool) -> SimpleNamespace:
    """The logged rows ``idx`` of ``res`` converted to what the messages carry: geodetic
    position (1e-7 deg, mm), north-east-down velocity (cm/s), forward-right-down angles and
    rates, heading and course (cdeg), the receiver's fix, and the truth for SIM_STATE."""
    t = res.time[idx]
    est = res.estimate[idx]
    cov = res.covariance_diag[idx]
    mode = res.mode[idx].astype(np.int64)
    sats = res.satellites[idx].astype(np.int64)
    hdop = res.hdop[idx]

    lla = local_to_geodetic(est[:, 0:3], home)
    lat_e7, lon_e7 = _deg_e7(lla[:, 0], 90.0), _deg_e7(lla[:, 1])
    alt_mm = _int_clip(lla[:, 2] * 1000.0, -(2**31), 2**31 - 1)
    rel_mm = _int_clip(est[:, 2] * 1000.0, -(2**31), 2**31 - 1)
    v_ned = enu_to_ned(est[:, 6:9])
    v_cms = _int_clip(v_ned * 100.0, -32768, 32767)
    roll, pitch, yaw = euler_enu_flu_to_ned_frd(est[:, 3], est[:, 4], est[:, 5])
    rates = np.column_stack([est[:, 9], -est[:, 10], -est[:, 11]])
    hdg = _int_clip(np.degrees(np.mod(yaw, 2 * math.pi)) * 100.0, 0, 35999)
    ground = _int_clip(np.hypot(v_ned[:, 0], v_ned[:, 1]) * 100.0, 0, _UINT16_UNKNOWN - 1)
    cog = _int_clip(
        np.degrees(np.mod(np.arctan2(v_ned[:, 1], v_ned[:, 0]), 2 * math.pi)) * 100, 0, 35999
    )
    eph = np.where(
        np.isfinite(hdop), _int_clip(hdop * 100.0, 0, _UINT16_UNKNOWN - 1), _UINT16_UNKNOWN
    )
    fix = sats >= MIN_SATS_3D_FIX

    c = SimpleNamespace(
        t=t, cov=cov, mode=mode, sats=sats, lat_e7=lat_e7, lon_e7=lon_e7, alt_mm=alt_mm,
        rel_mm=rel_mm, v_cms=v_cms, roll=roll, pitch=pitch, yaw=yaw, rates=rates, hdg=hdg,
        ground=ground, cog=cog, eph=eph, fix=fix, h_acc=_accuracy_mm(res, "eph", idx, fix),
        v_acc=_accuracy_mm(res, "epv", idx, fix),
        airborne=np.maximum.accumulate(res.state[idx, 2] > 0.5) if len(idx) else idx,
    )  # fmt: skip
    if truth:
        tru = res.state[idx]
        c.t_lla = local_to_geodetic(tru[:, 0:3], home)
        c.t_rpy = euler_enu_flu_to_ned_frd(tru[:, 3], tru[:, 4], tru[:, 5])
        c.t_q = quaternion_from_euler(*c.t_rpy)
        c.t_vel = enu_to_ned(tru[:, 6:9])
        c.t_rates = np.column_stack([tru[:, 9], -tru[:, 10], -tru[:, 11]])
    return c


def _put_row(
    put, mavlink, c: SimpleNamespace, r: int, ts: float, boot_ms: int, glitch: bool, truth: bool
) -> None:
    """One logged row's position, attitude, GPS and estimator messages (and SIM_STATE)."""
    put(ts, mavlink.MAVLink_global_position_int_message(
        boot_ms, int(c.lat_e7[r]), int(c.lon_e7[r]), int(c.alt_mm[r]), int(c.rel_mm[r]),
        int(c.v_cms[r, 0]), int(c.v_cms[r, 1]), int(c.v_cms[r, 2]), int(c.hdg[r]),
    ))  # fmt: skip
    put(ts, mavlink.MAVLink_attitude_message(
        boot_ms, _f(c.roll[r]), _f(c.pitch[r]), _f(c.yaw[r]),
        _f(c.rates[r, 0]), _f(c.rates[r, 1]), _f(c.rates[r, 2]),
    ))  # fmt: skip
    f = bool(c.fix[r])
    put(ts, mavlink.MAVLink_gps_raw_int_message(
        int(round(ts * 1e6)), 3 if f else 1,
        int(c.lat_e7[r]) if f else 0, int(c.lon_e7[r]) if f else 0, int(c.alt_mm[r]) if f else 0,
        int(c.eph[r]), _UINT16_UNKNOWN,
        int(c.ground[r]) if f else _UINT16_UNKNOWN,
        int(c.cog[r]) if f else _UINT16_UNKNOWN, int(c.sats[r]),
        0, int(c.h_acc[r]), int(c.v_acc[r]), 0, 0, 0,
    ))  # fmt: skip
    put(ts, mavlink.MAVLink_ekf_status_report_message(
        ekf_flags(int(c.mode[r]), glitch),
        _f(c.cov[r, 6] + c.cov[r, 7] + c.cov[r, 8]), _f(c.cov[r, 0] + c.cov[r, 1]),
        _f(c.cov[r, 2]), _f(c.cov[r, 5]), 0.0,
    ))  # fmt: skip
    if truth:
        put(ts, mavlink.MAVLink_sim_state_message(
            *(_f(q) for q in c.t_q[r]), _f(c.t_rpy[0][r]), _f(c.t_rpy[1][r]),
            _f(c.t_rpy[2][r]), 0.0, 0.0, 0.0, *(_f(w) for w in c.t_rates[r]),
            _f(c.t_lla[r, 0]), _f(c.t_lla[r, 1]), _f(c.t_lla[r, 2]), 0.0, 0.0,
            *(_f(v) for v in c.t_vel[r]), int(_deg_e7(c.t_lla[r, 0], 90.0)),
            int(_deg_e7(c.t_lla[r, 1])),
        ))  # fmt: skip


__all__ = [
    "DEFAULT_RATE_HZ",
    "DEFAULT_START_UNIX_S",
    "Home",
    "ekf_flags",
    "event_text",
    "write_tlog",
]
