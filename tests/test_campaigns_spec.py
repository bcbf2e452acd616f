"""Campaign files: parsing, grid expansion, seeds, the resolved form and the errors."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from quadnav.campaigns import (
    Campaign,
    CampaignError,
    builtin_campaigns,
    campaign_from_dict,
    load_campaign,
    run_seed,
)
from quadnav.cli.main import main

SMALL = {
    "name": "small",
    "scenario": "fig9-multimode",
    "seed": 11,
    "seeds_per_point": 3,
    "overrides": {"physics": {"duration_s": 40.0}, "gps": {"denial": {"start_s": 22.0}}},
    "grid": {
        "gps": {"denial": {"duration_s": [2, 8]}},
        "accelerometer.model": ["paper", "strapdown"],
    },
}


def test_shipped_campaign_sweeps_outage_duration_and_model():
    assert "outage-duration" in builtin_campaigns()
    c = load_campaign("outage-duration")
    assert isinstance(c, Campaign)
    assert (c.n_points, c.seeds_per_point, c.n_runs) == (10, 20, 200)
    assert c.override_paths == ("gps.denial.duration_s", "accelerometer.model")
    # grid keys in file order, the last varying fastest
    assert c.points[0].overrides == {"gps.denial.duration_s": 5, "accelerometer.model": "paper"}
    assert c.points[1].overrides == {"gps.denial.duration_s": 5, "accelerometer.model": "strapdown"}
    assert c.points[9].scenario.gps.denial.duration_s == 80.0
    assert c.points[9].scenario.accelerometer.model == "strapdown"
    assert c.metrics[0] == "end_reason"


def test_grid_points_apply_fixed_overrides_and_number_runs():
    c = campaign_from_dict(SMALL)
    assert c.n_points == 4 and c.n_runs == 12
    for p in c.points:
        assert p.scenario.physics.duration_s == 40.0
        assert p.scenario.gps.denial.start_s == 22.0
    assert [c.point_of(i) for i in (0, 2, 3, 11)] == [0, 0, 1, 3]
    assert c.point_values(c.points[2]) == {
        "gps.denial.duration_s": 8.0,
        "accelerometer.model": "paper",
    }


def test_run_seed_is_seedsequence_of_campaign_seed_and_index():
    expect = int(np.random.SeedSequence([11, 5]).generate_state(1, np.uint64)[0]) >> 1
    assert run_seed(11, 5) == expect
    seeds = [run_seed(11, i) for i in range(2000)]
    assert len(set(seeds)) == len(seeds)
    assert all(0 <= s < 2**63 for s in seeds)
    c = campaign_from_dict(SMALL)
    assert c.seed_of(5) == expect
    assert run_seed(12, 5) != expect


def test_resolved_toml_round_trips():
    c = campaign_from_dict(SMALL)
    text = c.to_toml()
    again = campaign_from_dict(tomllib.loads(text))
    assert again.to_toml() == text
    assert again.fingerprint() == c.fingerprint()
    assert [p.scenario for p in again.points] == [p.scenario for p in c.points]
    # the resolved file carries the base scenario in full, not a name
    assert tomllib.loads(text)["scenario"]["physics"]["duration_s"] == 40.0


def test_quoted_dotted_keys_equal_nested_tables():
    quoted = dict(SMALL, grid={"gps.denial.duration_s": [2, 8], "accelerometer.model": ["paper"]})
    nested = dict(
        SMALL,
        grid={"gps": {"denial": {"duration_s": [2, 8]}}, "accelerometer": {"model": ["paper"]}},
    )
    assert campaign_from_dict(quoted).to_toml() == campaign_from_dict(nested).to_toml()


def test_cases_multiply_the_grid():
    data = dict(
        SMALL,
        grid={"gps.denial.duration_s": [2, 8]},
        cases=[
            {"label": "multimode", "modes": {"selector": "multimode"}},
            {"label": "no-ukf", "estimator.enabled": False},
        ],
    )
    c = campaign_from_dict(data)
    assert c.n_points == 4
    assert [p.case for p in c.points] == ["multimode", "multimode", "no-ukf", "no-ukf"]
    assert c.points[3].scenario.estimator.enabled is False
    assert c.override_paths == ("modes.selector", "estimator.enabled", "gps.denial.duration_s")
    text = c.to_toml()
    assert "[[cases]]" in text
    assert campaign_from_dict(tomllib.loads(text)).to_toml() == text


def test_no_grid_is_one_point():
    c = campaign_from_dict({"scenario": "fig7-gps", "seeds_per_point": 4})
    assert c.n_points == 1 and c.n_runs == 4 and c.override_paths == ()


def _with(**changes):
    data = {k: v for k, v in SMALL.items() if changes.get(k, 0) is not None}
    data.update({k: v for k, v in changes.items() if v is not None})
    return data


BAD = [
    (_with(sedes=3), "sedes: unknown campaign key"),
    (_with(seeds_per_point=None), "seeds_per_point: is required"),
    (_with(seeds_per_point=0), "seeds_per_point: must be an integer from 1"),
    (_with(seed=-1), "seed: must be an integer from 0"),
    (_with(scenario=None), "scenario: is required"),
    (_with(scenario="no-such-scenario"), "no scenario named 'no-such-scenario'"),
    (_with(scenario={"gps": {"rate_hz": "fast"}}), "scenario.gps.rate_hz: must be a number"),
    (_with(grid={"gps.denail.duration_s": [1]}), "grid.gps.denail: unknown field; gps has:"),
    (_with(grid={"gps.denial": [1]}), "grid.gps.denial: is a table"),
    (_with(grid={"gps.denial.duration_s": 5}), "grid.gps.denial.duration_s: must be a non-empty"),
    (_with(grid={"gps.denial.duration_s": []}), "grid.gps.denial.duration_s: must be a non-empty"),
    (
        _with(grid={"gps.denial.duration_s": [2, "long"]}),
        "grid: point 1 (gps.denial.duration_s = 'long'): gps.denial.duration_s: must be a number",
    ),
    (
        _with(grid={"gps.denial.duration_s": [2, 30]}),
        "grid: point 1 (gps.denial.duration_s = 30): gps.denial: outage 22-52 s ends after the run",
    ),
    (
        _with(grid={"accelerometer.model": ["paper", "magic"]}),
        "accelerometer.model: must be one of 'paper', 'strapdown', got 'magic'",
    ),
    (_with(overrides={"physics.duration_s": 10.0}), "overrides: gps.denial: outage"),
    (_with(overrides={"seed": 3}), "overrides.seed: cannot be overridden"),
    (_with(metrics=["max_deviation"]), "metrics: unknown metric 'max_deviation'"),
    (_with(metrics="escape_time_s"), "metrics: must be a list of metric names"),
    (_with(escape_thresholds_m=[5, -1]), "escape_thresholds_m[1]: must be a number > 0"),
    (_with(cases=[{"gps.denial.duration_s": 3}]), "cases[0].gps.denial.duration_s: is also swept"),
    (_with(cases=[{"label": "a"}, {"label": "a"}]), "cases[1].label: 'a' is used by an earlier"),
    (_with(cases={"label": "a"}), "cases: must be an array of tables"),
    (_with(grid="x"), "grid: must be a table of dotted scenario fields"),
]


@pytest.mark.parametrize(("data", "message"), BAD, ids=[m[:40] for _, m in BAD])
def test_bad_campaigns_are_refused_with_the_field_named(data, message):
    with pytest.raises(CampaignError) as info:
        campaign_from_dict(data)
    text = str(info.value)
    assert message in text
    assert "\n" not in text


def _bad_file(tmp_path, text):
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('scenario = "fig9-multimode"\nseeds_per_point = 2\n[grid]\ngps.rate_hz = [3]\n', "grid"),
        ('scenario = "fig9-multimode"\nseeds_per_point = [2\n', "TOML syntax error"),
        ('scenario = "fig9-multimode"\nseeds_per_point = 2\nmetrics = ["nope"]\n', "metrics"),
    ],
)
def test_cli_bad_campaign_file_is_one_line_and_exit_2(tmp_path, capsys, text, message):
    out = tmp_path / "out"
    code = main(["campaign", str(_bad_file(tmp_path, text)), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("quadnav: error: ") and err.count("\n") == 1
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_cli_missing_campaign_file(tmp_path, capsys):
    assert main(["campaign", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_dry_run_lists_points(capsys):
    assert main(["campaign", "outage-duration", "--out", "unused", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("outage-duration: 10 grid points x 20 seeds = 200 runs")
    assert "point 9: gps.denial.duration_s = 80, accelerometer.model = 'strapdown'" in out


def test_relative_scenario_path_is_found_beside_the_campaign_file(tmp_path):
    (tmp_path / "base.toml").write_text('name = "mine"\n[physics]\nduration_s = 30.0\n')
    f = tmp_path / "c.toml"
    f.write_text('scenario = "base.toml"\nseeds_per_point = 1\n')
    c = load_campaign(f)
    assert c.scenario.name == "mine" and c.scenario.physics.duration_s == 30.0
    assert c.name == "c"


def test_progress_line_shows_done_rate_and_time_left():
    import io
    import time

    from quadnav.campaigns.progress import CampaignProgress

    stream = io.StringIO()
    bar = CampaignProgress("demo", total=100, already_done=20, stream=stream, log_interval_s=0)
    bar.start()
    time.sleep(0.05)
    bar.update(10)
    line = stream.getvalue().splitlines()[-1]
    assert line.startswith("demo [")
    assert "30/100 runs (20 resumed)" in line
    rate = float(line.split("runs/s")[0].split()[-1])
    assert 10 < rate < 10 / 0.05 + 1  # ten runs in a little over 0.05 s, resumed ones not counted
    assert "left 00:0" in line  # 70 runs at that rate: a few seconds
    bar.update(70)
    assert "100/100 runs" in stream.getvalue().splitlines()[-1]


def test_cluster_start_is_announced_before_the_bar(monkeypatch):
    """Issue 26: a local cluster's seconds of starting showed only ``0/200 runs 0.00 runs/s``
    (or nothing); the engine now says what it starts and when it is ready, on the bar's
    stream, and nothing with the bar off. A remote scheduler says nothing before it answers
    (its connection errors stay one line)."""
    import io

    from quadnav.campaigns import engine
    from quadnav.campaigns.progress import CampaignProgress

    monkeypatch.setattr(engine, "_connect", lambda *a: ("client", "cluster"))
    stream = io.StringIO()
    bar = CampaignProgress("demo", total=200, stream=stream)
    assert engine._start(bar, None, 2, None, None) == ("client", "cluster")
    lines = stream.getvalue().splitlines()
    assert lines[0] == "demo: starting a local cluster of 2 workers ..."
    assert lines[1].startswith("demo: cluster ready in ") and lines[1].endswith(" s")
    assert len(lines) == 2

    stream = io.StringIO()
    bar = CampaignProgress("demo", total=200, stream=stream)
    engine._start(bar, "tls://10.0.0.5:8786", None, None, 5.0)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("demo: connected to tls://10.0.0.5:8786 in ")

    stream = io.StringIO()
    engine._start(CampaignProgress("demo", 200, stream=stream), None, 1, None, None)
    assert stream.getvalue().startswith("demo: starting a local cluster of 1 worker ...\n")

    quiet = io.StringIO()
    engine._start(CampaignProgress("demo", 200, stream=quiet, enabled=False), None, 2, None, None)
    assert quiet.getvalue() == ""
