"""Issue 11, "a fault matrix for the flight itself": every fault of ``[faults]`` flown on a
shipped scenario ends completed or with the right event (never an exception), writes a strict
``metrics.json``, and shows its physical signature in the log or in the sensor stage."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib

import numba
import numpy as np
import pytest

import quadnav
from quadnav import ScenarioError
from quadnav.campaigns.spec import campaign_from_dict
from quadnav.navigation.fused import make_fusion_workspace
from quadnav.navigation.paper_ukf import make_workspace
from quadnav.sensors.imu import imu_error_sample
from quadnav.sim import stages
from quadnav.sim.faults import (
    DEG,
    FULL_SCALE,
    G0,
    FaultParams,
    fault_arrays,
    wind_authority_mps,
)
from quadnav.sim.loop import CLOCK_STOP, make_buffers, make_clock, prepare, run_prepared
from quadnav.sim.scenarios import load_scenario, scenario_from_dict
from quadnav.vehicle.wind import wind_rows

FUSED = {"estimator.strategy": "fused-ukf"}
#: fig10-no-ukf feeds the raw fix and attitude to the controller: the log's estimate is the
#: receiver's and the attitude sensor's output.
RAW = {"physics.duration_s": 60.0, "gps.denial.duration_s": 0.0}
PAPER = {"physics.duration_s": 80.0}  # fig9-multimode: its denial (70-75 s) inside the run
URBAN = {"physics.duration_s": 60.0}
FLIGHT_ENDS = {"completed", "crash", "collision", "loss_of_control", "diverged"}


def strict_json(text: str):
    def refuse(token):
        raise ValueError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def fly(tmp_path, name: str, overrides: dict):
    sc = load_scenario(name, overrides)
    res = quadnav.simulate(sc, seed=0)
    res.save(tmp_path, plots=False, timeseries="none")
    summary = strict_json((tmp_path / "metrics.json").read_text())
    assert summary["end_reason"] == res.end_reason
    return sc, res


def rows(res, t0: float, t1: float) -> np.ndarray:
    return (res.time >= t0) & (res.time < t1)


# --------------------------------------------------------------------------------------------
# the schedule as scenario fields (no flight)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"faults.motor.motor": 5}, "faults.motor.motor"),
        ({"faults.motor.efficiency": 1.5}, "faults.motor.efficiency"),
        ({"faults.gnss_jump.start_s": 500.0}, "faults.gnss_jump.start_s"),
        ({"faults.gnss_freeze.start_s": -1.0}, "faults.gnss_freeze.start_s"),
        ({"faults.gnss_jump.offset_m": [1.0, 2.0]}, "faults.gnss_jump.offset_m"),
        ({"faults.gyro_stuck.axis": "w"}, "faults.gyro_stuck.axis"),
        ({"faults.covariance.kind": "inf"}, "faults.covariance.kind"),
        ({"faults.imu_bias.start_s": 10.0}, "faults.imu_bias"),  # no IMU part
        ({"faults.imu_saturation.start_s": 1.0}, "faults.imu_saturation"),
        ({"faults.wind_gust.start_s": 1.0}, "faults.wind_gust"),  # the paper's airframe: no drag
        ({"faults.covariance.start_s": 1.0, "estimator.enabled": False}, "faults.covariance"),
        ({"faults.motor.start_s": "soon"}, "faults.motor.start_s"),
        ({"faults.imu_saturation.gyro_range_dps": 0.0}, "faults.imu_saturation.gyro_range_dps"),
    ],
)
def test_fault_fields_are_validated_with_one_line_naming_the_field(overrides, field):
    with pytest.raises(ScenarioError) as err:
        load_scenario("fig9-multimode", overrides)
    msg = str(err.value)
    assert msg.startswith(field + ":") and "\n" not in msg


def test_a_scenario_without_faults_has_an_inert_schedule():
    sc = load_scenario("urban-delivery")
    assert sc.faults.active() == ()
    window, _ = fault_arrays(sc)
    assert np.isinf(window).all()
    pa, pb = prepare(sc, 3), prepare(load_scenario("urban-delivery", {"faults.motor.motor": 3}), 3)
    a, b = pa.inputs, pb.inputs
    wind_a, wind_b = (wind_rows(x.wind, pa.rc.n_ticks + 1) for x in (a, b))  # as the loop draws
    assert wind_a[1:].std(axis=0).min() > 0.0  # turbulence drawn
    assert a.imu_noise.step_from == math.inf and not a.imu_noise.step.any()
    for x, y in zip(a.imu_noise, b.imu_noise, strict=True):
        assert np.array_equal(x, y)
    assert np.array_equal(wind_a, wind_b)


def test_fault_tables_round_trip_through_toml():
    sc = load_scenario(
        "urban-delivery",
        {"faults.gnss_jump.start_s": 20.0, "faults.imu_saturation.start_s": 5.0, **FUSED},
    )
    assert scenario_from_dict(tomllib.loads(sc.to_toml())) == sc


def test_imu_bias_step_is_added_to_the_imu_errors_in_its_window():
    base = {**URBAN, **FUSED}
    fault = {
        "faults.imu_bias.start_s": 20.0,
        "faults.imu_bias.duration_s": 10.0,
        "faults.imu_bias.accel_mps2": [0.5, -0.2, 0.0],
        "faults.imu_bias.gyro_dps": [0.0, 0.0, 1.0],
    }
    a = _imu_errors(prepare(load_scenario("urban-delivery", base), 0).inputs.imu_noise, 32000)
    b = _imu_errors(
        prepare(load_scenario("urban-delivery", {**base, **fault}), 0).inputs.imu_noise, 32000
    )
    t = np.arange(a.shape[0]) * 0.001  # the ICM-42688-P at 1 kHz, as the loop's k * dt
    inside = (t >= 20.0) & (t < 30.0)
    step = np.array([0.5, -0.2, 0.0, 0.0, 0.0, DEG])
    np.testing.assert_allclose(b[inside] - a[inside], np.broadcast_to(step, (inside.sum(), 6)))
    assert np.array_equal(a[~inside], b[~inside])


def _imu_errors(nz, n: int) -> np.ndarray:
    """The first ``n`` IMU samples' errors as the loop's sensor stage draws them."""
    bias, row, out = np.zeros(6), np.zeros(6), np.empty((n, 6))
    for i in range(n):
        imu_error_sample(i, nz, bias, row)
        out[i] = row
    return out


def test_wind_gust_is_added_to_the_wind_in_its_window():
    base = {**URBAN, "wind.turbulence": "none"}
    fault = {"faults.wind_gust.start_s": 10.0, "faults.wind_gust.duration_s": 5.0}
    pr = prepare(load_scenario("urban-delivery", {**base, **fault}), 0)
    w = wind_rows(pr.inputs.wind, pr.rc.n_ticks + 1)  # as the loop draws it, tick by tick
    t = np.arange(w.shape[0]) * 0.001  # the loop's k * dt
    gust = (t >= 10) & (t < 15)
    assert abs(gust.sum() - 5000) <= 1
    np.testing.assert_allclose(w[gust], np.broadcast_to([13.0, 1.0, 0.0], (gust.sum(), 3)))
    np.testing.assert_allclose(w[~gust], np.broadcast_to([-2.0, 1.0, 0.0], ((~gust).sum(), 3)))


def test_the_campaign_engine_sweeps_fault_fields():
    camp = campaign_from_dict(
        {
            "scenario": "fig9-multimode",
            "seeds_per_point": 1,
            "overrides": {"faults": {"motor": {"start_s": 30.0}}},
            "grid": {"faults.motor.efficiency": [0.0, 0.5, 0.9], "faults.motor.motor": [1, 3]},
        }
    )
    assert camp.n_points == 6
    seen = {
        (p.scenario.faults.motor.efficiency, p.scenario.faults.motor.motor) for p in camp.points
    }
    assert seen == {(e, m) for e in (0.0, 0.5, 0.9) for m in (1, 3)}
    assert all(p.scenario.faults.motor.start_s == 30.0 for p in camp.points)
    with pytest.raises(Exception, match="faults.motor.efficiency"):
        campaign_from_dict(
            {"scenario": "fig9-multimode", "seeds_per_point": 1,
             "grid": {"faults.motor.efficiency": [0.5, 2.0]}}
        )  # fmt: skip


# --------------------------------------------------------------------------------------------
# the stop flag (Ctrl-C reaches the loop through it)


def test_the_stop_flag_ends_the_run_with_an_interrupted_event():
    sc = load_scenario("fig7-gps", {"physics.duration_s": 20.0})
    pr = prepare(sc, 0)
    buf = make_buffers(pr.n_log)
    clock = make_clock()
    clock[CLOCK_STOP] = 1
    n_log, n_ev, _, end, _, _ = run_prepared(
        pr, buf, make_workspace(), make_fusion_workspace(), clock
    )
    assert end == quadnav.sim.results.EVENT_CODES["interrupted"] and n_log == 0
    assert buf.ev_kind[n_ev - 1] == end and buf.ev_time[n_ev - 1] == 0.0


def test_events_past_the_buffer_are_counted_and_the_end_is_kept():
    """A buffer of two events (one slot, one kept for the end): of fig9's two mode switches
    the second does not fit and is counted, and the motor loss that ends the run is kept."""
    sc = load_scenario(
        "fig9-multimode",
        {"physics.duration_s": 100.0, "faults.motor.start_s": 90.0, "faults.motor.efficiency": 0.0},
    )
    pr = prepare(sc, 0)
    whole = quadnav.simulate(sc, seed=0)
    assert whole.events_dropped == 0 and whole.end_reason == "loss_of_control"
    kinds = [e.kind for e in whole.events]
    assert kinds == ["mode_switch", "mode_switch", "loss_of_control"]
    buf = make_buffers(pr.n_log, n_events=2)
    n_log, n_ev, n_happened, end, sat, ctrl = run_prepared(
        pr, buf, make_workspace(), make_fusion_workspace(), make_clock()
    )
    res = quadnav.SimulationResult.from_buffers(sc, 0, buf, n_log, n_ev, n_happened, end, sat, ctrl)
    assert res.events == [whole.events[0], whole.events[-1]]
    assert res.events_dropped == 1 and res.end_reason == "loss_of_control"
    assert res.metrics()["events_dropped"] == 1


# --------------------------------------------------------------------------------------------
# the matrix: quick cases


def test_gnss_jump_steps_the_fix_by_its_offset(tmp_path):
    _, res = fly(tmp_path, "fig10-no-ukf", {**RAW, "faults.gnss_jump.start_s": 30.0})
    assert res.end_reason == "completed"
    err = res.estimate[:, 0:3] - res.state[:, 0:3]  # the raw fix's error
    before = err[rows(res, 25.0, 30.0)].mean(axis=0)
    after = err[rows(res, 30.2, 60.0)].mean(axis=0)
    np.testing.assert_allclose(after - before, [50.0, 0.0, 0.0], atol=0.3)
    assert res.satellites[rows(res, 30.2, 60.0)].min() >= 8  # the count does not move


def test_motor_loss_stops_that_motor(tmp_path):
    _, res = fly(tmp_path, "fig9-multimode", {**PAPER, "faults.motor.start_s": 30.0})
    assert res.end_reason in {"loss_of_control", "crash", "completed"}
    after = rows(res, 30.0, 1e9)
    assert after.any() and (res.motor_speeds[after, 0] == 0.0).all()
    assert (res.motor_speeds[rows(res, 1.0, 30.0), 0] > 100.0).all()


# --------------------------------------------------------------------------------------------
# the matrix: the rest


@pytest.mark.slow
def test_gnss_denial_flies_dead_reckoning(tmp_path):
    _, res = fly(tmp_path, "fig9-multimode", {"physics.duration_s": 90.0})
    assert res.end_reason == "completed"
    assert (res.satellites[rows(res, 70.2, 75.0)] < 4).all()
    assert (res.mode[rows(res, 70.2, 75.0)] == 1).all()


@pytest.mark.slow
def test_gnss_freeze_repeats_the_last_fix_while_the_truth_moves(tmp_path):
    fault = {"faults.gnss_freeze.start_s": 30.0, "faults.gnss_freeze.duration_s": 10.0}
    _, res = fly(tmp_path, "fig10-no-ukf", {**RAW, **fault})
    # The raw fix drives the controller: a frozen one leaves it blind (here it descends into
    # the ground), which is the fault's honest outcome, not an error.
    assert res.end_reason in FLIGHT_ENDS
    w = rows(res, 30.0, 40.0)
    assert w.sum() > 10
    frozen = res.estimate[w][:, [0, 1, 2, 6, 7, 8]]
    assert (frozen == frozen[0]).all()
    assert (res.satellites[w] == res.satellites[w][0]).all() and res.satellites[w][0] >= 4
    assert np.ptp(res.state[w, 0:3], axis=0).max() > 1.0  # the truth moves


@pytest.mark.slow
def test_stuck_attitude_axis_repeats_its_last_reading(tmp_path):
    fault = {"faults.gyro_stuck.start_s": 30.0, "faults.gyro_stuck.duration_s": 10.0}
    _, res = fly(tmp_path, "fig10-no-ukf", {**RAW, **fault})
    assert res.end_reason in FLIGHT_ENDS
    w = rows(res, 30.01, 40.0)
    roll = res.estimate[w, 3]  # the raw attitude sensor's roll
    assert (roll == roll[0]).all() and np.ptp(res.state[w, 3]) > 0.0
    assert np.ptp(res.estimate[w, 4]) > 0.0  # the other axes still move


@pytest.mark.slow
def test_motor_at_half_thrust_delivers_half_of_its_share(tmp_path):
    fault = {"faults.motor.start_s": 30.0, "faults.motor.motor": 2, "faults.motor.efficiency": 0.5}
    sc, res = fly(tmp_path, "fig9-multimode", {**PAPER, **fault})
    assert res.end_reason in {"loss_of_control", "crash", "completed"}
    k = sc.vehicle.thrust_coeff_N_s2
    w2 = res.motor_speeds**2
    before, after = rows(res, 1.0, 30.0), rows(res, 30.0, 1e9)
    np.testing.assert_allclose(res.inputs[before, 0], k * w2[before].sum(axis=1), rtol=1e-12)
    share = w2[after] * [1.0, 0.5, 1.0, 1.0]
    np.testing.assert_allclose(res.inputs[after, 0], k * share.sum(axis=1), rtol=1e-12)


@pytest.mark.slow
def test_wind_above_the_authority_blows_the_vehicle_away(tmp_path):
    sc = load_scenario("urban-delivery")
    authority = wind_authority_mps(sc)
    assert 5.0 < authority < 20.0  # about 10.5 m/s for this airframe at 30 deg of tilt
    fault = {
        "faults.wind_gust.start_s": 15.0,
        "faults.wind_gust.velocity_mps": [-2.0 * authority, 0.0, 0.0],
        "safety.max_distance_m": 100.0,
    }
    _, res = fly(tmp_path, "urban-delivery", {**URBAN, **fault})
    assert res.end_reason in {"diverged", "collision", "loss_of_control", "crash"}
    assert res.state[-1, 0] - res.reference[-1, 0] < -20.0  # downwind (west) of its path


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["negative_diagonal", "nan"])
@pytest.mark.parametrize(
    ("name", "overrides"), [("fig9-multimode", PAPER), ("urban-delivery", {**URBAN, **FUSED})]
)
def test_corrupted_covariance_is_detected_and_repaired(tmp_path, name, overrides, kind):
    fault = {"faults.covariance.start_s": 30.0, "faults.covariance.kind": kind}
    _, res = fly(tmp_path, name, {**overrides, **fault})
    assert res.end_reason in FLIGHT_ENDS | {"estimator_diverged"}
    repaired = [e.time_s for e in res.events_of("covariance_repaired")]
    assert repaired and 30.0 <= repaired[0] <= 30.0 + 0.02 + 1e-9
    after = rows(res, 30.0, 1e9)
    cov = res.covariance_diag[after]
    cov = cov[:, np.isfinite(res.covariance_diag[0])]
    assert np.isfinite(cov).all() and (cov > 0.0).all()


@pytest.mark.slow
@pytest.mark.parametrize(
    "fault",
    [
        {"faults.imu_bias.start_s": 20.0, "faults.imu_bias.accel_mps2": [0.5, 0.0, 0.0]},
        {
            "faults.imu_saturation.start_s": 20.0,
            "faults.imu_saturation.duration_s": 10.0,
            "faults.imu_saturation.accel_range_g": 0.5,
            "faults.imu_saturation.gyro_range_dps": 2.0,
        },
        {"faults.imu_saturation.start_s": 20.0},  # the datasheet range: never reached
        {"faults.gyro_stuck.start_s": 20.0, "faults.gyro_stuck.axis": "z"},
    ],
    ids=["bias", "saturation", "saturation-full-scale", "gyro-stuck"],
)
def test_imu_faults_on_the_fused_filter_end_with_a_flight_event(tmp_path, fault):
    _, res = fly(tmp_path, "urban-delivery", {**URBAN, **FUSED, **fault})
    assert res.end_reason in FLIGHT_ENDS


@numba.njit(cache=False)
def _imu_sample(k, rc, vp, air, imu_noise, faults, veh, sen):
    """One IMU sample at tick ``k`` by the loop's own sensor stage."""
    stages.sense_imu(k, k * rc.dt, rc, vp, air, imu_noise, faults, veh[0], sen[0])


@pytest.mark.slow
def test_imu_saturation_clips_and_a_stuck_axis_holds_in_the_sensor_stage():
    fault = {
        "faults.imu_saturation.start_s": 1.0,
        "faults.imu_saturation.accel_range_g": 0.5,
        "faults.imu_saturation.gyro_range_dps": 2.0,
        "faults.gyro_stuck.start_s": 2.0,
        "faults.gyro_stuck.axis": "y",
    }
    sc = load_scenario("urban-delivery", {**URBAN, **FUSED, **fault})
    pr = prepare(sc, 0)
    st = stages.make_states(pr.rc, pr.inputs, make_buffers(2))
    veh, sen = st.vehicle, st.sensors
    veh[0]["on_ground"] = False
    veh[0]["x"][9:12] = [0.3, -0.2, 0.1]  # rolling at 17 deg/s
    veh[0]["u_del"][0] = 1.5 * sc.vehicle.mass_kg * sc.vehicle.gravity_mps2
    inp = pr.inputs
    args = (pr.rc, pr.vp, pr.air, inp.imu_noise, inp.faults, veh, sen)
    _imu_sample(500, *args)  # t = 0.5 s: no fault
    assert sen[0]["f_imu"][2] > 1.4 * G0 and abs(sen[0]["w_imu"][0]) > 0.25
    _imu_sample(1500, *args)  # saturated
    f_max, w_max = 0.5 * G0, 2.0 * DEG
    assert np.abs(sen[0]["f_imu"]).max() <= f_max and sen[0]["f_imu"][2] == f_max
    assert np.abs(sen[0]["w_imu"]).max() <= w_max and sen[0]["w_imu"][0] == w_max
    held = float(sen[0]["w_imu"][1])
    veh[0]["x"][9:12] = [-0.3, 0.01, 0.0]
    _imu_sample(2500, *args)  # stuck pitch axis: repeats its last (clipped) reading
    assert sen[0]["w_imu"][1] == held and sen[0]["w_imu"][0] == -w_max
    assert FULL_SCALE["icm42688p"] == (16.0, 2000.0) and math.isclose(
        prepare(load_scenario("urban-delivery", {**URBAN, **FUSED,
                "faults.imu_saturation.start_s": 1.0}), 0).inputs.faults.sat_accel_mps2, 16.0 * G0
    )  # fmt: skip


def test_every_fault_field_is_named_in_its_docstring():
    for f in dataclasses.fields(FaultParams):
        cls = f.default_factory
        for sub in dataclasses.fields(cls):
            assert sub.name in (cls.__doc__ or ""), f"{cls.__name__}.{sub.name}"


@pytest.mark.slow
def test_a_campaign_flies_a_fault_sweep(tmp_path):
    from quadnav.campaigns.engine import run_campaign
    from quadnav.campaigns.storage import read_runs

    camp = campaign_from_dict(
        {
            "name": "motor-sweep",
            "scenario": "fig7-gps",
            "seeds_per_point": 1,
            "metrics": ["end_reason", "rms_horizontal_tracking_error_m"],
            "overrides": {"physics.duration_s": 15.0, "faults.motor.start_s": 8.0},
            "grid": {"faults.motor.efficiency": [0.0, 1.0]},
        }
    )
    run = run_campaign(camp, tmp_path / "c", workers=1, progress=False)
    assert run.complete
    table, complete = read_runs(tmp_path / "c")
    assert complete
    got = dict(
        zip(
            table.column("faults.motor.efficiency").to_pylist(),
            table.column("end_reason").to_pylist(),
            strict=True,
        )
    )
    assert got[1.0] == "completed" and got[0.0] in {"loss_of_control", "crash"}
    assert table.column("events_interrupted").to_pylist() == [0, 0]
