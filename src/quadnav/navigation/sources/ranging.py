"""RF (UWB) ground-station ranges as measurement sources (:mod:`quadnav.sensors.ranging`).

One source per station (the registry gives every station its own bank entry, gate and monitor
row, so each range is gated alone and a blocked station simply has no sample). One row, the
range [m] to the station at ``s``::

    z = h(x) + v = |p - s| + v,     H = d h / d (error) = (p - s)^T / |p - s|  at the position

(position is additive in the filters' error coordinates; the range does not depend on the
attitude: the antenna's lever arm is not modelled). ``R`` is the sensor model's
``sigma0^2 + (k r)^2`` at the true range. No aid states.

``par``: station x, y, z [m], max range [m], sigma0 [m], k [m/m], mean NLOS bias [m].
Noise row: a unit normal and a unit exponential.
"""

from __future__ import annotations

import math

import numpy as np

from ..._jit import jit
from ...sensors.ranging import ranging_noise, segment_blocked
from .base import SourceSetup, landmark_setups

NAME = "ranging"
DIM = 1
STATE_NAMES = ()
#: An accepted sample counts as a position fix (the dead-reckoning clock).
FIXES_POSITION = True


def setup(scenario, n_ticks: int, key: np.ndarray) -> list[SourceSetup] | None:
    """This run's stations, one :class:`SourceSetup` each; ``None`` without stations."""
    r = scenario.ranging
    if not r.enabled:
        return None
    div = scenario.ticks("ranging")
    noise = ranging_noise(n_ticks // div + 1, len(r.stations_m), key)
    pars = [
        np.array([*st, r.max_range_m, r.sigma0_m, r.sigma_per_m, r.nlos_bias_m])
        for st in r.stations_m
    ]
    return landmark_setups(NAME, DIM, div, r.gate_sigma, pars, noise)


@jit
def measure(par: np.ndarray, e: np.ndarray, x_true: np.ndarray, world: np.ndarray,
            z: np.ndarray, R: np.ndarray) -> bool:  # fmt: skip
    """One range from the truth ``x_true`` (12,): False beyond the maximum range, or on a
    blocked path unless an NLOS bias is modelled (``par[6] > 0``: the range arrives late)."""
    dx, dy, dz = x_true[0] - par[0], x_true[1] - par[1], x_true[2] - par[2]
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    if not r <= par[3]:
        return False
    blocked = segment_blocked(x_true[0:3], par[0:3], world)
    if blocked and not par[6] > 0.0:
        return False
    sig = math.sqrt(par[4] * par[4] + (par[5] * r) ** 2)
    z[0] = r + sig * e[0]
    if blocked:
        z[0] += par[6] * e[1]
    R[0, 0] = sig * sig
    return np.isfinite(z[0])


@jit
def h(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, out: np.ndarray) -> None:
    """Predicted range [m] of the fused state ``x`` to the station."""
    dx, dy, dz = x[0] - par[0], x[1] - par[1], x[2] - par[2]
    out[0] = math.sqrt(dx * dx + dy * dy + dz * dz)


@jit
def jacobian(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, H: np.ndarray) -> None:
    """The unit vector from the station to the estimate, on the position columns."""
    dx, dy, dz = x[0] - par[0], x[1] - par[1], x[2] - par[2]
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    if r > 1e-9:
        H[0, 0] = dx / r
        H[0, 1] = dy / r
        H[0, 2] = dz / r
