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

The registration is :data:`REGISTRY` (the order gives each source its code and its random
stream, so new sources go at the end) and one branch per source in :func:`source_measure`,
:func:`source_h` and :func:`source_jacobian` (Numba cannot call through a list of different
functions). The loop body does not change: it calls :func:`sense_sources` on the ticks a source
is due and the fused filters call :func:`quadnav.navigation.update.update_sources` with what is
fresh.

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

#: "No source is due": the tick :func:`sense_sources` returns for a bank without sources.
NEVER = np.int64(2**62)
#: Largest measurement of a source (rows), largest ``par`` and noise row.
MAX_DIM = 6
PAR_WIDTH = 24
NOISE_WIDTH = 4

# Layout of a source's monitor row (``SourceBank.mon[s]``).
SMON_N_ACCEPTED = 0
SMON_N_REJECTED = 1
SMON_TEST_RATIO = 2  #: largest per-row test ratio of the last sample (> 1: rejected)
SMON_NIS = 3  #: NIS of the last fused sample
SMON_REJECT_RUN = 4  #: samples rejected in a row so far (0 while samples are accepted)
#: What the last sample changed, for the event log (:func:`quadnav.sim.stages.source_events`):
#: ``SEV_NONE``, ``SEV_REJECTED`` (a run of rejections began) or ``SEV_RESUMED``
SMON_EVENT = 5
SMON_RUN_LENGTH = 6  #: length of the run of rejections that acceptance just ended
SMON_CAL_DONE = 7  #: 1 once the paper UKF has calibrated the source (first sample)
SMON_CAL = 8  #: the paper UKF's calibrated value of the source's first aid state
SMON_T_CAL = 9  #: the time of that calibration [s]
SMON_SIZE = 10
SEV_NONE, SEV_REJECTED, SEV_RESUMED = 0.0, 1.0, 2.0


class SourceSetup(NamedTuple):
    """What a source module's ``setup`` returns for one run (Python side)."""

    name: str
    dim: int
    div: int  # physics ticks per sample
    gate_sigma: float  # innovation gate per row [standard deviations]
    par: np.ndarray  # (<= PAR_WIDTH,) constants of the compiled functions
    noise: np.ndarray  # (n_samples, <= NOISE_WIDTH) pre-drawn noise, one row per sample
    state_names: tuple  # aid states it adds to the fused state
    state_std0: np.ndarray  # (len(state_names),) their initial std
    state_psd: np.ndarray  # (len(state_names),) their random-walk PSD [unit^2/s]


def landmark_setups(
    name: str, dim: int, div: int, gate_sigma: float, pars: list, noise: np.ndarray
) -> list[SourceSetup]:
    """One :class:`SourceSetup` per landmark of a source without aid states (a ranging
    station, a beacon): ``name[i]``, its constants ``pars[i]`` and noise ``noise[i]``, so each
    is gated and counted on its own."""
    return [
        SourceSetup(
            name=f"{name}[{i}]",
            dim=dim,
            div=div,
            gate_sigma=float(gate_sigma),
            par=par,
            noise=noise[i],
            state_names=(),
            state_std0=np.zeros(0),
            state_psd=np.zeros(0),
        )
        for i, par in enumerate(pars)
    ]


class SourceBank(NamedTuple):
    """The sources of one run, for compiled code: constants, pre-drawn noise, latest sample.

    ``nxt``, ``z``, ``R``, ``fresh`` and ``mon`` change during a run (:func:`reset_bank`
    clears them before one); the rest is fixed.
    """

    code: np.ndarray  # (S,) int64 registry code
    dim: np.ndarray  # (S,) int64
    div: np.ndarray  # (S,) int64 physics ticks per sample
    aid0: np.ndarray  # (S,) int64 index of the first aid state in the fused state
    gate: np.ndarray  # (S,) gate [sigma]
    par: np.ndarray  # (S, PAR_WIDTH)
    row0: np.ndarray  # (S,) int64 first row of the source's noise in ``noise``
    noise: np.ndarray  # (N, NOISE_WIDTH)
    nxt: np.ndarray  # (S,) int64 next tick with a sample
    z: np.ndarray  # (S, MAX_DIM) latest measurement
    R: np.ndarray  # (S, MAX_DIM, MAX_DIM) its covariance
    fresh: np.ndarray  # (S,) bool: a sample not yet fused
    mon: np.ndarray  # (S, SMON_SIZE)
    n_aid: np.ndarray  # (S,) int64 aid states the source adds
    aid_psd: np.ndarray  # (S,) random-walk PSD of the source's first aid state (0: none)


def _modules():
    from . import barometer, beacons, magnetometer, map_aid, ranging

    return (barometer, ranging, beacons, map_aid, magnetometer)


#: Registered source names; the index is the source's code. Append only.
REGISTRY = ("barometer", "ranging", "beacons", "map", "magnetometer")
SRC_BAROMETER = np.int64(0)
SRC_RANGING = np.int64(1)
SRC_BEACONS = np.int64(2)
SRC_MAP = np.int64(3)
SRC_MAGNETOMETER = np.int64(4)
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

    ``keys`` maps each name of :data:`REGISTRY` to its stream's key ((2,) uint64); ``n_core``
    is the size of the fused core state (15): the aid states follow it in bank order.
    """
    setups = []
    for code, mod in enumerate(_modules()):
        s = mod.setup(scenario, n_ticks, keys[REGISTRY[code]])
        if s is None:
            continue
        for one in s if isinstance(s, list) else (s,):
            setups.append((code, one))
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
        np.array([c for c, _ in setups], dtype=np.int64),
        np.array([s.dim for _, s in setups], dtype=np.int64),
        np.array([s.div for _, s in setups], dtype=np.int64),
        aid0,
        np.array([s.gate_sigma for _, s in setups], dtype=float),
        par,
        row0,
        noise,
        np.zeros(S, dtype=np.int64),
        np.zeros((S, MAX_DIM)),
        np.zeros((S, MAX_DIM, MAX_DIM)),
        np.zeros(S, dtype=np.bool_),
        np.zeros((S, SMON_SIZE)),
        np.array([len(s.state_names) for _, s in setups], dtype=np.int64),
        np.array([s.state_psd[0] if len(s.state_psd) else 0.0 for _, s in setups], dtype=float),
    )
    return SourcePlan(
        bank, tuple(names), tuple(snames), np.array(std0, dtype=float), np.array(psd, dtype=float)
    )


def empty_bank() -> SourceBank:
    """A bank without sources (runs without aids; the paper's strategy)."""
    S = 0
    return SourceBank(
        np.zeros(S, dtype=np.int64),
        np.zeros(S, dtype=np.int64),
        np.zeros(S, dtype=np.int64),
        np.zeros(S, dtype=np.int64),
        np.zeros(S),
        np.zeros((S, PAR_WIDTH)),
        np.zeros(S, dtype=np.int64),
        np.zeros((0, NOISE_WIDTH)),
        np.zeros(S, dtype=np.int64),
        np.zeros((S, MAX_DIM)),
        np.zeros((S, MAX_DIM, MAX_DIM)),
        np.zeros(S, dtype=np.bool_),
        np.zeros((S, SMON_SIZE)),
        np.zeros(S, dtype=np.int64),
        np.zeros(S),
    )


def reset_bank(bank: SourceBank) -> None:
    """Clear the changing part of a bank before a run (first samples at tick 0)."""
    bank.nxt[:] = 0
    bank.z[:] = 0.0
    bank.R[:] = 0.0
    bank.fresh[:] = False
    bank.mon[:] = 0.0


# --------------------------------------------------------------------------------------------
# The compiled dispatch: one branch per registered source.

from . import barometer as _baro  # noqa: E402  (the modules import SourceSetup from here)
from . import beacons as _beacons  # noqa: E402
from . import gnss as _gnss  # noqa: E402
from . import magnetometer as _mag  # noqa: E402
from . import map_aid as _map  # noqa: E402
from . import ranging as _ranging  # noqa: E402


@jit
def source_measure(code: int, par: np.ndarray, e: np.ndarray, x_true: np.ndarray,
                   world: np.ndarray, z: np.ndarray, R: np.ndarray) -> bool:  # fmt: skip
    """The sensor side of source ``code`` (module docstring)."""
    if code == SRC_BAROMETER:
        return _baro.measure(par, e, x_true, world, z, R)
    if code == SRC_RANGING:
        return _ranging.measure(par, e, x_true, world, z, R)
    if code == SRC_BEACONS:
        return _beacons.measure(par, e, x_true, world, z, R)
    if code == SRC_MAP:
        return _map.measure(par, e, x_true, world, z, R)
    if code == SRC_MAGNETOMETER:
        return _mag.measure(par, e, x_true, world, z, R)
    return False


@jit
def source_h(
    code: int, par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, out: np.ndarray
) -> None:
    """The filter side of source ``code``: its predicted measurement of the state ``x``."""
    if code == SRC_GNSS:
        _gnss.h(par, a0, x, rot, out)
    elif code == SRC_BAROMETER:
        _baro.h(par, a0, x, rot, out)
    elif code == SRC_RANGING:
        _ranging.h(par, a0, x, rot, out)
    elif code == SRC_BEACONS:
        _beacons.h(par, a0, x, rot, out)
    elif code == SRC_MAP:
        _map.h(par, a0, x, rot, out)
    elif code == SRC_MAGNETOMETER:
        _mag.h(par, a0, x, rot, out)


@jit
def source_jacobian(
    code: int, par: np.ndarray, a0: int, x: np.ndarray, rot: np.ndarray, H: np.ndarray
) -> None:
    """``d h / d (error)`` of source ``code`` into a zeroed ``H`` (DIM, n)."""
    if code == SRC_GNSS:
        _gnss.jacobian(par, a0, x, rot, H)
    elif code == SRC_BAROMETER:
        _baro.jacobian(par, a0, x, rot, H)
    elif code == SRC_RANGING:
        _ranging.jacobian(par, a0, x, rot, H)
    elif code == SRC_BEACONS:
        _beacons.jacobian(par, a0, x, rot, H)
    elif code == SRC_MAP:
        _map.jacobian(par, a0, x, rot, H)
    elif code == SRC_MAGNETOMETER:
        _mag.jacobian(par, a0, x, rot, H)


@jit
def source_fixes_position(code: int) -> bool:
    """Whether an accepted sample of source ``code`` counts as a position fix for the fused
    filters' dead-reckoning clock: the ranging stations and the beacons (each sample bounds the
    horizontal position; ours: even one station's range counts). The barometer, the map (one
    direction only) and the magnetometer do not."""
    return code == SRC_RANGING or code == SRC_BEACONS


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
