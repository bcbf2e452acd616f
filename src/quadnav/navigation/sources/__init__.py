"""Measurement sources of the fused filters: one module each, registered here (issue 8, item 2).

A source is described once, in its own module, by:

* ``NAME``, ``DIM`` (rows of its measurement, at most :data:`MAX_DIM`) and ``STATE_NAMES``
  (the aid states it adds to the fused state: an offset, a bias; may be empty);
* ``setup(scenario, n_ticks, key) -> SourceSetup | list[SourceSetup] | None``: in Python, before
  the run: its rate divisor, gate, compiled constants ``par``, the noise of every sample from
  its own counter-based stream (``key``, :mod:`quadnav.noise`; sample ``i`` from counter
  ``i``), and its aid states' initial std and random-walk density;
  ``None`` when the scenario does not fly it. A list gives one bank entry per element with the
  same code (the ranging stations, the beacons, the map's legs: each gated and monitored on
  its own, and one that has no sample -- out of range, blocked -- is simply not fresh);
* compiled functions, the same signature for every source:

  - ``measure(par, e, x_true, world, z, R) -> bool`` -- the sensor side: from the true vehicle
    state ``x_true`` (12,), the world's obstacles ``world`` ((m, 7) rows of
    :func:`quadnav.sensors.gnss.obstacle_array`, for a line of sight) and this sample's
    pre-drawn noise row ``e``, the measurement ``z`` (DIM,) and its covariance ``R`` (DIM, DIM)
    from the sensor model (all DIM x DIM entries); False when there is none;
  - ``h(par, a0, x, rot, out)`` -- the filter side: the predicted measurement of a fused state
    ``x`` (``rot``: its body-to-world rotation, row-major (9,); ``a0``: index of the source's
    first aid state). The UKF calls it on every sigma point, the EKF on the estimate;
  - ``jacobian(par, a0, x, rot, H)`` -- ``d h / d (error)``, rows (DIM, n) of the EKF's
    ``H`` w.r.t. the filters' error coordinates (:mod:`quadnav.navigation.fused`: position,
    velocity and the aid states are additive; attitude is the world-frame rotation ``E d_eta``),
    written into a zeroed ``H``.

A module may also say ``FIXES_POSITION = True``: an accepted sample of it counts as a position
fix for the fused filters' dead-reckoning clock (:func:`source_fixes_position`).

The registration is one line per source in :data:`SOURCES` (the order gives each source its
code and its random stream, so a new source goes at the end). The compiled dispatchers
:func:`source_measure`, :func:`source_h`, :func:`source_jacobian` and
:func:`source_fixes_position` are generated from it: a branch per source on its code (Numba
cannot call through a list of different functions), written out once by :func:`_dispatcher`
instead of by hand in each. The loop body does not change: it calls :func:`sense_sources` on
the ticks a source is due and the fused filters call
:func:`quadnav.navigation.update.update_sources` with what is fresh. What the modules and the
bank share (:class:`SourceSetup`, :class:`SourceBank`, the monitor's layout) is in
:mod:`.base`, which the source modules import.

A source written the same way outside the package is registered with
``quadnav.register_source(module)`` (:mod:`.outside`) and flown where ``fusion.sources``
names it: its code is :data:`.outside.FIRST_CODE` or above, and each dispatcher's last branch
calls it through the C callbacks whose addresses its constants row carries, so nothing here
is compiled again for it.

GNSS (:mod:`.gnss`) is described the same way on the filter side (``h``, ``jacobian``) and
fused through the same measurement-update path
(:func:`quadnav.navigation.fused.predict_measurement`, :func:`~quadnav.navigation.fused.fuse_rows`),
but its sensor side is the loop's receiver stage, so it has the code :data:`SRC_GNSS` outside
the registry and no bank entry.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..._jit import jit
from . import barometer, beacons, magnetometer, map_aid, ranging
from . import gnss as _gnss
from . import outside as _outside
from .base import (
    MAX_DIM,
    NEVER,
    NOISE_WIDTH,
    PAR_WIDTH,
    SEV_NONE,
    SEV_REJECTED,
    SEV_RESUMED,
    SMON_CAL,
    SMON_CAL_DONE,
    SMON_EVENT,
    SMON_N_ACCEPTED,
    SMON_N_REJECTED,
    SMON_NIS,
    SMON_REJECT_RUN,
    SMON_RUN_LENGTH,
    SMON_SIZE,
    SMON_T_CAL,
    SMON_TEST_RATIO,
    SourceBank,
    SourceSetup,
    landmark_setups,
)

__all__ = [
    "MAX_DIM", "NEVER", "NOISE_WIDTH", "PAR_WIDTH", "REGISTRY", "SEV_NONE", "SEV_REJECTED",
    "SEV_RESUMED", "SMON_CAL", "SMON_CAL_DONE", "SMON_EVENT", "SMON_N_ACCEPTED",
    "SMON_N_REJECTED", "SMON_NIS", "SMON_REJECT_RUN", "SMON_RUN_LENGTH", "SMON_SIZE", "SMON_T_CAL",
    "SMON_TEST_RATIO", "SOURCES", "SRC_GNSS", "SourceBank", "SourcePlan", "SourceSetup",
    "empty_bank", "landmark_setups", "plan_sources", "reset_bank", "sense_sources",
    "source_fixes_position", "source_h", "source_jacobian", "source_measure", "source_streams",
]  # fmt: skip

#: The registered sources, one line each; the index is the source's code and its random
#: stream's offset (:data:`quadnav.sim.loop.STREAM_INDEX`). Append only.
SOURCES = (
    barometer,
    ranging,
    beacons,
    map_aid,
    magnetometer,
)
#: Their names, in code order.
REGISTRY = tuple(m.NAME for m in SOURCES)
#: GNSS position and velocity (:mod:`.gnss`): fused through the same path, but not a bank
#: entry (the loop's receiver stage senses it), so outside the registry's codes.
SRC_GNSS = np.int64(-1)


def source_streams() -> tuple[str, ...]:
    """Names of the sources' random streams (appended to the loop's ``STREAMS``)."""
    return REGISTRY


class SourcePlan(NamedTuple):
    """The sources a run flies: the bank and the aid states they add (Python side)."""

    bank: SourceBank
    names: tuple  # the sources flown, in bank order
    state_names: tuple  # aid states, in the order they follow the 15 core states
    state_std0: np.ndarray
    state_psd: np.ndarray


def plan_sources(scenario, n_ticks: int, keys: dict, n_core: int) -> SourcePlan:
    """Ask every registered source whether the scenario flies it; build the bank.

    ``keys`` maps each name of :data:`REGISTRY`, and of the registered sources the scenario
    names (``fusion.sources``, :mod:`.outside`), to its stream's key ((2,) uint64); ``n_core``
    is the size of the fused core state (15): the aid states follow it in bank order.
    """
    setups = []
    for code, mod in enumerate(SOURCES):
        s = mod.setup(scenario, n_ticks, keys[mod.NAME])
        if s is None:
            continue
        for one in s if isinstance(s, list) else (s,):
            setups.append((code, one))
    for name in scenario.fusion.sources:  # registered from outside (.outside)
        src = _outside.get_source(name)
        s = src.module.setup(scenario, n_ticks, keys[name])
        for one in [] if s is None else s if isinstance(s, list) else (s,):
            row = _outside.constants_row(src, np.asarray(one.par, dtype=float))
            setups.append((src.code, one._replace(par=row)))
    S = len(setups)
    rows = sum(s.noise.shape[0] for _, s in setups)
    par = np.zeros((S, PAR_WIDTH))
    noise = np.zeros((rows, NOISE_WIDTH))
    row0 = np.zeros(S, dtype=np.int64)
    aid0 = np.zeros(S, dtype=np.int64)
    names, snames, std0, psd = [], [], [], []
    r, a = 0, n_core
    for i, (_, s) in enumerate(setups):
        par[i, : s.par.shape[0]] = s.par
        noise[r : r + s.noise.shape[0], : s.noise.shape[1]] = s.noise
        row0[i] = r
        r += s.noise.shape[0]
        aid0[i] = a
        a += len(s.state_names)
        names.append(s.name)
        snames.extend(s.state_names)
        std0.extend(s.state_std0)
        psd.extend(s.state_psd)
    bank = SourceBank(
        code=np.array([c for c, _ in setups], dtype=np.int64),
        dim=np.array([s.dim for _, s in setups], dtype=np.int64),
        div=np.array([s.div for _, s in setups], dtype=np.int64),
        aid0=aid0,
        gate=np.array([s.gate_sigma for _, s in setups], dtype=float),
        par=par,
        row0=row0,
        noise=noise,
        nxt=np.zeros(S, dtype=np.int64),
        z=np.zeros((S, MAX_DIM)),
        R=np.zeros((S, MAX_DIM, MAX_DIM)),
        fresh=np.zeros(S, dtype=np.bool_),
        mon=np.zeros((S, SMON_SIZE)),
        n_aid=np.array([len(s.state_names) for _, s in setups], dtype=np.int64),
        aid_psd=np.array(
            [s.state_psd[0] if len(s.state_psd) else 0.0 for _, s in setups], dtype=float
        ),
    )
    return SourcePlan(
        bank=bank,
        names=tuple(names),
        state_names=tuple(snames),
        state_std0=np.array(std0, dtype=float),
        state_psd=np.array(psd, dtype=float),
    )


def empty_bank() -> SourceBank:
    """A bank without sources (runs without aids; the paper's strategy)."""
    S = 0
    return SourceBank(
        code=np.zeros(S, dtype=np.int64),
        dim=np.zeros(S, dtype=np.int64),
        div=np.zeros(S, dtype=np.int64),
        aid0=np.zeros(S, dtype=np.int64),
        gate=np.zeros(S),
        par=np.zeros((S, PAR_WIDTH)),
        row0=np.zeros(S, dtype=np.int64),
        noise=np.zeros((0, NOISE_WIDTH)),
        nxt=np.zeros(S, dtype=np.int64),
        z=np.zeros((S, MAX_DIM)),
        R=np.zeros((S, MAX_DIM, MAX_DIM)),
        fresh=np.zeros(S, dtype=np.bool_),
        mon=np.zeros((S, SMON_SIZE)),
        n_aid=np.zeros(S, dtype=np.int64),
        aid_psd=np.zeros(S),
    )


def reset_bank(bank: SourceBank) -> None:
    """Clear the changing part of a bank before a run (first samples at tick 0)."""
    bank.nxt[:] = 0
    bank.z[:] = 0.0
    bank.R[:] = 0.0
    bank.fresh[:] = False
    bank.mon[:] = 0.0


# --------------------------------------------------------------------------------------------
# The compiled dispatch, generated from SOURCES: a branch per source on its code.


def _compiled(name: str, text: str, doc: str):
    """The function ``name`` defined by the generated source ``text``, compiled and cached like
    any stage. It is compiled under this file's name (Numba's cache finds a function by its
    file, which the text depends on) and keeps its text as ``__source__``."""
    namespace = {"__name__": __name__, "_gnss": _gnss, "_outside": _outside}
    namespace.update({f"_source{code}": mod for code, mod in enumerate(SOURCES)})
    exec(compile(text, __file__, "exec"), namespace)  # noqa: S102 -- our own generated text
    fn = namespace[name]
    fn.__doc__, fn.__source__ = doc, text
    return jit(fn)


def _ladder(name: str, part: str, args: str, fallback: str, with_gnss: bool) -> str:
    """``def name(code, args)`` calling ``part`` of the source of that code (GNSS's first,
    when ``with_gnss``), else returning ``fallback``."""
    cases = [(int(SRC_GNSS), "_gnss")] if with_gnss else []
    cases += [(code, f"_source{code}") for code in range(len(SOURCES))]
    lines = [f"def {name}(code, {args}):"]
    for code, module in cases:
        lines += [f"    if code == {code}:", f"        return {module}.{part}({args})"]
    lines.append(f"    return {fallback}")
    return "\n".join(lines) + "\n"


_MEASURE = "par, e, x_true, world, z, R"
_FILTER = "par, a0, x, rot, out"
_FIXERS = [code for code, mod in enumerate(SOURCES) if getattr(mod, "FIXES_POSITION", False)]

#: ``source_measure(code, par, e, x_true, world, z, R) -> bool``: the sensor side of source
#: ``code`` (module docstring); False for a code without a source.
source_measure = _compiled(
    "source_measure",
    _ladder(
        "source_measure", "measure", _MEASURE, f"_outside.outside_measure(code, {_MEASURE})", False
    ),
    "The sensor side of source ``code`` (module docstring).",
)
#: ``source_h(code, par, a0, x, rot, out)``: the filter side of source ``code`` (GNSS
#: included): its predicted measurement of the state ``x``.
source_h = _compiled(
    "source_h",
    _ladder("source_h", "h", _FILTER, f"_outside.outside_h(code, {_FILTER})", True),
    "The filter side of source ``code``: its predicted measurement of the state ``x``.",
)
#: ``source_jacobian(code, par, a0, x, rot, H)``: ``d h / d (error)`` of source ``code`` into
#: a zeroed ``H`` (DIM, n).
source_jacobian = _compiled(
    "source_jacobian",
    _ladder(
        "source_jacobian",
        "jacobian",
        _FILTER.replace("out", "H"),
        f"_outside.outside_jacobian(code, {_FILTER.replace('out', 'H')})",
        True,
    ),  # fmt: skip
    "``d h / d (error)`` of source ``code`` into a zeroed ``H`` (DIM, n).",
)
#: ``source_fixes_position(code) -> bool``.
source_fixes_position = _compiled(
    "source_fixes_position",
    "def source_fixes_position(code):\n    return "
    + " or ".join([*(f"code == {c}" for c in _FIXERS), "_outside.fixes_position(code)"])
    + "\n",
    "Whether an accepted sample of source ``code`` counts as a position fix for the fused "
    "filters' dead-reckoning clock: the sources whose module says ``FIXES_POSITION = True`` "
    "(the ranging stations and the beacons: each sample bounds the horizontal position; "
    "even one station's range counts). The barometer, the map (one direction only) and the "
    "magnetometer do not.",
)


@jit
def sense_sources(k: int, bank: SourceBank, x_true: np.ndarray, world: np.ndarray) -> int:
    """The sensor side of every source due at tick ``k``: its sample ``k // div`` from the truth
    ``x_true`` (12,) among the obstacles ``world`` (m, 7) into ``bank.z``, ``bank.R``;
    ``bank.fresh`` says whether there is one.

    Returns the next tick at which a source is due (:data:`NEVER` for none): the loop calls
    again only then, as each call counts the bank's 15 arrays up and down."""
    nxt = NEVER
    for s in range(bank.code.shape[0]):
        if k == bank.nxt[s]:
            bank.nxt[s] += bank.div[s]
            i = bank.row0[s] + k // bank.div[s]
            bank.fresh[s] = source_measure(
                bank.code[s], bank.par[s], bank.noise[i], x_true, world, bank.z[s], bank.R[s]
            )
        nxt = min(nxt, bank.nxt[s])
    return nxt
