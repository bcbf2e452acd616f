"""quadnav: quadcopter flight through GNSS denial.

A 6-DOF quadcopter with cascaded PI-D control, a GPS / accelerometer multimode navigation
selector and an unscented Kalman filter, after *a multimode control algorithm for a quadcopter
under GPS signal denial* (IOP Conf. Ser.: Mater. Sci. Eng. 745 (2020) 012018).

Typical use::

    import quadnav
    sc = quadnav.load_scenario("fig9-multimode", {"gps.denial.duration_s": 10})
    res = quadnav.simulate(sc, seed=3)
    print(res.metrics()["max_deviation_denial_m"])
"""

import functools as _functools

from .control.registry import register_controller
from .logs import read_log
from .playback import replay
from .sim.loop import simulate as _simulate
from .sim.results import Event, SimulationResult
from .sim.scenarios import Scenario, builtin_scenarios, load_scenario
from .validation import ScenarioError, check_seed


@_functools.wraps(_simulate)
def simulate(scenario, seed=None, progress=False):
    # The seed is checked before flying: one beyond 2**63 - 1 flew, and then the result's
    # scenario.toml could not hold it (save() refused). What simulate accepts, save() writes.
    if seed is not None:
        check_seed("seed", seed)
    return _simulate(scenario, seed, progress)


__version__ = "0.1.0"

__all__ = [
    "Event",
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "__version__",
    "builtin_scenarios",
    "load_scenario",
    "read_log",
    "register_controller",
    "replay",
    "simulate",
]
