"""Runs of one campaign batch inside one process: what a Dask task executes.

A batch is a list of runs; consecutive runs usually share a grid point, hence a scenario, which
is resolved once on the client and sent with the batch. Each run draws its noise from its own
seed and flies the compiled kernel in this thread's reused log buffers (:func:`fly_row`; the
kernel writes every field of every row, so nothing of one run leaks into the next), and is
reduced to its row (metrics, escape times, events) before the next starts: a worker thread
holds at most one run's time series.

Measured on the 2-core development machine (fig9-multimode, 220 s): about 0.19 s of a run is
the kernel, 7 ms the metrics, 4 ms preparation and noise. The whole run is already one
compiled call, so a compiled loop over runs would save only those milliseconds; batches loop
in Python and parallelism comes from Dask's worker processes.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..analysis.metrics import POST_DENIAL_WINDOW_S, distance_to_polyline, outage_windows
from ..navigation.fused import make_fusion_workspace
from ..navigation.paper_ukf import make_workspace
from ..sim.loop import make_buffers, make_clock, prepare, ready_kernel_call, simulate
from ..sim.many import Flyer
from ..sim.results import COUNTED_EVENTS, TRUNCATED_EVENT, SimulationResult
from ..sim.scenarios import Scenario
from .spec import escape_column

__all__ = [
    "Batch",
    "RunTask",
    "escape_times",
    "fly_row",
    "run_batch",
    "run_row",
    "warm_up",
    "worker_info",
]


@dataclass(frozen=True)
class RunTask:
    """One run: its campaign index, grid point and seed."""

    index: int
    point: int
    seed: int


@dataclass(frozen=True)
class Batch:
    """Runs sent to a worker as one task, with the scenario of each grid point they use."""

    runs: tuple[RunTask, ...]
    scenarios: dict[int, Scenario]
    metrics: tuple[str, ...]
    escape_thresholds_m: tuple[float, ...]
    corridor_width_m: float | None = None  # survival columns for this corridor (None: none)


def escape_times(res: SimulationResult, thresholds_m: tuple[float, ...]) -> list[float]:
    """Escape time [s] for each threshold: as ``escape_time_s`` of :mod:`quadnav.analysis`.

    The time from the start of an outage until the distance to the reference path first
    exceeds the threshold, looking until ``POST_DENIAL_WINDOW_S`` after the outage ends; the
    earliest over all outages; NaN if the deviation never exceeds it (or there is no outage).
    """
    sc = res.scenario
    t = res.time
    windows = outage_windows(t, res.satellites, sc.modes.min_satellites)
    best = [math.inf] * len(thresholds_m)
    if windows:
        _, knot_p = sc.trajectory.knots()
        for start, end in windows:
            idx = np.flatnonzero((t >= start) & (t <= end + POST_DENIAL_WINDOW_S))
            if idx.size == 0:
                continue
            dev = distance_to_polyline(res.state[idx, 0:3], knot_p)
            for j, h in enumerate(thresholds_m):
                over = np.flatnonzero(dev > h)
                if over.size:
                    best[j] = min(best[j], float(t[idx[over[0]]] - start))
    return [v if math.isfinite(v) else math.nan for v in best]


def run_row(
    res: SimulationResult, metrics: tuple[str, ...], thresholds_m, corridor_width_m=None
) -> dict[str, Any]:
    """The per-run part of a result row: kept metrics, escape times, survival columns (with a
    corridor width, :func:`quadnav.analysis.survival.survival_row`) and events."""
    m = res.metrics()
    row: dict[str, Any] = {k: m[k] for k in metrics}
    for h, v in zip(thresholds_m, escape_times(res, thresholds_m), strict=True):
        row[escape_column(h)] = v
    if corridor_width_m is not None:
        from ..analysis.survival import survival_row

        row.update(survival_row(res, corridor_width_m))
    for kind in COUNTED_EVENTS:  # exact, whatever the event buffer kept
        row[f"events_{kind}"] = res.count(kind)
    row["events"] = [{"time_s": e.time_s, "kind": e.kind, "value": e.value} for e in res.events]
    if res.events_dropped:
        # The list holds the first events only: its last entry says so, and how many more
        # happened (the per-kind columns above count them all).
        row["events"].append(
            {"time_s": math.nan, "kind": TRUNCATED_EVENT, "value": float(res.events_dropped)}
        )
    return row


class _Scratch(threading.local):
    """This thread's flyers (:class:`quadnav.sim.many.Flyer`, one per log kind): lean log
    buffers and filter workspaces reused from run to run.

    Reuse matters: a run's logs are about 12 MB, and Dask's workers return freed memory to the
    system at once (``MALLOC_TRIM_THRESHOLD_``), so fresh buffers cost page faults on every run
    (measured: 0.23 s instead of 0.19 s).
    """

    def __init__(self) -> None:
        self.flyers: dict[bool, Flyer] = {}


_scratch = _Scratch()


def fly_row(
    scenario: Scenario,
    seed: int,
    metrics,
    thresholds_m,
    lean: bool = True,
    corridor_width_m=None,
) -> dict[str, Any]:
    """One run reduced to its row, flown in this thread's reused buffers.

    The same flight as :func:`quadnav.simulate` (same inputs, same kernel); the campaign
    engine's only call of the kernel. ``lean`` (the default): the loop logs only the columns
    the metrics and escape times read (:func:`quadnav.sim.stages.make_buffers`), at the
    scenario's log rate, so the row is the same to the bit as from a full log
    (``tests/test_campaigns_lean.py``) for a little over half the memory.
    """
    flyer = _scratch.flyers.get(lean)
    if flyer is None:
        flyer = _scratch.flyers[lean] = Flyer(lean=lean)
    res = flyer.fly(scenario, seed, copy=False)
    return run_row(res, metrics, thresholds_m, corridor_width_m)


def run_batch(batch: Batch) -> dict[str, Any]:
    """Fly every run of ``batch``; rows in the order of ``batch.runs`` plus timing figures."""
    warm = warm_up()
    t0 = time.perf_counter()
    rows = []
    for run in batch.runs:
        row = fly_row(
            batch.scenarios[run.point],
            run.seed,
            batch.metrics,
            batch.escape_thresholds_m,
            corridor_width_m=batch.corridor_width_m,
        )
        rows.append({"index": run.index, **row})
    return {"rows": rows, "seconds": time.perf_counter() - t0, "warm_up_s": warm}


_warm_lock = threading.Lock()
_warm_s: float | None = None


_warm_keys: set = set()  # the loop variants warmed in this process (their KernelKeys)
_warm_total = 0.0


def warm_up(scenarios: tuple[Scenario, ...] = ()) -> float:
    """Load (or compile) the kernel in this process with a one-second run, and the loop
    variant of each of ``scenarios`` (a campaign's: :func:`variant_scenarios`); returns the
    seconds this process's warm-ups have taken in all.

    Runs once per process and variant (a variant already loaded costs only its ``prepare``,
    to learn its key). Without the campaign's own
    variants the first task of each worker loaded them inside the run phase: the geometry
    receiver's loop takes 1-2 s to load from the cache, a fifth of a 60-run urban-delivery
    campaign's run phase on two workers.
    """
    global _warm_s, _warm_total
    with _warm_lock:
        t0 = time.perf_counter()
        if _warm_s is None:
            sc = Scenario().with_overrides(
                {"physics.duration_s": 1.0, "gps.denial.start_s": 0.2, "gps.denial.duration_s": 0.3}
            )
            run_row(simulate(sc, 0), ("end_reason",), (5.0,))
            _warm_s = time.perf_counter() - t0
        for sc in scenarios:
            pr = prepare(sc, 0, lean=True)
            if pr.key in _warm_keys:
                continue
            buf = make_buffers(pr.n_log, lean=True)
            ready_kernel_call(pr, buf, make_workspace(), make_fusion_workspace(), make_clock())
            _warm_keys.add(pr.key)
        _warm_total += time.perf_counter() - t0
        return _warm_total


def variant_scenarios(scenarios, most: int = 6) -> tuple[Scenario, ...]:
    """One scenario of each kind among ``scenarios`` (a campaign's grid points), at most
    ``most``: kinds by what picks the loop's variant (strategy, IMU part, receiver model,
    measurement sources, failsafe, control law). A kind that holds two variants warms one and
    loads the other at its first run, as before; two kinds of one variant warm it once."""
    seen: dict[tuple, Scenario] = {}
    for sc in scenarios:
        kind = (
            sc.estimator.strategy, sc.imu.enabled, sc.gps.model, sc.estimator.fuse_sources,
            sc.failsafe.kind, sc.control.law,
            sc.barometer.preset, sc.map.enabled, bool(sc.ranging.stations_m),
            bool(sc.beacons.positions_m), sc.magnetometer.preset,
        )  # fmt: skip
        seen.setdefault(kind, sc)
        if len(seen) >= most:
            break
    return tuple(seen.values())


def worker_info(scenarios: tuple[Scenario, ...] = ()) -> dict[str, Any]:
    """Warm this worker up (for the loop variants of ``scenarios`` too) and say which quadnav
    it runs (checked against the client's)."""
    from .. import __version__

    return {"warm_up_s": warm_up(scenarios), "version": __version__}
