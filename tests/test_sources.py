"""Measurement sources of the fused filters (``quadnav.navigation.sources``) and the barometer.

* the source interface, for every registered source: its Jacobian against finite differences
  of its ``h`` through the filters' retraction; the UKF's prediction of it (``h`` on sigma
  points) against the EKF's (``h`` and ``H P H^T + R``) for the linear barometer; GNSS as a
  source of the one update path (its ``h`` and ``H`` select position and velocity; the EKF's
  correction equals the textbook Joseph form; a group dropped by the gate is the update
  without its rows);
* the barometer's error model: white noise, Gauss-Markov drift (std and correlation), turn-on
  offset, fixed draw order; the ISA conversions;
* the scenario table's validation;
* runs without a barometer bit-identical to the commit before the sources existed;
* (slow) 20 seeds of a 20 s outage: the vertical error with and without a barometer, and the
  NEES of altitude and barometer offset inside the chi-square bounds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import quadnav
from quadnav.navigation.consistency import chi2_bounds
from quadnav.navigation.fused import (
    FUSED_EKF,
    FUSED_UKF,
    I_POS,
    I_VEL,
    N_FUSED,
    _euler_jac,
    _retract,
    _rot_angles,
    _rot_euler,
    dense_linear_correct,
    fuse_rows,
    make_fusion_workspace,
    predict_measurement,
)
from quadnav.navigation.paper_ukf import make_workspace
from quadnav.navigation.sources import (
    MAX_DIM,
    REGISTRY,
    SMON_N_ACCEPTED,
    SRC_GNSS,
    plan_sources,
    source_h,
    source_jacobian,
)
from quadnav.navigation.sources import gnss as gnss_source
from quadnav.noise import stream_key
from quadnav.sensors.barometer import (
    PA_PER_M,
    BarometerParams,
    barometer_errors,
    bmp388,
    isa_altitude,
    isa_pa_per_m,
    isa_pressure,
    offset_altitude_m,
)
from quadnav.sim.loop import STREAM_INDEX, STREAMS, make_buffers, make_clock, prepare, run_prepared
from quadnav.validation import ScenarioError

DATA = Path(__file__).parent / "data"


def baro_scenario(kind: str = "fused-ekf", **more):
    over = {
        "estimator.strategy": kind,
        "imu.preset": "icm42688p",
        "barometer.preset": "bmp388",
    }
    over.update(more)
    return quadnav.load_scenario("fig9-multimode").with_overrides(over)


def _bank_and_state(kind: str = "fused-ekf"):
    s = baro_scenario(kind)
    keys = {name: stream_key(0, i) for i, name in enumerate(REGISTRY)}
    plan = plan_sources(s, 1000, keys, N_FUSED)
    n = N_FUSED + plan.state_std0.shape[0]
    rng = np.random.default_rng(3)
    x = np.zeros(n)
    x[0:3] = (3.0, -2.0, 10.0)
    x[3:6] = (1.0, 0.5, -0.2)
    x[6:9] = (0.1, -0.05, 0.7)
    x[9:15] = rng.standard_normal(6) * 0.01
    x[N_FUSED:] = 0.3
    A = rng.standard_normal((n, n)) * 0.1
    P = A @ A.T + np.diag(np.full(n, 0.05))
    return s, plan, x, P


def _retracted(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    R1 = _retract(x, _rot_euler(x[6], x[7], x[8]), _euler_jac(x[7], x[8]), d, out)
    out[6], out[7], out[8] = _rot_angles(R1)
    return out, np.array(R1)


# ---------------------------------------------------------------------------------------------
# The interface


@pytest.mark.parametrize("s_index", range(1))
def test_jacobian_matches_finite_differences_of_h(s_index):
    """The barometer's (the aids of issue 9: tests/test_aids.py)."""
    _, plan, x, _ = _bank_and_state()
    bank = plan.bank
    assert bank.code.shape[0] == 1  # the barometer flies in this scenario
    n = x.shape[0]
    m = int(bank.dim[s_index])
    code, par, a0 = bank.code[s_index], bank.par[s_index], bank.aid0[s_index]
    rot = np.array(_rot_euler(x[6], x[7], x[8]))
    H = np.zeros((MAX_DIM, n))
    source_jacobian(code, par, a0, x, rot, H)
    eps = 1e-6
    num = np.zeros((m, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = eps
        xp, rp = _retracted(x, d)
        xm, rm = _retracted(x, -d)
        hp, hm = np.zeros(MAX_DIM), np.zeros(MAX_DIM)
        source_h(code, par, a0, xp, rp, hp)
        source_h(code, par, a0, xm, rm, hm)
        num[:, j] = (hp[:m] - hm[:m]) / (2 * eps)
    np.testing.assert_allclose(H[:m], num, atol=1e-7)


def test_ukf_prediction_of_a_linear_source_equals_the_ekf_one():
    s, plan, x, P = _bank_and_state()
    n = x.shape[0]
    fc = s.fusion.consts(aid_psd=plan.state_psd)
    bank = plan.bank
    bank.R[0, 0, 0] = 0.04
    out = []
    for kind in (FUSED_EKF, FUSED_UKF):
        ws = make_fusion_workspace(n)
        ws.R[0, 0] = 0.04
        code, par, a0 = bank.code[0], bank.par[0], bank.aid0[0]
        predict_measurement(kind, x, P.copy(), code, par, a0, 1, fc, ws)
        out.append((ws.zpred[0], ws.S[0, 0]))
    (z_e, s_e), (z_u, s_u) = out
    assert z_u == pytest.approx(z_e, abs=1e-9)
    assert s_u == pytest.approx(s_e, rel=1e-9)
    # and both are h(x) = p_z + b, H P H^T + R
    a0 = int(bank.aid0[0])
    assert z_e == pytest.approx(x[2] + x[a0])
    assert s_e == pytest.approx(P[2, 2] + 2 * P[2, a0] + P[a0, a0] + 0.04)


def _gnss_sample(ws, x, rng, use_pos=True, use_vel=True):
    pos_cov = np.diag(rng.uniform(0.05, 0.5, 3))
    vel_cov = np.diag(rng.uniform(0.01, 0.05, 3))
    pos = x[0:3] + rng.standard_normal(3) * 0.3
    vel = x[3:6] + rng.standard_normal(3) * 0.1
    return gnss_source.rows(pos, pos_cov, use_pos, vel, vel_cov, use_vel, ws.z, ws.R, ws.par)


def test_gnss_h_and_jacobian_select_position_and_velocity():
    _, _, x, _ = _bank_and_state()
    n = x.shape[0]
    assert (gnss_source.I_POS, gnss_source.I_VEL) == (I_POS, I_VEL)
    rot = np.array(_rot_euler(x[6], x[7], x[8]))
    for use_pos, use_vel, want in [(True, True, [0, 1, 2, 3, 4, 5]), (False, True, [3, 4, 5]),
                                   (True, False, [0, 1, 2])]:  # fmt: skip
        ws = make_fusion_workspace(n)
        m = _gnss_sample(ws, x, np.random.default_rng(1), use_pos, use_vel)
        assert m == len(want)
        out, H = np.zeros(MAX_DIM), np.zeros((MAX_DIM, n))
        source_h(SRC_GNSS, ws.par, 0, x, rot, out)
        source_jacobian(SRC_GNSS, ws.par, 0, x, rot, H)
        np.testing.assert_array_equal(out[:m], x[want])
        sel = np.zeros((m, n))
        sel[np.arange(m), want] = 1.0
        np.testing.assert_array_equal(H[:m], sel)


def test_gnss_ekf_correction_is_the_joseph_form():
    _, _, x, P = _bank_and_state()
    n = x.shape[0]
    s = baro_scenario()
    fc = s.fusion.consts(aid_psd=np.zeros(n - N_FUSED))
    ws = make_fusion_workspace(n)
    m = _gnss_sample(ws, x, np.random.default_rng(5))
    predict_measurement(FUSED_EKF, x, P, SRC_GNSS, ws.par, 0, m, fc, ws)
    H = np.zeros((6, n))
    H[np.arange(6), np.arange(6)] = 1.0
    R = ws.R.copy()
    S = H @ P @ H.T + R
    np.testing.assert_array_equal(ws.S, S)  # a selecting row copies: exact
    nu = ws.innov.copy()
    P2 = P.copy()
    st, nis = dense_linear_correct(P2, m, ws)
    K = P @ H.T @ np.linalg.inv(S)
    IKH = np.eye(n) - K @ H
    assert st == 0
    np.testing.assert_allclose(ws.d, K @ nu, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(P2, IKH @ P @ IKH.T + K @ R @ K.T, rtol=1e-10, atol=1e-14)
    assert nis == pytest.approx(nu @ np.linalg.solve(S, nu), rel=1e-10)


@pytest.mark.parametrize("kind", [FUSED_EKF, FUSED_UKF])
def test_a_group_the_gate_drops_is_the_update_without_its_rows(kind):
    # fuse_rows compacts the kept rows in place; fusing the velocity of a 6-row fix must be
    # fusing a velocity-only fix.
    _, _, x, P = _bank_and_state()
    n = x.shape[0]
    fc = baro_scenario().fusion.consts(aid_psd=np.zeros(n - N_FUSED))
    out = []
    for use_pos in (True, False):
        ws = make_fusion_workspace(n)
        xx, PP = x.copy(), P.copy()
        m = _gnss_sample(ws, x, np.random.default_rng(9), use_pos, True)
        predict_measurement(kind, xx, PP, SRC_GNSS, ws.par, 0, m, fc, ws)
        ws.keep[:m] = False
        ws.keep[m - 3 : m] = True
        st, nis, ma = fuse_rows(kind, xx, PP, m, fc, ws)
        assert st == 0 and ma == 3
        out.append((xx, PP, nis))
    (x6, P6, n6), (x3, P3, n3) = out
    np.testing.assert_allclose(x6, x3, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(P6, P3, rtol=1e-12, atol=1e-15)
    assert n6 == pytest.approx(n3, rel=1e-12)


def test_plan_without_sources_keeps_the_15_state_filter():
    s = quadnav.load_scenario("fig9-multimode").with_overrides(
        {"estimator.strategy": "fused-ekf", "imu.preset": "icm42688p"}
    )
    pr = prepare(s, 0)
    assert pr.inputs.xf0.shape == (N_FUSED,)
    assert pr.inputs.sources.code.shape == (0,)
    assert pr.fc.n == N_FUSED and pr.fc.aid_psd.shape == (0,)
    pb = prepare(baro_scenario(), 0)
    assert pb.inputs.xf0.shape == (N_FUSED + 1,)
    assert pb.inputs.Pf0[N_FUSED, N_FUSED] == pytest.approx(
        (bmp388().turn_on_std_pa ** 2 + bmp388().offset_drift_std_pa ** 2) / PA_PER_M**2
    )
    # The loop's own streams keep their indices; the sources' follow in registry order.
    assert STREAMS[:7] == ("gps", "gyro", "accelerometer", "imu", "gnss", "wind", "alignment")
    assert [STREAM_INDEX[n] for n in REGISTRY] == list(range(7, 7 + len(REGISTRY)))
    for a, b in zip(pr.inputs.imu_noise, pb.inputs.imu_noise, strict=True):  # same IMU draws
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(pr.inputs.xf0, pb.inputs.xf0[:N_FUSED])


# ---------------------------------------------------------------------------------------------
# The barometer model


def test_isa_conversions():
    for h in (-50.0, 0.0, 10.0, 500.0, 3000.0):
        assert isa_altitude(isa_pressure(h)) == pytest.approx(h, abs=1e-6)
        fd = (isa_pressure(h - 0.5) - isa_pressure(h + 0.5)) / 1.0
        assert isa_pa_per_m(h) == pytest.approx(fd, rel=1e-6)
    assert PA_PER_M == pytest.approx(12.01, abs=0.01)
    assert isa_pressure(0.0) == 101325.0


def test_barometer_error_statistics():
    spec = bmp388()
    rate = 50.0
    runs, n = 600, 2000  # 40 s each
    white, drift0, drift_end, turn_on = [], [], [], []
    for r in range(runs):
        e = barometer_errors(spec, n, rate, stream_key(11, r))
        white.append(e.white_pa[:50])
        drift0.append(e.drift_pa[0])
        drift_end.append(e.drift_pa[-1])
        turn_on.append(e.turn_on_pa)
    white = np.concatenate(white)
    assert np.std(white) == pytest.approx(spec.noise_pa, rel=0.03)
    assert abs(np.corrcoef(white[:-1], white[1:])[0, 1]) < 0.03  # white
    drift0, drift_end = np.array(drift0), np.array(drift_end)
    sig = spec.offset_drift_std_pa
    assert np.std(drift0) == pytest.approx(sig, rel=0.1)  # stationary from the start
    assert np.std(drift_end) == pytest.approx(sig, rel=0.1)
    rho = math.exp(-(n - 1) / rate / spec.offset_correlation_time_s)
    assert np.corrcoef(drift0, drift_end)[0, 1] == pytest.approx(rho, abs=0.05)
    assert np.std(turn_on) == pytest.approx(spec.turn_on_std_pa, rel=0.1)


def test_barometer_draw_order_is_fixed():
    a = barometer_errors(bmp388(), 100, 50.0, stream_key(1, 0))
    noisier = BarometerParams(preset="bmp388", noise_pa=3.0).spec()
    b = barometer_errors(noisier, 100, 50.0, stream_key(1, 0))
    np.testing.assert_array_equal(a.drift_pa, b.drift_pa)
    assert a.turn_on_pa == b.turn_on_pa
    np.testing.assert_allclose(b.white_pa, a.white_pa * (3.0 / bmp388().noise_pa))


def test_offset_altitude():
    assert offset_altitude_m(np.array([10.0]), np.array([12.0]))[0] == pytest.approx(
        -12.0 / isa_pa_per_m(10.0), rel=1e-3
    )


def test_barometer_table_is_validated():
    with pytest.raises(ScenarioError, match="barometer.preset"):
        baro_scenario(**{"barometer.preset": "bmp999"})
    with pytest.raises(ScenarioError, match="rate_hz"):
        baro_scenario(**{"barometer.rate_hz": 250.0})
    with pytest.raises(ScenarioError, match="barometer.rate_hz"):
        baro_scenario(**{"barometer.rate_hz": 30.0})  # does not divide physics.rate_hz
    with pytest.raises(ScenarioError, match="fused strategies"):
        baro_scenario("paper-switching")
    s = baro_scenario(**{"barometer.noise_pa": 2.0})
    assert s.barometer.spec().noise_pa == 2.0
    assert quadnav.load_scenario("fig9-multimode").barometer.preset == "none"


# ---------------------------------------------------------------------------------------------
# The loop


def _nan_as_null(v):
    """As metrics.json writes them: NaN as null."""
    if isinstance(v, dict):
        return {k: _nan_as_null(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_nan_as_null(x) for x in v]
    if isinstance(v, float) and v != v:
        return None
    return v


def test_runs_without_a_source_are_bit_identical_to_before():
    """fig9, fused-ekf, ICM-42688-P, seed 0: the summary (metrics and events) recorded in
    tests/data when the noise streams became counter-based (a run without a source must stay
    what it was when sources, or anything else, are added)."""
    ref = json.loads((DATA / "fig9_fused_ekf_icm42688p_seed0_summary.json").read_text())
    s = quadnav.load_scenario("fig9-multimode").with_overrides(
        {"estimator.strategy": "fused-ekf", "imu.preset": "icm42688p"}
    )
    got = _nan_as_null(json.loads(json.dumps(quadnav.simulate(s, seed=0).summary())))
    assert got["metrics"]["source_rejections"] == 0
    assert got["metrics"] == ref["metrics"]
    assert got["events"] == ref["events"]


def _fly(s, seed):
    pr = prepare(s, seed)
    buf = make_buffers(pr.n_log)
    out = run_prepared(pr, buf, make_workspace(), make_fusion_workspace(), make_clock())
    return pr, buf, out[0]


def _true_offset(s, pr, buf, n):
    """The barometer offset [m] in the filter's terms at each log row: the sample's pressure
    offset as an altitude error at the true altitude."""
    t, z = buf.time[:n], buf.state[:n, 2]
    bank = pr.inputs.sources
    div = int(bank.div[0])
    i = np.minimum((np.round(t / pr.rc.dt).astype(int) // div), bank.noise.shape[0] - 1)
    return offset_altitude_m(z, bank.noise[bank.row0[0] + i, 1])


@pytest.mark.slow
def test_barometer_is_fused_through_an_outage():
    s = baro_scenario(**{"gps.denial.duration_s": 20.0})
    pr, buf, n = _fly(s, 0)
    bank = pr.inputs.sources
    assert bank.mon[0, SMON_N_ACCEPTED] > 0.9 * s.physics.duration_s * s.barometer.rate_hz
    t = buf.time[:n]
    d = s.gps.denial
    out = (t >= d.start_s) & (t <= d.end_s)
    dz = np.abs(buf.nav[:n, 2] - buf.state[:n, 2])
    assert np.max(dz[out]) < 0.5
    assert np.all(np.isfinite(buf.aid_x[:n, 0]))
    r = quadnav.simulate(s, seed=0)  # the result carries the offset and its variance
    np.testing.assert_array_equal(r.aid_states[:, 0], buf.aid_x[:n, 0])
    np.testing.assert_array_equal(r.aid_variances[:, 0], buf.aid_var[:n, 0])
    assert np.all(np.isnan(r.aid_states[:, 1:]))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fused-ekf", "fused-ukf"])
def test_barometer_keeps_altitude_bounded_and_consistent_over_20_seeds(kind):
    """20 s outage from t = 70 s, 20 seeds: with the barometer the worst vertical error stays
    below a metre (without it, it grows); the NEES of altitude and of the barometer offset,
    averaged over the seeds, stays inside the 95 % chi-square bounds at (almost) every second."""
    seeds = range(20)
    s = baro_scenario(kind, **{"gps.denial.duration_s": 20.0})
    s0 = s.with_overrides({"barometer.preset": "none"})
    d = s.gps.denial
    nz, nb, worst, worst0 = [], [], [], []
    for seed in seeds:
        pr, buf, n = _fly(s, seed)
        t = buf.time[:n]
        keep = (np.abs(np.round(t, 6) % 1.0) < 1e-9) & (t >= 20.0)  # one row a second
        ez = buf.nav[:n, 2] - buf.state[:n, 2]
        nz.append((ez**2 / buf.cov_diag[:n, 2])[keep])
        eb = buf.aid_x[:n, 0] - _true_offset(s, pr, buf, n)
        nb.append((eb**2 / buf.aid_var[:n, 0])[keep])
        out = (t >= d.start_s) & (t <= d.end_s)
        worst.append(np.max(np.abs(ez[out])))
        _, buf0, n0 = _fly(s0, seed)
        t0 = buf0.time[:n0]
        out0 = (t0 >= d.start_s) & (t0 <= d.end_s)
        worst0.append(np.max(np.abs(buf0.nav[:n0, 2] - buf0.state[:n0, 2])[out0]))
    lo, hi = chi2_bounds(1, len(seeds))
    for nees in (np.mean(nz, axis=0), np.mean(nb, axis=0)):
        inside = (nees >= lo) & (nees <= hi)
        assert inside.mean() >= 0.9, (nees.min(), nees.max(), inside.mean())
    assert max(worst) < 1.0
    assert np.mean(worst) < np.mean(worst0)
