"""Real flight logs through quadnav's estimators, open loop (``quadnav replay``).

:func:`replay` (also ``quadnav.replay``) reads or takes a :class:`quadnav.logs.FlightLog`,
runs the chosen strategies on its sensors with GNSS cut inside the denial windows, and returns
a :class:`ReplayResult` (metrics, time series, figures, the HTML review). The modules, in the
order a replay runs them: :mod:`.noise` (the IMU's noise from the log), :mod:`.inputs` (IMU
means on the filter grid, fixes at their valid time), :mod:`.engine` and :mod:`.kernels` (the
estimators), :mod:`.metrics`, :mod:`.sweep` (the drift curve), :mod:`.result`.
"""

from .engine import ReplayOptions, StrategyTrack
from .inputs import GnssNoise
from .result import ReplayResult, replay
from .sweep import SweepResult

__all__ = ["GnssNoise", "ReplayOptions", "ReplayResult", "StrategyTrack", "SweepResult", "replay"]
