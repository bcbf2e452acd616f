"""Navigation mode selection and accelerometer-mode dead reckoning (paper section 3).

GPS mode has priority. The selector looks at the satellite count of each GPS epoch: below
``min_satellites`` it switches to accelerometer mode, and back once the count is at least
``min_satellites + hysteresis``. With ``selector = "gps_only"`` there is no fallback (Fig. 8).
"""

from __future__ import annotations

from dataclasses import dataclass

from .._jit import jit
from ..validation import check_choice, check_int_range, check_range

MODE_GPS = 0
MODE_ACCEL = 1
MODE_FAILSAFE = 2
MODE_NAMES = ("gps", "accelerometer", "failsafe")
FAILSAFE_ACTIONS = ("descend", "hold")
#: Values of ``modes.selector`` (formerly ``modes.strategy``, an earlier name still read for one
#: release: :data:`quadnav.sim.scenarios.RENAMED_FIELDS`).
SELECTORS = ("multimode", "gps_only")


@dataclass(frozen=True)
class ModeParams:
    """Mode selector.

    Parameters
    ----------
    selector : str
        ``"multimode"`` (GPS with accelerometer fallback) or ``"gps_only"`` (no fallback).
        Called ``strategy`` before; renamed so that "strategy" names only the estimation
        strategy (``estimator.strategy``).
    min_satellites : int
        GPS mode needs at least this many satellites (the paper: 4).
    hysteresis : int
        Extra satellites needed to return to GPS mode (0: switch back at ``min_satellites``).
    failsafe : str
        Fused strategies only: what the vehicle does once its position is declared invalid
        (dead-reckoning time-out): ``"descend"`` (hold the estimated position and descend, as
        PX4 does without a position estimate) or ``"hold"`` (hold position and altitude).
    failsafe_descent_mps : float
        Descent rate of the ``"descend"`` failsafe [m/s].
    """

    selector: str = "multimode"
    min_satellites: int = 4
    hysteresis: int = 0
    failsafe: str = "descend"
    failsafe_descent_mps: float = 0.5

    def __post_init__(self) -> None:
        check_choice("selector", self.selector, SELECTORS)
        check_int_range("min_satellites", self.min_satellites, 1, 50)
        check_int_range("hysteresis", self.hysteresis, 0, 50)
        check_choice("failsafe", self.failsafe, FAILSAFE_ACTIONS)
        check_range("failsafe_descent_mps", self.failsafe_descent_mps, 0.05, 10.0)

    @property
    def has_fallback(self) -> bool:
        return self.selector == "multimode"


@jit
def select_mode(
    mode: int, satellites: int, min_satellites: int, hysteresis: int, has_fallback: bool
) -> int:
    """Next navigation mode given the satellite count of the newest GPS epoch."""
    if not has_fallback:
        return MODE_GPS
    if mode == MODE_GPS:
        return MODE_ACCEL if satellites < min_satellites else MODE_GPS
    return MODE_GPS if satellites >= min_satellites + hysteresis else MODE_ACCEL


@jit
def dead_reckon(pos, vel, ax: float, ay: float, az: float, dt: float) -> None:
    """Integrate a world-frame acceleration twice over ``dt`` (constant over the step)."""
    pos[0] += vel[0] * dt + 0.5 * ax * dt * dt
    pos[1] += vel[1] * dt + 0.5 * ay * dt * dt
    pos[2] += vel[2] * dt + 0.5 * az * dt * dt
    vel[0] += ax * dt
    vel[1] += ay * dt
    vel[2] += az * dt
