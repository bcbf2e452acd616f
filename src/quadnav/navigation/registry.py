"""The estimators the loop can fly, by name (``estimator.strategy``), and the one compiled
selector that calls a registered one.

The built-ins are the paper's switching with its UKF (``paper-switching``) and the two fused
GNSS/INS filters (``fused-ukf``, ``fused-ekf``; :mod:`quadnav.navigation.fused`). A user's
own estimator is a compiled function of one signature (the *estimators' interface*)::

    step(t, dt, imu, gnss, consts, x, P, nav, cov) -> None

called once per ``[fusion] rate_hz`` period from inside the loop, with

``t`` [s] the time at the end of the period and ``dt`` [s] its length;
``imu`` (:data:`IMU_WIDTH`,) the period's mean IMU sample: specific force [m/s^2] (body
    frame, :mod:`quadnav.frames`: at rest it reads ``+g`` along body z), angular rate [rad/s]
    (body frame), and the number of samples averaged (0: none this period, e.g. at ``t = 0``);
``gnss`` (:data:`GNSS_WIDTH`,) the receiver's latest fix: slot :data:`G_NEW` is 1.0 when a new
    3-D fix arrived in the period (0.0 otherwise, the rest then stale), position [m] and
    velocity [m/s] (world frame), their covariances [m^2], [m^2/s^2] as the receiver reports
    them (row-major 3 x 3; the multipath share inflated for its time correlation exactly as
    the built-in filters fuse it), and the satellites used;
``consts`` the estimator's constants record (what its ``start`` returned);
``x`` (n,), ``P`` (m, m) its own state and covariance, any sizes (an error-state filter's
    covariance is smaller than its state), carried between calls;
``nav`` (12,) what it writes for the controller: the state in the common layout of
    :mod:`quadnav.frames` (position, roll/pitch/yaw, velocity, body rates);
``cov`` (12, 12) the covariance of that estimate's error in the same layout, which the loop
    takes the NEES from against the truth and logs; NaN where the estimator makes no claim
    (the NEES is then NaN, never a pass).

A log replay (:func:`quadnav.replay`) calls the same function on a real flight's sensors: a
period in which a fix was valid is split there (a call up to the fix, which it brings, and a
call over the rest, so ``t`` is the fix's valid time and ``dt`` part of a period; ``dt`` = 0
with no samples when a fix falls at a period's start), a log fix without velocity comes with
NaN velocity and covariance, and ``start`` gets the replay's scenario
(:func:`quadnav.playback.engine.replay_scenario`: the log's IMU noise figures in
``scenario.fusion``) and the replay's start.

An estimator is registered with that function and a ``start(scenario, x0)`` that returns
``(consts, x, P)`` for a run: the constants record (a ``NamedTuple`` of floats and NumPy
arrays, e.g. its gains or noise densities taken from ``scenario.imu.spec()``), the initial
state and covariance. ``x0`` (12,) is the vehicle's true initial state in the common layout
(at rest on the start point): the built-in fused filters start from it with a drawn
alignment error, a registered one decides itself.

The loop is compiled per estimator family (its *compile key* is part of
:class:`quadnav.sim.loop.KernelKey`): ``paper`` for the paper's, ``fused`` for both fused
filters (which share their code), a built-in on the interface's name (``eskf``), and a
registered estimator's name with a hash of its code. A registered estimator's loop is one
loop for all of them (``interface``, cached on disk) that pauses at every estimator period,
and a driver compiled for that estimator alone calls its ``step`` there: the first flight
with a new estimator compiles the driver, not the loop. :func:`register_estimator`
(``quadnav.register_estimator``) registers at run time, :mod:`quadnav.plugins` in every
process.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from numba.core import types
from numba.extending import overload

from .. import plugins

#: The mean IMU sample handed to a registered estimator: specific force (0..2), rate (3..5),
#: samples averaged (6).
IMU_WIDTH = 7
I_FORCE, I_RATE, I_SAMPLES = 0, 3, 6
#: The GNSS fix handed to a registered estimator (module docstring), by slot.
G_NEW, G_POS, G_VEL, G_POS_COV, G_VEL_COV, G_SATS = 0, 1, 4, 7, 16, 25
GNSS_WIDTH = 26


#: What a user's estimator reads of ``[fusion]`` (it has its own tuning): its rate, and the
#: correlation time the GNSS covariance it is handed is inflated for.
USER_READS = ("fusion.rate_hz", "fusion.gnss_error_correlation_s")


class Estimator(NamedTuple):
    """A registered estimator: its name, compile key (module docstring), compiled ``step``
    and ``start`` (``None`` for the paper's and the fused filters, which the loop calls in
    their own stages), one line saying what it is, whether it ships with quadnav, and the
    ``[fusion]`` fields it reads (dotted; :mod:`quadnav.sim.inert`)."""

    name: str
    key: str
    step: object
    start: Callable | None
    summary: str
    builtin: bool
    reads: tuple = USER_READS

    @property
    def interfaced(self) -> bool:
        """True if the loop flies it through the estimators' interface (``step``)."""
        return self.start is not None


#: Registered estimators by name, in registration order.
ESTIMATORS: dict[str, Estimator] = {}
#: A registered estimator by compile key (the built-ins' families are not in it).
_BY_KEY: dict[str, Estimator] = {}
#: The compile keys of the built-in families.
PAPER_FAMILY, FUSED_FAMILY = "paper", "fused"
#: The compile key of the one loop every estimator registered from outside the package flies
#: in: it pauses at each estimator period, and a small driver compiled per estimator calls the
#: step (:func:`quadnav.sim.loop.interface_driver`), so the loop itself is cached on disk.
INTERFACE_FAMILY = "interface"

for _name, _family, _summary in (
    ("paper-switching", PAPER_FAMILY, "the paper's GPS/accelerometer switching and UKF"),
    ("fused-ukf", FUSED_FAMILY, "15-state GNSS/INS error-state UKF on the IMU, with aids"),
    ("fused-ekf", FUSED_FAMILY, "15-state GNSS/INS error-state EKF on the IMU, with aids"),
):
    ESTIMATORS[_name] = Estimator(_name, _family, None, None, _summary, True, ("fusion.*",))

#: The built-in estimators flown through the interface: each a module of this package with a
#: ``register()`` (one line here per estimator), imported when the registry is first read.
_INTERFACED_BUILTINS = ("eskf",)
#: Every built-in estimator's name, without importing the interfaced ones.
BUILTIN_NAMES = (*ESTIMATORS, *_INTERFACED_BUILTINS)


def register_builtin_estimator(name: str, step, start, summary: str, reads: tuple) -> None:
    """Register an estimator that ships with quadnav and flies through the estimators'
    interface (:mod:`quadnav.navigation.eskf`). Unlike a user's, its compile key is its name
    (the compiled code's cache folder is already keyed on the package's sources) and its loop
    is cached on disk, its constants being a type of this package."""
    e = Estimator(name, name, step, start, summary, True, tuple(reads))
    ESTIMATORS[name] = e
    _BY_KEY[name] = e


def _load_builtins() -> None:
    """Import the interfaced built-ins (each registers itself) once."""
    if all(name in ESTIMATORS for name in _INTERFACED_BUILTINS):
        return
    import importlib

    for name in _INTERFACED_BUILTINS:
        importlib.import_module(f"{__package__}.{name}").register()


def register_estimator(name: str, step, start, summary: str = "") -> None:
    """Make an estimator of one's own flyable: ``estimator.strategy = name`` then selects it
    in any scenario with an IMU (``imu.preset``), in :func:`quadnav.simulate`, the command
    line, ``compare``, ``consistency`` and campaigns.

    Parameters
    ----------
    name : str
        Lower-case letters, digits, ``-`` and ``_``, at most 32 characters, not a built-in's.
    step : numba dispatcher or Python function
        A function of the estimators' signature (module docstring), called at
        ``fusion.rate_hz`` from inside the compiled loop. Compiled with ``numba.njit`` it runs
        at the loop's speed. A plain Python function (NumPy, FilterPy, anything) is the
        prototyping path: the loop calls it through ``numba.objmode`` once per period, the
        arrays shared (what it writes into ``x``, ``P``, ``nav`` and ``cov`` is what the loop
        reads), at some microseconds a call plus its own time (docs/extending.md).
    start : callable
        ``start(scenario, x0) -> (consts, x, P)`` for each run (module docstring).
    summary : str
        One line shown where the estimators are listed.

    Registering the same name again replaces that registration (a notebook re-running its
    cell); a built-in cannot be replaced. Another process knows the estimator only if it
    registers it too (:mod:`quadnav.plugins`).
    """
    old = ESTIMATORS.get(name) if isinstance(name, str) else None
    compiled = plugins.check_registration("estimator", name, step, "step", old)
    if not callable(start):
        raise TypeError(f"estimator {name!r}: start must be callable, got {type(start).__name__}")
    if old is not None:
        del ESTIMATORS[name]
        _BY_KEY.pop(old.key, None)
    key = f"{name}@{plugins.code_hash(step)}"
    fn = step if compiled else plugins.through_objmode(step)
    e = Estimator(name, key, fn, start, summary, False)
    ESTIMATORS[name] = e
    _BY_KEY[key] = e


def estimator_names() -> tuple[str, ...]:
    """The registered estimators' names, built-ins first, plug-ins loaded
    (:mod:`quadnav.plugins`)."""
    _load_builtins()
    plugins.load()
    return tuple(ESTIMATORS)


def get_estimator(name: str) -> Estimator:
    """The registered estimator ``name``, plug-ins loaded."""
    _load_builtins()
    plugins.load()
    return ESTIMATORS[name]


def is_builtin_estimator_key(key: str) -> bool:
    """True if ``key`` is a built-in estimator's (its loop is cached on disk and can be
    compiled in a helper process)."""
    if key in (PAPER_FAMILY, FUSED_FAMILY, INTERFACE_FAMILY):
        return True
    _load_builtins()
    e = _BY_KEY.get(key)
    return e is not None and e.builtin


def estimator_step(key, t, dt, imu, gnss, consts, x, P, nav, cov):
    """Call the registered estimator of compile key ``key`` (a compile-time constant: the
    loop's variant) with the estimators' interface (module docstring)."""
    raise NotImplementedError("estimator_step is called from compiled code only")


@overload(estimator_step, prefer_literal=True)
def _estimator_step(key, t, dt, imu, gnss, consts, x, P, nav, cov):
    if not isinstance(key, types.StringLiteral):
        raise TypeError("estimator_step: key must be a compile-time constant")
    step_fn = _BY_KEY[key.literal_value].step

    def call(key, t, dt, imu, gnss, consts, x, P, nav, cov):
        step_fn(t, dt, imu, gnss, consts, x, P, nav, cov)

    return call
