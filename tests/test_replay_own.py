"""A registered estimator replayed on a log (quadnav.replay with a user's strategy): through
the estimators' interface, checked against the fused EKF behind that interface
(quadnav.navigation.fused.interface_step, registered as a user's: the same numbers to the bit
as the built-in replay), on a real ArduCopter flight, in a denial sweep and from the
command line."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit
from test_replay import AP_LOG, TRUE_GNSS, TRUE_NOISE, circle_log

from quadnav.navigation.fused import interface_start, interface_step
from quadnav.navigation.registry import (
    G_NEW,
    G_POS,
    G_POS_COV,
    G_SATS,
    G_VEL,
    G_VEL_COV,
    GNSS_WIDTH,
    I_FORCE,
    I_RATE,
    I_SAMPLES,
    IMU_WIDTH,
    register_estimator,
)
from quadnav.playback import replay
from quadnav.playback.engine import (
    ReplayOptions,
    fused_start,
    prepare,
    replay_scenario,
    run_strategy,
)
from quadnav.playback.metrics import denial_errors
from quadnav.playback.sweep import run_sweep
from quadnav.validation import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "complementary_filter.py"
DOC = ROOT / "docs" / "extending.md"


def _register_ekf(pr):
    """``my-ekf``: the fused EKF behind the estimators' interface
    (:func:`quadnav.navigation.fused.interface_step`), started exactly as the built-in replay
    starts it on ``pr``."""

    def start(scenario, x0):
        x, P, fc = fused_start(pr)
        return interface_start(fc, "fused-ekf", x, P)

    register_estimator("my-ekf", interface_step, start, "the fused EKF through the interface")


def _same_track(a, b):
    for field in ("pos", "vel", "pos_cov", "vel_cov"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


def test_an_ekf_written_to_the_interface_replays_as_the_builtin_to_the_bit(clean_estimators):
    """Fixes valid inside a period split it (a call up to the fix, with it, one after): the
    interface's EKF gives the built-in replay's estimate and covariance, bit for bit,
    with a denial in the middle."""
    log = circle_log(3, duration_s=50.0)
    opts = dict(deny=((30.0, 8.0),), fusion=TRUE_NOISE, gnss=TRUE_GNSS)
    pr = prepare(log, ReplayOptions(strategies=("fused-ekf",), **opts))
    _register_ekf(pr)
    pr_own = prepare(log, ReplayOptions(strategies=("my-ekf",), **opts))
    assert np.any(pr.inputs.fix_offset > 1e-3)  # fixes fall inside periods: the split matters
    ours, theirs = run_strategy(pr_own, "my-ekf"), run_strategy(pr, "fused-ekf")
    _same_track(ours, theirs)
    # dead reckoning inside the denial (half a second after the last fix) and not outside it
    t = pr.inputs.time_s
    assert ours.mode[(t > 30.6) & (t < 38.0)].all()
    assert not ours.mode[(t > 5.0) & (t < 29.0)].any()
    a = denial_errors(pr_own, ours, pr.opts.deny)[0]
    b = denial_errors(pr, theirs, pr.opts.deny)[0]
    assert a["horizontal_error_m"] == b["horizontal_error_m"] > 0.0


@njit
def _recorder(t, dt, imu, gnss, rec, x, P, nav, cov):
    """Records every call's inputs into ``rec`` (row ``x[0]``); reports the last fix."""
    k = int(x[0])
    if k < rec.shape[0]:
        rec[k, 0] = t
        rec[k, 1] = dt
        rec[k, 2 : 2 + IMU_WIDTH] = imu
        rec[k, 2 + IMU_WIDTH :] = gnss
    x[0] += 1.0
    nav[:] = 0.0
    nav[0:3] = gnss[G_POS : G_POS + 3]
    cov[:, :] = np.nan


def test_the_interface_gets_each_fix_at_its_time_and_none_inside_a_denial(clean_estimators):
    log = circle_log(4, duration_s=20.0)
    rec = np.full((4000, 2 + IMU_WIDTH + GNSS_WIDTH), np.nan)
    register_estimator("recorder", _recorder, lambda s, x0: (rec, np.zeros(1), np.zeros((0, 0))))
    res = replay(log, "recorder", deny=[(10.0, 4.0)], fusion=TRUE_NOISE, gnss=TRUE_GNSS)
    pr = res.prepared
    inp = pr.inputs
    calls = rec[~np.isnan(rec[:, 0])]
    t, dt = calls[:, 0], calls[:, 1]
    g = calls[:, 2 + IMU_WIDTH :]
    new = g[:, G_NEW] == 1.0
    # the calls tile the replay: each call's time is the previous one's plus its dt
    np.testing.assert_allclose(t[1:] - dt[1:], t[:-1], atol=1e-9)
    assert t[-1] == pytest.approx(inp.time_s[-1])
    # every fix outside the denial is handed once, at its valid time, with what the log says
    handed = (inp.fix_time_s < 10.0) | (inp.fix_time_s >= 14.0)
    np.testing.assert_allclose(t[new], inp.fix_time_s[handed], atol=1e-9)
    np.testing.assert_array_equal(g[new, G_POS : G_POS + 3], inp.fix_pos[handed])
    np.testing.assert_array_equal(g[new, G_VEL : G_VEL + 3], inp.fix_vel[handed])
    np.testing.assert_array_equal(
        g[new, G_POS_COV : G_POS_COV + 9], inp.fix_pcov[handed].reshape(-1, 9)
    )
    np.testing.assert_array_equal(g[new, G_SATS], inp.fix_sats[handed])
    # the IMU: the period's mean; samples in proportion to the call's share of the period
    imu = calls[:, 2 : 2 + IMU_WIDTH]
    part = dt > 0.0  # (a fix at a period's start comes in a call of its own, dt 0, no samples)
    assert np.all(imu[~part, I_SAMPLES] == 0.0)
    k = np.searchsorted(inp.time_s, t[part] - dt[part] / 2)
    np.testing.assert_array_equal(imu[part, I_FORCE : I_FORCE + 3], inp.f_body[k])
    np.testing.assert_array_equal(imu[part, I_RATE : I_RATE + 3], inp.omega_body[k])
    assert np.all(imu[part, I_SAMPLES] == 1.0)  # the circle's IMU runs at the filter's rate
    # the report is what the estimator wrote: the last fix handed (held through the denial)
    tr = res.tracks["recorder"]
    inside = (res.time_s > 10.5) & (res.time_s < 13.9)
    assert np.ptp(tr.pos[inside], axis=0).max() == 0.0
    assert tr.mode[inside].all() and not tr.mode[res.time_s < 9.0].any()
    # a log fix without velocity is handed with NaN velocity and covariance
    novel = circle_log(4, duration_s=6.0)
    novel.gnss.vel_world_mps[:] = np.nan
    rec[:] = np.nan
    replay(novel, "recorder", fusion=TRUE_NOISE, gnss=TRUE_GNSS)
    g = rec[~np.isnan(rec[:, 0])][:, 2 + IMU_WIDTH :]
    got = g[g[:, G_NEW] == 1.0]
    assert got.shape[0] > 10
    assert np.isnan(got[:, G_VEL : G_VEL + 3]).all()
    assert np.isnan(got[:, G_VEL_COV : G_VEL_COV + 9]).all()
    assert np.isfinite(got[:, G_POS : G_POS + 3]).all()


@njit
def _hold(t, dt, imu, gnss, c, x, P, nav, cov):
    """Reports the start position and no claim."""
    nav[:] = 0.0
    cov[:, :] = np.nan


def test_the_start_gets_the_replays_noise_figures(clean_estimators):
    seen = {}

    def start(scenario, x0):
        seen["scenario"], seen["x0"] = scenario, x0
        return np.zeros(1), np.zeros(1), np.zeros((0, 0))

    register_estimator("looker", _hold, start)
    log = circle_log(5, duration_s=6.0)
    res = replay(log, "looker", fusion=TRUE_NOISE, gnss=TRUE_GNSS, imu_noise="adis16495")
    s, pr = seen["scenario"], res.prepared
    assert s.imu.preset == "adis16495"
    assert s.fusion.rate_hz == pytest.approx(1.0 / pr.inputs.dt_s)
    # what the user set is kept; the fused filters' figures fill the rest
    assert s.fusion.accel_noise_density == TRUE_NOISE.accel_noise_density
    assert replay_scenario(pr).fusion == s.fusion
    np.testing.assert_array_equal(seen["x0"][0:3], pr.inputs.fix_pos[0])
    np.testing.assert_array_equal(seen["x0"][3:6], pr.euler0)
    # a rate that does not divide the default physics rate still makes a valid scenario
    res = replay(log, "looker", fusion=TRUE_NOISE, gnss=TRUE_GNSS, rate_hz=30.0)
    assert seen["scenario"].fusion.rate_hz == pytest.approx(30.0, rel=1e-6)
    assert seen["scenario"].physics.rate_hz == pytest.approx(30.0, rel=1e-6)


def test_an_unknown_replay_strategy_names_the_registered_ones(clean_estimators):
    register_estimator("looker", _hold, lambda s, x0: (np.zeros(1),) * 2 + (np.zeros((0, 0)),))
    with pytest.raises(ScenarioError, match="looker"):
        ReplayOptions(strategies=("nope",))


@pytest.mark.slow
def test_on_a_real_log_and_in_a_sweep_the_interface_ekf_is_the_builtin(clean_estimators):
    """The ArduCopter flight (its fixes at their own times inside the periods): the
    interface's EKF replays the whole log and every cut of a denial sweep as the built-in
    does, to the bit; a cut is the whole replay with that denial."""
    from quadnav.logs import read_log

    log = read_log(AP_LOG)
    pr = prepare(log, ReplayOptions(strategies=("fused-ekf",), deny=((120.0, 20.0),)))
    _register_ekf(pr)
    pr_own = prepare(log, ReplayOptions(strategies=("my-ekf",), deny=((120.0, 20.0),)))
    _same_track(run_strategy(pr_own, "my-ekf"), run_strategy(pr, "fused-ekf"))
    ours = run_sweep(pr_own, (20.0,), 3, window=(90.0, 180.0))
    theirs = run_sweep(pr, (20.0,), 3, window=(90.0, 180.0))
    for a, b in zip(ours.rows, theirs.rows, strict=True):
        for key in ("horizontal_error_m", "vertical_error_m", "sigma_h_m", "nees_pos"):
            assert a[key] == b[key], key


@pytest.mark.slow
def test_the_example_filter_replays_a_real_log_from_the_command_line(tmp_path):
    """docs/extending.md's replay command, run as the page gives it: the complementary filter
    beside the built-ins on the ArduCopter flight, the end-of-denial errors the page states."""
    doc = DOC.read_text(encoding="utf-8")
    section = doc.split("### Replay it on a real flight\n", 1)[1].split("\n### ", 1)[0]
    words = re.search(r"quadnav replay (.*?)\n\n", section, flags=re.S).group(1)
    argv = words.replace("\\\n", " ").split()
    out = tmp_path / "r"
    argv[argv.index("-o") + 1] = str(out)
    env = dict(os.environ, QUADNAV_PLUGINS=str(EXAMPLE))
    cmd = [sys.executable, "-m", "quadnav", "replay", *argv, "--no-progress"]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    m = json.loads((out / "metrics.json").read_text())["strategies"]
    stated = re.search(
        r"complementary filter ends ([\d.]+) m.*?fused EKF ([\d.]+) m.*?switching ([\d.]+) m",
        section,
        flags=re.S,
    )
    for name, value in zip(
        ("complementary", "fused-ekf", "paper-switching"), stated.groups(), strict=True
    ):
        assert f"{m[name]['denials'][0]['horizontal_error_m']:.1f}" == value, name
    comp = m["complementary"]["denials"][0]
    # it claims no covariance: no NEES, neither inside nor outside its 3 sigma
    assert comp["nees_pos"] is None and comp["within_3sigma_h"] is None
    assert m["fused-ekf"]["denials"][0]["nees_pos"] is not None
    assert "no covariance claimed" in p.stdout
    assert (out / "report.html").exists()
    # without the plug-in the name is refused in one line, nothing written
    env.pop("QUADNAV_PLUGINS")
    cmd[cmd.index(str(out))] = str(tmp_path / "x")
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 2 and "complementary" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "x").exists()
