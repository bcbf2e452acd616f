"""Optical beacons seen by a camera as measurement sources (:mod:`quadnav.sensors.beacons`).

One source per beacon. Three rows, the beacon's position relative to the vehicle in the body
frame [m]::

    z = h(x) + v = R^T (b - p) + v

with ``R`` the body-to-world rotation of the state. In the filters' error coordinates
(:mod:`quadnav.navigation.fused`: ``R+ = Exp(c) R`` with the world-frame rotation
``c = E(eta) d_eta``, position additive), ``h(R+) = R^T Exp(-c) w ~ R^T w + R^T [w]x c`` with
``w = b - p``, so::

    H_p = -R^T,     H_eta = R^T [w]x E(eta)

The fix constrains position and, through the bearing, attitude (heading most of all). ``R``
(noise) is the sensor model's ``sigma_perp^2 (I - u u^T) + sigma_par^2 u u^T``. No aid states.

``par``: beacon x, y, z [m], max range [m], angular noise [rad], light's size [m], noise
floor [m].
Noise row: three unit normals (across, across, along the line of sight).
"""

from __future__ import annotations

import math

import numpy as np

from ..._jit import jit
from ...sensors.beacons import beacon_noise
from ...sensors.ranging import segment_blocked
from ..rotations import _euler_jac, _rot_euler
from .base import SourceSetup, landmark_setups

NAME = "beacons"
DIM = 3
STATE_NAMES = ()
#: An accepted sample counts as a position fix (the dead-reckoning clock).
FIXES_POSITION = True


def setup(scenario, n_ticks: int, key: np.ndarray) -> list[SourceSetup] | None:
    """This run's beacons, one :class:`SourceSetup` each; ``None`` without beacons."""
    b = scenario.beacons
    if not b.enabled:
        return None
    div = scenario.ticks("beacons")
    noise = beacon_noise(n_ticks // div + 1, len(b.positions_m), key)
    pars = [
        np.array([*pos, b.max_range_m, b.angle_sigma_rad, b.size_m, b.floor_sigma_m])
        for pos in b.positions_m
    ]
    return landmark_setups(NAME, DIM, div, b.gate_sigma, pars, noise)


@jit
def measure(par: np.ndarray, e: np.ndarray, x_true: np.ndarray, world: np.ndarray,
            z: np.ndarray, R: np.ndarray) -> bool:  # fmt: skip
    """One fix from the truth ``x_true`` (12,; attitude at 3..5): False beyond the range or
    without a line of sight."""
    w0, w1, w2 = par[0] - x_true[0], par[1] - x_true[1], par[2] - x_true[2]
    d = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if not (d <= par[3] and d > 1e-6):
        return False
    if segment_blocked(x_true[0:3], par[0:3], world):
        return False
    Rt = _rot_euler(x_true[3], x_true[4], x_true[5])
    b0 = Rt[0] * w0 + Rt[3] * w1 + Rt[6] * w2  # R^T w
    b1 = Rt[1] * w0 + Rt[4] * w1 + Rt[7] * w2
    b2 = Rt[2] * w0 + Rt[5] * w1 + Rt[8] * w2
    u0, u1, u2 = b0 / d, b1 / d, b2 / d
    # Two unit vectors across the line of sight: e1 = u x a / |u x a|, e2 = u x e1.
    a0, a1, a2 = (1.0, 0.0, 0.0) if abs(u0) < 0.9 else (0.0, 1.0, 0.0)
    c0, c1, c2 = u1 * a2 - u2 * a1, u2 * a0 - u0 * a2, u0 * a1 - u1 * a0
    cn = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    c0, c1, c2 = c0 / cn, c1 / cn, c2 / cn
    f0, f1, f2 = u1 * c2 - u2 * c1, u2 * c0 - u0 * c2, u0 * c1 - u1 * c0
    sp = math.hypot(par[4] * d, par[6])  # across: bearing noise x distance
    sl = math.hypot(par[4] * d * d / par[5], par[6])  # along: range from the apparent size
    z[0] = b0 + sp * (e[0] * c0 + e[1] * f0) + sl * e[2] * u0
    z[1] = b1 + sp * (e[0] * c1 + e[1] * f1) + sl * e[2] * u1
    z[2] = b2 + sp * (e[0] * c2 + e[1] * f2) + sl * e[2] * u2
    u = (u0, u1, u2)
    for i in range(3):
        for j in range(3):
            R[i, j] = (sl * sl - sp * sp) * u[i] * u[j]
        R[i, i] += sp * sp
    return np.isfinite(z[0]) and np.isfinite(z[1]) and np.isfinite(z[2])


@jit
def h(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, out: np.ndarray) -> None:
    """Predicted body-frame position of the beacon [m]: ``R^T (b - p)`` (``rot`` row-major)."""
    w0, w1, w2 = par[0] - x[0], par[1] - x[1], par[2] - x[2]
    for i in range(3):
        out[i] = rot[i] * w0 + rot[3 + i] * w1 + rot[6 + i] * w2


@jit
def jacobian(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, H: np.ndarray) -> None:
    """``H_p = -R^T``, ``H_eta = R^T [w]x E(eta)`` (module docstring)."""
    w = (par[0] - x[0], par[1] - x[1], par[2] - x[2])
    rotated_skew_rows(rot, w, _euler_jac(x[7], x[8]), H)
    for i in range(3):
        for j in range(3):
            H[i, j] = -rot[3 * j + i]


@jit
def rotated_skew_rows(rot: np.ndarray, w: tuple, E: tuple, H: np.ndarray) -> None:
    """``H[0:3, 6:9] = R^T [w]x E`` (``rot``, ``E`` row-major): the attitude columns of a
    body-frame measurement of the world vector ``w``."""
    # [w]x rows: (0, -w2, w1), (w2, 0, -w0), (-w1, w0, 0)
    K = (0.0, -w[2], w[1], w[2], 0.0, -w[0], -w[1], w[0], 0.0)
    for i in range(3):
        m0 = rot[i] * K[0] + rot[3 + i] * K[3] + rot[6 + i] * K[6]  # row i of R^T [w]x
        m1 = rot[i] * K[1] + rot[3 + i] * K[4] + rot[6 + i] * K[7]
        m2 = rot[i] * K[2] + rot[3 + i] * K[5] + rot[6 + i] * K[8]
        for j in range(3):
            H[i, 6 + j] = m0 * E[j] + m1 * E[3 + j] + m2 * E[6 + j]
