"""Sensor models: GPS receiver, gyroscope/attitude sensor and accelerometer.

Every sensor has its own rate and its own random stream (a child of the run's
:class:`numpy.random.SeedSequence`, :func:`quadnav.noise.stream_key`), so changing one sensor's
settings never changes the noise another sensor draws. The streams are counter-based
(:mod:`quadnav.noise`): sample ``i``'s noise is a function of the stream's key and ``i`` alone,
so the same seed gives the same run bit for bit wherever and in whatever order it is drawn.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .._jit import jit, jit_inline
from ..frames import rotation_body_to_world
from ..noise import normal4, normal_rows, run_generator, uniform, uniform_rows
from ..validation import (
    ScenarioError,
    check_choice,
    check_int_range,
    check_nonnegative,
    check_range,
)
from ..vehicle.dynamics import AeroConsts, VehicleConsts, linear_acceleration, specific_force_body

ACCEL_PAPER = 0
ACCEL_STRAPDOWN = 1
ACCEL_MODELS = ("paper", "strapdown")
GPS_MODELS = ("simple", "geometry")
IMU_PRESETS = ("none", "icm42688p", "mpu6000", "adis16495")


@dataclass(frozen=True)
class IMUParams:
    """An inertial measurement unit from a real part (:mod:`quadnav.imu`).

    Parameters
    ----------
    preset : str
        ``"none"`` (no IMU: the paper's sensors only), or a part: ``"icm42688p"`` (flight-
        controller MEMS), ``"mpu6000"`` (older MEMS), ``"adis16495"`` (tactical grade). With a
        part, strapdown dead reckoning (``accelerometer.model = "strapdown"``) and the fused
        strategies read its specific force and rates, with white noise, turn-on bias and
        Gauss-Markov bias drift.
    rate_hz : float
        Output data rate [Hz]; must divide ``physics.rate_hz``.
    gyro_turn_on_calibrated : bool
        Flight software averages the gyro at rest before take-off and removes its turn-on
        offset; true models that (the in-run drift remains), false flies with the raw offset.
    """

    preset: str = "none"
    rate_hz: float = 1000.0
    gyro_turn_on_calibrated: bool = True

    def __post_init__(self) -> None:
        check_choice("preset", self.preset, IMU_PRESETS)
        check_range("rate_hz", self.rate_hz, 1.0, 100000.0)

    @property
    def enabled(self) -> bool:
        return self.preset != "none"

    def spec(self):
        from . import imu

        return getattr(imu, self.preset)()


@dataclass(frozen=True)
class DenialWindow:
    """A time-scheduled GPS outage, as in the paper (5 s from t = 70 s).

    ``duration_s = 0`` means no outage.
    """

    start_s: float = 70.0
    duration_s: float = 0.0

    def __post_init__(self) -> None:
        check_nonnegative("start_s", self.start_s)
        check_nonnegative("duration_s", self.duration_s)

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class GPSParams:
    """GPS receiver: noisy position and velocity fixes and a satellite count per epoch.

    Parameters
    ----------
    rate_hz : float
        Epoch rate [Hz]; must divide ``physics.rate_hz``.
    horizontal_noise_m, vertical_noise_m : float
        Standard deviation of the position error per axis [m].
    velocity_noise_mps : float
        Standard deviation of the (Doppler) velocity error per axis [m/s].
    satellites_nominal : int
        Satellites tracked in open sky.
    satellites_jitter : int
        Each epoch the count moves uniformly within +/- this many of the nominal count.
    denied_max_satellites : int
        During a denial the count is drawn uniformly from 0..this (must be below 4).
    denied_output : str
        What a receiver without a fix outputs: ``"zero"`` (position and velocity of about zero,
        the paper's behaviour, with the usual noise on top) or ``"hold"`` (the last fix).
    denial : DenialWindow
        The time-scheduled outage.
    model : str
        ``"simple"``: the noise and satellite counts above. ``"geometry"``: satellites from the
        ``[gnss]`` sky, blocked by the ``[world]`` obstacles, noise scaled by the dilution of
        precision (:mod:`quadnav.gnss`); the noise fields above are then unused and a scheduled
        denial still applies on top.
    """

    rate_hz: float = 10.0
    horizontal_noise_m: float = 0.3
    vertical_noise_m: float = 0.5
    velocity_noise_mps: float = 0.1
    satellites_nominal: int = 10
    satellites_jitter: int = 2
    denied_max_satellites: int = 2
    denied_output: str = "zero"
    denial: DenialWindow = field(default_factory=DenialWindow)
    model: str = "simple"

    def __post_init__(self) -> None:
        check_choice("model", self.model, GPS_MODELS)
        check_range("rate_hz", self.rate_hz, 0.1, 1000.0)
        check_range("horizontal_noise_m", self.horizontal_noise_m, 0.0, 100.0)
        check_range("vertical_noise_m", self.vertical_noise_m, 0.0, 100.0)
        check_range("velocity_noise_mps", self.velocity_noise_mps, 0.0, 100.0)
        check_int_range("satellites_nominal", self.satellites_nominal, 4, 100)
        check_int_range("satellites_jitter", self.satellites_jitter, 0, 50)
        if self.satellites_nominal - self.satellites_jitter < 4:
            raise ScenarioError(
                "satellites_jitter",
                "satellites_nominal - satellites_jitter must be >= 4 so open sky always has a fix, "
                f"got {self.satellites_nominal} - {self.satellites_jitter}",
            )
        check_int_range("denied_max_satellites", self.denied_max_satellites, 0, 3)
        check_choice("denied_output", self.denied_output, ("zero", "hold"))


@dataclass(frozen=True)
class GyroParams:
    """Attitude sensor of the paper: Euler angles and their rates with white Gaussian noise.

    Parameters
    ----------
    rate_hz : float
        Sample rate [Hz]; must divide ``physics.rate_hz``.
    attitude_noise_rad : float
        Standard deviation of each Euler angle [rad].
    rate_noise_radps : float
        Standard deviation of each angular rate [rad/s].
    """

    rate_hz: float = 100.0
    attitude_noise_rad: float = 0.01
    rate_noise_radps: float = 0.02

    def __post_init__(self) -> None:
        check_range("rate_hz", self.rate_hz, 1.0, 100000.0)
        check_range("attitude_noise_rad", self.attitude_noise_rad, 0.0, 1.0)
        check_range("rate_noise_radps", self.rate_noise_radps, 0.0, 10.0)


@dataclass(frozen=True)
class AccelerometerParams:
    """Accelerometer used for dead reckoning in accelerometer mode.

    Parameters
    ----------
    model : str
        ``"paper"``: Gaussian noise on the attitude is fed into eq. (15) with the delivered
        thrust, and the resulting acceleration is integrated twice (the paper's model).
        ``"strapdown"``: the specific force in the body frame, with a turn-on bias and white
        noise, is rotated by the navigation attitude, gravity is removed, and the result is
        integrated twice.
    rate_hz : float
        Sample and dead-reckoning integration rate [Hz]; must divide ``physics.rate_hz``.
    attitude_noise_rad : float
        ``paper`` model: standard deviation of the attitude noise [rad].
    noise_mps2 : float
        ``strapdown`` model: standard deviation of the white noise per sample [m/s^2].
    bias_mps2 : float
        ``strapdown`` model: standard deviation of the turn-on bias per axis, drawn once per run
        [m/s^2].
    """

    model: str = "paper"
    rate_hz: float = 100.0
    attitude_noise_rad: float = 0.01
    noise_mps2: float = 0.05
    bias_mps2: float = 0.02

    def __post_init__(self) -> None:
        check_choice("model", self.model, ACCEL_MODELS)
        check_range("rate_hz", self.rate_hz, 1.0, 100000.0)
        check_range("attitude_noise_rad", self.attitude_noise_rad, 0.0, 1.0)
        check_range("noise_mps2", self.noise_mps2, 0.0, 100.0)
        check_range("bias_mps2", self.bias_mps2, 0.0, 10.0)

    @property
    def model_code(self) -> int:
        return ACCEL_MODELS.index(self.model)


class AccelConsts(NamedTuple):
    model: int
    bias: np.ndarray  # (3,) body-frame bias of this run [m/s^2]


def gps_epochs(gps: GPSParams, n_epochs: int, period_s: float, key: np.ndarray):
    """Satellite count and noise for every epoch, from the GPS stream's key ((2,) uint64).

    Returns ``(satellites (n,), noise (n, 6))`` with noise columns position x, y, z [m] and
    velocity x, y, z [m/s]. Epoch ``e``: six normals on lane 0, and on lane 1 the uniforms of
    the satellite count's jitter (block 0) and of the count inside a denial (block 1), each
    integer ``lo + floor(u (hi - lo + 1))`` of its range.
    """
    t = np.arange(n_epochs) * period_s
    w = gps.denial
    denied = (w.duration_s > 0) & (t >= w.start_s) & (t < w.end_s)
    u = uniform_rows(key, n_epochs, 2, 1)
    j = gps.satellites_jitter
    jitter = np.floor(u[:, 0] * (2 * j + 1)).astype(np.int64) - j
    sats_denied = np.floor(u[:, 1] * (gps.denied_max_satellites + 1)).astype(np.int64)
    sats = np.where(denied, sats_denied, gps.satellites_nominal + jitter).astype(np.int64)
    std = np.array(
        [gps.horizontal_noise_m, gps.horizontal_noise_m, gps.vertical_noise_m]
        + [gps.velocity_noise_mps] * 3
    )
    noise = normal_rows(key, n_epochs, 6) * std
    return sats, noise


def gyro_samples(gyro: GyroParams, n: int, key: np.ndarray) -> np.ndarray:
    """Per-sample noise (n, 6) of the attitude sensor: attitude [rad], then rate [rad/s]."""
    std = np.array([gyro.attitude_noise_rad] * 3 + [gyro.rate_noise_radps] * 3)
    return normal_rows(key, n, 6) * std


def accel_samples(acc: AccelerometerParams, n: int, key: np.ndarray):
    """Per-sample noise (n, 3) and the run's turn-on bias (3,) from the accelerometer stream
    (the bias drawn once per run, :func:`~quadnav.noise.run_generator`)."""
    scale = acc.attitude_noise_rad if acc.model == "paper" else acc.noise_mps2
    return normal_rows(key, n, 3) * scale, accel_bias(acc, key)


def accel_bias(acc: AccelerometerParams, key: np.ndarray) -> np.ndarray:
    """The run's turn-on bias (3,) [m/s^2] of the accelerometer model, drawn once per run
    from its stream (:func:`~quadnav.noise.run_generator`)."""
    return run_generator(key).standard_normal(3) * acc.bias_mps2


class BasicNoise(NamedTuple):
    """What the loop needs to draw the paper's sensors' noise where it is used: each stream's
    key and scales (:func:`gps_epochs`, :func:`gyro_samples`, :func:`accel_samples` draw the
    same numbers for a whole run)."""

    gps_key: np.ndarray  # (2,) uint64
    gps_std: np.ndarray  # (6,) position [m], velocity [m/s]
    satellites_nominal: int
    satellites_jitter: int
    denied_max_satellites: int
    gyro_key: np.ndarray
    gyro_std: np.ndarray  # (6,) attitude [rad], rate [rad/s]
    acc_key: np.ndarray
    acc_scale: float  # [rad] (paper model) or [m/s^2] (strapdown)


def basic_noise(gps: GPSParams, gyro: GyroParams, acc: AccelerometerParams,
                gps_key, gyro_key, acc_key) -> BasicNoise:  # fmt: skip
    """The :class:`BasicNoise` of a run."""
    return BasicNoise(
        gps_key=np.asarray(gps_key, dtype=np.uint64),
        gps_std=np.array(
            [gps.horizontal_noise_m, gps.horizontal_noise_m, gps.vertical_noise_m]
            + [gps.velocity_noise_mps] * 3
        ),
        satellites_nominal=int(gps.satellites_nominal),
        satellites_jitter=int(gps.satellites_jitter),
        denied_max_satellites=int(gps.denied_max_satellites),
        gyro_key=np.asarray(gyro_key, dtype=np.uint64),
        gyro_std=np.array([gyro.attitude_noise_rad] * 3 + [gyro.rate_noise_radps] * 3),
        acc_key=np.asarray(acc_key, dtype=np.uint64),
        acc_scale=float(acc.attitude_noise_rad if acc.model == "paper" else acc.noise_mps2),
    )


@jit_inline
def _six_normals(key: np.ndarray, i: int, std: np.ndarray, out: np.ndarray) -> None:
    """Sample ``i``'s six normals (blocks 0 and 1 of lane 0) times ``std`` into ``out``."""
    z0, z1, z2, z3 = normal4(key, i, 0, 0)
    z4, z5, _, _ = normal4(key, i, 0, 1)
    out[0], out[1], out[2] = z0 * std[0], z1 * std[1], z2 * std[2]
    out[3], out[4], out[5] = z3 * std[3], z4 * std[4], z5 * std[5]


@jit_inline
def gps_epoch_draw(e: int, bn: BasicNoise, denied: bool, noise: np.ndarray) -> int:
    """Epoch ``e`` of :func:`gps_epochs`: the noise (6,) into ``noise`` and the satellite
    count returned (the denial's count inside a scheduled denial)."""
    _six_normals(bn.gps_key, e, bn.gps_std, noise)
    if denied:
        u = uniform(bn.gps_key, e, 1, 1)
        return np.int64(np.floor(u * (bn.denied_max_satellites + 1)))
    u = uniform(bn.gps_key, e, 1, 0)
    j = bn.satellites_jitter
    return bn.satellites_nominal + (np.int64(np.floor(u * (2 * j + 1))) - j)


@jit_inline
def gyro_draw(i: int, bn: BasicNoise, out: np.ndarray) -> None:
    """Sample ``i`` of :func:`gyro_samples` into ``out`` (6,)."""
    _six_normals(bn.gyro_key, i, bn.gyro_std, out)


@jit_inline
def accel_draw(i: int, bn: BasicNoise, out: np.ndarray) -> None:
    """Sample ``i`` of :func:`accel_samples`' noise into ``out`` (3,)."""
    z0, z1, z2, _ = normal4(bn.acc_key, i, 0, 0)
    out[0], out[1], out[2] = z0 * bn.acc_scale, z1 * bn.acc_scale, z2 * bn.acc_scale


@jit
def accelerometer_world_accel(
    state: np.ndarray,
    u1: float,
    noise: np.ndarray,
    nav_att: np.ndarray,
    ac: AccelConsts,
    vp: VehicleConsts,
    aero: AeroConsts,
) -> tuple:
    """World-frame acceleration [m/s^2] that the dead-reckoning integrator sees.

    ``paper``: eq. (15) evaluated at the true attitude plus ``noise`` [rad].
    ``strapdown``: measured specific force ``f_b + bias + noise`` rotated by ``nav_att`` (the
    attitude the flight computer believes), plus the gravity vector.
    """
    if ac.model == ACCEL_PAPER:
        noisy = state.copy()
        noisy[3] += noise[0]
        noisy[4] += noise[1]
        noisy[5] += noise[2]
        return linear_acceleration(noisy, u1, vp)
    f = specific_force_body(state, u1, vp, aero)
    for i in range(3):
        f[i] += ac.bias[i] + noise[i]
    R = rotation_body_to_world(nav_att[0], nav_att[1], nav_att[2])
    ax = R[0, 0] * f[0] + R[0, 1] * f[1] + R[0, 2] * f[2]
    ay = R[1, 0] * f[0] + R[1, 1] * f[1] + R[1, 2] * f[2]
    az = R[2, 0] * f[0] + R[2, 1] * f[1] + R[2, 2] * f[2]
    return ax, ay, az - vp.gravity_mps2
