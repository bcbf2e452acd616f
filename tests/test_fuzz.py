"""Fuzzing the paths a user reaches without flying: scenario and campaign files through
``validate`` and ``campaign --dry-run``, and argument lists through the parser.

Whatever is generated, the command ends with status 0 or 2, a failure is one ``quadnav:
error:`` line, nothing escapes as an exception (hypothesis would report a traceback), nothing
hangs (each example is bounded by its deadline), and any JSON quadnav writes is strict.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadnav.cli.main import UsageError, build_parser, main
from quadnav.fileio import dumps_json, dumps_toml
from quadnav.sim.scenarios import Scenario

#: Several hundred generated cases, about 30 s: in the full suite, not the quick subset.
pytestmark = pytest.mark.slow


def _fuzz(n: int):
    return settings(
        max_examples=n,
        deadline=5000,  # ms per example: a hang fails the test instead of stalling it
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )


FUZZ = settings(
    max_examples=200,
    deadline=5000,  # ms per example: a hang fails the test instead of stalling it
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

_FIELDS = Scenario().to_dict()
_PATHS = []


def _collect(table, prefix=""):
    for k, v in table.items():
        p = f"{prefix}.{k}" if prefix else k
        _PATHS.append(p)
        if isinstance(v, dict):
            _collect(v, p)


_collect(_FIELDS)

_TEXT = st.text(st.characters(exclude_categories=("Cs",)), max_size=20)
#: Text past every limit (a name of 1 MB once slowed a run 40-fold; 100 KB here keeps the
#: examples quick), markup for the figures.
_LONG_TEXT = st.sampled_from(["x" * 201, "é" * 4001, "y" * 100_000, r"$\frobnicate{x}$", "_"])
#: Integers past 64 bits and past a float's range (10**5000, past Python's int-to-text limit,
#: has its own test in test_hardening_27.py: hypothesis cannot print it).
_BIG_INT = st.one_of(
    st.integers(-(2**70), 2**70), st.sampled_from([2**63, 2**64, -(2**63) - 1, 10**400])
)
#: The smallest and largest floats, subnormal ones, and those just past the limits.
_EXTREME_FLOAT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e-90, max_value=1e-90),  # tiny, subnormal, signed zeros
    st.sampled_from([5e-324, -5e-324, 1e-300, 1e-101, 1e-100, 1e100, 1.0000001e100, 1e300]),
)
_NUMBER = st.one_of(
    st.integers(-(10**20), 10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 0.0, -1, 1e-300, 1e300, 1e6, 2**63, 0.5]),
    _BIG_INT,
    _EXTREME_FLOAT,
)
_VALUE = st.recursive(
    st.one_of(
        _NUMBER,
        st.booleans(),
        _TEXT,
        _LONG_TEXT,
        st.sampled_from(["paper", "strapdown", "multimode"]),
    ),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(_TEXT, inner, max_size=3)),
    max_leaves=8,
)
#: Scenario-like tables: real field paths with values of any type, plus unknown keys.
_SCENARIO = st.dictionaries(
    st.one_of(st.sampled_from(_PATHS), _TEXT.filter(bool)), _VALUE, max_size=6
)


def _nest(flat: dict) -> dict:
    """Dotted paths -> nested tables (a path clashing with a value stays a quoted key)."""
    out: dict = {}
    for path, value in flat.items():
        node = out
        parts = path.split(".")
        for key in parts[:-1]:
            nxt = node.setdefault(key, {})
            if not isinstance(nxt, dict):
                node = None
                break
            node = nxt
        if node is None or parts[-1] in node:
            out[path] = value
        else:
            node[parts[-1]] = value
    return out


def _toml_text(data: dict) -> str:
    try:
        return dumps_toml(data)
    except (TypeError, ValueError):  # lists mixing tables and scalars: write them as text
        return "\n".join(f'"{k!s}" = {json.dumps(str(v))}' for k, v in data.items())


def _check_outcome(code: int, err: str) -> None:
    assert code in (0, 2), (code, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("quadnav: error:"), err
    assert "Traceback" not in err


@FUZZ
@given(
    data=_SCENARIO,
    mutate=st.one_of(st.none(), st.binary(max_size=8)),
    where=st.integers(0, 400),
)
def test_validate_generated_scenario_files(data, mutate, where, capsys):
    text = _toml_text(_nest(data)).encode("utf-8")
    if mutate is not None:  # a few raw bytes anywhere: broken UTF-8, control characters
        text = text[:where] + mutate + text[where:]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.toml"
        path.write_bytes(text)
        code = main(["validate", str(path)])
    _check_outcome(code, capsys.readouterr().err)


@_fuzz(100)
@given(
    grid=st.dictionaries(st.sampled_from(_PATHS), st.lists(_VALUE, max_size=3), max_size=3),
    overrides=_SCENARIO,
    spp=st.one_of(st.integers(-2, 5), _VALUE),
    quoted=st.booleans(),
)
def test_campaign_dry_run_on_generated_campaign_files(grid, overrides, spp, quoted, capsys):
    data = {"scenario": "fig9-multimode", "seeds_per_point": spp, "overrides": _nest(overrides)}
    data["grid"] = dict(grid) if quoted else _nest(grid)  # quoted dotted keys or nested tables
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "c.toml"
        path.write_text(_toml_text(data), encoding="utf-8")
        code = main(["campaign", str(path), "--out", str(Path(d) / "o"), "--dry-run"])
        assert not (Path(d) / "o").exists()
    _check_outcome(code, capsys.readouterr().err)


_WORDS = st.sampled_from(
    [
        "run",
        "reproduce",
        "compare",
        "consistency",
        "scenarios",
        "validate",
        "campaign",
        "campaign-report",
        "--out",
        "--seed",
        "--seeds",
        "--no-plots",
        "--force",
        "--strategies",
        "--set",
        "--confidence",
        "--workers",
        "--scheduler",
        "--batch-size",
        "--threshold",
        "--dry-run",
        "fig9-multimode",
        "-1",
        "0",
        "1e9",
        "nan",
        "",
        "=",
        "a=b",
        "gps.rate_hz=5",
        "paper-switching,fused-ukf",
        "tcp://",
        "--tls-ca-file",
        "--tls-cert",
        "--tls-key",
        "tls://127.0.0.1:1",
        "/dev/zero",
    ]
)


@FUZZ
@given(argv=st.lists(st.one_of(_WORDS, _TEXT), max_size=8))
def test_argument_lists_parse_or_give_one_usage_line(argv):
    """The parser alone (no command runs): a namespace, or one UsageError line."""
    try:
        build_parser().parse_args(argv)
    except UsageError as err:
        assert "\n" not in str(err)
    except SystemExit as exit_:  # --help / --version print and exit 0
        assert exit_.code == 0


@_fuzz(120)
@given(
    argv=st.lists(st.one_of(_WORDS, _TEXT), max_size=6),
    command=st.sampled_from(["validate", "campaign", "campaign-report", "scenarios"]),
)
def test_commands_that_fly_nothing_end_in_one_line(argv, command, capsys):
    """validate, campaign --dry-run, campaign-report and scenarios on generated arguments."""
    full = [command, *argv]
    if command == "campaign":
        full.append("--dry-run")
    try:
        code = main(full)
    except SystemExit as exit_:  # --help / --version
        code = exit_.code
    assert not any(Path.cwd().iterdir())  # none of these writes anything
    _check_outcome(code, capsys.readouterr().err)


_JSONISH = st.recursive(
    st.one_of(st.floats(), st.integers(), st.booleans(), st.none(), _TEXT),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(_TEXT, inner, max_size=4)),
    max_leaves=20,
)


@FUZZ
@given(_JSONISH)
def test_written_json_is_always_strict(data):
    def refuse(token):
        raise AssertionError(f"non-strict token {token}")

    back = json.loads(dumps_json(data), parse_constant=refuse)

    def same(a, b):
        if isinstance(a, float) and not math.isfinite(a):
            return b is None
        if isinstance(a, dict):
            return set(a) == set(b) and all(same(a[k], b[k]) for k in a)
        if isinstance(a, (list, tuple)):
            return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
        return a == b

    assert same(data, back)


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # generated relative paths land in a throw-away folder


def _numeric_paths() -> list[str]:
    import dataclasses
    import typing

    out = []

    def walk(cls, prefix):
        for name, tp in typing.get_type_hints(cls).items():
            if dataclasses.is_dataclass(tp):
                walk(tp, f"{prefix}{name}.")
            elif tp in (int, float) or str(tp) in ("float | None", "int | None"):
                out.append(prefix + name)

    walk(Scenario, "")
    return out


_NUMERIC_PATHS = _numeric_paths()


@_fuzz(300)
@given(
    overrides=st.dictionaries(
        st.sampled_from(_NUMERIC_PATHS), st.one_of(_BIG_INT, _EXTREME_FLOAT), max_size=3
    )
)
def test_every_numeric_field_on_tiny_huge_and_big_values(overrides):
    """Each numeric field with the extremes: one short ScenarioError naming a field, or a
    scenario that writes and loads back equal (what validate accepts is saved)."""
    import tomllib

    from quadnav import ScenarioError
    from quadnav.sim.scenarios import load_scenario, scenario_from_dict

    try:
        sc = load_scenario("fig7-gps", overrides)
    except ScenarioError as err:
        assert "\n" not in str(err) and len(str(err)) < 400
        return
    assert scenario_from_dict(tomllib.loads(sc.to_toml())) == sc


@pytest.fixture(scope="module")
def _flown():
    from quadnav.sim.loop import simulate
    from quadnav.sim.scenarios import load_scenario

    return simulate(load_scenario("fig7-gps", {"physics.duration_s": 2.0}))


@settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    data=st.data(),
    value=st.one_of(_EXTREME_FLOAT, st.sampled_from([1e300, -1e300, math.inf, math.nan])),
)
def test_the_writers_on_a_flight_gone_wrong(_flown, data, value):
    """Samples of the state, estimate and motor speeds replaced by an extreme value at
    random: every writer writes a file that loads back (issue 27, class 5)."""
    import dataclasses

    import pyarrow.parquet as pq
    from pymavlink import mavutil
    from pyulog import ULog

    arrays = {}
    for name in ("state", "estimate", "motor_speeds", "covariance_diag"):
        a = getattr(_flown, name).copy()
        start = data.draw(st.integers(0, len(a) - 1), label=f"{name} from")
        a[start:] = value
        arrays[name] = a
    res = dataclasses.replace(_flown, **arrays)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d)
        res.save(out / "o", timeseries="parquet")
        pq.read_table(out / "o" / "timeseries.parquet", page_checksum_verification=True)
        json.loads((out / "o" / "metrics.json").read_text())
        conn = mavutil.mavlink_connection(str(res.to_tlog(out / "t.tlog")))
        while conn.recv_match() is not None:
            pass
        conn.close()
        ULog(str(res.to_ulog(out / "t.ulg")))
