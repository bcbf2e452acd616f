"""The IMU's noise as the log shows it, not as a datasheet guesses it.

A replay's filters are only as consistent as the noise figures they are given. Two segments of
a log say something about the IMU:

* **At rest** (before arming: the vehicle still on the ground), the readings are the sensor's
  own noise plus a constant bias. Their overlapping Allan deviation
  (:func:`quadnav.sensors.imu.allan_deviation`) gives the white-noise density ``N`` from the
  ``-1/2`` slope, ``sigma(tau) = N / sqrt(tau)`` (IEEE Std 952-1997, Annex C), and the bias
  instability from the curve's floor.
* **In flight**, the airframe shakes the IMU: propellers and motors put metres per second
  squared of vibration into an accelerometer whose datasheet noise is a few milli-g, and what
  the logger keeps (a low-pass filtered reading every 20 ms on ArduPilot) aliases it into the
  filter's band. Its effect on the filter is that of white noise of density
  ``N_air = std(r) / sqrt(rate)``, where ``r`` is what is left of each reading after the
  motion: the reading minus its centred moving mean over :data:`MOTION_WINDOW_S` (the vehicle's
  own manoeuvres are slower than that; the residual of a 0.25 s mean keeps the vibration and
  the sensor noise, and takes a small part of the fastest manoeuvres with them, so ``N_air``
  errs on the large side).

:func:`imu_noise_from_log` combines them per sensor: the larger of the two densities (the
filter must cover the vibration when it flies), the bias figures from the rest segment, and
records which figure came from where, for the replay's summary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..logs.flightlog import after_gap, mask_runs
from ..navigation.fused import FusedSensorNoise
from ..sensors.imu import allan_deviation

#: Length of the moving mean that separates motion from vibration [s].
MOTION_WINDOW_S = 0.25
#: Shortest still segment from which the Allan deviation is read [s].
MIN_STILL_S = 5.0
#: Window of the still detector [s] and its thresholds: the gyro's standard deviation in a
#: window, and the accelerometer norm's deviation from its median (a vehicle at rest on the
#: ground; props idle or off).
STILL_WINDOW_S = 1.0
STILL_GYRO_STD_RADPS = 0.02
STILL_ACCEL_STD_MPS2 = 0.15
#: Window over which the logged gyro is integrated against the log's attitude [s].
GYRO_CHECK_S = 5.0
#: Window over which the logged specific force is integrated against the GNSS velocity [s].
ACCEL_CHECK_S = 5.0


#: The figures of :class:`NoiseFigures`, each with a source.
FIGURES = (
    "accel_noise_density",
    "gyro_noise_density",
    "accel_bias_random_walk",
    "gyro_bias_random_walk",
    "initial_accel_bias_std_mps2",
    "initial_gyro_bias_std_radps",
)


@dataclass(frozen=True)
class NoiseFigures:
    """An IMU's noise as the filter is told it, with where each figure came from.

    Densities per axis (the worst axis): ``accel_noise_density`` [m/s^2/sqrt(Hz)],
    ``gyro_noise_density`` [rad/s/sqrt(Hz)]; bias random walks [unit/sqrt(s)]; initial bias
    standard deviations [unit]. ``sources`` names the origin of each figure: ``"rest"`` (Allan
    deviation of the still segment), ``"flight"`` (the vibration residual in flight),
    ``"preset:<name>"`` or ``"user"``.
    """

    accel_noise_density: float
    gyro_noise_density: float
    accel_bias_random_walk: float
    gyro_bias_random_walk: float
    initial_accel_bias_std_mps2: float
    initial_gyro_bias_std_radps: float
    sources: dict
    details: dict

    def fused(self) -> FusedSensorNoise:
        """The figures as the fused filters take them."""
        return FusedSensorNoise(
            accel_noise_density=float(self.accel_noise_density),
            gyro_noise_density=float(self.gyro_noise_density),
            accel_bias_random_walk=float(self.accel_bias_random_walk),
            gyro_bias_random_walk=float(self.gyro_bias_random_walk),
            initial_accel_bias_std_mps2=(float(self.initial_accel_bias_std_mps2),) * 3,
            initial_gyro_bias_std_radps=(float(self.initial_gyro_bias_std_radps),) * 3,
        )

    def summary(self) -> dict:
        """JSON-able: each figure with its source."""
        out = {}
        for name in FIGURES:
            out[name] = {"value": float(getattr(self, name)), "source": self.sources[name]}
        out["details"] = self.details
        return out


def still_segments(
    time_s: np.ndarray, accel: np.ndarray, gyro: np.ndarray, min_s: float = MIN_STILL_S
) -> list[tuple[int, int]]:
    """Index ranges ``[i0, i1)`` where the IMU is at rest for at least ``min_s`` seconds.

    A sample is still when, over the :data:`STILL_WINDOW_S` window centred on it, every gyro
    axis varies by less than :data:`STILL_GYRO_STD_RADPS` and the accelerometer's norm by less
    than :data:`STILL_ACCEL_STD_MPS2`, and the norm is within 0.5 m/s^2 of gravity; gaps in the
    time stamps end a segment.
    """
    n = time_s.size
    if n < 10:
        return []
    rate = 1.0 / float(np.median(np.diff(time_s)))
    w = max(int(round(STILL_WINDOW_S * rate)), 3)
    norm = np.linalg.norm(accel, axis=1)
    g_std = np.max(np.stack([_moving_std(gyro[:, j], w) for j in range(3)]), axis=0)
    a_std = _moving_std(norm, w)
    still = (g_std < STILL_GYRO_STD_RADPS) & (a_std < STILL_ACCEL_STD_MPS2)
    still &= np.abs(norm - 9.80665) < 0.5
    out = [(i, j) for i, j in mask_runs(still, after_gap(time_s))
           if time_s[j - 1] - time_s[i] >= min_s]  # fmt: skip
    return out


def _moving_std(x: np.ndarray, w: int) -> np.ndarray:
    """Centred moving standard deviation over ``w`` samples (edges use what is there)."""
    k = np.ones(w) / w
    m = np.convolve(x, k, mode="same")
    m2 = np.convolve(x * x, k, mode="same")
    return np.sqrt(np.maximum(m2 - m * m, 0.0))


def _moving_mean(x: np.ndarray, w: int) -> np.ndarray:
    k = np.ones(w) / w
    return np.convolve(x, k, mode="same")


def allan_figures(x: np.ndarray, rate_hz: float) -> dict:
    """White-noise density and bias instability of a rest segment (n, 3), worst axis.

    ``N``: the Allan deviation at the shortest averaging times where white noise dominates,
    read as ``sigma(tau) sqrt(tau)`` at ``tau`` = 10 samples (median over the axes' worst);
    bias instability ``B``: the curve's minimum divided by 0.664 (IEEE Std 952, the flicker
    floor); ``tau_min`` where it is. The in-run bias is then modelled as the filters do, a
    first-order Gauss-Markov process whose Allan deviation peaks at ``0.6174 sigma`` at
    ``tau = 1.89 T_c`` (:func:`quadnav.sensors.imu.gauss_markov_allan_deviation`), i.e.
    ``sigma = min / 0.6174`` and ``T_c = tau_min / 1.89``, whose driving density
    ``sqrt(2 sigma^2 / T_c)`` is the random walk the filters use.
    """
    n = x.shape[0]
    m_max = n // 2
    taus = np.unique(np.rint(np.geomspace(1, max(m_max, 2), 30)).astype(int)) / rate_hz
    taus = taus[taus * rate_hz <= m_max]
    tau, adev = allan_deviation(x - x.mean(axis=0), rate_hz, taus)
    i10 = int(np.argmin(np.abs(tau - 10.0 / rate_hz)))
    density = float(np.max(adev[i10] * math.sqrt(tau[i10])))
    worst = np.argmax(adev[-1])
    j = int(np.argmin(adev[:, worst]))
    floor = float(adev[j, worst])
    sigma = floor / 0.6174
    tc = max(float(tau[j]) / 1.89, 1.0 / rate_hz)
    return {
        "noise_density": density,
        "bias_instability": floor / 0.664,
        "bias_sigma": sigma,
        "bias_correlation_time_s": tc,
        "bias_random_walk": math.sqrt(2.0 * sigma * sigma / tc),
        "tau_floor_s": float(tau[j]),
        "segment_s": n / rate_hz,
    }


def flight_density(x: np.ndarray, rate_hz: float, mask: np.ndarray) -> float:
    """Effective white-noise density of the vibration in flight, worst axis
    [unit/sqrt(Hz)]: ``std(x - moving_mean(x)) / sqrt(rate)`` over the samples in ``mask``."""
    w = max(int(round(MOTION_WINDOW_S * rate_hz)) | 1, 3)
    worst = 0.0
    for j in range(x.shape[1]):
        r = x[:, j] - _moving_mean(x[:, j], w)
        # The moving mean takes 1/w of each sample's own noise with it: undo that shrinkage.
        s = float(np.std(r[mask])) / math.sqrt(1.0 - 1.0 / w)
        worst = max(worst, s)
    return worst / math.sqrt(rate_hz)


def gyro_density_from_attitude(imu, attitude, mask: np.ndarray, tau_s: float = GYRO_CHECK_S):
    """Effective angle random walk of the logged gyro in flight [rad/s/sqrt(Hz)], measured
    against the log's own attitude estimate (the autopilot's AHRS, which ran on the full-rate
    gyro): over consecutive windows of ``tau_s`` in flight, the logged rates are integrated
    from the AHRS attitude at the window's start, and the rotation between the result and the
    AHRS at its end is the integration error. White rate noise of density ``N`` gives an error
    of ``N sqrt(tau)`` per axis, so ``N = rms(error) / sqrt(tau)`` (worst axis). A log keeps
    one filtered reading every 20 ms (ArduPilot) of a gyro sampled at 1 kHz on board, so the
    rotation it misses between readings is a large part of what this measures. Returns NaN
    without an attitude track or enough flight.
    """
    from scipy.spatial.transform import Rotation

    if attitude is None or not np.isfinite(attitude.euler_rad).any():
        return math.nan
    t, w = imu.time_s, imu.gyro_body_radps
    ok = np.isfinite(attitude.euler_rad).all(axis=1)
    ta, ea = attitude.time_s[ok], np.unwrap(attitude.euler_rad[ok], axis=0)
    errs = []
    i = 0
    n = t.size
    while i < n - 1:
        j = int(np.searchsorted(t, t[i] + tau_s))
        if j >= n or not mask[i : j + 1].all() or t[i] < ta[0] or t[j] > ta[-1]:
            i = max(j, i + 1)
            continue
        e0 = [np.interp(t[i], ta, ea[:, c]) for c in range(3)]
        e1 = [np.interp(t[j], ta, ea[:, c]) for c in range(3)]
        q = Rotation.from_euler("ZYX", [e0[2], e0[1], e0[0]]).as_quat(scalar_first=True)
        dts = np.diff(t[i : j + 1])
        steps = Rotation.from_rotvec(0.5 * (w[i:j] + w[i + 1 : j + 1]) * dts[:, None])
        q = _chain(tuple(q), steps.as_quat(scalar_first=True))
        R = Rotation.from_quat(q, scalar_first=True)
        R1 = Rotation.from_euler("ZYX", [e1[2], e1[1], e1[0]])
        errs.append((R1.inv() * R).as_rotvec())
        i = j
    if len(errs) < 3:
        return math.nan
    rms = np.sqrt(np.mean(np.square(errs), axis=0))
    return float(np.max(rms) / math.sqrt(tau_s))


def accel_density_from_gnss(
    imu,
    attitude,
    gnss,
    delay_s: float,
    mask: np.ndarray,
    tau_s: float = ACCEL_CHECK_S,
    gravity: float = 9.80665,
) -> float:
    """Effective accelerometer noise density in flight [m/s^2/sqrt(Hz)], measured against the
    receiver's velocity: over consecutive windows of ``tau_s`` between two fixes with
    velocity, the specific force rotated by the autopilot's attitude and with gravity added
    is integrated (trapezoids) and compared with the change of the GNSS velocity. White
    acceleration noise of density ``N`` gives a per-axis error variance ``N^2 tau``; the two
    fixes add ``2 sigma_v^2`` (their speed accuracy, or 0.3 m/s), which is removed:
    ``N^2 = (mean(e^2) - 2 sigma_v^2) / tau`` (worst horizontal axis). The autopilot's own
    attitude error is part of what is measured, as it would be of the filter's. NaN without
    an attitude, velocity fixes or enough flight.
    """
    from scipy.spatial.transform import Rotation

    if attitude is None or gnss is None or not np.isfinite(gnss.vel_world_mps).any():
        return math.nan
    ok = np.isfinite(attitude.euler_rad).all(axis=1)
    ta, ea = attitude.time_s[ok], np.unwrap(attitude.euler_rad[ok], axis=0)
    t, f = imu.time_s, imu.accel_body_mps2
    e = np.stack([np.interp(t, ta, ea[:, c]) for c in range(3)], axis=1)
    acc = Rotation.from_euler("ZYX", e[:, ::-1]).apply(f)
    acc[:, 2] -= gravity
    cum = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (acc[1:] + acc[:-1]) * np.diff(t)[:, None], axis=0)]
    )
    tv = gnss.time_s - delay_s
    good = np.isfinite(gnss.vel_world_mps).all(axis=1) & (gnss.fix_type >= 3)
    sv = np.where(np.isfinite(gnss.speed_accuracy_mps), gnss.speed_accuracy_mps, 0.3)
    errs, var_fix = [], []
    i = int(np.argmax(good)) if good.any() else tv.size
    while i < tv.size:
        j = int(np.searchsorted(tv, tv[i] + tau_s))
        if j >= tv.size:
            break
        lo, hi = np.searchsorted(t, [tv[i], tv[j]])
        if (
            good[i]
            and good[j]
            and ta[0] <= tv[i]
            and tv[j] <= ta[-1]
            and hi < t.size
            and mask[lo : hi + 1].all()
        ):
            dv_ins = np.array(
                [np.interp(tv[j], t, cum[:, c]) - np.interp(tv[i], t, cum[:, c]) for c in range(3)]
            )
            errs.append(dv_ins - (gnss.vel_world_mps[j] - gnss.vel_world_mps[i]))
            var_fix.append(sv[i] ** 2 + sv[j] ** 2)
        i = j
    if len(errs) < 3:
        return math.nan
    ms = np.mean(np.square(errs), axis=0)[:2] - np.mean(var_fix)
    return float(math.sqrt(max(float(np.max(ms)), 0.0) / tau_s))


def _chain(q: tuple, steps: np.ndarray) -> np.ndarray:
    """``q * steps[0] * steps[1] * ...`` of scalar-first unit quaternions (body-frame
    increments applied in order), in plain floats: a Python loop of scipy ``Rotation``
    products costs 100 times more."""
    w, x, y, z = q
    for b0, b1, b2, b3 in steps.tolist():
        w, x, y, z = (
            w * b0 - x * b1 - y * b2 - z * b3,
            w * b1 + x * b0 + y * b3 - z * b2,
            w * b2 - x * b3 + y * b0 + z * b1,
            w * b3 + x * b2 - y * b1 + z * b0,
        )
    return np.array([w, x, y, z])


def airborne_mask(time_s: np.ndarray, accel: np.ndarray, gyro: np.ndarray, still) -> np.ndarray:
    """Samples not in a still segment (and not within 2 s of one: take-off and landing)."""
    n = time_s.size
    mask = np.ones(n, dtype=bool)
    for i0, i1 in still:
        t0, t1 = time_s[i0] - 2.0, time_s[i1 - 1] + 2.0
        mask &= ~((time_s >= t0) & (time_s <= t1))
    return mask


def imu_noise_from_log(
    imu,
    fallback: FusedSensorNoise,
    fallback_name: str,
    attitude=None,
    gnss=None,
    gnss_delay_s: float = 0.0,
) -> NoiseFigures:
    """Noise figures of a logged IMU (:class:`quadnav.logs.ImuSamples`).

    White noise: the larger of the rest segment's Allan density and the flight's vibration
    density. Bias random walks and initial bias: from the rest segment's Allan floor when the
    log has a still segment of :data:`MIN_STILL_S` or more, else from ``fallback`` (named
    ``fallback_name``); the initial accelerometer bias is at least the fallback's, since a few
    seconds at rest cannot separate a bias from a tilt.
    """
    t, a, g = imu.time_s, imu.accel_body_mps2, imu.gyro_body_radps
    rate = imu.rate_hz
    still = still_segments(t, a, g)
    src = {}
    det: dict = {
        "rate_hz": rate,
        "still_segments_s": [[float(t[i]), float(t[j - 1])] for i, j in still],
    }
    fb = f"preset:{fallback_name}"
    vals = {
        "accel_noise_density": fallback.accel_noise_density,
        "gyro_noise_density": fallback.gyro_noise_density,
        "accel_bias_random_walk": fallback.accel_bias_random_walk,
        "gyro_bias_random_walk": fallback.gyro_bias_random_walk,
        "initial_accel_bias_std_mps2": max(fallback.initial_accel_bias_std_mps2),
        "initial_gyro_bias_std_radps": max(fallback.initial_gyro_bias_std_radps),
    }
    src = dict.fromkeys(vals, fb)
    if still:
        i0, i1 = max(still, key=lambda s: s[1] - s[0])
        fa = allan_figures(a[i0:i1], rate)
        fg = allan_figures(g[i0:i1], rate)
        det["rest_accel"], det["rest_gyro"] = fa, fg
        vals["accel_noise_density"] = fa["noise_density"]
        vals["gyro_noise_density"] = fg["noise_density"]
        vals["accel_bias_random_walk"] = fa["bias_random_walk"]
        vals["gyro_bias_random_walk"] = fg["bias_random_walk"]
        # A gyro at rest shows its bias: the prior is the scatter of the segment's mean
        # from run to run, at least the Allan floor's sigma.
        vals["initial_gyro_bias_std_radps"] = max(fg["bias_sigma"], 1e-4)
        for k in (
            "accel_noise_density",
            "gyro_noise_density",
            "accel_bias_random_walk",
            "gyro_bias_random_walk",
            "initial_gyro_bias_std_radps",
        ):
            src[k] = "rest"
    air = airborne_mask(t, a, g, still)
    if air.sum() > 10 * rate:
        na = flight_density(a, rate, air)
        det["flight_accel_density"] = na
        # Reported beside it, not used: the same figure measured through the GNSS velocity,
        # which also carries the AHRS's attitude error and the fixes' lag (3x larger on the
        # ArduCopter log; docs/real-flights.md).
        det["flight_accel_vs_gnss_density"] = accel_density_from_gnss(
            imu, attitude, gnss, gnss_delay_s, air
        )
        det["flight_gyro_residual_density"] = flight_density(g, rate, air)
        det["flight_s"] = float(air.sum() / rate)
        if na > vals["accel_noise_density"]:
            vals["accel_noise_density"], src["accel_noise_density"] = na, "flight"
        ng = gyro_density_from_attitude(imu, attitude, air)
        det["flight_gyro_vs_attitude_density"] = ng
        if ng > vals["gyro_noise_density"]:
            vals["gyro_noise_density"], src["gyro_noise_density"] = ng, "flight-vs-attitude"
    return NoiseFigures(**vals, sources=src, details=det)
