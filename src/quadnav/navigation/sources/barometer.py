"""The barometer as a measurement source of the fused filters (:mod:`quadnav.sensors.barometer`).

One row, the altitude the barometer reports [m, world z up], and one aid state, the
barometer's altitude offset ``b`` [m] (appended to the fused state by the registry)::

    z = h(x) + v = p_z + b + v,     H = d h / d (error) : 1 at p_z, 1 at b

(``p_z`` is additive in the filters' error coordinates, as ``b`` is.) ``R`` is the part's white
noise turned into metres at the reported altitude, ``(noise_pa / (-dp/dh))^2``. The offset
(turn-on plus Gauss-Markov drift in the sensor model) is a random walk in the filters, of
density ``sqrt(2 sigma_d^2 / T_c)`` (the drift's short-term growth, as the IMU biases are
modelled in :func:`quadnav.navigation.fused.imu_sensor_noise`), starting at zero with the std
``sqrt(turn_on^2 + sigma_d^2)``: every figure from the sensor model.
"""

from __future__ import annotations

import math

import numpy as np

from ..._jit import jit
from ...sensors.barometer import (
    PA_PER_M,
    barometer_errors,
    isa_altitude,
    isa_pa_per_m,
    isa_pressure,
)
from .base import SourceSetup

NAME = "barometer"
DIM = 1
STATE_NAMES = ("baro_offset_m",)


def setup(scenario, n_ticks: int, key: np.ndarray) -> SourceSetup | None:
    """This run's barometer: ``None`` without one (``barometer.preset = "none"``)."""
    b = scenario.barometer
    if not b.enabled:
        return None
    spec = b.spec()
    div = scenario.ticks("barometer")
    err = barometer_errors(spec, n_ticks // div + 1, b.rate_hz, key)
    noise = np.column_stack([err.white_pa, err.drift_pa + err.turn_on_pa])
    drift_m = spec.offset_drift_std_pa / PA_PER_M
    return SourceSetup(
        name=NAME,
        dim=DIM,
        div=div,
        gate_sigma=float(b.gate_sigma),
        par=np.array([spec.noise_pa]),
        noise=noise,
        state_names=STATE_NAMES,
        state_std0=np.array([math.hypot(spec.turn_on_std_pa / PA_PER_M, drift_m)]),
        state_psd=np.array([2.0 * drift_m**2 / spec.offset_correlation_time_s]),
    )


@jit
def measure(par: np.ndarray, e: np.ndarray, x_true: np.ndarray, world: np.ndarray,
            z: np.ndarray, R: np.ndarray) -> bool:  # fmt: skip
    """One sample from the truth: ``x_true`` (12,) the vehicle state (``x_true[2]`` altitude [m]),
    ``e`` this sample's pressure errors [Pa] (white, offset). Writes ``z[0]`` [m] and
    ``R[0, 0]`` [m^2]; False if the pressure left the model's range."""
    p = isa_pressure(x_true[2]) + e[0] + e[1]
    if not p > 0.0:
        return False
    z[0] = isa_altitude(p)
    s = par[0] / isa_pa_per_m(z[0])
    R[0, 0] = s * s
    return np.isfinite(z[0]) and R[0, 0] >= 0.0


@jit
def h(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, out: np.ndarray) -> None:
    """Predicted altitude [m] of the fused state ``x``: ``p_z + b`` (``b = x[a0]``)."""
    out[0] = x[2] + x[a0]


@jit
def jacobian(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, H: np.ndarray) -> None:
    """Row of ``H`` w.r.t. the error coordinates (written into a zeroed ``H``)."""
    H[0, 2] = 1.0
    H[0, a0] = 1.0
