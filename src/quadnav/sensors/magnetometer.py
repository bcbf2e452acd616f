"""Three-axis magnetometer: the heading aid (yaw drift dominates long dead reckoning).

The local geomagnetic field, from its total intensity ``F`` [uT], inclination ``I`` (dip,
positive downwards) and declination ``D`` (east of true north), in the world frame of
:mod:`quadnav.frames` (x east, y north, z up)::

    m_w = F (cos I sin D, cos I cos D, -sin I)

and the sensor's reading in the body frame (``R`` body-to-world of the true attitude)::

    z = S R^T m_w + b_hard + v,     v ~ N(0, diag(sigma_x^2, sigma_y^2, sigma_z^2))

* ``b_hard`` -- the hard-iron offset [uT] left after the compass calibration (the airframe's
  magnetised parts and currents, and the part's own zero-field offset): a constant per run,
  drawn ``N(0, hard_iron_std_uT^2)`` per axis. The fused filters estimate it (three aid states,
  prior std ``hard_iron_std_uT``, random walk of ``bias_psd_uT2_per_s``).
* ``S`` -- the soft-iron matrix left after calibration (identity by default): the filters do
  not model it, so a user-set ``S`` is an unmodelled error (a heading error of order the
  off-diagonal terms).
* ``sigma`` -- the part's RMS noise per sample, from the preset.

**LIS3MDL preset** (STMicroelectronics LIS3MDL datasheet, DocID024204, Table 3 "Magnetic
characteristics"): RMS noise in ultra-high-performance mode 3.2 mgauss (x, y) and 4.1 mgauss
(z), i.e. 0.32 and 0.41 uT (1 gauss = 100 uT); output data rate up to 80 Hz in the regular
settings (higher only in its FAST_ODR mode). Its zero-gauss offset (+-1 gauss uncalibrated) is
removed by the compass calibration; the residual ``hard_iron_std_uT`` = 1 uT is ASSUMED (ours:
about 2 % of the Earth's field, a calibration that leaves a degree or so of heading error), as
is the offset's drift, ``bias_psd_uT2_per_s`` = 1e-4 (0.1 uT of random walk in 100 s).

**Local field default**: Paris (48.85 N, 2.35 E, the latitude and longitude of the shipped
GNSS scenarios) in 2025 from the World Magnetic Model WMM2025 (NOAA NCEI / BGS, "The US/UK
World Magnetic Model for 2025-2030"), rounded: F = 48 uT, I = 64 deg, D = 1.5 deg E. Set
``magnetometer.field_*`` for another place.

Not modelled: the motors' and the battery's current-dependent field (a throttle-dependent
offset), scale-factor temperature drift, magnetic anomalies near buildings and steel decks
(which in a street canyon can reach several uT), the part's saturation.

Noise: three unit normals per sample, then three for the hard-iron offset, drawn up front from
the run's ``magnetometer`` stream in this fixed order.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..noise import normal_rows, run_generator
from ..validation import ScenarioError, check_choice, check_nonnegative, check_range


@dataclass(frozen=True)
class MagnetometerSpec:
    """A magnetometer's figures: ``noise_uT`` RMS noise per axis (x, y, z) [uT], the calibration
    residual ``hard_iron_std_uT`` [uT], its random-walk PSD [uT^2/s], the highest output
    rate [Hz]."""

    name: str
    noise_uT: tuple[float, float, float]
    hard_iron_std_uT: float
    bias_psd_uT2_per_s: float
    max_rate_hz: float


def lis3mdl() -> MagnetometerSpec:
    """STMicroelectronics LIS3MDL (module docstring for the sources of each figure)."""
    return MagnetometerSpec("LIS3MDL", (0.32, 0.32, 0.41), 1.0, 1e-4, 80.0)


#: Magnetometer presets by scenario name (``magnetometer.preset``); ``"none"``: none.
MAGNETOMETER_PRESETS = {"lis3mdl": lis3mdl}


def field_world(strength_uT: float, inclination_deg: float, declination_deg: float) -> np.ndarray:
    """The geomagnetic field vector ``m_w`` (3,) [uT] in the world frame (x east, y north,
    z up) from ``F``, ``I`` (positive down) and ``D`` (positive east)."""
    i, d = math.radians(inclination_deg), math.radians(declination_deg)
    h = strength_uT * math.cos(i)
    return np.array([h * math.sin(d), h * math.cos(d), -strength_uT * math.sin(i)])


@dataclass(frozen=True)
class MagnetometerParams:
    """The ``[magnetometer]`` section: a three-axis magnetometer the fused filters fuse.

    Parameters
    ----------
    preset : str
        ``"none"`` (the default) or a part of :data:`MAGNETOMETER_PRESETS` (``"lis3mdl"``).
    rate_hz : float
        Output data rate [Hz]; must divide ``physics.rate_hz`` and not exceed the part's.
    field_strength_uT, field_inclination_deg, field_declination_deg : float
        The local geomagnetic field: total intensity [uT], dip [deg, positive down],
        declination [deg, positive east].
    hard_iron_std_uT : float or None
        Std of the hard-iron offset left after calibration [uT]; ``None``: the preset's.
    soft_iron : 3 x 3 numbers
        Soft-iron matrix left after calibration (row-major rows); the filters assume identity.
    gate_sigma : float
        Innovation gate in standard deviations.
    """

    preset: str = "none"
    rate_hz: float = 10.0
    field_strength_uT: float = 48.0
    field_inclination_deg: float = 64.0
    field_declination_deg: float = 1.5
    hard_iron_std_uT: float | None = None
    soft_iron: tuple[
        tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]
    ] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    gate_sigma: float = 5.0

    def __post_init__(self) -> None:
        check_choice("preset", self.preset, ("none", *MAGNETOMETER_PRESETS))
        check_range("rate_hz", self.rate_hz, 0.01, 1000.0)
        check_range("field_strength_uT", self.field_strength_uT, 1.0, 1000.0)
        check_range("field_inclination_deg", self.field_inclination_deg, -90.0, 90.0)
        check_range("field_declination_deg", self.field_declination_deg, -180.0, 180.0)
        if self.hard_iron_std_uT is not None:
            check_nonnegative("hard_iron_std_uT", self.hard_iron_std_uT)
        S = np.array(self.soft_iron, dtype=float)
        if not np.all(np.abs(S) <= 10.0) or not np.linalg.det(S) > 0.01:
            raise ScenarioError(
                "soft_iron", "must be a 3 x 3 matrix of entries within +-10 and determinant > 0.01"
            )
        check_range("gate_sigma", self.gate_sigma, 1.0, 1e6)
        if self.enabled and self.rate_hz > self.spec().max_rate_hz:
            raise ScenarioError(
                "rate_hz",
                f"{self.rate_hz:g} Hz is above the {self.spec().name}'s highest output rate "
                f"({self.spec().max_rate_hz:g} Hz)",
            )

    @property
    def enabled(self) -> bool:
        return self.preset != "none"

    def spec(self) -> MagnetometerSpec:
        """The part's figures, with ``hard_iron_std_uT`` replaced where the scenario sets it."""
        base = MAGNETOMETER_PRESETS[self.preset]()
        if self.hard_iron_std_uT is None:
            return base
        return dataclasses.replace(base, hard_iron_std_uT=float(self.hard_iron_std_uT))

    def field(self) -> np.ndarray:
        """The local field ``m_w`` (3,) [uT] in the world frame."""
        return field_world(
            self.field_strength_uT, self.field_inclination_deg, self.field_declination_deg
        )


def magnetometer_noise(n: int, key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``n`` samples of unit white noise ``(n, 3)`` (sample ``i`` from counter ``i``) and the
    unit hard-iron draw ``(3,)`` (once per run, :func:`~quadnav.noise.run_generator`)."""
    return normal_rows(key, n, 3), run_generator(key).standard_normal(3)
