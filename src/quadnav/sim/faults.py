"""Fault injection: the ``[faults]`` schedule of a scenario.

Each fault is a table of ``[faults]`` (``[faults.gnss_freeze]``, ``[faults.motor]``, ...) with a
start time ``start_s`` [s] (left out: the fault is off) and, where it lasts, a ``duration_s``
[s] (0: until the end of the run). Every field is an ordinary scenario field, validated on
load and sweepable by a campaign (``faults.motor.start_s``). ``docs/faults.md`` gives each
fault's model.

What reaches the compiled loop is two small arrays of the run inputs, one row per fault kind
(:data:`FAULT_KINDS`): ``window[f] = (start, end)`` in seconds (``+inf`` when off) and
``param[f]`` (up to :data:`N_PARAMS` numbers). A stage checks its fault with two float
comparisons when it runs; the IMU bias step rides with the IMU's noise (:func:`imu_bias_step`,
added where the loop draws the errors) and the wind gust is written into the wind sequence by
:func:`apply_to_wind`. A new fault kind (the GNSS threats of spoofing, jamming, latency) adds a
row and a check where its stage runs, never a kernel variant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..noise import uniform_rows
from ..validation import ScenarioError, check_choice, check_int_range, check_range

# Rows of the fault arrays, in this order (appending is safe; reordering changes nothing saved,
# the arrays are rebuilt for every run).
F_GNSS_FREEZE = 0
F_GNSS_JUMP = 1
F_IMU_SATURATION = 2
F_GYRO_STUCK = 3
F_MOTOR = 4
F_COVARIANCE = 5
F_GNSS_JAMMING = 6
F_GNSS_SPOOFING = 7
F_GNSS_INTERMITTENT = 8
F_GNSS_LATENCY = 9
F_GNSS_2D = 10
F_GNSS_CUSTOM = 11
FAULT_KINDS = (
    "gnss_freeze", "gnss_jump", "imu_saturation", "gyro_stuck", "motor", "covariance",
    "gnss_jamming", "gnss_spoofing", "gnss_intermittent", "gnss_latency", "gnss_2d",
    "gnss_custom",
)  # fmt: skip
N_PARAMS = 4
#: The GNSS threats of issue 9 (``docs/threats.md``), beside ``gnss_freeze`` and ``gnss_jump``.
GNSS_THREATS = (
    "gnss_freeze", "gnss_jump", "gnss_jamming", "gnss_spoofing", "gnss_intermittent",
    "gnss_latency", "gnss_2d", "gnss_custom",
)  # fmt: skip
#: Most GNSS epochs ``faults.gnss_latency`` can hold back (the receiver's output ring buffer).
LATENCY_SLOTS = 64

#: ``faults.covariance.kind``: what is written into the filter's covariance.
COVARIANCE_KINDS = ("negative_diagonal", "nan")
AXES = ("x", "y", "z")

G0 = 9.80665  # m/s^2 per g (the datasheets' g)
DEG = math.pi / 180.0

#: Largest selectable full-scale range of each IMU preset: (accelerometer [g], gyroscope
#: [deg/s]). Flight stacks configure these parts at their largest range, so it is the default
#: clip of ``faults.imu_saturation``; a part set to a smaller range is modelled by giving the
#: range in the fault.
#:
#: * ICM-42688-P: +/-16 g, +/-2000 deg/s -- DS-000347, "Features" (selectable +/-2..16 g and
#:   +/-15.625..2000 deg/s).
#: * MPU-6000: +/-16 g, +/-2000 deg/s -- PS-MPU-6000A-00, sections 6.1 and 6.2 (AFS_SEL and
#:   FS_SEL 0..3).
#: * ADIS16495-1: +/-8 g, +/-125 deg/s -- ADIS16495 data sheet, "Features" (the -1 variant).
FULL_SCALE = {
    "icm42688p": (16.0, 2000.0),
    "mpu6000": (16.0, 2000.0),
    "adis16495": (8.0, 125.0),
}


def _check_start(start_s: float | None) -> None:
    if start_s is not None:
        check_range("start_s", start_s, 0.0, 1.0e6)


def _check_triple(name: str, value: tuple, limit: float) -> None:
    for axis, v in zip(AXES, value, strict=True):
        check_range(f"{name}[{axis}]", v, -limit, limit)


@dataclass(frozen=True)
class GNSSFreeze:
    """The receiver's output freezes: from ``start_s`` for ``duration_s`` it repeats its last
    solution at its usual rate (position, velocity, their covariance, satellite count, HDOP and
    fix flag), each epoch marked new. The satellite count stays what it was, so a count-based
    selector sees nothing wrong. ``duration_s = 0``: until the end of the run."""

    start_s: float | None = None
    duration_s: float = 0.0

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)


@dataclass(frozen=True)
class GNSSJump:
    """A step in the reported position: every fix from ``start_s`` for ``duration_s`` is off
    by ``offset_m`` (world frame, x east, y north, z up [m]); velocity, covariance and satellite
    count are unchanged (a jump-type spoofer or a wrong ambiguity fix). Epochs without a fix
    are not moved. ``duration_s = 0``: until the end of the run."""

    start_s: float | None = None
    duration_s: float = 0.0
    offset_m: tuple[float, float, float] = (50.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        _check_triple("offset_m", self.offset_m, 1.0e5)


@dataclass(frozen=True)
class GNSSJamming:
    """A jammer at ``position_m`` (world frame [m]) radiating ``eirp_dbw`` [dBW] on L1 from
    ``start_s`` for ``duration_s``. At the vehicle its power is ``J = EIRP + G_r - L_fs``
    (``G_r`` = ``antenna_gain_dbi``, the receiving antenna's gain towards the jammer) with the
    free-space loss ``L_fs = 20 log10(4 pi d / lambda_L1)`` (Friis); every satellite's
    carrier-to-noise density drops by ``10 log10(1 + J / (N0 Q R_c))`` [dB] (the effective
    C/N0 of Kaplan and Hegarty, ch. 9: ``Q`` = ``spectral_separation``, ``R_c`` the C/A chip
    rate). A satellite below ``tracking_threshold_dbhz`` is lost; the tracked
    ones' range noise grows as the DLL's thermal jitter at ``correlator_spacing_chips`` does
    (``docs/threats.md``).

    Without jamming each satellite has the nominal C/N0 ``cn0_horizon_dbhz + (cn0_zenith_dbhz
    - cn0_horizon_dbhz) sin(elevation)`` (the geometry model; the simple model spreads its
    satellites evenly over that range). The C/N0 model runs whenever this table has a
    ``start_s``, so the logged C/N0 shows the nominal level outside the window too."""

    start_s: float | None = None
    duration_s: float = 0.0
    position_m: tuple[float, float, float] = (0.0, 0.0, 2.0)
    eirp_dbw: float = -40.0
    antenna_gain_dbi: float = -3.0
    spectral_separation: float = 1.5
    tracking_threshold_dbhz: float = 28.0
    cn0_horizon_dbhz: float = 37.0
    cn0_zenith_dbhz: float = 47.0
    correlator_spacing_chips: float = 0.5

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        _check_triple("position_m", self.position_m, 1.0e6)
        check_range("eirp_dbw", self.eirp_dbw, -200.0, 60.0)
        check_range("antenna_gain_dbi", self.antenna_gain_dbi, -40.0, 20.0)
        check_range("spectral_separation", self.spectral_separation, 0.5, 10.0)
        check_range("tracking_threshold_dbhz", self.tracking_threshold_dbhz, 10.0, 50.0)
        check_range("cn0_horizon_dbhz", self.cn0_horizon_dbhz, 20.0, 60.0)
        check_range("cn0_zenith_dbhz", self.cn0_zenith_dbhz, self.cn0_horizon_dbhz, 60.0)
        check_range("correlator_spacing_chips", self.correlator_spacing_chips, 0.05, 1.0)


@dataclass(frozen=True)
class GNSSSpoofing:
    """A drag-off spoofer: from ``start_s`` for ``duration_s`` the receiver locks onto a
    consistent false solution whose offset from the truth grows at ``rate_mps`` [m/s] along
    ``direction`` (world frame, normalised on use) up to ``max_offset_m`` [m] (0: no limit),
    and stays there. With ``accel_mps2 > 0`` [m/s^2] the drag speed builds up at that
    acceleration until it reaches ``rate_mps`` (offset ``a tau^2 / 2`` at first, ``tau`` the
    time since ``start_s``), so that no step appears in the velocity; 0: at full rate from the
    start. The reported velocity carries the drag (the offset's rate of change along the
    direction: a careful spoofer); satellite count, DOP and covariance are unchanged. For a
    step use ``faults.gnss_jump``. ``duration_s = 0``: until the end."""

    start_s: float | None = None
    duration_s: float = 0.0
    rate_mps: float = 0.5
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    max_offset_m: float = 0.0
    accel_mps2: float = 0.0

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        check_range("rate_mps", self.rate_mps, 0.0, 1000.0)
        check_range("accel_mps2", self.accel_mps2, 0.0, 1000.0)
        _check_triple("direction", self.direction, 1.0e6)
        if math.hypot(*self.direction) == 0.0:
            raise ScenarioError("direction", "must not be the zero vector")
        check_range("max_offset_m", self.max_offset_m, 0.0, 1.0e7)


@dataclass(frozen=True)
class GNSSIntermittent:
    """Intermittent fixes: in the window the receiver has a fix only part of the time, the
    satellite count unchanged (a fix lost to a fade, not to a blocked sky). Deterministic: in
    every ``period_s`` [s] from ``start_s`` the fix is there for the first ``on_fraction`` of
    it; random (``drop_probability > 0``): each remaining epoch also loses its fix with that
    probability, from the run's ``gnss_threats`` stream. An epoch without a fix reports as
    ``gps.denied_output`` says. ``duration_s = 0``: until the end of the run."""

    start_s: float | None = None
    duration_s: float = 0.0
    period_s: float = 2.0
    on_fraction: float = 0.5
    drop_probability: float = 0.0

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        check_range("period_s", self.period_s, 1.0e-3, 1.0e6)
        check_range("on_fraction", self.on_fraction, 0.0, 1.0)
        check_range("drop_probability", self.drop_probability, 0.0, 1.0)


@dataclass(frozen=True)
class GNSSLatency:
    """Added latency: from ``start_s`` for ``duration_s`` each epoch reports the solution
    (position and velocity, truth plus error) of ``latency_s`` [s] before, stamped now;
    satellite count, fix flag and covariance are the current ones. ``latency_s`` must be a
    whole number of GNSS epochs (``gps.rate_hz``), at most :data:`LATENCY_SLOTS` - 1 of them.
    ``duration_s = 0``: until the end of the run."""

    start_s: float | None = None
    duration_s: float = 0.0
    latency_s: float = 0.5

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        check_range("latency_s", self.latency_s, 0.0, 100.0)


@dataclass(frozen=True)
class GNSS2D:
    """A degraded 2-D fix (``fix_type`` 2, as u-blox and MAVLink report it): from ``start_s``
    for ``duration_s`` the receiver solves the horizontal position only, holding the altitude
    of its last 3-D fix, with zero vertical velocity and a vertical standard deviation of
    ``vertical_std_m`` [m] in its reported covariance. The satellite count is unchanged. The
    fused filters, like PX4's EKF2 and ArduPilot's EKF3, fuse only 3-D fixes; the paper's
    selector sees the count only. ``duration_s = 0``: until the end of the run."""

    start_s: float | None = None
    duration_s: float = 0.0
    vertical_std_m: float = 100.0

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        check_range("vertical_std_m", self.vertical_std_m, 0.0, 1.0e6)


@dataclass(frozen=True)
class GNSSCustom:
    """A GNSS threat registered from outside the package (:mod:`quadnav.sim.threats`,
    ``docs/extending.md``): ``threat`` its registered name, acting on the receiver's output at
    every epoch from ``start_s`` for ``duration_s`` (0: until the end of the run), after the
    built-in threats."""

    threat: str = ""
    start_s: float | None = None
    duration_s: float = 0.0

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        if not isinstance(self.threat, str):
            raise ScenarioError(
                "threat", f"must be a registered threat's name, got {self.threat!r}"
            )
        if self.start_s is not None and not self.threat:
            raise ScenarioError("threat", "name the registered threat to fly (start_s is set)")


@dataclass(frozen=True)
class IMUBias:
    """A bias step of the IMU part: from ``start_s`` for ``duration_s`` its accelerometer reads
    ``accel_mps2`` [m/s^2] and its gyroscope ``gyro_dps`` [deg/s] more on each body axis (x
    forward, y left, z up), on top of the part's own noise and drift (a shock, a temperature
    step). ``duration_s = 0``: until the end of the run."""

    start_s: float | None = None
    duration_s: float = 0.0
    accel_mps2: tuple[float, float, float] = (0.5, 0.0, 0.0)
    gyro_dps: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        _check_triple("accel_mps2", self.accel_mps2, 1.0e3)
        _check_triple("gyro_dps", self.gyro_dps, 1.0e4)


@dataclass(frozen=True)
class IMUSaturation:
    """The IMU part clips: from ``start_s`` for ``duration_s`` each axis of its specific force
    is limited to +/-``accel_range_g`` [g] and of its rate to +/-``gyro_range_dps`` [deg/s].
    Left out, a range is the part's datasheet full scale (:data:`FULL_SCALE`), which normal
    flight never reaches; a smaller range models a part configured for a smaller full scale
    (ICM-42688-P down to +/-2 g, +/-15.6 deg/s). ``duration_s = 0``: until the end."""

    start_s: float | None = None
    duration_s: float = 0.0
    accel_range_g: float | None = None
    gyro_range_dps: float | None = None

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        if self.accel_range_g is not None:
            check_range("accel_range_g", self.accel_range_g, 0.01, 1000.0)
        if self.gyro_range_dps is not None:
            check_range("gyro_range_dps", self.gyro_range_dps, 0.01, 1.0e5)


@dataclass(frozen=True)
class GyroStuck:
    """One gyroscope axis sticks at its last reading from ``start_s`` for ``duration_s``: the
    IMU part's rate about body ``axis``, and the paper's attitude sensor's angle and rate on
    that axis (x roll, y pitch, z yaw). ``duration_s = 0``: until the end of the run."""

    start_s: float | None = None
    duration_s: float = 0.0
    axis: str = "x"

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        check_choice("axis", self.axis, AXES)


@dataclass(frozen=True)
class MotorFault:
    """A motor (1..4, the numbering of eq. 16) loses thrust from ``start_s`` for
    ``duration_s``: its rotor makes ``efficiency`` times the thrust and drag torque of a sound
    one at the same speed (a damaged propeller, a weak ESC). ``efficiency = 0`` is the loss of
    the motor: it stops (its speed is zero, and so are its thrust, torque and gyroscopic
    term). The flight computer is not told. ``duration_s = 0``: until the end of the run."""

    start_s: float | None = None
    duration_s: float = 0.0
    motor: int = 1
    efficiency: float = 0.0

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        check_int_range("motor", self.motor, 1, 4)
        check_range("efficiency", self.efficiency, 0.0, 1.0)


@dataclass(frozen=True)
class WindGust:
    """A gust: from ``start_s`` for ``duration_s`` the wind (world frame, x east, y north, z up
    [m/s]) is ``velocity_mps`` more than ``[wind]`` gives. It acts through the airframe's drag
    (``[drag]``, which must not be zero). Above the vehicle's authority
    (:func:`wind_authority_mps`) the vehicle cannot hold its path. ``duration_s = 0``: until
    the end of the run."""

    start_s: float | None = None
    duration_s: float = 0.0
    velocity_mps: tuple[float, float, float] = (15.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_range("duration_s", self.duration_s, 0.0, 1.0e6)
        _check_triple("velocity_mps", self.velocity_mps, 100.0)


@dataclass(frozen=True)
class CovarianceFault:
    """The estimator's covariance is corrupted once, at its first step at or after
    ``start_s``, as ``kind`` says: ``"negative_diagonal"`` negates every diagonal element
    (the matrix is then negative definite), ``"nan"`` writes NaN into its first diagonal
    element. The filter must
    detect it (its Cholesky factorisation fails) and repair the matrix with a
    ``covariance_repaired`` event, or end the run with ``estimator_diverged``; it must never
    raise. Needs an estimator (``estimator.enabled`` or a fused strategy)."""

    start_s: float | None = None
    kind: str = "negative_diagonal"

    def __post_init__(self) -> None:
        _check_start(self.start_s)
        check_choice("kind", self.kind, COVARIANCE_KINDS)


@dataclass(frozen=True)
class FaultParams:
    """The scenario's fault schedule (``docs/faults.md``); every fault is off unless its
    ``start_s`` is given.

    Parameters
    ----------
    gnss_freeze : GNSSFreeze
        The receiver repeats its last solution.
    gnss_jump : GNSSJump
        A step in the reported position [m, world].
    imu_bias : IMUBias
        A bias step of the IMU part [m/s^2, deg/s, body].
    imu_saturation : IMUSaturation
        The IMU part clips at a range [g, deg/s].
    gyro_stuck : GyroStuck
        One gyroscope axis repeats its last reading.
    motor : MotorFault
        A motor at a fraction of its thrust, or lost.
    wind_gust : WindGust
        Extra wind [m/s, world], e.g. above the vehicle's authority.
    covariance : CovarianceFault
        The estimator's covariance corrupted once (negative definite or NaN).
    gnss_jamming, gnss_spoofing, gnss_intermittent, gnss_latency, gnss_2d
        The GNSS threats of ``docs/threats.md``.
    gnss_custom : GNSSCustom
        A GNSS threat of one's own (``docs/extending.md``, "Add a threat").
    """

    gnss_freeze: GNSSFreeze = field(default_factory=GNSSFreeze)
    gnss_jump: GNSSJump = field(default_factory=GNSSJump)
    imu_bias: IMUBias = field(default_factory=IMUBias)
    imu_saturation: IMUSaturation = field(default_factory=IMUSaturation)
    gyro_stuck: GyroStuck = field(default_factory=GyroStuck)
    motor: MotorFault = field(default_factory=MotorFault)
    wind_gust: WindGust = field(default_factory=WindGust)
    covariance: CovarianceFault = field(default_factory=CovarianceFault)
    gnss_jamming: GNSSJamming = field(default_factory=GNSSJamming)
    gnss_spoofing: GNSSSpoofing = field(default_factory=GNSSSpoofing)
    gnss_intermittent: GNSSIntermittent = field(default_factory=GNSSIntermittent)
    gnss_latency: GNSSLatency = field(default_factory=GNSSLatency)
    gnss_2d: GNSS2D = field(default_factory=GNSS2D)
    gnss_custom: GNSSCustom = field(default_factory=GNSSCustom)

    def threats(self) -> tuple[str, ...]:
        """Names of the GNSS threats (:data:`GNSS_THREATS`) that are switched on."""
        return tuple(n for n in self.active() if n in GNSS_THREATS)

    def active(self) -> tuple[str, ...]:
        """Names of the faults that are switched on."""
        names = (f for f in type(self).__dataclass_fields__)
        return tuple(n for n in names if getattr(self, n).start_s is not None)


def fault_window(fault) -> tuple[float, float]:
    """``(start, end)`` [s] of a fault (``(inf, inf)`` when off)."""
    if fault.start_s is None:
        return math.inf, math.inf
    duration = getattr(fault, "duration_s", 0.0)
    end = fault.start_s + duration if duration > 0 else math.inf
    return float(fault.start_s), float(end)


def check_faults(s) -> None:
    """Combinations of a scenario's fields that make a fault impossible (called by
    :class:`~quadnav.sim.scenarios.Scenario`); one-line errors naming the field."""
    f = s.faults
    duration = s.physics.duration_s
    active = f.active()  # once: every scenario of a campaign grid passes here
    for name in active:
        start, _ = fault_window(getattr(f, name))
        if start >= duration:
            raise ScenarioError(
                f"faults.{name}.start_s",
                f"{start:g} s is not before the end of the run (physics.duration_s = {duration:g})",
            )
    if "gnss_custom" in active:
        from .threats import threat_names

        names = threat_names()
        if f.gnss_custom.threat not in names:
            known = ", ".join(repr(n) for n in names) or "none registered"
            raise ScenarioError(
                "faults.gnss_custom.threat",
                f"{f.gnss_custom.threat!r} is not a registered threat ({known}; "
                "quadnav.register_threat or QUADNAV_PLUGINS, docs/extending.md)",
            )
    needs_imu = ("imu_bias", "imu_saturation")
    for name in needs_imu:
        if name in active and not s.imu.enabled:
            raise ScenarioError(
                f"faults.{name}",
                "needs an IMU part: set imu.preset to one of 'icm42688p', 'mpu6000', 'adis16495'",
            )
    if "wind_gust" in active:
        d = s.drag
        if not any(d.linear_N_per_mps) and not any(d.quadratic_N_per_mps2):
            raise ScenarioError(
                "faults.wind_gust",
                "the airframe has no drag ([drag] is zero), so wind exerts no force on it; "
                "set drag.linear_N_per_mps or drag.quadratic_N_per_mps2",
            )
    if "gnss_latency" in active:
        epochs = f.gnss_latency.latency_s * s.gps.rate_hz
        if abs(epochs - round(epochs)) > 1e-6 or round(epochs) >= LATENCY_SLOTS:
            raise ScenarioError(
                "faults.gnss_latency.latency_s",
                f"{f.gnss_latency.latency_s:g} s must be a whole number of GNSS epochs "
                f"(gps.rate_hz = {s.gps.rate_hz:g}), at most {LATENCY_SLOTS - 1}",
            )
    if "covariance" in active and s.own_estimator:
        raise ScenarioError(
            "faults.covariance",
            f"corrupts a built-in filter's covariance; {s.estimator.strategy!r} keeps its own",
        )
    if "covariance" in active and not (s.fused or s.estimator.enabled):
        raise ScenarioError(
            "faults.covariance",
            "needs an estimator: set estimator.enabled = true or a fused estimator.strategy",
        )


def imu_ranges(s) -> tuple[float, float]:
    """The clip of ``faults.imu_saturation``: (specific force [m/s^2], rate [rad/s])."""
    sat = s.faults.imu_saturation
    acc_g, gyro_dps = FULL_SCALE.get(s.imu.preset, (math.inf, math.inf))
    if sat.accel_range_g is not None:
        acc_g = sat.accel_range_g
    if sat.gyro_range_dps is not None:
        gyro_dps = sat.gyro_range_dps
    return acc_g * G0, gyro_dps * DEG


def fault_arrays(s) -> tuple[np.ndarray, np.ndarray]:
    """The loop's view of the schedule: ``window (len(FAULT_KINDS), 2)`` [s] and
    ``param (len(FAULT_KINDS), N_PARAMS)``."""
    f = s.faults
    window = np.full((len(FAULT_KINDS), 2), np.inf)
    param = np.zeros((len(FAULT_KINDS), N_PARAMS))
    for row, name in enumerate(FAULT_KINDS):
        window[row] = fault_window(getattr(f, name))
    param[F_GNSS_JUMP, 0:3] = f.gnss_jump.offset_m
    param[F_IMU_SATURATION, 0:2] = imu_ranges(s)
    param[F_GYRO_STUCK, 0] = AXES.index(f.gyro_stuck.axis)
    param[F_MOTOR, 0] = f.motor.motor - 1
    param[F_MOTOR, 1] = f.motor.efficiency
    param[F_MOTOR, 2] = math.sqrt(f.motor.efficiency)  # speed factor of the same thrust
    param[F_COVARIANCE, 0] = COVARIANCE_KINDS.index(f.covariance.kind)
    return window, param


class FaultConsts(NamedTuple):
    """The fault schedule as the compiled stages read it: scalars only (a tuple of scalars is
    passed by value, where an array argument costs a reference count per call). Each window
    is ``[from, to)`` [s], ``inf`` when the fault is off (:func:`fault_consts`)."""

    freeze_from: float  # faults.gnss_freeze
    freeze_to: float
    jump_from: float  # faults.gnss_jump
    jump_to: float
    jump_x: float  # offset [m, world]
    jump_y: float
    jump_z: float
    sat_from: float  # faults.imu_saturation
    sat_to: float
    sat_accel_mps2: float  # clip of each axis
    sat_rate_radps: float
    stuck_from: float  # faults.gyro_stuck
    stuck_to: float
    stuck_axis: int  # body axis 0, 1, 2
    motor_from: float  # faults.motor
    motor_to: float
    motor: int  # 0-based
    motor_efficiency: float
    motor_speed_factor: float  # sqrt(efficiency): the speed of a sound rotor of that thrust
    cov_from: float  # faults.covariance (once, at the first estimator step from then)
    cov_kind: int  # index in COVARIANCE_KINDS
    jam_on: bool  # faults.gnss_jamming configured: the C/N0 model runs every epoch
    jam_from: float
    jam_to: float
    jam_x: float  # jammer position [m, world]
    jam_y: float
    jam_z: float
    jam_eirp_dbw: float
    jam_gain_dbi: float  # receiver antenna gain towards the jammer
    jam_q: float  # spectral separation coefficient
    cn0_threshold_dbhz: float
    cn0_horizon_dbhz: float
    cn0_zenith_dbhz: float
    dll_spacing_chips: float
    spoof_from: float  # faults.gnss_spoofing
    spoof_to: float
    spoof_rate_mps: float
    spoof_dx: float  # unit direction (world)
    spoof_dy: float
    spoof_dz: float
    spoof_max_m: float  # inf: no limit
    spoof_ramp_s: float  # time to reach the full rate (0: from the start)
    lat_from: float  # faults.gnss_latency
    lat_to: float
    lat_epochs: int  # 0: latency not configured (no ring buffer kept)
    twod_on: bool  # faults.gnss_2d configured: the last 3-D altitude is kept
    twod_from: float
    twod_to: float
    twod_vertical_var_m2: float


def _threat_consts(s) -> tuple:
    """The GNSS threats' part of :class:`FaultConsts` (after ``cov_kind``)."""
    f = s.faults
    jam, sp, lat, two = f.gnss_jamming, f.gnss_spoofing, f.gnss_latency, f.gnss_2d
    d = np.asarray(sp.direction, dtype=float)
    d = d / np.linalg.norm(d)
    return (
        jam.start_s is not None, *fault_window(jam), *map(float, jam.position_m),
        float(jam.eirp_dbw), float(jam.antenna_gain_dbi), float(jam.spectral_separation),
        float(jam.tracking_threshold_dbhz), float(jam.cn0_horizon_dbhz),
        float(jam.cn0_zenith_dbhz), float(jam.correlator_spacing_chips),
        *fault_window(sp), float(sp.rate_mps), *map(float, d),
        float(sp.max_offset_m) if sp.max_offset_m > 0 else math.inf,
        float(sp.rate_mps / sp.accel_mps2) if sp.accel_mps2 > 0 else 0.0,
        *fault_window(lat),
        int(round(lat.latency_s * s.gps.rate_hz)) if lat.start_s is not None else 0,
        two.start_s is not None, *fault_window(two), float(two.vertical_std_m) ** 2,
    )  # fmt: skip


def fault_consts(s) -> FaultConsts:
    """The compiled stages' view of ``s.faults`` (from :func:`fault_arrays`)."""
    w, p = fault_arrays(s)
    return FaultConsts(
        *w[F_GNSS_FREEZE], *w[F_GNSS_JUMP], *p[F_GNSS_JUMP, 0:3],
        *w[F_IMU_SATURATION], *p[F_IMU_SATURATION, 0:2],
        *w[F_GYRO_STUCK], int(p[F_GYRO_STUCK, 0]),
        *w[F_MOTOR], int(p[F_MOTOR, 0]), *p[F_MOTOR, 1:3],
        w[F_COVARIANCE, 0], int(p[F_COVARIANCE, 0]),
        *_threat_consts(s),
    )  # fmt: skip


def gnss_drop_epochs(s, n_epochs: int, period_s: float, key: np.ndarray) -> np.ndarray:
    """``(n_epochs,)`` bool: the epochs whose fix ``faults.gnss_intermittent`` removes. Epoch
    ``e`` is at ``t = e * period_s``; inside the window it is dropped when its phase in the
    duty cycle, ``(t - start_s) mod period_s``, is at or past ``on_fraction * period_s``, or
    with ``drop_probability`` (epoch ``e``'s uniform number of the threats' stream, whose key
    is ``key``, :func:`quadnav.noise.uniform_rows`)."""
    f = s.faults.gnss_intermittent
    drop = np.zeros(n_epochs, dtype=np.bool_)
    if f.start_s is None:
        return drop
    u = uniform_rows(key, n_epochs, 1)[:, 0]
    t = np.arange(n_epochs) * period_s
    start, end = fault_window(f)
    inside = (t >= start) & (t < end)
    # A small tolerance keeps an epoch that falls on a period boundary in its own period.
    phase = np.mod(t - start + 1e-9, f.period_s)
    off = phase >= f.on_fraction * f.period_s
    drop[inside & (off | (u < f.drop_probability))] = True
    return drop


def _rows(start: float, end: float, period: float, n: int) -> slice:
    """Rows ``i`` of a sequence sampled every ``period`` whose time ``i * period`` is in
    ``[start, end)`` (the loop's own ``t = k * dt`` comparison, up to rounding)."""
    t = np.arange(n) * period
    idx = np.flatnonzero((t >= start) & (t < end))
    return slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(0, 0)


def imu_bias_step(s) -> tuple[tuple[float, float], np.ndarray]:
    """``faults.imu_bias``: its window ``(start, end)`` [s] (``(inf, inf)`` off) and the
    offsets (6,) it adds to the IMU's errors (specific force [m/s^2], rate [rad/s]; body) at
    the samples whose time is in the window
    (:func:`quadnav.sensors.imu.imu_error_sample`)."""
    f = s.faults.imu_bias
    step = np.zeros(6)
    if f.start_s is not None:
        step[0:3] = np.asarray(f.accel_mps2, dtype=float)
        step[3:6] = np.asarray(f.gyro_dps, dtype=float) * DEG
    return fault_window(f), step


def gust_rows(s, physics_dt_s: float) -> tuple[slice, np.ndarray] | None:
    """``faults.wind_gust`` as the wind's rows (one per physics tick) it is added to and the
    velocity [m/s, world] it adds; None without a gust."""
    f = s.faults
    if f.wind_gust.start_s is None:
        return None
    n = int(round(s.physics.duration_s / physics_dt_s)) + 1
    rows = _rows(*fault_window(f.wind_gust), physics_dt_s, n)
    return rows, np.asarray(f.wind_gust.velocity_mps, dtype=float)


def apply_to_wind(s, wind: np.ndarray, physics_dt_s: float) -> np.ndarray:
    """``faults.wind_gust`` added to the wind ``(W, 3)`` [m/s]. Returns a new array (the input
    is not changed); a wind of one row (constant) is expanded to one row per physics tick
    when a gust needs it. (A run's loop draws its wind tick by tick,
    :func:`~quadnav.vehicle.wind.blow`, with the same :func:`gust_rows`.)"""
    gust = gust_rows(s, physics_dt_s)
    if gust is not None:
        n = int(round(s.physics.duration_s / physics_dt_s)) + 1
        wind = np.repeat(wind, n, axis=0) if wind.shape[0] == 1 else wind.copy()
        rows, velocity = gust
        wind[rows] += velocity
    return wind


def wind_authority_mps(s) -> float:
    """The steady horizontal wind [m/s] the vehicle can just hold station against: the drag
    on its body x axis (``c1 v + c2 v^2``) equal to the horizontal force of full tilt,
    ``m g tan(control.tilt_limit_deg)`` (the tilt of the airframe's drag axes is neglected).
    ``inf`` without drag."""
    c1 = float(s.drag.linear_N_per_mps[0])
    c2 = float(s.drag.quadratic_N_per_mps2[0])
    force = (
        s.vehicle.mass_kg
        * s.vehicle.gravity_mps2
        * math.tan(math.radians(s.control.tilt_limit_deg))
    )
    if c2 > 0:
        return (-c1 + math.sqrt(c1 * c1 + 4.0 * c2 * force)) / (2.0 * c2)
    return force / c1 if c1 > 0 else math.inf
