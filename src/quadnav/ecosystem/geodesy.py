"""Local frame to geodetic coordinates, for exports that need latitude and longitude.

quadnav's world frame (:mod:`quadnav.frames`) is read as a local East-North-Up tangent plane
at a *home* point: x east, y north, z up, in metres, origin at home. The conversion goes
through Earth-centred, Earth-fixed coordinates on the WGS-84 ellipsoid, so it is exact at any
distance (no flat-Earth approximation). Home's altitude is taken as given (the exports call it
AMSL); the geoid is not modelled, so heights are simply home altitude + z.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

#: WGS-84 semi-major axis [m] and flattening.
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


class Home(NamedTuple):
    """Where the local frame's origin is: latitude and longitude [deg, WGS-84], altitude [m]."""

    lat_deg: float
    lon_deg: float
    alt_m: float


#: Default home: PX4's simulation default (Zurich, 488 m), so a replayed log lands where users
#: of PX4's and ArduPilot's tools are used to seeing a simulated vehicle.
DEFAULT_HOME = Home(47.397742, 8.545594, 488.0)


def as_home(home) -> Home:
    """A :class:`Home` from ``None`` (the default), a ``Home`` or a ``(lat, lon[, alt])`` tuple."""
    if home is None:
        return DEFAULT_HOME
    vals = tuple(float(v) for v in home)
    if len(vals) == 2:
        vals = (*vals, DEFAULT_HOME.alt_m)
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"home must be (lat_deg, lon_deg[, alt_m]), got {home!r}")
    if not -90.0 < vals[0] < 90.0 or not -180.0 <= vals[1] <= 180.0:
        raise ValueError(
            f"home latitude must be in (-90, 90) and longitude in [-180, 180]: {home!r}"
        )
    return Home(*vals)


def _geodetic_to_ecef(lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(N, 3) ECEF [m] of latitudes and longitudes [rad] and ellipsoidal heights [m]."""
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    return np.column_stack(
        [
            (n + h) * np.cos(lat) * np.cos(lon),
            (n + h) * np.cos(lat) * np.sin(lon),
            (n * (1.0 - WGS84_E2) + h) * np.sin(lat),
        ]
    )


def _enu_axes(lat0: float, lon0: float) -> np.ndarray:
    """Rows: the east, north and up unit vectors at (lat0, lon0) [rad], in ECEF."""
    sl, cl = math.sin(lat0), math.cos(lat0)
    so, co = math.sin(lon0), math.cos(lon0)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def local_to_geodetic(enu_m: np.ndarray, home: Home = DEFAULT_HOME) -> np.ndarray:
    """(N, 3) latitude [deg], longitude [deg], altitude [m] of local ENU points (N, 3) [m].

    ECEF to geodetic by Newton iteration on the latitude (converges to well below a micrometre
    in four steps for points near the surface).
    """
    enu = np.atleast_2d(np.asarray(enu_m, dtype=np.float64))
    lat0, lon0 = math.radians(home.lat_deg), math.radians(home.lon_deg)
    origin = _geodetic_to_ecef(np.array([lat0]), np.array([lon0]), np.array([home.alt_m]))[0]
    ecef = origin + enu @ _enu_axes(lat0, lon0)
    x, y, z = ecef[:, 0], ecef[:, 1], ecef[:, 2]
    p = np.hypot(x, y)
    lon = np.arctan2(y, x)
    lat = np.arctan2(z, p * (1.0 - WGS84_E2))
    for _ in range(5):
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    h = p / np.cos(lat) - n
    return np.column_stack([np.degrees(lat), np.degrees(lon), h])


def geodetic_to_local(lla: np.ndarray, home: Home = DEFAULT_HOME) -> np.ndarray:
    """Inverse of :func:`local_to_geodetic`: (N, 3) local ENU [m] of (lat [deg], lon [deg],
    alt [m]) rows."""
    lla = np.atleast_2d(np.asarray(lla, dtype=np.float64))
    lat0, lon0 = math.radians(home.lat_deg), math.radians(home.lon_deg)
    origin = _geodetic_to_ecef(np.array([lat0]), np.array([lon0]), np.array([home.alt_m]))[0]
    ecef = _geodetic_to_ecef(np.radians(lla[:, 0]), np.radians(lla[:, 1]), lla[:, 2])
    return (ecef - origin) @ _enu_axes(lat0, lon0).T


def euler_enu_flu_to_ned_frd(roll, pitch, yaw):
    """quadnav's ZYX Euler angles (body x forward, y left, z up in an east-north-up world)
    as MAVLink's (body forward-right-down in a north-east-down world) [rad]: roll stays,
    pitch changes sign, yaw becomes ``pi/2 - yaw`` (from north, clockwise), wrapped to
    [-pi, pi)."""
    yaw_ned = np.mod(math.pi / 2 - np.asarray(yaw) + math.pi, 2 * math.pi) - math.pi
    return np.asarray(roll), -np.asarray(pitch), yaw_ned


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """(N, 3) east-north-up vectors as north-east-down."""
    v = np.atleast_2d(v)
    return np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])
