"""The mapped street as a cross-track pseudo-measurement (:mod:`quadnav.sensors.map_aid`).

One source per horizontal leg of the route. One row, the cross-track offset [m] from the leg's
centre line (start ``a``, left unit normal ``n``)::

    z = m_leg,    h(x) = n . (p_xy - a),    H = (n_x, n_y) at the position columns

fused while the reference is on the leg (the noise row carries the flag, from the reference's
times: the plan, not the vehicle's position); ``R`` is ``w^2/3 + sigma_map^2``. In
``"matched"`` mode ``z = n . (p_true - a) + m_leg + sigma_obs w`` (none beyond the half-width)
and ``R = sigma_obs^2 + sigma_map^2``. No aid states.

``par``: a_x, a_y [m], n_x, n_y, sigma [m], matched (1.0) or not, sigma_obs [m], half-width
[m]. Noise row: the leg's map offset [m], the flag, a unit normal.
"""

from __future__ import annotations

import numpy as np

from ..._jit import jit
from ...noise import lane_normals, run_generator
from ...sensors.map_aid import route_legs
from .base import SourceSetup

NAME = "map"
DIM = 1
STATE_NAMES = ()


def setup(scenario, n_ticks: int, key: np.ndarray) -> list[SourceSetup] | None:
    """One :class:`SourceSetup` per leg of the route; ``None`` when the map is off."""
    m = scenario.map
    if not m.enabled:
        return None
    div = scenario.ticks("map")
    n = n_ticks // div + 1
    t = np.arange(n) * (div / scenario.physics.rate_hz)  # sample i at tick i * div
    legs = route_legs(*scenario.trajectory.knots())
    # Each leg's offset once per run; its white noise from lane (leg) of every sample's
    # counter, drawn in either mode.
    offsets = run_generator(key).standard_normal(len(legs)) * m.map_sigma_m
    white = lane_normals(key, n, len(legs), 1)[:, :, 0].T
    matched = 1.0 if m.mode == "matched" else 0.0
    out = []
    for i, (t0, t1, ax, ay, nx, ny) in enumerate(legs):
        active = (t >= t0) & (t < t1)
        noise = np.column_stack([np.full(n, offsets[i]), active.astype(float), white[i]])
        out.append(
            SourceSetup(
                name=f"{NAME}[{i}]",
                dim=DIM,
                div=div,
                gate_sigma=float(m.gate_sigma),
                par=np.array(
                    [ax, ay, nx, ny, m.sigma_m, matched, m.matched_sigma_m, m.half_width_m]
                ),
                noise=noise,
                state_names=STATE_NAMES,
                state_std0=np.zeros(0),
                state_psd=np.zeros(0),
            )
        )
    return out or None


@jit
def measure(par: np.ndarray, e: np.ndarray, x_true: np.ndarray, world: np.ndarray,
            z: np.ndarray, R: np.ndarray) -> bool:  # fmt: skip
    """While the reference is on this leg (``e[1]``). As a constraint, the map's word "on the
    centre line", wrong by the map's offset ``e[0]``, whatever the truth; matched, the true
    offset seen by the camera, none beyond the half-width (module docstring)."""
    if not e[1] > 0.5:
        return False
    z[0] = e[0]
    if par[5] > 0.5:
        off = par[2] * (x_true[0] - par[0]) + par[3] * (x_true[1] - par[1])
        if not abs(off) <= par[7]:
            return False
        z[0] += off + par[6] * e[2]
    R[0, 0] = par[4] * par[4]
    return True


@jit
def h(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, out: np.ndarray) -> None:
    """Cross-track offset [m] of the estimate from the leg's centre line."""
    out[0] = par[2] * (x[0] - par[0]) + par[3] * (x[1] - par[1])


@jit
def jacobian(par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, H: np.ndarray) -> None:
    """The leg's normal on the horizontal position columns."""
    H[0, 0] = par[2]
    H[0, 1] = par[3]
