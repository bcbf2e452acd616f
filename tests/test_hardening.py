"""Issue 11: no traceback, no hang, no silent loss on any input, path or fault.

One test (or one parametrised family) per class of failure; each failed before its fix.
"""

from __future__ import annotations

import json
import math
import os
import stat
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import quadnav
from quadnav import ScenarioError
from quadnav.campaigns.spec import CampaignError, campaign_from_dict
from quadnav.cli.main import main
from quadnav.cli.output import MARKER, OutputError, OutputFolder
from quadnav.fileio import dumps_json, dumps_toml
from quadnav.sim.scenarios import load_scenario, scenario_from_dict

SHORT = (
    'name = "short"\n[physics]\nduration_s = 12.0\n[gps.denial]\nstart_s = 6.0\nduration_s = 2.0\n'
)


@pytest.fixture
def short_file(tmp_path):
    p = tmp_path / "short.toml"
    p.write_text(SHORT)
    return p


def _strict_json(text: str):
    def refuse(token):
        raise ValueError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("quadnav: error:") and "Traceback" not in err[0]
    return err[0]


# ============================================================================================
# 1. wrong results and stranded data


@pytest.mark.slow
def test_rerun_into_an_output_folder_replaces_it_whole(short_file, tmp_path):
    """A run without plots after one with plots left the old flight.png beside new metrics."""
    out = tmp_path / "out"
    assert main(["run", str(short_file), "--out", str(out), "--seed", "1"]) == 0
    assert (out / "flight.png").exists()
    assert main(["run", str(short_file), "--out", str(out), "--seed", "2", "--no-plots"]) == 0
    assert not (out / "flight.png").exists()
    assert json.loads((out / "metrics.json").read_text())["seed"] == 2
    from quadnav.analysis.report import report_available

    html = ["report.html", "plotly.min.js"] if report_available() else []
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [MARKER, "metrics.json", "scenario.toml", "timeseries.parquet", *html]
    )
    assert not list(tmp_path.glob(".quadnav-*"))


def test_output_folder_helper_replaces_nested_folders_whole(tmp_path):
    """reproduce moved a new experiment folder *inside* the old one (shutil.move into a dir)."""
    out = tmp_path / "repro"
    with OutputFolder(out, "reproduce") as tmp:
        (tmp / "fig9-multimode").mkdir()
        (tmp / "fig9-multimode" / "metrics.json").write_text('{"seed": 1}')
        (tmp / "old-only.txt").write_text("x")
    with OutputFolder(out, "reproduce") as tmp:
        (tmp / "fig9-multimode").mkdir()
        (tmp / "fig9-multimode" / "metrics.json").write_text('{"seed": 2}')
    assert json.loads((out / "fig9-multimode" / "metrics.json").read_text()) == {"seed": 2}
    assert not (out / "fig9-multimode" / "fig9-multimode").exists()
    assert not (out / "old-only.txt").exists()
    assert _strict_json((out / MARKER).read_text())["command"] == "reproduce"


def test_a_failed_command_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out, "run") as tmp:
        (tmp / "metrics.json").write_text("old")
    with pytest.raises(RuntimeError), OutputFolder(out, "run") as tmp:
        (tmp / "metrics.json").write_text("new")
        raise RuntimeError("the run failed")
    assert (out / "metrics.json").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_a_folder_quadnav_did_not_write_is_refused_unless_force(short_file, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert main(["run", str(short_file), "--out", str(out)]) == 2
    assert "--force" in _one_line_error(capsys)
    assert (out / "thesis.tex").read_text() == "precious"
    assert main(["run", str(short_file), "--out", str(out), "--force", "--no-plots"]) == 0
    assert not (out / "thesis.tex").exists() and (out / "metrics.json").exists()
    (out / "notes.txt").write_text("added to quadnav's folder later")  # not in its marker
    assert main(["run", str(short_file), "--out", str(out), "--no-plots"]) == 2
    assert "--force" in _one_line_error(capsys)
    assert (out / "notes.txt").exists()


def test_an_empty_folder_is_used_and_stale_staging_folders_are_removed(short_file, tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    stale = tmp_path / ".quadnav-999999999-abc"  # left by a killed quadnav (no such process)
    stale.mkdir()
    (stale / "metrics.json").write_text("{}")
    alive = tmp_path / f".quadnav-{os.getpid()}-abc"  # a staging folder of a running process
    alive.mkdir()
    assert main(["run", str(short_file), "--out", str(out), "--no-plots"]) == 0
    assert (out / "metrics.json").exists()
    assert not stale.exists() and alive.exists()


@pytest.mark.slow
def test_a_run_killed_with_sigkill_leaves_a_staging_folder_the_next_run_removes(
    short_file, tmp_path
):
    """SIGKILL during `run` left a .quadnav-* folder beside --out for good."""
    import signal
    import time

    long_file = tmp_path / "long.toml"
    long_file.write_text(SHORT.replace("duration_s = 12.0", "duration_s = 600.0", 1))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "quadnav", "run", str(long_file), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--no-plots"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 120
        staging: list[Path] = []
        while not staging and proc.poll() is None and time.monotonic() < deadline:
            staging = list(tmp_path.glob(f".quadnav-{proc.pid}-*"))
            time.sleep(0.01)
        assert staging, "the run ended (or never started) before its staging folder was seen"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert staging[0].is_dir() and not out.exists()  # what SIGKILL leaves behind
    assert main(["run", str(short_file), "--out", str(out), "--no-plots"]) == 0
    assert not staging[0].exists()
    assert not list(tmp_path.glob(".quadnav-*")) and (out / "metrics.json").exists()


def test_api_override_of_a_table_merges_into_it():
    """{"gps.denial": {"start_s": 80}} reset duration_s to 0: the denial disappeared."""
    sc = load_scenario("fig9-multimode")
    merged = sc.with_overrides({"gps.denial": {"start_s": 80}})
    assert (
        merged.gps.denial.start_s == 80 and merged.gps.denial.duration_s == sc.gps.denial.duration_s
    )
    assert load_scenario("fig9-multimode", {"gps": {"denial": {"start_s": 80}}}) == merged
    with pytest.raises(ScenarioError, match="gps.denial.start_s: is given twice"):
        sc.with_overrides({"gps.denial.start_s": 1, "gps.denial": {"start_s": 2}})
    with pytest.raises(ScenarioError, match="gps.denial.bogus: unknown field"):
        sc.with_overrides({"gps.denial": {"bogus": 1}})


DUPLICATE_GRID = """\
seeds_per_point = 1
scenario = "fig9-multimode"
[grid]
"gps.denial.duration_s" = [5, 10]
gps.denial.duration_s = [20, 40]
"""


@pytest.mark.parametrize("table", ["grid", "overrides", "cases"])
def test_duplicate_keys_in_a_campaign_are_refused(table):
    """A dotted key and a quoted key naming the same field silently dropped an axis."""
    text = DUPLICATE_GRID.replace("[grid]", f"[{'[cases]' if table == 'cases' else table}]")
    if table != "grid":
        text = text.replace("[5, 10]", "5.0").replace("[20, 40]", "20.0")
    data = tomllib.loads(text)
    with pytest.raises(CampaignError, match="gps.denial.duration_s: is given twice"):
        campaign_from_dict(data)


def test_duplicate_keys_in_a_campaign_file_exit_2(tmp_path, capsys):
    p = tmp_path / "dup.toml"
    p.write_text(DUPLICATE_GRID)
    assert main(["campaign", str(p), "--out", str(tmp_path / "o"), "--dry-run"]) == 2
    assert "grid.gps.denial.duration_s" in _one_line_error(capsys)


_TEXT = st.text(st.characters(exclude_categories=("Cs",)), max_size=40)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=_TEXT, description=_TEXT)
@pytest.mark.slow
def test_written_scenario_toml_loads_back_equal(name, description):
    """Control characters (\\r, \\u0001, \\u0007, \\u0000) were written unescaped."""
    sc = quadnav.Scenario(name=name, description=description)
    assert scenario_from_dict(tomllib.loads(sc.to_toml())) == sc


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=_TEXT, description=_TEXT, label=_TEXT.filter(bool))
@pytest.mark.slow
def test_written_campaign_toml_loads_back_equal(name, description, label):
    data = {
        "name": name,
        "description": description,
        "seeds_per_point": 2,
        "scenario": "fig9-multimode",
        "cases": [{"label": label, "modes.selector": "multimode"}],
    }
    c = campaign_from_dict(data)
    again = campaign_from_dict(tomllib.loads(c.to_toml()))
    assert again.fingerprint() == c.fingerprint()
    assert (again.name, again.description, again.cases) == (c.name, c.description, c.cases)


_SCALAR = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=False),
    _TEXT,
)
_KEY = st.text(st.characters(exclude_categories=("Cs",), exclude_characters="."), min_size=1)


@settings(max_examples=150, deadline=None)
@given(
    st.recursive(
        st.dictionaries(_KEY, st.one_of(_SCALAR, st.lists(_SCALAR, max_size=3)), max_size=4),
        lambda children: st.dictionaries(_KEY, children, max_size=3),
        max_leaves=12,
    )
)
@pytest.mark.slow
def test_the_toml_writer_round_trips_any_table(data):
    assert tomllib.loads(dumps_toml(data)) == data


@pytest.mark.slow
def test_resolved_scenario_beside_results_reproduces_them(short_file, tmp_path):
    """scenario.toml held the file's seed, not the --seed the results came from."""
    first, again = tmp_path / "first", tmp_path / "again"
    flags = ["--no-plots", "--timeseries", "csv"]
    assert main(["run", str(short_file), "--out", str(first), "--seed", "7", *flags]) == 0
    resolved = first / "scenario.toml"
    assert load_scenario(resolved).seed == 7
    assert main(["run", str(resolved), "--out", str(again), *flags]) == 0
    assert (again / "metrics.json").read_text() == (first / "metrics.json").read_text()
    assert (again / "timeseries.csv").read_bytes() == (first / "timeseries.csv").read_bytes()


# ============================================================================================
# 2. tracebacks: unreadable input


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


UNREADABLE = {
    "latin-1": lambda p: p.write_bytes('name = "Mélanie"\n'.encode("latin-1")) and p,
    "utf-16": lambda p: p.write_text('name = "x"\n', encoding="utf-16") and p,
    "random bytes": lambda p: p.write_bytes(bytes(range(256)) * 4) and p,
    "NUL bytes": lambda p: p.write_bytes(b'name = "a\0b"\n') and p,
    "a directory named x.toml": lambda p: p.mkdir() or p,
    "missing": lambda p: p,
    "a device": lambda p: Path("/dev/zero"),
    "a FIFO (would block)": _fifo,
    "5000-deep array": lambda p: p.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n") and p,
    "deep inline tables": lambda p: p.write_text("a = " + "{b = " * 3000 + "1" + "}" * 3000) and p,
}


@pytest.mark.parametrize("kind", list(UNREADABLE))
@pytest.mark.parametrize("command", ["validate", "campaign"])
def test_unreadable_input_is_one_line_exit_2(tmp_path, kind, command, capsys):
    path = UNREADABLE[kind](tmp_path / "x.toml")
    argv = [command, str(path)] + (
        ["--out", str(tmp_path / "o"), "--dry-run"] * (command == "campaign")
    )
    assert main(argv) == 2
    _one_line_error(capsys)
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_unreadable_input_in_a_subprocess_does_not_hang(tmp_path):
    fifo = _fifo(tmp_path / "pipe.toml")
    proc = subprocess.run(
        [sys.executable, "-m", "quadnav", "validate", str(fifo)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "not a regular file" in proc.stderr


def test_a_file_without_read_permission(tmp_path, capsys, monkeypatch):
    p = tmp_path / "secret.toml"
    p.write_text(SHORT)
    p.chmod(0)
    if os.geteuid() == 0:  # root reads anything: make open() refuse as it would for a user
        real_open = open

        def refuse(file, *a, **k):
            if str(file) == str(p):
                raise PermissionError(13, "Permission denied", str(file))
            return real_open(file, *a, **k)

        monkeypatch.setattr("builtins.open", refuse)
    assert main(["validate", str(p)]) == 2
    assert "permission denied" in _one_line_error(capsys)


def test_a_utf8_byte_order_mark_is_accepted(tmp_path, capsys):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + SHORT.encode())
    assert main(["validate", str(p)]) == 0
    assert load_scenario(p).name == "short"


# ============================================================================================
# 2. tracebacks: bad output paths, for every command that writes


def _bad_outs(tmp_path: Path) -> dict[str, str]:
    f = tmp_path / "a-file"
    f.write_text("x")
    ro = tmp_path / "read-only"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    outs = {
        "empty": "",
        "under a regular file": str(f / "out"),
        "a regular file": str(f),
        "under /proc": "/proc/quadnav-out",
        "under /sys": "/sys/quadnav-out",
        "the current folder": ".",
        "the root": "/",
    }
    if os.geteuid() != 0:  # root writes into read-only folders
        outs["in a read-only folder"] = str(ro / "out")
    return outs


@pytest.fixture(scope="module")
def _pristine_campaign(tmp_path_factory):
    """A finished one-run campaign folder, written in-process (no Dask), once per module."""
    from quadnav.campaigns.runner import Batch, RunTask, run_batch
    from quadnav.campaigns.storage import CampaignStore, rows_to_table

    base = tmp_path_factory.mktemp("tiny")
    scenario = base / "short.toml"
    scenario.write_text(SHORT)
    c = campaign_from_dict(
        {"name": "tiny", "scenario": str(scenario), "seeds_per_point": 1, "seed": 3}
    )
    out = base / "camp"
    batch = Batch(
        (RunTask(0, 0, c.seed_of(0)),),
        {0: c.points[0].scenario},
        c.metrics,
        c.escape_thresholds_m,
    )
    with CampaignStore(out, c) as store:
        store.write_part(rows_to_table(c, run_batch(batch)["rows"], store.schema))
        store.finish()
    return out


@pytest.fixture
def tiny_campaign(_pristine_campaign, tmp_path):
    """A copy of the finished one-run campaign that a test may damage."""
    import shutil

    out = tmp_path / "camp"
    shutil.copytree(_pristine_campaign, out)
    return out


COMMANDS = {
    "run": lambda f, c: ["run", f],
    "reproduce": lambda f, c: ["reproduce"],
    "compare": lambda f, c: ["compare", f, "--seeds", "1"],
    "consistency": lambda f, c: ["consistency", f, "--seeds", "1"],
    "campaign": lambda f, c: ["campaign", str(c / "campaign.toml")],
    "campaign-report": lambda f, c: ["campaign-report", str(c)],
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_bad_output_paths_are_one_line_exit_2(
    command, short_file, tiny_campaign, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    outs = _bad_outs(tmp_path)
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    for why, out in outs.items():
        argv = COMMANDS[command](str(short_file), tiny_campaign) + ["--out", out]
        assert main(argv) == 2, why
        line = _one_line_error(capsys)
        assert "--out" in line, (why, line)
    after = sorted(str(p) for p in tmp_path.rglob("*"))
    assert after == before  # nothing written, nothing created


@pytest.mark.slow
def test_report_into_a_fresh_folder_and_again(tiny_campaign, tmp_path, capsys):
    out = tmp_path / "rep"
    for _ in range(2):
        assert main(["campaign-report", str(tiny_campaign), "--out", str(out)]) == 0
    assert (out / "summary.md").exists() and (out / MARKER).exists()
    assert main(["campaign-report", str(tiny_campaign)]) == 0  # default: DIR/report
    assert (tiny_campaign / "report" / "summary.csv").exists()


@pytest.mark.slow
def test_campaign_failing_to_connect_keeps_the_users_empty_folder(tiny_campaign, tmp_path):
    from quadnav.campaigns import load_campaign
    from quadnav.campaigns.engine import run_campaign

    c = campaign_from_dict({"name": "other", "scenario": "fig9-multimode", "seeds_per_point": 1})
    out = tmp_path / "users-own"
    out.mkdir()
    with pytest.raises(CampaignError, match="--scheduler"):
        # Dask retries the connection until the time-out: 1 s here (5 s by default)
        run_campaign(c, out, scheduler="tcp://127.0.0.1:1", connect_timeout_s=1.0)
    assert out.is_dir() and not any(out.iterdir())
    assert load_campaign(tiny_campaign / "campaign.toml").n_runs == 1


# ============================================================================================
# 2. tracebacks: API types, strict JSON


def test_numpy_scalars_are_accepted_as_overrides_like_seeds():
    sc = load_scenario(
        "fig9-multimode",
        {"physics.duration_s": np.float32(80.0), "gps.denial.duration_s": np.int64(4)},
    )
    assert sc.physics.duration_s == 80.0 and type(sc.physics.duration_s) is float
    assert sc.gps.denial.duration_s == 4.0
    assert sc.with_overrides(seed=np.int64(5)).seed == 5
    assert scenario_from_dict(tomllib.loads(sc.to_toml())) == sc


@pytest.mark.parametrize(
    "call",
    [
        lambda: load_scenario(None),
        lambda: load_scenario(3),
        lambda: load_scenario(""),
        lambda: quadnav.simulate({"physics": {"duration_s": 5.0}}),
        lambda: quadnav.simulate(None),
        lambda: scenario_from_dict(["not", "a", "table"]),
        lambda: load_scenario("fig9-multimode", overrides=[("gps.rate_hz", 5)]),
        lambda: load_scenario("fig9-multimode", {"name": "\ud800"}),
    ],
)
def test_wrong_api_types_raise_the_librarys_error(call):
    with pytest.raises(ScenarioError):
        call()


def test_saved_metrics_json_is_strict(tmp_path):
    res = quadnav.simulate(load_scenario("fig7-gps", {"physics.duration_s": 5.0}))
    assert math.isnan(res.metrics()["max_deviation_denial_m"])  # no denial: NaN
    res.save(tmp_path / "api", plots=False)
    data = _strict_json((tmp_path / "api" / "metrics.json").read_text())
    assert data["metrics"]["max_deviation_denial_m"] is None
    assert load_scenario(tmp_path / "api" / "scenario.toml") == res.scenario


def test_dumps_json_is_strict_for_numpy_and_non_finite_values():
    text = dumps_json({"a": np.float64("nan"), "b": [np.int64(3), float("inf")], "c": np.ones(2)})
    assert _strict_json(text) == {"a": None, "b": [3, None], "c": [1.0, 1.0]}


# ============================================================================================
# 2. tracebacks: resource limits and physics corners


def test_a_run_too_big_for_memory_is_refused_before_allocating(tmp_path, capsys):
    huge = tmp_path / "huge.toml"
    huge.write_text("[physics]\nduration_s = 1e6\n")
    with pytest.raises(ScenarioError, match="physics.duration_s"):
        quadnav.simulate(load_scenario(huge))
    for argv in (["run", str(huge), "--out", str(tmp_path / "o")], ["validate", str(huge)]):
        assert main(argv) == 2
        line = _one_line_error(capsys)
        assert "memory" in line and "physics.duration_s" in line and "log.rate_hz" in line
    assert not (tmp_path / "o").exists()


def test_campaign_too_big_for_memory_is_refused(tmp_path):
    from quadnav.campaigns.engine import run_campaign

    c = campaign_from_dict(
        {
            "scenario": "fig9-multimode",
            "seeds_per_point": 1,
            "overrides": {"physics": {"duration_s": 1e6}},
        }
    )
    with pytest.raises(CampaignError, match="memory"):
        run_campaign(c, tmp_path / "o", workers=2)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ({"vehicle.gravity_mps2": 0.0}, "vehicle.gravity_mps2"),
        ({"motors.max_speed_radps": 1e300}, "motors.max_speed_radps"),
        ({"estimator.dead_reckoning_position_std_m": 1e300}, "dead_reckoning_position_std_m"),
    ],
)
def test_physics_corners_that_passed_range_checks_are_refused(override, field):
    """gravity 0 divided by zero in the thrust-to-weight check; 1e300 overflowed a square."""
    with pytest.raises(ScenarioError, match=field):
        load_scenario("fig9-multimode", override)


def test_output_error_is_raised_not_printed_by_the_helper(tmp_path):
    with pytest.raises(OutputError, match="is empty"), OutputFolder("", "run"):
        pass


# ============================================================================================
# 3. corrupt campaign storage


def _part(folder: Path) -> Path:
    (part,) = sorted((folder / "runs").glob("part-*.parquet"))
    return part


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _other_campaign_part(tmp_path: Path, short_file: Path) -> Path:
    from quadnav.campaigns.runner import Batch, RunTask, run_batch
    from quadnav.campaigns.storage import CampaignStore, rows_to_table

    c = campaign_from_dict(
        {"name": "other", "scenario": str(short_file), "seeds_per_point": 1, "seed": 4}
    )
    batch = Batch((RunTask(0, 0, c.seed_of(0)),), {0: c.points[0].scenario}, c.metrics, ())
    with CampaignStore(tmp_path / "other", c) as store:
        return store.write_part(rows_to_table(c, run_batch(batch)["rows"], store.schema))


DAMAGE = {
    "zero-byte part": lambda out, other: _part(out).write_bytes(b""),
    "truncated part": lambda out, other: _truncate(_part(out)),
    "a part from another campaign": lambda out, other: _part(out).write_bytes(other.read_bytes()),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_bad_part_is_named_by_the_report_and_set_aside_on_resume(
    damage, tiny_campaign, tmp_path, short_file, capsys
):
    from quadnav.campaigns import load_campaign
    from quadnav.campaigns.storage import CampaignStore

    (tiny_campaign / "runs.parquet").unlink()  # an unfinished campaign: the parts are the data
    part = _part(tiny_campaign)
    DAMAGE[damage](tiny_campaign, _other_campaign_part(tmp_path, short_file))
    assert main(["campaign-report", str(tiny_campaign)]) == 2
    line = _one_line_error(capsys)
    assert part.name in line and "quadnav campaign" in line
    c = load_campaign(tiny_campaign / "campaign.toml")
    with CampaignStore(tiny_campaign, c) as store:
        assert store.done == set()  # its run is computed again
    assert not part.exists()
    assert (tiny_campaign / "runs" / "quarantine" / part.name).exists()
    assert part.name in capsys.readouterr().err


def test_a_damaged_runs_parquet_or_manifest_is_survived(tiny_campaign, capsys):
    _truncate(tiny_campaign / "runs.parquet")
    assert main(["campaign-report", str(tiny_campaign)]) == 0  # read from the parts instead
    _truncate(tiny_campaign / "manifest.json")
    assert main(["campaign-report", str(tiny_campaign)]) == 0
    _truncate(_part(tiny_campaign))
    assert main(["campaign-report", str(tiny_campaign)]) == 2
    assert _part(tiny_campaign).name in _one_line_error(capsys)


def test_a_damaged_campaign_toml_is_one_line(tiny_campaign, capsys):
    (tiny_campaign / "campaign.toml").write_bytes(b"\xff\xfe garbage [")
    assert main(["campaign-report", str(tiny_campaign)]) == 2
    assert "campaign.toml" in _one_line_error(capsys)


# ============================================================================================
# Issue 27, class 1: the output folder changed while the command runs. The rule "nothing
# quadnav did not write is deleted without --force" held only when a command started; a file
# added meanwhile was deleted by the final swap.


def _earlier_output(out: Path) -> None:
    """An earlier quadnav output in ``out``: a file, and a folder of one experiment."""
    with OutputFolder(out, "reproduce") as tmp:
        (tmp / "metrics.json").write_text("old")
        (tmp / "fig9-multimode").mkdir()
        (tmp / "fig9-multimode" / "metrics.json").write_text("old nested")


def _add_notes(out: Path) -> Path:
    out.mkdir(exist_ok=True)
    (out / "notes.txt").write_text("mine")
    return out / "notes.txt"


def _add_nested_notes(out: Path) -> Path:
    (out / "fig9-multimode" / "notes.txt").write_text("mine")
    return out / "fig9-multimode" / "notes.txt"


def _add_link(out: Path) -> Path:
    (out / "data").symlink_to(out.parent)
    return out / "data"


#: (what was at -o before, the edit made while the command runs)
CONCURRENT = {
    "a file added to an earlier output": (_earlier_output, _add_notes),
    "a file added to a folder of an earlier output": (_earlier_output, _add_nested_notes),
    "a link added to an earlier output": (_earlier_output, _add_link),
    "a file added to an empty folder": (lambda out: out.mkdir(), _add_notes),
    "the folder made, with a file, where there was none": (lambda out: None, _add_notes),
}


def _snapshot(root: Path) -> dict[str, str]:
    """Every file's text (a binary file's, such as timeseries.parquet, as Latin-1)."""
    return {
        str(p.relative_to(root)): (
            "-> link" if p.is_symlink() else p.read_bytes().decode("latin-1")
        )
        for p in sorted(root.rglob("*"))
        if p.is_symlink() or p.is_file()
    }


@pytest.mark.parametrize("when", ["while it runs", "at the swap"])
@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two renames"])
@pytest.mark.parametrize("edit", list(CONCURRENT))
def test_a_file_added_to_the_output_folder_while_a_command_runs_survives(
    edit, exchange, when, tmp_path, monkeypatch
):
    """The user's file survives, the command refuses (exit 2 in the CLI) and the folder is
    as it was with the file in it; "at the swap": added after the last check before the
    swap, caught on the old folder once swapped out, and the swap undone."""
    import quadnav.cli.output as output

    out = tmp_path / "out"
    before, add = CONCURRENT[edit]
    before(out)
    real_exchange, real_lexists = output._exchange, os.path.lexists
    expected = {}

    def at_the_swap():
        if when == "at the swap" and not expected:
            add(out)
            expected.update(_snapshot(out))

    def swap(a, b):
        at_the_swap()
        return real_exchange(a, b) if exchange else False

    def lexists(path):  # no folder yet: one is made just after the commit looked
        found = real_lexists(path)
        if not found and Path(path) == out:
            at_the_swap()
        return found

    monkeypatch.setattr(output, "_exchange", swap)
    monkeypatch.setattr(output.os.path, "lexists", lexists)
    with pytest.raises(OutputError, match="while quadnav ran") as err:
        with OutputFolder(out, "reproduce") as tmp:
            (tmp / "metrics.json").write_text("new")
            if when == "while it runs":
                add(out)
                expected.update(_snapshot(out))
    assert "\n" not in str(err.value) and "nothing was replaced" in str(err.value)
    assert expected and _snapshot(out) == expected  # as it was, the user's file in it
    assert not list(tmp_path.glob(".quadnav-*"))


def test_with_force_the_folder_is_replaced_whole_even_so(tmp_path):
    out = tmp_path / "out"
    _earlier_output(out)
    with OutputFolder(out, "run", force=True) as tmp:
        (tmp / "metrics.json").write_text("new")
        _add_notes(out)
    assert _snapshot(out) == {MARKER: (out / MARKER).read_text(), "metrics.json": "new"}


def test_the_cli_refuses_with_exit_2_when_a_file_is_added_while_it_runs(
    short_file, tmp_path, capsys, monkeypatch
):
    import importlib

    cli = importlib.import_module("quadnav.cli.main")  # quadnav.cli.main is also the function
    out = tmp_path / "out"
    argv = ["run", str(short_file), "--out", str(out), "--no-plots", "--no-report", "-q"]
    assert main(argv) == 0
    earlier = _snapshot(out)
    real = cli._write_json

    def write_and_meanwhile(path, data):  # the user saves notes while the run writes
        real(path, data)
        _add_notes(out)

    monkeypatch.setattr(cli, "_write_json", write_and_meanwhile)
    assert main(argv) == 2
    line = _one_line_error(capsys)
    assert "notes.txt" in line and "--force" in line
    assert _snapshot(out) == {**earlier, "notes.txt": "mine"}
    assert not list(tmp_path.glob(".quadnav-*"))


# ============================================================================================
# Issue 27, class 8: exit status and messages. A problem with a path the user gave is exit 2
# and one line naming the path; a refused value's message states the range exactly.


def test_a_bound_nudged_off_a_round_number_is_said_to_be_exclusive(capsys):
    """kappa = -12 was refused with "must be between -12 and 100, got -12.0" (the check's
    bound is -12 + 1e-6, printed rounded)."""
    from quadnav.validation import check_range, range_words

    assert main(["validate", "fig9-multimode", "--set", "estimator.kappa=-12"]) == 2
    line = _one_line_error(capsys)
    assert "greater than -12" in line and "between -12 and" not in line
    assert range_words(0.1, 1000.0) == "between 0.1 and 1000"  # an inclusive range as before
    assert range_words(0.0, 1.0, lo_open=True) == "greater than 0 and at most 1"
    assert range_words(0.0, 1.0, hi_open=True) == "at least 0 and less than 1"
    for value, lo, hi in [(-12.0, -12 + 1e-6, 100.0), (1.0, 0.0, 1 - 1e-9), (2.0, 0.0, 1.0)]:
        with pytest.raises(ScenarioError) as err:
            check_range("x", value, lo, hi)
        # the refused value is never named as a bound that is allowed
        message = str(err.value)
        assert f"between {value:g} and" not in message and f"and {value:g}," not in message
        assert f"at least {value:g} " not in message and f"at most {value:g}," not in message
    with pytest.raises(ScenarioError, match="greater than 0 and at most 1, got 0.0"):
        check_range("x", 0.0, 0.0, 1.0, lo_open=True)
    check_range("x", 1.0, 0.0, 1.0, lo_open=True)


def test_a_comparison_between_two_fields_shows_both_numbers_exactly():
    """min_speed_radps = 1000.0000001 against max 1000.0000002 read "must be below ... =
    1000, got 1000"."""
    with pytest.raises(ScenarioError) as err:
        load_scenario(
            "fig9-multimode",
            {"motors.min_speed_radps": 1000.0000002, "motors.max_speed_radps": 1000.0000001},
        )
    assert "= 1000.0000001, got 1000.0000002" in str(err.value)


@pytest.mark.parametrize("command", ["run", "campaign"])
def test_a_file_name_too_long_is_one_line_exit_2(command, short_file, tmp_path, capsys):
    """exit 1, "File name too long (...)" without the option, from a probe of the path."""
    out = tmp_path / ("x" * 300)
    argv = {"run": ["run", str(short_file)], "campaign": ["campaign", "outage-duration"]}[command]
    assert main([*argv, "--out", str(out)]) == 2
    line = _one_line_error(capsys)
    assert "--out" in line and "too long" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.toml"]


def test_a_full_disk_is_exit_2_naming_the_output_folder(short_file, tmp_path, capsys, monkeypatch):
    """exit 1 and "No space left on device" alone: a failed write names no file."""
    import errno
    import importlib

    cli = importlib.import_module("quadnav.cli.main")

    def full(path, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(cli, "_write_json", full)
    out = tmp_path / "out"
    assert main(["run", str(short_file), "--out", str(out), "--no-plots", "--no-report"]) == 2
    line = _one_line_error(capsys)
    assert os.strerror(errno.ENOSPC) in line and str(out) in line
    assert not out.exists() and not list(tmp_path.glob(".quadnav-*"))


def test_a_quarantine_that_is_a_file_is_one_line_exit_2(tiny_campaign, capsys):
    """A bad part to set aside and runs/quarantine a file: exit 1 with "File exists"."""
    (tiny_campaign / "runs.parquet").unlink()
    part = _part(tiny_campaign)
    _truncate(part)
    damaged = part.read_bytes()
    (tiny_campaign / "runs" / "quarantine").write_text("a file, not a folder")
    argv = ["campaign", str(tiny_campaign / "campaign.toml"), "--out", str(tiny_campaign)]
    assert main(argv) == 2
    line = _one_line_error(capsys)
    assert "quarantine" in line and "not a folder" in line and part.name in line
    assert part.read_bytes() == damaged  # left where it was, for the user to see


def test_the_quarantine_warning_names_the_part_once(tiny_campaign, capsys):
    from quadnav.campaigns import load_campaign
    from quadnav.campaigns.storage import CampaignStore

    (tiny_campaign / "runs.parquet").unlink()
    part = _part(tiny_campaign)
    _truncate(part)
    with CampaignStore(tiny_campaign, load_campaign(tiny_campaign / "campaign.toml")):
        pass
    (warning,) = capsys.readouterr().err.strip().splitlines()
    assert warning.startswith("quadnav: warning: ")
    assert warning.count(str(part)) == 1 and "moved to" in warning
