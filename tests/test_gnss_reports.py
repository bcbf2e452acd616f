"""The receiver's reported accuracies in the loop (eph, epv) and the fused filters' choice of
what to take as a fix's covariance (``fusion.gnss_covariance``)."""

from __future__ import annotations

import numpy as np
import pytest

import quadnav

#: 30 s of urban-delivery with multipath off (``near_wall_distance_m = 0``): every satellite
#: has the same variance, so the weighted fix's covariance is UERE^2 (G^T G)^-1 and its
#: horizontal RMS UERE x HDOP exactly. NLOS reception off: its satellites would keep that
#: variance too but bias the fix by metres, which these tests are not about.
OPEN_STREET = {
    "physics.duration_s": 30.0,
    "gnss.near_wall_distance_m": 0.0,
    "gnss.nlos": False,
    "gnss.accuracy_scale": 2.0,
    "estimator.strategy": "fused-ekf",
}


@pytest.fixture(scope="module")
def open_street():
    """The flight of :data:`OPEN_STREET`, fusing the receiver's covariance."""
    return quadnav.simulate(quadnav.load_scenario("urban-delivery", OPEN_STREET), seed=1)


def test_reported_accuracy_is_the_covariance_times_the_scale(open_street):
    res = open_street
    uere = res.scenario.gnss.uere_m
    ok = np.isfinite(res.hdop)
    assert ok.mean() > 0.9
    np.testing.assert_allclose(res.eph[ok], 2.0 * uere * res.hdop[ok], rtol=1e-9)
    assert np.all(res.epv[ok] > 0.5 * res.eph[ok])  # VDOP exceeds HDOP / 2 under any sky
    cols = res.columns()
    np.testing.assert_array_equal(cols["eph_m"], res.eph)
    assert (
        "eph_m"
        not in quadnav.simulate(
            quadnav.load_scenario("fig7-gps", {"physics.duration_s": 5.0}), seed=1
        ).columns()
    )  # the paper's receiver reports only its configured noise


def test_fused_filters_can_take_the_reported_accuracy_alone(open_street):
    over = {**OPEN_STREET, "fusion.gnss_covariance": "accuracy"}
    res = quadnav.simulate(quadnav.load_scenario("urban-delivery", over), seed=1)
    assert res.end_reason == "completed"
    # handed accuracies twice the receiver's own sigma (accuracy_scale 2), the filter believes
    # its fixes less than the same flight fusing the receiver's covariance does
    sl = res.time > 15.0
    var_acc = np.nanmean(res.covariance_diag[sl, 0] + res.covariance_diag[sl, 1])
    base = open_street
    var_rcv = np.nanmean(base.covariance_diag[sl, 0] + base.covariance_diag[sl, 1])
    assert var_acc > 1.5 * var_rcv


def test_the_correlation_factor_follows_the_receiver_model_unless_overridden():
    """The fused filters' inflation of the multipath share: (1 + phi) / (1 - phi) with
    phi = exp(-T / tau), T the fix interval and tau the receiver model's multipath correlation
    time, or the fusion's own ``gnss_error_correlation_s``; none for the paper's receiver."""
    import math

    from quadnav.sim.loop import gnss_correlation_extra

    urban = quadnav.load_scenario("urban-delivery")
    phi = math.exp(-(1.0 / urban.gps.rate_hz) / urban.gnss.multipath_correlation_time_s)
    assert gnss_correlation_extra(urban) == pytest.approx((1 + phi) / (1 - phi) - 1)
    over = quadnav.load_scenario("urban-delivery", {"fusion.gnss_error_correlation_s": 0.0})
    assert gnss_correlation_extra(over) == 0.0
    assert gnss_correlation_extra(quadnav.load_scenario("fig9-multimode")) == 0.0


@pytest.mark.parametrize(
    "field, value",
    [("gnss.weighting", "optimal"), ("gnss.accuracy_scale", 0.0),
     ("fusion.gnss_covariance", "hdop"), ("fusion.gnss_error_correlation_s", -1.0)],
)  # fmt: skip
def test_bad_receiver_and_fusion_settings_name_the_field(field, value):
    from quadnav.validation import ScenarioError

    with pytest.raises(ScenarioError) as err:
        quadnav.load_scenario("urban-delivery", {field: value})
    assert field.split(".")[1] in str(err.value)


def test_the_paper_ukf_inflates_the_multipath_share_as_the_fused_filters_do():
    """The paper's UKF fuses every 10 Hz fix with the receiver's covariance; the multipath
    share of it is inflated for its correlation time as the fused filters' is, so that its
    position variance in the street is larger than with the share fused as white noise."""
    var = {}
    for tau in (None, 0.0):
        over = {"physics.duration_s": 30.0, "fusion.gnss_error_correlation_s": tau}
        if tau is None:
            del over["fusion.gnss_error_correlation_s"]
        res = quadnav.simulate(quadnav.load_scenario("urban-delivery", over), seed=1)
        assert res.scenario.estimator.strategy == "paper-switching"
        sl = (res.time > 10.0) & (res.mode == 0)
        var[tau] = np.nanmean(res.covariance_diag[sl, 0] + res.covariance_diag[sl, 1])
    assert var[None] > 1.2 * var[0.0]
