"""Ctrl-C, process-wide: stop every run in progress at once, in whichever thread it flies.

Python runs its signal handlers in the main thread between bytecodes, so a Ctrl-C arriving
while the main thread waits in compiled code (a flight, LLVM compiling a loop) or for other
threads (``reproduce``'s Table 2 flies on a thread per core) would wait for that code to end.
The C-level handler does write the signal's number to the wake-up file descriptor
(:func:`signal.set_wakeup_fd`) at once; :func:`watch_interrupts` sets a socket pair as that
descriptor and a thread reading it, on SIGINT,

* sets the stop flag (``flag[1] = 1``) of every run registered with :func:`stop_on_interrupt`
  (from any thread; a run that starts afterwards is stopped at its first check), and
* calls the ``on_interrupt`` callbacks (the command line's deadline, :mod:`quadnav.cli.main`).

Python's handler then raises :class:`KeyboardInterrupt` in the main thread as usual.

:func:`at_hard_exit` registers what must still be done if the process is ended at once after a
Ctrl-C (``os._exit``, without unwinding): the command line removes its staging folder so.
Under :func:`ending_at_once` (the command line), code unwinding from a Ctrl-C may skip a slow
teardown that the end of the process does anyway (:func:`ends_at_once`; a campaign's Dask
cluster, whose workers end with this process).

This module is not one the compiled loop's cache depends on (``quadnav.progress`` imports it
when a run starts), so changing it recompiles nothing.
"""

from __future__ import annotations

import contextlib
import signal
import socket
import threading
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the command line imports this module before it needs numpy
    import numpy as np

__all__ = [
    "at_hard_exit",
    "ending_at_once",
    "ends_at_once",
    "hard_exit_actions",
    "stop_on_interrupt",
    "watch_interrupts",
]


class _State:
    """What the watcher thread acts on; guarded by ``lock`` (runs register from any thread)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.flags: dict[int, np.ndarray] = {}
        self.callbacks: list[Callable[[], None]] = []
        self.depth = 0  # nested watch_interrupts() in the main thread
        self.interrupted = False
        self.sockets: tuple[socket.socket, socket.socket] | None = None
        self.thread: threading.Thread | None = None
        self.closing = False
        self.exit_actions: dict[int, Callable[[], None]] = {}
        self.ends_at_once = 0  # depth of ending_at_once()


_STATE = _State()


def _on_sigint() -> None:
    with _STATE.lock:
        _STATE.interrupted = True
        flags = list(_STATE.flags.values())
        callbacks = list(_STATE.callbacks)
    for flag in flags:
        flag[1] = 1
    for callback in callbacks:
        with contextlib.suppress(Exception):  # a callback's failure must not stop the others
            callback()


def _watch(r: socket.socket) -> None:
    while True:
        try:
            data = r.recv(64)
        except OSError:
            return
        if signal.SIGINT in data:
            _on_sigint()
        if not data or _STATE.closing:
            return


def _start_watching() -> bool:
    """Set the wake-up descriptor and start the watcher; False where that cannot be done (not
    the main thread, SIGINT without a Python handler, a descriptor someone else set)."""
    if threading.current_thread() is not threading.main_thread():
        return False
    if not callable(signal.getsignal(signal.SIGINT)):
        return False
    r, w = socket.socketpair()
    w.setblocking(False)
    try:
        old = signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
    except (ValueError, OSError):
        r.close()
        w.close()
        return False
    if old != -1:  # someone else's (an event loop's): leave it in place
        signal.set_wakeup_fd(old)
        r.close()
        w.close()
        return False
    _STATE.sockets = (r, w)
    _STATE.closing = False
    _STATE.interrupted = False
    _STATE.thread = threading.Thread(target=_watch, args=(r,), name="quadnav-sigint", daemon=True)
    _STATE.thread.start()
    return True


def _stop_watching() -> None:
    signal.set_wakeup_fd(-1)
    _STATE.closing = True
    r, w = _STATE.sockets
    with contextlib.suppress(OSError):
        w.send(b"\0")
    # a SIGINT that arrives with the shutdown is still seen: the watcher reads it first
    _STATE.thread.join()
    r.close()
    w.close()
    _STATE.sockets = None
    _STATE.thread = None


@contextlib.contextmanager
def watch_interrupts(on_interrupt: Callable[[], None] | None = None) -> Iterator[bool]:
    """While active, Ctrl-C stops every registered run and calls ``on_interrupt`` (from the
    watcher thread, at once). Nests: only the outermost sets the wake-up descriptor. Yields
    whether Ctrl-C is watched (False outside the main thread or where the descriptor is taken;
    runs then stop only in the main thread, as Python's handler allows)."""
    with _STATE.lock:
        if on_interrupt is not None:
            _STATE.callbacks.append(on_interrupt)
    outermost = False
    try:
        if _STATE.depth == 0 and threading.current_thread() is threading.main_thread():
            outermost = _start_watching()
            if not outermost:
                yield False
                return
        _STATE.depth += 1
        try:
            yield True
        finally:
            _STATE.depth -= 1
            if outermost:
                _stop_watching()
    finally:
        with _STATE.lock:
            if on_interrupt is not None:
                _STATE.callbacks.remove(on_interrupt)


@contextlib.contextmanager
def stop_on_interrupt(flag: np.ndarray) -> Iterator[None]:
    """While active, Ctrl-C sets ``flag[1] = 1`` at once, in any thread: under an active
    :func:`watch_interrupts`, or watching for the duration itself in the main thread. A flag
    registered after a Ctrl-C (a queued run that starts) is set at once."""
    if flag.shape[0] < 2:
        yield
        return
    with _STATE.lock:
        _STATE.flags[id(flag)] = flag
        if _STATE.interrupted and _STATE.depth > 0:
            flag[1] = 1
    try:
        # registered first and removed last: a SIGINT that arrives as the run ends (the
        # watcher drains it when it stops) still reaches the flag
        with watch_interrupts() if _STATE.depth == 0 else contextlib.nullcontext():
            yield
    finally:
        with _STATE.lock:
            _STATE.flags.pop(id(flag), None)


@contextlib.contextmanager
def at_hard_exit(action: Callable[[], None]) -> Iterator[None]:
    """Register ``action`` for :func:`hard_exit_actions` while the block runs."""
    with _STATE.lock:
        _STATE.exit_actions[id(action)] = action
    try:
        yield
    finally:
        with _STATE.lock:
            _STATE.exit_actions.pop(id(action), None)


def hard_exit_actions() -> list[Callable[[], None]]:
    """What :func:`at_hard_exit` registered, newest first (the order unwinding would take)."""
    with _STATE.lock:
        return list(reversed(_STATE.exit_actions.values()))


@contextlib.contextmanager
def ending_at_once() -> Iterator[None]:
    """While active, the process ends at once after a Ctrl-C (see :func:`ends_at_once`)."""
    _STATE.ends_at_once += 1
    try:
        yield
    finally:
        _STATE.ends_at_once -= 1


def ends_at_once() -> bool:
    """Whether a Ctrl-C has arrived and the process then ends at once: a teardown that ending
    the process does anyway (closing connections, stopping worker processes that end with it)
    can be skipped."""
    return _STATE.ends_at_once > 0 and _STATE.interrupted
