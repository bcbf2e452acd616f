"""Tests of the fused GNSS/INS filters (``quadnav.navigation.fused``): fused-ukf, fused-ekf.

The truth is generated here, independently of the filters: a figure-eight with a vertical
oscillation and a swinging yaw, the attitude that a thrust-only quadcopter needs to follow it
(the specific force ``a - g_vec`` lies along body z), IMU means over each 10 ms period from
8 sub-samples, biases that start at known values and random-walk with the filter's densities,
and GNSS position and velocity at 10 Hz. Everything is seeded through ``SeedSequence``.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from quadnav.frames import rotation_body_to_world
from quadnav.navigation.fused import (
    BAD_INPUT,
    FILTER_KINDS,
    FUSED_EKF,
    FUSED_UKF,
    GNSS_POS,
    GNSS_VEL,
    MON_N_POS_ACCEPTED,
    MON_N_POS_REJECTED,
    MON_N_REPAIRS,
    MON_N_RESETS,
    MON_POS_VALID,
    MON_T_SINCE_POS_S,
    N_FUSED,
    POS_REJECTED,
    POS_RESET,
    POSITION_INVALID,
    STATUS_BITS,
    FusedNavigator,
    FusionParams,
    decode_status,
    fused_nav_state,
    fused_nav_variance,
    fused_process,
    fused_process_jacobian,
    initial_fused_state,
    kind_code,
    make_fusion_workspace,
    make_monitor,
    noise_density,
    replay,
)
from quadnav.navigation.paper_ukf import REPAIRED, UPDATE_SKIPPED
from quadnav.validation import ScenarioError

G = 9.81
DT = 0.01
SIG_POS = np.array([0.3, 0.3, 0.5])  # the simulator's GPS defaults [m]
SIG_VEL = 0.1  # [m/s]
W8 = 0.4  # figure-eight angular rate [rad/s]


# ---------------------------------------------------------------------------------------------
# Synthetic flight
# ---------------------------------------------------------------------------------------------


def _kinematics(t):
    """Position, velocity, acceleration (world) and yaw of the synthetic flight at times ``t``.

    Horizontal accelerations up to 3.2 m/s^2 (about 18 degrees of tilt) and a vertical
    oscillation of 2.4 m/s^2, which varies the thrust between 7.4 and 12.2 m/s^2: without that
    variation the horizontal accelerometer biases cannot be told apart from a tilt error.
    """
    t = np.asarray(t, dtype=float)
    p = np.stack([10 * np.sin(W8 * t), 5 * np.sin(2 * W8 * t), 10 + 2 * np.sin(1.1 * t)], axis=-1)
    v = np.stack(
        [10 * W8 * np.cos(W8 * t), 10 * W8 * np.cos(2 * W8 * t), 2.2 * np.cos(1.1 * t)], axis=-1
    )
    a = np.stack(
        [-10 * W8**2 * np.sin(W8 * t), -20 * W8**2 * np.sin(2 * W8 * t), -2.42 * np.sin(1.1 * t)],
        axis=-1,
    )
    psi = 0.6 * np.sin(0.25 * t)
    return p, v, a, psi


def _attitude(t):
    """Euler angles that put the specific force ``a - g_vec`` on body z, and its magnitude.

    With ``c = Rz(psi)^T (a - g_vec)`` and ZYX angles, ``Ry(theta) Rx(phi) e_z |f| = c``.
    """
    _, _, a, psi = _kinematics(t)
    fw = a + np.array([0.0, 0.0, G])
    cps, sps = np.cos(psi), np.sin(psi)
    cx = cps * fw[..., 0] + sps * fw[..., 1]
    cy = -sps * fw[..., 0] + cps * fw[..., 1]
    fn = np.linalg.norm(fw, axis=-1)
    euler = np.stack([np.arcsin(-cy / fn), np.arctan2(cx, fw[..., 2]), psi], axis=-1)
    return euler, fn, fw


def _body_rate_matrix(euler):
    """``W(eta)`` (..., 3, 3) of the ZYX kinematics: the body angular rate is ``W eta'``."""
    phi, theta = euler[..., 0], euler[..., 1]
    W = np.zeros(euler.shape[:-1] + (3, 3))
    W[..., 0, 0] = 1.0
    W[..., 0, 2] = -np.sin(theta)
    W[..., 1, 1] = np.cos(phi)
    W[..., 1, 2] = np.sin(phi) * np.cos(theta)
    W[..., 2, 1] = -np.sin(phi)
    W[..., 2, 2] = np.cos(phi) * np.cos(theta)
    return W


def _flight(seed, duration_s=60.0, bias_a0=None, bias_g0=None, params=None, sub=8):
    """Truth, IMU means and GNSS fixes of one seeded flight (dict of arrays).

    Row ``k`` of the IMU arrays is the mean over ``[k dt, (k+1) dt]``; row ``k`` of ``x_true``
    and of the GNSS arrays is at ``(k+1) dt``. GNSS (position and velocity) every 10th period.
    """
    params = FusionParams() if params is None else params
    noise = params.noise()  # the figures the filter assumes: the truth is drawn with them
    n = int(round(duration_s / DT))
    r_acc, r_gyr, r_gnss, r_bias, r_init = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)
    )
    if bias_a0 is None:
        bias_a0 = r_init.standard_normal(3) * np.asarray(noise.initial_accel_bias_std_mps2)
    if bias_g0 is None:
        bias_g0 = r_init.standard_normal(3) * np.asarray(noise.initial_gyro_bias_std_radps)
    ts = (np.arange(n)[:, None] + (np.arange(sub) + 0.5) / sub) * DT
    _, fn_sub, _ = _attitude(ts)
    h = 1e-5
    eta_sub = _attitude(ts)[0]
    eta_dot = (_attitude(ts + h)[0] - _attitude(ts - h)[0]) / (2 * h)
    rate_sub = np.einsum("...ij,...j->...i", _body_rate_matrix(eta_sub), eta_dot)  # ideal gyro
    f_mean = np.zeros((n, 3))
    f_mean[:, 2] = fn_sub.mean(axis=1)
    w_mean = rate_sub.mean(axis=1)
    sq = np.sqrt(DT)
    ba = np.vstack(
        [
            bias_a0,
            bias_a0
            + np.cumsum(r_bias.standard_normal((n, 3)) * noise.accel_bias_random_walk * sq, 0),
        ]
    )
    bg = np.vstack(
        [
            bias_g0,
            bias_g0
            + np.cumsum(r_bias.standard_normal((n, 3)) * noise.gyro_bias_random_walk * sq, 0),
        ]
    )
    f_meas = f_mean + ba[:-1] + r_acc.standard_normal((n, 3)) * noise.accel_noise_density / sq
    w_meas = w_mean + bg[:-1] + r_gyr.standard_normal((n, 3)) * noise.gyro_noise_density / sq
    tk = np.arange(n + 1) * DT
    p, v, _, _ = _kinematics(tk)
    euler, _, _ = _attitude(tk)
    x_all = np.concatenate([p, v, euler, ba, bg], axis=1)
    flags = np.zeros(n, dtype=np.int64)
    flags[9::10] = GNSS_POS | GNSS_VEL
    return {
        "x0_true": x_all[0],
        "x_true": x_all[1:],
        "f": f_meas,
        "w": w_meas,
        "flags": flags,
        "gp": p[1:] + r_gnss.standard_normal((n, 3)) * SIG_POS,
        "gv": v[1:] + r_gnss.standard_normal((n, 3)) * SIG_VEL,
        "pv": np.tile(SIG_POS**2, (n, 1)),
        "vv": np.full((n, 3), SIG_VEL**2),
        "r_init": r_init,
    }


def _run(params, kind, d, x0=None, P0=None, flags=None, gp=None):
    """Replay the flight ``d`` with the filter ``kind``; by default from :func:`_start` with
    the prior covariance."""
    P0 = params.initial_covariance() if P0 is None else P0
    x0 = _start(d) if x0 is None else x0
    return replay(
        params,
        kind,
        x0,
        P0,
        d["f"],
        d["w"],
        d["flags"] if flags is None else flags,
        d["gp"] if gp is None else gp,
        d["pv"],
        d["gv"],
        d["vv"],
    )


def _start(d):
    """Filter start: the true position, velocity and attitude, zero biases."""
    x0 = d["x0_true"].copy()
    x0[9:] = 0.0
    return x0


def _errors(res, d):
    e = res.x - d["x_true"]
    e[:, 8] = (e[:, 8] + np.pi) % (2 * np.pi) - np.pi
    return e


def _nees(res, d):
    e = _errors(res, d)
    return np.einsum("ki,ki->k", e, np.linalg.solve(res.P, e[..., None])[..., 0])


def _sd(res):
    return np.sqrt(np.diagonal(res.P, axis1=1, axis2=2))


KINDS = list(FILTER_KINDS)
IDS = list(FILTER_KINDS)


def test_synthetic_flight_is_consistent_with_the_strapdown_model():
    """The generator's attitude puts a - g_vec on body z, so f_body = (0, 0, |f|)."""
    t = np.linspace(0.0, 60.0, 7)
    euler, fn, fw = _attitude(t)
    for i in range(t.size):
        R = rotation_body_to_world(*euler[i])
        np.testing.assert_allclose(R.T @ fw[i], [0.0, 0.0, fn[i]], atol=1e-12)
    assert np.abs(euler[:, :2]).max() < 0.4


# ---------------------------------------------------------------------------------------------
# (a) tracking, bias estimation and consistency on the synthetic flight
# ---------------------------------------------------------------------------------------------

BIAS_A = np.array([0.08, -0.06, 0.15])  # [m/s^2]
BIAS_G = np.array([0.010, -0.008, 0.006])  # [rad/s]


@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_tracks_position_and_estimates_biases(kind):
    """120 s of flight starting from zero bias estimates (prior sigma 0.1 m/s^2, 0.01 rad/s).

    Position: errors within 4 sigma at 99.9 % of the periods after 5 s, RMS below a third of
    the GNSS sigma. Biases at the end within 3.5 sigma of the truth, and the sigma itself has
    shrunk: vertical accel bias to < 0.005 m/s^2 (directly observed through height),
    horizontal to < 0.03 m/s^2 (observable only through the thrust variation, so it converges
    slowly), gyro biases to < 1e-3 rad/s (observed through the tilt and, for yaw, through the
    horizontal accelerations).
    """
    params = FusionParams()
    d = _flight(11, duration_s=120.0, bias_a0=BIAS_A, bias_g0=BIAS_G, params=params)
    res = _run(params, kind, d, x0=_start(d))
    e, sd = _errors(res, d), _sd(res)
    after = slice(500, None)
    z = np.abs(e[after, :3] / sd[after, :3])
    assert np.mean(z < 4.0) > 0.999
    rms = np.sqrt(np.mean(e[after, :3] ** 2, axis=0))
    assert np.all(rms < SIG_POS / 3), rms
    ba_err, bg_err = e[-1, 9:12], e[-1, 12:15]
    ba_sd, bg_sd = sd[-1, 9:12], sd[-1, 12:15]
    assert np.all(np.abs(ba_err) < 3.5 * ba_sd), (ba_err, ba_sd)
    assert np.all(np.abs(bg_err) < 3.5 * bg_sd), (bg_err, bg_sd)
    assert ba_sd[2] < 0.005 and np.all(ba_sd[:2] < 0.03), ba_sd
    assert np.all(bg_sd < 1e-3), bg_sd
    assert np.all(np.abs(bg_err) < 2e-3)  # 5 to 8 times smaller than the biases
    assert res.monitor[MON_N_POS_REJECTED] == 0
    assert np.all(res.position_valid)


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_nees_is_consistent_over_monte_carlo(kind):
    """Eight 60 s runs, initial errors and biases drawn from the prior.

    The Monte-Carlo average NEES at an epoch, times M = 8, is chi-square with 8 * 15 degrees of
    freedom if the filter is consistent: its 99 % band is [10.3, 20.5]. Required: the average
    over runs and epochs (after 10 s) within 15 +/- 20 %, and at least 90 % of the epochs
    inside the 99 % band (epochs are correlated in time, so this is a loose check of the
    shape, not a test at the 99 % level).
    """
    params = FusionParams()
    runs = 8
    nees = []
    for seed in range(runs):
        d = _flight(100 + seed, params=params)
        P0 = params.initial_covariance()
        x0 = d["x0_true"] + d["r_init"].multivariate_normal(np.zeros(N_FUSED), P0)
        nees.append(_nees(_run(params, kind, d, x0=x0, P0=P0), d))
    avg = np.mean(nees, axis=0)[1000:]
    lo, hi = 10.3, 20.5  # scipy.stats.chi2.ppf([0.005, 0.995], 120) / 8
    assert 12.0 < avg.mean() < 18.0, avg.mean()
    assert np.mean((avg > lo) & (avg < hi)) > 0.9


# ---------------------------------------------------------------------------------------------
# (b) a GNSS glitch is gated out
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_glitch_is_rejected_and_does_not_move_the_estimate(kind):
    """A 30 m jump in x of the fix at t = 30 s: rejected, and the posterior is the one of a run
    that never received that position fix (its velocity part is still fused)."""
    params = FusionParams()
    d = _flight(5, params=params)
    k = 2999
    assert d["flags"][k] == GNSS_POS | GNSS_VEL
    gp = d["gp"].copy()
    gp[k, 0] += 30.0
    glitched = _run(params, kind, d, x0=_start(d), gp=gp)
    flags = d["flags"].copy()
    flags[k] = GNSS_VEL
    without = _run(params, kind, d, x0=_start(d), flags=flags)
    assert glitched.status[k] & POS_REJECTED
    assert not (glitched.status[k] & POS_RESET)
    assert glitched.monitor[MON_N_POS_REJECTED] == 1
    assert np.sum((glitched.status & POS_REJECTED) != 0) == 1
    np.testing.assert_array_equal(glitched.x[k], without.x[k])
    np.testing.assert_array_equal(glitched.P[k], without.P[k])
    e = _errors(glitched, d)[k, :3]
    assert np.all(np.abs(e) < 4 * _sd(glitched)[k, :3])


def test_every_status_bit_is_its_own():
    """The steps' status words are OR-ed together in the loop (GNSS and the sources' updates in
    one word), so two flags that shared a bit would read as each other."""
    bits = list(STATUS_BITS.values())
    assert all(b > 0 and b & (b - 1) == 0 for b in bits), STATUS_BITS  # one bit each
    assert len(set(bits)) == len(bits), STATUS_BITS  # no two the same
    # the paper UKF's own bits, which its steps share with the fused filters', are named there
    assert STATUS_BITS["repaired"] == REPAIRED and STATUS_BITS["update_skipped"] == UPDATE_SKIPPED
    assert decode_status(STATUS_BITS["source_rejected"]) == ("source_rejected",)
    assert decode_status(STATUS_BITS["gnss_inconsistent"]) == ("gnss_inconsistent",)


@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_velocity_glitch_is_rejected_on_its_own(kind):
    """A 3 m/s (30 sigma) error in vz of one fix: the velocity is rejected, the position of the
    same fix is still fused."""
    params = FusionParams()
    d = _flight(6, duration_s=20.0, params=params)
    k = 1499
    d["gv"][k, 2] += 3.0
    res = _run(params, kind, d)
    s = int(res.status[k])
    assert decode_status(s) == ("vel_rejected",)
    assert np.sum(res.status != 0) == 1
    assert res.monitor[MON_N_POS_ACCEPTED] == 200


# ---------------------------------------------------------------------------------------------
# (c) dead-reckoning time-out
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_position_invalid_exactly_after_timeout_and_valid_after_next_fix(kind):
    """No GNSS in (10 s, 20 s]: last fix at period 999 (t = 10 s). Valid while the time since
    it is <= 5 s (period 1499, t = 15.00 s), invalid from period 1500 (15.01 s) and valid again
    at period 1999, when the fix at t = 20 s passes the gate (no reset needed)."""
    params = FusionParams()
    d = _flight(7, duration_s=25.0, params=params)
    flags = d["flags"].copy()
    flags[1000:1999] = 0
    res = _run(params, kind, d, x0=_start(d), flags=flags)
    valid = res.position_valid
    assert np.all(valid[:1500])
    assert not np.any(valid[1500:1999])
    assert np.all(valid[1999:])
    inval = (res.status & POSITION_INVALID) != 0
    np.testing.assert_array_equal(inval, ~valid)
    s = int(res.status[1999])
    assert not s & (POS_REJECTED | POS_RESET), decode_status(s)
    assert res.monitor[MON_N_RESETS] == 0


@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_reset_after_long_rejection(kind):
    """After 6 s without fixes, a fix 50 m off is rejected (the position stays invalid); after
    8 s (beyond the 7 s reset time-out) the same fix resets position and velocity to it."""
    params = FusionParams()
    for gap, expect_reset in ((600, False), (800, True)):
        d = _flight(8, duration_s=20.0, params=params)
        flags = d["flags"].copy()
        k = 999 + gap
        flags[1000:k] = 0
        flags[k + 1 :] = 0
        gp = d["gp"].copy()
        gp[k] += np.array([50.0, -20.0, 5.0])
        res = _run(params, kind, d, x0=_start(d), flags=flags, gp=gp)
        s = int(res.status[k])
        if expect_reset:
            assert s & POS_RESET and not s & POS_REJECTED, decode_status(s)
            np.testing.assert_array_equal(res.x[k, :3], gp[k])
            np.testing.assert_array_equal(res.x[k, 3:6], d["gv"][k])
            np.testing.assert_allclose(np.diag(res.P[k])[:3], SIG_POS**2)
            assert res.position_valid[k] and res.monitor[MON_N_RESETS] == 1
        else:
            assert s & POS_REJECTED and s & POSITION_INVALID, decode_status(s)
            assert not res.position_valid[k]


# ---------------------------------------------------------------------------------------------
# (d) EKF and UKF agree; (e) both equal the Kalman filter on a linear case
# ---------------------------------------------------------------------------------------------


def test_ekf_and_ukf_agree():
    """Same inputs, same error on the group: once converged (after 20 s) the estimates differ
    by < 0.1 sigma in every state and the standard deviations by < 1 %. They differ at all
    because the UKF keeps the second-order effects of the attitude uncertainty; while that
    is still the 0.05 rad prior (the sigma points spread +-0.19 rad of invariant error, and the
    retraction turns the velocity, up to 4 m/s here, with them) the difference reaches
    0.2 sigma and 2 %."""
    params = FusionParams()
    d = _flight(21, params=params)
    ukf = _run(params, "fused-ukf", d, x0=_start(d))
    ekf = _run(params, "fused-ekf", d, x0=_start(d))
    sd = _sd(ukf)
    diff = ukf.x - ekf.x
    diff[:, 8] = (diff[:, 8] + np.pi) % (2 * np.pi) - np.pi
    ratio = np.abs(diff) / sd
    sd_rel = np.abs(_sd(ekf) / sd - 1.0)
    assert ratio[100:].max() < 0.2 and sd_rel[100:].max() < 0.02
    assert ratio[2000:].max() < 0.1 and sd_rel[2000:].max() < 0.01


@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_linear_case_equals_exact_kalman_filter(kind):
    """Level attitude known (variance 1e-14), no gyro input or gyro noise: the model is linear
    in position, velocity and accelerometer bias, and both filters must reproduce the exact
    Kalman filter on those nine states."""
    p = FusionParams(gyro_noise_density=0.0, gyro_bias_random_walk=0.0)
    n = 300
    rng = np.random.default_rng(3)
    f = np.array([0.3, -0.2, G + 0.5]) + 0.05 * rng.standard_normal((n, 3))
    w = np.zeros((n, 3))
    flags = np.zeros(n, dtype=np.int64)
    flags[9::10] = GNSS_POS | GNSS_VEL
    flags[4::10] = GNSS_POS
    gp = rng.standard_normal((n, 3)) * 0.3 + np.array([1.0, 2.0, 10.0])
    gv = rng.standard_normal((n, 3)) * 0.1
    pv = np.tile([0.09, 0.16, 0.25], (n, 1))
    vv = np.full((n, 3), 0.01)
    P0 = p.initial_covariance()
    P0[6:9, 6:9] = np.eye(3) * 1e-14
    P0[12:, 12:] = np.eye(3) * 1e-14
    x0 = np.zeros(N_FUSED)
    x0[:3] = [1.0, 2.0, 10.0]
    res = replay(p, kind, x0, P0, f, w, flags, gp, pv, gv, vv)
    # The exact Kalman filter on (p, v, b_a).
    keep = np.r_[0:6, 9:12]
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    F = np.block([[I3, DT * I3, -0.5 * DT**2 * I3], [Z3, I3, -DT * I3], [Z3, Z3, I3]])
    qa = p.noise().accel_noise_density ** 2
    Q = np.block(
        [
            [0.25 * qa * DT**3 * I3, 0.5 * qa * DT**2 * I3, Z3],
            [0.5 * qa * DT**2 * I3, qa * DT * I3, Z3],
            [Z3, Z3, p.noise().accel_bias_random_walk ** 2 * DT * I3],
        ]
    )
    g_vec = np.array([0.0, 0.0, -G])
    x = x0[keep].copy()
    P = P0[np.ix_(keep, keep)].copy()
    for k in range(n):
        u = f[k] + g_vec
        x = F @ x + np.r_[0.5 * DT**2 * u, DT * u, np.zeros(3)]
        P = F @ P @ F.T + Q
        rows, z, r = [], [], []
        if flags[k] & GNSS_POS:
            rows += [0, 1, 2]
            z += list(gp[k])
            r += list(pv[k])
        if flags[k] & GNSS_VEL:
            rows += [3, 4, 5]
            z += list(gv[k])
            r += list(vv[k])
        if rows:
            H = np.eye(9)[rows]
            S = H @ P @ H.T + np.diag(r)
            K = np.linalg.solve(S, H @ P).T
            x = x + K @ (np.array(z) - H @ x)
            P = P - K @ S @ K.T
            P = 0.5 * (P + P.T)
        np.testing.assert_allclose(res.x[k, keep], x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(res.P[k][np.ix_(keep, keep)], P, rtol=1e-7, atol=1e-12)
    assert np.all(np.abs(res.x[:, 6:9]) < 1e-9)  # attitude sigma is 1e-7 rad
    assert res.monitor[MON_N_POS_ACCEPTED] == 60


# ---------------------------------------------------------------------------------------------
# (f) Jacobian; process-model invariants
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.01, 0.1])
def test_jacobian_matches_finite_differences(dt):
    rng = np.random.default_rng(4)
    for _ in range(5):
        x = np.r_[
            rng.normal(0, 5, 3),
            rng.normal(0, 2, 3),
            rng.uniform(-0.5, 0.5, 3),
            rng.normal(0, 0.2, 3),
            rng.normal(0, 0.05, 3),
        ]
        f = np.array([0.5, -0.3, 9.5]) + rng.normal(0, 1, 3)
        w = rng.normal(0, 0.5, 3)
        out, F = np.empty(N_FUSED), np.empty((N_FUSED, N_FUSED))
        fused_process_jacobian(x, f, w, dt, G, out, F)
        ref = np.empty(N_FUSED)
        fused_process(x, f, w, dt, G, ref)
        np.testing.assert_array_equal(out, ref)
        h = 1e-6
        Fn = np.empty_like(F)
        for j in range(N_FUSED):
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            op, om = np.empty(N_FUSED), np.empty(N_FUSED)
            fused_process(xp, f, w, dt, G, op)
            fused_process(xm, f, w, dt, G, om)
            Fn[:, j] = (op - om) / (2 * h)
        np.testing.assert_allclose(F, Fn, rtol=0, atol=1e-8)


def _euler_of(R):
    """ZYX angles of a rotation matrix, independently of the package (scipy)."""
    yaw, pitch, roll = Rotation.from_matrix(R).as_euler("ZYX")
    return np.array([roll, pitch, yaw])


def test_process_model_uses_the_package_rotation_and_gravity():
    """Against an independent integration: R' = R [w]x integrated by the matrix exponential
    (scipy.linalg.expm), a = R(t + dt/2) (f - b_a) + g_vec with frames.rotation_body_to_world;
    hover holds still, free fall (f = 0) falls at g."""
    x = initial_fused_state(np.array([1.0, 2.0, 3.0]), np.array([0.5, -0.2, 0.1]), [0.1, -0.2, 0.3])
    x[9:12] = [0.02, -0.01, 0.03]
    x[12:15] = [0.001, 0.002, -0.003]
    f, w, dt = np.array([0.4, -0.3, 9.9]), np.array([0.2, 0.1, -0.3]), 0.02
    out = np.empty(N_FUSED)
    fused_process(x, f, w, dt, G, out)
    rate = w - x[12:15]
    wx = np.array([[0, -rate[2], rate[1]], [rate[2], 0, -rate[0]], [-rate[1], rate[0], 0]])
    R0 = rotation_body_to_world(*x[6:9])
    R = R0 @ expm(0.5 * dt * wx)
    a = R @ (f - x[9:12]) + [0.0, 0.0, -G]
    np.testing.assert_allclose(out[3:6], x[3:6] + a * dt, atol=1e-14)
    np.testing.assert_allclose(out[:3], x[:3] + x[3:6] * dt + 0.5 * a * dt**2, atol=1e-14)
    np.testing.assert_allclose(out[6:9], _euler_of(R0 @ expm(dt * wx)), atol=1e-14)
    np.testing.assert_allclose(rotation_body_to_world(*out[6:9]), R0 @ expm(dt * wx), atol=1e-14)
    hover = np.zeros(N_FUSED)
    fused_process(hover, np.array([0.0, 0.0, G]), np.zeros(3), dt, G, out)
    np.testing.assert_array_equal(out, hover)
    fused_process(hover, np.zeros(3), np.zeros(3), dt, G, out)
    np.testing.assert_allclose(out[5], -G * dt)


def test_attitude_follows_body_rates_not_euler_rates():
    """A body rate about z at 20 deg of pitch and 30 deg of yaw: the Euler angles move by
    W(eta)^-1 w (yaw by w / cos(theta), and roll by tan(theta) w), as an RK4 integration of
    the ZYX kinematics eta' = W(eta)^-1 w over 50 sub-steps shows."""
    x = initial_fused_state(np.zeros(3), np.zeros(3), [0.0, 0.35, 0.52])
    w, dt = np.array([0.0, 0.0, 0.5]), 0.05
    out = np.empty(N_FUSED)
    fused_process(x, np.array([0.0, 0.0, G]), w, dt, G, out)

    def deta(e):
        return np.linalg.solve(_body_rate_matrix(e), w)

    e, h = x[6:9].copy(), dt / 50
    for _ in range(50):
        k1 = deta(e)
        k2 = deta(e + 0.5 * h * k1)
        k3 = deta(e + 0.5 * h * k2)
        k4 = deta(e + h * k3)
        e = e + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
    np.testing.assert_allclose(out[6:9], e, atol=1e-10)
    assert abs(out[6] - x[6]) > 5e-3  # the identification eta' = w would leave roll alone


def test_nav_state_mapping():
    """15-state [p, v, eta, b_a, b_g] -> 12-state [p, eta, v, W(eta)^-1 (omega - b_g)]."""
    x = np.arange(N_FUSED, dtype=float)
    omega = np.array([20.0, 30.0, 40.0])
    nav = np.empty(12)
    fused_nav_state(x, omega, nav)
    np.testing.assert_array_equal(nav[:9], [0, 1, 2, 6, 7, 8, 3, 4, 5])
    # The Euler rates: W(eta) eta' is the bias-corrected body rate.
    np.testing.assert_allclose(_body_rate_matrix(x[6:9]) @ nav[9:], [8, 17, 26], rtol=1e-12)
    p = FusionParams()
    P = np.diag(np.arange(1.0, 16.0))
    var = np.empty(12)
    fused_nav_variance(P, 0.01, p.consts(), var)
    rate_var = 13.0 + np.arange(3) + p.noise().gyro_noise_density ** 2 / 0.01
    np.testing.assert_allclose(var, np.r_[1, 2, 3, 7, 8, 9, 4, 5, 6, rate_var])


# ---------------------------------------------------------------------------------------------
# (g) reproducibility; robustness; parameters
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_same_seed_gives_identical_results(kind):
    params = FusionParams()
    a = _run(params, kind, _flight(9, duration_s=10.0, params=params), x0=None)
    d = _flight(9, duration_s=10.0, params=params)
    b = _run(params, kind, d, x0=None)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    np.testing.assert_array_equal(a.status, b.status)
    c = _run(params, kind, _flight(10, duration_s=10.0, params=params), x0=None)
    assert not np.array_equal(a.x, c.x)


@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_broken_covariance_is_repaired_not_raised(kind):
    params = FusionParams()
    nav = FusedNavigator(params, kind, np.zeros(3), np.zeros(3), np.zeros(3))
    nav.P[0, 0] = -1.0  # indefinite
    nav.P[4, 4] = np.nan
    s = nav.predict([0.0, 0.0, G], [0.0, 0.0, 0.0])
    assert s & REPAIRED
    assert np.all(np.isfinite(nav.x)) and np.all(np.isfinite(nav.P))
    assert np.all(np.linalg.eigvalsh(nav.P) > 0)
    assert nav.mon[MON_N_REPAIRS] == 1
    s = nav.update_gnss(np.zeros(3), SIG_POS**2, np.zeros(3), np.full(3, SIG_VEL**2))
    assert not s & (REPAIRED | UPDATE_SKIPPED)


@pytest.mark.parametrize("kind", KINDS, ids=IDS)
def test_non_finite_inputs_are_reported_and_ignored(kind):
    params = FusionParams()
    nav = FusedNavigator(params, kind, np.array([1.0, 2.0, 3.0]), np.zeros(3), np.zeros(3))
    x0, P0 = nav.x.copy(), nav.P.copy()
    s = nav.predict([np.nan, 0.0, G], [0.0, 0.0, 0.0])
    assert s & BAD_INPUT
    np.testing.assert_array_equal(nav.x, x0)
    assert np.all(np.diag(nav.P) > np.diag(P0))
    x1, P1 = nav.x.copy(), nav.P.copy()
    s = nav.update_gnss([np.inf, 0.0, 0.0], SIG_POS**2)
    assert s == BAD_INPUT
    s = nav.update_gnss(np.zeros(3), np.array([0.1, 0.0, 0.1]))  # zero variance
    assert s == BAD_INPUT
    np.testing.assert_array_equal(nav.x, x1)
    np.testing.assert_array_equal(nav.P, P1)
    assert nav.mon[MON_N_POS_ACCEPTED] == 0


def test_navigator_matches_replay():
    """The Python object and the compiled replay run the same compiled steps."""
    params = FusionParams()
    d = _flight(12, duration_s=3.0, params=params)
    res = _run(params, "fused-ekf", d, x0=_start(d))
    x0 = _start(d)
    nav = FusedNavigator(params, "fused-ekf", x0[:3], x0[3:6], x0[6:9])
    assert nav.kind == res.kind == "fused-ekf" and nav.kind_code == FUSED_EKF
    for k in range(d["f"].shape[0]):
        nav.predict(d["f"][k], d["w"][k])
        if d["flags"][k]:
            nav.update_gnss(d["gp"][k], d["pv"][k], d["gv"][k], d["vv"][k])
    np.testing.assert_array_equal(nav.x, res.x[-1])
    np.testing.assert_array_equal(nav.P, res.P[-1])
    assert nav.position_valid and nav.time_since_position_s == 0.0
    assert nav.health()["n_position_accepted"] == 30
    assert nav.nav_state(d["w"][-1]).shape == (12,)


def test_monitor_and_workspace_shapes():
    mon = make_monitor()
    assert mon[MON_POS_VALID] == 1.0 and mon[MON_T_SINCE_POS_S] == 0.0
    ws = make_fusion_workspace()
    assert ws.chi.shape == (31, 15) and ws.hnz.dtype == np.int64


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("accel_noise_density", -1.0),
        ("position_gate_sigma", 0.5),
        ("position_reset_timeout_s", 4.0),
        ("initial_attitude_std_rad", 0.0),
        ("rate_hz", float("nan")),
    ],
)
def test_params_are_validated_with_the_field_name(field, value):
    with pytest.raises(ScenarioError) as info:
        FusionParams(**{field: value})
    assert info.value.field == field


def test_kind_is_an_argument_not_a_parameter():
    """``FusionParams`` is tuning only; the kind goes to ``replay`` / ``FusedNavigator``."""
    assert kind_code("fused-ukf") == FUSED_UKF and kind_code("fused-ekf") == FUSED_EKF
    assert "kind" not in FusionParams.__dataclass_fields__
    with pytest.raises(TypeError):
        FusionParams(kind="fused-ukf")
    params = FusionParams()
    d = _flight(13, duration_s=1.0, params=params)
    by_name = _run(params, "fused-ekf", d)
    by_code = _run(params, FUSED_EKF, d)
    assert by_name.kind == by_code.kind == "fused-ekf"
    np.testing.assert_array_equal(by_name.x, by_code.x)
    assert _run(params, FUSED_UKF, d).kind == "fused-ukf"


@pytest.mark.parametrize("bad", ["fused-pf", "paper-switching", "FUSED-UKF", None])
def test_invalid_kind_is_rejected_naming_the_allowed_values(bad):
    with pytest.raises(ScenarioError) as info:
        kind_code(bad)
    assert info.value.field == "kind"
    msg = str(info.value)
    assert "\n" not in msg and all(repr(k) in msg for k in FILTER_KINDS), msg
    params = FusionParams()
    d = _flight(14, duration_s=0.1, params=params)
    with pytest.raises(ScenarioError, match="'fused-ukf', 'fused-ekf'"):
        _run(params, bad, d)
    with pytest.raises(ScenarioError, match="'fused-ukf', 'fused-ekf'"):
        FusedNavigator(params, bad, np.zeros(3), np.zeros(3), np.zeros(3))


@pytest.mark.parametrize("bad", [2, -1, True])
def test_invalid_kind_code_is_rejected(bad):
    d = _flight(14, duration_s=0.1)
    with pytest.raises(ScenarioError, match="'fused-ukf', 'fused-ekf'"):
        _run(FusionParams(), bad, d)


def test_every_parameter_is_documented():
    doc = FusionParams.__doc__
    for name in FusionParams.__dataclass_fields__:
        assert name in doc, name


def test_params_defaults_and_noise_density():
    p = FusionParams()
    assert p.dead_reckoning_timeout_s == 5.0  # PX4 EKF2_NOAID_TOUT
    assert p.position_gate_sigma == p.velocity_gate_sigma == 5.0  # EKF2_GPS_P/V_GATE
    # Every sensor figure is None (from the IMU part); without a part, the simulator's own
    # 100 Hz accelerometer (0.05 m/s^2 per sample) and gyro (0.02 rad/s per sample).
    assert p.accel_noise_density is None and p.gyro_noise_density is None
    assert noise_density(0.05, 100.0) == pytest.approx(p.noise().accel_noise_density)
    assert noise_density(0.02, 100.0) == pytest.approx(p.noise().gyro_noise_density)
    c = p.consts()
    assert c.wm.shape == (31,) and c.wm.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(np.diag(p.initial_covariance())[:3], 0.25)
    with pytest.raises(TypeError):
        FusionParams(dead_reckoning_timeout=5.0)  # misspelt keyword


@pytest.mark.parametrize("false_alarm", [1e-4, 2.7e-3, 0.01, 0.05])
def test_chi2_thresholds_are_scipy_stats_quantiles_to_the_bit(false_alarm):
    """The gates' thresholds, computed without importing scipy.stats, are its quantiles."""
    from scipy.stats import chi2

    from quadnav.navigation.fused import MAX_CHI2_DOF, chi2_thresholds

    got = chi2_thresholds(false_alarm)
    assert got[0] == np.inf
    assert np.array_equal(got[1:], chi2.isf(false_alarm, np.arange(1, MAX_CHI2_DOF + 1)))
