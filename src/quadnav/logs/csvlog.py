"""CSV datasets into a :class:`~.flightlog.FlightLog`, through a column map.

A *column map* is a small TOML file (or the same as a dict) that says which columns hold what,
in which units and frames, so that a dataset is read without code. Its sections:

``name`` (top level)
    The layout's name; the log's ``format`` is ``"csv:<name>"``.
``[imu]`` (required)
    ``time`` column and ``time_unit`` (``"s"``, ``"ms"``, ``"us"``, ``"ns"``) or ``time_scale``
    [s per unit]; ``accel`` and ``gyro``, three columns each, with ``accel_unit`` (``"m/s^2"``,
    ``"g"``, ``"mg"``) and ``gyro_unit`` (``"rad/s"``, ``"deg/s"``, ``"mrad/s"``); ``frame``, the
    sensor's axes, ``"FLU"`` or ``"FRD"``; ``mount_deg``, the sensor's roll, pitch, yaw in the
    body [deg] (``v_body = R(mount) v_sensor``, quadnav ZYX, after the FRD-to-FLU step);
    ``estimate_mount`` (estimate it from a reference, :mod:`.align`); ``name``.
``[attitude]`` (optional)
    A device's own orientation: ``roll``, ``pitch``, ``yaw`` columns, ``angle_unit``,
    ``frame`` (``"ENU/FLU"`` quadnav's, or ``"NED/FRD"`` an autopilot's) and ``of``
    (``"sensor"``: rotated into the body with the mount; or ``"body"``).
``[reference]`` (optional)
    A reference track, in the file given as ``truth=`` (``source = "truth"``) or in the same
    CSV (``source = "same"``): ``time``, ``time_unit``; ``position`` (three columns) with
    ``position_frame`` ``"NED"`` or ``"ENU"`` and ``position_unit``; optional ``roll``,
    ``pitch``, ``yaw`` with ``angle_unit`` and ``attitude_frame``; ``velocity``:
    ``"differentiate"`` (central differences of the position) or three columns with
    ``velocity_frame``; ``speed`` (a ground-speed column, only used to check that velocity);
    the reference's own 1-sigma error, ``pos_std_m = [e, n, u]`` or ``receiver`` (a name in
    :data:`RECEIVERS`) with ``baseline_km``; ``estimate_time_offset`` (or a fixed
    ``time_offset_s``: the reference's ``t`` is the IMU's ``t + offset``) and
    ``max_time_offset_s``; ``name``.
``[gnss]`` (optional)
    Fixes in the same CSV: ``time``, ``lat``, ``lon`` [deg], ``alt`` [m], optional
    ``velocity`` (three columns, ``velocity_frame``), ``fix_type``, ``num_sats``, ``hdop``,
    ``vdop``, ``eph``, ``epv`` columns. Rows whose latitude is empty are not fixes.

Cells are numbers; an empty cell is a missing value (its row is left out of the stream that
needs it, and counted in ``metadata``); anything else is an error naming the column and line.
Header names are compared with surrounding spaces removed. Time must not go backwards; a
repeated time stamp keeps its first row.

The ANSFL quadrotor dataset's map ships as ``quadnav/data/logmaps/ansfl.toml`` (``layout =
"ansfl"``). Reading it with its RTK ground truth estimates the IMU-to-reference clock offset
and the IMU's mount from the data (:mod:`.align`) and records them in ``metadata``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..fileio import MAX_TOML_BYTES, parse_toml, read_text
from ..sensors.imu import G0
from ..telemetry.geodesy import Home, geodetic_to_local
from . import align
from .flightlog import (
    FIX_3D,
    FlightLog,
    GnssFixes,
    ImuSamples,
    LogError,
    NavTrack,
    euler_ned_frd_to_enu_flu,
    find_gaps,
    frd_to_flu,
    nav_track,
    ned_to_enu,
)

__all__ = ["RECEIVERS", "attach_reference", "load_column_map", "read", "sniff_layout"]

#: The header of ANSFL's ``*-IMU_<n>.csv`` files.
ANSFL_IMU_HEADER = (
    "time", "Euler_X", "Euler_Y", "Euler_Z", "Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z",
)  # fmt: skip

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
ACCEL_UNITS = {"m/s^2": 1.0, "m/s2": 1.0, "g": G0, "mg": 1e-3 * G0}
GYRO_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0, "mrad/s": 1e-3}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "km": 1e3}

#: RTK receivers' positioning accuracy, fixed solution: (horizontal [m], vertical [m],
#: proportional part [ppm of the baseline to the base station]).
RECEIVERS = {
    # DJI Phantom 4 RTK specifications (dji.com/phantom-4-rtk/info, "GNSS -- Positioning
    # Accuracy"): "Vertical 1.5 cm + 1 ppm (RMS), Horizontal 1 cm + 1 ppm (RMS)", RTK fixed.
    # The RMS figure is taken as each axis's 1 sigma (conservative if it is the 2-D RMS).
    "dji-phantom4-rtk": (0.010, 0.015, 1.0),
}

_SECTIONS = {
    "imu": {
        "name", "time", "time_unit", "time_scale", "accel", "accel_unit", "gyro", "gyro_unit",
        "frame", "mount_deg", "estimate_mount",
    },
    "attitude": {"name", "roll", "pitch", "yaw", "angle_unit", "frame", "of"},
    "reference": {
        "name", "source", "time", "time_unit", "time_scale", "position", "position_frame",
        "position_unit", "roll", "pitch", "yaw", "angle_unit", "attitude_frame", "velocity",
        "velocity_frame", "speed", "pos_std_m", "receiver", "baseline_km",
        "estimate_time_offset", "time_offset_s", "max_time_offset_s",
    },
    "gnss": {
        "name", "time", "time_unit", "time_scale", "lat", "lon", "alt", "velocity",
        "velocity_frame", "fix_type", "num_sats", "hdop", "vdop", "eph", "epv",
    },
}  # fmt: skip
#: the correlation of rate norms below which a reference is taken not to match the IMU
MIN_MATCH_CORRELATION = 0.8


# --------------------------------------------------------------------------- the column map
def sniff_layout(path: str | os.PathLike, head: bytes) -> str | None:
    """``"ansfl"`` when the first line of ``head`` is the ANSFL IMU header, else ``None``."""
    line = head.split(b"\n", 1)[0].lstrip(b"\xef\xbb\xbf").strip()
    try:
        names = tuple(c.strip() for c in line.decode("ascii").split(","))
    except UnicodeDecodeError:
        return None
    return "ansfl" if names == ANSFL_IMU_HEADER else None


def _err(field: str, message: str) -> LogError:
    """``fileio``'s readers raise ``error(field, message)``; a LogError is message only."""
    return LogError(message)


def load_column_map(column_map=None, layout: str = "csv") -> tuple[dict, str]:
    """A column map as a checked dict, and where it came from.

    ``column_map`` is a path to a TOML file, a dict, or ``None`` for the map shipped for
    ``layout`` (``"ansfl"``). Unknown sections and keys are errors (they are typos)."""
    if column_map is None:
        if layout != "ansfl":
            raise LogError(
                "a CSV log needs a column map (column_map= a .toml file or a dict; "
                "docs/real-flights.md); only the 'ansfl' layout has one built in"
            )
        res = resources.files("quadnav") / "data" / "logmaps" / "ansfl.toml"
        origin = "built-in map 'ansfl'"
        cmap = parse_toml(res.read_text(encoding="utf-8"), origin, _err)
    elif isinstance(column_map, dict):
        cmap, origin = column_map, "column map (dict)"
    else:
        origin = f"column map {str(column_map)!r}"
        cmap = parse_toml(read_text(column_map, "column map", _err, MAX_TOML_BYTES), origin, _err)
    for key, value in cmap.items():
        if key in ("name", "description"):
            continue
        if key not in _SECTIONS or not isinstance(value, dict):
            raise LogError(
                f"{origin}: unknown entry {key!r}; the sections are "
                f"{', '.join(sorted(_SECTIONS))} (and name, description)"
            )
        bad = sorted(set(value) - _SECTIONS[key])
        if bad:
            raise LogError(
                f"{origin}: [{key}] has unknown key(s) {', '.join(bad)}; allowed: "
                f"{', '.join(sorted(_SECTIONS[key]))}"
            )
    if "imu" not in cmap:
        raise LogError(f"{origin}: no [imu] section; a replay needs an IMU")
    return cmap, origin


def _unit(spec: dict, key: str, table: dict, default: str, where: str) -> float:
    name = spec.get(key, default)
    if name not in table:
        raise LogError(f"{where}: {key} = {name!r} is not one of {', '.join(table)}")
    return table[name]


def _time_scale(spec: dict, where: str) -> float:
    if "time_scale" in spec:
        scale = spec["time_scale"]
        if not isinstance(scale, int | float) or not scale > 0:
            raise LogError(f"{where}: time_scale must be a positive number [s per unit]")
        return float(scale)
    return _unit(spec, "time_unit", TIME_UNITS, "s", where)


def _choice(spec: dict, key: str, allowed: tuple[str, ...], default: str, where: str) -> str:
    value = spec.get(key, default)
    if value not in allowed:
        raise LogError(f"{where}: {key} = {value!r} is not one of {', '.join(allowed)}")
    return value


# ----------------------------------------------------------------------------- the table
class _Table:
    """A CSV file's header and cells, converted to numbers a column at a time."""

    def __init__(self, path: Path, what: str):
        self.path = path
        self.label = f"{what} {str(path)!r}"
        text = read_text(path, what, _err)
        rows = [r for r in csv.reader(io.StringIO(text)) if any(c.strip() for c in r)]
        if not rows:
            raise LogError(f"{self.label} is empty (no header line)")
        self.header = [c.strip() for c in rows[0]]
        self.rows = rows[1:]
        if not self.rows:
            raise LogError(f"{self.label} has a header but no data rows")
        width = len(self.header)
        for i, row in enumerate(self.rows):
            if len(row) > width:
                raise LogError(
                    f"{self.label} line {i + 2} has {len(row)} fields; the header has {width}"
                )
        self._cache: dict[str, np.ndarray] = {}

    def has(self, name: str) -> bool:
        return name in self.header

    def column(self, name: str, key: str, map_origin: str) -> np.ndarray:
        """Column ``name`` as float64 (empty cells NaN); one-line errors for a column that is
        not there or a cell that is not a number."""
        if name in self._cache:
            return self._cache[name]
        if not isinstance(name, str) or name not in self.header:
            raise LogError(
                f"{map_origin}: {key} = {name!r} is not a column of {self.label}; its columns "
                f"are {', '.join(self.header)}"
            )
        j = self.header.index(name)
        out = np.empty(len(self.rows))
        for i, row in enumerate(self.rows):
            cell = row[j].strip() if j < len(row) else ""
            if not cell:
                out[i] = np.nan
                continue
            try:
                out[i] = float(cell)
            except ValueError:
                raise LogError(
                    f"{self.label} line {i + 2}, column {name!r}: {cell[:40]!r} is not a number"
                ) from None
        self._cache[name] = out
        return out

    def columns(self, spec: dict, key: str, map_origin: str, n: int = 3) -> np.ndarray:
        names = spec.get(key)
        if not isinstance(names, list) or len(names) != n:
            raise LogError(f"{map_origin}: {key} must be a list of {n} column names")
        return np.column_stack([self.column(c, key, map_origin) for c in names])

    def time(self, spec: dict, where: str, map_origin: str) -> np.ndarray:
        """The time column [s]; an error if it goes backwards (empty cells stay NaN)."""
        if "time" not in spec:
            raise LogError(f"{where}: no 'time' column named")
        t = self.column(spec["time"], "time", map_origin) * _time_scale(spec, where)
        fin = np.nonzero(np.isfinite(t))[0]
        back = np.nonzero(np.diff(t[fin]) < 0)[0]
        if back.size:
            i, k = fin[back[0]], fin[back[0] + 1]
            raise LogError(
                f"{self.label}: time column {spec['time']!r} goes backwards at line {k + 2} "
                f"({t[i]:.6g} s, then {t[k]:.6g} s); sort the file or name the right column"
            )
        return t


def _rows(t: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Rows with every value present and a time later than the previous kept row's: the
    mask, how many were left out for empty cells, and how many for repeated time stamps."""
    ok = np.isfinite(t)
    for a in arrays:
        ok &= np.isfinite(a).reshape(a.shape[0], -1).all(axis=1)
    keep = ok.copy()
    idx = np.nonzero(ok)[0]
    if idx.size > 1:
        dup = np.concatenate([[False], np.diff(t[idx]) <= 0])
        keep[idx[dup]] = False
    return keep, int((~ok).sum()), int(ok.sum() - keep.sum())


# ------------------------------------------------------------------------------- streams
def _euler_of(R: np.ndarray) -> np.ndarray:
    """(N, 3) quadnav ZYX angles of (N, 3, 3) body-to-world rotations."""
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.column_stack([roll, pitch, yaw])


def _mount_matrix(spec: dict, where: str) -> np.ndarray:
    m = spec.get("mount_deg", [0.0, 0.0, 0.0])
    if not isinstance(m, list) or len(m) != 3 or not all(isinstance(v, int | float) for v in m):
        raise LogError(f"{where}: mount_deg must be [roll, pitch, yaw] in degrees")
    return align.rotation_matrices(np.radians([m]))[0]


def _imu_stream(table: _Table, spec: dict, origin: str, meta: dict):
    """Raw-clock time [s], and accelerometer [m/s^2] and gyro [rad/s] in the sensor's axes
    turned FLU (still before the mount)."""
    where = f"{origin} [imu]"
    t = table.time(spec, where, origin)
    acc = table.columns(spec, "accel", origin) * _unit(
        spec, "accel_unit", ACCEL_UNITS, "m/s^2", where
    )
    gyr = table.columns(spec, "gyro", origin) * _unit(spec, "gyro_unit", GYRO_UNITS, "rad/s", where)
    keep, empty, dup = _rows(t, acc, gyr)
    if keep.sum() < 2:
        raise LogError(f"{table.label} has fewer than 2 complete IMU rows")
    meta["imu_rows_dropped"] = {"empty_cells": empty, "repeated_time": dup}
    if _choice(spec, "frame", ("FLU", "FRD"), "FLU", where) == "FRD":
        acc, gyr = frd_to_flu(acc), frd_to_flu(gyr)
    return t[keep], acc[keep], gyr[keep], keep


def _angles(
    table: _Table, spec: dict, origin: str, where: str, frame_key: str
) -> np.ndarray | None:
    """(N, 3) quadnav Euler angles [rad] from roll/pitch/yaw columns, or None."""
    given = [k for k in ("roll", "pitch", "yaw") if k in spec]
    if not given:
        return None
    if len(given) != 3:
        raise LogError(f"{where}: roll, pitch and yaw go together; only {', '.join(given)} named")
    scale = _unit(spec, "angle_unit", ANGLE_UNITS, "rad", where)
    r, p, y = (table.column(spec[k], k, origin) * scale for k in ("roll", "pitch", "yaw"))
    if _choice(spec, frame_key, ("ENU/FLU", "NED/FRD"), "ENU/FLU", where) == "NED/FRD":
        r, p, y = euler_ned_frd_to_enu_flu(r, p, y)
    return np.column_stack([r, p, y])


def _attitude(table: _Table, spec: dict, origin: str, keep, R_bs, t: np.ndarray):
    where = f"{origin} [attitude]"
    euler = _angles(table, spec, origin, where, "frame")
    if euler is None:
        return None
    euler = euler[keep]
    if _choice(spec, "of", ("sensor", "body"), "body", where) == "sensor":
        # R_world_body = R_world_sensor R_body_sensor^T
        euler = _euler_of(align.rotation_matrices(euler) @ R_bs.T)
    ok = np.isfinite(euler).all(axis=1)
    return nav_track(t[ok], euler=euler[ok], name=spec.get("name", "attitude"))


def _pos_std(spec: dict, where: str, n: int) -> tuple[np.ndarray | None, str | None]:
    if "pos_std_m" in spec:
        s = spec["pos_std_m"]
        if (
            not isinstance(s, list)
            or len(s) != 3
            or not all(isinstance(v, int | float) and v >= 0 for v in s)
        ):
            raise LogError(f"{where}: pos_std_m must be [east, north, up] standard deviations [m]")
        return np.tile(np.asarray(s, dtype=float), (n, 1)), "pos_std_m"
    if "receiver" in spec:
        name = spec["receiver"]
        if name not in RECEIVERS:
            raise LogError(f"{where}: receiver {name!r} is not one of {', '.join(RECEIVERS)}")
        h, v, ppm = RECEIVERS[name]
        base_m = float(spec.get("baseline_km", 1.0)) * 1e3
        h, v = h + ppm * 1e-6 * base_m, v + ppm * 1e-6 * base_m
        return np.tile([h, h, v], (n, 1)), f"{name} datasheet, baseline {base_m / 1e3:g} km"
    return None, None


def _reference(table: _Table, spec: dict, origin: str, meta: dict):
    """(raw-clock time [s], NavTrack with the same times, has-attitude) of a reference."""
    where = f"{origin} [reference]"
    t = table.time(spec, where, origin)
    pos = table.columns(spec, "position", origin)
    pos = pos * _unit(spec, "position_unit", LENGTH_UNITS, "m", where)
    if _choice(spec, "position_frame", ("NED", "ENU"), "ENU", where) == "NED":
        pos = ned_to_enu(pos)
    euler = _angles(table, spec, origin, where, "attitude_frame")
    keep, empty, dup = _rows(t, pos)
    if keep.sum() < 3:
        raise LogError(f"{table.label} has fewer than 3 complete reference rows")
    t, pos = t[keep], pos[keep]
    euler = None if euler is None else euler[keep]
    vel_spec = spec.get("velocity", "differentiate")
    if vel_spec == "differentiate":
        # second-order central differences (one-sided at the ends) of the position
        vel = np.gradient(pos, t, axis=0)
    else:
        vel = table.columns(spec, "velocity", origin)[keep]
        if _choice(spec, "velocity_frame", ("NED", "ENU"), "ENU", where) == "NED":
            vel = ned_to_enu(vel)
    std, std_source = _pos_std(spec, where, t.size)
    info = {
        "rows_dropped": {"empty_cells": empty, "repeated_time": dup},
        "pos_std_source": std_source,
    }
    if std is not None:
        info["pos_std_m"] = [round(float(v), 4) for v in std[0]]
    if "speed" in spec:
        speed = table.column(spec["speed"], "speed", origin)[keep]
        diff = np.hypot(vel[:, 0], vel[:, 1]) - speed
        info["speed_check_rms_mps"] = round(float(np.sqrt(np.nanmean(diff**2))), 4)
    info["velocity"] = (
        "central differences of the position" if vel_spec == "differentiate" else "columns"
    )
    meta["reference"] = info
    track = nav_track(t, pos, vel, euler, std, name=spec.get("name", "reference"))
    return track, euler is not None


def _gnss(table: _Table, spec: dict, origin: str, imu_spec: dict, t0: float):
    where = f"{origin} [gnss]"
    t = table.time(spec if "time" in spec else imu_spec, where, origin)
    lla = np.column_stack([table.column(spec.get(k), k, origin) for k in ("lat", "lon", "alt")])
    opt = {}
    for k in ("fix_type", "num_sats", "hdop", "vdop", "eph", "epv"):
        opt[k] = table.column(spec[k], k, origin) if k in spec else np.full(t.size, np.nan)
    if "fix_type" not in spec:
        opt["fix_type"] = np.full(t.size, float(FIX_3D))  # a row with a position is a fix
    vel = np.full((t.size, 3), np.nan)
    if "velocity" in spec:
        vel = table.columns(spec, "velocity", origin)
        if _choice(spec, "velocity_frame", ("NED", "ENU"), "ENU", where) == "NED":
            vel = ned_to_enu(vel)
    keep, _, _ = _rows(t, lla)
    if not keep.any():
        return None, None
    t, lla, vel = t[keep], lla[keep], vel[keep]
    opt = {k: v[keep] for k, v in opt.items()}
    first = np.nonzero(opt["fix_type"] >= FIX_3D)[0]
    origin_lla = None if first.size == 0 else tuple(float(v) for v in lla[first[0]])
    pos = np.full(lla.shape, np.nan)
    if origin_lla is not None:
        pos = geodetic_to_local(lla, Home(*origin_lla))
    fixes = GnssFixes(
        t - t0, pos, lla, vel, opt["fix_type"], opt["num_sats"], opt["hdop"], opt["vdop"],
        opt["eph"], opt["epv"], np.full(t.size, np.nan), name=spec.get("name", "gnss"),
    )  # fmt: skip
    return fixes, origin_lla


# ----------------------------------------------------------------------------- alignment
def _align(imu: tuple, ref: NavTrack, has_att: bool, imu_spec: dict, ref_spec: dict,
           labels: tuple[str, str], meta: dict, origin: str):  # fmt: skip
    """The reference-to-IMU clock offset [s] and the sensor-to-body rotation: estimated from
    the data where the map asks for it (:mod:`.align`), else the map's values.

    ``imu`` is (raw time [s], accel, gyro) in the sensor's FLU axes."""
    t, acc, gyr = imu
    R_bs = _mount_matrix(imu_spec, f"{origin} [imu]")
    offset = ref_spec.get("time_offset_s", 0.0)
    if not isinstance(offset, int | float):
        raise LogError(f"{origin} [reference]: time_offset_s must be a number [s]")
    offset = float(offset)
    info: dict[str, Any] = {"time_offset_s": offset, "time_offset_source": "map"}
    meta["alignment"] = info
    if not has_att:
        info["note"] = "not estimated: the reference has no attitude"
        return offset, R_bs
    ok = np.isfinite(ref.euler_rad).all(axis=1)
    rt, reul, rpos = ref.time_s[ok], ref.euler_rad[ok], ref.pos_world_m[ok]
    if ref_spec.get("estimate_time_offset", False):
        max_off = float(ref_spec.get("max_time_offset_s", 1.5))
        try:
            est = align.estimate_time_offset(t, gyr, rt, reul, max_offset_s=max_off)
        except ValueError as err:
            raise LogError(f"{labels[0]} does not overlap the IMU of {labels[1]}: {err}") from None
        if not est.peak_correlation >= MIN_MATCH_CORRELATION:
            raise LogError(
                f"{labels[0]} does not match the IMU of {labels[1]}: the angular-rate norms "
                f"correlate at most {est.peak_correlation:.2f} (offset {est.offset_s:+.3f} s "
                f"within +-{max_off:g} s); a matching track gives over {MIN_MATCH_CORRELATION}"
            )
        offset = float(est.offset_s)
        info.update(
            time_offset_s=offset,  # unrounded: the value applied to the reference
            time_offset_source="estimated: peak of the gyro-norm cross-correlation",
            time_offset_peak_correlation=round(est.peak_correlation, 5),
            time_offset_correlation_at_zero=round(est.correlation_at_zero, 5),
            time_offset_intervals=est.intervals,
        )
    if imu_spec.get("estimate_mount", False):
        try:
            m = align.estimate_mount(t, gyr, acc, rt, reul, rpos, offset_s=offset)
        except ValueError as err:
            raise LogError(f"{labels[0]}: the IMU mount cannot be estimated: {err}") from None
        R_bs = m.rotation
        info.update(
            mount_deg=[round(v, 3) for v in (m.roll_deg, m.pitch_deg, m.yaw_deg)],
            mount_source="estimated: Wahba fit of gyro to reference rates, mean specific force",
            mount_gyro_only_deg=[round(v, 3) for v in m.gyro_only_deg],
            mount_gravity_residual_deg=round(m.gravity_residual_deg, 3),
            mount_gyro_residual_radps=[round(v, 4) for v in m.gyro_residual_radps],
        )
    else:
        info["mount_deg"] = [round(float(v), 3) for v in np.degrees(align.euler_from_matrix(R_bs))]
        info["mount_source"] = "map"
    raw = align.rate_correlation(t, gyr, rt, reul)
    done = align.rate_correlation(t, gyr, rt, reul, offset_s=offset, rotation=R_bs)
    info["rate_correlation_unaligned"] = [round(float(v), 4) for v in raw]
    info["rate_correlation_aligned"] = [round(float(v), 4) for v in done]
    return offset, R_bs


# ---------------------------------------------------------------------------------- read
def read(
    path: str | os.PathLike,
    truth: str | os.PathLike | None = None,
    layout: str = "csv",
    column_map=None,
) -> FlightLog:
    """Read a CSV dataset through a column map (the module docstring describes the map).

    Parameters
    ----------
    path : path
        The CSV with the IMU columns.
    truth : path, optional
        The reference track's CSV (the map's ``[reference]`` with ``source = "truth"``).
    layout : str
        ``"csv"`` (a ``column_map`` is needed) or ``"ansfl"`` (the built-in map by default).
    column_map : path or dict, optional

    Returns
    -------
    FlightLog
        The IMU in the body frame FLU (the mount applied), on the IMU file's clock shifted so
        that its first row is at 0; the reference moved onto that clock by the (estimated)
        offset. ``metadata["alignment"]`` records the offset, the mount and how well the
        aligned gyro matches the reference's rates.
    """
    p = Path(path)
    cmap, origin = load_column_map(column_map, layout)
    name = str(cmap.get("name", layout if column_map is None else "custom"))
    table = _Table(p, "CSV log")
    meta: dict[str, Any] = {"column_map": origin, "description": cmap.get("description")}
    imu_spec = cmap["imu"]
    t_raw, acc_s, gyr_s, keep = _imu_stream(table, imu_spec, origin, meta)
    t0 = float(t_raw[0])
    R_bs = _mount_matrix(imu_spec, f"{origin} [imu]")
    reference = None
    ref_spec = cmap.get("reference")
    if ref_spec is None and truth is not None:
        raise LogError(f"{origin} has no [reference] section to read {str(truth)!r} with")
    if ref_spec is not None:
        source = _choice(ref_spec, "source", ("truth", "same"), "truth", f"{origin} [reference]")
        ref_table = table if source == "same" else None
        if source == "truth" and truth is not None:
            ref_table = _Table(Path(truth), "reference track")
        if ref_table is not None:
            track, has_att = _reference(ref_table, ref_spec, origin, meta)
            labels = (ref_table.label, table.label)
            offset, R_bs = _align(
                (t_raw, acc_s, gyr_s), track, has_att, imu_spec, ref_spec, labels, meta, origin
            )
            reference = replace(track, time_s=track.time_s + offset - t0)
    imu = ImuSamples(
        t_raw - t0, acc_s @ R_bs.T, gyr_s @ R_bs.T, name=imu_spec.get("name", "imu"), kind="sample"
    )
    attitude = None
    if "attitude" in cmap:
        attitude = _attitude(table, cmap["attitude"], origin, keep, R_bs, t_raw - t0)
    if attitude is not None and reference is not None:
        meta["attitude_minus_reference_deg"] = _attitude_vs_reference(attitude, reference)
    gnss, g_origin = None, None
    if "gnss" in cmap:
        gnss, g_origin = _gnss(table, cmap["gnss"], origin, imu_spec, t0)
    return FlightLog(
        path=str(p),
        format=f"csv:{name}",
        imu=(imu,),
        gnss=gnss,
        attitude=attitude,
        reference=reference,
        origin=g_origin,
        time_origin_s=t0,
        gaps=find_gaps(imu.time_s),
        metadata=meta,
    )


def _attitude_vs_reference(att: NavTrack, ref: NavTrack) -> dict | None:
    """Mean and spread of (device attitude - reference attitude) per Euler angle [deg], at the
    reference's times: how far a device's own orientation filter can be trusted (the Xsens
    DOT's yaw is not referenced to north the way the aircraft's compass heading is)."""
    ok = np.isfinite(ref.euler_rad).all(axis=1)
    ok &= (ref.time_s >= att.time_s[0]) & (ref.time_s <= att.time_s[-1])
    if ok.sum() < 3:
        return None
    d = np.empty((int(ok.sum()), 3))
    for j in range(3):
        a = np.interp(ref.time_s[ok], att.time_s, np.unwrap(att.euler_rad[:, j]))
        d[:, j] = np.angle(np.exp(1j * (a - ref.euler_rad[ok, j])))
    d = np.degrees(d)
    return {
        "mean": [round(float(v), 3) for v in d.mean(axis=0)],
        "std": [round(float(v), 3) for v in d.std(axis=0)],
    }


def attach_reference(log: FlightLog, truth_path: str | os.PathLike, column_map=None) -> FlightLog:
    """``log`` with a reference track read from ``truth_path`` through the ``[reference]``
    section of ``column_map`` (the ANSFL ground-truth layout by default).

    The log's IMU is already in the body frame, so only the clock offset is estimated (when
    the map asks for it and the reference has attitude), from the primary IMU's gyro; the
    reference's times are moved onto the log's clock by it. Without an attitude to compare,
    the reference's time column is taken as the log's clock plus ``time_offset_s``."""
    cmap, origin = load_column_map(column_map, "ansfl")
    spec = cmap.get("reference")
    if spec is None:
        raise LogError(f"{origin} has no [reference] section to read {str(truth_path)!r} with")
    table = _Table(Path(truth_path), "reference track")
    meta = dict(log.metadata)
    track, has_att = _reference(table, spec, origin, meta)
    imu = log.primary_imu
    offset, _ = _align(
        (imu.time_s, imu.accel_body_mps2, imu.gyro_body_radps), track, has_att,
        {"estimate_mount": False}, spec, (table.label, f"log {log.path!r}"), meta, origin,
    )  # fmt: skip
    return replace(log, reference=replace(track, time_s=track.time_s + offset), metadata=meta)
