"""IMU error models: Allan deviation against the datasheet figures, turn-on statistics, seeding."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadnav.noise import stream_key
from quadnav.sensors.imu import (
    DEG,
    G0,
    GM_ALLAN_PEAK_FACTOR,
    GM_ALLAN_PEAK_TAU_FACTOR,
    PRESETS,
    AccelSpec,
    GyroSpec,
    IMUSpec,
    adis16495,
    allan_deviation,
    gauss_markov_allan_deviation,
    icm42688p,
    imu_error_rows,
    imu_errors,
    imu_sample,
    mpu6000,
)
from quadnav.validation import ScenarioError


def _only(spec: IMUSpec, white: bool, bias: bool, turn_on: bool) -> IMUSpec:
    """The spec with some error terms switched off."""
    a, g = spec.accel, spec.gyro
    a = dataclasses.replace(
        a,
        noise_density_ug_rthz=a.noise_density_ug_rthz if white else 0.0,
        bias_instability_ug=a.bias_instability_ug if bias else 0.0,
        turn_on_bias_mg=a.turn_on_bias_mg if turn_on else (0.0, 0.0, 0.0),
    )
    g = dataclasses.replace(
        g,
        noise_density_mdps_rthz=g.noise_density_mdps_rthz if white else 0.0,
        bias_instability_dph=g.bias_instability_dph if bias else 0.0,
        turn_on_bias_dps=g.turn_on_bias_dps if turn_on else (0.0, 0.0, 0.0),
    )
    return dataclasses.replace(spec, accel=a, gyro=g)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_validate(name):
    spec = PRESETS[name]()
    assert spec.rate_hz == 1000.0
    c = spec.consts()
    for v in c:
        assert np.all(np.isfinite(v)) and np.all(np.asarray(v) >= 0)
    # the white noise per sample is N sqrt(rate)
    assert math.isclose(c.accel_white_std_mps2, c.accel_noise_density_mps2_rthz * math.sqrt(1000))


def test_preset_figures_carried_over():
    icm, mpu, adis = icm42688p(), mpu6000(), adis16495()
    assert icm.accel.noise_density_ug_rthz == 70.0 and icm.gyro.noise_density_mdps_rthz == 2.8
    assert mpu.accel.noise_density_ug_rthz == 400.0 and mpu.gyro.noise_density_mdps_rthz == 5.0
    assert mpu.accel.turn_on_bias_mg == (50.0, 50.0, 80.0)
    assert mpu.gyro.turn_on_bias_dps == (20.0, 20.0, 20.0)
    assert adis.gyro.bias_instability_dph == 0.8 and adis.accel.bias_instability_ug == 3.2
    assert math.isclose(adis.gyro.noise_density_mdps_rthz * 0.06, 0.09)  # ARW 0.09 deg/sqrt(h)


def test_invalid_specs_name_the_field():
    with pytest.raises(ScenarioError, match="noise_density_ug_rthz"):
        AccelSpec(-1.0, 10.0, 100.0, (1.0, 1.0, 1.0))
    with pytest.raises(ScenarioError, match="turn_on_bias_dps"):
        GyroSpec(3.0, 5.0, 100.0, (1.0, 1.0))
    with pytest.raises(ScenarioError, match="bias_correlation_time_s"):
        GyroSpec(3.0, 5.0, 0.0, (1.0, 1.0, 1.0))
    with pytest.raises(ScenarioError, match="rate_hz"):
        dataclasses.replace(icm42688p(), rate_hz=0.0)


@pytest.mark.parametrize("preset", [icm42688p, mpu6000])
def test_white_noise_allan_deviation_at_one_second_is_the_noise_density(preset):
    """600 s at 1 kHz. At tau = 1 s the overlapping estimator has about 3n/(2m) = 900 degrees
    of freedom, so each axis's ADEV scatters by sqrt(1/(2 * 900)) = 2.4 %: we allow 10 % per axis
    (4 sigma) and 5 % for the RMS over the three axes (3.6 sigma)."""
    spec = _only(preset(), white=True, bias=False, turn_on=False)
    err = imu_errors(spec, 600_000, stream_key(1, 0))
    tau, acc = allan_deviation(err.accel_mps2, 1000.0, [0.01, 0.1, 1.0, 10.0])
    _, gyr = allan_deviation(err.gyro_radps, 1000.0, [0.01, 0.1, 1.0, 10.0])
    acc_ug = acc / G0 * 1e6
    gyr_mdps = gyr / DEG * 1e3
    n_acc = spec.accel.noise_density_ug_rthz
    n_gyr = spec.gyro.noise_density_mdps_rthz
    np.testing.assert_allclose(acc_ug[2], n_acc, rtol=0.10)
    np.testing.assert_allclose(gyr_mdps[2], n_gyr, rtol=0.10)
    assert math.isclose(np.sqrt(np.mean(acc_ug[2] ** 2)), n_acc, rel_tol=0.05)
    assert math.isclose(np.sqrt(np.mean(gyr_mdps[2] ** 2)), n_gyr, rel_tol=0.05)
    # slope -1/2 over three decades: sigma(tau) sqrt(tau) = N (10 s has only ~90 dof: 20 %)
    np.testing.assert_allclose(acc_ug[:3] * np.sqrt(tau[:3, None]), n_acc, rtol=0.10)
    np.testing.assert_allclose(acc_ug[3] * np.sqrt(tau[3]), n_acc, rtol=0.20)


@pytest.mark.parametrize("preset", [icm42688p, mpu6000, adis16495])
def test_bias_instability_floor_matches_spec(preset):
    """In-run bias alone, 1 Hz for 2e5 s (about 100-500 floor lengths, depending on T_c): the
    Allan deviation peaks at 1.89 T_c with the datasheet's bias instability. At the peak the
    estimator has roughly 1.5 T / tau dof (>= 150 for the ADIS, T_c = 1000 s), i.e. <= 6 %
    scatter per axis; we test the RMS over three axes within 10 % and the closed-form curve at
    0.2 T_c and 5 T_c within 15 %."""
    spec = _only(preset(), white=False, bias=True, turn_on=False)
    err = imu_errors(spec, 200_000, stream_key(2, 0), rate_hz=1.0)
    for bias, b_spec, tc, scale in (
        (
            err.accel_mps2,
            spec.accel.bias_instability_ug,
            spec.accel.bias_correlation_time_s,
            1e6 / G0,
        ),
        (
            err.gyro_radps,
            spec.gyro.bias_instability_dph,
            spec.gyro.bias_correlation_time_s,
            3600 / DEG,
        ),
    ):
        taus = np.array([0.2, GM_ALLAN_PEAK_TAU_FACTOR, 5.0]) * tc
        tau_used, adev = allan_deviation(bias * scale, 1.0, taus)
        rms = np.sqrt(np.mean(adev**2, axis=1))
        assert math.isclose(rms[1], b_spec, rel_tol=0.10), (rms[1], b_spec)
        closed = gauss_markov_allan_deviation(tau_used, b_spec / GM_ALLAN_PEAK_FACTOR, tc)
        np.testing.assert_allclose(rms, closed, rtol=0.15)


def test_gauss_markov_closed_form_peak():
    tau = np.geomspace(0.01, 100.0, 4001)
    adev = gauss_markov_allan_deviation(tau, 1.0, 1.0)
    i = int(np.argmax(adev))
    assert math.isclose(tau[i], GM_ALLAN_PEAK_TAU_FACTOR, rel_tol=0.01)
    assert math.isclose(adev[i], GM_ALLAN_PEAK_FACTOR, rel_tol=1e-5)
    # rate-random-walk and white asymptotes
    assert math.isclose(adev[0], math.sqrt(2 * 0.01 / 3), rel_tol=0.01)
    assert math.isclose(adev[-1], math.sqrt(2 / 100.0), rel_tol=0.02)


def test_full_model_curve_is_white_plus_bias():
    """All terms but the turn-on offset (which the Allan deviation ignores anyway), within
    three of the estimate's standard errors at each tau (about ``1 / sqrt(T / tau)`` for one
    axis, over the root of 3 for the three axes' mean square; 5 % at least)."""
    spec = icm42688p()
    n, rate = 1_000_000, 10.0
    err = imu_errors(spec, n, stream_key(3, 0), rate_hz=rate)
    c = spec.consts()
    taus = np.array([1.0, 10.0, 100.0, 380.0, 2000.0])
    tau_used, adev = allan_deviation(err.gyro_radps, 10.0, taus)
    expect = np.hypot(
        c.gyro_noise_density_radps_rthz / np.sqrt(tau_used),
        gauss_markov_allan_deviation(
            tau_used, c.gyro_bias_std_radps, c.gyro_bias_correlation_time_s
        ),
    )
    rtol = np.maximum(0.05, 3.0 / np.sqrt(3.0 * n / (tau_used * rate)))
    assert np.all(np.abs(np.sqrt(np.mean(adev**2, axis=1)) / expect - 1.0) < rtol)


def test_turn_on_bias_statistics():
    """2000 runs: the per-axis std of the turn-on offset is the datasheet figure (the std of a
    std estimate from 2000 draws scatters by 1/sqrt(4000) = 1.6 %: 5 % allowed), its mean is
    zero (within 4 standard errors), and within a run it is constant."""
    spec = _only(mpu6000(), white=False, bias=False, turn_on=True)
    acc = np.empty((2000, 3))
    gyr = np.empty((2000, 3))
    for s in range(2000):
        e = imu_errors(spec, 1, stream_key(s, 0))
        acc[s] = e.accel_turn_on_mps2
        gyr[s] = e.gyro_turn_on_radps
    acc_mg = acc / G0 * 1e3
    gyr_dps = gyr / DEG
    np.testing.assert_allclose(acc_mg.std(axis=0), [50.0, 50.0, 80.0], rtol=0.05)
    np.testing.assert_allclose(gyr_dps.std(axis=0), [20.0, 20.0, 20.0], rtol=0.05)
    assert np.all(np.abs(acc_mg.mean(axis=0)) < 4 * np.array([50.0, 50.0, 80.0]) / math.sqrt(2000))
    e = imu_errors(spec, 500, stream_key(7, 0))
    np.testing.assert_array_equal(e.accel_mps2, np.broadcast_to(e.accel_turn_on_mps2, (500, 3)))
    np.testing.assert_array_equal(
        e.gyro_bias_radps, np.broadcast_to(e.gyro_turn_on_radps, (500, 3))
    )


def test_seeding():
    spec = icm42688p()
    a = imu_errors(spec, 2000, stream_key(11, 0))
    b = imu_errors(spec, 2000, stream_key(11, 0))
    c = imu_errors(spec, 2000, stream_key(12, 0))
    np.testing.assert_array_equal(a.accel_mps2, b.accel_mps2)
    np.testing.assert_array_equal(a.gyro_radps, b.gyro_radps)
    assert not np.allclose(a.accel_mps2, c.accel_mps2)
    assert not np.allclose(a.gyro_radps, c.gyro_radps)


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("calibrated", [False, True])
@pytest.mark.parametrize("n", [0, 1, 2, 5000])
def test_loop_rows_are_imu_errors_bit_for_bit(preset, calibrated, n):
    # The loop's compiled path (issue 8, item 5) must give every seed the errors it had.
    spec = PRESETS[preset]()
    e = imu_errors(spec, n, stream_key(n + 17, 0), rate_hz=500.0)
    gyro = e.gyro_radps - e.gyro_turn_on_radps if calibrated else e.gyro_radps
    want = np.hstack([e.accel_mps2, gyro])
    got = imu_error_rows(spec, n, stream_key(n + 17, 0), 500.0, calibrated)
    assert got.shape == (n, 6) and got.flags.c_contiguous
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))


def test_changing_gyro_figures_leaves_accel_draws_alone():
    spec = icm42688p()
    other = dataclasses.replace(spec, gyro=dataclasses.replace(spec.gyro, bias_instability_dph=0.0))
    a = imu_errors(spec, 1000, stream_key(5, 0))
    b = imu_errors(other, 1000, stream_key(5, 0))
    np.testing.assert_array_equal(a.accel_mps2, b.accel_mps2)
    assert not np.array_equal(a.gyro_radps, b.gyro_radps)


def test_imu_sample_adds_errors_in_body_frame():
    out = np.empty(6)
    imu_sample(
        np.array([0.0, 0.0, 9.81]),
        np.array([0.1, 0.0, -0.1]),
        np.array([0.01, 0.02, 0.03]),
        np.array([1e-3, 2e-3, 3e-3]),
        out,
    )
    np.testing.assert_allclose(out, [0.01, 0.02, 9.84, 0.101, 0.002, -0.097])


def test_allan_deviation_rejects_bad_taus():
    x = np.zeros(100)
    with pytest.raises(ValueError, match="tau"):
        allan_deviation(x, 100.0, [0.001])
    with pytest.raises(ValueError, match="tau"):
        allan_deviation(x, 100.0, [0.6])
    tau, adev = allan_deviation(x, 100.0, [0.5])
    assert tau[0] == 0.5 and adev[0] == 0.0
