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
  anything else is refused unless ``--force``. The rule holds at the moment of the swap, not
  only when the command starts: a file added to the target while the command runs (into any
  of its folders) makes the command refuse at the end, exit status 2, with the target as it
  was and the file in it.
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
from ..interrupts import at_hard_exit

__all__ = ["MARKER", "OutputFolder", "check_out_path", "human_size", "written_summary"]

#: File that marks a folder as written by quadnav (and so replaceable without ``--force``).
MARKER = ".quadnav-output.json"
_STAGING = re.compile(r"\.quadnav-(\d+)-[A-Za-z0-9_]+")
_VIRTUAL = ("/proc", "/sys", "/dev")


def human_size(n: float) -> str:
    """``n`` bytes for a person: ``812 B``, ``4.1 kB``, ``27.3 MB``, ``1.2 GB`` (powers of
    1000, as file managers and ``df -H`` count)."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{int(n)} B"


def written_summary(root: str | Path) -> list[str]:
    """What a command left in ``root``, one line per folder (files at its top, then each
    sub-folder with everything under it) and a total: files counted and their size.

    ``quadnav reproduce`` writes some 80 MB; it says so, and where, instead of leaving the
    user to find out with ``du``. The quadnav marker file (a dot file) is not counted."""
    root = Path(root)
    groups: dict[str, list[int]] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        rel = Path(dirpath).relative_to(root).parts
        key = f"{root}/{rel[0]}/" if rel else f"{root}/"
        tally = groups.setdefault(key, [0, 0])
        for name in filenames:
            if name.startswith("."):
                continue
            try:
                size = (Path(dirpath) / name).stat().st_size
            except OSError:
                continue
            tally[0] += 1
            tally[1] += size
    groups = {k: v for k, v in groups.items() if v[0]}
    if not groups:
        return []
    groups["total"] = [sum(v[0] for v in groups.values()), sum(v[1] for v in groups.values())]
    width = max(len(k) for k in groups)
    return [
        f"  {k:<{width}}  {n:4d} file{'' if n == 1 else 's'}  {human_size(b):>9}"
        for k, (n, b) in groups.items()
    ]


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


def _entries(folder: Path) -> list[str]:
    """Every file and symbolic link under ``folder`` (links not followed), as paths relative
    to it; :class:`OSError` if any part cannot be listed (what cannot be seen is not known to
    be quadnav's)."""

    def fail(err: OSError) -> None:
        raise err

    found = []
    for root, dirs, files in os.walk(folder, onerror=fail):
        links = [d for d in dirs if os.path.islink(os.path.join(root, d))]
        for name in files + links:
            found.append(os.path.relpath(os.path.join(root, name), folder))
    return sorted(found)


def foreign_entries(folder: Path) -> list[str]:
    """What in ``folder`` quadnav did not write: the files and links its marker does not list
    (every one of them when there is no readable marker); ``[]`` for a folder with nothing in
    it but quadnav's files and folders. A file a user adds later is never deleted without
    ``--force``, whenever it was added; directories count as the files in them."""
    import json

    entries = _entries(folder)
    if not entries:  # nothing, or a layout of empty folders a user prepared
        return ["(empty folders)"] if any(folder.iterdir()) else []
    try:
        listed = json.loads((folder / MARKER).read_text(encoding="utf-8"))["files"]
    except (OSError, ValueError, KeyError, TypeError):
        listed = None
    if not isinstance(listed, list):
        return entries
    mine = set(map(str, listed)) | {MARKER}
    return [e for e in entries if e not in mine]


def _is_replaceable(target: Path) -> bool:
    """Empty, or written by quadnav and holding nothing else (:func:`foreign_entries`)."""
    try:
        return not foreign_entries(target)
    except OSError:
        return False


def _named(entries: list[str], most: int = 3) -> str:
    """``a, b, c and 2 more`` (quoted where a name needs it)."""
    shown = ", ".join(e if e.isprintable() and " " not in e else repr(e) for e in entries[:most])
    return shown + (f" and {len(entries) - most} more" if len(entries) > most else "")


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
        self._committing = False
        self._hard_exit = contextlib.ExitStack()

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
        # a process ended at once after Ctrl-C (quadnav.cli.interrupt) removes it all the same
        self._hard_exit.enter_context(at_hard_exit(self._abandon))
        return self.tmp

    def _abandon(self) -> None:
        """What a Ctrl-C leaves: nothing, unless the swap has begun (then it completes or is
        undone by the main thread; its folders are never half removed from another)."""
        if not self._committing:
            self._undo()

    def _undo(self) -> None:
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
        for d in reversed(self._made):
            with contextlib.suppress(OSError):
                d.rmdir()
        self._made = []

    def __exit__(self, exc_type, exc, tb) -> None:
        with self._hard_exit:
            self._finish(exc_type)

    def _finish(self, exc_type) -> None:
        if exc_type is not None:
            self._undo()
            return
        self._committing = True
        try:
            self._commit()
        except OutputError:
            self._undo()
            raise
        except OSError as err:
            self._undo()
            raise _refuse(
                self.option, str(self.out), f"cannot be written ({err.strerror})"
            ) from None

    def _changed(self, entries: list[str]) -> OutputError:
        return _refuse(
            self.option,
            str(self.out),
            f"{_named(entries)} appeared in it while quadnav ran (quadnav did not write "
            f"{'it' if len(entries) == 1 else 'them'}); nothing was replaced: move "
            f"{'it' if len(entries) == 1 else 'them'} out and run again, or pass --force",
        )

    def _made_meanwhile(self, what: str) -> OutputError:
        return _refuse(
            self.option,
            str(self.out),
            f"{what} by something else while quadnav ran; nothing was replaced: choose a "
            "new folder, or run again",
        )

    def _commit(self) -> None:
        """Put the staging folder in place of the target. The rule that nothing quadnav did
        not write is deleted (without ``--force``) is checked again here, at the swap, since a
        user may add a file to the target while the command runs: before the swap, and again
        on the old folder once it has been swapped out (a file added in between); if it holds
        one, the swap is undone and the command refused, the target as it was."""
        from ..fileio import dumps_json

        assert self.tmp is not None
        files = _entries(self.tmp)
        marker = {"written_by": f"quadnav {__version__}", "command": self.command, "files": files}
        (self.tmp / MARKER).write_text(dumps_json(marker), encoding="utf-8")
        os.chmod(self.tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; a folder as mkdir would
        target = self.target
        if not os.path.lexists(target):
            try:
                os.rename(self.tmp, target)  # fails on a target made meanwhile, unless empty
            except OSError as err:
                if err.errno in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
                    raise self._made_meanwhile("was created") from None
                raise
            self.tmp = None
            return
        if target.is_symlink() or not target.is_dir():
            raise self._made_meanwhile("was replaced by a file or a link")
        if not self.force:
            self._refuse_if_foreign(target)
        staging = self.tmp
        old = self._swap(staging, target)  # the old folder is now at ``old``, the new in place
        if not self.force:
            try:
                foreign = foreign_entries(old)
            except OSError:
                foreign = ["(a part that cannot be read)"]
            if foreign:  # added between the check and the swap: put everything back
                self._swap_back(staging, old, target)
                raise self._changed(foreign)
        self.tmp = None
        shutil.rmtree(old, ignore_errors=True)

    def _refuse_if_foreign(self, folder: Path) -> None:
        try:
            foreign = foreign_entries(folder)
        except OSError as err:
            raise _refuse(
                self.option, str(self.out), f"cannot be read to replace it ({err.strerror})"
            ) from None
        if foreign:
            raise self._changed(foreign)

    def _swap(self, staging: Path, target: Path) -> Path:
        """Swap ``staging`` into ``target``'s place; returns where the old target now is."""
        if _exchange(staging, target):
            return staging
        old = Path(tempfile.mkdtemp(prefix=f".quadnav-{os.getpid()}-", dir=target.parent))
        os.rmdir(old)
        os.rename(target, old)
        try:
            os.rename(staging, target)
        except OSError:
            os.rename(old, target)
            raise
        return old

    def _swap_back(self, staging: Path, old: Path, target: Path) -> None:
        """Undo :meth:`_swap`: the old folder in place again, the new one at ``self.tmp`` (for
        :meth:`_undo` to remove)."""
        if old == staging:  # exchanged: exchange again
            _exchange(staging, target)
        else:
            os.rename(target, staging)
            os.rename(old, target)
        self.tmp = staging


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
