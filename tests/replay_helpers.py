"""Synthetic flight logs for the replay's tests: a vehicle flying a horizontal circle.

:func:`make_circle_log` builds a :class:`quadnav.logs.FlightLog` whose sensors are exact up to
the white noise it adds, so that a replay of it has a known truth (:func:`circle_truth`).

Conventions (those of :mod:`quadnav.logs.flightlog` and :mod:`quadnav.frames`): world ENU
(x east, y north, z up) [m]; body FLU (x forward, y left, z up); attitude quadnav's ZYX Euler
``(roll, pitch, yaw)`` [rad], ``R_body_to_world = Rz(yaw) Ry(pitch) Rx(roll)``, yaw from east,
anticlockwise. The vehicle flies anticlockwise (seen from above) with its nose along the
velocity, so ``yaw = omega t + pi/2`` with ``omega = speed / radius`` [rad/s].

* Specific force: ``f_body = R^T (a - g_vec)`` with ``g_vec = (0, 0, -g)``, ``a`` the
  centripetal acceleration ``-omega^2 (p - centre)`` [m/s^2] (the accelerometer reads +g up at
  rest).
* Rate: the body turns about the world's vertical at ``omega``, so ``omega_body = R^T (0, 0,
  omega)``; level (``banked=False``) that is ``(0, 0, omega)``.
* ``banked=True`` (default): a coordinated turn, as a quadrotor flies it (its specific force is
  along the thrust): roll ``phi = -atan(omega^2 r / g)`` (left side down in FLU), pitch 0,
  so ``f_body = (0, 0, sqrt(g^2 + (omega^2 r)^2))`` and ``omega_body = omega (0, sin phi,
  cos phi)``.
"""

from __future__ import annotations

import math

import numpy as np

from quadnav.frames import rotation_body_to_world
from quadnav.logs.flightlog import FIX_3D, FlightLog, GnssFixes, ImuSamples, nav_track

#: Standard gravity [m/s^2] (the log convention's +g at rest).
GRAVITY_MPS2 = 9.80665


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.mod(a + math.pi, 2.0 * math.pi) - math.pi


def circle_truth(
    time_s: np.ndarray,
    radius_m: float = 20.0,
    speed_mps: float = 5.0,
    altitude_m: float = 10.0,
    banked: bool = True,
    gravity_mps2: float = GRAVITY_MPS2,
) -> dict[str, np.ndarray]:
    """The circle's exact motion at ``time_s`` (N,) [s] (module docstring).

    Starts at the world origin at ``altitude_m`` heading north (the centre is ``radius_m``
    west). Returns ``pos``, ``vel``, ``acc`` (N, 3) [m, m/s, m/s^2, ENU], ``euler`` (N, 3)
    [rad] (yaw wrapped to [-pi, pi)), ``f_body`` (N, 3) [m/s^2, FLU], ``omega_body`` (N, 3)
    [rad/s, FLU] and ``R`` (N, 3, 3) body to world.
    """
    t = np.asarray(time_s, dtype=float)
    w = speed_mps / radius_m
    th = w * t
    centre = np.array([-radius_m, 0.0, altitude_m])
    rel = radius_m * np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=1)
    pos = centre + rel
    vel = speed_mps * np.stack([-np.sin(th), np.cos(th), np.zeros_like(th)], axis=1)
    acc = -(w**2) * rel
    roll = -math.atan(w * w * radius_m / gravity_mps2) if banked else 0.0
    euler = np.stack([np.full_like(t, roll), np.zeros_like(t), _wrap(th + math.pi / 2)], axis=1)
    R = np.stack([rotation_body_to_world(*e) for e in euler])
    g_vec = np.array([0.0, 0.0, -gravity_mps2])
    f_body = np.einsum("nji,nj->ni", R, acc - g_vec)  # R^T (a - g_vec)
    omega_body = np.einsum("nji,j->ni", R, np.array([0.0, 0.0, w]))  # R^T (0, 0, omega)
    return {
        "pos": pos,
        "vel": vel,
        "acc": acc,
        "euler": euler,
        "f_body": f_body,
        "omega_body": omega_body,
        "R": R,
    }


def make_circle_log(
    seed: int = 0,
    duration_s: float = 60.0,
    rate_hz: float = 50.0,
    *,
    radius_m: float = 20.0,
    speed_mps: float = 5.0,
    altitude_m: float = 10.0,
    banked: bool = True,
    accel_noise_mps2: float = 0.05,
    gyro_noise_radps: float = 0.002,
    accel_bias_mps2=(0.0, 0.0, 0.0),
    gyro_bias_radps=(0.0, 0.0, 0.0),
    gnss_rate_hz: float = 5.0,
    gnss_std_h_m: float = 1.0,
    gnss_std_v_m: float = 1.0,
    gnss_vel_std_mps: float = 0.3,
    attitude_rate_hz: float = 10.0,
    estimate: bool = True,
    path: str = "synthetic-circle.csv",
) -> FlightLog:
    """A ``duration_s`` [s] log of the circle of :func:`circle_truth`.

    * IMU ``"IMU"`` at ``rate_hz`` [Hz] from t = 0 (``"sample"`` readings): the exact specific
      force and rate plus white noise of ``accel_noise_mps2`` [m/s^2] and ``gyro_noise_radps``
      [rad/s] per sample (densities ``std / sqrt(rate_hz)``), plus constant biases.
    * GNSS at ``gnss_rate_hz`` from ``1 / gnss_rate_hz``: 3D fixes of 12 satellites, position
      with white errors ``gnss_std_h_m`` per horizontal axis and ``gnss_std_v_m`` vertical,
      velocity with ``gnss_vel_std_mps``; each fix reports those as its ``eph``/``epv``/speed
      accuracy (the receiver tells the truth about itself). No latency (``gnss_delay_s = 0``).
    * ``attitude`` (``"ATT"``, the AHRS) at ``attitude_rate_hz``: the true attitude.
    * ``estimate`` (``"EKF"``, the autopilot's own solution) at the same rate when asked: the
      true position with 0.2 m, velocity with 0.05 m/s white errors, the true attitude.

    ``path`` is the log's name (give one with ``$`` or ``<`` to check that a figure does not
    read it as mathtext and a page escapes it). Seeded by ``seed``.
    """
    rng = np.random.default_rng(seed)
    n = int(math.floor(duration_s * rate_hz + 1e-9)) + 1
    t = np.arange(n) / rate_hz
    tr = circle_truth(t, radius_m, speed_mps, altitude_m, banked)
    acc = tr["f_body"] + np.asarray(accel_bias_mps2, dtype=float)
    acc = acc + accel_noise_mps2 * rng.standard_normal((n, 3))
    gyr = tr["omega_body"] + np.asarray(gyro_bias_radps, dtype=float)
    gyr = gyr + gyro_noise_radps * rng.standard_normal((n, 3))
    imu = ImuSamples(t, acc, gyr, name="IMU", kind="sample")

    tg = np.arange(1, int(math.floor(duration_s * gnss_rate_hz + 1e-9)) + 1) / gnss_rate_hz
    gt = circle_truth(tg, radius_m, speed_mps, altitude_m, banked)
    m = tg.size
    std = np.array([gnss_std_h_m, gnss_std_h_m, gnss_std_v_m])
    fixes = GnssFixes(
        time_s=tg,
        pos_world_m=gt["pos"] + std * rng.standard_normal((m, 3)),
        lla=np.full((m, 3), np.nan),
        vel_world_mps=gt["vel"] + gnss_vel_std_mps * rng.standard_normal((m, 3)),
        fix_type=np.full(m, float(FIX_3D)),
        num_sats=np.full(m, 12.0),
        hdop=np.full(m, 0.8),
        vdop=np.full(m, 1.2),
        eph_m=np.full(m, gnss_std_h_m),
        epv_m=np.full(m, gnss_std_v_m),
        speed_accuracy_mps=np.full(m, gnss_vel_std_mps),
        name="GPS",
    )

    ta = np.arange(0, int(math.floor(duration_s * attitude_rate_hz + 1e-9)) + 1)
    ta = ta / attitude_rate_hz
    at = circle_truth(ta, radius_m, speed_mps, altitude_m, banked)
    attitude = nav_track(ta, euler=at["euler"], name="ATT")
    est = None
    if estimate:
        k = ta.size
        est = nav_track(
            ta,
            pos=at["pos"] + 0.2 * rng.standard_normal((k, 3)),
            vel=at["vel"] + 0.05 * rng.standard_normal((k, 3)),
            euler=at["euler"],
            name="EKF",
        )
    meta = {
        "synthetic": "circle",
        "radius_m": radius_m,
        "speed_mps": speed_mps,
        "banked": banked,
        "seed": seed,
    }
    return FlightLog(
        path=path,
        format="csv:synthetic-circle",
        imu=(imu,),
        gnss=fixes,
        attitude=attitude,
        estimate=est,
        origin=None,
        gnss_delay_s=0.0,
        metadata=meta,
    )
