"""RF ground stations ranging to the vehicle (UWB two-way ranging): the paper's Table 2 aid (a).

Each station ``s`` stands at a known world position (frame of :mod:`quadnav.frames`: x east,
y north, z up [m]). At each sample the vehicle's radio ranges to every station; station ``s``
gives a range when the vehicle is within ``max_range_m`` of it, and then::

    r      = |p - s|                                 (true distance [m])
    sigma  = sqrt(sigma0^2 + (k r)^2)                (range-dependent noise [m])
    z      = r + sigma w + [blocked] b_nlos          (w ~ N(0, 1) per sample)

* ``sigma0`` -- the part's ranging accuracy at short range. Qorvo (Decawave) quote about 10 cm
  for the DW1000 (DW1000 datasheet, version 2.17, section 1 "Overview": "ranging accuracy to
  within 10 cm") and the DW3000 (DW3000 family datasheet: "+-10 cm" two-way-ranging accuracy);
  we read the figure as one standard deviation.
* ``k`` -- the growth of the noise with distance (the signal-to-noise ratio of the first path
  falls with range, so the time-of-arrival jitter grows). ASSUMED (ours): 1 mm per metre, so
  that the noise doubles between 10 cm at short range and about 17 cm at 140 m.
* Line of sight: the straight segment from the station to the vehicle is tested against the
  world's buildings and decks (:func:`segment_blocked`, the slab test of
  :func:`quadnav.sensors.gnss.ray_hits_box`). A blocked path gives no range when
  ``nlos_bias_m = 0`` (the default: the receiver's first-path quality check discards it). With
  ``nlos_bias_m > 0`` the range arrives through the obstacle or by a reflection, late: a
  positive bias (Dardari et al., "Ranging with ultrawide bandwidth signals in multipath
  environments", Proc. IEEE 97(2), 2009: NLOS propagation only adds delay), drawn per sample
  from an exponential distribution of mean ``nlos_bias_m`` (the exponential is OUR choice). The
  filters do not model it; their innovation gate rejects what it can.
* ``max_range_m`` -- 100 m by default: ASSUMED (ours), within the DW1000's quoted line-of-sight
  range (up to 290 m at 110 kb/s, datasheet section 1) and what a 6.8 Mb/s link closes in
  practice. The rate (10 Hz per station) is ASSUMED too; the parts range far faster.

Not modelled: the antenna delays' calibration residual (a constant per station), clock drift
between the two ways (double-sided TWR removes most of it), multipath on a clear line of sight,
the vehicle's body shadowing its own antenna.

Noise is drawn up front in NumPy from the run's ``ranging`` stream, station by station in order
(``n`` white normals, then ``n`` unit exponentials), so adding a station at the end does not
change the others' numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._jit import jit
from ..noise import lane_normals, uniform_rows
from ..validation import ScenarioError, check_nonnegative, check_range
from .gnss import ray_hits_box

#: Largest number of stations (each is one source of the fused filters).
MAX_STATIONS = 16


@jit
def segment_blocked(p: np.ndarray, q: np.ndarray, obstacles: np.ndarray) -> bool:
    """True when the straight segment between the points ``p`` and ``q`` (3,) [m] crosses any
    obstacle row of ``obstacles`` (``(m, 7)``, :func:`quadnav.sensors.gnss.obstacle_array`).

    A box meets the line ``p + t (q - p)`` in an interval of ``t``; the ray from ``p`` towards
    ``q`` hits it when the interval ends after ``p``, the ray from ``q`` towards ``p`` when it
    starts before ``q``: both together mean the interval overlaps the segment (the box is
    convex). A point inside an obstacle is blocked.
    """
    d0, d1, d2 = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    if d0 == 0.0 and d1 == 0.0 and d2 == 0.0:
        return False
    for i in range(obstacles.shape[0]):
        box = obstacles[i]
        if ray_hits_box(p, d0, d1, d2, box, 0.0) and ray_hits_box(q, -d0, -d1, -d2, box, 0.0):
            return True
    return False


@dataclass(frozen=True)
class RangingParams:
    """The ``[ranging]`` section: RF (UWB) ground stations the vehicle ranges to.

    Parameters
    ----------
    stations_m : tuple of [x, y, z]
        Station positions in the world frame [m]; none (the default): no ranging.
    max_range_m : float
        Largest distance at which a station gives a range [m].
    sigma0_m : float
        Range noise at short range [m] (DW1000/DW3000: 10 cm).
    sigma_per_m : float
        Growth of the range noise with distance [m per m]; ``sigma = hypot(sigma0, k r)``.
    nlos_bias_m : float
        Mean of the positive NLOS bias [m] of a blocked path; 0: a blocked path gives nothing.
    rate_hz : float
        Ranges per second to each station [Hz]; must divide ``physics.rate_hz``.
    gate_sigma : float
        Innovation gate in standard deviations.
    """

    stations_m: tuple[tuple[float, float, float], ...] = ()
    max_range_m: float = 100.0
    sigma0_m: float = 0.10
    sigma_per_m: float = 0.001
    nlos_bias_m: float = 0.0
    rate_hz: float = 10.0
    gate_sigma: float = 5.0

    def __post_init__(self) -> None:
        if len(self.stations_m) > MAX_STATIONS:
            raise ScenarioError(
                "stations_m", f"at most {MAX_STATIONS} stations, got {len(self.stations_m)}"
            )
        for i, st in enumerate(self.stations_m):
            if len(st) != 3 or not all(math.isfinite(v) for v in st):
                raise ScenarioError(f"stations_m[{i}]", f"must be [x, y, z] in metres, got {st!r}")
        check_range("max_range_m", self.max_range_m, 0.1, 1e5)
        check_range("sigma0_m", self.sigma0_m, 1e-4, 100.0)
        check_range("sigma_per_m", self.sigma_per_m, 0.0, 1.0)
        check_nonnegative("nlos_bias_m", self.nlos_bias_m)
        check_range("rate_hz", self.rate_hz, 0.01, 1000.0)
        check_range("gate_sigma", self.gate_sigma, 1.0, 1e6)

    @property
    def enabled(self) -> bool:
        return len(self.stations_m) > 0


def ranging_noise(n: int, n_stations: int, key: np.ndarray) -> list[np.ndarray]:
    """Unit noise of ``n`` samples per station: a list of ``(n, 2)`` arrays (white normal,
    unit exponential). Station ``j``'s sample ``i``: the normal from block 0 of counter
    ``(i, j)``, the exponential ``-log(1 - u)`` from the uniform of block 1."""
    z = lane_normals(key, n, n_stations, 1)
    out = []
    for j in range(n_stations):
        u = uniform_rows(key, n, 1, j, 1)[:, 0]
        out.append(np.column_stack([z[:, j, 0], -np.log1p(-u)]))
    return out
