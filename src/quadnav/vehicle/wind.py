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

In a run the loop draws the wind tick by tick (:func:`blow`, the shaping filters' state
carried in the vehicle's state bundle), the same numbers as :func:`wind_sequence` computes for
a whole run at once, bit for bit; a run that ends early draws only the wind it flew.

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
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic
from scipy.linalg import cholesky, expm, solve_continuous_lyapunov

from .._jit import jit
from ..noise import (
    gauss_markov_coefficients,
    gauss_markov_sequence,
    normal1,
    normal4,
    normal_rows,
)
from ..validation import ScenarioError, check_choice, check_int_range, check_positive, check_range
from .dynamics import AeroConsts, with_wind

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
    return DrydenScales(
        sigma_u_mps=sigma_uv,
        sigma_v_mps=sigma_uv,
        sigma_w_mps=sigma_w,
        length_u_m=l_uv,
        length_v_m=l_uv,
        length_w_m=altitude_m,
    )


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
def _second_order_run(phi: np.ndarray, lq: np.ndarray, c: np.ndarray, x0: np.ndarray, z, out):
    """``x_{k+1} = phi x_k + lq z_{k+1}``, ``out_k = c . x_k`` for the 2-state shaping filter,
    from ``x_0 = x0``."""
    a0 = x0[0]
    a1 = x0[1]
    out[0] = c[0] * a0 + c[1] * a1
    for k in range(1, out.shape[0]):
        b0 = phi[0, 0] * a0 + phi[0, 1] * a1 + lq[0, 0] * z[k, 0] + lq[0, 1] * z[k, 1]
        b1 = phi[1, 0] * a0 + phi[1, 1] * a1 + lq[1, 0] * z[k, 0] + lq[1, 1] * z[k, 1]
        a0 = b0
        a1 = b1
        out[k] = c[0] * a0 + c[1] * a1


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


# --------------------------------------------------------------------------------------------
# The wind as the loop flies it


@intrinsic
def _fma(typingctx, a, b, c):
    """``a b + c`` rounded once (LLVM's ``llvm.fma``: the processor's fused multiply-add where
    it has one, a correctly rounded library call where not, the same number either way)."""
    if not all(t == types.float64 for t in (a, b, c)):
        return None

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return types.float64(types.float64, types.float64, types.float64), codegen


#: :attr:`WindConsts.kind`: no wind at all; a mean wind (and gust) without turbulence; Dryden.
WIND_STILL, WIND_MEAN, WIND_DRYDEN = 0, 1, 2
#: Slots of the wind's filter state (``VEHICLE_STATE["wind_filter"]``): the u filter's last
#: output, then the v and the w filter's two states.
WIND_FILTER_SLOTS = 5

# Offsets in WindConsts.c: the mean wind (3), the rotation R (3 x 3, row-major), the u filter's
# sigma, phi, q; then for v and w each: on (1.0 or 0.0), Phi (2 x 2), L_Q (2 x 2), C (2),
# L_P (2 x 2); the gust's first and stop tick and velocity (3).
_MEAN, _ROT, _U = 0, 3, 12
_VW, _VW_SIZE = 15, 15  # on 0, Phi 1-4, L_Q 5-8, C 9-10, L_P 11-14
_GUST = _VW + 2 * _VW_SIZE
WIND_CONSTS_SIZE = _GUST + 5


class WindConsts(NamedTuple):
    """A run's wind as the loop draws it, tick by tick (:func:`blow`): its kind, the wind
    stream's key ((2,) uint64, :func:`quadnav.noise.stream_key`) and every number of the model
    in one vector (:data:`WIND_CONSTS_SIZE`,): the mean wind [m/s, world], the wind axes'
    rotation to the world frame, the shaping filters' coefficients (:func:`wind_consts`), the
    gust's ticks and velocity [m/s, world]. One vector, not a record of arrays: the loop passes
    it every tick, and each array of a record would be passed (and counted) on its own."""

    kind: int  # WIND_STILL, WIND_MEAN or WIND_DRYDEN
    key: np.ndarray
    c: np.ndarray


def wind_consts(params: WindParams, rate_hz: float, key: np.ndarray, gust=None) -> WindConsts:
    """The constants of :func:`blow` for ``params`` at ``rate_hz`` (the physics rate) under the
    wind stream's ``key``; ``gust``: ``(rows, velocity)`` of ``faults.gust_rows`` or None."""
    check_positive("airspeed_mps", params.airspeed_mps)
    check_positive("rate_hz", rate_hz)
    if params.turbulence == "dryden":
        kind = WIND_DRYDEN
    else:
        kind = WIND_MEAN if any(params.mean_world_mps) or gust is not None else WIND_STILL
    c = np.zeros(WIND_CONSTS_SIZE)
    c[_MEAN : _MEAN + 3] = params.mean_world_mps
    c[_ROT : _ROT + 9] = wind_axes_to_world(params.mean_world_mps).ravel()
    sc, v = params.scales(), params.airspeed_mps
    c[_U] = sc.sigma_u_mps
    c[_U + 1 : _U + 3] = gauss_markov_coefficients(sc.sigma_u_mps, sc.length_u_m / v, rate_hz)
    for j, (sig, length) in enumerate(
        ((sc.sigma_v_mps, sc.length_v_m), (sc.sigma_w_mps, sc.length_w_m))
    ):
        if sig != 0.0:
            Phi, lq, C, lp = _dryden_vw_filter(float(sig), float(length), float(v), 1.0 / rate_hz)
            o = _VW + j * _VW_SIZE
            c[o] = 1.0
            c[o + 1 : o + 5], c[o + 5 : o + 9] = Phi.ravel(), lq.ravel()
            c[o + 9 : o + 11], c[o + 11 : o + 15] = C, lp.ravel()
    if gust is not None:
        window, velocity = gust
        c[_GUST], c[_GUST + 1] = window.start, window.stop
        c[_GUST + 2 : _GUST + 5] = velocity
    return WindConsts(kind, np.asarray(key, dtype=np.uint64), c)


@jit
def _shaping_step(c: np.ndarray, j: int, k: int, za: float, zb: float, x: np.ndarray) -> float:
    """Tick ``k`` of the v (``j`` 0) or w (1) shaping filter, whose state is
    ``x[1 + 2 j : 3 + 2 j]``: ``x_0 = L_P z_0`` (stationary start),
    ``x_k = Phi x_{k-1} + L_Q z_k``; returns ``C x_k``.

    The operations of :func:`wind_sequence`'s, in order: ``L_P z_0`` as NumPy's matrix-vector
    product computes it (``fma(l00, z0, l01 z1)``), the rest as :func:`_second_order_run`.
    """
    o = _VW + j * _VW_SIZE
    if k == 0:
        a0 = _fma(c[o + 11], za, c[o + 12] * zb)
        a1 = _fma(c[o + 13], za, c[o + 14] * zb)
    else:
        x0, x1 = x[1 + 2 * j], x[2 + 2 * j]
        a0 = c[o + 1] * x0 + c[o + 2] * x1 + c[o + 5] * za + c[o + 6] * zb
        a1 = c[o + 3] * x0 + c[o + 4] * x1 + c[o + 7] * za + c[o + 8] * zb
    x[1 + 2 * j] = a0
    x[2 + 2 * j] = a1
    return c[o + 9] * a0 + c[o + 10] * a1


@jit
def blow(kind: int, key: np.ndarray, c: np.ndarray, k: int, state: np.ndarray) -> tuple:
    """The world-frame wind [m/s] ``(wx, wy, wz)`` of physics tick ``k``: row ``k`` of
    :func:`wind_sequence` (plus the gust in its ticks), bit for bit, drawn as the loop reaches
    it, so a run that ends at 50 s of 180 s draws 50 s of wind and nothing up front.
    ``kind``, ``key``, ``c``: the fields of :class:`WindConsts`.

    ``state`` (:data:`WIND_FILTER_SLOTS`,) carries the shaping filters from tick to tick:
    call it for ``k`` = 0, 1, 2, ... in order, once each. Tick ``k`` takes five standard
    normals of the wind stream's counter ``k`` (u, v1, v2, w1, w2: blocks 0 and 1 of
    :func:`~quadnav.noise.fill_normals`). The rotation to the world frame is the fused
    multiply-add chain ``fma(w, R[i,2], fma(v, R[i,1], u R[i,0]))`` that BLAS's matrix product
    computed for :func:`rotate_rows` on the development machine; written out here it is the
    same on every processor.
    """
    if kind == WIND_STILL:
        return 0.0, 0.0, 0.0
    wx, wy, wz = c[_MEAN], c[_MEAN + 1], c[_MEAN + 2]
    if kind == WIND_DRYDEN:
        z0, z1, z2, z3 = normal4(key, k, 0, 0)
        z4 = normal1(key, k, 0, 1)
        sigma, phi, q = c[_U], c[_U + 1], c[_U + 2]
        tu = sigma * z0 if k == 0 else q * z0 + phi * state[0]
        state[0] = tu
        tv = _shaping_step(c, 0, k, z1, z2, state) if c[_VW] != 0.0 else 0.0
        tw = _shaping_step(c, 1, k, z3, z4, state) if c[_VW + _VW_SIZE] != 0.0 else 0.0
        r = _ROT
        wx += _fma(tw, c[r + 2], _fma(tv, c[r + 1], tu * c[r]))
        wy += _fma(tw, c[r + 5], _fma(tv, c[r + 4], tu * c[r + 3]))
        wz += _fma(tw, c[r + 8], _fma(tv, c[r + 7], tu * c[r + 6]))
    if c[_GUST] <= k < c[_GUST + 1]:
        wx += c[_GUST + 2]
        wy += c[_GUST + 3]
        wz += c[_GUST + 4]
    return wx, wy, wz


@jit
def air_at(air0: AeroConsts, kind: int, key, c, k: int, state: np.ndarray) -> AeroConsts:
    """The airframe's drag ``air0`` (in still air) in the wind of physics tick ``k``
    (:func:`blow`, whose arguments follow): ``air0`` itself in still air, with no draw."""
    if kind == WIND_STILL:
        return air0
    wx, wy, wz = blow(kind, key, c, k, state)
    return with_wind(air0, wx, wy, wz)


@jit
def wind_rows(wc: WindConsts, n: int) -> np.ndarray:
    """The first ``n`` ticks of :func:`blow` as rows ``(n, 3)`` [m/s, world]: the wind a run
    of ``n`` ticks flies (for the tests, the benchmarks and a look at it)."""
    state = np.zeros(WIND_FILTER_SLOTS)
    out = np.empty((n, 3))
    for k in range(n):
        out[k, 0], out[k, 1], out[k, 2] = blow(wc.kind, wc.key, wc.c, k, state)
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
