"""quadnav.logs.csvlog and logs.align on the real ANSFL quadrotor dataset (Hurwitz & Klein,
arXiv:2310.13452, CC BY 4.0; tests/data/real-flights/ATTRIBUTION.md): the clock offset and the
IMU mount estimated from the data, checked for consistency across three paths and against the
RTK reference's physics; plus a user-written column map and bad input."""

import math
from pathlib import Path

import numpy as np
import pytest

from quadnav.logs import LogError, align, csvlog, detect_format, read_log

DATA = Path(__file__).parent / "data" / "real-flights"
PATHS = ("straightline-path_1", "horizontal-path_1", "horizontal-path_10")
G = 9.80665


def imu_csv(path):
    return DATA / f"ansfl-{path}-IMU_1.csv"


def gt_csv(path):
    return DATA / f"ansfl-{path}-GT.csv"


@pytest.fixture(scope="module")
def logs():
    return {p: read_log(imu_csv(p), truth=gt_csv(p)) for p in PATHS}


@pytest.fixture(scope="module")
def gt():
    return {p: np.genfromtxt(gt_csv(p), delimiter=",", names=True) for p in PATHS}


def one_line_error(match, *args, **kwargs):
    with pytest.raises(LogError, match=match) as err:
        read_log(*args, **kwargs)
    assert "\n" not in str(err.value)
    return str(err.value)


# ---------------------------------------------------------------------- the dataset
def test_detected_as_ansfl_and_read_without_truth():
    p = imu_csv(PATHS[0])
    assert detect_format(p) == "ansfl"
    log = read_log(p)
    assert log.format == "csv:ansfl" and log.reference is None and log.origin is None
    imu = log.primary_imu
    assert imu.rate_hz == pytest.approx(120.0, rel=1e-3)
    assert imu.time_s[0] == 0.0 and log.time_origin_s == 0.0
    assert log.attitude is not None and log.attitude.name == "xsens-dot-orientation"
    assert log.gaps == ()
    # the ground truth alone is not an IMU log
    with pytest.raises(LogError, match="not a format quadnav reads"):
        detect_format(gt_csv(PATHS[0]))


def test_time_offset_is_found_and_stable_within_each_path(logs):
    """Offsets measured: +0.069, +0.685, +0.408 s (the IMU's clock ahead of the RTK's); the
    first and second halves of each track give the same offset to under a millisecond."""
    for p, log in logs.items():
        info = log.metadata["alignment"]
        off = info["time_offset_s"]
        assert abs(off) < 0.75
        assert info["time_offset_peak_correlation"] > 0.98  # measured 0.989 .. 0.9996
        assert info["time_offset_correlation_at_zero"] < 0.6  # unaligned: 0.49, -0.42, 0.01
        ref = log.reference
        imu = log.primary_imu
        t_ref = ref.time_s - off  # back on the RTK's own clock
        h = t_ref.size // 2
        halves = [
            align.estimate_time_offset(imu.time_s, imu.gyro_body_radps, t_ref[s], ref.euler_rad[s])
            for s in (slice(0, h), slice(h, None))
        ]
        assert abs(halves[0].offset_s - halves[1].offset_s) < 0.005, p
        assert abs(halves[0].offset_s - off) < 0.005, p
    offsets = sorted(log.metadata["alignment"]["time_offset_s"] for log in logs.values())
    assert offsets[-1] - offsets[0] > 0.3  # one offset per path, not one for the dataset


def test_mount_is_the_same_on_every_path(logs):
    """One IMU, one mount: within a degree on each axis across the paths; close to the FLU
    body (the DOT's z up: 180 deg of roll from DJI's FRD body). Measured roll -0.2..-0.7,
    pitch 0.7..0.8, yaw 0.8..1.0 deg."""
    mounts = np.array([log.metadata["alignment"]["mount_deg"] for log in logs.values()])
    assert np.all(np.ptp(mounts, axis=0) < 1.0)
    assert np.all(np.abs(mounts) < 3.0)
    for log in logs.values():
        info = log.metadata["alignment"]
        assert info["mount_gravity_residual_deg"] < 1.5  # measured 0.65 .. 0.83
        gyro_only = np.array(info["mount_gyro_only_deg"])
        assert np.all(np.abs(gyro_only - info["mount_deg"]) < 1.5)


def test_aligned_gyro_matches_the_reference_rates(logs):
    """Per-axis correlation of the gyro with the RTK attitude's body rates: measured at least
    0.989 aligned, against at most 0.876 (and as low as -0.30) on the raw clocks."""
    for p, log in logs.items():
        info = log.metadata["alignment"]
        aligned = np.array(info["rate_correlation_aligned"])
        raw = np.array(info["rate_correlation_unaligned"])
        assert aligned.min() > 0.985, p
        assert raw.max() < 0.9, p
        # recomputed from the log's own streams (body frame, one clock): the same agreement
        imu, ref = log.primary_imu, log.reference
        again = align.rate_correlation(imu.time_s, imu.gyro_body_radps, ref.time_s, ref.euler_rad)
        np.testing.assert_allclose(again, aligned, atol=2e-4)
        # the mount adds to what the clock offset alone gives: the gyro back in the sensor's
        # axes (v_sensor = R^T v_body) on the same clock
        R = align.rotation_matrices(np.radians([info["mount_deg"]]))[0]
        sensor = imu.gyro_body_radps @ R
        offset_only = align.rate_correlation(imu.time_s, sensor, ref.time_s, ref.euler_rad)
        assert aligned.mean() > offset_only.mean(), p


def test_specific_force_agrees_with_gravity_and_vibrates(logs):
    for log in logs.values():
        imu, ref = log.primary_imu, log.reference
        fa, fb, force = align.reference_specific_force(ref.time_s, ref.pos_world_m, ref.euler_rad)
        meas, ok = align.interval_means(imu.time_s, imu.accel_body_mps2, fa, fb)
        m, r = meas[ok].mean(axis=0), force[ok].mean(axis=0)
        cos = m @ r / np.linalg.norm(m) / np.linalg.norm(r)
        assert math.degrees(math.acos(min(1.0, cos))) < 1.5
        assert np.linalg.norm(m) == pytest.approx(G, abs=1.2)  # measured 9.68 .. 10.86
        # vibration at 120 Hz: 1-5 m/s^2 of spread per axis
        spread = imu.accel_body_mps2.std(axis=0)
        assert np.all((spread > 0.5) & (spread < 6.0))


def test_reference_track(logs, gt):
    for p, log in logs.items():
        ref, g = log.reference, gt[p]
        off = log.metadata["alignment"]["time_offset_s"]
        assert ref.name == "RTK" and log.format == "csv:ansfl"
        np.testing.assert_allclose(ref.time_s, g["time"] + off)
        np.testing.assert_allclose(ref.pos_world_m[:, 0], g["East"])
        np.testing.assert_allclose(ref.pos_world_m[:, 1], g["North"])
        np.testing.assert_allclose(ref.pos_world_m[:, 2], -g["Down"])
        yaw = np.radians(90.0 - g["compass_headingdegrees"])
        np.testing.assert_allclose(np.angle(np.exp(1j * (ref.euler_rad[:, 2] - yaw))), 0, atol=1e-9)
        np.testing.assert_allclose(ref.euler_rad[:, 1], -np.radians(g["pitchdegrees"]))
        np.testing.assert_allclose(ref.pos_std_m, [[0.011, 0.011, 0.016]] * ref.time_s.size)
        # velocity is the position's derivative; DJI's own speed column agrees (measured
        # 0.06 .. 0.13 m/s RMS)
        speed = np.hypot(ref.vel_world_mps[:, 0], ref.vel_world_mps[:, 1])
        assert np.sqrt(np.mean((speed - g["speedms"]) ** 2)) < 0.2
        assert log.metadata["reference"]["speed_check_rms_mps"] < 0.2


def test_attach_reference_to_a_log_read_alone(logs):
    p = PATHS[2]
    alone = read_log(imu_csv(p))
    both = csvlog.attach_reference(alone, gt_csv(p))
    off = both.metadata["alignment"]["time_offset_s"]
    assert off == pytest.approx(logs[p].metadata["alignment"]["time_offset_s"], abs=0.002)
    assert both.metadata["alignment"]["mount_source"] == "map"
    assert both.reference.time_s[0] == pytest.approx(off)


# ------------------------------------------------------------------ a user's column map
MAP = {
    "name": "bench",
    "imu": {
        "time": "t_ms", "time_unit": "ms", "accel": ["ax", "ay", "az"], "accel_unit": "g",
        "gyro": ["gx", "gy", "gz"], "gyro_unit": "deg/s", "frame": "FRD",
        "mount_deg": [0.0, 0.0, 90.0],
    },
    "gnss": {"lat": "lat", "lon": "lon", "alt": "alt", "hdop": "hdop"},
}  # fmt: skip


def write_bench(path, rows):
    lines = ["t_ms,ax,ay,az,gx,gy,gz,lat,lon,alt,hdop"]
    lines += [",".join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")


def test_a_user_map_converts_units_frames_and_mount(tmp_path):
    rows = [
        [0, 0.1, 0.0, -1.0, 10.0, 0.0, 0.0, 47.0, 8.0, 400.0, 0.9],
        [10, 0.1, 0.0, -1.0, 10.0, 0.0, 0.0, "", "", "", ""],
        [10, 0.1, 0.0, -1.0, 10.0, 0.0, 0.0, "", "", "", ""],  # repeated time stamp
        [20, 0.1, 0.0, "", 10.0, 0.0, 0.0, 47.00001, 8.0, 401.0, 1.0],  # an empty cell
        [30, 0.1, 0.0, -1.0, 10.0, 0.0, 0.0, "", "", "", ""],
    ]
    write_bench(tmp_path / "bench.csv", rows)
    log = read_log(tmp_path / "bench.csv", column_map=MAP)
    assert log.format == "csv:bench"
    imu = log.primary_imu
    np.testing.assert_allclose(imu.time_s, [0.0, 0.01, 0.03])
    assert log.metadata["imu_rows_dropped"] == {"empty_cells": 1, "repeated_time": 1}
    # FRD (0.1 g, 0, -1 g) -> FLU (0.1 g, 0, +1 g) -> yawed 90 deg: x becomes y
    np.testing.assert_allclose(imu.accel_body_mps2[0], [0.0, 0.1 * G, G], atol=1e-12)
    np.testing.assert_allclose(imu.gyro_body_radps[0], [0.0, math.radians(10.0), 0.0], atol=1e-12)
    g = log.gnss
    assert log.origin == (47.0, 8.0, 400.0)
    np.testing.assert_allclose(g.pos_world_m[1], [0.0, 1.112, 1.0], atol=2e-3)  # 1e-5 deg north
    np.testing.assert_allclose(g.hdop, [0.9, 1.0])
    # the same map as a TOML file
    toml = tmp_path / "bench.toml"
    toml.write_text(
        'name = "bench"\n[imu]\ntime = "t_ms"\ntime_unit = "ms"\naccel = ["ax", "ay", "az"]\n'
        'accel_unit = "g"\ngyro = ["gx", "gy", "gz"]\ngyro_unit = "deg/s"\nframe = "FRD"\n'
        "mount_deg = [0.0, 0.0, 90.0]\n"
    )
    again = read_log(tmp_path / "bench.csv", column_map=toml)
    np.testing.assert_allclose(again.primary_imu.accel_body_mps2, imu.accel_body_mps2)


# ---------------------------------------------------------------------------- bad input
def test_map_naming_a_missing_column(tmp_path):
    write_bench(tmp_path / "b.csv", [[0, 0, 0, -1, 0, 0, 0, 47, 8, 400, 1]] * 2)
    bad = {**MAP, "imu": {**MAP["imu"], "gyro": ["gx", "gy", "gyro_z"]}}
    msg = one_line_error("'gyro_z' is not a column of CSV log", tmp_path / "b.csv", column_map=bad)
    assert "b.csv" in msg and "t_ms, ax, ay, az" in msg  # the columns that exist


def test_non_numeric_cell(tmp_path):
    write_bench(
        tmp_path / "b.csv",
        [[0, 0, 0, -1, 0, 0, 0, 47, 8, 400, 1], [10, 0, "n/a", -1, 0, 0, 0, "", "", "", ""]],
    )
    one_line_error(
        r"line 3, column 'ay': 'n/a' is not a number", tmp_path / "b.csv", column_map=MAP
    )


def test_no_time_column_and_time_going_backwards(tmp_path):
    write_bench(tmp_path / "b.csv", [[0, 0, 0, -1, 0, 0, 0, 47, 8, 400, 1]] * 3)
    no_time = {**MAP, "imu": {**MAP["imu"], "time": "timestamp"}}
    one_line_error("'timestamp' is not a column", tmp_path / "b.csv", column_map=no_time)
    unnamed = {**MAP, "imu": {k: v for k, v in MAP["imu"].items() if k != "time"}}
    one_line_error(r"no 'time' column named", tmp_path / "b.csv", column_map=unnamed)
    rows = [[t, 0, 0, -1, 0, 0, 0, "", "", "", ""] for t in (0, 10, 20, 15, 30)]
    write_bench(tmp_path / "c.csv", rows)
    one_line_error("goes backwards at line 5", tmp_path / "c.csv", column_map=MAP)


def test_truth_that_does_not_match(logs):
    one_line_error("does not match the IMU", imu_csv(PATHS[1]), truth=gt_csv(PATHS[2]))
    # an IMU file given as the ground truth: its columns are not the map's
    one_line_error(
        r"'North' is not a column of reference track", imu_csv(PATHS[0]), truth=imu_csv(PATHS[0])
    )


def test_empty_header_only_and_no_map(tmp_path):
    (tmp_path / "e.csv").write_text("")
    one_line_error("is empty", tmp_path / "e.csv", column_map=MAP)
    (tmp_path / "h.csv").write_text("t_ms,ax,ay,az,gx,gy,gz\n")
    one_line_error("no data rows", tmp_path / "h.csv", column_map=MAP)
    write_bench(tmp_path / "b.csv", [[0, 0, 0, -1, 0, 0, 0, 47, 8, 400, 1]] * 2)
    one_line_error("needs a column map", tmp_path / "b.csv", format="csv")


def test_bad_maps(tmp_path):
    write_bench(tmp_path / "b.csv", [[0, 0, 0, -1, 0, 0, 0, 47, 8, 400, 1]] * 2)
    typo = {**MAP, "imu": {**MAP["imu"], "gyro_units": "deg/s"}}
    one_line_error(r"\[imu\] has unknown key\(s\) gyro_units", tmp_path / "b.csv", column_map=typo)
    unit = {**MAP, "imu": {**MAP["imu"], "gyro_unit": "rpm"}}
    one_line_error("gyro_unit = 'rpm' is not one of", tmp_path / "b.csv", column_map=unit)
    (tmp_path / "m.toml").write_text("[imu\ntime = 1\n")
    one_line_error("TOML syntax error", tmp_path / "b.csv", column_map=tmp_path / "m.toml")
    one_line_error("does not exist", tmp_path / "b.csv", column_map=tmp_path / "none.toml")


def test_device_orientation_against_the_reference(logs):
    """The DOT's own filter: roll and pitch within about a degree of the aircraft's (its pitch
    1.2-1.3 deg below DJI's on every path), but its yaw is referenced path by path (measured
    10.3, 5.5, 0.5 deg from the compass heading): an attitude, not a heading, reference."""
    yaw = []
    for log in logs.values():
        d = log.metadata["attitude_minus_reference_deg"]
        assert abs(d["mean"][0]) < 1.0 and abs(d["mean"][1]) < 2.0
        assert max(d["std"]) < 1.5
        yaw.append(d["mean"][2])
    assert np.ptp(yaw) > 5.0
