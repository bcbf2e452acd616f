"""Measurement sources registered from outside the package (``quadnav.register_source``).

A source of one's own is written as a built-in one is (the package's docstring: ``NAME``,
``DIM``, ``STATE_NAMES``, ``setup``, and the compiled ``measure``, ``h`` and ``jacobian``; may
say ``FIXES_POSITION``), in a module of one's own, and registered with one line. The scenario
flies it when ``fusion.sources`` names it; its ``setup`` decides the rest (its rate, gate,
noise and aid states), as a built-in's reads its own table.

How compiled code reaches it without compiling the loop again: at registration its three
functions are wrapped as C callbacks (``numba.cfunc``) of fixed signatures (pointers and
sizes), and their addresses travel with the run's data, in the last :data:`ADDRESS_SLOTS`
slots of the source's constants row (``SourceBank.par``; an address is below 2^53, exact in
a float). The generated dispatchers (:func:`quadnav.navigation.sources.source_h` and the
others) send a code from :data:`FIRST_CODE` on to :func:`outside_measure`, :func:`outside_h`
and :func:`outside_jacobian`, which call the address through :func:`call_address`. So the
loop and the filters are the package's code, cached as they are, for any source registered
in any process; a run pays one indirect call per sample and per sigma point, and a copy of
its arrays into contiguous scratch.

A registered source's code is ``FIRST_CODE + 2 i + f`` (``i`` its registration index, ``f`` 1
if it fixes the position): :func:`fixes_position` reads it from the code alone, as the
built-ins' dispatcher does. Its random stream is keyed by its name (:func:`stream_index`),
not by the order of registration, so the same seed draws the same noise in every process.
"""

from __future__ import annotations

import zlib
from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import carray, cfunc, types
from numba.extending import intrinsic

from ... import plugins
from ..._jit import jit
from .base import MAX_DIM, NOISE_WIDTH, PAR_WIDTH

#: The first code of a registered source (the built-ins' codes are their index in SOURCES).
FIRST_CODE = 1000
#: The last slots of a registered source's constants row hold its callbacks' addresses:
#: measure, h, jacobian. Its ``setup`` may use the first ``PAR_WIDTH - ADDRESS_SLOTS``.
ADDRESS_SLOTS = 3
OWN_PAR_WIDTH = PAR_WIDTH - ADDRESS_SLOTS
_A_MEASURE, _A_H, _A_JAC = OWN_PAR_WIDTH, OWN_PAR_WIDTH + 1, OWN_PAR_WIDTH + 2
#: The first random-stream index of a registered source (past the loop's own streams).
STREAM_FIRST = 1 << 20


class OutsideSource(NamedTuple):
    """A registered source: its name, module, code, callbacks (kept alive while registered)
    and their addresses, and one line saying what it is."""

    name: str
    module: object
    code: int
    callbacks: tuple
    addresses: tuple
    summary: str


#: Registered sources by name, in registration order.
OUTSIDE: dict[str, OutsideSource] = {}

_PTR = types.CPointer(types.float64)
#: measure(par, e, x_true, world, n_world, z, R) -> 1 with a sample, 0 without
_MEASURE_SIG = types.int64(_PTR, _PTR, _PTR, _PTR, types.int64, _PTR, _PTR)
#: h(par, a0, x, n, rot, out, n_out), jacobian(par, a0, x, n, rot, H, n_rows)
_FILTER_SIG = types.void(_PTR, types.int64, _PTR, types.int64, _PTR, _PTR, types.int64)


def register_source(module, summary: str = "") -> None:
    """Make a measurement source of one's own flyable by the fused filters:
    ``fusion.sources = ["name"]`` then flies it in any scenario with a fused strategy, in
    :func:`quadnav.simulate`, the command line, ``compare``, ``consistency`` and campaigns.

    ``module`` is anything with the attributes of a built-in source module (the package's
    docstring, :mod:`quadnav.navigation.sources`): ``NAME``, ``DIM`` (1 to ``MAX_DIM``),
    ``STATE_NAMES``, ``setup(scenario, n_ticks, key)`` and ``measure``, ``h`` and ``jacobian``
    compiled with ``numba.njit`` (they are called from compiled code through C callbacks; a
    plain Python function is refused), and optionally ``FIXES_POSITION``. Its ``setup``'s
    constants row may use the first :data:`OWN_PAR_WIDTH` slots.

    Registering the same name again replaces that registration; a built-in's name is refused.
    Another process knows the source only if it registers it too (:mod:`quadnav.plugins`).
    """
    from . import REGISTRY

    name = getattr(module, "NAME", None)
    what = f"source {name!r}"
    if not isinstance(name, str) or not plugins.NAME.fullmatch(name):
        raise ValueError(
            f"source name {name!r}: use 1-32 lower-case letters, digits, '-' or '_', "
            "starting with a letter"
        )
    if name in REGISTRY:
        raise ValueError(f"{what} is built in and cannot be replaced")
    dim = getattr(module, "DIM", None)
    if not isinstance(dim, int) or not 1 <= dim <= MAX_DIM:
        raise ValueError(f"{what}: DIM must be a whole number from 1 to {MAX_DIM}, got {dim!r}")
    if not isinstance(getattr(module, "STATE_NAMES", None), tuple):
        raise TypeError(f"{what}: STATE_NAMES must be a tuple of names (may be empty)")
    if not callable(getattr(module, "setup", None)):
        raise TypeError(f"{what}: setup must be callable")
    for part in ("measure", "h", "jacobian"):
        fn = getattr(module, part, None)
        if not (hasattr(fn, "py_func") and hasattr(fn, "compile")):
            raise TypeError(f"{what}: {part} must be compiled with numba.njit")
    old = OUTSIDE.pop(name, None)
    slot = (old.code - FIRST_CODE) // 2 if old is not None else len(OUTSIDE)
    code = FIRST_CODE + 2 * slot + int(bool(getattr(module, "FIXES_POSITION", False)))
    callbacks = _callbacks(module)
    OUTSIDE[name] = OutsideSource(
        name=name,
        module=module,
        code=code,
        callbacks=callbacks,
        addresses=tuple(float(c.address) for c in callbacks),
        summary=summary,
    )


def _callbacks(module) -> tuple:
    """``module``'s ``measure``, ``h`` and ``jacobian`` as C callbacks of fixed signatures."""
    measure, h, jacobian = module.measure, module.h, module.jacobian

    def measure_c(par_p, e_p, x_p, world_p, n_world, z_p, R_p):
        ok = measure(
            carray(par_p, PAR_WIDTH), carray(e_p, NOISE_WIDTH), carray(x_p, 12),
            carray(world_p, (n_world, 7)), carray(z_p, MAX_DIM), carray(R_p, (MAX_DIM, MAX_DIM)),
        )  # fmt: skip
        return 1 if ok else 0

    def h_c(par_p, a0, x_p, n, rot_p, out_p, n_out):
        h(carray(par_p, PAR_WIDTH), a0, carray(x_p, n), carray(rot_p, 9), carray(out_p, n_out))

    def jacobian_c(par_p, a0, x_p, n, rot_p, H_p, n_rows):
        jacobian(
            carray(par_p, PAR_WIDTH), a0, carray(x_p, n), carray(rot_p, 9),
            carray(H_p, (n_rows, n)),
        )  # fmt: skip

    return (
        cfunc(_MEASURE_SIG)(measure_c),
        cfunc(_FILTER_SIG)(h_c),
        cfunc(_FILTER_SIG)(jacobian_c),
    )


def get_source(name: str) -> OutsideSource:
    """The registered source ``name``, plug-ins loaded."""
    plugins.load()
    return OUTSIDE[name]


def outside_names() -> tuple[str, ...]:
    """The registered sources' names, plug-ins loaded."""
    plugins.load()
    return tuple(OUTSIDE)


def stream_index(name: str) -> int:
    """The random stream of the registered source ``name``: from its name alone."""
    return STREAM_FIRST + zlib.crc32(name.encode())


def constants_row(src: OutsideSource, par: np.ndarray) -> np.ndarray:
    """The source's constants row: what its ``setup`` gave, then its callbacks' addresses."""
    if par.shape[0] > OWN_PAR_WIDTH:
        raise ValueError(
            f"source {src.name!r}: setup's par has {par.shape[0]} values, at most "
            f"{OWN_PAR_WIDTH} (the last {ADDRESS_SLOTS} of the row hold its callbacks)"
        )
    row = np.zeros(PAR_WIDTH)
    row[: par.shape[0]] = par
    row[OWN_PAR_WIDTH:] = src.addresses
    return row


# --------------------------------------------------------------------------------------------
# Compiled: calling a callback by its address


@intrinsic
def call_address(typingctx, address, ret_example, args):
    """Call the C function at ``address`` (int64) with ``args`` (a tuple: each array passed as
    its data pointer, each integer as int64), returning int64 if ``ret_example`` is an
    integer, nothing if it is ``None``."""
    returns = not isinstance(ret_example, (types.NoneType, types.Omitted))
    ret = types.int64 if returns else types.none
    sig = ret(address, ret_example, args)

    def codegen(context, builder, signature, llargs):
        addr, _, tup = llargs
        values = []
        for i, ty in enumerate(signature.args[2]):
            v = builder.extract_value(tup, i)
            if isinstance(ty, types.Array):
                v = context.make_array(ty)(context, builder, v).data
            else:
                v = context.cast(builder, v, ty, types.int64)
            values.append(v)
        llret = ir.IntType(64) if returns else ir.VoidType()
        fnty = ir.FunctionType(llret, [v.type for v in values])
        out = builder.call(builder.inttoptr(addr, fnty.as_pointer()), values)
        return out if returns else context.get_dummy_value()

    return sig, codegen


@jit
def outside_measure(code, par, e, x_true, world, z, R) -> bool:
    """The sensor side of a registered source (code from :data:`FIRST_CODE`), else False."""
    if code < FIRST_CODE:
        return False
    zc = np.zeros(MAX_DIM)
    Rc = np.zeros((MAX_DIM, MAX_DIM))
    wc = np.ascontiguousarray(world)
    got = call_address(
        np.int64(par[_A_MEASURE]), 0,
        (np.ascontiguousarray(par), np.ascontiguousarray(e), np.ascontiguousarray(x_true), wc,
         wc.shape[0], zc, Rc),
    )  # fmt: skip
    for i in range(MAX_DIM):
        z[i] = zc[i]
        for j in range(MAX_DIM):
            R[i, j] = Rc[i, j]
    return got != 0


@jit
def outside_h(code, par, a0, x, rot, out) -> None:
    """The filter side of a registered source: its predicted measurement of ``x``."""
    if code < FIRST_CODE:
        return
    xc = np.ascontiguousarray(x)
    oc = np.zeros(out.shape[0])
    call_address(
        np.int64(par[_A_H]), None,
        (np.ascontiguousarray(par), a0, xc, xc.shape[0], np.ascontiguousarray(rot), oc,
         oc.shape[0]),
    )  # fmt: skip
    for i in range(out.shape[0]):
        out[i] = oc[i]


@jit
def outside_jacobian(code, par, a0, x, rot, H) -> None:
    """``d h / d (error)`` of a registered source, into ``H`` (rows, n), zeroed by the
    caller."""
    if code < FIRST_CODE:
        return
    xc = np.ascontiguousarray(x)
    Hc = np.zeros((H.shape[0], xc.shape[0]))
    call_address(
        np.int64(par[_A_JAC]), None,
        (np.ascontiguousarray(par), a0, xc, xc.shape[0], np.ascontiguousarray(rot), Hc,
         Hc.shape[0]),
    )  # fmt: skip
    for i in range(H.shape[0]):
        for j in range(xc.shape[0]):
            H[i, j] = Hc[i, j]


@jit
def fixes_position(code) -> bool:
    """Whether a registered source's accepted sample counts as a position fix (the parity
    of its code: module docstring)."""
    return code >= FIRST_CODE and (code - FIRST_CODE) % 2 == 1
