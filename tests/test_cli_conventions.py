"""The command line's conventions (issue 10, item 3), as a user meets them: ``-o/--out``,
``--set``, ``--seeds N --seed-start S``, ``--no-plots``/``--no-progress``/``--quiet``, one error
prefix, a description on every command, ``quadnav campaigns``, a ``scenario.toml`` that flies
the same flight again, and earlier spellings that still work with a one-line warning."""

import argparse
import json
import subprocess
import sys
import warnings

import pytest

import quadnav
from quadnav.cli.main import build_parser, main
from quadnav.fileio import dumps_json
from quadnav.sim.scenarios import DeprecatedFieldWarning, load_scenario, scenario_from_dict

SHORT = (
    'name = "short"\n[physics]\nduration_s = 30.0\n[gps.denial]\nstart_s = 22.0\nduration_s = 3.0\n'
)
WARNING = "quadnav: warning: "
ERROR = "quadnav: error: "


@pytest.fixture
def short_file(tmp_path):
    p = tmp_path / "short.toml"
    p.write_text(SHORT)
    return p


def _subcommands():
    """Each subcommand's parser, by name."""
    parser = build_parser()
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def _one_error_line(capsys, *needles):
    """The command's stderr is one ``quadnav: error:`` line holding every needle."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(ERROR) and not err[0].startswith(ERROR + "quadnav"), err[0]
    for n in needles:
        assert n in err[0], (n, err[0])
    return err[0]


def _nothing_written(tmp_path, out):
    assert not out.exists() and not list(tmp_path.glob(".quadnav-*"))


# ------------------------------------------------------------------------------ help, listing


def test_every_command_has_a_description():
    for name, parser in _subcommands().items():
        assert parser.description and len(parser.description) > 20, name


def test_help_shows_the_description(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "same seeds" in out and "--seed-start" in out and "--seeds N" in out
    assert "\n  --seed " not in out  # the deprecated spelling is not advertised


def test_campaigns_lists_the_shipped_campaigns_with_descriptions(capsys):
    from quadnav.campaigns.spec import builtin_campaigns

    assert main(["campaigns"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    shipped = builtin_campaigns()
    assert len(lines) == len(shipped) >= 1
    for line, (name, desc) in zip(lines, shipped.items(), strict=True):
        assert line.startswith(name) and desc and line.endswith(desc)


# ------------------------------------------------------------------------------ -o/--out


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "fig9-multimode"],
        ["reproduce"],
        ["compare", "fig9-multimode"],
        ["consistency", "fig9-multimode"],
        ["campaign", "outage-duration"],
        ["campaign-report", "somewhere"],
    ],
)
def test_every_writing_command_takes_o_and_out(argv):
    parser = build_parser()
    assert parser.parse_args([*argv, "-o", "a"]).out == "a"
    assert parser.parse_args([*argv, "--out", "b"]).out == "b"


@pytest.mark.parametrize(
    ("command", "flags"),
    [
        ("run", ("--no-plots", "--no-progress", "--quiet")),
        ("reproduce", ("--no-plots", "--no-progress", "--quiet")),
        ("compare", ("--no-plots", "--no-progress", "--quiet")),
        ("consistency", ("--no-plots", "--no-progress", "--quiet")),
        ("campaign", ("--no-progress", "--quiet")),  # draws no figures
        ("campaign-report", ("--no-plots", "--quiet")),  # shows no progress
    ],
)
def test_output_flags_where_a_command_plots_or_shows_progress(command, flags):
    help_text = _subcommands()[command].format_help()
    for flag in flags:
        assert flag in help_text, (command, flag)


# ------------------------------------------------------------------------------ errors


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "fig9-multimode", "-o", "x", "--seed", "-1"], "argument --seed"),
        (["run", "fig9-multimode"], "-o/--out"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
        (["compare", "fig9-multimode", "-o", "x", "--seeds", "0"], "argument --seeds"),
        (["compare", "fig9-multimode", "-o", "x", "--seed-start", "x"], "--seed-start"),
        (["consistency", "fig9-multimode", "-o", "x", "--strategies", "kalman"], "'kalman'"),
        (["run", "nope", "-o", "x"], "no scenario named 'nope'"),
        (["campaign", "nope", "-o", "x"], "no campaign named 'nope'"),
        (["campaigns", "-q"], "unrecognized arguments: -q (see quadnav campaigns --help)"),
    ],
)
def test_one_error_prefix_for_usage_and_input_errors(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    _one_error_line(capsys, needle)
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_usage_error_in_a_fresh_process_has_no_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "quadnav", "compare", "fig9-multimode", "--seeds", "many"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(ERROR) and "Traceback" not in proc.stderr
    assert "(see quadnav compare --help)" in lines[0]


# ------------------------------------------------------------------------------ --set


def test_set_values_are_toml_and_a_bare_word_is_a_string(capsys):
    argv = [
        "validate",
        "fig9-multimode",
        "--set",
        "gps.denial.start_s=80",
        "--set",
        "estimator.enabled=false",
        "--set",
        'imu.preset="icm42688p"',
        "--set",
        "accelerometer.model=strapdown",
        "--set",
        "gps.denial={duration_s = 7}",  # a table sets the fields it names, keeps the others
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "with 5 --set: ok" in out and "UKF off" in out
    args = build_parser().parse_args(argv)
    assert args.set == [
        ("gps.denial.start_s", 80),
        ("estimator.enabled", False),
        ("imu.preset", "icm42688p"),
        ("accelerometer.model", "strapdown"),
        ("gps.denial", {"duration_s": 7}),
    ]


@pytest.mark.parametrize(
    ("setting", "needles"),
    [
        ("gps.bogus=1", ("--set gps.bogus", "unknown field", "rate_hz")),
        ("gps.rate_hz=fast", ("--set gps.rate_hz", "must be a number", "'fast'")),
        ("gps.rate_hz=3", ("--set gps.rate_hz", "does not divide physics.rate_hz")),
        ("estimator.enabled=1", ("--set estimator.enabled", "true or false")),
        ("imu.preset=bmi088", ("--set imu.preset", "must be one of", "icm42688p")),
        ("gps=1", ("--set gps", "is a table")),
        ("gps.denial.start_s", ("argument --set", "FIELD=VALUE")),
        ("=3", ("argument --set", "FIELD=VALUE")),
    ],
)
@pytest.mark.parametrize("command", ["validate", "run", "compare", "consistency"])
def test_bad_set_is_one_line_exit_2_and_nothing_written(
    command, setting, needles, tmp_path, capsys
):
    out = tmp_path / "out"
    argv = [command, "fig9-multimode", "--set", setting]
    if command != "validate":
        argv += ["-o", str(out)]
    assert main(argv) == 2
    _one_error_line(capsys, *needles)
    _nothing_written(tmp_path, out)


@pytest.mark.parametrize(
    ("setting", "field", "value"),
    [
        ("faults.covariance.kind=nan", "faults.covariance.kind", "nan"),  # a documented value
        ("name=true", "name", "true"),
        ("name=inf", "name", "inf"),
        ("description=80", "description", "80"),
        ('name="nan"', "name", "nan"),  # quoted: a string as before
    ],
)
def test_a_bare_word_for_a_string_field_is_that_string(setting, field, value, capsys):
    """Issue 27: ``--set faults.covariance.kind=nan`` was read as the float NaN and refused
    ("must be a string, got nan"), though a bare word is documented to be a string."""
    from quadnav.cli.options import apply_sets

    argv = ["validate", "fig9-multimode", "--set", setting]
    assert main(argv) == 0, capsys.readouterr().err
    sc = apply_sets(load_scenario("fig9-multimode"), build_parser().parse_args(argv).set)
    node = sc
    for key in field.split("."):
        node = getattr(node, key)
    assert node == value


def test_a_bare_word_for_a_number_field_is_still_a_number(capsys):
    assert main(["validate", "fig9-multimode", "--set", "gps.rate_hz=nan"]) == 2
    _one_error_line(capsys, "--set gps.rate_hz", "finite number")


@pytest.mark.parametrize("setting", ["gps.rate_hz=5\nphysics.rate_hz=1", "name=a\nb", "name=a\r"])
def test_a_set_with_a_line_break_is_refused(setting, capsys):
    """Issue 27: TOML ended the value at the line break and dropped the rest unread
    (``gps.rate_hz=5\\nphysics.rate_hz=1`` set the GPS rate and said nothing)."""
    assert main(["validate", "fig9-multimode", "--set", setting]) == 2
    _one_error_line(capsys, "argument --set", "line break")


def test_set_twice_is_refused(capsys):
    argv = ["validate", "fig9-multimode", "--set", "gps.rate_hz=5", "--set", "gps.rate_hz=10"]
    assert main(argv) == 2
    _one_error_line(capsys, "--set gps.rate_hz", "given twice")
    argv = ["validate", "fig9-multimode", "--set", "gps.denial={start_s=9}"]
    assert main([*argv, "--set", "gps.denial.start_s=8"]) == 2
    _one_error_line(capsys, "--set gps.denial.start_s", "given twice")


def test_set_says_in_the_description_what_it_changed():
    """Issue 26: after ``--set gps.denial.duration_s=20`` the report, scenario.toml and the
    figures still said "5 s GPS denial"."""
    from quadnav.cli.options import apply_sets, parse_set

    base = load_scenario("fig9-multimode")
    sets = [parse_set("gps.denial.duration_s=20"), parse_set("estimator.enabled=false"),
            parse_set("imu.preset=icm42688p")]  # fmt: skip
    sc = apply_sets(base, sets)
    assert sc.description == (
        f"{base.description} [changed: gps.denial.duration_s=20, estimator.enabled=false, "
        "imu.preset=icm42688p]"
    )
    # a description the user gives is theirs; no --set, no change
    assert apply_sets(base, [parse_set("description=mine")]).description == "mine"
    assert apply_sets(base, []).description == base.description
    # however many changes, the description stays within its limit
    many = [parse_set(f"trajectory.waypoints_m={[[float(i), 0.0] for i in range(400)]}")]
    assert len(apply_sets(base, many).description) <= 4000


@pytest.mark.slow
def test_set_changes_the_run_and_its_scenario_toml(short_file, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["run", str(short_file), "-o", str(out), "--no-plots", "--no-report", "--quiet"]
    assert main([*argv, "--set", "gps.denial.duration_s=5", "--set", "name=set-test"]) == 0
    assert capsys.readouterr().out == ""
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "set-test"
    assert metrics["metrics"]["time_in_accelerometer_mode_s"] == pytest.approx(5.0, abs=0.11)
    assert load_scenario(str(out / "scenario.toml")).gps.denial.duration_s == 5.0


# ------------------------------------------------------------------------------ seeds


def test_the_resolved_scenario_toml_flies_the_same_flight_again(short_file, tmp_path, capsys):
    """``run --seed 7`` writes seed = 7 into scenario.toml, and flying that file (no --seed)
    gives the same metrics.json, byte for byte."""
    first, again = tmp_path / "first", tmp_path / "again"
    flags = ["--no-plots", "--no-report", "--timeseries", "none", "--quiet"]
    assert main(["run", str(short_file), "-o", str(first), "--seed", "7", *flags]) == 0
    assert load_scenario(str(first / "scenario.toml")).seed == 7
    assert main(["run", str(first / "scenario.toml"), "-o", str(again), *flags]) == 0
    assert json.loads((again / "metrics.json").read_text())["seed"] == 7
    assert (again / "metrics.json").read_bytes() == (first / "metrics.json").read_bytes()
    assert (again / "scenario.toml").read_bytes() == (first / "scenario.toml").read_bytes()


@pytest.mark.parametrize(("command", "default"), [("compare", 3), ("consistency", 20)])
def test_seeds_is_a_count_and_seed_start_the_first(command, default, capsys):
    parser = build_parser()
    args = parser.parse_args([command, "x", "-o", "o", "--seeds", "4", "--seed-start", "9"])
    assert (args.seeds, args.seed_start) == (4, 9)
    args = parser.parse_args([command, "x", "-o", "o"])
    assert (args.seeds, args.seed_start) == (default, None)  # None: from the scenario's seed
    assert capsys.readouterr().err == ""  # no deprecation warning for the current spelling


@pytest.mark.parametrize(
    ("flags", "shown"), [([], True), (["--no-progress"], False), (["--quiet"], False)]
)
def test_no_progress_and_quiet_turn_progress_off(flags, shown):
    from quadnav.cli.options import show_progress

    for command in ("run", "reproduce", "compare", "consistency"):
        argv = [command] + (["x"] if command != "reproduce" else []) + ["-o", "o", *flags]
        assert show_progress(build_parser().parse_args(argv)) is shown


@pytest.mark.parametrize("command", ["compare", "consistency"])
def test_the_earlier_seed_n_still_means_a_count_with_one_warning(command, capsys):
    """Before, ``compare --seed 5`` was argparse's abbreviation of ``--seeds 5`` (a count):
    it still is, for one release, and says so."""
    args = build_parser().parse_args([command, "x", "-o", "o", "--seed", "5"])
    assert (args.seeds, args.seed_start) == (5, None)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(WARNING)
    assert "--seed" in err[0] and "deprecated" in err[0] and "--seed-start" in err[0]


def test_compare_flies_the_seeds_asked_for(short_file, tmp_path, capsys):
    out = tmp_path / "cmp"
    argv = ["compare", str(short_file), "-o", str(out), "--strategies", "paper-switching"]
    assert main([*argv, "--seeds", "2", "--seed-start", "5", "--no-report", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""  # --no-progress: no [k/n] lines
    assert "paper-switching" in captured.out
    assert json.loads((out / "compare.json").read_text())["seeds"] == [5, 6]
    assert "seeds 5..6" in (out / "compare.md").read_text()
    assert not (out / "compare.html").exists()


def test_consistency_seed_start_no_plots_and_quiet(short_file, tmp_path, capsys):
    out = tmp_path / "cons"
    argv = ["consistency", str(short_file), "-o", str(out), "--seeds", "2", "--seed-start", "3"]
    assert main([*argv, "--no-plots", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""
    study = json.loads((out / "consistency.json").read_text())
    assert study["strategies"]["paper-switching"]["seeds"] == [3, 4]
    assert not list(out.glob("*.png"))
    md = (out / "consistency.md").read_text()
    assert "(3..4)" in md and ".png" not in md


def test_run_progress_and_quiet(short_file, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["run", str(short_file), "-o", str(out), "--no-plots", "--no-report", "--no-progress"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "wrote" in captured.out
    assert not (out / "flight.png").exists() and not (out / "report.html").exists()


# ------------------------------------------------------------------------------ campaign-report


def test_campaign_report_no_plots_no_report_quiet(tmp_path, capsys, monkeypatch):
    from figure_checks import fake_campaign

    import quadnav.campaigns.report as report

    monkeypatch.setattr(report, "load_results", lambda out: fake_campaign([1.0] * 6))
    out = tmp_path / "rep"
    argv = ["campaign-report", str(tmp_path), "-o", str(out), "--no-plots", "--no-report", "-q"]
    assert main(argv) == 0
    assert capsys.readouterr().out == ""
    names = {p.name for p in out.iterdir()}
    assert {"summary.csv", "summary.md"} <= names
    assert not {n for n in names if n.endswith((".png", ".html"))}


# ------------------------------------------------------------------------------ strategy names


def test_validate_names_the_estimation_strategy_not_the_mode_selector(capsys):
    argv = ["validate", "fig9-multimode", "--set", "estimator.strategy=fused-ekf"]
    assert main([*argv, "--set", "imu.preset=icm42688p"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "estimator.strategy fused-ekf" in first
    nav = first.split("220 s, ")[1]
    assert "selector" not in nav and "multimode" not in nav and "UKF" not in nav
    assert main(["validate", "fig8-denied-no-fallback"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "estimator.strategy paper-switching, modes.selector gps_only, UKF on" in first


def test_modes_strategy_is_read_as_modes_selector_with_a_warning():
    with pytest.warns(DeprecatedFieldWarning, match="modes.strategy is now called modes.selector"):
        old = scenario_from_dict({"modes": {"strategy": "gps_only"}})
    assert old == scenario_from_dict({"modes": {"selector": "gps_only"}})
    assert "selector" in old.to_toml() and 'strategy = "gps_only"' not in old.to_toml()
    base = load_scenario("fig9-multimode")
    with pytest.warns(DeprecatedFieldWarning):
        assert base.with_overrides({"modes.strategy": "gps_only"}).modes.selector == "gps_only"
    with pytest.warns(DeprecatedFieldWarning):
        assert base.with_overrides(modes__strategy="gps_only").modes.selector == "gps_only"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the shipped scenarios use the current name
        assert load_scenario("fig8-denied-no-fallback").modes.selector == "gps_only"


def test_both_names_of_the_selector_are_refused():
    from quadnav.validation import ScenarioError

    with pytest.raises(ScenarioError, match=r"^modes: strategy .* and selector are both given"):
        scenario_from_dict({"modes": {"strategy": "gps_only", "selector": "multimode"}})


def test_a_campaign_with_the_earlier_name_still_loads():
    from quadnav.campaigns.spec import campaign_from_dict

    with pytest.warns(DeprecatedFieldWarning):
        c = campaign_from_dict(
            {
                "scenario": "fig9-multimode",
                "seeds_per_point": 1,
                "grid": {"modes.strategy": ["multimode", "gps_only"]},
            }
        )
    assert c.override_paths == ("modes.selector",)
    assert [p.scenario.modes.selector for p in c.points] == ["multimode", "gps_only"]


def test_old_field_name_on_the_command_line_is_one_warning_line(tmp_path, capsys):
    f = tmp_path / "old.toml"
    f.write_text('[modes]\nstrategy = "gps_only"\n')
    assert main(["validate", str(f)]) == 0
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(WARNING) and "modes.selector" in err[0]
    assert "modes.selector gps_only" in captured.out
    assert main(["validate", "fig9-multimode", "--set", "modes.strategy=gps_only"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(WARNING)


@pytest.mark.slow
def test_reproduce_no_plots_no_report_quiet(tmp_path, capsys):
    out = tmp_path / "paper"
    argv = ["reproduce", "-o", str(out), "--only", "paper", "--no-plots", "--no-report", "--quiet"]
    assert main(argv) == 0
    assert capsys.readouterr().out == ""
    assert (out / "summary.json").exists() and (out / "fig9-multimode" / "metrics.json").exists()
    assert not list(out.rglob("*.png")) and not list(out.rglob("*.html"))
    # The full-rate logs are Parquet by default (issue 26: six 18.6 MB CSVs before), and each
    # loads back into the run it logged: the metrics of summary.json again.
    assert not list(out.rglob("*.csv"))
    summary = json.loads((out / "summary.json").read_text())
    for name, metrics in summary.items():
        assert (out / name / "timeseries.parquet").is_file()
        back = json.loads(dumps_json(quadnav.load_run(out / name).metrics()))
        assert back == metrics, name


def test_written_summary_counts_files_and_sizes_per_folder(tmp_path):
    """Issue 26: ``quadnav reproduce`` wrote ~145 MB without saying so; it now ends with one
    line per folder (files at the top, then each sub-folder with everything under it) and a
    total, in sizes a person reads. The marker dot file is not counted."""
    from quadnav.cli.output import human_size, written_summary

    assert [human_size(n) for n in (0, 812, 4_100, 27_300_000, 1.2e9)] == [
        "0 B", "812 B", "4.1 kB", "27.3 MB", "1.2 GB"
    ]  # fmt: skip
    out = tmp_path / "out"
    (out / "fig7-gps" / "plots").mkdir(parents=True)
    (out / "empty").mkdir()
    (out / "summary.json").write_bytes(b"x" * 10)
    (out / ".quadnav-output.json").write_bytes(b"{}")
    (out / "fig7-gps" / "flight.npz").write_bytes(b"0" * 2_500_000)
    (out / "fig7-gps" / "plots" / "a.png").write_bytes(b"0" * 500_000)
    lines = written_summary(out)
    assert [ln.split()[0] for ln in lines] == [f"{out}/", f"{out}/fig7-gps/", "total"]
    assert lines[0].split()[1:] == ["1", "file", "10", "B"]
    assert lines[1].split()[1:] == ["2", "files", "3.0", "MB"]
    assert lines[2].split()[1:] == ["3", "files", "3.0", "MB"]
    assert written_summary(tmp_path / "nothing") == []
