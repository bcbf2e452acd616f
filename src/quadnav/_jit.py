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
"""

import hashlib
import os
import re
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


if not os.environ.get("NUMBA_CACHE_DIR"):
    _root = Path(__file__).resolve().parent
    numba.config.CACHE_DIR = str(_root / "__pycache__" / f"numba-{_source_key(_root)}")

jit = njit(cache=True, error_model="numpy")

#: For the whole-run kernel: releases the GIL so a progress thread (or a thread pool) can run.
jit_nogil = njit(cache=True, error_model="numpy", nogil=True)

#: For small functions called in the innermost loops (the dynamics inside RK4 inside the UKF):
#: inlined into the caller at the IR level, so the call and argument passing disappear
#: (measured: 25 RK4 steps 5.7 -> 1.9 us).
jit_inline = njit(cache=True, error_model="numpy", inline="always")

#: For reductions (sums over sigma points): lets LLVM reassociate the additions so that they
#: vectorise. Only ``reassoc`` and ``contract``: NaN and infinity keep their IEEE meaning, so
#: the loop's checks for them still hold. Results stay bit-for-bit reproducible on a machine.
jit_reduce = njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})
