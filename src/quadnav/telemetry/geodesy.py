"""Local frame to geodetic coordinates, for exports that need latitude and longitude.

quadnav's world frame (:mod:`quadnav.frames`) is a local East-North-Up tangent plane at a
*home* point: x east, y north, z up, in metres, origin at home -- the frame the GNSS geometry
model already uses (:mod:`quadnav.sensors.gnss`). The default home is the scenario's own
``[gnss]`` location (``latitude_deg``, ``longitude_deg``, ``height_m``: where its satellite sky
is computed), so an exported flight sits under the sky it was flown with. The conversion goes
through Earth-centred, Earth-fixed coordinates on the WGS-84 ellipsoid, so it is exact at any
distance (no flat-Earth approximation). Home's height is taken as given (the exports report
it as altitude AMSL; the geoid is not modelled), so altitudes are home height + z.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..sensors.gnss import ecef_to_enu_matrix, geodetic_to_ecef

#: WGS-84 semi-major axis [m] and flattening (as :mod:`quadnav.sensors.gnss`).
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


class Home(NamedTuple):
    """Where the local frame's origin is: latitude and longitude [deg, WGS-84], altitude [m]."""

    lat_deg: float
    lon_deg: float
    alt_m: float


def scenario_home(scenario) -> Home:
    """The default home of a scenario's exports: its ``[gnss]`` location."""
    g = scenario.gnss
    return Home(float(g.latitude_deg), float(g.longitude_deg), float(g.height_m))


def as_home(home, scenario=None) -> Home:
    """A :class:`Home` from a ``Home``, a ``(lat_deg, lon_deg[, alt_m])`` tuple (the altitude
    defaults to the scenario's, else 0), or ``None``: the scenario's :func:`scenario_home`."""
    if home is None:
        if scenario is None:
            raise ValueError("home is needed without a scenario")
        return scenario_home(scenario)
    vals = tuple(float(v) for v in home)
    if len(vals) == 2:
        vals = (*vals, scenario_home(scenario).alt_m if scenario is not None else 0.0)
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


def local_to_geodetic(enu_m: np.ndarray, home: Home) -> np.ndarray:
    """(N, 3) latitude [deg], longitude [deg], altitude [m] of local ENU points (N, 3) [m].

    ECEF to geodetic by Newton iteration on the latitude (converges to well below a micrometre
    in four steps for points near the surface).
    """
    enu = np.atleast_2d(np.asarray(enu_m, dtype=np.float64))
    origin = geodetic_to_ecef(home.lat_deg, home.lon_deg, home.alt_m)
    ecef = origin + enu @ ecef_to_enu_matrix(home.lat_deg, home.lon_deg)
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


def geodetic_to_local(lla: np.ndarray, home: Home) -> np.ndarray:
    """Inverse of :func:`local_to_geodetic`: (N, 3) local ENU [m] of (lat [deg], lon [deg],
    alt [m]) rows."""
    lla = np.atleast_2d(np.asarray(lla, dtype=np.float64))
    origin = geodetic_to_ecef(home.lat_deg, home.lon_deg, home.alt_m)
    ecef = _geodetic_to_ecef(np.radians(lla[:, 0]), np.radians(lla[:, 1]), lla[:, 2])
    return (ecef - origin) @ ecef_to_enu_matrix(home.lat_deg, home.lon_deg).T


def euler_enu_flu_to_ned_frd(roll, pitch, yaw):
    """quadnav's ZYX Euler angles (body x forward, y left, z up in an east-north-up world)
    as MAVLink's (body forward-right-down in a north-east-down world) [rad]: roll stays,
    pitch changes sign, yaw becomes ``pi/2 - yaw`` (from north, clockwise), wrapped to
    [-pi, pi)."""
    yaw_ned = np.mod(math.pi / 2 - np.asarray(yaw) + math.pi, 2 * math.pi) - math.pi
    return np.asarray(roll), -np.asarray(pitch), yaw_ned


def quaternion_from_euler(roll, pitch, yaw) -> np.ndarray:
    """(N, 4) unit quaternions (w, x, y, z) of ZYX Euler angles [rad]: ``qz(yaw) qy(pitch)
    qx(roll)``, the rotation ``Rz Ry Rx`` (MAVLink's and PX4's ``matrix::Eulerf``
    convention)."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.column_stack(
        [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
    )  # fmt: skip


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """(N, 3) east-north-up vectors as north-east-down."""
    v = np.atleast_2d(v)
    return np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])
