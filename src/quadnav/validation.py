"""Validation helpers shared by every parameter object.

Errors carry the offending field's name so that the scenario loader can prefix the section
(``gps.rate_hz``) and print one line that says what is allowed.
"""

from __future__ import annotations

import math

import numpy as np


class ScenarioError(ValueError):
    """A scenario, campaign or argument that cannot be used. ``str()`` is one line for users."""

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)

    def prefixed(self, prefix: str) -> ScenarioError:
        """The same error with its field placed under ``prefix`` (``gps`` + ``rate_hz``)."""
        field = f"{prefix}.{self.field}" if self.field else prefix
        return ScenarioError(field, self.message)


def _finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ScenarioError(name, f"must be a finite number, got {value!r}")


def check_positive(name: str, value: float) -> None:
    _finite(name, value)
    if value <= 0:
        raise ScenarioError(name, f"must be > 0, got {value!r}")


def check_nonnegative(name: str, value: float) -> None:
    _finite(name, value)
    if value < 0:
        raise ScenarioError(name, f"must be >= 0, got {value!r}")


def check_range(
    name: str, value: float, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False
) -> None:
    """``lo <= value <= hi`` (``lo < value`` with ``lo_open``, ``value < hi`` with ``hi_open``),
    else a :class:`ScenarioError` whose message states the bounds as checked (see
    :func:`range_words`)."""
    _finite(name, value)
    low_ok = value > lo if lo_open else value >= lo
    high_ok = value < hi if hi_open else value <= hi
    if not (low_ok and high_ok):
        raise ScenarioError(name, f"must be {range_words(lo, hi, lo_open, hi_open)}, got {value!r}")


def exact_number(x: float) -> str:
    """``x`` as short as it still reads back exactly (``0.05``, ``1e+06``, ``-11.999999``), for
    bounds and limits in messages: a bound rounded for the message could name a refused value
    as allowed (``must be below 1, got 1``)."""
    short = f"{x:g}"
    return short if float(short) == x else repr(float(x))


def _nudged(x: float, outward: float) -> float | None:
    """The round number a bound is a tiny offset from, when ``x`` rounded to six significant
    digits lands on it on the side ``outward`` (-1 below a lower bound, +1 above an upper one):
    ``-12 + 1e-6`` is ``-12`` excluded, written so because the checks compare inclusively."""
    short = float(f"{x:g}")
    return short if short != x and (short - x) * outward > 0 else None


def range_words(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> str:
    """The allowed range in words, with every bound exact and its kind said: ``between 0.1 and
    1000`` (both included), ``greater than 0 and at most 1``, and for a bound written as a round
    number nudged inside (``-12 + 1e-6``) ``greater than -12 (at least -11.999999) ...``."""
    lo_round, hi_round = _nudged(lo, -1.0), _nudged(hi, +1.0)
    if not (lo_open or hi_open or lo_round is not None or hi_round is not None):
        return f"between {exact_number(lo)} and {exact_number(hi)}"
    if lo_open:
        low = f"greater than {exact_number(lo)}"
    elif lo_round is not None:
        low = f"greater than {lo_round:g} (at least {exact_number(lo)})"
    else:
        low = f"at least {exact_number(lo)}"
    if hi_open:
        high = f"less than {exact_number(hi)}"
    elif hi_round is not None:
        high = f"less than {hi_round:g} (at most {exact_number(hi)})"
    else:
        high = f"at most {exact_number(hi)}"
    return f"{low} and {high}"


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        allowed = ", ".join(repr(c) for c in choices)
        raise ScenarioError(name, f"must be one of {allowed}, got {value!r}")


def check_int_range(name: str, value: int, lo: int, hi: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool):
        raise ScenarioError(name, f"must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise ScenarioError(name, f"must be an integer from {lo} to {hi}, got {value!r}")


def divisor_of(name: str, rate_hz: float, base_name: str, base_hz: float) -> int:
    """Ticks of the ``base_hz`` clock per sample at ``rate_hz``; the rate must divide the base."""
    ratio = base_hz / rate_hz
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * ratio:
        raise ScenarioError(name, f"{name} = {rate_hz:g} does not divide {base_name} = {base_hz:g}")
    return int(n)


def brief(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to about ``limit`` characters, for error messages: a refused value
    may be a megabyte of text or a list of a million items, and an error is one short line."""
    if isinstance(value, int) and value.bit_length() > 200:
        # repr() of an integer of more than 4,300 digits raises ValueError
        return f"an integer of {digits(value)} digits"
    if isinstance(value, (str, bytes)) and len(value) > limit:
        return f"{value[:limit]!r}... ({len(value)} characters)"
    if isinstance(value, (list, tuple, dict)) and len(value) > 8:
        return f"a {type(value).__name__} of {len(value)} items"
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def digits(value: int) -> int:
    """Decimal digits of ``abs(value)`` without ``str()`` (which refuses more than 4,300)."""
    n = abs(int(value))
    d = max(1, int(n.bit_length() * 0.30102999566398120))  # log10(2): exact or one short
    return d + (n >= 10**d)


#: Largest seed of a run: what a scenario's ``seed``, a TOML integer and a campaign's int64
#: ``seed`` column hold, so that every accepted seed is saved and replayed.
MAX_SEED = 2**63 - 1


def check_seed(name: str, seed: object) -> int:
    """``seed`` as a Python int if it is an integer from 0 to :data:`MAX_SEED` (NumPy integers
    too), else a one-line :class:`ScenarioError` naming ``name``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ScenarioError(name, f"must be an integer from 0 to 2**63 - 1, got {brief(seed)}")
    if not 0 <= int(seed) <= MAX_SEED:
        got = brief(int(seed))
        raise ScenarioError(
            name, f"must be an integer from 0 to 2**63 - 1 (what a scenario saves), got {got}"
        )
    return int(seed)
