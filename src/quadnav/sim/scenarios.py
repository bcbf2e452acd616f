"""Scenarios: typed, frozen, validated descriptions of one simulated flight.

A scenario is a TOML file whose tables mirror the parameter objects (``[vehicle]``, ``[gps]``,
``[gps.denial]``, ...). Every field has a default (the paper's Table 1 values where the paper
gives one), so a file states only what differs. Loading rejects unknown keys, wrong types,
out-of-range values and inconsistent combinations with a :class:`ScenarioError` whose message is
one line naming the field and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
import typing
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..control.pid import ControlParams
from ..control.reference import TrajectoryParams
from ..navigation.fused import FILTER_KINDS, FusionParams
from ..navigation.modes import ModeParams
from ..navigation.paper_ukf import STRATEGIES, EstimatorParams
from ..sensors.barometer import BarometerParams
from ..sensors.basic import AccelerometerParams, DenialWindow, GPSParams, GyroParams, IMUParams
from ..sensors.beacons import BeaconParams
from ..sensors.gnss import GNSSParams
from ..sensors.magnetometer import MagnetometerParams
from ..sensors.map_aid import MapParams
from ..sensors.ranging import RangingParams
from ..sensors.world import WorldParams
from ..validation import ScenarioError, brief, check_int_range, check_range, digits, divisor_of
from ..vehicle.dynamics import VehicleParams
from ..vehicle.mixer import MotorParams
from ..vehicle.wind import DragParams, WindParams
from .bounds import check_bounds
from .failsafe import FailsafeParams
from .faults import FaultParams, check_faults


def _no_drag() -> DragParams:
    """The paper's model has no aerodynamic drag."""
    return DragParams((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


#: Largest magnitude of any number in a scenario (the products and squares of numbers this
#: size stay finite).
MAX_MAGNITUDE = 1e100
#: Smallest magnitude of a number other than zero: squares and inverses of numbers this size
#: stay normal floats (a Dryden wind of 1e-300 m/s squared to 0 and its covariance was not
#: positive definite). Field by field bounds: :mod:`quadnav.sim.bounds`.
MIN_MAGNITUDE = 1e-100

#: Longest text of the free-text fields [characters]: a name goes into every figure's title,
#: progress line and report heading, and a description into reports. Every other string of a
#: scenario is one of a few choices (at most :data:`MAX_CHOICE_CHARS`). Checked at load, before
#: the value is looked at further, so that no input makes work that grows with its size.
MAX_TEXT_CHARS = {"name": 200, "description": 4000}
MAX_CHOICE_CHARS = 100
#: Most items of any variable-length list of a scenario (waypoints, buildings, bridges; a
#: section may allow fewer, e.g. ``ranging.MAX_STATIONS``), checked before its items are read.
MAX_LIST_ITEMS = 1000
#: Lists with a lower limit: each obstacle is drawn as a box in the flight figure (~8 ms each),
#: so 1000 of each kind took 17 s to plot; a city block has a few dozen.
MAX_LIST_ITEMS_OF = {"world.buildings": 200, "world.bridges": 200}

#: Sections with a ``rate_hz`` that must divide ``physics.rate_hz``.
RATED_SECTIONS = (
    "control", "gps", "gyro", "accelerometer", "imu", "estimator", "fusion", "log", "barometer",
    "ranging", "beacons", "map", "magnetometer",
)  # fmt: skip

#: The aids of issue 9 (docs/aids.md): section, the field that switches it on, what "on" is.
AID_SECTIONS = (
    ("ranging", "ranging.stations_m", "ranging stations"),
    ("beacons", "beacons.positions_m", "beacons"),
    ("map", "map.enabled", "the map aid"),
    ("magnetometer", "magnetometer.preset", "a magnetometer"),
)

#: Earlier dotted names of scenario fields, read for one more release with a
#: :class:`DeprecatedFieldWarning`: ``modes.strategy`` became ``modes.selector`` so that
#: "strategy" names one field only, the estimation strategy (``estimator.strategy``).
RENAMED_FIELDS = {"modes.strategy": "modes.selector"}


class DeprecatedFieldWarning(FutureWarning):
    """A scenario uses an earlier name of a field (:data:`RENAMED_FIELDS`); it still works."""


def current_field(path: str) -> str:
    """The current dotted name of field ``path``, warning once if ``path`` is an earlier name."""
    new = RENAMED_FIELDS.get(path)
    if new is None:
        return path
    warnings.warn(
        f"{path} is now called {new}; the old name is read until the next release",
        DeprecatedFieldWarning,
        stacklevel=3,
    )
    return new


def _rename_fields(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a scenario as parsed) with earlier field names replaced by the current ones;
    giving both names of one field is refused. ``data`` itself is not changed."""
    for old, new in RENAMED_FIELDS.items():
        table, old_key = old.rsplit(".", 1)
        new_key = new.rsplit(".", 1)[1]
        node = data.get(table) if isinstance(data, dict) else None
        if isinstance(node, dict) and old_key in node:
            if new_key in node:
                raise ScenarioError(
                    table,
                    f"{old_key} (the earlier name of {new_key}) and {new_key} are both "
                    f"given; keep {new_key}",
                )
            current_field(old)
            node = {(new_key if k == old_key else k): v for k, v in node.items()}
            data = {**data, table: node}
    return data


__all__ = [
    "DeprecatedFieldWarning",
    "RENAMED_FIELDS",
    "PhysicsParams",
    "LogParams",
    "SafetyParams",
    "Scenario",
    "ScenarioError",
    "builtin_scenarios",
    "load_scenario",
    "scenario_from_dict",
]


@dataclass(frozen=True)
class PhysicsParams:
    """Integration settings.

    Parameters
    ----------
    rate_hz : float
        Fixed RK4 step rate of the true dynamics [Hz]; every other rate must divide it.
    duration_s : float
        Simulated time [s].
    """

    rate_hz: float = 1000.0
    duration_s: float = 220.0

    def __post_init__(self) -> None:
        check_range("rate_hz", self.rate_hz, 10.0, 100000.0)
        check_range("duration_s", self.duration_s, 0.01, 1.0e6)


@dataclass(frozen=True)
class LogParams:
    """What the result keeps. ``rate_hz`` [Hz] must divide ``physics.rate_hz``."""

    rate_hz: float = 100.0

    def __post_init__(self) -> None:
        check_range("rate_hz", self.rate_hz, 0.01, 100000.0)


@dataclass(frozen=True)
class SafetyParams:
    """When a run is declared over (each ends the run with an event, never an exception).

    Parameters
    ----------
    crash_speed_mps : float
        Touching the ground after take-off faster than this is a crash [m/s].
    max_distance_m : float
        Farther than this from the take-off point is a divergence [m].
    max_tilt_deg : float
        Roll or pitch beyond this is a loss of control (the Euler model is singular at 90 deg).
    """

    crash_speed_mps: float = 2.0
    max_distance_m: float = 10000.0
    max_tilt_deg: float = 85.0

    def __post_init__(self) -> None:
        check_range("crash_speed_mps", self.crash_speed_mps, 0.01, 1000.0)
        check_range("max_distance_m", self.max_distance_m, 1.0, 1.0e8)
        check_range("max_tilt_deg", self.max_tilt_deg, 1.0, 89.9)


@dataclass(frozen=True)
class Scenario:
    """One flight: vehicle, sensors, navigation, control, estimator, path and run settings.

    Sections (each a parameter object documented in its own class): ``physics``, ``vehicle``,
    ``drag`` (none by default, as in the paper), ``motors``, ``control``, ``gps`` (with
    ``gps.denial``), ``gnss`` (sky for ``gps.model = "geometry"``), ``world`` (obstacles),
    ``gyro``, ``accelerometer``, ``imu``, ``barometer``, the aids ``ranging``, ``beacons``,
    ``map`` and ``magnetometer`` (docs/aids.md), ``wind``, ``modes``, ``estimator``,
    ``fusion``, ``trajectory``, ``log``, ``safety``, ``faults`` (the fault schedule, all off by
    default: :mod:`quadnav.sim.faults`), ``failsafe`` (an emulated autopilot failsafe, off by
    default: :mod:`quadnav.sim.failsafe`); plus ``name``, ``description`` and ``seed``.
    """

    name: str = "custom"
    description: str = ""
    seed: int = 0
    physics: PhysicsParams = field(default_factory=PhysicsParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    drag: DragParams = field(default_factory=_no_drag)
    motors: MotorParams = field(default_factory=MotorParams)
    control: ControlParams = field(default_factory=ControlParams)
    gps: GPSParams = field(default_factory=GPSParams)
    gnss: GNSSParams = field(default_factory=GNSSParams)
    world: WorldParams = field(default_factory=WorldParams)
    gyro: GyroParams = field(default_factory=GyroParams)
    accelerometer: AccelerometerParams = field(default_factory=AccelerometerParams)
    imu: IMUParams = field(default_factory=IMUParams)
    barometer: BarometerParams = field(default_factory=BarometerParams)
    ranging: RangingParams = field(default_factory=RangingParams)
    beacons: BeaconParams = field(default_factory=BeaconParams)
    map: MapParams = field(default_factory=MapParams)
    magnetometer: MagnetometerParams = field(default_factory=MagnetometerParams)
    wind: WindParams = field(default_factory=WindParams)
    modes: ModeParams = field(default_factory=ModeParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    fusion: FusionParams = field(default_factory=FusionParams)
    trajectory: TrajectoryParams = field(default_factory=TrajectoryParams)
    log: LogParams = field(default_factory=LogParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    faults: FaultParams = field(default_factory=FaultParams)
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)

    def __post_init__(self) -> None:
        check_int_range("seed", self.seed, 0, 2**63 - 1)
        base = self.physics.rate_hz
        for section in RATED_SECTIONS:
            rate = getattr(self, section).rate_hz
            divisor_of(f"{section}.rate_hz", rate, "physics.rate_hz", base)
        if (self.fused or self.own_estimator) and not self.imu.enabled:
            raise ScenarioError(
                "estimator.strategy",
                f"{self.estimator.strategy!r} is driven by an IMU: set imu.preset to one of "
                "'icm42688p', 'mpu6000', 'adis16495'",
            )
        if self.estimator.attitude_source == "ahrs" and not self.imu.enabled:
            raise ScenarioError(
                "estimator.attitude_source",
                "'ahrs' runs on an IMU: set imu.preset to one of 'icm42688p', 'mpu6000', "
                "'adis16495', or attitude_source to 'oracle' or 'auto'",
            )
        _check_sources(self)
        d = self.gps.denial
        if d.duration_s > 0 and d.end_s > self.physics.duration_s:
            raise ScenarioError(
                "gps.denial",
                f"outage {d.start_s:g}-{d.end_s:g} s ends after the run "
                f"(physics.duration_s = {self.physics.duration_s:g})",
            )
        _check_combinations(self)
        check_bounds(self)
        check_faults(self)
        try:
            self.failsafe.check_with(self.safety.crash_speed_mps)
        except ScenarioError as err:
            raise err.prefixed("failsafe") from None
        twr = self.motors.thrust_to_weight(
            self.vehicle.mass_kg, self.vehicle.gravity_mps2, self.vehicle.thrust_coeff_N_s2
        )
        if twr <= 1.0:
            raise ScenarioError(
                "motors.max_speed_radps",
                f"gives a thrust-to-weight ratio of {twr:.2f}; "
                "the vehicle cannot hover (needs > 1)",
            )

    @property
    def fused(self) -> bool:
        """True for the built-in fused strategies (``fused-ukf``, ``fused-ekf``)."""
        return self.estimator.strategy in FILTER_KINDS

    @property
    def own_estimator(self) -> bool:
        """True for an estimator registered from outside the package
        (:func:`quadnav.register_estimator`): neither the paper's nor a fused filter."""
        return self.estimator.strategy not in STRATEGIES

    def ticks(self, section: str) -> int:
        """Physics ticks per sample of ``section`` (``"gps"``, ``"control"``, ...)."""
        return divisor_of(
            f"{section}.rate_hz",
            getattr(self, section).rate_hz,
            "physics.rate_hz",
            self.physics.rate_hz,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (TOML-compatible: tuples become lists)."""
        return _to_plain(dataclasses.asdict(self))

    def to_toml(self) -> str:
        """The fully resolved scenario as TOML text; loading it gives an equal scenario."""
        return dumps_toml(self.to_dict())

    def with_overrides(self, overrides: dict[str, Any] | None = None, **kwargs: Any) -> Scenario:
        """A copy with fields replaced by dotted path, e.g. ``{"gps.denial.duration_s": 10}``.

        Keyword arguments may use ``__`` for the dots (``gps__rate_hz=5``). A table value
        (``{"gps.denial": {"start_s": 80}}``) sets the fields it names and keeps the others. Two
        keys naming the same field are refused. The result is validated like a loaded file.
        """
        if overrides is not None and not isinstance(overrides, dict):
            raise ScenarioError(
                "overrides", f"must be a dict of dotted field paths, got {type(overrides).__name__}"
            )
        items: dict[str, Any] = {}
        keywords = {k.replace("__", "."): v for k, v in kwargs.items()}
        for table in (dict(overrides or {}), keywords):
            for path, value in _leaves(table).items():
                path = current_field(path)
                if path in items:
                    raise ScenarioError(path, "is given twice; set each field once")
                _check_size(path, value)
                items[path] = value
        if not items:
            return scenario_from_dict(self.to_dict())
        try:
            # Fields replaced in place: a campaign builds one scenario per grid point (up to
            # campaigns.spec.MAX_POINTS), and the whole round trip through a dict costs ~100
            # times more. Anything but plain fields (a table, a renamed or unknown path)
            # and any refusal take the full path below, which gives the one error message.
            fast = _replaced(self, items, "")
        except ScenarioError:
            fast = None
        if fast is not None:
            return fast
        data = self.to_dict()
        for path, value in items.items():
            set_dotted(data, path, value)
        return scenario_from_dict(data)


def _check_size(path: str, value: Any) -> None:
    """Refuse text or a list longer than field ``path`` allows before anything walks it (an
    override of a million items would otherwise be copied twice first)."""
    if not isinstance(value, (str, list, tuple, np.ndarray)):
        return
    node: Any = Scenario
    for key in path.split("."):
        hints = _hints(node) if dataclasses.is_dataclass(node) else {}
        if key not in hints:
            return  # not a field: set_dotted says so
        node = hints[key]
    if node is str and isinstance(value, str):
        _convert(path, value, str)
    elif typing.get_origin(node) is tuple and not isinstance(value, str):
        most = MAX_LIST_ITEMS_OF.get(path, MAX_LIST_ITEMS)
        if typing.get_args(node)[-1] is Ellipsis and len(value) > most:
            raise ScenarioError(path, f"must have at most {most} items, got {len(value)}")


def _replaced(obj: Any, items: dict[str, Any], prefix: str) -> Any:
    """``obj`` (a parameter object) with the fields at dotted ``items`` paths converted and
    replaced, its own and every changed section's checks run as a load runs them; ``None``
    when a path does not name a plain field of ``obj``'s sections."""
    hints = _hints(type(obj))
    direct: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for path, value in items.items():
        head, _, rest = path.partition(".")
        if head not in hints:
            return None
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            direct[head] = value
    changes: dict[str, Any] = {}
    for key, value in direct.items():
        tp = hints[key]
        if key in nested or isinstance(value, dict) or dataclasses.is_dataclass(tp):
            return None
        changes[key] = _convert(f"{prefix}{key}", value, tp)
    for key, sub in nested.items():
        child = getattr(obj, key)
        if not dataclasses.is_dataclass(child):
            return None
        new = _replaced(child, sub, f"{prefix}{key}.")
        if new is None:
            return None
        changes[key] = new
    # dataclasses.replace, without its per-call walk over the fields' kinds (half the time)
    kwargs = {name: getattr(obj, name) for name in _init_fields(type(obj)) if name not in changes}
    return type(obj)(**kwargs, **changes)


@functools.cache
def _init_fields(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls) if f.init)


def field_value(scenario: Scenario, path: str) -> Any:
    """The value of the field at dotted ``path`` as :meth:`Scenario.to_dict` holds it (a list
    for a tuple, a dict for a section), without building the whole dict."""
    node: Any = scenario
    for key in path.split("."):
        node = getattr(node, key)
    return _to_plain(dataclasses.asdict(node) if dataclasses.is_dataclass(node) else node)


def _leaves(table: dict[Any, Any], prefix: str = "") -> dict[str, Any]:
    """``{"gps.denial": {"start_s": 80}}`` -> ``{"gps.denial.start_s": 80}``, refusing two keys
    that name the same field."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        if not isinstance(key, str) or not key:
            raise ScenarioError(prefix or "overrides", f"keys must be field names, got {key!r}")
        path = f"{prefix}.{key}" if prefix else key
        sub = _leaves(value, path) if isinstance(value, dict) and value else {path: value}
        for p, v in sub.items():
            if p in out:
                raise ScenarioError(p, "is given twice; set each field once")
            out[p] = v
    return out


def _to_plain(obj: Any) -> Any:
    if isinstance(obj, np.generic):  # np.int64(3) -> 3, np.float32(0.5) -> 0.5
        return obj.item()
    if isinstance(obj, np.ndarray):
        return _to_plain(obj.tolist())
    if isinstance(obj, dict):
        return {k: _to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_plain(v) for v in obj]
    return obj


def set_dotted(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``data[a][b][c] = value`` for ``path = "a.b.c"``, refusing paths that do not exist."""
    keys = path.split(".")
    node: Any = data
    for depth, key in enumerate(keys):
        where = ".".join(keys[: depth + 1])
        if not isinstance(node, dict) or key not in node:
            parent = ".".join(keys[:depth]) or "scenario"
            allowed = ", ".join(sorted(node)) if isinstance(node, dict) else "(not a table)"
            raise ScenarioError(where, f"unknown field; {parent} has: {allowed}")
        if depth == len(keys) - 1:
            if isinstance(node[key], dict) and not isinstance(value, dict):
                raise ScenarioError(where, "is a table; set one of its fields instead")
            if isinstance(node[key], dict):  # a table merges into the one there
                for sub, v in value.items():
                    set_dotted(node[key], str(sub), v)
                return
            node[key] = _to_plain(value)
        else:
            node = node[key]


def _check_own_estimator_sources(s: Scenario) -> None:
    """A registered estimator is given the IMU and the GNSS (quadnav.navigation.registry):
    a measurement source would be sensed and never fused, so it is refused."""
    e = s.estimator
    for section, switch, what in (("barometer", "barometer.preset", "a barometer"), *AID_SECTIONS):
        if getattr(s, section).enabled:
            raise ScenarioError(
                switch,
                f"{what}: the estimator {e.strategy!r} is given the IMU and GNSS only "
                "(the measurement sources are fused by 'fused-ekf' and 'fused-ukf')",
            )
    if e.fuse_sources:
        raise ScenarioError("estimator.fuse_sources", "is for the paper's UKF; leave it false")


def _check_outside_sources(s: Scenario) -> None:
    """``fusion.sources`` names registered sources, for a fused strategy."""
    from ..navigation.sources.outside import outside_names

    names = outside_names()
    for name in s.fusion.sources:
        if name not in names:
            known = ", ".join(repr(n) for n in names) or "none registered"
            raise ScenarioError(
                "fusion.sources",
                f"{name!r} is not a registered source ({known}; quadnav.register_source or "
                "QUADNAV_PLUGINS, docs/extending.md)",
            )
    if not s.fused:
        raise ScenarioError(
            "fusion.sources",
            f"fused by 'fused-ekf' and 'fused-ukf' only; {s.estimator.strategy!r} does not "
            "fuse measurement sources",
        )


def _check_sources(s: Scenario) -> None:
    """Who fuses the measurement sources: the fused strategies always, the paper's UKF only
    with ``estimator.fuse_sources`` (which then needs a source and the UKF)."""
    e = s.estimator
    if s.fusion.sources:
        _check_outside_sources(s)
    if s.fused:
        if e.fuse_sources:
            raise ScenarioError(
                "estimator.fuse_sources",
                f"is for the paper's UKF; {e.strategy!r} always fuses the sources (leave it false)",
            )
        return
    if s.own_estimator:
        _check_own_estimator_sources(s)
        return
    for section, switch, what in AID_SECTIONS:
        if getattr(s, section).enabled:
            raise ScenarioError(
                switch,
                f"{what}: fused by the fused strategies only (estimator.strategy = "
                "'fused-ekf' or 'fused-ukf'); the paper's switching does not use aids",
            )
    if e.fuse_sources and not s.barometer.enabled:
        raise ScenarioError(
            "estimator.fuse_sources",
            "needs a measurement source to fuse: set barometer.preset (e.g. 'bmp388')",
        )
    if e.fuse_sources and not e.enabled:
        raise ScenarioError(
            "estimator.fuse_sources", "needs the UKF (estimator.enabled = true) to fuse into"
        )
    if s.barometer.enabled and not e.fuse_sources:
        raise ScenarioError(
            "barometer.preset",
            "a barometer is fused by the fused strategies (estimator.strategy = "
            "'fused-ekf' or 'fused-ukf') or, with estimator.fuse_sources = true, by the "
            "paper's UKF",
        )


def _check_combinations(s: Scenario) -> None:
    """Combinations of fields that each pass their own range check but cannot be flown."""
    if not s.vehicle.gravity_mps2 > 0.0:
        raise ScenarioError(
            "vehicle.gravity_mps2",
            f"must be > 0 (the controller and the hover thrust divide by it), "
            f"got {s.vehicle.gravity_mps2!r}",
        )


# --------------------------------------------------------------------------------------------
# dict -> typed objects


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_type_name(args[0])}"
        return f"a list of {len(args)} numbers" if all(a is float for a in args) else "a list"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _convert(path: str, value: Any, tp: Any) -> Any:
    if isinstance(value, (np.generic, np.ndarray)):  # np.float32(0.5) -> 0.5, arrays -> lists
        value = value.tolist() if isinstance(value, np.ndarray) else value.item()
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(
                path, f"must be a table of {tp.__name__} fields, got {brief(value)}"
            )
        return _build(tp, value, path)
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(path, f"must be {_type_name(tp)}, got {brief(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            most = MAX_LIST_ITEMS_OF.get(path, MAX_LIST_ITEMS)
            if len(value) > most:
                raise ScenarioError(path, f"must have at most {most} items, got {len(value)}")
            return tuple(_convert(f"{path}[{i}]", v, args[0]) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(path, f"must be {_type_name(tp)}, got {len(value)} items")
        return tuple(
            _convert(f"{path}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(path, f"must be true or false, got {brief(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(path, f"must be an integer, got {brief(value)}")
        if not -(2**63) <= value < 2**63:  # what a TOML file (and a Parquet column) can hold
            raise ScenarioError(
                path, f"must be a 64-bit integer (TOML's), got one of {digits(value)} digits"
            )
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(path, f"must be a number, got {brief(value)}")
        if isinstance(value, int) and abs(value) > MAX_MAGNITUDE:
            # before isfinite, which cannot take an integer beyond a float's range
            got = f"got an integer of {digits(value)} digits"
            raise ScenarioError(path, f"must be at most {MAX_MAGNITUDE:g} in size, {got}")
        if not math.isfinite(value):
            raise ScenarioError(path, f"must be a finite number, got {value!r}")
        if abs(value) > MAX_MAGNITUDE:
            # no field needs more, and squaring a larger one overflows before any range check
            raise ScenarioError(path, f"must be at most {MAX_MAGNITUDE:g} in size, got {value!r}")
        if value != 0 and abs(value) < MIN_MAGNITUDE:
            raise ScenarioError(
                path, f"must be 0 or at least {MIN_MAGNITUDE:g} in size, got {value!r}"
            )
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(path, f"must be a string, got {brief(value)}")
        most = MAX_TEXT_CHARS.get(path, MAX_CHOICE_CHARS)
        if len(value) > most:
            raise ScenarioError(path, f"must be at most {most} characters, got {len(value)}")
        if any(0xD800 <= ord(c) <= 0xDFFF for c in value):
            raise ScenarioError(path, "must be valid Unicode text (it holds a lone surrogate)")
        return value
    if isinstance(tp, types.UnionType):
        # "float | None": None (left out of a file) means "from the sensor model"
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) != 1 or len(typing.get_args(tp)) != 2:  # pragma: no cover - schema bug
            raise ScenarioError(path, f"unsupported field type {tp!r}")
        return None if value is None else _convert(path, value, args[0])
    raise ScenarioError(path, f"unsupported field type {tp!r}")


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """A parameter class's field types (``typing.get_type_hints`` evaluates every annotation
    anew on each call: most of a scenario's load time before this cache)."""
    return typing.get_type_hints(cls)


def _build(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    if not isinstance(data, dict):
        raise ScenarioError(prefix, f"must be a table of fields, got {type(data).__name__}")
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in hints:
            where = f"{prefix}.{key}" if prefix else key
            raise ScenarioError(where, f"unknown field; allowed: {', '.join(names)}")
    kwargs = {}
    for key, value in data.items():
        where = f"{prefix}.{key}" if prefix else key
        kwargs[key] = _convert(where, value, hints[key])
    try:
        return cls(**kwargs)
    except ScenarioError as err:
        raise err.prefixed(prefix) if prefix else err from None


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Build and validate a :class:`Scenario` from a nested dict (as parsed from TOML).

    Earlier field names (:data:`RENAMED_FIELDS`) are read with a :class:`DeprecatedFieldWarning`.
    """
    return _build(Scenario, _rename_fields(data))


# --------------------------------------------------------------------------------------------
# files


def _scenario_dir():
    return resources.files("quadnav") / "data" / "scenarios"


def builtin_scenarios() -> dict[str, str]:
    """Names of the shipped scenarios mapped to their one-line descriptions."""
    out = {}
    for entry in sorted(_scenario_dir().iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[:-5]] = str(data.get("description", ""))
    return out


def read_scenario_text(name_or_path: str | Path) -> tuple[str, str]:
    """TOML text of a built-in scenario name or a file path, and where it came from."""
    from ..fileio import MAX_TOML_BYTES, read_text

    if not isinstance(name_or_path, (str, Path)):
        hint = " (build one from a dict with scenario_from_dict)"
        raise ScenarioError(
            "scenario",
            "must be a Scenario, a built-in scenario name or a path to a .toml file, "
            f"got {type(name_or_path).__name__}" + (hint if isinstance(name_or_path, dict) else ""),
        )
    if not str(name_or_path):
        raise ScenarioError("scenario", "is empty; give a built-in name or a .toml path")
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or isinstance(name_or_path, Path):
        return read_text(p, "scenario file", ScenarioError, MAX_TOML_BYTES), str(p)
    entry = _scenario_dir() / f"{name_or_path}.toml"
    if not entry.is_file():
        names = ", ".join(builtin_scenarios())
        raise ScenarioError(
            "", f"no scenario named {str(name_or_path)!r}; built-in: {names} (or give a .toml path)"
        )
    return entry.read_text(encoding="utf-8"), f"builtin:{name_or_path}"


def load_scenario(
    name_or_path: str | Path, overrides: dict[str, Any] | None = None, **kwargs: Any
) -> Scenario:
    """Load a built-in scenario by name (``"fig9-multimode"``) or a TOML file by path.

    ``overrides`` (dotted paths) and keyword arguments (``__`` for dots) replace fields after
    loading; see :meth:`Scenario.with_overrides`. A file may start with a UTF-8 byte-order mark.

    Raises
    ------
    ScenarioError
        With a one-line message naming the field, for any invalid input (including a file that
        cannot be read, is not UTF-8 or is not TOML).
    """
    from ..fileio import parse_toml

    text, origin = read_scenario_text(name_or_path)
    data = parse_toml(text, origin)
    scenario = scenario_from_dict(data)
    if overrides or kwargs:
        scenario = scenario.with_overrides(overrides, **kwargs)
    return scenario


# --------------------------------------------------------------------------------------------
# a small TOML writer for resolved scenarios (the standard library reads TOML but cannot write)


def dumps_toml(data: dict[str, Any]) -> str:
    """Serialise nested dicts of scalars and lists to TOML text (see :mod:`quadnav.fileio`)."""
    from ..fileio import dumps_toml as _dumps

    return _dumps(data)


# Re-exported for users building scenarios in Python.
DenialWindow = DenialWindow
