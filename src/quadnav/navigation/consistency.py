"""Filter consistency: NEES of state groups and the chi-square bounds they are judged by.

A filter's covariance ``P`` is a claim about its error ``e = x_hat - x``: if the claim is
true, the normalised estimation error squared ``NEES = e^T P^-1 e`` of a d-dimensional group
is chi-square distributed with d degrees of freedom (mean d), and the average of N independent
runs, times N, is chi-square with N d degrees of freedom (Bar-Shalom, Li and Kirubarajan,
*Estimation with Applications to Tracking and Navigation*, 2001, section 5.4.2). The same holds
for the normalised innovation squared (NIS) of each update with the measurement's dimension.

:func:`nees3` (by way of :func:`nees_groups`) is compiled and runs inside the loop on every
estimator step, from the full 3x3 block of the covariance (not its diagonal), for position,
velocity and attitude.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..frames import wrap_angle

#: Groups whose NEES the loop logs, in column order of ``SimulationResult.nees``.
NEES_GROUPS = ("position", "velocity", "attitude")
#: Index of the first element of each group in the truth state (see :mod:`quadnav.frames`).
TRUTH_INDEX = (0, 6, 3)


@jit
def nees3(
    x_est: np.ndarray, P: np.ndarray, i_est: int, truth: np.ndarray, i_true: int, angles: bool
) -> float:
    """``e^T P_gg^-1 e`` for the 3-vector group starting at ``i_est`` of the estimate.

    ``e = x_est[i_est:i_est+3] - truth[i_true:i_true+3]`` (the third component wrapped to
    (-pi, pi] when ``angles``: yaw), ``P_gg`` the 3x3 block of ``P``. Solved by a Cholesky
    factorisation; NaN when the block is not positive definite or anything is not finite.
    """
    e0 = x_est[i_est] - truth[i_true]
    e1 = x_est[i_est + 1] - truth[i_true + 1]
    e2 = x_est[i_est + 2] - truth[i_true + 2]
    if angles:
        e2 = wrap_angle(e2)
    a = P[i_est, i_est]
    if not a > 0.0:
        return np.nan
    l00 = math.sqrt(a)
    l10 = P[i_est + 1, i_est] / l00
    l20 = P[i_est + 2, i_est] / l00
    d = P[i_est + 1, i_est + 1] - l10 * l10
    if not d > 0.0:
        return np.nan
    l11 = math.sqrt(d)
    l21 = (P[i_est + 2, i_est + 1] - l20 * l10) / l11
    d = P[i_est + 2, i_est + 2] - l20 * l20 - l21 * l21
    if not d > 0.0:
        return np.nan
    l22 = math.sqrt(d)
    y0 = e0 / l00
    y1 = (e1 - l10 * y0) / l11
    y2 = (e2 - l20 * y0 - l21 * y1) / l22
    return y0 * y0 + y1 * y1 + y2 * y2


@jit
def nees_groups(
    x_est: np.ndarray, P: np.ndarray, starts: tuple, truth: np.ndarray, out: np.ndarray
) -> None:
    """The NEES (:func:`nees3`) of the position, velocity and attitude groups
    (:data:`NEES_GROUPS`) into ``out`` (3,): the estimate's groups start at ``starts`` (three
    indices into ``x_est``), the truth's at :data:`TRUTH_INDEX`; the attitude's yaw is wrapped.

    One loop over the groups, so :func:`nees3` compiles once: called with three constant
    offsets it would compile three times (a constant argument is typed by its value)."""
    for g in range(3):
        out[g] = nees3(x_est, P, starts[g], truth, TRUTH_INDEX[g], g == 2)


def chi2_bounds(dof: int, n_runs: int = 1, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds on the average of ``n_runs`` NEES (or NIS) values of ``dof`` each.

    ``n_runs * mean`` is chi-square with ``n_runs * dof`` degrees of freedom when the filter is
    consistent, so the bounds are ``chi2.ppf((1 -/+ confidence) / 2, n_runs dof) / n_runs``
    (e.g. 3 dof, 20 runs, 95 %: 2.02 and 4.16).
    """
    # What scipy.stats.chi2.ppf evaluates, to the bit (tests/test_consistency.py), without
    # importing scipy.stats (1.1-1.7 s, for a run's report).
    from scipy.special import gammaincinv

    def ppf(q: float, k: int) -> float:
        return 2.0 * gammaincinv(0.5 * k, q)

    if dof < 1 or n_runs < 1:
        raise ValueError(f"dof and n_runs must be at least 1, got {dof}, {n_runs}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    k = n_runs * dof
    tail = 0.5 * (1.0 - confidence)
    return float(ppf(tail, k) / n_runs), float(ppf(1.0 - tail, k) / n_runs)
