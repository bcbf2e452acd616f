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

from .analysis.saved import load_run, read_timeseries
from .control.registry import register_controller
from .logs import read_log
from .navigation.registry import register_estimator
from .navigation.sources.outside import register_source
from .playback import replay
from .sim.loop import simulate
from .sim.many import simulate_many
from .sim.results import Event, SimulationResult
from .sim.scenarios import Scenario, builtin_scenarios, load_scenario
from .sim.threats import register_threat
from .validation import ScenarioError

__version__ = "0.1.0"

__all__ = [
    "Event",
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "__version__",
    "builtin_scenarios",
    "load_run",
    "load_scenario",
    "read_log",
    "read_timeseries",
    "register_controller",
    "register_estimator",
    "register_source",
    "register_threat",
    "replay",
    "simulate",
    "simulate_many",
]
