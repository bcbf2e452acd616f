"""The AHRS (Mahony's complementary filter) against closed forms, and its place in the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy.linalg import expm

import quadnav
from quadnav.navigation.ahrs import (
    ahrs_align,
    ahrs_update,
    quat_euler,
    quat_from_euler,
    quat_matrix,
    tilt_noise_variance,
)
from quadnav.sim.tuning import attitude_source, paper_ukf_sensor_noise

G = 9.81
DT = 1e-3


@njit(cache=True)
def _fly(q, bias, f, w, n, kp, ki, gate, level, out_every):
    """``n`` AHRS steps on constant readings; roll, pitch every ``out_every`` steps."""
    out = np.empty((n // out_every, 2))
    for k in range(n):
        ahrs_update(q, bias, f, w, 0.0, 0.0, 0.0, level, DT, kp, ki, G, gate)
        if (k + 1) % out_every == 0:
            r = quat_euler(q)
            out[(k + 1) // out_every - 1, 0] = r[0]
            out[(k + 1) // out_every - 1, 1] = r[1]
    return out


@njit(cache=True)
def _noisy(z, burn, kp, ki, ng, na, q, bias):
    """Level vehicle at rest, white gyro noise ``ng`` [rad/s/sqrt(Hz)] and accelerometer noise
    ``na`` [m/s^2/sqrt(Hz)] per sample (sigma = N / sqrt(dt), unit normals ``z`` (n, 6)); the
    roll error after ``burn`` samples."""
    n = z.shape[0]
    f = np.zeros(3)
    w = np.zeros(3)
    sg, sa = ng / math.sqrt(DT), na / math.sqrt(DT)
    out = np.empty(n - burn)
    for k in range(n):
        for j in range(3):
            w[j] = sg * z[k, j]
            f[j] = sa * z[k, 3 + j]
        f[2] += G
        # gate 1: every sample is used (at this noise a 10 % gate would drop some)
        ahrs_update(q, bias, f, w, 0.0, 0.0, 0.0, True, DT, kp, ki, G, 1.0)
        if k >= burn:
            out[k - burn] = quat_euler(q)[0]
    return out


def _start(phi=0.0, theta=0.0, psi=0.0):
    q = np.empty(4)
    quat_from_euler(phi, theta, psi, q)
    return q, np.zeros(3)


def test_quaternion_round_trip_and_matrix_agree_with_euler():
    from quadnav.frames import rotation_body_to_world

    for phi, theta, psi in [(0.1, -0.2, 2.5), (-1.0, 0.7, -3.0), (0.0, 0.0, 0.0)]:
        q, _ = _start(phi, theta, psi)
        np.testing.assert_allclose(quat_euler(q), (phi, theta, psi), atol=1e-12)
        R = np.reshape(quat_matrix(q), (3, 3))
        np.testing.assert_allclose(R, rotation_body_to_world(phi, theta, psi), atol=1e-12)


def test_tilt_decays_as_exp_minus_kp_t_without_integral():
    kp = 0.2
    q, b = _start(phi=0.05)
    n = int(2.0 / kp / DT)
    roll = _fly(q, b, np.array([0.0, 0.0, G]), np.zeros(3), n, kp, 0.0, 0.1, True, n // 2)[:, 0]
    # phi' = -Kp sin(phi): within 0.05^2/6 of the linear decay
    np.testing.assert_allclose(roll, 0.05 * np.exp([-1.0, -2.0]), rtol=1e-3)


def test_tilt_with_integral_follows_the_second_order_loop():
    kp, ki = 0.2, 0.02
    q, b = _start(phi=0.02)
    every = 5000
    roll = _fly(q, b, np.array([0.0, 0.0, G]), np.zeros(3), 20 * every, kp, ki, 0.1, True, every)
    A = np.array([[-kp, -1.0], [ki, 0.0]])  # (tilt error, bias estimate)
    t = every * DT * np.arange(1, 21)
    expected = [(expm(A * tk) @ [0.02, 0.0])[0] for tk in t]
    np.testing.assert_allclose(roll[:, 0], expected, atol=2e-6)
    assert roll[:, 0].min() < -1e-3  # the underdamped loop overshoots level (zeta = 0.71)


def test_accelerometer_bias_tilts_the_level_by_its_angle():
    b_y, b_x = 0.2, -0.1  # m/s^2
    q, b = _start()
    out = _fly(q, b, np.array([b_x, b_y, G]), np.zeros(3), 60000, 0.5, 0.0, 0.1, True, 60000)
    np.testing.assert_allclose(out[-1, 0], math.atan2(b_y, G), atol=1e-9)
    np.testing.assert_allclose(out[-1, 1], math.atan2(-b_x, math.hypot(b_y, G)), atol=1e-9)


def test_gyro_bias_is_learnt_and_the_tilt_returns_to_level():
    bias_true = np.array([0.002, -0.001, 0.0])  # rad/s
    q, b = _start()
    out = _fly(q, b, np.array([0.0, 0.0, G]), bias_true, 150000, 0.2, 0.02, 0.1, True, 150000)
    np.testing.assert_allclose(b[:2], bias_true[:2], rtol=1e-4)
    np.testing.assert_allclose(out[-1], 0.0, atol=1e-6)


def test_outside_the_gate_or_without_level_it_integrates_the_gyro_exactly():
    w = np.array([0.3, -0.2, 0.5])  # rad/s, constant: R(t) = R0 Exp(w t)
    for f, level in [(np.array([0.0, 0.0, 1.2 * G]), True), (np.array([0.0, 0.0, G]), False)]:
        q, b = _start(0.1, 0.0, 0.0)
        R0 = np.reshape(quat_matrix(q), (3, 3))
        used = ahrs_update(q, b, f, w, 0.0, 0.0, 0.0, level, 0.0, 0.2, 0.02, G, 0.1)
        assert not used
        _fly(q, b, f, w, 1000, 0.2, 0.02, 0.1, level, 1000)
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        np.testing.assert_allclose(np.reshape(quat_matrix(q), (3, 3)), R0 @ expm(W), atol=1e-10)
        np.testing.assert_array_equal(b, 0.0)


def test_gravity_compensation_removes_the_vehicle_acceleration():
    """Accelerating at a along x, level: f = (a, 0, g); with a given, no tilt is learnt."""
    a = 2.0
    for comp, expect in [(a, 0.0), (0.0, math.atan2(a, G))]:
        q, b = _start()
        for _ in range(50000):
            ahrs_update(q, b, np.array([a, 0.0, G]), np.zeros(3), comp, 0.0, 0.0, True,
                        DT, 1.0, 0.0, G, 0.1)  # fmt: skip
        assert quat_euler(q)[1] == pytest.approx(-expect, abs=1e-6)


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
    kp, ng, na = 0.2, 2e-3, 2e-3 * G  # large noise: the test is about the formula
    burn, n = 30000, 230000
    q0, _ = _start()
    errs = np.concatenate(
        [
            _noisy(
                np.random.default_rng(seed).standard_normal((n, 6)),
                burn,
                kp,
                ki,
                ng,
                na,
                q0.copy(),
                np.zeros(3),
            )  # fmt: skip
            for seed in range(20)
        ]
    )
    expected = tilt_noise_variance(kp, ki, ng, na / G, 0.0, 1.0)
    # 20 seeds x 200 s, correlation time about 1 / Kp = 5 s: some 800 independent samples,
    # the variance's relative spread about sqrt(2 / 800) = 5 %; the band is three of it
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
