"""The neutral in-memory form of a flight log: :class:`FlightLog`.

Every reader (ArduPilot DataFlash, PX4 ULog, CSV datasets with a column map) lands here, and
everything that consumes a real flight (the replay, the ULog writer's round trip, the review)
reads only this form. One set of conventions, stated once:

* **Frames.** World: local East-North-Up tangent plane at :attr:`FlightLog.origin` (x east,
  y north, z up [m]; :mod:`quadnav.frames`, :mod:`quadnav.telemetry.geodesy`). Body:
  forward-left-up (x forward, y left, z up). Euler angles: quadnav's ZYX (roll, pitch, yaw)
  of the body in that world, yaw from east, anticlockwise [rad]. Autopilots log NED / FRD:
  the readers convert with :func:`ned_to_enu`, :func:`frd_to_flu` and
  :func:`euler_ned_frd_to_enu_flu` (each tested both ways against its inverse).
* **Units.** SI everywhere: s, m, m/s, m/s^2 (specific force, +g upward at rest), rad,
  rad/s, Pa, uT for the magnetic field (as :mod:`quadnav.sensors.magnetometer`).
* **One clock.** Every ``time_s`` is seconds on the log's own time base (the autopilot's boot
  clock for ArduPilot and PX4, the dataset's time column for CSV), shifted so that the first
  IMU sample is at 0; :attr:`FlightLog.time_origin_s` is that shift, in the log's raw clock.
  A stream's samples keep their own timestamps (no resampling here).

Arrays are float64 and C-contiguous; a value a log does not carry is NaN (never zero).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..validation import ScenarioError

#: GNSS fix types as in MAVLink's ``GPS_FIX_TYPE`` (ArduPilot's ``GPS.Status`` and PX4's
#: ``fix_type`` use the same numbering): 0-1 no fix, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed.
FIX_NONE, FIX_2D, FIX_3D, FIX_DGPS, FIX_RTK_FLOAT, FIX_RTK_FIXED = 0, 2, 3, 4, 5, 6


class LogError(ScenarioError):
    """A log that cannot be read or used: one line naming the file and the problem."""

    def __init__(self, message: str):
        super().__init__("", message)


# ------------------------------------------------------------------------ frame conversions
def ned_to_enu(v) -> np.ndarray:
    """(..., 3) north-east-down vectors as east-north-up: ``(e, n, u) = (y, x, -z)``."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(v) -> np.ndarray:
    """(..., 3) east-north-up vectors as north-east-down (the inverse of :func:`ned_to_enu`)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def frd_to_flu(v) -> np.ndarray:
    """(..., 3) forward-right-down body vectors as forward-left-up: ``(x, -y, -z)``
    (its own inverse)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


flu_to_frd = frd_to_flu


def _wrap(a):
    return np.mod(np.asarray(a, dtype=float) + math.pi, 2.0 * math.pi) - math.pi


def euler_ned_frd_to_enu_flu(roll, pitch, yaw):
    """Autopilot Euler angles (FRD body in a NED world, yaw from north, clockwise) [rad] as
    quadnav's (FLU body in an ENU world, yaw from east, anticlockwise): roll stays, pitch
    changes sign, ``yaw_enu = pi/2 - yaw_ned`` wrapped to [-pi, pi).

    Exact: with ``T = diag(1, -1, -1)`` and ``M`` the NED-to-ENU swap, the FLU-to-ENU rotation
    is ``M R_ned T``, whose ZYX angles are these (tests/test_logs_frames.py checks the matrices)."""
    return (
        np.asarray(roll, dtype=float),
        -np.asarray(pitch, dtype=float),
        _wrap(math.pi / 2.0 - np.asarray(yaw, dtype=float)),
    )


def euler_enu_flu_to_ned_frd(roll, pitch, yaw):
    """The inverse of :func:`euler_ned_frd_to_enu_flu` (the same formulas: it is an
    involution)."""
    return euler_ned_frd_to_enu_flu(roll, pitch, yaw)


def quat_frd_ned_to_euler_enu_flu(q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 4) scalar-first quaternions of the FRD-to-NED rotation (PX4's
    ``vehicle_attitude.q``) as quadnav's ZYX angles [rad]."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return euler_ned_frd_to_enu_flu(roll, pitch, yaw)


# ------------------------------------------------------------------------------- streams
def _arr(a, shape_tail: tuple = ()) -> np.ndarray:
    out = np.ascontiguousarray(a, dtype=float)
    if out.shape[1:] != shape_tail:
        raise ValueError(f"expected shape (N, {', '.join(map(str, shape_tail))}), got {out.shape}")
    return out


def _nan(n: int, *tail: int) -> np.ndarray:
    return np.full((n, *tail), np.nan)


@dataclass(frozen=True, eq=False)
class ImuSamples:
    """One IMU's samples, body frame FLU.

    ``kind`` says what each sample is: ``"sample"`` a reading of the (low-pass filtered)
    signal at ``time_s`` (ArduPilot's ``IMU``, the ANSFL CSVs), or ``"mean"`` the mean over the
    interval that ends at ``time_s`` (PX4's ``sensor_combined``: delta angle and delta velocity
    divided by their integration time).
    """

    time_s: np.ndarray  # (N,) strictly increasing
    accel_body_mps2: np.ndarray  # (N, 3) specific force [m/s^2], FLU
    gyro_body_radps: np.ndarray  # (N, 3) angular rate [rad/s], FLU
    name: str = "imu"
    kind: str = "sample"

    def __post_init__(self):
        _check_stream(self, "time_s", ("accel_body_mps2", "gyro_body_radps"))

    @property
    def rate_hz(self) -> float:
        """Median sample rate [Hz]."""
        return _median_rate(self.time_s)


@dataclass(frozen=True, eq=False)
class GnssFixes:
    """GNSS receiver fixes: position in the world frame and what the receiver reports.

    ``eph_m``/``epv_m`` and ``speed_accuracy_mps`` are the receiver's own 1-sigma accuracy
    estimates (NaN where the log has none: the replay then derives a variance from
    ``hdop``/``vdop``, and says so). ``time_s`` is when the log stamped the fix; a receiver's
    fix is valid some latency earlier (:attr:`FlightLog.gnss_delay_s`).
    """

    time_s: np.ndarray  # (N,)
    pos_world_m: np.ndarray  # (N, 3) ENU from the origin
    lla: np.ndarray  # (N, 3) latitude [deg], longitude [deg], altitude AMSL [m]
    vel_world_mps: np.ndarray  # (N, 3) ENU, NaN where not reported
    fix_type: np.ndarray  # (N,) MAVLink GPS_FIX_TYPE
    num_sats: np.ndarray  # (N,)
    hdop: np.ndarray  # (N,)
    vdop: np.ndarray  # (N,)
    eph_m: np.ndarray  # (N,) reported horizontal accuracy, 1 sigma [m]
    epv_m: np.ndarray  # (N,) reported vertical accuracy [m]
    speed_accuracy_mps: np.ndarray  # (N,) reported speed accuracy [m/s]
    name: str = "gnss"

    def __post_init__(self):
        _check_stream(
            self,
            "time_s",
            ("pos_world_m", "lla", "vel_world_mps"),
            ("fix_type", "num_sats", "hdop", "vdop", "eph_m", "epv_m", "speed_accuracy_mps"),
        )

    @property
    def has_3d_fix(self) -> np.ndarray:
        return self.fix_type >= FIX_3D


@dataclass(frozen=True, eq=False)
class Barometer:
    """Barometric altitude relative to the log's reference [m, up] and pressure [Pa]."""

    time_s: np.ndarray
    alt_m: np.ndarray  # (N,)
    pressure_pa: np.ndarray  # (N,) NaN where not logged
    name: str = "baro"

    def __post_init__(self):
        _check_stream(self, "time_s", (), ("alt_m", "pressure_pa"))


@dataclass(frozen=True, eq=False)
class Magnetometer:
    """Magnetic field in the body frame FLU [uT]."""

    time_s: np.ndarray
    field_body_uT: np.ndarray  # (N, 3)
    name: str = "mag"

    def __post_init__(self):
        _check_stream(self, "time_s", ("field_body_uT",))


@dataclass(frozen=True, eq=False)
class NavTrack:
    """A navigation solution or reference track: the autopilot's own estimate (``EKF1``,
    ``XKF1``, ``vehicle_local_position``), its attitude (``ATT``, ``vehicle_attitude``) or a
    dataset's ground truth (the ANSFL RTK track). Fields a source lacks are NaN.

    ``pos_std_m`` is the track's own 1-sigma error per axis where it is known (an RTK
    reference's), so that errors against it can be normalised with it.
    """

    time_s: np.ndarray
    pos_world_m: np.ndarray  # (N, 3) ENU
    vel_world_mps: np.ndarray  # (N, 3) ENU
    euler_rad: np.ndarray  # (N, 3) quadnav ZYX roll, pitch, yaw
    pos_std_m: np.ndarray  # (N, 3) NaN where unknown
    name: str = "track"

    def __post_init__(self):
        _check_stream(self, "time_s", ("pos_world_m", "vel_world_mps", "euler_rad", "pos_std_m"))


def nav_track(time_s, pos=None, vel=None, euler=None, pos_std=None, name="track") -> NavTrack:
    """A :class:`NavTrack` with NaN for every field not given."""
    t = np.ascontiguousarray(time_s, dtype=float)
    n = t.shape[0]

    def col(a):
        return _nan(n, 3) if a is None else _arr(a, (3,))

    return NavTrack(t, col(pos), col(vel), col(euler), col(pos_std), name)


# ------------------------------------------------------------------------------- the log
@dataclass(frozen=True, eq=False)
class FlightLog:
    """A real (or quadnav-written) flight in quadnav's frames, units and one clock.

    Attributes
    ----------
    path : str
        The file it was read from (the IMU file for a CSV dataset).
    format : str
        ``"ardupilot-dataflash"``, ``"px4-ulog"`` or ``"csv:<layout>"``.
    imu : tuple of ImuSamples
        Every IMU the log has; the first is the primary (the one the autopilot flew on).
    gnss : GnssFixes or None
    baro : Barometer or None
    mag : Magnetometer or None
    attitude : NavTrack or None
        The autopilot's attitude estimate (ArduPilot ``ATT``, PX4 ``vehicle_attitude``).
    estimate : NavTrack or None
        The autopilot's own navigation estimate (ArduPilot ``EKF1``/``NKF1``/``XKF1``, PX4
        ``vehicle_local_position`` with ``vehicle_attitude``).
    reference : NavTrack or None
        An independent reference track (RTK ground truth) where the log has one.
    origin : tuple (lat_deg, lon_deg, alt_m) or None
        Where the world frame's origin is on WGS-84 (the first 3D fix, or the log's own local
        origin); ``None`` for a dataset with no geodetic position.
    time_origin_s : float
        The log's raw clock at ``time_s = 0`` [s].
    gnss_delay_s : float
        How long before its timestamp a GNSS fix was valid [s] (ArduPilot ``EKF_POS_DELAY``
        / ``EK2_GPS_DELAY``, PX4 ``EKF2_GPS_DELAY``); 0 where the log does not say.
    gaps : tuple of (start_s, end_s)
        Intervals where the primary IMU has no samples for longer than a few periods.
    metadata : dict
        What else the reader learnt (firmware, vehicle, parameters it used, quirks found), as
        JSON-able values.
    """

    path: str
    format: str
    imu: tuple[ImuSamples, ...]
    gnss: GnssFixes | None = None
    baro: Barometer | None = None
    mag: Magnetometer | None = None
    attitude: NavTrack | None = None
    estimate: NavTrack | None = None
    reference: NavTrack | None = None
    origin: tuple[float, float, float] | None = None
    time_origin_s: float = 0.0
    gnss_delay_s: float = 0.0
    gaps: tuple[tuple[float, float], ...] = ()
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not self.imu:
            raise LogError(f"log {self.path!r} has no IMU samples; a replay needs an IMU")

    @property
    def primary_imu(self) -> ImuSamples:
        return self.imu[0]

    @property
    def duration_s(self) -> float:
        t = self.primary_imu.time_s
        return float(t[-1] - t[0])

    def summary(self) -> dict[str, Any]:
        """A short JSON-able description: streams, their sample counts and rates."""
        out: dict[str, Any] = {
            "path": self.path,
            "format": self.format,
            "duration_s": round(self.duration_s, 3),
            "imu": [
                {"name": s.name, "samples": int(s.time_s.size), "rate_hz": round(s.rate_hz, 2)}
                for s in self.imu
            ],
        }
        for name in ("gnss", "baro", "mag", "attitude", "estimate", "reference"):
            s = getattr(self, name)
            out[name] = (
                None
                if s is None
                else {
                    "name": s.name,
                    "samples": int(s.time_s.size),
                    "rate_hz": round(_median_rate(s.time_s), 2),
                }
            )
        out["origin"] = self.origin
        out["gnss_delay_s"] = self.gnss_delay_s
        out["gaps"] = [list(g) for g in self.gaps]
        return out


def after_gap(time_s: np.ndarray, factor: float = 5.0) -> np.ndarray:
    """(N,) bool: the samples that follow a gap, more than ``factor`` median periods after the
    one before them (none below three samples)."""
    t = np.asarray(time_s, dtype=float)
    out = np.zeros(t.size, dtype=bool)
    if t.size >= 3:
        dt = np.diff(t)
        out[1:] = dt > factor * float(np.median(dt))
    return out


def find_gaps(time_s: np.ndarray, factor: float = 5.0) -> tuple[tuple[float, float], ...]:
    """Intervals where consecutive samples are more than ``factor`` median periods apart."""
    t = np.asarray(time_s, dtype=float)
    return tuple((float(t[j - 1]), float(t[j])) for j in np.flatnonzero(after_gap(t, factor)))


def mask_runs(mask: np.ndarray, breaks: np.ndarray | None = None) -> list[tuple[int, int]]:
    """Index ranges ``[i0, i1)`` of the runs of ``True`` in ``mask``; a sample flagged in
    ``breaks`` (e.g. :func:`after_gap`) starts a new run even when the one before is in."""
    m = np.asarray(mask, dtype=bool)
    n = m.size
    if n == 0:
        return []
    cut = np.zeros(n, dtype=bool) if breaks is None else np.asarray(breaks, dtype=bool)
    start = m & (np.r_[True, ~m[:-1]] | cut)
    end = m & (np.r_[~m[1:], True] | np.r_[cut[1:], True])
    return [(int(i), int(j) + 1) for i, j in zip(np.flatnonzero(start), np.flatnonzero(end),
                                                  strict=True)]  # fmt: skip


def _median_rate(t: np.ndarray) -> float:
    if t.size < 2:
        return float("nan")
    med = float(np.median(np.diff(t)))
    return 1.0 / med if med > 0 else float("nan")


def _check_stream(obj, time_name: str, vec3: tuple[str, ...], scalars: tuple[str, ...] = ()):
    """Shapes and dtypes of a stream's arrays, made contiguous float64 in place."""
    t = np.ascontiguousarray(getattr(obj, time_name), dtype=float)
    if t.ndim != 1:
        raise ValueError(f"{type(obj).__name__}.{time_name} must be 1-D, got shape {t.shape}")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError(f"{type(obj).__name__}.{time_name} must be strictly increasing")
    object.__setattr__(obj, time_name, t)
    n = t.shape[0]
    for name in vec3:
        a = np.ascontiguousarray(getattr(obj, name), dtype=float)
        if a.shape != (n, 3):
            raise ValueError(f"{type(obj).__name__}.{name} must be ({n}, 3), got {a.shape}")
        object.__setattr__(obj, name, a)
    for name in scalars:
        a = np.ascontiguousarray(getattr(obj, name), dtype=float)
        if a.shape != (n,):
            raise ValueError(f"{type(obj).__name__}.{name} must be ({n},), got {a.shape}")
        object.__setattr__(obj, name, a)
