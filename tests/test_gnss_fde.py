"""RAIM fault detection and exclusion in the receiver (GNSSParams.raim_fde): which satellites
are excluded, and the fix, covariance, DOPs and counts that remain, against the closed forms of
weighted least squares; the false-exclusion rate on fault-free epochs against P_fa."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom, chi2

from quadnav.sensors.gnss import (
    WEIGHTINGS,
    Box,
    CN0Consts,
    GNSSConsts,
    GNSSParams,
    gnss_epoch,
    gnss_epoch_cn0,
    obstacle_array,
    raim_thresholds,
)
from quadnav.validation import ScenarioError

UERE = 0.5
RATE_NOISE = 0.05
OPEN = obstacle_array([])
#: Ten satellites spread over the sky (no obstacle): the first n are an n-satellite sky.
AZ = np.radians([0.0, 45.0, 100.0, 150.0, 200.0, 250.0, 300.0, 330.0, 75.0, 175.0])
EL = np.radians([15.0, 60.0, 30.0, 75.0, 20.0, 45.0, 35.0, 85.0, 50.0, 40.0])
#: A C/N0 model with a 6 dB loss: every satellite's weight then differs (its elevation).
CN0 = CN0Consts(6.0, 37.0, 47.0, 25.0, 0.5)


def _consts(p_fa=1e-3, fde=True, weighting="model", min_sats=4, max_excl=100, n_sats=10):
    return GNSSConsts(
        math.radians(10.0), min_sats, 3.0, UERE, RATE_NOISE, 1.0, WEIGHTINGS.index(weighting),
        False, 6.0, fde, raim_thresholds(p_fa, n_sats), max_excl,
    )  # fmt: skip


def _epoch(gc, n, er, ev=None, cc=None, az=AZ, el=EL, world=OPEN, pos=(0.0, 0.0, 0.0)):
    args = (
        np.asarray(pos, dtype=float), np.zeros(3), az[:n].copy(), el[:n].copy(), world, gc,
        np.asarray(er, dtype=float), np.zeros(n) if ev is None else np.asarray(ev, dtype=float),
        np.zeros(n), np.empty(6), np.empty((4, 4)), np.empty((3, 3, 3)),
    )  # fmt: skip
    ep = gnss_epoch(*args) if cc is None else gnss_epoch_cn0(*args, cc)
    return ep, args[9], args[10], args[11]


def _same_epoch(a, b):
    """Two epochs' fields are bit for bit alike (NaN equal to NaN)."""
    np.testing.assert_array_equal(np.array(a, dtype=float), np.array(b, dtype=float))


def _geometry(az, el):
    u = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=1)
    return np.hstack([-u, np.ones((len(az), 1))])


def _dll_var(cn0_dbhz, spacing=0.5, t=0.02):
    c = 10.0 ** (cn0_dbhz / 10.0)
    return spacing / (2.0 * c) * (1.0 + 2.0 / (t * c * (2.0 - spacing)))


def _weights(n, cc):
    """The receiver's range and range-rate weights of the first n satellites (open sky)."""
    if cc is None:
        return np.full(n, 1.0 / UERE**2), np.full(n, 1.0 / RATE_NOISE**2)
    nom = cc.horizon_dbhz + (cc.zenith_dbhz - cc.horizon_dbhz) * np.sin(EL[:n])
    eff = nom - cc.loss_db
    scale_r = _dll_var(eff) / _dll_var(nom)
    scale_v = 10.0 ** ((nom - eff) / 10.0)
    return 1.0 / (UERE**2 * scale_r), 1.0 / (RATE_NOISE**2 * scale_v)


def _single_fault_statistic(n, j, cc=None):
    """``w_j (1 - h_jj)``: the RAIM statistic of a unit bias on satellite j alone."""
    G = _geometry(AZ[:n], EL[:n])
    w, _ = _weights(n, cc)
    N = G.T @ (w[:, None] * G)
    return w[j] * (1.0 - w[j] * G[j] @ np.linalg.solve(N, G[j]))


def _check_fix_without(ep, out, cof, cov, n, left_out, cc=None):
    """The epoch is the weighted fix of the n satellites but ``left_out``: no error at all,
    its covariances (G^T W G)^-1, its cofactor and DOPs (G^T G)^-1, its satellite count."""
    keep = np.setdiff1d(np.arange(n), left_out)
    G = _geometry(AZ[keep], EL[keep])
    w_r, w_v = (w[keep] for w in _weights(n, cc))
    assert ep.fix and ep.n_visible == keep.size and ep.n_excluded == len(left_out)
    np.testing.assert_allclose(out, 0.0, atol=1e-9)
    assert ep.raim_statistic < 1e-12
    np.testing.assert_allclose(cov[0], np.linalg.inv(G.T @ (w_r[:, None] * G))[:3, :3],
                               rtol=1e-10)  # fmt: skip
    np.testing.assert_allclose(cov[1], np.linalg.inv(G.T @ (w_v[:, None] * G))[:3, :3],
                               rtol=1e-10)  # fmt: skip
    np.testing.assert_array_equal(cov[2], 0.0)  # no near-wall satellite in the open
    H = np.linalg.inv(G.T @ G)
    np.testing.assert_allclose(cof, H, rtol=1e-10, atol=1e-14)
    assert math.isclose(ep.hdop, math.sqrt(H[0, 0] + H[1, 1]), rel_tol=1e-10)
    assert math.isclose(ep.gdop, math.sqrt(np.trace(H)), rel_tol=1e-10)


# ---------------------------------------------------------------- one faulty satellite


@pytest.mark.parametrize("model", [False, True])
@pytest.mark.parametrize("j", [0, 3, 7])
def test_one_biased_satellite_of_eight_is_excluded_and_the_fix_is_exact(j, model):
    """A 10 m range bias and a 1 m/s range-rate bias on satellite j, every other error zero:
    exactly j is excluded (any other choice would leave part of the bias in the fix), the
    position and velocity errors are zero and the covariances those of the other seven. With
    and without a C/N0 model (whose weights differ from satellite to satellite)."""
    n = 8
    cc = CN0 if model else None
    er, ev = np.zeros(n), np.zeros(n)
    er[j], ev[j] = 10.0, 1.0
    ep, out, cof, cov = _epoch(_consts(), n, er, ev, cc)
    _check_fix_without(ep, out, cof, cov, n, [j], cc)
    # without FDE the same epoch keeps it: the test fails and the fix carries the bias
    ep0, out0, _, _ = _epoch(_consts(fde=False), n, er, ev, cc)
    assert ep0.n_visible == n and ep0.n_excluded == 0
    assert ep0.raim_statistic > chi2.ppf(1.0 - 1e-3, n - 4)
    assert np.linalg.norm(out0[:3]) > 1.0 and np.linalg.norm(out0[3:]) > 0.05


def test_uniform_weighting_excludes_with_its_own_covariance():
    """A receiver blind to multipath (weighting "uniform") excludes the same way; its
    covariance is uere^2 (G^T G)^-1 of the satellites left."""
    n, j = 8, 5
    er = np.zeros(n)
    er[j] = -8.0
    ep, out, cof, cov = _epoch(_consts(weighting="uniform"), n, er)
    keep = np.setdiff1d(np.arange(n), [j])
    G = _geometry(AZ[keep], EL[keep])
    assert (ep.n_visible, ep.n_excluded) == (n - 1, 1)
    np.testing.assert_allclose(out, 0.0, atol=1e-9)
    np.testing.assert_allclose(cov[0], UERE**2 * np.linalg.inv(G.T @ G)[:3, :3], rtol=1e-10)


@pytest.mark.parametrize("model", [False, True])
def test_a_bias_just_below_the_threshold_stays_and_just_above_goes(model):
    """A lone bias b on satellite j gives the statistic w_j (1 - h_jj) b^2 exactly. At 0.99
    of the threshold's b nothing is excluded and the fix error is K[:, j] b (K = (G^T W
    G)^-1 G^T W, as without FDE, bit for bit); at 1.01 of it the satellite is excluded."""
    n, j = 8, 2
    cc = CN0 if model else None
    thr = chi2.ppf(1.0 - 1e-3, n - 4)
    G = _geometry(AZ[:n], EL[:n])
    w, _ = _weights(n, cc)
    K = np.linalg.solve(G.T @ (w[:, None] * G), G.T * w)
    scale = math.sqrt(1.0 / (w[j] * UERE**2))  # the C/N0 model scales the range error
    b_thr = math.sqrt(thr / _single_fault_statistic(n, j, cc)) / scale
    er = np.zeros(n)
    er[j] = 0.99 * b_thr
    ep, out, _, _ = _epoch(_consts(), n, er, cc=cc)
    assert (ep.n_visible, ep.n_excluded) == (n, 0)
    assert math.isclose(ep.raim_statistic, 0.99**2 * thr, rel_tol=1e-9)
    np.testing.assert_allclose(out[:3], K[:3, j] * er[j] * scale, rtol=1e-9, atol=1e-12)
    ep_off, out_off, _, _ = _epoch(_consts(fde=False), n, er, cc=cc)
    np.testing.assert_array_equal(out, out_off)
    _same_epoch(ep, ep_off)
    er[j] = 1.01 * b_thr
    ep, out, cof, cov = _epoch(_consts(), n, er, cc=cc)
    _check_fix_without(ep, out, cof, cov, n, [j], cc)


# ---------------------------------------------------------------- several faults


def test_two_biased_satellites_are_both_excluded():
    """Biases of 15 m and -25 m on two of ten satellites: both excluded, one after the other,
    and the fix of the other eight is exact."""
    n = 10
    er = np.zeros(n)
    er[1], er[6] = 15.0, -25.0
    ep, out, cof, cov = _epoch(_consts(), n, er)
    _check_fix_without(ep, out, cof, cov, n, [1, 6])
    # a cap of one exclusion: one is out, the test still fails on what remains
    ep1, out1, _, _ = _epoch(_consts(max_excl=1), n, er)
    assert (ep1.n_visible, ep1.n_excluded) == (n - 1, 1)
    assert ep1.raim_statistic > chi2.ppf(1.0 - 1e-3, n - 5)
    assert np.linalg.norm(out1[:3]) > 1.0


def test_no_exclusion_leaves_fewer_than_five_satellites():
    """Five satellites: the test has one degree of freedom and fails, but an exclusion would
    leave four, whose fix cannot be tested: nothing is excluded and the fix, its bias and the
    failing statistic are reported as without FDE. Six: one can go. The floor is also
    min_satellites when that is higher (six: nothing goes from six)."""
    for n, expect in ((5, 0), (6, 1)):
        er = np.zeros(n)
        er[2] = 20.0
        ep, out, _, _ = _epoch(_consts(), n, er)
        ep_off, out_off, _, _ = _epoch(_consts(fde=False), n, er)
        assert (ep.n_visible, ep.n_excluded) == (n - expect, expect)
        if expect == 0:
            _same_epoch(ep, ep_off)
            np.testing.assert_array_equal(out, out_off)
            assert ep.raim_statistic > chi2.ppf(1.0 - 1e-3, 1)
        else:
            np.testing.assert_allclose(out, 0.0, atol=1e-9)
    er = np.zeros(6)
    er[2] = 20.0
    ep, _, _, _ = _epoch(_consts(min_sats=6), 6, er)
    assert (ep.n_visible, ep.n_excluded) == (6, 0)


#: Table 2's canyon about its axis (tests/test_gnss_nlos.py): 60 m blocks at |x| > 8 m; a
#: sky of satellites along the street, one due east across it (index 0, NLOS from most of the
#: street), two high ones.
CANYON = obstacle_array(
    [Box(-60.0, -8.0, -200.0, 200.0, 60.0), Box(8.0, 60.0, -200.0, 200.0, 60.0)]
)
CANYON_AZ = np.radians([90.0, 0.0, 180.0, 10.0, 190.0, 350.0, 0.0, 175.0, 270.0, 100.0])
CANYON_EL = np.radians([65.0, 20.0, 25.0, 60.0, 60.0, 55.0, 88.0, 70.0, 84.0, 83.0])


def _canyon_epoch(gc, pos, el0):
    el = CANYON_EL.copy()
    el[0] = math.radians(el0)
    kw = dict(az=CANYON_AZ, el=el, world=CANYON, pos=pos)
    return _epoch(gc._replace(nlos=True), 10, np.zeros(10), **kw)


def test_an_nlos_satellite_in_a_canyon_is_excluded_and_the_counts_follow():
    """3 m east of the street's axis, 10 m up: eight satellites, the one due east reflected
    off the west face (n_nlos 1, excess 9.3 m), which moves the fix 14 m across the street. Its
    statistic exceeds the threshold at P_fa = 1e-2: FDE excludes it, the fix error is zero,
    n_nlos is 0 and n_near_wall counts the near-wall satellites left (the reflected one was
    one of them)."""
    pos, el0 = (3.0, 0.0, 10.0), 65.0
    ep0, out0, _, _ = _canyon_epoch(_consts(p_fa=1e-2, fde=False), pos, el0)
    assert (ep0.n_visible, ep0.n_nlos) == (8, 1)
    assert ep0.raim_statistic > chi2.ppf(0.99, 4) and abs(out0[0]) > 10.0
    ep, out, _, _ = _canyon_epoch(_consts(p_fa=1e-2), pos, el0)
    assert (ep.n_visible, ep.n_nlos, ep.n_excluded) == (7, 0, 1)
    assert ep.n_near_wall == ep0.n_near_wall - 1
    np.testing.assert_allclose(out, 0.0, atol=1e-9)


def test_an_nlos_satellite_the_fix_follows_is_not_detected():
    """What FDE cannot do: 5 m east of the axis, the reflected satellite (due east, el 70) is
    the only one across the street, so the fix follows its 8.9 m excess (and more: 16 m west)
    and its residual stays small: the statistic, 15.5, passes the test at P_fa = 1e-3
    (threshold 18.47) and the biased fix is reported as without FDE."""
    pos, el0 = (5.0, 0.0, 5.0), 70.0
    ep, out, _, _ = _canyon_epoch(_consts(), pos, el0)
    ep_off, out_off, _, _ = _canyon_epoch(_consts(fde=False), pos, el0)
    assert (ep.n_nlos, ep.n_excluded) == (1, 0)
    assert 0.0 < ep.raim_statistic < chi2.ppf(1.0 - 1e-3, ep.n_visible - 4)
    assert abs(out[0]) > 15.0
    _same_epoch(ep, ep_off)
    np.testing.assert_array_equal(out, out_off)


# ---------------------------------------------------------------- no fault


@pytest.mark.parametrize(("p_fa", "model"), [(1e-2, False), (1e-2, True), (1e-3, False)])
def test_false_exclusions_on_fault_free_epochs_happen_at_the_false_alarm_rate(p_fa, model):
    """Ten satellites with independent Gaussian range errors of exactly the variances the
    receiver weights by: the first test fails, and a satellite is excluded, with probability
    P_fa per epoch. Over N epochs the count of epochs with an exclusion is binomial (N, P_fa):
    it must fall within the two-sided 99.9 % band (N P_fa = 200 or 100 expected, band about
    +-25 %; a threshold with one degree of freedom off, or the quantile at P_fa instead of 1
    - P_fa, falls far outside). Epochs without an exclusion are the fix without FDE."""
    n = 10
    cc = CN0 if model else None
    n_draws = int(round(200 / p_fa)) if p_fa > 1e-3 else 100_000
    rng = np.random.default_rng(7)
    z = rng.standard_normal((n_draws, n))
    gc = _consts(p_fa=p_fa)
    excluded = 0
    for i in range(n_draws):
        ep, _, _, _ = _epoch(gc, n, UERE * z[i], cc=cc)
        excluded += ep.n_excluded > 0
        if i < 200 and ep.n_excluded == 0:
            ep_off, _, _, _ = _epoch(_consts(p_fa=p_fa, fde=False), n, UERE * z[i], cc=cc)
            _same_epoch(ep, ep_off)
    lo, hi = binom.ppf([0.0005, 0.9995], n_draws, p_fa)
    assert lo <= excluded <= hi, (excluded, n_draws * p_fa, lo, hi)


# ---------------------------------------------------------------- parameters


def test_thresholds_are_the_chi_square_quantiles_and_reach_the_consts():
    thr = raim_thresholds(1e-3, 78)
    assert thr.shape == (75,) and thr[0] == math.inf
    np.testing.assert_allclose(thr[1:], chi2.ppf(1.0 - 1e-3, np.arange(1, 75)), rtol=1e-9)
    gc = GNSSParams(raim_fde=True, raim_false_alarm=1e-4, raim_max_exclusions=3).consts()
    assert gc.raim_fde is True and gc.raim_max_exclusions == 3
    np.testing.assert_allclose(gc.raim_chi2, raim_thresholds(1e-4, 78), rtol=0.0)
    assert GNSSParams(constellations=("gps",)).consts().raim_chi2.shape == (27,)
    off = GNSSConsts(0.1, 4, 3.0, 0.3, 0.05, 2.0, 1)  # positional, as before FDE: off
    assert off.raim_fde is False and np.all(np.isinf(off.raim_chi2))
    assert GNSSParams().raim_fde is False and GNSSParams().consts().raim_fde is False


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("raim_fde", 1),
        ("raim_fde", "true"),
        ("raim_false_alarm", 0.0),
        ("raim_false_alarm", 0.6),
        ("raim_false_alarm", float("nan")),
        ("raim_max_exclusions", 0),
        ("raim_max_exclusions", 101),
        ("raim_max_exclusions", 2.5),
    ],
)
def test_bad_parameters_raise_naming_the_field(field, value):
    with pytest.raises(ScenarioError, match=field):
        GNSSParams(**{field: value})
