"""The textbook error-state filter (quadnav.navigation.eskf): against an independent NumPy
implementation (quaternions through SciPy's Rotation), against closed forms of its discrete
model, and as a built-in registered estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadnav.navigation import eskf
from quadnav.navigation.registry import (
    G_NEW,
    G_POS,
    G_POS_COV,
    G_VEL,
    G_VEL_COV,
    GNSS_WIDTH,
    I_FORCE,
    I_RATE,
    I_SAMPLES,
    IMU_WIDTH,
    estimator_names,
    get_estimator,
)
from quadnav.sim.scenarios import load_scenario

G = 9.81


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class Reference:
    """Sola's ESKF written from the paper in NumPy: nominal attitude as a quaternion
    (SciPy), matrices built whole, no shared code with the compiled filter."""

    def __init__(self, c, x, P):
        self.c = c
        self.p, self.v = x[0:3].copy(), x[3:6].copy()
        self.q = Rotation.from_matrix(x[6:15].reshape(3, 3))
        self.ba, self.bg = x[15:18].copy(), x[18:21].copy()
        self.t_pos = x[21]
        self.P = P.copy()

    def predict(self, dt, f_m, w_m):
        c = self.c
        R = self.q.as_matrix()
        f, w = f_m - self.ba, w_m - self.bg
        a = R @ f + np.array([0.0, 0.0, -c.gravity])
        self.p = self.p + self.v * dt + 0.5 * a * dt * dt
        self.v = self.v + a * dt
        self.q = self.q * Rotation.from_rotvec(w * dt)
        F = np.eye(15)
        F[0:3, 3:6] = np.eye(3) * dt
        F[3:6, 6:9] = -R @ _skew(f) * dt
        F[3:6, 9:12] = -R * dt
        F[6:9, 6:9] = Rotation.from_rotvec(w * dt).as_matrix().T
        F[6:9, 12:15] = -np.eye(3) * dt
        Q = np.diag(
            np.r_[
                np.zeros(3),
                np.full(3, c.accel_psd * dt),
                np.full(3, c.gyro_psd * dt),
                np.full(3, c.accel_bias_psd * dt),
                np.full(3, c.gyro_bias_psd * dt),
            ]
        )
        self.P = F @ self.P @ F.T + Q
        self.t_pos += dt

    def correct(self, i0, z, V, gate):
        H = np.zeros((3, 15))
        H[:, i0 : i0 + 3] = np.eye(3)
        h = self.p if i0 == 0 else self.v
        nu = z - h
        S = H @ self.P @ H.T + V
        if np.any(nu**2 > gate**2 * np.diag(S)):
            return False
        K = self.P @ H.T @ np.linalg.inv(S)
        d = K @ nu
        A = np.eye(15) - K @ H
        P = A @ self.P @ A.T + K @ V @ K.T
        self.p, self.v = self.p + d[0:3], self.v + d[3:6]
        self.q = self.q * Rotation.from_rotvec(d[6:9])
        self.ba, self.bg = self.ba + d[9:12], self.bg + d[12:15]
        Gm = np.eye(15)
        Gm[6:9, 6:9] = np.eye(3) - _skew(0.5 * d[6:9])
        self.P = Gm @ P @ Gm.T
        return True

    def fix(self, z_p, V_p, z_v, V_v):
        """Position then velocity (``z_v`` None: none); returns what became of the position."""
        if self.correct(0, z_p, V_p, self.c.gate_pos):
            self.t_pos = 0.0
            what = "accepted"
        elif self.t_pos > self.c.reset_timeout_s:
            for i0, z, V in ((0, z_p, V_p), (3, z_v, V_v)):
                if z is None:
                    continue
                self.P[i0 : i0 + 3, :] = 0.0
                self.P[:, i0 : i0 + 3] = 0.0
                self.P[i0 : i0 + 3, i0 : i0 + 3] = V
                if i0 == 0:
                    self.p = z.copy()
                else:
                    self.v = z.copy()
            self.t_pos = 0.0
            return "reset"
        else:
            what = "rejected"
        if z_v is not None:
            self.correct(3, z_v, V_v, self.c.gate_vel)
        return what


def _consts(**kw):
    base = dict(
        gravity=G,
        accel_psd=0.01**2,
        gyro_psd=0.002**2,
        accel_bias_psd=1e-3**2,
        gyro_bias_psd=1e-4**2,
        gate_pos=5.0,
        gate_vel=5.0,
        reset_timeout_s=0.5,
    )
    base.update(kw)
    return eskf.ESKFConsts(**base)


def _start(yaw=0.3):
    x = np.zeros(eskf.N_X)
    x[0:3] = (1.0, -2.0, 5.0)
    x[6:15] = Rotation.from_euler("ZYX", [yaw, 0.05, -0.02]).as_matrix().ravel()
    P = np.diag(np.r_[np.full(3, 0.25), np.full(3, 0.09), np.full(3, 0.05**2),
                      np.full(3, 0.1**2), np.full(3, 0.01**2)])  # fmt: skip
    return x, P


def _inputs(f, w, fix=None, vel=True):
    imu = np.zeros(IMU_WIDTH)
    imu[I_FORCE : I_FORCE + 3] = f
    imu[I_RATE : I_RATE + 3] = w
    imu[I_SAMPLES] = 4
    gnss = np.zeros(GNSS_WIDTH)
    if fix is not None:
        p, Vp, v, Vv = fix
        gnss[G_NEW] = 1.0
        gnss[G_POS : G_POS + 3] = p
        gnss[G_POS_COV : G_POS_COV + 9] = Vp.ravel()
        gnss[G_VEL : G_VEL + 3] = v if vel else np.nan
        gnss[G_VEL_COV : G_VEL_COV + 9] = Vv.ravel() if vel else np.nan
    return imu, gnss


def test_the_filter_is_the_reference_step_for_step():
    """Manoeuvring IMU samples, fixes every fifth period (some without velocity, one far
    off that the gate rejects, then a run of them long enough for a reset): the compiled
    filter's state and covariance follow the NumPy reference to rounding."""
    rng = np.random.default_rng(5)
    c = _consts()
    x, P = _start()
    ref = Reference(c, x, P)
    nav, cov = np.zeros(12), np.zeros((12, 12))
    dt = 0.01
    Vp, Vv = np.diag([0.3, 0.3, 0.8]), np.diag([0.01, 0.01, 0.02])
    seen = []
    for k in range(1, 400):
        f = np.array([0.3, -0.2, G]) + rng.normal(0, 0.2, 3)
        w = np.array([0.2 * math.sin(0.05 * k), 0.1, -0.15]) + rng.normal(0, 0.01, 3)
        fix = None
        vel = k % 15 != 0
        if k % 5 == 0:
            p = ref.p + rng.normal(0, 0.5, 3)
            if 200 <= k < 300:  # far off: rejected, then a reset once the time-out passes
                p = p + 40.0
            fix = (p, Vp, ref.v + rng.normal(0, 0.1, 3), Vv)
        imu, gnss = _inputs(f, w, fix, vel)
        eskf.eskf_step(k * dt, dt, imu, gnss, c, x, P, nav, cov)
        ref.predict(dt, f, w)
        if fix is not None:
            seen.append(ref.fix(fix[0], Vp, fix[2] if vel else None, Vv))
        np.testing.assert_allclose(x[0:3], ref.p, rtol=0, atol=1e-9)
        np.testing.assert_allclose(x[3:6], ref.v, rtol=0, atol=1e-9)
        np.testing.assert_allclose(x[6:15], ref.q.as_matrix().ravel(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(x[15:21], np.r_[ref.ba, ref.bg], rtol=0, atol=1e-12)
        np.testing.assert_allclose(P, ref.P, rtol=1e-9, atol=1e-15)
    # The gate, the reset and fixes without velocity were all exercised.
    assert {"accepted", "rejected", "reset"} <= set(seen)


def test_tilt_error_grows_the_velocity_and_position_variance_as_closed_form():
    """Level hover read exactly (f = g up, no rate), only a roll uncertainty sigma: the
    discrete model gives dv_y = -g dth_x t and dp_y = -g dth_x dt^2 n (n - 1) / 2 after n
    periods, so var(v_y) = (g sigma n dt)^2 and var(p_y) = (g sigma dt^2 n (n-1) / 2)^2."""
    sigma, dt, n = 0.02, 0.01, 200
    c = _consts(accel_psd=0.0, gyro_psd=0.0, accel_bias_psd=0.0, gyro_bias_psd=0.0)
    x = np.zeros(eskf.N_X)
    x[6:15] = np.eye(3).ravel()
    P = np.zeros((15, 15))
    P[6, 6] = sigma**2
    nav, cov = np.zeros(12), np.zeros((12, 12))
    imu, gnss = _inputs(np.array([0.0, 0.0, G]), np.zeros(3))
    for k in range(n):
        eskf.eskf_step(k * dt, dt, imu, gnss, c, x, P, nav, cov)
    assert np.all(x[0:6] == 0.0)  # the nominal state stays at rest
    assert P[4, 4] == pytest.approx((G * sigma * n * dt) ** 2, rel=1e-12)
    assert P[1, 1] == pytest.approx((G * sigma * dt**2 * n * (n - 1) / 2) ** 2, rel=1e-12)
    assert P[6, 6] == pytest.approx(sigma**2, rel=1e-12)
    # The common layout: roll's variance is the local angle's at level attitude.
    assert cov[3, 3] == pytest.approx(sigma**2, rel=1e-12)
    assert cov[7, 7] == pytest.approx(P[4, 4], rel=1e-12)


def test_white_accelerometer_noise_is_a_velocity_random_walk():
    """At rest, level, without attitude uncertainty: var(v) grows by N_a^2 dt a period."""
    c = _consts(gyro_psd=0.0, accel_bias_psd=0.0, gyro_bias_psd=0.0)
    x = np.zeros(eskf.N_X)
    x[6:15] = np.eye(3).ravel()
    P = np.zeros((15, 15))
    nav, cov = np.zeros(12), np.zeros((12, 12))
    imu, gnss = _inputs(np.array([0.0, 0.0, G]), np.zeros(3))
    for k in range(100):
        eskf.eskf_step(k * 0.01, 0.01, imu, gnss, c, x, P, nav, cov)
    np.testing.assert_allclose(np.diag(P)[3:6], c.accel_psd * 1.0, rtol=1e-12)


def test_the_euler_covariance_is_the_local_angle_error_turned():
    """The reported attitude covariance is that of the Euler-angle error: the local error's
    turned by the derivative of the angles of ``R Exp(e)`` (central differences, SciPy)."""
    c = _consts()
    x, P = _start(yaw=2.5)
    nav, cov = np.zeros(12), np.zeros((12, 12))
    imu, gnss = _inputs(np.array([0.0, 0.0, G]), np.zeros(3))
    imu[I_SAMPLES] = 0  # no prediction: report the start
    eskf.eskf_step(0.0, 0.01, imu, gnss, c, x, P, nav, cov)
    R = x[6:15].reshape(3, 3)

    def euler(e):  # the ZYX angles (roll, pitch, yaw) of R Exp(e)
        return Rotation.from_matrix(R @ Rotation.from_rotvec(e).as_matrix()).as_euler("ZYX")[::-1]

    h = 1e-6
    J = np.column_stack([(euler(h * u) - euler(-h * u)) / (2 * h) for u in np.eye(3)])
    np.testing.assert_allclose(cov[3:6, 3:6], J @ P[6:9, 6:9] @ J.T, rtol=1e-6, atol=1e-12)
    eta0 = euler(np.zeros(3))
    np.testing.assert_allclose(nav[3:6], eta0, atol=1e-12)


def test_registered_as_a_builtin_and_started_from_the_fused_filters_draw():
    """'eskf' is listed with the built-ins, compiles into the cached loop (compile key its
    name), and starts from the same drawn alignment as the fused filters."""
    from quadnav.navigation.fused import initial_fused_state
    from quadnav.noise import run_generator, stream_key
    from quadnav.sim.loop import STREAM_INDEX, prepare
    from quadnav.sim.tuning import fused_sensor_noise

    assert "eskf" in estimator_names()
    e = get_estimator("eskf")
    assert e.builtin and e.interfaced and e.key == "eskf"
    s = load_scenario("urban-delivery", {"estimator.strategy": "eskf"})
    pr = prepare(s, 3)
    consts, x, P = pr.own
    assert consts.gate_pos == s.fusion.position_gate_sigma
    assert consts.accel_psd == pytest.approx(fused_sensor_noise(s).accel_noise_density ** 2)
    x0 = pr.inputs.x0
    drawn = s.fusion.initial_estimate(
        initial_fused_state(x0[0:3], x0[6:9], x0[3:6]),
        fused_sensor_noise(s),
        run_generator(stream_key(3, STREAM_INDEX["alignment"])),
    )
    np.testing.assert_array_equal(x[0:6], drawn[0:6])
    eta = Rotation.from_matrix(x[6:15].reshape(3, 3)).as_euler("ZYX")[::-1]
    np.testing.assert_allclose(eta, drawn[6:9], atol=1e-12)
    assert pr.key.estimator == "eskf"


def _urban(duration_s=40.0, **over):
    return load_scenario(
        "urban-delivery",
        {"estimator.strategy": "eskf", "physics.duration_s": duration_s, **over},
    )


def test_flies_the_city_seed_for_seed_the_same():
    """In the loop: urban-delivery's first 40 s (its NLOS fixes included) completed, the
    estimate within metres of the truth, its covariance claimed, the same seed twice the
    same flight bit for bit."""
    from quadnav import simulate

    a, b = simulate(_urban(), seed=4), simulate(_urban(), seed=4)
    assert a.end_reason == "completed"
    err = np.linalg.norm(a.estimate[:, 0:3] - a.state[:, 0:3], axis=1)
    assert np.nanmax(err[a.time > 5.0]) < 5.0
    assert np.isfinite(a.nees[a.time > 5.0]).all()
    for field in ("state", "estimate", "covariance_diag", "nees"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


def test_its_settings_and_noise_table_are_the_ones_it_reads():
    """The inert-settings rules: [fusion]'s sigma points and consistency test do nothing for
    it, its gates and initial figures do; its noise table is the fused filters' (from the
    IMU part), not the paper UKF's."""
    from quadnav.sim.inert import inert_settings
    from quadnav.sim.tuning import noise_figures

    s = _urban(**{"fusion.alpha": 0.5, "fusion.position_gate_sigma": 3.0})
    inert = {h.field for h in inert_settings(s)}
    assert "fusion.alpha" in inert and "fusion.position_gate_sigma" not in inert
    fields = [f.field for f in noise_figures(s)]
    assert "fusion.accel_noise_density" in fields
    assert not any(f.startswith("estimator.") for f in fields)


def test_compare_flies_it_beside_the_fused_ekf_and_claims_no_rejection_count():
    """quadnav compare: the ESKF's row beside the fused EKF's on the same seeds; its GNSS
    rejections are not reported to the loop, so the cell is NaN ("–"), not 0; its estimator
    period is timed through the interface."""
    from quadnav.analysis.compare import compare

    rows = {r["strategy"]: r for r in compare(_urban(20.0), ("fused-ekf", "eskf"), seeds=(0,))}
    assert rows["eskf"]["completed"] == rows["fused-ekf"]["completed"] == 1
    assert math.isnan(rows["eskf"]["gnss_rejections"])
    assert rows["fused-ekf"]["gnss_rejections"] == 0.0
    assert rows["eskf"]["estimator_us_per_step"] > 0.0
