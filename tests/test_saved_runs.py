"""Every run folder quadnav writes loads back (issue 26, item 4): ``reproduce`` writes the
full-rate log as Parquet by default, and :func:`quadnav.load_run` / :func:`quadnav.read_timeseries`
read it (or the CSV) back into the same result, metrics and figures included."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

import quadnav
from quadnav.analysis.saved import load_run, read_timeseries, write_timeseries
from quadnav.cli.main import build_parser
from quadnav.fileio import dumps_json


@pytest.fixture(scope="module")
def fig9():
    """fig9-multimode up to 10 s after its 5 s denial: accelerometer mode and events in it."""
    return quadnav.simulate(quadnav.load_scenario("fig9-multimode", {"physics.duration_s": 85.0}))


def _json(metrics: dict) -> dict:
    return json.loads(dumps_json(metrics))  # NaN as null, so that equal means equal


def _same_columns(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
        assert np.asarray(b[name]).dtype.kind == np.asarray(a[name]).dtype.kind, name


def test_parquet_reads_back_every_column_exactly(fig9, tmp_path):
    p = write_timeseries(fig9, tmp_path / "timeseries.parquet")
    _same_columns(fig9.columns(), read_timeseries(p))
    meta = pq.read_schema(p).metadata
    assert meta[b"quadnav.scenario"] == b"fig9-multimode"
    assert meta[b"quadnav.seed"] == str(fig9.seed).encode()
    # The writer's encoding is the point: well under the CSV's size for the same columns.
    csv = fig9.to_csv(tmp_path / "timeseries.csv")
    assert p.stat().st_size < 0.5 * csv.stat().st_size


def test_csv_reads_back_with_integer_columns(fig9, tmp_path):
    cols = read_timeseries(fig9.to_csv(tmp_path / "timeseries.csv"))
    ref = fig9.columns()
    assert list(cols) == list(ref)
    for name in ("mode", "satellites", "nis_dof"):
        assert cols[name].dtype == np.int64
        np.testing.assert_array_equal(cols[name], ref[name])
    np.testing.assert_allclose(cols["true_x_m"], ref["true_x_m"], rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_load_run_gives_back_the_flown_result(fig9, tmp_path, fmt):
    fig9.save(tmp_path, plots=False, timeseries="none")
    write_timeseries(fig9, tmp_path / f"timeseries.{fmt}")
    back = load_run(tmp_path)
    assert back.scenario == fig9.resolved_scenario() and back.seed == fig9.seed
    assert back.events == fig9.events and back.end_reason == fig9.end_reason
    flown, loaded = _json(fig9.metrics()), _json(back.metrics())
    if fmt == "parquet":
        assert loaded == flown  # full precision: the same numbers
    else:  # 12 significant digits
        assert loaded.keys() == flown.keys()
        for k, v in flown.items():
            if isinstance(v, float):
                assert math.isclose(loaded[k], v, rel_tol=1e-8, abs_tol=1e-9), k
            else:
                assert loaded[k] == v, k
    # and its figure is drawn again without flying
    fig = back.plot()
    assert fig.axes


def test_load_run_reads_the_folder_run_writes(fig9, tmp_path):
    """``quadnav run --timeseries parquet`` writes SimulationResult.to_parquet's encoding."""
    fig9.save(tmp_path, plots=False, timeseries="parquet")
    assert _json(load_run(tmp_path).metrics()) == _json(fig9.metrics())
    assert quadnav.load_run is load_run and quadnav.read_timeseries is read_timeseries


def test_unreadable_folders_and_files_are_one_line(fig9, tmp_path):
    with pytest.raises(quadnav.ScenarioError, match="does not exist or is not a folder"):
        load_run(tmp_path / "nothing")
    with pytest.raises(quadnav.ScenarioError, match="has no scenario.toml"):
        load_run(tmp_path)
    fig9.save(tmp_path, plots=False, timeseries="none")
    with pytest.raises(quadnav.ScenarioError, match="written with --timeseries none"):
        load_run(tmp_path)
    bad = tmp_path / "timeseries.parquet"
    bad.write_bytes(b"PAR1 not really")
    with pytest.raises(quadnav.ScenarioError, match="not a readable Parquet file") as err:
        load_run(tmp_path)
    assert "\n" not in str(err.value)
    bad.unlink()
    (tmp_path / "timeseries.csv").write_text("a,b\n1,x\n")
    with pytest.raises(quadnav.ScenarioError, match="not a quadnav CSV"):
        read_timeseries(tmp_path)
    (tmp_path / "metrics.json").write_text("[1, 2]")
    with pytest.raises(quadnav.ScenarioError, match="not a run's metrics.json"):
        load_run(tmp_path)


def test_run_and_reproduce_write_parquet_unless_asked_for_csv():
    """A new user found ``reproduce`` writing Parquet and ``run`` an 18.7 MB CSV (issue 26):
    both write Parquet by default now, and spell the option the same way."""
    parse = build_parser().parse_args
    for argv in (["reproduce", "-o", "o"], ["run", "fig7-gps", "-o", "o"]):
        assert parse(argv).timeseries == "parquet"
        assert parse([*argv, "--timeseries", "csv"]).timeseries == "csv"
