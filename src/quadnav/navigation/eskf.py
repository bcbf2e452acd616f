"""The textbook error-state Kalman filter (``estimator.strategy = "eskf"``): GNSS/INS on the
estimators' interface.

The filter of Solà, *Quaternion kinematics for the error-state Kalman filter* (2017, sec. 5 and
7), with the nominal attitude kept as a rotation matrix instead of a quaternion (the same
filter: only the storage differs). It is the one most GNSS/INS students write first, and the
third built-in estimator: one module and one registration (:func:`register`), flown through the
same interface as a user's own (:mod:`quadnav.navigation.registry`), so it shows what that
interface gives and costs.

**Nominal state** ``x`` (:data:`N_X`,): position ``p`` [m] and velocity ``v`` [m/s] (world,
:mod:`quadnav.frames`: east-north-up), the body-to-world rotation ``R`` (row-major), the
accelerometer and gyro biases ``b_a`` [m/s^2], ``b_g`` [rad/s] (body), and the time since the
last accepted position fix [s]. Integrated on each period's mean IMU sample ``(f, w)``::

    a = R (f - b_a) + g_vec,  g_vec = (0, 0, -g)
    p+ = p + v dt + a dt^2 / 2,  v+ = v + a dt,  R+ = R Exp((w - b_g) dt)

**Error state** ``dx = (dp, dv, dth, db_a, db_g)`` (15,), with the *local* attitude error
``R_true = R Exp(dth)`` (Solà's body-frame angle error). Its transition over a period is Solà's
eq. (270), first order::

    dp+  = dp + dv dt
    dv+  = dv - R [f - b_a]x dth dt - R db_a dt
    dth+ = Exp((w - b_g) dt)^T dth - db_g dt
    db+  = db

and the process noise, per period, ``N_a^2 dt`` on ``dv``, ``N_g^2 dt`` on ``dth``,
``N_ba^2 dt`` and ``N_bg^2 dt`` on the biases: the densities of the IMU part that feeds the
loop (:func:`quadnav.navigation.fused.imu_sensor_noise`, the same figures the fused filters
take, ``[fusion]`` overriding them on purpose).

**Corrections.** A new GNSS fix (position, then velocity when it has one) with the covariance
the interface hands on (the receiver's, its multipath share inflated for its correlation).
Each group is gated as the fused filters gate it, PX4's per-axis innovation test
``nu_i^2 / (gate^2 S_ii) <= 1`` (``fusion.position_gate_sigma``, ``velocity_gate_sigma``); a
position fix that fails it after ``fusion.position_reset_timeout_s`` without an accepted one
resets position (and velocity) to the fix. The update is the Joseph form
``P = (I - K H) P (I - K H)^T + K V K^T``; the error is injected into the nominal state
(``R <- R Exp(dth)``) and reset, ``P <- G P G^T`` with ``G = I - [dth / 2]x`` on the attitude
block (Solà eq. 287).

**Output** in the interface's common layout: position, ZYX Euler angles, velocity, Euler rates
(from ``w - b_g``); the covariance of the Euler angles is ``E^-1 R`` times that of ``dth``
(``E``: :func:`quadnav.navigation.rotations._euler_jac`, the world rotation vector of a change
of the angles), the rates' the gyro bias's plus the noise of a mean over the period.

What it leaves out, against the fused filters: the invariant error coordinates (it linearises
at the estimate, so it can gain information along directions a hover does not observe; Huang,
Mourikis and Roumeliotis, IJRR 2010), the consistency and RAIM tests, the dead-reckoning
validity flag the failsafe reads, and the measurement sources.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import jit
from .fused import I_ATT, I_BA, I_BG, I_POS, I_VEL, _reset_group
from .paper_ukf import symmetrize
from .registry import (
    G_NEW,
    G_POS,
    G_POS_COV,
    G_VEL,
    G_VEL_COV,
    I_FORCE,
    I_RATE,
    I_SAMPLES,
    register_builtin_estimator,
)
from .rotations import _euler_jac_inv, _mul, _rot_angles, _rot_euler, _rot_exp, _row

NAME = "eskf"
#: The nominal state: position, velocity, rotation (row-major), accelerometer and gyro bias,
#: time since the last accepted position fix.
X_P, X_V, X_R, X_BA, X_BG, X_T_POS = 0, 3, 6, 15, 18, 21
N_X = 22
#: The error state: position, velocity, local attitude, accelerometer and gyro bias.
E_P, E_V, E_TH, E_BA, E_BG = 0, 3, 6, 9, 12
N_E = 15
# Position and velocity have the same index in both, and the fused filters' state order is the
# error state's: the direct corrections and the prior rely on it.
assert (X_P, X_V) == (E_P, E_V) and (I_POS, I_VEL, I_ATT, I_BA, I_BG) == (
    E_P,
    E_V,
    E_TH,
    E_BA,
    E_BG,
)

#: The ``[fusion]`` fields the filter reads (the inert-settings rules, :mod:`quadnav.sim.inert`).
READS = (
    "fusion.rate_hz",
    "fusion.accel_noise_density",
    "fusion.gyro_noise_density",
    "fusion.accel_bias_random_walk",
    "fusion.gyro_bias_random_walk",
    "fusion.gravity_mps2",
    "fusion.position_gate_sigma",
    "fusion.velocity_gate_sigma",
    "fusion.position_reset_timeout_s",
    "fusion.initial_position_std_m",
    "fusion.initial_velocity_std_mps",
    "fusion.initial_attitude_std_rad",
    "fusion.initial_accel_bias_std_mps2",
    "fusion.initial_gyro_bias_std_radps",
    "fusion.initial_error",
    "fusion.gnss_error_correlation_s",
)


class ESKFConsts(NamedTuple):
    """The filter's constants for a run (:func:`start`), SI."""

    gravity: float  # [m/s^2]
    accel_psd: float  # N_a^2 [m^2/s^3]
    gyro_psd: float  # N_g^2 [rad^2/s]
    accel_bias_psd: float  # [m^2/s^5]
    gyro_bias_psd: float  # [rad^2/s^3]
    gate_pos: float  # [standard deviations per axis]
    gate_vel: float
    reset_timeout_s: float  # [s]


@jit
def _predict(dt: float, imu: np.ndarray, c: ESKFConsts, x: np.ndarray, P: np.ndarray) -> None:
    """The nominal state and the error covariance over one period of mean IMU sample ``imu``."""
    R = _row(x[X_R : X_R + 9])
    f = np.empty(3)
    w = np.empty(3)
    for j in range(3):
        f[j] = imu[I_FORCE + j] - x[X_BA + j]
        w[j] = imu[I_RATE + j] - x[X_BG + j]
    # World acceleration a = R f + g_vec, with R at the period's start.
    a = np.empty(3)
    for i in range(3):
        a[i] = R[3 * i] * f[0] + R[3 * i + 1] * f[1] + R[3 * i + 2] * f[2]
    a[2] -= c.gravity
    for j in range(3):
        x[X_P + j] += x[X_V + j] * dt + 0.5 * a[j] * dt * dt
        x[X_V + j] += a[j] * dt
    E = _rot_exp(w[0] * dt, w[1] * dt, w[2] * dt)
    Rn = _mul(R, E)
    for j in range(9):
        x[X_R + j] = Rn[j]
    _orthonormalise(x)
    # F: the error's transition (module docstring), built dense; 15 x 15 is small.
    F = np.eye(N_E)
    for j in range(3):
        F[E_P + j, E_V + j] = dt
        F[E_TH + j, E_BG + j] = -dt
        for m in range(3):
            F[E_V + j, E_BA + m] = -R[3 * j + m] * dt
            F[E_TH + j, E_TH + m] = E[3 * m + j]  # Exp(w dt)^T
    # -R [f]x dt: column m of [f]x is f x e_m.
    fx = ((0.0, -f[2], f[1]), (f[2], 0.0, -f[0]), (-f[1], f[0], 0.0))
    for j in range(3):
        for m in range(3):
            s = 0.0
            for k in range(3):
                s += R[3 * j + k] * fx[k][m]
            F[E_V + j, E_TH + m] = -s * dt
    Pn = _sandwich(F, P)
    for j in range(3):
        Pn[E_V + j, E_V + j] += c.accel_psd * dt
        Pn[E_TH + j, E_TH + j] += c.gyro_psd * dt
        Pn[E_BA + j, E_BA + j] += c.accel_bias_psd * dt
        Pn[E_BG + j, E_BG + j] += c.gyro_bias_psd * dt
    P[:, :] = Pn
    symmetrize(P)


@jit
def _orthonormalise(x: np.ndarray) -> None:
    """Gram-Schmidt on the rows of the stored rotation, against rounding drift."""
    for i in range(3):
        for j in range(i):
            d = 0.0
            for k in range(3):
                d += x[X_R + 3 * i + k] * x[X_R + 3 * j + k]
            for k in range(3):
                x[X_R + 3 * i + k] -= d * x[X_R + 3 * j + k]
        n = math.sqrt(x[X_R + 3 * i] ** 2 + x[X_R + 3 * i + 1] ** 2 + x[X_R + 3 * i + 2] ** 2)
        for k in range(3):
            x[X_R + 3 * i + k] /= n


# The products are written out rather than left to BLAS: a BLAS kernel's summation order
# depends on the machine, and a seed's flight must not.


@jit
def _mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A B``."""
    n, m, q = A.shape[0], A.shape[1], B.shape[1]
    out = np.zeros((n, q))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            if a != 0.0:
                for j in range(q):
                    out[i, j] += a * B[k, j]
    return out


@jit
def _sandwich(A: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``A P A^T``."""
    T = _mm(A, P)
    n, m = A.shape[0], A.shape[1]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(m):
                s += T[i, k] * A[j, k]
            out[i, j] = s
    return out


@jit
def _inv3(S: np.ndarray) -> np.ndarray:
    """The inverse of a 3 x 3 matrix by its cofactors."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 0], S[1, 1], S[1, 2]
    g, h, i = S[2, 0], S[2, 1], S[2, 2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    out = np.empty((3, 3))
    out[0, 0], out[0, 1], out[0, 2] = A / det, (c * h - b * i) / det, (b * f - c * e) / det
    out[1, 0], out[1, 1], out[1, 2] = B / det, (a * i - c * g) / det, (c * d - a * f) / det
    out[2, 0], out[2, 1], out[2, 2] = C / det, (b * g - a * h) / det, (a * e - b * d) / det
    return out


@jit
def _correct(x: np.ndarray, P: np.ndarray, e0: int, z: np.ndarray, V: np.ndarray,
             gate: float) -> bool:  # fmt: skip
    """Fuse a direct measurement of the three error states from ``e0`` (``dp`` or ``dv``,
    nominal at the same index): ``z`` (3,) with covariance ``V`` (3, 3). Returns False (and
    changes nothing) when an axis fails the gate."""
    S = np.empty((3, 3))
    nu = np.empty(3)
    for a in range(3):
        nu[a] = z[a] - x[e0 + a]
        for b in range(3):
            S[a, b] = P[e0 + a, e0 + b] + V[a, b]
    for a in range(3):
        if not (S[a, a] > 0.0) or nu[a] * nu[a] > gate * gate * S[a, a]:
            return False
    Si = _inv3(S)
    K = np.zeros((N_E, 3))  # P H^T S^-1
    d = np.zeros(N_E)
    for i in range(N_E):
        for b in range(3):
            for m in range(3):
                K[i, b] += P[i, e0 + m] * Si[m, b]
            d[i] += K[i, b] * nu[b]
    # Joseph form: (I - K H) P (I - K H)^T + K V K^T, H selecting the three states.
    A = np.eye(N_E)
    for i in range(N_E):
        for b in range(3):
            A[i, e0 + b] -= K[i, b]
    Pn = _sandwich(A, P) + _sandwich(K, V)
    _inject(x, d)
    # Reset: G = I - [dth / 2]x on the attitude block (Sola eq. 287).
    G = np.eye(N_E)
    hx, hy, hz = 0.5 * d[E_TH], 0.5 * d[E_TH + 1], 0.5 * d[E_TH + 2]
    G[E_TH, E_TH + 1], G[E_TH, E_TH + 2] = hz, -hy
    G[E_TH + 1, E_TH], G[E_TH + 1, E_TH + 2] = -hz, hx
    G[E_TH + 2, E_TH], G[E_TH + 2, E_TH + 1] = hy, -hx
    P[:, :] = _sandwich(G, Pn)
    symmetrize(P)
    return True


@jit
def _inject(x: np.ndarray, d: np.ndarray) -> None:
    """The error estimate ``d`` (15,) into the nominal state (``R <- R Exp(dth)``)."""
    for j in range(3):
        x[X_P + j] += d[E_P + j]
        x[X_V + j] += d[E_V + j]
        x[X_BA + j] += d[E_BA + j]
        x[X_BG + j] += d[E_BG + j]
    R = _row(x[X_R : X_R + 9])
    Rn = _mul(R, _rot_exp(d[E_TH], d[E_TH + 1], d[E_TH + 2]))
    for j in range(9):
        x[X_R + j] = Rn[j]
    _orthonormalise(x)


@jit
def _finite(a: np.ndarray, i0: int, n: int) -> bool:
    for i in range(i0, i0 + n):
        if not math.isfinite(a[i]):
            return False
    return True


@jit
def _take(gnss: np.ndarray, i: int, i_cov: int, z: np.ndarray, V: np.ndarray) -> None:
    """A fix's value (3,) from slot ``i`` and its row-major covariance from ``i_cov``."""
    for a in range(3):
        z[a] = gnss[i + a]
        for b in range(3):
            V[a, b] = gnss[i_cov + 3 * a + b]


@jit
def _fuse_gnss(gnss: np.ndarray, c: ESKFConsts, x: np.ndarray, P: np.ndarray) -> None:
    """The fix's position, then its velocity (when it has one), gated; a reset to the fix
    after ``reset_timeout_s`` without an accepted position."""
    z = np.empty(3)
    V = np.empty((3, 3))
    has_vel = _finite(gnss, G_VEL, 3) and _finite(gnss, G_VEL_COV, 9)
    if _finite(gnss, G_POS, 3) and _finite(gnss, G_POS_COV, 9):
        _take(gnss, G_POS, G_POS_COV, z, V)
        if _correct(x, P, E_P, z, V, c.gate_pos):
            x[X_T_POS] = 0.0
        elif x[X_T_POS] > c.reset_timeout_s:
            _reset_group(x, P, E_P, z, V)
            x[X_T_POS] = 0.0
            if has_vel:
                _take(gnss, G_VEL, G_VEL_COV, z, V)
                _reset_group(x, P, E_V, z, V)
            return
    if has_vel:
        _take(gnss, G_VEL, G_VEL_COV, z, V)
        _correct(x, P, E_V, z, V, c.gate_vel)


@jit
def _report(dt: float, imu: np.ndarray, c: ESKFConsts, x: np.ndarray, P: np.ndarray,
            nav: np.ndarray, cov: np.ndarray) -> None:  # fmt: skip
    """The estimate and its covariance in the common 12-state layout (module docstring)."""
    R = _row(x[X_R : X_R + 9])
    phi, theta, psi = _rot_angles(R)
    wx = imu[I_RATE] - x[X_BG] if imu[I_SAMPLES] > 0 else 0.0
    wy = imu[I_RATE + 1] - x[X_BG + 1] if imu[I_SAMPLES] > 0 else 0.0
    wz = imu[I_RATE + 2] - x[X_BG + 2] if imu[I_SAMPLES] > 0 else 0.0
    cph, sph, cth = math.cos(phi), math.sin(phi), math.cos(theta)
    yz = (sph * wy + cph * wz) / cth
    for j in range(3):
        nav[j] = x[X_P + j]
        nav[6 + j] = x[X_V + j]
    nav[3], nav[4], nav[5] = phi, theta, psi
    nav[9] = wx + math.sin(theta) * yz
    nav[10] = cph * wy - sph * wz
    nav[11] = yz
    # J (12, 15): position, E^-1 R dth, velocity, -db_g.
    Einv = _euler_jac_inv(theta, psi)
    M = _mul(Einv, R)
    J = np.zeros((12, N_E))
    for j in range(3):
        J[j, E_P + j] = 1.0
        J[6 + j, E_V + j] = 1.0
        J[9 + j, E_BG + j] = -1.0
        for m in range(3):
            J[3 + j, E_TH + m] = M[3 * j + m]
    C = _sandwich(J, P)
    rate_noise = c.gyro_psd / dt if dt > 0.0 else 0.0
    for j in range(3):
        C[9 + j, 9 + j] += rate_noise
    cov[:, :] = C
    symmetrize(cov)


@jit
def eskf_step(t, dt, imu, gnss, c, x, P, nav, cov) -> None:
    """One period of the filter: the estimators' interface (:mod:`quadnav.navigation.registry`)."""
    if imu[I_SAMPLES] > 0 and dt > 0.0 and _finite(imu, I_FORCE, 6):
        _predict(dt, imu, c, x, P)
        x[X_T_POS] += dt
    if gnss[G_NEW] > 0.5:
        _fuse_gnss(gnss, c, x, P)
    _report(dt, imu, c, x, P, nav, cov)


def start(scenario, x0: np.ndarray, rng: np.random.Generator | None) -> tuple:
    """The constants, nominal state and error covariance of a run: the fused filters' prior
    (``[fusion]``'s initial figures, the biases' from the IMU part) and, with
    ``fusion.initial_error = "drawn"``, their drawn initial estimate (``rng``: the run's
    ``alignment`` stream, so the same numbers the fused filters start from; ``None``, as in a
    log replay, starts at ``x0``), its Euler-angle covariance turned into the local angle
    error's."""
    from ..sim.tuning import fused_sensor_noise
    from .fused import initial_fused_state

    f = scenario.fusion
    noise = fused_sensor_noise(scenario)
    fc = f.consts(noise)  # the fused filters' figures, each density squared into a PSD once
    c = ESKFConsts(
        gravity=fc.gravity_mps2,
        accel_psd=fc.accel_psd,
        gyro_psd=fc.gyro_psd,
        accel_bias_psd=fc.accel_bias_psd,
        gyro_bias_psd=fc.gyro_bias_psd,
        gate_pos=fc.gate_pos,
        gate_vel=fc.gate_vel,
        reset_timeout_s=fc.reset_timeout_s,
    )
    xe = initial_fused_state(x0[0:3], x0[6:9], x0[3:6])
    if rng is not None:
        xe = f.initial_estimate(xe, noise, rng)
    Pe = f.initial_covariance(noise)  # p, v, Euler angles, b_a, b_g: the error state's order
    x = np.zeros(N_X)
    x[X_P : X_P + 3] = xe[I_POS : I_POS + 3]
    x[X_V : X_V + 3] = xe[I_VEL : I_VEL + 3]
    R = np.array(_rot_euler(*xe[I_ATT : I_ATT + 3])).reshape(3, 3)
    x[X_R : X_R + 9] = R.ravel()
    # dth = R^T E d_eta, so its covariance is (R^T E) P_eta (R^T E)^T.
    Einv = np.array(_euler_jac_inv(xe[I_ATT + 1], xe[I_ATT + 2])).reshape(3, 3)
    T = R.T @ np.linalg.inv(Einv)
    Jt = np.eye(N_E)
    Jt[E_TH : E_TH + 3, E_TH : E_TH + 3] = T
    return c, x, Jt @ Pe @ Jt.T


def register() -> None:
    """Register the filter as a built-in estimator (called once, by the registry)."""
    register_builtin_estimator(
        NAME, eskf_step, start, "15-state textbook error-state EKF (Sola 2017), GNSS only", READS
    )
