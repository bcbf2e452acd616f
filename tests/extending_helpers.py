"""What the tests of docs/extending.md's worked examples share: the page's code blocks, and
a worked example's module run as a plug-in of the command line."""

import os
import re
import subprocess
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def python_blocks(section: str) -> list[str]:
    """The ``python`` code blocks of the ``## section`` of docs/extending.md, in order."""
    text = DOC.read_text(encoding="utf-8")
    body = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", body, flags=re.S)


def check_plugin_validates(tmp_path: Path, code: str, settings: list[str], name: str) -> None:
    """``code`` saved as a ``QUADNAV_PLUGINS`` file makes ``quadnav validate`` with
    ``settings`` (``--set`` values) pass; without the plug-in the registered ``name`` is one
    line on standard error and exit status 2."""
    plugin = tmp_path / "my_plugin.py"
    plugin.write_text(code, encoding="utf-8")
    args = [sys.executable, "-m", "quadnav", "validate", *settings]
    env = dict(os.environ, QUADNAV_PLUGINS=str(plugin))
    ok = subprocess.run(args, capture_output=True, text=True, env=env, timeout=180)
    assert ok.returncode == 0, ok.stderr
    env.pop("QUADNAV_PLUGINS")
    bad = subprocess.run(args, capture_output=True, text=True, env=env, timeout=180)
    assert bad.returncode == 2
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and "not a registered" in lines[0]
