"""The unscented Kalman filter: exactness on linear models, covariance hygiene, consistency."""

import numpy as np
import pytest

import quadnav
from quadnav.navigation.paper_ukf import (
    DEFAULT_SENSOR_NOISE,
    OK,
    PROCESS_NOISE_VEL_HORIZONTAL,
    PROCESS_NOISE_VEL_UP,
    REPAIRED,
    UPDATE_SKIPPED,
    EstimatorParams,
    cholesky_lower,
    make_workspace,
    nav_ukf_predict,
    nav_ukf_predict_inertial,
    nav_ukf_update,
    oracle_vertical_scale,
    sigma_points,
    tilt_bias_vertical_share,
    ukf_correct,
    unscented_moments,
    unscented_weights,
)
from quadnav.validation import ScenarioError
from quadnav.vehicle.dynamics import paper_table1, still_air


def ukf_linear_step(x, P, F, q_diag, H, r_diag, z, alpha, beta, kappa):
    """One predict+update of the library's unscented pieces on x' = F x, z = H x."""
    n = x.size
    lam, wm, wc = unscented_weights(n, alpha, beta, kappa)
    mask = np.zeros(n, dtype=np.bool_)
    L = np.zeros((n, n))
    chi = np.zeros((2 * n + 1, n))
    dev = np.zeros_like(chi)
    assert sigma_points(x, P, lam, L, chi) == OK
    chi = chi @ F.T
    x_pred = np.zeros(n)
    P_pred = np.zeros((n, n))
    unscented_moments(chi, wm, wc, mask, q_diag, x_pred, P_pred, dev)
    chi = np.zeros((2 * n + 1, n))
    assert sigma_points(x_pred, P_pred.copy(), lam, L, chi) == OK
    zchi = chi @ H.T
    m = H.shape[0]
    z_pred = np.zeros(m)
    S = np.zeros((m, m))
    zdev = np.zeros_like(zchi)
    unscented_moments(zchi, wm, wc, np.zeros(m, dtype=np.bool_), r_diag, z_pred, S, zdev)
    dev_x = chi - x_pred
    xu = x_pred.copy()
    Pu = P_pred.copy()
    status, nis = ukf_correct(xu, Pu, dev_x, z_pred, S, zdev, wc, z - z_pred, np.zeros((m, m)))
    assert status == OK
    return x_pred, P_pred, xu, Pu, nis


def kf_step(x, P, F, Q, H, R, z):
    x_pred = F @ x
    P_pred = F @ P @ F.T + Q
    S = H @ P_pred @ H.T + R
    K = P_pred @ H.T @ np.linalg.inv(S)
    nu = z - H @ x_pred
    return x_pred, P_pred, x_pred + K @ nu, P_pred - K @ S @ K.T, nu @ np.linalg.solve(S, nu)


@pytest.mark.parametrize(
    ("alpha", "beta", "kappa"), [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0), (1e-3, 2.0, 0.0)]
)
def test_ukf_equals_exact_kalman_filter_on_a_linear_model(alpha, beta, kappa):
    rng = np.random.default_rng(1)
    n, m, dt = 6, 3, 0.1
    F = np.eye(n)
    F[0:3, 3:6] = dt * np.eye(3)  # constant-velocity model
    F += 0.01 * rng.standard_normal((n, n))  # and a generic linear map on top
    H = rng.standard_normal((m, n))
    q = rng.uniform(0.01, 0.1, n)
    r = rng.uniform(0.1, 1.0, m)
    x = rng.standard_normal(n)
    P = np.diag(rng.uniform(0.5, 2.0, n))
    xk, Pk = x.copy(), P.copy()
    for _ in range(20):
        z = H @ rng.standard_normal(n) + rng.standard_normal(m)
        _, _, x, P, nis = ukf_linear_step(x, P, F, q, H, r, z, alpha, beta, kappa)
        _, _, xk, Pk, nis_k = kf_step(xk, Pk, F, np.diag(q), H, np.diag(r), z)
        tol = 1e-9 if alpha > 0.1 else 1e-5  # tiny alpha amplifies rounding by 1/alpha^2
        np.testing.assert_allclose(x, xk, rtol=tol, atol=tol)
        np.testing.assert_allclose(P, Pk, rtol=tol, atol=tol)
        assert nis == pytest.approx(nis_k, rel=1e-6)


def test_cholesky_matches_numpy_and_rejects_indefinite():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((12, 12))
    A = A @ A.T + 12 * np.eye(12)
    L = np.zeros_like(A)
    assert cholesky_lower(A, L)
    np.testing.assert_allclose(L, np.linalg.cholesky(A), atol=1e-12)
    A[0, 0] = -1.0
    assert not cholesky_lower(A, L)


def test_indefinite_covariance_is_repaired_and_reported():
    n = 12
    P = np.eye(n)
    P[0, 1] = P[1, 0] = 2.0  # eigenvalue -1
    lam, _, _ = unscented_weights(n, 1.0, 2.0, 0.0)
    status = sigma_points(np.zeros(n), P, lam, np.zeros((n, n)), np.zeros((2 * n + 1, n)))
    assert status == REPAIRED
    assert np.linalg.eigvalsh(P).min() > 0
    np.testing.assert_allclose(P, P.T)


def test_update_with_nonpositive_innovation_covariance_is_skipped_not_raised():
    n, m = 2, 1
    x = np.zeros(n)
    P = np.eye(n)
    S = np.array([[-1.0]])
    status, nis = ukf_correct(
        x,
        P,
        np.zeros((5, n)),
        np.zeros(m),
        S,
        np.zeros((5, m)),
        np.full(5, 0.2),
        np.zeros(m),
        np.zeros((m, m)),
    )
    assert status == UPDATE_SKIPPED and np.isnan(nis)
    np.testing.assert_array_equal(x, 0.0)


def test_vehicle_ukf_holds_a_hover_with_perfect_measurements():
    vp = paper_table1()
    est = EstimatorParams()
    uc = est.consts()
    ws = make_workspace()
    x_true = np.zeros(12)
    x_true[2] = 10.0
    x = x_true.copy()
    x[0] += 0.3  # start off by 30 cm
    P = est.initial_covariance()
    u = np.array([vp.mass_kg * vp.gravity_mps2, 0, 0, 0])
    for _ in range(300):
        nav_ukf_predict(x, P, u, 0.0, 0.01, vp.consts(), still_air(), uc, ws)
        status, _ = nav_ukf_update(
            x, P, x_true[0:3], True, uc.r_pos_gps, x_true[3:6], True, uc.r_att, uc, ws
        )
        assert status == OK
    np.testing.assert_allclose(x, x_true, atol=0.01)
    np.testing.assert_allclose(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0


def test_oracle_vertical_scale_undoes_the_mean_of_a_noisy_attitude():
    # E[cos(phi + n) cos(theta + m)] for independent n, m ~ N(0, sigma^2), by Gauss-Hermite
    # quadrature (exact for this smooth integrand to rounding): the oracle's mean vertical
    # specific force, which the scale must bring back to the truth's.
    nodes, weights = np.polynomial.hermite_e.hermegauss(40)
    weights = weights / weights.sum()
    for sigma, phi, theta in ((0.01, 0.0, 0.0), (0.05, 0.3, -0.2), (0.2, -0.1, 0.4)):
        mean_phi = weights @ np.cos(phi + sigma * nodes)
        mean_theta = weights @ np.cos(theta + sigma * nodes)
        scaled = mean_phi * mean_theta * oracle_vertical_scale(sigma)
        assert scaled == pytest.approx(np.cos(phi) * np.cos(theta), rel=1e-12)
    assert oracle_vertical_scale(0.0) == 1.0


def test_oracle_accelerometer_mode_does_not_drift_vertically_at_hover():
    # The oracle's mean reading at hover, (U1/m) exp(-sigma^2) - g vertically: without the
    # scale the 15-state prediction would integrate -g (1 - exp(-sigma^2)) = -0.98 mm/s^2
    # into the vertical velocity (-0.98 mm/s after the 1 s flown here).
    vp = paper_table1()
    sigma = 0.01
    est = EstimatorParams()
    uc = est.consts(DEFAULT_SENSOR_NOISE._replace(oracle_attitude_noise_rad=sigma))
    assert uc.oracle_vertical_scale == pytest.approx(np.exp(sigma**2))
    g = vp.gravity_mps2
    x = np.zeros(15)
    x[2] = 10.0
    P = np.zeros((15, 15))
    P[:12, :12] = est.initial_covariance()
    P[12:, 12:] = np.diag(uc.accel_bias_var)
    u = np.array([vp.mass_kg * g, 0.0, 0.0, 0.0])
    reading = np.array([0.0, 0.0, g * np.exp(-(sigma**2)) - g])
    ws, vc, air = make_workspace(), vp.consts(), still_air()
    for _ in range(100):
        nav_ukf_predict_inertial(x, P, u, 0.0, reading, True, 0.01, vc, air, uc, ws)
    assert abs(x[8]) < 1e-9
    assert est.consts().oracle_vertical_scale == 1.0  # no oracle: the reading is left alone


def test_velocity_process_noise_is_per_axis_and_a_set_value_means_every_axis():
    # Left out: the horizontal and vertical defaults. A scenario's process_noise_vel keeps
    # meaning every axis (urban-delivery's 0.5 for the wind); process_noise_vel_up sets z alone.
    assert EstimatorParams().velocity_process_noise() == (
        PROCESS_NOISE_VEL_HORIZONTAL,
        PROCESS_NOISE_VEL_HORIZONTAL,
        PROCESS_NOISE_VEL_UP,
    )
    assert EstimatorParams(process_noise_vel=0.5).velocity_process_noise() == (0.5, 0.5, 0.5)
    up = EstimatorParams(process_noise_vel_up=0.01).velocity_process_noise()
    assert up == (PROCESS_NOISE_VEL_HORIZONTAL, PROCESS_NOISE_VEL_HORIZONTAL, 0.01)
    both = EstimatorParams(process_noise_vel=0.5, process_noise_vel_up=0.01)
    assert both.velocity_process_noise() == (0.5, 0.5, 0.01)
    urban = quadnav.load_scenario("urban-delivery").estimator
    assert urban.velocity_process_noise() == (0.5, 0.5, 0.5)
    q = EstimatorParams().consts().q_diag  # oracle attitude: no tilt-bias share
    np.testing.assert_allclose(np.sqrt(q[6:9]), EstimatorParams().velocity_process_noise())


def test_white_velocity_noise_on_a_noise_free_channel_makes_the_variance_four_times_the_error():
    # The GPS-mode vertical channel: a double integrator seen through position fixes (noise
    # density r), no true process noise. A filter assuming a velocity noise q claims the
    # steady-state P of the Riccati equation; its actual error covariance X is the Lyapunov
    # solution of the closed loop driven by the fix noise alone. X / P is 1/4 on velocity and
    # 3/4 on position whatever q and r: the per-axis NEES 0.24 and 0.72 that one velocity
    # process noise for all three axes gave (PROCESS_NOISE_VEL_UP).
    from scipy.linalg import solve_continuous_are, solve_continuous_lyapunov

    F = np.array([[0.0, 1.0], [0.0, 0.0]])
    H = np.array([[1.0, 0.0]])
    for q, r in ((0.002, 0.025), (1e-4, 0.025), (1.0, 3.0)):
        P = solve_continuous_are(F.T, H.T, np.diag([0.0, q * q]), np.array([[r]]))
        K = P @ H.T / r
        X = solve_continuous_lyapunov(F - K @ H, -r * K @ K.T)
        assert X[1, 1] / P[1, 1] == pytest.approx(0.25, rel=1e-6)
        assert X[0, 0] / P[0, 0] == pytest.approx(0.75, rel=1e-6)


@pytest.mark.parametrize("field", ["process_noise_vel", "process_noise_vel_up"])
def test_a_negative_velocity_process_noise_is_refused_naming_the_field(field):
    with pytest.raises(ScenarioError) as e:
        quadnav.load_scenario("fig9-multimode", {f"estimator.{field}": -0.1})
    assert str(e.value) == f"estimator.{field}: must be >= 0, got -0.1"


def test_tilt_bias_vertical_share_is_the_sensitivity_of_the_vertical_thrust():
    # d a_z / d(phi, theta) by central differences of a_z = (U1/m) cos(phi) cos(theta) - g,
    # squared and summed (independent roll and pitch errors), over (g)^2: the share.
    vp = paper_table1()
    vc = vp.consts()
    m, g = vp.mass_kg, vp.gravity_mps2
    for phi, theta in ((0.0, 0.0), (0.1, -0.05), (-0.3, 0.4)):
        x = np.zeros(12)
        x[3], x[4] = phi, theta
        u1 = m * g / (np.cos(phi) * np.cos(theta))  # level flight
        h = 1e-6

        def a_z(p, t, u1=u1):
            return u1 / m * np.cos(p) * np.cos(t) - g

        d_phi = (a_z(phi + h, theta) - a_z(phi - h, theta)) / (2 * h)
        d_theta = (a_z(phi, theta + h) - a_z(phi, theta - h)) / (2 * h)
        share = tilt_bias_vertical_share(x, u1, vc)
        assert share == pytest.approx((d_phi**2 + d_theta**2) / g**2, rel=1e-6, abs=1e-14)
        assert share == pytest.approx(np.tan(phi) ** 2 + np.tan(theta) ** 2, abs=1e-12)


def test_filter_is_consistent_in_gps_flight(paper_results):
    # Normalised innovation squared averages to the measurement dimension for a consistent
    # filter: 6 at GPS epochs (position + attitude) and 3 in between (attitude only).
    # (The log runs at the filter rate, so every 10th row is a GPS epoch.)
    res = paper_results["fig7-gps"]
    after = res.time > 20
    gps_epoch = np.arange(res.time.size) % 10 == 0
    assert 4.0 < np.nanmean(res.nis[after & gps_epoch]) < 10.0  # measured 7.7 (expected 6)
    assert 2.5 < np.nanmean(res.nis[after & ~gps_epoch]) < 3.5  # measured 2.9 (expected 3)


@pytest.mark.parametrize("use", [(True, True), (True, False), (False, True)])
def test_closed_form_update_equals_the_sigma_point_update(use):
    from quadnav.navigation.paper_ukf import nav_ukf_update_unscented

    rng = np.random.default_rng(7)
    est = EstimatorParams()
    uc = est.consts()
    A = rng.standard_normal((12, 12)) * 0.05
    P0 = A @ A.T + est.initial_covariance()
    x0 = rng.standard_normal(12) * 0.1
    pos = x0[:3] + rng.standard_normal(3) * 0.3
    att = x0[3:6] + rng.standard_normal(3) * 0.01
    out = []
    for fn in (nav_ukf_update, nav_ukf_update_unscented):
        x, P = x0.copy(), P0.copy()
        status, nis = fn(
            x, P, pos, use[0], uc.r_pos_gps, att, use[1], uc.r_att, uc, make_workspace()
        )
        assert status == OK
        out.append((x, P, nis))
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(out[0][1], out[1][1], rtol=1e-9, atol=1e-13)
    assert out[0][2] == pytest.approx(out[1][2], rel=1e-9)
