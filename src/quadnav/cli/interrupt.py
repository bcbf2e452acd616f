"""Ctrl-C on the command line: every command stops within half a second, exit status 130, one
line, ``--out`` as it was.

The ordinary path is Python's: :class:`KeyboardInterrupt` unwinds, the staging folder is
removed (:class:`~quadnav.cli.output.OutputFolder`), :func:`say_interrupted` prints the line.
Two things made it slow, and are cut here (:func:`as_process`, used when ``quadnav.cli.main``
runs as the process):

* the interpreter's own shutdown after the command returned: 0.4-0.7 s, most of it releasing
  the compiled code Numba loaded, more the more loops a command flew. After a Ctrl-C nothing
  is left to save, so the process ends at once (``os._exit``) once the line is printed;
* a main thread that cannot unwind promptly: LLVM compiling a loop (seconds between two
  bytecodes), waiting for the flights of other threads, a Dask cluster closing. From the
  moment Ctrl-C arrives (seen at once by :func:`quadnav.interrupts.watch_interrupts`, which
  also stops every run in progress) the main thread has :data:`GRACE_S`; after that the
  process does what unwinding would have (:func:`quadnav.interrupts.at_hard_exit`: remove the
  staging folder), prints the line and ends.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Iterator

from ..interrupts import ending_at_once, hard_exit_actions, watch_interrupts

__all__ = ["GRACE_S", "as_process", "interrupt_message", "say_interrupted"]

#: How long after Ctrl-C the main thread may take to unwind before the process ends anyway [s].
GRACE_S = 0.3

#: The line a command prints when interrupted (``campaign`` says where its batches are).
DEFAULT_MESSAGE = "quadnav: interrupted; no output folder was changed"

_LOCK = threading.Lock()
_EXITING = threading.Lock()  # held by whoever ends the process
_STATE = {"message": DEFAULT_MESSAGE, "said": False}


@contextlib.contextmanager
def interrupt_message(text: str) -> Iterator[None]:
    """The line :func:`say_interrupted` prints while the block runs."""
    with _LOCK:
        before, _STATE["message"] = _STATE["message"], text
    try:
        yield
    finally:
        with _LOCK:
            _STATE["message"] = before


def say_interrupted() -> None:
    """Print the interrupted line on standard error, once however many paths get here."""
    with _LOCK:
        if _STATE["said"]:
            return
        _STATE["said"] = True
        message = _STATE["message"]
    with contextlib.suppress(OSError, ValueError):
        print(message, file=sys.stderr, flush=True)


def exit_now(code: int) -> None:
    """End the process with ``code`` without the interpreter's shutdown (see the module
    docstring), standard output and error flushed first."""
    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def _hard_exit() -> None:
    """The main thread has not unwound within the grace time: do what it would have, end."""
    if not _EXITING.acquire(blocking=False):
        return  # the main thread is ending the process itself
    for action in hard_exit_actions():
        with contextlib.suppress(Exception):
            action()
    say_interrupted()
    exit_now(130)


def _start_deadline() -> None:
    timer = threading.Timer(GRACE_S, _hard_exit)
    timer.daemon = True
    timer.name = "quadnav-interrupt-deadline"
    timer.start()


def new_command() -> None:
    """A command starts (``main`` may run several in one process, the tests do): its Ctrl-C
    has not been reported yet."""
    with _LOCK:
        _STATE["said"] = False


@contextlib.contextmanager
def as_process() -> Iterator[None]:
    """For the block that runs a command as the process: Ctrl-C arms the deadline."""
    with ending_at_once(), watch_interrupts(on_interrupt=_start_deadline):
        yield


def end_interrupted() -> None:
    """After the command returned 130: end the process at once (the deadline may be doing so
    already; then wait for it)."""
    _EXITING.acquire()
    say_interrupted()
    exit_now(130)
