"""Wind: a constant mean wind plus Dryden turbulence, and aerodynamic drag on the body.

Turbulence (MIL-F-8785C, section 3.7.2; also MIL-HDBK-1797), low-altitude model
(10 ft < h < 1000 ft), with h the altitude and W20 the mean wind speed at 20 ft (6.1 m), lengths
in feet inside the formulas::

    L_w = h,   L_u = L_v = h / (0.177 + 0.000823 h)^1.2
    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

The velocity spectra, in temporal circular frequency w [rad/s] for a vehicle moving at speed V
through the frozen field (w = V Omega), one-sided over w >= 0 (each integrates to sigma^2)::

    Phi_u(w) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2)
    Phi_v(w) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2
    Phi_w(w) = the same form with sigma_w, L_w

are those of white noise through the shaping filters::

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2

(MIL-HDBK-1797 writes v and w with half the length scale and 2L in the filter: the same
spectrum). We discretise each filter **exactly** for the sample period ``dt``: with its state
space ``(A, B, C)`` and stationary covariance ``P`` (``A P + P A^T + B B^T = 0``, scaled so that
``C P C^T = sigma^2``), ``x_{k+1} = Phi x_k + w_k`` with ``Phi = expm(A dt)`` and
``cov(w_k) = P - Phi P Phi^T``, started from ``x_0 ~ N(0, P)``. The samples then have exactly the
continuous process's autocovariance at the sample instants: variance sigma^2 from the first
sample, spectrum equal to the Dryden one folded at the Nyquist frequency.

Axes: u along the horizontal mean-wind direction, v horizontal to its left, w up (MIL-F-8785C
takes w positive down; for a zero-mean Gaussian field the sign is immaterial). With no mean
horizontal wind, u is along world x. For a quadcopter V is the speed relative to the air mass
(Taylor's frozen-field hypothesis), so for a hover in wind W it is about |W|; the field is
generated for one V and one altitude per run.

Drag: in the body frame each axis feels ``F_i = -(c1_i v_i + c2_i |v_i| v_i)`` with ``v`` the
air-relative velocity ``R^T (v_world - wind_world)``, then ``F_world = R F_body``; add
``F_world / m`` to the accelerations of eq. (15).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg import cholesky, expm, solve_continuous_lyapunov

from .._jit import jit
from ..noise import gauss_markov_coefficients, gauss_markov_sequence, normal_rows
from ..validation import ScenarioError, check_choice, check_int_range, check_positive, check_range

FT = 0.3048  # m
KNOT = 1852.0 / 3600.0  # m/s

#: W20 for the MIL-F-8785C low-altitude intensities (15, 30, 45 kt).
W20_MPS = {"light": 15.0 * KNOT, "moderate": 30.0 * KNOT, "severe": 45.0 * KNOT}

#: Altitudes where the low-altitude model is defined [m] (10 ft and 1000 ft).
LOW_ALTITUDE_RANGE_M = (10.0 * FT, 1000.0 * FT)

TURBULENCE_MODELS = ("none", "dryden")


class DrydenScales(NamedTuple):
    sigma_u_mps: float
    sigma_v_mps: float
    sigma_w_mps: float
    length_u_m: float
    length_v_m: float
    length_w_m: float


def dryden_low_altitude(altitude_m: float, wind_speed_20ft_mps: float) -> DrydenScales:
    """MIL-F-8785C low-altitude intensities [m/s] and length scales [m] (module docstring)."""
    lo, hi = LOW_ALTITUDE_RANGE_M
    check_range("altitude_m", altitude_m, lo, hi)
    check_range("wind_speed_20ft_mps", wind_speed_20ft_mps, 0.0, 100.0)
    h_ft = altitude_m / FT
    den = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * wind_speed_20ft_mps
    sigma_uv = sigma_w / den**0.4
    l_uv = h_ft / den**1.2 * FT
    return DrydenScales(sigma_uv, sigma_uv, sigma_w, l_uv, l_uv, altitude_m)


def dryden_psd(omega_radps, sigma_mps: float, length_m: float, airspeed_mps: float, axis: str):
    """One-sided Dryden spectrum Phi(w) [(m/s)^2 / (rad/s)] of component ``axis`` (u, v or w).

    Multiply by 2 pi for the one-sided PSD per hertz that ``scipy.signal.welch`` estimates.
    """
    check_choice("axis", axis, ("u", "v", "w"))
    x = length_m * np.asarray(omega_radps, dtype=float) / airspeed_mps
    if axis == "u":
        return sigma_mps**2 * (2.0 * length_m / (math.pi * airspeed_mps)) / (1.0 + x * x)
    return (
        sigma_mps**2
        * (length_m / (math.pi * airspeed_mps))
        * (1.0 + 3.0 * x * x)
        / (1.0 + x * x) ** 2
    )


@jit
def _second_order_continue(phi: np.ndarray, lq: np.ndarray, c: np.ndarray, x, z, out):
    """``x_{k+1} = phi x_k + lq z_k``, ``out_k = c . x_{k+1}`` for the 2-state shaping filter:
    one step per row of ``z``, from the state ``x``, which is left at the last step's (so a
    later call continues it: :class:`WindFill`)."""
    a0 = x[0]
    a1 = x[1]
    for k in range(out.shape[0]):
        b0 = phi[0, 0] * a0 + phi[0, 1] * a1 + lq[0, 0] * z[k, 0] + lq[0, 1] * z[k, 1]
        b1 = phi[1, 0] * a0 + phi[1, 1] * a1 + lq[1, 0] * z[k, 0] + lq[1, 1] * z[k, 1]
        a0 = b0
        a1 = b1
        out[k] = c[0] * a0 + c[1] * a1
    x[0] = a0
    x[1] = a1


@jit
def _second_order_run(phi: np.ndarray, lq: np.ndarray, c: np.ndarray, x0: np.ndarray, z, out):
    """``x_{k+1} = phi x_k + lq z_{k+1}``, ``out_k = c . x_k`` for the 2-state shaping filter,
    from ``x_0 = x0``; the last state is left in ``x0`` (:class:`WindFill` continues it)."""
    out[0] = c[0] * x0[0] + c[1] * x0[1]
    _second_order_continue(phi, lq, c, x0, z[1:], out[1:])


def _dryden_vw(sigma: float, length_m: float, airspeed: float, dt: float, z: np.ndarray):
    """Exact discretisation of ``(1 + sqrt(3) T s) / (1 + T s)^2`` scaled to variance sigma^2."""
    n = z.shape[0]
    if sigma == 0.0 or n == 0:
        return np.zeros(n)
    Phi, lq, C, lp = _dryden_vw_filter(float(sigma), float(length_m), float(airspeed), float(dt))
    out = np.empty(n)
    _second_order_run(Phi, lq, C, lp @ z[0], z, out)
    return out


@functools.lru_cache(maxsize=16)
def _dryden_vw_filter(sigma: float, length_m: float, airspeed: float, dt: float) -> tuple:
    """``(Phi, L_Q, C, L_P)`` of :func:`_dryden_vw`'s exact discretisation: the same for every
    seed, so computed once per set of scales (``expm`` and the Lyapunov solve cost a few ms a
    run). The arrays are shared: read, never written."""
    t = length_m / airspeed
    A = np.array([[0.0, 1.0], [-1.0 / t**2, -2.0 / t]])
    B = np.array([[0.0], [1.0]])
    C = np.array([1.0 / t**2, math.sqrt(3.0) / t])
    P = solve_continuous_lyapunov(A, -B @ B.T)
    P *= sigma**2 / (C @ P @ C)
    Phi = expm(A * dt)
    Q = P - Phi @ P @ Phi.T
    Q = 0.5 * (Q + Q.T)
    return Phi, cholesky(Q, lower=True), C, cholesky(P, lower=True)


def dryden_turbulence(
    scales: DrydenScales, airspeed_mps: float, n: int, rate_hz: float, key: np.ndarray
) -> np.ndarray:
    """``n`` samples of (u, v, w) turbulence [m/s] in wind axes at ``rate_hz``.

    Sample ``i`` takes five standard normals of the wind stream's counter ``i`` (columns u, v1,
    v2, w1, w2; ``key`` (2,) uint64) whatever the scales, so the same seed gives the same field
    shape for any intensity.
    """
    check_int_range("n", n, 0, 2**40)
    check_positive("airspeed_mps", airspeed_mps)
    check_positive("rate_hz", rate_hz)
    z = normal_rows(key, n, 5)
    dt = 1.0 / rate_hz
    out = np.empty((n, 3))
    out[:, 0] = gauss_markov_sequence(
        scales.sigma_u_mps, scales.length_u_m / airspeed_mps, rate_hz, z[:, 0]
    )
    out[:, 1] = _dryden_vw(scales.sigma_v_mps, scales.length_v_m, airspeed_mps, dt, z[:, 1:3])
    out[:, 2] = _dryden_vw(scales.sigma_w_mps, scales.length_w_m, airspeed_mps, dt, z[:, 3:5])
    return out


def wind_axes_to_world(mean_world_mps) -> np.ndarray:
    """Rotation (3x3) whose columns are the u, v, w axes in the world frame (see module doc)."""
    wx, wy = float(mean_world_mps[0]), float(mean_world_mps[1])
    chi = math.atan2(wy, wx) if (wx != 0.0 or wy != 0.0) else 0.0
    c, s = math.cos(chi), math.sin(chi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class WindParams:
    """Mean wind and turbulence of a run.

    Parameters
    ----------
    mean_world_mps : tuple of 3 floats
        Constant wind velocity in the world frame (x east, y north, z up) [m/s]: the velocity
        of the air, i.e. (5, 0, 0) blows towards the east.
    turbulence : str
        ``"none"`` or ``"dryden"`` (MIL-F-8785C low-altitude model).
    wind_speed_20ft_mps : float
        W20, the wind speed at 20 ft that sets the intensity [m/s]; :data:`W20_MPS` has the
        light / moderate / severe values (7.7 / 15.4 / 23.2 m/s).
    altitude_m : float
        Altitude at which the scales are evaluated [m], within 3.05-304.8 m (10-1000 ft), where
        the low-altitude model is defined.
    airspeed_mps : float
        V of the frozen-field conversion [m/s] (about the mean wind speed for a hover).
    """

    mean_world_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str = "none"
    wind_speed_20ft_mps: float = 0.0
    altitude_m: float = 10.0
    airspeed_mps: float = 5.0

    def __post_init__(self) -> None:
        m = self.mean_world_mps
        if not isinstance(m, tuple) or len(m) != 3:
            raise ScenarioError("mean_world_mps", f"must be a tuple (x, y, z), got {m!r}")
        for axis, v in zip("xyz", m, strict=True):
            check_range(f"mean_world_mps[{axis}]", v, -100.0, 100.0)
        check_choice("turbulence", self.turbulence, TURBULENCE_MODELS)
        check_range("wind_speed_20ft_mps", self.wind_speed_20ft_mps, 0.0, 100.0)
        lo, hi = LOW_ALTITUDE_RANGE_M
        if not lo <= self.altitude_m <= hi:
            raise ScenarioError(
                "altitude_m",
                f"the Dryden low-altitude model is defined from {lo:.3f} to {hi:.1f} m "
                f"(10-1000 ft), got {self.altitude_m!r}",
            )
        check_range("airspeed_mps", self.airspeed_mps, 0.1, 200.0)

    def scales(self) -> DrydenScales:
        return dryden_low_altitude(self.altitude_m, self.wind_speed_20ft_mps)


def wind_sequence(params: WindParams, n: int, rate_hz: float, key: np.ndarray):
    """World-frame wind [m/s], shape ``(n, 3)``: the mean plus turbulence rotated from wind axes.

    The turbulence stream is drawn even for ``turbulence = "none"`` (and then discarded), so
    switching it on or off never shifts any other draw of the stream.
    """
    check_int_range("n", n, 0, 2**40)
    check_positive("rate_hz", rate_hz)
    turb = dryden_turbulence(params.scales(), params.airspeed_mps, n, rate_hz, key)
    out = np.empty((n, 3))
    out[:] = np.asarray(params.mean_world_mps, dtype=float)
    if params.turbulence == "dryden":
        out += rotate_rows(turb, wind_axes_to_world(params.mean_world_mps))
    return out


#: Rows :meth:`WindFill.fill_to` draws at least at a time (8.2 s at 1 kHz): few enough calls
#: of the loop per run that their cost does not show, few enough rows past the run's end.
WIND_CHUNK_ROWS = 8192


class WindFill:
    """A run's world-frame wind [m/s], ``rows`` (n, 3), filled in order as the loop reaches
    them: a run that ends early (a collision at 50 s of 180 s) draws only the wind it flew.

    Row ``i`` is row ``i`` of :func:`wind_sequence` (plus ``gust``), bit for bit: the same
    counters of the wind stream, the two shaping filters' recurrences continued from their
    state across chunks, the same rotation. ``gust`` is ``(rows, velocity)``: a slice of rows
    and the world-frame velocity [m/s] added to them (``faults.wind_gust``). The rows not
    filled yet are zero.
    """

    def __init__(self, params: WindParams, n: int, rate_hz: float, key: np.ndarray, gust=None):
        check_int_range("n", n, 1, 2**40)
        check_positive("airspeed_mps", params.airspeed_mps)
        check_positive("rate_hz", rate_hz)
        self.rows = np.zeros((n, 3))
        self.filled = 0
        self.key = key
        self.mean = np.asarray(params.mean_world_mps, dtype=float)
        self.dryden = params.turbulence == "dryden"
        self.rotation = wind_axes_to_world(params.mean_world_mps)
        self.gust = gust
        sc, v = params.scales(), params.airspeed_mps
        dt = 1.0 / rate_hz
        self._u = (sc.sigma_u_mps, *gauss_markov_coefficients(sc.sigma_u_mps, sc.length_u_m / v,
                                                                rate_hz))  # fmt: skip
        self._vw = [
            _dryden_vw_filter(float(sig), float(length), float(v), float(dt)) if sig != 0.0
            else None
            for sig, length in ((sc.sigma_v_mps, sc.length_v_m), (sc.sigma_w_mps, sc.length_w_m))
        ]  # fmt: skip
        self._u_last = 0.0
        self._vw_state = [np.zeros(2), np.zeros(2)]

    def fill_to(self, k: int) -> None:
        """Fill the rows before ``k`` (all of them for ``k >= n``), at least
        :data:`WIND_CHUNK_ROWS` at a time and never a single row (NumPy would rotate a lone
        row by another kernel than a block's)."""
        n = self.rows.shape[0]
        if k <= self.filled or self.filled == n:
            return
        b = min(n, max(int(k), self.filled + max(WIND_CHUNK_ROWS, 2)))
        if n - b == 1:
            b = n
        self._fill(self.filled, b)
        self.filled = b

    def _fill(self, a: int, b: int) -> None:
        rows = self.rows[a:b]
        rows[:] = self.mean
        if self.dryden:
            rows += rotate_rows(self._turbulence(a, b), self.rotation)
        if self.gust is not None:
            window, velocity = self.gust
            lo, hi = max(a, window.start), min(b, window.stop)
            if lo < hi:
                self.rows[lo:hi] += velocity

    def _turbulence(self, a: int, b: int) -> np.ndarray:
        """Rows ``a`` to ``b`` of :func:`dryden_turbulence`, continued from row ``a - 1``."""
        from scipy.signal import lfilter  # on use, as gauss_markov_sequence

        z = normal_rows(self.key, b - a, 5, 0, 0, a)
        out = np.zeros((b - a, 3))
        sigma, phi, q = self._u
        u = out[:, 0]
        first = 0
        if a == 0:
            u[0] = sigma * z[0, 0]
            self._u_last, first = u[0], 1
        if b - a > first:
            zi = np.array([phi * self._u_last])
            u[first:], _ = lfilter([q], [1.0, -phi], z[first:, 0], axis=0, zi=zi)
        self._u_last = u[-1]
        for j, coefficients in enumerate(self._vw):
            if coefficients is None:
                continue
            Phi, lq, C, lp = coefficients
            zj, col, state = z[:, 1 + 2 * j : 3 + 2 * j], out[:, 1 + j], self._vw_state[j]
            if a == 0:  # started from the stationary covariance, as _dryden_vw
                state[:] = lp @ zj[0]
                _second_order_run(Phi, lq, C, state, zj, col)
            else:
                _second_order_continue(Phi, lq, C, state, zj, col)
        return out


#: Rows per block of :func:`rotate_rows`: below OpenBLAS's threading threshold for a
#: (rows, 3) x (3, 3) product (m n k <= 262,144, so m <= 29,127).
ROTATE_BLOCK_ROWS = 16384


def rotate_rows(v: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``v @ R.T`` for ``v`` (n, 3): every row turned by the 3x3 rotation ``R``.

    Computed by the same BLAS product in blocks of about :data:`ROTATE_BLOCK_ROWS` rows, so
    each block stays below OpenBLAS's threading threshold: threaded, the (180001, 3) x (3, 3)
    product of a 180 s run at 1 kHz took 26-70 ms on a busy 2-core machine, against 3 ms in one
    thread. Each element is the same length-3 dot product by the same kernel whatever the
    block, so the result is bit-identical to ``v @ R.T`` (``tests/test_wind.py``). The blocks
    are of nearly equal size (none of a single row, which NumPy would not hand to the matrix
    kernel).
    """
    n = v.shape[0]
    n_blocks = max(1, -(-n // ROTATE_BLOCK_ROWS))
    if n_blocks == 1:
        return v @ R.T
    out = np.empty((n, 3))
    edges = np.linspace(0, n, n_blocks + 1).astype(np.int64)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        np.matmul(v[a:b], R.T, out=out[a:b])
    return out


# --------------------------------------------------------------------------------------------
# Drag


class DragConsts(NamedTuple):
    linear_N_per_mps: np.ndarray  # (3,) body x, y, z
    quadratic_N_per_mps2: np.ndarray  # (3,)


@dataclass(frozen=True)
class DragParams:
    """Per-body-axis drag coefficients.

    Parameters
    ----------
    linear_N_per_mps : tuple of 3 floats
        c1 [N/(m/s)]: rotor (blade-flapping / induced) drag, which dominates for multirotors at
        low speed.
    quadratic_N_per_mps2 : tuple of 3 floats
        c2 [N/(m/s)^2]: parasitic drag of the frame, ``0.5 rho C_D A``.

    Defaults are for a 0.8 kg quad, scaled (not measured) from RotorPy's AscTec Hummingbird
    parameters (0.5 kg; ``rotorpy/vehicles/hummingbird_params.py``, after Folk et al.,
    "RotorPy", arXiv:2306.04485): its rotor drag k_d = 1.19e-4 and inflow k_z = 2.32e-4 kg/rad
    per rotor at hover speed give horizontal and vertical drag of 0.046 and 0.089 x thrust per
    m/s; at our hover thrust m g = 7.85 N that is 0.36 and 0.70 N/(m/s). Its parasitic drag
    0.005 / 0.01 N/(m/s)^2 (x, y / z), scaled by frontal area ~ m^(2/3), gives 0.007 / 0.014.
    """

    linear_N_per_mps: tuple[float, float, float] = (0.36, 0.36, 0.70)
    quadratic_N_per_mps2: tuple[float, float, float] = (0.007, 0.007, 0.014)

    def __post_init__(self) -> None:
        for name in ("linear_N_per_mps", "quadratic_N_per_mps2"):
            v = getattr(self, name)
            if not isinstance(v, tuple) or len(v) != 3:
                raise ScenarioError(name, f"must be a tuple (x, y, z), got {v!r}")
            for axis, c in zip("xyz", v, strict=True):
                check_range(f"{name}[{axis}]", c, 0.0, 100.0)

    def consts(self) -> DragConsts:
        return DragConsts(
            np.array(self.linear_N_per_mps, dtype=float),
            np.array(self.quadratic_N_per_mps2, dtype=float),
        )


@jit
def drag_force_world(
    vel_world: np.ndarray, wind_world: np.ndarray, R_body_to_world: np.ndarray, dc: DragConsts
) -> tuple:
    """Aerodynamic drag (Fx, Fy, Fz) [N] in the world frame.

    ``v_body = R^T (vel_world - wind_world)``; ``F_body_i = -(c1_i + c2_i |v_body_i|) v_body_i``;
    returns ``R F_body``. Zero at zero airspeed; never adds energy (``F . v_air <= 0``).
    """
    R = R_body_to_world
    a0 = vel_world[0] - wind_world[0]
    a1 = vel_world[1] - wind_world[1]
    a2 = vel_world[2] - wind_world[2]
    f = np.empty(3)
    for i in range(3):
        vb = R[0, i] * a0 + R[1, i] * a1 + R[2, i] * a2
        f[i] = -(dc.linear_N_per_mps[i] + dc.quadratic_N_per_mps2[i] * abs(vb)) * vb
    fx = R[0, 0] * f[0] + R[0, 1] * f[1] + R[0, 2] * f[2]
    fy = R[1, 0] * f[0] + R[1, 1] * f[1] + R[1, 2] * f[2]
    fz = R[2, 0] * f[0] + R[2, 1] * f[1] + R[2, 2] * f[2]
    return fx, fy, fz
