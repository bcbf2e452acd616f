"""Scenario files: loading, overrides, round trips and one-line errors naming the field."""

import dataclasses

import pytest

import quadnav
from quadnav import Scenario, ScenarioError, load_scenario
from quadnav.sim.scenarios import builtin_scenarios, scenario_from_dict

PAPER = (
    "fig7-gps",
    "fig8-denied-no-fallback",
    "fig9-multimode",
    "fig10-no-ukf",
    "fig10-ukf",
    "urban-delivery",
)


def test_builtin_scenarios_are_shipped_and_valid():
    names = builtin_scenarios()
    for name in PAPER:
        assert name in names and names[name]
        sc = load_scenario(name)
        assert sc.name == name


def test_paper_scenarios_encode_the_experiments():
    assert load_scenario("fig7-gps").gps.denial.duration_s == 0.0
    f8 = load_scenario("fig8-denied-no-fallback")
    assert (f8.modes.selector, f8.gps.denial.start_s, f8.gps.denial.duration_s) == (
        "gps_only",
        70.0,
        5.0,
    )
    f9 = load_scenario("fig9-multimode")
    assert (f9.modes.selector, f9.gps.denial.start_s, f9.gps.denial.duration_s) == (
        "multimode",
        70.0,
        5.0,
    )
    assert load_scenario("fig10-ukf").estimator.enabled
    assert not load_scenario("fig10-no-ukf").estimator.enabled
    assert load_scenario("fig10-ukf").gps.denial.duration_s == 30.0
    # Table 1 is the default vehicle and gains.
    assert f9.vehicle.mass_kg == 0.8 and f9.control.kd_x == 2.8 and f9.control.kd_yaw == 0.7997
    # The path: take off, then 200 s out and back (the paper's experiment).
    t, p = f9.trajectory.knots()
    assert t[-1] - f9.trajectory.takeoff_end_s == pytest.approx(200.0)
    assert tuple(p[-1, :2]) == f9.trajectory.start_xy_m
    assert f9.physics.duration_s == 220.0


def test_scenarios_are_frozen():
    sc = load_scenario("fig9-multimode")
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.gps.rate_hz = 5.0


def test_overrides_by_dotted_path_and_keywords():
    sc = load_scenario(
        "fig9-multimode", {"gps.denial.duration_s": 10, "accelerometer.model": "strapdown"}
    )
    assert sc.gps.denial.duration_s == 10.0 and sc.accelerometer.model == "strapdown"
    sc2 = load_scenario("fig9-multimode", gps__rate_hz=5)
    assert sc2.gps.rate_hz == 5.0
    with pytest.raises(ScenarioError, match=r"^gps\.rat: unknown field; gps has: .*rate_hz"):
        sc.with_overrides({"gps.rat": 1})


def test_toml_round_trip(tmp_path):
    sc = load_scenario("fig10-no-ukf", {"trajectory.waypoints_m": [[1.0, 2.0], [3.0, 4.0]]})
    path = tmp_path / "copy.toml"
    path.write_text(sc.to_toml())
    again = load_scenario(path)
    assert again == sc


def test_user_copy_of_a_builtin_changes_one_field(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\n[gps.denial]\nstart_s = 50.0\nduration_s = 12.5\n')
    sc = load_scenario(path)
    assert sc.gps.denial.duration_s == 12.5 and sc.name == "mine"
    assert sc.vehicle == Scenario().vehicle


BAD = [
    ("[gps\nrate_hz = 1", r"TOML syntax error"),
    ("[gps]\nrate = 10", r"^gps\.rate: unknown field; allowed: rate_hz, "),
    ("[gps]\nrate_hz = 'ten'", r"^gps\.rate_hz: must be a number, got 'ten'$"),
    ("[gps]\nrate_hz = 0.0", r"^gps\.rate_hz: must be between 0\.1 and 1000, got 0\.0$"),
    ("[gps]\nrate_hz = 3", r"^gps\.rate_hz: gps\.rate_hz = 3 does not divide physics\.rate_hz"),
    ("[control]\nrate_hz = 300", r"^control\.rate_hz: .*does not divide physics\.rate_hz = 1000"),
    ("[gps.denial]\nstart_s = 219\nduration_s = 5", r"^gps\.denial: outage 219-224 s ends after"),
    ("[modes]\nselector = 'gps-only'", r"^modes\.selector: must be one of 'multimode', 'gps_only'"),
    ("[accelerometer]\nmodel = 'imu'", r"^accelerometer\.model: must be one of 'paper', 'strap"),
    ("[modes]\nmin_satellites = 4.5", r"^modes\.min_satellites: must be an integer, got 4\.5$"),
    ("[estimator]\nenabled = 1", r"^estimator\.enabled: must be true or false, got 1$"),
    ("[trajectory]\nwaypoints_m = [[1, 2], [3]]", r"^trajectory\.waypoints_m\[1\]: must be"),
    ("seed = -1", r"^seed: must be an integer from 0"),
    ("gps = 3", r"^gps: must be a table of GPSParams fields"),
    ("[motors]\nmax_speed_radps = 200", r"^motors\.max_speed_radps: gives a thrust-to-weight"),
    ("[vehicle]\nmass_kg = nan", r"^vehicle\.mass_kg: must be a finite number"),
    ("[imu]\npreset = 'bmi088'", r"^imu\.preset: must be one of 'none', 'icm42688p'"),
    ("[imu]\npreset = 'mpu6000'\nrate_hz = 300", r"^imu\.rate_hz: .*does not divide"),
    ("[gps]\nmodel = 'sky'", r"^gps\.model: must be one of 'simple', 'geometry'"),
    ("[world]\nbuildings = [[0, 1, 0, 1]]", r"^world\.buildings\[0\]: must be a list of 5"),
    ("[world]\nbridges = [[0, 1, 0, 1, 5, 4]]", r"^world\.bridges\[0\]\.bottom_m: must be below"),
    ("[estimator]\nstrategy = 'fused-pf'", r"^estimator\.strategy: must be one of 'paper-sw"),
    ("[estimator]\nstrategy = 'fused-ekf'", r"^estimator\.strategy: 'fused-ekf' is driven by"),
    ("[wind]\naltitude_m = 1.0", r"^wind\.altitude_m: the Dryden low-altitude model"),
    ("[motors]\ntime_constant_s = -0.1", r"^motors\.time_constant_s: must be between 0"),
    ("[modes]\nfailsafe = 'land'", r"^modes\.failsafe: must be one of 'descend', 'hold'"),
    ("[gnss]\nconstellations = ['gps', 'beidou']", r"^gnss\.constellations\[1\]: must be one"),
]


@pytest.mark.parametrize(("text", "pattern"), BAD)
def test_bad_scenarios_give_one_line_naming_the_field(tmp_path, text, pattern):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=pattern) as info:
        load_scenario(path)
    assert "\n" not in str(info.value)


def test_unknown_scenario_name_lists_the_builtins():
    with pytest.raises(ScenarioError, match="no scenario named 'fig11'; built-in: .*fig10-no-ukf"):
        load_scenario("fig11")


def test_every_parameter_field_is_documented():
    # Meta-test: each field of each parameter object is named in its class docstring.
    missing = []
    for section in dataclasses.fields(Scenario):
        value = getattr(Scenario(), section.name)
        if not dataclasses.is_dataclass(value):
            continue
        cls = type(value)
        for f in dataclasses.fields(cls):
            if f.name not in (cls.__doc__ or ""):
                missing.append(f"{cls.__name__}.{f.name}")
    assert not missing, missing


def test_scenario_from_dict_matches_defaults():
    assert scenario_from_dict({}) == Scenario()
    assert quadnav.Scenario().physics.rate_hz == 1000.0


@pytest.mark.parametrize("digits", [102, 401])
def test_an_integer_beyond_a_float_is_refused_in_a_file_and_in_a_set(tmp_path, digits):
    """An integer literal of hundreds of digits cannot become a float: a ScenarioError naming
    the field, not an OverflowError (in a scenario file and as an override)."""
    big = "1" + "0" * (digits - 1)
    with pytest.raises(ScenarioError, match=r"physics\.duration_s: .*integer of \d+ digits"):
        quadnav.load_scenario("fig7-gps", {"physics.duration_s": int(big)})
    path = tmp_path / "big.toml"
    path.write_text(f'name = "big"\n[physics]\nduration_s = {big}\n')
    with pytest.raises(ScenarioError, match=r"physics\.duration_s"):
        quadnav.load_scenario(path)
