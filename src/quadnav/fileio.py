"""Reading the files users give quadnav and writing the files quadnav gives back.

Every reader turns what can go wrong with a file (missing, a folder, a device, unreadable, not
UTF-8, too big, too deeply nested) into one :class:`~quadnav.validation.ScenarioError` line that
names the file and what to do. Every writer produces text that its reader loads back equal:
TOML strings escape every control character, JSON is strict (NaN and infinity become
``null``).

No compiled code depends on this module (it is imported inside functions), so editing it keeps
the compiled-code cache.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

from .validation import ScenarioError

__all__ = [
    "MAX_INPUT_BYTES",
    "MAX_TOML_BYTES",
    "dumps_json",
    "dumps_toml",
    "parse_toml",
    "read_text",
    "toml_value",
]

#: Largest input file read [bytes] (a CSV dataset; a scenario or campaign file is a few KB).
MAX_INPUT_BYTES = 16 * 1024 * 1024
#: Largest TOML file read (scenario, campaign, column map) [bytes]. Python's TOML parser reads
#: about 1 MB/s, and the largest file quadnav writes, the resolved campaign.toml of a campaign
#: with the most points (campaigns.spec.MAX_POINTS) in [[cases]], stays below this.
MAX_TOML_BYTES = 4 * 1024 * 1024


def read_text(
    path: str | os.PathLike, what: str = "file", error=ScenarioError, max_bytes: int | None = None
) -> str:
    """UTF-8 text of ``path`` (a leading byte-order mark is dropped), or one-line ``error``.

    ``max_bytes``: the largest file read (default :data:`MAX_INPUT_BYTES`; TOML readers pass
    :data:`MAX_TOML_BYTES`)."""
    p = Path(path)
    name = str(p)
    if max_bytes is None:
        max_bytes = MAX_INPUT_BYTES
    try:
        st = p.stat()
    except FileNotFoundError:
        raise error("", f"{what} {name!r} does not exist") from None
    except NotADirectoryError:
        raise error("", f"{what} {name!r} does not exist (a parent is not a folder)") from None
    except PermissionError:
        raise error("", f"{what} {name!r} cannot be read: permission denied") from None
    except OSError as err:
        raise error("", f"{what} {name!r} cannot be read: {err.strerror or err}") from None
    if stat.S_ISDIR(st.st_mode):
        raise error("", f"{what} {name!r} is a folder; give the path of a .toml file")
    if not stat.S_ISREG(st.st_mode):
        # a FIFO would block the read and a device could be endless: refuse before opening
        raise error("", f"{what} {name!r} is not a regular file (a device, pipe or socket)")
    if st.st_size > max_bytes:
        raise error(
            "",
            f"{what} {name!r} is {st.st_size / 1e6:.1f} MB; at most "
            f"{max_bytes / (1024 * 1024):g} MB are read (a {what} is a few KB)",
        )
    try:
        with open(p, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except PermissionError:
        raise error("", f"{what} {name!r} cannot be read: permission denied") from None
    except OSError as err:
        raise error("", f"{what} {name!r} cannot be read: {err.strerror or err}") from None
    return decode_text(data, f"{what} {name!r}", error)


def decode_text(data: bytes, label: str, error=ScenarioError) -> str:
    """``data`` as UTF-8 (a leading byte-order mark dropped) or one-line ``error``."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        hint = ""
        if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
            hint = " (it looks like UTF-16)"
        raise error(
            "",
            f"{label} is not UTF-8 text{hint}: byte 0x{data[err.start]:02x} at offset "
            f"{err.start}; save it as UTF-8",
        ) from None


def parse_toml(text: str, origin: str, error=ScenarioError) -> dict[str, Any]:
    """Parse TOML text, turning every parser failure into one ``error`` line."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error("", f"{origin}: TOML syntax error: {err}") from None
    except RecursionError:
        raise error("", f"{origin}: arrays or tables nested too deeply to read") from None
    except ValueError:  # an integer literal of more than 4,300 digits (Python's int limit)
        raise error(
            "", f"{origin}: holds an integer too long to read (more than 4300 digits)"
        ) from None


# --------------------------------------------------------------------------------------------
# TOML writing (the standard library reads TOML but cannot write it)

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {"\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r", '"': '\\"'}
_ESCAPES["\\"] = "\\\\"


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        code = ord(ch)
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04x}")
        elif 0xD800 <= code <= 0xDFFF:
            raise ValueError(f"cannot write the lone surrogate U+{code:04X} to TOML")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(path: str) -> str:
    """A dotted path written so that it reads back as the same nested keys."""
    return ".".join(p if _BARE_KEY.fullmatch(p) else _toml_string(p) for p in path.split("."))


def toml_value(v: Any) -> str:
    """One TOML value (bool, int, float, str or a list of them)."""
    if hasattr(v, "item") and not isinstance(v, (list, tuple, str)):  # NumPy scalars
        v = v.item()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        items = ", ".join(f"{_toml_key(str(k))} = {toml_value(x)}" for k, x in v.items())
        return "{" + items + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(data: dict[str, Any], _prefix: str = "") -> str:
    """Serialise nested dicts of scalars and lists to TOML text that loads back equal.

    Keys of ``data`` may be dotted paths (``gps.denial.duration_s``); they are written as dotted
    keys, each part quoted when it is not a bare key. ``None`` values are left out.
    """
    lines = []
    tables = []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif v is not None:
            lines.append(f"{_toml_key(str(k))} = {toml_value(v)}")
    out = "\n".join(lines)
    for k, v in tables:
        name = f"{_prefix}.{_toml_key(str(k))}" if _prefix else _toml_key(str(k))
        body = dumps_toml(v, name)
        out += ("\n\n" if out else "") + f"[{name}]\n" + body
    return out.strip() + "\n" if not _prefix else out


# --------------------------------------------------------------------------------------------
# strict JSON


def jsonable(obj: Any) -> Any:
    """``obj`` with NumPy scalars and arrays made plain and non-finite floats made ``None``."""
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # NumPy scalar or array
        obj = obj.tolist()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    return obj


def dumps_json(data: Any, indent: int | None = 2) -> str:
    """Strict JSON text (no ``NaN``/``Infinity`` tokens) with a final newline."""
    return json.dumps(jsonable(data), indent=indent, allow_nan=False) + "\n"
