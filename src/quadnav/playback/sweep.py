"""The drift curve of a log: GNSS cut for several lengths at many start times.

Every cut ``(start, length)`` is a replay of the whole log with that one denial. The filters
are deterministic and a cut changes nothing before its start, so each cut restarts from the
no-denial replay's posterior at the period where it begins and runs only to its end
(:mod:`.kernels`): the same numbers to the bit as the whole replay with that denial
(``tests/test_replay.py``), for the cost of the cut alone. A 25-start, 4-length sweep of the
243 s ArduCopter log is then about a second of compiled time per strategy; that is why it runs
in this process (a Dask cluster's start alone takes longer than the whole sweep). A
registered estimator's cut is replayed from the start to the cut's end (its state is its own,
so it is not logged): the whole replay with that denial by construction.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..navigation.fused import FILTER_KINDS, make_fusion_workspace
from ..validation import ScenarioError
from .engine import (
    Buffers,
    Prepared,
    StrategyTrack,
    call_fused,
    call_own,
    call_strapdown,
    deny_mask,
    fix_use,
    own_start,
    run_fused,
    run_paper,
)
from .metrics import denial_errors

#: Default number of start times per length.
DEFAULT_STARTS = 25


@dataclass(frozen=True)
class SweepResult:
    """Rows of a denial sweep, one per (strategy, length, start), and its speed."""

    rows: list
    lengths_s: tuple
    starts_s: tuple
    runs_per_s: float
    seconds: float

    def summary(self) -> dict:
        """Per strategy and length: median and 90th percentile of the horizontal error at the
        end of the cut, of the vertical error, the fraction of cuts whose horizontal error is
        within the filter's 3 sigma, and the NEES pass fraction (horizontal, 2 dof, inside
        the 95 % upper bound)."""
        from .metrics import chi2_band, claimed_fraction

        hi2 = float(chi2_band(2)[1])
        out: dict = {}
        for r in self.rows:
            out.setdefault(r["strategy"], {}).setdefault(f"{r['duration_s']:g}", []).append(r)
        summ: dict = {}
        for strat, by_len in out.items():
            summ[strat] = {}
            for length, rows in by_len.items():
                eh = np.array([r["horizontal_error_m"] for r in rows])
                ev = np.array([r["vertical_error_m"] for r in rows])
                nees = np.array([r["nees_h"] for r in rows])
                summ[strat][length] = {
                    "cuts": len(rows),
                    "horizontal_median_m": float(np.nanmedian(eh)),
                    "horizontal_p90_m": float(np.nanpercentile(eh, 90)),
                    "vertical_median_m": float(np.nanmedian(ev)),
                    "vertical_p90_m": float(np.nanpercentile(ev, 90)),
                    "within_3sigma_h": claimed_fraction([r["within_3sigma_h"] for r in rows]),
                    "nees_h_below_97_5": claimed_fraction(
                        [bool(v <= hi2) if np.isfinite(v) else None for v in nees]
                    ),
                }
        return summ


def sweep_starts(pr: Prepared, lengths, n_starts: int, window=None) -> np.ndarray:
    """``n_starts`` start times spread evenly over ``window`` (default: from 30 s after the
    replay's start to the last usable fix minus the longest cut)."""
    inp = pr.inputs
    fixes = inp.fix_time_s[inp.fix_usable]
    lo, hi = (inp.t0_s + 30.0, float(fixes[-1]) - max(lengths)) if window is None else window
    if window is not None and max(lengths) + hi > float(fixes[-1]) + 1e-9:
        raise ScenarioError(
            "sweep-window",
            f"the last start {hi:g} s plus the longest cut {max(lengths):g} s "
            f"runs past the last fix at {float(fixes[-1]):.1f} s",
        )
    if hi <= lo:
        raise ScenarioError(
            "deny-sweep",
            f"the log is too short for cuts of {max(lengths):g} s after a 30 s "
            f"start (fixes from {inp.t0_s:.1f} to {float(fixes[-1]):.1f} s)",
        )
    return np.linspace(lo, hi, n_starts)


def run_sweep(
    pr: Prepared, lengths, n_starts: int = DEFAULT_STARTS, window=None, strategies=None
) -> SweepResult:
    """Cut GNSS for each of ``lengths`` [s] at ``n_starts`` start times (:func:`sweep_starts`)
    for every strategy of the replay; one row per cut
    (:func:`quadnav.playback.metrics.denial_errors`)."""
    lengths = tuple(float(v) for v in lengths)
    starts = sweep_starts(pr, lengths, n_starts, window)
    inp = pr.inputs
    rows = []
    t_all = time.perf_counter()
    n_runs = 0
    for strat in strategies or pr.opts.strategies:
        fused = strat in FILTER_KINDS
        none = deny_mask(inp.fix_time_s, ())
        if strat not in FILTER_KINDS and strat != "paper-switching":
            start = own_start(pr, strat)
            for d in lengths:
                for s in starts:
                    rows.append(_own_cut(pr, strat, start, float(s), d))
                    n_runs += 1
            continue
        base = run_fused(pr, strat, none) if fused else run_paper(pr, none)
        ws = make_fusion_workspace() if fused else None
        cut = Buffers(pr, fused)
        for d in lengths:
            for s in starts:
                rows.append(_one_cut(pr, strat, base, cut, float(s), d, ws))
                n_runs += 1
    secs = time.perf_counter() - t_all
    return SweepResult(
        rows,
        lengths,
        tuple(float(s) for s in starts),
        n_runs / secs if secs > 0 else math.inf,
        secs,
    )


def _one_cut(
    pr: Prepared, strat: str, base: StrategyTrack, cut: Buffers, s: float, d: float, ws
) -> dict:
    """One cut from the baseline's posterior before its first period, to its end."""
    inp = pr.inputs
    fused = ws is not None
    dt = inp.dt_s
    k0 = int(min(max(math.floor((s - inp.t0_s) / dt), 0), inp.time_s.size - 1))
    k1 = int(min(math.floor((s + d - inp.t0_s) / dt) + 2, inp.time_s.size))
    use = fix_use(pr, deny_mask(inp.fix_time_s, ((s, d),)))
    if k0 == 0:
        raise ScenarioError("deny-sweep", "a cut cannot start in the replay's first period")
    if fused:
        bx, bP, bmon, fc = base.raw
        call_fused(pr, strat, bx[k0 - 1].copy(), bP[k0 - 1].copy(), bmon[k0 - 1].copy(),
                   k0, k1, use, fc, ws, cut)  # fmt: skip
    else:
        bx, bP = base.raw
        call_strapdown(pr, bx[k0 - 1].copy(), bP[k0 - 1].copy(), k0, k1, use, cut)
    pos, cov = cut.x[:, 0:3], cut.P[:, 0:3, 0:3]
    view = _PosView(pos, cov)
    row = denial_errors(pr, view, ((s, d),))[0]
    row["strategy"] = strat
    return row


def _own_cut(pr: Prepared, strat: str, start: tuple, s: float, d: float) -> dict:
    """One cut of a registered estimator: replayed from the start to the cut's end (its state
    is its own business, so a cut cannot restart from a logged posterior as the built-ins'
    do; the result is the whole replay's with that denial by construction)."""
    inp = pr.inputs
    k1 = int(min(math.floor((s + d - inp.t0_s) / inp.dt_s) + 2, inp.time_s.size))
    use = fix_use(pr, deny_mask(inp.fix_time_s, ((s, d),)))
    nav, cov = call_own(pr, strat, start, 0, k1, use, np.zeros(12), np.zeros((12, 12)))
    row = denial_errors(pr, _PosView(nav[:, 0:3], cov[:, 0:3, 0:3]), ((s, d),))[0]
    row["strategy"] = strat
    return row


class _PosView:
    """The two fields of a track that :func:`denial_errors` reads."""

    def __init__(self, pos, cov):
        self.pos, self.pos_cov = pos, cov
