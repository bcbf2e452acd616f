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
import sys
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from ..navigation.fused import make_fusion_workspace
from ..navigation.paper_ukf import make_workspace
from ..progress import active_notice, announce_compiles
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


class BatchProgress:
    """Context manager showing ``label: 12 of 200 runs (35 s)`` on stderr once a batch has
    taken ``delay_s``: rewritten in place on a terminal, else a line at most every 5 s; then
    ``label: 200 runs in 71.2 s``. While a run compiles (a first run) the process's compile
    notice speaks instead. ``done`` is the runs finished so far (the caller counts)."""

    def __init__(self, label: str, n: int, delay_s: float = 1.0, stream=None):
        self.label, self.n, self.delay_s = label, n, delay_s
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._shown = False
        self._notice = announce_compiles(self.stream)
        self._start = time.perf_counter()

    def _watch(self) -> None:
        if self._stop.wait(self.delay_s):
            return
        tty = getattr(self.stream, "isatty", lambda: False)()
        last = ""
        while not self._stop.is_set():
            notice = active_notice()
            if notice is None or not notice.compiling:
                took = time.perf_counter() - self._start
                line = f"{self.label}: {self.done} of {self.n} runs ({took:.0f} s)"
                if line != last:
                    self.stream.write(("\r\033[K" + line) if tty else line + "\n")
                    self.stream.flush()
                    last, self._shown = line, True
            self._stop.wait(0.5 if tty else 5.0)

    def __enter__(self) -> BatchProgress:
        self._notice.__enter__()
        self._start = time.perf_counter()
        self._thread.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._stop.set()
        self._thread.join()
        self._notice.__exit__(None, None, None)
        if self._shown:
            tty = getattr(self.stream, "isatty", lambda: False)()
            end = (
                ""
                if exc_type is not None
                else (
                    f"{self.label}: {self.done} runs in {time.perf_counter() - self._start:.1f} s\n"
                )
            )
            self.stream.write(("\r\033[K" + end) if tty else end)
            self.stream.flush()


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
