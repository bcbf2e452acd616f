"""Issue 4's models inside the closed loop: GNSS geometry, IMU parts, motor lag, failsafe."""

import numpy as np
import pytest

import quadnav
from quadnav.navigation.modes import MODE_ACCEL, MODE_FAILSAFE, MODE_GPS
from quadnav.sensors.gnss import CN0Consts, gnss_epoch, gnss_epoch_cn0, gnss_noise
from quadnav.sim.loop import prepare

#: Flies many runs or starts Dask: outside the quick subset (-m 'not slow').
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def urban():
    # the direct lines of sight only: NLOS reception (tests/test_gnss_nlos.py) keeps satellites
    # under the skybridge and biases the fixes, which these tests are not about
    sc = quadnav.load_scenario("urban-delivery", {"gnss.nlos": False})
    return sc, {
        s: quadnav.simulate(sc.with_overrides({"estimator.strategy": s}), seed=1)
        for s in ("paper-switching", "fused-ukf")
    }


def _run_gnss_noise(sc, pr):
    """The run's GNSS errors of every epoch, drawn at once from the key the loop draws them
    from (the same numbers: tests/test_noise_in_loop.py)."""
    rate = 1.0 / (pr.rc.gps_div * pr.rc.dt)
    n = pr.rc.n_ticks // pr.rc.gps_div + 1
    return gnss_noise(sc.gnss, n, pr.inputs.sky_az.shape[1], rate, pr.inputs.gnss_noise.key)


def test_satellite_count_is_what_the_geometry_says(urban):
    sc, runs = urban
    res = runs["fused-ukf"]
    pr = prepare(sc, 1)
    inp, noise = pr.inputs, _run_gnss_noise(sc, pr)
    gc = sc.gnss.consts()
    err = np.zeros(6)
    per_epoch = round(sc.log.rate_hz / sc.gps.rate_hz)
    rows = np.arange(0, res.time.size, per_epoch)
    for i in rows:
        e = i // per_epoch
        ep = gnss_epoch(
            res.state[i, :3],
            res.state[i, 6:9],
            inp.sky_az[e],
            inp.sky_el[e],
            inp.obstacles,
            gc,
            noise.range_m[e],
            noise.range_rate_mps[e],
            noise.multipath_m[e],
            err,
            np.empty((4, 4)),
            np.empty((3, 3, 3)),
        )
        assert res.satellites[i] == ep.n_visible
    x = res.state[rows, 0]
    sats = res.satellites[rows]
    out_leg = res.time[rows] < 95.0
    # Open sky before the street and past the bridge; under the skybridge fewer than 4 in
    # nearly every epoch (a reflection or two can still reach the receiver at its edges).
    assert sats[out_leg & (x < 10)].min() >= 12
    assert sats[out_leg & (x > 140)].min() >= 20
    under = out_leg & (x > 58) & (x < 62)
    assert under.any() and sats[under].max() <= 4 and np.mean(sats[under] < 4) >= 0.9
    canyon = out_leg & (x > 35) & (x < 45)
    assert 4 <= sats[canyon].min() and sats[canyon].max() < 12
    # Counts recover by themselves: below 4 and back, more than once over the flight.
    no_fix = res.satellites < 4
    assert np.count_nonzero(np.diff(no_fix.astype(int)) == -1) >= 2
    assert np.nanmax(res.hdop[rows][canyon]) > 2 * np.nanmax(res.hdop[rows][out_leg & (x < 10)])


def test_fused_ukf_deviates_no_more_than_paper_switching(urban):
    _, runs = urban
    fused = runs["fused-ukf"].metrics()
    paper = runs["paper-switching"].metrics()
    assert fused["end_reason"] == "completed"
    assert fused["max_path_deviation_m"] <= paper["max_path_deviation_m"]
    # Seed 1: the paper's UKF follows the canyon's poor fixes and does not finish the route
    # (a wall or a loss of control, depending on the tuning); the fused filter does.
    assert runs["paper-switching"].end_reason in ("collision", "loss_of_control")


def test_collision_ends_the_run_inside_the_obstacle():
    # A wall across the path of fig7-gps (first leg along +x at 10 m altitude): the vehicle
    # flies into it, and the run ends with the event at a state inside the box.
    sc = quadnav.load_scenario(
        "fig7-gps", {"world.buildings": [[10.0, 11.0, -5.0, 5.0, 30.0]], "physics.duration_s": 80.0}
    )
    res = quadnav.simulate(sc, seed=0)
    hit = res.events[-1]
    assert res.end_reason == "collision" and hit.kind == "collision"
    obs = res.scenario.world.obstacles()[int(hit.value)]
    p = res.state[-1, :3]
    assert obs[0] <= p[0] <= obs[1] and obs[2] <= p[1] <= obs[3] and obs[4] <= p[2] <= obs[5]


def test_urban_run_is_reproducible_bit_for_bit(urban):
    sc, runs = urban
    again = quadnav.simulate(sc.with_overrides({"estimator.strategy": "fused-ukf"}), seed=1)
    np.testing.assert_array_equal(again.state, runs["fused-ukf"].state)
    np.testing.assert_array_equal(again.hdop, runs["fused-ukf"].hdop)


OUTAGE = {
    "physics.duration_s": 60.0,
    "gps.denial.start_s": 30.0,
    "gps.denial.duration_s": 20.0,
    "accelerometer.model": "strapdown",
}


def test_better_imu_drifts_less_and_the_fused_filter_estimates_the_bias():
    # A 20 s outage. The paper's switching integrates the part's specific force open loop, so
    # its error orders with the accelerometer's errors (measured on seeds 1-3 with its AHRS:
    # MPU-6000 11-337 m, ICM-42688-P 12-84 m, ADIS16495 2-7 m; with the oracle attitude
    # 22-340, 35-101, 4-8 m: the AHRS's tilt takes out part of the turn-on bias). The fused
    # filter has estimated the bias before the outage and stays within metres with every part
    # (2-7 m).
    errs = {}
    for strategy in ("paper-switching", "fused-ukf"):
        for part in ("mpu6000", "icm42688p", "adis16495"):
            sc = quadnav.load_scenario(
                "fig9-multimode",
                {
                    **OUTAGE,
                    "imu.preset": part,
                    "estimator.strategy": strategy,
                    "fusion.dead_reckoning_timeout_s": 30.0,
                    "fusion.position_reset_timeout_s": 40.0,
                },
            )
            errs[strategy, part] = np.mean(
                [
                    quadnav.simulate(sc, seed=s).metrics()["position_error_end_of_outage_m"]
                    for s in (1, 2, 3)
                ]
            )
    paper = [errs["paper-switching", p] for p in ("adis16495", "icm42688p", "mpu6000")]
    # (means over seeds 1-3 with the counter-based streams: 5.3 m with the ADIS16495 and
    # 98.9 m with the MPU-6000, an order of magnitude apart as the datasheets' biases are)
    assert paper[0] < paper[1] < paper[2]
    assert paper[0] < 10.0 and paper[2] > 10.0 * paper[0]
    for part in ("mpu6000", "icm42688p", "adis16495"):
        assert errs["fused-ukf", part] < 10.0
        assert errs["fused-ukf", part] < errs["paper-switching", part]


def test_fused_filter_times_out_holds_and_descends_then_recovers():
    sc = quadnav.load_scenario(
        "fig9-multimode", {**OUTAGE, "imu.preset": "icm42688p", "estimator.strategy": "fused-ukf"}
    )
    res = quadnav.simulate(sc, seed=2)
    invalid = res.events_of("position_invalid")
    valid = res.events_of("position_valid")
    assert len(invalid) == 1 and len(valid) == 1
    # Last fix at 29.9 s; invalid once 5 s have passed without one (filter ticks of 10 ms).
    assert invalid[0].time_s == pytest.approx(29.9 + 5.0, abs=0.02)
    assert valid[0].time_s == pytest.approx(50.0, abs=0.02)
    t = res.time
    fs = (t > invalid[0].time_s + 0.05) & (t < 50.0)
    assert np.all(res.mode[fs] == MODE_FAILSAFE)
    assert np.all(res.mode[(t > 30.05) & (t < invalid[0].time_s - 0.05)] == MODE_ACCEL)
    assert res.mode[-1] == MODE_GPS
    # The reference holds x, y and descends at 0.5 m/s while the position is invalid.
    ref = res.reference[fs]
    np.testing.assert_allclose(ref[:, :2], np.broadcast_to(ref[0, :2], ref[:, :2].shape))
    dz = np.diff(ref[:, 2]) / np.diff(t[fs])
    np.testing.assert_allclose(dz, -0.5, atol=1e-6)
    assert res.completed


def test_motor_lag_smooths_the_delivered_speeds():
    base = quadnav.load_scenario("fig7-gps", {"physics.duration_s": 40.0})
    fast = quadnav.simulate(base, seed=0)
    slow = quadnav.simulate(base.with_overrides({"motors.time_constant_s": 0.05}), seed=0)
    # After the first second (the lagged motors spin up from rest at t = 0).
    jump = [np.abs(np.diff(r.motor_speeds[r.time > 1.0], axis=0)).max() for r in (fast, slow)]
    assert jump[1] < 0.5 * jump[0]
    assert slow.completed and slow.metrics()["max_horizontal_tracking_error_m"] < 1.5


def test_fused_strategy_needs_an_imu():
    with pytest.raises(quadnav.ScenarioError, match=r"^estimator\.strategy: 'fused-ukf' is dri"):
        quadnav.load_scenario("fig9-multimode", {"estimator.strategy": "fused-ukf"})


def test_urban_receiver_with_reflections_mask_and_fde_is_what_the_loop_flies():
    """urban-delivery's receiver as shipped (NLOS reception, 2 dB C/N0 scatter, a 6 dB C/N0
    mask, RAIM FDE): the loop's satellite count and mean C/N0 at every epoch are the receiver
    model's, replayed on the flown truth with the C/N0 model that NLOS reception runs without a
    jammer and the run's scatter; over the street reflections are both used and masked, and
    FDE acts."""
    sc = quadnav.load_scenario("urban-delivery", {"physics.duration_s": 70.0})
    assert sc.gnss.nlos and sc.gnss.raim_fde and sc.gnss.cn0_mask_db == 6.0
    assert sc.gnss.cn0_sigma_db == 2.0
    res = quadnav.simulate(sc, seed=1)
    pr = prepare(sc, 1)
    inp, noise = pr.inputs, _run_gnss_noise(sc, pr)
    gc = sc.gnss.consts()
    fl = inp.faults
    per_epoch = round(sc.log.rate_hz / sc.gps.rate_hz)
    used = masked = excluded = 0
    for i in range(0, res.time.size, per_epoch):
        e = i // per_epoch
        cc = CN0Consts(0.0, fl.cn0_horizon_dbhz, fl.cn0_zenith_dbhz, fl.cn0_threshold_dbhz,
                       fl.dll_spacing_chips, noise.cn0_db[e])  # fmt: skip
        ep = gnss_epoch_cn0(
            res.state[i, :3], res.state[i, 6:9], inp.sky_az[e], inp.sky_el[e], inp.obstacles,
            gc, noise.range_m[e], noise.range_rate_mps[e], noise.multipath_m[e], np.zeros(6),
            np.empty((4, 4)), np.empty((3, 3, 3)), cc,
        )  # fmt: skip
        assert res.satellites[i] == ep.n_visible
        np.testing.assert_equal(res.cn0_dbhz[i], ep.cn0_mean_dbhz)  # NaN with none used
        used += ep.n_nlos
        masked += ep.n_masked
        excluded += ep.n_excluded
    assert used > 0 and masked > used and excluded > 0, (used, masked, excluded)
