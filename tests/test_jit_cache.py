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
