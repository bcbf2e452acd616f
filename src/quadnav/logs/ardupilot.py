"""ArduPilot DataFlash binary logs (``.bin``) into a :class:`~.flightlog.FlightLog`.

The file is indexed by pymavlink's DataFlash reader (:class:`pymavlink.DFReader.DFReader_binary`:
its ``FMT`` table and its per-type message offsets); the few message types a replay needs are
then unpacked all at once with numpy, straight from those offsets and the ``FMT`` layouts.
Measured on the 3 MB ``log171.bin`` (243 s, 53 000 messages of the types read): the index takes
0.3 s, the numpy unpacking 0.03 s, where pulling the same messages through pymavlink's
``recv_match(type=[...])`` takes 2.5 s (4.2 s with ``to_dict()``); the whole read about 0.35 s.

What is read, and how it lands in quadnav's frames and units (:mod:`.flightlog`):

* ``IMU``, ``IMU2``, ``IMU3`` -- or newer firmware's one ``IMU`` with an instance field ``I`` --
  ``GyrX/Y/Z`` [rad/s] and ``AccX/Y/Z`` [m/s^2] in the FRD body (ArduPilot logs them after
  the board rotation ``AHRS_ORIENTATION``), as FLU: ``(x, -y, -z)``. One filtered reading per
  sample (``kind="sample"``). The first is the primary.
* ``GPS`` (the first receiver; a second receiver's ``GPS2`` or ``GPS[1]`` is counted in
  ``metadata``): ``Status`` (MAVLink fix type), ``NSats``, ``HDop``, ``Lat``, ``Lng``, ``Alt``
  [m AMSL], ``Spd`` [m/s], ``GCrs`` [deg from north, clockwise] and ``VZ`` [m/s, **down
  positive**: in log171 it anticorrelates with the climb rate of ``Alt``, r = -0.91]. Velocity
  ENU: ``(Spd sin GCrs, Spd cos GCrs, -VZ)``. Accuracies from ``GPA`` (``VDop``, ``HAcc``,
  ``VAcc``, ``SAcc``) or, in 3.3-era u-blox logs, ``UBX3`` (``hAcc``, ``vAcc``, ``sAcc``),
  matched to the fix by boot time. Positions: ENU from the first 3D fix (the world origin),
  exact on WGS-84 (:func:`quadnav.telemetry.geodesy.geodetic_to_local`); NaN where the
  receiver had no fix. A fix is stamped with the message's boot-clock time (``TimeUS``, or
  ``T`` [ms] in old firmware), never ``TimeMS`` (GPS time of week there).
* ``BARO`` (``Alt`` [m above the boot reference], ``Press`` [Pa]); ``MAG`` (``MagX/Y/Z``
  [milligauss], 1 mG = 0.1 uT, FRD to FLU).
* ``ATT`` (``Roll``, ``Pitch``, ``Yaw`` [deg], FRD body in NED) as ``attitude``.
* The EKF's navigation estimate as ``estimate``: ``EKF1`` (EKF1, 3.3), else ``NKF1`` (EKF2),
  else ``XKF1`` (EKF3); with a core field ``C`` only core 0 (ArduPilot's first lane, the
  primary unless the log records a lane switch) is read. Position ``PN, PE, PD`` is relative
  to the EKF origin; it is moved into the GNSS world frame with the ``ORGN`` message when the
  log has one, else by the rule EKF1 follows (see :func:`_ekf_origin_shift`).
* ``PARM``: the GNSS delay the EKF compensates (``EKF_POS_DELAY``, ``EK2_GPS_DELAY``,
  ``EK3_GPS_DELAY`` [ms]) as ``gnss_delay_s``; ``MSG`` texts for the firmware version.

Timestamps: ``TimeUS`` [us] or, in old logs such as log171 (APM:Copter 3.3-dev), ``TimeMS``
[ms], on the autopilot's boot clock. Samples whose time does not increase are dropped (their
count per stream is in ``metadata["dropped_non_increasing"]``). A file cut in the middle
(e.g. a log copied while still being written) is read up to its last complete message and
flagged ``metadata["truncated"] = True``; a file with no complete IMU message is refused.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..telemetry.geodesy import Home, geodetic_to_local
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
    euler_ned_frd_to_enu_flu,
    find_gaps,
    frd_to_flu,
    nav_track,
    ned_to_enu,
)

__all__ = ["read", "sniff"]

HEAD = b"\xa3\x95"
FMT_ID = 0x80
_INSTALL = 'pip install "quadnav[logs]"'
#: struct codes of pymavlink's FORMAT_TO_STRUCT -> numpy little-endian dtypes
_NP_CODE = {
    "b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8",
    "Q": "<u8", "f": "<f4", "d": "<f8", "e": "<f2", "4s": "S4", "16s": "S16", "64s": "S64",
}  # fmt: skip
#: GNSS delay parameter [ms] of each estimator's message
_DELAY_PARAM = {"EKF1": "EKF_POS_DELAY", "NKF1": "EK2_GPS_DELAY", "XKF1": "EK3_GPS_DELAY"}
#: parameters recorded in metadata when the log has them
_PARAMS_KEPT = (
    "EKF_POS_DELAY", "EKF_VEL_DELAY", "EK2_GPS_DELAY", "EK3_GPS_DELAY", "AHRS_EKF_TYPE",
    "EKF_ENABLE", "EK2_ENABLE", "EK3_ENABLE", "AHRS_ORIENTATION", "INS_GYRO_FILTER",
    "INS_ACCEL_FILTER", "GPS_TYPE", "GPS_TYPE2",
)  # fmt: skip


def sniff(path: str | os.PathLike, head: bytes) -> bool:
    """Whether ``head`` (a file's first bytes) opens a DataFlash binary log: a message header
    ``0xA3 0x95`` with the ``FMT`` type ``0x80``, whose 4-byte name is printable ASCII."""
    if len(head) < 9 or head[:3] != HEAD + bytes([FMT_ID]):
        return False
    name = head[5:9].rstrip(b"\x00")
    return bool(name) and all(0x20 < c < 0x7F for c in name)


# ----------------------------------------------------------------------------- the index
@dataclass
class _Index:
    """What pymavlink's reader learnt about the file: formats by name, offsets by type."""

    data: bytes
    formats: dict  # name -> pymavlink DFFormat
    offsets: dict  # name -> np.ndarray of complete messages' offsets
    truncated: bool
    trailing_bytes: int
    corrupt_bytes: int  # bytes pymavlink skipped as not a message header


def _open_index(p: Path) -> _Index:
    try:
        from pymavlink import DFReader
    except ImportError:
        raise LogError(
            f"reading the ArduPilot log {str(p)!r} needs pymavlink: {_INSTALL}"
        ) from None
    with open(p, "rb") as fh:
        head = fh.read(4096)
    if not sniff(p, head):
        raise LogError(_not_dataflash(p, head))
    data = p.read_bytes()
    try:
        with _captured_output() as said:
            reader = DFReader.DFReader_binary(str(p))
    except Exception as err:  # pymavlink raises whatever its parser hit
        raise LogError(f"ArduPilot log {str(p)!r} cannot be parsed: {err}") from None
    try:
        formats, offsets, end = {}, {}, 0
        for mtype, fmt in reader.formats.items():
            if not reader.offsets[mtype]:
                continue
            offs = np.asarray(reader.offsets[mtype], dtype=np.int64)
            offs = offs[offs + fmt.len <= len(data)]  # the last one may be cut off
            if offs.size:
                end = max(end, int(offs[-1]) + fmt.len)
                if mtype != FMT_ID:
                    formats[fmt.name] = fmt
                    offsets[fmt.name] = offs
    finally:
        reader.close()
    tail = data[end:]
    # a header in the tail is a message that was cut off; other bytes are padding or garbage
    truncated = HEAD in tail[:512] and end < len(data)
    corrupt = sum(1 for line in said.getvalue().splitlines() if "bad header" in line)
    return _Index(data, formats, offsets, bool(truncated), len(tail), corrupt)


@contextlib.contextmanager
def _captured_output():
    """Collect what pymavlink prints while indexing (a "bad header" line per corrupt byte,
    thousands for a damaged file), at the file-descriptor level too: its fast indexer is
    compiled and writes with C stdio, which ``sys.stdout`` redirection does not see."""
    text = io.StringIO()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(1), os.dup(2)]
    except (OSError, AttributeError, ValueError):  # no real descriptors (embedded Python)
        with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
            yield text
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
                yield text
        finally:
            _flush_c_stdio()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            tmp.seek(0)
            text.write(tmp.read().decode("utf-8", "replace"))


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C library to flush (Windows)
        pass


def _not_dataflash(p: Path, head: bytes) -> str:
    if not head:
        return f"log {str(p)!r} is empty"
    if head.startswith(b"FMT,") or b"\nFMT," in head[:200]:
        return (
            f"log {str(p)!r} is a text DataFlash log; quadnav reads the binary .bin "
            "(convert with pymavlink's mavlogdump.py or download the .bin)"
        )
    return (
        f"log {str(p)!r} is not an ArduPilot DataFlash binary log (it does not start with "
        "the 0xA3 0x95 FMT header)"
    )


def _table(ix: _Index, name: str) -> dict[str, np.ndarray] | None:
    """Every complete message of type ``name`` as columns: numeric ones float64 with
    pymavlink's multipliers applied (``L`` 1e-7 deg, ``c``/``C``/``e``/``E`` 0.01), strings as
    ``bytes`` arrays. ``None`` if the log has no such message."""
    if name not in ix.formats:
        return None
    fmt = ix.formats[name]
    from pymavlink.DFReader import FORMAT_TO_STRUCT

    fields = []
    for col, ch in zip(fmt.columns, fmt.format, strict=False):
        fields.append((col, _NP_CODE[FORMAT_TO_STRUCT[ch][0]]))
    dtype = np.dtype(fields)
    if dtype.itemsize != fmt.len - 3:
        raise LogError(
            f"ArduPilot log: message {name} has length {fmt.len} but its format "
            f"{fmt.format!r} needs {dtype.itemsize + 3} bytes; the FMT table is corrupt"
        )
    raw = np.frombuffer(ix.data, dtype=np.uint8)
    rows = raw[ix.offsets[name][:, None] + 3 + np.arange(dtype.itemsize)]
    rec = np.ascontiguousarray(rows).view(dtype).ravel()
    out = {}
    for i, col in enumerate(fmt.columns):
        v = rec[col]
        if v.dtype.kind == "S":
            out[col] = v
            continue
        v = v.astype(np.float64)
        mul = fmt.msg_mults[i]
        if mul is not None:
            # dividing by 1e7 is exact where multiplying by 1e-7 is not (as pymavlink does)
            v = v / (1.0 / mul) if 0.0 < mul < 1.0 else v * mul
        out[col] = v
    return out


def _instances(tab: dict | None, name: str, field: str) -> list[tuple[str, dict]]:
    """A message split by its instance field (``I`` or ``C``), or the message itself."""
    if tab is None:
        return []
    if field not in tab:
        return [(name, tab)]
    out = []
    for k in np.unique(tab[field]):
        sel = tab[field] == k
        out.append((f"{name}[{int(k)}]", {c: v[sel] for c, v in tab.items()}))
    return out


def _boot_time(tab: dict, name: str, gps: bool = False) -> np.ndarray:
    """Boot-clock time [s] of a message: ``TimeUS`` [us], else ``TimeMS`` [ms] (``T`` for an
    old ``GPS``, whose ``TimeMS`` is the GPS time of week)."""
    if "TimeUS" in tab:
        return tab["TimeUS"] * 1e-6
    key = "T" if gps else "TimeMS"
    if key not in tab:
        raise LogError(f"ArduPilot log: message {name} has no boot-time field (TimeUS/{key})")
    return tab[key] * 1e-3


def _increasing(t: np.ndarray) -> np.ndarray:
    """Mask of samples later than every sample before them (drops repeats and steps back)."""
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    prev_max = np.maximum.accumulate(np.concatenate([[-np.inf], t[:-1]]))
    return t > prev_max


def _select(tab: dict, t: np.ndarray, label: str, dropped: dict) -> tuple[np.ndarray, dict]:
    keep = _increasing(t)
    if not keep.all():
        dropped[label] = int((~keep).sum())
    return t[keep], {c: v[keep] for c, v in tab.items()}


def _vec(tab: dict, prefix: str) -> np.ndarray:
    return np.column_stack([tab[prefix + a] for a in "XYZ"])


# ------------------------------------------------------------------------------- streams
def _read_imus(ix: _Index, dropped: dict, path: Path) -> tuple[tuple[ImuSamples, ...], float]:
    """Every IMU in FLU, on the clock that puts the primary's first sample at 0; and that
    first sample's boot time [s]."""
    tabs = []
    first = _table(ix, "IMU")
    if first is not None and "I" in first:
        tabs = _instances(first, "IMU", "I")
    else:
        for name in ("IMU", "IMU2", "IMU3"):
            tab = _table(ix, name)
            if tab is not None:
                tabs.append((name, tab))
    if not tabs:
        hint = " (the file ends mid-message: truncated?)" if ix.truncated else ""
        if ix.corrupt_bytes:
            hint += f" ({ix.corrupt_bytes} bytes are not DataFlash messages: corrupt?)"
        raise LogError(
            f"ArduPilot log {str(path)!r} has no IMU messages (IMU/IMU2/IMU3){hint}; "
            "a replay needs an IMU"
        )
    streams = []
    for name, tab in tabs:
        t, tab = _select(tab, _boot_time(tab, name), name, dropped)
        streams.append((name, t, tab))
    t0 = float(streams[0][1][0])
    out = []
    for name, t, tab in streams:
        gyro = frd_to_flu(_vec(tab, "Gyr"))
        accel = frd_to_flu(_vec(tab, "Acc"))
        out.append(ImuSamples(t - t0, accel, gyro, name=name, kind="sample"))
    return tuple(out), t0


def _accuracy(ix: _Index, t_fix: np.ndarray) -> dict[str, np.ndarray]:
    """Receiver accuracies per fix from ``GPA`` (newer firmware) or ``UBX3`` (3.3 u-blox),
    each matched to the fix with the nearest boot time within 50 ms; NaN where none."""
    n = t_fix.size
    out = {k: np.full(n, np.nan) for k in ("vdop", "eph", "epv", "sacc")}
    for name, keys in (
        ("GPA", {"vdop": "VDop", "eph": "HAcc", "epv": "VAcc", "sacc": "SAcc"}),
        ("UBX3", {"eph": "hAcc", "epv": "vAcc", "sacc": "sAcc"}),
    ):
        tabs = _instances(_table(ix, name), name, "I" if name == "GPA" else "Instance")
        if not tabs or n == 0:
            continue
        tab = tabs[0][1]
        ta = _boot_time(tab, name)
        j = _nearest(ta, t_fix)
        ok = np.abs(ta[j] - t_fix) <= 0.05
        for k, col in keys.items():
            out[k] = np.where(ok, tab[col][j], np.nan)
        return out
    return out


def _nearest(t: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Index into ``t`` (any order) of the sample nearest each time in ``at``."""
    order = np.argsort(t, kind="stable")
    ts = t[order]
    hi = np.clip(np.searchsorted(ts, at), 0, ts.size - 1)
    lo = np.clip(hi - 1, 0, ts.size - 1)
    pick = np.where(np.abs(ts[lo] - at) <= np.abs(ts[hi] - at), lo, hi)
    return order[pick]


def _read_gnss(ix: _Index, t0: float, dropped: dict, meta: dict):
    """The first receiver's fixes and the world origin (the first 3D fix), or (None, None)."""
    tabs = _instances(_table(ix, "GPS"), "GPS", "I")
    if len(tabs) > 1 or "GPS2" in ix.formats:
        meta["second_gnss_receiver_ignored"] = True
    if not tabs:
        return None, None
    name, tab = tabs[0]
    if "TimeUS" not in tab and "T" not in tab:
        meta["gnss_ignored"] = "GPS messages carry no boot-clock time (only GPS time of week)"
        return None, None
    meta["gnss_time_field"] = "TimeUS" if "TimeUS" in tab else "T (boot ms)"
    t, tab = _select(tab, _boot_time(tab, name, gps=True), name, dropped)
    fix = tab["Status"]
    has = fix >= FIX_2D
    lla = np.column_stack([tab["Lat"], tab["Lng"], tab["Alt"]])
    lla[~has] = np.nan
    i3 = np.nonzero(fix >= FIX_3D)[0]
    origin = None if i3.size == 0 else tuple(float(v) for v in lla[i3[0]])
    pos = np.full((t.size, 3), np.nan)
    if origin is not None:
        pos[has] = geodetic_to_local(lla[has], Home(*origin))
    crs = np.radians(tab["GCrs"])
    # ArduPilot's VZ is positive down (checked in log171 against the altitude's rate)
    vel = np.column_stack([tab["Spd"] * np.sin(crs), tab["Spd"] * np.cos(crs), -tab["VZ"]])
    vel[~has] = np.nan
    acc = _accuracy(ix, t)
    gnss = GnssFixes(
        time_s=t - t0, pos_world_m=pos, lla=lla, vel_world_mps=vel, fix_type=fix,
        num_sats=tab["NSats"], hdop=tab["HDop"], vdop=acc["vdop"], eph_m=acc["eph"],
        epv_m=acc["epv"], speed_accuracy_mps=acc["sacc"], name=name,
    )  # fmt: skip
    return gnss, origin


def _first_instance(ix: _Index, name: str, field: str = "I"):
    tabs = _instances(_table(ix, name), name, field)
    return tabs[0] if tabs else (None, None)


def _read_baro_mag(ix: _Index, t0: float, dropped: dict):
    baro = mag = None
    name, tab = _first_instance(ix, "BARO")
    if tab is not None:
        t, tab = _select(tab, _boot_time(tab, name), name, dropped)
        press = tab.get("Press", np.full(t.size, np.nan))
        baro = Barometer(t - t0, tab["Alt"], press, name=name)
    name, tab = _first_instance(ix, "MAG")
    if tab is not None:
        t, tab = _select(tab, _boot_time(tab, name), name, dropped)
        # milligauss to microtesla: 1 G = 100 uT
        mag = Magnetometer(t - t0, frd_to_flu(_vec(tab, "Mag") * 0.1), name=name)
    return baro, mag


def _euler(tab: dict) -> np.ndarray:
    """ArduPilot Euler angles [deg] (roll may run past 180 deg in an int16 centidegree field)
    as quadnav's [rad]."""
    roll = np.mod(np.radians(tab["Roll"]) + math.pi, 2 * math.pi) - math.pi
    r, p, y = euler_ned_frd_to_enu_flu(roll, np.radians(tab["Pitch"]), np.radians(tab["Yaw"]))
    return np.column_stack([r, p, y])


def _read_attitude(ix: _Index, t0: float, dropped: dict) -> NavTrack | None:
    tab = _table(ix, "ATT")
    if tab is None:
        return None
    t, tab = _select(tab, _boot_time(tab, "ATT"), "ATT", dropped)
    return nav_track(t - t0, euler=_euler(tab), name="ATT")


# ------------------------------------------------------------------------------ estimate
def _read_estimate(ix: _Index, t0: float, dropped: dict, gnss, origin, meta: dict):
    """The EKF's estimate (``EKF1``, else ``NKF1``, else ``XKF1`` core 0) in the GNSS world
    frame, and the message name it came from (``None, None`` without one)."""
    for name in ("EKF1", "NKF1", "XKF1"):
        tabs = _instances(_table(ix, name), name, "C")
        if tabs:
            break
    else:
        return None, None
    label, tab = tabs[0]  # np.unique sorts the cores: this is core 0
    t, tab = _select(tab, _boot_time(tab, label), label, dropped)
    pos = ned_to_enu(np.column_stack([tab["PN"], tab["PE"], tab["PD"]]))
    vel = ned_to_enu(np.column_stack([tab["VN"], tab["VE"], tab["VD"]]))
    shift, start, how = _ekf_origin_shift(ix, t - t0, pos, gnss, origin)
    pos = pos + shift
    if start > 0:
        # before it used GNSS the EKF logged exactly (0, 0): not a horizontal solution
        pos[:start, :2] = np.nan
    meta["estimate_source"] = label
    meta["ekf_origin"] = {"method": how, "shift_enu_m": [round(float(v), 4) for v in shift]}
    return nav_track(t - t0, pos, vel, _euler(tab), name=label), name


def _ekf_origin_shift(ix: _Index, t: np.ndarray, pos: np.ndarray, gnss, origin):
    """Where the EKF origin is in the GNSS world frame: ``(shift_enu_m, start_index, how)``.

    With an ``ORGN`` message (EKF origin, ``Type`` 0, newer firmware) the shift is that
    latitude, longitude and altitude in the world frame. Without one (EKF1 in 3.3) the rule of
    that filter is used: it sets its origin at the vehicle's GNSS position at the moment it
    starts fusing GNSS (``start``: its first sample whose horizontal position is not exactly
    0, 0) -- so the horizontal shift is the GNSS position interpolated at that moment -- and
    its height is relative to the barometer's zero at boot. Both that and the first 3D fix
    (the world origin) are taken on the ground before take-off, so the vertical shift is 0;
    the GNSS altitude noise of those moments (about a metre) remains in the comparison.
    """
    zero = np.zeros(3)
    if origin is None or gnss is None:
        return zero, 0, "none: no GNSS world origin; positions relative to the EKF origin"
    tab = _table(ix, "ORGN")
    if tab is not None and "Lat" in tab:
        sel = tab["Type"] == 0 if "Type" in tab else np.ones(tab["Lat"].size, dtype=bool)
        if sel.any():
            k = int(np.nonzero(sel)[0][0])
            lla = np.array([[tab["Lat"][k], tab["Lng"][k], tab["Alt"][k]]])
            return geodetic_to_local(lla, Home(*origin))[0], 0, "ORGN message"
    moving = np.nonzero((pos[:, 0] != 0.0) | (pos[:, 1] != 0.0))[0]
    ok = gnss.has_3d_fix
    if moving.size == 0 or ok.sum() < 2:
        return zero, 0, "none: the EKF never reported a horizontal position"
    k = int(moving[0])
    tg, at = gnss.time_s[ok], float(t[k])  # both on the log's clock
    shift = np.array(
        [np.interp(at, tg, gnss.pos_world_m[ok, 0]), np.interp(at, tg, gnss.pos_world_m[ok, 1]),
         0.0]
    )  # fmt: skip
    return shift, k, f"GNSS position when the EKF began using GNSS (t = {at:.2f} s)"


# -------------------------------------------------------------------------- text, params
def _strings(v: np.ndarray) -> list[str]:
    return [b.split(b"\x00", 1)[0].decode("utf-8", "replace").strip() for b in v]


def _parameters(ix: _Index) -> dict[str, float]:
    tab = _table(ix, "PARM")
    if tab is None:
        return {}
    # a parameter logged twice (changed in flight) keeps its first value, the one at boot
    out: dict[str, float] = {}
    for name, value in zip(_strings(tab["Name"]), tab["Value"], strict=True):
        out.setdefault(name, float(value))
    return out


def _firmware(ix: _Index) -> tuple[str | None, list[str]]:
    """The firmware version string (``VER.FWS``, else the first ``MSG`` naming a version) and
    the log's first text messages."""
    texts = []
    tab = _table(ix, "MSG")
    if tab is not None:
        texts = _strings(tab["Message"])
    ver = _table(ix, "VER")
    if ver is not None and "FWS" in ver and ver["FWS"].size:
        return _strings(ver["FWS"][:1])[0], texts[:20]
    version = re.compile(r"(Copter|Plane|Rover|Sub|Tracker|Blimp|ArduPilot)\S*\s+V?\d+\.\d+")
    for text in texts:
        if version.search(text):
            return text, texts[:20]
    return None, texts[:20]


def _gnss_delay(params: dict, estimator: str | None) -> tuple[float, str | None]:
    """The GNSS delay the EKF compensates [s], from its own parameter [ms]."""
    names = [_DELAY_PARAM[estimator]] if estimator in _DELAY_PARAM else []
    names += [n for n in _DELAY_PARAM.values() if n not in names]
    for name in names:
        if name in params and math.isfinite(params[name]):
            return params[name] / 1000.0, name
    return 0.0, None


# ---------------------------------------------------------------------------------- read
def read(path: str | os.PathLike) -> FlightLog:
    """Read an ArduPilot DataFlash binary log into a :class:`FlightLog` (see the module
    docstring for what is read and how it is converted).

    Raises
    ------
    LogError
        pymavlink missing, a file that is not a binary DataFlash log, a corrupt format table,
        or no complete IMU message.
    """
    p = Path(path)
    ix = _open_index(p)
    dropped: dict[str, int] = {}
    meta: dict = {}
    imus, t0 = _read_imus(ix, dropped, p)
    gnss, origin = _read_gnss(ix, t0, dropped, meta)
    baro, mag = _read_baro_mag(ix, t0, dropped)
    attitude = _read_attitude(ix, t0, dropped)
    estimate, estimator = _read_estimate(ix, t0, dropped, gnss, origin, meta)
    params = _parameters(ix)
    delay, delay_param = _gnss_delay(params, estimator)
    firmware, texts = _firmware(ix)
    first_imu = next(iter(ix.formats[n] for n in ("IMU", "IMU2", "IMU3") if n in ix.formats))
    meta.update(
        firmware=firmware,
        messages=texts,
        parameters={k: params[k] for k in _PARAMS_KEPT if k in params},
        gnss_delay_parameter=delay_param,
        time_field="TimeUS" if "TimeUS" in first_imu.columns else "TimeMS",
        dropped_non_increasing=dropped,
        truncated=ix.truncated,
        trailing_bytes=ix.trailing_bytes,
        corrupt_bytes_skipped=ix.corrupt_bytes,
        message_counts={k: int(v.size) for k, v in sorted(ix.offsets.items())},
        gnss_vz="GPS.VZ is down-positive; vel_world_mps[:, 2] = -VZ",
    )
    return FlightLog(
        path=str(p),
        format="ardupilot-dataflash",
        imu=imus,
        gnss=gnss,
        baro=baro,
        mag=mag,
        attitude=attitude,
        estimate=estimate,
        origin=origin,
        time_origin_s=t0,
        gnss_delay_s=delay,
        gaps=find_gaps(imus[0].time_s),
        metadata=meta,
    )
