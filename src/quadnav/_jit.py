"""The one place that says how hot-loop functions are compiled.

``error_model="numpy"``: a division by zero gives inf/NaN (which the loop detects and reports
as an event) instead of raising, and lets LLVM optimise loops that divide. ``cache=True`` keeps
compiled machine code on disk so only the first run on a machine compiles.

Numba checks a cached function against its own source file only: after an edit to a callee in
another file it would load a caller compiled against the old callee. So the cache lives in a
folder named after a hash of every source file compiled code can depend on (the modules that
use Numba and what they import), and any edit to one of them starts a fresh one; editing the
plots, the command line or the campaign engine keeps it. A ``NUMBA_CACHE_DIR`` set by the user
takes precedence.

Where the package's folder cannot be written (a system or shared install, a read-only image)
the cache goes to the user's cache folder (``$XDG_CACHE_HOME/quadnav``, ``~/.cache/quadnav``,
``~/Library/Caches/quadnav`` or ``%LOCALAPPDATA%\\quadnav``) instead of failing or compiling on
every run. ``numba-<hash>`` folders of earlier sources are removed from there once unused for
an hour.
"""

import hashlib
import os
import re
import shutil
import sys
import time
from pathlib import Path

import numba
from numba import njit

_USES_NUMBA = re.compile(r"^(?:from|import) (?:numba|\.+_jit)\b", re.M)
#: A top-level relative import: its dots, its module and the names it imports.
_RELATIVE_IMPORT = re.compile(r"^from (\.+)([\w.]*) import (\([^)]*\)|[^\n]*)", re.M)


def _compiled_sources(root: Path) -> list[Path]:
    """The package files compiled code can depend on: every module that uses Numba, and the
    package modules those import at their top level, transitively (for the constants a
    compiled function freezes in). Plotting, the command line and the campaign engine stay
    out, so editing them keeps the cache."""
    texts = {p: p.read_text("utf-8") for p in root.rglob("*.py")}
    seeds = [p for p, text in texts.items() if _USES_NUMBA.search(text)]
    todo, seen = list(seeds), set(seeds)
    while todo:
        path = todo.pop()
        for dots, module, names in _RELATIVE_IMPORT.findall(texts[path]):
            base = path.parent
            for _ in range(len(dots) - 1):
                base = base.parent
            stem = base.joinpath(*module.split(".")) if module else base
            deps = [stem.with_suffix(".py"), stem / "__init__.py"]
            deps += [stem / f"{n.split()[0]}.py" for n in re.findall(r"\w+(?:\s+as\s+\w+)?", names)]
            for dep in deps:
                if dep in texts and dep not in seen:
                    seen.add(dep)
                    todo.append(dep)
    return sorted(seen)


def _source_key(root: Path) -> str:
    h = hashlib.sha1()
    for path in _compiled_sources(root):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


#: A stale cache folder is removed only once it has been left alone this long [s], so a process
#: that started just before an edit is not pulled from under.
STALE_AFTER_S = 3600.0


def user_cache_dir() -> Path:
    """The platform's per-user cache folder for quadnav."""
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or str(Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = str(Path.home() / "Library" / "Caches")
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "quadnav"


def _usable(folder: Path) -> bool:
    """True if ``folder`` exists (or can be made) and a file can be written in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def remove_stale(base: Path, keep: str, now: float | None = None) -> list[Path]:
    """Remove ``numba-<hash>`` folders in ``base`` other than ``keep`` (earlier versions of the
    sources), each once unused for :data:`STALE_AFTER_S`. Returns what was removed."""
    now = time.time() if now is None else now
    removed = []
    try:
        entries = list(base.iterdir())
    except OSError:
        return removed
    for entry in entries:
        if not _CACHE_NAME.fullmatch(entry.name) or entry.name == keep or entry.is_symlink():
            continue
        try:
            age = now - entry.stat().st_mtime
        except OSError:
            continue
        if entry.is_dir() and age > STALE_AFTER_S:
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def cache_dir(root: Path) -> Path:
    """Where compiled code is cached: beside the package, or in the user's cache folder when
    the package's folder cannot be written (a system or shared install, a read-only image)."""
    name = f"numba-{_source_key(root)}"
    for base in (root / "__pycache__", user_cache_dir()):
        if _usable(base):
            remove_stale(base, keep=name)
            return base / name
    return root / "__pycache__" / name  # nowhere writable: Numba compiles without caching


_CACHE_NAME = re.compile(r"numba-[0-9a-f]{16}")

if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = str(cache_dir(Path(__file__).resolve().parent))


# Symbol names of compiled code that takes a record or a nested array must say which one.
# Numba mangles a record type by a counter of the process that created it (numba/numba#7654,
# open) and a nested array without its shape; loaded from the cache, the loop of one variant
# (a navigation record with 16 fused states: a barometer) then linked a stage compiled for
# another (18: a magnetometer's three) of the same mangled name, whichever this process
# loaded first: the second flight of a process logged and fused the first one's aid states.
# So the name is made from the type's content, the same in every process.
def _record_mangling_args(self) -> tuple:
    digest = hashlib.sha1(self.name.encode()).hexdigest()[:20]
    return type(self).__name__, (f"r{digest}",)


def _nested_array_mangling_args(self) -> tuple:
    base, args = numba.core.types.Array.mangling_args.fget(self)
    return base, [*args, "x".join(str(n) for n in self.shape) or "scalar"]


numba.core.types.Record.mangling_args = property(_record_mangling_args)
numba.core.types.NestedArray.mangling_args = property(_nested_array_mangling_args)

jit = njit(cache=True, error_model="numpy")

#: For the whole-run kernel: releases the GIL so a progress thread (or a thread pool) can run.
#: Python calls it, so it has a CPython wrapper, but no C-callable one (nothing calls it through
#: a C function pointer, and that wrapper is 5 % of the code the loop's own compile makes).
jit_nogil = njit(cache=True, error_model="numpy", nogil=True, no_cfunc_wrapper=True)

#: For small functions called in the innermost loops (the dynamics inside RK4 inside the UKF):
#: inlined into the caller at the IR level, so the call and argument passing disappear
#: (measured: 25 RK4 steps 5.7 -> 1.9 us).
jit_inline = njit(cache=True, error_model="numpy", inline="always")

#: For a stage the loop calls every tick (actuate, integrate, the IMU), or a thin one around
#: separately compiled filter code (the estimate stages): inlined into the loop at the IR
#: level, so the call and its argument passing disappear. Its code is then compiled as part of
#: the loop's own, which on a first run is serial: it starts once both cores are done with the
#: callees (:mod:`quadnav.sim.compiling`). A stage called at a sensor's or the controller's
#: rate is a function of its own (:data:`jit_stage`) instead: it compiles on the helper's core,
#: and every variant of the loop links it instead of compiling it again (measured: the loop's
#: own compile 15-17 s -> 8-10 s, the run 1 % slower).
jit_stage_once = njit(cache=True, error_model="numpy", inline="always")

#: For reductions (sums over sigma points): lets LLVM reassociate the additions so that they
#: vectorise. Only ``reassoc`` and ``contract``: NaN and infinity keep their IEEE meaning, so
#: the loop's checks for them still hold. Results stay bit-for-bit reproducible on a machine.
jit_reduce = njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})

#: For the loop's stages, called only from compiled code: no CPython wrapper is built (it
#: would unbox the run's large tuples field by field, and nothing in Python calls a stage).
jit_stage = njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
