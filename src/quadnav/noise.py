"""Random processes shared by the sensor and wind models (ground floor: imports nothing above).

Kept apart from :mod:`quadnav.sensors.imu` because the wind model in :mod:`quadnav.vehicle`
uses it too, and the vehicle must not import the sensors.
"""

from __future__ import annotations

import math

import numpy as np


def gauss_markov_coefficients(
    sigma: float, correlation_time_s: float, rate_hz: float
) -> tuple[float, float]:
    """``(phi, q)`` of :func:`gauss_markov_sequence`: ``phi = exp(-1 / (rate_hz T_c))`` and
    ``q = sigma sqrt(1 - phi^2)`` (through ``expm1``, accurate for ``rate_hz T_c >> 1``)."""
    phi = math.exp(-1.0 / (rate_hz * correlation_time_s))
    q = sigma * math.sqrt(-math.expm1(-2.0 / (rate_hz * correlation_time_s)))  # sqrt(1 - phi^2)
    return phi, q


def gauss_markov_sequence(
    sigma: float, correlation_time_s: float, rate_hz: float, z: np.ndarray
) -> np.ndarray:
    """Exact discrete first-order Gauss-Markov process from standard normals ``z`` (n, ...).

    ``b_0 = sigma z_0`` (stationary start), ``b_k = phi b_{k-1} + sigma sqrt(1 - phi^2) z_k``
    with ``phi = exp(-1 / (rate_hz T_c))``. The result has the shape of ``z`` and stationary
    standard deviation ``sigma``; its continuous-time PSD is ``2 sigma^2 T_c / (1 + (w T_c)^2)``.
    """
    from scipy.signal import lfilter  # on use: scipy.signal takes over a second to import

    z = np.asarray(z, dtype=float)
    if z.shape[0] == 0:
        return z.copy()
    phi, q = gauss_markov_coefficients(sigma, correlation_time_s, rate_hz)
    out = np.empty_like(z)
    out[0] = sigma * z[0]
    if z.shape[0] > 1:
        zi = (phi * out[0])[np.newaxis, ...]
        out[1:], _ = lfilter([q], [1.0, -phi], z[1:], axis=0, zi=zi)
    return out
