"""Flight logs in and out: real autopilot logs and datasets read into one :class:`FlightLog`.

Readers (each a module with ``sniff(path, head) -> bool`` and ``read(path, ...) -> FlightLog``):

* :mod:`.ardupilot` -- ArduPilot DataFlash ``.bin`` (pymavlink's DataFlash reader);
* :mod:`.ulog` -- PX4 ULog ``.ulg`` (pyulog), and the ULog writer of simulated flights;
* :mod:`.csvlog` -- CSV datasets through a column map (the ANSFL quadrotor layout built in).

:func:`read_log` picks the reader from the file's content (or ``format=``) and returns the log
in quadnav's frames, units and one clock (:mod:`.flightlog`).
"""

from __future__ import annotations

import os
from pathlib import Path

from .flightlog import (
    Barometer,
    FlightLog,
    GnssFixes,
    ImuSamples,
    LogError,
    Magnetometer,
    NavTrack,
)

#: The formats :func:`read_log` knows, by the name ``--format`` takes.
FORMATS = ("ardupilot", "ulog", "csv", "ansfl")

__all__ = [
    "FORMATS",
    "Barometer",
    "FlightLog",
    "GnssFixes",
    "ImuSamples",
    "LogError",
    "Magnetometer",
    "NavTrack",
    "check_log",
    "read_log",
]


def _check_file(path: str | os.PathLike, what: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise LogError(f"{what} {str(p)!r} does not exist")
    if p.is_dir():
        raise LogError(f"{what} {str(p)!r} is a folder; give a log file (.bin, .ulg or .csv)")
    if not p.is_file():
        raise LogError(f"{what} {str(p)!r} is not a regular file")
    if p.stat().st_size == 0:
        raise LogError(f"{what} {str(p)!r} is empty")
    return p


def detect_format(path: str | os.PathLike) -> str:
    """The :data:`FORMATS` name of a log file, from its first bytes (not its name)."""
    from . import ardupilot, csvlog, ulog

    p = _check_file(path, "log")
    with open(p, "rb") as fh:
        head = fh.read(4096)
    for name, mod in (("ulog", ulog), ("ardupilot", ardupilot)):
        if mod.sniff(p, head):
            return name
    layout = csvlog.sniff_layout(p, head)
    if layout is not None:
        return layout
    raise LogError(
        f"log {str(p)!r} is not a format quadnav reads (ArduPilot DataFlash .bin, PX4 ULog "
        ".ulg, or a CSV dataset with a column map); name it with format="
    )


def check_log(
    path: str | os.PathLike,
    truth: str | os.PathLike | None = None,
    format: str | None = None,
    column_map=None,
) -> tuple[Path, str]:
    """What :func:`read_log` checks before it reads: ``format`` is one of :data:`FORMATS`,
    the log and the reference track are non-empty regular files, and the log's format (named,
    or detected from its first bytes). Returns the log's path and format; a
    :class:`LogError` otherwise. Cheap: a command calls it before it says it is reading."""
    if format is not None and format not in FORMATS:
        raise LogError(f"format must be one of {', '.join(FORMATS)}; got {format!r}")
    p = _check_file(path, "log")
    if truth is not None:
        _check_file(truth, "reference track")
    if column_map is not None and format is None:
        format = "csv"
    return p, format or detect_format(p)


def read_log(
    path: str | os.PathLike,
    truth: str | os.PathLike | None = None,
    format: str | None = None,
    column_map=None,
) -> FlightLog:
    """Read a flight log into a :class:`FlightLog`.

    Parameters
    ----------
    path : path
        The log: an ArduPilot DataFlash ``.bin``, a PX4 ULog ``.ulg``, or a CSV dataset's IMU
        file.
    truth : path, optional
        A separate reference-track file (a dataset's RTK ground truth, e.g. ANSFL's ``*-GT.csv``).
    format : str, optional
        One of :data:`FORMATS`; by default detected from the file's content.
    column_map : path or dict, optional
        A CSV column map (``docs/real-flights.md``); implies ``format="csv"``.

    Raises
    ------
    LogError
        A missing, empty, truncated, corrupt or foreign file, or a log with no IMU or no time
        base: one line naming the file and the problem.
    """
    from . import ardupilot, csvlog, ulog

    p, fmt = check_log(path, truth, format, column_map)
    if fmt == "ardupilot":
        log = ardupilot.read(p)
    elif fmt == "ulog":
        log = ulog.read(p)
    else:
        return csvlog.read(p, truth=truth, layout=fmt, column_map=column_map)
    if truth is not None:
        log = csvlog.attach_reference(log, truth)
    return log
