"""GNSS position and velocity as a measurement source of the fused filters (the filter side).

Up to six rows: the receiver's position fix [m, world] and, where the receiver gives one, its
velocity [m/s, world], position first::

    z = h(x) + v = (p, v),     H = d h / d (error) : I at the position, I at the velocity

(position and velocity are additive in the filters' error coordinates,
:mod:`quadnav.navigation.fused`; a GNSS fix does not see the attitude: no antenna lever arm).
``R`` is the receiver's own covariance of the fix, passed with every fix (with the geometry
model, the epoch's DOP times the UERE, and tilted as the satellite geometry tilts it:
:mod:`quadnav.sensors.gnss`), block diagonal between position and velocity. No aid states.

Unlike the sources of the bank, GNSS has no ``setup`` or ``measure`` here and no place in
:data:`quadnav.navigation.sources.REGISTRY`: its sensor side is the loop's receiver stage
(satellite counts, threats, RAIM; streams ``gps`` and ``gnss``), so its code
:data:`~quadnav.navigation.sources.SRC_GNSS` lies outside the registry's. The filters' GNSS
update (:func:`quadnav.navigation.fused.fused_update`) builds the rows with :func:`rows`,
refuses an unusable fix with :func:`valid_fix`, and fuses it through the same measurement-update
path as every source (``h`` and :func:`jacobian` through the registry's dispatch), adding what
is GNSS's own: position and velocity gated as two groups (PX4's ``EKF2_GPS_P_GATE`` and
``EKF2_GPS_V_GATE``), the reset to the fix after a long rejection, the dead-reckoning clock
and the consistency tests.

``par``: ``[0]`` 1.0 if the rows hold the position, ``[1]`` 1.0 if they hold the velocity.
"""

from __future__ import annotations

import math

import numpy as np

from ..._jit import jit

NAME = "gnss"
DIM = 6
STATE_NAMES = ()
PAR_SIZE = 2
#: Where position and velocity sit in the fused state (:mod:`quadnav.navigation.fused`'s
#: ``I_POS``, ``I_VEL``; this module must not import the filters, which import it).
I_POS = 0
I_VEL = 3


@jit
def valid_fix(z: np.ndarray, cov: np.ndarray) -> bool:
    """A usable fix (3,) with covariance (3, 3): every entry finite, positive variances."""
    for i in range(3):
        if not math.isfinite(z[i]) or not cov[i, i] > 0.0:
            return False
        for j in range(3):
            if not math.isfinite(cov[i, j]):
                return False
    return True


@jit
def rows(pos_world: np.ndarray, pos_cov: np.ndarray, use_pos: bool, vel_world: np.ndarray,
         vel_cov: np.ndarray, use_vel: bool, z: np.ndarray, R: np.ndarray,
         par: np.ndarray) -> int:  # fmt: skip
    """The fix as measurement rows: ``z`` (m,), ``R`` (6, 6, zero outside the two blocks) and
    ``par``; returns ``m`` (0, 3 or 6). Position [m] and its covariance [m^2] if ``use_pos``,
    then velocity [m/s] and its covariance [m^2/s^2] if ``use_vel``."""
    for b in range(6):
        for c in range(6):
            R[b, c] = 0.0
    m = 0
    if use_pos:
        for b in range(3):
            z[b] = pos_world[b]
            for c in range(3):
                R[b, c] = pos_cov[b, c]
        m = 3
    if use_vel:
        for b in range(3):
            z[m + b] = vel_world[b]
            for c in range(3):
                R[m + b, m + c] = vel_cov[b, c]
        m += 3
    par[0] = 1.0 if use_pos else 0.0
    par[1] = 1.0 if use_vel else 0.0
    return m


@jit
def h(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, out: np.ndarray) -> None:
    """Predicted fix of the fused state ``x``: its position [m], then its velocity [m/s]."""
    m = 0
    if par[0] != 0.0:
        for b in range(3):
            out[b] = x[I_POS + b]
        m = 3
    if par[1] != 0.0:
        for b in range(3):
            out[m + b] = x[I_VEL + b]


@jit
def jacobian(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, H: np.ndarray) -> None:
    """Rows of ``H`` w.r.t. the error coordinates (into a zeroed ``H``): the identity at the
    position and at the velocity."""
    m = 0
    if par[0] != 0.0:
        for b in range(3):
            H[b, I_POS + b] = 1.0
        m = 3
    if par[1] != 0.0:
        for b in range(3):
            H[m + b, I_VEL + b] = 1.0
