"""PX4 ULog (``.ulg``) in and out: real PX4 flights read into a :class:`~.flightlog.FlightLog`,
and simulated flights written with PX4's topic names and layouts.

The format is PX4's documented one (https://docs.px4.io/main/en/dev_log/ulog_file_format.html):
a 16-byte header (magic ``ULog`` 0x01 0x12 0x35, version, start time [us]), then messages of
``uint16 size, uint8 type, payload``, little endian: flag bits ``B``, formats ``F``, info
``I``, parameters ``P``, subscriptions ``A``, data ``D`` and log texts ``L``. Every data
message is one uORB topic sample whose first field is ``uint64 timestamp`` [us since boot].

Reading (:func:`read`, with pyulog, ``pip install "quadnav[logs]"``). Topics and fields, by the
PX4 message definitions (``msg/*.msg``), and how they land in quadnav's frames and units:

* IMU: ``sensor_combined`` -- ``gyro_rad[3]`` [rad/s] and ``accelerometer_m_s2[3]`` [m/s^2],
  FRD body, each the *mean* over its ``gyro_integral_dt`` / ``accelerometer_integral_dt``
  [us] ending at ``timestamp`` (``kind="mean"``); the accelerometer's samples with
  ``accelerometer_timestamp_relative`` = ``RELATIVE_TIMESTAMP_INVALID`` are NaN. Then every
  instance of ``vehicle_imu`` as its own stream (``delta_angle[3]`` [rad] over
  ``delta_angle_dt`` [us], ``delta_velocity[3]`` [m/s] over ``delta_velocity_dt``, stamped
  ``timestamp_sample``); without ``sensor_combined`` its instance 0 is the primary. FRD to
  FLU: ``(x, -y, -z)``.
* GNSS: ``vehicle_gps_position`` (the receiver PX4 selected or blended), else ``sensor_gps``,
  instance 0: ``latitude_deg``/``longitude_deg``/``altitude_msl_m`` (doubles, PX4 v1.15 on) or
  older ``lat``/``lon`` [1e-7 deg] and ``alt`` [mm AMSL]; ``fix_type``, ``satellites_used``,
  ``hdop``, ``vdop``, ``eph``/``epv`` [m] (the receiver's accuracies), ``vel_n_m_s``,
  ``vel_e_m_s``, ``vel_d_m_s`` (NaN where ``vel_ned_valid`` is false) and ``s_variance_m_s``.
  That last one is a **standard deviation** [m/s] despite its name: the definition says
  "GPS speed accuracy estimate, (metres/sec)", the u-blox driver fills it from the receiver's
  ``sAcc`` (a 1-sigma speed accuracy) and EKF2 squares it to get a variance; it becomes
  ``speed_accuracy_mps``. Positions are NaN where ``fix_type`` < 2.
* ``vehicle_air_data``: ``baro_alt_meter`` [m AMSL by the standard atmosphere and
  ``SENS_BARO_QNH``] minus the origin's altitude (so about the world z, off by the QNH error),
  ``baro_pressure_pa``. ``vehicle_magnetometer``: ``magnetometer_ga[3]`` [Gauss] FRD as
  FLU [uT] (1 G = 100 uT).
* ``vehicle_attitude`` (``q``: Hamilton, scalar first, FRD body to NED world) as
  ``attitude``; ``vehicle_local_position`` (``x, y, z``, ``vx, vy, vz`` NED [m, m/s] from the
  reference ``ref_lat``/``ref_lon`` [deg] and ``ref_alt`` [m AMSL], ``eph``/``epv``) with the
  attitude interpolated to its times as ``estimate``; PX4 SITL's ground truth
  (``vehicle_local_position_groundtruth`` with ``vehicle_attitude_groundtruth``) as
  ``reference``.
* The world frame's origin is the local position's reference where ``xy_global`` holds, else
  the first 3D fix; each local-position sample goes to geodetic through its own reference
  (:func:`~quadnav.telemetry.geodesy.local_to_geodetic`) and back into the world frame
  (:func:`~quadnav.telemetry.geodesy.geodetic_to_local`), so a reference reset mid-flight
  keeps the track in place. A sample without a valid reference (an EKF that never had GNSS)
  is taken as relative to the origin, and ``metadata["local_position"]`` says so.
* Timestamps [us since boot] become seconds with the primary IMU's first sample at 0
  (``time_origin_s``); samples whose time is zero or does not increase are dropped and counted.
  ``EKF2_GPS_DELAY`` [ms] is ``gnss_delay_s``. ``metadata``: firmware (``ver_sw_release``,
  ``ver_sw``, ``ver_sw_branch``), hardware (``ver_hw``), the parameters used, the message
  count of every topic, the ``estimator_*`` topics as counts and field names, logged texts.

A file that is not a ULog, that pyulog cannot parse, that was cut off inside a message, or
that has no IMU topic is refused with one :class:`~.flightlog.LogError` line (a cut-off file
can be read up to its last complete message with ``allow_truncated=True``).

Writing (:func:`write`, :meth:`quadnav.sim.results.SimulationResult.to_ulog`): see
:func:`write` for the topics, their sources and rates.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import __version__
from ..navigation.modes import MODE_ACCEL, MODE_FAILSAFE, MODE_GPS
from ..sim.results import TERMINAL_EVENTS
from ..telemetry.geodesy import (
    Home,
    as_home,
    geodetic_to_local,
    local_to_geodetic,
    quaternion_from_euler,
)
from ..telemetry.tlog import DEFAULT_START_UNIX_S, event_text
from .flightlog import (
    FIX_2D,
    FIX_3D,
    Barometer,
    FlightLog,
    GnssFixes,
    ImuSamples,
    LogError,
    Magnetometer,
    NavTrack,
    enu_to_ned,
    euler_enu_flu_to_ned_frd,
    find_gaps,
    frd_to_flu,
    nav_track,
    ned_to_enu,
    quat_frd_ned_to_euler_enu_flu,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import SimulationResult

__all__ = ["MAGIC", "imu_from_truth", "read", "require_pyulog", "sniff", "write"]

#: The first 7 bytes of every ULog file (then a version byte and the start time).
MAGIC = b"ULog\x01\x12\x35"
_INSTALL = 'pip install "quadnav[logs]"'
#: ``sensor_combined.RELATIVE_TIMESTAMP_INVALID``: the accelerometer part of a sample is invalid.
_RELATIVE_TIMESTAMP_INVALID = 2147483647
#: Message types of the definitions section, and those that open the data section.
_DEFINITION_TYPES = frozenset(b"BFIMPQ")
_DATA_START = frozenset(b"ALC")
#: Parameters kept in ``metadata["parameters"]`` where the log has them.
_PARAMS_KEPT = (
    "EKF2_GPS_DELAY",
    "EKF2_GPS_POS_X",
    "EKF2_GPS_POS_Y",
    "EKF2_GPS_POS_Z",
    "EKF2_IMU_POS_X",
    "EKF2_IMU_POS_Y",
    "EKF2_IMU_POS_Z",
    "EKF2_GPS_P_NOISE",
    "EKF2_GPS_V_NOISE",
    "SENS_BARO_QNH",
    "MAV_TYPE",
    "SYS_AUTOSTART",
)


def sniff(path: str | os.PathLike, head: bytes) -> bool:
    """Whether ``head`` (a file's first bytes) opens a ULog: the 7-byte magic."""
    return head[: len(MAGIC)] == MAGIC


def require_pyulog(what: str = "a PX4 ULog") -> Any:
    """pyulog's ``ULog`` class; :class:`LogError` (one line, how to install it) without it."""
    try:
        from pyulog import ULog
    except ImportError:
        raise LogError(f"{what} needs pyulog: {_INSTALL}") from None
    return ULog


# ================================================================================ reading
@dataclass
class _Scan:
    """The message walk of :func:`_scan`: where it ended and why."""

    end: int  # offset after the last complete message
    truncated: bool  # the last message runs past the end of the file
    in_definitions: bool  # the walk ended in the definitions section
    bad_type: int | None = None  # a message type the definitions section cannot hold


def _scan(data: bytes) -> _Scan:
    """Walk the message headers from the end of the file header.

    A file cut inside a message (a log copied while being written, a card pulled) ends past
    its last byte; pyulog stops there silently, so this is where the cut is seen. The
    definitions section (up to the first ``A``, ``L`` or ``C``) may hold only ``B F I M P Q``
    messages: anything else there is refused before pyulog sees it, whose definitions parser
    loops forever on such garbage near the end of a file (pyulog 1.3). In the data section the
    walk stops at the first impossible header (type or size 0: corruption, which pyulog
    reports and recovers from with the sync bytes)."""
    n, pos, defs = len(data), 16, True
    unpack = struct.Struct("<HB").unpack_from
    while pos + 3 <= n:
        size, mtype = unpack(data, pos)
        if defs and mtype in _DATA_START:
            defs = False
        if defs and mtype not in _DEFINITION_TYPES:
            return _Scan(pos, False, True, mtype)
        if mtype == 0 or size == 0:
            return _Scan(pos, False, defs)
        if pos + 3 + size > n:
            return _Scan(pos, True, defs)
        pos += 3 + size
    return _Scan(pos, pos != n, defs)


def _load(p: Path, allow_truncated: bool):
    """The parsed ULog (pyulog), or :class:`LogError` for every way it can fail."""
    ULog = require_pyulog(f"reading the PX4 ULog {str(p)!r}")
    try:
        data = p.read_bytes()
    except OSError as err:
        raise LogError(f"PX4 ULog {str(p)!r} cannot be read: {err.strerror or err}") from None
    if not data:
        raise LogError(f"PX4 ULog {str(p)!r} is empty")
    if not sniff(p, data[:8]):
        raise LogError(f"{str(p)!r} is not a PX4 ULog (its first bytes are not 'ULog' 01 12 35)")
    if len(data) < 16:
        raise LogError(f"PX4 ULog {str(p)!r} is cut off inside its 16-byte header")
    scan = _scan(data)
    if scan.bad_type is not None:
        raise LogError(
            f"PX4 ULog {str(p)!r} is corrupt: a message of type {scan.bad_type} at byte "
            f"{scan.end}, in its definitions section (formats, info, parameters)"
        )
    if scan.truncated and scan.in_definitions:
        raise LogError(
            f"PX4 ULog {str(p)!r} is cut off inside its definitions section (at byte "
            f"{scan.end} of {len(data)}): it holds no data"
        )
    sink = io.StringIO()  # pyulog prints its warnings ("file is most likely corrupt")
    try:
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            ulog = ULog(io.BytesIO(data), disable_str_exceptions=True)
    except Exception as err:  # pyulog raises whatever its parser hit on a corrupt file
        why = " ".join(str(err).split()) or type(err).__name__
        raise LogError(f"PX4 ULog {str(p)!r} cannot be parsed: {why}") from None
    if scan.truncated and not ulog.file_corruption and not allow_truncated:
        raise LogError(
            f"PX4 ULog {str(p)!r} is cut off: its last message, at byte {scan.end}, runs past "
            f"the end of the file ({len(data)} bytes); read(..., allow_truncated=True) reads "
            "it up to there"
        )
    return ulog, scan, len(data)


def _topics(ulog) -> dict[str, dict[int, Any]]:
    """pyulog's datasets by topic name and instance."""
    out: dict[str, dict[int, Any]] = {}
    for d in ulog.data_list:
        out.setdefault(d.name, {})[int(d.multi_id)] = d
    return out


def _col(d, name: str) -> np.ndarray:
    """One field of a dataset as float64; :class:`LogError` naming it when it is missing."""
    if name not in d.data:
        raise LogError(f"PX4 ULog topic {d.name} has no field {name!r} (an unknown layout)")
    return np.asarray(d.data[name], dtype=np.float64)


def _vec(d, name: str, n: int = 3) -> np.ndarray:
    return np.column_stack([_col(d, f"{name}[{i}]") for i in range(n)])


def _has(d, *names: str) -> bool:
    return all(n in d.data for n in names)


def _keep(t_us: np.ndarray, label: str, dropped: dict) -> np.ndarray:
    """Mask of samples with a non-zero time later than every sample before them."""
    t = t_us.astype(np.int64)
    prev = np.maximum.accumulate(np.concatenate([[-1], t[:-1]])) if t.size else t
    keep = (t > 0) & (t > prev)
    if t.size and not keep.all():
        dropped[label] = int((~keep).sum())
    return keep


def _times(d, field: str, t0_us: int, label: str, dropped: dict):
    """(mask of samples kept, their times [s] from ``t0_us``)."""
    t_us = np.asarray(d.data[field if field in d.data else "timestamp"], dtype=np.int64)
    keep = _keep(t_us, label, dropped)
    return keep, (t_us[keep] - t0_us) * 1e-6


def _combined(d, keep: np.ndarray, t: np.ndarray) -> ImuSamples:
    gyro = _vec(d, "gyro_rad")[keep]
    acc = _vec(d, "accelerometer_m_s2")[keep]
    if "accelerometer_timestamp_relative" in d.data:
        rel = _col(d, "accelerometer_timestamp_relative")[keep]
        acc[rel == _RELATIVE_TIMESTAMP_INVALID] = np.nan
    return ImuSamples(t, frd_to_flu(acc), frd_to_flu(gyro), "sensor_combined", "mean")


def _vehicle_imu(d, keep: np.ndarray, t: np.ndarray, name: str) -> ImuSamples:
    dt_a = _col(d, "delta_angle_dt")[keep] * 1e-6
    dt_v = _col(d, "delta_velocity_dt")[keep] * 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        gyro = _vec(d, "delta_angle")[keep] / np.where(dt_a > 0, dt_a, np.nan)[:, None]
        acc = _vec(d, "delta_velocity")[keep] / np.where(dt_v > 0, dt_v, np.nan)[:, None]
    return ImuSamples(t, frd_to_flu(acc), frd_to_flu(gyro), name, "mean")


def _read_imus(topics: dict, p: Path, dropped: dict) -> tuple[tuple[ImuSamples, ...], int]:
    """Every IMU stream (primary first) and the primary's first timestamp [us]."""
    sources = []  # (dataset, time field, name)
    if 0 in topics.get("sensor_combined", {}):
        sources.append((topics["sensor_combined"][0], "timestamp", "sensor_combined"))
    for inst, d in sorted(topics.get("vehicle_imu", {}).items()):
        sources.append((d, "timestamp_sample", f"vehicle_imu.{inst}"))
    sources = [s for s in sources if np.any(_keep(np.asarray(s[0].data["timestamp"]), "", {}))]
    if not sources:
        names = sorted({f"{d.name}" for inst in topics.values() for d in inst.values()})
        have = ", ".join(names[:10]) + (f" and {len(names) - 10} more" if len(names) > 10 else "")
        raise LogError(
            f"PX4 ULog {str(p)!r} has no IMU topic (sensor_combined or vehicle_imu) with data; "
            f"its topics: {have or 'none'}"
        )
    d0, f0, _ = sources[0]
    t_us = np.asarray(d0.data[f0 if f0 in d0.data else "timestamp"], dtype=np.int64)
    t0_us = int(t_us[_keep(t_us, "", {})][0])
    imus = []
    for d, field, name in sources:
        keep, t = _times(d, field, t0_us, name, dropped)
        if name == "sensor_combined":
            imus.append(_combined(d, keep, t))
        else:
            imus.append(_vehicle_imu(d, keep, t, name))
    return tuple(imus), t0_us


def _gnss_lla(d) -> np.ndarray:
    if _has(d, "latitude_deg", "longitude_deg"):
        alt = _col(d, "altitude_msl_m")
        return np.column_stack([_col(d, "latitude_deg"), _col(d, "longitude_deg"), alt])
    return np.column_stack([_col(d, "lat") * 1e-7, _col(d, "lon") * 1e-7, _col(d, "alt") * 1e-3])


def _optional(d, name: str, n: int) -> np.ndarray:
    return _col(d, name) if name in d.data else np.full(n, np.nan)


def _read_gnss_raw(topics: dict, t0_us: int, dropped: dict) -> dict | None:
    """The receiver's fixes in geodetic form (the world frame needs the origin first)."""
    name = next((n for n in ("vehicle_gps_position", "sensor_gps") if 0 in topics.get(n, {})), None)
    if name is None:
        return None
    d = topics[name][0]
    keep, t = _times(d, "timestamp", t0_us, name, dropped)
    n = int(keep.sum())
    fix = _col(d, "fix_type")[keep]
    lla = _gnss_lla(d)[keep]
    lla[fix < FIX_2D] = np.nan
    vel_ned = np.column_stack([_col(d, f"vel_{a}_m_s") for a in "ned"])[keep]
    if "vel_ned_valid" in d.data:
        vel_ned[_col(d, "vel_ned_valid")[keep] == 0] = np.nan
    vel_ned[fix < FIX_2D] = np.nan
    return dict(
        name=name,
        time_s=t,
        lla=lla,
        vel_world_mps=ned_to_enu(vel_ned),
        fix_type=fix,
        num_sats=_optional(d, "satellites_used", keep.size)[keep],
        hdop=_optional(d, "hdop", keep.size)[keep],
        vdop=_optional(d, "vdop", keep.size)[keep],
        eph_m=_optional(d, "eph", keep.size)[keep],
        epv_m=_optional(d, "epv", keep.size)[keep],
        # s_variance_m_s: a 1-sigma speed accuracy [m/s] (module docstring)
        speed_accuracy_mps=_optional(d, "s_variance_m_s", keep.size)[keep],
        n=n,
    )


def _local_reference(d) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) reference (lat, lon, alt) of each local-position sample and where it is valid."""
    ref = np.column_stack([_col(d, "ref_lat"), _col(d, "ref_lon"), _col(d, "ref_alt")])
    valid = (_col(d, "xy_global") > 0) & np.isfinite(ref[:, :2]).all(axis=1)
    if "ref_timestamp" in d.data:
        valid &= _col(d, "ref_timestamp") > 0
    if "z_global" in d.data:
        ref[_col(d, "z_global") == 0, 2] = np.nan
    return ref, valid


def _origin(topics: dict, gnss: dict | None, meta: dict) -> tuple[float, float, float] | None:
    """The world frame's origin: the local position's first valid reference, else the first
    3D fix (module docstring)."""
    first_fix = None
    if gnss is not None:
        ok = (gnss["fix_type"] >= FIX_3D) & np.isfinite(gnss["lla"]).all(axis=1)
        if ok.any():
            first_fix = tuple(float(v) for v in gnss["lla"][np.argmax(ok)])
    lp = topics.get("vehicle_local_position", {}).get(0)
    if lp is not None and _has(lp, "ref_lat", "ref_lon", "ref_alt", "xy_global"):
        ref, valid = _local_reference(lp)
        if valid.any():
            lat, lon, alt = (float(v) for v in ref[np.argmax(valid)])
            if not math.isfinite(alt):  # no valid z reference: the first fix's altitude
                alt = first_fix[2] if first_fix is not None else 0.0
            meta["origin"] = "vehicle_local_position reference (ref_lat, ref_lon, ref_alt)"
            return (lat, lon, alt)
    if first_fix is not None:
        meta["origin"] = f"first 3D fix of {gnss['name']}"
        return first_fix
    meta["origin"] = None
    return None


def _gnss_fixes(raw: dict | None, origin) -> GnssFixes | None:
    if raw is None:
        return None
    if origin is None or raw["n"] == 0:
        pos = np.full((raw["n"], 3), np.nan)
    else:
        with np.errstate(invalid="ignore"):
            pos = geodetic_to_local(raw["lla"], Home(*origin))
    fields = {k: v for k, v in raw.items() if k not in ("name", "n")}
    return GnssFixes(pos_world_m=pos, name=raw["name"], **fields)


def _interp_quat(t_q: np.ndarray, q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Unit quaternions at times ``t``: componentwise linear between the neighbouring samples
    (made sign-continuous first: q and -q are one rotation), renormalised; NaN outside."""
    q = np.array(q, dtype=float)
    if len(q) > 1:
        flip = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
        q[1:] *= np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)[:, None]
    out = np.column_stack([np.interp(t, t_q, q[:, j], left=np.nan, right=np.nan) for j in range(4)])
    with np.errstate(invalid="ignore", divide="ignore"):
        return out / np.linalg.norm(out, axis=1, keepdims=True)


def _attitude(topics: dict, name: str, t0_us: int, dropped: dict):
    """(times [s], unit quaternions FRD to NED) of an attitude topic, or None."""
    d = topics.get(name, {}).get(0)
    if d is None:
        return None
    keep, t = _times(d, "timestamp", t0_us, name, dropped)
    q = _vec(d, "q", 4)[keep]
    with np.errstate(invalid="ignore", divide="ignore"):
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return t, q


def _local_track(topics, name, att, origin, t0_us, dropped, meta) -> NavTrack | None:
    """A ``vehicle_local_position``-layout topic with an attitude as a track in the world."""
    d = topics.get(name, {}).get(0)
    if d is None:
        return None
    keep, t = _times(d, "timestamp", t0_us, name, dropped)
    ned = np.column_stack([_col(d, a) for a in "xyz"])[keep]
    vel = ned_to_enu(np.column_stack([_col(d, f"v{a}") for a in "xyz"])[keep])
    ref, valid = _local_reference(d) if _has(d, "ref_lat", "ref_lon", "ref_alt", "xy_global") else (
        np.full((keep.size, 3), np.nan), np.zeros(keep.size, dtype=bool))  # fmt: skip
    ref, valid = ref[keep], valid[keep]
    pos = ned_to_enu(ned)
    if origin is not None:
        home0 = Home(*origin)
        ref[np.isnan(ref[:, 2]), 2] = origin[2]
        for r in np.unique(ref[valid], axis=0):  # one conversion per reference the EKF used
            rows = valid & (ref == r).all(axis=1)
            with np.errstate(invalid="ignore"):
                lla = local_to_geodetic(pos[rows], Home(*(float(v) for v in r)))
                pos[rows] = geodetic_to_local(lla, home0)
    if att is not None and len(att[0]):
        euler = np.column_stack(quat_frd_ned_to_euler_enu_flu(_interp_quat(*att, t)))
    elif "heading" in d.data:  # no attitude topic: the yaw of the local frame only
        euler = np.full((t.size, 3), np.nan)
        euler[:, 2] = quat_frd_ned_to_euler_enu_flu(
            np.column_stack([np.cos(_col(d, "heading")[keep] / 2), np.zeros((t.size, 2)),
                             np.sin(_col(d, "heading")[keep] / 2)]))[2]  # fmt: skip
    else:
        euler = None
    std = None
    if _has(d, "eph", "epv"):  # eph = sqrt(var_n + var_e): per axis eph / sqrt(2)
        h = _col(d, "eph")[keep] / math.sqrt(2.0)
        std = np.column_stack([h, h, _col(d, "epv")[keep]])
    xy_valid = _optional(d, "xy_valid", keep.size)[keep] > 0
    meta.setdefault("local_position", {})[name] = {
        "samples": int(t.size),
        "reference_valid_fraction": round(float(valid.mean()), 4) if t.size else 0.0,
        "xy_valid_fraction": round(float(xy_valid.mean()), 4) if t.size else 0.0,
        "without_reference": "taken as relative to the origin" if not valid.all() else None,
    }
    return nav_track(t, pos, vel, euler, std, name=name)


def _read_baro_mag(topics, t0_us, origin, dropped, meta):
    baro = mag = None
    d = topics.get("vehicle_air_data", {}).get(0)
    if d is not None:
        keep, t = _times(d, "timestamp_sample", t0_us, "vehicle_air_data", dropped)
        ref = origin[2] if origin is not None else 0.0
        meta["baro_alt_reference"] = (
            "baro_alt_meter minus the origin's altitude" if origin is not None
            else "baro_alt_meter as logged (AMSL)"
        )  # fmt: skip
        baro = Barometer(
            t, _col(d, "baro_alt_meter")[keep] - ref, _optional(d, "baro_pressure_pa",
                                                                 keep.size)[keep],
            "vehicle_air_data",
        )  # fmt: skip
    d = topics.get("vehicle_magnetometer", {}).get(0)
    if d is not None:
        keep, t = _times(d, "timestamp_sample", t0_us, "vehicle_magnetometer", dropped)
        mag = Magnetometer(t, frd_to_flu(_vec(d, "magnetometer_ga")[keep]) * 100.0,
                           "vehicle_magnetometer")  # fmt: skip
    return baro, mag


def _field_names(d) -> list[str]:
    """A dataset's field names with arrays folded: ``states[24]`` for ``states[0..23]``."""
    out: dict[str, int] = {}
    for f in d.field_data:
        base, _, idx = f.field_name.partition("[")
        out[base] = max(out.get(base, 0), int(idx.rstrip("]")) + 1 if idx else 0)
    return [f"{k}[{v}]" if v else k for k, v in out.items()]


def _firmware(ulog) -> str | None:
    """``ver_sw_release`` (0xMMmmpptt: major, minor, patch, type) as ``v1.11.2`` with its type
    (development below 64, alpha, beta, rc, release at 255), else ``ver_sw`` (a git hash)."""
    v = ulog.get_version_info()
    if v is None:
        return ulog.msg_info_dict.get("ver_sw")
    kind = next(k for lim, k in ((255, ""), (192, " rc"), (128, " beta"), (64, " alpha"),
                                 (0, " dev")) if v[3] >= lim)  # fmt: skip
    return f"v{v[0]}.{v[1]}.{v[2]}{kind}"


def _metadata(ulog, topics: dict, scan: _Scan, size: int, meta: dict) -> dict:
    info = ulog.msg_info_dict
    params = ulog.initial_parameters
    counts = {
        (name if len(inst) == 1 and 0 in inst else f"{name}.{i}"): int(d.data["timestamp"].size)
        for name, inst in sorted(topics.items())
        for i, d in sorted(inst.items())
    }
    estimator = {}
    for name, inst in sorted(topics.items()):
        if name.startswith("estimator_") and 0 in inst:
            entry: dict[str, Any] = {"messages": int(inst[0].data["timestamp"].size)}
            if name in ("estimator_status", "estimator_innovations"):
                entry["fields"] = _field_names(inst[0])
            if name == "estimator_status" and "control_mode_flags" in inst[0].data:
                flags = np.asarray(inst[0].data["control_mode_flags"], dtype=np.uint64)
                entry["gnss_position_fused_messages"] = int(((flags >> 2) & 1).sum())
            estimator[name] = entry
    texts = [m.message[:200] for m in ulog.logged_messages]
    meta.update(
        firmware=_firmware(ulog),
        ver_sw=info.get("ver_sw"),
        ver_sw_branch=info.get("ver_sw_branch"),
        hardware=info.get("ver_hw"),
        sys_name=info.get("sys_name"),
        ver_data_format=info.get("ver_data_format"),
        ulog_version=int(ulog._file_version),
        parameters={k: params[k] for k in _PARAMS_KEPT if k in params},
        parameter_changes=len(ulog.changed_parameters),
        message_counts=counts,
        estimator=estimator,
        logged_messages=texts[:50],
        logged_messages_total=len(texts),
        dropouts=len(ulog.dropouts),
        dropout_ms=int(sum(d.duration for d in ulog.dropouts)),
        file_corruption=bool(ulog.file_corruption),
        truncated=bool(scan.truncated),
        trailing_bytes=int(size - scan.end) if scan.truncated else 0,
    )
    meta.update({k: info[k] for k in info if k.startswith("quadnav_")})
    return meta


def read(path: str | os.PathLike, allow_truncated: bool = False) -> FlightLog:
    """Read a PX4 ULog into a :class:`FlightLog` (see the module docstring for what is read
    and how it is converted).

    Parameters
    ----------
    path : path
        The ``.ulg`` file.
    allow_truncated : bool
        Read a file cut inside a message up to its last complete message (flagged
        ``metadata["truncated"]``) instead of refusing it.

    Raises
    ------
    LogError
        pyulog missing; an empty file, not a ULog, one pyulog cannot parse, one cut off inside
        a message, or one with no IMU topic (the error names the topics it has).
    """
    p = Path(path)
    ulog, scan, size = _load(p, allow_truncated)
    try:
        return _convert(ulog, scan, size, p)
    except LogError:
        raise
    except (KeyError, IndexError, ValueError, TypeError) as err:  # a layout this does not know
        why = " ".join(str(err).split()) or type(err).__name__
        raise LogError(f"PX4 ULog {str(p)!r} has data quadnav cannot use: {why}") from None


def _convert(ulog, scan: _Scan, size: int, p: Path) -> FlightLog:
    topics = _topics(ulog)
    dropped: dict[str, int] = {}
    meta: dict[str, Any] = {}
    imus, t0_us = _read_imus(topics, p, dropped)
    raw = _read_gnss_raw(topics, t0_us, dropped)
    origin = _origin(topics, raw, meta)
    gnss = _gnss_fixes(raw, origin)
    baro, mag = _read_baro_mag(topics, t0_us, origin, dropped, meta)
    att = _attitude(topics, "vehicle_attitude", t0_us, dropped)
    attitude = None
    if att is not None:
        euler = np.column_stack(quat_frd_ned_to_euler_enu_flu(att[1]))
        attitude = nav_track(att[0], euler=euler, name="vehicle_attitude")
    estimate = _local_track(topics, "vehicle_local_position", att, origin, t0_us, dropped, meta)
    gt_att = _attitude(topics, "vehicle_attitude_groundtruth", t0_us, dropped)
    reference = _local_track(
        topics, "vehicle_local_position_groundtruth", gt_att, origin, t0_us, dropped, meta
    )
    delay_ms = ulog.initial_parameters.get("EKF2_GPS_DELAY")
    meta["dropped_non_increasing"] = dropped
    return FlightLog(
        path=str(p),
        format="px4-ulog",
        imu=imus,
        gnss=gnss,
        baro=baro,
        mag=mag,
        attitude=attitude,
        estimate=estimate,
        reference=reference,
        origin=origin,
        time_origin_s=t0_us * 1e-6,
        gnss_delay_s=float(delay_ms) * 1e-3 if delay_ms is not None else 0.0,
        gaps=find_gaps(imus[0].time_s),
        metadata=_metadata(ulog, topics, scan, size, meta),
    )


# ================================================================================ writing
#: Boot time [us] of the run's t = 0: timestamp 0 means "unset" to PX4's tools (pyulog's
#: ``list_value_changes`` skips it), so the run starts 1 s after a notional boot.
BOOT_AT_START_US = 1_000_000
#: Rate [Hz] of the slow topics (global positions, estimator status), as PX4's default
#: logger profile logs them at a few Hz.
SLOW_RATE_HZ = 10.0
#: ``vehicle_status`` is written at this rate [Hz] and at every change of its flight mode.
STATUS_RATE_HZ = 1.0
#: ``vehicle_status.nav_state`` values (PX4 ``NAVIGATION_STATE_*``): the reference path is
#: flown as an autonomous mission; with the position declared invalid PX4 descends.
NAV_STATE_AUTO_MISSION, NAV_STATE_DESCEND = 3, 12

#: ULog field types: numpy dtype and size [bytes].
_NP = {
    "uint64_t": "<u8", "int64_t": "<i8", "double": "<f8", "float": "<f4", "uint32_t": "<u4",
    "int32_t": "<i4", "uint16_t": "<u2", "int16_t": "<i2", "uint8_t": "u1", "int8_t": "i1",
    "bool": "u1", "char": "S1",
}  # fmt: skip

# The topics written, with their fields in the order of PX4's message definitions (msg/*.msg,
# as of PX4 v1.15/v1.16); _layout() orders them as PX4's message generator does.
_SENSOR_COMBINED = """uint64_t timestamp; float[3] gyro_rad; uint32_t gyro_integral_dt;
int32_t accelerometer_timestamp_relative; float[3] accelerometer_m_s2;
uint32_t accelerometer_integral_dt; uint8_t accelerometer_clipping; uint8_t gyro_clipping;
uint8_t accel_calibration_count; uint8_t gyro_calibration_count"""
_VEHICLE_ATTITUDE = """uint64_t timestamp; uint64_t timestamp_sample; float[4] q;
float[4] delta_q_reset; uint8_t quat_reset_counter"""
_VEHICLE_ANGULAR_VELOCITY = """uint64_t timestamp; uint64_t timestamp_sample; float[3] xyz;
float[3] xyz_derivative"""
_VEHICLE_LOCAL_POSITION = """uint64_t timestamp; uint64_t timestamp_sample; bool xy_valid;
bool z_valid; bool v_xy_valid; bool v_z_valid; float x; float y; float z; float[2] delta_xy;
uint8_t xy_reset_counter; float delta_z; uint8_t z_reset_counter; float vx; float vy; float vz;
float z_deriv; float[2] delta_vxy; uint8_t vxy_reset_counter; float delta_vz;
uint8_t vz_reset_counter; float ax; float ay; float az; float heading; float heading_var;
float unaided_heading; float delta_heading; uint8_t heading_reset_counter;
bool heading_good_for_control; float tilt_var; bool xy_global; bool z_global;
uint64_t ref_timestamp; double ref_lat; double ref_lon; float ref_alt; bool dist_bottom_valid;
float dist_bottom; float dist_bottom_var; float delta_dist_bottom;
uint8_t dist_bottom_reset_counter; uint8_t dist_bottom_sensor_bitfield; float eph; float epv;
float evh; float evv; bool dead_reckoning; float vxy_max; float vz_max; float hagl_min;
float hagl_max_z; float hagl_max_xy"""
_VEHICLE_GLOBAL_POSITION = """uint64_t timestamp; uint64_t timestamp_sample; double lat;
double lon; float alt; float alt_ellipsoid; bool lat_lon_valid; bool alt_valid; float delta_alt;
float delta_terrain; uint8_t lat_lon_reset_counter; uint8_t alt_reset_counter;
uint8_t terrain_reset_counter; float eph; float epv; float terrain_alt; bool terrain_alt_valid;
bool dead_reckoning"""
_SENSOR_GPS = """uint64_t timestamp; uint64_t timestamp_sample; uint32_t device_id;
double latitude_deg; double longitude_deg; double altitude_msl_m; double altitude_ellipsoid_m;
float s_variance_m_s; float c_variance_rad; uint8_t fix_type; float eph; float epv; float hdop;
float vdop; int32_t noise_per_ms; uint16_t automatic_gain_control; uint8_t jamming_state;
int32_t jamming_indicator; uint8_t spoofing_state; uint8_t authentication_state; float vel_m_s;
float vel_n_m_s; float vel_e_m_s; float vel_d_m_s; float cog_rad; bool vel_ned_valid;
int32_t timestamp_time_relative; uint64_t time_utc_usec; uint8_t satellites_used;
uint32_t system_error; float heading; float heading_offset; float heading_accuracy;
float rtcm_injection_rate; uint8_t selected_rtcm_instance; bool rtcm_crc_failed;
uint8_t rtcm_msg_used; float antenna_offset_x; float antenna_offset_y; float antenna_offset_z"""
_ACTUATOR_OUTPUTS = "uint64_t timestamp; uint32_t noutputs; float[16] output"
_VEHICLE_STATUS = """uint64_t timestamp; uint64_t armed_time; uint64_t takeoff_time;
uint8_t arming_state; uint8_t latest_arming_reason; uint8_t latest_disarming_reason;
uint64_t nav_state_timestamp; uint8_t nav_state_user_intention; uint8_t nav_state;
uint8_t executor_in_charge; uint32_t valid_nav_states_mask; uint32_t can_set_nav_states_mask;
uint16_t failure_detector_status; uint8_t hil_state; uint8_t vehicle_type; bool failsafe;
bool failsafe_and_user_took_over; uint8_t failsafe_defer_state; bool gcs_connection_lost;
uint8_t gcs_connection_lost_counter; bool high_latency_data_link_lost; bool is_vtol;
bool is_vtol_tailsitter; bool in_transition_mode; bool in_transition_to_fw;
uint8_t system_type; uint8_t system_id; uint8_t component_id; bool safety_button_available;
bool safety_off; bool power_input_valid; bool usb_connected; bool open_drone_id_system_present;
bool open_drone_id_system_healthy; bool parachute_system_present; bool parachute_system_healthy;
bool avoidance_system_required; bool avoidance_system_valid; bool rc_calibration_in_progress;
bool calibration_enabled; bool pre_flight_checks_pass"""
_VEHICLE_LOCAL_POSITION_SETPOINT = """uint64_t timestamp; float x; float y; float z; float yaw;
float yawspeed; float vx; float vy; float vz; float[3] acceleration; float[3] jerk;
float[3] thrust"""
_VEHICLE_ATTITUDE_SETPOINT = """uint64_t timestamp; float yaw_sp_move_rate; float[4] q_d;
float[3] thrust_body; bool reset_integral; bool fw_control_yaw_wheel"""
_ESTIMATOR_STATUS = """uint64_t timestamp; uint64_t timestamp_sample;
float[3] output_tracking_error; uint16_t gps_check_fail_flags; uint64_t control_mode_flags;
uint32_t filter_fault_flags; float pos_horiz_accuracy; float pos_vert_accuracy;
float hdg_test_ratio; float vel_test_ratio; float pos_test_ratio; float hgt_test_ratio;
float tas_test_ratio; float hagl_test_ratio; float beta_test_ratio;
uint16_t solution_status_flags; uint8_t reset_count_vel_ne; uint8_t reset_count_vel_d;
uint8_t reset_count_pos_ne; uint8_t reset_count_pod_d; uint8_t reset_count_quat;
float time_slip; bool pre_flt_fail_innov_heading; bool pre_flt_fail_innov_height;
bool pre_flt_fail_innov_pos_horiz; bool pre_flt_fail_innov_vel_horiz;
bool pre_flt_fail_innov_vel_vert; bool pre_flt_fail_mag_field_disturbed;
uint32_t accel_device_id; uint32_t gyro_device_id; uint32_t baro_device_id;
uint32_t mag_device_id; uint8_t health_flags; uint8_t timeout_flags;
float mag_inclination_deg; float mag_inclination_ref_deg; float mag_strength_gs;
float mag_strength_ref_gs"""

#: Topic name -> layout, in the order the topics are subscribed (and, at equal times, written).
LAYOUTS = {
    "sensor_combined": _SENSOR_COMBINED,
    "vehicle_attitude": _VEHICLE_ATTITUDE,
    "vehicle_angular_velocity": _VEHICLE_ANGULAR_VELOCITY,
    "vehicle_local_position": _VEHICLE_LOCAL_POSITION,
    "vehicle_global_position": _VEHICLE_GLOBAL_POSITION,
    "vehicle_gps_position": _SENSOR_GPS,
    "actuator_outputs": _ACTUATOR_OUTPUTS,
    "vehicle_status": _VEHICLE_STATUS,
    "vehicle_local_position_setpoint": _VEHICLE_LOCAL_POSITION_SETPOINT,
    "vehicle_attitude_setpoint": _VEHICLE_ATTITUDE_SETPOINT,
    "estimator_status": _ESTIMATOR_STATUS,
    "vehicle_attitude_groundtruth": _VEHICLE_ATTITUDE,
    "vehicle_local_position_groundtruth": _VEHICLE_LOCAL_POSITION,
    "vehicle_global_position_groundtruth": _VEHICLE_GLOBAL_POSITION,
    "vehicle_angular_velocity_groundtruth": _VEHICLE_ANGULAR_VELOCITY,
}


def _layout(spec: str) -> list[tuple[str, int, str]]:
    """(type, array length or 0, name) of each field, ordered as PX4's uORB generator lays out
    a message (and so logs it): stable-sorted by the size of the field's base type, largest
    first, which leaves no gaps inside the struct."""
    fields = []
    for item in spec.replace("\n", " ").split(";"):
        if not item.strip():
            continue
        typ, name = item.split()
        base, _, count = typ.partition("[")
        fields.append((base, int(count.rstrip("]")) if count else 0, name))
    return sorted(fields, key=lambda f: -np.dtype(_NP[f[0]]).itemsize)


def _format_message(name: str, fields: list[tuple[str, int, str]]) -> bytes:
    """The ``F`` message of a topic, with PX4's trailing ``_padding0`` to a multiple of 8
    bytes (declared, never logged: PX4 drops a message's trailing padding from its data)."""
    size = sum(np.dtype(_NP[t]).itemsize * max(c, 1) for t, c, _ in fields)
    text = name + ":" + "".join(f"{t}[{c}] {n};" if c else f"{t} {n};" for t, c, n in fields)
    if size % 8:
        text += f"uint8_t[{8 - size % 8}] _padding0;"
    return _msg(b"F", text.encode())


def _msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _info(key: str, value) -> bytes:
    """An ``I`` message: a string (``char[n]``), an int32 or a uint32 value."""
    if isinstance(value, str):
        raw = value.encode()
        head = f"char[{len(raw)}] {key}".encode()
    else:
        typ, code = value
        raw = struct.pack("<" + {"int32_t": "i", "uint32_t": "I", "float": "f"}[typ], code)
        head = f"{typ} {key}".encode()
    return _msg(b"I", bytes([len(head)]) + head + raw)


def _param(name: str, value: int | float) -> bytes:
    typ, code = ("int32_t", "i") if isinstance(value, int) else ("float", "f")
    head = f"{typ} {name}".encode()
    return _msg(b"P", bytes([len(head)]) + head + struct.pack("<" + code, value))


def _pack(name: str, msg_id: int, ts_us: np.ndarray, values: dict[str, Any]) -> np.ndarray:
    """The ``D`` messages of one topic as a packed record array: header, message id, then the
    fields of :data:`LAYOUTS` (float fields not given are NaN, the rest 0; a name not in the
    layout is a bug and raises)."""
    fields = _layout(LAYOUTS[name])
    dtype = np.dtype(
        [("_size", "<u2"), ("_type", "u1"), ("_msg_id", "<u2")]
        + [(n, _NP[t], (c,)) if c else (n, _NP[t]) for t, c, n in fields]
    )
    rec = np.zeros(ts_us.size, dtype=dtype)
    rec["_size"], rec["_type"], rec["_msg_id"] = dtype.itemsize - 3, ord("D"), msg_id
    for t, _, n in fields:
        if t in ("float", "double"):
            rec[n] = np.nan
    unknown = set(values) - set(dtype.names)
    if unknown:
        raise KeyError(f"{name} has no field(s) {sorted(unknown)}")
    rec["timestamp"] = ts_us
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run: inf in float32
        for n, v in values.items():
            rec[n] = v
    return rec


def _q_ned(euler_enu_flu: np.ndarray) -> np.ndarray:
    """(N, 4) FRD-to-NED quaternions of quadnav's (N, 3) ENU/FLU Euler angles."""
    return quaternion_from_euler(*euler_enu_flu_to_ned_frd(*euler_enu_flu.T))


def _frd(v: np.ndarray) -> np.ndarray:
    return frd_to_flu(v)  # (x, -y, -z) is its own inverse


def _backward_diff(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, k) mean rate of change over the interval ending at each sample (the first sample
    takes the second's)."""
    out = np.empty_like(x, dtype=float)
    if len(t) < 2:
        out[:] = 0.0
        return out
    with np.errstate(invalid="ignore", over="ignore"):
        out[1:] = np.diff(x, axis=0) / np.diff(t)[:, None]
    out[0] = out[1]
    return out


def imu_from_truth(res: SimulationResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What an ideal strapdown IMU would have measured along the logged true state, as
    ``sensor_combined`` carries it: (N,) integration intervals [s], (N, 3) mean specific force
    [m/s^2] and (N, 3) mean angular rate [rad/s] over the interval ending at each logged row,
    body FLU.

    quadnav's result keeps no IMU readings, so they are made from the truth: the specific force
    is the backward difference of the true world velocity plus gravity (``vehicle.gravity_mps2``
    up), rotated into the body with the true attitude at the interval's end; the rate is the
    mean of the logged true body rates at the interval's two ends (quadnav identifies its
    Euler-angle rates with body rates, :mod:`quadnav.frames`). The first row takes the second
    row's interval."""
    t, x = res.time, res.state
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0] if t.size > 1 else 0.01))
    f = _backward_diff(x[:, 6:9], t)
    f[:, 2] += float(res.scenario.vehicle.gravity_mps2)
    cph, sph = np.cos(x[:, 3]), np.sin(x[:, 3])
    cth, sth = np.cos(x[:, 4]), np.sin(x[:, 4])
    cps, sps = np.cos(x[:, 5]), np.sin(x[:, 5])
    # R^T f with R = Rz(psi) Ry(theta) Rx(phi), body to world (quadnav.frames)
    with np.errstate(invalid="ignore", over="ignore"):
        fx = cps * cth * f[:, 0] + sps * cth * f[:, 1] - sth * f[:, 2]
        fy = ((cps * sth * sph - sps * cph) * f[:, 0] + (sps * sth * sph + cps * cph) * f[:, 1]
              + cth * sph * f[:, 2])  # fmt: skip
        fz = ((cps * sth * cph + sps * sph) * f[:, 0] + (sps * sth * cph - cps * sph) * f[:, 1]
              + cth * cph * f[:, 2])  # fmt: skip
        w = x[:, 9:12].copy()
        w[1:] = 0.5 * (x[1:, 9:12] + x[:-1, 9:12])
    return dt, np.column_stack([fx, fy, fz]), w


def _rows(t: np.ndarray, rate_hz: float, last: bool = True) -> np.ndarray:
    """Every ``log_rate / rate_hz``-th logged row (all of them if the log is slower), and the
    last row with ``last``."""
    n = t.size
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    stride = max(1, int(round(1.0 / (rate_hz * dt)))) if dt > 0 else 1
    idx = np.arange(0, n, stride)
    if last and n and idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def _uint(x, hi: int) -> np.ndarray:
    x = np.nan_to_num(np.asarray(x, dtype=np.float64), nan=0.0, posinf=hi, neginf=0.0)
    return np.clip(np.round(x), 0, hi).astype(np.int64)


def _std(*variances: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.sum(variances, axis=0))


def _local_position(ts, t, x, cov, mode, home: Home) -> dict[str, Any]:
    """``vehicle_local_position`` of a (N, 12) quadnav state (the estimate with its covariance
    diagonal, or the truth with ``cov=None``): NED from ``home``, which is also the
    reference."""
    vel = enu_to_ned(x[:, 6:9])
    roll, pitch, yaw = euler_enu_flu_to_ned_frd(x[:, 3], x[:, 4], x[:, 5])
    valid = np.ones(t.size, dtype=bool) if mode is None else mode != MODE_FAILSAFE
    if cov is None:  # the truth: exact
        eph = epv = evh = evv = np.zeros(t.size)
        tilt_var = heading_var = np.zeros(t.size)
    else:
        eph, epv = _std(cov[:, 0], cov[:, 1]), _std(cov[:, 2])
        evh, evv = _std(cov[:, 6], cov[:, 7]), _std(cov[:, 8])
        tilt_var, heading_var = cov[:, 3] + cov[:, 4], cov[:, 5]
    inf = np.inf  # PX4: "set to INFINITY when limiting not required"
    return dict(
        timestamp_sample=ts, xy_valid=valid, z_valid=True, v_xy_valid=valid, v_z_valid=True,
        x=x[:, 1], y=x[:, 0], z=-x[:, 2], delta_xy=0.0, delta_z=0.0, vx=vel[:, 0],
        vy=vel[:, 1], vz=vel[:, 2], z_deriv=vel[:, 2], delta_vxy=0.0, delta_vz=0.0,
        ax=_backward_diff(vel, t)[:, 0], ay=_backward_diff(vel, t)[:, 1],
        az=_backward_diff(vel, t)[:, 2], heading=yaw, heading_var=heading_var,
        delta_heading=0.0, heading_good_for_control=True, tilt_var=tilt_var, xy_global=True,
        z_global=True, ref_timestamp=ts[0], ref_lat=home.lat_deg, ref_lon=home.lon_deg,
        ref_alt=home.alt_m, delta_dist_bottom=0.0, eph=eph, epv=epv, evh=evh, evv=evv,
        dead_reckoning=(mode == MODE_ACCEL) if mode is not None else False, vxy_max=inf,
        vz_max=inf, hagl_min=inf, hagl_max_z=inf, hagl_max_xy=inf,
    )  # fmt: skip


def _global_position(ts, x, cov, mode, home: Home) -> dict[str, Any]:
    """``vehicle_global_position`` of a quadnav state: geodetic on WGS-84 from ``home``;
    ``alt_ellipsoid`` = ``alt`` (quadnav does not model the geoid)."""
    with np.errstate(invalid="ignore"):
        lla = local_to_geodetic(x[:, 0:3], home)
    zeros = np.zeros(ts.size)
    eph = zeros if cov is None else _std(cov[:, 0], cov[:, 1])
    epv = zeros if cov is None else _std(cov[:, 2])
    return dict(
        timestamp_sample=ts, lat=lla[:, 0], lon=lla[:, 1], alt=lla[:, 2],
        alt_ellipsoid=lla[:, 2], lat_lon_valid=True if mode is None else mode != MODE_FAILSAFE,
        alt_valid=True, delta_alt=0.0, delta_terrain=0.0, eph=eph, epv=epv,
        dead_reckoning=False if mode is None else mode == MODE_ACCEL,
    )  # fmt: skip


def _gnss_accuracy(res: SimulationResult, rows: np.ndarray):
    """(eph, epv, speed accuracy) at the log ``rows``: the geometry receiver's own reported
    accuracies as logged (``SimulationResult.eph``/``epv``; the speed accuracy is NaN), or the
    simple model's configured noise (horizontal RMS ``sqrt(2)`` x the per-axis noise, vertical
    and velocity noise per axis)."""
    sc = res.scenario
    n = rows.size
    if sc.gps.model == "geometry":
        nan = np.full(n, np.nan)
        if res.eph is None:  # a result from before the receiver reported them
            return res.hdop[rows] * float(sc.gnss.uere_m), nan, nan
        return res.eph[rows].astype(np.float64), res.epv[rows].astype(np.float64), nan
    return (np.full(n, math.sqrt(2.0) * sc.gps.horizontal_noise_m),
            np.full(n, sc.gps.vertical_noise_m), np.full(n, sc.gps.velocity_noise_mps))  # fmt: skip


def _gps_position(res: SimulationResult, rows: np.ndarray, ts, home: Home) -> dict[str, Any]:
    """``vehicle_gps_position`` at the receiver's epochs: an error-free receiver at the true
    position (quadnav's log keeps the receiver's status, not its noisy fix), NaN without a
    fix; fix type, satellites and HDOP as logged."""
    x = res.state[rows]
    sats = res.satellites[rows].astype(np.float64)
    fix = (res.fix_type[rows].astype(np.int64) if res.fix_type is not None
           else np.where(sats >= 4, FIX_3D, 1))  # fmt: skip
    has = fix >= FIX_2D
    with np.errstate(invalid="ignore"):
        lla = local_to_geodetic(x[:, 0:3], home)
    lla[~has] = np.nan
    vel = enu_to_ned(x[:, 6:9])
    vel[~has] = np.nan
    hdop = res.hdop[rows].astype(np.float64)
    eph, epv, sacc = _gnss_accuracy(res, rows)
    utc = np.round((DEFAULT_START_UNIX_S + res.time[rows]) * 1e6).astype(np.int64)
    return dict(
        timestamp_sample=ts, latitude_deg=lla[:, 0], longitude_deg=lla[:, 1],
        altitude_msl_m=lla[:, 2], altitude_ellipsoid_m=lla[:, 2], s_variance_m_s=sacc,
        fix_type=fix, eph=eph, epv=epv, hdop=hdop, vel_m_s=np.hypot(vel[:, 0], vel[:, 1]),
        vel_n_m_s=vel[:, 0], vel_e_m_s=vel[:, 1], vel_d_m_s=vel[:, 2],
        cog_rad=np.arctan2(vel[:, 1], vel[:, 0]), vel_ned_valid=has,
        time_utc_usec=np.where(has, utc, 0), satellites_used=_uint(sats, 255),
        antenna_offset_x=0.0, antenna_offset_y=0.0, antenna_offset_z=0.0,
    )  # fmt: skip


def _status_rows(t: np.ndarray, nav: np.ndarray) -> np.ndarray:
    every = _rows(t, STATUS_RATE_HZ)
    change = np.nonzero(np.diff(nav) != 0)[0] + 1
    return np.union1d(every, change)


def _vehicle_status(res, rows, ts_all, nav, airborne) -> dict[str, Any]:
    """``vehicle_status``: a quadrotor (``MAV_TYPE_QUADROTOR``), armed throughout; ``nav_state``
    AUTO_MISSION while the position is valid, DESCEND (and ``failsafe``) once quadnav declared
    it invalid (navigation mode ``failsafe``)."""
    changes = np.concatenate([[0], np.nonzero(np.diff(nav) != 0)[0] + 1])
    since = changes[np.searchsorted(changes, rows, side="right") - 1]
    took_off = np.nonzero(airborne)[0]
    return dict(
        armed_time=ts_all[0], takeoff_time=ts_all[took_off[0]] if took_off.size else 0,
        arming_state=2, nav_state_timestamp=ts_all[since], nav_state_user_intention=3,
        nav_state=nav[rows], vehicle_type=1, failsafe=nav[rows] == NAV_STATE_DESCEND,
        system_type=2, system_id=1, component_id=1, power_input_valid=True,
        pre_flight_checks_pass=True,
    )  # fmt: skip


def _estimator_status(res, rows, ts, airborne) -> dict[str, Any]:
    """``estimator_status`` from the navigation mode: ``control_mode_flags`` tilt and yaw
    aligned (bits 0, 1), GNSS position and velocity fused in GPS mode (bits 2, 44), in air
    (bit 7); ``solution_status_flags`` attitude, velocities, positions as EKF_STATUS_REPORT in
    the tlog (:func:`quadnav.telemetry.tlog.ekf_flags`); the accuracies from the covariance."""
    mode = res.mode[rows].astype(np.int64)
    gps = (mode == MODE_GPS).astype(np.uint64)
    flags = np.uint64(0b11) | (gps << np.uint64(2)) | (gps << np.uint64(44))
    flags |= airborne[rows].astype(np.uint64) << np.uint64(7)
    sol = np.full(rows.size, 0b100101, dtype=np.int64)  # attitude, vertical velocity, height
    sol |= np.where(mode != MODE_FAILSAFE, 0b1010, 0)  # horizontal velocity, relative position
    sol |= np.where(mode == MODE_GPS, 0b10000, 0)  # absolute horizontal position
    fix = res.fix_type[rows] if res.fix_type is not None else np.full(rows.size, FIX_3D)
    cov = res.covariance_diag[rows]
    return dict(
        timestamp_sample=ts, output_tracking_error=0.0,
        gps_check_fail_flags=np.where(fix < FIX_3D, 1, 0), control_mode_flags=flags,
        pos_horiz_accuracy=_std(cov[:, 0], cov[:, 1]), pos_vert_accuracy=_std(cov[:, 2]),
        solution_status_flags=sol, time_slip=0.0,
    )  # fmt: skip


def _setpoints(res: SimulationResult) -> tuple[dict[str, Any], dict[str, Any]]:
    """``vehicle_local_position_setpoint`` (the reference path, NED; what quadnav does not
    command is NaN, PX4's "not controlled") and ``vehicle_attitude_setpoint`` (the desired
    attitude of eqs. (30)-(31), and the collective thrust U1 over the motors' maximum, as
    ``-thrust_body[2]``)."""
    ref = res.reference
    yaw = euler_enu_flu_to_ned_frd(0.0, 0.0, ref[:, 3])[2]
    sc = res.scenario
    max_thrust = 4.0 * sc.vehicle.thrust_coeff_N_s2 * sc.motors.max_speed_radps**2
    thrust = np.zeros((ref.shape[0], 3))
    thrust[:, 2] = -res.inputs[:, 0] / max_thrust
    local = dict(x=ref[:, 1], y=ref[:, 0], z=-ref[:, 2], yaw=yaw)
    att = dict(q_d=_q_ned(res.attitude_desired), thrust_body=thrust)
    return local, att


def _topic_values(res: SimulationResult, home: Home, ts: np.ndarray):
    """[(topic, rows of the log, field values)] of every topic written."""
    t, est, tru = res.time, res.estimate, res.state
    n = t.size
    every = np.arange(n)
    slow = _rows(t, SLOW_RATE_HZ)
    gnss = _rows(t, float(res.scenario.gps.rate_hz), last=False)
    mode = res.mode.astype(np.int64)
    nav = np.where(mode == MODE_FAILSAFE, NAV_STATE_DESCEND, NAV_STATE_AUTO_MISSION)
    airborne = np.maximum.accumulate(tru[:, 2] > 0.5) if n else np.zeros(0, dtype=bool)
    status = _status_rows(t, nav)
    dt, f, w = imu_from_truth(res)
    dt_us = _uint(dt * 1e6, 2**32 - 1)
    local_sp, att_sp = _setpoints(res)
    outputs = np.full((n, 16), np.nan)
    outputs[:, :4] = res.motor_speeds
    out = [
        ("sensor_combined", every, dict(
            gyro_rad=_frd(w), gyro_integral_dt=dt_us, accelerometer_timestamp_relative=0,
            accelerometer_m_s2=_frd(f), accelerometer_integral_dt=dt_us)),
        ("vehicle_attitude", every, dict(timestamp_sample=ts, q=_q_ned(est[:, 3:6]),
                                         delta_q_reset=0.0)),
        ("vehicle_angular_velocity", every, dict(
            timestamp_sample=ts, xyz=_frd(est[:, 9:12]),
            xyz_derivative=_backward_diff(_frd(est[:, 9:12]), t))),
        ("vehicle_local_position", every,
         _local_position(ts, t, est, res.covariance_diag, mode, home)),
        ("vehicle_global_position", slow, _global_position(
            ts[slow], est[slow], res.covariance_diag[slow], mode[slow], home)),
        ("vehicle_gps_position", gnss, _gps_position(res, gnss, ts[gnss], home)),
        ("actuator_outputs", every, dict(noutputs=4, output=outputs)),
        ("vehicle_status", status, _vehicle_status(res, status, ts, nav, airborne)),
        ("vehicle_local_position_setpoint", every, local_sp),
        ("vehicle_attitude_setpoint", every, att_sp),
        ("estimator_status", slow, _estimator_status(res, slow, ts[slow], airborne)),
        ("vehicle_attitude_groundtruth", every, dict(timestamp_sample=ts, q=_q_ned(tru[:, 3:6]),
                                                     delta_q_reset=0.0)),
        ("vehicle_local_position_groundtruth", every,
         _local_position(ts, t, tru, None, None, home)),
        ("vehicle_global_position_groundtruth", slow,
         _global_position(ts[slow], tru[slow], None, None, home)),
        ("vehicle_angular_velocity_groundtruth", every, dict(
            timestamp_sample=ts, xyz=_frd(tru[:, 9:12]),
            xyz_derivative=_backward_diff(_frd(tru[:, 9:12]), t))),
    ]  # fmt: skip
    return out


def _log_level(kind: str) -> int:
    """ULog ``L`` level (syslog: 2 critical, 4 warning, 5 notice, 6 info) of an event."""
    if kind in TERMINAL_EVENTS or kind == "position_invalid":
        return 2
    if kind.endswith("_rejected") or kind.startswith("failsafe") or kind in (
        "covariance_repaired", "update_skipped", "gnss_inconsistent", "raim_alarm"
    ):  # fmt: skip
        return 4
    return 5 if kind in ("mode_switch", "position_valid", "position_reset") else 6


def _definitions(res: SimulationResult, home: Home, start_us: int, names: list[str]) -> bytes:
    """Header, flag bits, formats, info, parameters and subscriptions."""
    out = [MAGIC, bytes([1]), struct.pack("<Q", start_us)]
    out.append(_msg(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0)))
    out += [_format_message(name, _layout(LAYOUTS[name])) for name in names]
    info = {
        "sys_name": "quadnav",
        # not ver_sw: that is PX4's git commit, which Flight Review links to on GitHub
        "quadnav_version": __version__,
        "ver_hw": "QUADNAV_SIM",
        # 2: sensor_gps with latitude_deg/longitude_deg/altitude_msl_m (PX4 v1.15 on); Flight
        # Review reads the GPS fields by this number
        "ver_data_format": ("uint32_t", 2),
        "time_ref_utc": ("int32_t", 0),
        "quadnav_scenario": res.scenario.name,
        "quadnav_seed": str(res.seed),
        "quadnav_end_reason": res.end_reason,
        "quadnav_home": f"{home.lat_deg:.9f},{home.lon_deg:.9f},{home.alt_m:.3f}",
        "quadnav_sensor_combined": "ideal IMU from the true state (no sensor noise)",
        "quadnav_vehicle_gps_position": "true position at the receiver epochs, NaN without fix",
        "quadnav_actuator_outputs": "motor speeds [rad/s], quadnav motor order",
    }
    out += [_info(k, v) for k, v in info.items()]
    # EKF2_GPS_DELAY: quadnav's estimators take a fix as valid when it arrives
    out += [_param("MAV_TYPE", 2), _param("EKF2_GPS_DELAY", 0.0)]
    out += [_msg(b"A", struct.pack("<BH", 0, i) + name.encode()) for i, name in enumerate(names)]
    return b"".join(out)


def _data_section(blocks: list[tuple[np.ndarray, np.ndarray]], texts) -> bytes:
    """The ``D`` records of every topic and the ``L`` texts, merged in time order (at equal
    times in the order of ``blocks``, then the texts)."""
    ts = [b[0] for b in blocks] + [np.array([t for t, _ in texts], dtype=np.int64)]
    which = np.concatenate([np.full(len(x), i) for i, x in enumerate(ts)])
    row = np.concatenate([np.arange(len(x)) for x in ts])
    order = np.lexsort((which, np.concatenate(ts)))
    views = [memoryview(rec.tobytes()) for _, rec in blocks]
    sizes = [rec.dtype.itemsize for _, rec in blocks]
    k_text = len(blocks)
    parts = []
    for i, r in zip(which[order].tolist(), row[order].tolist(), strict=True):
        if i == k_text:
            parts.append(texts[r][1])
        else:
            s = sizes[i]
            parts.append(views[i][r * s : (r + 1) * s])
    return b"".join(parts)


def write(res: SimulationResult, path: str | os.PathLike, home=None) -> Path:
    """Write a run as a PX4 ULog that PX4 Flight Review, PlotJuggler and pyulog open beside a
    real flight; returns the path. Needs pyulog (``pip install "quadnav[logs]"``), which reads
    the file back before it is put in place.

    Timestamps: ``timestamp`` [us] = :data:`BOOT_AT_START_US` + the run's time. Frames: PX4's
    NED world at ``home`` and FRD body. At every logged row unless said otherwise:

    * ``sensor_combined``: :func:`imu_from_truth` (an ideal IMU along the true state: quadnav
      logs no IMU readings); ``*_integral_dt`` the logged row interval.
    * ``vehicle_attitude`` (``q``), ``vehicle_angular_velocity`` (``xyz``),
      ``vehicle_local_position`` (NED from ``home``, which is ``ref_lat/ref_lon/ref_alt``;
      ``eph/epv/evh/evv`` from the covariance diagonal; ``xy_valid`` false once quadnav
      declared the position invalid, ``dead_reckoning`` in accelerometer mode) and, at
      :data:`SLOW_RATE_HZ`, ``vehicle_global_position``: the **estimate** (what PX4's EKF2
      publishes there).
    * ``vehicle_attitude_groundtruth``, ``vehicle_local_position_groundtruth``,
      ``vehicle_angular_velocity_groundtruth`` and (slow) ``vehicle_global_position_groundtruth``:
      the **truth**, under PX4 SITL's names.
    * ``vehicle_gps_position`` (``sensor_gps`` layout) at the receiver's epochs
      (``gps.rate_hz``): the true position (NaN without a fix), ``fix_type``,
      ``satellites_used``, ``hdop`` as logged; ``eph``/``epv`` the geometry receiver's reported
      accuracies (``SimulationResult.eph``/``epv``) or the simple model's noise, and
      ``s_variance_m_s`` (:func:`_gnss_accuracy`);
      ``time_utc_usec`` from 2026-01-01 (as the tlog).
    * ``actuator_outputs``: ``noutputs`` 4, ``output[0..3]`` the motor speeds, **raw** [rad/s]
      (PX4: "natural output units"), the rest NaN.
    * ``vehicle_local_position_setpoint``: the reference x, y, z and yaw; ``vehicle_attitude_
      setpoint``: the desired attitude and normalised thrust (:func:`_setpoints`).
    * ``vehicle_status`` at :data:`STATUS_RATE_HZ` and each change (:func:`_vehicle_status`);
      ``estimator_status`` (slow, :func:`_estimator_status`); every event as a logged text
      (``L``, level by kind); info ``sys_name`` "quadnav", ``ver_hw`` "QUADNAV_SIM",
      ``ver_data_format`` 2 and ``quadnav_*`` keys (version, scenario, seed, end reason,
      home, what the simulated topics are); parameters
      ``MAV_TYPE`` 2 and ``EKF2_GPS_DELAY`` 0.

    Not written: barometer and magnetometer (quadnav's log keeps no readings of them).

    A diverged run (NaN, inf) is written as is (NaN floats are valid ULog). The file is
    written beside ``path`` under a temporary name and renamed into place, so there is never a
    half-written ``path``.

    Raises
    ------
    LogError
        pyulog missing, a run with no logged rows, a bad ``home``, or a file pyulog cannot
        read back (a bug).
    """
    ULog = require_pyulog("writing a PX4 ULog")
    path = Path(path)
    if res.time.size == 0:
        raise LogError("nothing to write to a ULog: the run logged no rows")
    try:
        home = as_home(home, res.scenario)
    except ValueError as err:
        raise LogError(str(err)) from None
    ts = BOOT_AT_START_US + np.round(res.time * 1e6).astype(np.int64)
    topics = _topic_values(res, home, ts)
    names = [name for name, _, _ in topics]
    blocks = [(ts[rows], _pack(name, i, ts[rows], values))
              for i, (name, rows, values) in enumerate(topics)]  # fmt: skip
    texts = []
    for e in sorted(res.events, key=lambda e: e.time_s):
        t_us = BOOT_AT_START_US + int(round(e.time_s * 1e6))
        body = struct.pack("<BQ", ord("0") + _log_level(e.kind), t_us)
        texts.append((t_us, _msg(b"L", body + event_text(e.kind, e.value).encode())))
    data = _definitions(res, home, int(ts[0]), names) + _data_section(blocks, texts)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        _verify(ULog, tmp, {name: len(b[0]) for name, b in zip(names, blocks, strict=True)})
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def _verify(ULog, p: Path, counts: dict[str, int]) -> None:
    """Read the written file back with pyulog: every topic with every sample, no corruption."""
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink):
        back = ULog(str(p))
    got = {d.name: int(d.data["timestamp"].size) for d in back.data_list}
    wrong = {k: (v, got.get(k, 0)) for k, v in counts.items() if v and got.get(k, 0) != v}
    if back.file_corruption or wrong:
        raise LogError(f"the ULog written to {str(p)!r} does not read back: {wrong or 'corrupt'}")
