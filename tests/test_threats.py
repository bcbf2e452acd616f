"""Issue 9, item 3: GNSS threats beyond "no satellites" (``docs/threats.md``). Each threat's
signature in the receiver stage (spoofing keeps the count and moves the fix at its rate;
jamming lowers C/N0 as the jammer nears, then the count; latency, intermittent fixes, the 2-D
fix), and the fused filters' consistency tests: a detection within the documented time on the
shipped spoofing scenario, and a false-alarm rate on clean flights as the test was designed."""

from __future__ import annotations

import math

import numpy as np
import pytest

import quadnav
from quadnav import ScenarioError
from quadnav.noise import stream_key
from quadnav.sensors import gnss
from quadnav.sim import stages
from quadnav.sim.faults import gnss_drop_epochs
from quadnav.sim.loop import make_buffers, prepare
from quadnav.sim.scenarios import load_scenario
from quadnav.sim.threats import NO_THREAT

#: The fused EKF on the paper's airframe (a fused filter needs an IMU part).
FUSED_EKF = {"estimator.strategy": "fused-ekf", "imu.preset": "icm42688p"}
NO_DENIAL = {"gps.denial.duration_s": 0.0}
GEOMETRY = {"gps.model": "geometry", "physics.duration_s": 60.0, **NO_DENIAL}
#: docs/threats.md: the fused EKF flags the shipped spoofer within this time of its start.
SPOOF_DETECTION_S = 5.0


class Receiver:
    """The loop's own GNSS stage on a prepared run, the truth set by hand."""

    def __init__(self, name: str, overrides: dict):
        self.sc = load_scenario(name, overrides)
        self.pr = prepare(self.sc, 0)
        st = stages.make_states(self.pr.rc, self.pr.inputs, make_buffers(2))
        self.veh, self.sen = st.vehicle, st.sensors
        self.div = self.pr.rc.gps_div

    def epoch(self, e: int, pos=(0.0, 0.0, 10.0), vel=(0.0, 0.0, 0.0)) -> dict:
        self.veh[0]["x"][0:3] = pos
        self.veh[0]["x"][6:9] = vel
        k = e * self.div
        rc = self.pr.rc
        stages.sense_gnss(
            k, k * rc.dt, rc, self.pr.gc, self.pr.inputs, self.veh[0], self.sen[0],
            rc.gnss_geometry, self.pr.tc, NO_THREAT,
        )  # fmt: skip
        s = self.sen[0]
        return {
            "pos": s["gps_pos"].copy(),
            "vel": s["gps_vel"].copy(),
            "cov": s["gps_cov"].copy(),
            "sats": int(s["sats"]),
            "fix": bool(s["gps_fix"]),
            "fix_type": int(s["fix_type"]),
            "cn0": float(s["cn0"]),
            "hdop": float(s["hdop"]),
        }


def test_threat_fields_are_validated_with_the_field_named():
    bad = {
        "faults.gnss_jamming.eirp_dbw": 100.0,
        "faults.gnss_spoofing.direction": [0.0, 0.0, 0.0],
        "faults.gnss_intermittent.on_fraction": 1.5,
        "faults.gnss_2d.vertical_std_m": -1.0,
        "fusion.gnss_consistency": "ignore",
        "fusion.consistency_window": 0,
    }
    for field, value in bad.items():
        with pytest.raises(ScenarioError, match=field.rsplit(".", 1)[1]):
            load_scenario("fig9-multimode", {field: value})
    # 0.25 s is not a whole number of 10 Hz epochs
    with pytest.raises(ScenarioError, match=r"faults\.gnss_latency\.latency_s"):
        load_scenario(
            "fig9-multimode",
            {"faults.gnss_latency.start_s": 10.0, "faults.gnss_latency.latency_s": 0.25},
        )


@pytest.mark.parametrize("model", ["simple", "geometry"])
def test_spoofing_keeps_the_count_and_drags_the_fix_at_its_rate(model):
    spoof = {
        "gps.model": model,
        "faults.gnss_spoofing.start_s": 10.0,
        "faults.gnss_spoofing.rate_mps": 0.5,
        "faults.gnss_spoofing.direction": [0.0, 2.0, 0.0],  # normalised on use
    }
    clean = Receiver("fig9-multimode", {"gps.model": model})
    spoofed = Receiver("fig9-multimode", spoof)
    ramp = Receiver("fig9-multimode", {**spoof, "faults.gnss_spoofing.accel_mps2": 0.05})
    for e in (50, 100, 150, 250):  # t = 5, 10, 15, 25 s (10 Hz)
        a, b, r = clean.epoch(e), spoofed.epoch(e), ramp.epoch(e)
        tau = max(e / 10.0 - 10.0, 0.0)
        assert b["sats"] == a["sats"] and b["fix"]
        assert b["hdop"] == a["hdop"] or model == "simple"  # NaN: the simple model has none
        np.testing.assert_allclose(b["pos"] - a["pos"], [0.0, 0.5 * tau, 0.0], atol=1e-9)
        np.testing.assert_allclose(b["vel"] - a["vel"], [0.0, 0.5 if e >= 100 else 0.0, 0.0])
        # built up at 0.05 m/s^2: full rate after 10 s, offset a tau^2 / 2 until then
        off = 0.025 * tau**2 if tau < 10.0 else 0.5 * (tau - 5.0)
        np.testing.assert_allclose(r["pos"] - a["pos"], [0.0, off, 0.0], atol=1e-9)


def test_jamming_lowers_cn0_with_distance_and_then_the_count():
    jam = {
        **GEOMETRY,
        "faults.gnss_jamming.start_s": 1.0,
        "faults.gnss_jamming.eirp_dbw": -58.0,
        "faults.gnss_jamming.position_m": [20.0, 0.0, 0.0],
    }
    clean = Receiver("fig9-multimode", GEOMETRY)
    rx = Receiver("fig9-multimode", jam)
    nominal = rx.epoch(5)  # t = 0.5 s: before the jammer, the C/N0 model's nominal level
    ref = clean.epoch(5)
    assert nominal["sats"] == ref["sats"] and nominal["cn0"] > 40.0
    # the jammer at x = 20 m: distances 1980, 180, 60, 30, 15, 5, 1 m
    xs = (2000.0, 200.0, 80.0, 50.0, 35.0, 25.0, 21.0)
    out = [rx.epoch(20, pos=(x, 0.0, 0.0)) for x in xs]
    cn0 = [o["cn0"] for o in out if o["sats"] > 0]
    sats = [o["sats"] for o in out]
    assert all(np.diff(cn0) < 0) and all(np.diff(sats) <= 0)
    # far away: every satellite still tracked, but at a lower C/N0 and with a larger error
    far = out[1]
    assert far["sats"] == clean.epoch(20, pos=(200.0, 0.0, 0.0))["sats"] > 4
    assert far["cn0"] < nominal["cn0"] - 0.5
    assert np.trace(far["cov"]) > np.trace(nominal["cov"])
    # close: the count falls, then the fix is lost
    assert any(o["fix"] and o["sats"] < far["sats"] for o in out)
    assert not out[-1]["fix"] and out[-1]["sats"] < 4


def test_jamming_closed_forms():
    # J = N0 Q R_c doubles the noise density: 3.01 dB of C/N0 lost
    j = gnss.NOISE_DENSITY_DBW_HZ + 10.0 * math.log10(1.5 * gnss.CA_CHIP_RATE_HZ)
    assert gnss.jamming_loss_db(j, 1.5) == pytest.approx(10.0 * math.log10(2.0))
    # Friis: twice the distance, a quarter of the power
    p1 = gnss.jammer_power_dbw(-40.0, 0.0, 100.0)
    assert p1 - gnss.jammer_power_dbw(-40.0, 0.0, 200.0) == pytest.approx(20 * math.log10(2))
    assert p1 == pytest.approx(-40.0 - 20 * math.log10(4 * math.pi * 100 / 0.19029), abs=1e-3)
    # DLL jitter: at high C/N0 it scales as (c/n0)^-1/2; lower C/N0 costs more
    s40, s50 = gnss.dll_sigma_m(40.0, 1.0, 0.5), gnss.dll_sigma_m(50.0, 1.0, 0.5)
    assert s40 / s50 == pytest.approx(math.sqrt(10.0), rel=0.01)
    assert gnss.dll_sigma_m(25.0, 1.0, 0.5) / gnss.dll_sigma_m(35.0, 1.0, 0.5) > math.sqrt(10)


@pytest.mark.slow  # about 10 s of flights: a clean and a late receiver compared
def test_latency_reports_the_solution_of_latency_s_before():
    lat = {"faults.gnss_latency.start_s": 5.0, "faults.gnss_latency.latency_s": 0.5}
    clean = Receiver("fig9-multimode", {})
    late = Receiver("fig9-multimode", lat)

    def truth(e):
        return (0.2 * e, 0.0, 10.0), (2.0, 0.0, 0.0)  # 2 m/s east

    a = [clean.epoch(e, *truth(e)) for e in range(80)]
    b = [late.epoch(e, *truth(e)) for e in range(80)]
    for e in range(80):
        src = e - 5 if e >= 50 else e  # 5 epochs of 0.1 s from t = 5 s
        np.testing.assert_array_equal(b[e]["pos"], a[src]["pos"])
        np.testing.assert_array_equal(b[e]["vel"], a[src]["vel"])
        assert b[e]["sats"] == a[e]["sats"]
    assert b[60]["pos"][0] - a[60]["pos"][0] == pytest.approx(-1.0, abs=2.0)


def test_intermittent_fixes_follow_the_duty_and_the_drop_probability():
    over = {
        "physics.duration_s": 200.0,
        "faults.gnss_intermittent.start_s": 10.0,
        "faults.gnss_intermittent.duration_s": 100.0,
        "faults.gnss_intermittent.period_s": 2.0,
        "faults.gnss_intermittent.on_fraction": 0.3,
    }
    sc = load_scenario("fig9-multimode", over)
    drop = gnss_drop_epochs(sc, 2001, 0.1, stream_key(1, 0))
    t = np.arange(2001) * 0.1
    inside = (t >= 10.0) & (t < 110.0)
    assert not drop[~inside].any()
    phase = np.round((t[inside] - 10.0) % 2.0, 6)
    np.testing.assert_array_equal(drop[inside], phase >= 0.6)  # on 0.6 s of every 2 s
    sc = load_scenario(
        "fig9-multimode", {**over, "faults.gnss_intermittent.drop_probability": 0.25}
    )
    drop = gnss_drop_epochs(sc, 2001, 0.1, stream_key(2, 0))
    on = inside.copy()
    on[inside] = phase < 0.6
    p = drop[on].mean()  # 300 epochs: binomial sd 0.025
    assert abs(p - 0.25) < 0.1
    # in the loop's stage: a dropped epoch has no fix and keeps its satellite count
    rx = Receiver("fig9-multimode", over)
    clean = Receiver("fig9-multimode", {})
    e = 110  # t = 11 s, phase 1 s: off
    assert not rx.epoch(e)["fix"] and rx.epoch(e)["sats"] == clean.epoch(e)["sats"]
    assert rx.epoch(101)["fix"]


def test_2d_fix_flag_holds_the_altitude():
    rx = Receiver(
        "fig9-multimode", {"faults.gnss_2d.start_s": 5.0, "faults.gnss_2d.duration_s": 5.0}
    )
    before = rx.epoch(40, pos=(0.0, 0.0, 10.0))
    assert before["fix_type"] == 3
    during = rx.epoch(60, pos=(1.0, 0.0, 14.0), vel=(0.0, 0.0, 1.0))
    assert during["fix_type"] == 2 and during["fix"]
    assert during["pos"][2] == before["pos"][2] and during["vel"][2] == 0.0
    assert during["cov"][2, 2] == pytest.approx(100.0**2)
    assert abs(during["pos"][0] - 1.0) < 3.0  # horizontal still solved
    assert rx.epoch(110, pos=(0.0, 0.0, 14.0))["fix_type"] == 3


def _fly(name, overrides, seed=0):
    res = quadnav.simulate(load_scenario(name, overrides), seed=seed)
    return res, res.metrics()


def test_fused_ekf_detects_the_shipped_spoofer_and_the_paper_does_not():
    short = {"physics.duration_s": 60.0}
    res, m = _fly("threat-spoofing", {**short, "estimator.strategy": "fused-ekf"})
    assert res.completed or res.end_reason in ("crash", "collision")
    delay = m["threat_detection_delay_s"]
    assert 0.0 <= delay <= SPOOF_DETECTION_S
    first = res.events_of("gnss_inconsistent")[0]
    assert first.value > 1.0  # the test ratio
    # the satellite-count selector sees nothing: it never leaves GPS mode
    res_p, m_p = _fly("threat-spoofing", short)
    assert m_p["mode_switches"] == 0 and math.isnan(m_p["threat_detection_delay_s"])
    assert m_p["max_estimation_error_m"] > 5.0


def test_no_false_detection_on_clean_flights_and_the_design_false_alarm_rate():
    clean = {**FUSED_EKF, **NO_DENIAL, "physics.duration_s": 60.0}
    n_alarm = 0
    for seed in range(3):
        res, m = _fly("fig9-multimode", clean, seed)
        assert m["gnss_inconsistent_detections"] == 0, seed
        assert 0.6 < m["nis_per_dof_gps"] < 1.4
    # at a false-alarm probability of 2 % and a window of one fix, about 2 % of the fixes
    # start an alarm (onsets: an alarm lasting two fixes counts once)
    loose = {**clean, "fusion.consistency_false_alarm": 0.02, "fusion.consistency_window": 1}
    n_fix = 0
    for seed in range(3):
        res, m = _fly("fig9-multimode", loose, seed)
        n_alarm += m["gnss_inconsistent_detections"]
        n_fix += int(res.time[-1] * 10)
    expected = 0.02 * 0.98 * n_fix
    assert 0.5 * expected < n_alarm < 1.6 * expected
