"""What every measurement source and the sources' bank share: the layout of a source's
constants, noise and monitor, :class:`SourceSetup` (what a source module's ``setup`` returns)
and :class:`SourceBank` (the sources of one run, for compiled code).

Apart from :mod:`quadnav.navigation.sources`, which registers the source modules, so that they
can import it without importing the package that imports them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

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
