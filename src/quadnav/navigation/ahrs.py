"""An attitude and heading reference system on the IMU: a GNSS-aided complementary filter.

The paper's UKF takes its attitude from a "gyro" that reads Euler angles. A real vehicle has no
such sensor: it integrates the gyro's body rates and keeps roll and pitch from drifting with
the accelerometer. This module is that AHRS: the nonlinear complementary filter of Mahony,
Hamel and Pflimlin ("Nonlinear complementary filters on the special orthogonal group", IEEE
TAC 53(5), 2008) with its tilt error measured as ArduPilot's DCM does it (``AP_AHRS_DCM``'s
drift correction): over a window of GNSS fixes (the loop takes the last ten, 1 s at 10 Hz:
over one interval the fixes' velocity noise would dominate), the specific force rotated by
the estimate and integrated, ``dv_imu = sum(R_hat f dt)``, is compared with the GNSS velocity
change ``dv_gnss`` over the window ``T``. A tilt error ``eps`` (a small world-frame rotation,
``R_hat = (I + [eps]x) R``) adds ``eps x (g e_z) T = g T (eps_y, -eps_x, 0)`` to ``dv_imu``,
so with ``delta = dv_gnss - (dv_imu - g e_z T)``

    eps_x = delta_y / (g T),   eps_y = -delta_x / (g T),

and the correction is ``e = -eps = e_z x delta / (g T)`` (world frame). Both
sides cover the same interval, so a manoeuvre leaves nothing in it: comparing the specific force
with a GNSS acceleration instead (PX4's ``ATT_ACC_COMP``) lags the manoeuvre, and a 9 m/s^2
corner then reads as a tilt of up to half a radian for a tenth of a second, which the filter
turns into a tilt error and a false gyro bias. Per IMU sample of ``f`` and rate ``w`` (body,
FLU) over ``dt``, with the latest correction held between GNSS epochs:

* ``e_b = R_hat^T e``, ``w_c = w - b_hat + Kp e_b`` and ``b_hat <- b_hat - Ki e_b dt``;
* ``q <- q (x) exp(w_c dt / 2)`` (the exact exponential), normalised.

Without GNSS the accelerometer cannot tell the vehicle's acceleration from a tilt (a 10 m/s
stop pulls a gravity reference by about ``Kp dv / g`` = 0.2 rad at Kp = 0.2 /s): the AHRS then
integrates the gyro alone, with the bias it has learnt; that is the attitude the paper's
accelerometer mode rotates its readings by. It levels at rest from the first sample.

The tilt it converges to is the one at which the rotated specific force has no horizontal
mean: an accelerometer bias ``b`` tilts it by ``b / g``, exactly the tilt at which the bias
cancels in the strapdown's horizontal acceleration. Yaw is not observed (no magnetometer is
fused here): it is the gyro's integral from the initial heading, and the bias along the
vertical is not learnt in level flight.

:func:`ahrs_attitude_std` is the filter's steady-state error per axis (a Lyapunov equation on
the linearised error), from which the UKF's attitude noise is derived.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit_inline
from .rotations import _rot_angles


@jit_inline
def quat_from_euler(phi: float, theta: float, psi: float, q: np.ndarray) -> None:
    """``q`` (w, x, y, z), body to world, of the ZYX Euler angles ``R = Rz(psi) Ry(theta)
    Rx(phi)`` [rad]."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy


@jit_inline
def quat_matrix(q: np.ndarray) -> tuple:
    """The rotation (body to world) of a unit quaternion ``q`` (w, x, y, z), row-major 9-tuple."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return (
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )


@jit_inline
def quat_euler(q: np.ndarray) -> tuple:
    """ZYX Euler angles ``(roll, pitch, yaw)`` [rad] of ``q``; yaw wrapped to [-pi, pi)."""
    return _rot_angles(quat_matrix(q))


@jit_inline
def ahrs_align(f: np.ndarray, psi: float, q: np.ndarray, bias: np.ndarray) -> None:
    """Level from one specific-force sample ``f`` [m/s^2, body] at rest (``roll = atan2(f_y,
    f_z)``, ``pitch = atan2(-f_x, hypot(f_y, f_z))``), heading ``psi`` [rad] given; bias 0."""
    phi = math.atan2(f[1], f[2])
    theta = math.atan2(-f[0], math.hypot(f[1], f[2]))
    quat_from_euler(phi, theta, psi, q)
    for j in range(3):
        bias[j] = 0.0


@jit_inline
def ahrs_step(
    q: np.ndarray, bias: np.ndarray, f: np.ndarray, w: np.ndarray, e_world: np.ndarray,
    correct: bool, dt: float, kp: float, ki: float, dv: np.ndarray, inc: np.ndarray,
) -> None:  # fmt: skip
    """One AHRS step (module docstring) on ``q`` and ``bias`` [rad/s] in place for the IMU
    sample ``f`` [m/s^2], ``w`` [rad/s] (body) over ``dt`` [s]: the sample's ``R_hat f dt``
    goes into ``inc`` and is added to ``dv`` [m/s, world] (the interval's integral), then the
    attitude advances with the tilt correction ``e_world`` [rad, world] when ``correct``, by
    the gyro alone otherwise."""
    R = quat_matrix(q)
    for i in range(3):
        inc[i] = (R[3 * i] * f[0] + R[3 * i + 1] * f[1] + R[3 * i + 2] * f[2]) * dt
        dv[i] += inc[i]
    ex = ey = ez = 0.0
    if correct:  # e_b = R^T e_world
        ex = R[0] * e_world[0] + R[3] * e_world[1] + R[6] * e_world[2]
        ey = R[1] * e_world[0] + R[4] * e_world[1] + R[7] * e_world[2]
        ez = R[2] * e_world[0] + R[5] * e_world[1] + R[8] * e_world[2]
    wx = w[0] - bias[0] + kp * ex
    wy = w[1] - bias[1] + kp * ey
    wz = w[2] - bias[2] + kp * ez
    bias[0] -= ki * ex * dt
    bias[1] -= ki * ey * dt
    bias[2] -= ki * ez * dt
    # q <- q (x) exp(w dt / 2)
    ang = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
    if ang > 1e-12:
        s = math.sin(0.5 * ang) / (ang / dt)
        c = math.cos(0.5 * ang)
    else:
        s, c = 0.5 * dt, 1.0
    dx, dy, dz = wx * s, wy * s, wz * s
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    n0 = q0 * c - q1 * dx - q2 * dy - q3 * dz
    n1 = q0 * dx + q1 * c + q2 * dz - q3 * dy
    n2 = q0 * dy - q1 * dz + q2 * c + q3 * dx
    n3 = q0 * dz + q1 * dy - q2 * dx + q3 * c
    inv = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
    q[0], q[1], q[2], q[3] = n0 * inv, n1 * inv, n2 * inv, n3 * inv


@jit_inline
def gnss_tilt_error(
    dv_imu: np.ndarray, dv_gnss: np.ndarray, interval: float, g: float, e_world: np.ndarray
) -> None:
    """The correction ``e = e_z x delta / (g T)`` [rad, world] into ``e_world`` from one GNSS
    interval ``T`` = ``interval`` [s]: ``delta = dv_gnss - (dv_imu - g e_z T)``, the GNSS
    velocity change [m/s] less the specific force the estimate rotated and integrated, gravity
    taken out (module docstring)."""
    dx = dv_gnss[0] - dv_imu[0]
    dy = dv_gnss[1] - dv_imu[1]
    k = 1.0 / (g * interval)
    e_world[0] = -dy * k
    e_world[1] = dx * k
    e_world[2] = 0.0


def tilt_noise_variance(
    kp: float, ki: float, gyro_density: float, tilt_density: float, bias_std: float,
    bias_time_s: float,
) -> float:  # fmt: skip
    """Steady-state variance [rad^2] of one tilt axis' error from the sensors' noise.

    Linearised per axis, with tilt error ``t = theta_hat - theta``, bias estimate ``c`` and the
    gyro's Gauss-Markov in-run bias ``b`` (correlation time ``T``, stationary std ``sigma_b``):

        t' = -Kp t - c + b + n_g + Kp n_t,   c' = Ki t - Ki n_t,   b' = -b / T + w_b

    with white gyro noise ``n_g`` of density ``gyro_density`` [rad/s/sqrt(Hz)], the
    accelerometer's tilt noise ``n_t`` of density ``tilt_density`` = accelerometer density / g
    [rad/sqrt(Hz)] and ``w_b`` of intensity ``2 sigma_b^2 / T``. The stationary covariance
    solves ``A P + P A^T + Q = 0``. With a random-walk bias (``T`` large) it tends to
    ``[N_g^2 + (Kp^2 + Ki) N_t^2 + q_b / Ki] / (2 Kp)``; with ``Ki = 0`` the bias state drops
    out and the bias acts as ``b / Kp``.
    """
    from scipy.linalg import solve_continuous_lyapunov

    qb = 2.0 * bias_std**2 / bias_time_s
    if ki > 0.0:
        A = np.array([[-kp, -1.0, 1.0], [ki, 0.0, 0.0], [0.0, 0.0, -1.0 / bias_time_s]])
        B = np.array([[1.0, kp, 0.0], [0.0, -ki, 0.0], [0.0, 0.0, 1.0]])
    else:
        A = np.array([[-kp, 1.0], [0.0, -1.0 / bias_time_s]])
        B = np.array([[1.0, kp, 0.0], [0.0, 0.0, 1.0]])
    Q = B @ np.diag([gyro_density**2, tilt_density**2, qb]) @ B.T
    P = solve_continuous_lyapunov(A, -Q)
    return float(P[0, 0])


def ahrs_attitude_std(
    imu, kp: float, ki: float, g: float, velocity_std_mps: float, duration_s: float
) -> tuple[float, float, float]:
    """The AHRS's attitude error per axis (roll, pitch, yaw) [rad], as a standard deviation.

    ``imu`` is the part's :class:`~quadnav.sensors.imu.IMUConsts`. Roll and pitch:
    the noise term :func:`tilt_noise_variance`, plus the accelerometer's turn-on and in-run
    bias seen as a tilt (the AHRS levels the *measured* gravity: a bias ``b`` along body y
    tilts roll by ``b / g``, along x pitch by ``-b / g``; the equilibrium is exact for a
    constant bias, and it is the tilt at which the bias cancels in the horizontal
    acceleration of level flight), plus the GNSS velocity noise's share, about
    ``(Kp sigma_v / g)^2`` (the filter passes the differenced velocity's noise through
    ``Kp s / (s + Kp)``).
    Yaw, unobserved: the gyro's random walk and in-run bias over the flight,
    ``N_g^2 T + sigma_b^2 T^2`` with ``T`` = ``duration_s`` (a bound, not a steady state).
    Not in these figures: in a manoeuvre a yaw error rotates the acceleration into the tilt
    correction (``eps_z x a``); ``docs/consistency.md`` measures what the filter that fuses
    this attitude makes of it.
    """
    ng = imu.gyro_noise_density_radps_rthz
    nt = imu.accel_noise_density_mps2_rthz / g
    sb, tb = imu.gyro_bias_std_radps, imu.gyro_bias_correlation_time_s
    noise = tilt_noise_variance(kp, ki, ng, nt, sb, tb)
    on = np.asarray(imu.accel_turn_on_std_mps2, dtype=float)
    comp = (kp * velocity_std_mps / g) ** 2
    bias_x = (on[0] ** 2 + imu.accel_bias_std_mps2**2) / g**2
    bias_y = (on[1] ** 2 + imu.accel_bias_std_mps2**2) / g**2
    yaw = ng**2 * duration_s + sb**2 * duration_s**2
    return (
        math.sqrt(noise + bias_y + comp),
        math.sqrt(noise + bias_x + comp),
        math.sqrt(max(yaw, 1e-18)),
    )
