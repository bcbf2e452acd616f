"""The compiled-code cache key: what invalidates it and what does not."""

import shutil
from pathlib import Path

import quadnav
from quadnav._jit import _compiled_sources, _source_key

PACKAGE = Path(quadnav.__file__).resolve().parent


def _copy(tmp_path: Path) -> Path:
    root = tmp_path / "quadnav"
    shutil.copytree(PACKAGE, root, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def test_key_covers_compiled_modules_and_their_imports():
    names = {str(p.relative_to(PACKAGE)) for p in _compiled_sources(PACKAGE)}
    # modules with compiled functions
    assert {"sim/loop.py", "sim/stages.py", "navigation/fused.py", "vehicle/dynamics.py"} <= names
    # plain modules whose constants compiled code imports
    assert {"frames.py", "validation.py", "sim/scenarios.py"} <= names
    # never compiled, never imported by compiled code
    assert not names & {"analysis/plots.py", "cli/main.py", "campaigns/engine.py"}


def test_editing_a_plot_keeps_the_cache_and_editing_a_callee_does_not(tmp_path):
    root = _copy(tmp_path)
    key = _source_key(root)
    with open(root / "analysis" / "plots.py", "a") as f:
        f.write("\n# an edit\n")
    assert _source_key(root) == key
    with open(root / "frames.py", "a") as f:
        f.write("\n# an edit\n")
    assert _source_key(root) != key


def test_read_only_package_folder_falls_back_to_the_user_cache(tmp_path, monkeypatch):
    from quadnav._jit import cache_dir

    root = _copy(tmp_path)
    (root / "__pycache__").write_text("not a folder")  # unwritable even for root
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr("sys.platform", "linux")
    where = cache_dir(root)
    assert where.parent == tmp_path / "cache" / "quadnav"
    assert where.name == f"numba-{_source_key(root)}"


def test_stale_cache_folders_of_earlier_sources_are_removed(tmp_path):
    import os
    import time

    from quadnav._jit import STALE_AFTER_S, remove_stale

    keep, old, fresh = "numba-" + "a" * 16, "numba-" + "b" * 16, "numba-" + "c" * 16
    for name in (keep, old, fresh, "unrelated"):
        (tmp_path / name).mkdir()
    long_ago = time.time() - 2 * STALE_AFTER_S
    for name in (keep, old, "unrelated"):
        os.utime(tmp_path / name, (long_ago, long_ago))
    removed = remove_stale(tmp_path, keep=keep)
    assert [p.name for p in removed] == [old]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([keep, fresh, "unrelated"])


_MANGLED = """
import numba, numpy as np, quadnav._jit
from numba.core.itanium_mangler import mangle_type_or_value as m
from quadnav.sim.stages import nav_state_dtype
{warm}
recs = [numba.typeof(np.zeros(1, nav_state_dtype(n))).dtype for n in (15, 16, 18)]
nested = [numba.types.NestedArray(numba.float64, (n,)) for n in (16, 18)]
print(" ".join(m(t) for t in recs + nested))
"""


def test_a_record_or_nested_array_mangles_by_its_content_in_every_process():
    """Compiled code taking a record is named by the record's content, not by a counter of
    the process that made the type (numba/numba#7654): two processes that made other types
    first give every navigation record (15, 16 or 18 fused states) and nested array the same
    name, and different records different names. Otherwise a loop loaded from the cache
    links a stage compiled for another variant's record of the same name."""
    import subprocess
    import sys

    warm = "numba.typeof(np.zeros(1, np.dtype([('a', 'f8', 3), ('b', 'i8')])))"
    names = [
        subprocess.run(
            [sys.executable, "-c", _MANGLED.format(warm=w)],
            capture_output=True, text=True, check=True, timeout=120,
        ).stdout.split()
        for w in ("", warm)
    ]  # fmt: skip
    assert names[0] == names[1]
    assert len(set(names[0])) == 5
