"""How much memory a run needs, estimated before anything is allocated.

A run holds its sensor noise for the whole flight (drawn up front, so one seed gives one noise
sequence) and its log at ``log.rate_hz``. Both grow with ``physics.duration_s``; the noise also
with the sensor rates. :func:`check_memory`
refuses a run whose estimate exceeds what the machine has free, with one line naming the
fields to change, instead of letting NumPy try to allocate tens of gigabytes.

Not imported by compiled code, so editing it keeps the compiled-code cache.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

from ..validation import ScenarioError

if TYPE_CHECKING:  # pragma: no cover
    from .scenarios import Scenario

__all__ = ["available_memory_bytes", "check_memory", "run_memory_bytes"]

#: Bytes of one log row (every LogBuffers column), held twice: the buffer and the result's copy.
_LOG_ROW_BYTES = 2 * (8 + 3 * 96 + 32 + 24 + 1 + 2 + 8 + 2 * 32 + 8 + 1 + 24)
#: Working copies the metrics, the CSV writer and the plots make of the log, roughly.
_LOG_WORK_FACTOR = 2.0
#: Satellites a geometry sky holds per epoch at most (several constellations), and the float
#: arrays kept per satellite (azimuth, elevation, range, range rate, multipath, work).
_SKY_SATS, _SKY_ARRAYS = 120, 8


def run_memory_bytes(scenario: Scenario, result_copy: bool = True) -> int:
    """Estimated peak memory [bytes] of flying ``scenario`` once."""
    s = scenario
    rate = s.physics.rate_hz
    ticks = s.physics.duration_s * rate

    def samples(section: str) -> float:
        return ticks / s.ticks(section) + 1

    log_rows = samples("log") + 2
    row = _LOG_ROW_BYTES if result_copy else _LOG_ROW_BYTES / 2
    total = log_rows * row * (1 + _LOG_WORK_FACTOR)
    total += samples("gyro") * 6 * 8 + samples("accelerometer") * 3 * 8
    if s.imu.enabled:
        total += samples("imu") * 6 * 8 * 3  # accel, gyro, stacked
    # (the wind is drawn in the loop, tick by tick: nothing stored)
    gps = samples("gps")
    total += gps * (7 * 8 + 1)
    if s.gps.model == "geometry":
        total += gps * _SKY_SATS * _SKY_ARRAYS * 8
    return int(math.ceil(total)) + 50 * 1024 * 1024  # code, workspaces, interpreter


def available_memory_bytes() -> int | None:
    """Memory the system can give a new allocation now [bytes], or None when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def _size(n: float) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n / 1e3:.0f} kB"


def check_memory(
    scenario: Scenario, copies: int = 1, result_copy: bool = True, field: str = "physics"
) -> int:
    """Refuse (:class:`ScenarioError`) a run that would need more memory than is free.

    ``copies`` runs at once (a campaign's local workers). Returns the estimate [bytes].
    """
    need = run_memory_bytes(scenario, result_copy) * max(int(copies), 1)
    free = available_memory_bytes()
    if free is not None and need > free:
        who = f"{copies} runs at once need" if copies > 1 else "the run needs"
        raise ScenarioError(
            field,
            f"{who} about {_size(need)} of memory and {_size(free)} is free; "
            f"shorten physics.duration_s (now {scenario.physics.duration_s:g} s) or lower "
            f"log.rate_hz (now {scenario.log.rate_hz:g} Hz) or physics.rate_hz "
            f"(now {scenario.physics.rate_hz:g} Hz)",
        )
    return need
