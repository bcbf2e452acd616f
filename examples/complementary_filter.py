"""A complementary filter flown in quadnav from outside the package.

The filter is the classic pair of an inertial integrator and slow corrections:

* attitude: the gyro integrated on the rotation matrix (direction-cosine form), its drift
  corrected by comparing the accelerometer's specific force, rotated to the world, with the
  one the GNSS velocity implies (``dv/dt + g``), the correction a proportional-integral term
  whose integral is the gyro bias (Premerlani and Bizard, *Direction Cosine Matrix IMU:
  Theory*, 2009; Mahony, Hamel and Pflimlin, IEEE TAC 53(5), 2008). A multirotor's
  accelerometer alone does not see gravity in flight (it reads thrust and drag), which is why
  the reference comes from the GNSS velocity and not from the accelerometer;
* position and velocity: the specific force rotated to the world and gravity removed,
  integrated, each fix pulling the estimate toward it by fixed fractions.

It makes no claim about its error: it reports a NaN covariance, so its NEES is NaN (no pass,
no fail). Register it and fly it::

    QUADNAV_PLUGINS=examples/complementary_filter.py quadnav run urban-delivery \\
        --set estimator.strategy=complementary
    QUADNAV_PLUGINS=examples/complementary_filter.py quadnav compare urban-delivery \\
        --strategies fused-ekf,fused-ukf,complementary --seeds 5

or from Python: ``import complementary_filter`` (it registers on import), then
``quadnav.simulate(quadnav.load_scenario("urban-delivery",
{"estimator.strategy": "complementary"}))``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

import quadnav
from quadnav.navigation.registry import (
    G_NEW,
    G_POS,
    G_VEL,
    I_FORCE,
    I_RATE,
    I_SAMPLES,
)

# Where the filter keeps what it carries between calls, in its state vector x.
X_POS, X_VEL, X_ROT, X_BIAS = 0, 3, 6, 15  # position, velocity, R (row-major), gyro bias
X_FSUM, X_NSUM = 18, 21  # world specific force summed since the last fix, and its count
X_VPREV, X_TPREV = 22, 25  # the last fix's velocity and time (NaN before the first)
N_X = 26


class Gains(NamedTuple):
    """The filter's constants: gravity [m/s^2] and its gains."""

    gravity: float
    pos_gain: float  # fraction of the position error removed per fix
    vel_gain: float  # fraction of the velocity error removed per fix
    att_kp: float  # attitude correction [rad/s per unit error]
    att_ki: float  # its integral, the gyro bias [rad/s^2 per unit error]


@numba.njit(cache=False)
def _rotate(x, w, dt):
    """R <- R Exp(w dt) (Rodrigues), then re-orthonormalised (Gram-Schmidt on the rows)."""
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * dt
    K = np.zeros((3, 3))
    if th > 1e-12:
        k = w * dt / th
        K[0, 1], K[0, 2], K[1, 2] = -k[2], k[1], -k[0]
        K[1, 0], K[2, 0], K[2, 1] = k[2], -k[1], k[0]
    E = np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * (K @ K)
    R = x[X_ROT : X_ROT + 9].reshape(3, 3) @ E
    for i in range(3):  # Gram-Schmidt on the rows keeps R a rotation despite rounding
        for j in range(i):
            R[i] -= (R[i] @ R[j]) * R[j]
        R[i] /= math.sqrt(R[i] @ R[i])
    x[X_ROT : X_ROT + 9] = R.ravel()


@numba.njit(cache=False)
def _correct_attitude(x, v_fix, t, g, c):
    """The drift correction: the mean world specific force since the last fix against the
    one the change of the GNSS velocity implies; rotates R toward it, updates the bias."""
    R = x[X_ROT : X_ROT + 9].reshape(3, 3)
    n, dt = x[X_NSUM], t - x[X_TPREV]
    if n > 0 and dt > 0.0 and not math.isnan(x[X_TPREV]):
        meas = x[X_FSUM : X_FSUM + 3] / n
        ref = (v_fix - x[X_VPREV : X_VPREV + 3]) / dt
        ref[2] += g
        nm, nr = math.sqrt(meas @ meas), math.sqrt(ref @ ref)
        if nm > 0.1 * g and nr > 0.1 * g:
            e_world = np.cross(meas / nm, ref / nr)
            e_body = R.T @ e_world
            _rotate(x, c.att_kp * e_body, 1.0)  # a step of the correction, as one rotation
            x[X_BIAS : X_BIAS + 3] -= c.att_ki * e_body * dt
    x[X_FSUM : X_FSUM + 3] = 0.0
    x[X_NSUM] = 0.0
    x[X_VPREV : X_VPREV + 3] = v_fix
    x[X_TPREV] = t


@numba.njit(cache=False)
def complementary_step(t, dt, imu, gnss, c, x, P, nav, cov):
    """One period of the filter (the estimators' interface of quadnav.navigation.registry)."""
    w = imu[I_RATE : I_RATE + 3] - x[X_BIAS : X_BIAS + 3]
    if imu[I_SAMPLES] > 0:
        _rotate(x, w, dt)
        f_world = x[X_ROT : X_ROT + 9].reshape(3, 3) @ imu[I_FORCE : I_FORCE + 3]
        x[X_FSUM : X_FSUM + 3] += f_world
        x[X_NSUM] += 1.0
        a = f_world.copy()
        a[2] -= c.gravity
        x[X_POS : X_POS + 3] += x[X_VEL : X_VEL + 3] * dt + 0.5 * a * dt * dt
        x[X_VEL : X_VEL + 3] += a * dt
    if gnss[G_NEW] > 0.5:
        p_fix, v_fix = gnss[G_POS : G_POS + 3], gnss[G_VEL : G_VEL + 3]
        _correct_attitude(x, v_fix, t, c.gravity, c)
        x[X_POS : X_POS + 3] += c.pos_gain * (p_fix - x[X_POS : X_POS + 3])
        x[X_VEL : X_VEL + 3] += c.vel_gain * (v_fix - x[X_VEL : X_VEL + 3])
    R = x[X_ROT : X_ROT + 9].reshape(3, 3)
    nav[0:3] = x[X_POS : X_POS + 3]
    nav[3] = math.atan2(R[2, 1], R[2, 2])  # roll, pitch, yaw of R = Rz Ry Rx (quadnav.frames)
    nav[4] = -math.asin(min(1.0, max(-1.0, R[2, 0])))
    nav[5] = math.atan2(R[1, 0], R[0, 0])
    nav[6:9] = x[X_VEL : X_VEL + 3]
    nav[9:12] = w  # body rates (quadnav.frames identifies them with the Euler-angle rates)
    cov[:, :] = np.nan  # no claim about the error


def start(scenario, x0):
    """The constants, initial state and (empty) covariance for a run: the filter starts at the
    true initial state, at rest, with zero gyro bias."""
    c = Gains(scenario.vehicle.gravity_mps2, 0.2, 0.2, 0.3, 0.01)
    x = np.zeros(N_X)
    x[X_POS : X_POS + 3] = x0[0:3]
    x[X_VEL : X_VEL + 3] = x0[6:9]
    phi, theta, psi = x0[3:6]
    cph, sph, cth, sth = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    R = np.array(
        [
            [cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph],
            [sps * cth, sps * sth * sph + cps * cph, sps * sth * cph - cps * sph],
            [-sth, cth * sph, cth * cph],
        ]
    )
    x[X_ROT : X_ROT + 9] = R.ravel()
    x[X_TPREV] = np.nan
    return c, x, np.zeros((0, 0))


quadnav.register_estimator(
    "complementary",
    complementary_step,
    start,
    "complementary filter: DCM attitude with GNSS-velocity drift correction, fixed gains",
)
