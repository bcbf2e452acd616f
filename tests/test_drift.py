"""Free-inertial drift: the closed form of ``free_inertial_drift`` against Monte Carlo.

The Monte Carlo draws each run's IMU errors with ``imu_errors`` (the simulator's own error
model) and integrates the small-angle error equations of a hovering vehicle step by step, an
integration independent of the closed form. Position errors are Gaussian with zero mean, so the
RMS over ``n`` runs, divided by the true sigma, is distributed as ``sqrt(chi2_n / n)``; the
tolerance is that distribution's two-sided interval, Bonferroni-corrected over the checks of one
configuration (times x axes), at a family-wise level of 1 %. For 400 runs and 8 checks it is
0.887 ... 1.115 (for 200 runs it would be 0.842 ... 1.164; a single check at 95 % with 200 runs,
0.902 ... 1.098).
"""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np
import pytest
from scipy.stats import chi2

from quadnav.frames import rotation_body_to_world
from quadnav.noise import stream_key
from quadnav.sensors.imu import (
    PRESETS,
    AccelSpec,
    DriftEnvelope,
    GyroSpec,
    IMUSpec,
    free_inertial_drift,
    imu_errors,
)
from quadnav.sim.loop import STREAM_INDEX
from quadnav.validation import ScenarioError

G_MPS2 = 9.81
RATE_HZ = 100.0  # the error equations are linear: 100 Hz resolves 20 s of drift to < 1 %
DURATION_S = 20.0
CHECK_TIMES_S = (2.0, 5.0, 10.0, 20.0)
N_RUNS = 400
FAMILY_ALPHA = 0.01


def _std_ratio_bounds(n_runs: int, n_checks: int, alpha: float = FAMILY_ALPHA):
    """Interval holding RMS / sigma of ``n_runs`` zero-mean normal draws with probability
    ``1 - alpha / n_checks`` (two-sided): ``sqrt(chi2_n quantiles / n)``."""
    a = alpha / n_checks
    return tuple(np.sqrt(chi2.ppf([a / 2.0, 1.0 - a / 2.0], n_runs) / n_runs))


def _monte_carlo_drift(
    spec: IMUSpec,
    rng: np.random.Generator,
    *,
    gyro_turn_on_calibrated: bool,
    initial_velocity_std_mps: float = 0.0,
    initial_attitude_std_rad: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Position errors (runs, steps + 1, 2) [m] of open-loop dead reckoning at hover, and times.

    Small-angle error equations, world z up, yaw 0 (body x, y = world x, y), each IMU error held
    over its sample period:

    * tilt: d(roll)/dt = gyro x error, d(pitch)/dt = gyro y error (Euler rates = body rates);
    * horizontal acceleration error: (accel x + g pitch, accel y - g roll), the first-order
      part of R(roll, pitch, 0) (0, 0, g) (checked against quadnav.frames below);
    * velocity and position: exact integration of a constant acceleration over each step.
    """
    n = round(DURATION_S * RATE_HZ)
    dt = 1.0 / RATE_HZ
    acc = np.empty((N_RUNS, n, 2))
    gyr = np.empty((N_RUNS, n, 2))
    for r in range(N_RUNS):
        e = imu_errors(spec, n, stream_key(r, STREAM_INDEX["imu"]), rate_hz=RATE_HZ)
        g_err = e.gyro_radps - e.gyro_turn_on_radps if gyro_turn_on_calibrated else e.gyro_radps
        acc[r] = e.accel_mps2[:, :2]
        gyr[r] = g_err[:, :2]
    v0 = initial_velocity_std_mps * rng.standard_normal((N_RUNS, 2))
    tilt0 = initial_attitude_std_rad * rng.standard_normal((N_RUNS, 2))  # roll, pitch
    # Attitude error at the start of each step.
    tilt = (
        tilt0[:, None, :]
        + np.concatenate([np.zeros((N_RUNS, 1, 2)), np.cumsum(gyr, axis=1)[:, :-1]], axis=1) * dt
    )
    roll, pitch = tilt[..., 0], tilt[..., 1]
    a = np.stack([acc[..., 0] + G_MPS2 * pitch, acc[..., 1] - G_MPS2 * roll], axis=-1)
    v_start = (
        v0[:, None, :]
        + np.concatenate([np.zeros((N_RUNS, 1, 2)), np.cumsum(a, axis=1)[:, :-1]], axis=1) * dt
    )
    dp = v_start * dt + 0.5 * a * dt * dt
    p = np.concatenate([np.zeros((N_RUNS, 1, 2)), np.cumsum(dp, axis=1)], axis=1)
    return p, np.arange(n + 1) * dt


def _check_against_closed_form(spec: IMUSpec, seed: int, **kwargs) -> DriftEnvelope:
    p, t = _monte_carlo_drift(spec, np.random.default_rng(seed), **kwargs)
    env = free_inertial_drift(spec, CHECK_TIMES_S, G_MPS2, **kwargs)
    idx = np.searchsorted(t, np.asarray(CHECK_TIMES_S) - 1e-9)
    rms = np.sqrt(np.mean(p[:, idx, :] ** 2, axis=0))  # (times, 2): the mean is known, zero
    ratio = rms / env.total_m
    lo, hi = _std_ratio_bounds(N_RUNS, ratio.size)
    print(f"{spec.name} {kwargs}: MC/closed-form std ratio {ratio.min():.3f}..{ratio.max():.3f}")
    assert np.all((ratio > lo) & (ratio < hi)), (ratio, (lo, hi))
    return env


def test_tolerance_follows_from_the_sample_size():
    lo, hi = _std_ratio_bounds(400, 8)
    assert lo == pytest.approx(0.887, abs=1e-3) and hi == pytest.approx(1.115, abs=1e-3)
    lo, hi = _std_ratio_bounds(200, 1, alpha=0.05)
    assert lo == pytest.approx(0.902, abs=1e-3) and hi == pytest.approx(1.098, abs=1e-3)


def test_small_angle_sign_matches_the_frames():
    # The MC's (g pitch, -g roll) is the first-order horizontal part of R (0, 0, g).
    roll, pitch = 1e-4, -2e-4
    f_world = rotation_body_to_world(roll, pitch, 0.0) @ np.array([0.0, 0.0, G_MPS2])
    np.testing.assert_allclose(f_world[:2], [G_MPS2 * pitch, -G_MPS2 * roll], rtol=1e-6)


@pytest.mark.parametrize("calibrated", [True, False])
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_monte_carlo_drift_inside_the_closed_form(name, calibrated):
    seed = sorted(PRESETS).index(name) * 2 + int(calibrated)
    _check_against_closed_form(PRESETS[name](), seed, gyro_turn_on_calibrated=calibrated)


def _spec(**figures) -> IMUSpec:
    """A spec with every error zero except ``figures`` (long correlation times: the in-run bias
    is then the random constant the closed form assumes)."""
    accel = AccelSpec(
        noise_density_ug_rthz=figures.get("accel_noise", 0.0),
        bias_instability_ug=figures.get("accel_instability", 0.0),
        bias_correlation_time_s=1.0e6,
        turn_on_bias_mg=figures.get("accel_turn_on", (0.0, 0.0, 0.0)),
    )
    gyro = GyroSpec(
        noise_density_mdps_rthz=figures.get("gyro_noise", 0.0),
        bias_instability_dph=figures.get("gyro_instability", 0.0),
        bias_correlation_time_s=1.0e6,
        turn_on_bias_dps=figures.get("gyro_turn_on", (0.0, 0.0, 0.0)),
    )
    return IMUSpec("test", accel, gyro, rate_hz=RATE_HZ)


@pytest.mark.parametrize(
    ("figures", "initial", "term"),
    [
        ({"accel_noise": 400.0}, {}, "velocity_random_walk_m"),
        ({"gyro_noise": 50.0}, {}, "angle_random_walk_m"),
        ({"accel_turn_on": (20.0, 5.0, 80.0)}, {}, "accel_bias_m"),
        ({"accel_instability": 500.0}, {}, "accel_bias_m"),
        ({"gyro_turn_on": (0.5, 0.2, 3.0)}, {}, "gyro_bias_m"),
        ({"gyro_instability": 50.0}, {}, "gyro_bias_m"),
        ({}, {"initial_velocity_std_mps": 0.1}, "initial_velocity_m"),
        ({}, {"initial_attitude_std_rad": 0.01}, "initial_attitude_m"),
    ],
)
def test_each_term_alone(figures, initial, term):
    seed = zlib.crc32(repr((figures, initial)).encode())  # a distinct stream per case
    env = _check_against_closed_form(
        _spec(**figures), seed, gyro_turn_on_calibrated=False, **initial
    )
    np.testing.assert_allclose(getattr(env, term), env.total_m)
    for other in DriftEnvelope.TERMS:
        if other != term:
            assert np.all(getattr(env, other) == 0.0), other


def test_closed_form_terms():
    spec = _spec(
        accel_noise=100.0, gyro_noise=10.0, accel_turn_on=(3.0, 4.0, 0.0), gyro_turn_on=(1, 2, 0)
    )
    c = spec.consts()
    t = np.array([0.0, 1.0, 10.0])
    env = free_inertial_drift(spec, t, 9.8, initial_velocity_std_mps=0.2)
    assert env.total_m.shape == (3, 2) and np.all(env.total_m[0] == 0.0)
    np.testing.assert_allclose(env.accel_bias_m[:, 1], 0.5 * c.accel_turn_on_std_mps2[1] * t**2)
    # x position is moved by the pitch (y) gyro
    np.testing.assert_allclose(env.gyro_bias_m[:, 0], 9.8 * c.gyro_turn_on_std_radps[1] * t**3 / 6)
    np.testing.assert_allclose(
        env.velocity_random_walk_m[:, 0] ** 2, c.accel_noise_density_mps2_rthz**2 * t**3 / 3
    )
    np.testing.assert_allclose(
        env.angle_random_walk_m[:, 0] ** 2, (9.8 * c.gyro_noise_density_radps_rthz) ** 2 * t**5 / 20
    )
    np.testing.assert_allclose(env.initial_velocity_m[:, 1], 0.2 * t)
    total2 = sum(getattr(env, k) ** 2 for k in DriftEnvelope.TERMS)
    np.testing.assert_allclose(env.total_m**2, total2)
    np.testing.assert_allclose(env.horizontal_rms_m, np.hypot(*env.total_m.T))
    # a calibrated gyro keeps only its in-run bias, zero here
    cal = free_inertial_drift(spec, t, 9.8, gyro_turn_on_calibrated=True)
    assert np.all(cal.gyro_bias_m == 0.0)


@pytest.mark.parametrize("bad", [-1.0, [1.0, np.nan], [[1.0]]])
def test_bad_times_are_refused(bad):
    with pytest.raises(ScenarioError, match="t_s"):
        free_inertial_drift(PRESETS["icm42688p"](), bad)


def test_presets_doc_table_values():
    """The 1-sigma per-axis values quoted in docs/sensors-and-world.md (calibrated gyro)."""
    quoted = {  # preset: drift at 5, 20, 60 s [m]
        "icm42688p": (2.45, 39.2, 353),
        "mpu6000": (6.13, 98.1, 883),
        "adis16495": (0.184, 2.94, 26.6),
    }
    for name, values in quoted.items():
        env = free_inertial_drift(PRESETS[name](), [5.0, 20.0, 60.0], gyro_turn_on_calibrated=True)
        np.testing.assert_allclose(env.per_axis_m, values, rtol=5e-3)


def test_spec_rate_does_not_matter():
    a = free_inertial_drift(PRESETS["mpu6000"](), [3.0])
    b = free_inertial_drift(dataclasses.replace(PRESETS["mpu6000"](), rate_hz=200.0), [3.0])
    np.testing.assert_allclose(a.total_m, b.total_m)
