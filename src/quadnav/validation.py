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


def check_range(name: str, value: float, lo: float, hi: float) -> None:
    _finite(name, value)
    if not lo <= value <= hi:
        raise ScenarioError(name, f"must be between {lo:g} and {hi:g}, got {value!r}")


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
