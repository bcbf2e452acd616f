"""Campaign files: a base scenario, a grid or list of overrides, seeds per point, metrics to keep.

A campaign is a TOML file (every key is described in ``docs/campaigns.md``)::

    name = "outage-duration"
    scenario = "fig9-multimode"        # built-in name, a path, or an inline [scenario] table
    seed = 2020                        # campaign seed; each run's seed derives from it
    seeds_per_point = 20
    metrics = ["max_deviation_denial_m", "escape_time_s"]
    corridor_width_m = 20.0            # optional: survival columns for a corridor this wide

    [overrides]                        # applied to every run
    physics.duration_s = 160.0

    [grid]                             # Cartesian product, last key varying fastest
    gps.denial.duration_s = [5, 10, 20, 40, 80]
    accelerometer.model = ["paper", "strapdown"]

    [[cases]]                          # optional list of named override sets (x the grid)
    label = "multimode"
    modes.selector = "multimode"

Loading builds and validates every grid point's scenario up front, so a bad value is reported
before any run starts, as one :class:`CampaignError` line naming the key and what is allowed.

Run numbering and seeds
-----------------------
Grid points are numbered ``0 .. n_points - 1`` (cases outermost, then the grid keys in file
order, the last varying fastest). Run ``index = point * seeds_per_point + seed_index``. Its seed
is ``SeedSequence([campaign_seed, index]).generate_state(1, uint64)[0] >> 1`` (a 63-bit integer,
see :func:`run_seed`): it depends on nothing else, so results do not depend on how the runs are
scheduled.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..sim.scenarios import (
    MAX_TEXT_CHARS,
    Scenario,
    current_field,
    dumps_toml,
    field_value,
    load_scenario,
    scenario_from_dict,
    set_dotted,
)
from ..validation import ScenarioError, brief, check_int_range

__all__ = [
    "METRICS",
    "Campaign",
    "CampaignError",
    "Case",
    "GridPoint",
    "builtin_campaigns",
    "campaign_from_dict",
    "load_campaign",
    "run_seed",
]


class CampaignError(ScenarioError):
    """A campaign file or campaign option that cannot be used (one line: ``field: message``)."""


#: Metrics a campaign can keep, with their column types. Mirrors
#: :func:`quadnav.analysis.compute_metrics` (a test checks that the two agree).
METRICS: dict[str, type] = {
    "end_reason": str,
    "crashed": bool,
    "flight_time_s": float,
    "rms_horizontal_tracking_error_m": float,
    "max_horizontal_tracking_error_m": float,
    "rms_tracking_error_m": float,
    "max_tracking_error_m": float,
    "rms_estimation_error_m": float,
    "max_estimation_error_m": float,
    "max_deviation_denial_m": float,
    "max_path_deviation_m": float,
    "position_error_end_of_outage_m": float,
    "escape_time_s": float,
    "outages": int,
    "outage_time_s": float,
    "time_in_gps_mode_s": float,
    "time_in_accelerometer_mode_s": float,
    "mode_switches": int,
    "fluctuation_m": float,
    "rms_path_distance_accel_m": float,
    "covariance_repairs": int,
    "source_rejections": int,
    "motor_saturation_fraction": float,
    "final_distance_to_start_m": float,
    "events_dropped": int,
    **{
        name: float
        for phase in ("gps", "outage", "failsafe")
        for name in (
            f"nees_position_{phase}",
            f"nees_velocity_{phase}",
            f"nees_attitude_{phase}",
            f"nis_per_dof_{phase}",
        )
    },
}

#: Metrics kept when a campaign file has no ``metrics`` key.
DEFAULT_METRICS = tuple(METRICS)
#: Escape-time thresholds [m] recorded when a campaign file has no ``escape_thresholds_m`` key.
DEFAULT_ESCAPE_THRESHOLDS_M = (1.0, 2.0, 5.0, 10.0)

MAX_RUNS = 10_000_000
#: Most grid points of a campaign; loading validates each point's scenario, ~0.1 ms a point
#: (tests/test_hardening_27.py measures a campaign at this maximum).
MAX_POINTS = 20_000
#: Most escape-time thresholds (each is a column of every row) and metric names listed.
MAX_THRESHOLDS = 64
MAX_METRIC_NAMES = 1000
#: Longest ``scenario`` name or path [characters] (a path longer than PATH_MAX cannot open).
MAX_PATH_CHARS = 4096
_KEYS = (
    "name",
    "description",
    "scenario",
    "seed",
    "seeds_per_point",
    "metrics",
    "escape_thresholds_m",
    "corridor_width_m",
    "overrides",
    "grid",
    "cases",
)
#: Scenario fields a campaign may not override (the run's seed comes from the campaign).
_FORBIDDEN = ("seed",)


def run_seed(campaign_seed: int, index: int) -> int:
    """Seed of run ``index`` of a campaign with seed ``campaign_seed`` (a 63-bit integer).

    ``SeedSequence([campaign_seed, index]).generate_state(1, uint64)[0] >> 1``: independent
    streams for different indices, and a value that depends on nothing but these two integers.
    """
    state = np.random.SeedSequence([int(campaign_seed), int(index)]).generate_state(1, np.uint64)
    return int(state[0]) >> 1


def escape_column(threshold_m: float) -> str:
    """Column name of the escape time for ``threshold_m``, e.g. ``escape_time_5m_s``."""
    return f"escape_time_{threshold_m:g}m_s"


@dataclass(frozen=True)
class Case:
    """A named set of overrides (one entry of ``[[cases]]``)."""

    label: str
    overrides: tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class GridPoint:
    """One combination of overrides; its runs share a scenario and differ by seed."""

    index: int
    case: str | None
    overrides: dict[str, Any]
    scenario: Scenario

    def describe(self) -> str:
        parts = [f"case = {self.case!r}"] if self.case is not None else []
        parts += [f"{k} = {v!r}" for k, v in self.overrides.items()]
        return ", ".join(parts) or "base scenario"


@dataclass(frozen=True, eq=False)
class Campaign:
    """A validated campaign: base scenario, grid points, seeds and what to keep.

    Build with :func:`load_campaign` or :func:`campaign_from_dict`. ``points`` holds every grid
    point with its validated scenario.
    """

    name: str
    description: str
    scenario: Scenario
    seed: int
    seeds_per_point: int
    metrics: tuple[str, ...]
    escape_thresholds_m: tuple[float, ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    cases: tuple[Case, ...]
    points: tuple[GridPoint, ...] = field(repr=False)
    #: Width [m] of the corridor of the survival columns (:mod:`quadnav.analysis.survival`);
    #: None: no survival columns.
    corridor_width_m: float | None = None

    # ------------------------------------------------------------------------ numbering
    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_runs(self) -> int:
        return self.n_points * self.seeds_per_point

    def point_of(self, index: int) -> int:
        """Grid point of run ``index``."""
        return index // self.seeds_per_point

    def seed_of(self, index: int) -> int:
        """Seed of run ``index`` (see :func:`run_seed`)."""
        return run_seed(self.seed, index)

    @functools.cached_property
    def override_paths(self) -> tuple[str, ...]:
        """Every scenario field that varies between points (cases' keys, then the grid's);
        computed once (it walks every case, and is asked for once per point)."""
        paths: list[str] = []
        for case in self.cases:
            for p, _ in case.overrides:
                if p not in paths:
                    paths.append(p)
        for p, _ in self.grid:
            if p not in paths:
                paths.append(p)
        return tuple(paths)

    def point_values(self, point: GridPoint) -> dict[str, Any]:
        """Resolved scenario value of each of :attr:`override_paths` at ``point``."""
        return {p: field_value(point.scenario, p) for p in self.override_paths}

    # ------------------------------------------------------------------------ resolved form
    def to_dict(self) -> dict[str, Any]:
        """The resolved campaign: the base scenario in full, the fixed overrides applied."""
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "seed": self.seed,
            "seeds_per_point": self.seeds_per_point,
            "metrics": list(self.metrics),
            "escape_thresholds_m": list(self.escape_thresholds_m),
            "scenario": _scenario_dict(self.scenario),
        }
        if self.corridor_width_m is not None:  # only then: older campaigns keep their text
            out["corridor_width_m"] = self.corridor_width_m
        if self.grid:
            out["grid"] = {p: list(v) for p, v in self.grid}
        if self.cases:
            out["cases"] = [{"label": c.label, **dict(c.overrides)} for c in self.cases]
        return out

    def to_toml(self) -> str:
        """Resolved campaign as TOML; loading it gives the same points, seeds and runs."""
        return self._toml

    @functools.cached_property
    def _toml(self) -> str:
        # once per campaign: a store asks for the text and the fingerprint several times, and
        # a campaign of MAX_POINTS cases writes megabytes
        data = self.to_dict()
        cases = data.pop("cases", [])
        parts = [dumps_toml(data)]
        parts += ["\n[[cases]]\n" + dumps_toml(case) for case in cases]
        return "".join(parts)

    def fingerprint(self) -> str:
        """SHA-256 of :meth:`to_toml`; two campaigns with the same fingerprint run the same."""
        return self._fingerprint

    @functools.cached_property
    def _fingerprint(self) -> str:
        return hashlib.sha256(self.to_toml().encode("utf-8")).hexdigest()


def _scenario_dict(scenario: Scenario) -> dict[str, Any]:
    """The base scenario as the campaign file holds it: without the ``[failsafe]`` table when it
    is the default (off), so that a campaign resolved before the table existed keeps its
    fingerprint and its folder resumes; loading the text gives the same scenario."""
    data = scenario.to_dict()
    if data.get("failsafe") == _DEFAULT_FAILSAFE:
        del data["failsafe"]
    return data


_DEFAULT_FAILSAFE = Scenario().to_dict()["failsafe"]


# --------------------------------------------------------------------------------------------
# parsing


def _get_dotted(data: dict[str, Any], path: str) -> Any:
    node: Any = data
    for key in path.split("."):
        node = node[key]
    return node


def _flatten(table: dict[str, Any], prefix: str = "", where: str = "") -> dict[str, Any]:
    """``{"gps": {"denial": {"duration_s": v}}}`` -> ``{"gps.denial.duration_s": v}``.

    Quoted keys with dots (``"gps.denial.duration_s" = v``) give the same paths; two keys that
    name the same field (a dotted one and a quoted one) are refused, naming ``where``.
    """
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else key
        # an earlier field name (modes.strategy) is read as the current one, with a warning
        items = (
            _flatten(value, path, where)
            if isinstance(value, dict)
            else {current_field(path): value}
        )
        for p, v in items.items():
            if p in out:
                at = f"{where}.{p}" if where else p
                raise CampaignError(
                    at, "is given twice (a dotted and a quoted key name the same field); keep one"
                )
            out[p] = v
    return out


def _check_path(base: dict[str, Any], path: str, where: str) -> None:
    """Refuse a dotted path that is not a scenario field, naming ``where`` it was given."""
    if path.split(".")[0] in _FORBIDDEN:
        raise CampaignError(
            f"{where}.{path}",
            "cannot be overridden; each run's seed derives from the campaign seed",
        )
    try:
        # A scalar probe: set_dotted refuses unknown paths and paths that name a whole table.
        set_dotted(copy.deepcopy(base), path, 0)
    except ScenarioError as err:
        raise CampaignError(f"{where}.{err.field}", err.message) from None


def _table(data: dict[str, Any], key: str) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise CampaignError(key, f"must be a table of dotted scenario fields, got {brief(value)}")
    return value


def _resolve_base(value: Any, origin: Path | None) -> Scenario:
    if isinstance(value, dict):
        try:
            return scenario_from_dict(value)
        except ScenarioError as err:
            raise CampaignError(f"scenario.{err.field}", err.message) from None
    if not isinstance(value, str) or not value or len(value) > MAX_PATH_CHARS:
        raise CampaignError(
            "scenario",
            f"must be a built-in scenario name, a .toml path (at most {MAX_PATH_CHARS} "
            f"characters) or a table, got {brief(value)}",
        )
    if origin is not None and not Path(value).is_absolute():
        local = origin.parent / value
        if local.exists():
            value = str(local)
    try:
        return load_scenario(value)
    except ScenarioError as err:
        raise CampaignError("scenario", f"{value}: {err}" if err.field else err.message) from None


def campaign_from_dict(data: dict[str, Any], origin: str | Path | None = None) -> Campaign:
    """Build and validate a :class:`Campaign` from a nested dict (as parsed from TOML).

    ``origin`` is the campaign file's path; a relative ``scenario`` path is looked up beside it.

    Raises
    ------
    CampaignError
        With a one-line message naming the key, for any invalid input.
    """
    origin = Path(origin) if origin is not None else None
    for key in data:
        if key not in _KEYS:
            raise CampaignError(key, f"unknown campaign key; allowed: {', '.join(_KEYS)}")
    name = data.get("name", origin.stem if origin is not None else "campaign")
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise CampaignError(key, f"must be a string, got {brief(value)}")
        if len(value) > MAX_TEXT_CHARS[key]:  # as a scenario's: they go into the same places
            most = MAX_TEXT_CHARS[key]
            raise CampaignError(key, f"must be at most {most} characters, got {len(value)}")
    seed = data.get("seed", 0)
    _check_int("seed", seed, 0, 2**63 - 1)
    if "seeds_per_point" not in data:
        raise CampaignError("seeds_per_point", "is required (runs per grid point, an integer >= 1)")
    spp = data["seeds_per_point"]
    _check_int("seeds_per_point", spp, 1, MAX_RUNS)
    metrics = _metrics(data.get("metrics", list(DEFAULT_METRICS)))
    thresholds = _thresholds(data.get("escape_thresholds_m", list(DEFAULT_ESCAPE_THRESHOLDS_M)))
    corridor = data.get("corridor_width_m")
    if corridor is not None:
        ok = isinstance(corridor, (int, float)) and not isinstance(corridor, bool)
        if not ok or not math.isfinite(corridor) or not 0 < corridor <= 1e6:
            raise CampaignError(
                "corridor_width_m", f"must be a width in metres, > 0 and <= 1e6, got {corridor!r}"
            )
        corridor = float(corridor)
    if "scenario" not in data:
        raise CampaignError("scenario", "is required (a built-in name, a .toml path or a table)")
    base = _resolve_base(data["scenario"], origin)

    # fixed overrides -> the base scenario
    fixed = _flatten(_table(data, "overrides"), where="overrides")
    base_dict = base.to_dict()
    for path in fixed:
        _check_path(base_dict, path, "overrides")
    try:
        base = base.with_overrides(fixed)
    except ScenarioError as err:
        field = f"overrides: {err.field}" if err.field else "overrides"
        raise CampaignError(field, err.message) from None
    base_dict = base.to_dict()

    grid = []
    for path, values in _flatten(_table(data, "grid"), where="grid").items():
        _check_path(base_dict, path, "grid")
        if not isinstance(values, list) or not values:
            raise CampaignError(
                f"grid.{path}", f"must be a non-empty list of values to sweep, got {brief(values)}"
            )
        if len(values) > MAX_POINTS:
            raise CampaignError(
                f"grid.{path}", f"has {len(values)} values; at most {MAX_POINTS} points are allowed"
            )
        grid.append((path, tuple(values)))
    cases = _cases(data.get("cases", []), base_dict, {p for p, _ in grid})

    n_points = max(len(cases), 1) * math.prod(len(v) for _, v in grid)
    if n_points > MAX_POINTS:
        raise CampaignError("grid", f"has {n_points} points; at most {MAX_POINTS} are allowed")
    if n_points * spp > MAX_RUNS:
        raise CampaignError(
            "seeds_per_point",
            f"{n_points} points x {spp} seeds = {n_points * spp} runs; at most {MAX_RUNS}",
        )
    points = []
    grid_paths = [p for p, _ in grid]
    for case in cases or [None]:
        for combo in itertools.product(*(v for _, v in grid)):
            overrides = dict(case.overrides) if case is not None else {}
            overrides.update(zip(grid_paths, combo, strict=True))
            i = len(points)
            label = case.label if case is not None else None
            try:
                sc = base.with_overrides(overrides)
            except ScenarioError as err:
                desc = GridPoint(i, label, overrides, base).describe()
                raise CampaignError("grid", f"point {i} ({desc}): {err}") from None
            points.append(GridPoint(i, label, overrides, sc))
    return Campaign(
        name=name,
        description=description,
        scenario=base,
        seed=seed,
        seeds_per_point=spp,
        metrics=metrics,
        escape_thresholds_m=thresholds,
        grid=tuple(grid),
        cases=tuple(cases),
        points=tuple(points),
        corridor_width_m=corridor,
    )


def _check_int(name: str, value: Any, lo: int, hi: int) -> None:
    try:
        check_int_range(name, value, lo, hi)
    except ScenarioError as err:
        raise CampaignError(err.field, err.message) from None


def _metrics(value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(m, str) for m in value):
        raise CampaignError("metrics", f"must be a list of metric names, got {brief(value)}")
    if len(value) > MAX_METRIC_NAMES:
        raise CampaignError(
            "metrics",
            f"lists {len(value)} names; at most {MAX_METRIC_NAMES} (there are {len(METRICS)})",
        )
    for m in value:
        if m not in METRICS:
            raise CampaignError(
                "metrics", f"unknown metric {brief(m)}; allowed: {', '.join(METRICS)}"
            )
    # end_reason is always kept: it says how each run ended.
    out = ["end_reason"] + [m for m in value if m != "end_reason"]
    return tuple(dict.fromkeys(out))


def _thresholds(value: Any) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise CampaignError(
            "escape_thresholds_m", f"must be a list of distances, got {brief(value)}"
        )
    if len(value) > MAX_THRESHOLDS:
        raise CampaignError(
            "escape_thresholds_m", f"has {len(value)} distances; at most {MAX_THRESHOLDS}"
        )
    out = []
    for i, v in enumerate(value):
        ok = isinstance(v, (int, float)) and not isinstance(v, bool)
        if not ok or not math.isfinite(v) or v <= 0:
            raise CampaignError(
                f"escape_thresholds_m[{i}]", f"must be a number > 0, got {brief(v)}"
            )
        out.append(float(v))
    return tuple(sorted(set(out)))


def _cases(value: Any, base_dict: dict[str, Any], grid_paths: set[str]) -> list[Case]:
    if not isinstance(value, list) or not all(isinstance(c, dict) for c in value):
        raise CampaignError("cases", "must be an array of tables ([[cases]] entries)")
    if len(value) > MAX_POINTS:
        raise CampaignError("cases", f"has {len(value)} cases; at most {MAX_POINTS} points")
    out = []
    labels = set()
    checked: set[str] = set()  # a path is checked once, however many cases set it
    for i, entry in enumerate(value):
        entry = dict(entry)
        label = entry.pop("label", f"case{i}")
        if not isinstance(label, str) or not label:
            raise CampaignError(
                f"cases[{i}].label", f"must be a non-empty string, got {brief(label)}"
            )
        if len(label) > MAX_TEXT_CHARS["name"]:  # a label names a point in reports and figures
            raise CampaignError(
                f"cases[{i}].label",
                f"must be at most {MAX_TEXT_CHARS['name']} characters, got {len(label)}",
            )
        if label in labels:
            raise CampaignError(f"cases[{i}].label", f"{label!r} is used by an earlier case")
        labels.add(label)
        overrides = _flatten(entry, where=f"cases[{i}]")
        for path in overrides:
            if path not in checked:
                _check_path(base_dict, path, f"cases[{i}]")
                checked.add(path)
            if path in grid_paths:
                raise CampaignError(
                    f"cases[{i}].{path}", "is also swept by [grid]; set it in one place only"
                )
        out.append(Case(label, tuple(overrides.items())))
    return out


# --------------------------------------------------------------------------------------------
# files


def _campaign_dir():
    return resources.files("quadnav") / "data" / "campaigns"


def builtin_campaigns() -> dict[str, str]:
    """Names of the shipped campaign files mapped to their descriptions."""
    out = {}
    for entry in sorted(_campaign_dir().iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[:-5]] = str(data.get("description", ""))
    return out


def load_campaign(name_or_path: str | Path) -> Campaign:
    """Load a campaign file by path, or a shipped campaign by name (``"outage-duration"``).

    Raises
    ------
    CampaignError
        With a one-line message naming the key, for any invalid input.
    """
    from ..fileio import MAX_TOML_BYTES, parse_toml, read_text

    if not isinstance(name_or_path, (str, Path)) or not str(name_or_path):
        raise CampaignError(
            "campaign", f"must be a shipped campaign's name or a .toml path, got {name_or_path!r}"
        )
    p = Path(name_or_path)
    origin: Path | None = p
    if p.suffix == ".toml" or p.exists():
        text = read_text(p, "campaign file", CampaignError, MAX_TOML_BYTES)
    else:
        entry = _campaign_dir() / f"{name_or_path}.toml"
        if not entry.is_file():
            names = ", ".join(builtin_campaigns()) or "none"
            raise CampaignError(
                "", f"no campaign named {str(name_or_path)!r}; built-in: {names} (or a .toml path)"
            )
        text = entry.read_text(encoding="utf-8")
        origin = None
    data = parse_toml(text, str(name_or_path), CampaignError)
    return campaign_from_dict(data, origin)
