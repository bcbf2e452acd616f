"""quadnav.logs.ardupilot on a real ArduCopter log (log171.bin, APM:Copter 3.3-dev, quad in
Loiter, CC BY-SA 3.0, tests/data/real-flights/ATTRIBUTION.md): the streams are checked with
physics against each other, not against numbers the reader produced. Plus bad input, and a
small log written here in newer firmware's layout (TimeUS, instance fields, GPA, XKF1, ORGN)."""

import math
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from quadnav.logs import LogError, ardupilot, detect_format, read_log
from quadnav.telemetry.geodesy import Home, local_to_geodetic

DATA = Path(__file__).parent / "data" / "real-flights"
LOG = DATA / "ardupilot-log171.bin"
G = 9.80665
#: log171's flight: armed after the IMU gap at ~62 s, flipped over (roll past 90 deg) at 227.5 s
FLIGHT = (64.0, 227.0)


@pytest.fixture(scope="module")
def log():
    t = time.perf_counter()
    out = ardupilot.read(LOG)
    out.metadata["_read_s"] = time.perf_counter() - t
    return out


def in_flight(t):
    return (t > FLIGHT[0]) & (t < FLIGHT[1])


def fixes(log):
    g = log.gnss
    ok = g.has_3d_fix
    return g.time_s[ok], g.pos_world_m[ok], g.vel_world_mps[ok]


# ------------------------------------------------------------------------ what was read
def test_detects_and_reads_quickly(log):
    assert detect_format(LOG) == "ardupilot"
    assert log.format == "ardupilot-dataflash"
    assert log.metadata["_read_s"] < 4.0  # about 0.5 s measured (index 0.35 s, unpack 0.1 s)
    assert "V3.3" in log.metadata["firmware"]
    assert log.metadata["time_field"] == "TimeMS"  # 3.3 stamps in ms; newer firmware TimeUS
    assert [s.name for s in log.imu] == ["IMU", "IMU2", "IMU3"]
    assert all(s.rate_hz == pytest.approx(50.0) and s.kind == "sample" for s in log.imu)
    assert log.primary_imu.time_s[0] == 0.0
    assert log.time_origin_s == pytest.approx(11.46)  # TimeMS of the first IMU message
    assert log.metadata["truncated"] is False
    assert log.metadata["dropped_non_increasing"] == {}


def test_ekf_delay_parameter(log):
    assert log.metadata["parameters"]["EKF_POS_DELAY"] == 200.0
    assert log.metadata["gnss_delay_parameter"] == "EKF_POS_DELAY"
    assert log.gnss_delay_s == pytest.approx(0.2)


def test_gap_at_arming(log):
    assert len(log.gaps) == 1
    start, end = log.gaps[0]
    assert end - start == pytest.approx(2.0, abs=0.1)
    assert 55.0 < start < 65.0


# ------------------------------------------------------------------------------- physics
#: |mean specific force| at rest of IMU, IMU2, IMU3 [m/s^2] measured: 9.59, 9.40, 9.13 (the
#: third accelerometer reads 7 % low); gyro means within 0.0024 rad/s of zero
@pytest.mark.parametrize(("k", "norm"), [(0, 9.587), (1, 9.405), (2, 9.128)])
def test_at_rest_before_arming_accel_is_g_up_and_gyro_zero(log, k, norm):
    imu = log.imu[k]
    rest = (imu.time_s > 18.0) & (imu.time_s < 60.0)  # handled before 18 s, armed at 61 s
    a = imu.accel_body_mps2[rest].mean(axis=0)
    assert np.linalg.norm(a) == pytest.approx(G, abs=0.75)
    assert np.linalg.norm(a) == pytest.approx(norm, abs=0.02)
    assert a[2] > 0.99 * np.linalg.norm(a)  # points up: +z in FLU
    assert np.abs(imu.gyro_body_radps[rest].mean(axis=0)).max() < 0.005  # rad/s
    # and still: a resting IMU's spread is its noise (IMU2 the noisiest: 0.0055 rad/s, 0.053
    # m/s^2 measured)
    assert imu.gyro_body_radps[rest].std(axis=0).max() < 0.01
    assert np.linalg.norm(imu.accel_body_mps2[rest], axis=1).std() < 0.1


def test_inverted_after_the_crash_in_imu_and_att(log):
    """The copter ends upside down: ATT's roll is near 180 deg and the accelerometer
    reads gravity's reaction along body -z -- two sensors, one fact."""
    imu, att = log.primary_imu, log.attitude
    end = imu.time_s > imu.time_s[-1] - 5.0
    assert imu.accel_body_mps2[end, 2].mean() < -0.9 * G
    roll = att.euler_rad[att.time_s > att.time_s[-1] - 5.0, 0]
    assert np.all(np.abs(roll) > math.radians(170.0))


def test_gnss_velocity_integrates_to_position_differences(log):
    t, p, v = fixes(log)
    k = 10  # fixes at 5 Hz: 2-s windows
    dp = p[k:] - p[:-k]
    steps = 0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None]
    integ = np.cumsum(np.vstack([np.zeros(3), steps]), axis=0)
    integ = integ[k:] - integ[:-k]
    sel = in_flight(t[k:])
    err = np.sqrt(np.mean((dp[sel] - integ[sel]) ** 2, axis=0))
    moved = np.sqrt(np.mean(dp[sel] ** 2, axis=0))
    assert np.all(err[:2] < 0.15 * moved[:2])  # measured 0.44 m, 0.49 m against 3.2 m, 6.0 m
    assert err[2] < 0.4


def test_vz_is_down_positive(log):
    """ArduPilot's GPS.VZ is down-positive: the reader's up velocity follows the altitude."""
    t, p, v = fixes(log)
    sel = in_flight(t)
    climb = np.gradient(p[sel, 2], t[sel])
    assert np.corrcoef(climb, v[sel, 2])[0, 1] > 0.85  # measured 0.91


def test_estimate_close_to_gnss_in_flight(log):
    t, p, _ = fixes(log)
    e = log.estimate
    assert e.name == "EKF1"
    assert log.metadata["ekf_origin"]["method"].startswith("GNSS position when the EKF")
    sel = in_flight(t)
    est = np.column_stack([np.interp(t[sel], e.time_s, e.pos_world_m[:, j]) for j in range(3)])
    d = est - p[sel]
    assert np.all(np.abs(d[:, :2].mean(axis=0)) < 0.5)  # the same world frame, no offset
    assert np.sqrt(np.mean(d[:, :2] ** 2)) < 1.5  # metres
    assert np.abs(d[:, :2]).max() < 5.0
    assert np.sqrt(np.mean(d[:, 2] ** 2)) < 2.0


def test_estimate_velocity_follows_gnss_with_a_lag(log):
    """GNSS velocity lags the EKF's by a few tenths of a second, the order of EKF_POS_DELAY."""
    t, _, v = fixes(log)
    e = log.estimate
    sel = in_flight(t)
    lags = np.arange(-0.3, 0.8, 0.02)
    rms = [
        np.sqrt(
            np.mean(
                sum(
                    (np.interp(t[sel] - lag, e.time_s, e.vel_world_mps[:, j]) - v[sel, j]) ** 2
                    for j in (0, 1)
                )
            )
        )  # fmt: skip
        for lag in lags
    ]
    best = lags[int(np.argmin(rms))]
    assert 0.15 < best < 0.45  # measured 0.29 s
    assert min(rms) < 0.6  # m/s


def test_baro_tracks_gnss_altitude(log):
    t, p, _ = fixes(log)
    sel = in_flight(t)
    baro = np.interp(t[sel], log.baro.time_s, log.baro.alt_m)
    assert np.corrcoef(baro, p[sel, 2])[0, 1] > 0.9  # measured 0.96
    assert np.std(p[sel, 2] - baro) < 1.5  # m, measured 0.66
    assert np.isfinite(log.baro.pressure_pa).all()
    assert 90e3 < np.median(log.baro.pressure_pa) < 100e3  # 590 m AMSL


def test_att_yaw_agrees_with_course_when_fast(log):
    """A copter may fly sideways or backwards; above 9 m/s this one flew nose first."""
    t, _, v = fixes(log)
    fast = in_flight(t) & (np.hypot(v[:, 0], v[:, 1]) > 9.0)
    assert fast.sum() >= 15
    course = np.arctan2(v[fast, 1], v[fast, 0])  # ENU, from east anticlockwise
    att = log.attitude
    yaw = np.interp(t[fast], att.time_s, np.unwrap(att.euler_rad[:, 2]))
    diff = np.degrees(np.abs(np.angle(np.exp(1j * (yaw - course)))))
    assert np.median(diff) < 10.0  # measured 3.4 deg
    assert diff.max() < 35.0


def test_magnetometer_points_up_in_the_southern_hemisphere(log):
    assert log.origin[0] < 0  # near Canberra
    m = log.mag
    rest = (m.time_s > 18.0) & (m.time_s < 60.0)
    f = m.field_body_uT[rest].mean(axis=0)
    assert 45.0 < np.linalg.norm(f) < 70.0  # uT; the site's field is about 58 uT
    assert f[2] > 0.8 * np.linalg.norm(f)  # level at rest, inclination about -66 deg


def test_gnss_fields(log):
    g = log.gnss
    no_fix = ~(g.fix_type >= 2)
    assert no_fix.any() and np.isnan(g.pos_world_m[no_fix]).all()
    first3d = np.nonzero(g.has_3d_fix)[0][0]
    np.testing.assert_allclose(g.pos_world_m[first3d], 0.0, atol=1e-6)
    assert log.origin == pytest.approx(tuple(g.lla[first3d]))
    # accuracy from the u-blox UBX3 messages of 3.3 (no GPA then): metres, 3D fixes small
    assert np.nanmedian(g.eph_m[g.has_3d_fix]) < 3.0
    assert np.isnan(g.vdop).all()


# ---------------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def raw():
    return LOG.read_bytes()


def one_line_error(path, match):
    for reader in (read_log, ardupilot.read):
        with pytest.raises(LogError, match=match) as err:
            reader(path)
        assert "\n" not in str(err.value)


def test_empty_file(tmp_path):
    p = tmp_path / "empty.bin"
    p.write_bytes(b"")
    one_line_error(p, "is empty")


def test_first_1000_bytes(tmp_path, raw):
    p = tmp_path / "head.bin"
    p.write_bytes(raw[:1000])
    one_line_error(p, "no IMU messages.*truncated")


def test_cut_in_the_middle_reads_what_is_complete(tmp_path, raw, log):
    p = tmp_path / "half.bin"
    p.write_bytes(raw[: len(raw) // 2 + 7])
    half = read_log(p)
    assert half.metadata["truncated"] is True
    assert 0.3 * log.duration_s < half.duration_s < 0.7 * log.duration_s
    n = half.primary_imu.time_s.size
    np.testing.assert_array_equal(
        half.primary_imu.gyro_body_radps, log.primary_imu.gyro_body_radps[:n]
    )


def test_random_bytes_and_text(tmp_path):
    p = tmp_path / "random.bin"
    p.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(LogError, match="not a format quadnav reads"):
        read_log(p)
    with pytest.raises(LogError, match="not an ArduPilot DataFlash binary log"):
        ardupilot.read(p)
    p = tmp_path / "notes.bin"
    p.write_text("this is a text file\n" * 30)
    with pytest.raises(LogError, match="not an ArduPilot DataFlash binary log"):
        read_log(p, format="ardupilot")
    p = tmp_path / "text.log"
    p.write_text("FMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format,Columns\n")
    with pytest.raises(LogError, match="text DataFlash log"):
        ardupilot.read(p)


def test_header_then_garbage(tmp_path, raw):
    p = tmp_path / "garbage.bin"
    p.write_bytes(raw[: 89 * 5] + np.random.default_rng(3).bytes(20000))
    one_line_error(p, "no IMU messages.*not DataFlash messages")


def test_fmt_and_gps_only(tmp_path, raw):
    """The real log's FMT messages and its GPS messages, nothing else."""
    fmts = _messages(raw, 0x80)
    gps_type = next(t for t, (name, _, _) in _formats(raw).items() if name == "GPS")
    p = tmp_path / "gps-only.bin"
    p.write_bytes(b"".join(fmts) + b"".join(_messages(raw, gps_type)))
    one_line_error(p, "no IMU messages")


def _formats(raw: bytes) -> dict:
    """type -> (name, length, format) from a log's FMT messages."""
    out = {0x80: ("FMT", 89, "BBnNZ")}
    i = 0
    while i + 89 <= len(raw) and raw[i : i + 3] == b"\xa3\x95\x80":
        body = raw[i + 3 : i + 89]
        out[body[0]] = (
            body[2:6].rstrip(b"\0").decode(),
            body[1],
            body[6:22].rstrip(b"\0").decode(),
        )
        i += 89
    return out


def _messages(raw: bytes, mtype: int) -> list[bytes]:
    """Every message of one type, walking the log message by message."""
    fmts, out, i = _formats(raw), [], 0
    while i + 3 <= len(raw):
        t = raw[i + 2]
        if raw[i : i + 2] != b"\xa3\x95" or t not in fmts:
            i += 1
            continue
        if t == 0x80:
            body = raw[i + 3 : i + 89]
            fmts[body[0]] = (body[2:6].rstrip(b"\0").decode(), body[1], "")
        n = fmts[t][1]
        if t == mtype:
            out.append(raw[i : i + n])
        i += n
    return out


# ------------------------------------------------ newer firmware's layout, written here
_STRUCT = {"Q": "Q", "B": "B", "f": "f", "c": "h", "C": "H", "L": "i", "e": "i", "N": "16s",
           "Z": "64s", "I": "I", "H": "H", "h": "h"}  # fmt: skip
_SCALE = {"c": 100.0, "C": 100.0, "L": 1e7, "e": 100.0}


class _Writer:
    def __init__(self):
        self.out, self.fmts, self.next = [], {}, 0x81

    def fmt(self, name, fmt, cols):
        t, self.next = self.next, self.next + 1
        length = 3 + struct.calcsize("<" + "".join(_STRUCT[c] for c in fmt))
        self.fmts[name] = (t, fmt)
        body = struct.pack("<BB4s16s64s", t, length, name.encode(), fmt.encode(), cols.encode())
        self.out.append(b"\xa3\x95\x80" + body)

    def msg(self, name, *values):
        t, fmt = self.fmts[name]
        vals = []
        for c, v in zip(fmt, values, strict=True):
            if c in _SCALE:
                v = int(round(v * _SCALE[c]))
            elif c in "NZ":
                v = v.encode()
            vals.append(v)
        self.out.append(
            b"\xa3\x95" + bytes([t]) + struct.pack("<" + "".join(_STRUCT[c] for c in fmt), *vals)
        )


def test_newer_firmware_layout(tmp_path):
    home = Home(47.3977, 8.5456, 488.0)
    w = _Writer()
    w.fmt("PARM", "QNf", "TimeUS,Name,Value")
    w.fmt("VER", "QZ", "TimeUS,FWS")
    w.fmt("IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    w.fmt("GPS", "QBBIHBcLLefff", "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ")
    w.fmt("GPA", "QBCCCC", "TimeUS,I,VDop,HAcc,VAcc,SAcc")
    w.fmt("XKF1", "QBccCffffff", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,PN,PE,PD")
    w.fmt("ORGN", "QBLLe", "TimeUS,Type,Lat,Lng,Alt")
    w.msg("PARM", 0, "EK3_GPS_DELAY", 220.0)
    w.msg("VER", 0, "ArduCopter V4.5.7 (2a3dc4b7)")
    org = local_to_geodetic(np.array([[2.0, -1.0, 0.5]]), home)[0]  # the EKF origin
    w.msg("ORGN", 1_000_000, 0, org[0], org[1], org[2])
    for k in range(1000):  # 10 s at 100 Hz, two IMUs; IMU 0 repeats one time stamp
        us = 1_000_000 + 10_000 * k
        for i in (0, 1):
            us_i = us - 10_000 if (i, k) == (0, 500) else us
            w.msg("IMU", us_i, i, 0.01, 0.02, 0.03 + 0.1 * i, 0.1, -0.2, -G)
        if k % 20 == 0:  # 5 Hz GNSS, flying east at 2 m/s and climbing at 0.5 m/s
            ts = 10_000 * k / 1e6
            lla = local_to_geodetic(np.array([[2.0 * ts, 0.0, 0.5 * ts]]), home)[0]
            w.msg("GPS", us, 0, 3, 0, 2300, 12, 0.8, lla[0], lla[1], lla[2], 2.0, 90.0, -0.5)
            w.msg("GPA", us, 0, 1.2, 0.6, 0.9, 0.15)
        if k % 10 == 0:
            for core in (0, 1):
                ts = 10_000 * k / 1e6
                pos_ned = (1.0 + core, 2.0 * ts - 2.0, -0.5 * ts + 0.5)  # relative to ORGN
                w.msg("XKF1", us, core, 1.0, -2.0, 90.0, 0.0, 2.0, -0.5, *pos_ned)
    p = tmp_path / "modern.bin"
    p.write_bytes(b"".join(w.out))
    log = read_log(p)
    assert log.metadata["time_field"] == "TimeUS"
    assert [s.name for s in log.imu] == ["IMU[0]", "IMU[1]"]
    assert log.metadata["dropped_non_increasing"] == {"IMU[0]": 1}
    np.testing.assert_allclose(log.imu[1].gyro_body_radps[0], [0.01, -0.02, -0.13])  # FRD->FLU
    np.testing.assert_allclose(log.imu[0].accel_body_mps2[0], [0.1, 0.2, G], rtol=1e-6)
    assert log.metadata["firmware"].startswith("ArduCopter V4.5")
    assert log.gnss_delay_s == pytest.approx(0.22)
    g = log.gnss
    ts = g.time_s
    np.testing.assert_allclose(g.pos_world_m[:, 0], 2.0 * ts, atol=0.02)  # cm: 1e-7 deg steps
    np.testing.assert_allclose(g.pos_world_m[:, 2], 0.5 * ts, atol=0.02)
    np.testing.assert_allclose(g.vel_world_mps[0], [2.0, 0.0, 0.5], atol=1e-9)  # VZ down
    np.testing.assert_allclose(g.eph_m, 0.6)
    np.testing.assert_allclose(g.vdop, 1.2)
    np.testing.assert_allclose(g.speed_accuracy_mps, 0.15)
    e = log.estimate
    assert e.name == "XKF1[0]" and log.metadata["ekf_origin"]["method"] == "ORGN message"
    # core 0's EKF position + the ORGN origin is the GNSS track (core 1 is 1 m further north)
    est = np.column_stack([np.interp(ts, e.time_s, e.pos_world_m[:, j]) for j in range(3)])
    np.testing.assert_allclose(est, g.pos_world_m, atol=0.03)
    np.testing.assert_allclose(np.degrees(e.euler_rad[0]), [1.0, 2.0, 0.0], atol=1e-9)
