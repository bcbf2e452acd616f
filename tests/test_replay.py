"""Log replay (quadnav.replay): the estimators on logged sensors, against exact solutions and
a real ArduCopter flight."""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from quadnav.logs import FlightLog, GnssFixes, ImuSamples, read_log
from quadnav.logs.flightlog import find_gaps, nav_track
from quadnav.navigation.fused import FusionParams
from quadnav.playback import replay
from quadnav.playback.engine import ReplayOptions, prepare, run_strategy
from quadnav.playback.inputs import GnssNoise, imu_period_means
from quadnav.playback.metrics import chi2_band, denial_errors
from quadnav.playback.sweep import run_sweep
from quadnav.validation import ScenarioError

DATA = Path(__file__).parent / "data" / "real-flights"
AP_LOG = DATA / "ardupilot-log171.bin"
G = 9.80665
NA, NG = 0.02, 0.002  # accel [m/s^2/rtHz] and gyro [rad/s/rtHz] densities of the synthetic IMU


def circle_log(seed: int, duration_s: float = 80.0, rate_hz: float = 50.0) -> FlightLog:
    """A level circle at 8 m/s (radius 40 m, nose along the velocity), exact IMU plus white
    noise of densities NA, NG, 5 Hz GNSS with 1 m / 1.5 m / 0.1 m/s white errors."""
    rng = np.random.default_rng(seed)
    r, w = 40.0, 0.2
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    yaw = w * t + math.pi / 2
    acc_w = np.stack([-r * w * w * np.cos(w * t), -r * w * w * np.sin(w * t), np.zeros_like(t)], 1)
    # specific force f = R^T (a - g_vec), R = Rz(yaw) for level flight
    sf = acc_w + [0.0, 0.0, G]
    c, s = np.cos(yaw), np.sin(yaw)
    f_body = np.stack([c * sf[:, 0] + s * sf[:, 1], -s * sf[:, 0] + c * sf[:, 1], sf[:, 2]], 1)
    gyro = np.tile([0.0, 0.0, w], (t.size, 1))
    f_body += rng.standard_normal(f_body.shape) * NA * math.sqrt(rate_hz)
    gyro += rng.standard_normal(gyro.shape) * NG * math.sqrt(rate_hz)
    imu = ImuSamples(t, f_body, gyro, "IMU", "sample")
    tg = np.arange(0.2, duration_s, 0.2)
    pos = np.stack([r * np.cos(w * tg), r * np.sin(w * tg), np.full(tg.size, 10.0)], 1)
    vel = np.stack([-r * w * np.sin(w * tg), r * w * np.cos(w * tg), np.zeros(tg.size)], 1)
    n = tg.size
    gnss = GnssFixes(
        tg,
        pos + rng.standard_normal((n, 3)) * [1.0, 1.0, 1.5],
        np.full((n, 3), np.nan),
        vel + rng.standard_normal((n, 3)) * 0.1,
        np.full(n, 3.0),
        np.full(n, 10.0),
        np.full(n, 1.0),
        np.full(n, 1.5),
        np.full(n, 1.0),
        np.full(n, 1.5),
        np.full(n, 0.1),
    )
    truth_pos = np.stack([r * np.cos(w * t), r * np.sin(w * t), np.full(t.size, 10.0)], 1)
    euler = np.stack([np.zeros_like(t), np.zeros_like(t), yaw], 1)
    ref = nav_track(t, pos=truth_pos, euler=euler, pos_std=np.full((t.size, 3), 1e-3), name="exact")
    return FlightLog(
        "circle",
        "synthetic",
        (imu,),
        gnss=gnss,
        attitude=nav_track(t, euler=euler, name="AHRS"),
        reference=ref,
    )


#: The synthetic IMU's figures, as a user gives them (no bias: it has none).
TRUE_NOISE = FusionParams(
    accel_noise_density=NA,
    gyro_noise_density=NG,
    accel_bias_random_walk=1e-5,
    gyro_bias_random_walk=1e-6,
    initial_accel_bias_std_mps2=0.01,
    initial_gyro_bias_std_radps=1e-3,
    initial_attitude_std_rad=0.01,
)
#: The receiver's reported accuracy as it is (PX4's floors off: the synthetic receiver is exact).
TRUE_GNSS = GnssNoise(min_pos_std_m=0.0, min_vel_std_mps=0.0)


def test_period_means_are_exact_for_a_linear_signal():
    t = np.linspace(0.0, 2.0, 101) ** 1.1  # uneven spacing
    sig = np.stack([3.0 * t + 1.0, -t, np.full(t.size, 2.0)], 1)
    imu = ImuSamples(t, sig, sig, kind="sample")
    edges = np.linspace(0.1, 1.9, 37)
    f, _ = imu_period_means(imu, edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    np.testing.assert_allclose(f[:, 0], 3.0 * mid + 1.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(f[:, 1], -mid, atol=1e-9)
    # a "mean" stream: each sample the mean over the interval it closes (piecewise constant)
    tm = np.arange(1, 201) * 0.01
    val = np.stack([np.sin(tm)] * 3, 1)
    fm, _ = imu_period_means(ImuSamples(tm, val, val, kind="mean"), np.array([0.5, 1.0]))
    assert fm[0, 0] == pytest.approx(val[50:100, 0].mean(), abs=1e-12)


@pytest.mark.parametrize("strategy", ["fused-ekf", "fused-ukf"])
def test_fused_filters_track_an_exact_circle_consistently(strategy):
    """On exact motion with white noise of known density, the filter's GNSS NIS and its NEES
    against the exact track sit in their chi-square bands (mean over 60 s of fixes)."""
    res = replay(circle_log(1), strategy, fusion=TRUE_NOISE, gnss=TRUE_GNSS)
    m = res.metrics()["strategies"][strategy]
    nis = m["gnss_nis"]
    assert 0.8 < nis["mean_nis_per_dof"] < 1.25, nis
    assert nis["inside_95_band"] > 0.88, nis
    pos, _ = res.reference()
    tr = res.tracks[strategy]
    late = res.time_s > 20.0
    e = tr.pos[late] - pos[late]
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(tr.pos_cov[late]), e)
    assert 1.5 < nees.mean() < 4.5  # 3 dof; samples are correlated, so a loose band
    assert np.sqrt(np.mean(e[:, :2] ** 2)) < 1.0


@pytest.mark.slow
def test_end_of_denial_nees_is_consistent_over_seeds():
    """A 10 s cut on 30 seeds of the exact circle: the mean end-of-cut NEES (3 dof, against the
    exact track) inside the two-sided 95 % band of chi-square(90) / 30."""
    nees = []
    for seed in range(30):
        log = circle_log(100 + seed, duration_s=50.0)
        pr = prepare(
            log,
            ReplayOptions(
                strategies=("fused-ekf",), deny=((35.0, 10.0),), fusion=TRUE_NOISE, gnss=TRUE_GNSS
            ),
        )
        tr = run_strategy(pr, "fused-ekf")
        nees.append(denial_errors(pr, tr, pr.opts.deny)[0]["nees_pos"])
    lo, hi = chi2_band(3 * len(nees))
    assert lo / len(nees) < np.mean(nees) < hi / len(nees), nees


@pytest.mark.slow
def test_a_sweep_cut_is_the_whole_replay_with_that_denial_to_the_bit():
    log = read_log(AP_LOG)
    pr = prepare(log, ReplayOptions(strategies=("fused-ekf", "paper-switching")))
    sw = run_sweep(pr, (20.0,), 4, window=(90.0, 180.0))
    for row in sw.rows:
        s, d = row["start_s"], row["duration_s"]
        pr2 = prepare(log, ReplayOptions(strategies=(row["strategy"],), deny=((s, d),)))
        whole = denial_errors(pr2, run_strategy(pr2, row["strategy"]), pr2.opts.deny)[0]
        for key in (
            "horizontal_error_m",
            "vertical_error_m",
            "sigma_h_m",
            "nees_pos",
            "max_horizontal_error_m",
        ):
            assert whole[key] == row[key], (row["strategy"], s, key)


@pytest.fixture(scope="module")
def ap_result():
    # the log ends in an impact near 239 s
    return replay(AP_LOG, ("fused-ekf", "paper-switching"), deny=[(120.0, 20.0)], end_s=235.0)


def test_real_log_replay_with_gnss_follows_the_fixes_and_the_autopilot(ap_result):
    m = ap_result.metrics()
    ekf = m["strategies"]["fused-ekf"]
    # against ArduPilot's own EKF with GNSS on, in flight: metres, not tens of metres
    assert ekf["autopilot_difference"]["pos_h_rms_m"] < 5.0
    assert m["replay"]["gnss_delay_s"] == pytest.approx(0.2)
    assert m["imu_noise"]["accel_noise_density"]["source"] == "flight"
    assert m["imu_noise"]["gyro_bias_random_walk"]["source"] == "rest"
    d = ekf["denials"][0]
    assert d["horizontal_error_m"] > 1.0  # 20 s on a 50 Hz logged IMU drifts
    assert math.isfinite(d["nees_pos"])
    json.dumps(m)  # JSON-able as written


def test_paper_switching_dead_reckons_only_inside_the_denial(ap_result):
    tr = ap_result.tracks["paper-switching"]
    t = ap_result.time_s
    inside = (t > 121.0) & (t < 139.0)
    outside = (t > 90.0) & (t < 115.0)
    assert tr.mode[inside].all()
    assert tr.mode[outside].mean() < 0.05


def test_the_logs_gaps_and_each_filters_trouble_are_events(ap_result):
    ev = ap_result.metrics()["events"]
    # log171's IMU stops from 61.1 to 63.2 s (its DataFlash writer fell behind); the replay
    # runs across it and says so, with the receiver's own pause around it
    gaps = [e for e in ev["log"] if e["kind"] == "imu_gap"]
    assert len(gaps) == 1
    assert gaps[0]["time_s"] == pytest.approx(61.1, abs=0.1)
    assert gaps[0]["value"] == pytest.approx(2.1, abs=0.2)
    denied = [e for e in ev["log"] if e["kind"] == "gnss_denied"]
    assert [(e["time_s"], e["value"]) for e in denied] == [(120.0, 20.0)]
    # no GNSS gap is reported inside the user's own denial
    assert not [e for e in ev["log"] if e["kind"] == "gnss_gap" and 119 < e["time_s"] < 141]
    # counts are exact: each status bit counted over the periods, whatever the list keeps
    from quadnav.navigation.fused import STATUS_BITS

    tr = ap_result.tracks["fused-ekf"]
    se = ev["strategies"]["fused-ekf"]
    bit = STATUS_BITS["position_invalid"]
    assert se["counts"]["position_invalid"] == int(np.count_nonzero(tr.status & bit))
    runs = [e for e in se["events"] if e["kind"] == "position_invalid"]
    assert (
        sum(round(e["value"] / ap_result.prepared.inputs.dt_s) for e in runs)
        == (se["counts"]["position_invalid"])
    )
    # the denial's dead reckoning times out inside the window and ends with it; the only
    # other time-out follows the flip at 227.5 s that ends the flight
    inside = [e for e in runs if 120.0 < e["time_s"] < 141.0]
    assert len(inside) == 1 and inside[0]["time_s"] + inside[0]["value"] < 141.0
    assert all(e["time_s"] > 227.5 for e in runs if e not in inside)
    sw = ev["strategies"]["paper-switching"]["events"]
    assert [e["value"] for e in sw if 119 < e["time_s"] < 142] == [1.0, 0.0]


def test_a_dropout_is_replayed_across_and_reported():
    from dataclasses import replace

    log = circle_log(3, duration_s=60.0)
    imu, gnss = log.primary_imu, log.gnss
    keep = (imu.time_s < 30.0) | (imu.time_s > 31.5)  # a 1.5 s IMU dropout
    fk = (gnss.time_s < 40.0) | (gnss.time_s > 43.0)  # a 3 s receiver dropout
    imu = replace(imu, time_s=imu.time_s[keep], accel_body_mps2=imu.accel_body_mps2[keep],
                  gyro_body_radps=imu.gyro_body_radps[keep])  # fmt: skip
    cut = replace(
        log,
        imu=(imu,),
        gnss=GnssFixes(*[getattr(gnss, f.name)[fk] if isinstance(getattr(gnss, f.name),
                         np.ndarray) else getattr(gnss, f.name) for f in fields(gnss)]),
        gaps=find_gaps(imu.time_s),  # as the readers find them
    )  # fmt: skip
    res = replay(cut, ("fused-ekf",))
    ev = res.metrics()["events"]["log"]
    kinds = {e["kind"]: e for e in ev}
    assert kinds["imu_gap"]["time_s"] == pytest.approx(29.98)
    assert kinds["imu_gap"]["value"] == pytest.approx(1.54)
    assert kinds["gnss_gap"]["time_s"] == pytest.approx(39.8, abs=0.25)
    assert kinds["gnss_gap"]["value"] == pytest.approx(3.4, abs=0.25)
    tr = res.tracks["fused-ekf"]
    assert np.isfinite(tr.pos).all()
    err = np.linalg.norm(tr.pos[-1] - res.reference()[0][-1])
    assert err < 5.0  # the filter carries on after both


def test_bad_replay_options_are_one_line_errors():
    log = circle_log(0, duration_s=30.0)
    with pytest.raises(ScenarioError, match="overlap"):
        ReplayOptions(deny=((5.0, 10.0), (10.0, 5.0)))
    with pytest.raises(ScenarioError, match="outside the replayed part"):
        prepare(log, ReplayOptions(deny=((25.0, 10.0),)))
    with pytest.raises(ScenarioError, match="strategy"):
        ReplayOptions(strategies=("kalman",))
    with pytest.raises(ScenarioError, match="imu_noise"):
        ReplayOptions(imu_noise="bmi088")


@pytest.mark.slow
def test_cli_replay_writes_what_it_says_and_refuses_bad_input(tmp_path, capsys):
    from quadnav.cli.main import main

    out = tmp_path / "r"
    rc = main(
        [
            "replay",
            str(AP_LOG),
            "-o",
            str(out),
            "--deny",
            "120:20",
            "--strategy",
            "fused-ekf,paper-switching",
            "--no-plots",
            "--no-report",
            "--no-progress",
            "--timeseries",
            "csv",
        ]
    )
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["strategies"]) == {"fused-ekf", "paper-switching"}
    head = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "fused_ekf_x_m" in head and "ref_x_m" in head
    assert "fused-ekf: 20 s from 120" in capsys.readouterr().out
    for bad, why in (
        (["--deny", "400:20"], "outside the replayed part"),
        (["--deny", "120:20", "--deny", "130:5"], "overlap"),
        (["--deny", "12x"], "START:DURATION"),
        (["--strategy", "kalman"], "unknown strategy"),
    ):
        dest = tmp_path / "bad"
        assert main(["replay", str(AP_LOG), "-o", str(dest), "--no-progress", *bad]) == 2
        err = capsys.readouterr().err
        assert why in err and err.count("\n") == 1, err
        assert not dest.exists()
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00\x01not a log" * 100)
    assert main(["replay", str(junk), "-o", str(tmp_path / "j"), "--no-progress"]) == 2
    assert "not a format quadnav reads" in capsys.readouterr().err
    assert not (tmp_path / "j").exists()
    # with progress on too, a file that cannot be read is its one error line alone, not
    # after "reading ..." (issue 26)
    for log, why in (
        (junk, "not a format quadnav reads"),
        (tmp_path / "none.bin", "does not exist"),
    ):
        assert main(["replay", str(log), "-o", str(tmp_path / "j")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and why in err and "reading" not in err, err
