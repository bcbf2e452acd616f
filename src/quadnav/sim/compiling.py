"""A first run's compile on two cores.

Numba compiles on one core. A first run spends most of its time compiling the loop's callees
(the stages' functions, each compiled and cached on its own), and the loop's own code only at
the end (``benchmarks/bench_compile.py``). So when the loop a run needs is neither compiled in
this process nor cached, and a second core is there, a helper process compiles the callees of
every stage but the estimator (and a fused filter's updates with the measurement sources),
while this process compiles the estimator's (the paper UKF or a fused filter: the larger
half); the loop then compiles here, its callees loaded from the cache.

Each side *types* a function that makes the same calls as the loop (typing a call compiles
and caches the callee with exactly the argument types the loop will pass), with Numba's
pipeline stopped after type inference (:class:`TypingOnly`): the function itself is never
lowered. The code is the same either way (a callee loaded from the cache links the code it was
compiled to), and so are the results, bit for bit.

``QUADNAV_COMPILE_JOBS=1`` compiles in this process only. A helper that fails, or is slow,
costs only time: this process then compiles whatever is missing itself.
"""

from __future__ import annotations

import importlib
import os
import pickle
import subprocess
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

import numba
from numba import njit, types
from numba.core import event
from numba.core.compiler import CompilerBase, DefaultPassBuilder
from numba.core.compiler_machinery import FunctionPass, PassManager, register_pass
from numba.core.typed_passes import NopythonTypeInference

#: The helper is left behind (and this process compiles the rest) after this long [s].
HELPER_TIMEOUT_S = 600.0

#: Compiled functions a run calls after the loop (its metrics and plots), as ``(module, name,
#: argument types)``: the helper compiles them once the stages are done, while this process is
#: still compiling the estimator. Each must be called with exactly these types
#: (``tests/test_compiling.py`` checks it).
AFTER_THE_LOOP = (
    ("quadnav.analysis.metrics", "_distance_to_polyline", (types.float64[:, ::1],) * 2),
)


class Typed(Exception):  # noqa: N818 -- a signal, not an error
    """Raised by the :class:`TypingOnly` pipeline once a function is typed."""


@register_pass(mutates_CFG=False, analysis_only=True)
class _StopAfterTyping(FunctionPass):
    _name = "quadnav_stop_after_typing"

    def __init__(self) -> None:
        FunctionPass.__init__(self)

    def run_pass(self, state) -> bool:
        raise Typed(state.func_id.func_qualname)


class TypingOnly(CompilerBase):
    """Numba's nopython pipeline up to and including type inference, then :class:`Typed`."""

    def define_pipelines(self) -> list:
        full = DefaultPassBuilder.define_nopython_pipeline(self.state)
        pm = PassManager("typing_only")
        for pass_class, description in full.passes:
            pm.add_pass(pass_class, description)
            if pass_class is NopythonTypeInference:
                break
        pm.add_pass(_StopAfterTyping, "stop after typing")
        pm.finalize()
        return [pm]


#: For the functions :func:`type_only` types: the flags the loop's callees inherit from their
#: caller (the error model) are the loop's own (``quadnav._jit.jit_nogil``).
typing_only = njit(
    pipeline_class=TypingOnly, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True
)


def type_only(dispatcher, sig: tuple) -> None:
    """Type ``dispatcher`` (made with :data:`typing_only`) for the argument types ``sig``,
    which compiles and caches everything it calls."""
    try:
        dispatcher.compile(sig)
    except Typed:
        return
    raise RuntimeError(f"{dispatcher.py_func.__qualname__}: the typing-only pipeline ran through")


#: The environment variable that sets :func:`jobs`.
JOBS_VARIABLE = "QUADNAV_COMPILE_JOBS"


def jobs() -> int:
    """Processes a first compile may use: ``QUADNAV_COMPILE_JOBS``, else 2 with two cores
    free to use, in the main thread only (a campaign's worker threads compile one each).
    A value that is not a whole number of at least 1 is a ``ValueError`` naming it."""
    text = os.environ.get(JOBS_VARIABLE, "").strip()
    if text:
        if not (text.isascii() and text.isdigit()) or int(text) < 1:
            raise ValueError(
                f"{JOBS_VARIABLE}={text!r}: give a whole number of processes, 1 or more "
                "(1 compiles in this process only)"
            )
        return int(text)
    if threading.current_thread() is not threading.main_thread():
        return 1
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS, Windows
        cores = os.cpu_count() or 1
    return 2 if cores >= 2 else 1


class _OnCompile(event.Listener):
    """Calls ``action`` once, when ``dispatcher`` starts compiling (a cache miss)."""

    def __init__(self, dispatcher, action) -> None:
        self.dispatcher, self.action, self.done = dispatcher, action, False

    def on_start(self, ev) -> None:
        if not self.done and ev.data["dispatcher"] is self.dispatcher:
            self.done = True
            self.action()

    def on_end(self, ev) -> None:
        pass


@contextmanager
def _on_compile(dispatcher, action):
    listener = _OnCompile(dispatcher, action)
    event.register("numba:compile", listener)
    try:
        yield
    finally:
        event.unregister("numba:compile", listener)


#: ``(kernel, layout)`` pairs made ready in this process (:func:`compile_kernel`).
_READY: set = set()


def compile_kernel(kernel, key: tuple, args: tuple, layout: tuple, helper: bool = True) -> None:
    """Make ``kernel`` ready for ``args``: compiled already, loaded from the cache, or
    compiled, its callees on two cores when :func:`jobs` and ``helper`` allow (module
    docstring; ``helper`` False: this process alone, e.g. for a component registered at run
    time, which a helper process would not know).

    ``layout`` (hashable: the state bundles' record dtypes) stands for the argument types, so
    that a run whose loop is ready costs a set lookup: typing the arguments themselves takes
    about 5 ms, 2-3 % of a campaign run. Where ``layout`` would miss a change of type, the
    loop's own call compiles what it needs, in this process."""
    if (kernel, layout) in _READY:
        return
    sig = tuple(numba.typeof(a) for a in args)
    if sig not in kernel.overloads:
        if jobs() < 2 or not helper:
            kernel.compile(sig)
        else:
            with _on_compile(kernel, lambda: _compile_callees(key, sig)):
                kernel.compile(sig)
    _READY.add((kernel, layout))


def _compile_callees(key: tuple, sig: tuple) -> None:
    from .loop import estimator_typing

    # The helper imports this very package, wherever it was imported from.
    package_parent = str(Path(__file__).resolve().parents[2])
    path = os.pathsep.join(p for p in (package_parent, os.environ.get("PYTHONPATH")) if p)
    code = "import sys, quadnav.sim.compiling as c; sys.exit(c.helper_main())"
    try:
        helper = subprocess.Popen(
            [sys.executable, "-c", code],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=dict(os.environ, PYTHONPATH=path),
        )
    except (OSError, ValueError):  # no interpreter to start: all of it here
        helper = None
    try:
        if helper is not None:
            helper.stdin.write(pickle.dumps((key, sig)))
            helper.stdin.close()
        type_only(estimator_typing(*key), sig)
        if helper is not None:
            helper.wait(timeout=HELPER_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired):
        pass  # this process compiles what the helper did not
    finally:
        if helper is not None and helper.poll() is None:
            helper.kill()
            helper.wait()


def helper_main() -> int:
    """The helper: types the loop with the estimator left out (:func:`loop.type_stages`),
    then compiles what the run calls after the loop (:data:`AFTER_THE_LOOP`)."""
    key, sig = pickle.loads(sys.stdin.buffer.read())
    from .loop import type_stages

    type_stages(key, sig)
    for module, name, arg_types in AFTER_THE_LOOP:
        getattr(importlib.import_module(module), name).compile(arg_types)
    return 0
