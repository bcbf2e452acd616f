"""Components registered from outside the package, in every process.

:func:`quadnav.register_controller`, :func:`quadnav.register_estimator` and
:func:`quadnav.register_threat` make a component known to the process that calls them.
Another process (a campaign's workers, a first compile's helper, a command started from a
shell) knows it only if it registers it too, which two mechanisms arrange:

* ``QUADNAV_PLUGINS``: module names or ``.py`` paths, comma-separated, imported the first time
  a component is looked up (each registers what it defines). The worker processes inherit the
  variable. One that cannot be imported is a :class:`~quadnav.validation.ScenarioError`
  naming it (the command line's one line, exit status 2).
* an entry point of an installed package in the group ``quadnav.controllers``,
  ``quadnav.estimators`` or ``quadnav.threats`` (:data:`ENTRY_POINT_GROUPS`): a function
  called with no arguments that registers. One that fails is a warning: an installed
  package's broken plug-in must not stop quadnav.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import re
import sys
import warnings
from importlib import metadata

from .validation import ScenarioError

#: The environment variable naming modules (or ``.py`` files) that register components.
PLUGINS_VARIABLE = "QUADNAV_PLUGINS"
#: The entry-point groups whose members register components in every process.
ENTRY_POINT_GROUPS = ("quadnav.controllers", "quadnav.estimators", "quadnav.threats")
_loaded = False
#: A registered component's name: lower-case letters, digits, ``-`` and ``_``, at most 32.
NAME = re.compile(r"[a-z][a-z0-9_-]{0,31}")


def check_registration(what: str, name, fn, role: str, old) -> bool:
    """The checks every registration makes (``quadnav.register_controller``,
    ``quadnav.register_estimator``): the name's spelling, that a built-in (``old``, the
    registration the name has now, or None) is not replaced, and that ``fn`` (its ``role``,
    e.g. ``"update"``) is a function. Returns whether ``fn`` is compiled (a Numba
    dispatcher)."""
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise ValueError(
            f"{what} name {name!r}: use 1-32 lower-case letters, digits, '-' or '_', "
            "starting with a letter"
        )
    if old is not None and old.builtin:
        raise ValueError(f"{what} {name!r} is built in and cannot be replaced")
    compiled = hasattr(fn, "py_func") and hasattr(fn, "compile")
    if not compiled and not inspect.isfunction(fn):
        raise TypeError(
            f"{what} {name!r}: {role} must be a function (numba.njit for speed), "
            f"got {type(fn).__name__}"
        )
    return compiled


def through_objmode(fn):
    """A compiled function that calls the Python function ``fn`` in object mode (with the
    GIL) with whatever it is called with, its arguments boxed: arrays as NumPy views of the
    caller's own memory, records as their ``NamedTuple``. The prototyping path of every
    registered component (a controller's ``update``, an estimator's ``step``, a threat's
    ``corrupt``): what ``fn`` writes into the arrays is what the loop reads."""
    import numba

    @numba.njit(cache=False)
    def call(*args):
        with numba.objmode():
            fn(*args)

    return call


def _import(spec: str) -> None:
    if spec.endswith(".py"):
        name = "quadnav_plugin_" + hashlib.sha1(spec.encode()).hexdigest()[:8]
        if name in sys.modules:
            return
        loc = importlib.util.spec_from_file_location(name, spec)
        if loc is None or loc.loader is None:
            raise ImportError(f"no such file: {spec}")
        module = importlib.util.module_from_spec(loc)
        sys.modules[name] = module
        try:
            loc.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
    else:
        importlib.import_module(spec)


def load() -> None:
    """Import the modules of ``QUADNAV_PLUGINS``, then call every entry point of
    :data:`ENTRY_POINT_GROUPS` (module docstring). Once per process; a registry calls it
    before it answers which components there are."""
    global _loaded  # noqa: PLW0603
    if _loaded:
        return
    _loaded = True
    for spec in (s.strip() for s in os.environ.get(PLUGINS_VARIABLE, "").split(",")):
        if not spec:
            continue
        try:
            _import(spec)
        except Exception as exc:  # noqa: BLE001 -- any failure of the user's module
            raise ScenarioError(
                PLUGINS_VARIABLE, f"cannot import {spec!r}: {type(exc).__name__}: {exc}"
            ) from None
    for group in ENTRY_POINT_GROUPS:
        for ep in metadata.entry_points(group=group):
            try:
                ep.load()()
            except Exception as exc:  # noqa: BLE001 -- a plug-in's failure is its own
                warnings.warn(
                    f"{group} entry point {ep.name!r} ({ep.value}) failed: {exc}", stacklevel=2
                )


def code_hash(fn) -> str:
    """A hash of the code behind ``fn`` (compiled or not): its source file when it has one
    (the helpers it calls from that file included), else its bytecode. A registered
    component's compile key carries it, so that edited code is compiled again instead of
    loaded from a cache compiled for the old code."""
    import marshal

    py = getattr(fn, "py_func", fn)
    h = hashlib.sha1(marshal.dumps(py.__code__))
    try:
        path = inspect.getsourcefile(py)
        if path:
            with open(path, "rb") as f:
                h.update(f.read())
    except (OSError, TypeError):
        pass
    return h.hexdigest()[:12]
