"""The controllers the loop can fly, by name (``control.law``), and the one compiled selector
that calls the chosen one.

A controller is a compiled function of one signature (the *controllers' interface*)::

    update(ref, ref_vel, nav, memory, dt, saturated, consts, vp, u_cmd, att_des) -> None

``ref`` (4,) the desired position [m] (world) and yaw [rad]; ``ref_vel`` (3,) the desired
velocity [m/s] (world: the path's slope, an agent's set-point, zero when holding); ``nav`` (12,)
the navigation state it acts on (:mod:`quadnav.frames`: the estimate, never the truth);
``memory`` (6,) its own state, zero at the start of a run; ``dt`` its period [s];
``saturated`` whether the mixer clipped the last command; ``consts`` its constants record;
``vp`` the vehicle's :class:`~quadnav.vehicle.dynamics.VehicleConsts`. It writes U1 [N] and
U2..U4 [N m] into ``u_cmd`` (4,) and the attitude it asked for, roll, pitch, yaw [rad], into
``att_des`` (3,), which the log records.

A controller is registered with that function and a ``consts(control_params)`` that builds its
constants record from the scenario's ``[control]`` table (:class:`Controller`); adding one to
the package is one module and one :func:`_register` line below. From outside the package,
:func:`register_controller` (``quadnav.register_controller``) does the same at run time. To
make it known to every process (a campaign's workers, a first compile's helper) name the module
that registers it in ``QUADNAV_PLUGINS`` (module names or ``.py`` paths, comma-separated; the
worker processes inherit it), or give an installed package an entry point in the group
``quadnav.controllers`` (a function called with no arguments that registers). Both are loaded
the first time a controller is looked up (:func:`controller_names`, :func:`get_controller`).

The loop is compiled per controller (its *compile key* is part of
:class:`quadnav.sim.loop.KernelKey`), so a run pays only for the one it flies. A built-in's key
is its name; a registered one's adds a hash of the code that defines it, so that an edited
controller is compiled again instead of loaded from the cache compiled for the old code.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from numba.core import types
from numba.extending import overload

from .. import plugins
from .geometric import geometric_update
from .pid import ControlParams, pid_update


class Controller(NamedTuple):
    """A registered controller: its name, compiled ``update`` (the controllers' interface,
    module docstring), the function that builds its constants record from ``[control]``, and
    one line saying what it is."""

    name: str
    update: object
    consts: Callable[[ControlParams], tuple]
    summary: str
    key: str  # the compile key (module docstring)
    builtin: bool


#: Registered controllers by name, in registration order.
CONTROLLERS: dict[str, Controller] = {}
#: The same by compile key (what the loop's variant carries).
_BY_KEY: dict[str, Controller] = {}


def _register(name: str, update, consts, summary: str, key: str | None = None) -> None:
    if name in CONTROLLERS:
        raise ValueError(f"controller {name!r} is registered already")
    c = Controller(name, update, consts, summary, key or name, key is None)
    CONTROLLERS[name] = c
    _BY_KEY[c.key] = c


_register(
    "pid",
    pid_update,
    ControlParams.pid_consts,
    "the paper's cascaded PI-D (eqs. 22-31), gains in [control]",
)
_register(
    "geometric",
    geometric_update,
    lambda c: c.geometric.consts(c.tilt_limit_deg, c.min_thrust_g, c.freeze_integral_on_saturation),
    "geometric tracking on SE(3) (Lee, Leok, McClamroch 2010), gains in [control.geometric]",
)


def register_controller(name: str, update, consts, summary: str = "") -> None:
    """Make a controller of one's own flyable: ``control.law = name`` then selects it in any
    scenario, in :func:`quadnav.simulate`, the command line, comparisons and campaigns.

    Parameters
    ----------
    name : str
        Lower-case letters, digits, ``-`` and ``_``, at most 32 characters, not a built-in's.
    update : numba dispatcher or Python function
        A function of the controllers' signature (module docstring), called at
        ``control.rate_hz`` from inside the compiled loop. Compiled with ``numba.njit`` it
        runs at the loop's speed. A plain Python function (NumPy, FilterPy, anything) is the
        prototyping path: the loop calls it through ``numba.objmode`` once per control period,
        with the arrays shared (what it writes into ``u_cmd``, ``att_des`` and ``memory`` is
        what the loop reads), at a cost of some microseconds a call plus the function's own
        time (docs/extending.md gives the measured figure).
    consts : callable or tuple
        ``consts(control_params)`` returning the constants record ``update`` receives (a
        ``NamedTuple`` of floats and NumPy arrays), built from the scenario's
        :class:`~quadnav.control.pid.ControlParams` (its limits and rate); or that record.
    summary : str
        One line shown where the controllers are listed.

    Registering the same name again replaces that registration (a notebook re-running its
    cell); a built-in cannot be replaced. Another process (a campaign's workers) knows the
    controller only if it registers it too: give it an entry point in the group
    ``quadnav.controllers`` (:mod:`quadnav.plugins`).
    """
    old = CONTROLLERS.get(name) if isinstance(name, str) else None
    compiled = plugins.check_registration("controller", name, update, "update", old)
    build = consts if callable(consts) else (lambda _params, record=consts: record)
    if old is not None:
        del CONTROLLERS[name]
        _BY_KEY.pop(old.key, None)
    key = f"{name}@{plugins.code_hash(update)}"
    fn = update if compiled else plugins.through_objmode(update)
    _register(name, fn, build, summary, key=key)


def controller_names() -> tuple[str, ...]:
    """The registered controllers' names, plug-ins loaded (module docstring)."""
    plugins.load()
    return tuple(CONTROLLERS)


def get_controller(name: str) -> Controller:
    """The registered controller ``name``, plug-ins loaded."""
    plugins.load()
    return CONTROLLERS[name]


def compile_key(name: str) -> str:
    """The compile key of the controller ``name`` (module docstring)."""
    return get_controller(name).key


def is_builtin_key(key: str) -> bool:
    """True if ``key`` is a built-in controller's (it can be compiled in a helper process)."""
    c = _BY_KEY.get(key)
    return c is not None and c.builtin


def controller_step(law, ref, ref_vel, nav, memory, dt, saturated, consts, vp, u_cmd, att_des):
    """Call the controller named ``law`` (a compile-time constant: the loop's variant) with
    the controllers' interface (module docstring)."""
    raise NotImplementedError("controller_step is called from compiled code only")


@overload(controller_step, prefer_literal=True)
def _controller_step(law, ref, ref_vel, nav, memory, dt, saturated, consts, vp, u_cmd, att_des):
    if not isinstance(law, types.StringLiteral):
        raise TypeError("controller_step: law must be a compile-time constant")
    update = _BY_KEY[law.literal_value].update

    def step(law, ref, ref_vel, nav, memory, dt, saturated, consts, vp, u_cmd, att_des):
        update(ref, ref_vel, nav, memory, dt, saturated, consts, vp, u_cmd, att_des)

    return step
