"""What every command that writes a folder does with ``--out``: one behaviour for all.

* The path is checked before any work starts: an empty path, the current folder or one that
  holds it, a path under a regular file, a virtual file system (``/proc``, ``/sys``, ``/dev``)
  or a folder that cannot be written is refused with one line.
* Results are written into a fresh staging folder ``.quadnav-<pid>-<random>`` beside the target.
* On success the staging folder *replaces the target whole*, in one atomic exchange where the
  system offers one (Linux ``renameat2``), so the target never holds a mix of two runs and
  nothing of an earlier run (a stale ``flight.png``) survives. On failure or Ctrl-C the staging
  folder is removed and the target is left exactly as it was.
* A target that already exists is replaced only if it is empty or was written by quadnav (it
  holds the marker file ``.quadnav-output.json`` and no file the marker does not list);
  anything else is refused unless ``--force``.
* Staging folders left by a killed quadnav (their process is gone) are removed on the next run.

``quadnav campaign`` is the exception: its folder is resumed in place (see
:mod:`quadnav.campaigns.storage`), and only the path checks apply.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

from .. import __version__

__all__ = ["MARKER", "OutputFolder", "check_out_path"]

#: File that marks a folder as written by quadnav (and so replaceable without ``--force``).
MARKER = ".quadnav-output.json"
_STAGING = re.compile(r"\.quadnav-(\d+)-[A-Za-z0-9_]+")
_VIRTUAL = ("/proc", "/sys", "/dev")


class OutputError(Exception):
    """An unusable output path; one line (the CLI prints it and exits with status 2)."""


def _refuse(option: str, out: str, why: str) -> OutputError:
    return OutputError(f"{option} {out!r}: {why}")


def check_out_path(out: Any, option: str = "--out") -> Path:
    """The absolute target folder for ``out``, or :class:`OutputError` saying why not.

    Checks only the path (it may not exist yet); nothing is created.
    """
    if not isinstance(out, (str, os.PathLike)) or not str(out).strip():
        raise OutputError(f"{option} is empty; give the path of a folder to write")
    text = str(out)
    if "\0" in text:
        raise _refuse(option, text, "holds a NUL character")
    target = Path(os.path.abspath(text))
    if target == Path(target.anchor):
        raise _refuse(option, text, "is the root folder; give a folder of its own")
    cwd = Path(os.getcwd())
    if target == cwd or target in cwd.parents:
        raise _refuse(option, text, "is the current folder or holds it; give a subfolder")
    try:
        return _check_on_disk(target, text, option)
    except OSError as err:  # a name too long for the file system, a loop of links, ...
        raise _refuse(option, text, f"cannot be used ({err.strerror or err})") from None


def _check_on_disk(target: Path, text: str, option: str) -> Path:
    """The checks of :func:`check_out_path` that look at the file system (any may raise
    :class:`OSError`, e.g. ``File name too long``)."""
    real_parent = Path(os.path.realpath(target.parent))
    for v in _VIRTUAL:
        if real_parent == Path(v) or Path(v) in real_parent.parents:
            raise _refuse(
                option, text, f"is under {v}, a virtual file system; choose a real folder"
            )
    # the nearest existing ancestor must be a folder we can write to
    probe = target.parent
    while not probe.exists() and probe != probe.parent:
        if probe.is_symlink():  # dangling link
            raise _refuse(option, text, f"{str(probe)!r} is a broken symbolic link")
        probe = probe.parent
    if not probe.is_dir():
        raise _refuse(option, text, f"{str(probe)!r} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise _refuse(option, text, f"cannot write in {str(probe)!r} (permission denied)")
    if target.is_symlink():
        raise _refuse(option, text, "is a symbolic link; give the folder it points to")
    if target.exists() and not target.is_dir():
        raise _refuse(option, text, "exists and is not a folder")
    return target


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_staging(parent: Path) -> None:
    """Remove ``.quadnav-<pid>-*`` folders in ``parent`` whose process no longer runs."""
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for entry in entries:
        m = _STAGING.fullmatch(entry.name)
        if m and entry.is_dir() and not entry.is_symlink() and not _pid_alive(int(m.group(1))):
            shutil.rmtree(entry, ignore_errors=True)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2``); False where not supported."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _is_replaceable(target: Path) -> bool:
    """Empty, or written by quadnav and holding nothing else: every file in it is one the
    marker lists (a file a user added later is never deleted without ``--force``)."""
    import json

    try:
        if not any(target.iterdir()):
            return True
        listed = json.loads((target / MARKER).read_text(encoding="utf-8"))["files"]
        present = {str(p.relative_to(target)) for p in target.rglob("*") if not p.is_dir()}
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return isinstance(listed, list) and present - {MARKER} <= set(map(str, listed))


class OutputFolder:
    """Context manager for one command's output folder (see the module docstring).

    ``with OutputFolder(args.out, "run", force=args.force) as tmp:`` gives the staging folder
    to write into; leaving the block without an exception puts it in place of ``out``.
    """

    def __init__(self, out: Any, command: str, force: bool = False, option: str = "--out"):
        self.out = out
        self.command = command
        self.force = force
        self.option = option
        self.tmp: Path | None = None
        self._made: list[Path] = []

    def check(self) -> Path:
        """Refuse an unusable target before any work; returns the absolute target."""
        target = check_out_path(self.out, self.option)
        if target.is_dir() and not self.force and not _is_replaceable(target):
            raise _refuse(
                self.option,
                str(self.out),
                "exists and holds files quadnav did not write (no .quadnav-output.json, or "
                "files it does not list); choose a new folder, or pass --force to replace it whole",
            )
        if target.is_dir() and not os.access(target, os.W_OK | os.X_OK):
            raise _refuse(self.option, str(self.out), "cannot be replaced (permission denied)")
        return target

    def __enter__(self) -> Path:
        self.target = self.check()
        parent = self.target.parent
        missing = []
        p = parent
        while not p.exists():
            missing.append(p)
            p = p.parent
        try:
            for d in reversed(missing):
                d.mkdir()
                self._made.append(d)
            remove_stale_staging(parent)
            self.tmp = Path(tempfile.mkdtemp(prefix=f".quadnav-{os.getpid()}-", dir=parent))
        except OSError as err:
            self._undo()
            raise _refuse(
                self.option, str(self.out), f"cannot write there ({err.strerror})"
            ) from None
        return self.tmp

    def _undo(self) -> None:
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
        for d in reversed(self._made):
            with contextlib.suppress(OSError):
                d.rmdir()
        self._made = []

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._undo()
            return
        try:
            self._commit()
        except OSError as err:
            self._undo()
            raise _refuse(
                self.option, str(self.out), f"cannot be written ({err.strerror})"
            ) from None

    def _commit(self) -> None:
        from ..fileio import dumps_json

        assert self.tmp is not None
        files = sorted(str(p.relative_to(self.tmp)) for p in self.tmp.rglob("*") if p.is_file())
        marker = {"written_by": f"quadnav {__version__}", "command": self.command, "files": files}
        (self.tmp / MARKER).write_text(dumps_json(marker), encoding="utf-8")
        os.chmod(self.tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; a folder as mkdir would
        target = self.target
        if not target.exists():
            os.rename(self.tmp, target)
            self.tmp = None
            return
        # replace the old folder whole: swap it with the staging folder, then remove it
        if _exchange(self.tmp, target):
            old = self.tmp
        else:
            old = Path(tempfile.mkdtemp(prefix=f".quadnav-{os.getpid()}-", dir=target.parent))
            os.rmdir(old)
            os.rename(target, old)
            try:
                os.rename(self.tmp, target)
            except OSError:
                os.rename(old, target)
                raise
        self.tmp = None
        shutil.rmtree(old, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
