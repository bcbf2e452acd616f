"""NLOS reception: a blocked satellite tracked through one specular reflection off a vertical
face (quadnav.sensors.gnss.nlos_reflection), against the closed forms of the geometry, and the
receiver's fix and RAIM statistic with such a satellite among clean ones."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from quadnav.noise import gauss_markov_sequence, stream_key
from quadnav.sensors.gnss import (
    WEIGHTINGS,
    Box,
    CN0Consts,
    Deck,
    GNSSConsts,
    GNSSNoise,
    GNSSParams,
    circular_reflection_power,
    cross_polar_ratio,
    facade_permittivity,
    galileo,
    glonass,
    gnss_epoch,
    gnss_epoch_cn0,
    gnss_noise,
    gps,
    line_of_sight_blocked,
    line_of_sight_near_obstacle,
    nlos_loss_db,
    nlos_reflection,
    obstacle_array,
    segment_hits_box,
    sky_track,
)
from quadnav.validation import ScenarioError

D = math.radians
DATA = Path(__file__).parent / "data"
STILL = np.zeros(3)


def _consts(nlos=True, near=3.0, uere=0.5, mp_sigma=1.0, loss_db=6.0):
    return GNSSConsts(
        D(10.0), 4, near, uere, 0.05, mp_sigma, WEIGHTINGS.index("model"), nlos, loss_db
    )


def _epoch(pos, az, el, world, gc, vel=STILL, er=None, cc=None):
    n = len(az)
    args = (
        np.asarray(pos, dtype=float), np.asarray(vel, dtype=float),
        np.asarray(az, dtype=float), np.asarray(el, dtype=float), world, gc,
        np.zeros(n) if er is None else np.asarray(er, dtype=float), np.zeros(n), np.zeros(n),
        np.empty(6), np.empty((4, 4)), np.empty((3, 3, 3)),
    )  # fmt: skip
    ep = gnss_epoch(*args) if cc is None else gnss_epoch_cn0(*args, cc)
    return ep, args[9], args[11]


def _geometry(az, el):
    az, el = np.asarray(az), np.asarray(el)
    u = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=1)
    return np.hstack([-u, np.ones((len(az), 1))])


# ---------------------------------------------------------------- one wall


D_WALL, H_WALL, Z_R = 5.0, 30.0, 2.0
#: A wall x in [-d - 10, -d] (its face x = -d looks east, n = +e_x), receiver at (0, 0, z_r).
WALL = obstacle_array([Box(-D_WALL - 10.0, -D_WALL, -500.0, 500.0, H_WALL)])
RECEIVER = np.array([0.0, 0.0, Z_R])


@pytest.mark.parametrize("az_deg", [40.0, 90.0, 135.0])
def test_single_wall_reflection_closed_form_and_the_top_of_the_face(az_deg):
    """Excess 2 d cos(el) |sin az|, reflection point (-d, d cot az, z_r + d tan(el) / |sin
    az|); it exists iff that point is below the top, tan el < (h - z_r) |sin az| / d."""
    az = D(az_deg)
    sa = abs(math.sin(az))
    el_top = math.atan((H_WALL - Z_R) * sa / D_WALL)
    for el in (D(15.0), D(50.0), el_top - D(0.1)):
        found, excess, rate, qx, qy, qz, _ = nlos_reflection(RECEIVER, STILL, az, el, WALL)
        assert found
        assert math.isclose(excess, 2.0 * D_WALL * math.cos(el) * sa, rel_tol=1e-12)
        assert qx == -D_WALL
        assert math.isclose(qy, D_WALL / math.tan(az), rel_tol=1e-9, abs_tol=1e-12)
        assert math.isclose(qz, Z_R + D_WALL * math.tan(el) / sa, rel_tol=1e-12)
        assert rate == 0.0  # a receiver at rest
    assert not nlos_reflection(RECEIVER, STILL, az, el_top + D(0.1), WALL)[0]
    # the satellite behind the wall (u . n < 0): the face cannot reflect it towards us
    assert not nlos_reflection(RECEIVER, STILL, az + math.pi, D(30.0), WALL)[0]


def test_a_satellite_behind_the_wall_has_no_reflection_and_a_receiver_inside_none():
    assert not nlos_reflection(RECEIVER, STILL, D(270.0), D(30.0), WALL)[0]
    inside = np.array([-D_WALL - 5.0, 0.0, 10.0])
    assert line_of_sight_blocked(inside, D(90.0), D(30.0), WALL)
    assert not nlos_reflection(inside, STILL, D(90.0), D(30.0), WALL)[0]


@pytest.mark.parametrize(("az_deg", "el_deg"), [(90.0, 30.0), (60.0, 45.0), (140.0, 20.0)])
def test_range_rate_bias_of_a_receiver_moving_towards_the_face(az_deg, el_deg):
    """Moving at -v e_x towards the face x = -d (n = +e_x): the excess 2 d (u . n) shrinks at
    2 (n . v) (u . n) = -2 v cos(el) |sin az|; moving along the face leaves it unchanged."""
    az, el, v = D(az_deg), D(el_deg), 3.0
    found, _, rate, *_ = nlos_reflection(RECEIVER, np.array([-v, 0.0, 0.0]), az, el, WALL)
    assert found
    assert math.isclose(rate, -2.0 * v * math.cos(el) * abs(math.sin(az)), rel_tol=1e-12)
    _, _, along, *_ = nlos_reflection(RECEIVER, np.array([0.0, v, 0.7]), az, el, WALL)
    assert along == 0.0
    # the rate is the derivative of the excess along the motion (central difference)
    h = 1e-4
    ahead = nlos_reflection(RECEIVER + [-v * h, 0.0, 0.0], STILL, az, el, WALL)[1]
    behind = nlos_reflection(RECEIVER - [-v * h, 0.0, 0.0], STILL, az, el, WALL)[1]
    assert math.isclose((ahead - behind) / (2 * h), rate, rel_tol=1e-8)


def test_a_third_box_on_the_first_leg_blocks_the_reflection():
    """Az 60, el 30: the leg from the receiver to the reflection point q = (-5, 2.89, 5.33)
    runs along (-5, 2.89, 3.33) t; a 5.5 m box at x in [-4, -1], y in [1.2, 1.7] stands on it
    (entered through its south face at t = 0.42, which faces away from the satellite, so the
    box reflects nothing itself): no reflection. The same box 2 m further north misses both
    legs and leaves the wall's reflection as it was."""
    az, el = D(60.0), D(30.0)
    found, excess, _, qx, qy, qz, _ = nlos_reflection(RECEIVER, STILL, az, el, WALL)
    assert found and math.isclose(excess, 7.5, rel_tol=1e-12)
    wall = Box(-D_WALL - 10.0, -D_WALL, -500.0, 500.0, H_WALL)
    on = obstacle_array([wall, Box(-4.0, -1.0, 1.2, 1.7, 5.5)])
    assert segment_hits_box(RECEIVER, np.array([qx, qy, qz]), on[1])
    assert not nlos_reflection(RECEIVER, STILL, az, el, on)[0]
    beside = obstacle_array([wall, Box(-4.0, -1.0, 3.2, 3.7, 5.5)])
    assert not segment_hits_box(RECEIVER, np.array([qx, qy, qz]), beside[1])
    assert nlos_reflection(RECEIVER, STILL, az, el, beside)[:3] == (True, excess, 0.0)


def test_a_box_on_the_way_out_blocks_the_reflection_and_one_in_front_reflects_first():
    """A box on the reflected leg from q towards the satellite (second leg) blocks it; a box
    whose own face lies in front of the wall on the first leg (entered through its east face,
    which faces the satellite) reflects it first, with the smaller excess 2 d' (u . n)."""
    az, el = D(60.0), D(30.0)
    wall = Box(-D_WALL - 10.0, -D_WALL, -500.0, 500.0, H_WALL)
    # the second leg from (-5, 2.89, 5.33) along (0.75, 0.43, 0.5): at t = 6 it is at
    # (-0.5, 5.49, 8.33)
    out = obstacle_array([wall, Box(-1.0, 0.0, 5.0, 6.0, 12.0)])
    assert not nlos_reflection(RECEIVER, STILL, az, el, out)[0]
    # the first leg crosses x = -2 at t = 0.4: (-2, 1.15, 3.33); a box x in [-3, -2] there
    front = obstacle_array([wall, Box(-3.0, -2.0, 0.7, 1.7, 5.0)])
    found, excess, _, qx, qy, qz, _ = nlos_reflection(RECEIVER, STILL, az, el, front)
    assert found and qx == -2.0
    assert math.isclose(qy, 2.0 / math.tan(az), rel_tol=1e-12)
    assert math.isclose(qz, Z_R + 2.0 * math.tan(el) / math.sin(az), rel_tol=1e-12)
    assert math.isclose(excess, 2.0 * 2.0 * math.cos(el) * math.sin(az), rel_tol=1e-12)


def test_segment_test_ends_on_a_face_as_a_graze():
    box = np.array([-15.0, -5.0, -500.0, 500.0, 0.0, 30.0, 0.0])
    p = np.array([0.0, 0.0, 2.0])
    assert not segment_hits_box(p, np.array([-5.0, 3.0, 6.0]), box)  # ends on the face
    assert segment_hits_box(p, np.array([-5.5, 3.0, 6.0]), box)  # ends inside
    assert not segment_hits_box(p, np.array([-4.0, 3.0, 6.0]), box)  # stops short
    assert not segment_hits_box(p, np.array([-6.0, 3.0, 40.0]), box)  # passes over its top


def test_of_two_faces_the_first_arrival():
    """A west wall (face x = -5 or -30) and a south block (face y = -12) both reflect a
    satellite in the north-east: the smaller excess, 2 d (u . n), is the one taken."""
    az, el = D(45.0), D(30.0)
    c = math.cos(el) * math.sin(az)  # u . n for both faces (az 45)
    south = Box(-4.0, 100.0, -25.0, -12.0, 50.0)
    for x_face, expect in ((-5.0, 2 * 5.0 * c), (-30.0, 2 * 12.0 * c)):
        world = obstacle_array([Box(x_face - 10.0, x_face, -100.0, 100.0, 50.0), south])
        found, excess, *_ = nlos_reflection(RECEIVER, STILL, az, el, world)
        assert found and math.isclose(excess, expect, rel_tol=1e-12)


# ---------------------------------------------------------------- a street canyon


#: Table 2's canyon about its axis: 60 m blocks at |x| > 8 m, receiver 10 m up in the middle.
CANYON = obstacle_array(
    [Box(-60.0, -8.0, -200.0, 200.0, 60.0), Box(8.0, 60.0, -200.0, 200.0, 60.0)]
)
IN_STREET = np.array([0.0, 0.0, 10.0])
EL_LOW = math.atan(50.0 / 24.0)  # 64.36 deg: the reflected leg clears the east roof above it
EL_HIGH = math.atan(50.0 / 8.0)  # 80.91 deg: the direct ray clears the east roof above it


def test_canyon_window_of_nlos_reception():
    """A satellite due east (az 90) across the street: its direct ray is blocked iff tan el <
    50/8; the west face reflects it over the east roof iff 10 + 24 tan el > 60. So it is NLOS
    exactly for el in (64.4, 80.9) deg with excess 16 cos el, lost below, direct above."""
    gc = _consts()
    for el_deg in np.arange(10.5, 90.0, 0.5):
        el = D(el_deg)
        ep, _, _ = _epoch(IN_STREET, [D(90.0)], [el], CANYON, gc)
        nlos = EL_LOW < el < EL_HIGH
        direct = el > EL_HIGH
        assert (ep.n_nlos, ep.n_visible) == (int(nlos), int(nlos or direct)), el_deg
        found, excess, *_ = nlos_reflection(IN_STREET, STILL, D(90.0), el, CANYON)
        assert found == (EL_LOW < el <= EL_HIGH)
        if found:
            assert math.isclose(excess, 16.0 * math.cos(el), rel_tol=1e-12)
    for el, nlos in ((EL_LOW - D(0.1), 0), (EL_LOW + D(0.1), 1), (EL_HIGH - D(0.1), 1)):
        assert _epoch(IN_STREET, [D(90.0)], [el], CANYON, gc)[0].n_nlos == nlos
    assert math.isclose(nlos_reflection(IN_STREET, STILL, D(90.0), D(70.0), CANYON)[1], 5.4723,
                        abs_tol=1e-4)  # fmt: skip
    # off, the blocked satellite is lost whatever its reflection
    ep, _, _ = _epoch(IN_STREET, [D(90.0)], [D(70.0)], CANYON, _consts(nlos=False))
    assert (ep.n_visible, ep.n_nlos) == (0, 0)


def _canyon_sky():
    """Seven clear satellites along the street (some near a wall) and one NLOS one (index 0,
    az 90, el 70: excess 16 cos 70 = 5.47 m)."""
    az = np.radians([90.0, 0.0, 180.0, 10.0, 190.0, 350.0, 0.0, 175.0])
    el = np.radians([70.0, 20.0, 25.0, 60.0, 60.0, 55.0, 88.0, 70.0])
    return az, el


def test_fix_error_and_raim_with_one_nlos_satellite():
    """All other errors zero: the fix error is the NLOS satellite's column of the weighted
    gain, K[:, i] excess, K = (G^T W G)^-1 G^T W, and the RAIM statistic w_i excess^2 (1 -
    h_ii), h_ii = w_i G_i (G^T W G)^-1 G_i^T, exactly. The receiver weights the NLOS satellite
    as a near-wall one (uere^2 + sigma_mp^2) and its covariance does not contain the bias."""
    az, el = _canyon_sky()
    gc = _consts()
    ep, out, cov = _epoch(IN_STREET, az, el, CANYON, gc)
    assert ep.fix and ep.n_visible == az.size and ep.n_nlos == 1
    assert line_of_sight_blocked(IN_STREET, az[0], el[0], CANYON)
    sky = list(zip(az, el, strict=True))
    assert not any(line_of_sight_blocked(IN_STREET, a, e, CANYON) for a, e in sky[1:])
    near = np.array([line_of_sight_near_obstacle(IN_STREET, a, e, CANYON, 3.0) for a, e in sky])
    assert near[0] and 1 < near.sum() < az.size and ep.n_near_wall == near.sum()
    w = 1.0 / (0.25 + 1.0 * near)
    G = _geometry(az, el)
    N = G.T @ (w[:, None] * G)
    K = np.linalg.solve(N, G.T * w)
    excess = 16.0 * math.cos(el[0])
    np.testing.assert_allclose(out[:3], K[:3, 0] * excess, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out[3:], 0.0, atol=0.0)  # at rest: no range-rate bias
    h_ii = w[0] * G[0] @ np.linalg.solve(N, G[0])
    assert math.isclose(ep.raim_statistic, w[0] * excess**2 * (1.0 - h_ii), rel_tol=1e-10)
    np.testing.assert_allclose(cov[0], np.linalg.inv(N)[:3, :3], rtol=1e-10)
    # the same sky without NLOS reception: seven satellites, no error at all
    ep0, out0, _ = _epoch(IN_STREET, az, el, CANYON, _consts(nlos=False))
    assert ep0.n_visible == az.size - 1 and ep0.n_nlos == 0
    np.testing.assert_array_equal(out0, 0.0)


def test_velocity_error_of_a_moving_receiver_with_one_nlos_satellite():
    """Flying at v = -v e_x (towards the west face): the NLOS range rate is biased by
    -2 v cos el (az 90), and the velocity fix error is that times its column of the
    (equally weighted) range-rate gain (G^T G)^-1 G^T."""
    az, el = _canyon_sky()
    v = 4.0
    ep, out, _ = _epoch(IN_STREET, az, el, CANYON, _consts(), vel=[-v, 0.0, 0.0])
    assert ep.n_nlos == 1
    G = _geometry(az, el)
    Kv = np.linalg.solve(G.T @ G, G.T)
    np.testing.assert_allclose(out[3:], Kv[:3, 0] * (-2.0 * v * math.cos(el[0])), rtol=1e-10)


def _dll_var(cn0_dbhz, spacing=0.5, t=0.02):
    """The DLL's thermal jitter variance up to its constant factor (Kaplan and Hegarty)."""
    c = 10.0 ** (cn0_dbhz / 10.0)
    return spacing / (2.0 * c) * (1.0 + 2.0 / (t * c * (2.0 - spacing)))


def test_reflection_loss_with_a_c_n0_model():
    """With a C/N0 model the NLOS satellite's C/N0 is nlos_reflection_loss_db below its
    nominal: a threshold just above that loses it, one just below keeps it, at nom - loss, its
    range variance scaled by the DLL's jitter ratio; the clear satellites are the same."""
    az, el = _canyon_sky()
    h, z = 37.0, 47.0
    nom = h + (z - h) * np.sin(el)
    for loss in (6.0, 2.0):
        gc = _consts(loss_db=loss)
        refl = nom[0] - loss
        for thr, tracked in ((refl + 0.01, False), (refl - 0.01, True)):
            ep, _, _ = _epoch(IN_STREET, az, el, CANYON, gc, cc=CN0Consts(0.0, h, z, thr, 0.5))
            clear = nom[1:][nom[1:] >= thr]
            assert clear.size == np.count_nonzero(nom[1:] >= refl + 0.01) >= 4
            cn0 = np.append(clear, refl) if tracked else clear
            assert (ep.n_nlos, ep.n_visible) == (int(tracked), cn0.size)
            assert math.isclose(ep.cn0_mean_dbhz, cn0.mean(), rel_tol=1e-12)
            scale = _dll_var(refl) / _dll_var(nom[0]) if tracked else None
            expect = (clear.size + scale) / cn0.size if tracked else 1.0
            assert math.isclose(ep.range_var_scale, expect, rel_tol=1e-12)


# ---------------------------------------------------------------- off: as before


def _urban_world():
    """urban-delivery's world, as its scenario file had it when NLOS reception came."""
    return obstacle_array(
        [
            Box(20.0, 100.0, 12.0, 52.0, 45.0),
            Box(20.0, 100.0, -52.0, -12.0, 45.0),
            Deck(50.0, 70.0, -12.0, 12.0, 12.0, 14.0),
            Deck(118.0, 134.0, -40.0, 40.0, 11.0, 13.0),
        ]
    )


def _fixed_noise(params, n, n_sats, rate_hz, seed):
    """The GNSS errors the reference file was computed from: NumPy's default generator's
    normals (range, range rate, multipath in that order) through the models' Gauss-Markov
    filters, as the receiver drew them before its streams were counter-based. The test's
    inputs, not the receiver's streams, so they stay what the reference was made with."""
    rng = np.random.default_rng(seed)
    z_r, z_v, z_m = (rng.standard_normal((n, n_sats)) for _ in range(3))
    if params.uere_correlation_time_s > 0.0:
        r = gauss_markov_sequence(params.uere_m, params.uere_correlation_time_s, rate_hz, z_r)
    else:
        r = params.uere_m * z_r
    mp = gauss_markov_sequence(
        params.multipath_sigma_m, params.multipath_correlation_time_s, rate_hz, z_m
    )
    return GNSSNoise(r, params.range_rate_noise_mps * z_v, mp)


def bit_identity_cases():
    """Positions over urban-delivery's world (along and across the street, under both
    bridges, in the open) with one sky epoch and one draw of the noise each. The inputs are
    rounded to multiples of 2^-30 so that they are the same on every machine."""
    xs = [-10.0, 10.0, 25.0, 40.0, 55.0, 60.0, 65.0, 80.0, 95.0, 110.0, 122.0, 130.0, 145.0]
    grid = [(x, y, z) for x in xs for y in (-9.0, 0.0, 7.0) for z in (3.0, 8.0)]
    pos = np.array(grid)
    n = len(grid)
    sky = sky_track([gps(), galileo(), glonass()], 48.85, 2.35, 50.0, 900.0 * np.arange(n))
    params = GNSSParams(uere_m=0.5, multipath_sigma_m=1.0)
    noise = _fixed_noise(params, n, sky.n_sats, 10.0, 2024)

    def q(a):
        return np.round(np.asarray(a) * 2.0**30) / 2.0**30

    vel = np.tile([2.0, -1.0, 0.5], (n, 1))
    return (pos, vel, q(sky.az_rad), q(sky.el_rad), q(noise.range_m), q(noise.range_rate_mps),
            q(noise.multipath_m))  # fmt: skip


def epoch_outputs(gc, cases):
    """Per case, the epoch's fields then out_error, out_cofactor and out_cov (61 numbers),
    without and with a C/N0 model (a 3 dB loss)."""
    pos, vel, az, el, rng_e, rate_e, mp = cases
    world = _urban_world()
    cc = CN0Consts(3.0, 37.0, 47.0, 30.0, 0.5)
    rows = []
    for i in range(pos.shape[0]):
        for model in (False, True):
            err, cof, cov = np.empty(6), np.empty((4, 4)), np.empty((3, 3, 3))
            args = (pos[i], vel[i], az[i], el[i], world, gc, rng_e[i], rate_e[i], mp[i], err,
                    cof, cov)  # fmt: skip
            ep = gnss_epoch_cn0(*args, cc) if model else gnss_epoch(*args)
            rows.append(np.concatenate([np.array(ep[:12], dtype=float), err, cof.ravel(),
                                        cov.ravel()]))  # fmt: skip
    return np.array(rows)


def test_off_every_output_is_what_it_was_before_the_reflections():
    """nlos = false: over 78 positions of urban-delivery's world, each epoch's fields, fix
    error, cofactor and covariances are bit-identical to those computed by the commit before
    NLOS reception (tests/data/gnss_epochs_before_nlos.npz, written by epoch_outputs on commit
    c81d672, whose gnss_epoch had no velocity argument). On, some of them change."""
    ref = np.load(DATA / "gnss_epochs_before_nlos.npz")["outputs"]
    params = GNSSParams(uere_m=0.5, multipath_sigma_m=1.0)
    assert not params.nlos and params.consts().nlos is False
    cases = bit_identity_cases()
    off = epoch_outputs(params.consts(), cases)
    assert off.shape == ref.shape
    np.testing.assert_array_equal(off, ref)
    on = epoch_outputs(params.consts()._replace(nlos=True), cases)
    changed = np.any(~((on == ref) | (np.isnan(on) & np.isnan(ref))), axis=1)
    assert 0 < changed.sum() < changed.size


def test_params_validate_and_reach_the_consts():
    gc = GNSSParams(nlos=True, nlos_reflection_loss_db=9.5).consts()
    assert gc.nlos is True and gc.nlos_reflection_loss_db == 9.5
    assert GNSSConsts(0.1, 4, 3.0, 0.3, 0.05, 2.0, 1).nlos is False  # defaults: off, 6 dB
    with pytest.raises(ScenarioError, match="nlos_reflection_loss_db"):
        GNSSParams(nlos_reflection_loss_db=-1.0)
    with pytest.raises(ScenarioError, match="nlos_reflection_loss_db"):
        GNSSParams(nlos_reflection_loss_db=41.0)
    with pytest.raises(ScenarioError, match="nlos"):
        GNSSParams(nlos=1)


# ---------------------------------------------------------------- the reflection's C/N0 loss


def _snell_fresnel(psi, n):
    """Fresnel's amplitude coefficients of a lossless dielectric of index n at the grazing
    angle psi, written from Snell's law (an independent form: cos of the incidence angle is
    sin psi, sin theta_t = cos psi / n), both -1 at grazing."""
    ci = math.sin(psi)
    ct = math.sqrt(1.0 - (math.cos(psi) / n) ** 2)
    r_s = (ci - n * ct) / (ci + n * ct)
    r_p = (n * ci - ct) / (n * ci + ct)
    return r_s, r_p


@pytest.mark.parametrize("psi_deg", [1.0, 10.0, 24.0, 41.0, 60.0, 80.0, 90.0])
def test_circular_reflection_against_snells_law_fresnel(psi_deg):
    """A lossless eps = 5: the hand-keeping and hand-reversing powers are ((r_s + r_p) / 2)^2
    and ((r_p - r_s) / 2)^2 of the Snell-form coefficients, to 1e-12."""
    psi = D(psi_deg)
    r_s, r_p = _snell_fresnel(psi, math.sqrt(5.0))
    co, x = circular_reflection_power(math.sin(psi), complex(5.0, 0.0))
    assert math.isclose(co, ((r_s + r_p) / 2) ** 2, rel_tol=1e-12, abs_tol=1e-15)
    assert math.isclose(x, ((r_p - r_s) / 2) ** 2, rel_tol=1e-12, abs_tol=1e-15)


def test_circular_reflection_limits_brewster_and_metal():
    """Grazing keeps the hand (co -> 1); normal incidence reverses it all, x = ((sqrt(eps) -
    1) / (sqrt(eps) + 1))^2; at Brewster's angle (r_p = 0) the two are equal; a metal face
    reverses the hand at every angle; concrete at L1 is ITU-R P.2040's 5.24 - 0.75j."""
    eps = complex(5.0, 0.0)
    co, x = circular_reflection_power(1e-9, eps)
    assert co > 1.0 - 1e-8 and x < 1e-8
    co, x = circular_reflection_power(1.0, eps)
    assert co < 1e-20 and math.isclose(x, ((5**0.5 - 1) / (5**0.5 + 1)) ** 2, rel_tol=1e-12)
    brewster = math.atan(1.0 / math.sqrt(5.0))
    co, x = circular_reflection_power(math.sin(brewster), eps)
    assert math.isclose(co, x, rel_tol=1e-12)
    metal = facade_permittivity("metal")
    for s in (0.1, 0.5, 1.0):
        co, x = circular_reflection_power(s, metal)
        assert co < 1e-5 and x > 0.995
    concrete = facade_permittivity("concrete")
    assert abs(concrete - complex(5.24, -0.752)) < 5e-4


def test_cross_polar_ratio_and_the_loss_over_elevation():
    """A circular antenna (AR 0 dB) rejects the reversed hand fully, a 3 dB one by 15.34 dB;
    the loss is -10 log10(co + x X(AR(el))) with AR linear in sin(el) between the horizon's and
    zenith's values."""
    assert cross_polar_ratio(0.0) == 0.0
    assert math.isclose(10.0 * math.log10(cross_polar_ratio(3.0)), -15.34, abs_tol=0.01)
    assert cross_polar_ratio(60.0) > 0.99
    eps = facade_permittivity("concrete")
    s = math.sin(D(41.0))
    co, x = circular_reflection_power(s, eps)
    for el_deg, ar in ((0.0, 10.0), (90.0, 3.0), (30.0, 6.5)):
        want = -10.0 * math.log10(co + x * cross_polar_ratio(ar))
        assert math.isclose(nlos_loss_db(s, D(el_deg), eps, 3.0, 10.0), want, rel_tol=1e-12)
    assert 13.0 < nlos_loss_db(s, D(40.0), eps, 3.0, 10.0) < 15.5


def test_computed_reflection_loss_decides_tracking():
    """With the loss computed (nlos_reflection_loss_db < 0) the canyon's NLOS satellite (az 90,
    el 70, off the west face at grazing angle asin(cos 70)) arrives nlos_loss_db below its
    nominal C/N0: a threshold just above that loses it, one just below keeps it."""
    az, el = _canyon_sky()
    h, z = 37.0, 47.0
    gc = _consts(loss_db=-1.0)
    nom = h + (z - h) * math.sin(el[0])
    loss = nlos_loss_db(math.cos(el[0]), el[0], gc.facade_eps, 3.0, 10.0)
    assert 5.0 < loss < 20.0  # 7.9 dB: a 20 deg grazing angle, near Brewster
    for thr, tracked in ((nom - loss + 0.01, 0), (nom - loss - 0.01, 1)):
        ep, _, _ = _epoch(IN_STREET, az, el, CANYON, gc, cc=CN0Consts(0.0, h, z, thr, 0.5))
        assert ep.n_nlos == tracked


def test_bad_facade_and_antenna_settings_are_refused():
    with pytest.raises(ScenarioError, match="facade_material"):
        GNSSParams(facade_material="cardboard")
    with pytest.raises(ScenarioError, match="antenna_axial_ratio_db"):
        GNSSParams(antenna_axial_ratio_db=(3.0,))
    with pytest.raises(ScenarioError, match=r"antenna_axial_ratio_db\[1\]"):
        GNSSParams(antenna_axial_ratio_db=(10.0, 3.0))
    with pytest.raises(ScenarioError, match="nlos_reflection_loss_db"):
        GNSSParams(nlos_reflection_loss_db=-3.0)
    assert GNSSParams().consts().nlos_reflection_loss_db == -1.0
    assert GNSSParams(nlos_reflection_loss_db=6.0).consts().nlos_reflection_loss_db == 6.0


def test_cn0_template_mask_leaves_out_the_reflection_not_the_direct_signals():
    """The canyon's reflected satellite arrives 7.9 dB under its template: a 6 dB mask leaves
    it out (n_masked 1, not used, not in the C/N0 mean), a 9 dB one keeps it; a jammer's loss
    common to every satellite moves the template with it, so the same satellite is masked and
    no direct one is; without a mask nothing is."""
    az, el = _canyon_sky()
    h, z, thr = 37.0, 47.0, 20.0
    nom = h + (z - h) * np.sin(el)
    loss = nlos_loss_db(math.cos(el[0]), el[0], _consts().facade_eps, 3.0, 10.0)
    for jam in (0.0, 3.0):
        cc = CN0Consts(jam, h, z, thr, 0.5)
        ep, _, _ = _epoch(IN_STREET, az, el, CANYON, _consts(loss_db=-1.0)._replace(
            cn0_mask_db=6.0), cc=cc)  # fmt: skip
        assert (ep.n_masked, ep.n_nlos, ep.n_visible) == (1, 0, az.size - 1)
        assert math.isclose(ep.cn0_mean_dbhz, (nom[1:] - jam).mean(), rel_tol=1e-12)
        ep, _, _ = _epoch(IN_STREET, az, el, CANYON, _consts(loss_db=-1.0)._replace(
            cn0_mask_db=9.0), cc=cc)  # fmt: skip
        assert (ep.n_masked, ep.n_nlos, ep.n_visible) == (0, 1, az.size)
        expect = np.append(nom[1:] - jam, nom[0] - jam - loss).mean()
        assert math.isclose(ep.cn0_mean_dbhz, expect, rel_tol=1e-12)
    ep, _, _ = _epoch(IN_STREET, az, el, CANYON, _consts(loss_db=-1.0), cc=cc)
    assert (ep.n_masked, ep.n_nlos) == (0, 1)
    with pytest.raises(ScenarioError, match="cn0_mask_db"):
        GNSSParams(cn0_mask_db=-1.0)


def test_cn0_scatter_moves_the_mask_both_ways():
    """The scatter is added to each satellite's C/N0: 2 dB less on the canyon's 7.9 dB
    reflection puts it beyond a 9 dB mask (a detection the exact C/N0 misses), 7 dB less on a
    direct satellite puts it beyond a 6 dB one (a direct signal dropped), and a scatter of
    zeros is the same epoch as none."""
    az, el = _canyon_sky()
    h, z, thr = 37.0, 47.0, 20.0
    gc = _consts(loss_db=-1.0)

    def epoch(mask, scatter):
        cc = CN0Consts(0.0, h, z, thr, 0.5, np.asarray(scatter, dtype=float))
        return _epoch(IN_STREET, az, el, CANYON, gc._replace(cn0_mask_db=mask), cc=cc)[0]

    none = np.zeros(0)
    assert (epoch(9.0, none).n_masked, epoch(9.0, none).n_nlos) == (0, 1)
    assert epoch(9.0, np.zeros(az.size)) == epoch(9.0, none)
    reflected_weaker = np.zeros(az.size)
    reflected_weaker[0] = -2.0
    assert (epoch(9.0, reflected_weaker).n_masked, epoch(9.0, reflected_weaker).n_nlos) == (1, 0)
    direct_weaker = np.zeros(az.size)
    direct_weaker[3] = -7.0
    ep = epoch(6.0, direct_weaker)
    assert (ep.n_masked, ep.n_nlos, ep.n_visible) == (2, 0, az.size - 2)


def test_cn0_scatter_moves_no_other_draw_and_has_its_sigma_and_correlation():
    """gnss.cn0_sigma_db takes the fourth normal of each epoch's and satellite's counter, so
    the range, rate and multipath errors are the same with or without it; the scatter has the
    set standard deviation and the Gauss-Markov lag-one correlation exp(-T / tau)."""
    n, s, rate = 400, 60, 10.0
    off = gnss_noise(GNSSParams(), n, s, rate, stream_key(7, 0))
    on = gnss_noise(GNSSParams(cn0_sigma_db=2.0, cn0_correlation_time_s=1.0), n, s, rate,
                    stream_key(7, 0))  # fmt: skip
    assert off.cn0_db.shape == (0, 0) and on.cn0_db.shape == (n, s)
    for a, b in ((off.range_m, on.range_m), (off.range_rate_mps, on.range_rate_mps),
                 (off.multipath_m, on.multipath_m)):  # fmt: skip
        np.testing.assert_array_equal(a, b)
    c = on.cn0_db
    assert abs(c.std() / 2.0 - 1.0) < 0.05
    phi = np.sum(c[1:] * c[:-1]) / np.sum(c[:-1] ** 2)
    assert abs(phi - math.exp(-0.1)) < 0.01
    with pytest.raises(ScenarioError, match="cn0_sigma_db"):
        GNSSParams(cn0_sigma_db=-1.0)
    with pytest.raises(ScenarioError, match="cn0_correlation_time_s"):
        GNSSParams(cn0_correlation_time_s=0.0)
