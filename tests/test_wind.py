"""Wind: Dryden scales, spectra and variance of the generated turbulence; drag invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import welch

from quadnav.frames import rotation_body_to_world
from quadnav.noise import stream_key
from quadnav.validation import ScenarioError
from quadnav.vehicle.wind import (
    FT,
    W20_MPS,
    DragParams,
    WindParams,
    drag_force_world,
    dryden_low_altitude,
    dryden_psd,
    dryden_turbulence,
    rotate_rows,
    wind_axes_to_world,
    wind_consts,
    wind_rows,
    wind_sequence,
)


def test_low_altitude_scales():
    # at 1000 ft the denominator is 1: all length scales are the altitude, all sigmas 0.1 W20
    s = dryden_low_altitude(1000 * FT, 10.0)
    np.testing.assert_allclose(s[:3], 1.0, rtol=1e-12)
    np.testing.assert_allclose(s[3:], 1000 * FT, rtol=1e-12)
    # at 100 ft, by hand: den = 0.177 + 0.0823 = 0.2593
    s = dryden_low_altitude(100 * FT, W20_MPS["moderate"])
    den = 0.2593
    assert math.isclose(s.sigma_w_mps, 0.1 * 30 * 1852 / 3600, rel_tol=1e-12)
    assert math.isclose(s.sigma_u_mps, s.sigma_w_mps / den**0.4, rel_tol=1e-12)
    assert math.isclose(s.length_u_m, 100 / den**1.2 * FT, rel_tol=1e-12)
    assert s.length_w_m == 100 * FT and s.length_v_m == s.length_u_m
    assert math.isclose(W20_MPS["light"], 7.7167, rel_tol=1e-4)


def test_spectra_integrate_to_the_variance():
    w = np.concatenate([np.linspace(0, 10, 200001), np.geomspace(10, 1e6, 200001)[1:]])
    for axis in "uvw":
        phi = dryden_psd(w, 1.3, 40.0, 8.0, axis)
        assert math.isclose(np.trapezoid(phi, w), 1.3**2, rel_tol=2e-3)


def _band_ratios(x, fs, sigma, length, v, axis, nperseg, bands):
    f, pxx = welch(x, fs=fs, nperseg=nperseg)
    theory = 2 * math.pi * dryden_psd(2 * math.pi * f, sigma, length, v, axis)
    out = []
    for lo, hi in bands:
        sel = (f >= lo) & (f < hi)
        out.append(pxx[sel].mean() / theory[sel].mean())
    return np.array(out)


def test_turbulence_psd_matches_dryden():
    """h = 50 m, V = 10 m/s, W20 = 15 kt, 20 Hz for 16,384 s. Welch with 4096-sample (205 s)
    segments: ~159 averages (50 % overlap), so one bin scatters by ~8-11 %; six log-spaced bands
    from 0.03 Hz (>= 6 bins, clear of the DC leakage of the Hann window) to 2 Hz (a tenth of the
    sampling rate, where folding at Nyquist adds < 3 %) average >= 6 bins each, <= 5 % scatter:
    each band's mean PSD must be within 15 % of the Dryden formula's."""
    fs, v = 20.0, 10.0
    scales = dryden_low_altitude(50.0, W20_MPS["light"])
    x = dryden_turbulence(scales, v, 16384 * 20, fs, stream_key(10, 0))
    edges = np.geomspace(0.03, 2.0, 7)
    bands = list(zip(edges[:-1], edges[1:], strict=True))
    for col, axis, sigma, length in (
        (0, "u", scales.sigma_u_mps, scales.length_u_m),
        (1, "v", scales.sigma_v_mps, scales.length_v_m),
        (2, "w", scales.sigma_w_mps, scales.length_w_m),
    ):
        r = _band_ratios(x[:, col], fs, sigma, length, v, axis, 4096, bands)
        np.testing.assert_allclose(r, 1.0, atol=0.15, err_msg=f"{axis}: {np.round(r, 3)}")


def test_turbulence_variance_and_stationary_start():
    """h = 10 m, V = 20 m/s (T_u = L_u / V = 3.4 s, T_w = 0.5 s), 20 Hz for 20,000 s: the
    sample variance of a process with correlation time T over a record of length D scatters by
    about sqrt(2 T / D) (<= 2 % here): 8 % allowed on the std. The first sample of 500
    independent runs also has std sigma (the filters start stationary; the std of 500 draws
    scatters by 3.2 %: 12 % allowed)."""
    scales = dryden_low_altitude(10.0, W20_MPS["moderate"])
    x = dryden_turbulence(scales, 20.0, 400_000, 20.0, stream_key(11, 0))
    sig = np.array(scales[:3])
    np.testing.assert_allclose(x.std(axis=0), sig, rtol=0.08)
    first = np.array(
        [dryden_turbulence(scales, 20.0, 2, 20.0, stream_key(s, 0))[0] for s in range(500)]
    )
    np.testing.assert_allclose(first.std(axis=0), sig, rtol=0.12)


def test_wind_sequence_is_seeded_and_aligned_with_the_mean_wind():
    p = WindParams((0.0, 6.0, 0.0), "dryden", W20_MPS["light"], 20.0, 6.0)
    a = wind_sequence(p, 5000, 100.0, stream_key(1, 0))
    b = wind_sequence(p, 5000, 100.0, stream_key(1, 0))
    c = wind_sequence(p, 5000, 100.0, stream_key(2, 0))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    # the longitudinal component (u) lies along the mean wind, here north (world y)
    turb = dryden_turbulence(p.scales(), 6.0, 5000, 100.0, stream_key(1, 0))
    np.testing.assert_allclose(a[:, 1] - 6.0, turb[:, 0], atol=1e-12)
    np.testing.assert_allclose(a[:, 0], -turb[:, 1], atol=1e-12)
    np.testing.assert_allclose(a[:, 2], turb[:, 2], atol=1e-12)
    # no turbulence: exactly the mean wind
    calm = WindParams((3.0, -1.0, 0.0))
    np.testing.assert_array_equal(
        wind_sequence(calm, 10, 100.0, stream_key(1, 0)), [[3.0, -1.0, 0.0]] * 10
    )
    R = wind_axes_to_world((1.0, 1.0, 0.0))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R[:, 0], [math.sqrt(0.5), math.sqrt(0.5), 0.0])


@pytest.mark.parametrize("n", [2, 16384, 16385, 32769, 180001])
def test_blocked_rotation_is_the_full_product_bit_for_bit(n):
    # rotate_rows splits the BLAS product to keep it single-threaded; the wind of every seed
    # must stay what the one product gave (issue 8, item 5).
    rng = np.random.default_rng(n)
    v = rng.standard_normal((n, 3)) * 1.7
    for mean in ((-2.0, 1.0, 0.0), (0.3, -4.0, 0.5), (0.0, 0.0, 0.0)):
        R = wind_axes_to_world(mean)
        full = v @ R.T
        got = rotate_rows(v, R)
        np.testing.assert_array_equal(got, full)
        assert np.array_equal(np.signbit(got), np.signbit(full))


def test_wind_params_validate():
    with pytest.raises(ScenarioError, match="altitude_m"):
        WindParams(altitude_m=1.0)
    with pytest.raises(ScenarioError, match="turbulence"):
        WindParams(turbulence="von_karman")
    with pytest.raises(ScenarioError, match="mean_world_mps"):
        WindParams(mean_world_mps=(1.0, 2.0))
    with pytest.raises(ScenarioError, match=r"linear_N_per_mps\[z\]"):
        DragParams(linear_N_per_mps=(0.1, 0.1, -1.0))


def test_drag_opposes_airspeed_and_vanishes_without_it():
    dc = DragParams().consts()
    rng = np.random.default_rng(3)
    for _ in range(200):
        R = rotation_body_to_world(*rng.uniform(-1.0, 1.0, 3))
        vel = rng.normal(0.0, 5.0, 3)
        wind = rng.normal(0.0, 5.0, 3)
        f = np.array(drag_force_world(vel, wind, R, dc))
        v_air = vel - wind
        assert f @ v_air < 0.0
        f_back = np.array(drag_force_world(-vel, -wind, R, dc))
        np.testing.assert_allclose(f_back, -f, atol=1e-12)
        np.testing.assert_allclose(drag_force_world(wind, wind, R, dc), 0.0, atol=0.0)


def test_drag_per_axis_in_the_body_frame():
    dc = DragParams((0.3, 0.4, 0.7), (0.01, 0.02, 0.03)).consts()
    v = np.array([2.0, -3.0, 1.0])
    f = drag_force_world(v, np.zeros(3), np.eye(3), dc)
    np.testing.assert_allclose(f, [-(0.3 + 0.02) * 2, (0.4 + 0.06) * 3, -(0.7 + 0.03) * 1])
    # yawed by 90 deg: world +x is body -y, so motion along world x feels the body-y coefficients
    R = rotation_body_to_world(0.0, 0.0, math.pi / 2)
    f = drag_force_world(np.array([2.0, 0.0, 0.0]), np.zeros(3), R, dc)
    np.testing.assert_allclose(f, [-(0.4 + 0.04) * 2, 0.0, 0.0], atol=1e-12)
    # a hovering body in a 5 m/s wind blowing towards -x is pushed along the wind
    f = drag_force_world(np.zeros(3), np.array([-5.0, 0.0, 0.0]), np.eye(3), dc)
    assert math.isclose(f[0], -(0.3 + 0.05) * 5)


@pytest.mark.parametrize(
    ("params", "n"),
    [
        # urban-delivery's breeze and turbulence, a minute at 1 kHz
        (WindParams((-2.0, 1.0, 0.0), "dryden", 4.0, 10.0, 2.5), 60001),
        # another direction (every term of the rotation), a stronger wind
        (WindParams((0.3, -4.0, 0.5), "dryden", W20_MPS["light"], 20.0, 6.0), 40000),
        # turbulence with no mean wind (u along world x), and no intensity at all
        (WindParams((0.0, 0.0, 0.0), "dryden", 3.0, 30.0, 1.0), 5000),
        (WindParams((1.0, 1.0, 0.0), "dryden", 0.0, 30.0, 1.0), 5000),
        # no turbulence: the mean wind only (nothing drawn)
        (WindParams((3.0, -1.0, 0.0)), 20000),
    ],
)  # fmt: skip
def test_the_loops_wind_is_the_whole_run_sequence_bit_for_bit(params, n):
    """The loop draws its wind tick by tick (blow): row for row the whole-run sequence of
    wind_sequence (NumPy's shaping filters, BLAS's rotation), gust included, down to the sign
    of zeros; the filters carried from tick to tick, the normals addressed by the tick."""
    key = stream_key(7, 5)
    gust = (slice(12000, 15001), np.array([3.0, -1.0, 0.5]))
    want = wind_sequence(params, n, 1000.0, key)
    want[gust[0]] += gust[1]
    got = wind_rows(wind_consts(params, 1000.0, key, gust), n)
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))


def test_still_air_blows_nothing():
    got = wind_rows(wind_consts(WindParams(), 1000.0, stream_key(1, 5)), 100)
    assert not got.any()


def test_a_run_flown_in_several_calls_of_the_loop_is_the_one_call_flight_bit_for_bit():
    """The wind's shaping filters ride in the vehicle's state bundle: a run flown in calls of
    the loop that stop anywhere (as the Gymnasium environment steps it) is the one-call
    flight, in turbulence."""
    from quadnav.navigation.fused import make_fusion_workspace
    from quadnav.navigation.paper_ukf import make_workspace
    from quadnav.sim.loop import (
        CLOCK_DONE,
        CLOCK_LOGGED,
        make_buffers,
        make_clock,
        prepare,
        ready_kernel_call,
        run_prepared,
    )
    from quadnav.sim.scenarios import load_scenario

    sc = load_scenario("urban-delivery", {"physics.duration_s": 20.0})
    whole = prepare(sc, 4)
    buf_a, clock_a = make_buffers(whole.n_log), make_clock()
    run_prepared(whole, buf_a, make_workspace(), make_fusion_workspace(), clock_a)

    pieces = prepare(sc, 4)
    buf_b, clock_b = make_buffers(pieces.n_log), make_clock()
    kernel, args, _ = ready_kernel_call(
        pieces, buf_b, make_workspace(), make_fusion_workspace(), clock_b
    )
    steps = iter([1, 2, 997, 4096, 7, 3001])
    while not clock_b[CLOCK_DONE]:
        kernel(*args[:-1], next(steps, 10_000))
    assert clock_a[CLOCK_LOGGED] == clock_b[CLOCK_LOGGED] > 0
    for name in buf_a._fields:
        np.testing.assert_array_equal(getattr(buf_a, name), getattr(buf_b, name), err_msg=name)
