"""Issue 27, classes 3 to 7: no stored file trusted unverified, no input that grows work
without bound, no number that passes validation and crashes later, no user text read as markup,
one rule for the Python API's edges.

One test (or one parametrised family) per class; each failed before its fix (the docstrings say
how). The fault matrix flips bits in every kind of file quadnav stores.
"""

from __future__ import annotations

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
