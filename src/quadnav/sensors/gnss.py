"""GNSS from geometry: a synthetic sky, obstacles that block it, DOP and the resulting fix error.

Three layers, each usable on its own:

1. **Sky** (NumPy, up front). Constellations of circular Keplerian orbits in Walker patterns,
   propagated in an Earth-centred inertial frame and rotated into ECEF with the Earth's rotation
   (the two frames coincide at sky time 0). For a receiver at geodetic latitude/longitude
   (WGS-84) each satellite's azimuth (from north, clockwise towards east) and elevation (above the
   local horizontal) are computed per epoch (:func:`sky_track`). This is a plausible sky with
   the right orbit geometry, **not** the almanac of a date: slot phasing is a Walker
   approximation and the sky time origin is arbitrary.
2. **World** (frozen dataclasses, packed into an array). Buildings :class:`Box` and bridge
   decks :class:`Deck` as axis-aligned boxes in the local ENU world frame of
   :mod:`quadnav.frames` (x east, y north, z up, metres, ground at z = 0).
   :func:`line_of_sight_blocked` casts the ray from the receiver towards the satellite and tests
   it against every box with the slab method.
3. **Epoch** (compiled, for the simulation loop at the GNSS rate). :func:`gnss_epoch` keeps the
   satellites above the elevation mask whose line of sight is clear (or, with NLOS reception,
   that reach the receiver by a reflection), forms the geometry matrix ``G`` (row ``[-e, -n,
   -u, 1]`` per satellite, ``(e, n, u)`` the unit vector to it), computes
   ``H = (G^T G)^{-1}`` with a Cholesky factorisation and the DOPs::

       GDOP = sqrt(tr H), PDOP = sqrt(H_ee + H_nn + H_uu), HDOP = sqrt(H_ee + H_nn),
       VDOP = sqrt(H_uu),  TDOP = sqrt(H_tt),

   and the least-squares fix error for this epoch's pseudorange errors ``eps``:
   ``dx = H G^T eps`` (position part, ENU) -- and likewise for the velocity from range-rate
   errors. With independent range errors of standard deviation ``sigma_UERE`` the position error
   has covariance ``sigma_UERE^2 H``, so its horizontal RMS is ``HDOP sigma_UERE`` and its
   vertical standard deviation ``VDOP sigma_UERE``: the DOP scaling is exact, not a rule of
   thumb, and it follows the real geometry (a street canyon stretches the error across the
   street). Below ``min_satellites`` (at least 4: three position coordinates and the receiver
   clock) there is no fix. The receiver itself weights each satellite by its own error variance
   (multipath included, ``GNSSParams.weighting``): its fix is the weighted least-squares one,
   whose covariance ``(G^T W G)^-1`` it reports, with the multipath share apart
   (:func:`gnss_epoch`).

Multipath (simple, documented, seeded): a clear satellite whose ray passes within
``near_wall_distance_m`` of an obstacle (the ray meets the obstacle grown by that distance but not
the obstacle itself) gets an extra range error, a Gauss-Markov sequence per satellite of standard
deviation ``multipath_sigma_m``. It then enters the fix through the same ``H G^T``, so a few
near-wall satellites bias the fix, and more of them bias it more.
A receiver closer than ``near_wall_distance_m`` to an obstacle flags every clear satellite.

NLOS reception (``GNSSParams.nlos``, off by default): a blocked satellite is then tracked
through a single specular reflection off a vertical face of an obstacle when one exists
(:func:`nlos_reflection`), with a range error longer by the excess path ``2 d (u . n)`` (``d``
the receiver's distance from the face, ``u . n`` the cosine between the satellite direction and
the face's normal) and a range-rate error changed by its rate ``2 (n . v) (u . n)``, and
weaker by the reflection's loss (:func:`nlos_loss_db`: the face's Fresnel coefficients and the
antenna's rejection of the reversed circular polarisation). The receiver cannot tell a
reflection from its geometry: it weights such a satellite as a near-wall one, so its reported
covariance and RAIM weights leave the bias out, and RAIM, a C/N0 template mask
(``GNSSParams.cn0_mask_db``) and the filters' innovation tests have to find it. Without it a
blocked satellite is simply lost.

RAIM fault detection and exclusion (``GNSSParams.raim_fde``, off by default): when the fix
fails its chi-square test the satellite of the largest normalised residual is excluded and the
fix solved again, while the test fails and at least five satellites would remain
(:func:`_fde_solution`); the epoch then reports the final fix and how many were excluded.

Simplifications: one receiver clock for all constellations (no inter-system time offset); no
double bounce, no diffraction round an edge and no reflection off a roof or the ground; az/el
of the sky computed at the scenario's reference point (parallax over a flight of a few km is
below 1e-4 rad).

Sources of the constellation figures
-----------------------------------
* GPS: 6 orbital planes, inclination 55 deg, semi-major axis 26,560 km (period half a sidereal
  day, 11 h 58 min) -- IS-GPS-200 / the GPS Standard Positioning Service Performance Standard
  (baseline 24-slot constellation), as summarised in Wikipedia, "Global Positioning System";
  about 31 satellites are operational, so we put 5 in each plane (30).
* Galileo: Walker 24/3/1, inclination 56 deg, semi-major axis 29,600 km (period 14 h 05 min)
  -- Galileo OS SIS ICD; Wikipedia, "Galileo (satellite navigation)".
* GLONASS: 3 planes x 8, inclination 64.8 deg, semi-major axis 25,510 km (period 11 h 16 min)
  -- GLONASS ICD; Wikipedia, "GLONASS".
* Earth: WGS-84 semi-major axis 6378137 m, flattening 1/298.257223563, rotation rate
  7.2921151467e-5 rad/s, GM = 3.986004418e14 m^3/s^2 (NIMA TR8350.2).
"""

from __future__ import annotations

import cmath
import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit, jit_inline
from ..noise import gauss_markov_coefficients, gauss_markov_sequence, lane_normals, normal4
from ..validation import (
    ScenarioError,
    check_choice,
    check_int_range,
    check_nonnegative,
    check_positive,
    check_range,
    exact_number,
)

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
EARTH_RATE_RADPS = 7.2921151467e-5
EARTH_GM_M3PS2 = 3.986004418e14


# --------------------------------------------------------------------------------------------
# Sky


@dataclass(frozen=True)
class Constellation:
    """A Walker constellation of circular orbits ``T/P/F`` (T = planes x sats per plane).

    Plane ``p`` has right ascension of the ascending node ``raan_offset + p 360/P``; satellite
    ``j`` of plane ``p`` starts at argument of latitude ``u0 + j 360/S + p F 360/T``.

    Parameters
    ----------
    name : str
    n_planes : int
        P, the number of orbital planes.
    sats_per_plane : int
        S, satellites per plane.
    inclination_deg : float
    semi_major_axis_km : float
        Orbit radius [km]; the period follows from Kepler's third law.
    phasing : int
        Walker phasing factor F (0 <= F < P).
    raan_offset_deg, arg_lat_offset_deg : float
        Rotate the whole pattern (use to vary the sky between runs).
    """

    name: str
    n_planes: int
    sats_per_plane: int
    inclination_deg: float
    semi_major_axis_km: float
    phasing: int = 1
    raan_offset_deg: float = 0.0
    arg_lat_offset_deg: float = 0.0

    def __post_init__(self) -> None:
        check_int_range("n_planes", self.n_planes, 1, 60)
        check_int_range("sats_per_plane", self.sats_per_plane, 1, 60)
        check_range("inclination_deg", self.inclination_deg, 0.0, 180.0)
        check_range("semi_major_axis_km", self.semi_major_axis_km, 6600.0, 100000.0)
        check_int_range("phasing", self.phasing, 0, self.n_planes - 1)
        check_range("raan_offset_deg", self.raan_offset_deg, -360.0, 360.0)
        check_range("arg_lat_offset_deg", self.arg_lat_offset_deg, -360.0, 360.0)

    @property
    def n_sats(self) -> int:
        return self.n_planes * self.sats_per_plane

    @property
    def period_s(self) -> float:
        a = self.semi_major_axis_km * 1e3
        return 2.0 * math.pi * math.sqrt(a**3 / EARTH_GM_M3PS2)


def gps() -> Constellation:
    """GPS: 6 planes x 5, 55 deg, 26,560 km (period 11 h 58 min)."""
    return Constellation("gps", 6, 5, 55.0, 26560.0, phasing=1)


def galileo() -> Constellation:
    """Galileo: Walker 24/3/1, 56 deg, 29,600 km (period 14 h 05 min)."""
    return Constellation("galileo", 3, 8, 56.0, 29600.0, phasing=1, raan_offset_deg=20.0)


def glonass() -> Constellation:
    """GLONASS: 3 planes x 8, 64.8 deg, 25,510 km (period 11 h 16 min)."""
    return Constellation("glonass", 3, 8, 64.8, 25510.0, phasing=1, raan_offset_deg=40.0)


CONSTELLATIONS = {"gps": gps, "galileo": galileo, "glonass": glonass}


def satellite_positions_ecef(constellations, t_s) -> np.ndarray:
    """ECEF positions [m] of every satellite, shape ``(n_t, n_sats, 3)``, at sky times ``t_s``."""
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    blocks = []
    for c in constellations:
        a = c.semi_major_axis_km * 1e3
        n_mean = 2.0 * math.pi / c.period_s
        p = np.repeat(np.arange(c.n_planes), c.sats_per_plane)
        j = np.tile(np.arange(c.sats_per_plane), c.n_planes)
        raan = np.radians(c.raan_offset_deg + p * 360.0 / c.n_planes)
        u0 = np.radians(
            c.arg_lat_offset_deg + j * 360.0 / c.sats_per_plane + p * c.phasing * 360.0 / c.n_sats
        )
        inc = math.radians(c.inclination_deg)
        u = u0[np.newaxis, :] + n_mean * t[:, np.newaxis]  # (n_t, n_sat)
        # ECEF longitude of the node: the inertial RAAN minus the Earth's rotation angle
        lam = raan[np.newaxis, :] - EARTH_RATE_RADPS * t[:, np.newaxis]
        cu, su = np.cos(u), np.sin(u)
        cl, sl = np.cos(lam), np.sin(lam)
        ci, si = math.cos(inc), math.sin(inc)
        x = a * (cl * cu - sl * su * ci)
        y = a * (sl * cu + cl * su * ci)
        z = a * (su * si)
        blocks.append(np.stack([x, y, z], axis=-1))
    return np.concatenate(blocks, axis=1)


def geodetic_to_ecef(latitude_deg: float, longitude_deg: float, height_m: float) -> np.ndarray:
    """WGS-84 geodetic coordinates to ECEF [m]."""
    lat, lon = math.radians(latitude_deg), math.radians(longitude_deg)
    e2 = WGS84_F * (2.0 - WGS84_F)
    n = WGS84_A_M / math.sqrt(1.0 - e2 * math.sin(lat) ** 2)
    return np.array(
        [
            (n + height_m) * math.cos(lat) * math.cos(lon),
            (n + height_m) * math.cos(lat) * math.sin(lon),
            (n * (1.0 - e2) + height_m) * math.sin(lat),
        ]
    )


def ecef_to_enu_matrix(latitude_deg: float, longitude_deg: float) -> np.ndarray:
    """Rows are the local east, north and up unit vectors in ECEF."""
    lat, lon = math.radians(latitude_deg), math.radians(longitude_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


@dataclass(frozen=True)
class Sky:
    """Azimuth and elevation of every satellite at every epoch.

    Attributes
    ----------
    t_s : (n_t,) array
        Sky time of each epoch [s].
    az_rad, el_rad : (n_t, n_sats) arrays
        Azimuth from north, clockwise towards east, in [0, 2 pi); elevation above the local
        horizontal, in [-pi/2, pi/2] [rad]. Satellites below the horizon are included; the
        elevation mask is applied by :func:`gnss_epoch`.
    constellation : (n_sats,) int array
        Index into ``names`` of each satellite's constellation.
    names : tuple of str
    """

    t_s: np.ndarray
    az_rad: np.ndarray
    el_rad: np.ndarray
    constellation: np.ndarray
    names: tuple[str, ...]

    @property
    def n_sats(self) -> int:
        return self.az_rad.shape[1]

    def count_above(self, elevation_mask_deg: float) -> np.ndarray:
        """Satellites above the mask per epoch, open sky."""
        return np.sum(self.el_rad >= math.radians(elevation_mask_deg), axis=1)


def sky_track(constellations, latitude_deg: float, longitude_deg: float, height_m: float, t_s):
    """The :class:`Sky` seen from a receiver at the given WGS-84 position, at sky times ``t_s``."""
    check_range("latitude_deg", latitude_deg, -90.0, 90.0)
    check_range("longitude_deg", longitude_deg, -180.0, 360.0)
    check_range("height_m", height_m, -1000.0, 100000.0)
    constellations = tuple(constellations)
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    los = satellite_positions_ecef(constellations, t) - geodetic_to_ecef(
        latitude_deg, longitude_deg, height_m
    )
    enu = los @ ecef_to_enu_matrix(latitude_deg, longitude_deg).T
    rng = np.linalg.norm(enu, axis=-1)
    az = np.mod(np.arctan2(enu[..., 0], enu[..., 1]), 2.0 * math.pi)
    el = np.arcsin(np.clip(enu[..., 2] / rng, -1.0, 1.0))
    ids = np.concatenate([np.full(c.n_sats, i) for i, c in enumerate(constellations)])
    return Sky(t, az, el, ids.astype(np.int64), tuple(c.name for c in constellations))


def expected_visible_fraction(semi_major_axis_km: float, elevation_mask_deg: float) -> float:
    """Fraction of a uniformly spread constellation above the mask (spherical Earth).

    The visible cap has Earth-central half-angle ``lambda = arccos(R cos E / r) - E``; its share
    of the sphere is ``(1 - cos lambda) / 2``. A latitude-independent average: inclined
    constellations are denser near their inclination's latitude.
    """
    e = math.radians(elevation_mask_deg)
    lam = math.acos(6371.0 * math.cos(e) / semi_major_axis_km) - e
    return (1.0 - math.cos(lam)) / 2.0


# --------------------------------------------------------------------------------------------
# World

KIND_BOX = 0.0
KIND_DECK = 1.0
#: Columns of :func:`obstacle_array`.
OBSTACLE_COLUMNS = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max", "kind")


def _check_rect(o) -> None:
    for name in ("x_min", "x_max", "y_min", "y_max"):
        check_range(name, getattr(o, name), -1e6, 1e6)
    if o.x_min >= o.x_max:
        raise ScenarioError(
            "x_min", f"must be below x_max = {exact_number(o.x_max)}, got {exact_number(o.x_min)}"
        )
    if o.y_min >= o.y_max:
        raise ScenarioError(
            "y_min", f"must be below y_max = {exact_number(o.y_max)}, got {exact_number(o.y_min)}"
        )


@dataclass(frozen=True)
class Box:
    """A building: an axis-aligned box standing on the ground (z from 0 to ``height_m``), in the
    ENU world frame [m]."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    height_m: float

    def __post_init__(self) -> None:
        _check_rect(self)
        check_positive("height_m", self.height_m)
        check_range("height_m", self.height_m, 0.0, 10000.0)

    def row(self) -> tuple:
        return (self.x_min, self.x_max, self.y_min, self.y_max, 0.0, self.height_m, KIND_BOX)


@dataclass(frozen=True)
class Deck:
    """A bridge deck: a horizontal slab from ``bottom_m`` to ``top_m`` over an x-y rectangle, in
    the ENU world frame [m]. The space under it is open (a receiver there sees past its edges)."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    bottom_m: float
    top_m: float

    def __post_init__(self) -> None:
        _check_rect(self)
        check_range("bottom_m", self.bottom_m, 0.0, 10000.0)
        check_range("top_m", self.top_m, 0.0, 10000.0)
        if self.bottom_m >= self.top_m:
            raise ScenarioError(
                "bottom_m",
                f"must be below top_m = {exact_number(self.top_m)}, "
                f"got {exact_number(self.bottom_m)}",
            )

    def row(self) -> tuple:
        return (
            self.x_min,
            self.x_max,
            self.y_min,
            self.y_max,
            self.bottom_m,
            self.top_m,
            KIND_DECK,
        )


def obstacle_array(obstacles) -> np.ndarray:
    """Pack boxes and decks into the ``(m, 7)`` float array the compiled code reads.

    Columns are :data:`OBSTACLE_COLUMNS`; ``kind`` is 0 for a box, 1 for a deck. An empty world
    gives shape ``(0, 7)``.
    """
    rows = []
    for i, o in enumerate(obstacles):
        if not isinstance(o, (Box, Deck)):
            raise ScenarioError(f"obstacles[{i}]", f"must be a Box or a Deck, got {o!r}")
        rows.append(o.row())
    return np.array(rows, dtype=float).reshape(len(rows), len(OBSTACLE_COLUMNS))


@jit
def direction_enu(az: float, el: float) -> tuple:
    """Unit vector (east, north, up) towards azimuth ``az`` (from north, clockwise) and
    elevation ``el`` [rad]."""
    ce = math.cos(el)
    return ce * math.sin(az), ce * math.cos(az), math.sin(el)


@jit
def _slab_hit(
    p: np.ndarray, d0: float, d1: float, d2: float, box: np.ndarray, pad: float, t_max: float
) -> bool:
    """Slab test: does ``p + t d``, ``0 < t < t_max``, cross the box row ``box`` grown by
    ``pad`` on every side but the bottom of a building? Grazing a face (zero-length overlap)
    is a miss."""
    t_in = 0.0
    t_out = t_max
    d = (d0, d1, d2)
    for ax in range(3):
        lo = box[2 * ax] - pad
        hi = box[2 * ax + 1] + pad
        if ax == 2 and box[6] == KIND_BOX:
            lo = box[4]  # buildings stand on the ground
        if d[ax] == 0.0:
            if p[ax] <= lo or p[ax] >= hi:
                return False
        else:
            t1 = (lo - p[ax]) / d[ax]
            t2 = (hi - p[ax]) / d[ax]
            if t1 > t2:
                t1, t2 = t2, t1
            if t1 > t_in:
                t_in = t1
            if t2 < t_out:
                t_out = t2
            if t_in >= t_out:
                return False
    return True


@jit
def ray_hits_box(
    p: np.ndarray, d0: float, d1: float, d2: float, box: np.ndarray, pad: float
) -> bool:
    """Slab test: does the ray ``p + t d`` (t > 0) cross the box row ``box`` grown by ``pad`` on
    every side but the bottom of a building? Grazing a face (zero-length overlap) is a miss."""
    return _slab_hit(p, d0, d1, d2, box, pad, np.inf)


@jit
def line_of_sight_blocked(
    receiver_pos: np.ndarray, az: float, el: float, obstacles: np.ndarray
) -> bool:
    """True when the ray from ``receiver_pos`` (ENU [m]) towards azimuth ``az`` and elevation
    ``el`` [rad] crosses any obstacle row of ``obstacles`` (see :func:`obstacle_array`). A
    receiver inside an obstacle is blocked in every direction."""
    d0, d1, d2 = direction_enu(az, el)
    for i in range(obstacles.shape[0]):
        if ray_hits_box(receiver_pos, d0, d1, d2, obstacles[i], 0.0):
            return True
    return False


@jit
def line_of_sight_near_obstacle(
    receiver_pos: np.ndarray, az: float, el: float, obstacles: np.ndarray, distance_m: float
) -> bool:
    """True when the ray passes within ``distance_m`` of an obstacle (meets the grown box). Use
    on clear lines of sight to flag multipath-prone satellites."""
    if distance_m <= 0.0:
        return False
    d0, d1, d2 = direction_enu(az, el)
    for i in range(obstacles.shape[0]):
        if ray_hits_box(receiver_pos, d0, d1, d2, obstacles[i], distance_m):
            return True
    return False


@jit
def segment_hits_box(p: np.ndarray, q: np.ndarray, box: np.ndarray) -> bool:
    """Slab test of the segment ``p + t (q - p)``, ``0 < t < 1``, against the box row ``box``
    (not grown): :func:`ray_hits_box`'s test with ``t`` ending at ``1 - 1e-9`` instead of
    infinity, so a segment that ends on a face (a reflection point) only grazes it, a miss."""
    return _slab_hit(p, q[0] - p[0], q[1] - p[1], q[2] - p[2], box, 0.0, 1.0 - 1e-9)


@jit
def nlos_reflection(
    receiver_pos: np.ndarray, receiver_vel: np.ndarray, az: float, el: float,
    obstacles: np.ndarray,
) -> tuple:  # fmt: skip
    """The first-arriving single specular reflection of the satellite at azimuth ``az`` and
    elevation ``el`` [rad] (at infinity, direction ``u``) off a vertical face of an obstacle
    row, for a receiver at ``receiver_pos`` moving at ``receiver_vel`` (ENU [m, m/s]).

    A face is the plane ``n . x = c`` (``x = x_min``: ``n = -e_x``; ``x = x_max``: ``+e_x``;
    likewise in y) over the row's other horizontal interval and its z span. It reflects when
    the receiver is in front of it, ``d = n . p - c > 0``, and the satellite on the same side,
    ``u . n > 0``. The wave then reaches the receiver from the reflection point ``q = p + (d /
    u.n) (u - 2 (u.n) n)`` (where the image receiver ``p - 2 d n`` sees the satellite through
    the plane), which must lie on the face, and the reflected path is longer than the direct
    one by ``excess = 2 d (u . n)`` [m] (always positive), which changes at ``2 (n . v) (u .
    n)`` [m/s] (the satellite's own motion, ~1e-4 rad/s, neglected). Both legs must be clear
    of every row: receiver to ``q`` (:func:`segment_hits_box`) and ``q`` towards the satellite
    (:func:`ray_hits_box`). Of the faces that qualify the smallest excess (the first arrival)
    is taken; there is no double bounce, no diffraction. A receiver inside an obstacle has no
    reflection. Whether the direct ray is blocked is the caller's test.

    Returns ``(found, excess_m, excess_rate_mps, q_x, q_y, q_z, sin_grazing)``, the last the
    sine of the grazing angle at the face, ``u . n`` (:func:`nlos_loss_db`): ``found`` False
    and the rest NaN when no face qualifies."""
    nan = np.nan
    u = direction_enu(az, el)
    m = obstacles.shape[0]
    for i in range(m):
        o = obstacles[i]
        if o[0] < receiver_pos[0] < o[1] and o[2] < receiver_pos[1] < o[3]:
            if o[4] < receiver_pos[2] < o[5]:
                return False, nan, nan, nan, nan, nan, nan
    best = np.inf
    rate = nan
    grazing = nan
    qb = (nan, nan, nan)
    q = np.empty(3)
    start = np.empty(3)
    for i in range(m):
        o = obstacles[i]
        for face in range(4):
            ax = face // 2  # 0: a face x = const, 1: y = const
            other = 1 - ax
            sign = 1.0 if face % 2 == 1 else -1.0  # the outward normal n = sign e_ax
            d = sign * (receiver_pos[ax] - o[face])
            cn = sign * u[ax]
            if not (d > 0.0 and cn > 0.0):
                continue
            excess = 2.0 * d * cn
            if excess >= best:
                continue
            t = d / cn  # the length of the leg from the receiver to q
            q[ax] = o[face]
            q[other] = receiver_pos[other] + t * u[other]
            q[2] = receiver_pos[2] + t * u[2]
            if not (o[2 * other] <= q[other] <= o[2 * other + 1] and o[4] <= q[2] <= o[5]):
                continue
            start[0], start[1], start[2] = q[0], q[1], q[2]
            start[ax] += sign * 1e-6  # just in front of the face
            clear = True
            for j in range(m):
                if segment_hits_box(receiver_pos, q, obstacles[j]) or ray_hits_box(
                    start, u[0], u[1], u[2], obstacles[j], 0.0
                ):
                    clear = False
                    break
            if clear:
                best = excess
                rate = 2.0 * sign * receiver_vel[ax] * cn
                grazing = cn
                qb = (q[0], q[1], q[2])
    if best == np.inf:
        return False, nan, nan, nan, nan, nan, nan
    return True, best, rate, qb[0], qb[1], qb[2], grazing


# --------------------------------------------------------------------------------------------
# The reflected signal's power: the facade's Fresnel coefficients and the antenna's polarisation

#: Facade materials (:attr:`GNSSParams.facade_material`): ``(a, b, c, d)`` of ITU-R P.2040-3,
#: Table 3, the relative permittivity ``eps' = a f^b`` and the conductivity ``sigma = c f^d``
#: [S/m] with ``f`` in GHz (concrete, glass, wood and metal valid from 1 GHz or below to 100
#: GHz; brick from 1 to 40 GHz).
FACADE_MATERIALS = {
    "concrete": (5.24, 0.0, 0.0462, 0.7822),
    "brick": (3.91, 0.0, 0.0238, 0.16),
    "glass": (6.31, 0.0, 0.0036, 1.3394),
    "wood": (1.99, 0.0, 0.0047, 1.0718),
    "metal": (1.0, 0.0, 1.0e7, 0.0),
}
VACUUM_PERMITTIVITY_F_PER_M = 8.8541878128e-12
L1_HZ = 1575.42e6  # GPS L1 carrier (IS-GPS-200)
SPEED_OF_LIGHT_MPS = 299792458.0


def facade_permittivity(material: str) -> complex:
    """Complex relative permittivity of a facade at L1, ``eps' - j sigma / (2 pi f eps_0)``
    (ITU-R P.2040-3, section 2.1.4, with :data:`FACADE_MATERIALS`): concrete 5.24 - 0.75j."""
    a, b, c, d = FACADE_MATERIALS[material]
    f_ghz = L1_HZ / 1e9
    sigma = c * f_ghz**d
    return complex(a * f_ghz**b, -sigma / (2.0 * math.pi * L1_HZ * VACUUM_PERMITTIVITY_F_PER_M))


#: The default facade's (GNSSConsts.facade_eps): 5.24 - 0.752j.
_CONCRETE_EPS = facade_permittivity("concrete")


@jit
def circular_reflection_power(sin_grazing: float, eps: complex) -> tuple:
    """Power reflection coefficients ``(|R_co|^2, |R_x|^2)`` of a right-hand circularly
    polarised wave meeting a smooth face of complex relative permittivity ``eps`` at the
    grazing angle ``psi`` (between the ray and the face; ``sin psi = u . n``).

    Fresnel's coefficients of a single interface for the two linear polarisations, in the
    grazing angle, ``R_TE = (sin psi - r) / (sin psi + r)`` and ``R_TM = (eps sin psi -
    r) / (eps sin psi + r)``, ``r = sqrt(eps - cos^2 psi)``, split a circular wave into the
    part that keeps its hand, ``R_co = (R_TE + R_TM) / 2``, and the part that reverses it,
    ``R_x = (R_TM - R_TE) / 2``. At grazing (``psi -> 0``) both are -1 and the reflection
    stays right-handed; at normal incidence ``R_TM = -R_TE`` and it is all left-handed; the
    two are equal at the Brewster angle, ``tan psi_B = 1 / sqrt(eps')`` (24 deg on
    concrete). A perfect conductor reverses the hand at every angle."""
    s = max(min(sin_grazing, 1.0), 0.0)
    c2 = 1.0 - s * s
    r = cmath.sqrt(eps - c2)
    r_te = (s - r) / (s + r)
    r_tm = (eps * s - r) / (eps * s + r)
    co = 0.5 * (r_te + r_tm)
    x = 0.5 * (r_tm - r_te)
    return co.real * co.real + co.imag * co.imag, x.real * x.real + x.imag * x.imag


@jit
def cross_polar_ratio(axial_ratio_db: float) -> float:
    """The power an antenna of axial ratio ``AR`` (its polarisation ellipse's major to minor
    axis, ``AR = 10^(AR_dB / 20)``) receives from a circular wave of the opposite hand, over
    what it receives from one of its own hand: ``((AR - 1) / (AR + 1))^2`` (the ratio of the
    polarisation loss factors; 0 for a perfect circular antenna, 1 for a linear one; a 3 dB
    axial ratio rejects the opposite hand by 15.3 dB)."""
    ar = 10.0 ** (axial_ratio_db / 20.0)
    q = (ar - 1.0) / (ar + 1.0)
    return q * q


@jit
def nlos_loss_db(sin_grazing: float, el: float, eps: complex, ar_zenith_db: float,
                 ar_horizon_db: float) -> float:  # fmt: skip
    """C/N0 a single specular reflection costs against the direct signal [dB] (>= 0):
    ``-10 log10(|R_co|^2 + |R_x|^2 X(el))`` (:func:`circular_reflection_power`; ``X`` the
    antenna's :func:`cross_polar_ratio` at the arrival elevation, which a vertical face keeps
    equal to the satellite's). The antenna's axial ratio [dB] runs linearly in ``sin(el)``
    from ``ar_horizon_db`` at the horizon to ``ar_zenith_db`` at zenith, as a patch's does
    (it is circular at boresight and grows towards the horizon). On concrete at a 41 deg
    grazing angle and 40 deg elevation, with 3 and 10 dB: 14 dB."""
    co, x = circular_reflection_power(sin_grazing, eps)
    s = math.sin(max(el, 0.0))
    ar = ar_horizon_db + (ar_zenith_db - ar_horizon_db) * s
    p = co + x * cross_polar_ratio(ar)
    return -10.0 * math.log10(max(p, 1e-30))


# --------------------------------------------------------------------------------------------
# Epoch


#: Satellite weightings of the receiver (:attr:`GNSSParams.weighting`), in code order.
WEIGHTINGS = ("uniform", "model")


#: :attr:`GNSSConsts.raim_chi2` of a receiver without FDE: no test ever fails.
_NO_RAIM_THRESHOLDS = np.full(1, np.inf)


class GNSSConsts(NamedTuple):
    elevation_mask_rad: float
    min_satellites: int
    near_wall_distance_m: float
    uere_m: float
    range_rate_noise_mps: float
    multipath_sigma_m: float
    weighting: int  # index into WEIGHTINGS
    nlos: bool = False  # track blocked satellites through a reflection (nlos_reflection)
    # C/N0 lost in that reflection [dB]; < 0: from the facade and the antenna (nlos_loss_db)
    nlos_reflection_loss_db: float = 6.0
    raim_fde: bool = False  # exclude the satellites RAIM finds faulty and re-solve
    # chi-square quantiles 1 - P_fa of the RAIM test by degrees of freedom (entry 0 inf; the
    # last entry serves any more); the default, all inf, never excludes
    raim_chi2: np.ndarray = _NO_RAIM_THRESHOLDS
    raim_max_exclusions: int = 0  # most satellites excluded per epoch
    facade_eps: complex = _CONCRETE_EPS  # facades' relative permittivity at L1
    antenna_ar_zenith_db: float = 3.0  # the antenna's axial ratio at zenith [dB]
    antenna_ar_horizon_db: float = 10.0  # and at the horizon
    # a tracked satellite more than this below its nominal C/N0 (after a jammer's common loss)
    # is not used [dB]; < 0: no mask
    cn0_mask_db: float = -1.0


class GNSSEpoch(NamedTuple):
    """What one epoch gives. DOPs are NaN and ``fix`` is False below the satellite minimum or
    for a degenerate geometry."""

    # above the mask, not blocked (and, with a C/N0 model, tracked), less those FDE excluded:
    # the satellites used in the fix (all tracked ones without a fix)
    n_visible: int
    n_near_wall: int  # of those, within near_wall_distance_m of an obstacle
    gdop: float
    pdop: float
    hdop: float
    vdop: float
    tdop: float
    fix: bool
    cn0_mean_dbhz: float  # mean C/N0 of the tracked satellites (NaN without a C/N0 model)
    range_var_scale: float  # mean (range error / nominal)^2 of the tracked satellites
    rate_var_scale: float  # the same for the range rates
    raim_statistic: float  # weighted residual sum r^T W r, chi-square(n_visible - 4); NaN below 5
    n_nlos: int  # of n_visible, tracked through a reflection only (GNSSParams.nlos)
    n_excluded: int  # tracked satellites RAIM FDE left out of the fix (GNSSParams.raim_fde)
    n_masked: int  # tracked satellites below the C/N0 template mask (GNSSParams.cn0_mask_db)


# --------------------------------------------------------------------------------------------
# Carrier-to-noise density, jamming and the DLL's thermal noise (docs/threats.md)

L1_WAVELENGTH_M = SPEED_OF_LIGHT_MPS / L1_HZ  # 0.1903 m
CA_CHIP_RATE_HZ = 1.023e6  # C/A code chipping rate (IS-GPS-200)
CA_CHIP_LENGTH_M = SPEED_OF_LIGHT_MPS / CA_CHIP_RATE_HZ  # 293.05 m
#: Receiver noise density: thermal kT at 290 K is -204 dBW/Hz (k = 1.380649e-23 J/K); with a
#: 2 dB noise figure and front-end losses, -202 dBW/Hz (ASSUMED, a typical link budget).
NOISE_DENSITY_DBW_HZ = -202.0
#: Pre-detection integration time of the code loop [s]: one 20 ms navigation-data bit.
DLL_INTEGRATION_S = 0.02


class CN0Consts(NamedTuple):
    """One epoch's C/N0 model for :func:`gnss_epoch`. ``loss_db < 0``: no C/N0 model (the
    epoch is computed exactly as without one)."""

    loss_db: float  # C/N0 lost to the jammer this epoch [dB] (>= 0), or -1: no model
    horizon_dbhz: float  # nominal C/N0 at elevation 0 [dB-Hz]
    zenith_dbhz: float  # at elevation 90 deg
    threshold_dbhz: float  # tracking threshold
    spacing_chips: float  # DLL early-late spacing [chips]
    # (S,) this epoch's C/N0 scatter per satellite [dB] (GNSSParams.cn0_sigma_db), added to
    # every satellite's C/N0; empty: none
    scatter_db: np.ndarray = np.zeros(0)


@jit
def jammer_power_dbw(eirp_dbw: float, gain_dbi: float, distance_m: float) -> float:
    """Jammer power at the receiver [dBW]: Friis, ``EIRP + G_r - 20 log10(4 pi d / lambda)``
    at L1 (``d`` floored at one wavelength, where the far-field formula stops)."""
    d = max(distance_m, L1_WAVELENGTH_M)
    return eirp_dbw + gain_dbi - 20.0 * math.log10(4.0 * math.pi * d / L1_WAVELENGTH_M)


@jit
def jamming_loss_db(jammer_dbw: float, q: float) -> float:
    """C/N0 lost to a jammer of received power ``J`` [dBW]: the noise density becomes
    ``N0 + J / (Q R_c)``, so ``C/N0_eff = C/N0 - 10 log10(1 + J / (N0 Q R_c))`` (Kaplan and
    Hegarty, *Understanding GPS/GNSS*, 3rd ed., eq. 9.1, the effective C/N0 with
    ``J/S``; ``Q`` = 1 narrowband, 1.5 band-limited white noise, 2 matched spectrum)."""
    jn0 = 10.0 ** ((jammer_dbw - NOISE_DENSITY_DBW_HZ) / 10.0)
    return 10.0 * math.log10(1.0 + jn0 / (q * CA_CHIP_RATE_HZ))


@jit
def cn0_nominal_dbhz(el: float, horizon_dbhz: float, zenith_dbhz: float) -> float:
    """Unjammed C/N0 of a satellite at elevation ``el`` [rad]: ``horizon + (zenith - horizon)
    sin(el)`` (a patch antenna's gain rising from the horizon to zenith)."""
    return horizon_dbhz + (zenith_dbhz - horizon_dbhz) * math.sin(max(el, 0.0))


@jit
def dll_sigma_m(cn0_dbhz: float, bandwidth_hz: float, spacing_chips: float) -> float:
    """Thermal-noise range jitter [m] of a non-coherent early-minus-late power DLL:
    ``lambda_c sqrt(B_L d / (2 c/n0) (1 + 2 / (T c/n0 (2 - d))))`` with ``c/n0`` in Hz
    (Kaplan and Hegarty, 2nd ed., ch. 5, code tracking loop measurement errors; ``T`` = 20
    ms, ``B_L`` the loop's noise bandwidth, ``d`` the early-late spacing in chips)."""
    c = 10.0 ** (cn0_dbhz / 10.0)
    d = spacing_chips
    inner = bandwidth_hz * d / (2.0 * c) * (1.0 + 2.0 / (DLL_INTEGRATION_S * c * (2.0 - d)))
    return CA_CHIP_LENGTH_M * math.sqrt(inner)


@jit
def range_var_scale(cn0_nom: float, cn0_eff: float, spacing_chips: float) -> float:
    """``(sigma_eff / sigma_nom)^2`` of a satellite whose C/N0 fell from ``cn0_nom`` to
    ``cn0_eff``: the ratio of the DLL's thermal jitter variances (:func:`dll_sigma_m`; the loop
    bandwidth cancels), applied to the whole nominal range error. This takes the nominal error
    to be thermal-noise limited, as it is for the corrected, carrier-smoothed code of the
    default ``uere_m`` (atmosphere and orbit removed by SBAS or RTK); for a standalone
    receiver, whose UERE is mostly atmospheric, it overstates the growth."""
    s1 = dll_sigma_m(cn0_eff, 1.0, spacing_chips)
    s0 = dll_sigma_m(cn0_nom, 1.0, spacing_chips)
    return (s1 * s1) / (s0 * s0)


@jit
def _cholesky4(A: np.ndarray) -> bool:
    """In-place lower Cholesky factor of the 4x4 SPD ``A``; False when not positive definite
    (relative pivot below 1e-12, i.e. the geometry cannot separate the four unknowns)."""
    scale = max(A[0, 0], A[1, 1], A[2, 2], A[3, 3])
    for j in range(4):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > 1e-12 * scale:
            return False
        A[j, j] = math.sqrt(s)
        for i in range(j + 1, 4):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / A[j, j]
    return True


@jit
def _chol_solve4(L: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """Solve ``L L^T x = b`` for the 4x4 lower factor ``L``."""
    y = np.empty(4)
    for i in range(4):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(3, -1, -1):
        s = y[i]
        for k in range(i + 1, 4):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@jit
def gnss_epoch(
    receiver_pos: np.ndarray,
    receiver_vel: np.ndarray,
    az: np.ndarray,
    el: np.ndarray,
    obstacles: np.ndarray,
    gc: GNSSConsts,
    range_error_m: np.ndarray,
    range_rate_error_mps: np.ndarray,
    multipath_m: np.ndarray,
    out_error: np.ndarray,
    out_cofactor: np.ndarray,
    out_cov: np.ndarray,
) -> GNSSEpoch:
    """One GNSS epoch at the true receiver position: visibility, DOP, the fix error and the
    covariance the receiver reports for it.

    Parameters
    ----------
    receiver_pos : (3,) array
        True antenna position in the ENU world frame [m].
    receiver_vel : (3,) array
        Its true velocity [m/s] (the rate of a reflected satellite's excess path, ``gc.nlos``).
    az, el : (n_sats,) arrays
        This epoch's sky (a row of :class:`Sky`) [rad].
    obstacles : (m, 7) array
        From :func:`obstacle_array`.
    gc : GNSSConsts
    range_error_m, range_rate_error_mps, multipath_m : (n_sats,) arrays
        This epoch's rows of :class:`GNSSNoise` (pseudorange error, range-rate error, multipath
        error applied only to near-wall satellites).
    out_error : (6,) array, written
        Fix error: position east, north, up [m], velocity east, north, up [m/s], i.e. add it to
        the true position/velocity to get the receiver's output. NaN without a fix.
    out_cofactor : (4, 4) array, written
        The geometry's cofactor matrix ``(G^T G)^-1`` (east, north, up, clock; unitless), whose
        diagonal gives the DOPs. NaN without a fix.
    out_cov : (3, 3, 3) array, written
        ``[0]``: the position fix's error covariance [m^2], ``(G^T W G)^-1`` with each
        satellite weighted by the inverse of its own error variance (``gc.weighting``
        ``"model"``: ``uere^2`` plus ``multipath_sigma^2`` for a near-wall satellite), which is
        the weighted least-squares fix's exact covariance -- the full 3x3 block, whose
        horizontal part is an ellipse (long across a street canyon), not ``HDOP^2`` split
        evenly over x and y; ``[1]``: the velocity's [m^2/s^2]; ``[2]``: the share of
        ``[0]`` the multipath carries (time-correlated, :func:`_fix_covariances`). NaN
        without a fix.

    With ``gc.nlos`` a blocked satellite with a reflection (:func:`nlos_reflection`) is tracked
    through it, its range and range-rate errors biased by the excess path and its rate, which
    the reported covariance does not contain (:func:`_track_satellites`). With
    ``gc.raim_fde`` the satellites RAIM finds faulty are excluded and every output is that
    of the fix without them (:func:`_fde_solution`).

    Returns
    -------
    GNSSEpoch
        Without a C/N0 model (this function; :func:`gnss_epoch_cn0` has one).
    """
    cc = CN0Consts(-1.0, 0.0, 0.0, 0.0, 0.5, np.zeros(0))
    return gnss_epoch_cn0(
        receiver_pos, receiver_vel, az, el, obstacles, gc, range_error_m, range_rate_error_mps,
        multipath_m, out_error, out_cofactor, out_cov, cc,
    )  # fmt: skip


@jit
def _factor_normal(G, w, k, A) -> bool:
    """``A`` = the lower Cholesky factor of ``G^T W G`` over the ``k`` rows of ``G`` with
    weights ``w`` (``W = diag(w)``). False for a geometry that cannot separate the four
    unknowns."""
    A[:, :] = 0.0
    for r in range(k):
        for a in range(4):
            for b in range(a + 1):
                A[a, b] += w[r] * G[r, a] * G[r, b]
    return _cholesky4(A)


@jit
def _solve_normal(L, G, y, w, k, x) -> None:
    """Weighted least squares ``x = (G^T W G)^-1 G^T W y`` from the factor ``L`` of
    :func:`_factor_normal` (the same ``G``, ``w``)."""
    rhs = np.zeros(4)
    for r in range(k):
        for a in range(4):
            rhs[a] += w[r] * G[r, a] * y[r]
    _chol_solve4(L, rhs, x)


@jit
def _solve_fix(G, y, w, k, A, x) -> bool:
    """:func:`_factor_normal` into ``A``, then :func:`_solve_normal` into ``x``."""
    if not _factor_normal(G, w, k, A):
        return False
    _solve_normal(A, G, y, w, k, x)
    return True


@jit
def _inverse4(L, out) -> None:
    """``out = (L L^T)^-1`` from the 4x4 lower Cholesky factor ``L``, column by column."""
    e = np.zeros(4)
    col = np.empty(4)
    for j in range(4):
        e[:] = 0.0
        e[j] = 1.0
        _chol_solve4(L, e, col)
        for i in range(4):
            out[i, j] = col[i]


@jit
def _weighted_ss(G, y, w, k, x) -> float:
    """The RAIM statistic: the weighted sum of squared least-squares residuals
    ``r^T W r``, ``r = y - G x`` -- chi-square with ``k - 4`` degrees of freedom when the
    pseudorange errors are independent with variances ``1 / w`` (Parkinson and Axelrad,
    "Autonomous GPS integrity monitoring using the pseudorange residual", Navigation 35(2),
    1988; weighted form: Walter and Enge, "Weighted RAIM for precision approach", ION GPS
    1995). NaN below five satellites."""
    if k < 5:
        return np.nan
    ss = 0.0
    for r in range(k):
        res = y[r] - (G[r, 0] * x[0] + G[r, 1] * x[1] + G[r, 2] * x[2] + G[r, 3] * x[3])
        ss += w[r] * res * res
    return ss


@jit
def _fix_covariances(G, w, mp_var, k, Hw, out_cov) -> None:
    """The fix's position covariance ``(G^T W G)^-1`` into ``out_cov[0]`` and the part of it
    the multipath carries, ``Hw G^T W S_mp W G Hw`` (``S_mp = diag(mp_var)``), into
    ``out_cov[2]``: the time-correlated share, which the filters treat apart
    (:mod:`quadnav.navigation.sources.gnss`)."""
    for a in range(3):
        for b in range(3):
            out_cov[0, a, b] = Hw[a, b]
            out_cov[2, a, b] = 0.0
    for r in range(k):
        if mp_var[r] == 0.0:
            continue
        # u = Hw G_r^T w_r: this satellite's row of the weighted solution's gain
        u = np.empty(3)
        for a in range(3):
            u[a] = w[r] * (Hw[a, 0] * G[r, 0] + Hw[a, 1] * G[r, 1] + Hw[a, 2] * G[r, 2]
                           + Hw[a, 3] * G[r, 3])  # fmt: skip
        for a in range(3):
            for b in range(3):
                out_cov[2, a, b] += mp_var[r] * u[a] * u[b]


@jit
def _weighted_solution(
    G, er, ev, w_r, w_v, mp_var, k, weighted, s_r, s_v, L0, cofactor, out_cov, xr, xv
) -> float:  # fmt: skip
    """The fix the receiver reports, into ``xr``/``xv`` (position and velocity error with
    the clock), and its covariances into ``out_cov`` (:func:`gnss_epoch`); returns the RAIM
    statistic. ``weighted``: weighted least squares with the weights ``w_r``/``w_v``;
    otherwise ordinary least squares on the geometry's own factor ``L0`` (of ``G^T G``),
    with the covariances ``s_r``/``s_v`` times its cofactor ``(G^T G)^-1`` (a
    multipath-blind receiver)."""
    A = np.empty((4, 4))
    Hw = np.empty((4, 4))
    if weighted:
        _solve_fix(G, er, w_r, k, A, xr)  # G^T W G is SPD when G^T G is
        _inverse4(A, Hw)
        _fix_covariances(G, w_r, mp_var, k, Hw, out_cov)
        raim = _weighted_ss(G, er, w_r, k, xr)
        _solve_fix(G, ev, w_v, k, A, xv)
        _inverse4(A, Hw)
        for a in range(3):
            for b in range(3):
                out_cov[1, a, b] = Hw[a, b]
        return raim
    ones = np.ones(k)
    _solve_normal(L0, G, er, ones, k, xr)
    _solve_normal(L0, G, ev, ones, k, xv)
    raim = _weighted_ss(G, er, np.full(k, 1.0 / s_r), k, xr) if s_r > 0.0 else np.nan
    for a in range(3):
        for b in range(3):
            out_cov[0, a, b] = s_r * cofactor[a, b]
            out_cov[1, a, b] = s_v * cofactor[a, b]
            out_cov[2, a, b] = 0.0
    return raim


#: Bits of :func:`_track_satellites`'s ``flags``: a near-wall satellite, a reflected one.
_NEAR_WALL = 1
_REFLECTED = 2


@jit
def _track_satellites(
    receiver_pos, receiver_vel, az, el, obstacles, gc, cc, range_error_m, range_rate_error_mps,
    multipath_m, G, er, ev, w_r, w_v, mp_var, flags,
) -> tuple:  # fmt: skip
    """The satellites :func:`gnss_epoch_cn0` tracks, into the first ``k`` rows of ``G`` (``[-u,
    1]``, ``u`` the direction to the satellite from its ephemeris), ``er``/``ev`` (their range
    and range-rate errors), ``w_r``/``w_v`` (the receiver's weights), ``mp_var`` (the
    multipath variance each weight counts) and ``flags`` (the bits :data:`_NEAR_WALL` and
    :data:`_REFLECTED`, for the counts after an exclusion). Returns ``(k, n_near, n_nlos,
    n_masked, cn0_sum, vr_sum, vv_sum)``: the counts and the sums of the used satellites' C/N0
    and variance scales.

    With a C/N0 model and ``gc.cn0_mask_db >= 0`` a tracked satellite whose C/N0 is more than
    that below the receiver's template, its nominal C/N0 at its elevation less the loss common
    to every satellite (a jammer's, which the receiver sees as its noise floor rising), is
    counted in ``n_masked`` and not used: a reflection's loss (:func:`nlos_loss_db`) is what
    such a deficit is, so the mask leaves out the reflections that lost more than it allows.

    With ``gc.nlos`` a blocked satellite that has a reflection (:func:`nlos_reflection`) is
    tracked through it: with a C/N0 model its C/N0 is lower by the reflection's loss
    (``gc.nlos_reflection_loss_db`` when that is >= 0, else :func:`nlos_loss_db`; the
    threshold, the mask and the variance scale apply to that), its range error gains the excess
    path and its range-rate error the excess's rate. The receiver cannot tell: it weights the
    satellite as the near-wall one its blocked ray makes it (the ray meets the grown obstacle),
    and the excess is in no variance it reports. Without ``gc.nlos`` every blocked satellite
    is lost, exactly as before the reflections were modelled."""
    n = az.shape[0]
    k = 0
    n_near = 0
    n_nlos = 0
    n_masked = 0
    model = cc.loss_db >= 0.0
    cn0_sum = 0.0
    vr_sum = 0.0
    vv_sum = 0.0
    u2 = gc.uere_m * gc.uere_m
    v2 = gc.range_rate_noise_mps * gc.range_rate_noise_mps
    for i in range(n):
        if el[i] < gc.elevation_mask_rad:
            continue
        reflected = False
        excess = 0.0
        excess_rate = 0.0
        grazing = 0.0
        if line_of_sight_blocked(receiver_pos, az[i], el[i], obstacles):
            if not gc.nlos:
                continue
            reflected, excess, excess_rate, _, _, _, grazing = nlos_reflection(
                receiver_pos, receiver_vel, az[i], el[i], obstacles
            )
            if not reflected:
                continue
        scale_r = 1.0
        scale_v = 1.0
        if model:
            nom = cn0_nominal_dbhz(el[i], cc.horizon_dbhz, cc.zenith_dbhz)
            eff = nom - cc.loss_db
            if cc.scatter_db.shape[0] > 0:
                eff += cc.scatter_db[i]  # fading: the signal itself, not only its estimate
            if reflected:
                if gc.nlos_reflection_loss_db >= 0.0:
                    eff -= gc.nlos_reflection_loss_db
                else:
                    eff -= nlos_loss_db(
                        grazing, el[i], gc.facade_eps, gc.antenna_ar_zenith_db,
                        gc.antenna_ar_horizon_db,
                    )  # fmt: skip
            if eff < cc.threshold_dbhz:
                continue  # lost by the tracking loops
            if gc.cn0_mask_db >= 0.0 and nom - cc.loss_db - eff > gc.cn0_mask_db:
                n_masked += 1
                continue  # tracked, but weaker than the template allows: not used
            scale_r = range_var_scale(nom, eff, cc.spacing_chips)
            scale_v = 10.0 ** ((nom - eff) / 10.0)
            cn0_sum += eff
            vr_sum += scale_r
            vv_sum += scale_v
        d0, d1, d2 = direction_enu(az[i], el[i])
        G[k, 0] = -d0
        G[k, 1] = -d1
        G[k, 2] = -d2
        G[k, 3] = 1.0
        er[k] = range_error_m[i]
        ev[k] = range_rate_error_mps[i]
        if model:
            er[k] *= math.sqrt(scale_r)
            ev[k] *= math.sqrt(scale_v)
        var = u2 * scale_r
        mp_var[k] = 0.0
        flags[k] = 0
        # a reflected satellite's ray is blocked, so it meets the grown obstacle too (near-wall
        # unless near_wall_distance_m is 0, which turns multipath off)
        if line_of_sight_near_obstacle(
            receiver_pos, az[i], el[i], obstacles, gc.near_wall_distance_m
        ):
            er[k] += multipath_m[i]
            n_near += 1
            flags[k] |= _NEAR_WALL
            mp_var[k] = gc.multipath_sigma_m * gc.multipath_sigma_m
            var += mp_var[k]
        if reflected:
            er[k] += excess
            ev[k] += excess_rate
            n_nlos += 1
            flags[k] |= _REFLECTED
        w_r[k] = 1.0 / var
        w_v[k] = 1.0 / (v2 * scale_v)
        k += 1
    return k, n_near, n_nlos, n_masked, cn0_sum, vr_sum, vv_sum


@jit
def gnss_epoch_cn0(
    receiver_pos: np.ndarray, receiver_vel: np.ndarray, az: np.ndarray, el: np.ndarray,
    obstacles: np.ndarray, gc: GNSSConsts, range_error_m: np.ndarray,
    range_rate_error_mps: np.ndarray, multipath_m: np.ndarray, out_error: np.ndarray,
    out_cofactor: np.ndarray, out_cov: np.ndarray, cc: CN0Consts,
) -> GNSSEpoch:  # fmt: skip
    """:func:`gnss_epoch` with a C/N0 model (``cc.loss_db >= 0``): each clear satellite has
    its nominal C/N0 (:func:`cn0_nominal_dbhz`) less ``cc.loss_db``; below
    ``cc.threshold_dbhz`` it is not tracked, otherwise its pseudorange error is scaled by
    ``sqrt(range_var_scale)`` (the DLL's thermal jitter grown, :func:`range_var_scale`;
    multipath is not scaled) and its range-rate error by ``sqrt(c/n0_nom / c/n0_eff)`` (a
    thermal-noise limited frequency loop).

    The receiver weights each satellite by its own error variance (``gc.weighting`` 1,
    ``"model"``): ``uere^2 scale + multipath_sigma^2`` for a near-wall one, ``uere^2 scale``
    otherwise, and ``range_rate_noise^2 scale_v`` for its range rate; with ``"uniform"`` (0)
    every satellite counts alike and the covariance is ``uere^2 <scale> (G^T G)^-1`` with the
    tracked satellites' mean scale (a receiver blind to multipath). Reflected (NLOS)
    satellites with ``gc.nlos``: :func:`_track_satellites`."""
    n = az.shape[0]
    G = np.empty((n, 4))
    er = np.empty(n)
    ev = np.empty(n)
    w_r = np.empty(n)  # weights [1/m^2]: the inverse of each range's modelled variance
    w_v = np.empty(n)
    mp_var = np.zeros(n)  # the multipath variance each weight counts [m^2]
    flags = np.zeros(n, np.int64)
    k, n_near, n_nlos, n_masked, cn0_sum, vr_sum, vv_sum = _track_satellites(
        receiver_pos, receiver_vel, az, el, obstacles, gc, cc, range_error_m,
        range_rate_error_mps, multipath_m, G, er, ev, w_r, w_v, mp_var, flags,
    )  # fmt: skip
    model = cc.loss_db >= 0.0
    weighted = gc.weighting == 1
    u2 = gc.uere_m * gc.uere_m
    v2 = gc.range_rate_noise_mps * gc.range_rate_noise_mps
    nan = np.nan
    cn0_mean = cn0_sum / k if model and k > 0 else nan
    vr = vr_sum / k if model and k > 0 else 1.0
    vv = vv_sum / k if model and k > 0 else 1.0
    A = np.empty((4, 4))
    xr = np.empty(4)
    if k < gc.min_satellites or k < 4 or not _factor_normal(G, np.ones(k), k, A):
        out_error[:] = nan
        out_cofactor[:, :] = nan
        out_cov[:, :, :] = nan
        return GNSSEpoch(
            k, n_near, nan, nan, nan, nan, nan, False, cn0_mean, vr, vv, nan, n_nlos, 0, n_masked
        )  # fmt: skip
    xv = np.empty(4)
    k, raim, n_excluded = _fde_solution(
        G, er, ev, w_r, w_v, mp_var, flags, k, weighted, u2 * vr, v2 * vv, gc, A,
        out_cofactor, out_cov, xr, xv,
    )  # fmt: skip
    if n_excluded > 0:  # the counts of the satellites left in the fix
        n_near = 0
        n_nlos = 0
        for r in range(k):
            if flags[r] & _NEAR_WALL:
                n_near += 1
            if flags[r] & _REFLECTED:
                n_nlos += 1
    h = np.empty(4)
    for j in range(4):
        h[j] = out_cofactor[j, j]
    for j in range(3):
        out_error[j] = xr[j]
        out_error[3 + j] = xv[j]
    return GNSSEpoch(
        k,
        n_near,
        math.sqrt(h[0] + h[1] + h[2] + h[3]),
        math.sqrt(h[0] + h[1] + h[2]),
        math.sqrt(h[0] + h[1]),
        math.sqrt(h[2]),
        math.sqrt(h[3]),
        True,
        cn0_mean,
        vr,
        vv,
        raim,
        n_nlos,
        n_excluded,
        n_masked,
    )


@jit
def _swap_rows(G, er, ev, w_r, w_v, mp_var, flags, i, j) -> None:
    """Exchange satellites ``i`` and ``j`` in every per-satellite array."""
    for a in range(4):
        G[i, a], G[j, a] = G[j, a], G[i, a]
    er[i], er[j] = er[j], er[i]
    ev[i], ev[j] = ev[j], ev[i]
    w_r[i], w_r[j] = w_r[j], w_r[i]
    w_v[i], w_v[j] = w_v[j], w_v[i]
    mp_var[i], mp_var[j] = mp_var[j], mp_var[i]
    flags[i], flags[j] = flags[j], flags[i]


@jit
def _worst_satellite(G, y, w, k, x) -> int:
    """The satellite whose residual fails worst: the largest normalised squared residual
    ``w_i r_i^2 / (1 - h_ii)``, ``r = y - G x``, ``h_ii = w_i g_i (G^T W G)^-1 g_i^T`` (the
    square of Baarda's w-test statistic ``r_i / sigma_{r_i}``: under no fault the residual
    ``r_i`` has variance ``(1 - h_ii) / w_i``). A satellite with ``h_ii`` ~ 1 (the fix
    follows it exactly, so its residual says nothing) is never chosen; -1 when every one is
    such."""
    L = np.empty((4, 4))
    _factor_normal(G, w, k, L)  # SPD: the caller's fix exists
    g = np.empty(4)
    z = np.empty(4)
    best = -1.0
    worst = -1
    for r in range(k):
        for a in range(4):
            g[a] = G[r, a]
        _chol_solve4(L, g, z)
        h = w[r] * (g[0] * z[0] + g[1] * z[1] + g[2] * z[2] + g[3] * z[3])
        if not h < 1.0 - 1e-9:
            continue
        res = y[r] - (g[0] * x[0] + g[1] * x[1] + g[2] * x[2] + g[3] * x[3])
        t = w[r] * res * res / (1.0 - h)
        if t > best:
            best = t
            worst = r
    return worst


@jit
def _fde_solution(
    G, er, ev, w_r, w_v, mp_var, flags, k, weighted, s_r, s_v, gc, L0, cofactor, out_cov, xr,
    xv,
) -> tuple:  # fmt: skip
    """:func:`_weighted_solution` over the first ``k`` satellites, with RAIM fault detection
    and exclusion when ``gc.raim_fde``: while the RAIM statistic exceeds its chi-square
    threshold ``gc.raim_chi2[k - 4]``, at least ``max(5, gc.min_satellites)`` satellites
    would remain and fewer than ``gc.raim_max_exclusions`` are out, the satellite of the
    largest normalised residual (:func:`_worst_satellite`, with the weights of the test) is
    moved past the ``k`` used ones and the fix solved again without it, position and
    velocity alike; an exclusion that would leave a degenerate geometry is not made.

    ``L0`` is the factor of the ``k`` satellites' ``G^T G`` on entry (and is refactored after
    each exclusion); ``cofactor`` receives the final geometry's ``(G^T G)^-1``. Returns
    ``(k, raim, n_excluded)``: the satellites used, the final fix's RAIM statistic, the
    number left out. Without ``gc.raim_fde`` this is one :func:`_weighted_solution`."""
    n_excluded = 0
    floor = max(5, gc.min_satellites)
    thr = gc.raim_chi2
    while True:
        _inverse4(L0, cofactor)  # the geometry's own (G^T G)^-1: the DOPs
        raim = _weighted_solution(
            G, er, ev, w_r, w_v, mp_var, k, weighted, s_r, s_v, L0, cofactor, out_cov, xr, xv
        )  # fmt: skip
        if not (gc.raim_fde and k > floor and n_excluded < gc.raim_max_exclusions):
            break
        if not raim > thr[min(k - 4, thr.shape[0] - 1)]:  # passes (or no test: NaN)
            break
        worst = _worst_satellite(G, er, w_r if weighted else np.ones(k), k, xr)
        if worst < 0:
            break
        _swap_rows(G, er, ev, w_r, w_v, mp_var, flags, worst, k - 1)
        if not _factor_normal(G, np.ones(k - 1), k - 1, L0):
            _swap_rows(G, er, ev, w_r, w_v, mp_var, flags, worst, k - 1)
            break  # the solution above, of all k, stands
        k -= 1
        n_excluded += 1
    return k, raim, n_excluded


# --------------------------------------------------------------------------------------------
# Configuration and up-front draws


@dataclass(frozen=True)
class GNSSParams:
    """GNSS receiver and sky.

    Parameters
    ----------
    constellations : tuple of str
        Any of ``"gps"``, ``"galileo"``, ``"glonass"``. All three (the default, as a current
        multi-constellation receiver tracks) give 19-28 satellites above a 10 deg mask at
        mid-latitudes; GPS + Galileo alone give 13-19.
    latitude_deg, longitude_deg, height_m : float
        WGS-84 position of the world frame's origin (where the sky is computed).
    sky_start_s : float
        Sky time at the start of the run [s]; varies which satellites are up.
    elevation_mask_deg : float
        Satellites below this elevation are not tracked.
    min_satellites : int
        Fewest clear satellites for a fix (>= 4).
    uere_m : float
        Standard deviation of each pseudorange error [m]. The default 0.3 m makes the open-sky
        horizontal RMS ``HDOP x 0.3`` ~ 0.2-0.3 m, close to the core's ``GPSParams`` (a
        corrected, SBAS/RTK-float-class receiver). A standalone single-frequency receiver is
        several metres (NRC 1995, "The Global Positioning System: A Shared National Asset",
        Table C-1: PPS UERE 4.1 m 1-sigma).
    uere_correlation_time_s : float
        0 for independent errors each epoch, else a Gauss-Markov correlation time [s].
    range_rate_noise_mps : float
        Standard deviation of each range-rate (Doppler) error [m/s], white per epoch.
    multipath_sigma_m : float
        Standard deviation of the extra range error of a near-wall satellite [m] (ASSUMED
        default; open-sky multipath is ~1 m 1-sigma in NRC 1995 Table C-1, urban canyons more).
    multipath_correlation_time_s : float
        Correlation time of the multipath error [s] (> 0).
    near_wall_distance_m : float
        A clear ray passing within this distance of an obstacle counts as near-wall [m]; 0
        disables multipath.
    accuracy_scale : float
        The receiver's reported accuracies ``eph`` (horizontal RMS, ``sqrt(C_ee + C_nn)``) and
        ``epv`` (vertical standard deviation, ``sqrt(C_uu)``) [m] are those of the covariance
        it reports, times this. 1 (default): it reports what it does. A real receiver's are not
        exact: the u-blox of the shipped ArduCopter log reports a median ``hAcc / sqrt(2)`` of
        0.60 m per axis and ``vAcc`` 1.02 m where its fixes scatter 0.17-0.24 m and 0.42 m RMS
        about ArduPilot's own estimate (70-220 s; the scatter leaves out the error's slow
        part, so that receiver is cautious by up to 2.4-3.6x).
        What the fused filters are handed is ``fusion.gnss_covariance``'s choice.
    nlos : bool
        Track a blocked satellite through a single specular reflection off a vertical face of
        an obstacle (:func:`nlos_reflection`; NLOS reception) instead of losing it. Off by
        default: every output is then the same as without the model.
        With ``nlos`` the receiver's C/N0 model runs every epoch (the nominal C/N0, tracking
        threshold and correlator spacing of ``faults.gnss_jamming``, whose defaults apply
        without a jammer): a reflection costs C/N0, a reflected satellite below the tracking
        threshold is lost, and a tracked one's range noise and weight follow its C/N0.
    nlos_reflection_loss_db : float or None
        C/N0 lost in a reflection [dB], 0-40. None (default): computed per reflection from the
        facade's Fresnel coefficients at its grazing angle and the antenna's rejection of the
        reversed circular polarisation at its elevation (:func:`nlos_loss_db`; on concrete
        about 8 dB near Brewster's angle, 14 dB at 41 deg grazing and 40 deg elevation, less
        than 6 dB within about 15 deg of grazing). A number: that loss for every reflection.
    facade_material : str
        What the obstacles' faces are made of, for the reflection's loss
        (:data:`FACADE_MATERIALS`, ITU-R P.2040-3 Table 3; default ``"concrete"``).
    antenna_axial_ratio_db : tuple of float
        The antenna's axial ratio at zenith and at the horizon [dB], each 0-40, zenith not
        above the horizon's (ASSUMED (3, 10): a patch antenna's datasheet typically promises
        3 dB or less at zenith, and a patch's axial ratio grows towards the horizon). It sets
        how much of a reflection's reversed polarisation the antenna rejects
        (:func:`cross_polar_ratio`).
    cn0_sigma_db : float
        Standard deviation of every satellite's C/N0 about the model's [dB], 0-20, a
        Gauss-Markov sequence per satellite of correlation time ``cn0_correlation_time_s``;
        it acts with the C/N0 model (``nlos`` or a jammer) on the signal itself (tracking,
        noise, weights, the mask). 0 (default): the C/N0 is the model's exactly. What moves a
        real receiver's C/N0 by a few dB (fading of the direct signal among reflections, the
        antenna's pattern, the airframe) is not modelled one by one; ``urban-delivery`` sets
        2 dB (ASSUMED).
    cn0_correlation_time_s : float
        Its correlation time [s] (> 0; ASSUMED 1 s: a receiver's C/N0 estimate averages over
        about a second, within which fast fading, half a wavelength (10 cm) in 0.05 s at
        2 m/s, averages out; what is left moves with the geometry).
    cn0_mask_db : float or None
        The receiver's C/N0 template mask [dB], 0-40, or None (default: no mask). A tracked
        satellite whose C/N0 is more than this below its template, the nominal C/N0 at its
        elevation less a jammer's loss common to all, is not used (counted in
        ``GNSSEpoch.n_masked``); it acts with the C/N0 model (``nlos`` or a jammer). A
        reflection is what such a deficit is: on concrete a reflection costs more than 6 dB
        except within about 15 deg of grazing (where its excess path, ``2 d sin(psi)``, is
        shorter too), so a 6 dB mask leaves out most of the tracked reflections. With
        ``cn0_sigma_db`` = 0 it never takes a direct signal; with a scatter it misses some
        reflections and drops some direct signals, as a real receiver's mask does.
    raim_fde : bool
        RAIM fault detection and exclusion (off by default: every output is then the same as
        without it). When a fix of ``n >= 6`` satellites fails the RAIM test (``r^T W r``
        above the chi-square ``n - 4`` quantile at ``1 - raim_false_alarm``) the satellite of
        the largest normalised residual ``w_i r_i^2 / (1 - h_ii)`` is excluded and the fix
        (position and velocity) solved again, repeatedly while the test fails, at least
        ``max(5, min_satellites)`` satellites remain and at most ``raim_max_exclusions`` are
        out (Kaplan and Hegarty, *Understanding GPS/GNSS*, 3rd ed., ch. 7, RAIM and FDE;
        Baarda's w-test for the choice). Everything the epoch reports -- the satellite count,
        DOPs, covariances, RAIM statistic -- is then the final fix's (:func:`_fde_solution`).
    raim_false_alarm : float
        Probability per epoch that the global test fails on fault-free ranges, 1e-12-0.5
        (default 1e-3, OUR choice: an aviation receiver's 0.002 alarms per hour, RTCA DO-208
        as quoted by NRC 1995, comes to 6.7e-5 per independent sample of about two minutes,
        which does not transfer to a 10 Hz receiver whose errors are white per epoch; 1e-3
        excludes one good satellite of ~10 every 100 s at 10 Hz).
    raim_max_exclusions : int
        Most satellites excluded in one epoch, 1-100 (default 100: only the five-satellite
        floor limits it; 1 is the classical single-fault FDE).
    weighting : str
        How the receiver weights its satellites (:data:`WEIGHTINGS`). ``"model"`` (default):
        each by the inverse of its own error variance, ``uere^2`` (times the C/N0 scale under
        jamming) plus ``multipath_sigma^2`` for a near-wall one, and it reports the weighted
        fix's exact covariance ``(G^T W G)^-1`` and a RAIM statistic ``r^T W r`` with the same
        weights -- a receiver that reports what it does (its multipath model is the
        simulator's; real receivers infer it from C/N0 and elevation). ``"uniform"``: every
        satellite alike, covariance ``uere^2 (G^T G)^-1``: a receiver blind to multipath,
        whose reported covariance leaves the multipath out (quadnav's receiver until the
        weighted one).
    """

    constellations: tuple[str, ...] = ("gps", "galileo", "glonass")
    latitude_deg: float = 48.85
    longitude_deg: float = 2.35
    height_m: float = 50.0
    sky_start_s: float = 0.0
    elevation_mask_deg: float = 10.0
    min_satellites: int = 4
    uere_m: float = 0.3
    uere_correlation_time_s: float = 0.0
    range_rate_noise_mps: float = 0.05
    multipath_sigma_m: float = 2.0
    multipath_correlation_time_s: float = 5.0
    near_wall_distance_m: float = 3.0
    weighting: str = "model"
    accuracy_scale: float = 1.0
    nlos: bool = False
    nlos_reflection_loss_db: float | None = None
    facade_material: str = "concrete"
    antenna_axial_ratio_db: tuple[float, float] = (3.0, 10.0)
    cn0_sigma_db: float = 0.0
    cn0_correlation_time_s: float = 1.0
    cn0_mask_db: float | None = None
    raim_fde: bool = False
    raim_false_alarm: float = 1e-3
    raim_max_exclusions: int = 100

    def __post_init__(self) -> None:
        if not isinstance(self.constellations, tuple) or not self.constellations:
            raise ScenarioError(
                "constellations", f"must be a non-empty tuple, got {self.constellations!r}"
            )
        for i, c in enumerate(self.constellations):
            check_choice(f"constellations[{i}]", c, tuple(CONSTELLATIONS))
        if len(set(self.constellations)) != len(self.constellations):
            raise ScenarioError("constellations", f"has duplicates: {self.constellations!r}")
        check_range("latitude_deg", self.latitude_deg, -90.0, 90.0)
        check_range("longitude_deg", self.longitude_deg, -180.0, 360.0)
        check_range("height_m", self.height_m, -1000.0, 100000.0)
        check_nonnegative("sky_start_s", self.sky_start_s)
        check_range("elevation_mask_deg", self.elevation_mask_deg, 0.0, 60.0)
        check_int_range("min_satellites", self.min_satellites, 4, 100)
        check_range("uere_m", self.uere_m, 0.0, 1000.0)
        check_nonnegative("uere_correlation_time_s", self.uere_correlation_time_s)
        check_range("range_rate_noise_mps", self.range_rate_noise_mps, 0.0, 100.0)
        check_range("multipath_sigma_m", self.multipath_sigma_m, 0.0, 1000.0)
        check_positive("multipath_correlation_time_s", self.multipath_correlation_time_s)
        check_range("near_wall_distance_m", self.near_wall_distance_m, 0.0, 100.0)
        check_choice("weighting", self.weighting, WEIGHTINGS)
        check_range("accuracy_scale", self.accuracy_scale, 0.01, 100.0)
        if not isinstance(self.nlos, bool):
            raise ScenarioError("nlos", f"must be true or false, got {self.nlos!r}")
        if self.nlos_reflection_loss_db is not None:
            check_range("nlos_reflection_loss_db", self.nlos_reflection_loss_db, 0.0, 40.0)
        check_choice("facade_material", self.facade_material, tuple(FACADE_MATERIALS))
        ar = self.antenna_axial_ratio_db
        if not isinstance(ar, tuple) or len(ar) != 2:
            raise ScenarioError(
                "antenna_axial_ratio_db", f"must be two numbers (zenith, horizon), got {ar!r}"
            )
        check_range("antenna_axial_ratio_db[0]", ar[0], 0.0, 40.0)
        check_range("antenna_axial_ratio_db[1]", ar[1], ar[0], 40.0)
        check_range("cn0_sigma_db", self.cn0_sigma_db, 0.0, 20.0)
        check_positive("cn0_correlation_time_s", self.cn0_correlation_time_s)
        if self.cn0_mask_db is not None:
            check_range("cn0_mask_db", self.cn0_mask_db, 0.0, 40.0)
        if not isinstance(self.raim_fde, bool):
            raise ScenarioError("raim_fde", f"must be true or false, got {self.raim_fde!r}")
        check_range("raim_false_alarm", self.raim_false_alarm, 1e-12, 0.5)
        check_int_range("raim_max_exclusions", self.raim_max_exclusions, 1, 100)

    def constellation_objects(self) -> tuple[Constellation, ...]:
        return tuple(CONSTELLATIONS[c]() for c in self.constellations)

    def consts(self) -> GNSSConsts:
        return GNSSConsts(
            elevation_mask_rad=math.radians(self.elevation_mask_deg),
            min_satellites=int(self.min_satellites),
            near_wall_distance_m=float(self.near_wall_distance_m),
            uere_m=float(self.uere_m),
            range_rate_noise_mps=float(self.range_rate_noise_mps),
            multipath_sigma_m=float(self.multipath_sigma_m),
            weighting=WEIGHTINGS.index(self.weighting),
            nlos=bool(self.nlos),
            nlos_reflection_loss_db=-1.0
            if self.nlos_reflection_loss_db is None
            else float(self.nlos_reflection_loss_db),
            raim_fde=bool(self.raim_fde),
            raim_chi2=raim_thresholds(
                self.raim_false_alarm, sum(c.n_sats for c in self.constellation_objects())
            ),
            raim_max_exclusions=int(self.raim_max_exclusions),
            facade_eps=facade_permittivity(self.facade_material),
            antenna_ar_zenith_db=float(self.antenna_axial_ratio_db[0]),
            antenna_ar_horizon_db=float(self.antenna_axial_ratio_db[1]),
            cn0_mask_db=-1.0 if self.cn0_mask_db is None else float(self.cn0_mask_db),
        )


def raim_thresholds(false_alarm: float, n_sats: int) -> np.ndarray:
    """``(n_sats - 3,)``: the RAIM test's thresholds, the chi-square quantile ``1 -
    false_alarm`` for each number of degrees of freedom ``k - 4`` of a fix of ``k <= n_sats``
    satellites (entry 0 is ``inf``: four satellites, no test)."""
    return np.array(_raim_thresholds(float(false_alarm), int(n_sats)))


@functools.lru_cache(maxsize=16)
def _raim_thresholds(false_alarm: float, n_sats: int) -> tuple:
    # chdtri(dof, p) is what scipy.stats.chi2.isf(p, dof) evaluates, the same quantile as
    # chi2.ppf(1 - p, dof) without the rounding of 1 - p, and without importing scipy.stats
    # (over a second of every run's start; quadnav.navigation.fused does the same)
    from scipy.special import chdtri

    out = np.full(max(n_sats - 3, 1), np.inf)
    out[1:] = chdtri(np.arange(1, out.size), false_alarm)
    return tuple(out.tolist())


def gnss_sky(params: GNSSParams, n_epochs: int, rate_hz: float) -> Sky:
    """The sky at every epoch of a run: epoch ``e`` is at sky time ``sky_start_s + e / rate``."""
    check_int_range("n_epochs", n_epochs, 0, 2**31)
    check_positive("rate_hz", rate_hz)
    t = params.sky_start_s + np.arange(n_epochs) / rate_hz
    return sky_track(
        params.constellation_objects(),
        params.latitude_deg,
        params.longitude_deg,
        params.height_m,
        t,
    )


@dataclass(frozen=True)
class GNSSNoise:
    """Per-epoch, per-satellite errors of one run, shape ``(n_epochs, n_sats)`` each."""

    range_m: np.ndarray
    range_rate_mps: np.ndarray
    multipath_m: np.ndarray
    #: C/N0 scatter [dB] (GNSSParams.cn0_sigma_db); (0, 0) when that is 0
    cn0_db: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))


def gnss_noise(
    params: GNSSParams, n_epochs: int, n_sats: int, rate_hz: float, key: np.ndarray
) -> GNSSNoise:
    """The range, range-rate, multipath and C/N0 errors of every epoch and satellite, from the
    GNSS stream's key ((2,) uint64).

    Epoch ``e``, satellite ``s``: the four normals of counter ``(e, s)`` (one Philox block,
    :func:`quadnav.noise.lane_normals`) drive the range, range rate, multipath and C/N0
    scatter, whatever the parameter values (the scatter is kept only with ``cn0_sigma_db > 0``).
    """
    z = lane_normals(key, n_epochs, n_sats, 4)
    z_r, z_v, z_m = z[:, :, 0], z[:, :, 1], z[:, :, 2]
    if params.uere_correlation_time_s > 0.0:
        rng_err = gauss_markov_sequence(params.uere_m, params.uere_correlation_time_s, rate_hz, z_r)
    else:
        rng_err = params.uere_m * z_r
    mp = gauss_markov_sequence(
        params.multipath_sigma_m, params.multipath_correlation_time_s, rate_hz, z_m
    )
    if params.cn0_sigma_db > 0.0:
        cn0 = gauss_markov_sequence(
            params.cn0_sigma_db, params.cn0_correlation_time_s, rate_hz, z[:, :, 3]
        )
    else:
        cn0 = np.zeros((0, 0))
    return GNSSNoise(rng_err, params.range_rate_noise_mps * z_v, mp, cn0)


class GNSSNoiseConsts(NamedTuple):
    """What the loop needs to draw an epoch's range, range-rate, multipath and C/N0 errors
    where they are used (:func:`gnss_noise_epoch`): the stream's key and each process's std
    and Gauss-Markov ``phi``, ``q`` (:func:`~quadnav.noise.gauss_markov_coefficients`)."""

    key: np.ndarray  # (2,) uint64
    uere_m: float
    uere_correlated: bool  # gnss.uere_correlation_time_s > 0 (else white)
    uere_phi: float
    uere_q: float
    rate_noise_mps: float
    multipath_m: float
    multipath_phi: float
    multipath_q: float
    cn0_on: bool  # gnss.cn0_sigma_db > 0
    cn0_db: float
    cn0_phi: float
    cn0_q: float


def gnss_noise_consts(params: GNSSParams, rate_hz: float, key: np.ndarray) -> GNSSNoiseConsts:
    """The :class:`GNSSNoiseConsts` of :func:`gnss_noise`'s processes at ``rate_hz``."""

    def gm(sigma, tau):
        return gauss_markov_coefficients(sigma, tau, rate_hz) if tau > 0.0 else (0.0, 0.0)

    up, uq = gm(params.uere_m, params.uere_correlation_time_s)
    mp, mq = gm(params.multipath_sigma_m, params.multipath_correlation_time_s)
    cp, cq = gm(params.cn0_sigma_db, params.cn0_correlation_time_s)
    return GNSSNoiseConsts(
        key=np.asarray(key, dtype=np.uint64),
        uere_m=float(params.uere_m),
        uere_correlated=params.uere_correlation_time_s > 0.0,
        uere_phi=up,
        uere_q=uq,
        rate_noise_mps=float(params.range_rate_noise_mps),
        multipath_m=float(params.multipath_sigma_m),
        multipath_phi=mp,
        multipath_q=mq,
        cn0_on=params.cn0_sigma_db > 0.0,
        cn0_db=float(params.cn0_sigma_db),
        cn0_phi=cp,
        cn0_q=cq,
    )


@jit_inline
def _gauss_markov_step(e: int, z: float, sigma: float, phi: float, q: float, prev: float):
    """Epoch ``e`` of :func:`~quadnav.noise.gauss_markov_sequence`: ``sigma z`` at 0, then
    ``q z + phi prev`` (its operations, so the values are the same bit for bit)."""
    return sigma * z if e == 0 else q * z + phi * prev


@jit_inline
def gnss_noise_epoch(e: int, nc: GNSSNoiseConsts, rows: np.ndarray) -> None:
    """Epoch ``e``'s errors of every satellite into ``rows`` (4, S): range [m], range rate
    [m/s], multipath [m], C/N0 scatter [dB] (0 without it), each correlated process carried
    from the epoch before (so every epoch must pass here in order, from 0): :func:`gnss_noise`
    of the same key, row ``e``, bit for bit."""
    for s in range(rows.shape[1]):
        z0, z1, z2, z3 = normal4(nc.key, e, s, 0)
        if nc.uere_correlated:
            rows[0, s] = _gauss_markov_step(e, z0, nc.uere_m, nc.uere_phi, nc.uere_q, rows[0, s])
        else:
            rows[0, s] = nc.uere_m * z0
        rows[1, s] = nc.rate_noise_mps * z1
        rows[2, s] = _gauss_markov_step(
            e, z2, nc.multipath_m, nc.multipath_phi, nc.multipath_q, rows[2, s]
        )
        if nc.cn0_on:
            rows[3, s] = _gauss_markov_step(e, z3, nc.cn0_db, nc.cn0_phi, nc.cn0_q, rows[3, s])
