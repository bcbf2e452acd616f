"""PX4 ULog in and out (quadnav.logs.ulog): a real PX4 log read into quadnav's frames, a
simulated flight written with PX4's topics and read back, and every bad file refused in one
line."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyulog")

from pyulog import ULog  # noqa: E402

import quadnav  # noqa: E402
from quadnav.logs import LogError, read_log, ulog  # noqa: E402
from quadnav.telemetry.geodesy import scenario_home  # noqa: E402
from quadnav.telemetry.tlog import event_text  # noqa: E402

SAMPLE = Path(__file__).parent / "data" / "real-flights" / "px4-sample_log_small.ulg"
G = 9.80665


def wrap(a):
    return np.mod(np.asarray(a) + math.pi, 2 * math.pi) - math.pi


def one_line_error(path, **kw) -> str:
    with pytest.raises(LogError) as info:
        ulog.read(path, **kw)
    text = str(info.value)
    assert text and "\n" not in text, text
    return text


# --------------------------------------------------------------------------- the real log
@pytest.fixture(scope="module")
def px4():
    return ulog.read(SAMPLE)


def test_sniff_and_read_log_dispatch():
    head = SAMPLE.read_bytes()[:4096]
    assert ulog.sniff(SAMPLE, head)
    assert not ulog.sniff(SAMPLE, b"\xa3\x95\x80" + head[3:])
    assert read_log(SAMPLE).format == "px4-ulog"


def test_real_log_imu_at_rest_in_flu(px4):
    """PX4 v1.11 on a CubeOrange on the ground: specific force about g, pointing up (+z in
    FLU: PX4 logs about -9.6 m/s^2 on its down axis), no rotation."""
    imu = px4.primary_imu
    assert imu.name == "sensor_combined" and imu.kind == "mean"
    assert imu.time_s[0] == 0.0 and math.isclose(px4.time_origin_s, 20.326716)
    assert 200 < imu.rate_hz < 210
    a = np.median(imu.accel_body_mps2, axis=0)
    assert abs(np.linalg.norm(a) - G) < 0.3
    assert a[2] > 9.3 and abs(a[0]) < 0.3 and abs(a[1]) < 0.3
    assert np.abs(imu.gyro_body_radps).max() < 0.02
    # every instance of vehicle_imu is its own stream
    assert [s.name for s in px4.imu[1:]] == ["vehicle_imu.0", "vehicle_imu.1", "vehicle_imu.2"]
    for s in px4.imu[1:]:
        assert abs(np.median(np.linalg.norm(s.accel_body_mps2, axis=1)) - G) < 0.3


def test_real_log_gnss(px4):
    g = px4.gnss
    assert g.name == "vehicle_gps_position" and len(g.time_s) == 32
    assert np.all(g.fix_type == 3) and set(g.num_sats) <= {14, 15}
    assert 2.5 <= g.eph_m.min() and g.eph_m.max() <= 3.3
    assert np.all((0.3 < g.speed_accuracy_mps) & (g.speed_accuracy_mps < 1.5))  # a std [m/s]
    # the origin is the first 3D fix (the EKF had no global reference yet)
    assert px4.origin == pytest.approx((63.4170622, 10.4082151, 66.814))
    assert np.allclose(g.pos_world_m[0], 0.0)
    assert np.abs(g.pos_world_m[:, :2]).max() < 3.0  # a receiver at rest wanders a little
    assert px4.gnss_delay_s == pytest.approx(0.110)  # EKF2_GPS_DELAY = 110 ms


def test_real_log_attitude_agrees_with_gravity(px4):
    """The quaternion (FRD to NED) converted to quadnav's angles tilts the body as gravity
    does in the accelerometer: roll = atan2(f_y, f_z), pitch = atan2(-f_x, |f_yz|)."""
    imu, att = px4.primary_imu, px4.attitude
    f = imu.accel_body_mps2
    roll_g = np.arctan2(f[:, 1], f[:, 2])
    pitch_g = np.arctan2(-f[:, 0], np.hypot(f[:, 1], f[:, 2]))
    roll = np.interp(imu.time_s, att.time_s, att.euler_rad[:, 0])
    pitch = np.interp(imu.time_s, att.time_s, att.euler_rad[:, 1])
    assert abs(np.degrees(np.median(roll_g - roll))) < 1.0
    assert abs(np.degrees(np.median(pitch_g - pitch))) < 1.0
    assert np.degrees(np.abs(roll_g - roll).max()) < 2.0
    assert np.degrees(np.abs(pitch_g - pitch).max()) < 2.0
    # the yaw (from east, anticlockwise) is 90 deg - the EKF's own heading (from north,
    # clockwise) in vehicle_local_position, at the same times
    heading = ULog(str(SAMPLE), ["vehicle_local_position"]).get_dataset("vehicle_local_position")
    yaw = np.pi / 2 - heading.data["heading"]
    d = np.degrees(np.abs(wrap(yaw - px4.estimate.euler_rad[:, 2])))
    assert np.nanmax(d) < 1.0 and np.isnan(d).sum() == 1  # the first precedes the attitude


def test_real_log_local_position_near_gnss(px4):
    e, g = px4.estimate, px4.gnss
    at = np.column_stack([np.interp(g.time_s, e.time_s, e.pos_world_m[:, j]) for j in range(3)])
    d = np.abs(g.pos_world_m - at)
    assert d[:, :2].max() < 3.0 and d[:, 2].max() < 6.0
    assert px4.metadata["local_position"]["vehicle_local_position"]["without_reference"]
    assert px4.baro is not None and px4.mag is not None
    assert 40 < np.median(np.linalg.norm(px4.mag.field_body_uT, axis=1)) < 60  # uT at 63 N


def test_real_log_metadata(px4):
    m = px4.metadata
    assert m["firmware"] == "v1.11.2 dev" and m["hardware"] == "CUBEPILOT_CUBEORANGE"
    assert m["parameters"]["EKF2_GPS_DELAY"] == 110.0
    assert m["estimator"]["estimator_status"]["messages"] == 636
    assert "control_mode_flags" in m["estimator"]["estimator_status"]["fields"]
    assert m["message_counts"]["sensor_combined"] == 1298
    assert not m["truncated"] and not m["file_corruption"]
    assert px4.gaps == ((0.0, 0.161303),)
    json.dumps(m, allow_nan=False)  # JSON-able, no arrays
    assert len(json.dumps(m)) < 20_000


# ------------------------------------------------------------------------- the round trip
@pytest.fixture(scope="module")
def flight():
    """10 s of fig7-gps with a 3 s GNSS denial from 4 s: GPS, accelerometer mode, events."""
    sc = quadnav.load_scenario(
        "fig7-gps",
        {"physics.duration_s": 10.0, "gps.denial.start_s": 4.0, "gps.denial.duration_s": 3.0},
    )
    return quadnav.simulate(sc, seed=3)


@pytest.fixture(scope="module")
def written(flight, tmp_path_factory):
    path = tmp_path_factory.mktemp("ulog") / "flight.ulg"
    assert flight.to_ulog(path) == path
    return path


def test_round_trip_samples(flight, written):
    log = ulog.read(written)
    imu = log.primary_imu
    assert np.array_equal(np.round(imu.time_s * 1e6), np.round(flight.time * 1e6))
    assert log.time_origin_s == ulog.BOOT_AT_START_US * 1e-6
    _, f, w = ulog.imu_from_truth(flight)
    # float32 in the file, FRD <-> FLU sign flips are exact
    assert np.array_equal(imu.accel_body_mps2, f.astype(np.float32).astype(float))
    assert np.array_equal(imu.gyro_body_radps, w.astype(np.float32).astype(float))
    home = scenario_home(flight.scenario)
    assert log.origin == pytest.approx(tuple(home), abs=1e-6)
    for track, x in ((log.estimate, flight.estimate), (log.reference, flight.state)):
        assert np.array_equal(track.time_s, imu.time_s)
        np.testing.assert_allclose(track.pos_world_m, x[:, 0:3], rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(track.vel_world_mps, x[:, 6:9], rtol=1e-6, atol=1e-6)
        assert np.abs(wrap(track.euler_rad - x[:, 3:6])).max() < 1e-6
    assert np.abs(wrap(log.attitude.euler_rad - flight.estimate[:, 3:6])).max() < 1e-6


def test_round_trip_gnss_and_events(flight, written):
    log = ulog.read(written)
    g = log.gnss
    rows = np.arange(0, flight.time.size, 10)  # log 100 Hz, receiver 10 Hz
    np.testing.assert_allclose(g.time_s, flight.time[rows], atol=1e-9)
    assert np.array_equal(g.num_sats, flight.satellites[rows])
    assert np.array_equal(g.fix_type, flight.fix_type[rows])
    fix = g.fix_type >= 3
    assert fix.any() and (~fix).any()  # the denial is in the file
    np.testing.assert_allclose(g.pos_world_m[fix], flight.state[rows][fix, 0:3], atol=1e-6)
    assert np.isnan(g.pos_world_m[~fix]).all()
    sc = flight.scenario  # the simple receiver: eph = sqrt(2) x its per-axis noise
    assert np.allclose(g.eph_m, math.sqrt(2) * sc.gps.horizontal_noise_m)
    assert log.gnss_delay_s == 0.0 and log.baro is None and log.mag is None
    assert log.metadata["sys_name"] == "quadnav"
    assert log.metadata["quadnav_scenario"] == "fig7-gps"
    assert log.metadata["logged_messages"] == [event_text(e.kind, e.value) for e in flight.events]
    assert any(e.kind == "mode_switch" for e in flight.events)


#: Fields PX4 Flight Review (and PlotJuggler's PX4 layouts) read from the topics written, with
#: their ULog types (PX4 msg definitions).
ESSENTIAL = {
    "sensor_combined": {"timestamp": "uint64_t", "gyro_rad": "float[3]",
                        "accelerometer_m_s2": "float[3]", "gyro_integral_dt": "uint32_t"},
    "vehicle_attitude": {"q": "float[4]", "timestamp_sample": "uint64_t"},
    "vehicle_angular_velocity": {"xyz": "float[3]"},
    "vehicle_local_position": {
        "x": "float", "y": "float", "z": "float", "vx": "float", "vy": "float", "vz": "float",
        "ref_lat": "double", "ref_lon": "double", "ref_alt": "float", "xy_valid": "bool",
        "heading": "float", "eph": "float"},
    "vehicle_local_position_groundtruth": {"x": "float", "y": "float"},
    "vehicle_local_position_setpoint": {"x": "float", "y": "float", "z": "float"},
    "vehicle_global_position": {"lat": "double", "lon": "double", "alt": "float"},
    "vehicle_gps_position": {
        "latitude_deg": "double", "longitude_deg": "double", "altitude_msl_m": "double",
        "fix_type": "uint8_t", "satellites_used": "uint8_t", "eph": "float", "epv": "float",
        "hdop": "float", "vdop": "float", "s_variance_m_s": "float", "vel_m_s": "float",
        "time_utc_usec": "uint64_t", "noise_per_ms": "int32_t", "jamming_indicator": "int32_t"},
    "vehicle_status": {"nav_state": "uint8_t", "arming_state": "uint8_t", "is_vtol": "bool",
                       "vehicle_type": "uint8_t", "in_transition_mode": "bool",
                       "failsafe": "bool"},
    "actuator_outputs": {"noutputs": "uint32_t", "output": "float[16]"},
    "vehicle_attitude_setpoint": {"q_d": "float[4]", "thrust_body": "float[3]"},
    "estimator_status": {"health_flags": "uint8_t", "timeout_flags": "uint8_t"},
}  # fmt: skip


def _types(fmt) -> dict[str, str]:
    return {n: f"{t}[{c}]" if c else t for t, c, n in fmt.fields}


def test_pyulog_reads_flight_review_topics(flight, written):
    u = ULog(str(written))
    assert not u.file_corruption and u.msg_info_dict["ver_data_format"] == 2
    assert u.initial_parameters["MAV_TYPE"] == 2
    real = ULog(str(SAMPLE), parse_header_only=True).message_formats
    for topic, fields in ESSENTIAL.items():
        have = _types(u.message_formats[topic])
        for name, typ in fields.items():
            assert have.get(name) == typ, (topic, name)
            if topic in real and name in _types(real[topic]):  # as a real PX4 logs it
                assert _types(real[topic])[name] == typ, (topic, name)
        d = u.get_dataset(topic)
        assert d.data["timestamp"][0] >= ulog.BOOT_AT_START_US
    n = flight.time.size
    assert len(u.get_dataset("sensor_combined").data["timestamp"]) == n
    modes = u.get_dataset("vehicle_status").list_value_changes("nav_state")
    assert modes and modes[0][1] == ulog.NAV_STATE_AUTO_MISSION
    out = u.get_dataset("actuator_outputs").data
    assert np.all(out["noutputs"] == 4)
    np.testing.assert_allclose(out["output[0]"], flight.motor_speeds[:, 0], rtol=1e-6)
    gps = u.get_dataset("vehicle_gps_position").data
    assert set(np.unique(gps["fix_type"])) == {0, 3}
    assert u.logged_messages and u.logged_messages[0].log_level_str() == "NOTICE"


def test_layout_as_px4_generates_it(written):
    """Fields in non-increasing size of their base type (no gaps), trailing padding to 8
    bytes declared but not logged, as PX4's logger writes them."""
    u = ULog(str(written))
    size = {"uint64_t": 8, "double": 8, "float": 4, "uint32_t": 4, "int32_t": 4,
            "uint16_t": 2, "uint8_t": 1, "bool": 1}  # fmt: skip
    for name in ulog.LAYOUTS:
        fields = u.message_formats[name].fields
        body = [f for f in fields if not f[2].startswith("_padding")]
        sizes = [size[t] for t, _, _ in body]
        assert sizes == sorted(sizes, reverse=True), name
        total = sum(size[t] * max(c, 1) for t, c, _ in fields)
        assert total % 8 == 0, name
        d = u.get_dataset(name)
        assert d.field_data[0].field_name == "timestamp"


def test_diverged_run_still_writes(flight, tmp_path):
    state = flight.state.copy()
    state[-50:] = np.nan
    state[-60:-50, 0] = np.inf
    state[-70:-60, 1] = 1e300  # beyond float32: inf in the file
    res = dataclasses.replace(flight, state=state, estimate=state.copy())
    path = ulog.write(res, tmp_path / "diverged.ulg")
    log = ulog.read(path)
    assert np.isnan(log.reference.pos_world_m[-1]).all()
    assert np.isfinite(log.reference.pos_world_m[0]).all()
    assert log.primary_imu.time_s.size == flight.time.size


def test_nothing_half_written(flight, tmp_path, monkeypatch):
    path = tmp_path / "flight.ulg"
    path.write_bytes(b"old")

    def broken(*args):
        raise LogError("read-back failed")

    monkeypatch.setattr(ulog, "_verify", broken)
    with pytest.raises(LogError):
        ulog.write(flight, path)
    assert path.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [path]
    with pytest.raises(LogError, match="home"):
        ulog.write(flight, tmp_path / "x.ulg", home=(95.0, 0.0))
    assert sorted(tmp_path.iterdir()) == [path]


def test_pyulog_missing_is_one_line(flight, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyulog", None)
    with pytest.raises(LogError, match=r'pip install "quadnav\[logs\]"'):
        ulog.write(flight, tmp_path / "f.ulg")
    with pytest.raises(LogError, match=r"needs pyulog"):
        ulog.read(SAMPLE)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------- CLI
def _short_scenario(tmp_path: Path) -> Path:
    sc = tmp_path / "short.toml"
    sc.write_text('name = "short"\n[physics]\nduration_s = 5.0\n')
    return sc


def test_run_ulog(tmp_path, capsys, flight):
    from quadnav.cli.main import main

    out = tmp_path / "out"
    argv = ["run", str(_short_scenario(tmp_path)), "--out", str(out), "--seed", "3"]
    assert main([*argv, "--no-plots", "--no-report", "--timeseries", "none", "--ulog"]) == 0
    assert "flight.ulg" in capsys.readouterr().out
    log = read_log(out / "flight.ulg")
    assert log.metadata["quadnav_scenario"] == "short" and log.duration_s == pytest.approx(5.0)


@pytest.mark.slow
def test_replay_of_a_written_ulog(written, capsys):
    """quadnav's own ULog replays like a real one: its ideal IMU (from the true state) and the
    simulated GNSS denial (no fix from 4 to 7 s, a gap the replay reports) give dead reckoning
    against the ground-truth topic that only the filters' own estimate limits."""
    from quadnav.cli.main import main

    res = quadnav.replay(written, ("fused-ekf", "paper-switching"))
    m = res.metrics()
    assert m["replay"]["reference"] == "vehicle_local_position_groundtruth"
    assert "ideal IMU" in m["replay"]["simulated_sensors"]["sensor_combined"]
    gap = [e for e in m["events"]["log"] if e["kind"] == "gnss_gap"]
    assert len(gap) == 1 and gap[0]["time_s"] == pytest.approx(3.9, abs=0.15)
    assert gap[0]["value"] == pytest.approx(3.1, abs=0.15)
    ref, _ = res.reference()
    t = res.time_s
    inside = (t > 4.0) & (t < 7.0)
    err = {s: np.hypot(*(tr.pos[inside] - ref[inside])[:, :2].T).max()
           for s, tr in res.tracks.items()}  # fmt: skip
    # the paper's navigation on the true attitude and an exact IMU integral: centimetres
    assert err["paper-switching"] < 0.1
    # the fused EKF estimates its attitude from 4 s of take-off: metres, not tens
    assert err["fused-ekf"] < 3.0
    assert main(["replay", str(written), "-o", str(written.parent / "rep"), "--no-plots"]) == 0
    assert "note: quadnav wrote this log" in capsys.readouterr().out


def test_run_ulog_without_pyulog(tmp_path, capsys, monkeypatch):
    from quadnav.cli.main import main

    monkeypatch.setitem(sys.modules, "pyulog", None)
    out = tmp_path / "out"
    argv = ["run", str(_short_scenario(tmp_path)), "--out", str(out), "--no-plots", "--ulog"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "quadnav[logs]" in err and err.startswith("quadnav: error:")
    assert not out.exists()


# ---------------------------------------------------------------------------- bad input
def _drop_topic(data: bytes, name: str) -> bytes:
    """A ULog without one topic: its subscription and data messages left out."""
    out, pos, msg_id = [data[:16]], 16, None
    while pos < len(data):
        size, kind = struct.unpack_from("<HB", data, pos)
        msg = data[pos : pos + 3 + size]
        if kind == ord("A") and msg[6:].decode() == name:
            msg_id = struct.unpack_from("<H", msg, 4)[0]
            msg = b""
        elif kind == ord("D") and struct.unpack_from("<H", msg, 3)[0] == msg_id:
            msg = b""
        out.append(msg)
        pos += 3 + size
    return b"".join(out)


def test_bad_files_are_one_line_errors(tmp_path, written):
    data = SAMPLE.read_bytes()
    empty = tmp_path / "empty.ulg"
    empty.write_bytes(b"")
    assert "empty" in one_line_error(empty)
    head = tmp_path / "head.ulg"
    head.write_bytes(data[:100])
    assert "cut off" in one_line_error(head)
    half = tmp_path / "half.ulg"
    half.write_bytes(data[: len(data) // 2])
    assert "cut off" in one_line_error(half)
    partial = ulog.read(half, allow_truncated=True)  # up to the last complete message
    assert partial.metadata["truncated"] and 0 < partial.duration_s < 6.0
    noise = tmp_path / "noise.ulg"
    noise.write_bytes(ulog.MAGIC + np.random.default_rng(1).bytes(5000))
    one_line_error(noise)
    other = tmp_path / "other.ulg"
    other.write_bytes(b"\xa3\x95\x80" + data[3:200])
    assert "not a PX4 ULog" in one_line_error(other)


def test_ulog_without_imu_names_its_topics(tmp_path, written):
    no_imu = tmp_path / "no_imu.ulg"
    no_imu.write_bytes(_drop_topic(written.read_bytes(), "sensor_combined"))
    text = one_line_error(no_imu)
    assert "no IMU topic" in text and "vehicle_attitude" in text
    assert "sensor_combined," not in text.split("its topics:")[1]
    assert "and 4 more" in text  # the first 10 of the 14 topics left are named
