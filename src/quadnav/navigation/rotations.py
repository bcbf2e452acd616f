"""Rotations as row-major 9-tuples, for compiled code that must not allocate.

The fused filters (:mod:`quadnav.navigation.fused`) and the measurement sources that read the
attitude (:mod:`quadnav.navigation.sources`: beacons, magnetometer) share these. Conventions
as in :mod:`quadnav.frames`: ``R`` is body to world, ZYX Euler angles ``(phi, theta, psi)``
(roll, pitch, yaw) [rad], ``R = Rz(psi) Ry(theta) Rx(phi)``; a 3x3 matrix ``A`` is the tuple
``(A00, A01, A02, A10, ..., A22)``. ``Exp`` / ``Log`` are SO(3)'s exponential and logarithm
of a rotation vector [rad].

They were in :mod:`quadnav.navigation.fused`, which re-exports them; here they depend on
nothing but :mod:`quadnav.frames`, so the sources can use them without importing the
filters (and the filters can import the sources).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..frames import wrap_angle


@jit
def _rot_euler(phi: float, theta: float, psi: float) -> tuple:
    """``R = Rz(psi) Ry(theta) Rx(phi)`` (body to world, ZYX) as a row-major 9-tuple."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    return (
        cps * cth,
        cps * sth * sph - sps * cph,
        cps * sth * cph + sps * sph,
        sps * cth,
        sps * sth * sph + cps * cph,
        sps * sth * cph - cps * sph,
        -sth,
        cth * sph,
        cth * cph,
    )


@jit
def _rot_angles(R: tuple) -> tuple:
    """ZYX Euler angles ``(roll, pitch, yaw)`` [rad] of a rotation; yaw wrapped to [-pi, pi).

    ``roll = atan2(R21, R22)``, ``pitch = -asin(R20)``, ``yaw = atan2(R10, R00)``.
    """
    s = -R[6]
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return math.atan2(R[7], R[8]), math.asin(s), wrap_angle(math.atan2(R[3], R[0]))


@jit
def _rot_exp(wx: float, wy: float, wz: float) -> tuple:
    """``Exp(w) = I + a [w]x + b [w]x^2`` (Rodrigues), ``a = sin t / t``, ``b = (1 - cos t) / t^2``,
    ``t = |w|`` [rad]; series below ``t = 1e-4``. ``[w]x^2 = w w^T - t^2 I``."""
    t2 = wx * wx + wy * wy + wz * wz
    if t2 < 1e-8:
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        b = (1.0 - math.cos(t)) / t2
    return (
        1.0 + b * (wx * wx - t2),
        -a * wz + b * wx * wy,
        a * wy + b * wx * wz,
        a * wz + b * wx * wy,
        1.0 + b * (wy * wy - t2),
        -a * wx + b * wy * wz,
        -a * wy + b * wx * wz,
        a * wx + b * wy * wz,
        1.0 + b * (wz * wz - t2),
    )


@jit
def _rot_log(R: tuple) -> tuple:
    """Rotation vector ``w`` with ``Exp(w) = R`` [rad] (angle below pi):
    ``t = acos((tr R - 1) / 2)``, ``w = t / (2 sin t) vee(R - R^T)``."""
    c = 0.5 * (R[0] + R[4] + R[8] - 1.0)
    c = 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)
    t = math.acos(c)
    k = 0.5 + t * t / 12.0 if t < 1e-4 else 0.5 * t / math.sin(t)
    return k * (R[7] - R[5]), k * (R[2] - R[6]), k * (R[3] - R[1])


@jit
def _so3_jac(wx: float, wy: float, wz: float, sgn: float) -> tuple:
    """SO(3) Jacobian ``I + sgn a [w]x + b [w]x^2``, ``a = (1 - cos t) / t^2``,
    ``b = (t - sin t) / t^3``: the left Jacobian for ``sgn = 1``, the right one for ``-1``.
    ``Exp(w + e) = Exp(J_l(w) e) Exp(w) = Exp(w) Exp(J_r(w) e)`` to first order in ``e``."""
    t2 = wx * wx + wy * wy + wz * wz
    if t2 < 1e-8:
        a = 0.5 - t2 / 24.0
        b = 1.0 / 6.0 - t2 / 120.0
    else:
        t = math.sqrt(t2)
        a = (1.0 - math.cos(t)) / t2
        b = (t - math.sin(t)) / (t2 * t)
    a *= sgn
    return (
        1.0 + b * (wx * wx - t2),
        -a * wz + b * wx * wy,
        a * wy + b * wx * wz,
        a * wz + b * wx * wy,
        1.0 + b * (wy * wy - t2),
        -a * wx + b * wy * wz,
        -a * wy + b * wx * wz,
        a * wx + b * wy * wz,
        1.0 + b * (wz * wz - t2),
    )


@jit
def _mul(A: tuple, B: tuple) -> tuple:
    """``A B`` of two 3x3 row-major 9-tuples."""
    return (
        A[0] * B[0] + A[1] * B[3] + A[2] * B[6],
        A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
        A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
        A[3] * B[0] + A[4] * B[3] + A[5] * B[6],
        A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
        A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
        A[6] * B[0] + A[7] * B[3] + A[8] * B[6],
        A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
        A[6] * B[2] + A[7] * B[5] + A[8] * B[8],
    )


@jit
def _mul_tn(A: tuple, B: tuple) -> tuple:
    """``A^T B`` of two 3x3 row-major 9-tuples."""
    return (
        A[0] * B[0] + A[3] * B[3] + A[6] * B[6],
        A[0] * B[1] + A[3] * B[4] + A[6] * B[7],
        A[0] * B[2] + A[3] * B[5] + A[6] * B[8],
        A[1] * B[0] + A[4] * B[3] + A[7] * B[6],
        A[1] * B[1] + A[4] * B[4] + A[7] * B[7],
        A[1] * B[2] + A[4] * B[5] + A[7] * B[8],
        A[2] * B[0] + A[5] * B[3] + A[8] * B[6],
        A[2] * B[1] + A[5] * B[4] + A[8] * B[7],
        A[2] * B[2] + A[5] * B[5] + A[8] * B[8],
    )


@jit
def _mul_nt(A: tuple, B: tuple) -> tuple:
    """``A B^T`` of two 3x3 row-major 9-tuples."""
    return (
        A[0] * B[0] + A[1] * B[1] + A[2] * B[2],
        A[0] * B[3] + A[1] * B[4] + A[2] * B[5],
        A[0] * B[6] + A[1] * B[7] + A[2] * B[8],
        A[3] * B[0] + A[4] * B[1] + A[5] * B[2],
        A[3] * B[3] + A[4] * B[4] + A[5] * B[5],
        A[3] * B[6] + A[4] * B[7] + A[5] * B[8],
        A[6] * B[0] + A[7] * B[1] + A[8] * B[2],
        A[6] * B[3] + A[7] * B[4] + A[8] * B[5],
        A[6] * B[6] + A[7] * B[7] + A[8] * B[8],
    )


@jit
def _app(A: tuple, x: float, y: float, z: float) -> tuple:
    """``A (x, y, z)`` for a 3x3 row-major 9-tuple."""
    return (
        A[0] * x + A[1] * y + A[2] * z,
        A[3] * x + A[4] * y + A[5] * z,
        A[6] * x + A[7] * y + A[8] * z,
    )


@jit
def _app_t(A: tuple, x: float, y: float, z: float) -> tuple:
    """``A^T (x, y, z)`` for a 3x3 row-major 9-tuple."""
    return (
        A[0] * x + A[3] * y + A[6] * z,
        A[1] * x + A[4] * y + A[7] * z,
        A[2] * x + A[5] * y + A[8] * z,
    )


@jit
def _skew_mul(ax: float, ay: float, az: float, B: tuple) -> tuple:
    """``[a]x B`` for a vector ``a`` and a 3x3 row-major 9-tuple ``B``."""
    return (
        -az * B[3] + ay * B[6],
        -az * B[4] + ay * B[7],
        -az * B[5] + ay * B[8],
        az * B[0] - ax * B[6],
        az * B[1] - ax * B[7],
        az * B[2] - ax * B[8],
        -ay * B[0] + ax * B[3],
        -ay * B[1] + ax * B[4],
        -ay * B[2] + ax * B[5],
    )


@jit
def _euler_jac(theta: float, psi: float) -> tuple:
    """``E(eta)``: the world-frame rotation vector of a small change of the ZYX angles,
    ``xi = E d_eta``, columns ``Rz Ry e_x``, ``Rz e_y``, ``e_z`` (``dR R^T = [E d_eta]x``)."""
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    return (cps * cth, -sps, 0.0, sps * cth, cps, 0.0, -sth, 0.0, 1.0)


@jit
def _euler_jac_inv(theta: float, psi: float) -> tuple:
    """``E(eta)^-1`` (:func:`_euler_jac`); singular at ``cos(theta) = 0`` (pitch +-90 deg)."""
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    return (cps / cth, sps / cth, 0.0, -sps, cps, 0.0, cps * sth / cth, sps * sth / cth, 1.0)


@jit
def _row(a: np.ndarray) -> tuple:
    """A 9-tuple from the first nine entries of a 1-D array."""
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8])
