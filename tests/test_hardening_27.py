"""Issue 27, classes 3 to 7: no stored file trusted unverified, no input that grows work
without bound, no number that passes validation and crashes later, no user text read as markup,
one rule for the Python API's edges.

One test (or one parametrised family) per class; each failed before its fix (the docstrings say
how). The fault matrix flips bits in every kind of file quadnav stores.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from quadnav import ScenarioError
from quadnav.campaigns.spec import CampaignError, campaign_from_dict
from quadnav.cli.main import main

SHORT = (
    'name = "short"\n[physics]\nduration_s = 12.0\n[gps.denial]\nstart_s = 6.0\nduration_s = 2.0\n'
)


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("quadnav: error:") and "Traceback" not in err[0]
    return err[0]


def _flip(path: Path, data: bytes, pos: int) -> None:
    """Write ``data`` with one bit of byte ``pos`` flipped (which bit varies with ``pos``)."""
    b = bytearray(data)
    b[pos] ^= 1 << (pos % 8)
    path.write_bytes(bytes(b))


def _positions(n: int, count: int) -> range:
    """About ``count`` byte positions spread over a file of ``n`` bytes, first and last
    included (an odd stride, so that the flipped bit moves through all eight)."""
    step = max(1, n // count) | 1
    return range(0, n, step)


def _rows(table: pa.Table) -> str:
    """A table's content for comparison (``repr`` keeps NaN equal to NaN, unlike ``equals``)."""
    return repr(table.column_names) + repr(table.to_pylist())


# ============================================================================================
# 3. a corrupt stored result is trusted


@pytest.fixture(scope="module")
def _campaign_and_result(tmp_path_factory):
    """A finished two-run campaign (two parts, written in-process, no Dask) and one saved
    result with a Parquet time series, once per module."""
    from quadnav.campaigns.runner import Batch, RunTask, run_batch
    from quadnav.campaigns.storage import CampaignStore, rows_to_table
    from quadnav.sim.loop import simulate
    from quadnav.sim.scenarios import load_scenario

    base = tmp_path_factory.mktemp("store")
    scenario = base / "short.toml"
    scenario.write_text(SHORT)
    c = campaign_from_dict(
        {"name": "tiny", "scenario": str(scenario), "seeds_per_point": 2, "seed": 3}
    )
    out = base / "camp"
    with CampaignStore(out, c) as store:
        for i in range(2):
            batch = Batch(
                (RunTask(i, 0, c.seed_of(i)),),
                {0: c.points[0].scenario},
                c.metrics,
                c.escape_thresholds_m,
            )
            store.write_part(rows_to_table(c, run_batch(batch)["rows"], store.schema))
        store.finish()
    saved = base / "saved"
    simulate(load_scenario(scenario), seed=5).save(saved, plots=False, timeseries="parquet")
    return out, saved


@pytest.fixture
def store(_campaign_and_result, tmp_path):
    """A copy of the finished campaign folder that a test may damage."""
    out = tmp_path / "camp"
    shutil.copytree(_campaign_and_result[0], out)
    return out


def _load(out: Path):
    """What the report reads from ``out`` (parses campaign.toml: ~70 ms)."""
    from quadnav.campaigns.report import load_results

    res = load_results(out)
    return repr(sorted((k, repr(v.tolist())) for k, v in res.columns.items()))


def _reader(out: Path):
    """A function giving what the report reads from ``out``, as :func:`_load` does, but with
    the campaign's columns resolved once (~5 ms a read)."""
    from quadnav.campaigns import load_campaign
    from quadnav.campaigns.storage import read_runs, row_schema

    schema = row_schema(load_campaign(out / "campaign.toml"))
    return lambda: _rows(read_runs(out, schema)[0])


def _resume_done(out: Path) -> set[int]:
    from quadnav.campaigns import load_campaign
    from quadnav.campaigns.storage import CampaignStore

    with CampaignStore(out, load_campaign(out / "campaign.toml")) as s:
        return set(s.done)


def _parts(out: Path) -> list[Path]:
    return sorted((out / "runs").glob("part-*.parquet"))


@pytest.mark.parametrize("manifest", ["recorded", "lost"])
def test_no_bit_flip_in_a_part_is_trusted(store, manifest, capsys):
    """Before: 174 of 2,900 flips (every 7th byte) in an unfinished campaign's part read back
    with changed values (text that was not even UTF-8 among them), as resume read only the
    ``index`` column and nothing was checksummed. Now each flip is refused by the report with
    the repairing command's name, and that command sets the part aside. ``lost``: without the
    manifest's hashes, the page checksums and the campaign's columns still catch every one."""
    from quadnav.campaigns.report import load_results
    from quadnav.campaigns.storage import QUARANTINE_DIR, read_runs

    (store / "runs.parquet").unlink()  # an unfinished campaign: the parts are the data
    if manifest == "lost":
        (store / "manifest.json").unlink()
    read = _reader(store)
    good = read()
    part = _parts(store)[0]
    data = part.read_bytes()
    refused = 0
    for pos in _positions(len(data), 400):
        _flip(part, data, pos)
        try:
            got = read()
        except CampaignError as err:
            assert part.name in str(err) and "quadnav campaign" in str(err), str(err)
            refused += 1
            continue
        assert got == good, f"a flip at byte {pos} of {part.name} was read as data"
    n = len(_positions(len(data), 400))
    # with the hash every flip is refused; without it those in statistics are harmless
    assert refused == n if manifest == "recorded" else refused > n / 2
    # the command the message names sets a damaged part aside and recomputes its run
    _flip(part, data, len(data) // 3)
    with pytest.raises(CampaignError):
        load_results(store)
    assert _resume_done(store) == {1}
    assert not part.exists() and (store / "runs" / QUARANTINE_DIR / part.name).exists()
    assert part.name in capsys.readouterr().err
    assert read_runs(store)[0].column("index").to_pylist() == [1]


def test_bit_flips_in_runs_parquet_fall_back_to_the_parts(store):
    read = _reader(store)
    good = read()
    runs = store / "runs.parquet"
    data = runs.read_bytes()
    for pos in _positions(len(data), 150):
        _flip(runs, data, pos)
        assert read() == good, pos


def test_bit_flips_in_the_manifest_change_nothing(store, capsys):
    """A flip the JSON still parses (a digit of a hash or a count, a letter of the status)
    is caught by the manifest's own hash: it is then read as missing, never believed."""
    read = _reader(store)
    good = read()
    manifest = store / "manifest.json"
    data = manifest.read_bytes()
    for pos in _positions(len(data), 150):
        _flip(manifest, data, pos)
        assert read() == good, pos
    _flip(manifest, data, data.index(b'"quadnav"') + 13)  # a digit of the version
    assert _resume_done(store) == {0, 1}  # not "started with quadnav 0.1.1"


def test_bit_flips_in_campaign_toml_are_one_line(store, capsys):
    good = _load(store)
    toml = store / "campaign.toml"
    data = toml.read_bytes()
    for pos in _positions(len(data), 30):
        _flip(toml, data, pos)
        try:
            assert _load(store) == good
        except CampaignError as err:
            assert "\n" not in str(err)
    _flip(toml, data, data.index(b"seeds_per_point = 2") + 18)  # 2 -> 3: parses, other campaign
    assert main(["campaign-report", str(store)]) == 2
    assert "campaign.toml is not the campaign its runs were written for" in _one_line_error(capsys)


def test_a_forged_part_with_the_right_fingerprint_but_other_columns(store, capsys):
    """Before: a traceback (pyarrow's cast) in the report and in resume. (Without the
    manifest, whose hash would refuse the part first.)"""
    (store / "runs.parquet").unlink()
    (store / "manifest.json").unlink()
    part = _parts(store)[0]
    table = pq.read_table(part)
    forged = table.drop_columns(["seed"]).append_column("seed", pa.array(["x"]))
    pq.write_table(forged.replace_schema_metadata(table.schema.metadata), part)
    assert main(["campaign-report", str(store)]) == 2
    line = _one_line_error(capsys)
    assert part.name in line and "columns" in line and "quadnav campaign" in line
    assert _resume_done(store) == {1}


def test_bit_flips_in_a_saved_result(_campaign_and_result, tmp_path):
    """A saved result's files: the Parquet time series carries page checksums (a flipped value
    is refused by a reader that checks them), the scenario is text that loads or is refused in
    one line. Before: the time series had no page checksums, and flipped values were read."""
    from quadnav.sim.scenarios import load_scenario

    saved = tmp_path / "saved"
    shutil.copytree(_campaign_and_result[1], saved)
    series = saved / "timeseries.parquet"
    data = series.read_bytes()
    good = pq.read_table(series)
    pages_end = len(data) - 8 - int.from_bytes(data[-8:-4], "little")  # where the footer starts
    for pos in _positions(pages_end, 150):  # in the pages (the footer has no checksum)
        _flip(series, data, pos)
        try:
            got = pq.read_table(series, page_checksum_verification=True)
        except (OSError, pa.ArrowException):
            continue
        for a, b in zip(got.columns, good.columns, strict=True):
            assert np.array_equal(a.to_numpy(), b.to_numpy(), equal_nan=True), pos
    toml = saved / "scenario.toml"
    text = toml.read_bytes()
    for pos in _positions(len(text), 60):
        _flip(toml, text, pos)
        try:
            load_scenario(toml)
        except ScenarioError as err:
            assert "\n" not in str(err)


# ============================================================================================
# 4. work that grows without bound from a small input


def _scenario_paths(kind) -> list[str]:
    """Dotted paths of the scenario's fields whose type satisfies ``kind(type)``."""
    import dataclasses
    import typing

    from quadnav.sim.scenarios import Scenario

    out = []

    def walk(cls, prefix):
        for name, tp in typing.get_type_hints(cls).items():
            if dataclasses.is_dataclass(tp):
                walk(tp, f"{prefix}{name}.")
            elif kind(tp):
                out.append(prefix + name)

    walk(Scenario, "")
    return out


def _is_str(tp) -> bool:
    return tp is str


def _is_list(tp) -> bool:
    import typing

    args = typing.get_args(tp)
    return typing.get_origin(tp) is tuple and len(args) == 2 and args[1] is Ellipsis


@pytest.mark.parametrize("path", _scenario_paths(_is_str))
def test_every_string_of_a_scenario_has_a_limit(path):
    """Before: a 1 MB name was accepted (and a 4 s run took 154 s and 820 MB); a 1 MB choice
    was refused with the megabyte in the message."""
    import time

    from quadnav.sim.scenarios import MAX_CHOICE_CHARS, MAX_TEXT_CHARS, load_scenario

    most = MAX_TEXT_CHARS.get(path, MAX_CHOICE_CHARS)
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as err:
        load_scenario("fig7-gps", {path: "x" * 1_000_000})
    assert time.perf_counter() - t0 < 1.0
    assert err.value.field == path and f"at most {most} characters" in str(err.value)
    assert len(str(err.value)) < 200
    if path in MAX_TEXT_CHARS:  # free text: the limit itself is accepted
        assert getattr(load_scenario("fig7-gps", {path: "é" * most}), path) == "é" * most


@pytest.mark.parametrize("path", _scenario_paths(_is_list))
def test_every_list_of_a_scenario_has_a_limit(path):
    """Before: a list was read item by item whatever its length (a million waypoints)."""
    import time

    from quadnav.sim.scenarios import MAX_LIST_ITEMS, MAX_LIST_ITEMS_OF, load_scenario

    most = MAX_LIST_ITEMS_OF.get(path, MAX_LIST_ITEMS)
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=f"at most {most} items, got 1000000") as err:
        load_scenario("fig7-gps", {path: [[0.0]] * 1_000_000})
    assert err.value.field.startswith(path)
    assert time.perf_counter() - t0 < 2.0


@pytest.mark.slow
def test_a_scenario_at_every_maximum_loads_and_flies_and_plots_in_seconds(tmp_path):
    """The text at its limits, the most waypoints, buildings and bridges: loaded, flown and
    drawn (before: 1000 buildings and 1000 bridges were allowed and took 17 s to draw)."""
    import time

    from quadnav.sim.loop import simulate
    from quadnav.sim.scenarios import (
        MAX_LIST_ITEMS,
        MAX_LIST_ITEMS_OF,
        MAX_TEXT_CHARS,
        load_scenario,
    )

    n_b, n_d = MAX_LIST_ITEMS_OF["world.buildings"], MAX_LIST_ITEMS_OF["world.bridges"]
    over = {
        "name": "n" * MAX_TEXT_CHARS["name"],
        "description": "d" * MAX_TEXT_CHARS["description"],
        "physics.duration_s": 5.0,
        "world.buildings": [[10.0 * i, 10.0 * i + 5, 30.0, 35.0, 20.0] for i in range(n_b)],
        "world.bridges": [[10.0 * i, 10.0 * i + 5, -40.0, -35.0, 5.0, 6.0] for i in range(n_d)],
        "trajectory.waypoints_m": [[20.0 + 0.01 * i, 0.02 * i] for i in range(MAX_LIST_ITEMS)],
    }
    simulate(load_scenario("fig7-gps", {"physics.duration_s": 1.0}))  # compiled, not timed
    t0 = time.perf_counter()
    sc = load_scenario("fig7-gps", over)
    res = simulate(sc)
    t_fly = time.perf_counter() - t0
    t0 = time.perf_counter()
    res.save(tmp_path / "o")
    t_save = time.perf_counter() - t0
    assert load_scenario(tmp_path / "o" / "scenario.toml") == sc
    assert t_fly < 20.0 and t_save < 20.0, (t_fly, t_save)


def test_toml_files_beyond_their_limit_are_refused_before_parsing(tmp_path, capsys):
    """Before: a 16 MB scenario file was parsed (~16 s) before its list was refused."""
    import time

    from quadnav.fileio import MAX_TOML_BYTES

    big = tmp_path / "big.toml"
    big.write_text('name = "big"\ndescription = "' + "x" * MAX_TOML_BYTES + '"\n')
    out = ["--out", str(tmp_path / "o")]
    for argv in (["validate", str(big)], ["campaign", str(big), *out, "--dry-run"]):
        t0 = time.perf_counter()
        assert main(argv) == 2
        assert time.perf_counter() - t0 < 1.0
        assert "MB are read" in _one_line_error(capsys)


@pytest.mark.parametrize("where", ["scenario file", "campaign file", "API"])
def test_integers_beyond_64_bits_are_one_line(where, tmp_path, capsys):
    """Before: a literal of more than 4,300 digits was a ValueError traceback (Python's limit
    on int-to-text), in the TOML parser and in the scenario's own error message."""
    from quadnav.sim.scenarios import load_scenario

    huge = "9" * 5000
    if where == "API":
        for path in ("physics.duration_s", "seed", "physics.rate_hz"):
            with pytest.raises(ScenarioError, match="digits") as err:
                load_scenario("fig7-gps", {path: 10**5000})
            assert len(str(err.value)) < 200
        return
    p = tmp_path / "x.toml"
    if where == "scenario file":
        p.write_text(f"seed = {huge}\n")
        assert main(["validate", str(p)]) == 2
    else:
        p.write_text(f'scenario = "fig7-gps"\nseeds_per_point = {huge}\n')
        assert main(["campaign", str(p), "--out", str(tmp_path / "o"), "--dry-run"]) == 2
    assert "integer too long" in _one_line_error(capsys)


def _grid_file(path: Path, n_a: int, n_b: int) -> Path:
    a = ", ".join(str(1.0 + 0.01 * i) for i in range(n_a))
    b = ", ".join(str(0.5 + 0.01 * i) for i in range(n_b))
    path.write_text(
        'scenario = "fig9-multimode"\nseeds_per_point = 1\n[grid]\n'
        f'"gps.denial.duration_s" = [{a}]\n"wind.airspeed_mps" = [{b}]\n'
    )
    return path


def test_campaign_loading_costs_well_under_a_millisecond_a_point(tmp_path):
    """Before: 6 ms a point (a whole scenario rebuilt through a dict, every annotation
    evaluated anew), so the allowed maximum took about ten minutes to load."""
    import time

    from quadnav.campaigns import load_campaign

    f = _grid_file(tmp_path / "g.toml", 50, 40)
    t0 = time.perf_counter()
    c = load_campaign(f)
    per_point = (time.perf_counter() - t0) / c.n_points
    assert c.n_points == 2000 and per_point < 1e-3, per_point


def test_fast_overrides_equal_the_full_round_trip():
    """Grid points are built by replacing fields in place: the same scenarios, and the same
    errors, as setting the fields in the dict and loading it."""
    from quadnav.sim.scenarios import load_scenario, scenario_from_dict, set_dotted

    base = load_scenario("fig9-multimode")
    cases = [
        {"gps.denial.duration_s": 7, "wind.airspeed_mps": 3},
        {"imu.preset": "mpu6000", "estimator.strategy": "fused-ukf"},
        {"trajectory.waypoints_m": [[1, 2], [3, 4]], "seed": np.int64(4)},
        {"gps.denial": {"start_s": 80}},  # a table: the full path
        {"modes.strategy": "multimode"},  # an earlier name
        {"gps.rate_hz": 7},  # refused
        {"wind.turbulence": "dryden", "wind.wind_speed_20ft_mps": 1e-300},
    ]
    for over in cases:
        data = base.to_dict()
        try:
            for k, v in over.items():
                set_dotted(data, k.replace("modes.strategy", "modes.selector"), v)
            want = scenario_from_dict(data)
        except ScenarioError as err:
            want = str(err)
        try:
            with pytest.warns() if "modes.strategy" in over else _nothing():
                got = base.with_overrides(over)
        except ScenarioError as err:
            got = str(err)
        assert got == want, over


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["grid", "cases"])
def test_a_campaign_at_the_most_points_loads_stores_and_resumes_in_seconds(shape, tmp_path):
    """MAX_POINTS as a grid and as [[cases]] (the largest resolved campaign.toml): loading,
    opening its folder (the row schema, the fingerprint) and loading the resolved file back.
    Before: ~10 min to load 100,000 points; row_schema walked every case once per point
    (114 s for 20,000 cases)."""
    import time

    from quadnav.campaigns import load_campaign
    from quadnav.campaigns.spec import MAX_POINTS
    from quadnav.campaigns.storage import CampaignStore

    f = tmp_path / "c.toml"
    if shape == "grid":
        _grid_file(f, MAX_POINTS // 100, 100)
    else:
        f.write_text(
            'scenario = "fig9-multimode"\nseeds_per_point = 1\n'
            + "".join(
                f'[[cases]]\nlabel = "c{i}"\n"gps.denial.duration_s" = {1 + i * 0.001}\n'
                for i in range(MAX_POINTS)
            )
        )
    # The process's CPU time, not the wall clock: on a shared machine the wall time of this
    # work varied from 12 to 47 s; the regression it guards against took ~600 s.
    t0 = time.process_time()
    c = load_campaign(f)
    with CampaignStore(tmp_path / "o", c):
        pass
    again = load_campaign(tmp_path / "o" / "campaign.toml")
    with CampaignStore(tmp_path / "o", again):
        pass
    took = time.process_time() - t0
    assert c.n_points == MAX_POINTS and again.fingerprint() == c.fingerprint()
    assert took < 60.0, took  # ~12 s of CPU


# ============================================================================================
# 6. text that breaks a writer

TEX = r"$\frobnicate{x}$ _under"  # an even count of $: mathtext


def test_a_scenario_name_with_tex_is_drawn_as_text(tmp_path):
    """Before: matplotlib parsed the name as mathtext and savefig raised (flight.png)."""
    from quadnav.sim.loop import simulate
    from quadnav.sim.scenarios import load_scenario

    res = simulate(load_scenario("fig7-gps", {"physics.duration_s": 3.0, "name": TEX}))
    paths = res.save(tmp_path / "o", timeseries="none")
    assert (tmp_path / "o" / "flight.png") in paths
    fig = res.plot()
    assert fig.get_suptitle() == TEX.replace("$", r"\$")
    assert load_scenario(tmp_path / "o" / "scenario.toml").name == TEX


def test_a_campaign_name_and_case_label_with_tex_are_drawn_as_text(tmp_path, capsys):
    """Before: ``campaign-report`` crashed in matplotlib on the campaign's name."""
    from quadnav.campaigns.runner import Batch, RunTask, run_batch
    from quadnav.campaigns.storage import CampaignStore, rows_to_table

    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT.replace("12.0", "8.0", 1))
    c = campaign_from_dict(
        {
            "name": TEX,
            "scenario": str(scenario),
            "seeds_per_point": 1,
            "corridor_width_m": 5.0,
            "cases": [
                {"label": TEX, "gps.denial.duration_s": 1.0},
                {"label": "_b$", "gps.denial.duration_s": 2.0},
            ],
        }
    )
    with CampaignStore(tmp_path / "camp", c) as store:
        for i in range(c.n_runs):
            p = c.point_of(i)
            batch = Batch(
                (RunTask(i, p, c.seed_of(i)),),
                {p: c.points[p].scenario},
                c.metrics,
                c.escape_thresholds_m,
                c.corridor_width_m,
            )
            store.write_part(rows_to_table(c, run_batch(batch)["rows"], store.schema))
        store.finish()
    assert main(["campaign-report", str(tmp_path / "camp"), "--out", str(tmp_path / "r")]) == 0
    pngs = sorted(p.name for p in (tmp_path / "r").glob("*.png"))
    assert pngs, capsys.readouterr().err


# ============================================================================================
# 5. numbers that pass validation and crash later


def _float_paths() -> list[str]:
    return _scenario_paths(lambda tp: tp is float or str(tp) == "float | None")


@pytest.mark.parametrize("value", [1e-300, -1e-300, 1e-101, 2e100])
def test_tiny_and_huge_numbers_are_refused_for_every_float_field(value):
    """Before: 136 fields took 1e-300 or 1e100 (a mass of 1e-300 kg crashed the 3-D plot and
    the tlog writer; a Dryden W20 of 1e-300 m/s crashed the wind's set-up)."""
    from quadnav.sim.scenarios import load_scenario

    base = load_scenario("fig9-multimode")
    accepted = []
    for path in _float_paths():
        try:
            base.with_overrides({path: value})
        except ScenarioError as err:
            assert err.field.startswith(path.rsplit(".", 1)[0]), (path, str(err))
            continue
        accepted.append(path)
    assert accepted == []


def test_every_bound_names_a_field_and_refuses_beyond_it():
    from quadnav.sim.bounds import BOUNDS
    from quadnav.sim.scenarios import load_scenario

    paths = set(_float_paths())
    base = load_scenario("fig9-multimode")
    for path, (lo, hi, why) in BOUNDS.items():
        assert path in paths and why, path
        for bad in (lo - max(1.0, abs(lo)), hi * 2 + 1):
            with pytest.raises(ScenarioError, match=path.replace(".", r"\.")):
                base.with_overrides({path: bad})


def _diverged(res, kind: str):
    """``res`` with the second half of its positions, estimates and the rest gone to 1e300,
    infinity or NaN, as a flight that diverged faster than its end was detected."""
    import dataclasses

    val = {"huge": 1e300, "inf": np.inf, "nan": np.nan}[kind]
    arrays = {}
    for name in ("state", "estimate", "reference", "motor_speeds", "inputs", "covariance_diag"):
        a = getattr(res, name).copy()
        a[len(a) // 2 :] = val
        arrays[name] = a
    return dataclasses.replace(res, **arrays, end_reason="nonfinite_state")


@pytest.fixture(scope="module")
def _short_result():
    from quadnav.sim.loop import simulate
    from quadnav.sim.scenarios import load_scenario

    return simulate(load_scenario("fig7-gps", {"physics.duration_s": 3.0}))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["huge", "inf", "nan"])
def test_every_writer_writes_a_diverged_flight_that_loads_back(_short_result, kind, tmp_path):
    """Before: 1e300 made the 3-D plot singular (LinAlgError, so also ``save``) and the tlog
    writer overflow packing a float32; infinity and NaN overflowed its int32 fields."""
    from pymavlink import mavutil
    from pyulog import ULog

    from quadnav.analysis.report import report_available, write_report

    res = _diverged(_short_result, kind)
    paths = res.save(tmp_path / "o", timeseries="parquet")
    assert (tmp_path / "o" / "flight.png") in paths
    assert pq.read_table(tmp_path / "o" / "timeseries.parquet", page_checksum_verification=True)
    json.loads((tmp_path / "o" / "metrics.json").read_text())
    res.to_csv(tmp_path / "t.csv")
    assert np.genfromtxt(tmp_path / "t.csv", delimiter=",", skip_header=1).shape[0] == len(res.time)
    conn = mavutil.mavlink_connection(str(res.to_tlog(tmp_path / "t.tlog")))
    n = 0
    while conn.recv_match() is not None:
        n += 1
    conn.close()
    assert n > 50  # every message read back (the writer samples the log at 4 Hz)
    assert ULog(str(res.to_ulog(tmp_path / "t.ulg"))).data_list
    if report_available():
        assert write_report(res, tmp_path / "r.html").stat().st_size > 0


@pytest.mark.slow
@pytest.mark.parametrize(
    "over",
    [
        {"vehicle.mass_kg": 0.01},  # thrust-to-weight of ~500: a rocket
        {"vehicle.inertia_xx_kgm2": 1e-7, "vehicle.inertia_yy_kgm2": 1e-7},
        {"control.kp_roll": 1e4, "control.kd_roll": 1e4},
        {"wind.turbulence": "dryden", "wind.wind_speed_20ft_mps": 1e-100},
        {"estimator.initial_position_std_m": 1e6, "estimator.process_noise_pos": 1e-100},
    ],
)
def test_the_extremes_that_pass_validation_fly_and_write(over, tmp_path):
    from quadnav.sim.loop import simulate
    from quadnav.sim.scenarios import load_scenario

    res = simulate(load_scenario("fig7-gps", {"physics.duration_s": 4.0, **over}))
    res.save(tmp_path / "o", timeseries="parquet")
    res.to_tlog(tmp_path / "t.tlog")
    res.to_ulog(tmp_path / "t.ulg")


# ============================================================================================
# 7. the Python API's edges


def test_a_seed_simulate_accepts_is_saved_and_replayed(tmp_path):
    """Before: ``simulate(sc, seed=2**64)`` flew and then ``save()`` refused the seed."""
    import quadnav
    from quadnav.sim.scenarios import load_scenario

    sc = load_scenario("fig7-gps", {"physics.duration_s": 2.0})
    for bad in (2**64, 2**63, -1, 1.5, "3", True):
        with pytest.raises(ScenarioError, match="^seed: "):
            quadnav.simulate(sc, seed=bad)
    res = quadnav.simulate(sc, seed=np.uint64(2**63 - 1))
    res.save(tmp_path / "o", plots=False)
    again = quadnav.simulate(load_scenario(tmp_path / "o" / "scenario.toml"))
    assert again.seed == 2**63 - 1 and np.array_equal(again.state, res.state)


@pytest.fixture(scope="module")
def _env():
    gym = pytest.importorskip("gymnasium")
    import quadnav.gym  # noqa: F401

    env = gym.make("quadnav/GNSSDenied-v0", scenario="fig7-gps").unwrapped
    yield env
    env.close()


def test_the_gym_env_takes_the_seeds_simulate_takes(_env, tmp_path):
    """Before: ``reset(seed=2**64)`` flew a seed no result can save."""
    for bad in (2**64, -1, 1.5):
        with pytest.raises(ScenarioError, match="^seed: "):
            _env.reset(seed=bad)
    _env.reset(seed=2**63 - 1)
    _env.step(np.zeros(4, dtype=np.float32))
    res = _env.result()
    res.save(tmp_path / "o", plots=False)
    assert res.seed == 2**63 - 1


def test_the_gym_env_result_before_a_step_and_odd_actions(_env):
    """Before: ``result()`` right after ``reset()`` gave a result whose ``metrics()`` and
    ``save()`` raised IndexError; a (2, 2) action was read as a 4-vector."""
    _env.reset(seed=1)
    with pytest.raises(RuntimeError, match="call step"):
        _env.result()
    for bad in (np.zeros((2, 2)), np.zeros(3), [[0, 0, 0, 0]], ["a", "b", "c", "d"], None):
        with pytest.raises(ScenarioError, match="^action: "):
            _env.step(bad)
    _env.step([0.0, 0.0, 0.0, 0.0])
    assert _env.result().metrics()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"action_rate_hz": "10"},
        {"max_speed_mps": None},
        {"distance_cap_m": [1.0]},
        {"max_lead_m": True},
        {"autopilot": "yes"},
        {"max_climb_mps": 10**400},
    ],
)
def test_the_gym_env_constructor_names_a_bad_argument(kwargs):
    """Before: a string rate was a TypeError from the arithmetic."""
    pytest.importorskip("gymnasium")
    from quadnav.gym.env import GNSSDeniedEnv

    with pytest.raises(ScenarioError, match=f"^{next(iter(kwargs))}: "):
        GNSSDeniedEnv("fig7-gps", **kwargs)
