"""One source of truth for noise: filter figures default to the sensor model that feeds them."""

import math
import tomllib

import numpy as np
import pytest

import quadnav
from quadnav.cli.main import main
from quadnav.sim.scenarios import scenario_from_dict
from quadnav.sim.tuning import fused_sensor_noise, noise_figures, paper_ukf_sensor_noise


def _consts(sc):
    return sc.estimator.consts(paper_ukf_sensor_noise(sc))


def test_paper_ukf_gps_and_attitude_noise_come_from_the_receiver_and_gyro():
    sc = quadnav.load_scenario("fig9-multimode")
    uc = _consts(sc)
    np.testing.assert_allclose(np.diag(uc.r_pos_gps), [0.3**2, 0.3**2, 0.5**2])
    np.testing.assert_allclose(uc.r_att, np.full(3, 0.01**2))
    sc2 = sc.with_overrides({"gps.vertical_noise_m": 1.5, "gyro.attitude_noise_rad": 0.02})
    uc2 = _consts(sc2)
    assert uc2.r_pos_gps[2, 2] == pytest.approx(1.5**2)
    np.testing.assert_allclose(uc2.r_att, np.full(3, 0.02**2))


def test_fused_noise_comes_from_the_imu_part():
    for preset in ("icm42688p", "mpu6000", "adis16495"):
        sc = quadnav.load_scenario(
            "fig9-multimode", {"imu.preset": preset, "estimator.strategy": "fused-ekf"}
        )
        c = sc.imu.spec().consts()
        n = sc.fusion.noise(fused_sensor_noise(sc))
        assert n.accel_noise_density == pytest.approx(c.accel_noise_density_mps2_rthz)
        assert n.gyro_noise_density == pytest.approx(c.gyro_noise_density_radps_rthz)
        # Gauss-Markov in-run bias -> random-walk density sqrt(2 sigma^2 / T_c)
        assert n.accel_bias_random_walk == pytest.approx(
            math.sqrt(2 * c.accel_bias_std_mps2**2 / c.accel_bias_correlation_time_s)
        )
        for axis in range(3):
            assert n.initial_accel_bias_std_mps2[axis] == pytest.approx(
                math.hypot(c.accel_turn_on_std_mps2[axis], c.accel_bias_std_mps2)
            )
        # the gyro's turn-on offset is calibrated out by default: only the in-run part remains
        assert n.initial_gyro_bias_std_radps[0] == pytest.approx(c.gyro_bias_std_radps)
        P0 = sc.fusion.initial_covariance(fused_sensor_noise(sc))
        assert P0[9, 9] == pytest.approx(n.initial_accel_bias_std_mps2[0] ** 2)
    icm = fused_sensor_noise(quadnav.load_scenario("fig9-multimode", {"imu.preset": "icm42688p"}))
    mpu = fused_sensor_noise(quadnav.load_scenario("fig9-multimode", {"imu.preset": "mpu6000"}))
    assert icm.accel_noise_density < mpu.accel_noise_density


def test_inertial_accelerometer_noise_follows_the_accelerometer_that_feeds_it():
    imu = quadnav.load_scenario(
        "fig9-multimode", {"imu.preset": "icm42688p", "accelerometer.model": "strapdown"}
    )
    n = paper_ukf_sensor_noise(imu)
    assert n.accel_noise_density[0] == pytest.approx(
        imu.imu.spec().consts().accel_noise_density_mps2_rthz
    )
    strap = quadnav.load_scenario("fig9-multimode", {"accelerometer.model": "strapdown"})
    n = paper_ukf_sensor_noise(strap)
    acc = strap.accelerometer
    assert n.accel_noise_density[0] == pytest.approx(acc.noise_mps2 / math.sqrt(acc.rate_hz))
    assert n.accel_bias_std_mps2[0] == pytest.approx(acc.bias_mps2)


def test_an_override_is_used_recorded_and_flagged():
    sc = quadnav.load_scenario(
        "fig9-multimode",
        {
            "imu.preset": "icm42688p",
            "estimator.strategy": "fused-ukf",
            "fusion.accel_noise_density": 0.005,
        },
    )
    assert sc.fusion.consts(fused_sensor_noise(sc)).accel_psd == pytest.approx(0.005**2)
    figs = {f.field: f for f in noise_figures(sc)}
    f = figs["fusion.accel_noise_density"]
    assert f.overridden and f.differs and f.used == 0.005
    assert f.sensor == pytest.approx(sc.imu.spec().consts().accel_noise_density_mps2_rthz)
    assert not figs["fusion.gyro_noise_density"].overridden
    assert "MISMATCH" in f.describe()


def test_validate_reports_the_noise_and_the_oracle(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text("[estimator]\ngps_position_std_m = 0.2\n[gps.denial]\nduration_s = 5.0\n")
    assert main(["validate", str(p)]) == 0
    out = capsys.readouterr().out
    assert "estimator.gps_position_std_m = 0.2" in out and "MISMATCH" in out
    assert "estimator.attitude_std_rad = 0.01" in out and "gyro.attitude_noise_rad" in out
    assert "oracle" in out


def test_resolved_scenario_leaves_sensor_derived_fields_out_and_loads_back():
    sc = quadnav.load_scenario("fig9-multimode", {"imu.preset": "mpu6000"})
    text = sc.to_toml()
    assert "gps_position_std_m" not in text and "accel_noise_density" not in text
    assert scenario_from_dict(tomllib.loads(text)) == sc
    over = sc.with_overrides({"estimator.gps_position_std_m": 0.25})
    assert scenario_from_dict(tomllib.loads(over.to_toml())) == over


def test_summary_records_filter_and_sensor_values():
    sc = quadnav.load_scenario("fig7-gps", {"physics.duration_s": 2.0})
    res = quadnav.simulate(sc, seed=0)
    fn = res.summary()["filter_noise"]
    assert fn["estimator.gps_position_std_m"]["used"] == [0.3, 0.3, 0.5]
    assert fn["estimator.gps_position_std_m"]["differs_from_sensor"] is False


def test_accelerometer_mode_runs_on_the_source_its_noise_comes_from():
    # With the paper's (oracle) accelerometer model an IMU part feeds nothing in the paper
    # strategy: the flight must be the same, bit for bit, with or without the part, and the
    # filter's accelerometer-mode noise is the oracle's in both.
    base = {"physics.duration_s": 80.0}
    sc = quadnav.load_scenario("fig9-multimode", base)
    with_imu = quadnav.load_scenario("fig9-multimode", {**base, "imu.preset": "icm42688p"})
    assert paper_ukf_sensor_noise(with_imu) == paper_ukf_sensor_noise(sc)
    a, b = quadnav.simulate(sc, seed=2), quadnav.simulate(with_imu, seed=2)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.nees, b.nees)
