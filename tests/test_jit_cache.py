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
