"""Progress reporting for long runs, on standard error, never from inside library maths, and
stopping them on Ctrl-C.

The compiled kernel writes the physics tick it has reached into ``counter[0]`` every 4096 ticks
and stops there when ``counter[1]`` is non-zero. :class:`RunProgress` watches the counter from a
thread (the kernel releases the GIL) and shows a line once a run has taken longer than a second;
:class:`StopOnInterrupt` sets the stop flag the moment Ctrl-C arrives (in any thread, see
:mod:`quadnav.interrupts`), since Python's own handler would only run once the compiled loop
had returned.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
from numba.core import event as numba_event


class _CompileWatch(numba_event.Listener):
    """Which function Numba is compiling now (the innermost one), for the progress line."""

    def __init__(self):
        self.stack: list[str] = []
        self.count = 0

    def on_start(self, event) -> None:
        dispatcher = (event.data or {}).get("dispatcher")
        name = getattr(getattr(dispatcher, "py_func", None), "__name__", "?")
        self.stack.append(name)
        self.count += 1

    def on_end(self, event) -> None:
        if self.stack:
            self.stack.pop()

    @property
    def current(self) -> str:
        stack = self.stack
        return stack[-1] if stack else ""


class RunProgress:
    """Context manager showing ``label: 45% (t = 99/220 s)`` on stderr for runs over ``delay_s``.

    While the loop is being compiled (a first run) the line shows the time spent and the
    function being compiled: ``label: compiling paper_ukf_step (12 s, 41 functions; first run
    only, then cached)``. On a terminal it is rewritten in place; otherwise one line at most
    every 5 s."""

    def __init__(
        self, label: str, n_ticks: int, duration_s: float, delay_s: float = 1.0, stream=None,
        counter: np.ndarray | None = None,
    ):  # fmt: skip
        # [0]: the tick reached, [1]: the stop flag (the loop's clock, or a fresh pair)
        self.counter = counter if counter is not None else np.zeros(2, dtype=np.int64)
        self.label = label
        self.n_ticks = max(int(n_ticks), 1)
        self.duration_s = duration_s
        self.delay_s = delay_s
        self.stream = stream if stream is not None else sys.stderr
        self._stop = threading.Event()
        self._shown = False
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._compiling = _CompileWatch()
        self._start = time.perf_counter()

    def _line(self) -> str:
        frac = min(int(self.counter[0]) / self.n_ticks, 1.0)
        if self.counter[0] == 0:
            watch = self._compiling
            if watch.count == 0:
                return f"{self.label}: starting"
            what = f"compiling {watch.current}" if watch.current else "compiling"
            spent = time.perf_counter() - self._start
            return (
                f"{self.label}: {what} ({spent:.0f} s, {watch.count} functions; "
                "first run only, then cached)"
            )
        return (
            f"{self.label}: {frac:4.0%} (t = {frac * self.duration_s:.0f}/{self.duration_s:.0f} s)"
        )

    def _watch(self) -> None:
        if self._stop.wait(self.delay_s):
            return
        tty = getattr(self.stream, "isatty", lambda: False)()
        last = ""
        while not self._stop.is_set():
            line = self._line()
            if line != last:
                self.stream.write(("\r\033[K" + line) if tty else line + "\n")
                self.stream.flush()
                last = line
                self._shown = True
            self._stop.wait(0.5 if tty else 5.0)

    def __enter__(self) -> RunProgress:
        self._start = time.perf_counter()
        numba_event.register("numba:compile", self._compiling)
        self._thread.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._stop.set()
        self._thread.join()
        numba_event.unregister("numba:compile", self._compiling)
        if self._shown:
            tty = getattr(self.stream, "isatty", lambda: False)()
            if exc_type is not None or self.counter[1] != 0:  # failed or stopped: not "done"
                if tty:
                    self.stream.write("\r\033[K")
                    self.stream.flush()
                return
            done = f"{self.label}: done in {time.perf_counter() - self._start:.1f} s"
            self.stream.write(("\r\033[K" + done + "\n") if tty else done + "\n")
            self.stream.flush()


class StopOnInterrupt:
    """Context manager: while it is active, Ctrl-C (SIGINT) sets ``flag[1] = 1`` at once, in
    whichever thread the run is (:func:`quadnav.interrupts.stop_on_interrupt` does the work).

    Python runs its signal handlers in the main thread between bytecodes, so a Ctrl-C during a
    compiled loop would wait for the loop to end; the flag stops the loop at its next progress
    check with an ``interrupted`` event, and Python's handler then raises
    :class:`KeyboardInterrupt` as usual. The work is in :mod:`quadnav.interrupts`, imported
    when a run starts: this module is one the compiled loop's cache depends on, that one not.
    """

    def __init__(self, flag: np.ndarray):
        self.flag = flag
        self._inner = None

    def __enter__(self) -> StopOnInterrupt:
        from .interrupts import stop_on_interrupt

        self._inner = stop_on_interrupt(self.flag)
        self._inner.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        inner, self._inner = self._inner, None
        if inner is not None:
            inner.__exit__(*exc)
