"""GNSS geometry: orbits, sky counts, line-of-sight blocking, DOP and the least-squares fix."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadnav.noise import stream_key
from quadnav.sensors.gnss import (
    CONSTELLATIONS,
    EARTH_RATE_RADPS,
    WEIGHTINGS,
    Box,
    Constellation,
    Deck,
    GNSSConsts,
    GNSSParams,
    expected_visible_fraction,
    galileo,
    glonass,
    gnss_epoch,
    gnss_noise,
    gnss_sky,
    gps,
    line_of_sight_blocked,
    line_of_sight_near_obstacle,
    obstacle_array,
    satellite_positions_ecef,
    sky_track,
)
from quadnav.validation import ScenarioError

D = math.radians
PARIS = (48.85, 2.35, 50.0)
NO_OBSTACLES = obstacle_array([])


def _consts(mask_deg=10.0, near=0.0, uere=1.0, mp_sigma=2.0, weighting="model"):
    return GNSSConsts(D(mask_deg), 4, near, uere, 0.05, mp_sigma, WEIGHTINGS.index(weighting))


def _epoch(pos, az, el, obstacles=NO_OBSTACLES, mask_deg=10.0, near=0.0, er=None, mp=None,
           weighting="model", cov=None):  # fmt: skip
    n = len(az)
    out = np.empty(6)
    ep = gnss_epoch(
        np.asarray(pos, dtype=float),
        np.zeros(3),
        np.asarray(az, dtype=float),
        np.asarray(el, dtype=float),
        obstacles,
        _consts(mask_deg, near, weighting=weighting),
        np.zeros(n) if er is None else np.asarray(er, dtype=float),
        np.zeros(n),
        np.zeros(n) if mp is None else np.asarray(mp, dtype=float),
        out,
        np.empty((4, 4)),
        np.empty((3, 3, 3)) if cov is None else cov,
    )
    return ep, out


def _geometry(az, el):
    az, el = np.asarray(az), np.asarray(el)
    u = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=1)
    return np.hstack([-u, np.ones((len(az), 1))])


# ---------------------------------------------------------------- orbits and sky


def test_constellation_figures():
    assert (gps().n_sats, galileo().n_sats, glonass().n_sats) == (30, 24, 24)
    # periods from Kepler's third law: 11 h 58 min, 14 h 05 min, 11 h 16 min (+/- 1 min)
    assert abs(gps().period_s - (11 * 3600 + 58 * 60)) < 60
    assert abs(galileo().period_s - (14 * 3600 + 5 * 60)) < 60
    assert abs(glonass().period_s - (11 * 3600 + 16 * 60)) < 60


@pytest.mark.parametrize("make", [gps, galileo, glonass])
def test_orbits_are_circular_with_the_right_inclination(make):
    c = make()
    r = satellite_positions_ecef([c], np.linspace(0.0, c.period_s, 200))
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), c.semi_major_axis_km * 1e3, rtol=1e-12)
    max_lat = np.degrees(np.arcsin(np.max(r[..., 2]) / (c.semi_major_axis_km * 1e3)))
    assert abs(max_lat - c.inclination_deg) < 0.2


def test_earth_rotation_makes_a_geostationary_satellite_stand_still():
    geo_km = (EARTH_RATE_RADPS**-2 * 3.986004418e14) ** (1 / 3) / 1e3
    c = Constellation("geo", 1, 1, 0.0, geo_km, phasing=0)
    r = satellite_positions_ecef([c], np.linspace(0.0, 12 * 3600.0, 50))[:, 0, :]
    assert np.max(np.linalg.norm(r - r[0], axis=1)) < 1.0  # metres over 12 hours
    # and a receiver on the equator under it sees it at the zenith, one at 90 deg E on the horizon
    sky = sky_track([c], 0.0, 0.0, 0.0, [0.0, 6 * 3600.0])
    np.testing.assert_allclose(sky.el_rad[:, 0], D(90.0), atol=1e-6)
    assert sky_track([c], 0.0, 90.0, 0.0, [0.0]).el_rad[0, 0] < D(-8.0)


def test_azimuth_convention_from_north_towards_east():
    # a satellite over the equator south of a northern receiver is at azimuth 180 deg
    c = Constellation("one", 1, 1, 0.0, 26560.0, phasing=0)
    sky = sky_track([c], 45.0, 0.0, 0.0, [0.0])
    assert abs(sky.az_rad[0, 0] - math.pi) < 1e-9
    sky = sky_track([c], 0.0, -30.0, 0.0, [0.0])  # receiver west of the satellite: look east
    assert abs(sky.az_rad[0, 0] - math.pi / 2) < 1e-9


def test_open_sky_visible_counts_at_mid_latitude():
    """One day every 10 min over Paris, 10 deg mask. GPS + Galileo: 13-19 in view (mean within
    15 % of the spherical-cap expectation 16.4); with GLONASS: 19-28, mean in 20-30."""
    t = np.arange(0.0, 86400.0, 600.0)
    two = sky_track([gps(), galileo()], *PARIS, t).count_above(10.0)
    three = sky_track([gps(), galileo(), glonass()], *PARIS, t).count_above(10.0)
    exp2 = sum(
        c.n_sats * expected_visible_fraction(c.semi_major_axis_km, 10.0) for c in (gps(), galileo())
    )
    assert two.min() >= 12 and two.max() <= 22
    assert abs(two.mean() - exp2) < 0.15 * exp2
    assert three.min() >= 18 and three.max() <= 30
    assert 20.0 <= three.mean() <= 30.0
    assert np.all(three > two)


# ---------------------------------------------------------------- line of sight


def test_satellite_behind_a_box_is_blocked_and_one_above_it_is_not():
    world = obstacle_array([Box(10.0, 30.0, -10.0, 10.0, 20.0)])
    p = np.array([0.0, 0.0, 1.5])
    assert line_of_sight_blocked(p, D(90.0), D(30.0), world)  # meets the west face at 7.3 m
    assert line_of_sight_blocked(p, D(90.0), D(60.0), world)  # 18.8 m at the face: still below 20
    assert not line_of_sight_blocked(p, D(90.0), D(70.0), world)  # 29 m at the face: above roof
    assert not line_of_sight_blocked(p, D(270.0), D(30.0), world)  # the other way
    assert not line_of_sight_blocked(p, D(0.0), D(5.0), world)  # along the face, outside it
    # standing on the roof, everything above the horizon is clear
    assert not line_of_sight_blocked(np.array([20.0, 0.0, 20.0]), D(45.0), D(1.0), world)
    # inside the building, nothing is
    assert line_of_sight_blocked(np.array([20.0, 0.0, 5.0]), D(0.0), D(89.0), world)


def test_bridge_deck_blocks_what_is_seen_through_it_not_past_its_edge():
    world = obstacle_array([Deck(-50.0, 50.0, -6.0, 6.0, 8.0, 9.0)])
    under = np.array([0.0, 0.0, 1.5])
    assert line_of_sight_blocked(under, 0.0, D(90.0), world)  # zenith through the deck
    assert line_of_sight_blocked(under, 0.0, D(60.0), world)  # reaches z = 8 at y = 3.75 < 6
    assert not line_of_sight_blocked(under, 0.0, D(20.0), world)  # at y = 6 still at z = 3.7
    assert not line_of_sight_blocked(under, D(180.0), D(20.0), world)
    # beyond the deck's end along x the sky is open
    assert not line_of_sight_blocked(np.array([60.0, 0.0, 1.5]), 0.0, D(80.0), world)
    # on top of the deck nothing is blocked
    assert not line_of_sight_blocked(np.array([0.0, 0.0, 9.5]), 0.0, D(90.0), world)


def test_near_obstacle_flags_rays_passing_close_to_a_wall():
    world = obstacle_array([Box(10.0, 30.0, -10.0, 10.0, 20.0)])
    p = np.array([0.0, 0.0, 1.5])
    # along the wall's roof edge: clears the roof by < 1 m
    el_edge = math.atan((20.0 + 0.5 - 1.5) / 10.0)
    assert not line_of_sight_blocked(p, D(90.0), el_edge, world)
    assert line_of_sight_near_obstacle(p, D(90.0), el_edge, world, 3.0)
    assert not line_of_sight_near_obstacle(p, D(90.0), el_edge, world, 0.0)
    assert not line_of_sight_near_obstacle(p, D(270.0), D(30.0), world, 3.0)


def test_obstacles_validate():
    with pytest.raises(ScenarioError, match="x_min"):
        Box(5.0, 1.0, 0.0, 1.0, 10.0)
    with pytest.raises(ScenarioError, match="height_m"):
        Box(0.0, 1.0, 0.0, 1.0, 0.0)
    with pytest.raises(ScenarioError, match="bottom_m"):
        Deck(0.0, 1.0, 0.0, 1.0, 9.0, 8.0)
    with pytest.raises(ScenarioError, match=r"obstacles\[1\]"):
        obstacle_array([Box(0.0, 1.0, 0.0, 1.0, 1.0), (0, 1, 0, 1, 1)])
    assert obstacle_array([]).shape == (0, 7)


# ---------------------------------------------------------------- DOP and the fix


@pytest.mark.parametrize("el_deg", [15.0, 30.0, 45.0])
def test_dop_closed_form_zenith_plus_three(el_deg):
    """Zenith + three at azimuths 0/120/240 and elevation E: G^T G is block diagonal, giving
    HDOP = 2/(sqrt(3) cos E), VDOP = 2/(sqrt(3)(1 - sin E)),
    TDOP^2 = (1 + 3 sin^2 E) / (3 (1 - sin E)^2)."""
    e = D(el_deg)
    az = [0.0, 0.0, D(120.0), D(240.0)]
    el = [D(90.0), e, e, e]
    ep, _ = _epoch([0.0, 0.0, 0.0], az, el, mask_deg=5.0)
    c, s = math.cos(e), math.sin(e)
    hdop = 2.0 / (math.sqrt(3.0) * c)
    vdop = 2.0 / (math.sqrt(3.0) * (1.0 - s))
    tdop = math.sqrt((1.0 + 3.0 * s * s) / (3.0 * (1.0 - s) ** 2))
    assert ep.fix and ep.n_visible == 4
    assert math.isclose(ep.hdop, hdop, rel_tol=1e-9)
    assert math.isclose(ep.vdop, vdop, rel_tol=1e-9)
    assert math.isclose(ep.tdop, tdop, rel_tol=1e-9)
    assert math.isclose(ep.pdop, math.hypot(hdop, vdop), rel_tol=1e-9)
    assert math.isclose(ep.gdop, math.sqrt(hdop**2 + vdop**2 + tdop**2), rel_tol=1e-9)


def test_hdop_of_a_symmetric_ring_and_a_random_sky_against_numpy():
    n, e = 6, D(30.0)
    az = [0.0] + [2 * math.pi * k / n for k in range(n)]
    el = [D(90.0)] + [e] * n
    ep, _ = _epoch([0.0, 0.0, 0.0], az, el)
    assert math.isclose(ep.hdop, 2.0 / (math.cos(e) * math.sqrt(n)), rel_tol=1e-9)
    rng = np.random.default_rng(0)
    az = rng.uniform(0, 2 * math.pi, 9)
    el = rng.uniform(D(12.0), D(85.0), 9)
    ep, _ = _epoch([0.0, 0.0, 0.0], az, el)
    G = _geometry(az, el)
    H = np.linalg.inv(G.T @ G)
    assert math.isclose(ep.gdop, math.sqrt(np.trace(H)), rel_tol=1e-9)
    assert math.isclose(ep.hdop, math.sqrt(H[0, 0] + H[1, 1]), rel_tol=1e-9)
    assert math.isclose(ep.vdop, math.sqrt(H[2, 2]), rel_tol=1e-9)


def test_no_fix_below_four_satellites_or_with_degenerate_geometry():
    ep, out = _epoch([0.0, 0.0, 0.0], [0.0, 1.0, 2.0], [D(40.0)] * 3)
    assert not ep.fix and ep.n_visible == 3 and math.isnan(ep.hdop) and np.all(np.isnan(out))
    # all at one elevation: the vertical and the clock cannot be separated
    ep, _ = _epoch([0.0, 0.0, 0.0], [0.0, 1.5, 3.0, 4.5, 6.0], [D(40.0)] * 5)
    assert not ep.fix and ep.n_visible == 5
    # the mask drops the low one
    ep, _ = _epoch([0.0, 0.0, 0.0], [0.0, 0.0, 2.1, 4.2], [D(90.0), D(5.0), D(30.0), D(30.0)])
    assert not ep.fix and ep.n_visible == 3


def test_fix_error_is_least_squares_and_scales_with_dop():
    """2000 epochs of white range errors (sigma = 1 m) through the same geometry: the sample
    RMS of the horizontal error is HDOP sigma and of the vertical VDOP sigma (the RMS of 2000
    draws scatters by ~1.6-2.2 %: 7 % allowed), and each error is exactly H G^T eps."""
    rng = np.random.default_rng(4)
    az = rng.uniform(0, 2 * math.pi, 10)
    el = rng.uniform(D(12.0), D(85.0), 10)
    G = _geometry(az, el)
    H = np.linalg.inv(G.T @ G)
    errs = np.empty((2000, 3))
    for i in range(2000):
        eps = rng.standard_normal(10)
        ep, out = _epoch([0.0, 0.0, 0.0], az, el, er=eps)
        errs[i] = out[:3]
        if i < 5:
            np.testing.assert_allclose(out[:3], (H @ G.T @ eps)[:3], atol=1e-12)
    assert math.isclose(np.sqrt(np.mean(errs[:, 0] ** 2 + errs[:, 1] ** 2)), ep.hdop, rel_tol=0.07)
    assert math.isclose(np.sqrt(np.mean(errs[:, 2] ** 2)), ep.vdop, rel_tol=0.07)


def test_street_canyon_cuts_the_count_exactly_where_geometry_says():
    """A 20 m wide, 2 km long street (x from -10 to 10) between 40 m buildings, receiver at
    1.5 m in the middle. A satellite is lost iff its ray reaches a wall (x = +/-10) below 40 m:
    z = 1.5 + 10 tan(el) / |sin(az)| < 40 (the far end of the street, |y| = 1000 m, is never
    reached by a ray above the mask). That count, per epoch over a day, must equal the
    compiled one, and most of the sky is lost."""
    world = obstacle_array(
        [Box(-30.0, -10.0, -1000.0, 1000.0, 40.0), Box(10.0, 30.0, -1000.0, 1000.0, 40.0)]
    )
    sky = sky_track([gps(), galileo(), glonass()], *PARIS, np.arange(0.0, 86400.0, 900.0))
    mask = D(10.0)
    pos = np.array([0.0, 0.0, 1.5])
    open_n, canyon_n, expect_n = [], [], []
    for az, el in zip(sky.az_rad, sky.el_rad, strict=True):
        ep, _ = _epoch(pos, az, el, obstacles=world)
        up = el >= mask
        sin_az = np.abs(np.sin(az))
        with np.errstate(divide="ignore"):
            z_wall = 1.5 + 10.0 * np.tan(el) / sin_az
        clear = up & (z_wall >= 40.0)
        open_n.append(up.sum())
        canyon_n.append(ep.n_visible)
        expect_n.append(clear.sum())
    open_n, canyon_n = np.array(open_n), np.array(canyon_n)
    np.testing.assert_array_equal(canyon_n, expect_n)
    assert np.all(canyon_n < open_n)
    assert canyon_n.mean() < 0.5 * open_n.mean()


def test_multipath_enters_only_through_near_wall_satellites():
    world = obstacle_array([Box(3.0, 23.0, -50.0, 50.0, 30.0)])
    pos = np.array([0.0, 0.0, 1.5])
    sky = sky_track([gps(), galileo(), glonass()], *PARIS, [3600.0])
    az, el = sky.az_rad[0], sky.el_rad[0]
    mp = np.full(az.size, 2.0)
    ep, out = _epoch(pos, az, el, obstacles=world, near=3.0, mp=mp)
    assert ep.fix and 0 < ep.n_near_wall < ep.n_visible
    keep = [
        i
        for i in range(az.size)
        if el[i] >= D(10.0) and not line_of_sight_blocked(pos, az[i], el[i], world)
    ]
    near = np.array([line_of_sight_near_obstacle(pos, az[i], el[i], world, 3.0) for i in keep])
    G = _geometry(az[keep], el[keep])
    # the receiver weights each satellite by its own variance: 1 m^2 of range noise, plus
    # 2^2 m^2 of multipath for a near-wall one (the _consts defaults)
    W = np.diag(1.0 / (1.0 + 4.0 * near))
    expect = np.linalg.solve(G.T @ W @ G, G.T @ W @ (2.0 * near))[:3]
    np.testing.assert_allclose(out[:3], expect, atol=1e-12)
    _, out_u = _epoch(pos, az, el, obstacles=world, near=3.0, mp=mp, weighting="uniform")
    np.testing.assert_allclose(out_u[:3], np.linalg.solve(G.T @ G, G.T @ (2.0 * near))[:3],
                               atol=1e-12)  # fmt: skip
    ep0, out0 = _epoch(pos, az, el, obstacles=world, near=0.0, mp=mp)
    assert ep0.n_near_wall == 0 and np.allclose(out0[:3], 0.0)


# ---------------------------------------------------------------- configuration and draws


def test_params_and_noise_are_seeded():
    p = GNSSParams(uere_correlation_time_s=2.0)
    sky = gnss_sky(p, 50, 10.0)
    assert sky.az_rad.shape == (50, 78) and sky.names == ("gps", "galileo", "glonass")
    a = gnss_noise(p, 50, sky.n_sats, 10.0, stream_key(1, 0))
    b = gnss_noise(p, 50, sky.n_sats, 10.0, stream_key(1, 0))
    c = gnss_noise(p, 50, sky.n_sats, 10.0, stream_key(2, 0))
    np.testing.assert_array_equal(a.range_m, b.range_m)
    np.testing.assert_array_equal(a.multipath_m, b.multipath_m)
    assert not np.allclose(a.range_m, c.range_m)
    # a whole run's worth at 10 Hz: the open-sky fix error has the DOP-scaled size
    n = 600
    sky = gnss_sky(GNSSParams(), n, 10.0)
    noise = gnss_noise(GNSSParams(uere_m=1.0), n, sky.n_sats, 10.0, stream_key(3, 0))
    gc = GNSSParams().consts()
    out = np.empty(6)
    h2, herr2 = [], []
    for e in range(n):
        ep = gnss_epoch(
            np.zeros(3),
            np.zeros(3),
            sky.az_rad[e],
            sky.el_rad[e],
            NO_OBSTACLES,
            gc,
            noise.range_m[e],
            noise.range_rate_mps[e],
            noise.multipath_m[e],
            out,
            np.empty((4, 4)),
            np.empty((3, 3, 3)),
        )
        assert ep.fix and 19 <= ep.n_visible <= 30
        h2.append(ep.hdop**2)
        herr2.append(out[0] ** 2 + out[1] ** 2)
    assert math.isclose(math.sqrt(np.mean(herr2)), math.sqrt(np.mean(h2)), rel_tol=0.1)


def test_params_validate():
    with pytest.raises(ScenarioError, match=r"constellations\[0\]"):
        GNSSParams(constellations=("beidou",))
    with pytest.raises(ScenarioError, match="min_satellites"):
        GNSSParams(min_satellites=3)
    with pytest.raises(ScenarioError, match="constellations"):
        GNSSParams(constellations=("gps", "gps"))
    assert set(CONSTELLATIONS) == {"gps", "galileo", "glonass"}


def test_fix_error_covariance_is_the_full_cofactor_block():
    # A street-canyon-like sky (satellites along one azimuth band) makes the horizontal error
    # ellipse long and tilted: the sample covariance of the fix error over many independent
    # pseudorange draws must equal UERE^2 (G^T G)^-1 [:3, :3], off-diagonal terms included.
    az = np.radians([20.0, 35.0, 200.0, 215.0, 110.0, 290.0, 0.0])
    el = np.radians([60.0, 30.0, 55.0, 25.0, 12.0, 15.0, 88.0])
    n, uere = 20000, 0.7
    rng = np.random.default_rng(11)
    gc = _consts(uere=uere)
    out = np.empty(6)
    H = np.empty((4, 4))
    cov = np.empty((3, 3, 3))
    errs = np.empty((n, 3))
    for i in range(n):
        ep = gnss_epoch(
            np.zeros(3),
            np.zeros(3),
            az,
            el,
            NO_OBSTACLES,
            gc,
            rng.standard_normal(az.size) * uere,
            np.zeros(az.size),
            np.zeros(az.size),
            out,
            H,
            cov,
        )
        errs[i] = out[:3]
    assert ep.fix
    expected = uere**2 * H[:3, :3]
    # equal weights (no multipath): the reported covariance is UERE^2 (G^T G)^-1
    np.testing.assert_allclose(cov[0], expected, rtol=1e-12)
    assert np.allclose(H, H.T)
    assert abs(expected[0, 1]) > 0.1 * math.sqrt(expected[0, 0] * expected[1, 1])  # tilted
    sample = np.cov(errs.T)
    # 20,000 draws: sampling error of a covariance entry ~ sqrt(2/n) of its scale (1 %).
    scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))
    assert np.all(np.abs(sample - expected) < 0.04 * scale)
    assert math.isclose(ep.hdop, math.sqrt(H[0, 0] + H[1, 1]), rel_tol=1e-12)


# ------------------------------------------------- the receiver reports what it does


def _canyon_sky():
    """Nine satellites, four of them near a wall (index 0-3): a street-canyon epoch."""
    az = np.radians([80.0, 100.0, 260.0, 280.0, 0.0, 180.0, 20.0, 200.0, 0.0])
    el = np.radians([20.0, 25.0, 18.0, 30.0, 60.0, 50.0, 35.0, 40.0, 88.0])
    near = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0], dtype=bool)
    return az, el, near


def _draws(weighting, n=20000, seed=5, uere=0.5, mp_sigma=1.5):
    """``n`` independent epochs of the canyon sky through the receiver's own compiled parts
    (weighted solve, RAIM statistic, covariances): white range noise on every satellite and
    multipath (independent per draw) on the near-wall ones, weighted as ``weighting`` says."""
    from quadnav.sensors.gnss import _fix_covariances, _inverse4, _solve_fix, _weighted_ss

    az, el, near = _canyon_sky()
    G = _geometry(az, el)
    k = az.size
    var = uere**2 + near * mp_sigma**2
    w = 1.0 / var if weighting == "model" else np.full(k, 1.0 / uere**2)
    mp_var = near * mp_sigma**2 if weighting == "model" else np.zeros(k)
    rng = np.random.default_rng(seed)
    A, x, Hw, cov = np.empty((4, 4)), np.empty(4), np.empty((4, 4)), np.empty((3, 3, 3))
    errs, raim = np.empty((n, 3)), np.empty(n)
    for i in range(n):
        eps = rng.standard_normal(k) * np.sqrt(uere**2 + near * mp_sigma**2)
        assert _solve_fix(G, eps, w, k, A, x)
        errs[i] = x[:3]
        raim[i] = _weighted_ss(G, eps, w, k, x)
    _inverse4(A, Hw)
    _fix_covariances(G, w, mp_var, k, Hw, cov)
    return errs, raim, cov, k


def test_weighted_fix_covariance_describes_the_error():
    """The weighted receiver's reported covariance (G^T W G)^-1 is the fix error's: the
    position NEES over 20,000 independent epochs averages 3 (its sampling error ~0.03), and
    the multipath share is the covariance of the near-wall satellites' part alone. The
    uniform receiver, which leaves the multipath out, is overconfident by the ratio the
    urban scenario measured (NEES ~ 9-10 there)."""
    errs, raim, cov, k = _draws("model")
    Ci = np.linalg.inv(cov[0])
    nees = np.einsum("ni,ij,nj->n", errs, Ci, errs)
    assert abs(nees.mean() - 3.0) < 0.1
    assert np.all(np.linalg.eigvalsh(cov[0] - cov[2]) > 0)  # the white share is left over
    # the share carried by multipath: the same gain applied to the multipath variances only
    az, el, near = _canyon_sky()
    G = _geometry(az, el)
    W = np.diag(1.0 / (0.25 + near * 2.25))
    K = np.linalg.solve(G.T @ W @ G, G.T @ W)[:3]
    np.testing.assert_allclose(cov[2], K @ np.diag(near * 2.25) @ K.T, atol=1e-12)
    errs_u, _, cov_u, _ = _draws("uniform")
    nees_u = np.einsum("ni,ij,nj->n", errs_u, np.linalg.inv(cov_u[0]), errs_u)
    assert nees_u.mean() > 3 * 3.0


def test_weighted_raim_statistic_is_chi_square_without_a_fault():
    """r^T W r with the receiver's own weights is chi-square with k - 4 dof: its mean is
    k - 4 and at the project's false-alarm probability 1e-5 essentially no epoch alarms; the
    multipath-blind statistic (residuals over UERE^2 alone) alarms on a share of epochs,
    which is where the urban flight's 69 RAIM alarms without any threat came from."""
    from scipy.stats import chi2

    _, raim, _, k = _draws("model")
    dof = k - 4
    assert abs(raim.mean() - dof) < 0.1
    thr = chi2.isf(1e-3, dof)
    assert np.mean(raim > thr) < 3e-3  # 1e-3 expected, 20,000 draws
    _, raim_u, _, _ = _draws("uniform")
    assert raim_u.mean() > 2 * dof and np.mean(raim_u > chi2.isf(1e-5, dof)) > 0.01


def test_correlated_inflation_matches_the_variance_of_a_correlated_mean():
    """(1 + phi) / (1 - phi) is the limit of N Var(mean of N AR(1) samples) / s^2; a
    scalar Kalman filter that estimates a constant from such samples with the inflated
    variance claims the variance its estimate has (NEES 1 over 4000 runs), while fusing them
    as white claims ~ (1 + phi) / (1 - phi) times too little."""
    from quadnav.navigation.fused import correlated_inflation

    T, tau = 0.1, 1.0
    kappa = correlated_inflation(T, tau)
    phi = math.exp(-T / tau)
    assert kappa == pytest.approx((1 + phi) / (1 - phi))
    N = 2000
    lags = np.arange(-(N - 1), N)
    exact = np.sum((N - np.abs(lags)) * phi ** np.abs(lags)) / N  # N Var(mean) / s^2
    assert exact == pytest.approx(kappa, rel=0.02)
    assert correlated_inflation(T, 0.0) == 1.0
    rng = np.random.default_rng(8)
    runs, n = 4000, 300
    z = rng.standard_normal((runs, n))
    e = np.empty((runs, n))
    e[:, 0] = z[:, 0]
    for j in range(1, n):
        e[:, j] = phi * e[:, j - 1] + math.sqrt(1 - phi**2) * z[:, j]
    for r_scale, lo, hi in ((kappa, 0.85, 1.2), (1.0, 0.6 * kappa, 1.4 * kappa)):
        # information filter on a constant: the estimate is the mean, its variance R / n
        est = e.mean(axis=1)
        claimed = r_scale / n
        nees = np.mean(est**2) / claimed
        assert lo < nees < hi, (r_scale, nees)
