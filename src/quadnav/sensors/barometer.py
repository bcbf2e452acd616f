"""Barometric altimeter from a real part: pressure errors and the altitude a flight computer reads.

The sensor reads the static pressure at the vehicle's true altitude ``h`` (world ``z`` [m],
up) in the ICAO standard atmosphere (ISA, troposphere), plus three error terms [Pa]::

    p_k   = p_ISA(h_k) + e_turn_on + e_drift,k + e_white,k
    z_k   = h_ISA(p_k)                              (the altitude reported [m])

* ``e_white`` -- white noise, one draw per output sample, of std ``noise_pa`` (the datasheet's
  RMS noise at the chosen oversampling / filter setting, which sets the output rate).
* ``e_drift`` -- a slowly drifting offset: a first-order Gauss-Markov process of stationary
  std ``offset_drift_std_pa`` and correlation time ``offset_correlation_time_s``, discretised
  exactly (:func:`quadnav.noise.gauss_markov_sequence`), started from its stationary
  distribution. It stands for the temperature dependence of the offset (the datasheet's
  temperature coefficient of offset times the temperature change of the board in flight).
* ``e_turn_on`` -- a constant per run, ``N(0, turn_on_std_pa^2)``: what is left between the
  baro's altitude zero and the world's after the start-up calibration (the datasheet's relative
  accuracy).

The world's ``z = 0`` is the ISA sea level (101 325 Pa, 288.15 K); at these altitudes one metre
is about 12.0 Pa (:data:`PA_PER_M`). Weather (the ambient pressure changing over a flight) and
the prop wash on the static port are not modelled; a user who wants them raises the figures
(``[barometer]`` fields override the preset and are recorded in the scenario).

Errors are drawn up front in NumPy from one generator in a fixed order and fixed sizes (one
turn-on draw, then ``n`` drift normals, then ``n`` white normals) whatever the figures, so
changing one figure never changes the random numbers behind another. The compiled loop only
evaluates :func:`isa_pressure` and :func:`isa_altitude`
(:mod:`quadnav.navigation.sources.barometer`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit
from ..noise import gauss_markov_sequence, normal_rows, run_generator
from ..validation import (
    ScenarioError,
    check_choice,
    check_nonnegative,
    check_positive,
    check_range,
)

#: ISA sea-level pressure [Pa], temperature [K], tropospheric lapse rate [K/m] (ICAO Doc 7488).
ISA_P0_PA = 101325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_PER_M = 0.0065
#: ``g0 M / (R* L)`` of the ISA troposphere (g0 = 9.80665 m/s^2, M = 0.0289644 kg/mol,
#: R* = 8.3144598 J/(mol K)).
ISA_EXPONENT = 9.80665 * 0.0289644 / (8.3144598 * ISA_LAPSE_K_PER_M)
#: ``-dp/dh`` at sea level, ``rho0 g0`` [Pa/m] (about 12.01): the scale from pressure to height.
PA_PER_M = ISA_P0_PA * ISA_EXPONENT * ISA_LAPSE_K_PER_M / ISA_T0_K


@jit
def isa_pressure(h_m: float) -> float:
    """ISA static pressure [Pa] at the geopotential altitude ``h_m`` [m] (troposphere)."""
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_PER_M * h_m / ISA_T0_K) ** ISA_EXPONENT


@jit
def isa_altitude(p_pa: float) -> float:
    """Inverse of :func:`isa_pressure`: the altitude [m] of the static pressure ``p_pa`` [Pa]."""
    return ISA_T0_K / ISA_LAPSE_K_PER_M * (1.0 - (p_pa / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))


@jit
def isa_pa_per_m(h_m: float) -> float:
    """``-dp/dh`` [Pa/m] of the ISA at ``h_m`` [m]: how many pascals one metre of height is."""
    base = 1.0 - ISA_LAPSE_K_PER_M * h_m / ISA_T0_K
    return ISA_P0_PA * ISA_EXPONENT * ISA_LAPSE_K_PER_M / ISA_T0_K * base ** (ISA_EXPONENT - 1.0)


@dataclass(frozen=True)
class BarometerSpec:
    """A barometer's error figures, in datasheet units (pascal).

    Parameters
    ----------
    name : str
        Part name.
    noise_pa : float
        RMS white noise of one output sample [Pa].
    offset_drift_std_pa : float
        Stationary std of the drifting offset [Pa] (Gauss-Markov).
    offset_correlation_time_s : float
        Its correlation time [s].
    turn_on_std_pa : float
        Std of the constant offset left after start-up [Pa].
    max_rate_hz : float
        Highest output data rate of the part [Hz]; a scenario's ``rate_hz`` may not exceed it.
    """

    name: str
    noise_pa: float
    offset_drift_std_pa: float
    offset_correlation_time_s: float
    turn_on_std_pa: float
    max_rate_hz: float

    def __post_init__(self) -> None:
        check_nonnegative("noise_pa", self.noise_pa)
        check_nonnegative("offset_drift_std_pa", self.offset_drift_std_pa)
        check_range("offset_correlation_time_s", self.offset_correlation_time_s, 1e-3, 1e9)
        check_nonnegative("turn_on_std_pa", self.turn_on_std_pa)
        check_positive("max_rate_hz", self.max_rate_hz)

    # Altitude equivalents at sea level [m] (what the filters' offset state is in).
    @property
    def noise_m(self) -> float:
        return self.noise_pa / PA_PER_M

    @property
    def offset_drift_std_m(self) -> float:
        return self.offset_drift_std_pa / PA_PER_M

    @property
    def turn_on_std_m(self) -> float:
        return self.turn_on_std_pa / PA_PER_M


def bmp388() -> BarometerSpec:
    """Bosch Sensortec BMP388, the barometer of many current flight controllers.

    Sources (BMP388 datasheet, BST-BMP388-DS001, revision 1.0, January 2018, Table 1
    "Parameter specification", and Bosch's product page for the part):

    * Relative accuracy +-0.08 hPa (= +-8 Pa, about +-0.66 m), 900..1100 hPa, 25..40 deg C: taken
      as the one-sigma turn-on offset between the baro's altitude zero and the world's. Reading
      a "typical +-" figure as one standard deviation is OUR reading; the datasheet does not
      define it. (The absolute accuracy, +-0.5 hPa, concerns the absolute pressure, which a
      flight computer removes by zeroing the altitude at take-off, so it is not used.)
    * Temperature coefficient of offset 0.75 Pa/K: the drift. ASSUMED (ours): the board's
      temperature wanders by 2 K (one sigma) over a flight with a correlation time of 300 s
      (the thermal time constant of a board inside an airframe), so the drift is a
      Gauss-Markov offset of 1.5 Pa (about 0.12 m) and 300 s.
    * RMS noise 1.3 Pa per sample: the datasheet's own setting for 50 Hz, its "Drone" use case
      (BST-BMP388-DS001, Table 9 "Recommended filter settings based on use cases": normal
      mode, pressure oversampling x8, IIR coefficient 2, ODR 50 Hz, RMS noise 11 cm; read as
      open driver code quotes the table), at
      12.0 Pa/m near sea level: 0.11 x 12.0 = 1.32 Pa. The figure is the IIR-filtered
      output's, so successive samples are slightly correlated; white noise is the nearest model.
      (The part's lowest-bandwidth, highest-resolution setting reaches 0.03 Pa, but not at
      50 Hz; a user flying it sets ``barometer.noise_pa``.)
    * Output data rate up to 200 Hz.
    """
    return BarometerSpec(
        name="BMP388",
        noise_pa=1.32,
        offset_drift_std_pa=0.75 * 2.0,
        offset_correlation_time_s=300.0,
        turn_on_std_pa=8.0,
        max_rate_hz=200.0,
    )


#: Barometer presets by scenario name (``barometer.preset``); ``"none"``: no barometer.
BAROMETER_PRESETS = {"bmp388": bmp388}


class BarometerErrors(NamedTuple):
    """Pressure errors of one run [Pa], one row per output sample."""

    white_pa: np.ndarray  # (n,)
    drift_pa: np.ndarray  # (n,) Gauss-Markov drift
    turn_on_pa: float


def barometer_errors(
    spec: BarometerSpec, n: int, rate_hz: float, key: np.ndarray
) -> BarometerErrors:
    """Draw ``n`` samples of the pressure errors at ``rate_hz`` [Hz] (module docstring) from
    the barometer stream's key ((2,) uint64): sample ``i`` takes the drift's and the white
    noise's normals of counter ``i``, whatever the figures; the turn-on offset is drawn once
    per run (:func:`~quadnav.noise.run_generator`).
    """
    check_positive("rate_hz", rate_hz)
    turn_on = float(run_generator(key).standard_normal()) * spec.turn_on_std_pa
    z = normal_rows(key, n, 2)
    zd, zw = z[:, 0], z[:, 1]
    drift = gauss_markov_sequence(
        spec.offset_drift_std_pa, spec.offset_correlation_time_s, rate_hz, zd
    )
    return BarometerErrors(zw * spec.noise_pa, drift, turn_on)


def offset_altitude_m(h_m: np.ndarray, offset_pa: np.ndarray) -> np.ndarray:
    """The altitude error [m] that a pressure offset [Pa] gives at the true altitude ``h_m``:
    ``h_ISA(p_ISA(h) + offset) - h`` (about ``-offset / PA_PER_M``). NumPy, for analysis."""
    h = np.asarray(h_m, dtype=float)
    p = ISA_P0_PA * (1.0 - ISA_LAPSE_K_PER_M * h / ISA_T0_K) ** ISA_EXPONENT + offset_pa
    alt = ISA_T0_K / ISA_LAPSE_K_PER_M * (1.0 - (p / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))
    return alt - h


def gm_std_per_sample(sigma: float, tau_s: float, rate_hz: float) -> float:
    """Driving-noise std of the discrete Gauss-Markov step at ``rate_hz`` [Hz]:
    ``sigma sqrt(1 - phi^2)``."""
    return sigma * math.sqrt(-math.expm1(-2.0 / (rate_hz * tau_s)))


@dataclass(frozen=True)
class BarometerParams:
    """The ``[barometer]`` section: a barometric altimeter the fused filters fuse.

    Parameters
    ----------
    preset : str
        ``"none"`` (no barometer, the default) or a part of :data:`BAROMETER_PRESETS`
        (``"bmp388"``).
    rate_hz : float
        Output data rate [Hz]; must divide ``physics.rate_hz`` and not exceed the part's.
    noise_pa : float or None
        RMS white noise per sample [Pa]; ``None``: the preset's. Set it for an oversampling
        setting noisier than the preset's, or to stand for prop wash.
    gate_sigma : float
        Innovation gate in standard deviations (PX4 ``EKF2_BARO_GATE``, default 5).
    """

    preset: str = "none"
    rate_hz: float = 50.0
    noise_pa: float | None = None
    gate_sigma: float = 5.0

    def __post_init__(self) -> None:
        check_choice("preset", self.preset, ("none", *BAROMETER_PRESETS))
        check_range("rate_hz", self.rate_hz, 0.01, 100000.0)
        if self.noise_pa is not None:
            check_nonnegative("noise_pa", self.noise_pa)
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

    def spec(self) -> BarometerSpec:
        """The part's figures, with ``noise_pa`` replaced where the scenario sets it."""
        base = BAROMETER_PRESETS[self.preset]()
        if self.noise_pa is None:
            return base
        return dataclasses.replace(base, noise_pa=float(self.noise_pa))
