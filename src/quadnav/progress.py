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
from contextlib import contextmanager

import numpy as np
from numba.core import event as numba_event
from numba.core.caching import NullCache

#: What a compiled function is called in the compile lines, by the ``id`` of its Python
#: function (:func:`label_compiles`); others by their name.
LABELS: dict[int, str] = {}


def label_compiles(dispatcher, label: str) -> None:
    """Call ``dispatcher``'s compile ``label`` in the compile lines (a loop variant: "the
    loop for the fused filters, GNSS from geometry"), not its function's name."""
    LABELS[id(dispatcher.py_func)] = label


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


#: A compile shorter than this [s] says nothing; a longer one says so, then again every
#: :data:`COMPILE_EVERY_S` until it is done.
COMPILE_DELAY_S = 2.0
COMPILE_EVERY_S = 15.0


def _caches(dispatcher) -> bool:
    """Whether ``dispatcher`` keeps what it compiles on disk (``cache=True``): a function
    compiled for a type of a user's (their estimator's driver, a replay of it) is compiled
    in each process that needs it, and the notice says so instead of "then cached"."""
    return not isinstance(getattr(dispatcher, "_cache", None), NullCache)


class CompileNotice(numba_event.Listener):
    """Says on a stream when Numba compiles for longer than :data:`COMPILE_DELAY_S`.

    One per process (:func:`announce_compiles`), listening to the ``numba:compile`` events of
    every thread (Numba compiles one function at a time, under its own lock). The outermost
    compile is what a user waits for: a loop variant met for the first time, or a stage it
    calls. Its lines::

        quadnav: compiling the loop for the paper UKF (once on this machine, then cached) ...
        quadnav: ... compiling paper_ukf_step (17 s, 41 functions so far)
        quadnav: compiled the loop for the paper UKF in 63.2 s (212 functions)
    """

    def __init__(
        self, stream=None, delay_s: float = COMPILE_DELAY_S, every_s: float = COMPILE_EVERY_S
    ):
        self.stream = stream if stream is not None else sys.stderr
        self.delay_s, self.every_s = delay_s, every_s
        self.stack: list[str] = []  # the functions being compiled, outermost first
        self.count = 0  # functions compiled in the current outermost compile
        self.cached = True  # whether the outermost function is cached on disk once compiled
        self.started = 0.0  # when it started (perf_counter)
        self._said = -1.0  # when it was last said (perf_counter); < 0: not yet
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def compiling(self) -> bool:
        return bool(self.stack)

    @property
    def current(self) -> str:
        """The function being compiled now (the innermost one), or ``""``."""
        stack = self.stack
        return stack[-1] if stack else ""

    def on_start(self, event) -> None:
        dispatcher = (event.data or {}).get("dispatcher")
        fn = getattr(dispatcher, "py_func", None)
        name = LABELS.get(id(fn)) or getattr(fn, "__name__", "?")
        with self._lock:
            if not self.stack:
                self.count, self.started, self._said = 0, time.perf_counter(), -1.0
                self.cached = _caches(dispatcher)
            self.stack.append(name)
            self.count += 1

    def on_end(self, event) -> None:
        with self._lock:
            if not self.stack:
                return
            name = self.stack.pop()
            if not self.stack and self._said >= 0:
                spent = time.perf_counter() - self.started
                count = _plural(self.count, "function")
                self._write(f"compiled {name} in {spent:.1f} s ({count})")

    def _write(self, text: str) -> None:
        # on a terminal, over a run's progress line being redrawn in place
        tty = getattr(self.stream, "isatty", lambda: False)()
        try:
            self.stream.write(("\r\033[K" if tty else "") + f"quadnav: {text}\n")
            self.stream.flush()
        except (OSError, ValueError):  # a closed or broken stream: say nothing more
            pass

    def poll(self, now: float | None = None) -> None:
        """Say what is compiling, if it is time to (the watcher thread calls this)."""
        now = time.perf_counter() if now is None else now
        with self._lock:
            if not self.stack or now - self.started < self.delay_s:
                return
            if self._said < 0:
                when = "once on this machine, then cached" if self.cached else "in this process"
                self._write(f"compiling {self.stack[0]} ({when}) ...")
                self._said = now
            elif now - self._said >= self.every_s:
                self._write(
                    f"... compiling {self.stack[-1]} ({now - self.started:.0f} s, "
                    f"{_plural(self.count, 'function')} so far)"
                )
                self._said = now

    def _watch(self) -> None:
        while not self._stop.wait(0.25):
            self.poll()

    def start(self) -> None:
        numba_event.register("numba:compile", self)
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        numba_event.unregister("numba:compile", self)


_NOTICE: CompileNotice | None = None
_NOTICE_USERS = 0
_NOTICE_LOCK = threading.Lock()


def active_notice() -> CompileNotice | None:
    """The process's :class:`CompileNotice` while one is installed, else None."""
    return _NOTICE


@contextmanager
def announce_compiles(stream=None, enabled: bool = True):
    """While active, a long compile says so on ``stream`` (standard error by default; see
    :class:`CompileNotice`). Nested and concurrent uses share the first one's notice; the
    last to leave removes it."""
    global _NOTICE, _NOTICE_USERS
    if not enabled:
        yield None
        return
    with _NOTICE_LOCK:
        if _NOTICE is None:
            _NOTICE = CompileNotice(stream)
            _NOTICE.start()
        _NOTICE_USERS += 1
        notice = _NOTICE
    try:
        yield notice
    finally:
        with _NOTICE_LOCK:
            _NOTICE_USERS -= 1
            if _NOTICE_USERS == 0:
                _NOTICE.stop()
                _NOTICE = None


class RunProgress:
    """Context manager showing ``label: 45% (t = 99/220 s)`` on stderr for runs over ``delay_s``.

    While the run compiles (a first run) the process's :class:`CompileNotice` speaks instead
    (installed for the run if none is). On a terminal the line is rewritten in place;
    otherwise one line at most every 5 s."""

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
        self._notice = None  # the announce_compiles context while the run is watched
        self._start = time.perf_counter()

    def _line(self) -> str | None:
        """The line to show now; None while the run compiles (the compile notice says so)."""
        frac = min(int(self.counter[0]) / self.n_ticks, 1.0)
        if self.counter[0] == 0:
            notice = active_notice()
            return None if notice is not None and notice.compiling else f"{self.label}: starting"
        return (
            f"{self.label}: {frac:4.0%} (t = {frac * self.duration_s:.0f}/{self.duration_s:.0f} s)"
        )

    def _done_line(self, took_s: float) -> str:
        """The last line, once the run is done after ``took_s`` seconds."""
        return f"{self.label}: done in {took_s:.1f} s"

    def _watch(self) -> None:
        if self._stop.wait(self.delay_s):
            return
        tty = getattr(self.stream, "isatty", lambda: False)()
        last = ""
        while not self._stop.is_set():
            line = self._line()
            if line is not None and line != last:
                self.stream.write(("\r\033[K" + line) if tty else line + "\n")
                self.stream.flush()
                last = line
                self._shown = True
            self._stop.wait(0.5 if tty else 5.0)

    def __enter__(self) -> RunProgress:
        self._start = time.perf_counter()
        self._notice = announce_compiles(self.stream)
        self._notice.__enter__()
        self._thread.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._stop.set()
        self._thread.join()
        notice, self._notice = self._notice, None
        if notice is not None:
            notice.__exit__(None, None, None)
        if self._shown:
            tty = getattr(self.stream, "isatty", lambda: False)()
            if exc_type is not None or self.counter[1] != 0:  # failed or stopped: not "done"
                if tty:
                    self.stream.write("\r\033[K")
                    self.stream.flush()
                return
            done = self._done_line(time.perf_counter() - self._start)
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
