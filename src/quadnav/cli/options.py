"""The options every ``quadnav`` command spells the same way, and how they print.

Conventions (one meaning per spelling, on every command that has the option):

* ``-o/--out DIR``: the folder a command writes.
* ``--seed S``: one seed value (``run``, ``reproduce``). ``--seeds N``: a *count* of seeds,
  ``S .. S+N-1``, with ``--seed-start S`` the first (default: the scenario's ``seed``;
  ``compare``, ``consistency``, whose ``--seed N`` -- before, argparse's abbreviation of
  ``--seeds`` -- still means a count for one release, with a warning).
* ``--set FIELD=VALUE`` (repeatable): change one scenario field, typed and validated as in a
  scenario file.
* ``--no-plots``, ``--no-progress``, ``-q/--quiet``: no figures; no progress lines; neither
  progress nor anything on standard output (warnings and errors still go to standard error).
* Errors are one line ``quadnav: error: ...`` and exit status 2; warnings (an earlier spelling
  that still works for one release) are one line ``quadnav: warning: ...``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = [
    "DeprecatedAlias",
    "SetItem",
    "add_out",
    "add_output_flags",
    "add_set",
    "apply_sets",
    "parse_set",
    "show_progress",
    "warn",
]

PREFIX = "quadnav"


def warn(message: object) -> None:
    """Print ``quadnav: warning: <message>`` as one line on standard error."""
    from .main import one_line

    print(f"{PREFIX}: warning: {one_line(message)}", file=sys.stderr)


def show_progress(args: argparse.Namespace) -> bool:
    """Whether progress lines go to standard error: not with ``--no-progress``, nor with
    ``--quiet`` (which :func:`quadnav.cli.main.main` also applies by sending standard output
    nowhere)."""
    return not (getattr(args, "no_progress", False) or getattr(args, "quiet", False))


class DeprecatedAlias(argparse.Action):
    """An earlier spelling of an option: it does what it did, and a one-line warning says what
    to write now.

    ``add_argument("--old", action=DeprecatedAlias, dest="new", instead="--new N")``.
    """

    def __init__(self, option_strings, dest, instead: str, meaning: str = "", **kwargs):
        self.instead = instead
        self.meaning = meaning
        kwargs.setdefault("help", argparse.SUPPRESS)
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        what = f" ({self.meaning})" if self.meaning else ""
        warn(
            f"{option_string}{what} is deprecated and goes in the next release; "
            f"write {self.instead}"
        )
        setattr(namespace, self.dest, True if self.nargs == 0 else values)


def add_out(p: argparse.ArgumentParser, help: str, required: bool = True) -> None:
    """``-o/--out DIR``."""
    p.add_argument("-o", "--out", required=required, metavar="DIR", help=help)


def add_output_flags(
    p: argparse.ArgumentParser,
    plots: str,
    progress: str = "the per-run progress lines on standard error",
) -> None:
    """``--no-plots``, ``--no-progress`` and ``--quiet``; ``plots`` and ``progress`` say what
    the first two leave out for this command."""
    p.add_argument("--no-plots", action="store_true", help=f"skip {plots}")
    p.add_argument("--no-progress", action="store_true", help=f"skip {progress}")
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="print nothing on standard output and show no progress (warnings and errors are "
        "still printed, on standard error)",
    )


class SetItem(tuple):
    """One ``--set``: the pair ``(field, value)``, and in :attr:`word` the value as typed when
    it was not quoted and TOML read it as something other than a string (``nan``, ``inf``,
    ``true``, ``80``): :func:`apply_sets` gives a string field that word, since a bare word is
    documented to be a string (``faults.covariance.kind=nan``)."""

    word: str | None

    def __new__(cls, field: str, value: Any, word: str | None = None) -> SetItem:
        item = super().__new__(cls, (field, value))
        item.word = word
        return item


def parse_set(text: str) -> SetItem:
    """``FIELD=VALUE`` with VALUE a TOML value: ``80``, ``false``, ``"icm42688p"``,
    ``[1, 2, 3]``, ``{start_s = 80, duration_s = 10}``. A VALUE that is not valid TOML is
    taken as a string, so ``imu.preset=icm42688p`` needs no quotes; for a string field, so is
    an unquoted word TOML reads otherwise (``nan``, ``true``; see :class:`SetItem`).

    A line break is refused: TOML would end the value there and drop the rest unread."""
    import tomllib

    from .main import LINE_BREAKS

    if any(c in LINE_BREAKS for c in text):
        raise argparse.ArgumentTypeError(
            f"must be one line FIELD=VALUE, without line breaks, got {text!r}"
        )
    field, sep, raw = text.partition("=")
    field, raw = field.strip(), raw.strip()
    if not sep or not field or not raw:
        raise argparse.ArgumentTypeError(
            f"must be FIELD=VALUE (e.g. gps.denial.start_s=80), got {text!r}"
        )
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    bare = not isinstance(value, (str, list, dict)) and raw[0] not in "\"'[{"
    return SetItem(field, value, raw if bare else None)


def add_set(p: argparse.ArgumentParser) -> None:
    """``--set FIELD=VALUE`` (repeatable)."""
    p.add_argument(
        "--set",
        type=parse_set,
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change a scenario field, typed and checked as in a scenario file; VALUE is a "
        "TOML value, a bare word is a string (for a string field, any unquoted value is): "
        "--set gps.denial.start_s=80 "
        "--set estimator.enabled=false --set imu.preset=icm42688p (repeatable)",
    )


def apply_sets(scenario, sets: list[tuple[str, Any]]):
    """``scenario`` with each ``--set`` applied (as :meth:`Scenario.with_overrides`).

    A field given twice, an unknown field or a bad value raises a :class:`ScenarioError`
    reading ``--set FIELD: what is allowed``.
    """
    from ..sim.scenarios import MAX_TEXT_CHARS
    from ..validation import ScenarioError

    if not sets:
        return scenario
    overrides: dict[str, Any] = {}
    for item in sets:
        field, value = item
        word = getattr(item, "word", None)
        if word is not None and _is_string_field(field):
            value = word
        if field in overrides:
            raise ScenarioError(f"--set {field}", "is given twice; set each field once")
        overrides[field] = value
    if "description" not in overrides:
        # The description says what was flown: the shipped one ("5 s GPS denial") would be
        # wrong in the report, scenario.toml and the figures once the denial lasts 20 s.
        changes = ", ".join(f"{f}={_shown(v)}" for f, v in overrides.items())
        text = f"{scenario.description} [changed: {changes}]".lstrip()
        most = MAX_TEXT_CHARS["description"]
        overrides["description"] = text if len(text) <= most else text[: most - 5] + " ...]"
    try:
        return scenario.with_overrides(overrides)
    except ScenarioError as err:
        raise ScenarioError(f"--set {err.field}" if err.field else "--set", err.message) from None


def _shown(value: Any) -> str:
    """A ``--set`` value as the user would type it (TOML: ``true``, ``20``, ``[1, 2]``)."""
    import json

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, str)):
        return str(value)
    return json.dumps(value, default=str)


def _is_string_field(path: str) -> bool:
    """Whether the scenario field at dotted ``path`` holds a string (``str`` or ``str | None``);
    False for a table or a path that names no field (the scenario's checks then say so)."""
    import dataclasses
    import typing

    from ..sim.scenarios import RENAMED_FIELDS, Scenario

    tp: Any = Scenario
    for key in RENAMED_FIELDS.get(path, path).split("."):
        if not dataclasses.is_dataclass(tp):
            return False
        hints = typing.get_type_hints(tp)
        if key not in hints:
            return False
        tp = hints[key]
    return tp is str or str in typing.get_args(tp)
