"""MAVLink telemetry log export: pymavlink's own reader reads back what was written."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from quadnav.navigation.modes import MODE_ACCEL, MODE_FAILSAFE, MODE_GPS  # noqa: E402
from quadnav.sim.results import Event, SimulationResult  # noqa: E402
from quadnav.sim.scenarios import load_scenario  # noqa: E402
from quadnav.telemetry.geodesy import (  # noqa: E402
    Home,
    euler_enu_flu_to_ned_frd,
    geodetic_to_local,
    local_to_geodetic,
)
from quadnav.telemetry.tlog import DEFAULT_START_UNIX_S, ekf_flags, event_text  # noqa: E402


def read_tlog(path):
    """Every message of a tlog, by type, with pymavlink's reader."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path))
    by_type: dict[str, list] = {}
    while True:
        msg = conn.recv_match()
        if msg is None:
            break
        by_type.setdefault(msg.get_type(), []).append(msg)
    conn.close()
    return by_type


def synthetic_result(n: int = 301, dt: float = 0.1) -> SimulationResult:
    """A 30 s flight without simulating: a circle of 40 m radius at 10 m, climbing yaw, GPS
    then accelerometer mode then failsafe, and a crash at the end (no compile needed)."""
    t = np.arange(n) * dt
    w = 2 * math.pi / 30.0
    state = np.zeros((n, 12))
    state[:, 0] = 40 * np.cos(w * t) - 40
    state[:, 1] = 40 * np.sin(w * t)
    state[:, 2] = 10 + 0.1 * t
    state[:, 3] = 0.05 * np.sin(t)
    state[:, 4] = -0.03 * np.cos(t)
    state[:, 5] = np.mod(0.2 * t + math.pi, 2 * math.pi) - math.pi
    state[:, 6] = -40 * w * np.sin(w * t)
    state[:, 7] = 40 * w * np.cos(w * t)
    state[:, 8] = 0.1
    state[:, 9:12] = [0.01, -0.02, 0.2]
    est = state.copy()
    est[:, 0:3] += [1.5, -0.7, 0.2]  # the estimate is off the truth
    mode = np.full(n, MODE_GPS, dtype=np.int8)
    mode[100:200] = MODE_ACCEL
    mode[200:] = MODE_FAILSAFE
    sats = np.where(mode == MODE_GPS, 9, 0).astype(np.int16)
    hdop = np.where(mode == MODE_GPS, 1.37, np.nan)
    cov = np.tile(np.linspace(0.01, 0.12, 12), (n, 1))
    events = [
        Event(10.0, "mode_switch", float(MODE_ACCEL)),
        Event(12.34, "gnss_rejected", 7.5),
        Event(20.0, "mode_switch", float(MODE_FAILSAFE)),
        Event(20.0, "position_invalid", 10.0),
        Event(30.0, "crash", 4.2),
    ]
    z4 = np.zeros((n, 4))
    return SimulationResult(
        time=t,
        state=state,
        estimate=est,
        covariance_diag=cov,
        reference=z4,
        attitude_desired=np.zeros((n, 3)),
        mode=mode,
        satellites=sats,
        hdop=hdop,
        motor_speeds=z4,
        inputs=z4,
        nis=np.full(n, np.nan),
        nis_dof=np.zeros(n, dtype=np.int8),
        nees=np.full((n, 3), np.nan),
        events=events,
        events_dropped=0,
        end_reason="crash",
        saturation_fraction=0.0,
        scenario=load_scenario("fig9-multimode"),
        seed=1,
    )


def test_geodesy_round_trip_and_angles():
    home = Home(-33.9, 151.2, 35.0)
    pts = np.array([[0.0, 0.0, 0.0], [1000.0, -2000.0, 120.0], [-3.0, 4.0, -1.0]])
    lla = local_to_geodetic(pts, home)
    assert lla[0] == pytest.approx([home.lat_deg, home.lon_deg, home.alt_m], abs=1e-9)
    # 1 km north is about 1/111 of a degree of latitude; 1 km east shortens with cos(lat).
    paris = Home(48.85, 2.35, 50.0)
    north = local_to_geodetic([[0.0, 1000.0, 0.0]], paris)[0]
    assert (north[0] - paris.lat_deg) * 111_200 == pytest.approx(1000, rel=0.01)
    east = local_to_geodetic([[1000.0, 0.0, 0.0]], paris)[0]
    assert (east[1] - paris.lon_deg) * 111_320 * math.cos(math.radians(48.85)) == pytest.approx(
        1000, rel=0.01
    )
    assert geodetic_to_local(lla, home) == pytest.approx(pts, abs=1e-6)
    # ENU/FLU -> NED/FRD: heading east (yaw 0) is 90 deg in NED, north (yaw 90) is 0.
    _, _, yaw = euler_enu_flu_to_ned_frd(0.0, 0.0, np.array([0.0, math.pi / 2]))
    assert yaw == pytest.approx([math.pi / 2, 0.0])
    # Nose up in quadnav (negative pitch about the left axis) is positive pitch in FRD.
    _, pitch, _ = euler_enu_flu_to_ned_frd(0.0, -0.1, 0.0)
    assert pitch == pytest.approx(0.1)


def test_tlog_reads_back_with_the_same_values(tmp_path):
    res = synthetic_result()
    path = res.to_tlog(tmp_path / "run.tlog", home=(47.0, 8.0, 400.0), rate_hz=None)
    raw = path.read_bytes()
    assert raw[8] == 0xFD  # MAVLink 2 after the 8-byte timestamp
    msgs = read_tlog(path)
    n = res.time.shape[0]
    home = Home(47.0, 8.0, 400.0)

    pos = msgs["GLOBAL_POSITION_INT"]
    assert len(pos) == n and len(msgs["ATTITUDE"]) == n and len(msgs["GPS_RAW_INT"]) == n
    assert len(msgs["EKF_STATUS_REPORT"]) == n and len(msgs["SIM_STATE"]) == n
    assert len(msgs["HEARTBEAT"]) == 31 and len(msgs["SYSTEM_TIME"]) == 31  # 1 Hz over 0..30 s
    lla = np.array([[m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3] for m in pos])
    back = geodetic_to_local(lla, home)
    # 1e-7 deg is 1.1 cm of latitude; altitude in mm.
    assert back[:, 0:2] == pytest.approx(res.estimate[:, 0:2], abs=0.012)
    assert back[:, 2] == pytest.approx(res.estimate[:, 2], abs=0.0011)
    assert [m.relative_alt for m in pos] == pytest.approx(res.estimate[:, 2] * 1000, abs=0.51)
    v = np.array([[m.vx, m.vy, m.vz] for m in pos]) / 100.0  # NED cm/s
    assert v[:, 0] == pytest.approx(res.estimate[:, 7], abs=0.0051)
    assert v[:, 1] == pytest.approx(res.estimate[:, 6], abs=0.0051)
    assert v[:, 2] == pytest.approx(-res.estimate[:, 8], abs=0.0051)
    assert [m.time_boot_ms for m in pos] == [round(x * 1000) for x in res.time]
    # The tlog's own timestamps: start + t, in microseconds.
    stamps = np.array([m._timestamp for m in pos])
    assert stamps == pytest.approx(DEFAULT_START_UNIX_S + res.time, abs=2e-6)

    att = msgs["ATTITUDE"]
    roll, pitch, yaw = euler_enu_flu_to_ned_frd(*res.estimate[:, 3:6].T)
    assert [m.roll for m in att] == pytest.approx(roll, abs=1e-6)
    assert [m.pitch for m in att] == pytest.approx(pitch, abs=1e-6)
    assert [m.yaw for m in att] == pytest.approx(yaw, abs=1e-6)
    assert [m.pitchspeed for m in att] == pytest.approx(-res.estimate[:, 10], abs=1e-6)

    gps = msgs["GPS_RAW_INT"]
    assert [m.satellites_visible for m in gps] == list(res.satellites)
    assert [m.fix_type for m in gps] == [3 if s >= 4 else 1 for s in res.satellites]
    assert {m.eph for m in gps[:100]} == {137} and {m.eph for m in gps[100:]} == {65535}
    assert all(m.lat == 0 for m in gps[100:])

    ekf = msgs["EKF_STATUS_REPORT"]
    flags = [m.flags for m in ekf]
    assert flags[0] == ekf_flags(MODE_GPS) and flags[150] == ekf_flags(MODE_ACCEL)
    assert flags[250] == ekf_flags(MODE_FAILSAFE)
    assert flags[124] & 32768 and not flags[123] & 32768  # the rejected fix at 12.34 s
    assert ekf[0].pos_horiz_variance == pytest.approx(res.covariance_diag[0, 0:2].sum())
    assert ekf[0].pos_vert_variance == pytest.approx(res.covariance_diag[0, 2])
    assert ekf[0].velocity_variance == pytest.approx(res.covariance_diag[0, 6:9].sum())

    texts = [m.text for m in msgs["STATUSTEXT"]]
    assert texts == [event_text(e.kind, e.value) for e in res.events]
    assert texts[0] == "quadnav: mode -> accelerometer"
    assert msgs["STATUSTEXT"][-1].severity == 2  # the crash: critical
    beats = msgs["HEARTBEAT"]
    assert beats[0].type == 2 and [b.custom_mode for b in beats[::10]] == [0, 1, 2, 2]
    assert beats[-1].system_status == 5  # MAV_STATE_CRITICAL after the crash

    truth = msgs["SIM_STATE"]
    t_lla = np.array([[m.lat_int * 1e-7, m.lon_int * 1e-7, m.alt] for m in truth])
    assert geodetic_to_local(t_lla, home)[:, 0:2] == pytest.approx(res.state[:, 0:2], abs=0.012)
    assert [m.vd for m in truth] == pytest.approx(-res.state[:, 8], abs=1e-6)


def test_tlog_rate_and_determinism(tmp_path):
    res = synthetic_result()
    a = res.to_tlog(tmp_path / "a.tlog")  # default 10 Hz from a 10 Hz log: every row
    b = res.to_tlog(tmp_path / "b.tlog")
    assert a.read_bytes() == b.read_bytes()
    slow = read_tlog(res.to_tlog(tmp_path / "c.tlog", rate_hz=2.0, truth=False))
    assert len(slow["GLOBAL_POSITION_INT"]) == 61  # every 5th of 301 rows
    assert "SIM_STATE" not in slow
    with pytest.raises(ValueError, match="home"):
        res.to_tlog(tmp_path / "d.tlog", home=(95.0, 0.0))
    # Default home: the scenario's [gnss] location.
    first = read_tlog(a)["GLOBAL_POSITION_INT"][0]
    g = res.scenario.gnss
    lla = local_to_geodetic(
        res.estimate[:1, 0:3], Home(g.latitude_deg, g.longitude_deg, g.height_m)
    )
    assert (first.lat, first.lon) == (round(lla[0, 0] * 1e7), round(lla[0, 1] * 1e7))


def test_run_tlog_of_a_flight(tmp_path, capsys):
    """``quadnav run --tlog`` on a short flight through an outage: the events and modes of
    the run arrive in the log, at 10 Hz."""
    from quadnav.cli.main import main
    from quadnav.sim.loop import simulate

    sc = tmp_path / "short.toml"
    sc.write_text(
        'name = "short"\n[physics]\nduration_s = 30.0\n'
        "[gps.denial]\nstart_s = 22.0\nduration_s = 3.0\n"
    )
    out = tmp_path / "out"
    argv = ["run", str(sc), "--out", str(out), "--seed", "3", "--no-plots", "--no-report"]
    assert main([*argv, "--tlog", "--timeseries", "none"]) == 0
    assert "flight.tlog" in capsys.readouterr().out
    res = simulate(load_scenario(sc), seed=3)
    msgs = read_tlog(out / "flight.tlog")
    assert any(e.kind == "mode_switch" for e in res.events)
    texts = [m.text for m in msgs["STATUSTEXT"]]
    assert texts == [event_text(e.kind, e.value) for e in res.events]
    assert {b.custom_mode for b in msgs["HEARTBEAT"]} >= {MODE_GPS, MODE_ACCEL}
    assert len(msgs["GLOBAL_POSITION_INT"]) == 30 * 10 + 1
    sats = [m.satellites_visible for m in msgs["GPS_RAW_INT"]]
    assert min(sats) < 4 <= max(sats)
    assert msgs["HOME_POSITION"] and res.eph is not None
    # The receiver's accuracies, at the rows written (10 Hz from the run's log).
    from quadnav.telemetry.tlog import DEFAULT_RATE_HZ, _rows

    eph = res.eph[_rows(res, DEFAULT_RATE_HZ)]
    h_acc = np.array([m.h_acc for m in msgs["GPS_RAW_INT"]], dtype=float)
    known = np.isfinite(eph) & (np.array(sats) >= 4)
    assert known.any() and h_acc[known] == pytest.approx(eph[known] * 1000, abs=0.51)


def test_tlog_has_home_and_the_receivers_accuracies(tmp_path):
    """Issue 26: ground stations place home from ``HOME_POSITION`` (the tlog had none) and read
    the receiver's accuracy from ``GPS_RAW_INT``: ``eph``/``epv`` are HDOP/VDOP x 100 (MAVLink's
    definition; no VDOP is logged: 65535), the accuracies themselves go to the MAVLink 2
    extensions ``h_acc``/``v_acc`` [mm] from the run's ``eph``/``epv`` [m] (0, unknown,
    without a fix, where not finite, or in a result without them)."""
    import dataclasses

    res = synthetic_result()
    n = res.time.shape[0]
    fix = res.satellites >= 4
    eph = np.where(fix, 1.5 + 0.01 * np.arange(n), np.nan)
    epv = np.where(fix, 2.5 + 0.02 * np.arange(n), np.nan)
    eph[5], epv[6] = np.nan, 1e300  # a missing value and a diverged one still pack
    res = dataclasses.replace(res, eph=eph, epv=epv)
    msgs = read_tlog(res.to_tlog(tmp_path / "run.tlog", home=(47.0, 8.0, 400.0), rate_hz=None))

    homes = msgs["HOME_POSITION"]
    assert len(homes) == len(msgs["HEARTBEAT"]) == 31  # with each heartbeat: 1 Hz
    h = homes[0]
    assert (h.latitude, h.longitude, h.altitude) == (470_000_000, 80_000_000, 400_000)
    assert (h.x, h.y, h.z) == (0.0, 0.0, 0.0) and list(h.q) == [1.0, 0.0, 0.0, 0.0]

    gps = msgs["GPS_RAW_INT"]
    assert len(gps) == n
    h_acc = np.array([m.h_acc for m in gps], dtype=float)
    v_acc = np.array([m.v_acc for m in gps], dtype=float)
    ok = fix & np.isfinite(eph)
    assert h_acc[ok] == pytest.approx(eph[ok] * 1000, abs=0.51)
    assert h_acc[5] == 0 and not np.any(h_acc[~fix])
    assert v_acc[6] == 2**32 - 1  # clipped, not an OverflowError
    keep = fix & (np.arange(n) != 6)
    assert v_acc[keep] == pytest.approx(epv[keep] * 1000, abs=0.51)
    assert not np.any(v_acc[~fix])
    assert {m.eph for m in gps[:100]} == {137}  # HDOP 1.37, as before
    assert {m.epv for m in gps} == {65535} and {m.vel_acc for m in gps} == {0}

    bare = read_tlog(synthetic_result().to_tlog(tmp_path / "bare.tlog"))  # no eph/epv arrays
    assert {(m.h_acc, m.v_acc) for m in bare["GPS_RAW_INT"]} == {(0, 0)}
    assert len(bare["HOME_POSITION"]) == 31
