"""Optical beacons (ground searchlights) seen by an on-board camera: the paper's Table 2 aid (c).

The paper compares its controller with "two ground searchlights with a 50 m range". Here each
beacon is a light of known size at a known world position (frame of :mod:`quadnav.frames`),
and a camera on the vehicle that sees it measures where it is, in the body frame::

    w      = b - p                     (world vector from the vehicle to the beacon [m])
    z      = R^T w + v                 (body frame [m]: R body-to-world, as in frames.py)

from the light's direction in the image (bearing) and its apparent size (range). With ``d =
|w|``, ``u = R^T w / d`` and the camera's angular noise ``sigma_a`` [rad] (centroid and
calibration error of the light's image), the error of each part is::

    across the line of sight:  sigma_perp = hypot(sigma_a d, f)        (bearing noise x distance)
    along it:                  sigma_par  = hypot(sigma_a d^2 / s, f)  (range from the apparent
                                                                        size alpha = s / d of a
                                                                        light of diameter s:
                                                                        dd = d^2/s dalpha)
    R = sigma_perp^2 (I - u u^T) + sigma_par^2 u u^T

so the fix degrades with distance: linearly across, quadratically along the line of sight.
``f`` is a floor: what the camera-to-IMU calibration and the image's time stamp leave
(ASSUMED, ours: 5 cm). Without it a light seen from a metre away would be a sub-millimetre fix,
far finer than any of those, and the filters would lock onto errors they do not model.
A beacon gives a sample only within ``max_range_m`` (the paper's 50 m) and with a clear line
of sight (:func:`quadnav.sensors.ranging.segment_blocked` against the world's buildings and
decks).

Defaults: ``sigma_a`` = 1 mrad, ASSUMED (ours): three pixels of a Raspberry Pi Camera Module 2
(Sony IMX219, 3280 px across a 62.2 deg horizontal field of view: 0.33 mrad per pixel, from the
Raspberry Pi camera documentation), for the light's blur, the lens calibration residual and the
camera-to-body alignment. ``s`` = 0.5 m, ASSUMED: the lens of a searchlight. ``rate_hz`` =
10 Hz: ASSUMED, a detector running on every third frame of 30 fps video.

Not modelled: the camera's field of view (a gimballed or fisheye camera that sees the whole
lower hemisphere is assumed), daylight washing the light out, misdetections, the image's
latency and the camera's lever arm.

Noise: three unit normals per sample and beacon, drawn up front from the run's ``beacons``
stream, beacon by beacon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..noise import lane_normals
from ..validation import ScenarioError, check_range

#: Largest number of beacons (each is one source of the fused filters).
MAX_BEACONS = 16


@dataclass(frozen=True)
class BeaconParams:
    """The ``[beacons]`` section: optical beacons (ground searchlights) a camera sees.

    Parameters
    ----------
    positions_m : tuple of [x, y, z]
        Beacon positions in the world frame [m]; none (the default): no beacons.
    max_range_m : float
        Largest distance at which a beacon is detected [m] (the paper: 50 m).
    angle_sigma_rad : float
        The camera's angular noise [rad].
    size_m : float
        Diameter of the light [m], which gives the range from its apparent size.
    floor_sigma_m : float
        Floor of the fix's noise [m] on every axis (calibration, time stamping).
    rate_hz : float
        Fixes per second from each beacon [Hz]; must divide ``physics.rate_hz``.
    gate_sigma : float
        Innovation gate in standard deviations.
    """

    positions_m: tuple[tuple[float, float, float], ...] = ()
    max_range_m: float = 50.0
    angle_sigma_rad: float = 1e-3
    size_m: float = 0.5
    floor_sigma_m: float = 0.05
    rate_hz: float = 10.0
    gate_sigma: float = 5.0

    def __post_init__(self) -> None:
        if len(self.positions_m) > MAX_BEACONS:
            raise ScenarioError(
                "positions_m", f"at most {MAX_BEACONS} beacons, got {len(self.positions_m)}"
            )
        for i, b in enumerate(self.positions_m):
            if len(b) != 3 or not all(math.isfinite(v) for v in b):
                raise ScenarioError(f"positions_m[{i}]", f"must be [x, y, z] in metres, got {b!r}")
        check_range("max_range_m", self.max_range_m, 0.1, 1e4)
        check_range("angle_sigma_rad", self.angle_sigma_rad, 1e-6, 0.5)
        check_range("size_m", self.size_m, 0.01, 100.0)
        check_range("floor_sigma_m", self.floor_sigma_m, 0.0, 100.0)
        check_range("rate_hz", self.rate_hz, 0.01, 1000.0)
        check_range("gate_sigma", self.gate_sigma, 1.0, 1e6)

    @property
    def enabled(self) -> bool:
        return len(self.positions_m) > 0


def beacon_noise(n: int, n_beacons: int, key: np.ndarray) -> list[np.ndarray]:
    """Unit normals ``(n, 3)`` per beacon (across, across, along the line of sight): beacon
    ``b``'s sample ``i`` from counter ``(i, b)`` of the stream whose key is ``key``."""
    z = lane_normals(key, n, n_beacons, 3)
    return [np.ascontiguousarray(z[:, b]) for b in range(n_beacons)]
