"""Many seeds of one scenario in one call: :func:`simulate_many`, and the :class:`Flyer` that
flies runs one after another in the same log buffers and filter workspaces.

A run is already one call of the compiled loop (noise and wind drawn inside it). What a batch
of runs shares is everything around that call: the log buffers (12 MB for 180 s of
``urban-delivery``, whose fresh pages cost a page fault each on every run), the filter
workspaces, and the loop variant, looked up once. Each run still has its own ``prepare`` (its
streams' keys and the noise of its measurement sources depend on its seed).

Not imported by compiled code, so editing it keeps the compiled-code cache.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterable
from typing import Any

from ..navigation.fused import make_fusion_workspace
from ..navigation.paper_ukf import make_workspace
from ..progress import RunProgress, active_notice
from ..validation import check_seed
from .loop import make_buffers, make_clock, prepare, run_prepared
from .results import SimulationResult
from .scenarios import Scenario, load_scenario

__all__ = ["BatchProgress", "Flyer", "simulate_many"]


class Flyer:
    """Log buffers and filter workspaces for runs flown one after another (in one thread).

    Reuse is safe: the loop writes every field of every row it logs and every event it keeps,
    and a result holds only those (``tests/test_many.py`` flies seeds of different lengths
    through one flyer against fresh :func:`quadnav.simulate` runs, bit for bit). ``lean``: log
    only what the metrics read (:func:`quadnav.sim.stages.make_buffers`), for a little over
    half the memory.
    """

    def __init__(self, lean: bool = False):
        self.lean = lean
        self.n_log = -1
        self.buf = None
        self.ws = make_workspace()
        self.fws = make_fusion_workspace()

    def fly(self, scenario: Scenario, seed: int, copy: bool = True) -> SimulationResult:
        """One run of ``scenario`` with ``seed``: :func:`quadnav.simulate`'s flight. With
        ``copy=False`` the result's arrays are views of this flyer's buffers, valid until its
        next run (for a caller that reduces each result at once)."""
        pr = prepare(scenario, seed, lean=self.lean)
        if self.n_log != pr.n_log:
            self.buf, self.n_log = make_buffers(pr.n_log, lean=self.lean), pr.n_log
        out = run_prepared(pr, self.buf, self.ws, self.fws, make_clock())
        return SimulationResult.from_buffers(scenario, seed, self.buf, *out, copy=copy)


class BatchProgress(RunProgress):
    """Context manager showing ``label: 12 of 200 runs (35 s)`` on stderr once a batch has
    taken ``delay_s``: rewritten in place on a terminal, else a line at most every 5 s; then
    ``label: 200 runs in 71.2 s``. While a run compiles (a first run) the process's compile
    notice speaks instead. ``done`` is the runs finished so far (the caller counts). A run's
    progress line (:class:`quadnav.progress.RunProgress`) with lines of its own."""

    def __init__(self, label: str, n: int, delay_s: float = 1.0, stream=None):
        super().__init__(label, n, float(n), delay_s, stream)
        self.n = n

    @property
    def done(self) -> int:
        return int(self.counter[0])

    @done.setter
    def done(self, value: int) -> None:
        self.counter[0] = value

    def _line(self) -> str | None:
        notice = active_notice()
        if notice is not None and notice.compiling:
            return None
        took = time.perf_counter() - self._start
        return f"{self.label}: {self.done} of {self.n} runs ({took:.0f} s)"

    def _done_line(self, took_s: float) -> str:
        return f"{self.label}: {self.done} runs in {took_s:.1f} s"


def simulate_many(
    scenario: Scenario | str,
    seeds: Iterable[int],
    reduce: Callable[[SimulationResult], Any] | None = None,
    lean: bool = False,
    progress: bool | str = False,
) -> list:
    """Fly ``scenario`` once for each of ``seeds``, one run after another in the same buffers.

    Run ``i`` is :func:`quadnav.simulate(scenario, seeds[i]) <quadnav.simulate>` bit for bit.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario object, a built-in scenario name or a path to a TOML file.
    seeds : iterable of int
        Each from 0 to 2**63 - 1 (checked before anything flies).
    reduce : callable, optional
        Called with each run's result as soon as it lands; its return values are returned.
        The result it gets is valid only during the call (its arrays are views of buffers the
        next run writes over): keep what it computes, e.g. ``lambda r: r.metrics()``, not
        the result. Without it the results themselves are returned (each with its own copy
        of the log: 12 MB for a 180 s run).
    lean : bool
        Log only the columns the metrics and escape times read (with ``reduce``): the same
        metrics to the bit, for a little over half the memory.
    progress : bool or str
        Show ``12 of 200 runs (35 s)`` on stderr once the batch has taken a second (a string
        is the label; :class:`BatchProgress`).

    For thousands of runs on every core, with results written as they land and resumable,
    use a campaign (:func:`quadnav.campaigns.run_campaign`, ``quadnav campaign``), which flies
    its batches with this same :class:`Flyer`.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if isinstance(seeds, (str, bytes)):
        raise TypeError(f"seeds must be integers, got {seeds!r}")
    seeds = [check_seed("seed", s) for s in seeds]
    if lean and reduce is None:
        raise ValueError("lean=True needs reduce: a lean log is only for metrics")
    from .budget import check_memory  # before any allocation: refuse what cannot fit

    check_memory(scenario)
    flyer = Flyer(lean=lean)
    out = []
    label = progress if isinstance(progress, str) else scenario.name
    with BatchProgress(label, len(seeds)) if progress else contextlib.nullcontext() as bar:
        for s in seeds:
            res = flyer.fly(scenario, s, copy=reduce is None)
            out.append(res if reduce is None else reduce(res))
            if bar is not None:
                bar.done += 1
    return out
