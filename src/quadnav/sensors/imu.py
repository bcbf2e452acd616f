"""Inertial sensors from real parts: accelerometer and gyroscope error models.

Each axis of each sensor reads the truth plus three error terms (sensor frame = body frame of
:mod:`quadnav.frames`: x forward, y left, z up)::

    y_k = truth_k + b_turn_on + b_k + n_k

* ``n_k`` -- white noise (velocity / angle random walk). A datasheet noise density ``N``
  [unit/sqrt(Hz)] becomes a per-sample standard deviation ``N * sqrt(rate_hz)``, so that the Allan
  deviation of the sampled noise is ``sigma(tau) = N / sqrt(tau)`` and equals ``N`` at
  ``tau = 1 s`` (the IEEE Std 952 convention, also used by Kalibr and by ADI datasheets, where
  ARW [deg/sqrt(h)] = 60 x noise density [deg/s/sqrt(Hz)]). A datasheet that quotes a *one-sided*
  PSD in the strict sense would give an Allan deviation smaller by sqrt(2); we do not apply that
  factor.
* ``b_turn_on`` -- a constant per run and axis, drawn ``N(0, sigma^2)`` with ``sigma`` the
  datasheet's typical initial offset (ZRO / zero-g level). Treating a "typical +/-" figure as
  one standard deviation is our reading; datasheets do not define it.
* ``b_k`` -- the in-run bias, a first-order Gauss-Markov process with correlation time ``T_c``,
  discretised exactly: ``b_{k+1} = phi b_k + sigma_b sqrt(1 - phi^2) w_k``, ``phi = exp(-dt/T_c)``,
  started from its stationary distribution. Mapping from the datasheet: the Allan deviation of a
  Gauss-Markov process peaks at ``tau = 1.8926 T_c`` with value ``0.6174 sigma_b``
  (:data:`GM_ALLAN_PEAK_FACTOR`), so we set ``sigma_b = B / 0.6174`` where ``B`` is the bias
  instability read as the *minimum of the Allan deviation curve* (how ADI and InvenSense quote
  "in-run bias stability"). If a source quotes the IEEE 952 flicker coefficient instead, the
  floor is ``0.664 B``: pass that product. The white noise adds ``N^2/tau`` to the Allan
  variance, so the total curve's floor sits slightly above ``B`` when the white noise is not
  negligible there; the presets choose ``T_c`` so that this is a few per cent at most.

Errors are drawn up front in NumPy from one :class:`numpy.random.Generator`, in a fixed order and
with fixed sizes whatever the spec values, so changing one figure never changes the random
numbers behind another. The compiled loop only adds a row (:func:`imu_sample`).

Unit conversions use standard gravity ``G0 = 9.80665 m/s^2`` (the datasheets' g), not the
vehicle's ``gravity_mps2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit, jit_inline
from ..noise import (
    gauss_markov_coefficients,
    gauss_markov_sequence,
    normal4,
    normal_rows,
    run_generator,
)
from ..validation import (
    ScenarioError,
    check_int_range,
    check_nonnegative,
    check_positive,
    check_range,
)

G0 = 9.80665  # standard gravity [m/s^2], used to convert ug and mg
DEG = math.pi / 180.0

#: Allan deviation peak of a Gauss-Markov process of standard deviation sigma_b: 0.6174 sigma_b.
GM_ALLAN_PEAK_FACTOR = 0.6173642831444408
#: ... reached at tau = 1.8926 T_c.
GM_ALLAN_PEAK_TAU_FACTOR = 1.8926176808842792


def _check_triple(name: str, value: tuple, lo: float, hi: float) -> None:
    if not isinstance(value, tuple) or len(value) != 3:
        raise ScenarioError(name, f"must be a tuple of 3 numbers (x, y, z), got {value!r}")
    for axis, v in zip("xyz", value, strict=True):
        check_range(f"{name}[{axis}]", v, lo, hi)


@dataclass(frozen=True)
class AccelSpec:
    """Accelerometer error figures, per axis, in datasheet units.

    Parameters
    ----------
    noise_density_ug_rthz : float
        White-noise density N [ug/sqrt(Hz)]; the Allan deviation at 1 s.
    bias_instability_ug : float
        In-run bias instability B [ug], the floor of the Allan deviation curve.
    bias_correlation_time_s : float
        Correlation time T_c of the Gauss-Markov in-run bias [s]; the floor sits at 1.89 T_c.
    turn_on_bias_mg : tuple of 3 floats
        Standard deviation of the per-run constant offset (zero-g level) on x, y, z [mg].
    """

    noise_density_ug_rthz: float
    bias_instability_ug: float
    bias_correlation_time_s: float
    turn_on_bias_mg: tuple[float, float, float]

    def __post_init__(self) -> None:
        check_range("noise_density_ug_rthz", self.noise_density_ug_rthz, 0.0, 1.0e5)
        check_range("bias_instability_ug", self.bias_instability_ug, 0.0, 1.0e5)
        check_positive("bias_correlation_time_s", self.bias_correlation_time_s)
        _check_triple("turn_on_bias_mg", self.turn_on_bias_mg, 0.0, 1.0e4)


@dataclass(frozen=True)
class GyroSpec:
    """Gyroscope error figures, per axis, in datasheet units.

    Parameters
    ----------
    noise_density_mdps_rthz : float
        Rate-noise density N [mdps/sqrt(Hz)] (1 mdps = 0.001 deg/s); ARW [deg/sqrt(h)] = 0.06 N.
    bias_instability_dph : float
        In-run bias instability B [deg/h], the floor of the Allan deviation curve.
    bias_correlation_time_s : float
        Correlation time T_c of the Gauss-Markov in-run bias [s].
    turn_on_bias_dps : tuple of 3 floats
        Standard deviation of the per-run constant offset (zero-rate output) on x, y, z [deg/s].
    """

    noise_density_mdps_rthz: float
    bias_instability_dph: float
    bias_correlation_time_s: float
    turn_on_bias_dps: tuple[float, float, float]

    def __post_init__(self) -> None:
        check_range("noise_density_mdps_rthz", self.noise_density_mdps_rthz, 0.0, 1.0e4)
        check_range("bias_instability_dph", self.bias_instability_dph, 0.0, 1.0e5)
        check_positive("bias_correlation_time_s", self.bias_correlation_time_s)
        _check_triple("turn_on_bias_dps", self.turn_on_bias_dps, 0.0, 1.0e3)


class IMUConsts(NamedTuple):
    """SI view of an :class:`IMUSpec` (per axis), e.g. for tuning an estimator."""

    rate_hz: float
    accel_noise_density_mps2_rthz: float
    accel_white_std_mps2: float  # per sample, N sqrt(rate)
    accel_bias_std_mps2: float  # stationary std of the Gauss-Markov bias
    accel_bias_correlation_time_s: float
    accel_turn_on_std_mps2: np.ndarray  # (3,)
    gyro_noise_density_radps_rthz: float
    gyro_white_std_radps: float
    gyro_bias_std_radps: float
    gyro_bias_correlation_time_s: float
    gyro_turn_on_std_radps: np.ndarray  # (3,)


@dataclass(frozen=True)
class IMUSpec:
    """A six-axis IMU: accelerometer and gyroscope figures and the output rate.

    Parameters
    ----------
    name : str
        Part name, for logs and plots.
    accel : AccelSpec
    gyro : GyroSpec
    rate_hz : float
        Output data rate [Hz]; must divide ``physics.rate_hz`` when wired into the loop.
    """

    name: str
    accel: AccelSpec
    gyro: GyroSpec
    rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ScenarioError("name", f"must be a non-empty string, got {self.name!r}")
        if not isinstance(self.accel, AccelSpec):
            raise ScenarioError("accel", f"must be an AccelSpec, got {type(self.accel).__name__}")
        if not isinstance(self.gyro, GyroSpec):
            raise ScenarioError("gyro", f"must be a GyroSpec, got {type(self.gyro).__name__}")
        check_range("rate_hz", self.rate_hz, 1.0, 100000.0)

    def consts(self) -> IMUConsts:
        a, g = self.accel, self.gyro
        sq = math.sqrt(self.rate_hz)
        na = a.noise_density_ug_rthz * 1e-6 * G0
        ng = g.noise_density_mdps_rthz * 1e-3 * DEG
        return IMUConsts(
            rate_hz=float(self.rate_hz),
            accel_noise_density_mps2_rthz=na,
            accel_white_std_mps2=na * sq,
            accel_bias_std_mps2=bias_std_from_instability(a.bias_instability_ug * 1e-6 * G0),
            accel_bias_correlation_time_s=float(a.bias_correlation_time_s),
            accel_turn_on_std_mps2=np.array(a.turn_on_bias_mg, dtype=float) * 1e-3 * G0,
            gyro_noise_density_radps_rthz=ng,
            gyro_white_std_radps=ng * sq,
            gyro_bias_std_radps=bias_std_from_instability(g.bias_instability_dph * DEG / 3600.0),
            gyro_bias_correlation_time_s=float(g.bias_correlation_time_s),
            gyro_turn_on_std_radps=np.array(g.turn_on_bias_dps, dtype=float) * DEG,
        )


def bias_std_from_instability(bias_instability: float) -> float:
    """Stationary std of the Gauss-Markov bias whose Allan deviation peaks at ``B`` (any unit)."""
    return bias_instability / GM_ALLAN_PEAK_FACTOR


# --------------------------------------------------------------------------------------------
# Presets. Every figure carries its source; "ASSUMED" marks figures no datasheet gives.


def icm42688p(rate_hz: float = 1000.0) -> IMUSpec:
    """TDK InvenSense ICM-42688-P, a current flight-controller MEMS IMU.

    Sources
    -------
    * Noise: gyroscope 2.8 mdps/sqrt(Hz), accelerometer 70 ug/sqrt(Hz) -- ICM-42688-P Datasheet,
      DS-000347 revision 1.7, "Features" (low-noise mode).
    * Gyro turn-on offset 0.5 deg/s -- the ZRO initial tolerance (typical, board level) of the
      datasheet's gyroscope specification table (Table 1). We could confirm it only through a
      third-party comparison table quoting the datasheet, not the table itself.
    * Accel turn-on offset 20 mg -- the zero-g initial tolerance (typical, board level) of the
      accelerometer table (Table 2), as we recall it; NOT confirmed against the document.
    * Bias instability -- ASSUMED: the datasheet gives none. 5 deg/h and 40 ug are of the order
      measured for this class of consumer MEMS part (compare the MPU-6000 figures in
      :func:`mpu6000`); correlation times ASSUMED (floor near 1.89 T_c = 380 s).
    """
    return IMUSpec(
        name="ICM-42688-P",
        accel=AccelSpec(
            noise_density_ug_rthz=70.0,
            bias_instability_ug=40.0,
            bias_correlation_time_s=200.0,
            turn_on_bias_mg=(20.0, 20.0, 20.0),
        ),
        gyro=GyroSpec(
            noise_density_mdps_rthz=2.8,
            bias_instability_dph=5.0,
            bias_correlation_time_s=200.0,
            turn_on_bias_dps=(0.5, 0.5, 0.5),
        ),
        rate_hz=rate_hz,
    )


def mpu6000(rate_hz: float = 1000.0) -> IMUSpec:
    """InvenSense MPU-6000, the older MEMS IMU of many flight controllers.

    Sources
    -------
    * MPU-6000/MPU-6050 Product Specification, PS-MPU-6000A-00 revision 3.4 (2013-08-19):
      section 6.1 (gyroscope): rate noise spectral density 0.005 deg/s/sqrt(Hz) at 10 Hz
      (= 5 mdps/sqrt(Hz)); initial ZRO tolerance +/-20 deg/s at 25 degC.
      Section 6.2 (accelerometer): power spectral density 400 ug/sqrt(Hz) at 10 Hz
      (AFS_SEL = 0, ODR = 1 kHz); zero-g initial calibration tolerance +/-50 mg (x, y),
      +/-80 mg (z).
    * Bias instability: gyro 4.6 deg/h with its Allan minimum at tau = 500 s, accel 36 ug at
      tau = 800 s -- a measured characterisation (D. R. Greenheck, "Design and Characterization
      of a Low Cost MEMS IMU Cluster for Precision Navigation", M.S. thesis, Marquette
      University, 2009, sec. 2.2), as quoted in Microsoft AirSim's ``ImuSimpleParams.hpp``;
      not a datasheet figure. T_c = tau_min / 1.8926.

    The +/-20 deg/s gyro offset is the raw part; flight software calibrates it at boot, so a
    scenario modelling that should pass the post-calibration residual instead.
    """
    return IMUSpec(
        name="MPU-6000",
        accel=AccelSpec(
            noise_density_ug_rthz=400.0,
            bias_instability_ug=36.0,
            bias_correlation_time_s=800.0 / GM_ALLAN_PEAK_TAU_FACTOR,
            turn_on_bias_mg=(50.0, 50.0, 80.0),
        ),
        gyro=GyroSpec(
            noise_density_mdps_rthz=5.0,
            bias_instability_dph=4.6,
            bias_correlation_time_s=500.0 / GM_ALLAN_PEAK_TAU_FACTOR,
            turn_on_bias_dps=(20.0, 20.0, 20.0),
        ),
        rate_hz=rate_hz,
    )


def adis16495(rate_hz: float = 1000.0) -> IMUSpec:
    """Analog Devices ADIS16495-1, a tactical-grade MEMS IMU (the +/-125 deg/s version).

    Sources
    -------
    * ADIS16495 Data Sheet, Rev. C (2017-2020), "Features": gyroscope in-run bias stability
      0.8 deg/h and angular random walk 0.09 deg/sqrt(h) (ADIS16495-1), i.e. a rate-noise density
      of 0.09/60 deg/s/sqrt(Hz) = 1.5 mdps/sqrt(Hz); accelerometer in-run bias stability 3.2 ug.
    * Accelerometer noise 13.6 ug/sqrt(Hz) -- from a velocity random walk of 0.008 m/s/sqrt(h)
      (0.008 / 60 / 9.80665), which we recall from the datasheet's Table 1 but could NOT
      confirm.
    * Turn-on offsets -- ASSUMED (order of magnitude for a factory-calibrated tactical unit):
      0.05 deg/s and 1.5 mg; we could not read the datasheet's bias-repeatability figures.
    * Correlation times -- ASSUMED 1000 s (floor near 1900 s), long enough that the white noise
      raises the gyro floor by only ~2 %.
    """
    return IMUSpec(
        name="ADIS16495-1",
        accel=AccelSpec(
            noise_density_ug_rthz=0.008 / 60.0 / G0 * 1e6,
            bias_instability_ug=3.2,
            bias_correlation_time_s=1000.0,
            turn_on_bias_mg=(1.5, 1.5, 1.5),
        ),
        gyro=GyroSpec(
            noise_density_mdps_rthz=0.09 / 60.0 * 1e3,
            bias_instability_dph=0.8,
            bias_correlation_time_s=1000.0,
            turn_on_bias_dps=(0.05, 0.05, 0.05),
        ),
        rate_hz=rate_hz,
    )


PRESETS = {"icm42688p": icm42688p, "mpu6000": mpu6000, "adis16495": adis16495}


# --------------------------------------------------------------------------------------------
# Error sequences


@dataclass(frozen=True)
class IMUErrors:
    """Error sequences of one run, in SI units and the body (sensor) frame.

    Attributes
    ----------
    spec : IMUSpec
    rate_hz : float
    accel_mps2 : (n, 3) array
        Total accelerometer error to add to the true specific force [m/s^2].
    gyro_radps : (n, 3) array
        Total gyroscope error to add to the true angular rate [rad/s].
    accel_bias_mps2, gyro_bias_radps : (n, 3) arrays
        The bias part of those errors (turn-on + in-run), i.e. what an estimator would track.
    accel_turn_on_mps2, gyro_turn_on_radps : (3,) arrays
        The per-run constant offsets.
    """

    spec: IMUSpec
    rate_hz: float
    accel_mps2: np.ndarray
    gyro_radps: np.ndarray
    accel_bias_mps2: np.ndarray
    gyro_bias_radps: np.ndarray
    accel_turn_on_mps2: np.ndarray
    gyro_turn_on_radps: np.ndarray

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.accel_mps2.shape[0]) / self.rate_hz


#: The twelve normals of IMU sample ``i`` (counter-based, :func:`quadnav.noise.normal_rows`):
#: accelerometer bias drive, gyro bias drive, accelerometer white noise, gyro white noise.
IMU_DRAWS = 12
_ACC_BIAS, _GYR_BIAS, _ACC_WHITE, _GYR_WHITE = (slice(i, i + 3) for i in range(0, 12, 3))


def _turn_on(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The run's accelerometer and gyro turn-on standard normals (3 each), drawn once per run
    (:func:`~quadnav.noise.run_generator`)."""
    z = run_generator(key).standard_normal(6)
    return z[0:3], z[3:6]


def imu_errors(spec: IMUSpec, n: int, key: np.ndarray, rate_hz: float | None = None) -> IMUErrors:
    """Draw ``n`` samples (x 3 axes) of accelerometer and gyroscope error for one run.

    Parameters
    ----------
    spec : IMUSpec
    n : int
        Number of samples.
    key : (2,) uint64
        The IMU stream's key (:func:`quadnav.noise.stream_key`). Sample ``i`` takes the
        :data:`IMU_DRAWS` normals of its counter; the turn-on offsets are drawn once per run.
    rate_hz : float, optional
        Sample rate [Hz]; defaults to ``spec.rate_hz``.
    """
    check_int_range("n", n, 0, 2**40)
    rate = spec.rate_hz if rate_hz is None else float(rate_hz)
    check_range("rate_hz", rate, 1e-6, 1e6)
    c = spec.consts()
    sq = math.sqrt(rate)
    z_on_a, z_on_g = _turn_on(key)
    acc_on = z_on_a * c.accel_turn_on_std_mps2
    gyr_on = z_on_g * c.gyro_turn_on_std_radps
    z = normal_rows(key, n, IMU_DRAWS)
    acc_b = gauss_markov_sequence(
        c.accel_bias_std_mps2, c.accel_bias_correlation_time_s, rate, z[:, _ACC_BIAS]
    )
    gyr_b = gauss_markov_sequence(
        c.gyro_bias_std_radps, c.gyro_bias_correlation_time_s, rate, z[:, _GYR_BIAS]
    )
    acc_b += acc_on
    gyr_b += gyr_on
    acc = acc_b + z[:, _ACC_WHITE] * (c.accel_noise_density_mps2_rthz * sq)
    gyr = gyr_b + z[:, _GYR_WHITE] * (c.gyro_noise_density_radps_rthz * sq)
    return IMUErrors(spec, rate, acc, gyr, acc_b, gyr_b, acc_on, gyr_on)


def imu_error_rows(
    spec: IMUSpec,
    n: int,
    key: np.ndarray,
    rate_hz: float | None = None,
    gyro_turn_on_calibrated: bool = False,
) -> np.ndarray:
    """The loop's IMU input, ``(n, 6)``: :func:`imu_errors`' ``accel_mps2`` [m/s^2] and
    ``gyro_radps`` [rad/s] side by side (body frame), the gyro's turn-on offset taken out if
    ``gyro_turn_on_calibrated`` (a gyro zeroed at rest before take-off).

    The same normals, and the same arithmetic element by element, as :func:`imu_errors`
    followed by ``hstack`` (bit-identical, ``tests/test_imu.py``), but in one compiled pass
    over the normals (:func:`_imu_rows`) instead of a dozen whole-array NumPy steps. Campaign
    runs need only this, not the bias sequences.
    """
    check_int_range("n", n, 0, 2**40)
    rate = spec.rate_hz if rate_hz is None else float(rate_hz)
    check_range("rate_hz", rate, 1e-6, 1e6)
    c = spec.consts()
    sq = math.sqrt(rate)
    z_on_a, z_on_g = _turn_on(key)
    acc_on = z_on_a * c.accel_turn_on_std_mps2
    gyr_on = z_on_g * c.gyro_turn_on_std_radps
    z = normal_rows(key, n, IMU_DRAWS)
    out = np.empty((n, 6))
    if n == 0:
        return out
    pa, qa = gauss_markov_coefficients(c.accel_bias_std_mps2, c.accel_bias_correlation_time_s, rate)
    pg, qg = gauss_markov_coefficients(c.gyro_bias_std_radps, c.gyro_bias_correlation_time_s, rate)
    ka = c.accel_noise_density_mps2_rthz * sq
    kg = c.gyro_noise_density_radps_rthz * sq
    _imu_rows(z[:, _ACC_BIAS], z[:, _ACC_WHITE], c.accel_bias_std_mps2, pa, qa, acc_on, ka,
              False, out[:, 0:3])  # fmt: skip
    _imu_rows(z[:, _GYR_BIAS], z[:, _GYR_WHITE], c.gyro_bias_std_radps, pg, qg, gyr_on, kg,
              gyro_turn_on_calibrated, out[:, 3:6])  # fmt: skip
    return out


class IMUNoise(NamedTuple):
    """What the loop needs to draw IMU sample ``i``'s errors where it is used
    (:func:`imu_error_sample`): the stream's key, the accelerometer's and the gyro's (index 0,
    1) Gauss-Markov bias std, ``phi`` and ``q`` (:func:`~quadnav.noise.gauss_markov_coefficients`)
    and white-noise scale, the turn-on offsets, and the ``faults.imu_bias`` step."""

    key: np.ndarray  # (2,) uint64
    sigma: np.ndarray  # (2,) bias std [m/s^2, rad/s]
    phi: np.ndarray  # (2,)
    q: np.ndarray  # (2,)
    k_white: np.ndarray  # (2,) white noise per sample [m/s^2, rad/s]
    on: np.ndarray  # (6,) turn-on offsets: accelerometer [m/s^2], gyro [rad/s]
    remove_gyro_on: bool  # imu.gyro_turn_on_calibrated
    period_s: float  # sample period [s]: the loop's IMU divisor times its tick
    step_from: float  # faults.imu_bias: sample times t = i period_s in [step_from, step_to)
    step_to: float
    step: np.ndarray  # (6,) the offsets it adds [m/s^2, rad/s]


def imu_noise(
    spec: IMUSpec,
    key: np.ndarray,
    rate_hz: float,
    period_s: float,
    gyro_turn_on_calibrated: bool = False,
    step_window: tuple[float, float] = (np.inf, np.inf),
    step: np.ndarray | None = None,
) -> IMUNoise:
    """The :class:`IMUNoise` of a run sampled at ``rate_hz`` every ``period_s`` [s] of the
    loop (the same rate, as the loop's ticks give it): the figures of :func:`imu_error_rows`,
    whose rows :func:`imu_error_sample` reproduces bit for bit, and the IMU bias fault's
    window [s] and offsets (6,)."""
    rate = float(rate_hz)
    c = spec.consts()
    sq = math.sqrt(rate)
    z_on_a, z_on_g = _turn_on(key)
    pa, qa = gauss_markov_coefficients(c.accel_bias_std_mps2, c.accel_bias_correlation_time_s, rate)
    pg, qg = gauss_markov_coefficients(c.gyro_bias_std_radps, c.gyro_bias_correlation_time_s, rate)
    return IMUNoise(
        key=np.asarray(key, dtype=np.uint64),
        sigma=np.array([c.accel_bias_std_mps2, c.gyro_bias_std_radps], dtype=float),
        phi=np.array([pa, pg]),
        q=np.array([qa, qg]),
        k_white=np.array(
            [c.accel_noise_density_mps2_rthz * sq, c.gyro_noise_density_radps_rthz * sq]
        ),
        on=np.concatenate([z_on_a * c.accel_turn_on_std_mps2, z_on_g * c.gyro_turn_on_std_radps]),
        remove_gyro_on=bool(gyro_turn_on_calibrated),
        period_s=float(period_s),
        step_from=float(step_window[0]),
        step_to=float(step_window[1]),
        step=np.zeros(6) if step is None else np.asarray(step, dtype=float),
    )


@jit_inline
def imu_error_sample(i: int, nz: IMUNoise, bias: np.ndarray, out: np.ndarray) -> None:
    """IMU sample ``i``'s errors into ``out`` (6,): specific force [m/s^2], rate [rad/s]
    (body), from the :data:`IMU_DRAWS` normals of its counter, updating the Gauss-Markov bias
    state ``bias`` (6,) (samples must come in order; sample 0 starts it): the arithmetic of
    :func:`_imu_rows`, then the ``faults.imu_bias`` step at sample times ``i * period_s`` in
    its window (``nz.period_s``), as the rows drawn up front had it."""
    key = nz.key
    z0, z1, z2, z3 = normal4(key, i, 0, 0)
    z4, z5, z6, z7 = normal4(key, i, 0, 1)
    z8, z9, z10, z11 = normal4(key, i, 0, 2)
    z = (z0, z1, z2, z3, z4, z5, z6, z7, z8, z9, z10, z11)
    ti = i * nz.period_s
    stepped = nz.step_from <= ti < nz.step_to
    for s in range(2):
        sigma, phi, q, kw = nz.sigma[s], nz.phi[s], nz.q[s], nz.k_white[s]
        for j in range(3):
            m = 3 * s + j
            b = sigma * z[m] if i == 0 else q * z[m] + phi * bias[m]
            bias[m] = b
            v = (b + nz.on[m]) + z[6 + m] * kw
            if s == 1 and nz.remove_gyro_on:
                v = v - nz.on[m]
            if stepped:
                v += nz.step[m]
            out[m] = v


@jit
def _imu_rows(z_bias: np.ndarray, z_white: np.ndarray, sigma: float, phi: float, q: float,
              on: np.ndarray, k_white: float, remove_on: bool,
              out: np.ndarray) -> None:  # fmt: skip
    """One sensor's error rows from standard normals ``z_bias``, ``z_white`` (n, 3), as
    :func:`imu_errors` computes them: the Gauss-Markov bias ``b_0 = sigma z_0``,
    ``b_k = q z_k + phi b_{k-1}`` (the recursion of ``scipy.signal.lfilter`` in
    :func:`quadnav.noise.gauss_markov_sequence`, same operations), then
    ``(b_k + on) + z_white_k k_white`` and, if ``remove_on``, ``- on``."""
    b = np.empty(3)
    for k in range(out.shape[0]):
        for j in range(3):
            b[j] = sigma * z_bias[0, j] if k == 0 else q * z_bias[k, j] + phi * b[j]
            v = (b[j] + on[j]) + z_white[k, j] * k_white
            out[k, j] = v - on[j] if remove_on else v


@jit
def imu_sample(
    specific_force_body: np.ndarray,
    omega_body: np.ndarray,
    accel_error: np.ndarray,
    gyro_error: np.ndarray,
    out: np.ndarray,
) -> None:
    """One IMU reading: ``out[0:3]`` = specific force + error [m/s^2], ``out[3:6]`` = rate + error
    [rad/s], all in the body frame. Pass rows of :class:`IMUErrors` as the errors."""
    for i in range(3):
        out[i] = specific_force_body[i] + accel_error[i]
        out[3 + i] = omega_body[i] + gyro_error[i]


# --------------------------------------------------------------------------------------------
# Allan deviation


def allan_deviation(x: np.ndarray, rate_hz: float, taus) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of a rate signal ``x`` sampled at ``rate_hz``.

    With ``theta`` the running integral (``theta_0 = 0``, ``theta_k = sum_{i<k} x_i / rate``) and
    ``m = round(tau rate)``::

        AVAR(tau) = sum_k (theta_{k+2m} - 2 theta_{k+m} + theta_k)^2 / (2 tau^2 (N - 2m)),

    summed over the ``N - 2m`` available ``k`` (``N = n + 1`` points of theta).

    Parameters
    ----------
    x : (n,) or (n, k) array
        Samples (columns are independent channels).
    rate_hz : float
    taus : sequence of float
        Averaging times [s]; each must give ``1 <= m <= n // 2``.

    Returns
    -------
    tau_s : (len(taus),) array
        The averaging times actually used, ``m / rate_hz``.
    adev : (len(taus),) or (len(taus), k) array
        Allan deviation, in the units of ``x``.

    Raises
    ------
    ValueError
        When a tau is shorter than one sample or longer than half the record.
    """
    x = np.asarray(x, dtype=float)
    squeeze = x.ndim == 1
    if squeeze:
        x = x[:, np.newaxis]
    n = x.shape[0]
    theta = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0) / rate_hz])
    taus = np.atleast_1d(np.asarray(taus, dtype=float))
    ms = np.rint(taus * rate_hz).astype(np.int64)
    out = np.empty((taus.size, x.shape[1]))
    for i, (tau, m) in enumerate(zip(taus, ms, strict=True)):
        if m < 1 or 2 * m > n:
            raise ValueError(
                f"tau = {tau:g} s needs 1 <= tau*rate <= n/2 = {n // 2} samples at "
                f"{rate_hz:g} Hz, got {m}"
            )
        d = theta[2 * m :] - 2.0 * theta[m:-m] + theta[: -2 * m]
        t = m / rate_hz
        out[i] = np.sqrt(np.sum(d * d, axis=0) / (2.0 * t * t * d.shape[0]))
    tau_s = ms / rate_hz
    return tau_s, (out[:, 0] if squeeze else out)


def white_noise_allan_deviation(tau_s, noise_density: float) -> np.ndarray:
    """``N / sqrt(tau)``: Allan deviation of white noise of density ``N`` (unit/sqrt(Hz))."""
    return noise_density / np.sqrt(np.asarray(tau_s, dtype=float))


def gauss_markov_allan_deviation(tau_s, sigma: float, correlation_time_s: float) -> np.ndarray:
    """Closed-form Allan deviation of a first-order Gauss-Markov process.

    ``AVAR = 2 sigma^2 [1/x - (3 - 4 e^{-x} + e^{-2x}) / (2 x^2)]`` with ``x = tau / T_c``;
    it rises as ``sqrt(2 sigma^2 tau / (3 T_c))`` for ``tau << T_c``, peaks at
    ``0.6174 sigma`` for ``tau = 1.8926 T_c`` and falls as ``sigma sqrt(2 T_c / tau)`` beyond.
    """
    x = np.asarray(tau_s, dtype=float) / correlation_time_s
    avar = 2.0 * sigma**2 * (1.0 / x - (3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x)) / (2.0 * x * x))
    return np.sqrt(avar)


# --------------------------------------------------------------------------------------------
# Free-inertial drift


@dataclass(frozen=True)
class DriftEnvelope:
    """1-sigma horizontal position error of open-loop strapdown dead reckoning, term by term.

    Every array has shape ``(len(time_s), 2)``: columns are the world x and y axes of a
    vehicle hovering level with yaw 0 (x is also body forward, y body left). All in metres.

    Attributes
    ----------
    time_s : (n,) array
        Time since dead reckoning started [s].
    accel_bias_m : (n, 2) array
        ``0.5 b_a t^2``, b_a the accelerometer bias std (turn-on and in-run) of the axis.
    gyro_bias_m : (n, 2) array
        ``g b_g t^3 / 6``, b_g the gyro bias std of the axis whose tilt moves this one.
    velocity_random_walk_m : (n, 2) array
        ``N_a sqrt(t^3 / 3)``.
    angle_random_walk_m : (n, 2) array
        ``g N_g sqrt(t^5 / 20)``.
    initial_velocity_m : (n, 2) array
        ``sigma_v t``.
    initial_attitude_m : (n, 2) array
        ``g sigma_theta t^2 / 2``.
    total_m : (n, 2) array
        The terms combined in quadrature (they are independent).
    """

    time_s: np.ndarray
    accel_bias_m: np.ndarray
    gyro_bias_m: np.ndarray
    velocity_random_walk_m: np.ndarray
    angle_random_walk_m: np.ndarray
    initial_velocity_m: np.ndarray
    initial_attitude_m: np.ndarray
    total_m: np.ndarray

    #: Names of the separate terms, in the order they are listed above.
    TERMS = (
        "accel_bias_m",
        "gyro_bias_m",
        "velocity_random_walk_m",
        "angle_random_walk_m",
        "initial_velocity_m",
        "initial_attitude_m",
    )

    @property
    def per_axis_m(self) -> np.ndarray:
        """``(n,)`` the larger of the two axes' total 1-sigma [m] (equal for the presets)."""
        return self.total_m.max(axis=1)

    @property
    def horizontal_rms_m(self) -> np.ndarray:
        """``(n,)`` RMS of the horizontal error's length, ``sqrt(sigma_x^2 + sigma_y^2)`` [m]."""
        return np.sqrt(np.sum(self.total_m**2, axis=1))


def free_inertial_drift(
    spec: IMUSpec,
    t_s,
    gravity_mps2: float = 9.81,
    *,
    gyro_turn_on_calibrated: bool = False,
    initial_velocity_std_mps: float = 0.0,
    initial_attitude_std_rad: float = 0.0,
) -> DriftEnvelope:
    """Expected (1-sigma) horizontal position drift of free-inertial dead reckoning [m].

    Open-loop strapdown navigation from a perfectly known start (optionally with an initial
    velocity and attitude error), the vehicle hovering level. This is the classical
    short-time error budget (the bias terms as in e.g. Inside GNSS, "Inertial Error
    Propagation: Understanding Inertial Behavior", 2022,
    https://insidegnss.com/inertial-error-propagation-understanding-inertial-behavior), derived
    below for the error model of :func:`imu_errors`.

    Derivation (frames of :mod:`quadnav.frames`, world z up, body z along the thrust; yaw 0,
    so the body and world horizontal axes coincide):

    * At hover the true specific force is ``f = (0, 0, g)`` in the body frame. The navigator
      computes ``a = R(phi + dphi, theta + dtheta, psi) (f + df) - g e_z``. To first order in
      the small attitude error, the ZYX rotation has ``R[0, 2] = dtheta`` and
      ``R[1, 2] = -dphi``, so the horizontal acceleration error is::

          da_x = df_x + g dtheta        da_y = df_y - g dphi

    * The model identifies Euler-angle rates with body rates (small-angle, see
      :mod:`quadnav.frames`), so the attitude error integrates the gyro error directly:
      ``dphi' = dw_x``, ``dtheta' = dw_y``. The x position therefore reads the x accelerometer
      and the y (pitch) gyro; the y position the y accelerometer and the x (roll) gyro.
    * Position is the double integral of ``da``; for each independent error source:

      - constant accelerometer bias b_a: ``dp = b_a t^2 / 2``;
      - constant gyro bias b_g: ``dtheta = b_g t``, ``dp = g b_g t^3 / 6``;
      - accelerometer white noise of density N_a (velocity random walk):
        ``dp = int_0^t (t - s) n(s) ds``, ``var = N_a^2 t^3 / 3``;
      - gyro white noise of density N_g (angle random walk):
        ``dp = g int_0^t (t - s)^2 / 2 n(s) ds``, ``var = g^2 N_g^2 t^5 / 20``;
      - initial velocity error sigma_v: ``dp = sigma_v t``;
      - initial tilt error sigma_theta: ``dp = g sigma_theta t^2 / 2``.

      They are independent, so the variances add.
    * The bias std combines the turn-on offset (constant per run) and the Gauss-Markov in-run
      bias in quadrature, ``b = sqrt(sigma_to^2 + sigma_b^2)``; the in-run part is treated as a
      random constant over ``t``. That holds for ``t << T_c``; the exact Gauss-Markov variance
      is smaller by the factor ``1 - 4 t / (15 T_c)`` (accelerometer) and ``1 - 3 t / (14 T_c)``
      (gyro) to first order in ``t / T_c``, so this term is slightly conservative.
    * Not modelled: Schuler feedback (periods of 84 min, irrelevant over minutes), Earth
      rotation, scale factor and misalignment, vertical channel, and the vehicle manoeuvring
      (the tilt error couples through the specific force; at hover that is g).

    Parameters
    ----------
    spec : IMUSpec
        The part; SI values come from :meth:`IMUSpec.consts`.
    t_s : float or array_like
        Times since dead reckoning started [s], >= 0.
    gravity_mps2 : float
        Gravity [m/s^2] that the tilt error projects into the horizontal.
    gyro_turn_on_calibrated : bool
        Leave out the gyro turn-on offset (flight software removes it at rest before take-off,
        see ``IMUParams.gyro_turn_on_calibrated``); the in-run bias stays.
    initial_velocity_std_mps : float
        1-sigma horizontal velocity error per axis at the start [m/s].
    initial_attitude_std_rad : float
        1-sigma roll and pitch error at the start [rad].

    Returns
    -------
    DriftEnvelope
        Each term and the total, (n, 2) arrays for the x and y axes [m].
    """
    check_range("gravity_mps2", gravity_mps2, 0.0, 100.0)
    check_nonnegative("initial_velocity_std_mps", initial_velocity_std_mps)
    check_nonnegative("initial_attitude_std_rad", initial_attitude_std_rad)
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(t < 0):
        raise ScenarioError("t_s", "must be finite times >= 0 [s] (a number or a 1-D array)")
    c = spec.consts()
    g = float(gravity_mps2)
    tt = t[:, np.newaxis]  # (n, 1) against the (2,) per-axis figures
    b_a = np.hypot(c.accel_turn_on_std_mps2[:2], c.accel_bias_std_mps2)  # accel x, y
    gyro_on = np.zeros(3) if gyro_turn_on_calibrated else c.gyro_turn_on_std_radps
    b_g = np.hypot(gyro_on, c.gyro_bias_std_radps)
    # Position x is moved by the pitch (y) gyro, position y by the roll (x) gyro.
    b_g_for_axis = b_g[[1, 0]]
    ones = np.ones(2)
    terms = {
        "accel_bias_m": 0.5 * b_a * tt**2,
        "gyro_bias_m": g * b_g_for_axis * tt**3 / 6.0,
        "velocity_random_walk_m": c.accel_noise_density_mps2_rthz * np.sqrt(tt**3 / 3.0) * ones,
        "angle_random_walk_m": g * c.gyro_noise_density_radps_rthz * np.sqrt(tt**5 / 20.0) * ones,
        "initial_velocity_m": initial_velocity_std_mps * tt * ones,
        "initial_attitude_m": 0.5 * g * initial_attitude_std_rad * tt**2 * ones,
    }
    total = np.sqrt(sum(v**2 for v in terms.values()))
    return DriftEnvelope(time_s=t, total_m=total, **terms)
