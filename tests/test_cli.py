"""The command line, as a user meets it: outputs, one-line errors, nothing half-written."""

import json
import subprocess
import sys

import numpy as np
import pytest

import quadnav
from quadnav.analysis import table2
from quadnav.cli.main import main

SHORT = "[physics]\nduration_s = 30.0\n[gps.denial]\nstart_s = 22.0\nduration_s = 3.0\n"


@pytest.fixture
def short_file(tmp_path):
    p = tmp_path / "short.toml"
    p.write_text('name = "short"\n' + SHORT)
    return p


def test_scenarios_lists_builtins(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("fig7-gps", "fig8-denied-no-fallback", "fig9-multimode", "fig10-ukf"):
        assert name in out


def test_validate_ok(short_file, capsys):
    assert main(["validate", str(short_file)]) == 0
    assert "ok" in capsys.readouterr().out


@pytest.mark.slow
def test_run_writes_metrics_timeseries_and_plot(short_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(short_file), "--out", str(out), "--seed", "3"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["seed"] == 3 and metrics["scenario"] == "short"
    assert metrics["metrics"]["time_in_accelerometer_mode_s"] == pytest.approx(3.0, abs=0.11)
    assert [e["kind"] for e in metrics["events"]] == ["mode_switch", "mode_switch"]
    assert (out / "timeseries.parquet").stat().st_size > 0  # the default, as reproduce's
    assert not (out / "timeseries.csv").exists()
    assert (out / "flight.png").read_bytes()[:4] == b"\x89PNG"
    assert "short" in (out / "scenario.toml").read_text()
    assert not list(tmp_path.glob(".quadnav-*"))  # no staging folder left behind


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[gps]\nrate_hz = 3\n", "gps.rate_hz"),
        ("[gps]\nbogus = 1\n", "gps.bogus"),
        ("[gps.denial]\nstart_s = 500\nduration_s = 5\n", "gps.denial"),
        ("[x\n", "TOML"),
    ],
)
@pytest.mark.parametrize("command", ["validate", "run"])
def test_bad_file_one_line_exit_2_nothing_written(tmp_path, text, field, command, capsys):
    """In this process: an exception escaping ``main`` fails the test (a fresh process's stderr:
    the test below)."""
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    out = tmp_path / "out"
    args = [command, str(bad)] + (["--out", str(out)] if command == "run" else [])
    assert main(args) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in captured.err
    assert captured.out == ""
    assert not out.exists() and not list(tmp_path.glob(".quadnav-*"))


@pytest.mark.slow
def test_bad_file_in_a_fresh_process_is_one_line_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[gps]\nrate_hz = 3\n")
    out = tmp_path / "out"
    args = [sys.executable, "-m", "quadnav", "run", str(bad), "--out", str(out)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "gps.rate_hz" in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".quadnav-*"))


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "fig9-multimode", "--out", "x", "--seed", "-1"],
        ["run", "nope", "--out", "x"],
        ["frobnicate"],
        ["run", "fig9-multimode"],
    ],
)
def test_bad_arguments_one_line_exit_2(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("quadnav: error:")
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_reproduce_writes_the_four_figures_and_summary(tmp_path):
    out = tmp_path / "repro"
    # an earlier reproduce's folder (issue 11: the new experiment folders were moved *inside*
    # the old ones, so summary.json and fig9-multimode/metrics.json came from different runs)
    old = out / "fig9-multimode"
    old.mkdir(parents=True)
    (old / "metrics.json").write_text('{"seed": 999}')
    (old / "flight.png").write_text("stale")
    files = ["fig9-multimode/metrics.json", "fig9-multimode/flight.png"]
    (out / ".quadnav-output.json").write_text(json.dumps({"command": "reproduce", "files": files}))
    # Both parts, as the README's command runs them; Table 2 on one seed per cell here.
    assert main(["reproduce", "--out", str(out), "--table2-seeds", "1"]) == 0
    assert json.loads((old / "metrics.json").read_text())["seed"] != 999
    assert not (old / "flight.png").exists() and not (old / "fig9-multimode").exists()
    for name in ("fig7.png", "fig8.png", "fig9.png", "fig10.png", "fig9-formulations.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {
        "fig7-gps",
        "fig8-denied-no-fallback",
        "fig9-multimode",
        "fig9-multimode-paper-update",  # Fig. 9 with the paper's literal accelerometer update
        "fig10-no-ukf",
        "fig10-ukf",
    }
    assert summary["fig7-gps"]["max_horizontal_tracking_error_m"] < 1.0
    # Fig. 8: trusting the denied receiver's near-zero output takes the vehicle far off the path.
    assert summary["fig8-denied-no-fallback"]["max_deviation_denial_m"] > 20.0
    assert summary["fig9-multimode"]["max_deviation_denial_m"] < 2.0
    assert summary["fig7-gps"]["max_deviation_denial_m"] is None  # NaN becomes null in JSON
    # Fig. 10's drift metric is in the summary of both runs (and undefined without the mode).
    assert summary["fig7-gps"]["rms_path_distance_accel_m"] is None
    for name in ("fig10-ukf", "fig10-no-ukf"):
        assert summary[name]["rms_path_distance_accel_m"] > 0.0
    for name in summary:
        assert (out / name / "metrics.json").exists()
    # and the paper's Table 2 flown (docs/table2.md): every cell, each method's claims judged
    t2 = json.loads((out / "table2.json").read_text())
    n_cells = len(table2.METHODS) * len(table2.ENVIRONMENTS) * len(table2.DISTANCES_M)
    assert len(t2["cells"]) == n_cells and t2["seeds_per_cell"] == 1
    assert all(c["runs"] == 1 for c in t2["cells"])
    assert len(t2["claims"]) == len(table2.METHODS)
    assert (out / "table2.png").read_bytes()[:4] == b"\x89PNG" and (out / "table2.md").exists()
    assert "table2.png" in (out / "index.html").read_text()


def test_every_metric_is_documented(paper_results):
    from pathlib import Path

    doc = (Path(__file__).parents[1] / "docs" / "metrics.md").read_text()
    for name in paper_results["fig9-multimode"].metrics():
        assert f"`{name}`" in doc, name


def test_plot_returns_a_figure_without_showing(paper_results):
    from matplotlib.figure import Figure

    fig = paper_results["fig9-multimode"].plot()
    assert isinstance(fig, Figure) and len(fig.axes) >= 5


@pytest.mark.slow
def test_compare_writes_a_table_for_each_strategy(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text('name = "short"\n' + SHORT + '[imu]\npreset = "icm42688p"\n')
    out = tmp_path / "cmp"
    argv = [
        "compare",
        str(sc),
        "--seeds",
        "2",
        "--out",
        str(out),
        "--strategies",
        "paper-switching",
        "fused-ekf",
    ]
    assert main(argv) == 0
    text = (out / "compare.md").read_text()
    assert "| paper-switching | 2 | 2 |" in text and "| fused-ekf | 2 | 2 |" in text
    rows = json.loads((out / "compare.json").read_text())["rows"]
    assert [r["strategy"] for r in rows] == ["paper-switching", "fused-ekf"]
    assert all(r["estimator_us_per_step"] > 0 for r in rows)
    assert (out / "compare.csv").read_text().splitlines()[0].startswith("strategy,runs,")
    # The summary and the per-flight table hold only what the seeds decide; the wall-clock
    # cost has a table of its own.
    summary, flights, timing = text.split("\n## ")
    assert "estimator_us_per_step" not in summary + flights and "estimator_us_per_step" in timing
    flight_rows = [line for line in flights.splitlines() if line.startswith("| ")][1:]
    assert len(flight_rows) == 4 and "| fused-ekf | 1 |" in flights
    seeds_csv = (out / "compare-seeds.csv").read_text().splitlines()
    assert seeds_csv[0].startswith("strategy,seed,end_reason,") and len(seeds_csv) == 5


def test_compare_rejects_an_unknown_strategy(capsys, tmp_path):
    assert (
        main(["compare", "fig9-multimode", "--strategies", "kalman", "--out", str(tmp_path / "x")])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid choice: 'kalman'" in err[0]
    assert not (tmp_path / "x").exists()


def test_run_log_rate_and_parquet_time_series(tmp_path, short_file, capsys):
    """--log-rate sets log.rate_hz; --timeseries parquet writes the CSV's columns, bit for bit
    at full precision, and loads back; a rate that does not divide the physics is one line."""
    import pyarrow.parquet as pq

    out = tmp_path / "pq"
    argv = ["run", str(short_file), "--out", str(out), "--no-plots", "--no-report"]
    assert main([*argv, "--log-rate", "10", "--timeseries", "parquet"]) == 0
    assert not (out / "timeseries.csv").exists()
    table = pq.read_table(out / "timeseries.parquet")
    res = quadnav.simulate(
        quadnav.load_scenario(str(out / "scenario.toml"))  # the resolved file, 10 Hz log
    )
    cols = res.columns()
    assert table.column_names == list(cols)
    for name, values in cols.items():
        assert np.array_equal(table.column(name).to_numpy(), values, equal_nan=True), name
    assert np.allclose(np.diff(cols["time_s"]), 0.1)
    capsys.readouterr()
    assert main([*argv, "--log-rate", "3", "--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "log.rate_hz" in err[0]
