"""The fused filters' vertical velocity is not biased by the tilt uncertainty (issue 7).

The exact right-invariant velocity-error dynamics are ``xi_v' = -zeta_a - [v]x zeta_g +
(I - Exp(xi_R)) g_vec``. Both filters keep the first-order part ``[g_vec]x xi_R``; the
second-order part, ``-1/2 [xi_R]x^2 g_vec``, has the mean ``-g (P_Rxx + P_Ryy) / 2`` on the
vertical axis: a tilted truth's vertical specific force is smaller than the estimate's. At hover
the vertical channel absorbed it into the vertical bias; when a manoeuvre then shrank the tilt
variance the bias was left too low and the vertical velocity drifted up (+7 mm/s in GPS flight
over 20 seeds, docs/consistency.md). The predictions now add the mean term
(:func:`quadnav.navigation.fused._tilt_mean_drift`).
"""

import numpy as np
import pytest

from quadnav.navigation.fused import (
    GNSS_POS,
    GNSS_VEL,
    FusedNavigator,
    FusionParams,
    draw_replay_start,
    imu_sensor_noise,
    replay,
)
from quadnav.sensors.imu import icm42688p


def _exp(w):
    """Rotation matrices Exp(w) of rotation vectors w (N, 3)."""
    t = np.linalg.norm(w, axis=1)[:, None, None]
    K = np.zeros((w.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K = K - K.transpose(0, 2, 1)
    ts = np.where(t < 1e-12, 1.0, t)
    return np.eye(3) + np.sin(ts) / ts * K + (1.0 - np.cos(ts)) / ts**2 * (K @ K)


@pytest.mark.parametrize("kind", ["fused-ekf", "fused-ukf"])
def test_prediction_keeps_the_invariant_velocity_error_zero_mean(kind):
    # Hover with exact IMU data and a tilt-only uncertainty of 0.03 rad per axis. For truths
    # drawn from the filter's covariance (R = Exp(-xi) R_hat, no bias error) the invariant
    # velocity error xi_v = v_hat - Exp(xi) v changes by t (I - Exp(xi)) g_vec, whose vertical
    # mean is -g (P_Rxx + P_Ryy) / 2 t = -8.8 mm/s after 1 s: the prediction must carry that
    # mean for the error to stay zero-mean (before the fix v_hat stayed at 0).
    g = 9.81
    params = FusionParams(
        accel_noise_density=1e-9, gyro_noise_density=1e-9,
        accel_bias_random_walk=1e-9, gyro_bias_random_walk=1e-9,
    )  # fmt: skip
    s = 0.03
    P0 = np.diag(np.r_[np.full(6, 1e-6), s * s, s * s, 1e-6, np.full(6, 1e-12)])
    nav = FusedNavigator(params, kind, np.zeros(3), np.zeros(3), np.zeros(3), P0=P0)
    f = np.array([0.0, 0.0, g])
    n_steps, dt = 100, params.dt_s
    for _ in range(n_steps):
        nav.predict(f, np.zeros(3))
    t = n_steps * dt
    rng = np.random.default_rng(7)
    xi = rng.standard_normal((20000, 3)) * [s, s, 1e-3]  # R = Exp(-xi) R_hat, R_hat = I
    R = _exp(-xi)
    v = t * (R @ f + [0.0, 0.0, -g])  # the truths' velocities after t
    xi_v = nav.x[3:6] - np.einsum("nij,nj->ni", _exp(xi), v)  # invariant error at the end
    expected_fall = g * s * s * t  # g (P_Rxx + P_Ryy) / 2 * t
    assert (-xi_v[:, 2] + nav.x[5]).mean() == pytest.approx(expected_fall, rel=0.05)
    assert nav.x[5] == pytest.approx(expected_fall, rel=0.02)  # the estimate carries the mean
    assert abs(xi_v[:, 2].mean()) < 0.05 * expected_fall
    assert np.allclose(nav.x[3:5], 0.0, atol=1e-9)  # nothing horizontal at a level estimate


def _climb(seed, kind, duration_s=60.0):
    """Open-loop replay of a 1 m/s climb (benchmarks/vz_climb_replay.py): exact IMU data with
    constant biases from the ICM-42688-P prior, GNSS 0.3/0.3/0.5 m and 0.1 m/s at 10 Hz."""
    rng = np.random.default_rng(seed)
    sn = imu_sensor_noise(icm42688p().consts(), gyro_turn_on_calibrated=True)
    params = FusionParams()
    n, dt = int(duration_s * 100), 0.01
    t0 = dt * np.arange(n)
    a = 1.0 * ((t0 >= 1.0) & (t0 < 2.0)) - 1.0 * ((t0 >= 10.0) & (t0 < 11.0))
    vz = np.cumsum(a) * dt
    z = 10.0 + np.cumsum((vz - a * dt) * dt + 0.5 * a * dt * dt)
    x0, P0, ba, bg = draw_replay_start(params, sn, rng, [0.0, 0.0, 10.0])
    f = np.zeros((n, 3))
    f[:, 2] = params.gravity_mps2 + a
    flags = np.zeros(n, dtype=np.int64)
    flags[9::10] = GNSS_POS | GNSS_VEL
    ps, vs = np.array([0.3, 0.3, 0.5]), np.full(3, 0.1)
    ptrue = np.zeros((n, 3))
    ptrue[:, 2] = z
    vtrue = np.zeros((n, 3))
    vtrue[:, 2] = vz
    gp = ptrue + rng.standard_normal((n, 3)) * ps
    gv = vtrue + rng.standard_normal((n, 3)) * vs
    r = replay(
        params, kind, x0, P0, f + ba, np.tile(bg, (n, 1)), flags, gp, np.tile(ps**2, (n, 1)),
        gv, np.tile(vs**2, (n, 1)), sensor=sn,
    )  # fmt: skip
    late = r.time_s > 30.0
    return (r.x[late, 5] - vtrue[late, 2]).mean()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fused-ekf", "fused-ukf"])
def test_climb_replay_has_no_vertical_velocity_bias(kind):
    # 40 seeds, 30-60 s after the start (the climb ends at 11 s): before the fix the mean
    # error was +4.3 mm/s (EKF) / +4.2 mm/s (UKF) with a standard error of 0.6 mm/s.
    per_seed = np.array([_climb(s, kind) for s in range(40)])
    se = per_seed.std(ddof=1) / np.sqrt(per_seed.size)
    assert abs(per_seed.mean()) < max(3.0 * se, 1e-3), f"{1e3 * per_seed.mean():+.2f} mm/s"
