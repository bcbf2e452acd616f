"""Settings that do nothing say so (quadnav.sim.inert, issue 26 item 2).

Every rule of the table is tried on a shipped scenario both ways: the field set under the switch
that leaves it unused is reported under that rule; the same field with the switch the other way
is not reported at all. A sample of cheap rows is flown both ways and must give the same flight
bit for bit; the CLI prints one warning line per rule, only for what the user set.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

import quadnav
from quadnav.cli.main import main
from quadnav.sim.faults import FAULT_KINDS
from quadnav.sim.inert import RULES, _fields, given_fields, inert_settings, inert_warnings
from quadnav.sim.loop import simulate
from quadnav.sim.scenarios import builtin_scenarios, load_scenario
from quadnav.sim.threats import register_threat

PAPER = "fig9-multimode"  # paper switching, simple receiver, no IMU part, PI-D
FUSED = "outage-barometer"  # fused EKF on an ICM-42688-P with a barometer, simple receiver
URBAN = "urban-delivery"  # fused, geometry receiver with NLOS, C/N0 scatter, RAIM FDE
PX4 = "failsafe-px4"  # fused EKF with PX4's failsafe emulated
TO_FUSED = {"estimator.strategy": "fused-ekf", "imu.preset": "icm42688p"}
TO_PAPER = {"estimator.strategy": "paper-switching", "barometer.preset": "none"}
STATION = [[0.0, 0.0, 1.5]]


@njit
def _never_flown(t, dt, imu, gnss, consts, x, P, nav, cov):
    pass


#: A registered estimator (quadnav.register_estimator), for its rule: it is loaded, not flown.
quadnav.register_estimator(
    "inert-own", _never_flown, lambda s, x0: ((), np.zeros(1), np.zeros((1, 1)))
)
OWN = {"estimator.strategy": "inert-own"}
ESKF = {"estimator.strategy": "eskf"}

#: (field, value, (scenario, changes) where it is unused, (scenario, changes) where it is used)
CASES = [
    ("imu.rate_hz", 500.0, (PAPER, {}), (PAPER, {"imu.preset": "icm42688p",
                                                  "accelerometer.model": "strapdown"})),
    ("imu.preset", "icm42688p", (PAPER, {}), (PAPER, {"accelerometer.model": "strapdown"})),
    ("accelerometer.noise_mps2", 0.1, (PAPER, {}), (PAPER, {"accelerometer.model": "strapdown"})),
    ("accelerometer.attitude_noise_rad", 0.02, (PAPER, {"accelerometer.model": "strapdown"}),
     (PAPER, {})),
    ("gyro.attitude_noise_rad", 0.02, (FUSED, {}), (FUSED, TO_PAPER)),
    ("gnss.uere_m", 0.5, (PAPER, {}), (PAPER, {"gps.model": "geometry"})),
    ("gnss.facade_material", "brick", (URBAN, {"gnss.nlos": False}), (URBAN, {})),
    ("gnss.raim_max_exclusions", 1, (URBAN, {"gnss.raim_fde": False}), (URBAN, {})),
    ("gnss.cn0_correlation_time_s", 2.0, (URBAN, {"gnss.cn0_sigma_db": 0.0}), (URBAN, {})),
    ("gps.denial.start_s", 50.0, (PAPER, {"gps.denial.duration_s": 0.0}), (PAPER, {})),
    ("wind.altitude_m", 30.0, (PAPER, {}), (PAPER, {"wind.turbulence": "dryden"})),
    ("estimator.alpha", 0.5, (FUSED, {}), (FUSED, TO_PAPER)),
    ("estimator.process_noise_pos", 0.01, (PAPER, {"estimator.enabled": False}), (PAPER, {})),
    ("estimator.dead_reckoning_position_std_m", 2.0, (PAPER, {}),
     (PAPER, {"estimator.accelerometer_update": "paper"})),
    ("estimator.accel_noise_density", 0.01, (PAPER, {"estimator.accelerometer_update": "paper"}),
     (PAPER, {})),
    ("estimator.ahrs_kp", 0.3, (PAPER, {}), (PAPER, {"imu.preset": "icm42688p",
                                                     "accelerometer.model": "strapdown"})),
    ("fusion.position_gate_sigma", 4.0, (PAPER, {}), (PAPER, TO_FUSED)),
    ("fusion.position_gate_sigma", 4.0, (URBAN, OWN), (URBAN, {"estimator.strategy": "fused-ekf"})),
    # The built-in ESKF reads the gates, not the sigma points or the dead-reckoning time-out.
    ("fusion.alpha", 0.5, (URBAN, ESKF), (URBAN, {"estimator.strategy": "fused-ukf"})),
    ("fusion.dead_reckoning_timeout_s", 4.0, (URBAN, ESKF),
     (URBAN, {"estimator.strategy": "fused-ekf"})),
    ("fusion.position_gate_sigma", 4.0, (PAPER, {}), (URBAN, ESKF)),
    ("fusion.gnss_error_correlation_s", 1.0, (PAPER, {}), (PAPER, {"gps.model": "geometry"})),
    ("fusion.alpha", 0.5, (FUSED, {}), (FUSED, {"estimator.strategy": "fused-ukf"})),
    ("fusion.consistency_window", 5, (FUSED, {"fusion.gnss_consistency": "off"}), (FUSED, {})),
    ("modes.failsafe_descent_mps", 1.0, (PX4, {}), (PX4, {"failsafe.kind": "none"})),
    ("modes.failsafe_descent_mps", 1.0, (FUSED, {"modes.failsafe": "hold"}), (FUSED, {})),
    ("control.kp_x", 3.0, (PAPER, {"control.law": "geometric"}), (PAPER, {})),
    ("control.geometric.zeta_xy", 0.7, (PAPER, {}), (PAPER, {"control.law": "geometric"})),
    ("barometer.gate_sigma", 4.0, (FUSED, {"barometer.preset": "none"}), (FUSED, {})),
    ("ranging.max_range_m", 50.0, (FUSED, {}), (FUSED, {"ranging.stations_m": STATION})),
    ("beacons.max_range_m", 40.0, (FUSED, {}), (FUSED, {"beacons.positions_m": STATION})),
    ("map.half_width_m", 4.0, (FUSED, {}), (FUSED, {"map.enabled": True})),
    ("magnetometer.gate_sigma", 4.0, (FUSED, {}), (FUSED, {"magnetometer.preset": "lis3mdl"})),
    ("failsafe.com_pos_fs_delay_s", 2.0, (FUSED, {}), (FUSED, {"failsafe.kind": "px4"})),
    ("failsafe.com_pos_fs_delay_s", 2.0, (PX4, {"failsafe.kind": "ardupilot"}), (PX4, {})),
    ("failsafe.fs_dr_timeout_s", 20.0, (PX4, {}), (PX4, {"failsafe.kind": "ardupilot"})),
    ("failsafe.com_pos_fs_eph_m", 3.0, (PAPER, {"failsafe.kind": "px4"}), (PX4, {})),
]  # fmt: skip


@njit
def _probe(t, epoch, consts, x_true, gnss):
    pass


# faults.gnss_custom names a registered threat: one for its case below
register_threat("inert-probe", _probe, lambda scenario, rng: ())


def _fault_case(kind: str):
    """A fault's first parameter after its start and duration (or its duration): unused while
    the fault is off."""
    sc = load_scenario(FUSED)
    table = sc.to_dict()["faults"][kind]
    name = next((k for k in table if k not in ("start_s", "duration_s")), "duration_s")
    value = table[name]
    if isinstance(value, str):
        value = {"axis": "y", "kind": "nan", "threat": "inert-probe"}[name]
    elif isinstance(value, list):
        value = [v + 1.0 for v in value]
    elif isinstance(value, bool):  # pragma: no cover - no fault has one first
        value = not value
    elif value is None:
        value = 3.0
    elif isinstance(value, int):
        value = 2 if value != 2 else 3
    else:
        value = value * 2.0 if value else 0.5
    field = f"faults.{kind}.{name}"
    return field, value, (FUSED, {}), (FUSED, {f"faults.{kind}.start_s": 10.0})


CASES += [_fault_case(kind) for kind in FAULT_KINDS]


def _scenario(where, field=None, value=None):
    name, changes = where
    changes = dict(changes)
    if field is not None:
        changes[field] = value
    return load_scenario(name, changes)


def _rule_of(sc, field):
    return next((hit.rule for hit in inert_settings(sc) if hit.field == field), None)


@pytest.mark.parametrize(("field", "value", "unused", "used"), CASES, ids=[c[0] for c in CASES])
def test_rule_warns_under_its_switch_only(field, value, unused, used):
    rule = _rule_of(_scenario(unused, field, value), field)
    assert rule is not None, f"{field} = {value!r} is unused in {unused} but not reported"
    assert rule.unused_when(_scenario(unused)), "the rule's condition holds without the field"
    assert _rule_of(_scenario(used, field, value), field) is None, f"{field} reported in {used}"


def test_every_rule_is_tried_and_names_real_fields():
    tried = set()
    for field, value, unused, _ in CASES:
        tried.add(id(_rule_of(_scenario(unused, field, value), field)))
    for rule in RULES:
        assert _fields(rule), f"rule {rule.because!r} names no field"
        assert id(rule) in tried, f"no case tries the rule {rule.because!r} ({rule.fields})"


def test_defaults_and_shipped_scenarios_named_alone_say_nothing():
    for name in builtin_scenarios():
        sc = load_scenario(name)
        assert inert_warnings(sc, given_fields(name)) == [], name
    # The same fields written in a file of the user's are the user's.
    sc = load_scenario("threat-jamming")
    assert inert_warnings(sc) != []


def test_given_fields_file_and_overrides(tmp_path):
    assert given_fields(PAPER, ["imu.preset", "modes.strategy"]) == {"imu.preset", "modes.selector"}
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\n[wind]\naltitude_m = 30.0\n[gps.denial]\nstart_s = 10.0\n')
    assert given_fields(str(path)) == {"name", "wind.altitude_m", "gps.denial.start_s"}
    sc = load_scenario(str(path))
    lines = inert_warnings(sc, given_fields(str(path)))
    assert len(lines) == 2 and lines[0].startswith("gps.denial.start_s has no effect")
    # a field set to its default value changes nothing and is not reported
    sc = load_scenario(PAPER, {"wind.altitude_m": 10.0})
    assert inert_warnings(sc, given_fields(PAPER, ["wind.altitude_m"])) == []


def test_cli_run_and_validate_warn_one_line_per_rule(tmp_path, capsys):
    code = main(
        ["validate", PAPER, "--set", "imu.preset=icm42688p", "--set", "wind.altitude_m=30",
         "--set", "wind.airspeed_mps=3"]
    )  # fmt: skip
    err = capsys.readouterr().err.splitlines()
    assert code == 0
    assert len(err) == 2, err
    assert err[0].startswith("quadnav: warning: imu.preset has no effect in this run: ")
    assert "accelerometer.model = 'paper'" in err[0]
    assert err[1].startswith("quadnav: warning: wind.altitude_m, wind.airspeed_mps have no effect")
    # the README's example changes the outage only
    assert main(["validate", PAPER, "--set", "gps.denial.duration_s=20"]) == 0
    assert capsys.readouterr().err == ""
    # run: the warning comes before the flight; the resolved scenario.toml it writes lists
    # every field, and running it again warns about the same field only
    out = tmp_path / "run"
    argv = ["run", "fig7-gps", "-o", str(out), "--set", "physics.duration_s=1", "--no-plots",
            "--no-report", "-q", "--set", "control.geometric.zeta_xy=0.7"]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "quadnav: warning: control.geometric.zeta_xy has no effect in this run: control.law = "
        "'pid' (the geometric controller's gains)"
    ]
    again = ["run", str(out / "scenario.toml"), "-o", str(tmp_path / "again"), "-q", "--no-plots",
             "--no-report"]  # fmt: skip
    assert main(again) == 0
    assert capsys.readouterr().err.splitlines() == err


#: Cheap rows flown both ways on one short flight (one loop variant): bit for bit the same.
FLOWN = [
    ("wind.altitude_m", 30.0),
    ("wind.airspeed_mps", 2.0),
    ("control.geometric.zeta_xy", 0.5),
    ("fusion.position_gate_sigma", 3.0),
    ("gnss.uere_m", 2.0),
    ("accelerometer.noise_mps2", 1.0),
    ("accelerometer.bias_mps2", 1.0),
    ("estimator.dead_reckoning_position_std_m", 5.0),
    ("faults.motor.efficiency", 0.5),
    ("failsafe.com_pos_fs_delay_s", 3.0),
    ("gps.denial.start_s", 0.5),
    ("barometer.gate_sigma", 3.0),
]
SHORT = {"physics.duration_s": 1.5, "gps.denial.duration_s": 0.0}


def _same_flight(a, b) -> None:
    for name in ("time", "state", "estimate", "covariance_diag", "reference", "mode", "inputs",
                 "motor_speeds", "nees", "nis"):  # fmt: skip
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.events == b.events and a.end_reason == b.end_reason


def test_inert_rows_fly_bit_for_bit_the_same():
    base = load_scenario(PAPER, SHORT)
    ref = simulate(base, seed=4)
    for field, value in FLOWN:
        sc = base.with_overrides({field: value})
        assert any(hit.field == field for hit in inert_settings(sc)), field
        _same_flight(ref, simulate(sc, seed=4))
    # and a used field does change the flight (the comparison can fail)
    used = simulate(base.with_overrides({"control.kp_x": 3.0}), seed=4)
    assert not np.array_equal(ref.state, used.state)


def test_readme_imu_preset_flies_the_same_in_the_same_loop():
    """The README's example once was ``--set imu.preset=icm42688p`` on fig9: no effect, and
    no loop variant of its own to compile (it cost a new user 56 s): the part nothing reads
    is not sampled."""
    from quadnav.sim.loop import prepare

    base = load_scenario(PAPER, {"physics.duration_s": 1.5, "gps.denial.start_s": 0.5,
                                 "gps.denial.duration_s": 0.5})  # fmt: skip
    sc = base.with_overrides({"imu.preset": "icm42688p", "imu.rate_hz": 500.0})
    assert {h.field for h in inert_settings(sc)} == {"imu.preset", "imu.rate_hz"}
    assert prepare(sc, 2).key == prepare(base, 2).key
    _same_flight(simulate(base, seed=2), simulate(sc, seed=2))
    # read by accelerometer mode, the part is sampled: a loop variant of its own
    read = sc.with_overrides({"accelerometer.model": "strapdown"})
    assert prepare(read, 2).key.imu and not prepare(sc, 2).key.imu
