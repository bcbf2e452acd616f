"""The three-axis magnetometer as a measurement source (:mod:`quadnav.sensors.magnetometer`).

Three rows, the body-frame field [uT], and three aid states, the hard-iron offset ``b`` [uT]
(body frame, additive in the error coordinates)::

    z = h(x) + v = R^T m_w + b + v

With the filters' attitude error (``R+ = Exp(c) R``, ``c = E(eta) d_eta``, as for the beacons:
:mod:`quadnav.navigation.sources.beacons`)::

    H_eta = R^T [m_w]x E(eta),     H_b = I

The soft-iron matrix of the sensor model is not in ``h`` (the filters assume a calibrated
part). ``R`` = diag of the part's noise squared.

``par``: m_w (3) [uT], noise std (3) [uT], the true hard-iron offset (3) [uT], the soft-iron
matrix (9, row-major). Noise row: three unit normals.
"""

from __future__ import annotations

import numpy as np

from ..._jit import jit
from ...sensors.magnetometer import magnetometer_noise
from ..rotations import _euler_jac, _rot_euler
from .base import SourceSetup
from .beacons import rotated_skew_rows

NAME = "magnetometer"
DIM = 3
STATE_NAMES = ("mag_bias_x_uT", "mag_bias_y_uT", "mag_bias_z_uT")


def setup(scenario, n_ticks: int, key: np.ndarray) -> SourceSetup | None:
    """This run's magnetometer; ``None`` without one (``magnetometer.preset = "none"``)."""
    m = scenario.magnetometer
    if not m.enabled:
        return None
    spec = m.spec()
    div = scenario.ticks("magnetometer")
    w, b = magnetometer_noise(n_ticks // div + 1, key)
    hard = b * spec.hard_iron_std_uT
    par = np.concatenate(
        [m.field(), spec.noise_uT, hard, np.asarray(m.soft_iron, dtype=float).ravel()]
    )
    return SourceSetup(
        name=NAME,
        dim=DIM,
        div=div,
        gate_sigma=float(m.gate_sigma),
        par=par,
        noise=w,
        state_names=STATE_NAMES,
        state_std0=np.full(3, spec.hard_iron_std_uT),
        state_psd=np.full(3, spec.bias_psd_uT2_per_s),
    )


@jit
def measure(par: np.ndarray, e: np.ndarray, x_true: np.ndarray, world: np.ndarray,
            z: np.ndarray, R: np.ndarray) -> bool:  # fmt: skip
    """One reading from the truth ``x_true`` (12,; attitude at 3..5): ``S R^T m_w + b + v``."""
    Rt = _rot_euler(x_true[3], x_true[4], x_true[5])
    b0 = Rt[0] * par[0] + Rt[3] * par[1] + Rt[6] * par[2]  # R^T m_w
    b1 = Rt[1] * par[0] + Rt[4] * par[1] + Rt[7] * par[2]
    b2 = Rt[2] * par[0] + Rt[5] * par[1] + Rt[8] * par[2]
    for i in range(3):
        S0, S1, S2 = par[9 + 3 * i], par[10 + 3 * i], par[11 + 3 * i]
        z[i] = S0 * b0 + S1 * b1 + S2 * b2 + par[6 + i] + par[3 + i] * e[i]
        for j in range(3):
            R[i, j] = 0.0
        R[i, i] = par[3 + i] * par[3 + i]
    return np.isfinite(z[0]) and np.isfinite(z[1]) and np.isfinite(z[2])


@jit
def h(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, out: np.ndarray) -> None:
    """Predicted body-frame field [uT]: ``R^T m_w + b`` (``rot`` row-major, ``b = x[a0:a0+3]``)."""
    for i in range(3):
        out[i] = rot[i] * par[0] + rot[3 + i] * par[1] + rot[6 + i] * par[2] + x[a0 + i]


@jit
def jacobian(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, H: np.ndarray) -> None:
    """``H_eta = R^T [m_w]x E(eta)``, ``H_b = I`` (module docstring)."""
    rotated_skew_rows(rot, (par[0], par[1], par[2]), _euler_jac(x[7], x[8]), H)
    for i in range(3):
        H[i, a0 + i] = 1.0
