"""Reference paths: take off, fly waypoints in the x-y plane at a constant speed, come back.

The reference is piecewise linear in time (position knots at known times), which the compiled
loop evaluates with a forward-moving index. A slow reference (about 0.5 m/s) is what the paper's
gains follow within 1 m: the derivative acts on the measured velocity, so a reference moving at
``v`` is followed with a lag of about ``Kd v / Kp = 1.4 v`` metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._jit import jit
from ..validation import ScenarioError, check_nonnegative, check_range


@dataclass(frozen=True)
class TrajectoryParams:
    """Delivery path.

    Parameters
    ----------
    start_xy_m : tuple
        Take-off point (x, y) [m]; the vehicle starts on the ground there.
    cruise_altitude_m : float
        Altitude of the x-y path [m].
    climb_rate_mps : float
        Vertical speed of the take-off ramp [m/s].
    hover_s : float
        Hover at cruise altitude before the path starts [s].
    speed_mps : float
        Ground speed of the reference along the path [m/s].
    waypoints_m : tuple of (x, y)
        Points visited in order after take-off [m]; the last is the destination.
    return_to_start : bool
        Fly back through the waypoints in reverse order to the take-off point.
    yaw_deg : float
        Constant desired heading [deg].
    """

    start_xy_m: tuple[float, float] = (0.0, 0.0)
    cruise_altitude_m: float = 10.0
    climb_rate_mps: float = 1.0
    hover_s: float = 10.0
    speed_mps: float = 0.4
    waypoints_m: tuple[tuple[float, float], ...] = ((20.0, 0.0), (20.0, 20.0))
    return_to_start: bool = True
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        if len(self.start_xy_m) != 2:
            raise ScenarioError("start_xy_m", "must be [x, y] in metres")
        check_range("cruise_altitude_m", self.cruise_altitude_m, 0.5, 10000.0)
        check_range("climb_rate_mps", self.climb_rate_mps, 0.05, 20.0)
        check_nonnegative("hover_s", self.hover_s)
        check_range("speed_mps", self.speed_mps, 0.01, 50.0)
        if len(self.waypoints_m) < 1:
            raise ScenarioError("waypoints_m", "needs at least one [x, y] waypoint")
        for i, wp in enumerate(self.waypoints_m):
            if len(wp) != 2 or not all(math.isfinite(v) for v in wp):
                raise ScenarioError(f"waypoints_m[{i}]", f"must be [x, y] in metres, got {wp!r}")
        check_range("yaw_deg", self.yaw_deg, -180.0, 180.0)

    @property
    def takeoff_end_s(self) -> float:
        """Time at which the x-y path begins [s]."""
        return self.cruise_altitude_m / self.climb_rate_mps + self.hover_s

    def knots(self) -> tuple[np.ndarray, np.ndarray]:
        """Knot times (K,) [s] and positions (K, 3) [m] of the piecewise-linear reference."""
        x0, y0 = self.start_xy_m
        h = self.cruise_altitude_m
        t_climb = h / self.climb_rate_mps
        times = [0.0, t_climb, t_climb + self.hover_s]
        pts = [(x0, y0, 0.0), (x0, y0, h), (x0, y0, h)]
        route = list(self.waypoints_m)
        if self.return_to_start:
            route = route + route[-2::-1] + [(x0, y0)]
        t = times[-1]
        for wx, wy in route:
            px, py, _ = pts[-1]
            seg = math.hypot(wx - px, wy - py)
            if seg == 0.0:
                continue
            t += seg / self.speed_mps
            times.append(t)
            pts.append((wx, wy, h))
        return np.asarray(times, dtype=np.float64), np.asarray(pts, dtype=np.float64)

    @property
    def path_end_s(self) -> float:
        return float(self.knots()[0][-1])


@jit
def reference_at(
    t: float, knot_t: np.ndarray, knot_p: np.ndarray, hint: int, out: np.ndarray
) -> int:
    """Reference position at time ``t`` into ``out`` (3,); returns the segment index as next hint.

    Before the first knot and after the last the reference holds the end points.
    """
    K = knot_t.shape[0]
    i = hint
    while i < K - 1 and knot_t[i + 1] <= t:
        i += 1
    if i >= K - 1:
        for j in range(3):  # a loop, not out[:] = ...: no broadcasting check to compile
            out[j] = knot_p[K - 1, j]
        return K - 1
    t0 = knot_t[i]
    t1 = knot_t[i + 1]
    s = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
    if s < 0.0:
        s = 0.0
    for j in range(3):
        out[j] = knot_p[i, j] + s * (knot_p[i + 1, j] - knot_p[i, j])
    return i


@jit
def reference_velocity(knot_t: np.ndarray, knot_p: np.ndarray, hint: int, out: np.ndarray) -> None:
    """The reference's velocity [m/s] on segment ``hint`` (the index :func:`reference_at`
    returned) into ``out`` (3,): the segment's slope, zero after the last knot and on a
    segment of no duration (the path holds there)."""
    K = knot_t.shape[0]
    if hint >= K - 1 or knot_t[hint + 1] <= knot_t[hint]:
        for j in range(3):
            out[j] = 0.0
        return
    inv = 1.0 / (knot_t[hint + 1] - knot_t[hint])
    for j in range(3):
        out[j] = (knot_p[hint + 1, j] - knot_p[hint, j]) * inv
