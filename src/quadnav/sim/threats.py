"""GNSS threats registered from outside the package, by name (``faults.gnss_custom.threat``),
and the one compiled selector that calls one.

The built-in threats (jamming, spoofing, intermittent fixes, latency, the 2-D fix:
``docs/threats.md``) are part of the receiver's stage. A threat of one's own is a compiled
function of one signature (the *threats' interface*)::

    corrupt(t, epoch, consts, x_true, gnss) -> None

called at every GNSS epoch inside the window of ``[faults.gnss_custom]`` (``start_s``,
``duration_s``; 0: until the end), after the receiver has formed its solution and the built-in
threats have acted on it, with

``t`` [s] the epoch's time and ``epoch`` its index (``t * gps.rate_hz``, from 0: an index
    into what ``start`` drew);
``consts`` the threat's constants record (what its ``start`` returned);
``x_true`` (12,) the vehicle's true state (:mod:`quadnav.frames`: position [m], roll/pitch/yaw
    [rad], velocity [m/s], body rates), for a threat that depends on where the vehicle is;
``gnss`` (:data:`~quadnav.navigation.registry.GNSS_WIDTH`,) the receiver's output of this epoch,
    in the layout the estimators are handed (:mod:`quadnav.navigation.registry`): slot
    ``G_NEW`` 1.0 while the receiver has a fix and 0.0 without one, position [m] and velocity
    [m/s] (world frame, z up), their covariances as the receiver reports them [m^2],
    [m^2/s^2] (row-major 3 x 3), and the satellites used.

What it writes into ``gnss`` is what the receiver reports: 0.0 in ``G_NEW`` loses the fix
(every estimator then ignores the epoch's position, and the receiver reports no fix),
1.0 makes one; position, velocity, the reported covariances (so also the accuracies
``eph``/``epv`` the log and the failsafe read) and the satellite count are taken as written.

A threat is registered with that function and a ``start(scenario, rng)`` that returns its
constants record for a run (a ``NamedTuple`` of floats and NumPy arrays): ``rng`` is a NumPy
generator of the run's own ``threat`` stream, so a threat that needs random numbers draws them
here (one row per epoch, say) and the same seed gives the same flight. Registering compiles
nothing: the loop is compiled for the threat the first time a run flies it, in each process,
without the on-disk cache (its constants are a type of the user's), as for a registered
controller. A plain Python ``corrupt`` is called through ``numba.objmode`` (prototyping).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from numba.core import types
from numba.extending import overload

from .. import plugins

#: The compile key of a run without a registered threat.
NO_THREAT = "none"


class Threat(NamedTuple):
    """A registered threat: its name, compile key (``name@hash of its code``), compiled
    ``corrupt``, its ``start`` and one line saying what it is."""

    name: str
    key: str
    corrupt: object
    start: Callable
    summary: str
    builtin: bool = False


class CustomThreat(NamedTuple):
    """What the loop holds of a run's registered threat: its window [s] (``inf`` when the
    run has none) and its constants record (``()`` without one)."""

    start_s: float
    end_s: float
    consts: tuple


#: Registered threats by name, and by compile key.
THREATS: dict[str, Threat] = {}
_BY_KEY: dict[str, Threat] = {}


def register_threat(name: str, corrupt, start, summary: str = "") -> None:
    """Make a GNSS threat of one's own flyable: ``faults.gnss_custom.threat = name`` (with
    its ``start_s``) then flies it in any scenario, in :func:`quadnav.simulate`, the command
    line, ``compare``, ``consistency`` and campaigns.

    Parameters
    ----------
    name : str
        Lower-case letters, digits, ``-`` and ``_``, at most 32 characters.
    corrupt : numba dispatcher or Python function
        A function of the threats' signature (module docstring). Compiled with
        ``numba.njit`` it runs at the loop's speed; a plain Python function is called through
        ``numba.objmode`` at every epoch of its window.
    start : callable
        ``start(scenario, rng) -> consts`` for each run (module docstring).
    summary : str
        One line shown where the threats are listed.

    Registering the same name again replaces that registration. Another process knows the
    threat only if it registers it too (:mod:`quadnav.plugins`).
    """
    old = THREATS.get(name) if isinstance(name, str) else None
    compiled = plugins.check_registration("threat", name, corrupt, "corrupt", old)
    if not callable(start):
        raise TypeError(f"threat {name!r}: start must be callable, got {type(start).__name__}")
    if old is not None:
        del THREATS[name]
        _BY_KEY.pop(old.key, None)
    key = f"{name}@{plugins.code_hash(corrupt)}"
    fn = corrupt if compiled else plugins.through_objmode(corrupt)
    t = Threat(name, key, fn, start, summary)
    THREATS[name] = t
    _BY_KEY[key] = t


def threat_names() -> tuple[str, ...]:
    """The registered threats' names, plug-ins loaded (:mod:`quadnav.plugins`)."""
    plugins.load()
    return tuple(THREATS)


def get_threat(name: str) -> Threat:
    """The registered threat ``name``, plug-ins loaded."""
    plugins.load()
    return THREATS[name]


def is_builtin_threat_key(key: str) -> bool:
    """True for a run without a registered threat (its loop is cached on disk)."""
    return key == NO_THREAT


def threat_step(key, t, epoch, consts, x_true, gnss):
    """Call the registered threat of compile key ``key`` (a compile-time constant: the
    loop's variant; a run without a threat never calls it, its receiver stage compiles no
    call: :func:`quadnav.sim.stages.custom_threat`)."""
    raise NotImplementedError("threat_step is called from compiled code only")


@overload(threat_step, prefer_literal=True)
def _threat_step(key, t, epoch, consts, x_true, gnss):
    if not isinstance(key, types.StringLiteral):
        raise TypeError("threat_step: key must be a compile-time constant")
    corrupt = _BY_KEY[key.literal_value].corrupt

    def call(key, t, epoch, consts, x_true, gnss):
        corrupt(t, epoch, consts, x_true, gnss)

    return call
