"""Campaigns end to end: local cluster, a real Dask scheduler, kill and resume, the report.

Runs are short (60 s flights, an outage at 22 s) so the whole file stays within tens of seconds;
most of that is starting Dask clusters.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import not_dask_listener, stop_cluster

from quadnav import simulate
from quadnav.analysis.metrics import compute_metrics
from quadnav.campaigns import METRICS, load_campaign, run_seed, runner
from quadnav.campaigns.engine import CONNECT_TIMEOUT_ENV, guided_sizes, run_campaign
from quadnav.campaigns.runner import (
    Batch,
    RunTask,
    escape_times,
    run_batch,
    variant_scenarios,
    warm_up,
)
from quadnav.campaigns.spec import escape_column
from quadnav.campaigns.storage import read_runs
from quadnav.cli.main import main
from quadnav.sim.scenarios import load_scenario

#: Flies many runs or starts Dask: outside the quick subset (-m 'not slow').
pytestmark = pytest.mark.slow

CAMPAIGN = """\
name = "small"
description = "two outage lengths x two accelerometer models, 3 seeds each"
scenario = "fig9-multimode"
seed = 11
seeds_per_point = 3
metrics = ["max_deviation_denial_m", "escape_time_s", "crashed", "covariance_repairs"]
escape_thresholds_m = [0.5, 5.0]

[overrides]
physics.duration_s = 60.0
gps.denial.start_s = 22.0

[grid]
gps.denial.duration_s = [4, 16]
accelerometer.model = ["paper", "strapdown"]
"""
N_RUNS = 12


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory):
    # Load (or, on a fresh machine, compile and cache) the kernel once here, so that the
    # worker processes started below find it in Numba's cache instead of compiling twice.
    warm_up()
    p = tmp_path_factory.mktemp("campaign") / "small.toml"
    p.write_text(CAMPAIGN, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def reference(campaign_file, tmp_path_factory):
    """The campaign on the local default (a LocalCluster sized to the machine)."""
    out = tmp_path_factory.mktemp("ref") / "out"
    assert main(["campaign", str(campaign_file), "--out", str(out), "--no-progress"]) == 0
    return out


def _runs_bytes(out: Path) -> bytes:
    return (out / "runs.parquet").read_bytes()


def test_local_campaign_writes_sorted_complete_rows(reference, campaign_file):
    table = pq.read_table(reference / "runs.parquet")
    rows = table.to_pylist()
    assert [r["index"] for r in rows] == list(range(N_RUNS))
    c = load_campaign(campaign_file)
    for r in rows:
        assert r["point"] == r["index"] // 3 and r["seed_index"] == r["index"] % 3
        assert r["seed"] == run_seed(11, r["index"])
        point = c.points[r["point"]]
        assert r["gps.denial.duration_s"] == point.scenario.gps.denial.duration_s
        assert r["accelerometer.model"] == point.scenario.accelerometer.model
        assert r["end_reason"] == "completed" and r["crashed"] is False
        assert r["events_mode_switch"] == sum(e["kind"] == "mode_switch" for e in r["events"])
        assert r["events"][0] == {"time_s": 22.0, "kind": "mode_switch", "value": 1.0}
    # the resolved campaign and the versions sit beside the results
    manifest = json.loads((reference / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["runs_done"] == N_RUNS
    assert manifest["versions"]["quadnav"] == __import__("quadnav").__version__
    assert load_campaign(reference / "campaign.toml").fingerprint() == c.fingerprint()
    # a row is exactly what simulate() gives for that scenario and seed
    r = rows[7]
    res = simulate(c.points[r["point"]].scenario, seed=r["seed"])
    m = res.metrics()
    for k in ("max_deviation_denial_m", "escape_time_s", "covariance_repairs"):
        assert r[k] == m[k] or (math.isnan(r[k]) and math.isnan(m[k]))


def test_rerun_of_a_finished_campaign_computes_nothing(reference, campaign_file, capsys):
    before = _runs_bytes(reference)
    assert main(["campaign", str(campaign_file), "--out", str(reference)]) == 0
    assert "nothing to compute" in capsys.readouterr().out
    assert _runs_bytes(reference) == before


def test_one_worker_gives_the_same_parquet_as_two(reference, campaign_file, tmp_path):
    out = tmp_path / "one"
    args = ["campaign", str(campaign_file), "--out", str(out), "--workers", "1", "--no-progress"]
    assert main(args) == 0
    assert _runs_bytes(out) == _runs_bytes(reference)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A real scheduler and two single-threaded workers, as `dask scheduler/worker` processes."""
    from distributed import Client

    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    common = dict(start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1"]
            + ["--port", str(port), "--no-dashboard"],
            **common,
        )
    ]
    try:
        for i in range(2):
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "dask", "worker", addr, "--nthreads", "1"]
                    + ["--host", "127.0.0.1", "--no-dashboard", "--no-nanny", "--name", f"w{i}"],
                    **common,
                )
            )
        with Client(addr, timeout="30s", set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
        yield addr
    finally:
        stop_cluster(procs)


def test_real_scheduler_gives_the_same_parquet_as_local(
    dask_cluster, reference, campaign_file, tmp_path
):
    out = tmp_path / "remote"
    args = ["campaign", str(campaign_file), "--out", str(out), "--scheduler", dask_cluster]
    assert main(args + ["--no-progress"]) == 0
    assert _runs_bytes(out) == _runs_bytes(reference)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["timing"]["workers"] == 2
    # the first task's latency, apart from the run phase it is part of
    timing = manifest["timing"]
    assert 0 < timing["first_result_s"] <= timing["run_s"]
    # the tasks flew their runs inside the run phase, on the cluster's threads
    assert 0 < timing["compute_s"] <= timing["threads"] * timing["run_s"] + 0.01
    busy = timing["compute_s"] / (timing["threads"] * timing["run_s"])
    assert abs(timing["busy"] - busy) < 0.002


def test_workers_warm_the_campaigns_own_loop_variants():
    """The warm-up loads the loop variant of each kind of grid point (Table 2: six kinds of
    204 points, the paper's and the fused filters' among them), so no worker loads one inside
    the run phase."""
    points = [p.scenario for p in load_campaign("table2").points]
    kinds = variant_scenarios(points)
    assert 2 <= len(kinds) <= 6
    assert {k.estimator.strategy for k in kinds} == {p.estimator.strategy for p in points}
    from quadnav.sim.loop import prepare

    warm_up(kinds[:1])
    assert prepare(kinds[0], 0, lean=True).key in runner._warm_keys


@pytest.mark.parametrize(("n", "size", "threads"), [(120, 10, 2), (7, 10, 2), (1000, 37, 8)])
def test_guided_batches_cover_the_runs_and_shrink_at_the_end(n, size, threads):
    sizes = list(guided_sizes(n, size, threads))
    assert sum(sizes) == n and max(sizes) <= size and min(sizes) >= 1
    assert sizes == sorted(sizes, reverse=True)  # never a large batch after a small one
    # once fewer runs are left than a full round of batches, each takes a share of the rest
    left = n
    for s in sizes:
        assert s <= max(1, -(-left // (2 * threads)))
        left -= s
    assert sizes[-1] == 1 or n <= 2 * threads


#: A short connect time-out for the tests of addresses that do not answer (the default is 5 s).
FAST_TIMEOUT = {CONNECT_TIMEOUT_ENV: "1"}


def test_unreachable_scheduler_is_one_line_and_exit_2(campaign_file, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv(CONNECT_TIMEOUT_ENV, FAST_TIMEOUT[CONNECT_TIMEOUT_ENV])
    out = tmp_path / "o"
    t0 = time.perf_counter()
    code = main(
        [
            "campaign",
            str(campaign_file),
            "--out",
            str(out),
            "--scheduler",
            f"tcp://127.0.0.1:{_free_port()}",
        ]
    )
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == 2 and elapsed < 1 + 2 + 3  # the time-out, the engine's slack, a margin
    lines = [ln for ln in err.splitlines() if ln.startswith("quadnav")]
    assert lines == [ln for ln in err.splitlines() if ln.strip()][-1:]
    assert lines[0].startswith("quadnav: error: --scheduler: cannot reach a Dask scheduler")
    assert "within 1 s" in lines[0]
    assert "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("reply", [b"", b"\xff" * 64], ids=["never answers", "other bytes"])
def test_a_listener_that_is_not_dask_ends_within_the_time_out(campaign_file, tmp_path, reply):
    """A TCP listener that never answered hung the campaign forever; one sending other bytes
    raised a 2.8 EiB allocation error. A user's empty --out folder is kept as it was."""
    out = tmp_path / "mine"
    out.mkdir()
    cmd = [sys.executable, "-m", "quadnav", "campaign", str(campaign_file), "--out", str(out)]
    env = {**os.environ, **FAST_TIMEOUT}
    with not_dask_listener(reply) as port:
        cmd += ["--scheduler", f"tcp://127.0.0.1:{port}", "--no-progress"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env)
        elapsed = time.perf_counter() - t0
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("quadnav: error: --scheduler:"), proc.stderr
    if reply:
        assert "does not answer as a Dask scheduler" in lines[0], lines
    else:
        assert "did not answer as a Dask scheduler within 1 s" in lines[0], lines
    assert elapsed < 30  # the 1 s time-out and its slack, plus starting Python and Dask
    assert out.is_dir() and not any(out.iterdir())


def test_tls_without_a_tls_configuration_is_one_line(campaign_file, tmp_path):
    """tls:// without Dask's TLS settings raised TypeError (no ssl_context)."""
    cmd = [sys.executable, "-m", "quadnav", "campaign", str(campaign_file)]
    cmd += ["--out", str(tmp_path / "o"), "--scheduler", f"tls://127.0.0.1:{_free_port()}"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("quadnav: error: --scheduler: a tls:// scheduler needs"), lines
    assert "--tls-ca-file" in lines[0] and "distributed.comm.tls.ca-file" in lines[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--scheduler", "not an address"], "--scheduler: must look like tcp://host:port"),
        (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--workers: sizes the local"),
        (["--workers", "0"], "--workers: must be a positive integer"),
    ],
)
def test_bad_engine_options_exit_2(campaign_file, tmp_path, capsys, extra, message):
    code = main(["campaign", str(campaign_file), "--out", str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1


def test_a_folder_holding_another_campaign_is_refused(reference, tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text(CAMPAIGN.replace("seed = 11", "seed = 12"))
    assert main(["campaign", str(other), "--out", str(reference)]) == 2
    err = capsys.readouterr().err
    assert "holds a different campaign" in err and "seed = 11" in err


def test_stopped_campaign_resumes_without_duplicates(reference, campaign_file, tmp_path):
    out = tmp_path / "stopped"
    c = load_campaign(campaign_file)
    run = run_campaign(c, out, workers=1, batch_size=2, max_batches=2, progress=False)
    assert not run.complete and run.computed == 4
    assert not (out / "runs.parquet").exists()
    assert json.loads((out / "manifest.json").read_text())["status"] == "running"
    partial, complete = read_runs(out)
    assert not complete and partial.column("index").to_pylist() == [0, 1, 2, 3]
    # the report works on a partial campaign and says so
    assert main(["campaign-report", str(out)]) == 0
    assert "PARTIAL: 4 of 12 runs" in (out / "report" / "summary.md").read_text()
    run = run_campaign(c, out, workers=2, progress=False)
    assert run.complete and run.resumed == 4 and run.computed == N_RUNS - 4
    idx = pq.read_table(out / "runs.parquet").column("index").to_pylist()
    assert idx == list(range(N_RUNS))
    assert _runs_bytes(out) == _runs_bytes(reference)


def test_killed_campaign_resumes_without_loss_or_duplicates(reference, campaign_file, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "quadnav", "campaign", str(campaign_file), "--out", str(out)]
    cmd += ["--workers", "1", "--batch-size", "1", "--no-progress"]
    proc = subprocess.Popen(
        cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    parts_dir = out / "runs"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if parts_dir.is_dir() and len(list(parts_dir.glob("part-*.parquet"))) >= 2:
                break
            time.sleep(0.01)
    finally:
        # the client and its LocalCluster's worker processes, at once
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    n_parts = len(list(parts_dir.glob("part-*.parquet")))
    assert 2 <= n_parts < N_RUNS, "the campaign finished before it could be killed"
    assert not (out / "runs.parquet").exists()
    assert main(["campaign", str(campaign_file), "--out", str(out), "--no-progress"]) == 0
    table = pq.read_table(out / "runs.parquet")
    assert table.column("index").to_pylist() == list(range(N_RUNS))
    assert _runs_bytes(out) == _runs_bytes(reference)


def test_ctrl_c_prints_one_line_and_leaves_the_manifest_interrupted(campaign_file, tmp_path):
    """Ctrl-C printed ~67 lines of worker tracebacks and left the manifest saying running."""
    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "quadnav", "campaign", str(campaign_file), "--out", str(out)]
    cmd += ["--workers", "2", "--batch-size", "1", "--no-progress"]
    proc = subprocess.Popen(
        cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    parts_dir = out / "runs"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if parts_dir.is_dir() and list(parts_dir.glob("part-*.parquet")):
            break
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole process group
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    lines = err.strip().splitlines()
    assert proc.returncode == 130, err
    assert len(lines) == 1 and "the same command resumes" in lines[0], err
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    # resuming is the same as after a kill (test_killed_campaign_resumes_...), not repeated here


def test_report_tables_and_figures(reference, tmp_path, capsys):
    dest = tmp_path / "rep"
    assert main(["campaign-report", str(reference), "--out", str(dest)]) == 0
    names = sorted(p.name for p in dest.iterdir())
    from quadnav.analysis.report import report_available

    html = ["report.html", "plotly.min.js"] if report_available() else []
    assert names == sorted(
        [
            ".quadnav-output.json",
            "deviation_vs_outage.png",
            "escape_time.png",
            "summary.csv",
            "summary.md",
            *html,
        ]
    )
    for png in ("deviation_vs_outage.png", "escape_time.png"):
        assert (dest / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import csv

    rows = list(csv.DictReader((dest / "summary.csv").open()))
    assert len(rows) == 4
    table = pq.read_table(reference / "runs.parquet").to_pylist()
    for r in rows:
        values = [t["max_deviation_denial_m"] for t in table if t["point"] == int(r["point"])]
        assert float(r["max_deviation_denial_m_median"]) == pytest.approx(np.median(values))
        assert float(r["max_deviation_denial_m_p95"]) == pytest.approx(np.percentile(values, 95))
        assert int(r["runs"]) == 3
    md = (dest / "summary.md").read_text()
    assert "| point | gps.denial.duration_s | accelerometer.model |" in md
    assert "## max_deviation_denial_m" in md


def test_report_refuses_an_unrecorded_threshold(reference, capsys):
    assert main(["campaign-report", str(reference), "--threshold", "3"]) == 2
    err = capsys.readouterr().err
    assert "--threshold: 3 m was not recorded" in err and "recorded: 0.5, 5 m" in err


def test_report_of_a_folder_without_campaign(tmp_path, capsys):
    assert main(["campaign-report", str(tmp_path)]) == 2
    assert "is not a campaign folder" in capsys.readouterr().err


def test_metric_table_matches_the_analysis_module():
    sc = load_scenario("fig9-multimode").with_overrides(
        {"physics.duration_s": 30.0, "gps.denial.start_s": 22.0, "gps.denial.duration_s": 3.0}
    )
    m = compute_metrics(simulate(sc, seed=1))
    assert list(METRICS) == list(m)
    for name, tp in METRICS.items():
        assert isinstance(m[name], tp), name


def test_escape_times_match_the_metric_at_5_m():
    sc = load_scenario("fig9-multimode").with_overrides(
        {"accelerometer.model": "strapdown", "gps.denial.duration_s": 40.0}
    )
    a = simulate(sc, seed=5)
    ma = a.metrics()
    esc = escape_times(a, (1.0, 5.0, 10.0))
    assert esc[1] == ma["escape_time_s"] and math.isfinite(esc[1])
    assert esc[0] <= esc[1]
    assert math.isnan(esc[2]) or esc[2] >= esc[1]
    assert escape_column(5.0) == "escape_time_5m_s"


def test_a_batch_mixing_grid_points_equals_separate_runs():
    """Runs of different points in one batch (UKF on, then off) do not affect each other."""
    base = load_scenario("fig9-multimode").with_overrides(
        {"physics.duration_s": 30.0, "gps.denial.start_s": 22.0, "gps.denial.duration_s": 3.0}
    )
    scenarios = {0: base, 1: base.with_overrides({"estimator.enabled": False})}
    runs = (RunTask(0, 0, 3), RunTask(1, 1, 4), RunTask(2, 0, 3))
    out = run_batch(Batch(runs, scenarios, ("end_reason", "rms_estimation_error_m"), (5.0,)))
    rows = out["rows"]
    assert rows[0] == rows[2] | {"index": 0}
    alone = simulate(scenarios[1], seed=4).metrics()
    assert rows[1]["rms_estimation_error_m"] == alone["rms_estimation_error_m"]
