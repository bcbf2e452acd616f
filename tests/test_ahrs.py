"""The AHRS (a GNSS-aided complementary filter) against closed forms, and its place in the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy.linalg import expm

import quadnav
from quadnav.frames import rotation_body_to_world
from quadnav.navigation.ahrs import (
    ahrs_align,
    ahrs_step,
    gnss_tilt_error,
    quat_euler,
    quat_from_euler,
    quat_matrix,
    tilt_noise_variance,
)
from quadnav.sim.tuning import attitude_source, paper_ukf_sensor_noise

G = 9.81
DT = 1e-3
EPOCH = 100  # IMU samples per GNSS interval (10 Hz)


@njit(cache=True)
def _fly(q, bias, f, w, vel, n, kp, ki, aided, out_every):
    """``n`` AHRS steps on constant IMU readings; the GNSS velocity ``vel(t)`` is the
    function of the sample index given as an (n + 1, 3) array. Roll, pitch every
    ``out_every`` samples."""
    out = np.empty((n // out_every, 2))
    dv, inc, e = np.zeros(3), np.zeros(3), np.zeros(3)
    dvg = np.empty(3)
    have = False
    for k in range(n):
        if aided and k % EPOCH == 0:
            if k > 0:
                for j in range(3):
                    dvg[j] = vel[k, j] - vel[k - EPOCH, j]
                gnss_tilt_error(dv, dvg, EPOCH * DT, G, e)
                have = True
            dv[:] = 0.0
        ahrs_step(q, bias, f[k], w[k], e, have, DT, kp, ki, dv, inc)
        if (k + 1) % out_every == 0:
            r = quat_euler(q)
            out[(k + 1) // out_every - 1, 0] = r[0]
            out[(k + 1) // out_every - 1, 1] = r[1]
    return out


def _const(v, n):
    return np.tile(np.asarray(v, dtype=float), (n, 1))


def _start(phi=0.0, theta=0.0, psi=0.0):
    q = np.empty(4)
    quat_from_euler(phi, theta, psi, q)
    return q, np.zeros(3)


def _at_rest(n, f=(0.0, 0.0, G), w=(0.0, 0.0, 0.0)):
    return _const(f, n), _const(w, n), np.zeros((n + 1, 3))


def test_quaternion_round_trip_and_matrix_agree_with_euler():
    for phi, theta, psi in [(0.1, -0.2, 2.5), (-1.0, 0.7, -3.0), (0.0, 0.0, 0.0)]:
        q, _ = _start(phi, theta, psi)
        np.testing.assert_allclose(quat_euler(q), (phi, theta, psi), atol=1e-12)
        R = np.reshape(quat_matrix(q), (3, 3))
        np.testing.assert_allclose(R, rotation_body_to_world(phi, theta, psi), atol=1e-12)


def test_tilt_decays_as_exp_minus_kp_t_without_integral():
    """At rest, a roll error of 0.05 rad: the velocity the rotated specific force predicts
    grows by g eps T per interval, the GNSS says 0, and the error decays as exp(-Kp t) (the
    correction held over each 0.1 s interval lags by one interval: Kp T = 2 %)."""
    kp = 0.2
    n = int(2.0 / kp / DT)
    q, b = _start(phi=0.05)
    roll = _fly(q, b, *_at_rest(n), n, kp, 0.0, True, n // 2)[:, 0]
    np.testing.assert_allclose(roll, 0.05 * np.exp([-1.0, -2.0]), rtol=0.03)


def test_tilt_with_integral_follows_the_second_order_loop():
    kp, ki = 0.2, 0.02
    q, b = _start(phi=0.02)
    every = 5000
    roll = _fly(q, b, *_at_rest(20 * every), 20 * every, kp, ki, True, every)
    A = np.array([[-kp, -1.0], [ki, 0.0]])  # (tilt error, bias estimate)
    t = every * DT * np.arange(1, 21)
    expected = np.array([(expm(A * tk) @ [0.02, 0.0])[0] for tk in t])
    np.testing.assert_allclose(roll[:, 0], expected, atol=0.03 * 0.02)
    assert roll[:, 0].min() < -1e-3  # the underdamped loop overshoots level (zeta = 0.71)


def test_accelerometer_bias_tilts_the_level_by_its_angle():
    """A constant bias b: the AHRS settles where the rotated specific force has no horizontal
    mean, roll atan(b_y / g), pitch -atan(b_x / ...): the tilt at which the bias cancels."""
    b_y, b_x = 0.2, -0.1  # m/s^2
    n = 80000
    q, b = _start()
    f, w, vel = _at_rest(n, f=(b_x, b_y, G))
    out = _fly(q, b, f, w, vel, n, 0.5, 0.0, True, n)
    np.testing.assert_allclose(out[-1, 0], math.atan2(b_y, G), atol=1e-6)
    np.testing.assert_allclose(out[-1, 1], math.atan2(-b_x, math.hypot(b_y, G)), atol=1e-6)


def test_gyro_bias_is_learnt_and_the_tilt_returns_to_level():
    bias_true = np.array([0.002, -0.001, 0.0])  # rad/s
    n = 200000
    q, b = _start()
    out = _fly(q, b, *_at_rest(n, w=bias_true), n, 0.2, 0.02, True, n)
    np.testing.assert_allclose(b[:2], bias_true[:2], rtol=1e-3)
    np.testing.assert_allclose(out[-1], 0.0, atol=1e-5)


def test_without_gnss_it_integrates_the_gyro_exactly():
    w = np.array([0.3, -0.2, 0.5])  # rad/s, constant: R(t) = R0 Exp(w t)
    q, b = _start(0.1, 0.0, 0.0)
    R0 = np.reshape(quat_matrix(q), (3, 3))
    f, ww, vel = _at_rest(1000, w=w)
    _fly(q, b, f, ww, vel, 1000, 0.2, 0.02, False, 1000)
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    np.testing.assert_allclose(np.reshape(quat_matrix(q), (3, 3)), R0 @ expm(W), atol=1e-10)
    np.testing.assert_array_equal(b, 0.0)


def _coordinated_turn(n):
    """A level vehicle banking into a sideways acceleration a_y = g tan(phi(t)), phi rising
    smoothly to 0.5 rad in 1 s and back (a 5 m/s^2 corner); the exact IMU and the GNSS
    velocity that the same samples integrate to."""
    t = np.arange(n) * DT
    s = np.clip((t - 1.0) / 1.0, 0.0, 2.0)
    phi = 0.5 * np.where(s < 1.0, np.sin(0.5 * np.pi * s) ** 2, np.sin(0.5 * np.pi * (2 - s)) ** 2)
    dphi = np.gradient(phi, DT)
    f = np.zeros((n, 3))
    w = np.zeros((n, 3))
    a = np.zeros((n, 3))
    for k in range(n):
        R = rotation_body_to_world(phi[k], 0.0, 0.0)
        a[k, 1] = G * math.tan(phi[k])
        f[k] = R.T @ (a[k] + [0.0, 0.0, G])
        w[k, 0] = dphi[k]
    vel = np.vstack([np.zeros(3), np.cumsum(a * DT, axis=0)])
    return f, w, vel, phi


def test_a_sharp_turn_leaves_no_tilt_error():
    """The GNSS velocity change and the rotated specific force cover the same interval, so a
    corner of 5 m/s^2 is no tilt: the error stays at the integration's own."""
    n = 4000
    f, w, vel, phi = _coordinated_turn(n)
    q, b = _start()
    aided = _fly(q, b, f, w, vel, n, 0.2, 0.02, True, 10)[:, 0]
    assert np.max(np.abs(b)) < 1e-5
    q, b = _start()
    gyro = _fly(q, b, f, w, vel, n, 0.2, 0.02, False, 10)[:, 0]
    # the correction moves the attitude by no more than it corrects of the rate integration's
    # own error (4e-4 rad here): 1e-4, against the 0.01 rad (Kp x 0.5 rad x 0.1 s) that a
    # specific force compared with a GNSS acceleration 0.1 s late would leave
    assert np.max(np.abs(aided - gyro)) < 1e-4
    assert abs(aided[-1] - phi[-1]) < 1e-5


def test_gnss_tilt_error_reads_a_known_tilt():
    """A world-frame tilt error eps adds g T (eps_y, -eps_x, 0) to the rotated integral."""
    eps = np.array([0.01, -0.02, 0.0])
    T = 0.1
    dv_imu = G * T * np.array([eps[1], -eps[0], 1.0])
    e = np.empty(3)
    gnss_tilt_error(dv_imu, np.zeros(3), T, G, e)
    np.testing.assert_allclose(e, -eps, atol=1e-15)


def test_align_levels_on_the_specific_force():
    q, b = _start()
    phi, theta = 0.1, -0.05
    f = G * np.array([-math.sin(theta), math.cos(theta) * math.sin(phi),
                      math.cos(theta) * math.cos(phi)])  # fmt: skip
    ahrs_align(f, 1.2, q, b)
    np.testing.assert_allclose(quat_euler(q), (phi, theta, 1.2), atol=1e-12)


def test_lyapunov_variance_meets_the_closed_forms():
    kp, ng, nt = 0.3, 2e-4, 3e-4
    # Ki = 0, no bias: N_g^2 / (2 Kp) + Kp N_t^2 / 2
    v = tilt_noise_variance(kp, 0.0, ng, nt, 0.0, 100.0)
    assert v == pytest.approx(ng**2 / (2 * kp) + kp * nt**2 / 2, rel=1e-10)
    # random-walk bias (T large, q_b fixed): [N_g^2 + (Kp^2 + Ki) N_t^2 + q_b / Ki] / (2 Kp)
    ki, qb, T = 0.03, 1e-10, 1e9
    v = tilt_noise_variance(kp, ki, ng, nt, math.sqrt(qb * T / 2), T)
    assert v == pytest.approx((ng**2 + (kp**2 + ki) * nt**2 + qb / ki) / (2 * kp), rel=1e-6)


@pytest.mark.parametrize("ki", [0.0, 0.02])
def test_steady_state_tilt_variance_matches_the_formula(ki):
    """White gyro and accelerometer noise at rest, exact GNSS: the roll error's variance over
    20 seeds x 200 s is the Lyapunov figure."""
    kp, ng, na = 0.2, 2e-3, 2e-3 * G  # large noise: the test is about the formula
    burn, n = 30000, 230000
    errs = []
    for seed in range(20):
        z = np.random.default_rng(seed).standard_normal((n, 6))
        w = z[:, :3] * (ng / math.sqrt(DT))
        f = z[:, 3:] * (na / math.sqrt(DT)) + [0.0, 0.0, G]
        q, b = _start()
        errs.append(_fly(q, b, f, w, np.zeros((n + 1, 3)), n, kp, ki, True, 1)[burn:, 0])
    errs = np.concatenate(errs)
    expected = tilt_noise_variance(kp, ki, ng, na / G, 0.0, 1.0)
    # correlation time about 1 / Kp = 5 s: some 800 independent samples, the variance's
    # relative spread about sqrt(2 / 800) = 5 %; the band is three of it
    assert np.var(errs) == pytest.approx(expected, rel=0.15)
    assert abs(np.mean(errs)) < 3.0 * math.sqrt(expected / 400)


def test_auto_takes_the_ahrs_where_accelerometer_mode_reads_the_imu():
    assert attitude_source(quadnav.load_scenario("urban-delivery")) == "ahrs"
    assert attitude_source(quadnav.load_scenario("table2-base")) == "ahrs"
    for name in ("fig9-multimode", "fig10-ukf", "threat-jamming", "failsafe-px4"):
        s = quadnav.load_scenario(name)
        assert attitude_source(s) == "oracle", name
    s = quadnav.load_scenario("urban-delivery").with_overrides(
        {"estimator.attitude_source": "oracle"}
    )
    assert attitude_source(s) == "oracle"
    assert paper_ukf_sensor_noise(s).attitude_std_rad == (s.gyro.attitude_noise_rad,) * 3


def test_ahrs_noise_is_the_bias_tilt_and_the_yaw_walk():
    s = quadnav.load_scenario("urban-delivery")
    c = s.imu.spec().consts()
    roll, pitch, yaw = paper_ukf_sensor_noise(s).attitude_std_rad
    # the turn-on bias dominates: 20 mg is 0.02 rad
    assert roll == pytest.approx(math.hypot(c.accel_turn_on_std_mps2[1], c.accel_bias_std_mps2)
                                 / G, rel=0.02)  # fmt: skip
    T = s.physics.duration_s
    ng, sb = c.gyro_noise_density_radps_rthz, c.gyro_bias_std_radps
    assert yaw == pytest.approx(math.sqrt(ng**2 * T + sb**2 * T**2), rel=1e-12)
    assert pitch == pytest.approx(roll, rel=0.05)


def test_ahrs_without_an_imu_is_refused():
    with pytest.raises(quadnav.ScenarioError, match="estimator.attitude_source"):
        quadnav.load_scenario("fig9-multimode").with_overrides(
            {"estimator.attitude_source": "ahrs"}
        )


@pytest.mark.parametrize(
    "field, value",
    [("estimator.attitude_source", "gyro"), ("estimator.ahrs_kp", 0.0),
     ("estimator.ahrs_ki", -0.1)],
)  # fmt: skip
def test_bad_ahrs_settings_name_the_field(field, value):
    with pytest.raises(quadnav.ScenarioError) as err:
        quadnav.load_scenario("urban-delivery", {field: value})
    assert field.split(".")[1] in str(err.value)
