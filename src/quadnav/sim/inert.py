"""Settings that do nothing: scenario fields with no effect in the configuration flown.

A scenario may set a field that the run never reads: an IMU part while the paper's oracle
accelerometer flies accelerometer mode, turbulence scales with ``wind.turbulence = "none"``,
the fused filters' tuning under the paper's strategy. Such a run is valid and flies exactly as
without the field, which is easy to miss. :data:`RULES` says, once, which fields each switch
makes unused; :func:`inert_settings` applies it to a scenario and ``quadnav run`` and
``quadnav validate`` print one warning line per rule that applies (``docs/sensors-and-world.md``,
*Settings that have no effect*).

Only fields **set** are reported, i.e. whose value differs from the default: a scenario loads
to a :class:`~quadnav.sim.scenarios.Scenario` that no longer says which fields its file named,
and a resolved ``scenario.toml`` (what ``quadnav run`` writes) names every field, so the
default is the only test that means "the user changed this". A field equal to its default
changes nothing by definition.

Each rule was read off the loop (:mod:`quadnav.sim.loop`, :mod:`quadnav.sim.stages`) and the
parameter objects' ``consts()``; ``tests/test_inert.py`` flies a sample of them both ways and
checks the flights are bit for bit the same. A rule names a field only where it is unused for
every seed; where a field is used some of the time (a no-fix output, a fallback), it is not
named.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from ..navigation.eskf import NAME as ESKF
from ..navigation.eskf import READS as ESKF_READS
from ..navigation.registry import USER_READS
from .faults import FAULT_KINDS
from .scenarios import Scenario
from .tuning import accelerometer_mode_source, attitude_source

__all__ = ["RULES", "InertRule", "InertSetting", "given_fields", "inert_settings", "inert_warnings"]


@dataclass(frozen=True)
class InertRule:
    """Fields that a scenario's switches leave unused.

    ``fields`` are dotted paths; ``"section.*"`` stands for every field under ``section``
    (nested tables included) except those in ``keep``. ``unused_when(scenario)`` is true when
    the run reads none of them; ``because`` says why, in the scenario's own field names.
    """

    fields: tuple[str, ...]
    unused_when: Callable[[Scenario], bool]
    because: str
    keep: tuple[str, ...] = ()


@dataclass(frozen=True)
class InertSetting:
    """One field set in a scenario that has no effect there, and the rule that says so."""

    field: str
    rule: InertRule


def _imu_unread(s: Scenario) -> bool:
    """The paper's switching reads the IMU part only for accelerometer mode on it
    (``accelerometer.model = "strapdown"``) or for the AHRS; the fused filters always. The
    loop then does not sample it either (:func:`quadnav.sim.tuning.imu_read`)."""
    if not _paper(s):
        return False
    return accelerometer_mode_source(s) != "imu" and attitude_source(s) != "ahrs"


def _paper(s: Scenario) -> bool:
    return s.estimator.strategy == "paper-switching"


def _fused(s: Scenario) -> bool:
    """Not the paper's: a fused filter, or an estimator registered from outside the package
    (:func:`quadnav.register_estimator`), which reads the IMU and GNSS too."""
    return not _paper(s)


def _own(s: Scenario) -> bool:
    """An estimator registered from outside the package (a built-in has its own rule)."""
    from ..navigation.registry import get_estimator

    return s.own_estimator and not get_estimator(s.estimator.strategy).builtin


def _eskf(s: Scenario) -> bool:
    return s.estimator.strategy == ESKF


def _no_ukf(s: Scenario) -> bool:
    return _paper(s) and not s.estimator.enabled


_PID_GAINS = tuple(
    f"control.{g}_{a}" for a in ("x", "y", "z", "roll", "pitch", "yaw") for g in ("kp", "ki", "kd")
)
#: The paper UKF's own tuning (not its attitude source, which also feeds the raw estimate).
_UKF_TUNING = tuple(
    f"estimator.{name}"
    for name in (
        "rate_hz", "alpha", "beta", "kappa", "process_noise_pos", "process_noise_att",
        "process_noise_vel", "process_noise_vel_up", "process_noise_rate", "gps_position_std_m",
        "accelerometer_update", "dead_reckoning_position_std_m", "attitude_std_rad",
        "accel_noise_density", "accel_bias_std_mps2", "initial_position_std_m",
        "initial_attitude_std_rad", "initial_velocity_std_mps", "initial_rate_std_radps",
        "substeps", "integrator",
    )
)  # fmt: skip
_PX4 = tuple(
    f"failsafe.{n}"
    for n in (
        "ekf2_noaid_tout_s", "com_pos_fs_eph_m", "com_pos_fs_delay_s", "com_pos_fs_prob_s",
        "com_pos_fs_gain", "com_fail_act_t_s", "mpc_land_speed_mps",
    )
)  # fmt: skip
_ARDUPILOT = tuple(
    f"failsafe.{n}"
    for n in (
        "fs_ekf_thresh", "fs_ekf_action", "fs_dr_enable", "fs_dr_timeout_s", "land_speed_mps",
        "wpnav_speed_mps",
    )
)  # fmt: skip

_FUSED = "estimator.strategy is not 'paper-switching' (a fused or a registered estimator)"
_PAPER = "estimator.strategy = 'paper-switching'"

#: The table: which switch leaves which fields unused. The first rule that applies to a field
#: is the one reported. Read in order: sensors, wind, navigation, control, aids, faults,
#: failsafe.
RULES: tuple[InertRule, ...] = (
    # --- sensors
    InertRule(
        ("imu.rate_hz", "imu.gyro_turn_on_calibrated"),
        lambda s: not s.imu.enabled,
        "imu.preset = 'none' (no IMU part)",
    ),
    InertRule(
        ("imu.*", "faults.imu_bias.*", "faults.imu_saturation.*"),
        _imu_unread,
        f"{_PAPER} reads no IMU part with accelerometer.model = 'paper' (the oracle) and the "
        "oracle gyro's attitude; set accelerometer.model = 'strapdown' to fly accelerometer "
        "mode on the part",
    ),
    InertRule(
        ("accelerometer.noise_mps2", "accelerometer.bias_mps2"),
        lambda s: s.accelerometer.model == "paper",
        "accelerometer.model = 'paper' (the strapdown model's figures)",
    ),
    InertRule(
        ("accelerometer.attitude_noise_rad",),
        lambda s: s.accelerometer.model == "strapdown",
        "accelerometer.model = 'strapdown' (the paper model's figure)",
    ),
    InertRule(
        ("accelerometer.*", "gyro.*"),
        _fused,
        f"{_FUSED}: accelerometer mode and the oracle gyro are the paper's; the fused "
        "filters read [imu]",
    ),
    InertRule(
        ("gnss.*",),
        lambda s: s.gps.model == "simple",
        "gps.model = 'simple' (the satellite-geometry receiver's fields, gps.model = 'geometry')",
        keep=("gnss.latitude_deg", "gnss.longitude_deg", "gnss.height_m"),  # telemetry home
    ),
    InertRule(
        ("gnss.nlos_reflection_loss_db", "gnss.facade_material", "gnss.antenna_axial_ratio_db"),
        lambda s: not s.gnss.nlos,
        "gnss.nlos = false (no reflection is tracked)",
    ),
    InertRule(
        ("gnss.raim_max_exclusions",),
        lambda s: not s.gnss.raim_fde,
        "gnss.raim_fde = false (no satellite is excluded)",
    ),
    InertRule(
        ("gnss.cn0_correlation_time_s",),
        lambda s: s.gnss.cn0_sigma_db == 0.0,
        "gnss.cn0_sigma_db = 0 (no C/N0 scatter to correlate)",
    ),
    InertRule(
        ("gps.denial.start_s",),
        lambda s: s.gps.denial.duration_s == 0.0,
        "gps.denial.duration_s = 0 (no scheduled outage)",
    ),
    # --- wind
    InertRule(
        ("wind.wind_speed_20ft_mps", "wind.altitude_m", "wind.airspeed_mps"),
        lambda s: s.wind.turbulence == "none",
        "wind.turbulence = 'none' (the Dryden turbulence's parameters)",
    ),
    # --- navigation
    InertRule(
        ("estimator.*", "modes.selector", "modes.min_satellites", "modes.hysteresis"),
        _fused,
        f"{_FUSED}: the paper's mode selector and UKF are not flown; [fusion] tunes the filter",
        keep=("estimator.strategy", "estimator.fuse_sources"),
    ),
    InertRule(
        _UKF_TUNING,
        _no_ukf,
        "estimator.enabled = false (no UKF: the controller acts on the raw measurements)",
    ),
    InertRule(
        ("estimator.dead_reckoning_position_std_m",),
        lambda s: s.estimator.accelerometer_update == "inertial",
        "estimator.accelerometer_update = 'inertial' (the 'paper' formulation's figure)",
    ),
    InertRule(
        ("estimator.accel_noise_density", "estimator.accel_bias_std_mps2"),
        lambda s: s.estimator.accelerometer_update == "paper",
        "estimator.accelerometer_update = 'paper' (the 'inertial' formulation's figures)",
    ),
    InertRule(
        ("estimator.ahrs_kp", "estimator.ahrs_ki"),
        lambda s: attitude_source(s) != "ahrs",
        "the attitude comes from the oracle gyro, not the AHRS (estimator.attitude_source; "
        "'auto' takes the AHRS with accelerometer.model = 'strapdown' on an IMU part)",
    ),
    InertRule(
        ("fusion.*", "modes.failsafe", "modes.failsafe_descent_mps"),
        _paper,
        f"{_PAPER}: the fused filters' tuning (estimator.strategy = 'fused-ekf' or 'fused-ukf')",
        keep=("fusion.gnss_error_correlation_s",),  # the paper UKF's too, on geometry fixes
    ),
    InertRule(
        ("fusion.*", "modes.failsafe", "modes.failsafe_descent_mps"),
        _eskf,
        f"estimator.strategy = {ESKF!r} (it reads [fusion]'s noise figures, gates, reset "
        "time-out and initial figures; no sigma points, consistency tests or dead-reckoning "
        "time-out)",
        keep=ESKF_READS,
    ),
    InertRule(
        ("fusion.*", "modes.failsafe", "modes.failsafe_descent_mps"),
        _own,
        "a registered estimator (its own tuning; [fusion] gives it its rate only)",
        keep=USER_READS,
    ),
    InertRule(
        ("fusion.gnss_error_correlation_s",),
        lambda s: s.gps.model != "geometry",
        "gps.model = 'simple' (its fixes have no multipath to correlate)",
    ),
    InertRule(
        ("fusion.alpha", "fusion.beta", "fusion.kappa"),
        lambda s: s.estimator.strategy == "fused-ekf",
        "estimator.strategy = 'fused-ekf' (the fused UKF's sigma points)",
    ),
    InertRule(
        ("fusion.consistency_window", "fusion.consistency_false_alarm"),
        lambda s: s.fusion.gnss_consistency == "off",
        "fusion.gnss_consistency = 'off' (no consistency test runs)",
    ),
    InertRule(
        ("modes.failsafe", "modes.failsafe_descent_mps"),
        lambda s: s.failsafe.enabled,
        "a [failsafe] kind is set: its emulation decides instead of modes.failsafe",
    ),
    InertRule(
        ("modes.failsafe_descent_mps",),
        lambda s: s.modes.failsafe == "hold",
        "modes.failsafe = 'hold' (no descent)",
    ),
    # --- control
    InertRule(
        (*_PID_GAINS, "control.max_integral_accel_mps2", "control.max_integral_torque_Nm"),
        lambda s: s.control.law == "geometric",
        "control.law = 'geometric' (the PI-D's gains; the geometric controller's are in "
        "[control.geometric])",
    ),
    InertRule(
        ("control.geometric.*",),
        lambda s: s.control.law == "pid",
        "control.law = 'pid' (the geometric controller's gains)",
    ),
    # --- measurement sources and aids
    InertRule(
        ("barometer.*",),
        lambda s: not s.barometer.enabled,
        "barometer.preset = 'none'",
        keep=("barometer.preset",),
    ),
    InertRule(
        ("ranging.*",),
        lambda s: not s.ranging.enabled,
        "ranging.stations_m is empty (no ranging station)",
        keep=("ranging.stations_m",),
    ),
    InertRule(
        ("beacons.*",),
        lambda s: not s.beacons.enabled,
        "beacons.positions_m is empty (no searchlight)",
        keep=("beacons.positions_m",),
    ),
    InertRule(
        ("map.*",),
        lambda s: not s.map.enabled,
        "map.enabled = false",
        keep=("map.enabled",),
    ),
    InertRule(
        ("magnetometer.*",),
        lambda s: not s.magnetometer.enabled,
        "magnetometer.preset = 'none'",
        keep=("magnetometer.preset",),
    ),
    # --- faults: a fault's parameters while it is off
    *(
        InertRule(
            (f"faults.{kind}.*",),
            (lambda k: lambda s: getattr(s.faults, k).start_s is None)(kind),
            f"faults.{kind}.start_s is not set (the fault is off)",
            keep=(f"faults.{kind}.start_s",),
        )
        for kind in FAULT_KINDS
    ),
    # --- the emulated autopilot failsafe
    InertRule(
        ("failsafe.*",),
        lambda s: not s.failsafe.enabled,
        "failsafe.kind = 'none' (no failsafe is emulated)",
        keep=("failsafe.kind",),
    ),
    InertRule(
        _PX4,
        lambda s: s.failsafe.kind == "ardupilot",
        "failsafe.kind = 'ardupilot' (PX4's parameters)",
    ),
    InertRule(
        _ARDUPILOT,
        lambda s: s.failsafe.kind == "px4",
        "failsafe.kind = 'px4' (ArduPilot's parameters)",
    ),
    InertRule(
        ("failsafe.com_pos_fs_eph_m",),
        lambda s: not s.fused,
        "estimator.strategy is not a fused one (PX4's accuracy check reads the fused "
        "filters' covariance)",
    ),
)


def _flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat(value, f"{path}."))
        else:
            out[path] = value
    return out


@functools.cache
def _defaults() -> dict[str, Any]:
    """Every field of the default scenario by dotted path."""
    return _flat(Scenario().to_dict())


def _fields(rule: InertRule) -> tuple[str, ...]:
    """A rule's fields with its ``section.*`` patterns expanded, in the schema's order."""
    return _expand(rule.fields, rule.keep)


@functools.cache
def _expand(patterns: tuple[str, ...], keep: tuple[str, ...]) -> tuple[str, ...]:
    paths = tuple(_defaults())
    out: list[str] = []
    for pattern in patterns:
        if pattern.endswith(".*"):
            head = pattern[:-1]
            out += [p for p in paths if p.startswith(head)]
        elif pattern in _defaults():
            out.append(pattern)
        else:  # pragma: no cover - a misspelt table row; tests/test_inert.py checks them all
            raise KeyError(f"inert rule names no scenario field {pattern!r}")
    return tuple(p for p in dict.fromkeys(out) if p not in keep)


def set_fields(scenario: Scenario) -> set[str]:
    """Dotted paths of the fields whose value differs from the default scenario's."""
    defaults = _defaults()
    values = _flat(scenario.to_dict())
    return {p for p, v in values.items() if p in defaults and v != defaults[p]}


def given_fields(source: Any, overrides: Iterable[str] = ()) -> set[str]:
    """The fields a user named: those written in the scenario file ``source`` (none for a
    built-in scenario's name: its fields are the shipped scenario's own choices, often set for
    another strategy that ``quadnav compare`` flies) and the dotted ``overrides`` (``--set``).
    Earlier field names count as their current ones."""
    from ..fileio import parse_toml
    from .scenarios import RENAMED_FIELDS, read_scenario_text

    named = {RENAMED_FIELDS.get(p, p) for p in overrides}
    if isinstance(source, Scenario):
        return named | set(_defaults())
    text, origin = read_scenario_text(source)
    if not origin.startswith("builtin:"):
        named |= {RENAMED_FIELDS.get(p, p) for p in _flat(parse_toml(text, origin))}
    return named


def inert_settings(scenario: Scenario, given: Iterable[str] | None = None) -> list[InertSetting]:
    """The fields set in ``scenario`` that have no effect on its flight (:data:`RULES`).

    A field counts as set when its value differs from the default; ``given`` (dotted paths,
    optional) narrows that further to the fields named there. Each field is reported once,
    under the first rule that applies; the list follows :data:`RULES`' order.
    """
    chosen = set_fields(scenario)
    if given is not None:
        named = set(given)
        chosen = {p for p in chosen if p in named or any(p.startswith(f"{n}.") for n in named)}
    out: list[InertSetting] = []
    seen: set[str] = set()
    for rule in RULES:
        hits = [p for p in _fields(rule) if p in chosen and p not in seen]
        if hits and rule.unused_when(scenario):
            out += [InertSetting(p, rule) for p in hits]
            seen.update(hits)
    return out


def inert_warnings(scenario: Scenario, given: Iterable[str] | None = None) -> list[str]:
    """One line per rule that applies: the fields it makes unused and why."""
    by_rule: dict[int, list[str]] = {}
    rules: dict[int, InertRule] = {}
    for hit in inert_settings(scenario, given):
        by_rule.setdefault(id(hit.rule), []).append(hit.field)
        rules[id(hit.rule)] = hit.rule
    lines = []
    for key, fields in by_rule.items():
        verb = "has" if len(fields) == 1 else "have"
        lines.append(f"{', '.join(fields)} {verb} no effect in this run: {rules[key].because}")
    return lines
