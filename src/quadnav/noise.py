"""Random numbers and random processes of the sensor and wind models (ground floor: imports
nothing above).

Every random number the loop uses comes from a **counter-based** generator: a sample is a pure
function of the stream's key and of where it is used, ``normal(key, sample index, lane, block)``,
so a sensor draws at its own rate and only what it uses, in the compiled loop itself, and a run
costs no set-up drawing. The generator is Philox4x64-10 (Salmon, Moraes, Dror & Shaw, "Parallel
random numbers: as easy as 1, 2, 3", SC 2011), the bit generator NumPy ships as
``numpy.random.Philox``: :func:`philox4x64` gives the same 256 bits per counter as NumPy's
(``tests/test_noise.py``). Its four 64-bit outputs make four standard normals by the ziggurat
method (one 64-bit word each in 99.4 % of draws; the rare rest from extra blocks of the same
counter).

A stream's key is the 128-bit state of its child of ``SeedSequence(seed)``
(:func:`stream_key`), so streams of one seed, and the same stream of two seeds, are
independent. Counters are ``(index, lane, block, domain)``: the sample index of the sensor, a
lane (a satellite, a source), the block of four normals within the sample, and a domain word
that is 0 in the loop and 1 for draws made once per run in Python (:func:`run_generator`),
which therefore never meet.

Kept apart from :mod:`quadnav.sensors.imu` because the wind model in :mod:`quadnav.vehicle`
uses it too, and the vehicle must not import the sensors.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from ._jit import jit, jit_inline

# Philox4x64 multipliers and Weyl key increments (Salmon et al. 2011, Table 2; the same
# constants as Random123's and NumPy's philox.h).
_M0 = np.uint64(0xD2E7470EE14C6C93)
_M1 = np.uint64(0xCA5A826395121157)
_W0 = np.uint64(0x9E3779B97F4A7C15)
_W1 = np.uint64(0xBB67AE8584CAA73B)
_S11 = np.uint64(11)
_ZERO = np.uint64(0)
_ONE = np.uint64(1)
#: 2^-53: a 53-bit integer times this is a double in [0, 1).
_TO_UNIT = 1.0 / 9007199254740992.0
#: Counter domain of the draws made in the loop, and of those made once per run in Python.
DOMAIN_LOOP, DOMAIN_RUN = 0, 1

# The generator's functions are compiled functions of their own (``jit``), not inlined at
# Numba's IR level (``jit_inline``): they take only scalars and a key, so LLVM inlines them
# into the sensor stages anyway and a flight is as fast (measured on urban-delivery and
# fig9-multimode, bit-for-bit the same), but an IR-level inline re-runs Numba's untyped
# passes on the callee at every call site, nested: the GNSS stage compiled alone with both
# receivers took over 13 minutes that way, 25 s this way. Only :func:`fill_normals`, which
# writes into an array, stays inlined.


@intrinsic
def _mulhi(typingctx, a, b):
    """High 64 bits of the 128-bit product of two uint64: one widening multiply in LLVM IR
    (Numba has no 128-bit integer; four 32-bit products cost three times as much)."""
    if a != types.uint64 or b != types.uint64:
        return None

    def codegen(context, builder, signature, args):
        wide = ir.IntType(128)
        product = builder.mul(builder.zext(args[0], wide), builder.zext(args[1], wide))
        return builder.trunc(builder.lshr(product, ir.Constant(wide, 64)), ir.IntType(64))

    return types.uint64(types.uint64, types.uint64), codegen


@jit
def _mulhilo(a, b):
    """High and low 64 bits of the 128-bit product ``a b`` of two uint64."""
    return _mulhi(a, b), a * b


@jit
def philox4x64(c0, c1, c2, c3, k0, k1):
    """Philox4x64-10 of the counter ``(c0, c1, c2, c3)`` under the key ``(k0, k1)``: four
    uint64, the same as ``numpy.random.Philox`` gives for that counter and key."""
    c0, c1, c2, c3 = np.uint64(c0), np.uint64(c1), np.uint64(c2), np.uint64(c3)
    k0, k1 = np.uint64(k0), np.uint64(k1)
    for r in range(10):
        if r > 0:
            k0 += _W0
            k1 += _W1
        hi0, lo0 = _mulhilo(_M0, c0)
        hi1, lo1 = _mulhilo(_M1, c2)
        c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
    return c0, c1, c2, c3


def _ziggurat_tables(r: float = 3.6541528853610088, v: float = 4.92867323399e-3):
    """``(k, w, f)`` of the 256-layer normal ziggurat (Marsaglia & Tsang, "The ziggurat method
    for generating random variables", J. Stat. Softw. 5(8), 2000) for 52-bit magnitudes:
    ``r`` is the rightmost layer's edge and ``v`` each layer's area, the values for 256
    layers (as in NumPy's and Doornik's). Layer ``i`` accepts ``|j| < k[i]`` at once with
    ``x = j w[i]``; ``f[i] = exp(-x_i^2 / 2)`` at its edge."""
    m = 2.0**52
    k, w, f = np.zeros(256, dtype=np.uint64), np.zeros(256), np.zeros(256)
    d = t = r
    q = v / math.exp(-0.5 * d * d)
    k[0] = np.uint64((d / q) * m)
    w[0], w[255] = q / m, d / m
    f[0], f[255] = 1.0, math.exp(-0.5 * d * d)
    for i in range(254, 0, -1):
        d = math.sqrt(-2.0 * math.log(v / d + math.exp(-0.5 * d * d)))
        k[i + 1] = np.uint64((d / t) * m)
        t = d
        f[i] = math.exp(-0.5 * d * d)
        w[i] = d / m
    return k, w, f


_ZIG_K, _ZIG_W, _ZIG_F = _ziggurat_tables()
_ZIG_R = 3.6541528853610088
_ZIG_INV_R = 1.0 / _ZIG_R
_BYTE = np.uint64(0xFF)
_S8 = np.uint64(8)
_S9 = np.uint64(9)
_MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)
#: First counter domain of the ziggurat's rare extra draws (2, 3, ...: after the run's).
_DOMAIN_EXTRA = np.uint64(2)


@jit
def _unit(u) -> float:
    """The top 53 bits of a uint64 as a double in [0, 1)."""
    return np.float64(u >> _S11) * _TO_UNIT


@jit
def _ziggurat_slow(u, index, lane, block, word, k0, k1) -> float:
    """The rare rest of :func:`_ziggurat` (0.6 % of draws): the wedge test and the tail past
    ``r``, each attempt with a fresh Philox block at counter domain ``2 + 4 attempt + word``
    so a sample's value never depends on another's. A rejection in a wedge starts the
    ziggurat again; one in the tail tries the tail again (the base layer's overhang has the
    tail's whole mass: starting again there lost the rejected 6 % of it)."""
    attempt = np.uint64(0)
    while True:
        i = u & _BYTE
        sign = (u >> _S8) & _ONE
        j = (u >> _S9) & _MANTISSA
        x = np.float64(j) * _ZIG_W[i]
        if sign:
            x = -x
        if j < _ZIG_K[i]:
            return x
        extra = _DOMAIN_EXTRA + np.uint64(4) * attempt + np.uint64(word)
        e0, e1, e2, e3 = philox4x64(index, lane, block, extra, k0, k1)
        attempt += _ONE
        if i == _ZERO:  # the tail, by Marsaglia's exponential method, until it accepts
            while True:
                xt = -_ZIG_INV_R * math.log1p(-_unit(e1))
                yt = -math.log1p(-_unit(e2))
                if yt + yt > xt * xt:
                    return -(_ZIG_R + xt) if sign else _ZIG_R + xt
                extra = _DOMAIN_EXTRA + np.uint64(4) * attempt + np.uint64(word)
                e0, e1, e2, e3 = philox4x64(index, lane, block, extra, k0, k1)
                attempt += _ONE
        elif (_ZIG_F[i - 1] - _ZIG_F[i]) * _unit(e1) + _ZIG_F[i] < math.exp(-0.5 * x * x):
            return x
        u = e0


@jit
def _ziggurat(u, index, lane, block, word, k0, k1) -> float:
    """A standard normal from the uint64 ``u`` (8 bits of layer, a sign bit, 52 of magnitude):
    99.4 % of draws end at the first comparison."""
    i = u & _BYTE
    j = (u >> _S9) & _MANTISSA
    if j < _ZIG_K[i]:
        x = np.float64(j) * _ZIG_W[i]
        return -x if (u >> _S8) & _ONE else x
    return _ziggurat_slow(u, index, lane, block, word, k0, k1)


@jit
def normal4(key, index, lane, block):
    """Four standard normals at counter ``(index, lane, block, DOMAIN_LOOP)`` of the stream
    whose key is ``key`` ((2,) uint64)."""
    k0, k1 = key[0], key[1]
    o0, o1, o2, o3 = philox4x64(index, lane, block, _ZERO, k0, k1)
    return (
        _ziggurat(o0, index, lane, block, 0, k0, k1),
        _ziggurat(o1, index, lane, block, 1, k0, k1),
        _ziggurat(o2, index, lane, block, 2, k0, k1),
        _ziggurat(o3, index, lane, block, 3, k0, k1),
    )


@jit
def normal1(key, index, lane, block) -> float:
    """The first of :func:`normal4`'s four normals at that counter, the other three not
    computed: the same number (each comes from its own 64-bit word)."""
    k0, k1 = key[0], key[1]
    o0, _, _, _ = philox4x64(index, lane, block, _ZERO, k0, k1)
    return _ziggurat(o0, index, lane, block, 0, k0, k1)


@jit_inline
def fill_normals(key, index, lane, out, block0=0) -> None:
    """``out[:]`` = standard normals of sample ``index`` on ``lane``: blocks ``block0``,
    ``block0 + 1``, ... of :func:`normal4` in order, the last one's unused values dropped."""
    n = out.shape[0]
    for b in range(0, n, 4):
        z0, z1, z2, z3 = normal4(key, index, lane, block0 + b // 4)
        out[b] = z0
        if b + 1 < n:
            out[b + 1] = z1
        if b + 2 < n:
            out[b + 2] = z2
        if b + 3 < n:
            out[b + 3] = z3


@jit
def uniform(key, index, lane, block) -> float:
    """One uniform number in [0, 1) at counter ``(index, lane, block, DOMAIN_LOOP)``: the top 53
    bits of the counter's first output (for the integer and Bernoulli draws). A sensor keeps
    its uniforms and its normals on different blocks or lanes: they would share bits."""
    o0, _, _, _ = philox4x64(index, lane, block, _ZERO, key[0], key[1])
    return _unit(o0)


@jit
def normal_rows(key: np.ndarray, n: int, width: int, lane: int = 0, block0: int = 0) -> np.ndarray:
    """``(n, width)`` standard normals: row ``i`` is :func:`fill_normals` of sample ``i`` on
    ``lane`` from block ``block0``: exactly what the loop draws for that sample (for the
    generators that draw a run's samples ahead of the loop, and the tests)."""
    out = np.empty((n, width))
    for i in range(n):
        fill_normals(key, i, lane, out[i], block0)
    return out


@jit
def uniform_rows(key: np.ndarray, n: int, width: int, lane: int = 0, block0: int = 0) -> np.ndarray:
    """``(n, width)`` uniforms in [0, 1): element ``(i, j)`` is :func:`uniform` of sample ``i``
    on ``lane`` at block ``block0 + j``."""
    out = np.empty((n, width))
    for i in range(n):
        for j in range(width):
            out[i, j] = uniform(key, i, lane, block0 + j)
    return out


@jit
def lane_normals(key: np.ndarray, n: int, lanes: int, width: int) -> np.ndarray:
    """``(n, lanes, width)`` standard normals: ``[i, l]`` is :func:`fill_normals` of sample
    ``i`` on lane ``l`` from block 0 (one lane per satellite, station, beacon ...)."""
    out = np.empty((n, lanes, width))
    for i in range(n):
        for lane in range(lanes):
            fill_normals(key, i, lane, out[i, lane])
    return out


def stream_key(seed: int, index: int) -> np.ndarray:
    """The key ((2,) uint64) of stream ``index`` of ``seed``: the first 128 bits of the state
    of ``SeedSequence(seed, spawn_key=(index,))``, the stream's child of the seed."""
    ss = np.random.SeedSequence(seed, spawn_key=(index,))
    return ss.generate_state(2, np.uint64)


def run_generator(key: np.ndarray) -> np.random.Generator:
    """A NumPy generator for a stream's draws made once per run in Python (a turn-on bias, an
    alignment error): Philox under the stream's key in the counter domain ``DOMAIN_RUN``, apart
    from every counter the loop uses."""
    counter = np.array([0, 0, 0, DOMAIN_RUN], dtype=np.uint64)
    return np.random.Generator(np.random.Philox(key=key, counter=counter))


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
    z = np.asarray(z, dtype=float)
    n = z.shape[0]
    if n == 0:
        return z.copy()
    phi, q = gauss_markov_coefficients(sigma, correlation_time_s, rate_hz)
    z2 = np.ascontiguousarray(z).reshape(n, -1)
    out = np.empty_like(z2)
    out[0] = sigma * z2[0]
    gauss_markov_continue(phi, q, out[0], z2[1:], out[1:])
    return out.reshape(z.shape)


@jit
def gauss_markov_continue(phi: float, q: float, last: np.ndarray, z: np.ndarray, out) -> None:
    """``out_k = q z_k + phi out_{k-1}`` down each column of ``z`` (n, m), from
    ``out_{-1} = last`` (m,): the recursion of :func:`gauss_markov_sequence` after its first
    sample.

    The same two products and one sum per element as ``scipy.signal.lfilter([q], [1, -phi],
    z, zi=phi * last)`` (its direct form: ``y_k = q z_k + s``, ``s = phi y_k``), so the same
    numbers bit for bit (``tests/test_noise.py``), without importing ``scipy.signal``, which
    took a second: a campaign worker's first run paid it inside the run phase.
    """
    for j in range(z.shape[1]):
        b = last[j]
        for k in range(z.shape[0]):
            b = q * z[k, j] + phi * b
            out[k, j] = b
