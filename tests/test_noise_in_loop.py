"""The noise the loop draws where it is used is, sample for sample and bit for bit, what the
generators of a whole run give (quadnav.noise's counters make the two the same numbers): the
IMU part's errors with their Gauss-Markov biases and the bias fault's step, the geometry
receiver's per-satellite errors, the paper's GPS receiver, attitude sensor and accelerometer."""

from __future__ import annotations

import numpy as np
import pytest

from quadnav.noise import stream_key
from quadnav.sensors.basic import (
    AccelerometerParams,
    DenialWindow,
    GPSParams,
    GyroParams,
    accel_draw,
    accel_samples,
    basic_noise,
    gps_epoch_draw,
    gps_epochs,
    gyro_draw,
    gyro_samples,
)
from quadnav.sensors.gnss import GNSSParams, gnss_noise, gnss_noise_consts, gnss_noise_epoch
from quadnav.sensors.imu import PRESETS, imu_error_rows, imu_error_sample, imu_noise


def _bits_equal(a, b):
    np.testing.assert_array_equal(a, b)
    assert np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("calibrated", [False, True])
def test_imu_samples_are_the_rows_of_the_run(preset, calibrated):
    spec, n, rate = PRESETS[preset](), 3000, 500.0
    key = stream_key(4, 3)
    period = 1.0 / rate
    window, step = (1.0, 3.5), np.array([0.5, -0.2, 0.1, 0.01, 0.0, -0.02])
    want = imu_error_rows(spec, n, key, rate, calibrated)
    inside = (np.arange(n) * period >= window[0]) & (np.arange(n) * period < window[1])
    want[inside] += step  # as faults.imu_bias added it to the rows drawn up front
    nz = imu_noise(spec, key, rate, period, calibrated, window, step)
    bias, out, got = np.zeros(6), np.zeros(6), np.empty((n, 6))
    for i in range(n):
        imu_error_sample(i, nz, bias, out)
        got[i] = out
    _bits_equal(got, want)


@pytest.mark.parametrize(
    "params",
    [
        GNSSParams(),
        GNSSParams(uere_correlation_time_s=30.0, cn0_sigma_db=2.0, cn0_correlation_time_s=1.0),
    ],  # fmt: skip
    ids=["white-uere", "correlated-uere-cn0"],
)
def test_gnss_epochs_are_the_rows_of_the_run(params):
    n, sats, rate = 300, 25, 10.0
    key = stream_key(8, 4)
    want = gnss_noise(params, n, sats, rate, key)
    nc = gnss_noise_consts(params, rate, key)
    rows = np.full((4, sats), np.nan)
    got = np.empty((n, 4, sats))
    for e in range(n):
        gnss_noise_epoch(e, nc, rows)
        got[e] = rows
    _bits_equal(got[:, 0], want.range_m)
    _bits_equal(got[:, 1], want.range_rate_mps)
    _bits_equal(got[:, 2], want.multipath_m)
    if params.cn0_sigma_db > 0:
        _bits_equal(got[:, 3], want.cn0_db)


@pytest.mark.parametrize("model", ["paper", "strapdown"])
def test_the_paper_sensors_are_the_rows_of_the_run(model):
    gps = GPSParams(satellites_jitter=2, denied_max_satellites=3)
    gyro, acc = GyroParams(), AccelerometerParams(model=model)
    keys = stream_key(5, 0), stream_key(5, 1), stream_key(5, 2)
    bn = basic_noise(gps, gyro, acc, *keys)
    n = 500
    sats, noise = gps_epochs(gps, n, 0.1, keys[0])
    denied = np.zeros(n, dtype=bool)
    denied[100:200] = True  # as a scheduled denial makes them: the denial's count there
    with_denial = GPSParams(satellites_jitter=2, denied_max_satellites=3,
                            denial=DenialWindow(10.0, 10.0))  # fmt: skip
    sats_denied, _ = gps_epochs(with_denial, n, 0.1, keys[0])
    out6, out3 = np.empty(6), np.empty(3)
    for e in range(n):
        count = gps_epoch_draw(e, bn, denied[e], out6)
        assert count == (sats_denied[e] if denied[e] else sats[e])
        _bits_equal(out6, noise[e])
    g = gyro_samples(gyro, n, keys[1])
    a, _ = accel_samples(acc, n, keys[2])
    for i in range(n):
        gyro_draw(i, bn, out6)
        _bits_equal(out6, g[i])
        accel_draw(i, bn, out3)
        _bits_equal(out3, a[i])
