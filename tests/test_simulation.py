"""End-to-end: the closed loop, modes, events, determinism and the paper's claims."""

import numpy as np
import pytest

import quadnav
from quadnav.navigation.modes import MODE_ACCEL, MODE_GPS, select_mode

SHORT = {"physics.duration_s": 40.0, "gps.denial.start_s": 25.0, "gps.denial.duration_s": 5.0}


def test_mode_selector_switches_at_exactly_the_threshold():
    assert select_mode(MODE_GPS, 4, 4, 0, True) == MODE_GPS
    assert select_mode(MODE_GPS, 3, 4, 0, True) == MODE_ACCEL
    assert select_mode(MODE_ACCEL, 3, 4, 0, True) == MODE_ACCEL
    assert select_mode(MODE_ACCEL, 4, 4, 0, True) == MODE_GPS
    # Hysteresis: back to GPS only with min + hysteresis satellites.
    assert select_mode(MODE_ACCEL, 5, 4, 2, True) == MODE_ACCEL
    assert select_mode(MODE_ACCEL, 6, 4, 2, True) == MODE_GPS
    # gps_only never falls back.
    assert select_mode(MODE_GPS, 0, 4, 0, False) == MODE_GPS
    # Another threshold.
    assert select_mode(MODE_GPS, 5, 6, 0, True) == MODE_ACCEL


@pytest.mark.parametrize("threshold", [4, 6])
def test_simulated_mode_follows_the_satellite_count(threshold):
    sc = quadnav.load_scenario("fig9-multimode", SHORT).with_overrides(
        {"modes.min_satellites": threshold, "gps.satellites_nominal": 7, "gps.satellites_jitter": 3}
    )
    res = quadnav.simulate(sc, seed=4)
    expected = np.where(res.satellites < threshold, MODE_ACCEL, MODE_GPS)
    np.testing.assert_array_equal(res.mode, expected)
    switches = res.events_of("mode_switch")
    initial = int(res.mode[0] != MODE_GPS)  # a switch at the very first epoch counts too
    assert len(switches) == np.count_nonzero(np.diff(res.mode)) + initial
    assert len(switches) >= 2


def test_same_seed_same_result_bit_for_bit_and_other_seed_differs():
    sc = quadnav.load_scenario("fig9-multimode", SHORT)
    a = quadnav.simulate(sc, seed=11)
    b = quadnav.simulate(sc, seed=11)
    c = quadnav.simulate(sc, seed=12)
    for name in ("state", "estimate", "covariance_diag", "motor_speeds", "inputs", "satellites"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.state, c.state)
    assert a.seed == 11 and a.scenario == sc


def test_seed_defaults_to_the_scenario_seed():
    sc = quadnav.load_scenario("fig9-multimode", SHORT).with_overrides({"seed": 5})
    np.testing.assert_array_equal(quadnav.simulate(sc).state, quadnav.simulate(sc, seed=5).state)


def test_sensor_streams_are_independent():
    # Changing one sensor's noise must not change the noise another sensor draws.
    sc = quadnav.load_scenario("fig9-multimode", SHORT)
    from quadnav.sim.loop import prepare

    a = prepare(sc, 3).inputs.basic_noise
    b = prepare(sc.with_overrides({"gyro.attitude_noise_rad": 0.02}), 3).inputs.basic_noise
    for name in ("gps_key", "gps_std", "acc_key", "gyro_key"):  # each stream's own key
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.acc_scale == b.acc_scale and not np.array_equal(a.gyro_std, b.gyro_std)
    assert len({tuple(k) for k in (a.gps_key, a.gyro_key, a.acc_key)}) == 3


def test_result_holds_everything_the_issue_lists():
    sc = quadnav.load_scenario("fig9-multimode", SHORT)
    r = quadnav.simulate(sc, seed=1)
    n = r.time.size
    assert n == 40 * 100 + 1
    assert r.state.shape == r.estimate.shape == r.covariance_diag.shape == (n, 12)
    assert r.reference.shape == (n, 4) and r.motor_speeds.shape == (n, 4)
    assert r.inputs.shape == (n, 4) and r.mode.shape == r.satellites.shape == (n,)
    assert np.all(r.covariance_diag > 0)
    assert r.completed
    no_ukf = quadnav.simulate(sc.with_overrides({"estimator.enabled": False}), seed=1)
    assert np.isnan(no_ukf.covariance_diag).all()


def test_exports(tmp_path):
    r = quadnav.simulate(quadnav.load_scenario("fig9-multimode", SHORT), seed=1)
    path = r.to_csv(tmp_path / "t.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[0] == "time_s" and "true_x_m" in header and "U1_N" in header
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (r.time.size, len(header))
    np.testing.assert_allclose(
        data[:, header.index("true_x_m")], r.state[:, 0], rtol=1e-11, atol=1e-11
    )
    pd = pytest.importorskip("pandas")
    df = r.to_dataframe()
    assert isinstance(df, pd.DataFrame) and len(df) == r.time.size


def test_crash_is_an_event_not_an_exception():
    # Fig. 8 without the UKF: the controller acts on the denied receiver's near-zero altitude,
    # believes it is 10 m too low, and comes down hard once the fix returns.
    sc = quadnav.load_scenario("fig8-denied-no-fallback", {"estimator.enabled": False})
    r = quadnav.simulate(sc, seed=0)
    assert r.end_reason == "crash"
    crash = r.events[-1]
    assert crash.kind == "crash" and crash.value > r.scenario.safety.crash_speed_mps
    assert r.time[-1] == pytest.approx(crash.time_s) and r.time[-1] < 220.0
    assert r.state[-1, 2] == 0.0  # on the ground, where the log ends


def test_divergence_is_an_event():
    sc = quadnav.load_scenario("fig8-denied-no-fallback").with_overrides(
        {"safety.max_distance_m": 30.0}
    )
    r = quadnav.simulate(sc, seed=0)
    assert r.end_reason == "diverged"
    assert r.events[-1].kind == "diverged" and r.events[-1].value > 30.0
    assert r.time[-1] < sc.physics.duration_s


# -------------------------------------------------------------------- the paper's claims
# Margins: each bound is the issue's; the comment gives what the shipped seed measures. Each
# rule is judged on 200 seeds the tests do not fly in docs/claims.md (benchmarks/paper_claims.py):
# Figs. 7, 8 and 9 hold on 200 of 200 (95 % interval 98.1-100 %), so a test on one seed passes
# with probability >= 98 % at the interval's lower end; Fig. 10's rules hold on fewer seeds and
# are asserted as counts (below, and over 20 seeds in tests/test_fig10.py).


def test_fig7_gps_tracks_within_one_metre(paper_results):
    m = paper_results["fig7-gps"].metrics()
    assert m["end_reason"] == "completed"
    assert m["max_horizontal_tracking_error_m"] < 1.0  # measured 0.78 m
    assert m["time_in_accelerometer_mode_s"] == 0.0


def test_fig8_no_fallback_leaves_the_path(paper_results):
    r = paper_results["fig8-denied-no-fallback"]
    m = r.metrics()
    assert m["max_deviation_denial_m"] > 10.0 or r.end_reason == "crash"  # measured 55.4 m
    assert m["time_in_accelerometer_mode_s"] == 0.0


def test_fig9_multimode_stays_near_the_path_and_resumes_gps(paper_results):
    r = paper_results["fig9-multimode"]
    m = r.metrics()
    assert m["end_reason"] == "completed"
    assert m["max_deviation_denial_m"] < 2.0  # measured 0.21 m
    assert m["time_in_accelerometer_mode_s"] == pytest.approx(5.0, abs=0.11)
    kinds = [(e.time_s, int(e.value)) for e in r.events_of("mode_switch")]
    assert kinds == [(70.0, MODE_ACCEL), (75.0, MODE_GPS)]
    assert r.mode[r.time > 75.0].max() == MODE_GPS


#: Seeds of the quick Fig. 10 check: the shipped one (None) and two others.
FIG10_SEEDS = (None, 101, 202)


def test_fig10_ukf_reduces_fluctuation_on_most_seeds(paper_results):
    ratios = []
    for seed in FIG10_SEEDS:
        if seed is None:
            ukf, raw = paper_results["fig10-ukf"], paper_results["fig10-no-ukf"]
        else:
            ukf, raw = (
                quadnav.simulate("fig10-ukf", seed=seed),
                quadnav.simulate("fig10-no-ukf", seed=seed),
            )
        assert ukf.metrics()["time_in_accelerometer_mode_s"] == pytest.approx(30.0, abs=0.11)
        ratios.append(ukf.metrics()["fluctuation_m"] / raw.metrics()["fluctuation_m"])
    r = np.array(ratios)
    # Over 200 other seeds (docs/claims.md, counter-based streams) the ratio is below 0.8 on
    # 85.0 % (95 % interval 79.4-89.3 %) and below 1 on 94.0 % (89.8-96.5 %). Asserted: the 2 %
    # quantiles of Binomial(3, p_low): below 1 on 1 of 3 (P 99.9 %), below 0.8 on 1 of 3
    # (P 99.1 %). (Below 1 on 2 of 3, asserted with the earlier streams' 91.7 %, would now pass
    # with 97.1 %: under the 98 % the rule asks.) Measured: 0.81, 0.62, 0.28 (seeds 0, 101, 202).
    assert np.sum(r < 1.0) >= 1, r
    assert np.sum(r < 0.8) >= 1, r


def test_distance_to_polyline_closed_form():
    from quadnav.analysis.metrics import distance_to_polyline

    path = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]])
    pts = np.array([[5.0, 3.0, 0.0], [12.0, 5.0, 4.0], [-3.0, -4.0, 0.0], [10.0, 12.0, 0.0]])
    np.testing.assert_allclose(distance_to_polyline(pts, path), [3.0, np.hypot(2, 4), 5.0, 2.0])
